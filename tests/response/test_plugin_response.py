"""`hil_bench.response(...)` in a user's test: checks in physical units, and what a
failing one says."""

from __future__ import annotations

from typing import TYPE_CHECKING

from tests.response.conftest import ROOT

if TYPE_CHECKING:
    from pathlib import Path

    import pytest

FOC = ROOT / "bench_configs" / "paper_foc.toml"
USER_TESTS = f'''
import pytest

CONFIG = r"{FOC}"


@pytest.fixture(scope="module")
def loops(hil_bench_module):
    return hil_bench_module.response(CONFIG, inject="i_q_ref", measure="i_q", amplitude=3.0,
                                     f_min_hz=50.0, f_max_hz=1000.0, points=8, periods=2)


def test_loops_are_fast_and_damped(loops):
    r = loops
    r.bandwidth_above(800.0)  # the closed current loop
    r.gain_below(1.5, above_hz=100.0)
    r.phase_margin_above(45.0)  # the speed loop, opened at the current reference


def test_current_loop_does_not_peak(loops):
    r = loops
    r.gain_below(0.0, above_hz=100.0)  # it does: the technical optimum peaks ~0.4 dB
'''


def test_response_checks_pass_and_fail_in_units(pytester: pytest.Pytester,
                                                tmp_path: Path) -> None:
    pytester.makepyfile(test_user=USER_TESTS)
    art = tmp_path / "art"
    result = pytester.runpytest("--hil-mode", "offline", "--hil-artifacts", str(art),
                                "--hil-no-plots", "-p", "no:cacheprovider")
    result.assert_outcomes(passed=1, failed=1)
    result.stdout.fnmatch_lines([
        "*HilAssertionError: gain_below(0 dB, above 100 Hz, i_q) failed on *(offline): "
        "expected < 0 dB, measured 0.* dB at * Hz; artefacts: *",
    ])
    assert any(art.rglob("response.json"))
