"""The embedded hub: a python-can-remote server in a subprocess, on 127.0.0.1.

Used where the kernel has no SocketCAN (docs/design/spec.md §4): every bench process connects with
``can.Bus(interface="remote", channel=hub.channel)``; the hub relays each client's frames
to all other clients (never back to the sender), in order. The server runs
:mod:`hil.link.hub_server` (python-can-remote's ``RemoteServer`` on a ``virtual`` channel,
logging at WARNING, into a log file).
"""

from __future__ import annotations

import contextlib
import logging
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING

from hil.errors import TransportError
from hil.link.hub_server import READY_TOKEN

if TYPE_CHECKING:
    from types import TracebackType

logger = logging.getLogger(__name__)

HOST = "127.0.0.1"


class EmbeddedHub:
    """Run a python-can-remote hub for the lifetime of a ``with`` block.

    Parameters
    ----------
    port : int, optional
        TCP port; default: a free one chosen by the kernel (no collision race). A given
        port that is busy raises :class:`TransportError`.
    host : str
        Listen address; keep the default 127.0.0.1 (the server's own default is 0.0.0.0).
    virtual_channel : str
        Name of the server-side ``virtual`` channel.
    startup_timeout : float
        Seconds to wait for the server to listen and accept a connection.
    attempts : int
        Start attempts when no port is given.
    log_level : str
        Server log level (python-can-remote logs at DEBUG by default).

    Raises
    ------
    TransportError
        The server did not come up.

    Examples
    --------
    >>> import can
    >>> with EmbeddedHub() as hub:
    ...     a = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
    ...     b = can.Bus(interface="remote", channel=hub.channel, ignore_config=True)
    ...     a.send(can.Message(arbitration_id=0x21, data=b"hi", is_extended_id=False))
    ...     print(b.recv(5.0).data)
    ...     a.shutdown(); b.shutdown()
    bytearray(b'hi')
    """

    def __init__(
        self,
        port: int | None = None,
        *,
        host: str = HOST,
        virtual_channel: str = "hil",
        startup_timeout: float = 15.0,
        attempts: int = 3,
        log_level: str = "WARNING",
    ) -> None:
        self.requested_port = port
        self.host = host
        self.virtual_channel = virtual_channel
        self.startup_timeout = startup_timeout
        self.attempts = max(1, attempts if port is None else 1)
        self.log_level = log_level
        self._proc: subprocess.Popen[bytes] | None = None
        self._port: int | None = None
        self._log: IO[bytes] | None = None

    # ---------------------------------------------------------------- properties
    @property
    def port(self) -> int:
        """The TCP port the hub listens on (after :meth:`start`)."""
        if self._port is None:
            raise TransportError("embedded hub is not running")
        return self._port

    @property
    def channel(self) -> str:
        """Channel for ``interface="remote"`` clients: ``ws://127.0.0.1:PORT/``."""
        return f"ws://{self.host}:{self.port}/"

    @property
    def running(self) -> bool:
        """True while the server process is alive."""
        return self._proc is not None and self._proc.poll() is None

    def log_text(self) -> str:
        """What the server wrote to its log so far."""
        if self._log is None:
            return ""
        self._log.flush()
        return Path(self._log.name).read_text(errors="replace")

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> EmbeddedHub:
        """Start the server and wait until it accepts connections.

        Raises
        ------
        TransportError
            After all attempts failed; the message carries the server's last log lines.
        """
        if self.running:
            return self
        last_error = ""
        for attempt in range(1, self.attempts + 1):
            try:
                self._start_once()
            except TransportError as exc:
                last_error = str(exc)
                logger.debug("hub start attempt %d failed: %s", attempt, exc)
                self._terminate()
                continue
            logger.info("embedded hub listening on %s (pid %d)", self.channel, self.pid)
            return self
        raise TransportError(f"cannot start the embedded CAN hub: {last_error}")

    @property
    def pid(self) -> int:
        """Process id of the server."""
        if self._proc is None:
            raise TransportError("embedded hub is not running")
        return self._proc.pid

    def _start_once(self) -> None:
        if self._log is None:
            self._log = tempfile.NamedTemporaryFile(prefix="hil-hub-", suffix=".log", delete=False)
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        cmd = [
            sys.executable,
            "-m",
            "hil.link.hub_server",
            "--host",
            self.host,
            "--port",
            str(self.requested_port or 0),
            "--channel",
            self.virtual_channel,
            "--log-level",
            self.log_level,
            "--watch-stdin",
        ]
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            env=env,
            start_new_session=True,  # Ctrl-C in a terminal reaches us, not the hub
        )
        deadline = time.monotonic() + self.startup_timeout
        self._port = self._read_ready(deadline)
        self._wait_accepting(deadline)

    def _read_ready(self, deadline: float) -> int:
        proc = self._proc
        assert proc is not None
        assert proc.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(proc.stdout, selectors.EVENT_READ)
            while True:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TransportError(f"hub did not start in {self.startup_timeout} s")
                if not sel.select(timeout=min(remaining, 0.2)):
                    if proc.poll() is not None:
                        raise TransportError(self._died_message())
                    continue
                line = proc.stdout.readline().decode(errors="replace").strip()
                if not line:
                    proc.wait(timeout=5)
                    raise TransportError(self._died_message())
                if line.startswith(READY_TOKEN):
                    return int(line.split()[1])

    def _wait_accepting(self, deadline: float) -> None:
        while True:
            try:
                with socket.create_connection((self.host, self.port), timeout=1.0):
                    return
            except OSError as exc:
                if not self.running:
                    raise TransportError(self._died_message()) from exc
                if time.monotonic() > deadline:
                    raise TransportError(f"hub at {self.channel} does not accept: {exc}") from exc
                time.sleep(0.02)

    def _died_message(self) -> str:
        code = self._proc.returncode if self._proc is not None else None
        tail = " | ".join(self.log_text().strip().splitlines()[-3:])
        return f"hub process exited with code {code}: {tail or 'no output'}"

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the server (SIGTERM, then SIGKILL after ``timeout``) and remove its log."""
        self._terminate(timeout)
        self._port = None
        if self._log is not None:
            self._log.close()
            with contextlib.suppress(OSError):
                Path(self._log.name).unlink()
            self._log = None

    def _terminate(self, timeout: float = 5.0) -> None:
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=timeout)
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        self._proc = None

    def __enter__(self) -> EmbeddedHub:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def __repr__(self) -> str:
        where = self.channel if self._port is not None else "not running"
        return f"EmbeddedHub({where})"
