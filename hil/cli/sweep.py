"""``hil sweep``: the offline simulation over a Cartesian grid of config values, on all cores.

Each ``--grid KEY=V1,V2,...`` names a dotted key of the config's TOML (``controller.mpc.zeta``,
``scenario.seed``; an index selects an array element: ``scenario.moves.0.alpha``) and its
values, written as TOML values (``1e4``, ``3``, ``true``, ``"custom"``; a bare word is a
string). Every combination is applied to the parsed TOML and validated exactly as a config
file (an unknown key is the same clear error, exit 2) before anything runs; then the points
run in a process pool (``hil simulate`` each, without writing traces; the engine of
``hil campaign``, :mod:`hil.campaign.engine`) and
``OUT/sweep.csv`` and ``OUT/sweep.json`` get one row of ``metrics.json`` figures per point.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

from hil.campaign.engine import Outcome, Task, run_tasks
from hil.campaign.executors import PoolSeam
from hil.campaign.grid import (
    Value,
    apply_key,
    grid_points,
    parse_assignment,
    parse_value,
    point_document,
)
from hil.campaign.worker import simulate_in_memory, warm_up
from hil.cli.common import progress_bar
from hil.config import BenchConfig, inline_scenario
from hil.errors import BenchError, CheckFailedError, ConfigError
from hil.inputs import read_toml
from hil.store.files import prepare_out_dir, write_json

__all__ = ["Value", "apply_key", "grid_points", "parse_assignment", "parse_value",
           "point_document"]

EPILOG = """\
examples:
  hil sweep bench_configs/paper_mpc_position_designed.toml --out runs/sweep \\
      --grid controller.mpc.omega_n=200,250,300,350,400 --grid controller.mpc.zeta=0.7,1.0,1.4
  hil sweep bench_configs/paper_mpc_speed_p.toml --out runs/seeds --grid scenario.seed=1,2,3,4
  hil sweep bench_configs/paper_mpc_position_el.toml --out runs/w --duration 0.1 \\
      --set controller.mpc.weights=custom --set controller.mpc.w1=2.5e5 \\
      --grid controller.mpc.w2=2e-3,5e-3,1e-2

writes OUT/sweep.csv and OUT/sweep.json (one row of metrics.json figures per grid point, plus the
wall time); prints the best points by position error RMS.
"""

def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``hil sweep``."""
    parser = subparsers.add_parser(
        "sweep", help="run a config offline over a grid of parameter values (all cores)",
        description="Run the offline simulation of CONFIG for every combination of the --grid "
        "values, in parallel, and tabulate the metrics of each point.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML (see bench_configs/)")
    parser.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                        help="a dotted TOML key and its values (repeat for more axes)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        dest="fixed", help="a fixed override applied to every point")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created if needed; files overwritten)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="override [scenario] duration (s)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes (default: all cores, %(default)s = os.cpu_count())")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _config(data: dict[str, Any], source: str, path: Path, point: dict[str, Value],
            duration: float | None) -> BenchConfig:
    label = ", ".join(f"{k}={v!r}" for k, v in point.items())
    config = BenchConfig.from_dict(data, source=f"{source} [{label}]", path=path)
    if duration is not None:
        config = config.with_duration(duration)
    return config


def run_point(data: dict[str, Any], source: str, path: str,
              point: dict[str, Value], duration: float | None) -> dict[str, Any]:
    """Worker: simulate one point; its metrics (``metrics.json`` keys) and wall times.

    As a campaign cell runs (:func:`hil.campaign.worker.simulate_in_memory`): the
    process's codec, loaded once, and the run's chunks read as tables, not logs."""
    from hil.report.metrics import table_metrics  # noqa: PLC0415  (worker-side imports)

    t0 = time.perf_counter()
    config = _config(data, source, Path(path), point, duration)
    result, sink = simulate_in_memory(config)
    rows, samples, record = sink.tables()
    metrics = table_metrics(config, rows, samples, record, sink.leg_transitions,
                            result.loop_wall_s, profile=result.profile)
    return {"metrics": metrics, "point_wall_s": time.perf_counter() - t0,
            "startup_s": result.startup_s}


def run_point_row(data: dict[str, Any], source: str, path: str,
                  point: dict[str, Value], duration: float | None) -> dict[str, Any]:
    """Worker: :func:`run_point`, a point's own failure as its ``error``."""
    try:
        return run_point(data, source, path, point, duration)
    except BenchError as exc:
        return {"error": str(exc)}
    except Exception as exc:  # a point that crashed must not lose the others
        return {"error": f"{type(exc).__name__}: {exc}"}


def _csv_cell(value: Any) -> Any:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return value


