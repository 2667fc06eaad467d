"""Modes of operation (0x6060): what the targets mean and when the target is reached.

:class:`Motion` turns the CiA 402 objects (in user units, through the factor group) into
moves of the :class:`~hil.canopen.axis.Axis` (SI units, encoder frame) and computes the
mode-specific statusword bits. It holds no bus: the device calls it with the object values.

* profile position (1): bit 4 "new set-point" (rising edge) takes 0x607A with 0x6081 and
  0x6083 (the profile's deceleration is 0x6083 too: the bench's trapezoid is symmetric);
  bit 5 "change set immediately" (0: the new set-point waits until the move in progress
  has reached its target), bit 6 "relative" (to the last target), bit 8 "halt" (0x6084).
  Status: bit 10 target reached (demand at the target and ``|0x6064 - target| <= 0x6067`` for
  0x6068 ms), bit 12 set-point acknowledge, bit 13 following error.
* profile velocity (3): 0x60FF ramped with 0x6083 (halt: 0x6084). Bit 10 target reached
  (``|0x606C - 0x60FF| <= 0x606D`` for 0x606E ms), bit 12 speed = 0.
* homing (6): 35/37 (here is home), 34/33 (the next index pulse, encoder count 0 of a
  revolution, in the positive / negative direction at 0x6099:2 with 0x609A). The home
  position becomes 0x607C. Bit 12 homing attained, bit 10 target reached.
* cyclic synchronous position / velocity (8, 9): the target taken at each SYNC, the position
  demand interpolated linearly over 0x60C2 (velocity: held until the next SYNC). Bit 12
  "target followed", bit 13 following error (csp).
* cyclic synchronous torque (10): 0x6071 in ‰ of 0x6076, taken at each SYNC and
  interpolated linearly over 0x60C2 from the previous target. The bench's controllers
  follow a position/speed reference, not a torque one, so the torque is applied through the
  drive's model of the mechanics: over each period the speed demand ramps with
  ``(mean torque - b_visc * omega) / j_rotor`` (the firmware's motor parameters), which the
  controller follows with that torque plus whatever the load takes. At no load the motor
  gives the target torque (0x6077 follows 0x6071); under a load the speed follows the
  target torque alone, as a drive with a load feed-forward would. Bit 12 "target followed".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hil.canopen import cia402 as sm
from hil.canopen.objects import CSP, CST, CSV, CYCLIC, HM, PP, PV

if TYPE_CHECKING:
    from hil.canopen.axis import Axis


@dataclass(frozen=True, slots=True)
class Factors:
    """The factor group: user position units per encoder increment (velocity: per s)."""

    user_per_increment: float = 1.0

    @classmethod
    def of(cls, feed: int, feed_shaft: int, gear_motor: int,  # noqa: PLR0917
           gear_shaft: int, increments: int, motor_revs: int) -> Factors:
        """From 0x6092 (feed per shaft revolutions), 0x6091 (motor per shaft revolutions)
        and 0x608F (increments per motor revolutions)."""
        per_motor_rev = feed / feed_shaft * gear_shaft / gear_motor
        return cls(per_motor_rev / (increments / motor_revs))


@dataclass(slots=True)
class Inputs:
    """The object values a mode reads (user units)."""

    cw: int = 0
    target_position: int = 0
    target_velocity: int = 0
    profile_velocity: int = 0
    profile_acceleration: int = 0
    profile_deceleration: int = 0
    position_window: int = 0
    position_window_ms: int = 0
    velocity_window: int = 0
    velocity_window_ms: int = 0
    home_offset: int = 0
    homing_method: int = 37
    homing_speed_zero: int = 0
    homing_acceleration: int = 0
    limit_min: int = -(1 << 31)
    limit_max: int = (1 << 31) - 1
    interpolation_s: float = 1e-3
    target_torque_nm: float = 0.0
    """0x6071 (‰ of 0x6076) in N*m."""


class Motion:
    """The mode logic of one axis."""

    def __init__(self, axis: Axis) -> None:
        self.axis = axis
        self.factors = Factors()
        self.zero = 0.0
        """Encoder count (increments) of user position 0 (set by homing)."""
        self.mode = 0
        self.target_raw: float | None = None
        """The profile position target, increments (None: no move yet)."""
        self.pending: tuple[float, int, int] | None = None
        self.ack = False
        self.internal_limit = False
        self.homing = "idle"
        self._index_target = 0.0
        self._prev_csp: float | None = None
        self._prev_cst: float | None = None
        self._window_since: float | None = None
        self._prev_cw = 0

    # --------------------------------------------------------------- units
    def to_user(self, count: float) -> int:
        """Encoder count -> user position units."""
        return round((count - self.zero) * self.factors.user_per_increment)

    def to_raw(self, user: float) -> float:
        """User position -> encoder count."""
        return user / self.factors.user_per_increment + self.zero

    def rad_of_user_rate(self, user_per_s: float) -> float:
        """User units/s (or /s²) -> rad/s (rad/s²)."""
        return user_per_s / self.factors.user_per_increment * self.axis.rad_per_count

    def user_rate(self, rad_per_s: float) -> int:
        """rad/s -> user units/s."""
        return round(rad_per_s / self.axis.rad_per_count * self.factors.user_per_increment)

    # --------------------------------------------------------------- events
    def set_mode(self, mode: int) -> None:
        """A new 0x6060: the next targets are read in that mode."""
        self.mode = mode
        self._prev_csp = None
        self._prev_cst = None
        self._window_since = None
        self.homing = "idle"

    def enabled(self) -> None:
        """OPERATION ENABLED entered: demand = actual, nothing pending."""
        self.target_raw = None
        self.pending = None
        self._prev_csp = None
        self._prev_cst = None
        self._window_since = None

    def controlword(self, cw: int, inputs: Inputs) -> None:
        """A controlword in OPERATION ENABLED (mode bits 4..8)."""
        prev, self._prev_cw = self._prev_cw, cw
        rising = bool(cw & sm.CW_NEW_SET_POINT) and not prev & sm.CW_NEW_SET_POINT
        halt_now = bool(cw & sm.CW_HALT) and not prev & sm.CW_HALT
        if self.mode in (PP, PV) and halt_now:
            self.axis.ramp_to(0.0, self.rad_of_user_rate(inputs.profile_deceleration))
        if self.mode == PP:
            if rising:
                self._new_set_point(cw, inputs)
            elif not cw & sm.CW_NEW_SET_POINT:
                self.ack = False
        elif self.mode == PV and not cw & sm.CW_HALT:
            self.velocity_target(inputs)
        elif self.mode == HM and rising:
            self._start_homing(inputs)

    def velocity_target(self, inputs: Inputs) -> None:
        """Profile velocity: ramp to 0x60FF."""
        if inputs.cw & sm.CW_HALT:
            return
        self.axis.ramp_to(self.rad_of_user_rate(inputs.target_velocity),
                          self.rad_of_user_rate(inputs.profile_acceleration))
        self._window_since = None

    def _new_set_point(self, cw: int, inputs: Inputs) -> None:
        target = inputs.target_position
        if cw & sm.CW_RELATIVE and self.target_raw is not None:
            target += self.to_user(self.target_raw)
        clamped = min(max(target, inputs.limit_min), inputs.limit_max)
        self.internal_limit = clamped != target
        raw = self.to_raw(clamped)
        self.ack = True
        busy = self.target_raw is not None and not self.reached
        if busy and not cw & sm.CW_CHANGE_SET_IMMEDIATELY:
            self.pending = (raw, inputs.profile_velocity, inputs.profile_acceleration)
            return
        self._go(raw, inputs.profile_velocity, inputs.profile_acceleration)

    def _go(self, raw: float, velocity: int, acceleration: int) -> None:
        self.target_raw = raw
        self.reached = False
        self._window_since = None
        self.axis.move_to(raw * self.axis.rad_per_count, self.rad_of_user_rate(velocity),
                          self.rad_of_user_rate(acceleration))

    def _start_homing(self, inputs: Inputs) -> None:
        method = inputs.homing_method
        if method in (35, 37):
            self.zero = self.axis.count - inputs.home_offset / self.factors.user_per_increment
            self.homing = "attained"
            return
        n = self.axis.counts
        here = self.axis.count
        index = (math.floor(here / n) + 1) * n if method == 34 else (math.ceil(here / n) - 1) * n
        self._index_target = float(index)
        self.homing = "searching"
        self.axis.move_to(index * self.axis.rad_per_count,
                          self.rad_of_user_rate(inputs.homing_speed_zero),
                          self.rad_of_user_rate(inputs.homing_acceleration))

    # ------------------------------------------------------------ per SYNC
    def sync_target(self, inputs: Inputs) -> None:
        """Cyclic modes: the target of this SYNC."""
        axis = self.axis
        if self.mode == CSP:
            target = min(max(inputs.target_position, inputs.limit_min), inputs.limit_max)
            self.internal_limit = target != inputs.target_position
            new = self.to_raw(target) * axis.rad_per_count
            start = axis.theta_demand if self._prev_csp is None else self._prev_csp
            axis.stream(start, (new - start) / inputs.interpolation_s)
            self._prev_csp = new
        elif self.mode == CSV:
            axis.stream(axis.theta_demand, self.rad_of_user_rate(inputs.target_velocity))
        elif self.mode == CST:
            torque = inputs.target_torque_nm
            prev = torque if self._prev_cst is None else self._prev_cst
            self._prev_cst = torque
            motor = axis.config.firmware.motor
            omega = axis.omega_demand
            # the torque interpolated linearly over the period: its mean accelerates
            alpha = (0.5 * (prev + torque) - motor.b_visc * omega) / motor.j_rotor
            axis.stream_ramp(axis.theta_demand, omega, omega + alpha * inputs.interpolation_s,
                             alpha)

    # ------------------------------------------------------------- status
    reached = False
    zero_speed = 0
    """Profile velocity: ``|0x606C|`` at most this (0x606D) is "speed = 0" (bit 12)."""

    def update(self, inputs: Inputs) -> None:
        """After the axis advanced: target reached, homing progress, pending set-points."""
        axis = self.axis
        now = axis.t
        if self.mode == PP and self.target_raw is not None:
            at_demand = (abs(axis.theta_demand - self.target_raw * axis.rad_per_count) < 1e-9
                         and axis.omega_demand == 0.0)
            inside = abs(axis.count - self.target_raw) * self.factors.user_per_increment \
                <= inputs.position_window
            self.reached = self._held(at_demand and inside, now, inputs.position_window_ms)
            if self.reached and self.pending is not None:
                raw, vel, acc = self.pending
                self.pending = None
                self._go(raw, vel, acc)
        elif self.mode == PV:
            self.zero_speed = inputs.velocity_window
            err = abs(self.user_rate(axis.omega_hat) - inputs.target_velocity)
            self.reached = self._held(err <= inputs.velocity_window, now,
                                      inputs.velocity_window_ms)
        elif self.mode == HM and self.homing == "searching":
            at = (abs(axis.theta_demand - self._index_target * axis.rad_per_count) < 1e-9
                  and axis.omega_demand == 0.0)
            if at and abs(axis.count - self._index_target) <= max(1, inputs.position_window):
                self.zero = self._index_target - inputs.home_offset / \
                    self.factors.user_per_increment
                self.homing = "attained"

    def _held(self, ok: bool, now: float, window_ms: int) -> bool:
        if not ok:
            self._window_since = None
            return False
        if self._window_since is None:
            self._window_since = now
        return now - self._window_since >= window_ms * 1e-3 - 1e-12

    def status_bits(self, following_error: bool) -> tuple[bool, bool, bool]:
        """(target reached, bit 12, bit 13) of the mode in OPERATION ENABLED."""
        if self.mode == PP:
            return self.reached, self.ack, following_error
        if self.mode == PV:
            return self.reached, abs(self.user_rate(self.axis.omega_hat)) <= self.zero_speed, False
        if self.mode == HM:
            done = self.homing == "attained"
            return done, done, False
        if self.mode in CYCLIC:
            return False, True, following_error and self.mode == CSP
        return False, False, False
