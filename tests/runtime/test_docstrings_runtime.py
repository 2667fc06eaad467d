"""The runnable examples in hil.runtime's replay/shadow docstrings run."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["hil.runtime.conformance"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0
