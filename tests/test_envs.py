"""Tests of the paper's point mazes (torchrl_dicurl.envs) and their drawing."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import warnings
from collections import deque

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs

from torchrl_dicurl.envs import AGENT_RADIUS, MAZES, PointMazeEnv, get_maze, make_env, register_envs
from torchrl_dicurl.envs.mjcf import maze_to_mjcf, wall_boxes

MAZE_NAMES = list(MAZES)


# ----------------------------------------------------------------- helpers
def bfs_cell_path(maze, start_cell, goal_cell):
    """Shortest 4-connected path of free cells, start and goal included."""
    parent = {start_cell: None}
    queue = deque([start_cell])
    while queue:
        cell = queue.popleft()
        if cell == goal_cell:
            break
        i, j = cell
        for nxt in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if nxt not in parent and not maze.walls[nxt]:
                parent[nxt] = cell
                queue.append(nxt)
    path, cell = [], goal_cell
    while cell is not None:
        path.append(cell)
        cell = parent[cell]
    return path[::-1]


def waypoints(maze, goal):
    goal_cell = tuple(int(v) for v in maze.cell_index(goal))
    cells = bfs_cell_path(maze, maze.start_cell, goal_cell)
    return [np.array(maze.cell_center(*c)) for c in cells[1:-1]] + [np.asarray(goal, dtype=np.float64)]


def steer(observation, target):
    """Turn toward the target; go forward only when facing it (so it never orbits)."""
    x, y, theta = observation[:3]
    dx, dy = target[0] - x, target[1] - y
    error = (math.atan2(dy, dx) - theta + math.pi) % (2 * math.pi) - math.pi
    turn = float(np.clip(error, -0.25, 0.25))
    # the turn is applied before the move, so judge the heading after it
    forward = min(1.0, math.hypot(dx, dy)) if abs(error - turn) < 0.2 else 0.0
    return np.array([forward, turn], dtype=np.float32)


class WaypointController:
    def __init__(self, maze, goal, reach=1.0):
        self.targets = waypoints(maze, goal)
        self.reach = reach

    def __call__(self, observation):
        while len(self.targets) > 1 and np.linalg.norm(self.targets[0] - observation[:2]) < self.reach:
            self.targets.pop(0)
        return steer(observation, self.targets[0])


def random_actions(rng, n):
    # mostly forward, so the point keeps running into walls
    return np.stack([rng.uniform(-0.3, 1.0, n), rng.uniform(-0.25, 0.25, n)], axis=1).astype(np.float32)


# -------------------------------------------------------------- layouts
def test_layouts_match_the_paper():
    expected = {
        "PointUMaze": ((0, 8), (-2, -2), (10, 10), 100),
        "PointNMaze": ((8, 16), (-2, -2), (10, 18), 100),
        "PointSpiralMaze": ((8, -8), (-10, -10), (10, 10), 200),
    }
    for name, (goal, low, high, horizon) in expected.items():
        maze = get_maze(name)
        assert maze.start == (0.0, 0.0)
        assert maze.goal == goal and maze.horizon == horizon
        np.testing.assert_array_equal(maze.goal_low, low)
        np.testing.assert_array_equal(maze.goal_high, high)
        assert not maze.in_wall(np.array(goal, dtype=float))
        assert maze.is_feasible(np.array(goal, dtype=float))
        assert get_maze(f"{name}-v0") is maze


def test_cell_centres_follow_the_reference_formula():
    maze = get_maze("PointSpiralMaze")  # R at (3, 3): x_R = y_R = 12
    assert maze.cell_center(1, 5) == (8.0, -8.0)
    assert maze.cell_center(0, 0) == (-12.0, -12.0)
    np.testing.assert_array_equal(maze.cell_index([[8.0, -8.0], [-12.0, -12.0], [1.9, 0.0]]), [[1, 5], [0, 0], [3, 3]])


@pytest.mark.parametrize("name", MAZE_NAMES)
def test_scalar_and_vectorised_feasibility_agree(name):
    maze = get_maze(name)
    rng = np.random.default_rng(0)
    low, high = maze.bounds
    points = rng.uniform(low - 1, high + 1, size=(4000, 2))
    # plus points hugging the wall faces, where the 0.4 radius matters
    faces = maze.wall_centers[rng.integers(len(maze.wall_centers), size=2000)]
    points = np.concatenate([points, faces + rng.uniform(-2.6, 2.6, size=faces.shape)])
    vectorised = maze.is_feasible(points)
    scalar = np.array([maze.point_is_free(x, y) for x, y in points])
    np.testing.assert_array_equal(vectorised, scalar)
    assert 0.1 < vectorised.mean() < 0.9
    assert np.all(maze.wall_distance(points[vectorised]) >= AGENT_RADIUS)


def test_feasibility_respects_the_radius():
    maze = get_maze("PointUMaze")  # the wall row above the start begins at y = 2
    assert maze.is_feasible([0.0, 1.59]) and not maze.is_feasible([0.0, 1.61])
    assert not maze.is_feasible([0.0, 4.0])  # wall cell
    assert not maze.is_feasible([50.0, 50.0])  # off the grid


# ------------------------------------------------------------- path length
def test_path_distance_runs_along_the_corridors_not_through_the_walls():
    spiral, u = get_maze("PointSpiralMaze"), get_maze("PointUMaze")
    # the Spiral's first corridor runs straight east from the start: there it is the plain distance
    np.testing.assert_allclose(spiral.path_distance([[0.0, 0.0], [4.0, 0.0], [8.0, 0.0]]), [0.0, 4.0, 8.0])
    assert spiral.path_distance([1.6, 1.6]) == pytest.approx(math.hypot(1.6, 1.6))  # and diagonally, inside a cell
    # the U's goal is 8 straight up through a wall; the way round lies between the exact
    # shortest way (hugging the inner wall's corners, 2 sqrt(40) + 4) and the corridors' centre lines (24)
    assert 2 * math.sqrt(40) + 4 <= u.path_distance(u.goal) <= 24.0
    for maze in (spiral, u):
        assert maze.path_progress(maze.goal) == pytest.approx(1.0)
        assert np.isnan(maze.path_distance([[0.0, 4.0 if maze is u else -4.0], [100.0, 0.0]])).all()  # wall, off grid


@pytest.mark.parametrize("name", MAZE_NAMES)
def test_path_distance_is_a_distance_through_free_space(name):
    """Never shorter than the straight line, and changing no faster than the point moves,
    between nearby free points: both up to the grid it is measured on (a point counts as its
    sub-cell's centre)."""
    maze = get_maze(name)
    sub_cell_diagonal = math.sqrt(2) * maze.cell_size / 5
    rng = np.random.default_rng(0)
    low, high = maze.bounds
    points = rng.uniform(low, high, size=(3000, 2))
    points = points[~maze.in_wall(points)]
    distance = maze.path_distance(points)
    assert np.isfinite(distance).all()  # every free cell is connected to the start
    assert (distance >= np.linalg.norm(points - np.asarray(maze.start), axis=-1) - sub_cell_diagonal / 2).all()
    nearby = points + rng.uniform(-0.5, 0.5, size=points.shape)
    free = ~maze.in_wall(nearby) & (maze.cell_index(nearby) == maze.cell_index(points)).all(-1)
    step = np.linalg.norm(nearby - points, axis=-1)
    assert (np.abs(maze.path_distance(nearby) - distance)[free] <= step[free] + 2 * sub_cell_diagonal).all()
    # and it winds: the goal is much farther along the maze than in a straight line
    assert maze.path_distance(maze.goal) > 1.5 * np.linalg.norm(np.subtract(maze.goal, maze.start))


# ------------------------------------------------------------------ mjcf
@pytest.mark.parametrize("name", MAZE_NAMES)
def test_mjcf_walls_cover_exactly_the_wall_cells(name):
    import mujoco

    maze = get_maze(name)
    model = mujoco.MjModel.from_xml_string(maze_to_mjcf(maze))
    assert (model.nq, model.nv) == (3, 3)
    assert model.opt.timestep == pytest.approx(0.02)
    boxes = wall_boxes(maze)
    assert sum(4 * hx * hy for _, _, hx, hy in boxes) == pytest.approx(16 * maze.walls.sum())
    inside = np.array([[abs(px - x) < hx and abs(py - y) < hy for x, y, hx, hy in boxes]
                       for px, py in maze.wall_centers])
    assert inside.any(axis=1).all()


# ------------------------------------------------------------- gymnasium
def test_registration_and_horizons():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_envs()  # idempotent: a second registration must not fail or warn
    for name, maze in MAZES.items():
        assert gym.spec(f"{name}-v0").max_episode_steps == maze.horizon
    env = gym.make("PointSpiralMaze-v0")
    env.reset(seed=0)
    for t in range(1, 201):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        assert not terminated
        assert truncated == (t == 200)


def test_spaces():
    env = gym.make("PointNMaze-v0")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["observation"].shape == (6,) and obs["achieved_goal"].shape == (2,)
    np.testing.assert_array_equal(obs["achieved_goal"], obs["observation"][:2])
    np.testing.assert_array_equal(env.action_space.high, [1.0, 0.25])
    assert "is_success" in info and not info["is_success"]
    np.testing.assert_array_equal(env.unwrapped.goal_low, [-2, -2])
    np.testing.assert_array_equal(env.unwrapped.goal_high, [10, 18])


def test_dynamics_are_the_kinematic_update():
    env = gym.make("PointSpiralMaze-v0").unwrapped
    obs, _ = env.reset(seed=1, options={"start": [0.0, 0.0, 0.0]})
    x, y, theta = obs["observation"][:3]
    obs, *_ = env.step(np.array([0.5, 0.2]))
    new_theta = theta + 0.2
    expected = [x + 0.5 * np.cos(new_theta), y + 0.5 * np.sin(new_theta), new_theta]
    np.testing.assert_allclose(obs["observation"][:3], expected)
    # observed velocities are the displacement per env step; MuJoCo's qvel is in SI units
    np.testing.assert_allclose(obs["observation"][3:], [0.5 * np.cos(new_theta), 0.5 * np.sin(new_theta), 0.2])
    np.testing.assert_allclose(env.data.qvel, obs["observation"][3:] / 0.02)
    # actions are clipped and the heading wraps to [-pi, pi)
    env.reset(seed=1, options={"start": [0.0, 0.0, 3.1]})
    before = env.data.qpos.copy()
    obs, *_ = env.step(np.array([0.0, 5.0]))
    assert obs["observation"][2] == pytest.approx((before[2] + 0.25 + np.pi) % (2 * np.pi) - np.pi)
    assert -np.pi <= obs["observation"][2] < np.pi
    assert env.data.time == pytest.approx(0.02)


def test_reset_noise():
    env = gym.make("PointUMaze-v0")
    starts = np.array([env.reset(seed=s)[0]["observation"] for s in range(300)])
    assert np.all(np.abs(starts[:, :3]) <= 0.1)
    assert starts[:, :3].std(axis=0).min() > 0.04  # U(-0.1, 0.1): std 0.058
    assert starts[:, 3:].std() == pytest.approx(0.1, rel=0.2)


@pytest.mark.parametrize("name", MAZE_NAMES)
def test_random_actions_never_enter_walls(name):
    env = gym.make(f"{name}-v0")
    maze = env.unwrapped.maze
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    blocked = 0
    for action in random_actions(rng, 3000):
        before = obs["achieved_goal"]
        obs, _, terminated, truncated, _ = env.step(action)
        after = obs["achieved_goal"]
        assert maze.is_feasible(after), f"agent at {after} is in a wall"
        # the swept path (x leg, then y leg) must be free too, not only its end
        leg_x = np.linspace(before, [after[0], before[1]], 6)
        leg_y = np.linspace([after[0], before[1]], after, 6)
        assert maze.is_feasible(np.concatenate([leg_x, leg_y])).all()
        blocked += np.linalg.norm(after - before) < abs(float(action[0])) - 1e-6
        if terminated or truncated:
            obs, _ = env.reset()
    assert blocked > 100  # the test must actually exercise the walls


def test_blocked_move_stops_at_the_wall_and_slides():
    env = gym.make("PointUMaze-v0").unwrapped
    env.reset(seed=0, options={"start": [0.0, 1.0, np.pi / 4]})
    for _ in range(5):
        obs, *_ = env.step(np.array([1.0, 0.0]))
    x, y = obs["achieved_goal"]
    assert y == pytest.approx(2.0 - AGENT_RADIUS, abs=1e-3)  # touching the wall above
    assert x > 2.5  # and slid along it


@pytest.mark.parametrize("name", MAZE_NAMES)
def test_waypoint_controller_reaches_the_goal(name):
    env = gym.make(f"{name}-v0")
    maze = env.unwrapped.maze
    obs, info = env.reset(seed=0)
    controller = WaypointController(maze, obs["desired_goal"])
    for step in range(maze.horizon):
        obs, reward, terminated, truncated, info = env.step(controller(obs["observation"]))
        if terminated or truncated:
            break
    assert terminated and not truncated, f"goal not reached in {maze.horizon} steps"
    assert info["is_success"] and reward == 0.0
    assert np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]) <= 0.5


