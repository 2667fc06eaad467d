"""Shared fixtures: the paper's motor model and firmware configs."""

from __future__ import annotations

import pytest
from hypothesis import settings

from firmware_model.config import ControllerKind, FirmwareConfig, MotorModel
from firmware_model.ramp import paper_moves
from firmware_model.weights import WeightReading, paper_weights


@pytest.fixture
def motor() -> MotorModel:
    """Table A-I motor (docs/design/spec.md §1)."""
    return MotorModel(
        r_s=0.12, l_d=0.33e-3, l_q=0.33e-3, psi_p=0.07 / 7.5, p=5, j_rotor=5.88e-4, b_visc=1e-4
    )


@pytest.fixture
def mpc_config(motor: MotorModel) -> FirmwareConfig:
    """Full FCS-MPC position control, Table II electrical reading."""
    return FirmwareConfig(
        kind=ControllerKind.MPC_POSITION,
        motor=motor,
        moves=paper_moves(),
        weights=paper_weights(WeightReading.ELECTRICAL, motor.p),
    )


class TestPlant:
    """A small PMSM written for these tests: RK4 under held alpha-beta voltage + sensors.

    Integrates the physical model (docs/design/spec.md §1) with ``substeps`` RK4 steps per period,
    then
    samples the sensors like the drive: phase currents + white noise -> ADC codes
    (LSB ``adc_lsb``), encoder ``floor(theta / 2pi * N) mod N``.
    """

    __test__ = False

    def __init__(
        self,
        motor: MotorModel,
        dt: float,
        *,
        seed: int = 0,
        noise: float = 0.05,
        substeps: int = 5,
        u_dc: float = 48.0,
    ) -> None:
        import numpy as np

        self.m = motor
        self.dt = dt
        self.substeps = substeps
        self.u_dc = u_dc
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.x = [0.0, 0.0, 0.0, 0.0]  # i_d, i_q, omega, theta
        self.t_load = 0.0
        self.counter = 0

    def _f(self, x: list[float], u_a: float, u_b: float) -> list[float]:
        import math

        m = self.m
        i_d, i_q, w, th = x
        ang = m.p * th
        c, s = math.cos(ang), math.sin(ang)
        u_d = u_a * c + u_b * s
        u_q = -u_a * s + u_b * c
        return [
            (u_d - m.r_s * i_d + m.p * w * m.l_q * i_q) / m.l_d,
            (u_q - m.r_s * i_q - m.p * w * (m.l_d * i_d + m.psi_p)) / m.l_q,
            (m.k_t * i_q - m.b_visc * w - self.t_load) / m.j_rotor,
            w,
        ]

    def advance(self, u_a: float, u_b: float, duration: float | None = None) -> None:
        """Hold ``u_alpha_beta`` over one period (or ``duration``)."""
        h = (self.dt if duration is None else duration) / self.substeps
        x = self.x
        for _ in range(self.substeps):
            k1 = self._f(x, u_a, u_b)
            k2 = self._f([a + 0.5 * h * b for a, b in zip(x, k1, strict=True)], u_a, u_b)
            k3 = self._f([a + 0.5 * h * b for a, b in zip(x, k2, strict=True)], u_a, u_b)
            k4 = self._f([a + h * b for a, b in zip(x, k3, strict=True)], u_a, u_b)
            x = [
                a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
                for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
            ]
        self.x = x

    def measure(self):  # type: ignore[no-untyped-def]
        import math

        from firmware_model.signals import Measurement
        from firmware_model.transforms import dq_to_abc

        i_d, i_q, _w, th = self.x
        i_a, i_b, _i_c = dq_to_abc(i_d, i_q, self.m.p * th)
        n = self.rng.normal(0.0, self.noise, 2) if self.noise > 0 else (0.0, 0.0)
        lsb = 1.0 / 32.0
        code_a = max(-2048, min(2047, round((i_a + n[0]) / lsb)))
        code_b = max(-2048, min(2047, round((i_b + n[1]) / lsb)))
        enc = math.floor(th / (2 * math.pi) * 65536) % 65536
        meas = Measurement(
            counter=self.counter, i_a_code=code_a, i_b_code=code_b, encoder_count=enc
        )
        self.counter = (self.counter + 1) % 256
        return meas


@pytest.fixture
def plant_factory(motor: MotorModel):  # type: ignore[no-untyped-def]
    """``plant_factory(dt, **kw)`` builds a :class:`TestPlant` of the paper's motor."""

    def make(dt: float, **kw: object) -> TestPlant:
        return TestPlant(motor, dt, **kw)  # type: ignore[arg-type]

    return make

# no per-example deadline: shared CI machines have load spikes (checks stay as strict)
settings.register_profile("bench", deadline=None)
settings.load_profile("bench")
