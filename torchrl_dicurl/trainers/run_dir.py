"""A run's output directory: whose run it holds, and checkpoints that prove they are whole.

* :func:`claim_output_dir` -- the resolved config is stored with the run (``run.json``); a
  rerun into the same directory with a config that differs in anything but how the run is
  managed (``total_steps``, ``device``, logging, ...) is refused, naming the differing keys;
  ``resume=false`` moves the old run aside instead of mixing two runs in one folder.
* :class:`VerifiedCheckpointRotation` -- TorchRL's rotation, keeping the last two
  checkpoints, each with a SHA-256 per file and synced to disk before it counts; on load a
  damaged newest checkpoint is reported by name and the older one is used.
"""
from __future__ import annotations

import errno
import hashlib
import json
import logging
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from torchrl.checkpoint import Checkpoint, CheckpointRotation

logger = logging.getLogger(__name__)

__all__ = ["RunDirError", "VerifiedCheckpointRotation", "claim_output_dir", "config_differences", "write_atomically"]

IDENTITY_FILE = "run.json"
CHECKSUM_FILE = "sha256.json"
MANAGEMENT_KEYS = frozenset({
    "total_steps", "output_dir", "device", "num_threads", "progress_bar", "logger", "checkpoint_every_steps",
    "resume", "stop_at_success", "stop_margin_steps",
})
"""Settings that say how a run is managed, not what it is: changing them continues the run."""


class RunDirError(RuntimeError):
    """An output directory holds another run, or no checkpoint in it can be trusted."""


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in values.items():
        if isinstance(value, dict) and value and key != "kwargs":
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def config_differences(stored: dict[str, Any], wanted: dict[str, Any],
                       defaults: dict[str, Any] | None = None) -> dict[str, tuple[Any, Any]]:
    """``{key: (stored, wanted)}`` for every setting that makes two configs different runs.

    A setting the stored config lacks (one added to the library since that run began) is
    no difference when the wanted value is its default in ``defaults``: new settings
    default to the behaviour they were added beside.

    Examples:
        >>> config_differences({"seed": 0, "total_steps": 10, "env": {"name": "PointUMaze"}},
        ...                    {"seed": 5, "total_steps": 99, "env": {"name": "PointNMaze"}})
        {'env.name': ('PointUMaze', 'PointNMaze'), 'seed': (0, 5)}
        >>> config_differences({"seed": 0}, {"seed": 0, "new": 1}, defaults={"new": 1})
        {}
    """
    old, new, default = _flatten(stored), _flatten(wanted), _flatten(defaults or {})
    keys = sorted((old.keys() | new.keys()) - MANAGEMENT_KEYS)
    added_at_default = {key for key in new.keys() - old.keys() if key in default and new[key] == default[key]}
    return {key: (old.get(key), new.get(key)) for key in keys
            if old.get(key) != new.get(key) and key not in added_at_default}


def claim_output_dir(output_dir: str | Path, config: dict[str, Any], *, resume: bool = True,
                     defaults: dict[str, Any] | None = None) -> Path:
    """Makes ``output_dir`` this run's: refuses another run's folder, or moves it aside.

    Args:
        output_dir: the run's output directory (created if missing).
        config: the run's resolved config as plain dicts (``portable_config(cfg)``).
        resume: ``False`` moves what an earlier run wrote there to ``<output_dir>.previous-<n>``
            (Hydra's ``.hydra/`` and job log stay) and starts there afresh.
        defaults: every setting's default, in ``config``'s shape (see :func:`config_differences`).

    Returns:
        ``Path(output_dir)``.

    Raises:
        RunDirError: the folder holds a run whose config differs in a setting that matters.

    Examples:
        >>> import tempfile
        >>> out = Path(tempfile.mkdtemp()) / "run"
        >>> _ = claim_output_dir(out, {"seed": 0})
        >>> _ = claim_output_dir(out, {"seed": 0, "total_steps": 9})  # extending the same run
        >>> claim_output_dir(out, {"seed": 5})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
            ...
        torchrl_dicurl.trainers.run_dir.RunDirError: ... holds another run (seed: 0 there, 5 asked)....
        >>> _ = claim_output_dir(out, {"seed": 5}, resume=False)  # the seed-0 run moves aside
        >>> sorted(p.name for p in out.parent.iterdir())
        ['run', 'run.previous-1']
    """
    output_dir = Path(output_dir)
    identity = output_dir / IDENTITY_FILE
    output_dir.mkdir(parents=True, exist_ok=True)
    if not resume and _run_files(output_dir):
        aside = _free_name(output_dir)
        aside.mkdir()
        for entry in _run_files(output_dir):
            entry.rename(aside / entry.name)
        logger.warning("resume=false: the run that was in %s moved to %s", output_dir, aside)
    if identity.exists():
        differences = config_differences(json.loads(identity.read_text())["config"], config, defaults)
        if differences:
            listed = "; ".join(f"{key}: {old!r} there, {new!r} asked" for key, (old, new) in differences.items())
            raise RunDirError(
                f"{output_dir} holds another run ({listed}). Resuming it with these settings would mix "
                "two runs; choose another output_dir, or pass resume=false to move that run aside."
            )
    elif _run_files(output_dir):
        logger.warning("%s holds files but no %s: treating them as this run's", output_dir, IDENTITY_FILE)
    write_atomically(identity, json.dumps({"config": config}, indent=2))
    return output_dir


