"""The runnable examples in hil.link's docstrings run (python-control docstrings_test style)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "hil.link.bus",
    "hil.link.budget",
    "hil.link.codec",
    "hil.link.e2e",
    "hil.link.hub",
    "hil.link.receiver",
    "hil.link.sequence",
    "hil.link.wire",
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
