"""What each stretch of a run ran on: the code's commit, the versions, the machine and its load.

A long run is trained in segments: started, stopped by a signal or a reboot, resumed, perhaps on
another machine or at a later commit. Its wall clock and steps per second mean little without
knowing on what each segment ran (two machines of one kind can differ twofold in speed), so
:func:`recorded_segment` keeps one entry per segment in the run's ``provenance.json``, and
``summary.json`` repeats them under ``"segments"``. A segment cut by a kill or a reboot keeps
its start and has ``to_env_steps`` ``None``. No path is recorded: committed runs hold relative
paths only.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch

from torchrl_dicurl.trainers.run_dir import write_atomically

PROVENANCE_FILE = "provenance.json"
PACKAGES = ("torchrl_dicurl", "torch", "torchrl", "tensordict", "mujoco", "gymnasium-robotics")
"""The distributions whose versions a segment records (``None`` where one is not installed)."""

__all__ = ["PROVENANCE_FILE", "code_commit", "machine", "read_segments", "recorded_segment"]


def code_commit(package_dir: Path = Path(__file__).resolve().parents[1]) -> dict[str, Any]:
    """The git commit the library runs from, and whether tracked files differ from it.

    Only a checkout whose top level holds this very package counts (a package installed into a
    virtual environment inside some other repository is not that repository's code).

    Returns:
        ``{"commit": sha, "uncommitted_changes": bool}``, both ``None`` outside such a checkout.

    Examples:
        >>> sorted(code_commit())
        ['commit', 'uncommitted_changes']
    """
    package_dir = package_dir.resolve()
    unknown = {"commit": None, "uncommitted_changes": None}

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True, text=True,
                              timeout=30, check=True).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() / package_dir.name != package_dir:
            return unknown
        return {"commit": git("rev-parse", "HEAD"),
                "uncommitted_changes": bool(git("status", "--porcelain", "--untracked-files=no"))}
    except (OSError, subprocess.SubprocessError):  # no git, or not a checkout
        return unknown


def machine() -> dict[str, Any]:
    """The CPU model, logical CPUs, torch's threads, the GPU (if CUDA is up) and the platform.

    Examples:
        >>> machine()["logical_cpus"] == os.cpu_count()
        True
    """
    return {
        "cpu": _cpu_model(),
        "logical_cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "gpu": torch.cuda.get_device_name() if torch.cuda.is_available() else None,
        "platform": platform.platform(),
    }


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def _versions() -> dict[str, str | None]:
    found = {}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    found["torch"] = torch.__version__  # with its build (``+cpu``, ``+cu130``), which metadata drops
    return found


def _load_average() -> list[float] | None:
    try:
        return [round(load, 2) for load in os.getloadavg()]
    except (OSError, AttributeError):  # not on every platform
        return None


def read_segments(output_dir: str | Path) -> list[dict[str, Any]]:
    """The run's recorded segments, oldest first (empty for a run from before they were kept).

    Examples:
        >>> read_segments("no/such/run")
        []
    """
    path = Path(output_dir) / PROVENANCE_FILE
    return json.loads(path.read_text())["segments"] if path.is_file() else []


def _write_segments(output_dir: Path, segments: list[dict[str, Any]]) -> None:
    write_atomically(output_dir / PROVENANCE_FILE, json.dumps({"segments": segments}, indent=2))


@contextmanager
def recorded_segment(output_dir: str | Path, env_steps: Callable[[], int]) -> Iterator[None]:
    """Records one stretch of training in ``output_dir/provenance.json``.

    On entry it appends the segment's start (env steps, UTC time, commit, versions, machine,
    load average); on exit, also after an exception or an interrupt, its end (env steps, wall
    clock, load average). Only a kill that skips Python's unwinding leaves the end unrecorded.

    Args:
        output_dir: the run's folder (made if missing).
        env_steps: returns the run's env steps so far (read at entry and at exit).

    Examples:
        >>> import tempfile
        >>> run_dir, steps = tempfile.mkdtemp(), [0]
        >>> with recorded_segment(run_dir, lambda: steps[0]):
        ...     steps[0] = 500  # training
        >>> [(s["from_env_steps"], s["to_env_steps"]) for s in read_segments(run_dir)]
        [(0, 500)]
    """
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    segments = read_segments(output_dir)
    segment = {
        "from_env_steps": env_steps(),
        "to_env_steps": None,
        "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_clock_s": None,
        **code_commit(),
        "versions": _versions(),
        "machine": machine(),
        "load_average_start": _load_average(),
        "load_average_end": None,
    }
    _write_segments(output_dir, [*segments, segment])
    started = time.perf_counter()
    try:
        yield
    finally:
        segment.update(to_env_steps=env_steps(), wall_clock_s=round(time.perf_counter() - started, 1),
                       load_average_end=_load_average())
        _write_segments(output_dir, [*segments, segment])
