"""One teacher a file, each on the contract of :mod:`torchrl_dicurl.curriculum.contract`."""
from __future__ import annotations

from torchrl_dicurl.curriculum.teachers.acl import ACLGoalProposer
from torchrl_dicurl.curriculum.teachers.alp_gmm import ALPGMMGoalProposer
from torchrl_dicurl.curriculum.teachers.currot import CURROTGoalProposer
from torchrl_dicurl.curriculum.teachers.dicurl import DiffusionGoalProposer, DiffusionTraining, FinalStateGoalProposer
from torchrl_dicurl.curriculum.teachers.goal_gan import GoalGANGoalProposer
from torchrl_dicurl.curriculum.teachers.gradient import GRADIENTGoalProposer
from torchrl_dicurl.curriculum.teachers.hgg import HGGGoalProposer
from torchrl_dicurl.curriculum.teachers.outpace import OUTPACEGoalProposer
from torchrl_dicurl.curriculum.teachers.passthrough import PassThroughGoalProposer
from torchrl_dicurl.curriculum.teachers.plr import PLRGoalProposer
from torchrl_dicurl.curriculum.teachers.pool import PoolGoalProposer
from torchrl_dicurl.curriculum.teachers.uniform import UniformGoalProposer
from torchrl_dicurl.curriculum.teachers.vds import VDSGoalProposer

__all__ = [
    "ACLGoalProposer",
    "ALPGMMGoalProposer",
    "CURROTGoalProposer",
    "DiffusionGoalProposer",
    "DiffusionTraining",
    "FinalStateGoalProposer",
    "GoalGANGoalProposer",
    "GRADIENTGoalProposer",
    "HGGGoalProposer",
    "OUTPACEGoalProposer",
    "PassThroughGoalProposer",
    "PLRGoalProposer",
    "PoolGoalProposer",
    "UniformGoalProposer",
    "VDSGoalProposer",
]
