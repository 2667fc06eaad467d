"""Parameters of the firmware model (what the controller board is configured with).

All values SI unless the name carries a unit suffix. The bench builds these from
the TOML config (``hil.config``); the firmware never reads files itself.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field


class ControllerKind(enum.Enum):
    """Which control structure the firmware runs."""

    MPC_POSITION = "mpc_position"
    """Full FCS-MPC position control (paper Fig. 1)."""
    MPC_SPEED_P = "mpc_speed_p"
    """P position controller + FCS-MPC speed control (paper Fig. 2)."""
    FOC = "foc"
    """Cascade FOC (P position, PI speed, PI currents) with SVPWM."""


@dataclass(frozen=True, slots=True, kw_only=True)
class MotorModel:
    """The firmware's model of the PMSM (it may differ from the plant's truth).

    ===========  ============  ==========================================
    field        unit          meaning
    ===========  ============  ==========================================
    ``r_s``      ohm           stator resistance
    ``l_d``      H             d-axis inductance
    ``l_q``      H             q-axis inductance
    ``psi_p``    Wb            permanent-magnet flux linkage
    ``p``        1             pole pairs
    ``j_rotor``  kg*m^2        total inertia
    ``b_visc``   N*m*s/rad     viscous friction coefficient
    ===========  ============  ==========================================
    """

    r_s: float
    l_d: float
    l_q: float
    psi_p: float
    p: int
    j_rotor: float
    b_visc: float

    def __post_init__(self) -> None:
        for name in ("r_s", "l_d", "l_q", "psi_p", "j_rotor"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.p < 1:
            raise ValueError(f"p must be >= 1, got {self.p!r}")
        if self.b_visc < 0.0:
            raise ValueError(f"b_visc must be >= 0, got {self.b_visc!r}")

    @property
    def k_t(self) -> float:
        """Torque constant 1.5 * p * psi_p in N*m/A."""
        return 1.5 * self.p * self.psi_p


@dataclass(frozen=True, slots=True, kw_only=True)
class Move:
    """One segment of the ramp generator's square-wave acceleration.

    From ``start`` (s) the speed reference ramps with ``|alpha|`` (rad/s^2) to
    ``omega_target`` (rad/s) and stays there.
    """

    start: float
    omega_target: float
    alpha: float

    def __post_init__(self) -> None:
        if self.start < 0.0:
            raise ValueError(f"start must be >= 0, got {self.start!r}")
        if not self.alpha > 0.0:
            raise ValueError(f"alpha must be > 0 (its sign follows the target), got {self.alpha!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class PositionMove:
    """A point-to-point move of the reference (CiA 402 profile position, absolute target).

    From ``start`` (s) the reference goes to ``theta_target`` (rad, multi-turn) on a
    trapezoidal speed profile limited to ``omega_max`` (rad/s) and ``alpha`` (rad/s^2,
    acceleration and deceleration), ending at standstill on the target. It takes over
    from whatever position and speed the reference has at ``start``.
    """

    start: float
    theta_target: float
    omega_max: float
    alpha: float

    def __post_init__(self) -> None:
        if self.start < 0.0:
            raise ValueError(f"start must be >= 0, got {self.start!r}")
        if not self.omega_max > 0.0:
            raise ValueError(f"omega_max must be > 0, got {self.omega_max!r}")
        if not self.alpha > 0.0:
            raise ValueError(f"alpha must be > 0, got {self.alpha!r}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ProfileReset:
    """From ``start`` (s) the reference stands still at ``theta`` (rad): the drive's
    "position demand = actual position" when it is (re-)enabled. With ``omega`` (rad/s)
    it runs on from ``theta`` at that constant speed instead (a cyclic synchronous
    set-point interpolated linearly until the next one)."""

    start: float
    theta: float
    omega: float = 0.0


ProfileEntry = Move | PositionMove | ProfileReset
"""One entry of the reference generator's program."""


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorModel:
    """How the firmware reads the raw codes.

    =====================  =====  ==========================================
    ``adc_lsb``            A      current per ADC code (1/32 A)
    ``encoder_counts``     1      encoder counts per mechanical revolution
    ``current_noise_std``  A      white noise of each phase current sensor
                                  (what the EKF design assumes)
    =====================  =====  ==========================================
    """

    adc_lsb: float = 1.0 / 32.0
    encoder_counts: int = 65536
    current_noise_std: float = 0.05


@dataclass(frozen=True, slots=True, kw_only=True)
class MpcWeights:
    """Weights of cost (17): w1 position, w2 speed, w3 q current, w4 d current."""

    w1: float
    w2: float
    w3: float
    w4: float