def test_terminate_on_success_flag():
    env = gym.make("PointUMaze-v0", terminate_on_success=False)
    obs, _ = env.reset(seed=0, options={"goal": [3.0, 0.0]})
    controller = WaypointController(env.unwrapped.maze, obs["desired_goal"])
    successes = []
    for _ in range(20):
        obs, reward, terminated, truncated, info = env.step(controller(obs["observation"]))
        assert not terminated
        successes.append(bool(info["is_success"]))
    assert any(successes)


def test_same_seed_same_trajectory():
    def trajectory(seed):
        env = gym.make("PointNMaze-v0", desired_goal_noise=0.5)
        obs, _ = env.reset(seed=seed)
        states = [np.concatenate([obs["observation"], obs["desired_goal"]])]
        for action in random_actions(np.random.default_rng(123), 150):
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
            states.append(np.concatenate([obs["observation"], obs["desired_goal"]]))
        return np.array(states)

    np.testing.assert_array_equal(trajectory(7), trajectory(7))
    assert not np.allclose(trajectory(7), trajectory(8))


# ---------------------------------------------------------------- goals
def test_reset_options_set_goal_and_start():
    env = gym.make("PointNMaze-v0")
    obs, _ = env.reset(seed=0, options={"goal": [0.0, 8.0], "start": [8.0, 8.0, np.pi / 2]})
    np.testing.assert_array_equal(obs["desired_goal"], [0.0, 8.0])
    np.testing.assert_allclose(obs["observation"][:3], [8.0, 8.0, np.pi / 2], atol=0.1 + 1e-12)
    obs, _ = env.reset(options={"start": np.array([4.0, 16.0])})
    np.testing.assert_allclose(obs["observation"][:3], [4.0, 16.0, 0.0], atol=0.1 + 1e-12)
    np.testing.assert_array_equal(obs["desired_goal"], [8.0, 16.0])  # options last one episode


