"""``CurriculumGoalTransform``: condition the training env on curriculum goals (Algorithm 2).

The env keeps sampling its own desired goal ``g_d``; at each reset this transform moves it
to ``task_goal`` and writes a curriculum goal ``g_c`` from a
:class:`~torchrl_dicurl.curriculum.GoalProposer` into ``desired_goal``, the key the policy
reads (Algorithm 2, lines 5-7). At each step it carries ``g_c`` into ``next`` and recomputes
reward, success and termination against it, so the replay buffer stores transitions
``(s_t, a_t, r_t, s_{t+1}, g_c)`` (line 9). Reward and success radius are the env's own
where a gymnasium goal env under the transform has them (``compute_reward``,
``distance_threshold``), so a task keeps its reward when its goals change.
"""
from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.libs.gym import GymWrapper

from torchrl_dicurl.transforms._keyed import KeyedTransform

if TYPE_CHECKING:  # the curriculum package imports this module's reward helpers
    from torchrl_dicurl.curriculum.contract import GoalProposer

logger = logging.getLogger(__name__)

RewardFn = Callable[[Tensor, Tensor], Tensor]


def goal_reached(achieved_goal: Tensor, goal: Tensor, threshold: float = 0.5) -> Tensor:
    """``(..., 1)`` bool: the achieved goal lies within ``threshold`` of the goal.

    Examples:
        >>> import torch
        >>> goal_reached(torch.tensor([[0.3, 0.0], [3.0, 0.0]]), torch.zeros(2, 2))
        tensor([[ True],
                [False]])
    """
    return (achieved_goal - goal).norm(dim=-1, keepdim=True) <= threshold


def sparse_goal_reward(achieved_goal: Tensor, desired_goal: Tensor, threshold: float = 0.5) -> Tensor:
    """The mazes' sparse reward ``-(||ag - g|| > threshold)``: 0 on success, -1 otherwise.

    Args:
        achieved_goal: ``(..., d)``.
        desired_goal: ``(..., d)``.
        threshold: success radius.

    Returns:
        float reward of shape ``(..., 1)``.

    Examples:
        >>> import torch
        >>> sparse_goal_reward(torch.tensor([[0.0, 0.0], [3.0, 0.0]]), torch.zeros(2, 2))
        tensor([[ 0.],
                [-1.]])
    """
    reached = goal_reached(achieved_goal, desired_goal, threshold)
    # where() rather than -(d > t) so that success reads 0., not -0.
    zeros = torch.zeros(reached.shape, dtype=achieved_goal.dtype, device=achieved_goal.device)
    return torch.where(reached, zeros, zeros - 1)


