"""What a firmware step, a plant step and the offline loop cost, against the straightforward
numpy versions (issue "Performance").

    .venv/bin/python benchmarks/bench_perf.py            # everything (~1-2 min, two cold compiles)
    .venv/bin/python benchmarks/bench_perf.py --quick    # fewer steps, no cold compile

Prints medians (µs) per call and the ratio to the reference path:

* firmware step (EKF + 7 candidates + cost; FOC: its whole step), called once per step from
  Python with the measurements of a recorded closed loop of the paper cycle: the numpy
  reference (``tests/firmware_model/reference_mpc.py``, the tests' oracle), the product's
  kernels run as plain Python (``HIL_JIT=0``, a child process) and compiled (numba);
* plant step per 25 µs of simulated time: a straightforward numpy RK4 with 1 µs sub-steps
  (written below, the reference), the product's plant (RK4 on <= 5 µs sub-steps: the
  :func:`hil.plant.pmsm.advance` kernel and the whole :meth:`PlantEmulator.step` with sensors
  and logging), plain and compiled;
* the offline loop on the paper cycle (``loop_wall_s``, real-time factor = 0.35 s / wall);
* start-up: ``import numba``, first compile of every kernel into an empty cache, and the same
  start-up with the cache filled (what every later process pays);
* the plant's interval solution (``[plant] integrator = "closed_form"``, the default) against
  RK4 selected (``"rk4"``): the whole offline loop on the paper cycle and the plant step alone
  (the recorded commands replayed through the emulator's step inside one compiled loop, no
  firmware, no Python dispatch), median of ``--runs`` alternating runs each, compiled and
  plain Python (``HIL_JIT=0``) as ratios; the accuracy against a converged 0.1 µs RK4 over the
  issue's two 20 ms windows (deterministic: also tests/plant/test_interval.py); the sweep
  throughput (``hil sweep --workers 2``, runs per second) with each.

    .venv/bin/python benchmarks/bench_perf.py --plant-only           # the plant part alone
    .venv/bin/python benchmarks/bench_perf.py --plant-only --quick   # a smoke run
    .venv/bin/python benchmarks/bench_perf.py --shipped-table        # metrics, both paths

No figure here is asserted by a test; medians are over every call, best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.plant.converged: the accuracy reference
CONFIGS = {
    "mpc": ROOT / "bench_configs" / "paper_mpc_position_designed.toml",
    "p_mpc": ROOT / "bench_configs" / "paper_mpc_speed_p.toml",
    "foc": ROOT / "bench_configs" / "paper_foc.toml",
}


def _median_per_call(fn: Any, args: list[Any], repeat: int) -> float:
    """Median wall time (µs) of ``fn(a)`` over ``args``, best of ``repeat`` passes."""
    clock = time.perf_counter_ns
    best = math.inf
    for _ in range(repeat):
        times = []
        for a in args:
            t0 = clock()
            fn(a)
            times.append(clock() - t0)
        best = min(best, statistics.median(times) / 1e3)
    return best


def _recorded_loop(name: str, steps: int) -> tuple[Any, list[Any], list[Any]]:
    """Config, measurements and commands of the first ``steps`` steps of the paper cycle."""
    from firmware_model.signals import GateCommand, Measurement, PwmCommand
    from hil.config import BenchConfig
    from hil.report.outputs import trace_arrays
    from hil.runtime.offline import simulate

    config = BenchConfig.from_toml(CONFIGS[name])
    # the busy middle of the cycle: ramp, hold, load step
    result = simulate(config)
    trace = trace_arrays(config, result.plant, result.firmware)
    lsb = config.sensors.adc_lsb
    first = 0
    idx = range(first, min(first + steps, config.steps))
    meas = [Measurement(counter=k & 0xFF, i_a_code=round(trace["i_a_meas"][k] / lsb),
                        i_b_code=round(trace["i_b_meas"][k] / lsb),
                        encoder_count=int(trace["encoder"][k])) for k in idx]
    if name == "foc":
        codes = [round(trace[c][k] * 4095) for c in ("duty_a", "duty_b", "duty_c") for k in idx]
        n = len(meas)
        commands: list[Any] = [PwmCommand(counter=0, duty_a_code=codes[i],
                                          duty_b_code=codes[n + i], duty_c_code=codes[2 * n + i])
                               for i in range(n)]
    else:
        commands = [GateCommand(counter=0, vector=int(trace["vector"][k])) for k in idx]
    return config, meas, commands


def product_figures(steps: int, repeat: int) -> dict[str, Any]:
    """Per-call medians of the product's paths in this process's mode (plain or compiled)."""
    from firmware_model import jit
    from firmware_model.firmware import build_firmware
    from hil.plant.motor import PmsmPlant
    from hil.runtime.offline import build_plant, simulate

    out: dict[str, Any] = {"jit": jit.JIT}
    for name in ("mpc", "p_mpc", "foc"):
        config, meas, commands = _recorded_loop(name, steps)
        fw = build_firmware(config.firmware)

        def fw_step(m: Any, fw: Any = fw) -> None:
            fw.step(m)

        fw.reset()
        out[f"firmware_{name}_us"] = _median_per_call(fw_step, meas, repeat)
        if name == "mpc":
            plant = build_plant(config)
            plant.start()
            out["plant_emulator_step_us"] = _median_per_call(plant.step, commands, repeat)
            pmsm = PmsmPlant(config.motor, config.scenario.load)
            pmsm.reset()
            u_dc = config.inverter.u_dc
            from hil.plant.inverter import vector_voltage

            volts = [vector_voltage(c.vector, u_dc) for c in commands]
            period = config.control_period
            k = [0]

            def plant_advance(v: tuple[float, float], pmsm: PmsmPlant = pmsm,
                              k: list[int] = k, period: float = period) -> None:
                k[0] += 1
                pmsm.advance(v[0], v[1], k[0] * period)

            out["plant_advance_us"] = _median_per_call(plant_advance, volts[:steps], 1)
    for name in ("mpc", "p_mpc", "foc"):
        config = _recorded_loop(name, 1)[0]
        walls, fw_inside = [], []
        for _ in range(max(3, repeat)):
            result = simulate(config)
            walls.append(result.loop_wall_s)
            fw_inside.append(statistics.median(result.firmware.step_ns) / 1e3)
        out[f"loop_{name}_wall_s"] = min(walls)
        out[f"loop_{name}_wall_median_s"] = statistics.median(walls)
        out[f"loop_{name}_firmware_us"] = statistics.median(fw_inside)
    config = _recorded_loop("mpc", 1)[0]
    out["sim_time_s"] = config.scenario.duration
    return out


def reference_figures(steps: int, repeat: int) -> dict[str, Any]:
    """The straightforward numpy versions: reference MPC firmware and a 1 µs RK4 plant."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "firmware_model"))
    from reference_mpc import ReferenceMpcFirmware  # the tests' numpy oracle

    out: dict[str, Any] = {}
    for name in ("mpc", "p_mpc"):
        config, meas, _ = _recorded_loop(name, steps)
        ref = ReferenceMpcFirmware(config.firmware)
        out[f"firmware_{name}_us"] = _median_per_call(ref.step, meas, repeat)
    config, _, commands = _recorded_loop("mpc", steps)
    plant = NumpyRk4Plant(config.motor, config.inverter.u_dc, config.control_period)
    out["plant_advance_us"] = _median_per_call(plant.step, [c.vector for c in commands], 1)
    return out


