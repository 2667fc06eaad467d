"""End to end on a pseudo-terminal: the dashboard draws live values, q and Ctrl-C stop it
cleanly and the terminal modes are restored (``hil bench --dashboard`` and
``hil dashboard`` next to a bench on the embedded hub)."""

from __future__ import annotations

import fcntl
import os
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "bench_configs" / "paper_mpc_position_designed.toml"
HIL = [sys.executable, "-m", "hil.cli.main"]
LIVE_RATE = re.compile(rb"meas \d")


class Terminal:
    """A child process on its own pty (controlling terminal, 100 x 30)."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        self.master, slave = os.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 30, 100, 0, 0))
        self.saved = termios.tcgetattr(slave)
        env = dict(os.environ, TERM="xterm-256color")
        self.proc = subprocess.Popen(
            args, stdin=slave, stdout=slave, stderr=slave, cwd=cwd, env=env,
            start_new_session=True, close_fds=True,
            preexec_fn=lambda: fcntl.ioctl(0, termios.TIOCSCTTY, 0))  # noqa: PLW1509
        self.slave = slave
        self.output = bytearray()

    def read_until(self, pattern: re.Pattern[bytes], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump(0.1)
            if pattern.search(bytes(self.output[-20000:])):
                return True
            if self.proc.poll() is not None:
                self.pump(0.1)
                return bool(pattern.search(bytes(self.output)))
        return False

    def pump(self, timeout: float) -> None:
        ready, _, _ = select.select([self.master], [], [], timeout)
        if ready:
            try:
                self.output += os.read(self.master, 65536)
            except OSError:
                pass

    def wait(self, timeout: float) -> int:
        deadline = time.monotonic() + timeout
        while self.proc.poll() is None and time.monotonic() < deadline:
            self.pump(0.1)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"did not exit:\n{self.tail()}")
        return self.proc.returncode

    def modes_restored(self) -> bool:
        now = termios.tcgetattr(self.slave)
        return (now[3] & (termios.ICANON | termios.ECHO)) == (
            self.saved[3] & (termios.ICANON | termios.ECHO))

    def tail(self) -> str:
        return bytes(self.output[-3000:]).decode(errors="replace")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        os.close(self.master)
        os.close(self.slave)


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("stop", ["q", "ctrl-c"])
def test_bench_dashboard_quits_cleanly(stop: str, tmp_path: Path) -> None:
    term = Terminal([*HIL, "bench", str(CONFIG), "--out", str(tmp_path / "run"),
                     "--dashboard"], cwd=REPO)
    try:
        assert term.read_until(LIVE_RATE, 180), term.tail()
        assert b"HIL dashboard" in term.output
        assert not term.modes_restored()  # cbreak while the dashboard reads keys
        if stop == "q":
            os.write(term.master, b"q")
        else:
            os.write(term.master, b"\x03")  # the tty sends SIGINT to the foreground group
        code = term.wait(60)
        assert code in (0, 130), term.tail()
        assert (tmp_path / "run" / "metrics.json").exists()
        assert term.modes_restored()
    finally:
        term.close()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_dashboard_next_to_a_bench_on_the_hub_moves_and_quits(tmp_path: Path) -> None:
    from hil.link.hub import EmbeddedHub

    with EmbeddedHub() as hub:
        term = Terminal([*HIL, "dashboard", str(CONFIG), "-i", "remote", "-c", hub.channel],
                        cwd=REPO)
        bench = None
        try:
            assert term.read_until(re.compile(rb"no heartbeat yet"), 60), term.tail()
            bench = subprocess.Popen(
                [*HIL, "bench", str(CONFIG), "--out", str(tmp_path / "run"), "--no-progress",
                 "--no-plots", "-i", "remote", "-c", hub.channel],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            assert term.read_until(LIVE_RATE, 180), term.tail()
            assert not term.modes_restored()
            seen = re.compile(rb"\xce\xb8 +(-?\d+\.\d{4}) rad")  # "θ 12.3456 rad"
            term.output.clear()
            assert term.read_until(seen, 10), term.tail()
            first = seen.findall(bytes(term.output))[-1]
            # the position moves on the display: a later frame shows another value (polled,
            # not one sample a second later: the rotor stands still for the cycle's first
            # 5 ms, which a slow machine may still be running then)
            moved = re.compile(rb"\xce\xb8 +(?!" + re.escape(first) + rb" rad)-?\d+\.\d{4} rad")
            term.output.clear()
            assert term.read_until(moved, 60), (first, term.tail())
            os.write(term.master, b"q")
            assert term.wait(30) == 0, term.tail()
            assert term.modes_restored()
            # the dashboard only listened: its quitting left the bench running (or done, on
            # a fast machine); the rest of the paper cycle shows nothing more here, so the
            # bench is stopped as Ctrl-C would (exit 130 with its outputs) instead of waited
            # for (~20 s under load)
            if bench.poll() is None:
                os.killpg(bench.pid, signal.SIGINT)  # as a terminal's Ctrl-C: its group
            assert bench.wait(120) in (0, 130)
        finally:
            term.close()
            if bench is not None and bench.poll() is None:
                bench.kill()
                bench.wait(120)