def test_random_start_covers_the_free_space():
    env = gym.make("PointSpiralMaze-v0", random_start=True)
    starts = np.array([env.reset(seed=s)[0]["observation"][:3] for s in range(200)])
    maze = env.unwrapped.maze
    assert maze.is_feasible(starts[:, :2], 0.4).all()
    assert len({tuple(c) for c in maze.cell_index(starts[:, :2])}) > len(maze.free_cells) // 2
    assert starts[:, 2].std() > 1.0  # headings spread over [-pi, pi)
    obs, _ = env.reset(options={"start": [0.0, 0.0, 0.0]})  # an explicit start still wins
    np.testing.assert_allclose(obs["observation"][:2], [0.0, 0.0], atol=0.1 + 1e-12)


def test_desired_goal_noise_and_samplers():
    env = gym.make("PointUMaze-v0", desired_goal_noise=0.5).unwrapped
    goals = np.array([env.reset(seed=s)[0]["desired_goal"] for s in range(50)])
    assert np.all(np.abs(goals - [0.0, 8.0]) <= 0.5) and goals.std(axis=0).min() > 0.15
    sampled = env.sample_desired_goals(1000)
    assert sampled.shape == (1000, 2)
    assert np.all(np.abs(sampled - [0.0, 8.0]) <= 0.5) and sampled.std(axis=0).min() > 0.2
    points = env.sample_feasible_points(2000)
    assert points.shape == (2000, 2) and env.is_feasible(points).all()
    cells = {tuple(c) for c in env.maze.cell_index(points)}
    assert cells == set(env.maze.free_cells)  # uniform over all of the free space
    assert gym.make("PointUMaze-v0").unwrapped.sample_desired_goals(3).tolist() == [[0.0, 8.0]] * 3