class NumpyRk4Plant:
    """Reference plant: the dq model on numpy arrays, RK4 with 1 µs sub-steps, 25 per step."""

    def __init__(self, motor: Any, u_dc: float, period: float, h: float = 1e-6) -> None:
        self.m = motor
        self.u_dc = u_dc
        self.n_sub = round(period / h)
        self.h = period / self.n_sub
        self.x = np.array([0.0, 0.0, 0.0, 0.0])
        self.t_load = 0.0

    def _f(self, x: np.ndarray, u_ab: np.ndarray) -> np.ndarray:
        m = self.m
        c, s = np.cos(m.p * x[3]), np.sin(m.p * x[3])
        u_d = u_ab[0] * c + u_ab[1] * s
        u_q = -u_ab[0] * s + u_ab[1] * c
        i_d, i_q, w = x[0], x[1], x[2]
        return np.array([
            (u_d - m.r_s * i_d + m.p * w * m.l_q * i_q) / m.l_d,
            (u_q - m.r_s * i_q - m.p * w * (m.l_d * i_d + m.psi_p)) / m.l_q,
            (1.5 * m.p * (m.psi_p * i_q + (m.l_d - m.l_q) * i_d * i_q) - m.b_visc * w
             - self.t_load) / m.j_rotor,
            w,
        ])

    def step(self, vector: int) -> None:
        s_a, s_b, s_c = (vector >> 2) & 1, (vector >> 1) & 1, vector & 1
        u_ab = np.array([self.u_dc * (2 * s_a - s_b - s_c) / 3.0,
                         self.u_dc * (s_b - s_c) / np.sqrt(3.0)])
        x, h = self.x, self.h
        for _ in range(self.n_sub):
            k1 = self._f(x, u_ab)
            k2 = self._f(x + 0.5 * h * k1, u_ab)
            k3 = self._f(x + 0.5 * h * k2, u_ab)
            k4 = self._f(x + h * k3, u_ab)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x



