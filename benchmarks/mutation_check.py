"""A mutation check of the core maths: which deliberate bugs the tests let through.

`mutmut <https://mutmut.readthedocs.io>`_ rewrites one operator, constant or argument at a time
in the files named by ``[tool.mutmut] only_mutate`` in ``pyproject.toml`` (the losses of
``objectives/``, ``modules/diffusion.py``, ``curriculum/selection.py`` and ``transforms/``)
and runs the tests that cover the changed function against each such *mutant*. A mutant that
no test fails on *survived*: a bug of that shape would go unnoticed.

    python benchmarks/mutation_check.py run                  # mutmut run; resumable: it skips
                                                             # mutants already checked
    python benchmarks/mutation_check.py report --out benchmarks/results/mutation

``run`` writes ``mutants/`` (git-ignored) beside ``pyproject.toml``; ``report`` counts the
results per file (``counts.md``), writes every survivor with its diff (``survivors.md``) and
all results as JSON. It needs the ``[bench]`` extra
(mutmut). Cost here: about one mutant a second on one core, some 2,400 mutants.
"""
from __future__ import annotations

import argparse
import collections
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

LOGGER = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parent.parent
RESULT_LINE = re.compile(r"^\s+(?P<name>\S+__mutmut_\d+): (?P<status>.+)$")
STATUSES = ("killed", "survived", "no tests", "timeout", "suspicious", "segfault", "not checked")


def mutmut(*args: str, project: Path = ROOT) -> str:
    """Runs ``mutmut ARGS`` in ``project`` (where its ``pyproject.toml`` is) and returns what it printed."""
    done = subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=project, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"mutmut {' '.join(args)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return done.stdout


def parse_results(text: str) -> dict[str, str]:
    """``mutmut results --all true`` as ``{mutant name: status}``."""
    return {m["name"]: m["status"].strip() for m in map(RESULT_LINE.match, text.splitlines()) if m}


def source_file(mutant: str) -> str:
    """``torchrl_dicurl.objectives.aim.x_f__mutmut_3`` -> ``torchrl_dicurl/objectives/aim.py``."""
    module = mutant.split("__mutmut_")[0].rsplit(".", 1)[0]
    return module.replace(".", "/") + ".py"


def counts_by_file(results: dict[str, str]) -> dict[str, collections.Counter]:
    table: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for name, status in results.items():
        table[source_file(name)][status] += 1
    return dict(sorted(table.items()))


def report(out: Path, project: Path = ROOT) -> dict:
    """Writes ``counts.md`` (counts per file), ``survivors.md`` (each survivor's diff) and
    ``results.json`` to ``out`` and returns the totals."""
    results = parse_results(mutmut("results", "--all", "true", project=project))
    if not results:
        raise RuntimeError('no mutation results: run "python benchmarks/mutation_check.py run" first')
    table = counts_by_file(results)
    totals = collections.Counter(results.values())
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"totals": totals, "mutants": results}, indent=1, sort_keys=True) + "\n")
    header = "| file | " + " | ".join(STATUSES) + " | score |\n|---|" + "---:|" * (len(STATUSES) + 1) + "\n"
    rows = "".join(f"| `{path}` | " + " | ".join(str(c[s]) for s in STATUSES) + f" | {score(c)} |\n"
                   for path, c in [*table.items(), ("all", totals)])
    (out / "counts.md").write_text(header + rows)
    survivors = sorted(name for name, status in results.items() if status == "survived")
    diffs = "".join(f"## {name}\n\n```diff\n{mutmut('show', name, project=project).strip()}\n```\n\n" for name in survivors)
    (out / "survivors.md").write_text(f"# Surviving mutants ({len(survivors)})\n\n{diffs}")
    LOGGER.info("%s", dict(totals))
    return dict(totals)


def score(counts: collections.Counter) -> str:
    """Caught share of the mutants that some test ran (``killed``, ``timeout`` and ``segfault``
    over those plus ``survived`` and ``suspicious``): mutants no test reaches are counted apart."""
    caught = counts["killed"] + counts["timeout"] + counts["segfault"]
    ran = caught + counts["survived"] + counts["suspicious"]
    return f"{100 * caught / ran:.0f} %" if ran else "-"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="mutmut run (skips mutants already checked)")
    run.add_argument("--max-children", type=int, default=1, help="mutants checked at once")
    run.add_argument("mutants", nargs="*", help="only these mutants (names or globs)")
    rep = sub.add_parser("report", help="counts per file and the survivors' diffs")
    rep.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "mutation")
    for sub_parser in (run, rep):
        sub_parser.add_argument("--project", type=Path, default=ROOT, help="where the mutmut config is")
    args = parser.parse_args(argv)
    if args.command == "run":
        subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children),
                        *args.mutants], cwd=args.project, check=True)
    else:
        report(args.out, args.project)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