@pytest.mark.parametrize(
    ("kwargs", "options", "match"),
    [
        ({"maze": "PointFooMaze"}, None, r"Unknown maze 'PointFooMaze'; known mazes: PointUMaze, PointNMaze"),
        ({"reward_type": "shaped"}, None, r"reward_type"),
        ({"desired_goal_noise": -1.0}, None, r"desired_goal_noise"),
        ({}, {"goal": [1.0, 2.0, 3.0]}, r"goal must have shape \(2,\), got shape \(3,\)"),
        ({}, {"goal": [30.0, 0.0]}, r"goal .* outside the maze extents"),
        ({}, {"goal": [0.0, 4.0]}, r"goal .* inside a wall"),
        ({}, {"goal": [np.nan, 0.0]}, r"goal must be finite"),
        ({}, {"start": [1.0, 2.0, 3.0, 4.0]}, r"start must have shape \(2,\) or \(3,\)"),
        ({}, {"start": [-5.0, 0.0]}, r"start .* outside the maze extents"),
        ({}, {"start": [4.0, 4.0]}, r"start .* inside a wall"),
        ({}, {"start": [0.0, 1.8]}, r"start .* inside a wall .* agent radius"),
        ({}, {"gaol": [0.0, 8.0]}, r"Unknown reset options \['gaol'\]"),
    ],
)
def test_bad_input_raises(kwargs, options, match):
    with pytest.raises(ValueError, match=match):
        env = PointMazeEnv(**kwargs)
        env.reset(seed=0, options=options)