class CurriculumGoalTransform(KeyedTransform):
    """Replaces the env's desired goal with a curriculum goal (DiCuRL, Algorithm 2).

    **At reset**, for the envs being reset (the ``"_reset"`` mask of batched envs is
    honoured), the env's own desired goal is copied to ``task_goal`` and
    ``proposer.propose_with_ids(task_goal, achieved_goal)`` is written to ``desired_goal``
    and ``curriculum_goal_id`` (the pool slot or arm the goal came from, ``-1`` for none;
    carried through the episode, so a teacher's feedback can name the goal). Envs that are not being
    reset keep their curriculum goal; the proposer is only asked for goals of the envs
    being reset. ``is_success`` is recomputed against the new goal (``done`` stays
    ``False`` after a reset, as TorchRL requires).

    **At each step**, ``desired_goal`` (the curriculum goal) is carried from the root to
    ``next`` and ``task_goal`` is the env's own desired goal in ``next``. Against the
    curriculum goal the transform recomputes:

    * ``reward = reward_fn(next achieved_goal, curriculum goal)``, cast to the env's
      reward dtype and shape (by default the env's own reward, see below);
    * ``is_success = ||achieved_goal - curriculum goal|| <= distance_threshold``, always
      written (in the env's dtype and shape if the env has the key, else a bool
      ``(*batch, 1)`` entry that this transform adds to the observation spec);
    * termination, which the transform owns while enabled: ``terminated = is_success``
      if ``terminate_on_success`` else never, and ``done = terminated | truncated``.
      The env's own ``terminated`` (e.g. a maze ending on *its* goal) is overridden; envs
      that terminate for other reasons should not be used with this transform (or be
      built with their own goal termination off, e.g.
      ``make_env(..., terminate_on_success=False)``).

    **The env's own reward and success radius.** Unless given, both are read at first use
    from the gymnasium env under the transform (a :class:`~torchrl.envs.GymEnv` /
    :class:`~torchrl.envs.GymWrapper`, also under other transforms or inside a
    :class:`~torchrl.envs.SerialEnv`; the ``unwrapped`` env):

    * ``distance_threshold``: its ``distance_threshold`` attribute (gymnasium-robotics'
      Fetch: 0.05; this library's mazes: 0.5). Envs without one (gymnasium-robotics'
      Point/AntMaze hard-code 0.45; non-gymnasium envs; a ParallelEnv, whose envs live in
      other processes) raise a ``ValueError`` at the first reset: pass
      ``distance_threshold=``.
    * ``reward_fn``: its ``compute_reward(achieved_goal, goal, info)`` (numpy, batched over
      leading dims, as gymnasium-robotics' GoalEnvs have it), e.g. Fetch's
      ``-(d > 0.05)`` or PointMaze's ``1(d <= 0.45)``. Envs without one, and this
      library's sparse mazes (whose ``compute_reward`` is the same ``-(d > 0.5)``), get
      :func:`sparse_goal_reward` at ``distance_threshold`` computed in torch, with no
      numpy round trip; so does a ParallelEnv under the transform, with a warning.

    **Specs.** ``task_goal`` gets a copy of the env's ``desired_goal`` spec, and the
    ``desired_goal`` spec is kept: curriculum goals must lie inside it (the mazes' spec is
    the maze box), so give the proposer the same ``goal_low`` / ``goal_high``.
    ``check_env_specs`` catches goals outside it. Reward and done specs are unchanged.
    If the spec has no finite bounds and the proposer none either (a
    :class:`~torchrl_dicurl.curriculum.PoolGoalProposer` with ``goal_low=None``), curriculum
    goals are not clipped anywhere: the transform warns once.

    **Evaluation.** With :attr:`enabled` set to ``False`` (or inside
    ``with transform.disabled():``), ``desired_goal`` stays the env's own goal, reward,
    success and done are the env's, and ``task_goal`` is still written (equal to
    ``desired_goal``) so the specs do not change. A missing success key is then computed
    against the env's goal. Toggle between episodes: a reset applies the new mode.

    **Batched envs.** Works on top of a :class:`~torchrl.envs.SerialEnv` /
    :class:`~torchrl.envs.ParallelEnv` (one proposer call per reset, for the envs being
    reset) and inside each worker. ``desired_goal`` is registered in the state spec, so
    batched envs send the curriculum goal to their workers at each step. Inside
    :class:`~torchrl.envs.ParallelEnv` workers each process holds its own copy of the
    proposer: to let ``refresh`` (and changes of a pool teacher's ``noise_std``, a buffer
    written in place) in the main process reach them, call
    ``proposer.share_memory()`` and pass the proposer through ``create_env_kwargs`` as a
    *list* with one dict per worker (tensors in those arguments are shared with the
    workers; ParallelEnv deep-copies a single dict, and a proposer captured in a lambda
    is pickled by value, so both give workers a private copy that never refreshes). Pool
    picks and noise use each worker's global RNG: call ``ParallelEnv.set_seed`` (one seed
    per worker), otherwise freshly spawned workers share torch's default seed and draw
    the same goals.

    **Not a replay-buffer transform.** It needs its parent env (reset masks, specs):
    :meth:`forward` raises ``NotImplementedError``; :meth:`inv` passes data through
    unchanged (nothing to invert before ``env.step``).

    Args:
        proposer: the source of curriculum goals, e.g.
            :class:`~torchrl_dicurl.curriculum.DiffusionGoalProposer` (refreshed by a
            trainer hook) or :class:`~torchrl_dicurl.curriculum.PassThroughGoalProposer`.

    Keyword Args:
        desired_goal_key: the goal the policy reads. Defaults to ``"desired_goal"``.
        achieved_goal_key: the goal-space image of the state. Defaults to
            ``"achieved_goal"``.
        task_goal_key: where the env's own goal is kept. Defaults to ``"task_goal"``.
        reward_key: Defaults to ``"reward"``.
        success_key: Defaults to ``"is_success"``.
        distance_threshold: success radius; ``None`` (default): the env's own (see above).
        reward_fn: ``(achieved_goal, goal) -> reward (..., 1)``; ``None`` (default): the
            env's own ``compute_reward``, else the sparse
            ``-(||ag - g|| > distance_threshold)`` (see above).
        terminate_on_success: end the episode when the curriculum goal is reached (the
            authors' setting). Defaults to ``True``.

    Keys can also be changed with :meth:`set_keys` (including ``terminated``,
    ``truncated`` and ``done``), e.g. ``transform.set_keys(success="success")``.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_dicurl.curriculum import GoalProposer
        >>> from torchrl_dicurl.envs import make_env
        >>> class StartGoal(GoalProposer):  # a curriculum goal at the maze start
        ...     def propose(self, task_goal, achieved_goal=None):
        ...         return torch.zeros_like(task_goal)
        >>> transform = CurriculumGoalTransform(StartGoal())
        >>> env = make_env("PointUMaze", seed=0).append_transform(transform)
        >>> check_env_specs(env)
        >>> td = env.reset()
        >>> td["desired_goal"], td["task_goal"], td["curriculum_goal_id"]
        (tensor([0., 0.]), tensor([0., 8.]), tensor([-1]))
        >>> transform.distance_threshold  # the maze's own success radius
        0.5
        >>> td = env.step(td.set("action", torch.zeros(2)))  # stay at the start
        >>> td["next", "desired_goal"], td["next", "reward"], td["next", "terminated"]
        (tensor([0., 0.]), tensor([0.]), tensor([True]))
        >>> with transform.disabled():
        ...     env.reset()["desired_goal"]
        tensor([0., 8.])
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read and written by the transform.

        Attributes:
            desired_goal: the goal the policy reads (curriculum goal while enabled).
            achieved_goal: the goal-space image of the state.
            task_goal: the env's own desired goal.
            goal_id: where the curriculum goal came from (``-1``: nowhere in particular).
            reward, success, terminated, truncated, done: the entries recomputed.
        """

        desired_goal: NestedKey = "desired_goal"
        achieved_goal: NestedKey = "achieved_goal"
        task_goal: NestedKey = "task_goal"
        goal_id: NestedKey = "curriculum_goal_id"
        reward: NestedKey = "reward"
        success: NestedKey = "is_success"
        terminated: NestedKey = "terminated"
        truncated: NestedKey = "truncated"
        done: NestedKey = "done"

    def __init__(
        self,
        proposer: GoalProposer,
        *,
        desired_goal_key: NestedKey = "desired_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
        task_goal_key: NestedKey = "task_goal",
        reward_key: NestedKey = "reward",
        success_key: NestedKey = "is_success",
        distance_threshold: float | None = None,
        reward_fn: RewardFn | None = None,
        terminate_on_success: bool = True,
    ) -> None:
        super().__init__()
        self.proposer = proposer
        self.distance_threshold = distance_threshold
        self.reward_fn = reward_fn
        self.terminate_on_success = terminate_on_success
        self.enabled = True
        self._warned_unclipped = self._warned_reward = False
        self._env_task_cache: EnvGoalTask | None = None
        self.set_keys(
            desired_goal=desired_goal_key,
            achieved_goal=achieved_goal_key,
            task_goal=task_goal_key,
            reward=reward_key,
            success=success_key,
        )

    # ------------------------------------------------------------------ configuration
    def _keys_changed(self) -> None:
        self.in_keys = [self._keys.achieved_goal, self._keys.desired_goal]
        self.out_keys = [self._keys.desired_goal, self._keys.task_goal, self._keys.goal_id]

    @property
    def distance_threshold(self) -> float:
        """The success radius: the one given, else the env's own ``distance_threshold``.

        Raises:
            ValueError: none was given and the env has none.
        """
        if self._distance_threshold is not None:
            return self._distance_threshold
        task = self._env_task()
        if task.distance_threshold is None:
            raise ValueError(
                f"CurriculumGoalTransform needs a success radius and {task.name} has no "
                "`distance_threshold` attribute to read it from (gymnasium-robotics' mazes hard-code "
                "0.45; a ParallelEnv's envs are out of reach): pass "
                "CurriculumGoalTransform(..., distance_threshold=...)."
            )
        return task.distance_threshold

    @distance_threshold.setter
    def distance_threshold(self, value: float | None) -> None:
        if value is not None and not value >= 0:
            raise ValueError(f"distance_threshold must be >= 0 (or None: the env's own), got {value}.")
        self._distance_threshold = None if value is None else float(value)

    @property
    def reward_fn(self) -> RewardFn:
        """``(achieved_goal, goal) -> (..., 1)`` reward: the one given, else the env's own."""
        if self._reward_fn is not None:
            return self._reward_fn
        task = self._env_task()
        if task.reward_fn is not None:
            return task.reward_fn
        if task.out_of_reach and not self._warned_reward:
            self._warned_reward = True
            warnings.warn(
                f"CurriculumGoalTransform cannot read the reward of {task.name}'s envs (they live in its "
                "workers) and uses the sparse -(d > distance_threshold): pass reward_fn= for the envs' own, "
                "or put the transform inside the workers.",
                UserWarning,
                stacklevel=2,
            )
        threshold = self.distance_threshold
        return lambda achieved, goal: sparse_goal_reward(achieved, goal, threshold)

    @reward_fn.setter
    def reward_fn(self, value: RewardFn | None) -> None:
        if value is not None and not callable(value):
            raise TypeError(f"reward_fn must be callable (or None: the env's own), got {type(value).__name__}.")
        self._reward_fn = value

    def _env_task(self) -> EnvGoalTask:
        """What the env under the transform says about its goals, read once per parent."""
        if self._env_task_cache is None:
            self._env_task_cache = EnvGoalTask.from_env(self.parent)
        return self._env_task_cache

    def set_container(self, container: Any) -> None:
        self._env_task_cache = None  # a new parent may be another env
        super().set_container(container)

    def reset_parent(self) -> None:
        self._env_task_cache = None
        super().reset_parent()

    def __getstate__(self) -> dict[str, Any]:
        # the cache holds the gymnasium env's bound compute_reward: workers read their own env
        state = super().__getstate__()
        state["_env_task_cache"] = None
        return state

    @contextlib.contextmanager
    def disabled(self) -> Iterator[CurriculumGoalTransform]:
        """Context manager for evaluation on the env's own goals (restores the old mode).

        Examples:
            >>> from torchrl_dicurl.curriculum import PassThroughGoalProposer
            >>> t = CurriculumGoalTransform(PassThroughGoalProposer())
            >>> with t.disabled():
            ...     t.enabled
            False
            >>> t.enabled
            True
        """
        previous = self.enabled
        self.enabled = False
        try:
            yield self
        finally:
            self.enabled = previous

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        keys = self._keys
        env_goal = _require(tensordict_reset, keys.desired_goal, "reset")
        tensordict_reset.set(keys.task_goal, env_goal.clone())
        achieved = _require(tensordict_reset, keys.achieved_goal, "reset")
        goal, goal_id = env_goal, self._no_goal_ids(env_goal)
        if self.enabled:
            reset = self._reset_mask(tensordict, tensordict_reset.batch_size)
            goal, goal_id = self._propose(env_goal, achieved, reset, tensordict)
            tensordict_reset.set(keys.desired_goal, goal)
        tensordict_reset.set(keys.goal_id, goal_id)
        if self.enabled or keys.success not in tensordict_reset.keys(True, True):
            self._write_success(tensordict_reset, self._success(achieved, goal))
        return tensordict_reset

    @staticmethod
    def _no_goal_ids(env_goal: Tensor) -> Tensor:
        return torch.full((*env_goal.shape[:-1], 1), -1, dtype=torch.long, device=env_goal.device)

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._reset(tensordict, tensordict_reset)

    def _reset_mask(self, tensordict: TensorDictBase | None, batch_size: torch.Size) -> Tensor:
        """Which envs are being reset, shaped like the batch (all of them without a mask)."""
        reset_keys = self.parent.reset_keys if self.parent is not None else ["_reset"]
        if len(reset_keys) != 1:
            raise RuntimeError(
                f"CurriculumGoalTransform supports envs with a single reset key, got {reset_keys}."
            )
        reset = tensordict.get(reset_keys[0], None) if tensordict is not None else None
        if reset is None:
            return torch.ones(batch_size, dtype=torch.bool)
        # "_reset" is shaped like "done", (*batch, 1); reduce the trailing dims.
        return reset.reshape(*batch_size, -1).any(-1)

    def _propose(
        self, env_goal: Tensor, achieved: Tensor, reset: Tensor, tensordict: TensorDictBase | None
    ) -> tuple[Tensor, Tensor]:
        """Curriculum goals and ids for the reset envs; the others keep their current ones."""
        keys, goal_dim = self._keys, env_goal.shape[-1]
        current = tensordict.get(keys.desired_goal, None) if tensordict is not None else None
        current_id = tensordict.get(keys.goal_id, None) if tensordict is not None else None
        goal = (env_goal if current is None else current).reshape(-1, goal_dim).to(env_goal).clone()
        goal_id = (self._no_goal_ids(env_goal) if current_id is None else current_id).reshape(-1).clone()
        mask = reset.reshape(-1).to(env_goal.device)
        n_reset = int(mask.sum())
        if n_reset:
            task_goal, achieved_goal = env_goal.reshape(-1, goal_dim)[mask], achieved.reshape(-1, goal_dim)[mask]
            proposed, ids = self.proposer.propose_with_ids(task_goal, achieved_goal)
            _check_proposed(proposed, (n_reset, goal_dim), self.proposer)
            goal[mask] = proposed.to(goal)
            goal_id[mask] = ids.reshape(-1).to(goal_id)
        return goal.reshape(env_goal.shape), goal_id.reshape(*env_goal.shape[:-1], 1)

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        keys = self._keys
        env_goal = _require(next_tensordict, keys.desired_goal, "next")
        next_tensordict.set(keys.task_goal, env_goal.clone())
        goal_id = tensordict.get(keys.goal_id, None) if self.enabled else None
        next_tensordict.set(keys.goal_id, self._no_goal_ids(env_goal) if goal_id is None else goal_id.clone())
        if not self.enabled:
            if keys.success not in next_tensordict.keys(True, True):
                achieved = _require(next_tensordict, keys.achieved_goal, "next")
                self._write_success(next_tensordict, self._success(achieved, env_goal))
            return next_tensordict
        goal = _require(tensordict, keys.desired_goal, "root (step input)")
        if goal.shape != env_goal.shape:
            raise ValueError(
                f"curriculum goal {keys.desired_goal!r} has shape {tuple(goal.shape)}, "
                f"the env's goal has shape {tuple(env_goal.shape)}."
            )
        next_tensordict.set(keys.desired_goal, goal.clone())
        achieved = _require(next_tensordict, keys.achieved_goal, "next")
        self._write_reward(next_tensordict, achieved, goal)
        success = self._success(achieved, goal)
        self._write_success(next_tensordict, success)
        self._write_done(next_tensordict, success)
        return next_tensordict

    def _success(self, achieved: Tensor, goal: Tensor) -> Tensor:
        """``(*batch, 1)`` bool: achieved goal within ``distance_threshold`` of ``goal``."""
        return goal_reached(achieved, goal, self.distance_threshold)

    def _write_reward(self, next_tensordict: TensorDictBase, achieved: Tensor, goal: Tensor) -> None:
        env_reward = _require(next_tensordict, self._keys.reward, "next")
        reward = self.reward_fn(achieved, goal)
        if reward.numel() != env_reward.numel():
            raise ValueError(
                f"reward_fn returned shape {tuple(reward.shape)}, expected the env's reward "
                f"shape {tuple(env_reward.shape)}."
            )
        next_tensordict.set(self._keys.reward, reward.reshape(env_reward.shape).to(env_reward))

    def _write_success(self, tensordict: TensorDictBase, success: Tensor) -> None:
        existing = tensordict.get(self._keys.success, None)
        if existing is not None:
            success = success.reshape(existing.shape).to(existing.dtype)
        tensordict.set(self._keys.success, success)

    def _write_done(self, next_tensordict: TensorDictBase, success: Tensor) -> None:
        keys = self._keys
        env_terminated = _require(next_tensordict, keys.terminated, "next")
        terminated = success if self.terminate_on_success else torch.zeros_like(success)
        terminated = terminated.reshape(env_terminated.shape)
        next_tensordict.set(keys.terminated, terminated)
        truncated = next_tensordict.get(keys.truncated, None)
        done = terminated if truncated is None else terminated | truncated.reshape(terminated.shape)
        next_tensordict.set(keys.done, done.clone())

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Adds ``task_goal`` (a copy of the desired-goal spec), the goal id and, if absent, ``is_success``."""
        keys = self._keys
        goal_spec = _require_spec(observation_spec, keys.desired_goal)
        _require_spec(observation_spec, keys.achieved_goal)
        self._warn_if_unclipped(goal_spec)
        observation_spec[keys.task_goal] = goal_spec.clone()
        observation_spec[keys.goal_id] = _goal_id_spec(observation_spec.shape, goal_spec.device)
        if keys.success not in observation_spec.keys(True, True):
            observation_spec[keys.success] = Categorical(
                2,
                shape=(*observation_spec.shape, 1),
                dtype=torch.bool,
                device=goal_spec.device,
            )
        return observation_spec

    def _warn_if_unclipped(self, goal_spec: TensorSpec) -> None:
        """Warns once if neither the goal spec nor the proposer bounds the curriculum goals."""
        proposer_unbounded = hasattr(self.proposer, "goal_low") and self.proposer.goal_low is None
        if self._warned_unclipped or not proposer_unbounded or finite_goal_bounds(goal_spec) is not None:
            return
        self._warned_unclipped = True
        warnings.warn(
            f"the env's {self._keys.desired_goal!r} spec has no finite bounds and "
            f"{type(self.proposer).__name__} has no goal_low / goal_high: curriculum goals are left "
            "unclipped. Give the proposer the goal space's bounds.",
            UserWarning,
            stacklevel=2,
        )

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        """Registers ``desired_goal`` and its id as state, so batched envs pass them to each step."""
        goal_spec = _require_spec(self.parent.full_observation_spec, self._keys.desired_goal)
        id_spec = _goal_id_spec(input_spec.shape, goal_spec.device)
        return add_state_specs(input_spec, {self._keys.desired_goal: goal_spec, self._keys.goal_id: id_spec})

    # ------------------------------------------------------------------ offline use
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Not available: the transform needs its env (reset masks, specs)."""
        raise NotImplementedError(
            f"{type(self).__name__} only works inside an env (TransformedEnv); it cannot "
            "transform replay-buffer samples. Relabel stored goals with HER instead."
        )

    def extra_repr(self) -> str:
        return (
            f"proposer={type(self.proposer).__name__}, enabled={self.enabled}, "
            f"distance_threshold={self._distance_threshold if self._distance_threshold is not None else 'env'}, "
            f"terminate_on_success={self.terminate_on_success}"
        )


