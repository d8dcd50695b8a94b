"""The data layer: the goal-conditioned HER buffer, the trajectory pool, episode feedback.

* :class:`GoalReplayBuffer` / :func:`make_her_replay_buffer`: TorchRL's HER buffer with the
  AIM reward and success termination (what the agent's and the AIM's batches come from);
* :class:`TrajectoryPool`: the last finished episodes, grouped (what teachers refresh from);
* :func:`trajectory_energy`: HGG's energy of an episode, what ``priority="energy"`` replays by;
* :class:`EpisodeFeedbackTracker`: one :class:`~torchrl_dicurl.curriculum.EpisodeFeedback`
  row per finished episode (what teachers' ``update`` reads).
"""
from __future__ import annotations

from torchrl_dicurl.data.energy import trajectory_energy
from torchrl_dicurl.data.episodes import EpisodeFeedbackTracker
from torchrl_dicurl.data.her import GoalReplayBuffer, make_her_replay_buffer, sample_stored, stored_reward
from torchrl_dicurl.data.trajectories import TrajectoryPool

__all__ = [
    "EpisodeFeedbackTracker",
    "GoalReplayBuffer",
    "TrajectoryPool",
    "make_her_replay_buffer",
    "sample_stored",
    "stored_reward",
    "trajectory_energy",
]
