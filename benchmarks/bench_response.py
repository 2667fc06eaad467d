"""Wall time of a 20-point speed-loop frequency response from 10 Hz to 1 kHz, offline:
multisine against stepped sine (issue "Frequency response of every loop"; target <= 30 s
on a 2-core machine).

    .venv/bin/python benchmarks/bench_response.py                       # FOC, paper motor
    .venv/bin/python benchmarks/bench_response.py --config bench_configs/paper_mpc_speed_p.toml
    .venv/bin/python benchmarks/bench_response.py --points 6 --f-max 200  # a quick check

Each measurement is what ``hil response CONFIG --inject omega_ref --measure omega --signal
multisine|steps --points 20 --f-min 10 --f-max 1000 --out DIR`` does (build the scenario,
run the closed loop offline, write the run, estimate H1 and coherence, write the response
files). Both signals get the same amplitude: 80 % of the largest the rigid-body limit
allows either. Prints, per signal, the simulated seconds the measurement needs, the wall
time of the whole measurement (building plant and firmware, writing the run and the
response files included) and of the closed loop alone, and the load average before and
after. A warm-up measurement first loads the compiled kernels (or compiles them into an
empty cache, tens of seconds); its time is printed apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.config import BenchConfig  # noqa: E402
from hil.response import limits  # noqa: E402
from hil.response.files import Entry, write_all  # noqa: E402
from hil.response.measure import measure  # noqa: E402
from hil.stimuli.stimulus import Stimulus, plan  # noqa: E402

TARGET_S = 30.0


def _allowed(config: BenchConfig, stim: Stimulus) -> float:
    est = limits.estimate(config, plan(stim, config.control_period))
    return stim.amplitude * min(config.firmware.i_max / est.current_a,
                                config.inverter.u_dc / 3 ** 0.5 / est.voltage_v)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=ROOT / "bench_configs" / "paper_foc.toml")
    parser.add_argument("--points", type=int, default=20)
    parser.add_argument("--f-min", type=float, default=10.0)
    parser.add_argument("--f-max", type=float, default=1000.0)
    args = parser.parse_args()
    config = BenchConfig.from_toml(args.config)
    base: dict[str, Any] = {"point": "omega_ref", "amplitude": 1.0, "f_min_hz": args.f_min,
            "f_max_hz": args.f_max, "points": args.points}
    stims = {s: Stimulus(signal=s, **base) for s in ("multisine", "steps")}
    amplitude = float(f"{0.8 * min(_allowed(config, s) for s in stims.values()):.3g}")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up: load (or, into an empty cache, compile) the kernels, a 2-point sine
        t0 = time.perf_counter()
        measure(config, Stimulus(point="omega_ref", signal="sine", amplitude=0.1,
                                 f_min_hz=100.0, periods=2), ("omega",), Path(tmp) / "warm")
        warm = time.perf_counter() - t0
        load_before = os.getloadavg()
        for signal in stims:
            stim = Stimulus(signal=signal, **{**base, "amplitude": amplitude})
            out = Path(tmp) / signal
            t0 = time.perf_counter()
            m = measure(config, stim, ("omega",), out / "run")
            write_all(out, [Entry(signal, m)], figure=False)
            wall = time.perf_counter() - t0
            metrics = json.loads((out / "run" / "metrics.json").read_text(encoding="utf-8"))
            coherence = float(min(m.responses["omega"].coherence))
            results[signal] = (m.plan.steps() * m.plan.dt, wall, metrics["loop_wall_s"],
                               coherence)
    load_after = os.getloadavg()
    print(f"{config.name} ({config.firmware.kind.value}): speed loop, omega_ref -> omega, "
          f"{args.points} points {args.f_min:g}-{args.f_max:g} Hz, amplitude {amplitude:g} rad/s")
    print(f"{'signal':<10} {'simulated s':>12} {'wall s':>8} {'loop s':>8} {'coherence min':>14}")
    for signal, (sim, wall, loop, coh) in results.items():
        flag = "" if wall <= TARGET_S else f"  (over the {TARGET_S:g} s target)"
        print(f"{signal:<10} {sim:>12.3f} {wall:>8.2f} {loop:>8.2f} {coh:>14.4f}{flag}")
    ms, st = results["multisine"], results["steps"]
    print(f"(warm-up before these: {warm:.1f} s, loading or compiling the kernels)")
    print(f"stepped sine / multisine: simulated {st[0] / ms[0]:.2f}x, wall {st[1] / ms[1]:.2f}x")
    print(f"load average (1/5/15 min) before {load_before[0]:.2f}/{load_before[1]:.2f}/"
          f"{load_before[2]:.2f}, after {load_after[0]:.2f}/{load_after[1]:.2f}/"
          f"{load_after[2]:.2f}; {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    sys.exit(main())
