"""Helpers shared by the subcommands: config loading, overrides, progress display."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import pickle
import signal
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from hil.config import BenchConfig, BenchMode
from hil.errors import ConfigError
from hil.faults.files import load_fault_file
from hil.faults.physical import check_supported
from hil.faults.schedule import (
    COMMAND_TARGET,
    MEASUREMENT_TARGET,
    FaultEntry,
    make_entry,
    parse_cli_fault,
)
from hil.store.files import atomic_file

if TYPE_CHECKING:
    from collections.abc import Iterator

    from hil.link.recording import LogTime
    from hil.runtime.progress import ProgressCallback


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """The positional CONFIG plus the scenario overrides every run command takes."""
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML (see bench_configs/)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="override [scenario] duration (s)")
    parser.add_argument("--seed", type=int, default=None, help="override [scenario] seed")
    parser.add_argument("--scenario", default=None, metavar="FILE",
                        help="run this scenario file instead of the config's (e.g. "
                        "bench_configs/scenarios/position_move.toml)")
    parser.add_argument("--faults", type=Path, default=None, metavar="FILE",
                        help="a fault file of [[faults]] tables (bench_configs/faults/), "
                        "appended to the scenario's [[scenario.faults]]")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND@T[+D][:k=v,...]",
                        help="schedule one fault (repeatable; simulated seconds), e.g. "
                        "drop@0:every=25,target=measurement or open_phase@0.1+0.05:phase=a")


def add_log_options(parser: argparse.ArgumentParser) -> None:
    """``--log FILE`` and ``--log-time sim|wall`` (recordings by python-can's writers)."""
    from hil.link.recording import FORMATS  # noqa: PLC0415

    parser.add_argument("--log", type=Path, default=None, metavar="FILE",
                        help=f"record every frame ({' '.join(FORMATS)}; by suffix)")
    parser.add_argument("--log-time", choices=["sim", "wall"], default=None,
                        help="timestamps of --log: simulated time (lockstep default) or wall "
                        "clock (real-time default)")


def log_time_of(args: argparse.Namespace, mode: BenchMode) -> LogTime:
    """The ``--log-time`` to use (validates ``--log`` before anything starts)."""
    from hil.link.recording import LogTime, check_log_path  # noqa: PLC0415

    if getattr(args, "log", None) is not None:
        check_log_path(args.log)
    if getattr(args, "log_time", None):
        return LogTime(args.log_time)
    return LogTime.SIM if mode is BenchMode.LOCKSTEP else LogTime.WALL


def positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0 (at most a day)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= 86400.0:
        raise argparse.ArgumentTypeError(f"must be finite, > 0 and <= 86400 s, got {text!r}")
    return value


EFFECTIVE_CONFIG_OPTION = "--effective-config"
"""How ``hil bench`` hands each node the config it validated (see :func:`load_config`)."""
EFFECTIVE_CONFIG_FILE = "effective_config.pickle"
"""Its file in the run's ``nodes/`` folder."""


def with_mode(config: BenchConfig, mode: BenchMode) -> BenchConfig:
    """``config`` with ``[timing] mode`` set to the mode that runs (``--mode`` applied)."""
    return dataclasses.replace(config, timing=dataclasses.replace(config.timing, mode=mode))


def save_effective_config(config: BenchConfig, path: Path) -> None:
    """Serialise the effective config once, atomically, for the node processes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as handle:
        pickle.dump(config, handle, protocol=pickle.HIGHEST_PROTOCOL)


def load_effective_config(path: Path) -> BenchConfig:
    """The config :func:`save_effective_config` wrote, exactly (the object compares equal).

    Raises
    ------
    ConfigError
        The file is missing, unreadable or holds no bench config.
    """
    try:
        with path.open("rb") as handle:
            config = pickle.load(handle)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as exc:
        raise ConfigError(f"{EFFECTIVE_CONFIG_OPTION} {path}: {exc}") from exc
    if not isinstance(config, BenchConfig):
        raise ConfigError(f"{EFFECTIVE_CONFIG_OPTION} {path}: not a bench config "
                          f"({type(config).__name__})")
    return config


def add_effective_config_argument(parser: argparse.ArgumentParser) -> None:
    """``--effective-config FILE``: what a node started by ``hil bench`` runs with."""
    parser.add_argument(
        EFFECTIVE_CONFIG_OPTION, type=Path, default=None, metavar="FILE",
        help="run with the effective config `hil bench` validated and wrote to FILE "
             "(nodes/effective_config.pickle of its run): CONFIG and the override options "
             "are not read again")


def load_config(args: argparse.Namespace) -> BenchConfig:
    """Load ``args.config`` and apply the command-line overrides; or, for a node that
    ``hil bench`` started, take the effective config it handed over as it is."""
    if getattr(args, "effective_config", None) is not None:
        return load_effective_config(args.effective_config)
    config = BenchConfig.from_toml(args.config)
    if getattr(args, "scenario", None) is not None:
        config = config.with_scenario(args.scenario)
    if getattr(args, "duration", None) is not None:
        config = config.with_duration(args.duration)
    if getattr(args, "seed", None) is not None:
        config = config.with_seed(args.seed)
    if getattr(args, "time_scale", None) is not None:
        config = config.with_time_scale(args.time_scale)
    if getattr(args, "rt_priority", None) is not None:
        config = config.with_rt_priority(args.rt_priority)
    return with_cli_faults(config, args)


def with_cli_faults(config: BenchConfig, args: argparse.Namespace) -> BenchConfig:
    """Append ``--faults FILE`` and then every ``--fault`` to the config's schedule and check
    the link targets against the DBC's message names."""
    more: list[FaultEntry] = []
    if getattr(args, "faults", None) is not None:
        more.extend(load_fault_file(args.faults))
    for text in getattr(args, "fault", None) or []:
        more.append(parse_cli_fault(text))
    if more:
        config = config.with_faults(more)
    check_fault_targets(config)
    check_supported(config.faults)
    return config


def check_fault_targets(config: BenchConfig) -> None:
    """Link fault targets must be measurement, command or a DBC message name."""
    named = [e for e in config.faults.link
             if e.target not in (MEASUREMENT_TARGET, COMMAND_TARGET)]
    if not named:
        return
    from hil.link.codec import Codec  # noqa: PLC0415  (only when a message is named)

    names = tuple(Codec(node_id=config.bus.node_id).frame_ids)
    for e in named:
        make_entry({"kind": e.kind.value, "start_s": e.start_s, "duration_s": e.duration_s,
                    **dict(e.params)}, e.source, message_names=names)


def add_rt_priority_argument(parser: argparse.ArgumentParser) -> None:
    """``--rt-priority N``: SCHED_FIFO priority of the real-time node loops."""
    parser.add_argument(
        "--rt-priority", type=int, default=None, metavar="N",
        help="real time: run the node loops at SCHED_FIFO priority N (1-99; 0 = normal "
             "scheduling) where permitted (root or CAP_SYS_NICE), else say so and run "
             "normally; overrides [timing] rt_priority")


def check_realtime_config(config: BenchConfig, mode: BenchMode) -> None:
    """Real time needs the one-step actuation delay (the firmware compensates it)."""
    if mode is BenchMode.REALTIME and config.timing.actuation_delay_steps != 1:
        raise ConfigError(
            f"{config.path or config.name}: real-time mode applies each command one tick "
            "after its measurement, as a real drive: set [timing] actuation_delay_steps = 1 "
            "so the firmware compensates the delay")


def ignore_further_interrupts() -> None:
    """After the first Ctrl-C: let the outputs be written whole (a terminal's Ctrl-C reaches
    every process of the group, and the orchestrator may forward one more)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stderr_console() -> Console:
    """Console for progress and status (stdout stays for results)."""
    return Console(stderr=True)


@contextlib.contextmanager
def progress_bar(description: str, enabled: bool = True) -> Iterator[ProgressCallback | None]:
    """A rich progress bar fed as ``progress(done, total)``; no-op when disabled."""
    if not enabled:
        yield None
        return
    progress = Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
        TimeElapsedColumn(), TimeRemainingColumn(), console=stderr_console(), transient=True,
    )
    task = progress.add_task(description, total=None)

    def update(done: int, total: int) -> None:
        progress.update(task, completed=done, total=total)

    with progress:
        yield update
