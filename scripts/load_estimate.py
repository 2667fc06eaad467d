"""Settling of the load-torque estimates after every load step, seeds 1-5, every shipped MPC
config: the estimate the control uses (the EKF's load state, which the MPC predicts with)
and the two-mode observer's (logged and sent as telemetry only).

Settled (issue 24): inside +-5 % of the step or +-0.01 N*m, whichever is larger, from then
on (every control step up to the next step or the end of the run). The EKF's estimate is
the firmware's ``t_load_hat`` with the observer switched off
(``[controller.ekf] load_quiet_settling_s = 0``), which leaves every vector, angle and speed
estimate the same bit for bit (tests/firmware_model/test_load_observer.py).

    .venv/bin/python scripts/load_estimate.py                 # Markdown table, seeds 1-5
    .venv/bin/python scripts/load_estimate.py --seeds 1 2 --configs paper_mpc_position_designed
"""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.config import BenchConfig, inline_scenario
from hil.report.outputs import trace_arrays
from hil.runtime.offline import simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ("paper_mpc_position_designed", "paper_mpc_position_si", "paper_mpc_speed_p",
           "servo_heavy_regen", "small_24v_4pp")
BAND_SHARE = 0.05
BAND_MIN_NM = 0.01


@dataclass(frozen=True)
class Settling:
    """One load step of one run."""

    t_step_s: float
    step_nm: float
    omega_at_step: float
    settle_s: float | None  # None: never settled before the next step / the end


def settling(t: np.ndarray, est: np.ndarray, true: np.ndarray, omega: np.ndarray,
             ) -> list[Settling]:
    """Per step of ``true``: the time after it from which ``est`` stays in the band."""
    steps = np.nonzero(np.diff(true))[0] + 1
    bounds = [*steps.tolist(), true.size]
    out = []
    for i, k in enumerate(steps.tolist()):
        step = float(true[k] - true[k - 1])
        band = max(BAND_SHARE * abs(step), BAND_MIN_NM)
        window = np.abs(est[k:bounds[i + 1]] - true[k]) <= band
        outside = np.nonzero(~window)[0]
        if outside.size == 0:
            settle: float | None = 0.0
        elif outside[-1] + 1 >= window.size:
            settle = None
        else:
            settle = float(t[k + outside[-1] + 1] - t[k])
        out.append(Settling(float(t[k]), step, float(omega[k]), settle))
    return out


def config(name: str, seed: int, *, observer: bool) -> BenchConfig:
    """Shipped config ``name`` at ``seed``; without the observer the EKF's estimate."""
    path = ROOT / "bench_configs" / f"{name}.toml"
    doc = inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))
    doc["scenario"]["seed"] = seed
    if not observer:
        doc["controller"].setdefault("ekf", {})["load_quiet_settling_s"] = 0.0
    return BenchConfig.from_dict(doc, source=f"{name}.toml")


def measure(name: str, seed: int, *, observer: bool) -> list[Settling]:
    """The settling of every load step of one offline run."""
    cfg = config(name, seed, observer=observer)
    result = simulate(cfg)
    tr = trace_arrays(cfg, result.plant, result.firmware)
    return settling(np.asarray(tr["t"]), np.asarray(tr["t_load_hat"]),
                    np.asarray(tr["t_load"]), np.asarray(tr["omega"]))


def _ms(value: float | None) -> str:
    return "never" if value is None else f"{value * 1e3:.2f}"


def _worst(runs: dict[int, list[Settling]], i: int, seeds: list[int]) -> str:
    """The worst seed of step ``i``: the first that never settled, else the slowest."""
    never = [s for s in seeds if runs[s][i].settle_s is None]
    if never:
        return f"never (seed {never[0]})"
    top = max(seeds, key=lambda s: runs[s][i].settle_s or 0.0)
    return f"{_ms(runs[top][i].settle_s)} (seed {top})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=CONFIGS)
    args = parser.parse_args(argv)
    one, five, _ = os.getloadavg()
    print(f"`python scripts/load_estimate.py --seeds {' '.join(map(str, args.seeds))}`, "
          f"{datetime.date.today()}, load average {one:.1f} {five:.1f} (offline: the "
          "figures do not depend on the load)\n")
    print("| config | step at (s) | step (N·m) | ω at step (rad/s) | band (N·m) | EKF (used by "
          "the MPC): settled after (ms), per seed | worst | observer: settled after (ms), "
          "per seed | worst |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.configs:
        ekf = {s: measure(name, s, observer=False) for s in args.seeds}
        obs = {s: measure(name, s, observer=True) for s in args.seeds}
        for i, first in enumerate(ekf[args.seeds[0]]):
            band = max(BAND_SHARE * abs(first.step_nm), BAND_MIN_NM)
            print(f"| {name} | {first.t_step_s:.3f} | {first.step_nm:+.2f} | "
                  f"{first.omega_at_step:.1f} | {band:.3f} | "
                  f"{' / '.join(_ms(ekf[s][i].settle_s) for s in args.seeds)} | "
                  f"{_worst(ekf, i, args.seeds)} | "
                  f"{' / '.join(_ms(obs[s][i].settle_s) for s in args.seeds)} | "
                  f"{_worst(obs, i, args.seeds)} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
