"""The counts' bound on the load (hil.report.load_bound) on trajectories made to order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.report.load_bound import feasible_interval

Q = 2.0 * math.pi / 65536  # one count, rad
J = 5.88e-4  # kg*m^2 (the paper's rotor; B = 0 here, so h = -s^2 / 2J exactly)
T_S = 25e-6  # s


def _window(omega: float, tau: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.arange(0.0, tau + 1e-12, T_S)
    theta = 0.3 + omega * t + 1.7e-3 * np.sin(2.0 * math.pi * 900.0 * t)  # a hunting rotor
    g = t  # angle per unit speed error
    h = -t * t / (2.0 * J)  # angle per unit load error (N*m) from t = 0
    return theta, g, h


@pytest.mark.parametrize("delta", [-0.03, 0.02])
def test_the_interval_holds_the_load_that_made_the_counts(delta: float) -> None:
    """Counts made with a load error ``delta`` (N*m) and checked against that trajectory:
    the truth fits, and the interval, 3 ms on, is narrower than |delta| (0.02 N*m moves the
    angle by 0.02 * (3 ms)^2 / 2J = 1.5e-4 rad, 1.6 counts, by the window's end)."""
    theta, g, h = _window(2.0, 3e-3)
    truth = theta + delta * h
    counts = np.floor(truth / Q).astype(np.int64)
    below, above = feasible_interval(truth, counts, Q, g, h)
    assert below <= 0.0 <= above
    assert max(-below, above) < abs(delta), (below, above)


@pytest.mark.parametrize("delta", [-0.03, 0.02])
def test_counts_made_by_another_load_contradict_the_trajectory(delta: float) -> None:
    """The same counts checked against the trajectory without the load error: 3 ms after
    its onset no angle and speed error explains them (ValueError); 0.3 ms after it
    (0.02 N*m: 1.5e-6 rad, 0.016 count) they still fit."""
    for tau, contradicts in ((0.3e-3, False), (3e-3, True)):
        theta, g, h = _window(2.0, tau)
        counts = np.floor((theta + delta * h) / Q).astype(np.int64)
        if contradicts:
            with pytest.raises(ValueError, match="contradict"):
                feasible_interval(theta, counts, Q, g, h)
        else:
            below, above = feasible_interval(theta, counts, Q, g, h)
            assert below <= delta <= above


def test_the_interval_narrows_as_counts_accumulate_and_widens_with_slack() -> None:
    """The set of loads that fit shrinks with the window (every count is one more
    constraint) and grows when each count is widened (room for model error)."""
    widths = []
    for tau in (1e-3, 2e-3, 4e-3):
        theta, g, h = _window(2.0, tau)
        counts = np.floor(theta / Q).astype(np.int64)
        below, above = feasible_interval(theta, counts, Q, g, h)
        assert below <= 0.0 <= above
        widths.append(above - below)
    assert widths[0] > widths[1] > widths[2], widths
    theta, g, h = _window(2.0, 2e-3)
    counts = np.floor(theta / Q).astype(np.int64)
    below, above = feasible_interval(theta, counts, Q, g, h, slack=0.2 * Q)
    assert above - below > widths[1]