@dataclass
class EnvGoalTask:
    """What a goal env says about its task: its success radius and reward, where it has them.

    Read from the gymnasium env under a TorchRL env (through transforms and
    :class:`~torchrl.envs.SerialEnv`; see :func:`find_gym_env`).

    Attributes:
        name: the env, for messages (the gymnasium id, else the class).
        distance_threshold: its ``distance_threshold`` attribute, or ``None``.
        reward_fn: its ``compute_reward`` on tensors, or ``None`` where the torch
            :func:`sparse_goal_reward` gives the same numbers (this library's sparse mazes)
            or the env has no ``compute_reward``.
        out_of_reach: the envs are a :class:`~torchrl.envs.ParallelEnv`'s, in other
            processes: whatever they have, it cannot be read.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> task = EnvGoalTask.from_env(make_env("PointUMaze"))
        >>> task.distance_threshold, task.reward_fn
        (0.5, None)
    """

    name: str
    distance_threshold: float | None = None
    reward_fn: RewardFn | None = None
    out_of_reach: bool = False

    @classmethod
    def from_env(cls, env: EnvBase | None) -> EnvGoalTask:
        if env is None:
            return cls("no env (the transform is in none)")
        gym_env = find_gym_env(env)
        if gym_env is None:
            base = env.base_env if isinstance(env, TransformedEnv) else env
            return cls(f"the {type(base).__name__} (no gymnasium env found under the transform)",
                       out_of_reach=isinstance(base, ParallelEnv))
        spec_id = getattr(getattr(gym_env, "spec", None), "id", None)
        name = f"{spec_id or type(gym_env).__name__} ({type(gym_env).__module__}.{type(gym_env).__qualname__})"
        threshold = getattr(gym_env, "distance_threshold", None)
        compute_reward = getattr(gym_env, "compute_reward", None)
        if compute_reward is None or _is_sparse_maze(gym_env):
            reward_fn = None
        else:
            reward_fn = _tensor_reward(compute_reward)
        return cls(name, None if threshold is None else float(threshold), reward_fn)


