"""``hil sweep``: the offline simulation over a Cartesian grid of config values, on all cores.

Each ``--grid KEY=V1,V2,...`` names a dotted key of the config's TOML (``controller.mpc.zeta``,
``scenario.seed``; an index selects an array element: ``scenario.moves.0.alpha``) and its
values, written as TOML values (``1e4``, ``3``, ``true``, ``"custom"``; a bare word is a
string). Every combination is applied to the parsed TOML and validated exactly as a config
file (an unknown key is the same clear error, exit 2) before anything runs; then the points
run in a process pool (``hil simulate`` each, without writing traces) and
``OUT/sweep.csv`` and ``OUT/sweep.json`` get one row of ``metrics.json`` figures per point.
"""

from __future__ import annotations

import argparse
import copy
import csv
import itertools
import math
import os
import sys
import time
import tomllib
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.cli.common import progress_bar
from hil.config import BenchConfig, inline_scenario
from hil.errors import BenchError, CheckFailedError, ConfigError
from hil.store.files import prepare_out_dir, write_json

if TYPE_CHECKING:
    from collections.abc import Sequence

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

Value = Any
"""A TOML value: int, float, bool, str, ..."""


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


def parse_value(text: str) -> Value:
    """A command-line value read as a TOML value, else as a bare string."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignment(text: str, *, multi: bool) -> tuple[str, list[Value]]:
    """``KEY=V1,V2,...`` (or ``KEY=VALUE``) into the key and its values."""
    key, sep, values = text.partition("=")
    key = key.strip()
    if not sep or not key or not values.strip():
        form = "KEY=V1,V2,..." if multi else "KEY=VALUE"
        raise ConfigError(f"expected {form}, got {text!r}")
    items = values.split(",") if multi else [values]
    if any(not v.strip() for v in items):
        raise ConfigError(f"{key}: empty value in {values!r}")
    return key, [parse_value(v) for v in items]


def apply_key(data: dict[str, Any], key: str, value: Value, source: str) -> None:
    """Set the dotted ``key`` of a parsed TOML document (missing tables are created)."""
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(f"{source}: {key}: {where} is not an element of a "
                                  f"{len(node)}-element array")
            node = node[int(part)]
        elif isinstance(node, dict) and isinstance(node.get(part), dict | list):
            node = node[part]
        elif isinstance(node, dict) and part not in node:
            # a table the file leaves out (its defaults apply): materialise it; a misspelt
            # name is then an unknown key of the config, exit 2 naming it
            node[part] = {}
            node = node[part]
        else:
            raise ConfigError(f"{source}: {key}: no table [{where}] in the config")
    leaf = parts[-1]
    if isinstance(node, list):
        if not leaf.isdigit() or int(leaf) >= len(node):
            raise ConfigError(f"{source}: {key}: not an element of the array")
        node[int(leaf)] = value
    elif isinstance(node, dict):
        if isinstance(node.get(leaf), dict):
            raise ConfigError(f"{source}: {key}: is a table, not a value")
        node[leaf] = value
    else:
        raise ConfigError(f"{source}: {key}: not inside a table")


def grid_points(axes: Sequence[tuple[str, Sequence[Value]]]) -> list[dict[str, Value]]:
    """The Cartesian product of the axes, as ``{key: value}`` per point (last axis fastest)."""
    keys = [k for k, _ in axes]
    return [dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(values for _, values in axes))]


def point_document(base: dict[str, Any], fixed: dict[str, Value], point: dict[str, Value],
                   source: str) -> dict[str, Any]:
    """The TOML document of one grid point: base + fixed overrides + the point's values."""
    data = copy.deepcopy(base)
    for key, value in (*fixed.items(), *point.items()):
        apply_key(data, key, value, source)
    return data


def _config(data: dict[str, Any], source: str, path: Path, point: dict[str, Value],
            duration: float | None) -> BenchConfig:
    label = ", ".join(f"{k}={v!r}" for k, v in point.items())
    config = BenchConfig.from_dict(data, source=f"{source} [{label}]", path=path)
    if duration is not None:
        config = config.with_duration(duration)
    return config


def run_point(data: dict[str, Any], source: str, path: str,
              point: dict[str, Value], duration: float | None) -> dict[str, Any]:
    """Worker: simulate one point; its metrics (``metrics.json`` keys) and wall times."""
    from hil.report.metrics import compute_metrics  # noqa: PLC0415  (worker-side imports)
    from hil.runtime.offline import simulate  # noqa: PLC0415

    t0 = time.perf_counter()
    config = _config(data, source, Path(path), point, duration)
    result = simulate(config)
    metrics = compute_metrics(config, result.plant, result.samples, result.firmware,
                              result.loop_wall_s)
    return {"metrics": metrics, "point_wall_s": time.perf_counter() - t0,
            "startup_s": result.startup_s}


def _warm_up(config: BenchConfig) -> None:
    """Compile (or load) the kernels once in the parent, so forked workers inherit them."""
    from hil.runtime.offline import simulate  # noqa: PLC0415

    simulate(config.with_duration(config.control_period * 2))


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
    try:
        base = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror or exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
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
    _warm_up(configs[0])
    header["startup_s"] = time.perf_counter() - t_warm
    rows: list[dict[str, Any] | None] = [None] * len(points)
    t0 = time.perf_counter()
    interrupted = False
    pool = ProcessPoolExecutor(max_workers=header["workers"])
    futures: dict[Future[dict[str, Any]], int] = {}
    try:
        for i, (doc, point) in enumerate(zip(documents, points, strict=True)):
            futures[pool.submit(run_point, doc, source, str(path), point, args.duration)] = i
        with progress_bar(f"sweep {path.stem}: {len(points)} points on "
                          f"{header['workers']} workers", not args.no_progress) as progress:
            pending = set(futures)
            done_count = 0
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = futures[fut]
                    row: dict[str, Any] = {"index": i, "params": points[i]}
                    try:
                        row.update(fut.result())
                    except BenchError as exc:
                        row["error"] = str(exc)
                    except Exception as exc:  # a point that crashed must not lose the others
                        row["error"] = f"{type(exc).__name__}: {exc}"
                    rows[i] = row
                    done_count += 1
                if progress is not None:
                    progress(done_count, len(points))
    except KeyboardInterrupt:
        interrupted = True
        for fut in futures:
            fut.cancel()
    finally:
        pool.shutdown(wait=not interrupted, cancel_futures=True)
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
