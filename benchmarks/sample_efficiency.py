"""Sample efficiency: the paper's Tables 2 and 4 (env steps to test success 1.0 and 0.3).

Two subcommands, one for each end of the benchmark:

    python benchmarks/sample_efficiency.py run --methods dicurl,sac --envs PointUMaze --seeds 0,1,2 --root outputs/se \
        agent.hidden_dim=256 curriculum.iterations=50
    python benchmarks/sample_efficiency.py table outputs/se --out benchmarks/results/sample_efficiency

``run`` launches the method x env x seed grid as one Hydra multirun of
``examples/train_dicurl.py`` (Hydra's joblib launcher on this machine, its submitit launcher on
SLURM); job ``(env, method, seed)`` writes into ``ROOT/<env>/<method>/seed<seed>``, and running
the same command again resumes every unfinished job from its checkpoint. A grid of Fetch tasks
(``--envs FetchPush,FetchPickAndPlace --methods ddpg_her,hgg,dicurl``, Fig. 16) runs
``examples/train_fetch.py`` the same way, with the same ``method=`` override. The overrides
after the options are :class:`~torchrl_dicurl.trainers.TrainConfig`'s nested names
(``agent.hidden_dim=256``, ``curriculum.xi_q=0``); every job's config is composed, and refused
with its bad settings named, before anything is launched.
``table`` reads the finished runs' ``summary.json`` and writes Table 2 and Table 4 with the
paper's numbers beside ours, the per-seed table and the success curves (Markdown, CSV and PNG);
``--windows STEPS`` adds the test success per window of STEPS env steps, per (env, method).
It reads the nested configs of today's runs and the flat ones of runs written before the config
was nested (``benchmarks/results/``).
"""
from __future__ import annotations

import argparse
import csv
import datetime
import importlib.util
import json
import logging
import math
import shlex
import statistics
import subprocess
import sys
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from paper_numbers import ENVS, METHOD_TO_PAPER, NOTES, PAPER_BUDGET, PAPER_SEEDS, PAPER_STEPS_TO_SUCCESS, PAPER_TABLE

logger = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[1]
TRAIN_SCRIPT = REPO / "examples" / "train_dicurl.py"
"""The mazes' training script (Hydra config ``train_dicurl``)."""
FETCH_TRAIN_SCRIPT = REPO / "examples" / "train_fetch.py"
"""The Fetch tasks' training script (Hydra config ``train_fetch``); it takes ``method=`` too."""

LAUNCHERS = {"joblib": "joblib", "slurm": "dicurl_slurm", "submitit_local": "submitit_local"}
"""``--launcher`` choice -> ``hydra/launcher`` config. ``dicurl_slurm``
(``torchrl_dicurl/configs/hydra/launcher/``) extends submitit's ``submitit_slurm``;
``submitit_local`` runs the same submitit path as local processes, to try it without a cluster."""

LAUNCHER_PLUGINS = {
    "joblib": "hydra_plugins.hydra_joblib_launcher",
    "slurm": "hydra_plugins.hydra_submitit_launcher",
    "submitit_local": "hydra_plugins.hydra_submitit_launcher",
}
GRID_KEYS = ("method", "env", "env.name", "seed", "output_dir")
"""Overrides that ``run`` sets itself from its options (``env=`` selects the task's config
group; ``env.name`` would train another task than the folder says)."""

LAYOUT = "${env.name}/${method}/seed${seed}"
"""One job's folder under the grid's root, as a Hydra interpolation of the job's config."""

FLAT_DROPPED = {"distance_threshold": "a run's success radius is its env's own distance_threshold"}
"""Settings of the flat configs that have no nested name."""

LOCAL_DEFAULTS = {"num_threads": "1", "progress_bar": "false"}
"""Overrides added to local (joblib) grids unless given: seeds share the cores side by side."""

SUBMITIT_DEFAULTS = {"num_threads": "2", "progress_bar": "false"}
"""Overrides added to submitit grids unless given: threads = ``cpus_per_task`` of ``dicurl_slurm``."""

THRESHOLDS = (1.0, 0.3)
"""Success rates of Table 2 and Table 4, in that order."""

METHOD_LABELS = {
    "dicurl": "DiCuRL", "dicurl_st": "DiCuRL (s_T)", "dicurl_no_q": "DiCuRL, no Q in Eq. 11 (xi_q=0)",
    "dicurl_no_aim": "DiCuRL, no AIM in Eq. 11 (xi_r=0)", "sac": "SAC + HER + AIM", "sac_random_start": "SAC + HER + AIM (random start)",
    "plain_sac": "SAC (Fig. 5: sparse reward, no HER)",
    "ddpg_her": "DDPG + HER (Fetch)", "hgg": "HGG + DDPG (Fetch)",
    "uniform": "uniform goals (SAC + HER + AIM)", "alp_gmm": "ALP-GMM", "acl": "ACL", "currot": "CURROT", "plr": "PLR",
    "goal_gan": "GoalGAN", "vds": "VDS", "gradient": "GRADIENT", "outpace": "OUTPACE",
    "sb3_ddpg_her": "SB3 DDPG + HER (peer: the HER paper's values)", "sb3_tqc_her": "SB3 TQC + HER (peer: rl-zoo3)",
}

NOT_RUN = "—"


class UsageError(ValueError):
    """Arguments the CLI refuses with a message rather than a traceback."""


# ----------------------------------------------------------------------------- run


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def _is_sweep(override: str) -> bool:
    """Whether a ``key=value`` override sweeps several values (``xi_q=0,10``)."""
    value = override.split("=", 1)[-1].strip()
    return "," in value and value[:1] not in "[{'\"" and not value.startswith(("range(", "choice(", "interval("))


