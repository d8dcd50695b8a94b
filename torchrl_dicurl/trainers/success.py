"""Success metrics of one run, read from its evaluation history (``summary.json``'s fields).

A run's evaluations (one row per evaluation: ``env_steps`` and ``success_rate``) give:

* :func:`steps_to_success`: the first hit of a level (the paper's Tables 2 and 4 use 1.0
  and 0.3);
* :func:`sustained_success_step`: the first step from which success *stays* at or above a
  level (maze evaluations are nearly binary, and Fetch's hover near 0.8 after their first
  1.0: a first hit alone says nothing about whether the agent keeps it);
* :func:`mean_success_last`: the mean success over the last fraction of the run.

:func:`success_summary` gathers them under the names ``summary.json`` uses.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["mean_success_last", "steps_to_success", "success_summary", "sustained_success_step"]

EPS = 1e-9
SUSTAINED_KEY = "steps_to_sustained_success_0.9"
"""The :func:`success_summary` key of :func:`sustained_success_step` at 0.9 over 5 evaluations."""


def steps_to_success(history: Sequence[dict[str, float]], threshold: float) -> int | None:
    """Env steps of the first evaluation whose success rate reaches ``threshold`` (or None).

    Examples:
        >>> steps_to_success([{"env_steps": 1000, "success_rate": 0.2},
        ...                   {"env_steps": 2000, "success_rate": 0.3}], 0.3)
        2000
    """
    for row in history:
        if row["success_rate"] >= threshold - EPS:
            return int(row["env_steps"])
    return None


def sustained_success_step(history: Sequence[dict[str, float]], level: float = 0.9, consecutive: int = 5,
                           *, run_complete: bool = True) -> int | None:
    """Env steps of the first evaluation from which success stays at or above ``level``.

    "Stays" means for ``consecutive`` evaluations in a row (this one included), or, where
    fewer evaluations follow, through the end of a run that ran its whole budget
    (``run_complete``). A run stopped early has no say about what came after its stop.

    Examples:
        >>> rows = [{"env_steps": 1000 * i, "success_rate": s} for i, s in enumerate([0, 1, 0, 1, 1, 1], 1)]
        >>> sustained_success_step(rows, consecutive=3)
        4000
        >>> sustained_success_step(rows, consecutive=5)  # the rest of the run holds
        4000
        >>> print(sustained_success_step(rows, consecutive=5, run_complete=False))
        None
    """
    if consecutive < 1:
        raise ValueError(f"consecutive must be >= 1, got {consecutive}")
    rates = [row["success_rate"] >= level - EPS for row in history]
    for i in range(len(rates)):
        window = rates[i:i + consecutive]
        if all(window) and (len(window) == consecutive or run_complete):
            return int(history[i]["env_steps"])
    return None


def mean_success_last(history: Sequence[dict[str, float]], fraction: float = 0.1) -> float | None:
    """Mean success rate of the evaluations in the last ``fraction`` of the run's env steps.

    At least the last evaluation counts.

    Examples:
        >>> rows = [{"env_steps": 1000 * i, "success_rate": float(i >= 9)} for i in range(1, 11)]
        >>> mean_success_last(rows)  # 9,000 and 10,000
        1.0
        >>> round(mean_success_last(rows, 0.2), 3)  # 8,000 too
        0.667
    """
    if not history:
        return None
    start = history[-1]["env_steps"] * (1.0 - fraction)
    rates = [row["success_rate"] for row in history if row["env_steps"] >= start - EPS]
    return sum(rates) / len(rates)


def success_summary(history: Sequence[dict[str, float]], *, run_complete: bool) -> dict[str, Any]:
    """``summary.json``'s success fields.

    Args:
        history: the run's evaluations, oldest first.
        run_complete: whether the run ran its whole budget (not stopped at a success).

    Returns:
        ``steps_to_success_0.3`` and ``_1.0`` (first hits), ``steps_to_sustained_success_0.9``
        (:func:`sustained_success_step`, 5 evaluations), ``final_success_rate``,
        ``mean_success_last_10pct`` and ``evaluations``.
    """
    return {
        "steps_to_success_0.3": steps_to_success(history, 0.3),
        "steps_to_success_1.0": steps_to_success(history, 1.0),
        SUSTAINED_KEY: sustained_success_step(history, 0.9, 5, run_complete=run_complete),
        "final_success_rate": history[-1]["success_rate"] if history else None,
        "mean_success_last_10pct": mean_success_last(history, 0.1),
        "evaluations": len(history),
    }
