"""The plant step alone, RK4 selected against the interval solution, as an A/B ratio that
survives a shared machine (issue 29).

The closed loop's gate vectors of one config are recorded once (``hil simulate``'s loop),
then replayed through the emulator's step (``hil.plant.step.emulator_step``) inside one
compiled loop, once per integrator per round, the order alternating (ABBA) so drift hits
both. Each replay is timed in process CPU time (a process descheduled by other jobs is not
charged for it); the figure is the median over the rounds of the per-round ratio
``rk4 / closed_form``, printed with each path's fastest round and the load average before
and after::

    .venv/bin/python benchmarks/bench_plant_ab.py                      # paper cycle, 16 rounds
    .venv/bin/python benchmarks/bench_plant_ab.py --rounds 4 --steps 2000   # a smoke run
    .venv/bin/python benchmarks/bench_plant_ab.py --config paper_foc

``benchmarks/bench_perf.py --plant-only`` gives the issue's full set (the whole loop, plain
Python, accuracy, sweep throughput) in wall time, for a quiet machine.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _load_avg() -> str:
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


def main() -> int:
    """Run the A/B benchmark."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="paper_mpc_position_designed",
                        help="a bench_configs/ name with gate vectors (FCS-MPC)")
    parser.add_argument("--rounds", type=int, default=16, help="alternating rounds")
    parser.add_argument("--steps", type=int, default=0,
                        help="control periods to replay (0: the config's whole cycle)")
    args = parser.parse_args()
    from firmware_model.config import ControllerKind
    from hil.config import BenchConfig
    from hil.plant.params import Integrator
    from hil.runtime.offline import build_plant, simulate

    config = BenchConfig.from_toml(ROOT / "bench_configs" / f"{args.config}.toml")
    if config.firmware.kind is ControllerKind.FOC:
        parser.error(f"{args.config} is a PWM (FOC) config: this replays gate vectors")
    if args.steps > 0:
        config = config.with_duration(args.steps * config.control_period)
    load_before = _load_avg()
    vectors = np.asarray(simulate(config).plant.vector, dtype=np.int64)
    replay_steps = _replay_kernel()
    configs = [(i.value, replace(config, integrator=i)) for i in Integrator]
    times: dict[str, list[float]] = {name: [] for name, _ in configs}
    intervals: dict[str, dict[str, int]] = {}
    for run in range(args.rounds):
        for name, c in configs if run % 2 == 0 else reversed(configs):
            plant = build_plant(c)
            plant.start()
            plant.reserve(vectors.size + 1)
            buf = plant.buffers
            replay_steps(buf.f, buf.n, buf.samples, buf.rows, vectors[:0])  # compiled now
            t0 = time.process_time()
            replay_steps(buf.f, buf.n, buf.samples, buf.rows, vectors)
            times[name].append((time.process_time() - t0) / vectors.size * 1e6)
            intervals[name] = plant.intervals
    ratios = [a / b for a, b in zip(times["rk4"], times["closed_form"], strict=True)]
    print(f"plant step alone, {args.config}, {vectors.size} steps, {args.rounds} alternating "
          f"rounds, process CPU time")
    print(f"  load average before {load_before}, after {_load_avg()}")
    for name in ("rk4", "closed_form"):
        print(f"  {name:12s} fastest {min(times[name]):.3f} µs/step, median "
              f"{statistics.median(times[name]):.3f}   plant_intervals {intervals[name]}")
    print(f"  speed-up rk4 / closed_form: median of per-round ratios "
          f"{statistics.median(ratios):.2f}x (fastest rounds: "
          f"{min(times['rk4']) / min(times['closed_form']):.2f}x; issue target >= 4x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
