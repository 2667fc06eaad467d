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
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_perf import PlantReplay, alternating, load_avg

ROOT = Path(__file__).resolve().parents[1]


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
    from hil.runtime.offline import simulate

    config = BenchConfig.from_toml(ROOT / "bench_configs" / f"{args.config}.toml")
    if config.firmware.kind is ControllerKind.FOC:
        parser.error(f"{args.config} is a PWM (FOC) config: this replays gate vectors")
    if args.steps > 0:
        config = config.with_duration(args.steps * config.control_period)
    load_before = load_avg()
    replay = PlantReplay(np.asarray(simulate(config).plant.vector, dtype=np.int64),
                         clock=time.process_time)
    configs = [(i.value, replace(config, integrator=i)) for i in Integrator]
    times = alternating(args.rounds, configs, replay.time_step)
    intervals = replay.intervals
    vectors = replay.vectors
    ratios = [a / b for a, b in zip(times["rk4"], times["closed_form"], strict=True)]
    print(f"plant step alone, {args.config}, {vectors.size} steps, {args.rounds} alternating "
          f"rounds, process CPU time")
    print(f"  load average before {load_before}, after {load_avg()}")
    for name in ("rk4", "closed_form"):
        print(f"  {name:12s} fastest {min(times[name]):.3f} µs/step, median "
              f"{statistics.median(times[name]):.3f}   plant_intervals {intervals[name]}")
    print(f"  speed-up rk4 / closed_form: median of per-round ratios "
          f"{statistics.median(ratios):.2f}x (fastest rounds: "
          f"{min(times['rk4']) / min(times['closed_form']):.2f}x; issue target >= 4x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