def find_gym_env(env: EnvBase | None) -> Any | None:
    """The unwrapped gymnasium env under a TorchRL env, or ``None``.

    Looks through :class:`~torchrl.envs.TransformedEnv` and into the first env of a
    :class:`~torchrl.envs.SerialEnv` (starting it if need be); a
    :class:`~torchrl.envs.ParallelEnv`'s envs live in other processes, so none is found there.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> type(find_gym_env(make_env("PointUMaze"))).__name__
        'PointMazeEnv'
    """
    while env is not None:
        if isinstance(env, TransformedEnv):
            env = env.base_env
        elif isinstance(env, GymWrapper):
            return env._env.unwrapped
        elif isinstance(env, SerialEnv):
            if env.is_closed:
                env.start()  # builds its envs, as its first reset would
            # read __dict__: SerialEnv forwards unknown attributes to its envs
            envs = env.__dict__.get("_envs")
            env = envs[0] if envs else None
        else:
            return None
    return None


def _is_sparse_maze(gym_env: Any) -> bool:
    from torchrl_dicurl.envs.point_maze import PointMazeEnv  # the envs package imports mujoco

    return isinstance(gym_env, PointMazeEnv) and gym_env.reward_type == "sparse"


def _tensor_reward(compute_reward: Callable[..., Any]) -> RewardFn:
    """A gymnasium-robotics ``compute_reward(ag, g, info)`` on tensors, ``(..., 1)``."""

    def reward(achieved_goal: Tensor, goal: Tensor) -> Tensor:
        value = compute_reward(achieved_goal.detach().cpu().numpy(), goal.detach().cpu().numpy(), {})
        return torch.as_tensor(np.asarray(value), device=achieved_goal.device).reshape(*achieved_goal.shape[:-1], 1)

    return reward


