"""Reading training run directories for the plots: summaries, checkpoints, trained modules.

A run directory is what :func:`torchrl_dicurl.trainers.train` writes: ``metrics.csv``,
``summary.json`` (with the run's ``config``), ``checkpoints/checkpoint-*/`` and, for the
curriculum methods, ``curriculum_goals.csv``.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import tempfile
from collections import defaultdict
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from torchrl_dicurl.trainers.assemble import Run, build_run
from torchrl_dicurl.trainers.config import AgentConfig, CurriculumConfig, EnvConfig, TrainConfig
from torchrl_dicurl.trainers.run_dir import VerifiedCheckpointRotation
from torchrl_dicurl.trainers.runner import load_checkpoint

logger = logging.getLogger(__name__)

__all__ = [
    "NotARunDirError",
    "check_run_dir",
    "config_value",
    "nested_names",
    "group_runs",
    "latest_checkpoint",
    "load_run",
    "load_summary",
    "run_env",
    "run_method",
    "run_names",
]


class NotARunDirError(FileNotFoundError):
    """A directory lacks the files a finished training run writes."""


def check_run_dir(run_dir: str | Path) -> Path:
    """Checks that ``run_dir`` holds a training run: its ``metrics.csv`` and its ``summary.json``
    (written when the run finishes) or ``run.json`` (written when it starts: a run still going).

    Args:
        run_dir: the directory to check.

    Returns:
        ``run_dir`` as a :class:`~pathlib.Path`.

    Raises:
        NotARunDirError: it is not a directory or misses one of the files.

    Examples:
        >>> check_run_dir("/nonexistent")
        Traceback (most recent call last):
        ...
        torchrl_dicurl.viz.runs.NotARunDirError: /nonexistent is not a directory
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise NotARunDirError(f"{path} is not a directory")
    missing = []
    if not (path / "summary.json").is_file() and not (path / "run.json").is_file():
        missing.append("summary.json (or run.json, for a run still going)")
    if not (path / "metrics.csv").is_file():
        missing.append("metrics.csv")
    if missing:
        raise NotARunDirError(
            f"{path} is not a training run dir: no {' or '.join(missing)} "
            "(torchrl_dicurl.trainers.train writes them)"
        )
    return path


