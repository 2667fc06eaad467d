"""How a run ended: the ``ended_by`` vocabulary of ``timing.json`` and its exit codes.

Every run (offline, bench, node) ends with exactly one :class:`EndReason`. The
orchestrator writes it into ``timing.json`` (``ended_by``) and into ``manifest.json``,
and ``hil`` exits with :func:`exit_code` of it (docs/design/spec.md §5):

===================  =====  ========================================================
``ended_by``         exit   meaning
===================  =====  ========================================================
``completed``        0      every step of the scenario ran (checks may still give 1)
``sigint``           130    interrupted by SIGINT (Ctrl-C)
``sigterm``          143    terminated by SIGTERM
``sighup``           129    hung up (SIGHUP: the terminal closed)
``peer_lost``        3      a node process died or stopped answering
``transport_error``  3      the bus or the hub failed
``watchdog``         1      the plant's watchdog latched the safe state (no command)
``fault_latch``      1      a latched fault ended the run (0 if the reaction met its bound)
``disk_full``        3      an output could not be written: no space left (or size limit)
``quit``             130    the dashboard's quit key
``killed``           3      the ``hil bench`` process itself was killed (SIGKILL, a
                            crash); its outputs assembled afterwards by
                            ``hil bench --recover OUT`` or ``hil report OUT``
===================  =====  ========================================================

Other capabilities add their values here (one enum, one table). Signals become
:class:`RunInterrupted` exceptions in every ``hil`` process (see
:func:`install_signal_handlers`), so ``finally`` blocks write what was completed.
"""

from __future__ import annotations

import enum
import signal
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from types import FrameType


class EndReason(enum.Enum):
    """Why a run ended (``timing.json`` ``ended_by``)."""

    COMPLETED = "completed"
    SIGINT = "sigint"
    SIGTERM = "sigterm"
    SIGHUP = "sighup"
    PEER_LOST = "peer_lost"
    TRANSPORT_ERROR = "transport_error"
    WATCHDOG = "watchdog"
    FAULT_LATCH = "fault_latch"
    DISK_FULL = "disk_full"
    QUIT = "quit"
    KILLED = "killed"


EXIT_SIGINT = 130
EXIT_SIGTERM = 143
EXIT_SIGHUP = 129
EXIT_TRANSPORT = 3

_EXIT_CODES: dict[EndReason, int] = {
    EndReason.COMPLETED: 0,
    EndReason.SIGINT: EXIT_SIGINT,
    EndReason.SIGTERM: EXIT_SIGTERM,
    EndReason.SIGHUP: EXIT_SIGHUP,
    EndReason.PEER_LOST: EXIT_TRANSPORT,
    EndReason.TRANSPORT_ERROR: EXIT_TRANSPORT,
    EndReason.WATCHDOG: 1,
    EndReason.FAULT_LATCH: 1,
    EndReason.DISK_FULL: EXIT_TRANSPORT,
    EndReason.QUIT: EXIT_SIGINT,
    EndReason.KILLED: EXIT_TRANSPORT,
}

_SIGNAL_REASONS: dict[int, EndReason] = {
    signal.SIGINT: EndReason.SIGINT,
    signal.SIGTERM: EndReason.SIGTERM,
    signal.SIGHUP: EndReason.SIGHUP,
}


def exit_code(reason: EndReason) -> int:
    """The ``hil`` exit code of a run that ended by ``reason`` (docs/design/spec.md §5)."""
    return _EXIT_CODES[reason]


def reason_of_exit_code(code: int) -> EndReason | None:
    """The signal reason a child's exit code stands for (130/143/129), else None."""
    for reason in (EndReason.SIGINT, EndReason.SIGTERM, EndReason.SIGHUP):
        if _EXIT_CODES[reason] == code:
            return reason
    return None


class RunInterrupted(KeyboardInterrupt):
    """A signal (SIGINT, SIGTERM, SIGHUP) asked the run to stop.

    A subclass of :class:`KeyboardInterrupt`, so every place that already keeps its
    outputs on Ctrl-C keeps them on SIGTERM and SIGHUP too.
    """

    def __init__(self, reason: EndReason = EndReason.SIGINT) -> None:
        super().__init__(reason.value)
        self.reason = reason


def interrupt_reason(exc: BaseException) -> EndReason:
    """The :class:`EndReason` of a KeyboardInterrupt (plain Ctrl-C or a signal)."""
    return exc.reason if isinstance(exc, RunInterrupted) else EndReason.SIGINT


def _raise_interrupted(signum: int, _frame: FrameType | None) -> None:
    raise RunInterrupted(_SIGNAL_REASONS.get(signum, EndReason.SIGTERM))


def install_signal_handlers() -> None:
    """SIGINT, SIGTERM and SIGHUP raise :class:`RunInterrupted` in the main thread.

    SIGINT is installed even when the process inherited it ignored (a shell script's
    background job), so ``kill -INT`` stops a backgrounded ``hil bench`` as Ctrl-C does.
    """
    for signum in _SIGNAL_REASONS:
        signal.signal(signum, _raise_interrupted)


def ignore_signals() -> None:
    """Ignore further SIGINT/SIGTERM/SIGHUP (while outputs are being written)."""
    for signum in _SIGNAL_REASONS:
        signal.signal(signum, signal.SIG_IGN)
