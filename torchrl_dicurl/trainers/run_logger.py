"""The run's one logging channel: a TorchRL logger that also writes the run's CSV tables.

Every number a run reports goes through the ``Trainer``'s logger: scalars to the chosen
TorchRL backend (CSV, TensorBoard or wandb), and the rows of the run's tables --
``metrics.csv`` (one row per evaluation) and ``curriculum_goals.csv`` (the teacher's goals at
each refresh) -- through :meth:`RunLogger.log_rows`. A resumed run cuts a table back to the
rows its checkpoint holds (:meth:`RunLogger.truncate`), so the files agree with the checkpoint.
"""
from __future__ import annotations

import csv
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger, generate_exp_name, get_logger

from torchrl_dicurl.trainers.run_dir import RunDirError

__all__ = ["EPISODES_TABLE", "GOALS_TABLE", "METRICS_TABLE", "RunLogger", "make_logger"]

METRICS_TABLE = "metrics"
"""One row per evaluation (``metrics.csv``)."""
GOALS_TABLE = "curriculum_goals"
"""The teacher's goals at each refresh (``curriculum_goals.csv``)."""
EPISODES_TABLE = "curriculum_episodes"
"""The goal, goal id and success of every finished training episode, and its first and last
achieved goal (``curriculum_episodes.csv``): what any teacher proposed, refresh or not."""


class RunLogger(Logger):
    """A TorchRL :class:`~torchrl.record.loggers.Logger` that forwards to a backend and writes tables.

    Args:
        backend: the TorchRL logger scalars, videos and hyperparameters go to.
        table_dir: where the tables' CSV files are written (the run's output dir).

    Examples:
        >>> import tempfile
        >>> from torchrl.record.loggers import CSVLogger
        >>> out = tempfile.mkdtemp()
        >>> logger = RunLogger(CSVLogger("logs", log_dir=out), out)
        >>> logger.log_rows("metrics", [{"env_steps": 1000, "success_rate": 0.5}])
        >>> logger.log_rows("metrics", [{"env_steps": 2000, "success_rate": 1.0}])
        >>> print(open(f"{out}/metrics.csv").read().strip())
        env_steps,success_rate
        1000,0.5
        2000,1.0
        >>> logger.truncate("metrics", lambda row: int(row["env_steps"]) <= 1000)  # back to a checkpoint
        >>> len(open(f"{out}/metrics.csv").readlines())
        2
    """

    def __init__(self, backend: Logger, table_dir: str | Path) -> None:
        self.backend = backend
        self.table_dir = Path(table_dir)
        self._rows_in_file: dict[str, int] = {}
        super().__init__(exp_name=backend.exp_name, log_dir=str(self.table_dir))

    def _create_experiment(self) -> Any:
        return None

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        self.backend.log_scalar(name, value, step=step)

    def log_video(self, name: str, video: Any, step: int | None = None, **kwargs: Any) -> None:
        self.backend.log_video(name, video, step=step, **kwargs)

    def log_hparams(self, cfg: Any) -> None:
        self.backend.log_hparams(cfg)

    def log_histogram(self, name: str, data: Sequence, **kwargs: Any) -> None:
        self.backend.log_histogram(name, data, **kwargs)

    def __repr__(self) -> str:
        return f"RunLogger(backend={self.backend!r}, table_dir={str(self.table_dir)!r})"

    def table_path(self, table: str) -> Path:
        """The CSV file of ``table``."""
        return self.table_dir / f"{table}.csv"

    def log_rows(self, table: str, rows: Sequence[Mapping[str, Any]]) -> None:
        """Appends ``rows`` to ``table`` (the header comes from the first row ever written).

        A row with a column the file lacks (a run resumed by a version that reports more) adds
        it at the end of the header: the earlier rows get an empty cell there, so no value
        lands under another column's name.

        Examples:
            >>> import tempfile
            >>> from torchrl.record.loggers import CSVLogger
            >>> logger = RunLogger(CSVLogger("logs", log_dir=tempfile.mkdtemp()), tempfile.mkdtemp())
            >>> logger.log_rows("metrics", [{"env_steps": 1000, "success_rate": 0.5}])
            >>> logger.log_rows("metrics", [{"env_steps": 2000, "success_rate": 1.0, "progress": 0.9}])
            >>> print(logger.table_path("metrics").read_text().strip())
            env_steps,success_rate,progress
            1000,0.5,
            2000,1.0,0.9

        Raises:
            RunDirError: the table's file, written before by this logger, is gone (the run's
                folder was deleted or emptied under it: appending would leave a table that
                silently lacks its earlier rows).
        """
        if not rows:
            return
        path = self.table_path(table)
        new_file = not path.exists()
        if new_file and self._rows_in_file.get(table):
            raise RunDirError(f"{path} held {self._rows_in_file[table]} rows and is gone: the run's folder was "
                              "changed while it trained; its tables and checkpoints can no longer be trusted")
        fields = list(rows[0])
        if not new_file:
            fields = self._widen(path, fields)
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, restval="")
            if new_file:
                writer.writeheader()
            writer.writerows(rows)
        self._rows_in_file[table] = self._rows_in_file.get(table, 0) + len(rows)

    @staticmethod
    def _widen(path: Path, fields: list[str]) -> list[str]:
        """The file's header, with the columns of ``fields`` it lacks added (and written) at its end."""
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            header = list(reader.fieldnames or [])
            added = [name for name in fields if name not in header]
            rows = list(reader) if added else []
        if added:
            with path.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=header + added, restval="")
                writer.writeheader()
                writer.writerows(rows)
        return header + added

    def truncate(self, table: str, keep: Callable[[dict[str, str]], bool]) -> None:
        """Rewrites ``table`` with only the rows ``keep`` accepts (a resumed run: the rows a
        crash after the checkpoint left behind would be written again)."""
        path = self.table_path(table)
        if not path.exists():
            return
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            fields, rows = reader.fieldnames, [row for row in reader if keep(row)]
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        self._rows_in_file[table] = len(rows)


def make_logger(kind: str, output_dir: str | Path, exp_name: str | None = None) -> RunLogger:
    """The run's logger: a TorchRL backend (``"csv"``, ``"tensorboard"``, ``"wandb"``) under
    ``output_dir/<exp_name>``, and the run's tables in ``output_dir``.

    Examples:
        >>> import tempfile
        >>> logger = make_logger("csv", tempfile.mkdtemp(), "demo")
        >>> logger.log_scalar("success_rate", 0.5, step=1000)
    """
    exp_name = exp_name or generate_exp_name("DiCuRL", "run")
    return RunLogger(get_logger(kind, logger_name=str(output_dir), experiment_name=exp_name), output_dir)
