"""Tests on a real SocketCAN interface (default ``vcan0``, override with ``VCAN_CHANNEL``).

Every test in this folder is marked ``vcan`` and is skipped, with the reason, when the interface
is missing (no AF_CAN in the kernel, no such link, link down). On this project's machines and in
CI the kernel has no CAN: ``bash .ci/vm-stage.sh`` (or ``scripts/vcan-vm.sh 'pytest -m vcan'``)
runs them inside a VM on a real vcan0, where none may be skipped. On a machine with vcan:
``sudo scripts/vcan-up.sh && pytest -m vcan``.

Inside the emulated VM everything is ~10x slower: timing checks scale with ``timing_slack``
(10 in the VM, 1 elsewhere, ``HIL_VCAN_SLACK`` overrides); correctness checks never do.

Fixtures meant to be shared (a session-scoped bench run over vcan0 can build on them):
``vcan_channel``, ``in_vm``, ``timing_slack``, ``open_bus``, ``hil_dbc_path``, ``hil_dbc``,
``candump`` (a capture of everything on the channel, decoded later), ``vcan_peer_script``,
``vcan_lockstep_run`` (the one lockstep bench of the session, with a candump capture and a
`hil shadow` beside it: each process start costs tens of seconds in the emulated VM, so the
tests of what crossed the bus, of the twin and of the shadow read the same run).
"""

from __future__ import annotations

import errno
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from types import ModuleType

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
DBC_PATH = REPO / "dbc" / "hil_pmsm.dbc"
PEER_SCRIPT = HERE / "_vcan_peer.py"
SHORT_CONFIG = REPO / "tests" / "data" / "vcan_short_mpc.toml"
"""The vcan tests' lockstep cycle (30 ms, 1200 steps): full FCS-MPC, actuation delay 1."""
HIL = [sys.executable, "-m", "hil.cli.main"]

ARPHRD_CAN = 280
IFF_UP = 0x1


def channel_name() -> str:
    return os.environ.get("VCAN_CHANNEL", "vcan0")


def vcan_unavailable_reason(channel: str) -> str | None:
    """None when ``channel`` is a usable, up SocketCAN interface, else why not."""
    if not sys.platform.startswith("linux"):
        return f"SocketCAN needs Linux (this is {sys.platform}); CI runs these in a VM"
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno in (errno.EAFNOSUPPORT, errno.EPROTONOSUPPORT):
            return (
                f"the kernel has no SocketCAN (AF_CAN: {exc.strerror}); run them in the VM: "
                "bash .ci/vm-stage.sh"
            )
        return f"cannot open a CAN_RAW socket: {exc}"
    try:
        sys_dir = Path("/sys/class/net") / channel
        if not sys_dir.exists():
            return f"no interface {channel} (create it: sudo scripts/vcan-up.sh {channel})"
        if int((sys_dir / "type").read_text().strip()) != ARPHRD_CAN:
            return f"{channel} is not a CAN interface"
        if not int((sys_dir / "flags").read_text().strip(), 16) & IFF_UP:
            return f"{channel} is down (sudo ip link set up {channel})"
        try:
            s.bind((channel,))
        except OSError as exc:
            return f"cannot bind a CAN_RAW socket to {channel}: {exc}"
    finally:
        s.close()
    return None


_REASON: list[str | None] = []


def _reason() -> str | None:
    if not _REASON:
        _REASON.append(vcan_unavailable_reason(channel_name()))
    return _REASON[0]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    mine = [it for it in items if HERE in Path(str(it.path)).resolve().parents]
    if not mine:
        return
    reason = _reason()
    for item in mine:
        if item.get_closest_marker("vcan") is None:
            item.add_marker(pytest.mark.vcan)
        if reason is not None:
            item.add_marker(pytest.mark.skip(reason=f"vcan: {reason}"))


def pytest_report_header(config: pytest.Config) -> str | None:
    if os.environ.get("HIL_IN_VM") == "1" or _in_vm():
        return f"SocketCAN tests: inside the CI VM (qemu TCG), channel {channel_name()}"
    return None