def load_avg() -> str:
    """The 1, 5 and 15 min load averages ("-" where the system has none)."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "-"


def _replay_kernel() -> Any:
    from firmware_model.jit import kernel
    from hil.plant.step import ENABLED, emulator_step

    @kernel
    def replay_steps(f: Any, n: Any, samples: Any, rows: Any, vectors: Any) -> None:
        """The recorded gate vectors through the emulator's step, one compiled loop."""
        for k in range(vectors.size):
            emulator_step(f, n, samples, rows, vectors[k], 0, 0, 0, ENABLED)

    return replay_steps


def alternating(runs: int, items: list[tuple[str, Any]],
                measure: Any) -> dict[str, list[float]]:
    """``measure(item)`` for every ``(name, item)``, ``runs`` rounds in alternating order
    (ABBA: the machine's drift and the order hit each alike); the figures per name."""
    out: dict[str, list[float]] = {name: [] for name, _ in items}
    for run in range(runs):
        for name, item in items if run % 2 == 0 else list(reversed(items)):
            out[name].append(measure(item))
    return out


class PlantReplay:
    """The recorded gate vectors of one closed loop replayed through the emulator's step
    (``hil.plant.step.emulator_step``) inside one compiled loop: no firmware, no Python
    dispatch. :meth:`time_step` builds a fresh plant of a config and returns the time per
    step (µs) on ``clock``; :attr:`intervals` keeps each integrator's ``plant_intervals``."""

    def __init__(self, vectors: np.ndarray, clock: Any = time.perf_counter) -> None:
        self.vectors = vectors
        self.clock = clock
        self.kernel = _replay_kernel()
        self.intervals: dict[str, dict[str, int]] = {}

    def time_step(self, config: Any) -> float:
        """One replay of :attr:`vectors` on a fresh plant of ``config``: µs per step."""
        from firmware_model import jit
        from hil.runtime.offline import build_plant

        plant = build_plant(config)
        plant.start()
        plant.reserve(self.vectors.size + 1)
        buf = plant.buffers
        if jit.JIT:  # compile (or load) outside the timing
            self.kernel(buf.f, buf.n, buf.samples, buf.rows, self.vectors[:0])
        t0 = self.clock()
        self.kernel(buf.f, buf.n, buf.samples, buf.rows, self.vectors)
        elapsed = self.clock() - t0
        self.intervals[config.integrator.value] = plant.intervals
        return float(elapsed / self.vectors.size * 1e6)


def plant_figures(runs: int, steps: int | None) -> dict[str, Any]:
    """Interval solution vs RK4 in this process's mode: loop and plant step, alternating."""
    from dataclasses import replace

    from firmware_model import jit
    from hil.config import BenchConfig
    from hil.plant.params import Integrator
    from hil.runtime.offline import simulate

    config = BenchConfig.from_toml(CONFIGS["mpc"])
    if steps is not None:
        config = config.with_duration(steps * config.control_period)
    configs = [(i.value, replace(config, integrator=i)) for i in Integrator]
    firmware: dict[str, list[float]] = {i.value: [] for i in Integrator}

    def loop_s(c: Any) -> float:
        result = simulate(c)
        firmware[c.integrator.value].append(statistics.median(result.firmware.step_ns) / 1e3)
        return float(result.loop_wall_s)

    loop = alternating(runs, configs, loop_s)
    replay = PlantReplay(np.asarray(simulate(config).plant.vector, dtype=np.int64))
    step = alternating(runs, configs, replay.time_step)
    return {"jit": jit.JIT, "steps": config.steps, "sim_time_s": config.scenario.duration,
            "loop_s": loop, "firmware_us": firmware, "plant_step_us": step,
            "intervals": replay.intervals}