def check_overrides(overrides: Sequence[str]) -> None:
    """Refuses pass-through overrides that would clash with the grid's own layout.

    The grid's ``method``, ``env``, ``seed`` and ``output_dir`` come from the options; a
    second sweep (``curriculum.xi_q=0,10``) would send two settings of the same (env, method,
    seed) into one folder, where the second resumes the first's checkpoint: use one ``--root``
    per setting. A flat setting name of the configs before they were nested (``hidden_dim``)
    is refused with its nested name (``agent.hidden_dim``).

    Raises:
        UsageError: an override sets a grid key, sweeps a non-Hydra key or uses a flat name.

    Examples:
        >>> check_overrides(["total_steps=200", "agent.hidden_dim=256", "hydra.launcher.n_jobs=2"])
        >>> for override in ("curriculum.xi_q=0,10", "curriculum_iterations=50"):
        ...     try:
        ...         check_overrides([override])
        ...     except UsageError as error:
        ...         print(error)
        curriculum.xi_q=0,10 sweeps several values into the same run folders; run one grid per setting, each with its own --root
        curriculum_iterations=50: the settings are nested by concern now: curriculum.iterations=50
    """
    from torchrl_dicurl.viz.runs import nested_names

    renamed = nested_names()
    for override in overrides:
        key = _override_key(override)
        new_key = key if key in GRID_KEYS else renamed.get(key, key)
        if new_key in GRID_KEYS:
            named = key if new_key == key else f"{key} (now {new_key})"
            raise UsageError(f"{override}: {named} is set by the grid options (--methods, --envs, --seeds, --root)")
        if key in FLAT_DROPPED:
            raise UsageError(f"{override}: {key} is no longer a setting: {FLAT_DROPPED[key]}")
        if new_key != key:
            value = override.split("=", 1)[-1]
            raise UsageError(f"{override}: the settings are nested by concern now: {new_key}={value}")
        if not key.startswith("hydra") and _is_sweep(override):
            raise UsageError(
                f"{override} sweeps several values into the same run folders; "
                "run one grid per setting, each with its own --root"
            )


def check_jobs(config_name: str, methods: Sequence[str], envs: Sequence[str], overrides: Sequence[str]) -> None:
    """Composes every (env, method) job's config as its training script will, so that a bad
    setting (a typo, a value out of range, ``method=hgg`` with the mazes' SAC) is refused
    before anything is launched rather than once per job.

    Raises:
        UsageError: naming the job and what is wrong with its config.

    Examples:
        >>> check_jobs("train_dicurl", ["dicurl", "sac"], ["PointUMaze"], ["agent.hidden_dim=64"])
        >>> try:
        ...     check_jobs("train_dicurl", ["dicurl"], ["PointUMaze"], ["curriculum.xi_q=-1"])
        ... except UsageError as error:
        ...     print(error)
        method=dicurl env=PointUMaze: curriculum.xi_q must be >= 0, got -1.0
    """
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from torchrl_dicurl.trainers import compose_config

    settings = [o for o in overrides if not _override_key(o).startswith("hydra")]
    for env in envs:
        for method in methods:
            try:
                compose_config(config_name, [f"method={method}", f"env={env}", *settings])
            except (HydraException, OmegaConfBaseException, ValueError) as error:
                cause = f" ({error.__cause__})" if error.__cause__ is not None else ""
                raise UsageError(f"method={method} env={env}: {error}{cause}") from error


def _with_defaults(overrides: Sequence[str], defaults: dict[str, str]) -> list[str]:
    given = {_override_key(o) for o in overrides}
    return [f"{key}={value}" for key, value in defaults.items() if key not in given] + list(overrides)


def grid_script(envs: Sequence[str]) -> tuple[Path, str]:
    """The training script of a grid over ``envs`` and its Hydra config's name.

    Raises:
        UsageError: the envs mix mazes and Fetch tasks (two scripts, two grids).

    Examples:
        >>> script, config_name = grid_script(["FetchPush", "FetchPickAndPlace"])
        >>> script.name, config_name
        ('train_fetch.py', 'train_fetch')
        >>> grid_script(["PointUMaze"])[1]
        'train_dicurl'
    """
    from torchrl_dicurl.envs.registration import FETCH_TASKS

    fetch = [env in FETCH_TASKS for env in envs]
    if any(fetch) and not all(fetch):
        raise UsageError(f"--envs {','.join(envs)} mixes mazes and Fetch tasks; run one grid for each")
    script = FETCH_TRAIN_SCRIPT if any(fetch) else TRAIN_SCRIPT
    return script, script.stem


def sweep_command(
    methods: Sequence[str],
    envs: Sequence[str],
    seeds: Sequence[int],
    root: str | Path,
    *,
    launcher: str = "joblib",
    n_jobs: int | None = None,
    overrides: Sequence[str] = (),
    python: str = sys.executable,
) -> list[str]:
    """The Hydra multirun command line of a method x env x seed grid.

    Hydra's own files (``.hydra/``, the job log) go into each run's folder, as for single
    runs: ``hydra.sweep.dir`` is the root and ``hydra.sweep.subdir`` the same layout as
    ``output_dir`` (:data:`LAYOUT`).

    Args:
        methods: ``method`` values (:data:`~torchrl_dicurl.trainers.config.METHODS`): ``dicurl``,
            ``dicurl_st``, the baseline teachers (``uniform``, ``alp_gmm``, ``acl``, ``currot``, ``plr``, ``goal_gan``, ``vds``, ``gradient``, ``outpace``),
            ``sac``, ``sac_random_start`` on the mazes (``plain_sac`` in a grid of its own, with the override ``preset=plain_sac``); ``ddpg_her``, ``hgg``, ``dicurl`` on the Fetch tasks.
        envs: maze names (``PointUMaze``, ...), or Fetch tasks (``FetchPush``, ...): the
            ``env=`` config group options.
        seeds: seeds of every (env, method).
        root: the grid's folder; job ``(env, method, seed)`` writes ``root/env/method/seed<seed>``.
        launcher: ``joblib`` (local processes), ``slurm`` (submitit jobs) or
            ``submitit_local`` (submitit, local processes).
        n_jobs: joblib's number of parallel jobs (default: joblib's, one per core).
        overrides: further Hydra overrides for every job, by nested name
            (``total_steps=50000``, ``agent.hidden_dim=256``).
        python: the interpreter that runs the training script.

    Returns:
        The argv list; ``shlex.join`` gives the shell line.

    Examples:
        >>> cmd = sweep_command(["dicurl", "sac"], ["PointUMaze"], [0, 1], "/runs", python="python")
        >>> cmd[2:6]
        ['-m', 'method=dicurl,sac', 'env=PointUMaze', 'seed=0,1']
        >>> [c for c in cmd if c.startswith("output_dir=")]
        ['output_dir=/runs/${env.name}/${method}/seed${seed}']
        >>> sweep_command(["hgg"], ["FetchPush"], [0], "/runs", python="python")[1:4]  # doctest: +ELLIPSIS
        ['.../examples/train_fetch.py', '-m', 'method=hgg']
    """
    if launcher not in LAUNCHERS:
        raise UsageError(f"launcher must be one of {sorted(LAUNCHERS)}, got {launcher!r}")
    check_overrides(overrides)
    root = Path(root)
    script, _ = grid_script(envs)
    extra = _with_defaults(overrides, LOCAL_DEFAULTS if launcher == "joblib" else SUBMITIT_DEFAULTS)
    if launcher == "joblib" and n_jobs is not None:
        extra.insert(0, f"hydra.launcher.n_jobs={n_jobs}")
    return [
        python, str(script), "-m",
        f"method={','.join(methods)}",
        f"env={','.join(envs)}",
        f"seed={','.join(str(s) for s in seeds)}",
        f"hydra/launcher={LAUNCHERS[launcher]}",
        f"hydra.sweep.dir={root}",
        f"hydra.sweep.subdir={LAYOUT}",
        f"output_dir={root}/{LAYOUT}",
        *extra,
    ]


