"""Real time, kill -9 of the firmware and, separately, of the hub: the plant applies its
configured safe state within ``watchdog_ticks`` periods of the last command it received,
the true currents then follow the analytic solution of the circuit that safe state forms,
and the plant writes its outputs (docs/design/safe-state.md).

The run: the shipped real-time config cut short (tests/shipped.py), time scale 1000 (25 ms
wall periods, room for this shared machine's stalls), killed 3.5 s into the run: in the
ramp, with ~40 A of q current flowing, so a wrong circuit shows as amperes.

Analytic references (docs/design/spec.md §1 dq model, L_d = L_q = L, star connection):

- **ASC** (and the zero vector 000, the same circuit): u_d = u_q = 0, so over a sample
  interval of speed omega_e the currents obey x' = A x + b with
  A = [[-R/L, w], [-w, -R/L]], b = [0, -w psi_p / L], solved exactly as
  x(t + h) = x_ss + exp(-R h / L) Rot(w h) (x(t) - x_ss); the speed is the plant's true
  speed from the same trace (mean of the sample's two ends).
- **Freewheel** at a line back-EMF (~1.3 V here) far below u_dc = 48 V: the diodes return
  the current to the link against 2/3 u_dc, every phase current reaches exactly zero
  within tau ln(1 + i0 / I_inf) (I_inf = 2 u_dc / (3 R), the standstill solution of
  tests/plant/test_safe_state.py) and stays there.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from tomltext import set_keys
from watchdog_rule import expected_trip, plant_ticks

from tests.runtime.test_run_ending import Bench, _wait_gone

if TYPE_CHECKING:
    from pathlib import Path

WATCHDOG_TICKS = 20
PERIOD_WALL_S = 25e-3  # 25 us x time scale 1000
T_S = 25e-6
R_S, L_S, POLE_PAIRS = 0.12, 0.33e-3, 5
PSI_P = 0.07 / (1.5 * POLE_PAIRS)  # k_t / (1.5 p)
U_DC = 48.0
TAU = L_S / R_S
I_INF = 2.0 * U_DC / (3.0 * R_S)
HOLD_MAX_TICKS = 1  # the shipped [safety] hold_max_ticks
ASC_ATOL_A = 1e-5
"""A: the exact solution over 5 us samples with the speed taken constant at its mean
(the speed moves ~0.02 rad/s per sample under ~2.6 N*m): measured <= 1.2e-6 A against
~40 A of current; a held vector or the freewheel's diodes would be off by amperes."""
KILL_AFTER_S = 3.5


@pytest.fixture
def realtime_config(tmp_path: Path, short_config) -> Any:  # type: ignore[no-untyped-def]
    def make(safe_state: str) -> Path:
        path: Path = short_config("paper_mpc_realtime", duration=2.0, load_at=0.5)
        text = path.read_text(encoding="utf-8")
        for old, new in (("time_scale = 400.0", "time_scale = 1000.0"),
                         ("watchdog_ticks = 20", f"watchdog_ticks = {WATCHDOG_TICKS}"),
                         ("u_dc = 48.0 ", f"u_dc = {U_DC} ")):
            assert old in text, old
            text = text.replace(old, new)
        assert f"hold_max_ticks = {HOLD_MAX_TICKS} " in text
        path.write_text(set_keys(text, "safety", {"safe_state": f'"{safe_state}"'}),
                        encoding="utf-8")
        return path

    return make


