"""Load observers tried over recorded closed loops: a five-second testbed for issue 12.

Runs the shipped MPC configs offline once (designed defaults, seed 1) and replays what
their firmware received (encoder counts, measured currents) through load observers of the
rotor, x = [theta, omega, T_l], driven by k_t times the measured i_q averaged over each
step (trapezoid: what the firmware's EKF knows from its current model). The firmware's
controller predicts with the EKF's own load state, not with these, so replaying the
recorded loop is exact: an observer here sees what it would see in the firmware.

``--observer ekf`` is the firmware EKF's mechanical part with its designed variances
(the count read as a Gaussian of its centre); it reproduces the firmware's settling times.
``--observer two-mode`` is the firmware's two-mode load observer itself
(:mod:`firmware_model.load_observer`, its kernels fed the recorded counts and currents), whose
constants the options below override for an experiment: the quiet settling time, the
detection thresholds, how far back it re-runs, the load variance it opens, the edge floor.
Since the firmware's controller does not use the observer's estimate, its figures here are
the firmware's (``trace.npz`` ``t_load_hat``) for the defaults.

    .venv/bin/python scripts/observer_study.py                       # both observers
    .venv/bin/python scripts/observer_study.py --observer two-mode --back-ms 1.0 --seed 2

It prints the settling time of the 0.5 ms mean of T_l_hat into +-5 % of each load step
(kept 10 ms; hil.report.metrics.load_step_settling) and the estimate's std at standstill
(from 10 ms after the second step), next to the firmware's own ``t_load_hat``.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from firmware_model import design
from firmware_model import load_observer as lo
from firmware_model.jit import float_buffer, int_buffer
from hil.config import BenchConfig, inline_scenario
from hil.report.load_bound import measured_i_q
from hil.report.metrics import load_step_settling
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from collections.abc import Callable

    from numpy.typing import NDArray

    from firmware_model.config import FirmwareConfig

ROOT = Path(__file__).resolve().parents[1]
CASES = (("paper_mpc_position_designed", "mpc_position"),
         ("paper_mpc_position_designed", "mpc_speed_p"),
         ("servo_heavy_regen", "mpc_position"), ("servo_heavy_regen", "mpc_speed_p"),
         ("small_24v_4pp", "mpc_position"), ("small_24v_4pp", "mpc_speed_p"))


@dataclass(frozen=True, slots=True)
class Loop:
    """What one closed-loop run gave its firmware, per control step (SI units)."""

    t: NDArray[np.float64]
    t_load: NDArray[np.float64]
    torque: NDArray[np.float64]  # k_t i_q measured, mean over the step, N*m
    counts: NDArray[np.int64]  # unwrapped
    count: float  # rad
    j_rotor: float
    b_visc: float
    t_s: float
    i_q: NDArray[np.float64]  # measured (Park at the count's centre), A
    firmware: FirmwareConfig
    firmware_t_load_hat: NDArray[np.float64]


def record(name: str, kind: str, seed: int = 1,
           quiet_s: float = design.LOAD_QUIET_SETTLING_S) -> Loop:
    path = ROOT / "bench_configs" / f"{name}.toml"
    doc = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    doc["controller"]["kind"] = kind
    for table in ("mpc", "foc", "ekf"):  # designed defaults only
        doc["controller"].pop(table, None)
    doc["controller"].pop("position_kp", None)
    doc["controller"]["ekf"] = {"load_quiet_settling_s": quiet_s}
    config = BenchConfig.from_dict(doc, source=str(path)).with_seed(seed)
    result = simulate(config)
    m, plant = config.motor, result.plant
    n = config.sensors.encoder_counts
    enc = np.asarray(plant.encoder, dtype=np.int64)
    steps = (np.diff(enc) + n // 2) % n - n // 2
    counts = np.concatenate([[enc[0]], enc[0] + np.cumsum(steps)])
    q = 2.0 * math.pi / n
    i_q = measured_i_q(plant, m.p * (counts + 0.5) * q)  # the firmware's Park angle
    torque = m.k_t * i_q
    torque = np.concatenate([0.5 * (torque[:-1] + torque[1:]), torque[-1:]])
    return Loop(t=np.asarray(plant.t, dtype=np.float64),
                t_load=np.asarray(plant.t_load, dtype=np.float64), torque=torque,
                counts=counts, count=q, j_rotor=m.j_rotor, b_visc=m.b_visc,
                t_s=config.firmware.t_s, i_q=i_q, firmware=config.firmware,
                firmware_t_load_hat=np.asarray(result.firmware.t_load_hat, dtype=np.float64))


def ekf_replay(loop: Loop) -> NDArray[np.float64]:
    """T_l_hat at every step of the EKF's mechanical part, x = [theta, omega, T_l], with the
    firmware's designed variances and the count read as its centre."""
    q, T, J = loop.count, loop.t_s, loop.j_rotor
    e = loop.firmware.ekf
    r = e.r_theta
    noise = np.diag([e.q_theta, e.q_omega, e.q_t_load])
    A = np.array([[1.0, T, -T * T / (2.0 * J)], [0.0, 1.0 - loop.b_visc * T / J, -T / J],
                  [0.0, 0.0, 1.0]])
    Bu = np.array([T * T / (2.0 * J), T / J, 0.0])
    x = np.array([(loop.counts[0] + 0.5) * q, 0.0, 0.0])
    P = np.diag([r, 1.0, 1.0])
    out = np.zeros(loop.t.size)
    for k in range(loop.t.size):
        gain = P[:, 0] / (P[0, 0] + r)
        x = x + gain * ((loop.counts[k] + 0.5) * q - x[0])
        P = P - np.outer(gain, P[0, :])
        out[k] = x[2]
        x, P = A @ x + Bu * loop.torque[k], A @ P @ A.T + noise
    return out


