"""Curriculum goals: selection by min-cost max-flow (Eq. 12) and the goal proposers.

Both sides of DiCuRL meet here: trainer hooks call a proposer's ``refresh`` (training
side); :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform` calls its ``propose``
at every reset (collection side).
"""
from __future__ import annotations

from torchrl_dicurl.curriculum.proposers import (
    DiffusionGoalProposer,
    FinalStateGoalProposer,
    GoalProposer,
    HGGGoalProposer,
    PassThroughGoalProposer,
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
    "DiffusionGoalProposer",
    "FinalStateGoalProposer",
    "GoalProposer",
    "HGGCost",
    "HGGGoalProposer",
    "MatchingResult",
    "NETWORKX_COST_LEVELS",
    "PassThroughGoalProposer",
    "SelectionResult",
    "distance_cost",
    "hgg_cost",
    "min_cost_matching",
    "select_curriculum_goals",
    "spread_cost",
    "start_distance",
]
