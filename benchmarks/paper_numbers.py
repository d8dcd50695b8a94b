"""The paper's sample-efficiency numbers: env steps to a first test success rate of 1.0 and 0.3.

Copied by hand from the DiCuRL paper (NeurIPS 2024, ``shared/paper/dicurl-paper.md``):

- Table 2 (main text): "No. of timesteps (rounded) to reach success rate 1.0 (average +- std.
  dev. across 5 runs)", four algorithms;
- Table 4 (Supp. C): the same for success rate 0.3, all ten algorithms.

``None`` is the paper's "NaN": not reached within its budget of 1e6 env steps. Entries the
paper prints oddly are kept as printed and explained in :data:`NOTES`.

    >>> PAPER_STEPS_TO_SUCCESS[1.0]["DiCuRL"]["PointUMaze"]
    (28333, 3036)
"""
from __future__ import annotations

PAPER_BUDGET = 1_000_000
"""The paper's training budget in env steps per run (Tables 2 and 4: NaN means not reached)."""

PAPER_SEEDS = 5
"""Runs per algorithm and env in the paper."""

ENVS = ("PointUMaze", "PointNMaze", "PointSpiralMaze")
"""The paper's mazes, in its column order."""

TABLE_2 = {  # success rate 1.0
    "DiCuRL": {"PointUMaze": (28333, 3036), "PointNMaze": (108428, 34718), "PointSpiralMaze": (305833, 43225)},
    "OUTPACE": {"PointUMaze": (29800, 4166), "PointNMaze": (113333, 24267), "PointSpiralMaze": (396875, 111451)},
    "HGG": {"PointUMaze": (48750, 24314), "PointNMaze": None, "PointSpiralMaze": None},
    "GRADIENT": {"PointUMaze": (263431, 114795), "PointNMaze": None, "PointSpiralMaze": None},
}

TABLE_4 = {  # success rate 0.3
    "DiCuRL": {"PointUMaze": (25000, 3958), "PointNMaze": (99000, 32031), "PointSpiralMaze": (305, 43225)},
    "OUTPACE": {"PointUMaze": (27600, 4176), "PointNMaze": (106666, 25603), "PointSpiralMaze": (396875, 111451)},
    "HGG": {"PointUMaze": (34750, 14956), "PointNMaze": (68000, 15000), "PointSpiralMaze": None},
    "GRADIENT": {"PointUMaze": (166986, 86132), "PointNMaze": (755573, 65967), "PointSpiralMaze": None},
    "CURROT": {"PointUMaze": (700000, 234520), "PointNMaze": None, "PointSpiralMaze": None},
    "ALP-GMM": {"PointUMaze": (660000, 205912), "PointNMaze": None, "PointSpiralMaze": None},
    "GoalGAN": {"PointUMaze": (960000, 290516), "PointNMaze": None, "PointSpiralMaze": None},
    "PLR": {"PointUMaze": (833333, 253859), "PointNMaze": None, "PointSpiralMaze": None},
    "VDS": {"PointUMaze": (838461, 294927), "PointNMaze": None, "PointSpiralMaze": None},
    "ACL": {"PointUMaze": (1000000, 316227), "PointNMaze": None, "PointSpiralMaze": None},
}

PAPER_STEPS_TO_SUCCESS: dict[float, dict[str, dict[str, tuple[int, int] | None]]] = {
    1.0: TABLE_2,
    0.3: TABLE_4,
}
"""threshold -> algorithm -> env -> (mean, std) env steps, or None (not reached)."""

PAPER_TABLE = {1.0: "Table 2", 0.3: "Table 4 (Supp. C)"}
"""Where each threshold's numbers are printed in the paper."""

METHOD_TO_PAPER = {"dicurl": "DiCuRL", "currot": "CURROT", "alp_gmm": "ALP-GMM", "plr": "PLR", "acl": "ACL", "goal_gan": "GoalGAN", "vds": "VDS", "gradient": "GRADIENT", "outpace": "OUTPACE"}
"""This library's ``method`` values that the paper reports, by the paper's row name. Ours all
train the maze recipe's SAC + HER + AIM reward (``preset=harness``); the paper's baselines ran
on their authors' code (BASELINES.md section 2.1)."""

NOTES = {
    (0.3, "DiCuRL", "PointSpiralMaze"): (
        "printed as 305 +- 43225 in Table 4; Table 2 gives 305833 +- 43225 for success 1.0, "
        "so 305 is probably a truncated 305833"
    ),
}
"""Remarks on single paper entries, keyed by (threshold, algorithm, env)."""
