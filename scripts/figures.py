"""Regenerate the docs' tables of controller figures (offline runs, this machine).

    .venv/bin/python scripts/figures.py            # rewrite the tables in docs/ (and README.md)
    .venv/bin/python scripts/figures.py --print    # print them only

Each table sits between ``<!-- figures:NAME -->`` and ``<!-- /figures:NAME -->`` in one of
the docs' pages (``docs/**/*.md``) or README.md and is replaced whole. Everything is the
offline closed loop, which the lockstep bench reproduces bit for bit; seeds as stated in
each table.
"""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.config import BenchConfig, inline_scenario  # noqa: E402
from hil.feasibility import cycle_feasibility  # noqa: E402
from hil.report.load_bound import load_step_bounds  # noqa: E402
from hil.report.metrics import compute_metrics, run_load_settling, speed_dip  # noqa: E402
from hil.runtime.offline import simulate  # noqa: E402

CONFIGS = ROOT / "bench_configs"
PAPER = ("paper_mpc_position_si", "paper_mpc_position_el", "paper_mpc_position_designed",
         "paper_mpc_speed_p", "paper_foc")
MOTORS = ("paper_mpc_position_designed", "servo_heavy_regen", "small_24v_4pp")
KINDS = ("mpc_position", "mpc_speed_p", "foc")
HAND_TUNED_EKF = {"q_i": 1e-2, "q_omega": 1e-4, "q_theta": 1e-8, "q_t_load": 1e-3,
                  "r_i": 2.5e-3, "r_theta": 1e-7, "j_uncertainty": 0.0,
                  "load_quiet_settling_s": 0.0}
"""The EKF's earlier absolute per-step variances (before load_settling_s, j_uncertainty and
the two-mode load observer)."""
EKF_ALONE = {"load_quiet_settling_s": 0.0}
"""Designed EKF, its own load estimate (no two-mode load observer)."""


def _doc(name: str) -> dict[str, Any]:
    """A shipped config as a document, the scenario file it names inlined (so the tables
    can edit its keys)."""
    path = CONFIGS / f"{name}.toml"
    return inline_scenario(tomllib.loads(path.read_text(encoding="utf-8")), path, str(path))


def _designed(motor: str, kind: str) -> dict[str, Any]:
    """A shipped motor's config run by ``kind`` on designed defaults only (no gains,
    weights or covariances from the file)."""
    doc = _doc(motor)
    doc["controller"]["kind"] = kind
    for table in ("mpc", "foc", "ekf"):
        doc["controller"].pop(table, None)
    doc["controller"].pop("position_kp", None)
    return doc


def _run(doc: dict[str, Any], seed: int = 1) -> tuple[Any, dict[str, Any]]:
    config = BenchConfig.from_dict(doc, source="figures").with_seed(seed)
    result = simulate(config)
    metrics = compute_metrics(config, result.plant, result.samples, result.firmware,
                              result.loop_wall_s)
    return result, metrics


def _settling(result: Any) -> list[float | None]:
    return [s.settle_s for s in run_load_settling(result.plant, result.firmware)]


def _ms(value: float | None) -> str:
    return "never" if value is None else f"{value * 1e3:.2f}"


def paper_table() -> str:
    head = ("| config | controller | pos. err RMS (rad) | pos. err max (rad) | speed err RMS "
            "(rad/s) | i_q ripple (A) | i_d RMS (A) | \\|i\\| peak (A) | f_sw (Hz) | T_l est. "
            "err (N·m) | fw step in loop, median (µs) |")
    rows = [head, "|" + "---|" * 11]
    for name in PAPER:
        _r, m = _run(_doc(name))
        tl = m["load_torque_estimate_error_nm"]
        rows.append(
            f"| {name} | {m['controller']} | {m['position_error_rms_rad']:.3e} | "
            f"{m['position_error_max_rad']:.3e} | {m['speed_error_rms_rad_s']:.3f} | "
            f"{m['iq_ripple_a']:.3f} | {m['id_rms_a']:.3f} | {m['current_peak_a']:.1f} | "
            f"{m['switching_frequency_hz']:.0f} | {'n/a' if tl is None else f'{tl:.4f}'} | "
            f"{m['firmware_step_median_us']:.2f} |")
    return "\n".join(rows)


