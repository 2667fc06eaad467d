"""Load observers tried over recorded closed loops: a five-second testbed for issue 12.

Runs the shipped MPC configs offline once (designed defaults, seed 1) and replays what
their firmware received (encoder counts, measured currents) through a mechanical load
observer, x = [theta, omega, T_l]: the torque is k_t times the measured i_q, averaged over
each step (trapezoid), which is what the firmware's EKF knows from its current model.
The evaluation is open loop: the controller still ran on the firmware's own EKF, so a
better observer here would also change the trajectory it is fed in the firmware.

``--observer ekf`` is the firmware EKF's mechanical part with its designed variances
(count read as a Gaussian of its centre); it reproduces the firmware's settling times.
``--observer two-mode`` is what was tried next:

- a slow load random walk (designed for ``--slow-settling-ms``) while nothing happens;
- a step is declared when the count's centre is more than ``--detect-counts`` counts
  off the prediction, or a count change lies more than ``--fix-sigmas`` standard
  deviations off it;
- then the filter goes back ``--back-steps`` steps, adds (``--boost`` k_t i_max)^2 to
  the load's variance there and re-runs the stored steps with the fast (designed)
  variances, and carries on slow;
- a count that did not change is read as the interval it is (the prior truncated to
  the count, moment matched), a change of one count as the edge it crossed (the rotor
  omega T / 2 past it, variance (omega T)^2 / 12 + (``--edge-floor`` counts)^2).

    .venv/bin/python scripts/observer_study.py                       # both observers
    .venv/bin/python scripts/observer_study.py --observer two-mode --back-steps 40

It prints the settling time of the 0.5 ms mean of T_l_hat into +-5 % of each load step
(kept 10 ms; hil.report.metrics.load_step_settling) and the estimate's std at standstill
(from 10 ms after the second step), next to the firmware's EKF.
"""

from __future__ import annotations

import argparse
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hil.config import BenchConfig, inline_scenario
from hil.report.metrics import load_step_settling
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parents[1]
CASES = (("paper_mpc_position_designed", "mpc_position"),
         ("paper_mpc_position_designed", "mpc_speed_p"),
         ("servo_heavy_regen", "mpc_position"), ("servo_heavy_regen", "mpc_speed_p"),
         ("small_24v_4pp", "mpc_position"), ("small_24v_4pp", "mpc_speed_p"))
KAPPA = 4.55  # omega_o * load_settling_s, as firmware_model.design
_SQRT2 = math.sqrt(2.0)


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
    torque_max: float  # k_t i_max, N*m
    firmware_t_load_hat: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class TwoMode:
    """The two-mode observer's settings (see the module doc)."""

    settling_s: float = 1.5e-3
    slow_settling_s: float = 8e-3
    detect_counts: float = 1.0
    fix_sigmas: float = 5.0
    back_steps: int = 60
    boost: float = 0.3
    edge_floor_counts: float = 0.1