def test_non_finite_action_raises():
    env = gym.make("PointUMaze-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([np.nan, 0.0]))


def test_infeasible_goals_can_be_allowed():
    env = PointMazeEnv("PointUMaze", allow_infeasible_goals=True)
    obs, _ = env.reset(seed=0, options={"goal": [0.0, 4.0]})
    np.testing.assert_array_equal(obs["desired_goal"], [0.0, 4.0])
    with pytest.raises(ValueError, match="outside"):
        env.reset(options={"goal": [0.0, 40.0]})


@pytest.mark.parametrize("reward_type", ["sparse", "dense"])
def test_compute_reward_is_vectorised(reward_type):
    env = gym.make("PointUMaze-v0", reward_type=reward_type)
    unwrapped = env.unwrapped
    rng = np.random.default_rng(0)
    achieved = rng.uniform(-2, 10, size=(200, 2))
    desired = achieved + rng.normal(0, 0.5, size=(200, 2))
    batch = unwrapped.compute_reward(achieved, desired, {})
    single = np.array([unwrapped.compute_reward(a, d, {}) for a, d in zip(achieved, desired)])
    assert batch.shape == (200,)
    np.testing.assert_array_equal(batch, single)
    distance = np.linalg.norm(achieved - desired, axis=-1)
    expected = -distance if reward_type == "dense" else -(distance > 0.5).astype(float)
    np.testing.assert_allclose(batch, expected)
    if reward_type == "sparse":
        assert set(np.unique(batch)) == {0.0, -1.0}
    obs, _ = env.reset(seed=0)
    obs, reward, *_ , info = env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert reward == unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)


# ---------------------------------------------------------------- torchrl
@pytest.mark.parametrize("name", MAZE_NAMES)
def test_make_env_specs(name):
    env = make_env(name, seed=0)
    check_env_specs(env)
    td = env.rollout(5)
    for key in ("observation", "achieved_goal", "desired_goal"):
        assert td["next", key].dtype == torch.float32
    assert td["next", "is_success"].dtype == torch.bool
    assert td["next", "step_count"][-1].item() == 5


