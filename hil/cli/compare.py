"""``hil compare``: run several configs offline, plot them together, tabulate metrics."""

from __future__ import annotations

import argparse

import numpy as np

from hil.cli.common import load_config, progress_bar
from hil.report.metrics import compute_metrics, reference_at
from hil.report.outputs import write_run
from hil.report.plots import RunSeries, markdown_table, plot_comparison
from hil.runtime.offline import simulate
from hil.store.files import prepare_out_dir

EPILOG = """\
examples:
  hil compare bench_configs/paper_mpc_position_designed.toml bench_configs/paper_mpc_speed_p.toml \\
      bench_configs/paper_foc.toml --out runs/compare
  hil compare bench_configs/paper_*.toml --out runs/all --duration 0.2

writes OUT/<config>/{metrics.json,trace.npz,samples.npz}, OUT/fig3_id.png .. fig7_position_error.png
(full cycle + detail view, as the paper's Figs. 3-7) and OUT/comparison.md.
"""


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil compare``."""
    parser = subparsers.add_parser(
        "compare", help="run several configs offline and plot them as the paper's Figs. 3-7",
        description="Run each CONFIG offline and write comparison plots and a Markdown table.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("configs", metavar="CONFIG", nargs="+", help="bench config TOML files")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="override [scenario] duration (s) of every config")
    parser.add_argument("--seed", type=int, default=None, help="override [scenario] seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Execute ``hil compare``."""
    configs = []
    for path in args.configs:
        ns = argparse.Namespace(config=path, duration=args.duration, seed=args.seed)
        configs.append(load_config(ns))
    out = prepare_out_dir(args.out)
    rows, series = [], []
    for cfg in configs:
        with progress_bar(f"simulate {cfg.name}", not args.no_progress) as progress:
            result = simulate(cfg, progress)
        metrics = compute_metrics(cfg, result.plant, result.samples, result.firmware,
                                  result.loop_wall_s)
        write_run(prepare_out_dir(out / cfg.name), cfg, metrics, result.plant, result.samples,
                  result.firmware)
        rows.append((cfg, metrics))
        t = np.asarray(result.samples.t)
        theta_ref, omega_ref = reference_at(cfg, t)
        series.append(RunSeries(
            label=cfg.name, t=t, i_d=np.asarray(result.samples.i_d),
            i_q=np.asarray(result.samples.i_q), omega=np.asarray(result.samples.omega),
            theta=np.asarray(result.samples.theta), theta_ref=theta_ref, omega_ref=omega_ref,
        ))
    table = markdown_table(rows)
    (out / "comparison.md").write_text(table, encoding="utf-8")
    figures = plot_comparison(series, out)
    print(table)
    print(f"wrote {out}/comparison.md and {len(figures)} figures")
    return 0