def record(name: str, kind: str, seed: int = 1) -> Loop:
    path = ROOT / "bench_configs" / f"{name}.toml"
    doc = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    doc["controller"]["kind"] = kind
    for table in ("mpc", "foc", "ekf"):  # designed defaults only
        doc["controller"].pop(table, None)
    doc["controller"].pop("position_kp", None)
    config = BenchConfig.from_dict(doc, source=str(path)).with_seed(seed)
    result = simulate(config)
    m, plant = config.motor, result.plant
    n = config.sensors.encoder_counts
    enc = np.asarray(plant.encoder, dtype=np.int64)
    steps = (np.diff(enc) + n // 2) % n - n // 2
    counts = np.concatenate([[enc[0]], enc[0] + np.cumsum(steps)])
    q = 2.0 * math.pi / n
    theta_el = m.p * (counts + 0.5) * q  # the firmware's Park angle
    i_a = np.asarray(plant.i_a_meas, dtype=np.float64)
    i_b = np.asarray(plant.i_b_meas, dtype=np.float64)
    i_q = -i_a * np.sin(theta_el) + (i_a + 2.0 * i_b) / math.sqrt(3.0) * np.cos(theta_el)
    k_t = 1.5 * m.p * m.psi_p
    torque = k_t * i_q
    torque = np.concatenate([0.5 * (torque[:-1] + torque[1:]), torque[-1:]])
    return Loop(t=np.asarray(plant.t, dtype=np.float64),
                t_load=np.asarray(plant.t_load, dtype=np.float64), torque=torque,
                counts=counts, count=q, j_rotor=m.j_rotor, b_visc=m.b_visc,
                t_s=config.firmware.t_s, torque_max=k_t * config.firmware.i_max,
                firmware_t_load_hat=np.asarray(result.firmware.t_load_hat, dtype=np.float64))


def _noise(loop: Loop, settling_s: float) -> NDArray[np.float64]:
    """Designed process noise per step (firmware_model.design) for theta, omega, T_l."""
    r_theta = loop.count ** 2 / 12.0
    omega_o = KAPPA / settling_s
    base = loop.t_s ** 2 * r_theta
    return np.diag([base * (2.0 * omega_o) ** 2, base * (0.35 * omega_o) ** 4,
                    loop.j_rotor ** 2 * base * omega_o ** 6])


def _interval(mean: float, var: float, lo: float, hi: float, r_centre: float
              ) -> tuple[float, float]:
    """Gaussian pseudo-measurement (y, r) equivalent to "theta in [lo, hi)" under the prior
    N(mean, var): the truncated moments, matched."""
    s = math.sqrt(var)
    a, b = (lo - mean) / s, (hi - mean) / s
    phi_a = math.exp(-0.5 * a * a) / math.sqrt(2.0 * math.pi)
    phi_b = math.exp(-0.5 * b * b) / math.sqrt(2.0 * math.pi)
    z = 0.5 * (math.erf(b / _SQRT2) - math.erf(a / _SQRT2))
    if z < 1e-9:
        return 0.5 * (lo + hi), r_centre
    mu = mean + s * (phi_a - phi_b) / z
    v = var * (1.0 + (a * phi_a - b * phi_b) / z - ((phi_a - phi_b) / z) ** 2)
    if v >= var * (1.0 - 1e-9):
        return mean, 1e30
    r = v * var / (var - v)
    return mean + (mu - mean) * (var + r) / var, r


def run(loop: Loop, mode: TwoMode | None) -> NDArray[np.float64]:
    """T_l_hat at every step: the EKF's mechanical part (``mode`` None) or two-mode."""
    q, T, J = loop.count, loop.t_s, loop.j_rotor
    r_centre = q * q / 12.0
    fast = _noise(loop, mode.settling_s if mode else 1.5e-3)
    slow = _noise(loop, mode.slow_settling_s) if mode else fast
    A = np.array([[1.0, T, -T * T / (2.0 * J)], [0.0, 1.0 - loop.b_visc * T / J, -T / J],
                  [0.0, 0.0, 1.0]])
    Bu = np.array([T * T / (2.0 * J), T / J, 0.0])
    counts = loop.counts
    x = np.array([(counts[0] + 0.5) * q, 0.0, 0.0])
    P = np.diag([r_centre, 1.0, 1.0])
    out = np.zeros(loop.t.size)
    history: list[tuple[NDArray[np.float64], NDArray[np.float64], int]] = []

    def reading(x: NDArray[np.float64], P: NDArray[np.float64], k: int
                ) -> tuple[float, float, bool]:
        centre = (counts[k] + 0.5) * q
        if mode is None or k == 0:
            return centre, r_centre, False
        change = int(counts[k] - counts[k - 1])
        if change == 0:
            y, r = _interval(x[0], P[0, 0], counts[k] * q, (counts[k] + 1) * q, r_centre)
            return y, r, False
        if abs(change) == 1:
            edge = max(counts[k], counts[k - 1]) * q
            w = x[1] * T
            return edge + 0.5 * w, w * w / 12.0 + (mode.edge_floor_counts * q) ** 2, True
        return centre, r_centre, False

    def correct(x: NDArray[np.float64], P: NDArray[np.float64], y: float, r: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        gain = P[:, 0] / (P[0, 0] + r)
        return x + gain * (y - x[0]), P - np.outer(gain, P[0, :])

    for k in range(loop.t.size):
        y, r, fix = reading(x, P, k)
        innovation, s = y - x[0], P[0, 0] + r
        centre_off = (counts[k] + 0.5) * q - x[0]
        x, P = correct(x, P, y, r)
        out[k] = x[2]
        if mode is not None:
            history.append((x, P, k))
            if len(history) > mode.back_steps + 1:
                history.pop(0)
            step = abs(centre_off) > mode.detect_counts * q or (
                fix and abs(innovation) > mode.fix_sigmas * math.sqrt(s))
            if step and len(history) > mode.back_steps:
                x, P, k0 = history[0]
                P = P.copy()
                P[2, 2] += (mode.boost * loop.torque_max) ** 2
                for kk in range(k0, k):  # the stored steps again, fast
                    x, P = A @ x + Bu * loop.torque[kk], A @ P @ A.T + fast
                    x, P = correct(x, P, *reading(x, P, kk + 1)[:2])
                history.clear()
        x, P = A @ x + Bu * loop.torque[k], A @ P @ A.T + slow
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
    defaults = TwoMode()
    parser.add_argument("--slow-settling-ms", type=float, default=defaults.slow_settling_s * 1e3)
    parser.add_argument("--detect-counts", type=float, default=defaults.detect_counts)
    parser.add_argument("--fix-sigmas", type=float, default=defaults.fix_sigmas)
    parser.add_argument("--back-steps", type=int, default=defaults.back_steps)
    parser.add_argument("--boost", type=float, default=defaults.boost)
    parser.add_argument("--edge-floor", type=float, default=defaults.edge_floor_counts)
    args = parser.parse_args()
    mode = TwoMode(slow_settling_s=args.slow_settling_ms * 1e-3,
                   detect_counts=args.detect_counts, fix_sigmas=args.fix_sigmas,
                   back_steps=args.back_steps, boost=args.boost,
                   edge_floor_counts=args.edge_floor)
    observers: list[tuple[str, TwoMode | None]] = []
    if args.observer in ("ekf", "both"):
        observers.append(("ekf (replayed)", None))
    if args.observer in ("two-mode", "both"):
        observers.append(("two-mode", mode))
    print("| config, controller | observer | T̂_l settled after step 1 / 2 (ms) | "
          "T̂_l std at standstill (N·m) |")
    print("|---|---|---|---|")
    for name, kind in CASES:
        loop = record(name, kind, args.seed)
        print(f"| {name}, {kind} | firmware EKF | {_summary(loop, loop.firmware_t_load_hat)} |")
        for label, observer in observers:
            print(f"| {name}, {kind} | {label} | {_summary(loop, run(loop, observer))} |")


if __name__ == "__main__":
    main()
