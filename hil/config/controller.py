"""``[controller]`` read and checked, nothing designed yet: a :class:`ControllerSpec` of
what the file gives (the keys it leaves out are designed by :mod:`hil.config.design`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model import design
from firmware_model import weights as weight_design
from firmware_model.config import ControllerKind, MotorModel
from hil.config.section import MISSING, Section

EKF_VARIANCES = ("q_i", "q_omega", "q_theta", "q_t_load", "r_i", "r_theta")
"""``[controller.ekf]`` absolute per-step variances: each given one overrides the design."""
FOC_GAINS = ("current_kp", "current_ki", "speed_kp", "speed_ki", "position_kp")
"""``[controller.foc]`` gains: each given one overrides the designed (or default) gain."""


@dataclass(frozen=True, slots=True, kw_only=True)
class WeightsSpec:
    """``[controller.mpc]``: how the MPC weights come about, and the keys given."""

    how: str
    """``"designed"``, ``"paper_si"``, ``"paper_el"`` or ``"custom"``."""
    w3: float
    w4: float
    w1: float = 0.0
    """Custom weights only (``w1`` defaults to 0 for the P+MPC speed variant)."""
    w2: float = 0.0
    omega_n: float = weight_design.OMEGA_N
    """Designed position loop: natural frequency, rad/s, and its damping ``zeta``."""
    zeta: float = weight_design.ZETA
    omega_c: float = weight_design.OMEGA_C
    """Designed speed loop: crossover, rad/s."""
    usable_hi: float = math.inf
    """Upper end of the designed loop's usable frequency, rad/s (for messages)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerSpec:
    """What ``[controller]`` gives; None / absent: designed."""

    kind: ControllerKind
    t_s: float
    i_max: float
    position_kp: float
    quick_stop_alpha: float
    weights: WeightsSpec | None
    """None for FOC (no MPC weights)."""
    load_settling_s: float
    load_quiet_settling_s: float
    ekf_given: tuple[tuple[str, float], ...]
    """The :data:`EKF_VARIANCES` the file gives."""
    j_uncertainty: float | None
    foc_designed: bool
    """``gains = "designed"``: start from the designed FOC gains (else the defaults)."""
    pwm_frequency: float
    foc_given: tuple[tuple[str, float], ...]
    """The :data:`FOC_GAINS` the file gives."""


def design_input_limits(model: MotorModel, t_s: float, i_max: float,
                        counts: int) -> tuple[float, float]:
    """Upper limits (rad/s) of a designed loop's frequency: (Nyquist, i_max).

    * a tenth of the Nyquist rate of ``t_s`` (``0.1 pi / t_s``): a discrete loop faster
      than that is no longer the linear loop it was designed as;
    * the position loop whose current for one encoder count of error,
      ``K_theta * 2 pi / counts`` with ``K_theta = omega_n^2 J / k_t``, reaches ``i_max``:
      beyond it the quantisation alone saturates the current.

    Examples
    --------
    The paper drive: 12 566 rad/s and ~7 050 rad/s.

    >>> from firmware_model.config import MotorModel
    >>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
    ...                j_rotor=5.88e-4, b_visc=1e-4)
    >>> [round(x) for x in design_input_limits(m, 25e-6, 40.0, 65536)]
    [12566, 7048]
    """
    nyquist = 0.1 * math.pi / t_s
    follow = math.sqrt(i_max * model.k_t * counts / (2.0 * math.pi * model.j_rotor))
    return nyquist, follow