def write_tables(out: Path, header: dict[str, Any], rows: list[dict[str, Any]]) -> None:
    """``sweep.json`` (header + rows) and ``sweep.csv`` (one line per point)."""
    write_json(out / "sweep.json", {**header, "points": rows})
    keys = list(header["grid"])
    metric_keys: list[str] = []
    for row in rows:
        for k in row.get("metrics") or {}:
            if k not in metric_keys:
                metric_keys.append(k)
    tmp = out / "sweep.csv.tmp"
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["index", *keys, *metric_keys, "error"])
        for row in rows:
            metrics = row.get("metrics") or {}
            writer.writerow([row["index"], *(_csv_cell(row["params"][k]) for k in keys),
                             *(_csv_cell(metrics.get(k)) for k in metric_keys),
                             row.get("error", "")])
    tmp.replace(out / "sweep.csv")


def run(args: argparse.Namespace) -> int:
    """Execute ``hil sweep``."""
    path = Path(args.config)
    source = str(path)
    base = read_toml(path, "config")
    base = inline_scenario(base, path, source)  # scenario.* keys then address the file's
    if not args.grid:
        raise ConfigError("give at least one --grid KEY=V1,V2,...")
    axes = [parse_assignment(g, multi=True) for g in args.grid]
    if len({k for k, _ in axes}) != len(axes):
        raise ConfigError("each --grid key may appear once")
    fixed = {k: v[0] for k, v in (parse_assignment(s, multi=False) for s in args.fixed)}
    if args.duration is not None and not args.duration > 0.0:
        raise ConfigError(f"--duration must be > 0, got {args.duration!r}")
    workers = args.workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    points = grid_points(axes)
    documents = [point_document(base, fixed, p, source) for p in points]
    # validate every point before running any (an unknown key fails here, exit 2)
    configs = [_config(d, source, path, p, args.duration)
               for d, p in zip(documents, points, strict=True)]
    out = prepare_out_dir(args.out)
    header: dict[str, Any] = {
        "config": source, "grid": {k: list(v) for k, v in axes}, "fixed": fixed,
        "duration_s": configs[0].scenario.duration, "workers": min(workers, len(points)),
    }
    t_warm = time.perf_counter()
    warm_up(configs[0])  # kernels and codec: the forked workers inherit them
    header["startup_s"] = time.perf_counter() - t_warm
    rows: list[dict[str, Any] | None] = [None] * len(points)
    t0 = time.perf_counter()
    interrupted = False

    def done(outcome: Outcome) -> None:
        i = int(outcome.key)
        row: dict[str, Any] = {"index": i, "params": points[i]}
        if outcome.value is not None:
            row.update(outcome.value)
        else:
            row["error"] = outcome.error
        rows[i] = row

    tasks = [Task(str(i), run_point_row, (doc, source, str(path), point, args.duration))
             for i, (doc, point) in enumerate(zip(documents, points, strict=True))]
    try:
        with progress_bar(f"sweep {path.stem}: {len(points)} points on "
                          f"{header['workers']} workers", not args.no_progress) as progress:
            run_tasks(PoolSeam(header["workers"]), tasks, retries=0, on_done=done,
                      progress=None if progress is None else
                      (lambda n, _failed, total: progress(n, total)))
    except KeyboardInterrupt:
        interrupted = True
    header["wall_s"] = time.perf_counter() - t0
    finished = [r for r in rows if r is not None]
    header["points_done"] = len(finished)
    write_tables(out, header, finished)
    if interrupted:
        raise KeyboardInterrupt
    _print_summary(header, finished, out)
    failed = [r for r in finished if "error" in r]
    if failed:
        raise CheckFailedError(f"{len(failed)} of {len(points)} points failed, e.g. point "
                               f"{failed[0]['index']}: {failed[0]['error']}")
    return 0


def _print_summary(header: dict[str, Any], rows: list[dict[str, Any]], out: Path) -> None:
    ok = [r for r in rows if "error" not in r]
    ok.sort(key=lambda r: r["metrics"]["position_error_rms_rad"])
    n = len(rows)
    print(f"{n} points over {header['duration_s']:g} s of simulated time on "
          f"{header['workers']} workers in {header['wall_s']:.2f} s "
          f"({header['wall_s'] / max(n, 1) * 1e3:.0f} ms per point; kernels ready in "
          f"{header['startup_s']:.2f} s before)")
    for r in ok[:5]:
        m = r["metrics"]
        params = ", ".join(f"{k}={v}" for k, v in r["params"].items())
        print(f"  {params}: position RMS {m['position_error_rms_rad']:.3e} rad, "
              f"speed RMS {m['speed_error_rms_rad_s']:.3g} rad/s, "
              f"i_q ripple {m['iq_ripple_a'] or math.nan:.3g} A")
    print(f"wrote {out}/sweep.csv, {out}/sweep.json", file=sys.stdout)