def accuracy_figures() -> dict[str, Any]:
    """The issue's two 20 ms windows: max |error| vs the converged reference."""
    from hil.config import BenchConfig
    from hil.plant.params import Integrator
    from tests.plant.converged import (
        WINDOW_START,
        closed_loop_window,
        converged_samples,
        cycle_text,
        max_errors,
        replay,
    )
    from tests.shipped import config_text

    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="hil-accuracy-") as tmp:
        for name, start in WINDOW_START.items():
            path = Path(tmp) / f"{name}.toml"
            path.write_text(cycle_text(config_text(CONFIGS["mpc"]), name), encoding="utf-8")
            config = BenchConfig.from_toml(path)
            window = closed_loop_window(config, start)
            ref = converged_samples(config.motor, window, config.control_period)
            out[name] = {
                integrator.value: max_errors(replay(config.motor, window,
                                                    config.control_period,
                                                    integrator=integrator), ref)
                for integrator in Integrator}
    return out


def sweep_figures(points: int, duration: float | None, workers: int = 2) -> dict[str, Any]:
    """Runs per second of ``hil sweep --workers 2`` over ``points`` seeds, each integrator."""
    out: dict[str, Any] = {}
    seeds = ",".join(str(s) for s in range(1, points + 1))
    for integrator in ("rk4", "closed_form"):
        with tempfile.TemporaryDirectory(prefix="hil-sweep-") as tmp:
            cmd = [sys.executable, "-m", "hil.cli.main", "sweep", str(CONFIGS["mpc"]),
                   "--out", tmp, "--grid", f"scenario.seed={seeds}", "--set",
                   f"plant.integrator={integrator}", "--workers", str(workers),
                   "--no-progress"]
            if duration is not None:
                cmd += ["--duration", str(duration)]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT)
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                print(proc.stderr, file=sys.stderr)
                out[integrator] = None
                continue
            out[integrator] = {"wall_s": wall, "runs_per_s": points / wall}
    out["points"] = points
    out["workers"] = workers
    out["duration_s"] = duration
    return out


def _plain_plant_figures(runs: int, steps: int) -> dict[str, Any] | None:
    env = {**os.environ, "HIL_JIT": "0"}
    proc = subprocess.run([sys.executable, __file__, "--plant-worker", "--runs", str(runs),
                           "--steps", str(steps)], capture_output=True, text=True, env=env,
                          check=False, cwd=ROOT)
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return None
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def _ratios(data: dict[str, Any]) -> tuple[float, float, float, float]:
    loop = {k: statistics.median(v) for k, v in data["loop_s"].items()}
    step = {k: statistics.median(v) for k, v in data["plant_step_us"].items()}
    return (loop["rk4"], loop["closed_form"], step["rk4"], step["closed_form"])


