"""The runnable examples in hil.timing's and hil.runtime.rt's docstrings run."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["hil.timing.pacer", "hil.timing.suggest", "hil.runtime.rt"]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no runnable example"
    assert result.failed == 0