@dataclass(frozen=True, slots=True, kw_only=True)
class EkfTuning:
    """Noise covariances of the EKF over x = [i_d, i_q, omega, theta, t_load].

    ``q_*`` are process-noise variances per step (A^2, (rad/s)^2, rad^2, (N*m)^2);
    ``r_*`` measurement-noise variances (A^2 for the dq currents, rad^2 for the
    encoder angle).

    The bench designs them (:func:`firmware_model.design.design_ekf`: sensor model,
    load settling time, J, T_s); the defaults here are the earlier hand tuning of the
    paper motor, kept for direct use of the filter. The variances are per MPC step
    ``t_s``; FOC's filter, stepped at the PWM period, scales ``q_*`` by
    ``(T_pwm / t_s)^2`` (the gains depend on ``q / (r dt^2)``: same observer in seconds).

    ``j_uncertainty`` (-, relative): how far the firmware's J may be off. Where the
    reference's acceleration steps by ``d_alpha`` the load variance grows by
    ``(j_uncertainty J d_alpha)^2`` (the J error then shows as a load step); 0 (the
    default here) = J known exactly.

    ``q_t_load_quiet`` ((N*m)^2 per step): > 0 gives the MPC firmware the two-mode load
    observer of :mod:`firmware_model.load_observer`, whose load random walk is this slow
    while nothing happens and ``q_t_load`` for the moments after a step it noticed; its
    estimate is then the firmware's logged ``t_load_hat`` (the MPC still predicts with the
    EKF's own). 0 (the default here): the EKF's own estimate is logged.
    """

    q_i: float = 1e-2
    q_omega: float = 1e-4
    q_theta: float = 1e-8
    q_t_load: float = 1e-3
    r_i: float = 2.5e-3
    r_theta: float = 1e-7
    j_uncertainty: float = 0.0
    q_t_load_quiet: float = 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class FocTuning:
    """Gains of the cascade FOC baseline (docs/design/spec.md §1 starting values).

    ==================  ==========  ===============================
    ``pwm_frequency``   Hz          centre-aligned SVPWM carrier
    ``current_kp``      V/A         current PI proportional gain
    ``current_ki``      V/(A*s)     current PI integral gain
    ``speed_kp``        A*s/rad     speed PI proportional gain
    ``speed_ki``        A/rad       speed PI integral gain
    ``position_kp``     1/s         position P gain
    ==================  ==========  ===============================
    """

    pwm_frequency: float = 10_000.0
    current_kp: float = 1.65
    current_ki: float = 600.0
    speed_kp: float = 7.0
    speed_ki: float = 1458.0
    position_kp: float = 100.0


@dataclass(frozen=True, slots=True, kw_only=True)
class FirmwareConfig:
    """Everything one firmware instance needs.

    ===========================  ======  ===========================================
    ``kind``                     -       control structure
    ``t_s``                      s       MPC / EKF sampling time (FOC uses 1/pwm)
    ``u_dc``                     V       DC-link voltage the firmware assumes
    ``i_max``                    A       current limit of (21) and of FOC
    ``position_kp``              1/s     P position gain (mpc_speed_p)
    ``actuation_delay_steps``    1       0: vector acts in the period it was computed
                                         for; 1: in the next (firmware compensates)
    ``moves``                    -       reference program known at build time
                                         (a Drive starts empty and receives moves)
    ``quick_stop_alpha``         rad/s²  quick-stop deceleration
    ===========================  ======  ===========================================
    """

    kind: ControllerKind
    motor: MotorModel
    sensors: SensorModel = field(default_factory=SensorModel)
    t_s: float = 25e-6
    u_dc: float = 48.0
    i_max: float = 40.0
    weights: MpcWeights | None = None
    position_kp: float = 100.0
    ekf: EkfTuning = field(default_factory=EkfTuning)
    foc: FocTuning = field(default_factory=FocTuning)
    actuation_delay_steps: int = 0
    moves: tuple[Move | PositionMove, ...] = ()
    extra_compute_delay: float = 0.0
    """Busy-wait added to each step, s (to test deadline-miss detection)."""
    quick_stop_alpha: float = 4500.0
    """Deceleration of a quick stop, rad/s^2 (the drive state machine, firmware_model.drive)."""
    ekf_load_settling_s: float | None = None
    """The load settling time the EKF covariances were designed for, s (None: not designed)."""
    encoder_offset: float = 0.0
    """Mechanical angle the firmware adds to the decoded encoder angle, rad: its belief of
    where the d axis lies against the encoder's zero (0 = aligned, as the plant's encoder).
    The ramp's positions are shifted by the same angle, so a wrong belief misaligns the
    commutation (the Park angle, by ``p`` times it) but not the position loop."""
    stimuli: tuple[tuple[float, ...], ...] = ()
    """Frequency-response stimulus components the firmware adds at its injection points
    (rows of :mod:`firmware_model.stimulus`; empty: none, and no cost)."""
    missed_holds: bool = True
    """What the power stage applies over a period no fresh command reached (a lost
    measurement has no answer): True = the last command (hold), False = no voltage (the
    zero vector / 50 % duties, or the safe state). The time base bridges lost periods
    with it."""

    def __post_init__(self) -> None:
        if not self.t_s > 0.0:
            raise ValueError(f"t_s must be > 0, got {self.t_s!r}")
        if not self.u_dc > 0.0:
            raise ValueError(f"u_dc must be > 0, got {self.u_dc!r}")
        if not self.i_max > 0.0:
            raise ValueError(f"i_max must be > 0, got {self.i_max!r}")
        if self.actuation_delay_steps not in (0, 1):
            raise ValueError(
                f"actuation_delay_steps must be 0 or 1, got {self.actuation_delay_steps!r}"
            )
        if self.kind is not ControllerKind.FOC and self.weights is None:
            raise ValueError(f"controller {self.kind.value} needs MPC weights")
        if not math.isfinite(self.position_kp) or self.position_kp < 0.0:
            raise ValueError(f"position_kp must be finite and >= 0, got {self.position_kp!r}")

    @property
    def control_period(self) -> float:
        """Period of one firmware step in s: t_s for MPC, 1/pwm_frequency for FOC."""
        if self.kind is ControllerKind.FOC:
            return 1.0 / self.foc.pwm_frequency
        return self.t_s