def plant_report(fast: dict[str, Any], plain: dict[str, Any] | None,
                 accuracy: dict[str, Any] | None, sweep: dict[str, Any] | None,
                 load: tuple[str, str]) -> None:
    """Print the interval solution's figures (issue 29)."""
    print("\nplant: interval solution (closed_form) vs RK4 selected, paper cycle (designed MPC)")
    print(f"  load average before {load[0]}, after {load[1]}")
    for label, data in (("compiled", fast), ("plain Python (HIL_JIT=0)", plain)):
        if not data:
            continue
        l_rk4, l_cf, s_rk4, s_cf = _ratios(data)
        runs = len(data["loop_s"]["rk4"])
        sim = data["sim_time_s"]
        print(f"  {label}, median of {runs} alternating runs, {data['steps']} steps:")
        print(f"    offline loop   rk4 {l_rk4 * 1e3:8.1f} ms (RTF {sim / l_rk4:6.1f})   "
              f"closed_form {l_cf * 1e3:8.1f} ms (RTF {sim / l_cf:6.1f})   "
              f"speed-up {l_rk4 / l_cf:5.2f}x  (target >= 2.4x compiled)")
        fw = {k: statistics.median(v) for k, v in data["firmware_us"].items()}
        print(f"    firmware step inside the loop: rk4 run {fw['rk4']:.3g} µs, "
              f"closed_form run {fw['closed_form']:.3g} µs")
        print(f"    plant step     rk4 {s_rk4:8.3f} µs              closed_form {s_cf:8.3f} µs"
              f"              speed-up {s_rk4 / s_cf:5.2f}x  (target >= 4x compiled)")
        print(f"    plant_intervals: {data['intervals']}")
    if accuracy:
        print("  accuracy, max |error| over the 5 µs samples vs a converged 0.1 µs RK4 "
              "(bound 1e-8 A, 1e-8 rad/s):")
        for name, title in (("ramp", "0-20 ms from rest through the ramp start"),
                            ("load", "50-70 ms at 200 rad/s, 0.4 N*m step at 60 ms")):
            cf, rk = accuracy[name]["closed_form"], accuracy[name]["rk4"]
            print(f"    {title:46s} closed_form {cf[0]:.2e} A {cf[1]:.2e} rad/s | "
                  f"RK4 5 µs {rk[0]:.2e} A {rk[1]:.2e} rad/s")
    if sweep:
        dur = sweep["duration_s"]
        span = "the whole cycle" if dur is None else f"{dur:g} s"
        print(f"  sweep throughput, hil sweep --workers {sweep['workers']}, {sweep['points']} "
              f"seeds of {span}:")
        for integrator in ("rk4", "closed_form"):
            row = sweep.get(integrator)
            if row:
                print(f"    {integrator:12s} {row['runs_per_s']:.3f} runs/s "
                      f"({row['wall_s']:.1f} s)")


SHIPPED_KEYS = (("position_error_rms_rad", "pos RMS rad"), ("speed_error_rms_rad_s",
                 "speed RMS rad/s"), ("iq_ripple_a", "i_q ripple A"), ("id_rms_a", "i_d RMS A"),
                ("current_peak_a", "peak A"), ("switching_frequency_hz", "f_sw Hz"),
                ("load_torque_estimate_error_nm", "T_l est. N·m"))


def shipped_table() -> str:
    """Every shipped config's metrics with RK4 selected / the interval solution (Markdown;
    deterministic: docs/results/plant_step.md)."""
    from dataclasses import replace

    from hil.config import BenchConfig
    from hil.plant.params import Integrator
    from hil.report.metrics import compute_metrics
    from hil.runtime.offline import simulate

    lines = ["| config | " + " | ".join(t for _, t in SHIPPED_KEYS)
             + " | largest relative change | plant_intervals (closed_form / integrator) |",
             "|---|" + "---|" * (len(SHIPPED_KEYS) + 2)]
    for path in sorted((ROOT / "bench_configs").glob("*.toml")):
        config = BenchConfig.from_toml(path)
        figures = {}
        for integrator in (Integrator.RK4, Integrator.CLOSED_FORM):
            c = replace(config, integrator=integrator)
            r = simulate(c)
            figures[integrator] = compute_metrics(c, r.plant, r.samples, r.firmware,
                                                  r.loop_wall_s,
                                                  plant_intervals=r.plant_intervals)
        old, new = figures[Integrator.RK4], figures[Integrator.CLOSED_FORM]
        cells, worst = [], 0.0
        for key, _ in SHIPPED_KEYS:
            x, y = old[key], new[key]
            if x is None:
                cells.append("—")
                continue
            worst = max(worst, abs(x - y) / abs(x) if x else abs(y))
            cells.append(f"{x:.4g} / {y:.4g}")
        count = new["plant_intervals"]
        lines.append(f"| `{path.stem}` | " + " | ".join(cells) + f" | {worst:.1e} | "
                     f"{count['closed_form']} / {count['integrator']} |")
    return "\n".join(lines)


