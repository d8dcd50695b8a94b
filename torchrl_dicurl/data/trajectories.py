"""A pool of the most recent complete trajectories, fed from collector batches.

DiCuRL's teacher conditions the diffusion model on the states of the last 700
trajectories (one candidate per trajectory in Eq. 12), the s_T strategy on their final
states, and HGG matches their achieved goals. The replay buffer holds the same data, but
not grouped by episode; this pool keeps the grouping as episodes finish, so a curriculum
refresh needs no search through storage.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key


class TrajectoryPool:
    """Keeps the states (and any other keys) of the last ``capacity`` finished episodes.

    Feed it every collected batch (``[T]`` for one env or ``[n_envs, T]`` for a batched
    env, time last) with :meth:`extend`; episodes that span batches are stitched together.

    Args:
        capacity: number of finished episodes kept (authors: 700).
        state_key: key of the state the diffusion model is conditioned on; the default key
            of :meth:`padded_states` and :meth:`final_states`.
        extra_keys: further keys kept per episode, read with ``padded_states(key)`` (HGG's
            achieved goals beside the observations).
        done_key: key of the end-of-episode flag.
        min_displacement: keep only episodes whose ``displacement_key`` moved by more than
            this between their first and last step (HGG's and the authors' Fetch code: an
            object that was not touched, 0.01 m, teaches the curriculum nothing). Every
            finished episode still counts in ``episodes_finished``. Defaults to 0: keep all.
        displacement_key: the key whose motion ``min_displacement`` and ``min_state_std``
            measure (the achieved goal: the agent's or the object's position).
        min_state_std: keep only episodes along which ``displacement_key`` varies, by its
            standard deviation over the episode's steps, by more than this in at least one
            coordinate (the authors' maze code keeps trajectories "whose states vary by std >
            3"; which statistic they take is our reading). Defaults to 0: keep all.
        repeat_to_capacity: while fewer than ``capacity`` episodes are pooled,
            :meth:`padded_states` repeats them, in order, up to ``capacity`` (HGG's
            ``pad()``, also in the authors' Fetch code): a matching of ``K`` tasks then
            matches every task, several to one trajectory if need be, instead of only as
            many tasks as there are episodes. Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> pool = TrajectoryPool(capacity=2)
        >>> done = torch.tensor([False, True, False, True]).unsqueeze(-1)
        >>> batch = TensorDict(
        ...     {"observation": torch.arange(4.0).unsqueeze(-1), "next": {"done": done}},
        ...     batch_size=[4],
        ... )
        >>> pool.extend(batch)
        >>> pool.padded_states().shape
        torch.Size([2, 2, 1])
        >>> pool.final_states().squeeze(-1)
        tensor([1., 3.])
    """

    def __init__(
        self,
        capacity: int = 700,
        *,
        state_key: NestedKey = "observation",
        extra_keys: tuple[NestedKey, ...] = (),
        done_key: NestedKey = ("next", "done"),
        min_displacement: float = 0.0,
        displacement_key: NestedKey = "achieved_goal",
        repeat_to_capacity: bool = False,
        min_state_std: float = 0.0,
    ) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        for name, value in (("min_displacement", min_displacement), ("min_state_std", min_state_std)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        self.capacity = capacity
        self.state_key = state_key
        spread_keys = (displacement_key,) if min_state_std else ()
        self.keys = tuple(dict.fromkeys((state_key, *extra_keys, *spread_keys)))
        self.done_key = done_key
        self.min_displacement = min_displacement
        self.min_state_std = min_state_std
        self.displacement_key = displacement_key
        self.repeat_to_capacity = repeat_to_capacity
        # one dict per pooled episode: key -> (T, *shape)
        self.episodes: deque[dict[NestedKey, torch.Tensor]] = deque(maxlen=capacity)
        self.episodes_finished = 0
        self._open: dict[int, list[dict[NestedKey, torch.Tensor]]] = {}
        self._open_start: dict[int, torch.Tensor] = {}  # where each open episode's displacement_key began

    def __len__(self) -> int:
        return len(self.episodes)

    def extend(self, batch: TensorDictBase) -> None:
        """Adds the states of a collected batch and closes the episodes that ended in it."""
        keys = [*self.keys, self.done_key]
        position_keys = (self.displacement_key, unravel_key(("next", self.displacement_key)))
        if self.min_displacement:
            keys += position_keys
        for key in keys:
            if key not in batch.keys(include_nested=True):
                raise KeyError(f"TrajectoryPool needs {key!r} in the collected batch")
        if batch.ndim == 1:
            batch = batch.unsqueeze(0)
        states = {key: batch.get(key).detach().cpu() for key in self.keys}
        done = batch.get(self.done_key).reshape(*batch.batch_size).cpu()
        moved = None
        if self.min_displacement:
            moved = tuple(batch.get(key).cpu() for key in position_keys)
        for env_index in range(batch.batch_size[0]):
            positions = None if moved is None else (moved[0][env_index], moved[1][env_index])
            self._extend_env(env_index, {k: v[env_index] for k, v in states.items()}, done[env_index], positions)

    def _extend_env(
        self, env_index: int, states: dict[NestedKey, torch.Tensor], done: torch.Tensor,
        positions: tuple[torch.Tensor, torch.Tensor] | None,
    ) -> None:
        start = 0
        for end in (done.nonzero().flatten() + 1).tolist():
            pieces = self._open.pop(env_index, []) + [_slice(states, start, end)]
            first = self._open_start.pop(env_index, None)
            episode = {key: torch.cat([p[key] for p in pieces]) for key in self.keys}
            moved = positions is None or self._moved(positions[0][start] if first is None else first,
                                                     positions[1][end - 1])
            if moved and self._varied(episode):
                self.episodes.append(episode)
            self.episodes_finished += 1
            start = end
        if start < len(done):
            self._open.setdefault(env_index, []).append(_slice(states, start, len(done)))
            if positions is not None:
                self._open_start.setdefault(env_index, positions[0][start])

    def _moved(self, first: torch.Tensor, last: torch.Tensor) -> bool:
        return bool((last - first).norm() > self.min_displacement)

    def _varied(self, episode: dict[NestedKey, torch.Tensor]) -> bool:
        if not self.min_state_std:
            return True
        path = episode[self.displacement_key].float()
        return len(path) > 1 and bool((path.std(dim=0) > self.min_state_std).any())

    def padded_states(self, key: NestedKey | None = None) -> torch.Tensor:
        """States (``key``: another kept key) of the pooled episodes as ``(M, T_max, dim)``.

        Shorter episodes (those that ended on success) are padded by repeating their
        last state, which keeps every candidate the same size for Eq. 12. With
        ``repeat_to_capacity`` the episodes themselves are repeated up to ``M = capacity``.
        """
        if not self.episodes:
            raise RuntimeError("TrajectoryPool is empty: no episode has finished yet")
        episodes = [ep[self._key(key)] for ep in self.episodes]
        horizon = max(len(ep) for ep in episodes)
        padded = torch.stack([
            torch.cat([ep, ep[-1:].expand(horizon - len(ep), *ep.shape[1:])])
            for ep in episodes
        ])
        if self.repeat_to_capacity:
            padded = padded[torch.arange(self.capacity) % len(padded)]
        return padded

    def final_states(self, last: int | None = None, key: NestedKey | None = None) -> torch.Tensor:
        """The last stored states of the pooled (or the ``last`` few) episodes, ``(M, state_dim)``.

        That is the state before each episode's last action (``s_T`` after it is in
        :meth:`final_steps`); the ``s_T`` strategy of Supp. B reads this one.
        """
        if not self.episodes:
            raise RuntimeError("TrajectoryPool is empty: no episode has finished yet")
        episodes = list(self.episodes)[-last:] if last else self.episodes
        return torch.stack([ep[self._key(key)][-1] for ep in episodes])

    def final_steps(self, keys: Sequence[NestedKey], last: int | None = None) -> TensorDict:
        """Where each pooled (or the ``last`` few) episodes ended, ``[M]``.

        For each of ``keys``, its ``("next", key)`` at the episode's last step (the state ``s_T``
        after the last action, its achieved goal, its goal), stored under ``key``. The pool must
        keep those ``("next", key)``.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> pool = TrajectoryPool(capacity=2, extra_keys=(("next", "achieved_goal"),))
            >>> batch = TensorDict({"observation": torch.zeros(4, 1),
            ...                     "next": {"achieved_goal": -torch.arange(4.0).unsqueeze(-1),
            ...                              "done": torch.tensor([[False], [True], [False], [True]])}}, [4])
            >>> pool.extend(batch)
            >>> pool.final_steps(["achieved_goal"])["achieved_goal"].squeeze(-1)
            tensor([-1., -3.])
        """
        steps = {key: self.final_states(last, unravel_key(("next", key))) for key in keys}
        return TensorDict(steps, batch_size=[len(next(iter(steps.values())))])

    def _key(self, key: NestedKey | None) -> NestedKey:
        key = self.state_key if key is None else key
        if key not in self.keys:
            raise KeyError(f"TrajectoryPool keeps {self.keys}, not {key!r}; pass it in extra_keys")
        return key

    def drop_open_episodes(self) -> None:
        """Forgets the episodes still running (a resumed run's collector starts new ones)."""
        self._open.clear()
        self._open_start.clear()

    def state_dict(self) -> dict[str, Any]:
        return {
            "episodes": list(self.episodes),
            "episodes_finished": self.episodes_finished,
            "open": {env: {key: torch.cat([p[key] for p in pieces]) for key in self.keys}
                     for env, pieces in self._open.items()},
            "open_start": dict(self._open_start),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`'s episodes; they must hold every key this pool keeps.

        Raises:
            KeyError: the saved episodes lack a key this pool keeps (the run's settings changed).
        """
        saved = [*state_dict["episodes"], *state_dict["open"].values()]
        missing = {key for episode in saved for key in self.keys if key not in episode}
        if missing:
            raise KeyError(f"the saved trajectory pool lacks {sorted(map(str, missing))}, which this pool keeps: "
                           "the run's settings changed since it was saved (e.g. curriculum.diffusion_data); "
                           "resume it with its own settings")
        self.episodes = deque(state_dict["episodes"], maxlen=self.capacity)
        self.episodes_finished = int(state_dict["episodes_finished"])
        self._open = {int(env): [pieces] for env, pieces in state_dict["open"].items()}
        self._open_start = {int(k): v for k, v in state_dict.get("open_start", {}).items()}


def _slice(states: dict[NestedKey, torch.Tensor], start: int, end: int) -> dict[NestedKey, torch.Tensor]:
    return {key: value[start:end] for key, value in states.items()}
