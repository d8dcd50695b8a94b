"""Curriculum teachers: the contract, one teacher a file, and Eq. 12's selection.

Both sides of a curriculum meet here: the trainer's
:class:`~torchrl_dicurl.trainers.CurriculumHook` calls a teacher's ``update`` and
``refresh`` (training side); :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform`
calls its ``propose`` at every reset (collection side).
"""
from __future__ import annotations

from torchrl_dicurl.curriculum.contract import NO_GOAL_ID, EpisodeFeedback, GoalProposer, RefreshContext
from torchrl_dicurl.curriculum.teachers import (
    ACLGoalProposer,
    ALPGMMGoalProposer,
    CURROTGoalProposer,
    DiffusionGoalProposer,
    DiffusionTraining,
    FinalStateGoalProposer,
    GoalGANGoalProposer,
    GRADIENTGoalProposer,
    HGGGoalProposer,
    OUTPACEGoalProposer,
    PassThroughGoalProposer,
    PLRGoalProposer,
    UniformGoalProposer,
    VDSGoalProposer,
    PoolGoalProposer,
)
from torchrl_dicurl.curriculum.selection import (
    NETWORKX_COST_LEVELS,
    HGGCost,
    MatchingResult,
    SelectionResult,
    distance_cost,
    hgg_cost,
    min_cost_matching,
    select_curriculum_goals,
    spread_cost,
    start_distance,
)

__all__ = [
    "ACLGoalProposer",
    "ALPGMMGoalProposer",
    "CURROTGoalProposer",
    "NO_GOAL_ID",
    "DiffusionGoalProposer",
    "DiffusionTraining",
    "EpisodeFeedback",
    "PoolGoalProposer",
    "RefreshContext",
    "FinalStateGoalProposer",
    "GoalGANGoalProposer",
    "GRADIENTGoalProposer",
    "GoalProposer",
    "HGGCost",
    "HGGGoalProposer",
    "OUTPACEGoalProposer",
    "MatchingResult",
    "NETWORKX_COST_LEVELS",
    "PassThroughGoalProposer",
    "PLRGoalProposer",
    "UniformGoalProposer",
    "VDSGoalProposer",
    "SelectionResult",
    "distance_cost",
    "hgg_cost",
    "min_cost_matching",
    "select_curriculum_goals",
    "spread_cost",
    "start_distance",
]
