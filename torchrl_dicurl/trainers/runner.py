"""Running an assembled run: resume from its checkpoint, train, summarise, stop cleanly.

:func:`train` builds a run from its config (:func:`~torchrl_dicurl.trainers.assemble.build_run`)
and trains it with checkpoint/resume, writing ``metrics.csv`` and ``summary.json``. The Hydra
scripts ``examples/train_dicurl.py`` and ``examples/train_fetch.py`` are thin shells around it.
"""
from __future__ import annotations

import json
import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from torchrl.checkpoint import CheckpointError
from torchrl.trainers import Trainer

from torchrl_dicurl.trainers.assemble import Run, build_run
from torchrl_dicurl.trainers.config import TrainConfig, portable_config
from torchrl_dicurl.trainers.provenance import PROVENANCE_FILE, read_segments, recorded_segment
from torchrl_dicurl.trainers.run_dir import RunDirError, VerifiedCheckpointRotation
from torchrl_dicurl.trainers.run_logger import EPISODES_TABLE, GOALS_TABLE, METRICS_TABLE
from torchrl_dicurl.trainers.success import success_summary

EPISODE_COMPONENT = "trainer_module.episode_in_progress"
"""The checkpoint component of :class:`~torchrl_dicurl.trainers.hooks.EpisodeInProgress`."""

logger = logging.getLogger(__name__)

__all__ = ["config_from_hydra", "load_checkpoint", "main_from_cli", "resume_if_possible", "stop_on_signals",
           "summarize", "train", "train_run"]



def summarize(run: Run) -> dict[str, Any]:
    """The run's ``summary.json`` content: first hits of 0.3 and 1.0, sustained success, final
    and late success (:func:`~torchrl_dicurl.trainers.success.success_summary`), time, and
    what each segment of the run ran on (:mod:`~torchrl_dicurl.trainers.provenance`)."""
    history = run.evaluation.history
    return {
        "env": run.cfg.env.name,
        "method": run.cfg.method,
        "seed": run.cfg.seed,
        "env_steps": run.trainer.collected_frames,
        "budget_steps": run.cfg.total_steps,
        **success_summary(history, run_complete=run.trainer.collected_frames >= run.cfg.total_steps),
        "wall_clock_s": run.evaluation.wall_clock(),
        "segments": read_segments(run.cfg.output_dir),
        "config": portable_config(run.cfg),
    }


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_signals(trainer: Trainer) -> Iterator[list[str]]:
    """Ctrl-C or ``kill`` asks the trainer to stop at the end of its current batch.

    TorchRL's ``Trainer`` then saves a forced checkpoint and leaves its loop. Raising
    KeyboardInterrupt from the signal handler instead would unwind through whatever runs at
    that instant (a context manager mid-``__exit__``, a half-written tensordict) and can
    end the process before any checkpoint is written. A second signal stops at once,
    without saving.

    Yields:
        The names of the signals received (empty if none came).

    Examples:
        >>> with stop_on_signals(run.trainer) as received:  # doctest: +SKIP
        ...     run.trainer.train()
    """
    received: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield received  # signal handlers can only be set from the main thread
        return

    def handler(signum, frame):
        if received:
            raise KeyboardInterrupt
        received.append(signal.Signals(signum).name)
        logger.warning("%s: stopping after the current batch and saving a checkpoint (again to abort)", received[0])
        trainer.request_stop(received[0])

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def resume_if_possible(run: Run) -> bool:
    """Loads the newest whole checkpoint of the run's output dir; else starts the run clean.

    A damaged newest checkpoint is reported by name and the older one is used. The episode
    the checkpoint cut goes on where it was (:class:`~torchrl_dicurl.trainers.hooks.EpisodeInProgress`;
    envs that cannot save their state end it there instead). Starting
    clean (no checkpoint yet, e.g. after a kill before the first one) empties the run's
    tables and removes a stale ``summary.json`` and ``provenance.json``, so nothing of an earlier
    attempt remains.

    Raises:
        RunDirError: checkpoints exist but none of them is whole.
    """
    rotation = VerifiedCheckpointRotation(run.checkpoint_dir)
    if not rotation.checkpoints():
        _start_clean(run)
        return False
    latest = rotation.latest_verified()
    if latest is None:
        raise RunDirError(
            f"no checkpoint in {run.checkpoint_dir} is whole (see the errors above); "
            "rerun with resume=false to move this run aside and start over"
        )
    load_checkpoint(run, latest)
    logger.info("resumed from %s at %d env steps", latest, run.trainer.collected_frames)
    return True


