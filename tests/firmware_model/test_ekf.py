"""EKF: Jacobian, agreement with the numpy reference, covariance PD, load tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_mpc as reference
from kalman import KalmanFilter

from firmware_model import ekf
from firmware_model.config import EkfTuning, MotorModel
from firmware_model.predictor import model_params, predict_state
from firmware_model.sensors import EncoderUnwrapper, currents_alpha_beta
from firmware_model.transforms import park, state_voltages


def _full(P: ekf.Cov) -> np.ndarray:
    return np.array(ekf.unpack_cov(P))


def test_jacobian_matches_finite_differences(motor: MotorModel) -> None:
    mp = model_params(motor, 25e-6)
    x = (1.3, 12.0, 150.0, 2.1, 0.3)
    u_a, u_b = 20.0, -11.0
    x1, F = ekf.predict_with_jacobian(x, u_a, u_b, mp)
    assert x1 == pytest.approx(predict_state(x, u_a, u_b, mp), rel=1e-14)
    J = np.zeros((5, 5))
    for i, h in enumerate((1e-4, 1e-4, 1e-3, 1e-6, 1e-4)):
        xp = list(x)
        xm = list(x)
        xp[i] += h
        xm[i] -= h
        J[:, i] = (
            np.array(predict_state(tuple(xp), u_a, u_b, mp))  # type: ignore[arg-type]
            - np.array(predict_state(tuple(xm), u_a, u_b, mp))
        ) / (2 * h)  # type: ignore[arg-type]
    Fm = np.eye(5)
    Fm[:2, :4] = np.array(F[:8]).reshape(2, 4)
    Fm[2, :] = F[8:13]
    Fm[3, :] = F[13:18]
    assert Fm == pytest.approx(J, rel=1e-4, abs=1e-9)
    _x_ref, F_ref = reference.predict_and_jacobian(np.array(x), np.array([u_a, u_b]), motor, 25e-6)
    assert Fm == pytest.approx(F_ref, rel=1e-12, abs=1e-15)


def test_scalar_kernels_match_numpy_reference(motor: MotorModel) -> None:
    rng = np.random.default_rng(3)
    mp = model_params(motor, 25e-6)
    A = rng.normal(size=(5, 5))
    P_full = A @ A.T * 1e-3 + np.eye(5) * 1e-4
    P = tuple(P_full[i, j] for i in range(5) for j in range(i, 5))
    x = (0.5, 8.0, 120.0, 3.0, 0.2)
    q = (1e-2, 1e-4, 1e-10, 1e-3)
    x1, F = ekf.predict_with_jacobian(x, 10.0, 5.0, mp)
    P1 = ekf.propagate_covariance(P, F, q)  # type: ignore[arg-type]
    x1_ref, P1_ref = reference.ekf_predict(
        np.array(x),
        P_full,
        np.array([10.0, 5.0]),
        np.diag([q[0], q[0], q[1], q[2], q[3]]),
        motor,
        25e-6,
    )
    assert np.array(x1) == pytest.approx(x1_ref, rel=1e-12)
    assert _full(P1) == pytest.approx(P1_ref, rel=1e-9, abs=1e-15)
    y = (0.6, 7.9, 3.0001)
    x2, P2 = ekf.correct(x1, P1, y, (2.5e-3, 1e-7))
    x2_ref, P2_ref = reference.ekf_correct(
        x1_ref, P1_ref, np.array(y), np.diag([2.5e-3, 2.5e-3, 1e-7])
    )
    assert np.array(x2) == pytest.approx(x2_ref, rel=1e-9, abs=1e-12)
    assert _full(P2) == pytest.approx(P2_ref, rel=1e-7, abs=1e-14)


def test_covariance_stays_symmetric_positive_definite(motor: MotorModel) -> None:
    """Long run with noisy measurements and random vectors: P stays SPD every step."""
    rng = np.random.default_rng(7)
    kf = KalmanFilter(motor, 25e-6, EkfTuning())
    volts = state_voltages(48.0)
    x_true = [0.0, 0.0, 0.0, 0.0]
    for k in range(20000):
        y = (
            x_true[0] + rng.normal(0, 0.05),
            x_true[1] + rng.normal(0, 0.05),
            x_true[3] + rng.normal(0, 1e-4),
        )
        kf.correct(*y)
        P = _full(kf.P)
        assert np.allclose(P, P.T)
        if k % 50 == 0:
            assert np.linalg.eigvalsh(P).min() > 0.0
        u = volts[int(rng.integers(0, 8))]
        kf.predict(*u)
        assert all(math.isfinite(v) for v in kf.P)
        # a slowly moving "truth" for the measurements
        x_true[2] = 100.0 * math.sin(2 * math.pi * 5 * k * 25e-6)
        x_true[3] += x_true[2] * 25e-6
        x_true[1] = 5.0 * math.sin(2 * math.pi * 50 * k * 25e-6)
    P = _full(kf.P)
    np.linalg.cholesky(P)


def test_tracks_a_load_step(motor: MotorModel, plant_factory) -> None:  # type: ignore[no-untyped-def]
    """Synthetic drive: the EKF's load estimate settles within 0.02 N*m in < 5 ms."""
    dt = 25e-6
    plant = plant_factory(dt, seed=11)
    kf = KalmanFilter(motor, dt, EkfTuning())
    enc = EncoderUnwrapper(65536)
    volts = state_voltages(48.0)
    t_step, t_end = 0.02, 0.035
    n = round(t_end / dt)
    est = np.empty(n)
    truth = np.empty(n)
    for k in range(n):
        plant.t_load = 0.4 if k * dt >= t_step else 0.0
        meas = plant.measure()
        i_al, i_be = currents_alpha_beta(meas.i_a_code, meas.i_b_code, 1.0 / 32.0)
        th = enc.update(meas.encoder_count) * enc.radians_per_count
        i_d, i_q = park(i_al, i_be, motor.p * th)
        if k == 0:
            kf.reset((i_d, i_q, 0.0, th, 0.0))
        kf.correct(i_d, i_q, th)
        est[k] = kf.x[4]
        truth[k] = plant.t_load
        # the test's own current control: next vector closest to i_d = 0, i_q = 4 A
        best, best_e = 0, math.inf
        for v in range(7):
            x1 = predict_state(plant_state(plant), *volts[v], model_params(motor, dt))
            e = x1[0] ** 2 + (x1[1] - 4.0) ** 2
            if e < best_e:
                best, best_e = v, e
        kf.predict(*volts[best])
        plant.advance(*volts[best])
    t = np.arange(n) * dt
    before = (t > 0.01) & (t < t_step)
    assert abs(np.mean(est[before] - truth[before])) < 0.02
    settled = (t >= t_step + 4.5e-3) & (t < t_step + 5e-3)
    assert abs(np.mean(est[settled] - truth[settled])) < 0.02
    late = t >= t_step + 5e-3
    assert abs(np.mean(est[late] - truth[late])) < 0.01


def plant_state(plant) -> tuple[float, float, float, float, float]:  # type: ignore[no-untyped-def]
    """The test plant's true state in the firmware's layout."""
    i_d, i_q, w, th = plant.x
    return (i_d, i_q, w, th, plant.t_load)
