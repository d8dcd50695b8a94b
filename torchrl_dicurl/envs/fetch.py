"""FetchPush and FetchPickAndPlace with the paper's harder goal area (Supp. E, Fig. 16c-d).

Subclasses of gymnasium-robotics 1.4.2's ``-v4`` Fetch envs (the ``mujoco`` bindings) that
only change where the object starts and where the desired goal is drawn:

* **object**: on the near table edge, ``y = gripper_y - 0.15`` and
  ``x = gripper_x + U(-0.15, 0.15)`` (a line segment; Fig. 16's yellow area);
* **desired goal**: uniform in a 0.2 x 0.2 m square centred on ``(1.3, 1.0)`` at the far
  edge of the table, on the table surface (Fig. 16's blue area); PickAndPlace lifts it by
  ``U(0, 0.45)`` half of the time.

Everything else (25-D observation, 4-D action, sparse reward ``-(d > 0.05)``, 50-step
``TimeLimit``, no termination) is gymnasium-robotics'. As for the mazes, ``reset(options=
{"goal": g})`` sets the episode's desired goal and ``sample_desired_goals(n)`` draws from
the desired-goal distribution.

``goal_area="standard"`` gives back gymnasium-robotics' own areas (object and goal within
+-0.15 m of the gripper's start, the object at least 0.1 m from it) with the same setter and
samplers: the task HER is known to learn, to check a learner before the harder one.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv

from torchrl_dicurl.envs.registration import FETCH_GOAL_AREAS
from torchrl_dicurl.envs.sim_state import get_sim_state, set_sim_state

__all__ = [
    "FetchGoalAreaMixin",
    "FetchPickAndPlaceHardEnv",
    "FetchPushHardEnv",
    "GOAL_CENTRE",
    "GOAL_HALF_WIDTH",
    "LIFT_HEIGHT",
    "OBJECT_X_RANGE",
    "OBJECT_Y_OFFSET",
    "TABLE_XY_HIGH",
    "TABLE_XY_LOW",
]

#: Centre ``(x, y)`` of the desired-goal square (the far table edge).
GOAL_CENTRE = (1.3, 1.0)
#: Half-width of the desired-goal square (0.2 x 0.2 m).
GOAL_HALF_WIDTH = 0.1
#: PickAndPlace goals are lifted by ``U(0, LIFT_HEIGHT)`` half of the time.
LIFT_HEIGHT = 0.45
#: The object starts ``OBJECT_Y_OFFSET`` from the gripper in y (the near edge) ...
OBJECT_Y_OFFSET = -0.15
#: ... and within ``+-OBJECT_X_RANGE`` of it in x.
OBJECT_X_RANGE = 0.15
#: The table top (``table0`` in gymnasium-robotics' push.xml: centre (1.3, 0.75), half
#: sizes (0.25, 0.35)); goals must lie above it.
TABLE_XY_LOW = (1.05, 0.40)
TABLE_XY_HIGH = (1.55, 1.10)
#: How far below / above the resting object height a goal may lie on the table.
_Z_TOLERANCE = 0.025
#: gymnasium-robotics redraws a standard object start closer than this to the gripper (x, y).
_STANDARD_OBJECT_CLEARANCE = 0.1


class FetchGoalAreaMixin:
    """The harder goal area and the goal setter, on top of a gymnasium-robotics Fetch env.

    Mixed in before the gymnasium-robotics class, it overrides ``_sample_goal`` (goal
    square, lift), ``_reset_sim`` (object on the near edge), ``reset`` (the ``"goal"``
    option) and ``_is_success`` (a numpy bool, which TorchRL's info reader expects).
    With ``goal_area="standard"`` the goal and object are drawn from gymnasium-robotics'
    own areas instead.

    Attributes set at construction: ``goal_low`` / ``goal_high``, the box every goal must
    lie in (the table top in x, y; the table surface, or up to the lift height for
    PickAndPlace, in z), the same for both goal areas.
    """

    lift_goals: bool = False

    def __init__(self, goal_area: str = "hard", **kwargs: Any) -> None:
        if goal_area not in FETCH_GOAL_AREAS:
            raise ValueError(f"goal_area must be one of {FETCH_GOAL_AREAS}, got {goal_area!r}")
        self.goal_area = goal_area
        super().__init__(**kwargs)
        z = float(self.height_offset)
        z_high = z + (LIFT_HEIGHT if self.lift_goals else 0.0) + _Z_TOLERANCE
        self._goal_low = np.array([*TABLE_XY_LOW, z - _Z_TOLERANCE])
        self._goal_high = np.array([*TABLE_XY_HIGH, z_high])

    @property
    def goal_low(self) -> np.ndarray:
        """Lower corner of the goal box ``(x, y, z)``."""
        return self._goal_low.copy()

    @property
    def goal_high(self) -> np.ndarray:
        """Upper corner of the goal box ``(x, y, z)``."""
        return self._goal_high.copy()

    # ------------------------------------------------------------ sampling
    def sample_desired_goals(self, n: int) -> np.ndarray:
        """Draw ``n`` goals from the desired-goal distribution, ``(n, 3)``.

        Uniform in the 0.2 x 0.2 m square around :data:`GOAL_CENTRE` on the table
        surface (standard area: within ``+-target_range`` of the gripper's start); for
        PickAndPlace each goal is lifted by ``U(0, 0.45)`` with probability one half.
        """
        if self.goal_area == "hard":
            centre, half_width = np.asarray(GOAL_CENTRE), GOAL_HALF_WIDTH
        else:
            centre, half_width = self.initial_gripper_xpos[:2], self.target_range
        xy = centre + self.np_random.uniform(-half_width, half_width, size=(n, 2))
        z = np.full((n, 1), float(self.height_offset))
        if self.lift_goals:
            lifted = self.np_random.uniform(size=(n, 1)) < 0.5
            z = z + lifted * self.np_random.uniform(0.0, LIFT_HEIGHT, size=(n, 1))
        return np.concatenate([xy, z], axis=-1)

    def sample_initial_achieved_goals(self, n: int) -> np.ndarray:
        """Draw ``n`` object start positions (the initial achieved goals), ``(n, 3)``."""
        return self._sample_object_starts(n)

    def _sample_object_starts(self, n: int) -> np.ndarray:
        # where a reset puts the object on the table: the teachers' task samples and the reset's own draw
        gripper = self.initial_gripper_xpos
        if self.goal_area == "hard":
            x = gripper[0] + self.np_random.uniform(-OBJECT_X_RANGE, OBJECT_X_RANGE, size=(n, 1))
            xy = np.concatenate([x, np.full((n, 1), gripper[1] + OBJECT_Y_OFFSET)], axis=-1)
        else:
            xy = self._sample_standard_object_xy(n)
        return np.concatenate([xy, np.full((n, 1), float(self.height_offset))], axis=-1)

    def _sample_standard_object_xy(self, n: int) -> np.ndarray:
        # gymnasium-robotics' draw: uniform in the square, redrawn while too near the gripper
        gripper = self.initial_gripper_xpos[:2]
        xy = np.empty((0, 2))
        while len(xy) < n:
            draw = gripper + self.np_random.uniform(-self.obj_range, self.obj_range, size=(2 * n, 2))
            xy = np.concatenate([xy, draw[np.linalg.norm(draw - gripper, axis=-1) >= _STANDARD_OBJECT_CLEARANCE]])
        return xy[:n]

    def _sample_goal(self) -> np.ndarray:
        return self.sample_desired_goals(1)[0]

    def _reset_sim(self) -> bool:
        # gymnasium-robotics' reset with its object draw (the standard area), then, for the
        # hard area, the object moved to the near edge
        super()._reset_sim()
        if self.goal_area == "standard":
            return True
        object_qpos = self._utils.get_joint_qpos(self.model, self.data, "object0:joint")
        object_qpos[:2] = self._sample_object_starts(1)[0, :2]
        self._utils.set_joint_qpos(self.model, self.data, "object0:joint", object_qpos)
        self._mujoco.mj_forward(self.model, self.data)
        return True

    # ------------------------------------------------------------ goal setter
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode; ``options={"goal": array (3,)}`` sets its desired goal.

        Raises:
            ValueError: an unknown option, or a goal of the wrong shape, not finite, or
                outside ``[goal_low, goal_high]``.
        """
        options = options or {}
        unknown = set(options) - {"goal"}
        if unknown:
            raise ValueError(f"Unknown reset options {sorted(unknown)}; accepted: 'goal'")
        goal = options.get("goal")
        goal = None if goal is None else self.validate_goal(goal)
        obs, info = super().reset(seed=seed)
        if goal is not None:
            self.goal = goal
            obs = self._get_obs()
        return obs, info

    def get_state(self) -> dict[str, np.ndarray]:
        """The episode's state (MuJoCo's, with the mocap gripper, and the goal), for a
        checkpoint taken mid-episode."""
        return get_sim_state(self.model, self.data, self.goal)

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Puts back a :meth:`get_state` (the next ``step`` goes on from it)."""
        self.goal = self.validate_goal(set_sim_state(self.model, self.data, state))

    def validate_goal(self, goal: Any) -> np.ndarray:
        """``goal`` as a float64 ``(3,)`` array, or a ValueError saying what is wrong."""
        goal = np.asarray(goal, dtype=np.float64)
        if goal.shape != (3,):
            raise ValueError(f"goal must have shape (3,) (x, y, z), got shape {goal.shape}")
        if not np.all(np.isfinite(goal)):
            raise ValueError(f"goal must be finite, got {goal}")
        if np.any(goal < self._goal_low) or np.any(goal > self._goal_high):
            raise ValueError(
                f"goal {goal.tolist()} is outside the table's goal box "
                f"[{self._goal_low.round(4).tolist()}, {self._goal_high.round(4).tolist()}]"
            )
        return goal

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        # a numpy bool (not float32): TorchRL's info reader reads it into a bool spec
        return np.bool_(distance < self.distance_threshold)


class FetchPushHardEnv(FetchGoalAreaMixin, MujocoFetchPushEnv):
    """FetchPush-v4 with the harder goal area (``DiCuRLFetchPush-v0``).

    Args:
        goal_area (str, optional): ``"hard"`` (the paper's, default) or ``"standard"``
            (gymnasium-robotics' own object and goal areas).
        **kwargs: go to gymnasium-robotics' ``MujocoFetchPushEnv`` (``reward_type``,
            ``render_mode``, ...).

    Raises:
        ValueError: an unknown ``goal_area``.

    Examples:
        >>> env = FetchPushHardEnv()
        >>> obs, _ = env.reset(seed=0, options={"goal": [1.3, 1.0, env.height_offset]})
        >>> obs["observation"].shape, obs["desired_goal"][:2].tolist()
        ((25,), [1.3, 1.0])
        >>> env.sample_desired_goals(4).shape
        (4, 3)
        >>> standard = FetchPushHardEnv(goal_area="standard")
        >>> _ = standard.reset(seed=0)
        >>> bool(abs(standard.goal[1] - standard.initial_gripper_xpos[1]) <= 0.15)
        True
    """

    lift_goals = False


class FetchPickAndPlaceHardEnv(FetchGoalAreaMixin, MujocoFetchPickAndPlaceEnv):
    """FetchPickAndPlace-v4 with the harder goal area, goals lifted half of the time
    (``DiCuRLFetchPickAndPlace-v0``).

    Args:
        goal_area (str, optional): as :class:`FetchPushHardEnv`'s.
        grasp_start (float, optional): the share of episodes that start with the object
            held between the gripper's fingers, where the gripper starts (about 11 cm above
            the table), instead of on the table. The HER paper started half of its
            pick-and-place training episodes from a grasped state, an exploration aid that is
            not part of the task: give it to a training env only. Defaults to ``0.0`` (every
            episode starts on the table; no random draw is made for it).
        grasped_task_starts (bool, optional): whether the teachers' task samples
            (:meth:`sample_initial_achieved_goals`) start in the gripper in the same share
            ``grasp_start`` as the resets do. Defaults to ``False``: they start on the table,
            as the test episodes do.
        **kwargs: go to gymnasium-robotics' ``MujocoFetchPickAndPlaceEnv``.

    Raises:
        ValueError: an unknown ``goal_area``, or ``grasp_start`` outside ``[0, 1]``.

    Examples:
        >>> env = FetchPickAndPlaceHardEnv()
        >>> goals = env.sample_desired_goals(1000)
        >>> bool((goals[:, 2] > env.height_offset + 1e-6).mean() > 0.4)  # about half lifted
        True
        >>> held = FetchPickAndPlaceHardEnv(grasp_start=1.0)
        >>> obs, _ = held.reset(seed=0)
        >>> bool(obs["achieved_goal"][2] > held.height_offset + 0.05)  # the object starts up
        True
    """

    lift_goals = True

    def __init__(self, goal_area: str = "hard", grasp_start: float = 0.0, grasped_task_starts: bool = False,
                 **kwargs: Any) -> None:
        if not 0.0 <= grasp_start <= 1.0:
            raise ValueError(f"grasp_start must be in [0, 1], got {grasp_start}")
        self.grasp_start = grasp_start  # before super().__init__, which resets the sim
        self.grasped_task_starts = grasped_task_starts
        super().__init__(goal_area=goal_area, **kwargs)

    def sample_initial_achieved_goals(self, n: int) -> np.ndarray:
        """Draw ``n`` object starts for the teachers' task samples, ``(n, 3)``: on the table, or,
        with ``grasped_task_starts``, a share ``grasp_start`` of them in the gripper where it
        starts (``initial_gripper_xpos``), as this env's resets make them.

        The teachers weigh where each task starts (HGG's initial-state term). With grasped task
        starts, a pooled episode that started grasped is no farther from such a task than one on
        the table is from its own; without them, the tasks start where the test episodes do.
        """
        starts = self._sample_object_starts(n)
        if self.grasped_task_starts and self.grasp_start > 0:
            starts[self.np_random.uniform(size=n) < self.grasp_start] = self.initial_gripper_xpos
        return starts

    def _reset_sim(self) -> bool:
        super()._reset_sim()
        if self.grasp_start > 0 and self.np_random.uniform() < self.grasp_start:
            self._place_object_in_gripper()
        return True

    def _place_object_in_gripper(self) -> None:
        # the object's centre at the grip site, each finger against one of its faces; the
        # fingers hold it while the policy's gripper action closes them and drop it otherwise
        model, data, utils = self.model, self.data, self._utils
        object_qpos = utils.get_joint_qpos(model, data, "object0:joint")
        object_qpos[:3] = utils.get_site_xpos(model, data, "robot0:grip")
        utils.set_joint_qpos(model, data, "object0:joint", object_qpos)
        geom = self._mujoco.mj_name2id(model, self._mujoco.mjtObj.mjOBJ_GEOM, "object0")
        half_width = float(model.geom_size[geom][0])
        for finger in ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint"):
            utils.set_joint_qpos(model, data, finger, half_width)
        self._mujoco.mj_forward(model, data)