def _weights(s: Section, kind: ControllerKind, model: MotorModel,  # noqa: PLR0917
             t_s: float, i_max: float, counts: int) -> WeightsSpec:
    """``[controller.mpc]``: typed weights, the paper's, or the inputs of a designed loop,
    whose frequency has a physical range (:func:`design_input_limits`)."""
    how = s.string("weights", "designed",
                   choices=("paper_si", "paper_el", "designed", "custom"))
    w3 = s.number("w3", 5e-6, positive=True)
    w4 = s.number("w4", 3e-6, nonnegative=True)
    if how == "custom":
        w1 = s.number("w1", 0.0 if kind is ControllerKind.MPC_SPEED_P else MISSING,
                      nonnegative=True)
        return WeightsSpec(how=how, w3=w3, w4=w4, w1=w1,
                           w2=s.number("w2", nonnegative=True))
    if how != "designed":
        return WeightsSpec(how=how, w3=w3, w4=w4)
    nyquist_hi, follow_hi = design_input_limits(model, t_s, i_max, counts)
    if kind is ControllerKind.MPC_POSITION:
        hi = min(nyquist_hi, follow_hi)
        omega_n = s.number("omega_n", weight_design.OMEGA_N, positive=True, lo=1.0, hi=hi)
        zeta = s.number("zeta", weight_design.ZETA, positive=True, lo=0.05, hi=20.0)
        return WeightsSpec(how=how, w3=w3, w4=w4, omega_n=omega_n, zeta=zeta, usable_hi=hi)
    omega_c = s.number("omega_c", weight_design.OMEGA_C, positive=True, lo=1.0,
                       hi=nyquist_hi)
    return WeightsSpec(how=how, w3=w3, w4=w4, omega_c=omega_c, usable_hi=nyquist_hi)


def _given(s: Section, names: tuple[str, ...]) -> tuple[tuple[str, float], ...]:
    """The keys of ``names`` that ``s`` gives, each a positive number."""
    return tuple((name, s.number(name, positive=True)) for name in names if name in s.data)


def parse_controller(s: Section, model: MotorModel, counts: int) -> ControllerSpec:
    """``[controller]`` with its ``mpc``, ``ekf`` and ``foc`` tables; ``model`` and the
    encoder's ``counts`` bound a designed loop's frequency."""
    kind = ControllerKind(s.string("kind", choices=tuple(k.value for k in ControllerKind)))
    t_s = s.number("t_s", 25e-6, positive=True, lo=1e-7, hi=1.0)
    i_max = s.number("i_max", 40.0, positive=True, lo=1e-3, hi=1e5)
    position_kp = s.number("position_kp", 100.0, lo=0.0, hi=1e7)
    quick_stop_alpha = s.number("quick_stop_alpha", 4500.0, positive=True, hi=1e9)
    mpc = s.sub("mpc")
    weights = (None if kind is ControllerKind.FOC
               else _weights(mpc, kind, model, t_s, i_max, counts))
    mpc.done()
    ekf_s = s.sub("ekf")
    load_settling_s = ekf_s.number(
        "load_settling_s",
        design.LOAD_SETTLING_FOC_S if kind is ControllerKind.FOC else design.LOAD_SETTLING_S,
        positive=True)
    quiet_default = 0.0 if kind is ControllerKind.FOC else design.LOAD_QUIET_SETTLING_S
    load_quiet_settling_s = ekf_s.number("load_quiet_settling_s", quiet_default,
                                         nonnegative=True, hi=10.0)
    if kind is ControllerKind.FOC and load_quiet_settling_s > 0.0:
        raise ekf_s.error("load_quiet_settling_s",
                          "the two-mode load observer is the MPC firmware's (FOC: 0)")
    if 0.0 < load_quiet_settling_s <= load_settling_s:
        raise ekf_s.error("load_quiet_settling_s",
                          f"must exceed load_settling_s ({load_settling_s:g} s), or be 0")
    ekf_given = _given(ekf_s, EKF_VARIANCES)
    j_uncertainty = ekf_s.number("j_uncertainty", None, optional=True, nonnegative=True,
                                 hi=10.0)
    ekf_s.done()
    foc_s = s.sub("foc")
    gains_how = foc_s.string("gains", "designed", choices=("designed", "custom"))
    pwm_frequency = foc_s.number("pwm_frequency", 10_000.0, positive=True, lo=10.0, hi=1e6)
    foc_given = _given(foc_s, FOC_GAINS)
    foc_s.done()
    s.done()
    return ControllerSpec(
        kind=kind, t_s=t_s, i_max=i_max, position_kp=position_kp,
        quick_stop_alpha=quick_stop_alpha, weights=weights, load_settling_s=load_settling_s,
        load_quiet_settling_s=load_quiet_settling_s, ekf_given=ekf_given,
        j_uncertainty=j_uncertainty, foc_designed=gains_how == "designed",
        pwm_frequency=pwm_frequency, foc_given=foc_given)
