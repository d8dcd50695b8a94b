"""MJCF (MuJoCo XML) for a point maze, generated from its grid.

The model holds a floor, one box per horizontal run of wall cells, a goal marker site,
a top-down camera and the point: a body with ``slide x``, ``slide y`` and ``hinge z``
joints (``qpos = [x, y, theta]``). Collisions are switched off in the model
(``contype = conaffinity = 0``): the environment moves the point kinematically and
resolves walls against the grid in numpy (see :mod:`torchrl_dicurl.envs.point_maze`),
so MuJoCo is only the state container and the renderer.
"""
from __future__ import annotations

import math

from torchrl_dicurl.envs.layouts import AGENT_RADIUS, MazeSpec

__all__ = ["TIMESTEP", "WALL_HEIGHT", "maze_to_mjcf", "wall_boxes"]

#: Simulation timestep; one env step advances the sim by exactly this much.
TIMESTEP = 0.02
#: Height of the wall boxes (visual only).
WALL_HEIGHT = 1.0


def wall_boxes(maze: MazeSpec) -> list[tuple[float, float, float, float]]:
    """Merge each row's consecutive wall cells into boxes.

    Args:
        maze (MazeSpec): the maze.

    Returns:
        A list of ``(center_x, center_y, half_x, half_y)``, one per run of wall cells.

    Examples:
        >>> from torchrl_dicurl.envs.layouts import U_MAZE
        >>> wall_boxes(U_MAZE)[0]
        (4.0, -4.0, 10.0, 2.0)
    """
    half = maze.cell_size / 2
    boxes = []
    for i, row in enumerate(maze.grid):
        j = 0
        while j < len(row):
            if row[j] != "1":
                j += 1
                continue
            end = j
            while end + 1 < len(row) and row[end + 1] == "1":
                end += 1
            (x0, y), (x1, _) = maze.cell_center(i, j), maze.cell_center(i, end)
            boxes.append(((x0 + x1) / 2, y, (x1 - x0) / 2 + half, half))
            j = end + 1
    return boxes


def _camera_height(maze: MazeSpec, fovy_deg: float) -> float:
    low, high = maze.bounds
    half_extent = float(max(high - low)) / 2
    # a little margin so the outer walls are fully in view
    return 1.05 * half_extent / math.tan(math.radians(fovy_deg) / 2) + WALL_HEIGHT


def maze_to_mjcf(maze: MazeSpec, *, agent_radius: float = AGENT_RADIUS, fovy_deg: float = 45.0) -> str:
    """Build the MJCF string of a point maze.

    Args:
        maze (MazeSpec): the maze.
        agent_radius (float, optional): radius of the point's sphere. Defaults to
            :data:`~torchrl_dicurl.envs.layouts.AGENT_RADIUS`.
        fovy_deg (float, optional): vertical field of view of the ``top`` camera.

    Returns:
        The XML string, loadable with ``mujoco.MjModel.from_xml_string``.

    Examples:
        >>> import mujoco
        >>> from torchrl_dicurl.envs.layouts import U_MAZE
        >>> model = mujoco.MjModel.from_xml_string(maze_to_mjcf(U_MAZE))
        >>> model.nq, model.opt.timestep
        (3, 0.02)
    """
    low, high = maze.bounds
    cx, cy = (low + high) / 2
    sx, sy = (high - low) / 2
    walls = "\n".join(
        f'    <geom name="wall{k}" type="box" pos="{x:g} {y:g} {WALL_HEIGHT / 2:g}" '
        f'size="{hx:g} {hy:g} {WALL_HEIGHT / 2:g}" material="wall"/>'
        for k, (x, y, hx, hy) in enumerate(wall_boxes(maze))
    )
    r = agent_radius
    return f"""<mujoco model="{maze.name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" gravity="0 0 0"/>
  <visual>
    <global offwidth="1024" offheight="1024"/>
    <headlight ambient=".35 .35 .35" diffuse=".3 .3 .3" specular="0 0 0"/>
  </visual>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".8 .8 .78" rgb2=".7 .7 .68"
             width="64" height="64"/>
    <material name="floor" texture="grid" texrepeat="{sx / 2:g} {sy / 2:g}"/>
    <material name="wall" rgba=".3 .3 .38 1"/>
  </asset>
  <worldbody>
    <light pos="{cx:g} {cy:g} 40" dir="0.3 0.3 -1" directional="true" diffuse=".4 .4 .4" castshadow="false"/>
    <camera name="top" pos="{cx:g} {cy:g} {_camera_height(maze, fovy_deg):g}" fovy="{fovy_deg:g}"/>
    <geom name="floor" type="plane" pos="{cx:g} {cy:g} 0" size="{sx:g} {sy:g} 0.1" material="floor"/>
{walls}
    <site name="goal" pos="{maze.goal[0]:g} {maze.goal[1]:g} 0.05" type="cylinder" size="0.5 0.05"
          rgba="1 0.1 0.1 0.6"/>
    <body name="point" pos="0 0 {r:g}">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="hinge_z" type="hinge" axis="0 0 1"/>
      <geom name="point_body" type="sphere" size="{r:g}" rgba="1 .6 .1 1" mass="1"/>
      <geom name="point_heading" type="box" pos="{r:g} 0 0" size="{r / 2:g} {r / 6:g} {r / 6:g}"
            rgba=".2 .2 .2 1" mass="0.01"/>
    </body>
  </worldbody>
</mujoco>
"""
