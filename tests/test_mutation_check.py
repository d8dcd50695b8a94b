"""The mutation check (``benchmarks/mutation_check.py``): a real mutmut run on a tiny project.

The project has one function whose test pins its result and one whose test calls it and
checks nothing, so the run must report killed mutants and survivors (all of the second), and
the report must name each survivor with its diff.
"""
from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("mutmut")  # the [bench] extra (also in [test])

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import mutation_check as mc  # noqa: E402

SOURCE = '''
def scaled_distance(a, b, scale=2.0):
    """The distance from a to b, times scale."""
    return abs(a - b) * scale


def untested(x):
    return x + 1
'''

TEST = '''
from tinypkg.maths import scaled_distance, untested


def test_scaled_distance():
    assert scaled_distance(1.0, 4.0) == 6.0
    assert scaled_distance(4.0, 1.0, scale=1.0) == 3.0


def test_untested_runs():
    untested(1)  # reaches the function, checks nothing: its mutants survive
'''

CONFIG = '''
[tool.mutmut]
source_paths = ["tinypkg"]
pytest_add_cli_args_test_selection = ["tests/"]
pytest_add_cli_args = ["-p", "no:cacheprovider", "-q"]
'''


@pytest.fixture
def tiny_project(tmp_path: Path) -> Path:
    (tmp_path / "tinypkg").mkdir()
    (tmp_path / "tinypkg" / "__init__.py").write_text("")
    (tmp_path / "tinypkg" / "maths.py").write_text(textwrap.dedent(SOURCE))
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "test_maths.py").write_text(textwrap.dedent(TEST))
    (tmp_path / "pyproject.toml").write_text(textwrap.dedent(CONFIG))
    return tmp_path


def test_run_and_report_on_a_tiny_project(tiny_project: Path, tmp_path: Path):
    mc.main(["run", "--project", str(tiny_project)])
    out = tmp_path / "report"
    totals = mc.report(out, tiny_project)
    results = json.loads((out / "results.json").read_text())["mutants"]
    assert totals["killed"] >= 3 and totals["survived"] >= 1
    assert totals == {status: list(results.values()).count(status) for status in set(results.values())}
    survivors = {name for name, status in results.items() if status == "survived"}
    assert survivors and all("x_untested__mutmut_" in name for name in survivors)  # the pinned one dies
    assert all(results[n] == "killed" for n in results if "scaled_distance" in n)
    text = (out / "survivors.md").read_text()
    assert f"# Surviving mutants ({len(survivors)})" in text and "-    return x + 1" in text
    counts = (out / "counts.md").read_text()
    assert "| `tinypkg/maths.py` |" in counts and "| `all` |" in counts


def test_parse_and_group_results():
    text = (
        "    torchrl_dicurl.curriculum.selection.x_hgg_cost__mutmut_3: survived\n"
        "    torchrl_dicurl.transforms.aim_reward.xǁAIMRewardTransformǁforward__mutmut_7: no tests\n"
        "    torchrl_dicurl.transforms.aim_reward.xǁAIMRewardTransformǁforward__mutmut_8: killed\n"
        "Done.\n"
    )
    results = mc.parse_results(text)
    assert list(results.values()) == ["survived", "no tests", "killed"]
    table = mc.counts_by_file(results)
    assert set(table) == {"torchrl_dicurl/curriculum/selection.py", "torchrl_dicurl/transforms/aim_reward.py"}
    assert table["torchrl_dicurl/transforms/aim_reward.py"] == {"no tests": 1, "killed": 1}
    assert mc.score(table["torchrl_dicurl/transforms/aim_reward.py"]) == "100 %"  # no tests: counted apart
    assert mc.score(table["torchrl_dicurl/curriculum/selection.py"]) == "0 %"


def test_report_without_results_says_what_to_run(tmp_path: Path, monkeypatch):
    monkeypatch.setattr(mc, "mutmut", lambda *args, **kwargs: "")
    with pytest.raises(RuntimeError, match="mutation_check.py run"):
        mc.report(tmp_path / "out", tmp_path)
