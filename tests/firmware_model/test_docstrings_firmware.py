"""The runnable examples in the firmware model's and the plant's docstrings (compiled or not)."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = [
    "firmware_model.design", "hil.feasibility",
    "firmware_model.decision", "firmware_model.ekf", "firmware_model.firmware",
    "firmware_model.foc", "firmware_model.jit",
    "firmware_model.mpc", "firmware_model.predictor", "firmware_model.ramp",
    "firmware_model.sensors", "firmware_model.svpwm",
    "firmware_model.transforms", "firmware_model.weights",
    "hil.plant.pmsm", "hil.plant.sensors", "hil.plant.params",
]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
