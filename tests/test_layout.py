"""The architecture the code promises: checked on the source, so a regression is a red test.

* the trainer layer never dispatches on a teacher's class (a new teacher is one registry entry);
* no function in ``torchrl_dicurl/trainers/`` is longer than 60 lines of code (its docstring aside);
* the plain-loop example uses public names only, nothing from the trainer internals.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import torchrl_dicurl.curriculum as curriculum

ROOT = Path(__file__).parents[1]
TRAINERS = sorted((ROOT / "torchrl_dicurl" / "trainers").glob("*.py"))
TEACHERS = {name for name in curriculum.__all__ if name.endswith("GoalProposer")}


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


@pytest.mark.parametrize("path", TRAINERS, ids=lambda p: p.name)
def test_trainers_do_not_dispatch_on_teacher_classes(path):
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("isinstance", "issubclass"):
            names = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
            assert not names & TEACHERS, f"{path.name}:{node.lineno} dispatches on {names & TEACHERS}"


@pytest.mark.parametrize("path", TRAINERS, ids=lambda p: p.name)
def test_trainer_functions_are_at_most_60_lines(path):
    for node in ast.walk(_tree(path)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1
            if ast.get_docstring(node) is not None:
                length -= node.body[0].end_lineno - node.body[0].lineno + 1
            assert length <= 60, f"{path.name}:{node.lineno} {node.name} is {length} lines of code"


def test_plain_loop_example_imports_public_names_only():
    tree = _tree(ROOT / "examples" / "sac_curriculum_loop.py")
    modules = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    modules += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    ours = [m for m in modules if m.startswith("torchrl_dicurl")]
    assert ours and not [m for m in ours if m.startswith("torchrl_dicurl.trainers")], ours
    names = [a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("torchrl_dicurl")
             for a in n.names]
    assert not [n for n in names if n.startswith("_")], names


def test_the_data_layer_is_public():
    import torchrl_dicurl.data as data

    assert {"GoalReplayBuffer", "TrajectoryPool", "EpisodeFeedbackTracker", "make_her_replay_buffer"} <= set(data.__all__)
