"""``hil response``: frequency response of a loop, measured through the bench."""

from __future__ import annotations

import argparse
import re
import sys

from hil.cli.common import progress_bar
from hil.config import BenchConfig
from hil.ending import exit_code, ignore_signals, interrupt_reason
from hil.errors import ConfigError
from hil.response.files import Entry, describe, write_all
from hil.response.measure import MODES, SIGNALS, measure
from hil.stimuli.stimulus import POINTS, Stimulus
from hil.stimuli.stimulus import SIGNALS as STIMULI
from hil.store.files import prepare_out_dir

EPILOG = """\
examples:
  hil response bench_configs/paper_foc.toml --inject i_q_ref --measure i_q \\
      --amplitude 2 --f-min 10 --f-max 1000 --out runs/current_loop
  hil response bench_configs/paper_foc.toml --inject u_q --amplitude 1 --out runs/uq
  hil response bench_configs/paper_foc.toml bench_configs/paper_mpc_speed_p.toml \\
      --inject omega_ref --measure omega --amplitude 2 --f-max 500 --out runs/speed
  hil response bench_configs/paper_mpc_position_designed.toml --inject theta_ref \\
      --measure theta,theta_hat --amplitude 0.002,0.01 --out runs/mpc_position
  hil response bench_configs/paper_foc.toml --inject t_load --measure omega \\
      --amplitude 0.1 --signal steps --points 8 --out runs/compliance
  hil response bench_configs/paper_foc.toml --inject i_q_ref --measure i_q \\
      --amplitude 2 --mode lockstep --out runs/current_loop_bus

--inject: theta_ref (rad), omega_ref (rad/s), i_q_ref (A, FOC), u_q (V, FOC) or t_load
(N*m); the amplitude is in that unit. --measure: theta, omega, i_q, i_d (true states),
theta_hat, omega_hat (the firmware's estimates). Writes OUT/response.csv (frequency_hz,
<signal>_gain_db, <signal>_phase_deg, <signal>_coherence), OUT/response.json (bandwidth_hz,
peak_gain_db, peak_frequency_hz; with i_q_ref / u_q also the loop's gain_margin_db,
phase_margin_deg and crossovers), OUT/bode.png (every config and amplitude overlaid) and
each run under OUT/runs/LABEL (trace.npz, scenario.toml: the measurement is a scenario,
so `hil simulate CONFIG --scenario OUT/runs/LABEL/scenario.toml` replays it).
A stimulus whose rigid-body current or voltage estimate exceeds i_max or u_dc/sqrt(3) is
refused (exit 2, naming the largest amplitude allowed); a run whose measured current
reaches i_max stops (exit 1). Ctrl-C keeps the measurements that completed (their
response files are written; exit 130).
"""


def _floats(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got "
                                         f"{text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one number")
    return values


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil response``."""
    parser = subparsers.add_parser(
        "response", help="frequency response of a loop (Bode, bandwidth, margins)",
        description="Inject a stimulus at a point of the loop (a scenario of its own), run "
        "it offline or on the bus and estimate the response (H1) with its coherence.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("configs", nargs="+", metavar="CONFIG", help="bench config(s)")
    parser.add_argument("--inject", required=True, choices=POINTS, help="injection point")
    parser.add_argument("--measure", default="", metavar="SIGNAL[,SIGNAL...]",
                        help=f"measured signals ({', '.join(SIGNALS)})")
    parser.add_argument("--signal", default="multisine", choices=STIMULI,
                        help="stimulus (default multisine, Schroeder phases)")
    parser.add_argument("--f-min", type=float, default=10.0, metavar="HZ",
                        help="lowest frequency (default 10)")
    parser.add_argument("--f-max", type=float, default=1000.0, metavar="HZ",
                        help="highest frequency (default 1000)")
    parser.add_argument("--points", type=int, default=20, metavar="N",
                        help="log-spaced frequencies (steps, multisine) or output bands "
                        "(chirps); default 20")
    parser.add_argument("--amplitude", type=_floats, required=True, metavar="A[,A2...]",
                        help="amplitude(s) in the point's unit; several: one run each")
    parser.add_argument("--offset", type=float, default=0.0, metavar="X",
                        help="operating point in the point's unit (a speed, a position)")
    parser.add_argument("--periods", type=int, default=4, metavar="N",
                        help="periods averaged (default 4, at least 2)")
    parser.add_argument("--settle-periods", type=int, default=1, metavar="N",
                        help="periods discarded before the analysis (default 1)")
    parser.add_argument("--start", type=float, default=0.02, metavar="S",
                        help="when the stimulus starts, s (default 0.02)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--mode", default="offline", choices=MODES,
                        help="offline (default), lockstep or realtime (plant and firmware "
                        "processes on the config's bus)")
    parser.add_argument("--no-figure", action="store_true", help="no bode.png")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _label(config: BenchConfig, amplitude: float, n_amp: int, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9_.-]+", "_", config.name)
    label = f"{base}-a{amplitude:g}" if n_amp > 1 else base
    while label in taken:
        label += "_"
    taken.add(label)
    return label


def run(args: argparse.Namespace) -> int:
    """Execute ``hil response``."""
    signals = tuple(s.strip() for s in args.measure.split(",") if s.strip())
    unknown = [s for s in signals if s not in SIGNALS]
    if unknown:
        raise ConfigError(f"--measure: unknown signal(s) {', '.join(unknown)} (one of "
                          f"{', '.join(SIGNALS)})")
    if not signals and args.inject != "u_q":
        raise ConfigError(f"--measure: name at least one signal ({', '.join(SIGNALS)})")
    configs = [BenchConfig.from_toml(c) for c in args.configs]
    stimuli = []
    for amplitude in args.amplitude:
        try:
            stimuli.append(Stimulus(
                point=args.inject, signal=args.signal, amplitude=amplitude,
                offset=args.offset, f_min_hz=args.f_min, f_max_hz=args.f_max,
                points=args.points, start_s=args.start, settle_periods=args.settle_periods,
                periods=args.periods))
        except ValueError as exc:
            raise ConfigError(f"hil response: {exc}") from exc
    out = prepare_out_dir(args.out)
    # every config and amplitude is checked before anything runs
    from hil.response.measure import prepare  # noqa: PLC0415

    for config in configs:
        for stim in stimuli:
            prepare(config, stim)
    entries: list[Entry] = []
    taken: set[str] = set()
    try:
        for config in configs:
            for stim in stimuli:
                label = _label(config, stim.amplitude, len(stimuli), taken)
                with progress_bar(f"response {label}", not args.no_progress) as progress:
                    m = measure(config, stim, signals, out / "runs" / label, mode=args.mode,
                                progress=progress)
                entries.append(Entry(label, m))
    except KeyboardInterrupt as exc:  # keep the measurements that completed
        ignore_signals()
        reason = interrupt_reason(exc)
        if entries:
            write_all(out, entries, figure=not args.no_figure)
        print(f"interrupted ({reason.value}) after {len(entries)} complete measurement(s)"
              + (f"; their response files are in {out}" if entries else "; nothing written"),
              file=sys.stderr)
        return exit_code(reason)
    data = write_all(out, entries, figure=not args.no_figure)
    print("\n".join(describe(data)))
    print(f"wrote {out}/response.csv, response.json" + ("" if args.no_figure else ", bode.png"))
    return 0