STARTUP = """
import json, time
t0 = time.perf_counter()
from firmware_model import jit
t_import = time.perf_counter() - t0
from hil.config import BenchConfig
from firmware_model.firmware import build_firmware
from hil.runtime.offline import build_plant, simulate
cfgs = {n: BenchConfig.from_toml(p) for n, p in %r.items()}
out = {"jit": jit.JIT, "import_numba_s": jit.IMPORT_S, "import_s": t_import}
def timed(key, fn):
    t = time.perf_counter()
    fn()
    out[key] = time.perf_counter() - t
timed("mpc_firmware_s", lambda: build_firmware(cfgs["mpc"].firmware))
timed("foc_firmware_s", lambda: build_firmware(cfgs["foc"].firmware))
timed("plant_s", lambda: build_plant(cfgs["mpc"]))
timed("loop_s", lambda: simulate(cfgs["mpc"].with_duration(1e-4)))
out["total_s"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def startup_figures() -> dict[str, Any]:
    """Import and compile times into an empty cache (cold) and from the filled cache (warm)."""
    code = STARTUP % {k: str(v) for k, v in CONFIGS.items()}
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="hil-jit-cache-") as cache:
        env = {**os.environ, "HIL_JIT_CACHE_DIR": cache}
        for label in ("cold", "warm"):
            proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                  env=env, check=True, cwd=ROOT)
            out[label] = json.loads(proc.stdout.strip().splitlines()[-1])
        out["cache_mib"] = sum(p.stat().st_size for p in Path(cache).rglob("*")
                               if p.is_file()) / 2**20
    proc = subprocess.run([sys.executable, "-c", "import time; t = time.perf_counter(); "
                           "import numba; print(time.perf_counter() - t)"],
                          capture_output=True, text=True, check=False)
    out["import_numba_alone_s"] = float(proc.stdout) if proc.returncode == 0 else None
    return out


def _plain_figures(steps: int, repeat: int) -> dict[str, Any] | None:
    env = {**os.environ, "HIL_JIT": "0"}
    proc = subprocess.run([sys.executable, __file__, "--worker", "--steps", str(steps),
                           "--repeat", str(repeat)], capture_output=True, text=True, env=env,
                          check=False, cwd=ROOT)
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return None
    result: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def _fmt(value: float | None, unit: str = "") -> str:
    if value is None:
        return "-"
    return f"{value:.3g}{unit}"


def report(ref: dict[str, Any], plain: dict[str, Any] | None, fast: dict[str, Any],
           startup: dict[str, Any] | None) -> None:
    """Print the tables."""
    jit_label = "compiled" if fast["jit"] else "plain (no numba)"
    print(f"per call, median µs (best of the passes); ratio = reference / {jit_label}\n")
    print(f"{'':38s}{'numpy ref':>11s}{'plain Python':>14s}{jit_label:>11s}{'ratio':>9s}")
    rows = [
        ("firmware step, full MPC", "firmware_mpc_us"),
        ("firmware step, P + MPC", "firmware_p_mpc_us"),
        ("firmware step, FOC (no numpy ref)", "firmware_foc_us"),
        ("plant step per 25 µs: integration", "plant_advance_us"),
        ("plant step per 25 µs: PlantEmulator.step", "plant_emulator_step_us"),
    ]
    for label, key in rows:
        r = ref.get(key) if key != "plant_emulator_step_us" else ref.get("plant_advance_us")
        p = plain.get(key) if plain else None
        f = fast[key]
        ratio = f"{r / f:.0f}x" if r else "-"
        print(f"{label:38s}{_fmt(r):>11s}{_fmt(p):>14s}{_fmt(f):>11s}{ratio:>9s}")
    print("\n(reference plant: numpy RK4, 1 µs sub-steps; the product's plant: the interval "
          "solution, within 1e-8 A of a converged 0.1 µs RK4, see below)")
    sim = fast["sim_time_s"]
    print(f"\noffline loop, paper cycle ({sim:g} s, {round(sim / 25e-6)} steps of the designed "
          "MPC config):")
    for label, data in (("plain Python", plain), (jit_label, fast)):
        if data:
            wall = data["loop_mpc_wall_s"]
            print(f"  {label:16s} loop_wall_s {wall * 1e3:7.1f} ms (median "
                  f"{data['loop_mpc_wall_median_s'] * 1e3:.1f} ms), real-time factor "
                  f"{sim / wall:5.1f}")
    print("\nfirmware step timed inside the offline loop (metrics.json firmware_step_median_us), "
          "µs; whole loop per step:")
    for label, data in (("plain Python", plain), (jit_label, fast)):
        if data:
            parts = []
            for name, title in (("mpc", "full MPC"), ("p_mpc", "P+MPC"), ("foc", "FOC")):
                steps = round(sim / (1e-4 if name == "foc" else 25e-6))
                parts.append(f"{title} {data[f'loop_{name}_firmware_us']:.3g} "
                             f"({data[f'loop_{name}_wall_s'] / steps * 1e6:.3g}/step)")
            print(f"  {label:16s} " + ", ".join(parts))
    if startup:
        print("\nstart-up (fresh process; s):")
        print(f"  import numba alone: {_fmt(startup['import_numba_alone_s'])}")
        for label in ("cold", "warm"):
            s = startup[label]
            what = "empty cache: first compile" if label == "cold" else "filled cache"
            print(f"  {what:28s} import {s['import_s']:.2f} (numba {s['import_numba_s']:.2f}), "
                  f"MPC firmware {s['mpc_firmware_s']:.2f}, FOC firmware "
                  f"{s['foc_firmware_s']:.2f}, plant {s['plant_s']:.2f}, loop "
                  f"{s['loop_s']:.2f}; total {s['total_s']:.2f}")
        print(f"  on-disk cache: {startup['cache_mib']:.1f} MiB")


def main() -> int:
    """Run the benchmark."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=8000, help="calls per figure")
    parser.add_argument("--repeat", type=int, default=3, help="passes (best one counts)")
    parser.add_argument("--quick", action="store_true", help="2000 steps, 2 passes, no cold start")
    parser.add_argument("--no-plain", action="store_true", help="skip the plain-Python child")
    parser.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    parser.add_argument("--runs", type=int, default=5,
                        help="alternating runs per integrator (plant part; median)")
    parser.add_argument("--plant-only", action="store_true",
                        help="only the interval solution vs RK4 part")
    parser.add_argument("--sweep-points", type=int, default=8,
                        help="seeds in the sweep throughput figure (0: skip it)")
    parser.add_argument("--shipped-table", action="store_true",
                        help="print every shipped config's metrics, RK4 / interval solution "
                             "(Markdown, deterministic) and exit")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--plant-worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.quick:
        args.steps, args.repeat = 2000, 2
        args.runs = min(args.runs, 2)
        args.sweep_points = min(args.sweep_points, 2)
    if args.worker:
        print(json.dumps(product_figures(args.steps, args.repeat)))
        return 0
    if args.plant_worker:
        print(json.dumps(plant_figures(args.runs, args.steps)))
        return 0
    if args.shipped_table:
        print(shipped_table())
        return 0
    load_before = load_avg()
    plant_fast = plant_figures(args.runs, 2000 if args.quick else None)
    plant_plain = None if args.no_plain else _plain_plant_figures(
        max(1, min(args.runs, 3)), 400 if args.quick else 2000)
    accuracy = accuracy_figures()
    sweep = (sweep_figures(args.sweep_points, 0.02 if args.quick else None)
             if args.sweep_points > 0 else None)
    if args.plant_only:
        plant_report(plant_fast, plant_plain, accuracy, sweep, (load_before, load_avg()))
        if args.json:
            Path(args.json).write_text(json.dumps({"plant": plant_fast, "plant_plain": plant_plain,
                                                   "accuracy": accuracy, "sweep": sweep},
                                                  indent=2) + "\n")
        return 0
    fast = product_figures(args.steps, args.repeat)
    ref = reference_figures(min(args.steps, 2000), 1)
    plain = None if args.no_plain else _plain_figures(min(args.steps, 4000), args.repeat)
    startup = None if args.quick else startup_figures()
    report(ref, plain, fast, startup)
    plant_report(plant_fast, plant_plain, accuracy, sweep, (load_before, load_avg()))
    if args.json:
        Path(args.json).write_text(json.dumps({"reference": ref, "plain": plain, "fast": fast,
                                               "startup": startup, "plant": plant_fast,
                                               "plant_plain": plant_plain,
                                               "accuracy": accuracy, "sweep": sweep},
                                              indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
