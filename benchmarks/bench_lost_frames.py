"""Lost measurements against the firmware's counter time base: position error RMS ratios.

Runs the shipped ``bench_configs/paper_mpc_realtime.toml`` (seed 1, the paper cycle) with
1 in N measurements lost at the plant (a scheduled ``drop`` fault, ``every = N``) and
without loss, in each mode asked for, and prints full MPC's position error RMS and its
ratio to the run without loss (issue bounds: 2x for 1 in 25, 1.2x for 1 in 100), plus the
gaps the firmware bridged and the deadline misses of real-time runs.

    .venv/bin/python benchmarks/bench_lost_frames.py                      # offline, full cycle
    .venv/bin/python benchmarks/bench_lost_frames.py --modes realtime     # 3 x 140 s wall
    .venv/bin/python benchmarks/bench_lost_frames.py --modes offline lockstep --duration 0.1
    .venv/bin/python benchmarks/bench_lost_frames.py --missed-command hold   # spec.md §3 rule

Real-time figures are wall-clock and depend on the machine's load (deadline misses hold a
vector one more period, the same physics as a lost frame): with ``--modes realtime`` the
benchmark refuses to run on a busy machine.

A real-time figure is taken on a quiet machine only: the benchmark first waits (at most 5
minutes) for :func:`hil.timing.quiet.require_quiet` (every CPU >= 90 % idle over 5 s, no
host stall over 2 ms where SCHED_FIFO is permitted) and otherwise prints ``machine busy:
rerun`` and exits 3.
Real-time runs use ``hil bench --watch-host``: the misses column says how many the host's
stalls explain and what ended the run.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "bench_configs" / "paper_mpc_realtime.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]


def _config(tmp: Path, every: int, missed: str | None) -> Path:
    text = CONFIG.read_text(encoding="utf-8").replace(  # scenario file: absolute from tmp
        'scenario = "scenarios/', f'scenario = "{CONFIG.parent.as_posix()}/scenarios/')
    if missed is not None:  # the shipped config's [safety] table says "hold"
        old = 'missed_command = "hold"'
        if old not in text:
            raise SystemExit(f"{CONFIG}: no {old!r} line to replace")
        text = text.replace(old, f'missed_command = "{missed}"', 1)
    path = tmp / f"drop{every}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run(mode: str, every: int, duration: float | None, tmp: Path,
        missed: str | None = None) -> dict[str, object]:
    """One run; its metrics (and timing for bus modes)."""
    out = tmp / f"{mode}-{every}"
    config = _config(tmp, every, missed)
    if mode == "offline":
        cmd = [*HIL, "simulate", str(config), "--out", str(out), "--no-progress"]
    else:
        cmd = [*HIL, "bench", str(config), "--mode", mode, "--out", str(out), "--no-progress",
               "--no-plots"]
        if mode == "realtime":  # which misses the host's stalls explain (timing.json)
            cmd.append("--watch-host")
    if every:  # the plant does not send measurement k when k % every == every - 1
        cmd += ["--fault", f"drop@0:every={every},target=measurement"]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=7200, check=False)
    if not (out / "metrics.json").exists():
        raise SystemExit(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{proc.stderr}")
    result: dict[str, object] = {"metrics": json.loads((out / "metrics.json").read_text())}
    if (out / "timing.json").exists():
        result["timing"] = json.loads((out / "timing.json").read_text())
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modes", nargs="+", default=["offline"],
                        choices=["offline", "lockstep", "realtime"])
    parser.add_argument("--every", nargs="+", type=int, default=[25, 100],
                        help="drop 1 in N measurements (default: 25 100)")
    parser.add_argument("--duration", type=float, default=None,
                        help="override [scenario] duration (default: the paper cycle)")
    parser.add_argument("--missed-command", choices=["hold", "zero", "safe"], default=None,
                        help="set [safety] missed_command (default: the config's)")
    args = parser.parse_args()
    if "realtime" in args.modes:
        from hil.timing.quiet import require_quiet

        require_quiet()
    print("| mode | lost | pos. err RMS | ratio to no loss | gaps bridged | deadline misses |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for mode in args.modes:
            base = run(mode, 0, args.duration, tmp, args.missed_command)
            base_rms = float(base["metrics"]["position_error_rms_rad"])  # type: ignore[index]
            for every in (0, *args.every):
                r = base if every == 0 else run(mode, every, args.duration, tmp,
                                                args.missed_command)
                rms = float(r["metrics"]["position_error_rms_rad"])  # type: ignore[index]
                timing = r.get("timing")
                gaps = misses = "-"
                if isinstance(timing, dict):
                    gaps = str(timing["link"]["firmware_rx"]["gaps"])
                    misses = f"{timing['deadline_misses']} of {timing['cycles']}"
                    host = timing.get("host_stalls")
                    if host and host["watched"]:
                        misses += (f" ({host['deadline_misses_by_host']} by host stalls, "
                                   f"ended by {timing['ended_by']})")
                lost = "none" if every == 0 else f"1 in {every}"
                print(f"| {mode} | {lost} | {rms:.3e} rad | {rms / base_rms:.3f} | {gaps} | "
                      f"{misses} |", flush=True)


if __name__ == "__main__":
    main()
