"""Success-rate curves across seeds (paper Fig. 1 / 17), read from runs' ``metrics.csv``."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import EngFormatter

from torchrl_dicurl.trainers.success import SUSTAINED_KEY, success_summary
from torchrl_dicurl.viz.runs import load_summary


def load_metrics(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Reads a run's ``metrics.csv`` into column arrays.

    Args:
        run_dir: a training run's output directory.

    Returns:
        ``{"env_steps": ..., "success_rate": ..., ...}``.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "metrics.csv").write_text("env_steps,success_rate\\n1000,0.1\\n2000,0.5\\n")
        >>> load_metrics(d)["success_rate"]
        array([0.1, 0.5])
    """
    path = Path(run_dir) / "metrics.csv"
    if not path.exists():
        raise FileNotFoundError(f"no metrics.csv in {run_dir}: is it a training output dir?")
    data = np.genfromtxt(path, delimiter=",", names=True, ndmin=1)
    return {name: np.asarray(data[name], dtype=float) for name in data.dtype.names}


def success_band(run_dirs: Sequence[str | Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and standard deviation of the success rate across runs, at shared eval steps.

    Every point averages the same seeds at the same step (runs may differ in length or
    evaluation period): only the evaluation steps present in every run are kept, except
    that a run whose last evaluation reached success 1.0 (one ended by ``stop_at_success``)
    counts as solved from then on, so it does not cut the others' curves short.

    Returns:
        ``(env_steps, mean, std)``.

    Examples:
        >>> steps, mean, std = success_band(["run_seed0", "run_seed1"])  # doctest: +SKIP
    """
    runs = [load_metrics(d) for d in run_dirs]
    solved = [r["success_rate"][-1] >= 1.0 for r in runs]
    steps = np.unique(np.concatenate([r["env_steps"] for r in runs]))
    for run, is_solved in zip(runs, solved):
        beyond = steps > run["env_steps"][-1] if is_solved else np.zeros_like(steps, dtype=bool)
        steps = steps[np.isin(steps, run["env_steps"]) | beyond]
    rates = np.stack([_success_at(run, steps) for run in runs])
    return steps, rates.mean(axis=0), rates.std(axis=0)


def sustained_steps(run_dirs: Sequence[str | Path]) -> list[int | None]:
    """Each run's first step from which test success stays at 0.9 or more (5 evaluations).

    The value ``summary.json`` records; for a run that records none (one still going, or one
    older than the field) it is computed from ``metrics.csv`` as for a run stopped early, so
    what came after its last evaluation is not assumed. ``None``: never sustained.

    Examples:
        >>> import json, tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> rates = [0, 1, 0.9, 1, 1, 1, 0.5]
        >>> _ = (d / "metrics.csv").write_text("env_steps,success_rate\\n" + "".join(
        ...     f"{1000 * i},{r}\\n" for i, r in enumerate(rates, 1)))
        >>> _ = (d / "summary.json").write_text(json.dumps({"env": "PointUMaze", "method": "dicurl", "seed": 0}))
        >>> sustained_steps([d])  # a summary without the field: from metrics.csv
        [2000]
    """
    found = []
    for run_dir in run_dirs:
        summary = load_summary(run_dir)
        if SUSTAINED_KEY in summary:
            found.append(summary[SUSTAINED_KEY])
            continue
        metrics = load_metrics(run_dir)
        history = [{"env_steps": s, "success_rate": r} for s, r in zip(metrics["env_steps"], metrics["success_rate"])]
        found.append(success_summary(history, run_complete=False)[SUSTAINED_KEY])
    return found


def _success_at(run: dict[str, np.ndarray], steps: np.ndarray) -> np.ndarray:
    """The run's success rate at ``steps``, held at its last value past its end."""
    index = np.searchsorted(run["env_steps"], steps).clip(max=len(run["env_steps"]) - 1)
    return run["success_rate"][index]


def plot_success_curves(
    groups: dict[str, Sequence[str | Path]],
    ax: plt.Axes | None = None,
    title: str | None = None,
) -> plt.Axes:
    """Draws one mean curve with a +-1 std band per group of runs (a method's seeds).

    A triangle on the curve marks each seed's :func:`sustained_steps` (where its success
    starts to hold at 0.9 or more), and the legend counts those seeds: a first hit that falls
    back is visible as a curve without a mark.

    Args:
        groups: label -> run directories (one per seed).
        ax: axes to draw on; a new figure if omitted.
        title: axes title.

    Returns:
        The axes.

    Examples:
        >>> ax = plot_success_curves({"DiCuRL": ["runs/u0", "runs/u1"]})  # doctest: +SKIP
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 3.5))
    for label, run_dirs in groups.items():
        steps, mean, std = success_band(run_dirs)
        held = [step for step in sustained_steps(run_dirs) if step is not None]
        (line,) = ax.plot(steps, mean, label=f"{label} ({len(run_dirs)} seed{'s' * (len(run_dirs) != 1)}, {len(held)} held >= 0.9)")
        ax.fill_between(steps, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), alpha=0.25, color=line.get_color())
        if held:  # where each seed's success starts to hold, on the mean curve
            ax.plot(held, np.interp(held, steps, mean), "v", color=line.get_color(), markersize=7,
                    markeredgecolor="black")
    ax.set_xlabel("env steps")
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 150k, not 150000: long runs' ticks stay apart
    ax.set_ylabel("test success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")  # curves that never rise fill the lower right
    if title:
        ax.set_title(title)
    return ax
