"""How well *any* observer could know the load after a step, from the encoder's counts.

Runs a config offline and prints, for each load step, the load errors that every encoder
count still admits at several instants after the step (hil.report.load_bound: step time
and prior load known, the torque from the measured currents), against the +-5 % band that
issue 12 asks the 0.5 ms mean of the estimate to enter by 3 ms and keep for 10 ms.

    .venv/bin/python scripts/load_information_bound.py
    .venv/bin/python scripts/load_information_bound.py --config bench_configs/small_24v_4pp.toml
    .venv/bin/python scripts/load_information_bound.py --kind mpc_speed_p --exact-torque
"""

from __future__ import annotations

import argparse
import tomllib
from itertools import groupby
from pathlib import Path

from hil.config import BenchConfig, inline_scenario
from hil.report.load_bound import load_step_bounds
from hil.runtime.offline import simulate

ROOT = Path(__file__).resolve().parents[1]
TAUS_S = (0.5e-3, 1e-3, 1.5e-3, 2e-3, 2.5e-3, 3e-3, 5e-3, 10e-3)


def _load(path: Path, kind: str | None) -> BenchConfig:
    doc = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    if kind is not None:
        doc["controller"]["kind"] = kind
    return BenchConfig.from_dict(doc, source=str(path))


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path,
                        default=ROOT / "bench_configs" / "paper_mpc_position_designed.toml")
    parser.add_argument("--kind", choices=("mpc_position", "mpc_speed_p", "foc"),
                        help="run this controller instead of the config's")
    parser.add_argument("--history-ms", type=float, default=5.0,
                        help="counts before the step used too, ms (default %(default)g)")
    parser.add_argument("--exact-torque", action="store_true",
                        help="take the torque as known exactly (default: widen every count by "
                             "the angle error of the measured current's error)")
    args = parser.parse_args()
    config = _load(args.config, args.kind)
    result = simulate(config)
    bounds = load_step_bounds(config.motor, config.sensors.encoder_counts, result.plant,
                              TAUS_S, history=args.history_ms * 1e-3,
                              exact_torque=args.exact_torque)
    print(f"{args.config.name} ({config.firmware.kind.value}), "
          f"{args.history_ms:g} ms of counts before the step, "
          + ("torque known exactly" if args.exact_torque else "torque from the measured currents"))
    print("| step at (s) | step (N·m) | ±5 % band (N·m) | "
          + " | ".join(f"{tau * 1e3:g} ms" for tau in TAUS_S) + " |")
    print("|---" * (3 + len(TAUS_S)) + "|")
    for t_step, rows in groupby(bounds, key=lambda b: b.t_step):
        cells = list(rows)
        step = cells[0].step
        print(f"| {t_step:.3f} | {step:+.2f} | {0.05 * abs(step):.4f} | "
              + " | ".join(f"{c.below:+.4f}/{c.above:+.4f}" for c in cells) + " |")


if __name__ == "__main__":
    main()
