"""``hil`` entry point: dispatches to one module per subcommand.

Each module in :data:`SUBCOMMANDS` provides ``add_subparser(subparsers)`` which
registers its parser and ``set_defaults(func=...)``; ``func(args) -> int`` returns
the exit code (docs/design/spec.md §5: 0 ok, 1 check failed, 2 bad usage/config/input,
3 bus/transport/peer failure, 130 interrupted).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import sys
from typing import TYPE_CHECKING

from hil import __version__
from hil.ending import (
    EXIT_SIGINT,
    exit_code,
    ignore_signals,
    install_signal_handlers,
    interrupt_reason,
)
from hil.errors import BenchError, ConfigError, TransportError
from hil.store.files import DISK_FULL_ERRNOS

if TYPE_CHECKING:
    from collections.abc import Sequence

logger = logging.getLogger(__name__)

SUBCOMMANDS: tuple[str, ...] = (
    "simulate",
    "compare",
    "bench",
    "plant",
    "firmware",
    "move",
    "hub",
    "check",
    "probe",
    "dashboard",
    "sweep",
    "campaign",
    "replay",
    "shadow",
    "report",
    "dbc",
    "faults",
    "response",
    "drive",
)
"""Subcommand modules under ``hil.cli``, in the order ``--help`` lists them."""

EXIT_INTERRUPTED = EXIT_SIGINT


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """Build the top-level parser with every available subcommand, or with ``command``
    alone (what :func:`main` does when the command line names one: a process imports
    only its own command's modules, ~35 % fewer for `hil drive`; under the CI VM's
    software emulation and 9p file system each module costs a fraction of a second)."""
    parser = argparse.ArgumentParser(
        prog="hil",
        description="HIL test bench over CAN for PMSM servo drives (FCS-MPC position control).",
        epilog=(
            "examples:\n"
            "  hil simulate bench_configs/paper_mpc_position_designed.toml --out runs/sim\n"
            "  hil bench bench_configs/paper_mpc_position_designed.toml --out runs/bench\n"
            "  hil COMMAND --help"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMANDS if command is None else (command,):
        try:
            module = importlib.import_module(f"hil.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"hil.cli.{name}":
                continue  # subcommand not part of this build yet
            raise
        module.add_subparser(subparsers)
    return parser


def _configure_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    if verbose == 0 and not quiet:
        level = logging.WARNING
    if verbose == 1:
        level = logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``hil`` command line and return its exit code."""
    install_signal_handlers()  # SIGINT even when inherited ignored; SIGTERM, SIGHUP
    args_seen = sys.argv[1:] if argv is None else list(argv)
    if not any(str(a).lower().endswith(".mf4") for a in args_seen):
        # python-can's can.io imports asammdf (and pandas) whenever it is installed, +0.3 s
        # CPU in every node (10x that in the CI VM): only a command naming an .mf4 loads it
        sys.modules.setdefault("asammdf", None)  # type: ignore[arg-type]
    named = next((a for a in map(str, args_seen) if not a.startswith("-")), None)
    parser = build_parser(named if named in SUBCOMMANDS else None)
    args = parser.parse_args(argv)
    _configure_logging(args.verbose, args.quiet)
    if args.command is None:
        parser.print_help()
        return 2
    code = _dispatch(args)
    if getattr(args, "fast_exit", False):
        _fast_exit(code)
    return code


def _fast_exit(code: int) -> None:
    """End a node process at once: its records are flushed and its files closed, and
    tearing the interpreter down (numba, numpy) would take most of a second here, which
    counts against the bench's 2 s to stop every process."""
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the subcommand; every failure becomes one line and an exit code (docs/design/spec.md
    §5)."""
    try:
        code: int = args.func(args)
    except KeyboardInterrupt as exc:
        ignore_signals()
        reason = interrupt_reason(exc)
        if args.debug:
            logger.exception("%s interrupted", args.command)
        print(f"interrupted ({reason.value}) before any step ran; nothing written",
              file=sys.stderr)
        return exit_code(reason)
    except BenchError as exc:
        return _fail(args, exc, exc.exit_code)
    except OSError as exc:  # a file or the disk, named by the error itself
        wrapped: BenchError = (TransportError(f"disk full: {exc}") if exc.errno in
                               DISK_FULL_ERRNOS else ConfigError(str(exc)))
        return _fail(args, wrapped, wrapped.exit_code, exc)
    except Exception as exc:
        return _fail(args, exc, 1)
    return code


def _fail(args: argparse.Namespace, exc: Exception, code: int,
          cause: Exception | None = None) -> int:
    """One line on stderr (the traceback only with --debug); returns the exit code."""
    if args.debug:
        logger.error("%s failed", args.command, exc_info=cause or exc)
    text = str(exc) if isinstance(exc, BenchError) else f"{type(exc).__name__}: {exc}"
    text = text if "\n" in text else text.strip()
    hint = "" if args.debug or isinstance(exc, BenchError) else " (--debug shows the traceback)"
    print(f"error: {text}{hint}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