def finite_goal_bounds(spec: TensorSpec) -> tuple[Tensor, Tensor] | None:
    """``(low, high)`` of a bounded spec whose bounds are all finite, else ``None``.

    Examples:
        >>> from torchrl.data import Bounded, Unbounded
        >>> finite_goal_bounds(Bounded(low=-2.0, high=10.0, shape=(2,)))
        (tensor([-2., -2.]), tensor([10., 10.]))
        >>> finite_goal_bounds(Unbounded(shape=(2,))) is None
        True
    """
    if not isinstance(spec, Bounded):
        return None
    low, high = spec.space.low, spec.space.high
    if not (torch.isfinite(low).all() and torch.isfinite(high).all()):
        return None
    return low.clone(), high.clone()


def add_state_specs(input_spec: Composite, specs: dict[NestedKey, TensorSpec]) -> Composite:
    """Adds copies of ``specs`` to the env's state spec (created if absent).

    Entries of the state spec are sent with each step, so observations a transform reads
    back at the next step reach the workers of batched envs.
    """
    state_spec = input_spec.get("full_state_spec", None)
    if state_spec is None:
        state_spec = Composite(shape=input_spec.shape, device=input_spec.device)
    for key, spec in specs.items():
        state_spec[key] = spec.clone()
    input_spec["full_state_spec"] = state_spec
    return input_spec


