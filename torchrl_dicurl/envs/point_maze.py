"""The paper's point mazes as gymnasium goal environments on the ``mujoco`` bindings.

Dynamics (mujoco_maze's point, as used by DiCuRL, paper Supp. C):

* state ``[x, y, theta, vx, vy, omega]``; action ``[forward, turn]`` with
  ``forward in [-1, 1]``, ``turn in [-0.25, 0.25]`` (actions are clipped);
* one env step: ``theta <- wrap(theta + turn)``, then ``x += cos(theta) * forward``,
  ``y += sin(theta) * forward``; the sim advances by one timestep of 0.02;
* walls block: the point (radius 0.4) never ends a step closer than 0.4 to a wall cell.

Two choices the paper leaves open, made here:

* **Collisions** are resolved against the grid in numpy, one axis at a time: first
  the ``x`` part of the move, then the ``y`` part. A leg that would end too close to
  a wall is shortened by bisection to the longest free fraction. Each leg is shorter
  than a wall cell, so the whole swept path (not only its end) stays in free space,
  and the point slides along walls instead of sticking to them. Turning is never
  blocked (the point is a disc).
* **Velocities** in the observation are the displacement of the last step, in maze
  units per env step (``vx = dx``, ``vy = dy``, ``omega = turn``), so they share the
  scale of the action (``|v| <= 1``, ``|omega| <= 0.25``) and need no normalisation
  before a network reads them. ``data.qvel`` holds the same motion in SI units
  (divided by the 0.02 timestep). After reset they are the N(0, 0.1) reset noise. The
  old mujoco-py env let the simulator carry its own (reset-noise) velocities, which
  say nothing about the motion; the displacement velocities do.

MuJoCo holds the state and renders it: each step writes ``qpos``/``qvel``, advances
``data.time`` by one timestep and calls ``mj_forward`` (no ``mj_step``: the point is
moved kinematically, so integrating would only add drift).
"""
from __future__ import annotations

import logging
import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium_robotics.core import GoalEnv

from torchrl_dicurl.envs.layouts import AGENT_RADIUS, MazeSpec, get_maze
from torchrl_dicurl.envs.mjcf import TIMESTEP, maze_to_mjcf
from torchrl_dicurl.envs.sim_state import get_sim_state, set_sim_state

__all__ = ["PointMazeEnv", "SUCCESS_DISTANCE"]

logger = logging.getLogger(__name__)

#: Distance to the desired goal that counts as success.
SUCCESS_DISTANCE = 0.5
FORWARD_LIMIT = 1.0
TURN_LIMIT = 0.25
RESET_POSITION_NOISE = 0.1
RESET_VELOCITY_NOISE = 0.1
# bisection steps when a move is blocked: 2**-12 of a <= 1 long leg is plenty
_BISECTION_STEPS = 12
_RESET_NOISE_TRIES = 100


def _wrap_angle(theta: float) -> float:
    return (theta + math.pi) % (2 * math.pi) - math.pi


def _distance(achieved_goal: Any, desired_goal: Any) -> np.ndarray:
    # sqrt(dx*dx + dy*dy), the same float operations as the step's scalar path
    delta = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal, dtype=np.float64)
    return np.sqrt((delta * delta).sum(axis=-1))