def _in_vm() -> bool:
    if os.environ.get("HIL_IN_VM") == "1":
        return True
    try:
        return "QEMU" in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The SocketCAN interface under test ("vcan0" unless VCAN_CHANNEL says otherwise)."""
    reason = _reason()
    if reason is not None:  # only reached by a test outside this folder using the fixture
        pytest.skip(f"vcan: {reason}")
    return channel_name()


@pytest.fixture(scope="session")
def in_vm() -> bool:
    """True inside the emulated CI VM (scripts/vcan-vm.sh sets HIL_IN_VM=1)."""
    return _in_vm()


@pytest.fixture(scope="session")
def timing_slack(in_vm: bool) -> float:
    """Factor for timing bounds: ~10x slower under qemu software emulation."""
    env = os.environ.get("HIL_VCAN_SLACK")
    if env:
        return float(env)
    return 10.0 if in_vm else 1.0


@pytest.fixture
def open_bus(vcan_channel: str) -> Iterator[Callable[..., Any]]:
    """``open_bus(**kwargs)`` -> a python-can socketcan bus on the channel, shut down after."""
    import can

    buses: list[Any] = []

    def _open(**kwargs: Any) -> Any:
        kwargs.setdefault("channel", vcan_channel)
        bus = can.Bus(interface="socketcan", ignore_config=True, **kwargs)
        buses.append(bus)
        return bus

    yield _open
    for bus in buses:
        bus.shutdown()


@pytest.fixture(scope="session")
def hil_dbc_path() -> Path:
    assert DBC_PATH.is_file(), f"the project's DBC is missing: {DBC_PATH}"
    return DBC_PATH


@pytest.fixture(scope="session")
def hil_dbc(hil_dbc_path: Path) -> Any:
    import cantools

    return cantools.database.load_file(str(hil_dbc_path))


@pytest.fixture(scope="session")
def vcan_peer_script() -> Path:
    return PEER_SCRIPT


@pytest.fixture(scope="session")
def vcan_peer() -> ModuleType:
    """tests/vcan/_vcan_peer.py as a module (protocol constants, the DBC frame generator)."""
    spec = importlib.util.spec_from_file_location("_vcan_peer", PEER_SCRIPT)
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def start_peer(args: list[str], ready_timeout: float) -> subprocess.Popen[str]:
    """Start ``_vcan_peer.py ARGS`` in its own process and wait for its READY line."""
    proc = subprocess.Popen(
        [sys.executable, str(PEER_SCRIPT), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )
    assert proc.stdout is not None
    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(proc.stdout.readline()), daemon=True)  # type: ignore[union-attr]
    t.start()
    t.join(ready_timeout)
    if not got or got[0].strip() != "READY":
        proc.kill()
        out, err = proc.communicate(timeout=30)
        pytest.fail(
            f"peer {args} not ready within {ready_timeout:.0f} s "
            f"(exit {proc.returncode}): {''.join(got)}{out}\n{err}"
        )
    return proc


# ------------------------------------------------------------------------------------ candump
SYNC_ID = 0x1FFFFFF0  # 29-bit: never a frame of the (11-bit) project DBC


class Candump:
    """``candump -L CHANNEL`` (can-utils) in the background, bracketed by marker frames so the
    capture holds exactly what was sent between ``start()`` and ``stop()``.

    After ``stop()``: ``lines`` (candump's own text) and ``frames`` (read back with
    ``can.LogReader``, python-can's reader of that format), markers removed.
    """

    def __init__(self, channel: str, log_path: Path, slack: float) -> None:
        self.channel = channel
        self.log_path = log_path
        self.slack = slack
        self.lines: list[str] = []
        self.frames: list[Any] = []
        self._raw: list[str] = []
        self._proc: subprocess.Popen[str] | None = None
        self._reader: threading.Thread | None = None
        self._cv = threading.Condition()
        self._bus: Any = None
        self._stopped = False

    def _read(self) -> None:
        assert self._proc is not None
        assert self._proc.stdout is not None
        for line in self._proc.stdout:
            with self._cv:
                self._raw.append(line.rstrip("\n"))
                self._cv.notify_all()

    def _marker(self, tag: bytes) -> None:
        import can

        self._bus.send(can.Message(arbitration_id=SYNC_ID, is_extended_id=True, data=tag))

    def _wait_for(self, tag: bytes, timeout: float, resend: Callable[[], None] | None) -> int:
        """Index of the last captured marker line whose data starts with ``tag``."""
        needle = f"{SYNC_ID:08X}#{tag.hex().upper()}"
        deadline = time.monotonic() + timeout
        while True:
            with self._cv:
                hits = [i for i, ln in enumerate(self._raw) if needle in ln]
                if hits:
                    return hits[-1]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"candump did not show {needle}.. within {timeout:.0f} s")
                self._cv.wait(min(left, 0.25))
            if resend is not None:
                resend()

    def start(self) -> Candump:
        import can

        candump = shutil.which("candump")
        assert candump, "candump not found: apt-get install can-utils (vm-stage.sh does)"
        stdbuf = shutil.which("stdbuf")
        cmd = [candump, "-L", self.channel]
        if stdbuf:  # candump's stdout is a pipe here: make it line-buffered
            cmd = [stdbuf, "-oL", *cmd]
        self._proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._bus = can.Bus(
            interface="socketcan",
            channel=self.channel,
            ignore_config=True,
            can_filters=[{"can_id": 0, "can_mask": 0x1FFFFFFF, "extended": True}],
        )
        # Send start markers until candump shows one: it is then bound and reading. Any later
        # markers still queued were sent before the body's frames, so they precede them.
        self._marker(b"START")
        self._wait_for(b"START", 60 * self.slack, lambda: self._marker(b"START"))
        return self

    def stop(self) -> list[Any]:
        """End the capture (idempotent) and return the frames between the markers."""
        import can

        assert self._proc is not None
        if self._stopped:
            return self.frames
        self._stopped = True
        try:
            self._marker(b"STOP")
            end_idx = self._wait_for(b"STOP", 60 * self.slack, None)
        finally:
            if self._proc.poll() is None:
                os.killpg(self._proc.pid, signal.SIGINT)
            try:
                self._proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            if self._reader is not None:
                self._reader.join(10)
            self._bus.shutdown()
        with self._cv:
            raw = list(self._raw)
        self.log_path.write_text("\n".join(raw) + "\n")
        start_tag = f"{SYNC_ID:08X}#{b'START'.hex().upper()}"
        start_idx = max(i for i, ln in enumerate(raw[:end_idx]) if start_tag in ln)
        self.lines = raw[start_idx + 1 : end_idx]
        body = self.log_path.with_suffix(".body.log")
        body.write_text("".join(ln + "\n" for ln in self.lines))
        self.frames = list(can.LogReader(str(body)))
        return self.frames

    def __enter__(self) -> Candump:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self._proc is None or self._stopped:
            return
        if exc[0] is None:
            self.stop()
        else:  # the body failed: just end candump
            self._stopped = True
            if self._proc.poll() is None:
                os.killpg(self._proc.pid, signal.SIGKILL)
            self._proc.wait()
            self._bus.shutdown()


@pytest.fixture
def candump(vcan_channel: str, tmp_path: Path, timing_slack: float) -> Callable[[str], Candump]:
    """``with candump("name") as cap: ...`` captures the channel into tmp_path/name.log."""

    def _make(name: str = "candump") -> Candump:
        return Candump(vcan_channel, tmp_path / f"{name}.log", timing_slack)

    return _make


# ------------------------------------------------------------------ the session's lockstep run
@dataclass(frozen=True)
class VcanLockstepRun:
    """What the session's lockstep bench on the channel left, and what listened beside it."""

    out: Path
    """The bench's ``--out`` folder (its ``--log`` is ``out / "bus.log"``, candump -L format)."""
    returncode: int
    stderr: str
    frames: list[Any]
    """``candump -L`` of the channel from before the bench started to after it ended."""
    shadow_out: Path
    """`hil shadow`'s ``--out`` folder."""
    shadow_returncode: int
    shadow_stdout: str
    shadow_stderr: str


@pytest.fixture(scope="session")
def vcan_lockstep_run(vcan_channel: str, timing_slack: float,
                      tmp_path_factory: pytest.TempPathFactory) -> VcanLockstepRun:
    """One lockstep ``hil bench`` of :data:`SHORT_CONFIG` on the channel, with ``--log``, a
    candump capture started before it, and a passive `hil shadow` of the same config
    listening before its first measurement (it never sends: the capture holds the bench's
    frames alone)."""
    base = tmp_path_factory.mktemp("vcan-lockstep")
    out = base / "bench"
    # a passive listener cannot learn a per-run E2E key: the run's key is fixed and given
    key = ["--e2e-key", "4660"]
    shadow_out = base / "shadow"
    # the bench's two nodes start before the first measurement (~1 min each inside the
    # emulated VM): the shadow waits, and idles, timing_slack x its defaults
    shadow = subprocess.Popen(
        [*HIL, "shadow", str(SHORT_CONFIG), "-i", "socketcan", "-c", vcan_channel,
         "--out", str(shadow_out), "--peer-timeout", repr(60.0 * timing_slack),
         "--idle-timeout", repr(5.0 * timing_slack), *key],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with Candump(vcan_channel, base / "candump.log", timing_slack) as cap:
            assert shadow.stderr is not None
            line = shadow.stderr.readline()  # printed once its socket is bound
            assert "listening on socketcan" in line, line + shadow.stderr.read()
            bench = subprocess.run(
                [*HIL, "bench", str(SHORT_CONFIG), "--mode", "lockstep", "--out", str(out),
                 "-i", "socketcan", "-c", vcan_channel, "--no-progress", "--no-plots",
                 "--log", str(out / "bus.log"), *key],
                capture_output=True, text=True, timeout=120 * timing_slack, check=False)
            frames = cap.stop()
        shadow_stdout, shadow_stderr = shadow.communicate(timeout=60 * timing_slack)
    finally:
        if shadow.poll() is None:
            shadow.kill()
            shadow.wait()
    return VcanLockstepRun(out, bench.returncode, bench.stderr, frames, shadow_out,
                           shadow.returncode, shadow_stdout, shadow_stderr)
