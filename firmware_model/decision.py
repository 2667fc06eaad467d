"""What an FCS-MPC firmware decided, and what else it could have: for replay and shadow.

Two operations on an :class:`~firmware_model.firmware.MpcFirmware` right after its
``step``:

* :func:`candidate_costs` -- the cost (17) of every switching state 0..7 for the
  optimisation the step just solved (same base state, references, weights and limits
  as the kernel; state 7 costs what state 0 costs; ``inf`` where a candidate breaks
  ``i_max``). The winner's entry is bit-equal to the kernel's winning cost.
* :func:`apply_vector` -- make the step's EKF prediction (and the "previous vector" the
  next step starts from) use a vector *another* firmware applied, instead of the one
  this model chose. A shadow model fed so observes the drive as it really ran, so one
  disagreement does not cascade into all later ones.

Both read and write the firmware's flat workspace (:mod:`firmware_model.workspace`)
with the kernels the step itself uses; nothing here runs per step unless asked.

Examples
--------
>>> from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
>>> from firmware_model.firmware import MpcFirmware
>>> from firmware_model.ramp import paper_moves
>>> from firmware_model.signals import Measurement
>>> from firmware_model.weights import WeightReading, paper_weights
>>> m = MotorModel(r_s=0.12, l_d=3.3e-4, l_q=3.3e-4, psi_p=0.07 / 7.5, p=5,
...                j_rotor=5.88e-4, b_visc=1e-4)
>>> fw = MpcFirmware(FirmwareConfig(kind=ControllerKind.MPC_POSITION, motor=m,
...                  moves=paper_moves(), weights=paper_weights(WeightReading.ELECTRICAL, 5)))
>>> chosen = fw.step(Measurement(0, 0, 0, 0)).vector
>>> costs = candidate_costs(fw)
>>> costs[chosen] == min(costs) == fw.log.cost
True
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware_model import ekf as _ekf
from firmware_model import workspace as _w
from firmware_model.firmware import _KP, _UAB, _W
from firmware_model.mpc import candidate_cost, candidate_dq_voltages, cost_terms
from firmware_model.ramp import evaluate_ramp

if TYPE_CHECKING:
    from firmware_model.firmware import MpcFirmware
    from firmware_model.predictor import ModelParams, State

STATES = 8
"""Switching states 0..7 (7 = 0 as a voltage)."""


def _costs(  # noqa: PLR0917
    x: State,
    refs: tuple[float, float, float],
    mp: ModelParams,
    weights: tuple[float, float, float, float],
    i_max: float,
    u_dc: float,
) -> tuple[float, ...]:
    """Cost of states 0..7 with the kernels :func:`firmware_model.mpc.select_position`
    and :func:`~firmware_model.mpc.select_speed` (``w1 = 0``) minimise."""
    terms = cost_terms(x, refs, mp)
    i_max2 = i_max * i_max
    out = [candidate_cost(terms, weights, u_d, u_q, i_max2)[0]
           for u_d, u_q in candidate_dq_voltages(x[3], x[2], mp, u_dc)]
    out.append(out[0])  # state 7 is the zero vector too
    return tuple(out)


def candidate_costs(fw: MpcFirmware) -> tuple[float, ...]:
    """Cost (17) of switching states 0..7 for the step ``fw`` handled last.

    Parameters
    ----------
    fw : MpcFirmware
        A firmware right after :meth:`~firmware_model.firmware.MpcFirmware.step`
        (before :func:`apply_vector`, which changes the state the costs start from
        only for ``actuation_delay_steps = 0`` -- the base there is the corrected
        estimate, kept).

    Returns
    -------
    tuple of float
        8 unitless costs, ``inf`` for a candidate that breaks ``i_max``.

    Raises
    ------
    ValueError
        Before the first step.
    """
    ws, iw = fw.kernel_state
    k = int(iw[_w.K]) - 1
    if k < 0:
        raise ValueError("candidate_costs needs a firmware that has handled a step")
    mp = _w.model_tuple(ws)
    dt = mp[8]
    nseg = int(iw[_w.NSEG])
    if iw[_w.DELAY] == 0:
        base = _w.read_state(ws, _w.XC)
        t_b = k * dt
    else:
        base = _w.read_state(ws, _w.X)
        t_b = (k + 1) * dt
    theta_ref, omega_ref, alpha_ref = evaluate_ramp(ws, _w.SEG, nseg, t_b + dt)
    weights = (ws[_W], ws[_W + 1], ws[_W + 2], ws[_W + 3])
    if iw[_w.POSITION] == 0:  # P+MPC: the P position loop's speed command, no position term
        theta_b = evaluate_ramp(ws, _w.SEG, nseg, t_b)[0]
        omega_ref = omega_ref + ws[_KP] * (theta_b - base[3])
        theta_ref = 0.0
        weights = (0.0, weights[1], weights[2], weights[3])
    costs = _costs(base, (theta_ref, omega_ref, alpha_ref), mp, weights, ws[_w.I_MAX],
                   ws[_w.U_DC])
    return tuple(float(c) for c in costs)  # Python floats also when the buffers are numpy


def apply_vector(fw: MpcFirmware, vector: int) -> None:
    """Let the last step's EKF prediction use ``vector`` (the one that really acted).

    With ``actuation_delay_steps = 0`` the vector acts over the interval the step
    optimised, so the prediction to the next measurement is redone with it; with delay 1
    it acts over the interval after that, so only the "previous vector" the next step
    predicts through changes. A no-op when ``vector`` is the model's own choice.

    Raises
    ------
    ValueError
        ``vector`` outside 0..7.
    """
    if not 0 <= vector < STATES:
        raise ValueError(f"vector must be 0..7, got {vector!r}")
    ws, iw = fw.kernel_state
    if int(iw[_w.VEC]) == vector:
        return
    iw[_w.VEC] = vector
    if iw[_w.DELAY] != 0:
        return
    mp = _w.model_tuple(ws)
    q = (ws[_w.Q], ws[_w.Q + 1], ws[_w.Q + 2], ws[_w.Q + 3])
    x_c = _w.read_state(ws, _w.XC)
    P_c = _w.read_cov(ws, _w.PC)
    x_next, F = _ekf.predict_with_jacobian(
        x_c, ws[_UAB + 2 * vector], ws[_UAB + 2 * vector + 1], mp)
    _w.write_state(ws, _w.X, x_next)
    _w.write_cov(ws, _w.P, _ekf.propagate_covariance(P_c, F, q))
