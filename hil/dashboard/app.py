"""The live terminal dashboard: a queue in, a render thread, a key thread, rich ``Live``.

Whoever receives frames (a python-can ``Notifier`` callback, the bench's monitor loop)
calls :meth:`LiveDashboard.feed`, which only stamps the arrival and puts the message on a
queue; decoding, statistics and drawing happen in the dashboard's render thread, so the
receiver is never slowed by the display (and the bench's plant and firmware run in other
processes anyway).

Integration with a receiving loop (what ``hil dashboard`` and ``hil bench --dashboard``
do)::

    with LiveDashboard(codec, title=config.name, bitrate=None) as dash:
        notifier = can.Notifier(bus, [dash.feed])      # or: on_message=dash.feed
        while not dash.quit_requested:                 # or: should_stop=lambda: dash.quit_requested
            time.sleep(0.05)
        notifier.stop()

Keys (only when stdin and the console are terminals; the terminal is put in cbreak mode
and restored on exit, on Ctrl-C and on exceptions): ``q`` quit (sets
:attr:`LiveDashboard.quit_requested`), ``p`` pause/resume the display (statistics keep
running), ``r`` reset statistics.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import queue
import select
import sys
import threading
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.live import Live

from hil.dashboard.render import render
from hil.dashboard.state import DashboardState
from hil.link.wire import BitTiming

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path
    from types import TracebackType

    import can

    from hil.dashboard.snapshot import DashboardSnapshot
    from hil.link.codec import Codec

logger = logging.getLogger(__name__)

KEY_QUIT = frozenset("qQ")
KEY_PAUSE = frozenset("pP ")
KEY_RESET = frozenset("rR")


class LiveDashboard:
    """Live rich dashboard of the frames fed to it.

    Parameters
    ----------
    codec : Codec
        The project's DBC codec for the watched node id.
    console : rich.console.Console, optional
        Where to draw (default: a new stdout console). A non-terminal console (a file, a
        ``StringIO``) gets no key thread and only the last frame, when the dashboard stops.
    refresh_hz : float
        Display refreshes per second (default 10).
    title : str
        Shown in the header (e.g. the config name).
    bitrate : int, optional
        Nominal bit rate of a physical bus (bit/s) for the bus-load estimate; None for a
        virtual bus (load shown "n/a (virtual)").
    fd, data_bitrate :
        CAN FD and its data-phase bit rate, for the bus-load estimate.
    control_period : float, optional
        Firmware control period T_s (s) for the switching frequency in simulated time.
    nominal_period : float, optional
        Expected wall-clock measurement period (s), real-time mode.
    stale_after : float
        Seconds after which a value is shown stale (default 1.0).
    keys : bool, optional
        Read keys; default: when both stdin and the console are terminals.
    screen : bool, optional
        Use the terminal's alternate screen; default: when the console is a terminal.
    max_backlog : int
        Frames the queue may hold before :meth:`feed` drops (and counts) new ones.
    keep_last : bool
        After leaving the alternate screen, print the last frame once (default True), so
        the final state stays visible in the terminal.
    render_nice : int
        Added to the render thread's nice value (Linux, per thread; default 10), so
        decoding and drawing yield the CPU to the bench's processes; 0 leaves it.
    clock : Callable[[], float]
        Dashboard clock (s), default :func:`time.monotonic`.

    Examples
    --------
    >>> from io import StringIO
    >>> from hil.link.codec import Codec
    >>> console = Console(file=StringIO(), width=80, color_system=None)
    >>> with LiveDashboard(Codec(), console=console) as dash:
    ...     dash.quit_requested
    False
    >>> "HIL dashboard" in console.file.getvalue()
    True
    """

    def __init__(
        self,
        codec: Codec,
        *,
        console: Console | None = None,
        refresh_hz: float = 10.0,
        title: str = "",
        bitrate: int | None = None,
        fd: bool = False,
        data_bitrate: int | None = None,
        control_period: float | None = None,
        nominal_period: float | None = None,
        stale_after: float = 1.0,
        keys: bool | None = None,
        screen: bool | None = None,
        max_backlog: int = 200_000,
        render_nice: int = 10,
        keep_last: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if refresh_hz <= 0.0:
            raise ValueError(f"refresh_hz must be > 0, got {refresh_hz!r}")
        self.console = console if console is not None else Console()
        self.refresh_hz = refresh_hz
        self.clock = clock
        timing = (BitTiming(bitrate=bitrate, fd=fd, data_bitrate=data_bitrate if fd else None)
                  if bitrate else None)
        self._state = DashboardState(codec, clock=clock, stale_after=stale_after, timing=timing,
                                     control_period=control_period,
                                     nominal_period=nominal_period, title=title)
        terminal = self.console.is_terminal and not self.console.is_dumb_terminal
        self._keys = (terminal and _stdin_is_tty()) if keys is None else keys
        self._screen = terminal if screen is None else screen
        self._max_backlog = max_backlog
        self.render_nice = render_nice
        self.keep_last = keep_last
        self._queue: queue.SimpleQueue[tuple[can.Message, float]] = queue.SimpleQueue()
        self._dropped = 0
        self._fed = 0
        self._stop = threading.Event()
        self._quit = threading.Event()
        self._paused = False
        self._reset = threading.Event()
        self._snapshot: DashboardSnapshot = self._state.snapshot()
        self._frozen: DashboardSnapshot | None = None
        self._live: Live | None = None
        self._render_thread: threading.Thread | None = None
        self._key_thread: threading.Thread | None = None
        self._tty_fd: int | None = None
        self._tty_saved: list[Any] | None = None
        self._error: BaseException | None = None

    # ------------------------------------------------------------ feeding side
    def feed(self, msg: can.Message) -> None:
        """Hand over one received message (any thread; a clock read and a queue put)."""
        q = self._queue
        if q.qsize() >= self._max_backlog:
            self._dropped += 1
            return
        q.put((msg, self.clock()))
        self._fed += 1

    __call__ = feed

    @property
    def quit_requested(self) -> bool:
        """True once ``q`` was pressed (or :meth:`request_quit` called)."""
        return self._quit.is_set()

    def request_quit(self) -> None:
        """Ask the owner to stop (what ``q`` does)."""
        self._quit.set()

    @property
    def paused(self) -> bool:
        """True while the display is frozen (``p``)."""
        return self._paused

    def toggle_pause(self) -> None:
        """Freeze or unfreeze the display (statistics keep running)."""
        self._paused = not self._paused

    def reset_stats(self) -> None:
        """Zero counters and statistics at the next refresh (what ``r`` does)."""
        self._reset.set()

    def snapshot(self) -> DashboardSnapshot:
        """The most recent snapshot (refreshed by the render thread, ``refresh_hz``)."""
        return self._snapshot

    def save(self, *, svg: str | Path | None = None, text: str | Path | None = None,
             width: int = 100, title: str = "hil dashboard") -> None:
        """Write the current snapshot, drawn ``width`` columns wide, as SVG and/or text
        (rich ``Console(record=True)``)."""
        console = Console(file=io.StringIO(), width=width, record=True, color_system="truecolor",
                          force_terminal=True, legacy_windows=False)
        console.print(render(self._frozen or self._snapshot, width=width))
        if svg is not None:
            console.save_svg(str(svg), title=title, clear=False)
        if text is not None:
            console.save_text(str(text), clear=False)

    @property
    def frames_fed(self) -> int:
        """Messages accepted by :meth:`feed` so far."""
        return self._fed

    # ------------------------------------------------------------ lifecycle
    def __enter__(self) -> LiveDashboard:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def start(self) -> None:
        """Start the live display, the render thread and (on a terminal) the key thread."""
        if self._live is not None:
            return
        self._stop.clear()
        live = Live(render(self._snapshot, width=self.console.width), console=self.console,
                    auto_refresh=False, screen=self._screen, transient=False,
                    redirect_stdout=False, redirect_stderr=False)
        self._live = live
        try:
            live.start(refresh=True)
            if self._keys:
                self._enter_cbreak()
                self._key_thread = threading.Thread(target=self._key_loop,
                                                    name="dashboard-keys", daemon=True)
                self._key_thread.start()
            self._render_thread = threading.Thread(target=self._render_loop,
                                                   name="dashboard-render", daemon=True)
            self._render_thread.start()
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Stop the threads, draw the last frame, restore the terminal (idempotent)."""
        self._stop.set()
        try:
            for thread in (self._render_thread, self._key_thread):
                if thread is not None and thread is not threading.current_thread():
                    thread.join(timeout=2.0)
            self._render_thread = self._key_thread = None
            live = self._live
            if live is not None:
                self._live = None
                with contextlib.suppress(Exception):
                    live.update(self._renderable(), refresh=False)
                live.stop()
                if self._screen and self.keep_last:
                    with contextlib.suppress(Exception):
                        self.console.print(self._renderable())
        finally:
            self._restore_terminal()
        if self._error is not None:
            error, self._error = self._error, None
            logger.error("dashboard render thread failed: %r", error)

    # ------------------------------------------------------------ render thread
    def _renderable(self) -> Any:
        snap = self._frozen if self._frozen is not None else self._snapshot
        return render(snap, width=self.console.width)

    def _drain(self, budget: float) -> None:
        """Decode what the queue holds, for at most ``budget`` s (the rest waits)."""
        q, feed = self._queue, self._state.feed
        deadline = time.monotonic() + budget
        n = 0
        while True:
            try:
                msg, now = q.get_nowait()
            except queue.Empty:
                return
            feed(msg, now)
            n += 1
            if n & 0xFF == 0 and time.monotonic() >= deadline:
                return

    def _render_loop(self) -> None:
        """Sleep until the next refresh, then decode everything queued and draw: about
        ``refresh_hz`` wake-ups per second whatever the frame rate (no per-frame thread
        switches competing with the receiving thread)."""
        _lower_thread_priority(self.render_nice)
        period = 1.0 / self.refresh_hz
        next_t = time.monotonic() + period
        try:
            while not self._stop.wait(max(0.0, next_t - time.monotonic())):
                self._drain(0.8 * period)
                self._refresh()
                next_t = max(next_t + period, time.monotonic() + 0.2 * period)
            self._drain(0.2)
            self._refresh()
        except Exception as exc:  # keep the owner alive; report at stop()
            self._error = exc
            logger.exception("dashboard render thread failed")

    def _refresh(self) -> None:
        if self._reset.is_set():
            self._reset.clear()
            self._state.reset_stats()
            self._dropped = 0
        snap = replace(self._state.snapshot(), backlog=self._queue.qsize(),
                       dropped=self._dropped)
        self._snapshot = snap
        if self._paused:
            if self._frozen is None:
                self._frozen = replace(snap, paused=True)
        else:
            self._frozen = None
        live = self._live
        if live is not None:
            live.update(self._renderable(), refresh=True)

    # ------------------------------------------------------------ keys
    def _enter_cbreak(self) -> None:
        import termios  # noqa: PLC0415  (POSIX only)
        import tty  # noqa: PLC0415

        fd = sys.stdin.fileno()
        self._tty_saved = termios.tcgetattr(fd)
        self._tty_fd = fd
        tty.setcbreak(fd, termios.TCSANOW)

    def _restore_terminal(self) -> None:
        if self._tty_fd is None or self._tty_saved is None:
            return
        import termios  # noqa: PLC0415

        with contextlib.suppress(OSError, termios.error):
            termios.tcsetattr(self._tty_fd, termios.TCSADRAIN, self._tty_saved)
        self._tty_fd = self._tty_saved = None

    def _key_loop(self) -> None:
        fd = self._tty_fd
        if fd is None:
            return
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([fd], [], [], 0.1)
                if not ready:
                    continue
                data = os.read(fd, 32)
            except (OSError, ValueError):
                return
            if not data:
                return
            self.handle_key(data.decode(errors="ignore"))

    def handle_key(self, keys: str) -> None:
        """Act on typed characters (q quit, p pause/resume, r reset)."""
        for ch in keys:
            if ch in KEY_QUIT:
                self.request_quit()
            elif ch in KEY_PAUSE:
                self.toggle_pause()
            elif ch in KEY_RESET:
                self.reset_stats()


def _lower_thread_priority(nice: int) -> None:
    """Raise the calling thread's nice value (Linux: per thread); elsewhere a no-op.

    The display must yield the CPU to the bench's processes when cores are scarce."""
    if nice <= 0 or not sys.platform.startswith("linux"):
        return
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid)
                                                 + nice))
    except (OSError, AttributeError):
        logger.debug("cannot lower the render thread's priority", exc_info=True)


def _stdin_is_tty() -> bool:
    try:
        return sys.stdin is not None and os.isatty(sys.stdin.fileno())
    except (OSError, ValueError, AttributeError):
        return False
