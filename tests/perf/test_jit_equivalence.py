"""The compiled kernels and their plain-Python run (the same source) agree bit for bit.

A closed loop is run in this process (compiled when numba is installed) and in a child
process with ``HIL_JIT=0`` (plain Python, numba not even imported); every trace column,
every 5 µs sample and every metric but the wall-clock ones must be identical.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_model import jit

ROOT = Path(__file__).resolve().parents[2]
WALL_CLOCK_KEYS = {"firmware_step_median_us", "loop_wall_s"}

VARIANTS = {
    "designed": ("paper_mpc_position_designed", {}),
    "designed_rk4": ("paper_mpc_position_designed", {"plant.integrator": "rk4"}),
    # a salient motor: the interval solution with its i_d * i_q product
    "foc_salient": ("paper_foc", {"motor.l_q": 0.5e-3}),
    "designed_delay1": ("paper_mpc_position_designed", {"timing.actuation_delay_steps": 1}),
    "speed_p": ("paper_mpc_speed_p", {}),
    "foc": ("paper_foc", {}),
    "foc_delay1": ("paper_foc", {"timing.actuation_delay_steps": 1}),
    # the over-current trip inside the integration, then the diodes (freewheel) / the ASC
    "designed_trip_freewheel": ("paper_mpc_position_designed",
                                {"safety.i_trip": 20.0, "safety.safe_state": "freewheel"}),
    "foc_trip_asc": ("paper_foc", {"safety.i_trip": 20.0}),
    # a load ramp and a table (the load per sub-step), the second under the diodes
    "designed_load_ramp": ("paper_mpc_position_designed",
                           {"scenario.load_steps": [],
                            "scenario.load_ramps": [[0.005, 0.012, 0.3], [0.015, 0.02, -0.1]]}),
    "foc_load_table_freewheel": ("paper_foc",
                                 {"scenario.load_steps": [],
                                  "scenario.load_table": [[0.004, 0.0], [0.01, 0.3],
                                                          [0.016, -0.2]],
                                  "safety.i_trip": 20.0, "safety.safe_state": "freewheel"}),
    # the DC-link model: charged by the braking from 20 ms, held by the chopper / tripping
    "designed_dc_link": ("paper_mpc_position_designed",
                         {"dc_link.capacitance": 2e-4, "dc_link.r_source": 0.05,
                          "dc_link.u_chopper": 48.5, "dc_link.r_chopper": 2.0}),
    "foc_dc_link_trip": ("paper_foc",
                         {"dc_link.capacitance": 1e-4, "dc_link.r_source": 0.1,
                          "dc_link.rectifier": False, "dc_link.u_trip": 48.2,
                          "safety.safe_state": "freewheel"}),
}

RUNNER = """
import json, sys, tomllib
import numpy as np
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from test_jit_equivalence import run
out = Path(sys.argv[3])
arrays, metrics = run(sys.argv[2])
np.savez(out / "run.npz", **arrays)
(out / "metrics.json").write_text(json.dumps(metrics))
numba = sorted(m for m in sys.modules if m.startswith("numba"))
(out / "modules.json").write_text(json.dumps(numba))
"""


def variant_config(name: str):  # type: ignore[no-untyped-def]
    """A 25 ms cut of a paper config with a ramp, a load step at 15 ms and the overrides."""
    from hil.config import BenchConfig
    from tests.shipped import short_cycle_doc

    base, overrides = VARIANTS[name]
    path = ROOT / "bench_configs" / f"{base}.toml"
    data = short_cycle_doc(path, duration=0.025, load_at=0.015, start=0.002, stop=0.02)
    for key, value in overrides.items():
        section, leaf = key.split(".")
        data.setdefault(section, {})[leaf] = value
    return BenchConfig.from_dict(data, source=f"{path} ({name})", path=path)


def run(name: str) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Simulate a variant: its trace and sample columns, and its metrics."""
    from hil.report.metrics import compute_metrics
    from hil.report.outputs import trace_arrays
    from hil.runtime.offline import simulate

    config = variant_config(name)
    result = simulate(config)
    arrays = {f"trace_{k}": v for k, v in trace_arrays(config, result.plant,
                                                      result.firmware).items()}
    for field in ("t", "i_d", "i_q", "omega", "theta", "t_load"):
        arrays[f"sample_{field}"] = np.asarray(getattr(result.samples, field))
    arrays["leg_transitions"] = np.asarray(result.plant.leg_transitions)
    metrics = compute_metrics(config, result.plant, result.samples, result.firmware,
                              result.loop_wall_s, plant_intervals=result.plant_intervals)
    return arrays, {k: v for k, v in metrics.items() if k not in WALL_CLOCK_KEYS}


