"""The firmware model run beside another firmware's decisions (what replay and shadow share).

A :class:`ConformanceModel` gets the frames a firmware node gets (through the same
:class:`~hil.link.receiver.FrameReceiver`, so E2E and sequence checks drop what the node
would drop), steps the firmware model on every ``Measurement`` exactly as
:class:`~hil.runtime.firmware_node.FirmwareNode` does, and compares each recorded or live
command frame (matched by its echoed measurement counter) with the model's own decision.

Matching: a command answers the *latest* measurement the model stepped on. A command
whose echo is not that counter is ``unmatched`` (late, forged or from an unseen
measurement); a measurement that gets no command before the next one is ``missing``.

Examples
--------
>>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
>>> from firmware_model.ramp import paper_moves
>>> from firmware_model.weights import WeightReading, paper_weights
>>> from hil.link.codec import Codec
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> cfg = FirmwareConfig(kind=ControllerKind.MPC_POSITION, motor=m, moves=paper_moves(),
...                      weights=paper_weights(WeightReading.ELECTRICAL, 5))
>>> codec = Codec()
>>> model = ConformanceModel(cfg, codec)
>>> model.handle(*codec.encode_measurement(Measurement(0, 0, 0, 0)), 0.0) is None
True
>>> own = model.pending_command
>>> result = model.handle(*codec.encode_command(own), 0.001)
>>> result.equal, result.step, result.counter
(True, 0, 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from firmware_model.config import ControllerKind
from firmware_model.decision import apply_vector, candidate_costs
from firmware_model.firmware import MpcFirmware, build_firmware
from firmware_model.signals import GateCommand, Measurement, PwmCommand
from hil.link.frames import BenchCommand, BenchControl
from hil.link.receiver import FrameReceiver

if TYPE_CHECKING:
    from firmware_model.config import FirmwareConfig
    from firmware_model.signals import Command
    from hil.link.codec import Codec


def command_value(cmd: Command) -> int | tuple[int, int, int]:
    """What a command decides: the vector (0..7) or the three duty codes."""
    if isinstance(cmd, GateCommand):
        return cmd.vector
    return (cmd.duty_a_code, cmd.duty_b_code, cmd.duty_c_code)


@dataclass(frozen=True, slots=True, kw_only=True)
class Comparison:
    """One command frame of the other firmware against the model's decision.

    ``expected`` is what the frame carried (the recording / the firmware under test),
    ``got`` what the model decided; costs are the model's cost (17) of each (None for
    FOC, ``inf`` -> JSON null for a candidate beyond ``i_max``). ``t_s`` is simulated
    time ``step * T_s``; ``timestamp`` the frame's bus/recording time (s).
    """

    step: int
    t_s: float
    counter: int
    timestamp: float
    frame_index: int
    expected: int | tuple[int, int, int]
    got: int | tuple[int, int, int]
    cost_expected: float | None
    cost_got: float | None

    @property
    def equal(self) -> bool:
        """The model decided exactly what the frame carried."""
        return self.expected == self.got

    def near_tie(self, tie_threshold: float) -> bool:
        """A disagreement whose two costs lie within ``tie_threshold`` (relative).

        ``|J_expected - J_got| <= tie_threshold * max(|J_expected|, |J_got|)``, both costs
        finite. 000 against 111 (equal costs) is always a near-tie.
        """
        a, b = self.cost_expected, self.cost_got
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            return False
        return abs(a - b) <= tie_threshold * max(abs(a), abs(b))

    def to_json(self) -> dict[str, Any]:
        """The JSON object of ``first_divergence`` (units in the keys)."""
        def value(v: int | tuple[int, int, int]) -> int | list[int]:
            return v if isinstance(v, int) else list(v)

        return {
            "step": self.step, "t_s": self.t_s, "counter": self.counter,
            "timestamp_s": self.timestamp, "frame_index": self.frame_index,
            "expected": value(self.expected), "got": value(self.got),
            "cost_expected": self.cost_expected, "cost_got": self.cost_got,
        }

    def describe(self, expected_by: str = "recorded") -> str:
        """One line for the terminal (``expected_by`` names who sent the frame)."""
        what = "vector" if isinstance(self.expected, int) else "duty codes"
        text = (f"step {self.step} (t = {self.t_s:.6f} s, counter {self.counter}, frame "
                f"{self.frame_index} at {self.timestamp:.6f} s): {expected_by} {what} "
                f"{self.expected}, model {what} {self.got}")
        if self.cost_expected is not None and self.cost_got is not None:
            text += (f" (model cost of {self.expected}: {self.cost_expected:.6g}, "
                     f"of {self.got}: {self.cost_got:.6g})")
        return text


class ConformanceModel:
    """The firmware model fed another firmware's bus traffic.

    Parameters
    ----------
    firmware : FirmwareConfig
        The model's config (the one the other firmware is meant to implement).
    codec : Codec
        Codec of the axis' node id.
    follow_applied : bool
        Feed the model's observer the vector the other firmware applied (shadow); False
        keeps the model on its own decisions (replay, which stops at the first one).
    """

    def __init__(self, firmware: FirmwareConfig, codec: Codec, *,
                 follow_applied: bool = False) -> None:
        self.firmware = build_firmware(firmware)
        self.is_mpc = firmware.kind is not ControllerKind.FOC
        self.control_period = firmware.control_period
        self.receiver = FrameReceiver(codec)
        self.follow_applied = follow_applied
        self.steps = 0
        self.frames = 0
        self.missing = 0
        self.unmatched = 0
        self.stopped_by = ""
        self.pending_command: Command | None = None
        self._pending_ts = 0.0

    def handle(self, frame_id: int, data: bytes | bytearray,
               timestamp: float) -> Comparison | None:
        """Take one frame; a :class:`Comparison` when it was a command frame answering the
        model's latest measurement, else None."""
        index = self.frames
        self.frames += 1
        frame = self.receiver.handle(frame_id, data, timestamp)
        if frame is None:
            return None
        payload = frame.payload
        if isinstance(payload, Measurement):
            if self.pending_command is not None:
                self.missing += 1
            self.pending_command = self.firmware.step(payload)
            self._pending_ts = timestamp
            self.steps += 1
            return None
        if isinstance(payload, GateCommand | PwmCommand):
            return self._compare(payload, timestamp, index)
        if isinstance(payload, BenchControl) and payload.command in (
                BenchCommand.STOP, BenchCommand.EMERGENCY_STOP):
            self.stopped_by = payload.command.name
        return None

    def _compare(self, cmd: Command, timestamp: float, index: int) -> Comparison | None:
        own = self.pending_command
        if own is None or own.counter != cmd.counter or type(own) is not type(cmd):
            self.unmatched += 1
            return None
        self.pending_command = None
        expected, got = command_value(cmd), command_value(own)
        cost_expected = cost_got = None
        fw = self.firmware
        if isinstance(fw, MpcFirmware) and isinstance(expected, int) and isinstance(got, int):
            if expected == got:
                cost_expected = cost_got = fw.log.cost
            else:
                costs = candidate_costs(fw)
                cost_expected, cost_got = costs[expected], costs[got]
                if self.follow_applied:
                    apply_vector(fw, expected)
        step = self.steps - 1
        return Comparison(step=step, t_s=step * self.control_period, counter=cmd.counter,
                          timestamp=timestamp, frame_index=index, expected=expected, got=got,
                          cost_expected=cost_expected, cost_got=cost_got)