def load_summary(run_dir: str | Path) -> dict[str, Any]:
    """The run's ``summary.json`` (``env``, ``method``, ``seed``, ``config``, results); for a run
    still going, the same first four read from its ``run.json``, with ``finished: False``.

    Examples:
        >>> load_summary("runs/umaze_seed0")["method"]  # doctest: +SKIP
        'dicurl'
    """
    path = check_run_dir(run_dir)
    if (path / "summary.json").is_file():
        return json.loads((path / "summary.json").read_text())
    config = json.loads((path / "run.json").read_text())["config"]
    env = config["env"]["name"] if isinstance(config["env"], dict) else config["env"]
    return {"env": env, "method": config["method"], "seed": config["seed"], "config": config, "finished": False}


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The newest whole ``checkpoints/checkpoint-*`` folder of a run, or ``None``.

    Examples:
        >>> latest_checkpoint("/tmp") is None
        True
    """
    checkpoints = Path(run_dir) / "checkpoints"
    if not checkpoints.is_dir():
        return None
    return VerifiedCheckpointRotation(checkpoints).latest_verified()


def _config(summary: dict[str, Any], output_dir: str, device: str) -> TrainConfig:
    values = summary["config"]
    if not isinstance(values.get("env"), dict):
        raise NotARunDirError(
            "this run's summary.json holds the flat config of an older version of the library; "
            "its modules cannot be rebuilt (its metrics and curriculum CSVs still plot)"
        )
    return TrainConfig(**{**values, "output_dir": output_dir, "device": device, "progress_bar": False})


FLAT_RENAMES = {
    "env": "env.name", "env_kwargs": "env.kwargs", "goal_area": "env.goal_area", "learner": "method",
    "curriculum_every_episodes": "curriculum.every_episodes", "curriculum_iterations": "curriculum.iterations",
    "curriculum_batch_size": "curriculum.batch_size", "curriculum_goal_noise": "curriculum.goal_noise",
    "curriculum_aim_goal": "curriculum.aim_goal",
}
"""Settings of the flat ``DiCuRLConfig`` / ``FetchConfig`` (before the config was nested, commit
9293765) whose nested name is not ``<node>.<the same name>``."""


def nested_names() -> dict[str, str]:
    """Setting name in the flat configs before they were nested -> its nested name.

    Examples:
        >>> names = nested_names()
        >>> names["hidden_dim"], names["batch_size"], names["curriculum_batch_size"], names["learner"], names["seed"]
        ('agent.hidden_dim', 'agent.batch_size', 'curriculum.batch_size', 'method', 'seed')
    """
    nodes = {"env": EnvConfig, "curriculum": CurriculumConfig, "agent": AgentConfig}
    names: dict[str, str] = {}
    for node, schema in nodes.items():  # the agent's last: the flat batch_size was the agent's
        names.update({f.name: f"{node}.{f.name}" for f in dataclasses.fields(schema)})
    names.update({f.name: f.name for f in dataclasses.fields(TrainConfig) if f.name not in nodes})  # the run's own
    return {**names, **FLAT_RENAMES}


def config_value(summary: dict[str, Any], path: str, default: Any = None) -> Any:
    """A setting of a run's ``config``, by its nested path (``"curriculum.xi_q"``).

    Runs written before the config was nested hold it flat; :func:`nested_names` finds the
    setting there under its flat name (``curriculum.iterations`` was ``curriculum_iterations``).

    Examples:
        >>> config_value({"config": {"curriculum": {"xi_q": 0.0}}}, "curriculum.xi_q")
        0.0
        >>> flat = {"config": {"xi_q": 0.0, "batch_size": 256, "curriculum_batch_size": 700}}  # an older config
        >>> config_value(flat, "curriculum.xi_q"), config_value(flat, "curriculum.batch_size")
        (0.0, 700)
    """
    config = summary.get("config", {})
    if not any(isinstance(config.get(node), dict) for node in ("env", "agent", "curriculum")):  # flat
        flat = {nested: name for name, nested in nested_names().items()}.get(path)
        return config.get(flat, default) if flat is not None else default
    node: Any = config
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


@contextmanager
def load_run(run_dir: str | Path, device: str = "cpu", checkpoint: str | Path | None = None) -> Iterator[Run]:
    """Rebuilds a run (maze or Fetch) from its ``summary.json`` and loads its newest checkpoint.

    The run is built in a scratch directory and the checkpoint is read from ``run_dir``,
    so nothing in ``run_dir`` is written: resuming *in* ``run_dir`` would cut
    ``metrics.csv`` and ``curriculum_goals.csv`` back to the checkpoint's step. As in
    training, building seeds torch's and numpy's global RNGs with the run's seed and loading
    restores the checkpoint's RNG state.

    Args:
        run_dir: a finished training run's output directory with a checkpoint.
        device: where to build the modules. Defaults to ``"cpu"``.
        checkpoint: a checkpoint folder of this run to load instead of the newest (a run keeps
            only its last two: copy one aside to read it later). Defaults to the newest.

    Yields:
        The :class:`~torchrl_dicurl.trainers.Run` with trained modules (``run.diffusion``,
        ``run.aim_loss``, ``run.trainer.loss_module``, ...).

    Raises:
        NotARunDirError: ``run_dir`` is not a run dir or has no checkpoint.

    Examples:
        >>> with load_run("runs/umaze_seed0") as run:  # doctest: +SKIP
        ...     goals = run.diffusion.sample(states)
    """
    summary = load_summary(run_dir)
    checkpoint = latest_checkpoint(run_dir) if checkpoint is None else Path(checkpoint)
    if checkpoint is None:
        raise NotARunDirError(f"{run_dir} has no checkpoints/checkpoint-* folder to load modules from")
    if not checkpoint.is_dir():
        raise NotARunDirError(f"checkpoint {checkpoint} is not a folder")
    with tempfile.TemporaryDirectory(prefix="dicurl-viz-") as scratch:
        cfg = _config(summary, scratch, device)
        run = build_run(cfg)
        load_checkpoint(run, checkpoint)
        logger.info("loaded %s at %d env steps", checkpoint, run.trainer.collected_frames)
        yield run


ABLATIONS = {"curriculum.xi_q": "no_q", "curriculum.xi_r": "no_aim"}
"""Eq. 11 weight -> suffix of :func:`run_method` when a curriculum run sets it to 0."""


def run_method(summary: dict[str, Any]) -> str:
    """The method a run stands for: its ``method``, with the Eq. 11 terms it switched off.

    A curriculum run with ``xi_q=0`` or ``xi_r=0`` is one of the paper's Fig. 4 ablations,
    not DiCuRL, so plots and tables keep it apart; the SAC baselines have no Eq. 11.

    Examples:
        >>> run_method({"method": "dicurl", "config": {"curriculum": {"xi_q": 0.0, "xi_r": 1.0}}})
        'dicurl_no_q'
        >>> run_method({"method": "sac", "config": {"xi_q": 0.0}})
        'sac'
    """
    method = summary["method"]
    if not method.startswith("dicurl"):
        return method
    return "_".join([method, *(suffix for key, suffix in ABLATIONS.items() if config_value(summary, key) == 0)])


def run_env(summary: dict[str, Any]) -> str:
    """The task a run stands for: its ``env``, marked when a Fetch run used the standard area.

    A Fetch run with ``goal_area="standard"`` (gymnasium-robotics' own object and goal
    areas) solves another task than the paper's harder one, so plots and tables keep it apart.

    Examples:
        >>> run_env({"env": "FetchPush", "config": {"env": {"goal_area": "standard"}}})
        'FetchPush (standard area)'
        >>> run_env({"env": "FetchPush", "config": {"goal_area": "hard"}})  # an older, flat config
        'FetchPush'
    """
    standard = config_value(summary, "env.goal_area") == "standard"
    return f"{summary['env']} (standard area)" if standard else summary["env"]


def group_runs(run_dirs: Sequence[str | Path]) -> dict[tuple[str, str], list[Path]]:
    """Groups run dirs by ``(run_env, run_method)`` read from their ``summary.json``.

    Examples:
        >>> group_runs(["runs/u0", "runs/u1", "runs/n0"])  # doctest: +SKIP
        {('PointUMaze', 'dicurl'): [PosixPath('runs/u0'), PosixPath('runs/u1')], ...}
    """
    groups: dict[tuple[str, str], list[Path]] = defaultdict(list)
    for run_dir in run_dirs:
        summary = load_summary(run_dir)
        groups[(run_env(summary), run_method(summary))].append(Path(run_dir))
    return dict(groups)


def run_names(run_dirs: Sequence[str | Path]) -> list[str]:
    """Unique file-name prefixes for run dirs: the folder name, with parents if needed.

    Examples:
        >>> run_names(["runs/u/seed0", "runs/n/seed0", "runs/u/seed1"])
        ['u_seed0', 'n_seed0', 'u_seed1']
        >>> run_names(["a/x", "b/y"])
        ['x', 'y']
    """
    parts = [Path(d).resolve().parts for d in run_dirs]
    for depth in range(1, max(len(p) for p in parts) + 1):
        names = ["_".join(p[-depth:]).lstrip("/_") for p in parts]
        if len(set(names)) == len(names):
            return names
    return [f"{name}_{i}" for i, name in enumerate(names)]