def _goal_id_spec(batch_shape: torch.Size, device: torch.device | None) -> Unbounded:
    return Unbounded(shape=(*batch_shape, 1), dtype=torch.long, device=device)


def _require(tensordict: TensorDictBase, key: NestedKey, where: str) -> Tensor:
    value = tensordict.get(key, None)
    if value is None:
        raise ValueError(
            f"CurriculumGoalTransform needs {key!r} in the {where} tensordict; found keys "
            f"{sorted(map(str, tensordict.keys(True, True)))}."
        )
    return value


def _require_spec(spec: Composite, key: NestedKey) -> TensorSpec:
    if key not in spec.keys(True, True):
        raise ValueError(
            f"CurriculumGoalTransform needs {key!r} in the env's observation spec; found "
            f"{sorted(map(str, spec.keys(True, True)))}."
        )
    return spec[key]


def _check_proposed(proposed: Tensor, expected: tuple[int, int], proposer: GoalProposer) -> None:
    name = type(proposer).__name__
    if tuple(proposed.shape) != expected:
        raise ValueError(
            f"{name}.propose returned shape {tuple(proposed.shape)}, expected {expected} "
            "(one goal per env being reset)."
        )
    if not torch.isfinite(proposed).all():
        raise ValueError(f"{name}.propose returned non-finite goals (NaN or inf).")