def two_mode(loop: Loop) -> NDArray[np.float64]:
    """T_l_hat at every step of the firmware's two-mode load observer (its kernels)."""
    back = lo.back_steps(loop.firmware.t_s)
    ws = float_buffer(lo.parameters(loop.firmware, loop.firmware.ekf)
                      + [0.0] * (lo.block_size(back) - lo.RING))
    iw = int_buffer([0, 0, 0])
    out = np.zeros(loop.t.size)
    lo.start(ws, iw, 0, 0, int(loop.counts[0]), float(loop.i_q[0]))
    for k in range(1, loop.t.size):
        out[k] = lo.step(ws, iw, 0, 0, back, int(loop.counts[k]), float(loop.i_q[k]), 1)
    return out


def _summary(loop: Loop, est: NDArray[np.float64]) -> str:
    settling = load_step_settling(loop.t, est, loop.t_load)
    times = " / ".join("never" if s.settle_s is None else f"{s.settle_s * 1e3:.2f}"
                       for s in settling)
    quiet = loop.t >= settling[-1].t_step + 0.01
    return f"{times} | {float(np.std((est - loop.t_load)[quiet])):.4f}"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--observer", choices=("ekf", "two-mode", "both"), default="both")
    parser.add_argument("--seed", type=int, default=1, help="the runs' seed (default 1)")
    parser.add_argument("--quiet-settling-ms", type=float,
                        default=design.LOAD_QUIET_SETTLING_S * 1e3,
                        help="[controller.ekf] load_quiet_settling_s, ms (default %(default)g)")
    parser.add_argument("--detect-counts", type=float, default=lo.DETECT_COUNTS)
    parser.add_argument("--fix-sigmas", type=float, default=lo.FIX_SIGMAS)
    parser.add_argument("--back-ms", type=float, default=lo.BACK_S * 1e3)
    parser.add_argument("--boost", type=float, default=lo.BOOST)
    parser.add_argument("--edge-floor", type=float, default=lo.EDGE_FLOOR_COUNTS)
    args = parser.parse_args()
    # an experiment: the observer's constants for this process only
    lo.DETECT_COUNTS, lo.FIX_SIGMAS = args.detect_counts, args.fix_sigmas
    lo.BACK_S, lo.BOOST, lo.EDGE_FLOOR_COUNTS = args.back_ms * 1e-3, args.boost, args.edge_floor
    observers: list[tuple[str, Callable[[Loop], NDArray[np.float64]]]] = []
    if args.observer in ("ekf", "both"):
        observers.append(("ekf (replayed)", ekf_replay))
    if args.observer in ("two-mode", "both"):
        observers.append(("two-mode", two_mode))
    print("| config, controller | observer | T̂_l settled after step 1 / 2 (ms) | "
          "T̂_l std at standstill (N·m) |")
    print("|---|---|---|---|")
    for name, kind in CASES:
        loop = record(name, kind, args.seed, args.quiet_settling_ms * 1e-3)
        print(f"| {name}, {kind} | firmware (trace) | {_summary(loop, loop.firmware_t_load_hat)} |")
        for label, observer in observers:
            print(f"| {name}, {kind} | {label} | {_summary(loop, observer(loop))} |")


if __name__ == "__main__":
    main()
