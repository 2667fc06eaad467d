"""Helpers shared by the subcommands: config loading, overrides, progress display."""

from __future__ import annotations

import contextlib
import signal
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from hil.config import BenchConfig, BenchMode
from hil.errors import ConfigError

if TYPE_CHECKING:
    import argparse
    from collections.abc import Iterator

    from hil.runtime.offline import ProgressCallback


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """The positional CONFIG plus the scenario overrides every run command takes."""
    parser.add_argument("config", metavar="CONFIG", help="bench config TOML (see bench_configs/)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="override [scenario] duration (s)")
    parser.add_argument("--seed", type=int, default=None, help="override [scenario] seed")
    parser.add_argument("--scenario", default=None, metavar="FILE",
                        help="run this scenario file instead of the config's (e.g. "
                        "bench_configs/scenarios/position_move.toml)")


def load_config(args: argparse.Namespace) -> BenchConfig:
    """Load ``args.config`` and apply the command-line overrides."""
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
    return config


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