def _run_files(output_dir: Path) -> list[Path]:
    """What a run wrote in ``output_dir``; Hydra's own files (``.hydra/``, the job log) stay."""
    return [entry for entry in output_dir.iterdir() if entry.name != ".hydra" and entry.suffix != ".log"]


def _free_name(output_dir: Path) -> Path:
    n = 1
    while (aside := output_dir.with_name(f"{output_dir.name}.previous-{n}")).exists():
        n += 1
    return aside


def write_atomically(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` so that a crash leaves the old file or the new one, whole."""
    staging = path.with_name(f".{path.name}.tmp")
    with staging.open("w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    staging.replace(path)


class VerifiedCheckpointRotation(CheckpointRotation):
    """TorchRL's checkpoint rotation with checksums, ``fsync`` and a fallback to the older one.

    Every saved checkpoint gets ``sha256.json`` (one digest per file), written and synced
    after its files are synced: a checkpoint without it was cut short. :meth:`latest_verified`
    returns the newest checkpoint whose files match their digests, logging each damaged one
    by name. :meth:`remove_staging_leftovers` removes the folders interrupted saves left
    behind (the trainer calls it at start). A full disk is reported as such; the previous
    checkpoint stays.

    Args:
        directory: where checkpoints live.
        keep_last: checkpoints kept. Defaults to 2 (one to fall back to).

    Examples:
        >>> import tempfile
        >>> from torchrl.checkpoint import Checkpoint
        >>> rotation = VerifiedCheckpointRotation(tempfile.mkdtemp())
        >>> first = rotation.save(Checkpoint(value={"step": 1}), step=1)
        >>> second = rotation.save(Checkpoint(value={"step": 2}), step=2)
        >>> rotation.latest_verified() == second
        True
        >>> next(p for p in second.rglob("*") if p.is_file() and p.name != "sha256.json").write_text("garbage")
        7
        >>> rotation.latest_verified() == first  # the damaged newest one is skipped
        True
    """

    def __init__(self, directory: str | Path, *, keep_last: int = 2, **kwargs: Any) -> None:
        super().__init__(directory, keep_last=keep_last, **kwargs)

    def remove_staging_leftovers(self) -> None:
        """Removes the ``.<name>.stage-*`` folders interrupted saves left behind."""
        if self.directory.is_dir():
            for stage in self.directory.glob(".*.stage-*"):
                shutil.rmtree(stage, ignore_errors=True)
                logger.info("removed an interrupted checkpoint save: %s", stage)

    def save(self, checkpoint: Checkpoint, *, step: int, **kwargs: Any) -> Path:
        try:
            path = super().save(checkpoint, step=step, **kwargs)
            _sync_and_sign(path)
        except OSError as error:
            self.remove_staging_leftovers()
            if error.errno == errno.ENOSPC:
                kept = self.latest_verified()
                raise RunDirError(
                    f"the disk holding {self.directory} is full: the checkpoint at step {step} was not "
                    f"written; the last good one is {kept}"
                ) from error
            raise
        return path

    def latest_verified(self) -> Path | None:
        """The newest checkpoint whose files all match their digests (``None``: none is whole)."""
        for path in reversed(self.checkpoints()):
            problem = checkpoint_problem(path)
            if problem is None:
                return path
            logger.error("checkpoint %s is damaged (%s): falling back to an older one", path, problem)
        return None


def _files(path: Path) -> Iterator[Path]:
    return (file for file in sorted(path.rglob("*")) if file.is_file() and file.name != CHECKSUM_FILE)


def _digest(file: Path) -> str:
    digest = hashlib.sha256()
    with file.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _sync_and_sign(path: Path) -> None:
    """fsyncs every file of a saved checkpoint, then writes (and syncs) their digests."""
    digests = {}
    for file in _files(path):
        with file.open("rb") as f:
            os.fsync(f.fileno())
        digests[file.relative_to(path).as_posix()] = _digest(file)
    write_atomically(path / CHECKSUM_FILE, json.dumps(digests, indent=1))
    directory = os.open(path, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def checkpoint_problem(path: Path) -> str | None:
    """What is wrong with a checkpoint (``None``: every file matches its digest)."""
    signed = path / CHECKSUM_FILE
    if not signed.exists():
        return f"no {CHECKSUM_FILE}: its save was cut short or it predates checksums"
    digests = json.loads(signed.read_text())
    present = {file.relative_to(path).as_posix(): file for file in _files(path)}
    for name, digest in digests.items():
        if name not in present:
            return f"{name} is missing"
        if _digest(present[name]) != digest:
            return f"{name} does not match its checksum"
    return None
