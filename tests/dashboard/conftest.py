"""Dashboard tests: real frames from the real Codec, a manual clock, capture consoles."""

from __future__ import annotations

from io import StringIO
from typing import TYPE_CHECKING

import can
import can.interfaces.virtual
import pytest
from rich.console import Console

from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.dashboard.state import DashboardState
from hil.link.codec import Codec
from hil.link.frames import (
    BenchCommand,
    BenchControl,
    Fault,
    FirmwareTelemetry,
    Heartbeat,
    NodeRole,
    NodeState,
    PlantTruth,
)

if TYPE_CHECKING:
    from collections.abc import Iterator


class ManualClock:
    """The dashboard clock under test control (s)."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


class Source:
    """Encodes frames with the real codec and feeds them as python-can messages.

    ``ts`` is the bus receive timestamp put on the message; ``now`` (the dashboard clock)
    is the clock's current time.
    """

    def __init__(self, codec: Codec, state: DashboardState, clock: ManualClock) -> None:
        self.codec = codec
        self.state = state
        self.clock = clock
        self.gate_counter = 0

    def message(self, frame: tuple[int, bytes], ts: float) -> can.Message:
        return can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False,
                           timestamp=ts)

    def feed(self, frame: tuple[int, bytes], ts: float | None = None) -> None:
        self.state.feed(self.message(frame, self.clock.t if ts is None else ts))

    def measurement(self, counter: int, i_a_code: int = 0, i_b_code: int = 0,
                    encoder: int = 0, ts: float | None = None) -> None:
        self.feed(self.codec.encode_measurement(
            Measurement(counter & 0xFF, i_a_code, i_b_code, encoder)), ts)

    def gate(self, echo: int, vector: int, ts: float | None = None) -> None:
        self.feed(self.codec.encode_command(GateCommand(echo & 0xFF, vector)), ts)

    def pwm(self, echo: int, duties: tuple[int, int, int], ts: float | None = None) -> None:
        self.feed(self.codec.encode_command(PwmCommand(echo & 0xFF, *duties)), ts)

    def truth(self, counter: int, *, theta: float, omega: float, t_load: float, i_d: float,
              i_q: float, vector: int | None = 3) -> None:
        for frame in self.codec.encode_truth(PlantTruth(
                theta=theta, omega=omega, t_load=t_load, i_d=i_d, i_q=i_q,
                meas_counter=counter & 0xFF, vector=vector)):
            self.feed(frame)

    def telemetry(self, counter: int, *, theta_ref: float, omega_ref: float,
                  t_load_hat: float, compute_us: float = 17.5, theta_hat: float | None = None,
                  omega_hat: float | None = None, cost: float = 0.25) -> None:
        for frame in self.codec.encode_telemetry(FirmwareTelemetry(
                theta_ref=theta_ref, theta_hat=theta_ref if theta_hat is None else theta_hat,
                omega_ref=omega_ref, omega_hat=omega_ref if omega_hat is None else omega_hat,
                t_load_hat=t_load_hat, compute_us=compute_us, meas_counter=counter & 0xFF,
                vector=3, cost=cost)):
            self.feed(frame)

    def heartbeat(self, role: NodeRole, state: NodeState, counter: int, *,
                  faults: Fault = Fault.NONE, dbc_hash: int | None = None,
                  uptime: float = 1.0) -> None:
        self.feed(self.codec.encode_heartbeat(Heartbeat(
            role=role, state=state, faults=faults, counter=counter & 0xFF, uptime=uptime,
            dbc_hash=self.codec.layout_hash & 0xFFFF if dbc_hash is None else dbc_hash)))

    def control(self, command: BenchCommand) -> None:
        self.feed(self.codec.encode_control(BenchControl(command=command)))

    def run(self, steps: int, *, dt: float = 1e-3, latency: float = 300e-6,
            truth_every: int = 10, start: int = 0, faults: Fault = Fault.NONE) -> None:
        """A plausible running bench: measurement + gate command per step, truth and
        telemetry groups every ``truth_every`` steps, heartbeats every 100 steps."""
        vectors = (0, 4, 6, 7, 3, 1, 5, 2)
        for k in range(start, start + steps):
            ts = self.clock.t
            self.measurement(k, i_a_code=64 + k % 3, i_b_code=-32, encoder=(k * 7) % 65536,
                             ts=ts)
            self.gate(k, vectors[k % 8], ts=ts + latency)
            if k % truth_every == 0:
                theta = 0.01 * k
                self.truth(k, theta=theta, omega=150.0, t_load=0.4, i_d=0.25, i_q=12.5)
                self.telemetry(k, theta_ref=theta + 5e-4, omega_ref=150.5, t_load_hat=0.375)
            if k % 100 == 0:
                self.heartbeat(NodeRole.PLANT, NodeState.RUNNING, k // 100, uptime=ts - 99.0)
                self.heartbeat(NodeRole.FIRMWARE, NodeState.RUNNING, k // 100,
                               uptime=ts - 99.0, faults=faults)
            self.clock.advance(dt)


@pytest.fixture
def codec() -> Codec:
    return Codec(node_id=1)


@pytest.fixture
def clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def state(codec: Codec, clock: ManualClock) -> DashboardState:
    return DashboardState(codec, clock=clock, stale_after=1.0, control_period=25e-6,
                          title="paper_mpc_position_designed")


@pytest.fixture
def source(codec: Codec, state: DashboardState, clock: ManualClock) -> Source:
    return Source(codec, state, clock)


def capture(renderable: object, width: int = 100) -> str:
    """Print on a capture console (fixed width, no colour) and return the text."""
    console = Console(file=StringIO(), width=width, color_system=None, legacy_windows=False)
    console.print(renderable)
    out = console.file.getvalue()
    assert isinstance(out, str)
    return out


@pytest.fixture(autouse=True)
def _no_leaked_virtual_channels() -> Iterator[None]:
    """Every virtual bus a test opens is shut down by the end of the test (python-can)."""
    before = set(can.interfaces.virtual.channels)
    yield
    leaked = set(can.interfaces.virtual.channels) - before
    assert not leaked, f"virtual channels left open: {leaked}"