def test_make_env_accepts_ids_and_rejects_unknown_names():
    assert make_env("PointSpiralMaze-v0").base_env._env.unwrapped.maze.name == "PointSpiralMaze"
    with pytest.raises(ValueError, match="Unknown maze 'Spiral'; known mazes: PointUMaze"):
        make_env("Spiral")


def test_make_env_seed_and_options():
    first = make_env("PointUMaze", seed=3).reset()
    again = make_env("PointUMaze", seed=3).reset()
    other = make_env("PointUMaze", seed=4).reset()
    torch.testing.assert_close(first["observation"], again["observation"])
    assert not torch.allclose(first["observation"], other["observation"])
    env = make_env("PointUMaze", seed=0, desired_goal_noise=0.5)
    td = env.reset(options={"goal": [8.0, 0.0], "start": [8.0, 8.0]})
    torch.testing.assert_close(td["desired_goal"], torch.tensor([8.0, 0.0]))
    assert torch.linalg.norm(td["achieved_goal"] - torch.tensor([8.0, 8.0])) < 0.15


def test_make_env_scripted_rollout_succeeds():
    env = make_env("PointUMaze", seed=0)
    td = env.reset()
    controller = WaypointController(env.base_env._env.unwrapped.maze, td["desired_goal"].double().numpy())

    def policy(td):
        td["action"] = torch.as_tensor(controller(td["observation"].double().numpy()))
        return td

    rollout = env.rollout(100, policy, tensordict=td, auto_reset=False)
    assert rollout["next", "is_success"][-1] and rollout["next", "terminated"][-1]
    assert rollout["next", "reward"][-1].item() == 0.0
    assert len(rollout) < 100


@pytest.mark.filterwarnings("ignore:A lambda function was passed to ParallelEnv")
def test_parallel_env_specs():
    env = ParallelEnv(2, lambda: make_env("PointUMaze"))
    try:
        env.set_seed(0)
        check_env_specs(env)
        td = env.rollout(5)
        assert td["next", "is_success"].shape == (2, 5)
        assert td["next", "observation"].dtype == torch.float32
    finally:
        env.close()


# ---------------------------------------------------------------- drawing
def test_draw_maze(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from torchrl_dicurl.viz.maze import draw_maze

    points = np.random.default_rng(0).uniform(-10, 10, size=(30, 2))
    ax = draw_maze("PointSpiralMaze", points=points, values=points[:, 0], colorbar=True)
    maze = get_maze("PointSpiralMaze")
    rectangles = [p for p in ax.patches if type(p).__name__ == "Rectangle"]
    assert len(rectangles) == len(wall_boxes(maze))
    assert ax.get_xlim() == (-14.0, 14.0)
    assert len(ax.collections) == 1 and ax.collections[0].get_array().shape == (30,)
    env = gym.make("PointUMaze-v0")
    ax = draw_maze(env, goal=[8.0, 8.0], show_start=False)
    assert ax.get_title() == "PointUMaze"
    ax.figure.savefig(tmp_path / "maze.png")
    assert (tmp_path / "maze.png").stat().st_size > 1000
    with pytest.raises(ValueError, match="values has 2 entries for 30 points"):
        draw_maze(maze, points=points, values=[1, 2])


def test_render_rgb_array():
    # MUJOCO_GL is read when mujoco is first imported, so render in a fresh process
    script = textwrap.dedent(
        """
        import gymnasium as gym, numpy as np
        import torchrl_dicurl.envs
        env = gym.make("PointUMaze-v0", render_mode="rgb_array", width=64, height=48)
        env.reset(seed=0)
        frame = env.render()
        env.close()
        assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 5, frame.std()
        print("RENDERED")
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    if "Offscreen rendering needs an OpenGL context" in result.stderr:
        pytest.skip("no OpenGL backend for offscreen rendering on this machine")
    assert "RENDERED" in result.stdout, result.stderr[-2000:]


def test_render_without_gl_raises_a_clear_error(monkeypatch):
    import mujoco

    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    env = gym.make("PointUMaze-v0", render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl"):
        env.render()
