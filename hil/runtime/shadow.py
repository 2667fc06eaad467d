"""Shadow conformance: the firmware model beside a firmware under test, judging each decision.

The shadow is passive (it never sends): it takes the measurements and commands off the
bus (or out of a recording), lets the firmware model decide on every measurement and
compares with the vector the firmware under test sent. Its observer is then fed the
vector that firmware applied (:func:`firmware_model.decision.apply_vector`), so one
disagreement does not cascade. A disagreement whose two costs (the model's cost (17) of
either vector) lie within ``tie_threshold`` of each other, relatively, is a near-tie.

``agreement = (compared - mismatches) / compared``: equal decisions and near-ties agree.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from firmware_model.config import ControllerKind
from hil.errors import ConfigError, TransportError
from hil.runtime.conformance import ConformanceModel

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable

    import can

    from hil.config import BenchConfig
    from hil.link.codec import Codec
    from hil.runtime.conformance import Comparison

logger = logging.getLogger(__name__)

DEFAULT_TIE_THRESHOLD = 1e-6
"""Relative cost difference below which two different vectors are a near-tie: a firmware
computing cost (17) in float32 (2^-23 = 1.2e-7 per rounding, a dozen operations) can
flip a decision within ~1e-6 of a tie; the model computes in float64."""
RUNS_LISTED = 100
"""How many runs of disagreement shadow.json lists (all are counted)."""


@dataclass(slots=True)
class ShadowTally:
    """Running count of the comparisons (see :meth:`summary` for the JSON)."""

    tie_threshold: float = DEFAULT_TIE_THRESHOLD
    compared: int = 0
    equal: int = 0
    near_ties: int = 0
    mismatches: int = 0
    first_divergence: Comparison | None = None
    runs: list[tuple[int, float, int]] = field(default_factory=list)
    run_count: int = 0
    longest_run: int = 0
    _run: list[Any] | None = None  # [start step, start t_s, length, last step]

    def add(self, c: Comparison) -> None:
        """Count one comparison."""
        self.compared += 1
        if c.equal:
            self.equal += 1
        elif c.near_tie(self.tie_threshold):
            self.near_ties += 1
        else:
            self.mismatches += 1
            if self.first_divergence is None:
                self.first_divergence = c
            run = self._run
            if run is not None and run[3] == c.step - 1:
                run[2] += 1
                run[3] = c.step
            else:
                self._close_run()
                self._run = [c.step, c.t_s, 1, c.step]
            return
        self._close_run()

    def _close_run(self) -> None:
        run = self._run
        if run is None:
            return
        self._run = None
        self.run_count += 1
        self.longest_run = max(self.longest_run, run[2])
        if len(self.runs) < RUNS_LISTED:
            self.runs.append((run[0], run[1], run[2]))

    @property
    def agreement(self) -> float:
        """Share of compared frames that agree (equal or near-tie); 0 when none compared."""
        if self.compared == 0:
            return 0.0
        return (self.compared - self.mismatches) / self.compared

    def summary(self) -> dict[str, Any]:
        """The comparison part of shadow.json."""
        self._close_run()
        return {
            "agreement": self.agreement,
            "frames_compared": self.compared,
            "equal": self.equal,
            "near_ties": self.near_ties,
            "mismatches": self.mismatches,
            "tie_threshold": self.tie_threshold,
            "disagreement_runs": {
                "count": self.run_count,
                "longest": self.longest_run,
                "listed": [{"start_step": s, "start_t_s": t, "length": n}
                           for s, t, n in self.runs],
            },
            "first_divergence": (None if self.first_divergence is None
                                 else self.first_divergence.to_json()),
        }


def check_shadow_config(config: BenchConfig) -> None:
    """Shadowing compares switching-state decisions: FCS-MPC configs only."""
    if config.firmware.kind is ControllerKind.FOC:
        raise ConfigError(
            f"{config.path or config.name}: hil shadow judges FCS-MPC decisions (a switching "
            "state per measurement, with a cost for each candidate); a FOC config has none "
            "(use hil replay for an exact duty-code check)")


class Shadow:
    """The firmware model of ``config`` judging another firmware's commands.

    Feed frames with :meth:`handle` (bus or recording alike); :attr:`tally` counts.
    """

    def __init__(self, config: BenchConfig, codec: Codec, *,
                 tie_threshold: float = DEFAULT_TIE_THRESHOLD) -> None:
        check_shadow_config(config)
        self.config = config
        self.model = ConformanceModel(config.firmware, codec, follow_applied=True)
        self.tally = ShadowTally(tie_threshold=tie_threshold)

    def handle(self, msg: can.Message) -> None:
        """Take one python-can message."""
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            self.model.frames += 1
            return
        result = self.model.handle(msg.arbitration_id, msg.data, msg.timestamp)
        if result is not None:
            self.tally.add(result)

    def summary(self, *, ended_by: str, min_agreement: float,
                source: dict[str, Any]) -> dict[str, Any]:
        """Everything shadow.json holds."""
        data = self.tally.summary()
        model = self.model
        data.update({
            "passed": self.tally.compared > 0 and data["agreement"] >= min_agreement,
            "min_agreement": min_agreement,
            "controller": self.config.firmware.kind.value,
            "config": str(self.config.path or self.config.name),
            "measurements": model.steps,
            "commands_missing": model.missing,
            "commands_unmatched": model.unmatched,
            "ended_by": ended_by,
            "source": source,
        })
        return data


def shadow_recording(shadow: Shadow, frames: Iterable[can.Message]) -> str:
    """Judge a recording; returns how it ended (``"stop"`` or ``"end_of_recording"``)."""
    for msg in frames:
        shadow.handle(msg)
        if shadow.model.stopped_by:
            return "stop"
    return "end_of_recording"


def shadow_bus(
    shadow: Shadow,
    bus: can.BusABC,
    *,
    peer_timeout: float = 60.0,
    idle_timeout: float = 5.0,
    clock: Callable[[], float] = time.monotonic,
) -> str:
    """Judge live traffic until BenchControl STOP (``"stop"``) or, once measurements came,
    ``idle_timeout`` s without one (``"idle"``). Never sends.

    Raises
    ------
    TransportError
        No measurement within ``peer_timeout`` s.
    """
    start = last = clock()
    seen = 0
    model = shadow.model
    while True:
        msg = bus.recv(0.05)
        now = clock()
        if msg is not None:
            shadow.handle(msg)
            if model.stopped_by:
                return "stop"
            if model.steps != seen:
                seen = model.steps
                last = now
        if seen and now - last > idle_timeout:
            return "idle"
        if not seen and now - start > peer_timeout:
            raise TransportError(
                f"no measurement within {peer_timeout:.0f} s on {bus.channel_info}: is the "
                "firmware under test and its plant running on this bus?")