def run_grid(args: argparse.Namespace) -> int:
    """``run`` subcommand: checks every job's config, prints the multirun command and, unless
    ``--dry-run``, runs it."""
    cmd = sweep_command(args.methods, args.envs, args.seeds, args.root.resolve(), launcher=args.launcher,
                        n_jobs=args.n_jobs, overrides=args.overrides)
    grid_keys = ("method", "env", "seed")  # the sweeps; check_jobs composes one value of each
    check_jobs(grid_script(args.envs)[1], args.methods, args.envs,
               [o for o in cmd[3:] if _override_key(o) not in grid_keys])
    print(shlex.join(cmd))
    if args.dry_run:
        return 0
    if importlib.util.find_spec(LAUNCHER_PLUGINS[args.launcher]) is None:
        raise SystemExit(f"Hydra's {args.launcher} launcher is not installed: pip install -e '.[sweeps]'")
    return subprocess.run(cmd, cwd=REPO).returncode


# ----------------------------------------------------------------------------- table


@dataclass
class StepsStat:
    """Env steps to a success threshold over the seeds of one (env, method)."""

    seeds: int
    reached: list[int]
    budget: int

    @property
    def mean(self) -> float | None:
        return statistics.mean(self.reached) if self.reached else None

    @property
    def std(self) -> float | None:
        """Population std over the seeds that reached (0 for one seed)."""
        return statistics.pstdev(self.reached) if self.reached else None

    def text(self) -> str:
        """``mean +- std``, with how many seeds reached when not all did.

        Examples:
            >>> StepsStat(3, [1000, 3000, 2000], 5000).text()
            '2,000 +- 816'
            >>> StepsStat(3, [1000], 5000).text()
            '1,000 +- 0 (1 of 3 seeds reached)'
            >>> StepsStat(2, [], 5000).text()
            'not reached (0 of 2 seeds in 5,000 steps)'
        """
        if not self.reached:
            return f"not reached (0 of {self.seeds} seeds in {self.budget:,} steps)"
        value = f"{self.mean:,.0f} +- {self.std:,.0f}"
        if len(self.reached) < self.seeds:
            value += f" ({len(self.reached)} of {self.seeds} seeds reached)"
        return value


def steps_stat(summaries: Sequence[dict[str, Any]], threshold: float) -> StepsStat:
    """The :class:`StepsStat` of runs' ``summary.json`` for ``threshold`` (0.3 or 1.0)."""
    values = [s[f"steps_to_success_{threshold}"] for s in summaries]
    reached = [int(v) for v in values if v is not None]
    return StepsStat(len(values), reached, budget=max(int(s["env_steps"]) for s in summaries))


def run_budget(summary: dict[str, Any]) -> int:
    """The env steps a run was allowed (``budget_steps``; older summaries: the config's
    ``total_steps``, or the steps it ran when its config does not say)."""
    budget = summary.get("budget_steps") or summary.get("config", {}).get("total_steps")
    return int(budget if budget is not None else summary["env_steps"])


def at_budget(summaries: Sequence[dict[str, Any]], key: str) -> tuple[int, float, float] | None:
    """``(runs that reached, mean, population std)`` of ``key`` over *every* run, a run that never
    reached counted at its budget; ``None`` when a summary does not record ``key`` (older runs).

    Examples:
        >>> runs = [{"k": 1000, "budget_steps": 5000}, {"k": None, "budget_steps": 5000}]
        >>> at_budget(runs, "k")
        (1, 3000, 2000.0)
    """
    if not summaries or any(key not in s for s in summaries):
        return None
    values = [s[key] if s[key] is not None else run_budget(s) for s in summaries]
    return sum(s[key] is not None for s in summaries), statistics.mean(values), statistics.pstdev(values)


HONEST_KEYS = {"1.0": "steps_to_success_1.0", "0.3": "steps_to_success_0.3", "sustained_0.9": "steps_to_sustained_success_0.9"}
"""The honest table's step columns and the ``summary.json`` key each reads. Spelled here, not imported
from :func:`torchrl_dicurl.trainers.success_summary`, so that the script starts without torch (the
tests hold the two to the same keys)."""

HONEST_FIELDS = ("env", "method", "runs", "budget", *(f"{c}_{part}" for c in HONEST_KEYS for part in ("reached", "mean", "std")),
                 "final_success_mean", "last_10pct_success_mean")


