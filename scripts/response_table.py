"""Closed-loop position and speed bandwidth of FCS-MPC, P+MPC and FOC on the three
shipped motors (offline, stepped sines), with the Bode figures of the paper motor's three
controllers overlaid.

    .venv/bin/python scripts/response_table.py --out runs/response_table

writes OUT/table.md (the table of docs/results/frequency_response.md), OUT/bode_position.png
and OUT/bode_speed.png (paper motor, three controllers), and every measurement's
response.csv / response.json / run folder under OUT/MOTOR/CONTROLLER/LOOP. Each
measurement is ``hil response CONFIG --inject theta_ref --measure theta`` (position) or
``--inject omega_ref --measure omega`` (speed) with a stepped sine; the amplitude is the
default below or, where the rigid-body limit is tighter, 80 % of the largest it allows.
The controllers are the shipped designs: FCS-MPC position with weights from
(omega_n = 350 rad/s, zeta = 1), P+MPC with omega_c = 2000 rad/s and K_p = 100 1/s, FOC
with designed gains, each with the motor's own i_max.
"""

from __future__ import annotations

import argparse
import sys
import time
import tomllib
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.config import BenchConfig  # noqa: E402
from hil.response import limits  # noqa: E402
from hil.response.files import Entry, bode_figure, write_all  # noqa: E402
from hil.response.measure import measure  # noqa: E402
from hil.stimuli.stimulus import Stimulus, plan  # noqa: E402

MOTORS = {"paper": "paper_foc.toml", "small_24v_4pp": "small_24v_4pp.toml",
          "servo_heavy_regen": "servo_heavy_regen.toml"}
"""Motor name -> the shipped config its [motor], [inverter], [sensors] and i_max come from."""
CONTROLLERS = {
    "FCS-MPC": '[controller]\nkind = "mpc_position"\nt_s = 25e-6\ni_max = {i_max}\n\n'
               '[controller.mpc]\nweights = "designed"\nomega_n = 350.0\nzeta = 1.0\n'
               'w3 = 5e-6\nw4 = 3e-6\n',
    "P+MPC": '[controller]\nkind = "mpc_speed_p"\nt_s = 25e-6\ni_max = {i_max}\n'
             'position_kp = 100.0\n\n[controller.mpc]\nweights = "designed"\n'
             'omega_c = 2000.0\nw3 = 5e-6\nw4 = 3e-6\n',
    "FOC": '[controller]\nkind = "foc"\ni_max = {i_max}\n\n[controller.foc]\n'
           'gains = "designed"\npwm_frequency = 10000.0\n',
}
LOOPS: dict[str, dict[str, Any]] = {
    "position": {"point": "theta_ref", "measure": ("theta",), "amplitude": 2e-3,
                 "f_min_hz": 2.0, "f_max_hz": 200.0, "points": 10},
    "speed": {"point": "omega_ref", "measure": ("omega",), "amplitude": 0.5,
              "f_min_hz": 10.0, "f_max_hz": 800.0, "points": 10},
}
"""Each loop's stimulus: point, measured signal, default amplitude (rad, rad/s), range."""


def _section(name: str, table: dict[str, Any]) -> str:
    lines = [f"[{name}]"]
    lines += [f"{k} = {v!r}" for k, v in table.items() if not isinstance(v, dict)]
    return "\n".join(lines) + "\n"


def config_text(motor_file: Path, controller: str) -> str:
    """A config of ``controller`` on the motor, inverter and sensors of ``motor_file``."""
    data = tomllib.loads(motor_file.read_text(encoding="utf-8"))
    i_max = data["controller"]["i_max"]
    parts = [f'name = "{motor_file.stem}-{controller}"\n',
             "[scenario]\nduration = 0.1\nseed = 1\n"]
    parts += [_section(s, data[s]) for s in ("motor", "inverter", "sensors") if s in data]
    parts.append(CONTROLLERS[controller].format(i_max=i_max))
    parts.append("[timing]\nactuation_delay_steps = 0\n")
    return "\n".join(parts)


def stimulus_for(config: BenchConfig, loop: str) -> Stimulus:
    """The loop's stepped sine at its default amplitude or 80 % of the largest allowed."""
    spec = LOOPS[loop]
    stim = Stimulus(point=str(spec["point"]), signal="steps", amplitude=float(spec["amplitude"]),
                    f_min_hz=float(spec["f_min_hz"]), f_max_hz=float(spec["f_max_hz"]),
                    points=int(spec["points"]), periods=4, settle_s=0.01)
    est = limits.estimate(config, plan(stim, config.control_period))
    allowed = stim.amplitude * min(config.firmware.i_max / est.current_a,
                                   config.inverter.u_dc / 3 ** 0.5 / est.voltage_v)
    if allowed < stim.amplitude:
        stim = Stimulus(**{**{f: getattr(stim, f) for f in Stimulus.__dataclass_fields__},
                           "amplitude": float(f"{0.8 * allowed:.3g}")})
    return stim


def _fmt_bw(value: float | None, top: float) -> str:
    return f"> {top:g}" if value is None else f"{value:.0f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/response_table"))
    args = parser.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    rows: list[str] = []
    paper: dict[str, list[Entry]] = {loop: [] for loop in LOOPS}
    t0 = time.perf_counter()
    for motor, file in MOTORS.items():
        for controller in CONTROLLERS:
            folder = out / motor / controller.replace("+", "p")
            folder.mkdir(parents=True, exist_ok=True)
            cfg_path = folder / "config.toml"
            cfg_path.write_text(config_text(ROOT / "bench_configs" / file, controller),
                                encoding="utf-8")
            config = BenchConfig.from_toml(cfg_path)
            cells = [motor, controller]
            for loop, spec in LOOPS.items():
                stim = stimulus_for(config, loop)
                m = measure(config, stim, tuple(spec["measure"]), folder / loop / "run")
                entry = Entry(f"{motor} {controller}", m)
                data = write_all(folder / loop, [entry], figure=False)
                if motor == "paper":
                    paper[loop].append(entry)
                unit = "rad" if loop == "position" else "rad/s"
                cells += [_fmt_bw(data["bandwidth_hz"], stim.f_max_hz),
                          f"{data['peak_gain_db']:.1f}",
                          f"{stim.amplitude:g} {unit}"]
                print(f"{motor} {controller} {loop}: bandwidth {cells[-3]} Hz", flush=True)
            rows.append("| " + " | ".join(cells) + " |")
    for loop, entries in paper.items():
        bode_figure(out / f"bode_{loop}.png", entries,
                    f"paper motor: {loop} loop, closed ({LOOPS[loop]['point']} -> "
                    f"{LOOPS[loop]['measure'][0]})")
    head = ("| motor | controller | position bandwidth (Hz) | position peak (dB) | "
            "position amplitude | speed bandwidth (Hz) | speed peak (dB) | speed amplitude |\n"
            "|---|---|---|---|---|---|---|---|")
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    text = (head + "\n" + "\n".join(rows) + "\n\n"
            f"Generated {stamp} by `.venv/bin/python scripts/response_table.py --out {out}` "
            f"in {time.perf_counter() - t0:.0f} s.\n")
    (out / "table.md").write_text(text, encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