class PointMazeEnv(GoalEnv):
    """A point agent in one of the paper's mazes (``PointUMaze``, ``PointNMaze``, ``PointSpiralMaze``).

    Observations are a dict: ``observation`` (6,) ``[x, y, theta, vx, vy, omega]``,
    ``achieved_goal`` (2,) ``(x, y)`` and ``desired_goal`` (2,), all float64.
    ``info["is_success"]`` is ``distance(achieved, desired) <= 0.5``. The time limit
    (the maze's horizon) comes from ``gym.make``; construct through the registered
    ids (``gym.make("PointUMaze-v0")``) to get it.

    Args:
        maze (str or MazeSpec, optional): the maze, by name or id. Defaults to
            ``"PointUMaze"``.

    Keyword Args:
        reward_type (str, optional): ``"sparse"`` (0 on success, -1 otherwise) or
            ``"dense"`` (minus the distance). Defaults to ``"sparse"``.
        terminate_on_success (bool, optional): end the episode when the goal is
            reached, as the authors ran it. Defaults to ``True``.
        desired_goal_noise (float, optional): half-width of the uniform noise added to
            the nominal goal each episode (the paper's desired-goal distribution).
            Defaults to ``0.0`` (the fixed goal of the authors' evaluation).
        random_start (bool, optional): start each episode (without a ``"start"`` reset
            option) at a uniform feasible point with a uniform heading, the random-start
            SAC baseline of the paper's Fig. 5. Defaults to ``False`` (start at the origin).
        allow_infeasible_goals (bool, optional): accept reset-option goals that lie in
            a wall (goals outside the extents are still refused); curriculum goals
            clipped to the extents may. Defaults to ``False``.
        render_mode (str, optional): ``"rgb_array"`` or ``None``.
        width (int, optional): rendered image width. Defaults to 480.
        height (int, optional): rendered image height. Defaults to 480.

    Reset options:
        ``options={"goal": array (2,), "start": array (2,) or (3,) [x, y, theta]}``
        set this episode's desired goal and start (start noise is still added).

    Examples:
        >>> import gymnasium as gym
        >>> import torchrl_dicurl.envs  # registers the ids
        >>> env = gym.make("PointUMaze-v0")
        >>> obs, info = env.reset(seed=0, options={"goal": [8.0, 0.0]})
        >>> obs["desired_goal"]
        array([8., 0.])
        >>> obs, reward, terminated, truncated, info = env.step([1.0, 0.0])
        >>> float(reward), bool(info["is_success"])
        (-1.0, False)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / TIMESTEP))}
    distance_threshold = SUCCESS_DISTANCE  # the success radius, named as gymnasium-robotics' GoalEnvs name it

    def __init__(
        self,
        maze: str | MazeSpec = "PointUMaze",
        *,
        reward_type: str = "sparse",
        terminate_on_success: bool = True,
        desired_goal_noise: float = 0.0,
        random_start: bool = False,
        allow_infeasible_goals: bool = False,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        if reward_type not in ("sparse", "dense"):
            raise ValueError(f"reward_type must be 'sparse' or 'dense', got {reward_type!r}")
        if desired_goal_noise < 0:
            raise ValueError(f"desired_goal_noise must be >= 0, got {desired_goal_noise}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.maze = get_maze(maze)
        self.reward_type = reward_type
        self.terminate_on_success = terminate_on_success
        self.desired_goal_noise = float(desired_goal_noise)
        self.random_start = random_start
        self.allow_infeasible_goals = allow_infeasible_goals
        self.render_mode = render_mode
        self.width, self.height = width, height

        self.model = mujoco.MjModel.from_xml_string(maze_to_mjcf(self.maze))
        self.data = mujoco.MjData(self.model)
        self._goal_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "goal")
        self._renderer: mujoco.Renderer | None = None
        self._goal = np.array(self.maze.goal, dtype=np.float64)

        goal_box = spaces.Box(self.goal_low, self.goal_high, dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                "observation": spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64),
                "achieved_goal": goal_box,
                "desired_goal": goal_box,
            }
        )
        self.action_space = spaces.Box(
            np.array([-FORWARD_LIMIT, -TURN_LIMIT], dtype=np.float32),
            np.array([FORWARD_LIMIT, TURN_LIMIT], dtype=np.float32),
            dtype=np.float32,
        )

    # ------------------------------------------------------------ geometry
    @property
    def goal_low(self) -> np.ndarray:
        """Lower corner of the maze extents (goal space)."""
        return self.maze.goal_low.copy()

    @property
    def goal_high(self) -> np.ndarray:
        """Upper corner of the maze extents (goal space)."""
        return self.maze.goal_high.copy()

    @property
    def goal(self) -> np.ndarray:
        """This episode's desired goal."""
        return self._goal.copy()

    def is_feasible(self, points: np.ndarray | list) -> np.ndarray:
        """Boolean array: can the agent (radius 0.4) stand at each ``(..., 2)`` point.

        Examples:
            >>> env = PointMazeEnv("PointUMaze")
            >>> env.is_feasible([[0.0, 0.0], [0.0, 4.0], [0.0, 1.7]])
            array([ True, False, False])
        """
        return self.maze.is_feasible(points, AGENT_RADIUS)

    def sample_desired_goals(self, n: int) -> np.ndarray:
        """Draw ``n`` goals from the desired-goal distribution (nominal + U(-noise, noise)).

        Goals are clipped to the maze extents. Uses the env's ``np_random``.

        Examples:
            >>> env = PointMazeEnv("PointUMaze", desired_goal_noise=0.5)
            >>> _ = env.reset(seed=0)
            >>> env.sample_desired_goals(3).shape
            (3, 2)
        """
        noise = self.np_random.uniform(-self.desired_goal_noise, self.desired_goal_noise, size=(n, 2))
        return np.clip(np.asarray(self.maze.goal) + noise, self.goal_low, self.goal_high)

    def sample_feasible_points(self, n: int) -> np.ndarray:
        """Draw ``n`` points uniformly over the free space (radius 0.4 respected).

        Rejection sampling in the extents; for the random-start baseline.

        Examples:
            >>> env = PointMazeEnv("PointSpiralMaze")
            >>> _ = env.reset(seed=0)
            >>> bool(env.is_feasible(env.sample_feasible_points(5)).all())
            True
        """
        chunks, found = [], 0
        while found < n:
            candidates = self.np_random.uniform(self.goal_low, self.goal_high, size=(max(2 * n, 16), 2))
            candidates = candidates[self.is_feasible(candidates)]
            chunks.append(candidates)
            found += len(candidates)
        return np.concatenate(chunks)[:n]

    # -------------------------------------------------------------- reward
    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """Vectorised reward: sparse 0 / -1 (success / not), or dense ``-distance``.

        Args:
            achieved_goal (np.ndarray): ``(..., 2)``.
            desired_goal (np.ndarray): ``(..., 2)``.
            info: unused (gymnasium-robotics' signature).

        Returns:
            float64 array of shape ``(...)``.

        Examples:
            >>> env = PointMazeEnv("PointUMaze")
            >>> env.compute_reward(np.array([[0, 8.0], [0, 0]]), np.array([[0, 8.2], [0, 8]]), None)
            array([ 0., -1.])
        """
        distance = _distance(achieved_goal, desired_goal)
        if self.reward_type == "dense":
            return -distance
        return np.where(distance > SUCCESS_DISTANCE, -1.0, 0.0)

    def compute_terminated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """Vectorised termination: success, when ``terminate_on_success`` is set."""
        return (_distance(achieved_goal, desired_goal) <= SUCCESS_DISTANCE) & self.terminate_on_success

    def compute_truncated(self, achieved_goal: np.ndarray, desired_goal: np.ndarray, info: Any = None) -> np.ndarray:
        """Never truncates by itself: the horizon is ``gym.make``'s ``TimeLimit``."""
        return np.zeros(np.shape(achieved_goal)[:-1], dtype=bool)

    # ----------------------------------------------------------- reset/step
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``options`` may hold ``"goal"`` and ``"start"`` (see class doc)."""
        super().reset(seed=seed)
        options = options or {}
        unknown = set(options) - {"goal", "start"}
        if unknown:
            raise ValueError(f"Unknown reset options {sorted(unknown)}; accepted: 'goal', 'start'")
        if options.get("goal") is not None:
            self._goal = self._validate_goal(options["goal"])
        else:
            self._goal = self.sample_desired_goals(1)[0]
        start = self._validate_start(options.get("start"))
        qpos = self._noisy_start(start)
        qvel = self.np_random.normal(0.0, RESET_VELOCITY_NOISE, size=3)
        self.model.site_pos[self._goal_site, :2] = self._goal
        self.data.time = 0.0
        self._write_state(qpos, qvel)
        obs = self._observation()
        return obs, self._info(obs)

    def get_state(self) -> dict[str, np.ndarray]:
        """The episode's state (MuJoCo's and the goal), for a checkpoint taken mid-episode."""
        return get_sim_state(self.model, self.data, self._goal)

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Puts back a :meth:`get_state` (the next :meth:`step` goes on from it)."""
        self._goal = self._validate_goal(set_sim_state(self.model, self.data, state))
        self.model.site_pos[self._goal_site, :2] = self._goal

    def step(self, action: np.ndarray) -> tuple[dict, float, bool, bool, dict]:
        """Turn, then move forward along the new heading; walls block the move."""
        forward, turn = np.asarray(action, dtype=np.float64).reshape(2).tolist()
        if not (math.isfinite(forward) and math.isfinite(turn)):
            raise ValueError(f"action must be finite, got {action}")  # NaN would poison the state
        forward = min(max(forward, -FORWARD_LIMIT), FORWARD_LIMIT)
        turn = min(max(turn, -TURN_LIMIT), TURN_LIMIT)
        x, y, theta = self.data.qpos.tolist()
        theta = _wrap_angle(theta + turn)
        new_x, new_y = self._move(x, y, x + math.cos(theta) * forward, y + math.sin(theta) * forward)
        self.data.time += TIMESTEP
        self._write_state((new_x, new_y, theta), (new_x - x, new_y - y, turn))
        obs = self._observation()
        # scalar twin of compute_reward / compute_terminated (numpy is slow on 2 numbers)
        goal_x, goal_y = self._goal.tolist()
        dx, dy = new_x - goal_x, new_y - goal_y
        distance = math.sqrt(dx * dx + dy * dy)
        success = distance <= SUCCESS_DISTANCE
        if self.reward_type == "dense":
            reward = -distance
        else:
            reward = 0.0 if success else -1.0
        return obs, reward, bool(success and self.terminate_on_success), False, {"is_success": np.bool_(success)}

    def _move(self, x: float, y: float, target_x: float, target_y: float) -> tuple[float, float]:
        # x leg then y leg: each is shorter than a wall cell, so a free end means a
        # free leg, and the point slides along a wall it runs into
        x = self._free_leg(x, y, target_x, y)[0]
        return self._free_leg(x, y, x, target_y)

    def _free_leg(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float]:
        free = self.maze.point_is_free
        if free(x1, y1):
            return x1, y1
        lo, hi = 0.0, 1.0  # (x0, y0) is free by invariant, the far end is not
        for _ in range(_BISECTION_STEPS):
            mid = (lo + hi) / 2
            if free(x0 + mid * (x1 - x0), y0 + mid * (y1 - y0)):
                lo = mid
            else:
                hi = mid
        return x0 + lo * (x1 - x0), y0 + lo * (y1 - y0)

    def _noisy_start(self, start: np.ndarray) -> np.ndarray:
        # noise could push a start sampled next to a wall into it: resample, then give up
        for _ in range(_RESET_NOISE_TRIES):
            qpos = start + self.np_random.uniform(-RESET_POSITION_NOISE, RESET_POSITION_NOISE, size=3)
            if self.maze.point_is_free(qpos[0], qpos[1]):
                qpos[2] = _wrap_angle(qpos[2])
                return qpos
        logger.warning("start %s: no feasible noisy start found, using it without noise", start[:2])
        return np.array([start[0], start[1], _wrap_angle(start[2])])

    def _write_state(self, qpos: Any, step_velocity: Any) -> None:
        # step_velocity is per env step; MuJoCo keeps SI units
        self.data.qpos[:] = qpos
        self.data.qvel[:] = np.asarray(step_velocity) / TIMESTEP
        mujoco.mj_forward(self.model, self.data)

    def _observation(self) -> dict[str, np.ndarray]:
        position = self.data.qpos[:2].copy()
        return {
            "observation": np.concatenate([self.data.qpos, self.data.qvel * TIMESTEP]),
            "achieved_goal": position,
            "desired_goal": self._goal.copy(),
        }

    def _info(self, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        distance = _distance(obs["achieved_goal"], obs["desired_goal"])
        # a numpy bool (not a Python bool): TorchRL's info reader reads ``.dtype``
        return {"is_success": np.bool_(distance <= SUCCESS_DISTANCE)}

    # ------------------------------------------------------------ validation
    def _as_point(self, value: Any, what: str, sizes: tuple[int, ...]) -> np.ndarray:
        point = np.asarray(value, dtype=np.float64)
        if point.shape not in [(s,) for s in sizes]:
            expected = " or ".join(f"({s},)" for s in sizes)
            raise ValueError(f"{what} must have shape {expected}, got shape {point.shape}")
        if not np.all(np.isfinite(point)):
            raise ValueError(f"{what} must be finite, got {point}")
        if not self.maze.in_extents(point[:2]):
            raise ValueError(
                f"{what} {point[:2]} is outside the maze extents "
                f"[{self.goal_low.tolist()}, {self.goal_high.tolist()}]"
            )
        return point

    def _validate_goal(self, goal: Any) -> np.ndarray:
        goal = self._as_point(goal, "goal", (2,))
        # a goal is a point in goal space, so only the wall cells themselves are off limits
        if not self.allow_infeasible_goals and self.maze.in_wall(goal):
            raise ValueError(f"goal {goal} is inside a wall of {self.maze.name}")
        return goal

    def _validate_start(self, start: Any) -> np.ndarray:
        if start is None and self.random_start:
            heading = self.np_random.uniform(-np.pi, np.pi)
            return np.array([*self.sample_feasible_points(1)[0], heading])
        if start is None:
            return np.array([*self.maze.start, 0.0])
        start = self._as_point(start, "start", (2, 3))
        # a start holds the agent's body, so it must keep the 0.4 clearance
        if not self.is_feasible(start[:2]):
            raise ValueError(
                f"start {start[:2]} is inside a wall of {self.maze.name} "
                f"(or closer than the agent radius {AGENT_RADIUS} to one)"
            )
        return start if start.shape == (3,) else np.array([*start, 0.0])

    # ------------------------------------------------------------- rendering
    def render(self) -> np.ndarray | None:
        """Render the ``top`` camera offscreen (``render_mode="rgb_array"``).

        Needs an OpenGL backend: on a headless Linux machine set ``MUJOCO_GL=egl``
        (or ``osmesa``) *before* ``mujoco`` is first imported.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            except Exception as err:  # mujoco raises several types when no GL context exists
                raise RuntimeError(
                    "Offscreen rendering needs an OpenGL context and none could be created. "
                    "On a headless machine set MUJOCO_GL=egl (or osmesa) before importing mujoco."
                ) from err
        self._renderer.update_scene(self.data, camera="top")
        return self._renderer.render()

    def close(self) -> None:
        """Free the renderer (closing it explicitly avoids EGL errors at exit)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