def _mean_of(summaries: Sequence[dict[str, Any]], key: str) -> float | None:
    values = [s.get(key) for s in summaries]
    return None if any(v is None for v in values) else statistics.mean(values)


def honest_rows(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per (env, method): every run counted, a run that never reached a threshold (or
    never held success >= 0.9 for 5 evaluations) at its budget; the final and last-10 % success."""
    rows = []
    for env, method, runs in _groups_in_order(groups):
        row = {"env": env, "method": method, "runs": len(runs), "budget": max(run_budget(s) for s in runs),
               "final_success_mean": _mean_of(runs, "final_success_rate"),
               "last_10pct_success_mean": _mean_of(runs, "mean_success_last_10pct")}
        for column, key in HONEST_KEYS.items():
            stat = at_budget(runs, key)
            row.update(dict(zip((f"{column}_reached", f"{column}_mean", f"{column}_std"), stat or (None,) * 3)))
        rows.append(row)
    return rows


def _at_budget_text(row: dict[str, Any], column: str) -> str:
    if row[f"{column}_mean"] is None:
        return "not recorded"
    return f"{row[f'{column}_mean']:,.0f} +- {row[f'{column}_std']:,.0f} ({row[f'{column}_reached']} of {row['runs']})"


def honest_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The honest protocol's table: every run counted, with how many reached."""
    lines = ["| env | method | runs | budget | steps to 1.0 | steps to 0.3 | sustained >= 0.9 from | final success | last 10 % success |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        success = ["—" if r[k] is None else f"{r[k]:.2f}" for k in ("final_success_mean", "last_10pct_success_mean")]
        steps = [_at_budget_text(r, c) for c in HONEST_KEYS]
        label = METHOD_LABELS.get(r["method"], r["method"])
        lines.append(f"| {r['env']} | {label} (`{r['method']}`) | {r['runs']} | {r['budget']:,} | " + " | ".join(steps + success) + " |")
    return "\n".join(lines) + "\n"


HONEST_CAPTION = (
    "## Every run counted (the honest protocol)\n\n"
    "Mean +- population std over *all* runs: a run that never reached the threshold counts at its budget, "
    "and (k of n) says how many reached. \"Sustained\": the first evaluation from which success stays >= 0.9 "
    "for 5 evaluations (or to the end of a complete run); a run stopped before that counts at its budget. "
    "\"not recorded\": runs older than that field. The paper's tables above drop the runs that never reach "
    "(BASELINES.md section 2.3).\n")


def find_runs(paths: Sequence[str | Path]) -> list[Path]:
    """Run dirs under ``paths``: each path is a run dir or a folder searched for them.

    A run dir is a folder with ``summary.json`` (written when a run finishes); folders with a
    ``metrics.csv`` but no summary are unfinished runs and are skipped with a warning.

    Raises:
        UsageError: no finished run was found.
    """
    runs: list[Path] = []
    for path in map(Path, paths):
        if (path / "summary.json").is_file():
            runs.append(path)
            continue
        runs += sorted(p.parent for p in path.rglob("summary.json"))
        for metrics in sorted(path.rglob("metrics.csv")):
            if not (metrics.parent / "summary.json").is_file():
                logger.warning("skipping %s: no summary.json, the run has not finished", metrics.parent)
    if not runs:
        raise UsageError(f"no finished run (a folder with summary.json) under {', '.join(map(str, paths))}")
    return list(dict.fromkeys(runs))


def group_summaries(summaries: Sequence[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """Summaries grouped by ``(run_env, run_method)``: the Fig. 4 ablations and the standard
    Fetch areas are rows and columns of their own."""
    from torchrl_dicurl.viz.runs import run_env, run_method

    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for summary in summaries:
        groups[(run_env(summary), run_method(summary))].append(summary)
    return dict(groups)


RUN_ONLY_FIELDS = {"seed", "output_dir", "device", "num_threads", "progress_bar", "logger",
                   "checkpoint_every_steps", "resume"}
"""Config fields that may differ between the seeds of one group without changing the method."""


CONFIG_NODES = ("env", "agent", "curriculum")
"""The nodes of a nested config (:class:`~torchrl_dicurl.trainers.TrainConfig`)."""


def settings(config: dict[str, Any]) -> dict[str, Any]:
    """A run's ``config`` as ``{nested name: value}`` (``"curriculum.xi_q": 10.0``).

    A nested config (today's) is flattened one node deep (``env.kwargs`` stays one dict);
    a flat config (runs written before the config was nested) is read under today's names
    (:func:`torchrl_dicurl.viz.runs.nested_names`), so that runs of both kinds compare setting by setting.

    Examples:
        >>> settings({"seed": 0, "env": {"name": "PointUMaze"}, "curriculum": {"xi_q": 0.0}})
        {'seed': 0, 'env.name': 'PointUMaze', 'curriculum.xi_q': 0.0}
        >>> settings({"seed": 0, "env": "PointUMaze", "curriculum_iterations": 50, "batch_size": 256})
        {'seed': 0, 'env.name': 'PointUMaze', 'curriculum.iterations': 50, 'agent.batch_size': 256}
    """
    if not any(isinstance(config.get(node), dict) for node in CONFIG_NODES):
        from torchrl_dicurl.viz.runs import nested_names

        names = nested_names()
        return {names.get(key, key): value for key, value in config.items()}
    flat: dict[str, Any] = {}
    for key, value in config.items():
        if key in CONFIG_NODES and isinstance(value, dict):
            flat.update({f"{key}.{name}": v for name, v in value.items()})
        else:
            flat[key] = value
    return flat


def setting_differences(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[str]:
    """One line per (env, method) group whose runs differ in a setting besides the seed.

    Such runs (two budgets, another ``curriculum.aim_lambda``) are pooled as one method by the
    tables; the report lists them so that it is seen. The Eq. 11 ablations are not pooled:
    they are methods of their own (:func:`torchrl_dicurl.viz.runs.run_method`). Settings are
    compared by nested name (:func:`settings`), also between a flat and a nested config.

    Examples:
        >>> runs = [{"seed": 0, "config": {"seed": 0, "total_steps": 50000, "curriculum": {"aim_lambda": 25.0}}},
        ...         {"seed": 1, "config": {"seed": 1, "total_steps": 100000, "aim_lambda": 25.0}}]
        >>> setting_differences({("PointUMaze", "dicurl"): runs})
        ['PointUMaze / dicurl: total_steps differs (100000, 50000)']
        >>> runs[0]["config"]["curriculum"]["pool_order"] = "uniform"  # a setting the older, flat run did not have
        >>> setting_differences({("PointUMaze", "dicurl"): runs})[1]  # doctest: +NORMALIZE_WHITESPACE
        'PointUMaze / dicurl: 1 setting only some runs record (the library added or dropped them between the
        runs): curriculum.pool_order'
    """
    lines = []
    for (env, method), runs in sorted(groups.items()):
        configs = [settings(r.get("config", {})) for r in runs]
        unrecorded = []
        for key in sorted({k for c in configs for k in c} - RUN_ONLY_FIELDS):
            if not all(key in c for c in configs):
                unrecorded.append(key)  # added or dropped between the runs: listed, not called a difference
                continue
            values = sorted({json.dumps(c[key], sort_keys=True) for c in configs})
            if len(values) > 1:
                lines.append(f"{env} / {method}: {key} differs ({', '.join(values)})")
        if unrecorded:
            lines.append(f"{env} / {method}: {len(unrecorded)} setting{'s' * (len(unrecorded) != 1)} only some runs "
                         f"record (the library added or dropped them between the runs): {', '.join(unrecorded)}")
    return lines


def _ordered_envs(groups: dict[tuple[str, str], Any]) -> list[str]:
    ours = sorted({env for env, _ in groups} - set(ENVS))
    return [*ENVS, *ours]


def _ordered_methods(groups: dict[tuple[str, str], Any]) -> list[str]:
    methods = {method for _, method in groups} | set(METHOD_TO_PAPER)
    known = [m for m in METHOD_LABELS if m in methods]
    return known + sorted(methods - set(known))


def _groups_in_order(groups: dict[tuple[str, str], list[Any]]) -> Iterator[tuple[str, str, list[Any]]]:
    """``(env, method, runs)`` of each group that holds runs, in the tables' order."""
    for env in _ordered_envs(groups):
        for method in _ordered_methods(groups):
            if groups.get((env, method)):
                yield env, method, groups[(env, method)]


def _paper_text(entry: tuple[int, int] | None) -> str:
    return "not reached" if entry is None else f"{entry[0]:,} +- {entry[1]:,}"


def paper_table_rows(groups: dict[tuple[str, str], list[dict[str, Any]]], threshold: float) -> list[dict[str, Any]]:
    """Long-format rows of one paper table: one per (algorithm, env, source).

    ``source`` is ``ours`` (runs of this library, for every method run or reported by the
    paper) or ``paper`` (the paper's number, for every algorithm it reports). ``text`` is the
    cell as the Markdown table shows it.
    """
    paper = PAPER_STEPS_TO_SUCCESS[threshold]
    envs, rows = _ordered_envs(groups), []
    for method in _ordered_methods(groups):
        algorithm = METHOD_TO_PAPER.get(method, METHOD_LABELS.get(method, method))
        for env in envs:
            runs = groups.get((env, method))
            stat = steps_stat(runs, threshold) if runs else None
            rows.append({
                "threshold": threshold, "algorithm": algorithm, "method": method, "env": env, "source": "ours",
                "mean": stat.mean if stat else None, "std": stat.std if stat else None,
                "seeds": stat.seeds if stat else 0, "seeds_reached": len(stat.reached) if stat else 0,
                "budget": stat.budget if stat else None, "text": stat.text() if stat else NOT_RUN,
            })
    for algorithm, by_env in paper.items():
        for env in envs:
            if env not in by_env:
                continue
            entry = by_env[env]
            rows.append({
                "threshold": threshold, "algorithm": algorithm, "method": "", "env": env, "source": "paper",
                "mean": entry[0] if entry else None, "std": entry[1] if entry else None,
                "seeds": PAPER_SEEDS, "seeds_reached": None, "budget": PAPER_BUDGET, "text": _paper_text(entry),
            })
    return rows


def paper_table_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The paper's layout: one row per algorithm, per env our column then the paper's."""
    envs = list(dict.fromkeys(r["env"] for r in rows))
    cells: dict[str, dict[tuple[str, str], str]] = defaultdict(dict)
    methods: dict[str, str] = {}
    for r in rows:
        cells[r["algorithm"]][(r["env"], r["source"])] = r["text"]
        if r["method"]:
            methods[r["algorithm"]] = r["method"]
    header = ["algorithm", *(f"{env} ({source})" for env in envs for source in ("ours", "paper"))]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    for algorithm, by_cell in cells.items():
        name = f"{algorithm} (`{methods[algorithm]}`)" if algorithm in methods else algorithm
        values = [by_cell.get((env, source), NOT_RUN) for env in envs for source in ("ours", "paper")]
        lines.append("| " + " | ".join([name, *values]) + " |")
    return "\n".join(lines) + "\n"


def _steps(value: int | None) -> str:
    return "not reached" if value is None else f"{value:,}"


PER_SEED_FIELDS = ("run", "env", "method", "seed", "steps_to_success_0.3", "steps_to_success_1.0",
                   "final_success_rate", "env_steps", "wall_clock_s", "steps_to_sustained_success_0.9",
                   "mean_success_last_10pct", "budget_steps")
"""``per_seed.csv``'s columns; the last three come from ``summary.json`` files written since
sustained success was recorded (empty for older runs, which stopped at their first hit)."""


def per_seed_rows(runs: Sequence[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per run (name, summary): the fields of :data:`PER_SEED_FIELDS`."""
    from torchrl_dicurl.viz.runs import run_env, run_method

    rows = [{"run": name, **{k: summary.get(k) for k in PER_SEED_FIELDS[1:]},
             "env": run_env(summary), "method": run_method(summary)} for name, summary in runs]
    return sorted(rows, key=lambda r: (r["env"], r["method"], r["seed"]))


def per_seed_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """Steps to 0.3 and 1.0, final success, env steps and wall clock of every run."""
    lines = [
        "| run | env | method | seed | steps to 0.3 | steps to 1.0 | final success | env steps | wall clock (min) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        final = "—" if r["final_success_rate"] is None else f"{r['final_success_rate']:.2f}"
        lines.append(
            f"| {r['run']} | {r['env']} | {r['method']} | {r['seed']} | {_steps(r['steps_to_success_0.3'])} "
            f"| {_steps(r['steps_to_success_1.0'])} | {final} | {r['env_steps']:,} | {r['wall_clock_s'] / 60:.1f} |"
        )
    return "\n".join(lines) + "\n"


PROGRESS_FIELDS = ("run", "env", "method", "seed", "episodes", "reached", "goal_progress_last_10pct",
                   "farthest_reached")
"""``curriculum_progress.csv``'s columns: one row per maze run that wrote ``curriculum_episodes.csv``."""

PROGRESS_CAPTION = (
    "## How far along the maze the training goals got\n\n"
    "A goal's progress is the length of the way to it through the maze as a share of the way from the "
    "start to the task's goal: 0 at the start, 1 at the goal, a little above 1 in the far corners of the "
    "goal's cell (`MazeSpec.path_progress`). Per run that "
    "recorded its training episodes' goals: the share of its episodes that reached their goal, the median "
    "progress of the goals of its episodes in the last 10 % of its env steps, and the progress of the "
    "farthest goal an episode reached. A run without a teacher trains on the task's goal, at 1 by "
    "construction.\n")


def progress_rows(runs: Sequence[tuple[str, Path, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per maze run (name, dir, summary) with a ``curriculum_episodes.csv``: the fields of
    :data:`PROGRESS_FIELDS`, from :func:`torchrl_dicurl.viz.curriculum_progress`."""
    from torchrl_dicurl.envs.layouts import MAZES
    from torchrl_dicurl.viz import curriculum_progress, load_curriculum_episodes
    from torchrl_dicurl.viz.runs import run_env, run_method

    def rounded(value: float) -> float | None:
        return None if math.isnan(value) else round(float(value), 3)

    rows = []
    for name, run_dir, summary in runs:
        if summary["env"] not in MAZES or not (run_dir / "curriculum_episodes.csv").is_file():
            continue
        episodes = load_curriculum_episodes(run_dir)
        whole = curriculum_progress(summary["env"], episodes, windows=1)
        tenths = curriculum_progress(summary["env"], episodes, windows=10)
        rows.append({"run": name, "env": run_env(summary), "method": run_method(summary), "seed": summary["seed"],
                     "episodes": int(whole["episodes"][0]), "reached": rounded(whole["reached"][0]),
                     "goal_progress_last_10pct": rounded(tenths["median"][-1]),
                     "farthest_reached": rounded(whole["farthest_reached"][0])})
    return sorted(rows, key=lambda r: (r["env"], r["method"], r["seed"]))


def progress_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The rows of :func:`progress_rows` as a Markdown table ("no run recorded its goals" if none)."""
    if not rows:
        return "No run recorded its training episodes' goals.\n"
    lines = ["| run | env | method | seed | episodes | reached their goal | goals' progress, last 10 % "
             "| farthest goal reached |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        cells = ["—" if r[k] is None else f"{r[k]:.2f}" for k in PROGRESS_FIELDS[5:]]
        lines.append(f"| {r['run']} | {r['env']} | {r['method']} | {r['seed']} | {r['episodes']:,} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


WINDOW_FIELDS = ("env", "method", "from_steps", "to_steps", "whole_span", "runs", "evaluations", "mean_success",
                 "best_success", "mean_final_distance")
"""``success_by_window.csv``'s columns (``table --windows STEPS``): one row per (env, method) and window."""

WINDOW_CAPTION = (
    "## Test success by window of env steps\n\n"
    "Per (env, method): the evaluations in each window (after its first step, up to and including its last), "
    "pooled over the runs: their mean and best success rate and mean final distance to the goal. A group's "
    "windows stop at the smallest budget of its runs, so every run counts in every window; the bold row is "
    "that whole span. Two learners on one budget compare window by window, not only at their first hit.\n")


def window_rows(run_dirs: Sequence[Path], window: int) -> list[dict[str, Any]]:
    """The rows of :data:`WINDOW_FIELDS` for finished run dirs, windows of ``window`` env steps.

    Each (env, method) group gets its windows up to the smallest budget of its runs, then one
    row for that whole span (``whole_span`` true).

    Raises:
        UsageError: ``window`` is not positive.
    """
    import numpy as np

    from torchrl_dicurl.viz.curves import load_metrics
    from torchrl_dicurl.viz.runs import group_runs, load_summary

    if window <= 0:
        raise UsageError(f"--windows must be a positive number of env steps, got {window}")
    groups = {key: [(load_metrics(d), run_budget(load_summary(d))) for d in dirs]
              for key, dirs in group_runs(run_dirs).items()}
    rows = []
    for env, method, group in _groups_in_order(groups):
        span = min(budget for _, budget in group)
        bounds = [(lo, min(lo + window, span), False) for lo in range(0, span, window)] + [(0, span, True)]
        for lo, hi, whole in bounds:
            picked = [{k: v[(m["env_steps"] > lo) & (m["env_steps"] <= hi)] for k, v in m.items()} for m, _ in group]
            success = np.concatenate([p["success_rate"] for p in picked])
            distance = [p["mean_final_distance"] for p in picked if "mean_final_distance" in p]
            rows.append({"env": env, "method": method, "from_steps": lo, "to_steps": hi, "whole_span": whole,
                         "runs": len(group), "evaluations": len(success),
                         "mean_success": round(float(success.mean()), 4) if len(success) else None,
                         "best_success": round(float(success.max()), 4) if len(success) else None,
                         "mean_final_distance": (round(float(np.concatenate(distance).mean()), 4)
                                                 if len(distance) == len(group) and len(success) else None)})
    return rows


def window_markdown(rows: Sequence[dict[str, Any]]) -> str:
    """The rows of :func:`window_rows` as a Markdown table, each group's whole span in bold."""
    lines = ["| env | method | env steps | runs | evaluations | mean success | best | mean final distance |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        cells = ["—" if r[k] is None else f"{r[k]:.{digits}f}"
                 for k, digits in (("mean_success", 3), ("best_success", 1), ("mean_final_distance", 3))]
        steps = f"{r['from_steps']:,}-{r['to_steps']:,}"
        if r["whole_span"]:
            steps, cells = f"**{steps}**", [f"**{c}**" for c in cells]
        label = METHOD_LABELS.get(r["method"], r["method"])
        lines.append(f"| {r['env']} | {label} | {steps} | {r['runs']} | {r['evaluations']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str]) -> Path:
    """Writes ``rows`` with ``fields`` as columns (``None`` as an empty cell)."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        writer.writeheader()
        writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    return path


PAPER_FIELDS = ("threshold", "algorithm", "method", "env", "source", "mean", "std", "seeds", "seeds_reached",
                "budget", "text")


def _table_caption(threshold: float) -> str:
    return (f"## {PAPER_TABLE[threshold]}: env steps to a test success rate of {threshold}\n\n"
            "Mean +- std (population) over seeds, rounded. \"not reached\": no evaluation of the run reached "
            f"{threshold} within its budget of env steps (the paper's budget: {PAPER_BUDGET:,} steps, "
            f"{PAPER_SEEDS} seeds). When some seeds did not reach it, mean and std are over the seeds that did.\n")


def _notes(threshold: float) -> str:
    lines = [f"- paper, {alg}, {env}: {note}" for (t, alg, env), note in NOTES.items() if t == threshold]
    return ("\n" + "\n".join(lines) + "\n") if lines else ""


def write_report(paths: Sequence[str | Path], out_dir: str | Path, *, command: str | None = None,
                 plot: bool = True, window: int | None = None) -> list[Path]:
    """Writes Tables 2 and 4, the per-seed and curriculum-progress tables (Markdown + CSV) and the
    success curves.

    Args:
        paths: run dirs, or folders searched for run dirs (see :func:`find_runs`).
        out_dir: where the files go (created if needed).
        command: the command line recorded at the top of the Markdown file.
        plot: also draw ``success_curves.png`` (:func:`torchrl_dicurl.viz.plot_success_by_env`).
        window: also write ``success_by_window.csv`` and its section, windows of this many env
            steps (:func:`window_rows`).

    Returns:
        The files written: ``sample_efficiency.md``, ``table2_steps_to_1.0.csv``,
        ``table4_steps_to_0.3.csv``, ``honest_steps.csv``, ``per_seed.csv``, ``curriculum_progress.csv``,
        ``success_by_window.csv`` (with ``window``) and ``success_curves.png``.
    """
    from torchrl_dicurl.viz.runs import load_summary, run_names

    run_dirs = find_runs(paths)
    summaries = [load_summary(d) for d in run_dirs]
    groups = group_summaries(summaries)
    windows = None if window is None else window_rows(run_dirs, window)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    date = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    parts = ["# Sample efficiency: env steps to test success (paper Tables 2 and 4)\n",
             f"- Command: `{command}`" if command else "", f"- Date: {date}",
             f"- Runs: {len(run_dirs)} finished runs in {len(groups)} (env, method) groups",
             ran_on_line(summaries)]
    for line in setting_differences(groups):
        logger.warning("pooled runs with different settings: %s", line)
        parts.append(f"- Warning, pooled runs with different settings: {line}")
    parts[-1] += "\n"
    written = []
    for number, threshold in zip((2, 4), THRESHOLDS):
        rows = paper_table_rows(groups, threshold)
        written.append(write_csv(out / f"table{number}_steps_to_{threshold}.csv", rows, PAPER_FIELDS))
        parts += [_table_caption(threshold), paper_table_markdown(rows) + _notes(threshold)]
    honest = honest_rows(groups)
    written.append(write_csv(out / "honest_steps.csv", honest, HONEST_FIELDS))
    parts += [HONEST_CAPTION, honest_markdown(honest)]
    seed_rows = per_seed_rows(list(zip(run_names(run_dirs), summaries)))
    written.append(write_csv(out / "per_seed.csv", seed_rows, PER_SEED_FIELDS))
    parts += ["## Per run\n", "Wall clock is the runs' own, on the machine that trained them.\n",
              per_seed_markdown(seed_rows)]
    progress = progress_rows(list(zip(run_names(run_dirs), run_dirs, summaries)))
    written.append(write_csv(out / "curriculum_progress.csv", progress, PROGRESS_FIELDS))
    parts += [PROGRESS_CAPTION, progress_markdown(progress)]
    if windows is not None:
        written.append(write_csv(out / "success_by_window.csv", windows, WINDOW_FIELDS))
        parts += [WINDOW_CAPTION, window_markdown(windows)]
    if plot:
        written.append(_plot(run_dirs, out / "success_curves.png"))
        parts += ["## Success curves\n", "Mean test success rate over seeds, +-1 std band (paper Fig. 1).\n",
                  "![success curves](success_curves.png)\n"]
    report = out / "sample_efficiency.md"
    report.write_text("\n".join(p for p in parts if p))
    return [report, *written]


def ran_on_line(summaries: Sequence[dict[str, Any]]) -> str:
    """What the runs' segments ran on (``summary.json``'s ``segments``): CPUs and commits.

    Examples:
        >>> segment = {"commit": "1c9c85f0a1", "uncommitted_changes": False,
        ...            "machine": {"cpu": "AMD EPYC", "logical_cpus": 2, "torch_threads": 1}}
        >>> ran_on_line([{"segments": [segment, segment]}, {}])
        '- Ran on: AMD EPYC, 2 CPUs, 1 torch thread (2 segments); commits 1c9c85f; 1 run from before segments were recorded'
    """
    machines: dict[str, int] = defaultdict(int)
    commits, unrecorded = set(), 0
    for summary in summaries:
        segments = summary.get("segments") or []
        unrecorded += not segments
        for segment in segments:
            m = segment["machine"]
            threads = f"{m['torch_threads']} torch thread" + "s" * (m["torch_threads"] != 1)
            machines[f"{m['cpu'] or 'unknown CPU'}, {m['logical_cpus']} CPUs, {threads}"] += 1
            commit = (segment["commit"] or "unknown")[:7]
            commits.add(commit + (" with uncommitted changes" if segment["uncommitted_changes"] else ""))
    parts = [f"{name} ({n} segment{'s' * (n != 1)})" for name, n in sorted(machines.items())]
    if commits:
        parts.append(f"commits {', '.join(sorted(commits))}")
    if unrecorded:
        parts.append(f"{unrecorded} run{'s' * (unrecorded != 1)} from before segments were recorded")
    return "- Ran on: " + "; ".join(parts) if parts else ""


def _plot(run_dirs: Sequence[Path], path: Path) -> Path:
    import matplotlib.pyplot as plt

    from torchrl_dicurl.viz.report import plot_success_by_env

    fig = plot_success_by_env(run_dirs)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def repo_relative(arg: str) -> str:
    """``arg`` relative to the repository if it is an absolute path inside it, so that the command
    a committed table records holds no path of the machine that ran it.

    Examples:
        >>> repo_relative(str(REPO / "benchmarks" / "results" / "runs")), repo_relative("--out")
        ('benchmarks/results/runs', '--out')
    """
    path = Path(arg)
    return path.relative_to(REPO).as_posix() if path.is_absolute() and path.is_relative_to(REPO) else arg


def make_tables(args: argparse.Namespace) -> int:
    """``table`` subcommand: writes the report files and prints their paths."""
    from torchrl_dicurl.viz.runs import NotARunDirError

    command = shlex.join(["python", "benchmarks/sample_efficiency.py", *map(repo_relative, args.argv)])
    try:
        written = write_report(args.paths, args.out, command=command, plot=not args.no_plot, window=args.windows)
    except NotARunDirError as error:
        raise UsageError(str(error)) from error
    for path in written:
        print(path)
    return 0


# ----------------------------------------------------------------------------- CLI


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def _seeds(text: str) -> list[int]:
    return [int(seed) for seed in _names(text)]


def build_parser() -> argparse.ArgumentParser:
    """The CLI: ``run`` and ``table`` subcommands.

    Examples:
        >>> args = build_parser().parse_args(["run", "--seeds", "0,1", "--dry-run", "total_steps=200"])
        >>> args.seeds, args.overrides, args.launcher
        ([0, 1], ['total_steps=200'], 'joblib')
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="See docs/benchmarks.md for the grids and their cost.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="launch a method x env x seed grid (Hydra multirun)",
                         description="Launch examples/train_dicurl.py (mazes) or examples/train_fetch.py "
                                     "(Fetch tasks) over a method x env x seed grid with Hydra's joblib (local) "
                                     "or submitit (SLURM) launcher. Every job's config is composed and checked "
                                     "first; a bad setting is refused before anything is launched.")
    run.add_argument("--methods", type=_names, default="dicurl,sac",
                     help="comma-separated method= values: dicurl, dicurl_st, uniform, alp_gmm, acl, currot, plr, goal_gan, vds, gradient, outpace, "
                          "sac, sac_random_start, plain_sac on the mazes; ddpg_her, hgg, dicurl on the Fetch tasks "
                          "(default: %(default)s)")
    run.add_argument("--envs", type=_names, default="PointUMaze",
                     help="comma-separated mazes, or Fetch tasks (FetchPush,FetchPickAndPlace) (default: %(default)s)")
    run.add_argument("--seeds", type=_seeds, default="0,1,2,3,4", help="comma-separated seeds (default: %(default)s)")
    run.add_argument("--root", type=Path, default=Path("outputs/sample_efficiency"),
                     help="grid folder; runs go to ROOT/<env>/<method>/seed<seed> (default: %(default)s)")
    run.add_argument("--launcher", choices=sorted(LAUNCHERS), default="joblib",
                     help="joblib: local processes; slurm: SLURM jobs through submitit; submitit_local: "
                          "the submitit path as local processes (default: %(default)s)")
    run.add_argument("--n-jobs", type=int, help="joblib: parallel jobs (default: one per core)")
    run.add_argument("--dry-run", action="store_true", help="print the command, do not run it")
    run.add_argument("overrides", nargs="*", metavar="OVERRIDE",
                     help="Hydra overrides for every job, by nested name, e.g. total_steps=50000 "
                          "agent.hidden_dim=256 curriculum.iterations=50 hydra.launcher.partition=gpu")
    run.set_defaults(func=run_grid)
    table = sub.add_parser("table", help="write Tables 2 and 4, the per-seed table and success curves",
                           description="Read finished runs (summary.json, metrics.csv) and write the paper's "
                                       "Tables 2 and 4 beside the paper's numbers, the per-seed table and the "
                                       "success curves as Markdown, CSV and PNG.")
    table.add_argument("paths", nargs="+", type=Path, metavar="PATH",
                       help="a run dir, or a folder searched for run dirs (e.g. the grid's --root)")
    table.add_argument("--out", type=Path, default=Path("benchmarks/results/sample_efficiency"),
                       help="output folder (default: %(default)s)")
    table.add_argument("--no-plot", action="store_true", help="skip success_curves.png")
    table.add_argument("--windows", type=int, metavar="STEPS",
                       help="also tabulate test success by window of STEPS env steps (success_by_window.csv)")
    table.set_defaults(func=make_tables)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the CLI; returns the exit status."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        return args.func(args)
    except UsageError as error:
        parser.error(str(error))


if __name__ == "__main__":
    sys.exit(main())
