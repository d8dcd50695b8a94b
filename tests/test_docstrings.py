"""Every ``Examples:`` block in the library runs (doctests of all modules)."""
from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import torchrl_dicurl

MODULES = sorted(
    name
    for _, name, _ in pkgutil.walk_packages(torchrl_dicurl.__path__, "torchrl_dicurl.")
    if not name.endswith("__main__")
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples that write files write them here
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples failed in {name}"