def motors_table() -> str:
    rows = ["| motor (config) | controller | pos. err RMS (rad) | \\|i\\| peak / i_max | "
            "T̂_l settled after step 1 / 2 (ms) | speed dip at step 1 (rad/s) |",
            "|---|---|---|---|---|---|"]
    for motor in MOTORS:
        base = _doc(motor)
        first_step = base["scenario"]["load_steps"][0][0]
        for kind in KINDS:
            doc = _designed(motor, kind)
            result, m = _run(doc)
            i_max = doc["controller"].get("i_max", 40.0)
            settle = "n/a (FOC)" if kind == "foc" else " / ".join(
                _ms(s) for s in _settling(result))
            dip = speed_dip(np.asarray(result.plant.t), np.asarray(result.firmware.omega_ref),
                            np.asarray(result.plant.omega), (first_step, first_step + 0.02))
            rows.append(f"| {motor} | {kind} | {m['position_error_rms_rad']:.3e} | "
                        f"{m['current_peak_a']:.1f} / {i_max:g} A | {settle} | {dip:.3f} |")
    return "\n".join(rows)


def ekf_table() -> str:
    rows = ["| config | EKF | pos. err RMS, mean of seeds 1-3 (rad) | speed dip 0.15-0.17 s "
            "(rad/s) | T̂_l settled after 0.4 N·m / 0.2 N·m step (ms) |",
            "|---|---|---|---|---|"]
    for name in ("paper_mpc_position_designed", "paper_mpc_speed_p", "paper_foc"):
        variants: list[tuple[str, dict[str, float] | None]] = [
            ("hand-tuned variances", HAND_TUNED_EKF)]
        if name == "paper_foc":
            variants.append(("designed (load_settling_s default)", None))
        else:
            variants += [("designed, its own load estimate", EKF_ALONE),
                         ("designed + two-mode load observer (default)", None)]
        for label, ekf in variants:
            rms = []
            dip = float("nan")
            settle = "n/a (FOC)"
            for seed in (1, 2, 3):
                doc = _doc(name)
                if ekf is not None:
                    doc["controller"].setdefault("ekf", {}).update(ekf)
                result, m = _run(doc, seed)
                rms.append(m["position_error_rms_rad"])
                if seed == 1:
                    dip = speed_dip(np.asarray(result.plant.t),
                                    np.asarray(result.firmware.omega_ref),
                                    np.asarray(result.plant.omega), (0.15, 0.17))
                    if m["controller"] != "foc":
                        settle = " / ".join(_ms(s) for s in _settling(result))
            rows.append(f"| {name} | {label} | {np.mean(rms):.3e} | {dip:.3f} | {settle} |")
    return "\n".join(rows)


def mismatch_table() -> str:
    rows = ["| controller | pos. err RMS matched (rad) | mismatched (rad) | ratio |",
            "|---|---|---|---|"]
    for name in ("paper_mpc_position_designed", "paper_mpc_speed_p", "paper_foc"):
        doc = _doc(name)
        doc["controller"]["i_max"] = 52.0
        _r, matched = _run(doc)
        motor = doc["motor"]
        doc["firmware"] = {"motor": {"j_rotor": motor["j_rotor"], "r_s": motor["r_s"],
                                     "encoder_offset_el_deg": 2.0}}
        motor["j_rotor"] *= 1.2
        motor["r_s"] *= 1.3
        _r, mis = _run(doc)
        a, b = matched["position_error_rms_rad"], mis["position_error_rms_rad"]
        rows.append(f"| {matched['controller']} | {a:.3e} | {b:.3e} | {b / a:.2f} |")
    return "\n".join(rows)


def quantisation_table() -> str:
    """The load estimate at standstill against the encoder's resolution (designed MPC).

    The EKF design scales r_theta (one count^2 / 12) and with it q_omega, q_theta and
    q_t_load with the count, so the observer's poles are the same in every row: only the
    rounding of the angle changes. The EKF's own load estimate (no two-mode observer).
    """
    rows = ["| motor (config) | encoder counts / rev | T̂_l std at standstill, from 10 ms "
            "after step 2 (N·m) | largest \\|0.5 ms mean − T_l\\| there (N·m) | ±5 % of "
            "step 2 (N·m) | T̂_l settled after step 1 / 2 (ms) |", "|---|---|---|---|---|---|"]
    for motor in MOTORS:
        for counts in (16384, 32768, 65536):
            doc = _doc(motor)
            doc["sensors"]["encoder_counts"] = counts
            doc["controller"].setdefault("ekf", {}).update(EKF_ALONE)
            result, _m = _run(doc)
            t = np.asarray(result.plant.t)
            est = np.asarray(result.firmware.t_load_hat)
            true = np.asarray(result.plant.t_load)
            steps = doc["scenario"]["load_steps"]
            band = 0.05 * abs(steps[1][1] - steps[0][1])
            width = round(0.5e-3 / float(t[1] - t[0]))
            mean = np.convolve(est, np.ones(width) / width)[:est.size]  # trailing
            sel = t >= steps[1][0] + 0.01
            rows.append(f"| {motor} | {counts} | {est[sel].std():.4f} | "
                        f"{np.abs(mean - true)[sel].max():.4f} | {band:.4f} | "
                        f"{' / '.join(_ms(s) for s in _settling(result))} |")
    return "\n".join(rows)