def load_checkpoint(run: Run, path: Path) -> None:
    """Loads one checkpoint into the run, also one written before episodes were checkpointed.

    Those (before commit 14674bf) lack the ``episode_in_progress`` component: they are loaded
    without it, and the episode they cut is ended (:class:`~torchrl_dicurl.trainers.hooks.EpisodeInProgress`).

    Raises:
        CheckpointError: the checkpoint lacks any other component, or does not fit the run.
    """
    try:
        run.trainer.load_from_file(path)
    except CheckpointError as error:
        missing = set(error.result.missing) if error.result is not None else set()
        if run.episode is None or missing != {EPISODE_COMPONENT} or error.result.incompatible:
            raise
        run.trainer.load_from_file(path, strict="ignore")
        run.episode.load_state_dict({})


def _start_clean(run: Run) -> None:
    for table in (METRICS_TABLE, GOALS_TABLE, EPISODES_TABLE):
        run.trainer.logger.truncate(table, lambda row: False)
    for stale in ("summary.json", PROVENANCE_FILE):
        Path(run.cfg.output_dir, stale).unlink(missing_ok=True)


def train(cfg: TrainConfig) -> dict[str, Any]:
    """Trains one run to ``cfg.total_steps`` env steps, resuming from its last checkpoint.

    Ctrl-C or ``kill`` (SIGINT / SIGTERM) stops at the end of the current batch, saves a
    checkpoint and raises KeyboardInterrupt (no ``summary.json``: the run is unfinished);
    the next call with the same ``output_dir`` continues from it with the replay buffer,
    curriculum, optimisers and RNG state restored.

    Args:
        cfg: the run's settings.

    Returns:
        The summary also written to ``summary.json``.

    Examples:
        >>> summary = train(compose_config("train_dicurl", ["total_steps=2000", "output_dir=/tmp/run"]))  # doctest: +SKIP
        >>> summary["final_success_rate"]  # doctest: +SKIP
    """
    return train_run(build_run(cfg))


def train_run(run: Run) -> dict[str, Any]:
    """Resumes (if possible), trains and summarises an assembled run (see :func:`train`).

    Examples:
        >>> summary = train_run(build_run(cfg))  # doctest: +SKIP
    """
    cfg = run.cfg
    resume_if_possible(run)
    # a finished run resumed again would otherwise collect one more batch
    if run.trainer.collected_frames < cfg.total_steps and not run.evaluation.reached_stop():
        with recorded_segment(cfg.output_dir, lambda: run.trainer.collected_frames), \
                stop_on_signals(run.trainer) as received:
            run.trainer.train()
        if received:
            raise KeyboardInterrupt(f"{received[0]} at {run.trainer.collected_frames} env steps; checkpoint saved")
    summary = summarize(run)
    Path(cfg.output_dir, "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def config_from_hydra(cfg: Any) -> TrainConfig:
    """The run config of a Hydra job, from the example scripts' composed ``DictConfig``.

    In a multirun (``-m seed=0,1,2``) every job would otherwise get the same default
    ``output_dir`` and resume the previous job's checkpoint; a job whose ``output_dir`` was
    left at its config's default writes into its own job folder (``hydra.sweep.dir/subdir``)
    instead. An ``output_dir`` given on the command line (as
    ``benchmarks/sample_efficiency.py run`` gives one per job) is kept.

    Args:
        cfg: the composed Hydra config of the job.

    Returns:
        The validated :class:`~torchrl_dicurl.trainers.TrainConfig`.

    Examples:
        >>> config_from_hydra(cfg)  # inside a @hydra.main function  # doctest: +SKIP
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(cfg, resolve=True)
    hydra_cfg = HydraConfig.get()
    given = any(o.split("=", 1)[0].lstrip("+~") == "output_dir" for o in hydra_cfg.overrides.task)
    if hydra_cfg.mode == RunMode.MULTIRUN and not given:
        values["output_dir"] = hydra_cfg.runtime.output_dir
    return TrainConfig(**values)


def main_from_cli(train_fn: Callable[[TrainConfig], dict[str, Any]], config: TrainConfig) -> None:
    """What the Hydra example scripts do with their config: train, log the outcome, and exit
    with status 130 after an interrupt (the checkpoint is saved; the same command resumes).

    Examples:
        >>> main_from_cli(train, compose_config("train_dicurl", overrides))  # doctest: +SKIP
    """
    log = logging.getLogger("__main__")
    try:
        summary = train_fn(config)
    except KeyboardInterrupt as stop:
        log.warning("%s: run the same command again to resume", stop)
        sys.exit(130)
    log.info(
        "done: %d env steps, final success %.2f, steps to success 1.0: %s (summary in %s/summary.json)",
        summary["env_steps"], summary["final_success_rate"] or 0.0,
        summary["steps_to_success_1.0"], config.output_dir,
    )