def _killed_run(config: Path, victim: str, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    bench = Bench([str(config), "--out", str(out), "--no-progress"], tmp_path / "bench.err")
    bench.wait_started()
    time.sleep(KILL_AFTER_S)
    procs = bench.children()
    assert set(procs) == {"plant", "firmware", "hub"}, procs
    os.kill(procs[victim], signal.SIGKILL)
    _wait_gone(list(procs.values()), timeout=30.0)
    assert bench.wait() == 3, bench.stderr
    return out


def _asc_reference(t: np.ndarray, omega: np.ndarray, i_d0: float, i_q0: float,
                   ) -> np.ndarray:
    """(i_d, i_q) of the shorted machine from (i_d0, i_q0) at t[0], sample by sample."""
    x = np.array([i_d0, i_q0])
    out = [x]
    for j in range(t.size - 1):
        h = float(t[j + 1] - t[j])
        w = POLE_PAIRS * 0.5 * float(omega[j] + omega[j + 1])
        a = np.array([[-R_S / L_S, w], [-w, -R_S / L_S]])
        x_ss = -np.linalg.solve(a, np.array([0.0, -w * PSI_P / L_S]))
        rot = np.array([[math.cos(w * h), math.sin(w * h)], [-math.sin(w * h), math.cos(w * h)]])
        x = x_ss + math.exp(-h / TAU) * rot @ (x - x_ss)
        out.append(x)
    return np.array(out)


def _outputs(out: Path) -> tuple[dict[str, Any], dict[str, Any], dict[str, np.ndarray],
                                 dict[str, np.ndarray]]:
    metrics = json.loads((out / "metrics.json").read_text())
    status = json.loads((out / "nodes" / "plant_status.json").read_text())
    with np.load(out / "trace.npz") as tr:
        trace = {k: tr[k] for k in tr.files}
    with np.load(out / "samples.npz") as sa:
        samples = {k: sa[k] for k in sa.files}
    # the plant wrote every step it stepped, the safe state's included
    assert trace["t"].size == metrics["steps"] > 0
    assert samples["t"][-1] == pytest.approx(trace["t"].size * T_S, abs=1e-12)
    assert np.all(np.isfinite(trace["i_a"]))
    return metrics, status, trace, samples


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(("victim", "safe_state"), [
    ("firmware", "asc"), ("hub", "asc"), ("hub", "freewheel")])
def test_kill_9_the_plant_applies_its_safe_state_and_the_currents_decay_as_it_says(
        victim: str, safe_state: str, realtime_config: Any, tmp_path: Path) -> None:
    out = _killed_run(realtime_config(safe_state), victim, tmp_path)
    _metrics, status, trace, samples = _outputs(out)
    last = status["last_answered"]  # the newest command the plant received
    assert last > 40  # the run was under way (the ramp)
    latched = np.nonzero(trace["latch"])[0]
    assert latched.size > 0, "no safe state in the trace"
    k_latch = int(latched[0])
    assert np.all(trace["latch"][k_latch:] != 0)  # latched to the end
    # within watchdog_ticks periods of the last command: the firmware's silence trips the
    # watchdog by its rule (ticks the machine held up count for the time they took); a
    # plant cut off from the bus latches at the tick it lost it
    if victim == "firmware":
        assert k_latch == expected_trip(plant_ticks(out / "nodes"), last, WATCHDOG_TICKS,
                                        period=PERIOD_WALL_S)
    assert last + 1 <= k_latch <= last + 1 + WATCHDOG_TICKS
    assert trace["t"].size > k_latch  # it kept stepping the safe state
    # the circuit from when the commands stopped acting: the last command acts over period
    # last + 1 (actuation delay 1), is held hold_max_ticks more, then zero voltage (000)
    k_zero = min(last + 2 + HOLD_MAX_TICKS, k_latch)
    assert np.all(trace["vector"][k_zero:k_latch] == 0)
    st, i_d, i_q = samples["t"], samples["i_d"], samples["i_q"]
    j0 = int(np.searchsorted(st, k_zero * T_S - 1e-12))
    assert abs(math.hypot(i_d[j0], i_q[j0])) > 5.0  # current worth decaying
    if safe_state == "asc":
        ref = _asc_reference(st[j0:], samples["omega"][j0:], i_d[j0], i_q[j0])
        np.testing.assert_allclose(ref[:, 0], i_d[j0:], rtol=0, atol=ASC_ATOL_A)
        np.testing.assert_allclose(ref[:, 1], i_q[j0:], rtol=0, atol=ASC_ATOL_A)
        # phase currents: the same decay seen through the true rotor angle
        th_e = POLE_PAIRS * trace["theta"]
        k = np.arange(k_zero, trace["t"].size)
        np.testing.assert_allclose(
            trace["i_a"][k], trace["i_d"][k] * np.cos(th_e[k]) - trace["i_q"][k] * np.sin(
                th_e[k]), rtol=0, atol=1e-9)
        return
    # freewheel: up to the latch the zero vector's decay, then the diodes
    j_latch = int(np.searchsorted(st, k_latch * T_S - 1e-12))
    ref = _asc_reference(st[j0:j_latch + 1], samples["omega"][j0:j_latch + 1], i_d[j0],
                         i_q[j0])
    np.testing.assert_allclose(ref[:, 0], i_d[j0:j_latch + 1], rtol=0, atol=ASC_ATOL_A)
    i0 = math.hypot(i_d[j_latch], i_q[j_latch])
    t_zero = TAU * math.log(1.0 + i0 / I_INF)  # ~0.4 ms at 40 A
    # 2x: the rotation (back-EMF ~1.3 V against 32 V of the diodes' 2/3 u_dc) and the
    # phase whose diode stops first change the standstill bound by a few per cent
    after = st > st[j_latch] + 2.0 * t_zero
    assert after.sum() > 20
    assert np.all(i_d[after] == 0.0)
    assert np.all(i_q[after] == 0.0)
    rows = trace["t"] > st[j_latch] + 2.0 * t_zero + T_S
    for phase in ("i_a", "i_b", "i_c"):
        assert np.all(trace[phase][rows] == 0.0), phase