def _plain_python_run(name: str, tmp_path: Path) -> tuple[dict[str, np.ndarray], dict, list]:
    env = {**os.environ, "HIL_JIT": "0"}
    here = str(Path(__file__).resolve().parent)
    proc = subprocess.run([sys.executable, "-c", RUNNER, here, name, str(tmp_path)],
                          capture_output=True, text=True, timeout=600, check=False, env=env,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    with np.load(tmp_path / "run.npz") as data:
        arrays = {k: data[k] for k in data.files}
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    modules = json.loads((tmp_path / "modules.json").read_text())
    return arrays, metrics, modules


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_compiled_and_plain_python_runs_are_bit_identical(name: str, tmp_path: Path) -> None:
    if not jit.JIT:
        pytest.skip("numba is not installed or switched off here: nothing compiled to compare")
    got, metrics = run(name)
    want, want_metrics, numba_modules = _plain_python_run(name, tmp_path)
    assert numba_modules == []  # HIL_JIT=0: the plain run never imported numba
    assert sorted(got) == sorted(want)
    for key, column in want.items():
        assert column.dtype == got[key].dtype, key
        assert np.array_equal(got[key], column, equal_nan=True), key
    assert json.loads(json.dumps(metrics)) == want_metrics
    assert got["trace_t"].size == variant_config(name).steps


def test_switched_off_jit_runs_without_numba(tmp_path: Path) -> None:
    """HIL_JIT=0: the product imports and runs with no trace of numba (as where it is absent)."""
    code = ("import sys; from firmware_model import jit; assert not jit.JIT; "
            "from hil.config import BenchConfig; from hil.runtime.offline import simulate; "
            "c = BenchConfig.from_toml('bench_configs/paper_foc.toml').with_duration(0.002); "
            "r = simulate(c); assert len(r.plant.t) == c.steps; "
            "assert not any(m.startswith('numba') for m in sys.modules), 'numba imported'")
    for env in ({"HIL_JIT": "0"}, {"NUMBA_DISABLE_JIT": "1"}, {"HIL_IN_VM": "1"}):
        clean = {k: v for k, v in os.environ.items() if k not in ("HIL_JIT", "HIL_IN_VM")}
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              timeout=300, check=False, env={**clean, **env}, cwd=ROOT)
        assert proc.returncode == 0, (env, proc.stderr)


def test_chunked_loop_with_progress_equals_one_call(monkeypatch: pytest.MonkeyPatch) -> None:
    """The offline loop reports progress between chunks of the compiled loop: same bits."""
    from hil.runtime import offline

    config = variant_config("designed_delay1")
    whole = offline.simulate(config)
    monkeypatch.setattr(offline, "CHUNK_STEPS", 128)
    calls: list[tuple[int, int]] = []
    chunked = offline.simulate(config, lambda done, total: calls.append((done, total)))
    assert calls[-1] == (config.steps, config.steps)
    assert len(calls) >= config.steps // 128
    for name in ("t", "theta", "omega", "i_d", "i_q", "i_a_meas", "encoder", "vector"):
        assert np.array_equal(getattr(chunked.plant, name), getattr(whole.plant, name)), name
    assert chunked.firmware.theta_hat == whole.firmware.theta_hat
    assert np.array_equal(chunked.samples.i_q, whole.samples.i_q)