def counts_table() -> str:
    """What the encoder's counts hold about the load after each step, against the EKF.

    hil.report.load_bound: the load errors every count admits at 1, 2 and 3 ms after the
    step (step time and prior load known, torque from the measured currents, counts from
    5 ms before the step on), next to the time the 0.5 ms mean of the EKF's own estimate
    and of the two-mode load observer's (the firmware's default) settles in +-5 %.
    Designed defaults only, seed 1, as in the "motors" table.
    """
    taus = (1e-3, 2e-3, 3e-3)
    rows = ["| motor (config), controller | step at (s) | ±5 % band (N·m) | load errors the "
            "counts admit at 1 / 2 / 3 ms (N·m, largest side) | T̂_l settled: EKF alone / "
            "two-mode observer (ms) |",
            "|---|---|---|---|---|"]
    for motor in MOTORS:
        for kind in ("mpc_position", "mpc_speed_p"):
            doc = _designed(motor, kind)
            config = BenchConfig.from_dict(doc, source="figures")
            result = simulate(config)
            bounds = load_step_bounds(config.motor, config.sensors.encoder_counts,
                                      result.plant, taus)
            doc["controller"]["ekf"] = dict(EKF_ALONE)
            alone, _m = _run(doc)
            pairs = zip(_settling(alone), _settling(result), strict=True)
            for i, (ekf_only, observer) in enumerate(pairs):
                cells = bounds[i * len(taus):(i + 1) * len(taus)]
                rows.append(f"| {motor}, {kind} | {cells[0].t_step:.2f} | "
                            f"{0.05 * abs(cells[0].step):.4f} | "
                            f"{' / '.join(f'{c.half_width:.4f}' for c in cells)} | "
                            f"{_ms(ekf_only)} / {_ms(observer)} |")
    return "\n".join(rows)


def feasibility_table() -> str:
    rows = ["| config | peak \\|i_q\\| needed / i_max (A) | peak \\|u_dq\\| needed / U_dc/√3 (V) "
            "| hil check |", "|---|---|---|---|"]
    cases: list[tuple[str, dict[str, Any]]] = []
    for name in MOTORS:
        cases.append((name, _doc(name)))
    low_i = _doc("paper_mpc_position_designed")
    low_i["controller"]["i_max"] = 26.0
    cases.append(("paper cycle, i_max = 26 A", low_i))
    low_u = _doc("paper_mpc_position_designed")
    low_u["inverter"]["u_dc"] = 24.0
    cases.append(("paper cycle, u_dc = 24 V", low_u))
    for label, doc in cases:
        f = cycle_feasibility(BenchConfig.from_dict(doc, source=label))
        rows.append(f"| {label} | {f.current_peak:.1f} / {f.current_limit:g} | "
                    f"{f.voltage_peak:.1f} / {f.voltage_limit:.1f} | "
                    f"{'exit 0' if f.feasible else 'exit 1 (infeasible)'} |")
    return "\n".join(rows)


TABLES = {"paper": paper_table, "motors": motors_table, "ekf": ekf_table,
          "mismatch": mismatch_table, "feasibility": feasibility_table,
          "quantisation": quantisation_table, "counts": counts_table}


def main() -> int:
    """Regenerate (or print) the tables."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--print", action="store_true", help="print, do not rewrite the pages")
    parser.add_argument("--only", choices=sorted(TABLES), action="append",
                        help="only these tables (repeatable)")
    args = parser.parse_args()
    pages = [ROOT / "README.md",
             *sorted(p for p in (ROOT / "docs").rglob("*.md") if "_build" not in p.parts)]
    texts = {page: page.read_text(encoding="utf-8") for page in pages}
    for name in args.only or list(TABLES):
        table = TABLES[name]()
        print(f"== {name}\n{table}\n", flush=True)
        pattern = re.compile(rf"(<!-- figures:{name} -->\n)(?:.*?\n)?(<!-- /figures:{name} -->)",
                             re.DOTALL)
        if not args.print:
            holders = [page for page, text in texts.items() if pattern.search(text)]
            if not holders:
                print(f"no page has a <!-- figures:{name} --> block", file=sys.stderr)
                return 1
            for page in holders:
                texts[page] = pattern.sub(
                    lambda mt, body=table: mt.group(1) + body + "\n" + mt.group(2), texts[page])
    if not args.print:
        for page, text in texts.items():
            if text != page.read_text(encoding="utf-8"):
                page.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
