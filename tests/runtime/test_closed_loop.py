"""The paper's claims as acceptance tests, written with the bench's pytest plugin.

The five shipped configs on the full working cycle (``scenarios/paper_cycle.toml``). The
same file runs in every mode it declares::

    pytest tests/runtime/test_closed_loop.py                       # offline (default)
    pytest tests/runtime/test_closed_loop.py --hil-mode lockstep   # two processes, a bus
    pytest tests/runtime/test_closed_loop.py --hil-mode lockstep \\
        --hil-interface socketcan --hil-channel vcan0              # on vcan0 (CI VM)

Lockstep reproduces offline bit for bit, so the claims hold identically there. Real time
is not declared: the paper configs apply each vector in the period it was computed for
(actuation delay 0), which only lockstep and offline do.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.testing import BenchRun, HilBench

pytestmark = pytest.mark.hil_modes("offline", "lockstep")

CONFIGS = Path(__file__).resolve().parents[2] / "bench_configs"


@pytest.fixture(scope="module")
def runs(hil_bench_module: HilBench) -> dict[str, BenchRun]:
    """Paper runs by config name, each run once per module when a test first needs it."""
    return {}


@pytest.fixture
def paper(runs: dict[str, BenchRun], hil_bench_module: HilBench,
          hil_record: Callable[[BenchRun], BenchRun]) -> Callable[[str], BenchRun]:
    """``paper(name)``: the full paper cycle of ``bench_configs/<name>.toml``."""

    def get(name: str) -> BenchRun:
        if name not in runs:
            runs[name] = hil_bench_module.run(CONFIGS / f"{name}.toml", name=name)
        return hil_record(runs[name])

    return get


@pytest.mark.parametrize("name", ["paper_mpc_position_el", "paper_mpc_position_designed",
                                  "paper_mpc_speed_p", "paper_foc"])
def test_position_error_rms_within_target(paper: Callable[[str], BenchRun], name: str) -> None:
    # SPEC §1 "what good looks like": ~1e-3 rad or better; 1.5e-3 leaves room for seeds
    paper(name).metric_below("position_error_rms_rad", 1.5e-3)


def test_foc_has_the_lowest_q_current_ripple(paper: Callable[[str], BenchRun]) -> None:
    names = ("paper_mpc_position_el", "paper_mpc_position_designed", "paper_mpc_speed_p",
             "paper_foc")
    ripple = {name: paper(name).metrics["iq_ripple_a"] for name in names}
    assert min(ripple, key=ripple.__getitem__) == "paper_foc", ripple


def test_p_plus_mpc_is_within_10_percent_of_full_mpc(paper: Callable[[str], BenchRun]) -> None:
    full = paper("paper_mpc_position_designed").metrics["position_error_rms_rad"]
    p_mpc = paper("paper_mpc_speed_p").metrics["position_error_rms_rad"]
    assert abs(p_mpc - full) <= 0.10 * full, (p_mpc, full)


def test_table_ii_in_si_units_oscillates(paper: Callable[[str], BenchRun]) -> None:
    si = paper("paper_mpc_position_si")
    el = paper("paper_mpc_position_el")
    assert si.metrics["position_error_rms_rad"] > 10 * el.metrics["position_error_rms_rad"]
    assert si.metrics["position_error_max_rad"] > 0.02  # the ±0.035 rad of zeta ~ 0.07
    # and it really oscillates: the error changes sign many times
    e = si.signal("position_error")
    big = e[np.abs(e) > 0.005]
    assert np.count_nonzero(np.diff(np.sign(big))) >= 4


def test_mpc_beats_foc_in_speed_tracking(paper: Callable[[str], BenchRun]) -> None:
    foc = paper("paper_foc").metrics["speed_error_rms_rad_s"]
    for name in ("paper_mpc_position_designed", "paper_mpc_speed_p"):
        assert paper(name).metrics["speed_error_rms_rad_s"] < foc, name


# (paper_mpc_position_el, less damped, takes ~6 ms after the first step: its speed swings)
@pytest.mark.parametrize("name", ["paper_mpc_position_designed", "paper_mpc_speed_p"])
def test_load_estimate_settles_within_0_02_nm_in_under_5_ms(
        paper: Callable[[str], BenchRun], name: str) -> None:
    run = paper(name)
    t = run.signal("t")
    err = run.signal("load_estimate_error")
    # the estimate's 1 ms moving mean (40 steps): at standstill one-count encoder steps make
    # the raw estimate jitter by ~0.008 N*m rms, which is not the estimate being unsettled
    mean = np.abs(np.convolve(err, np.ones(40) / 40, mode="same"))
    # each step's response until the next disturbance (the braking ramp at 0.2 s, the end)
    for step, until in ((0.15, 0.199), (0.30, 0.349)):
        window = (t >= step) & (t < until)
        late = t[window & (mean >= 0.02)]
        settle = late.max() - step if late.size else 0.0
        assert settle < 5e-3, (step, settle, run.artifacts)
    run.metric_below("load_torque_estimate_error_nm", 0.02)
    assert paper("paper_foc").metrics["load_torque_estimate_error_nm"] is None
