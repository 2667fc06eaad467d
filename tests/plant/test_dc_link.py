"""The DC-link model (hil.plant.dc_link, ``[dc_link]``): its physics against analytic cases,
the regenerated energy charging the link (held by the brake chopper, or tripping the
over-voltage protection), ``dc_link_sag`` lowering the supply behind it, and the ideal
source staying the default."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from rig import MOTOR, T_S, ideal_emulator

from firmware_model.signals import GateCommand
from hil.config import BenchConfig
from hil.plant.dc_link import dc_link_update
from hil.plant.faults import DcLinkSag, FaultWindow
from hil.plant.params import (
    DcLinkParams,
    LatchCause,
    SafeState,
    SafetyParams,
)
from hil.runtime.offline import simulate

if TYPE_CHECKING:
    from hil.plant.emulator import PlantEmulator

ROOT = Path(__file__).resolve().parents[2]
INF = math.inf


def _emulator(dc_link: DcLinkParams | None, *, faults: tuple[FaultWindow, ...] = (),
              safety: SafetyParams | None = None, j_rotor: float = MOTOR.j_rotor,
              ) -> PlantEmulator:
    emu = ideal_emulator(motor=dataclasses.replace(MOTOR, j_rotor=j_rotor), safety=safety,
                         faults=faults, dc_link=dc_link)
    emu.start()
    return emu


def test_rc_discharge_to_a_sagged_supply_is_the_analytic_exponential() -> None:
    # the supply steps from 48 V to 24 V at t = 0 (dc_link_sag); no current flows (vector
    # 0 at standstill), so the link follows u(t) = 24 + 24 exp(-t / (R C)) exactly
    r, c = 0.5, 2e-4  # tau = 100 µs = 4 periods
    sag = (FaultWindow(fault=DcLinkSag(u_dc=24.0, ramp_s=0.0), start_s=0.0),)
    emu = _emulator(DcLinkParams(capacitance=c, r_source=r, rectifier=False), faults=sag)
    for _ in range(40):
        emu.step(GateCommand(counter=0, vector=0))
    log = emu.log
    t = np.asarray(log.t)
    expected = 24.0 + 24.0 * np.exp(-t / (r * c))
    # the per-period products of exp(-T/tau) against exp(-t/tau): rounding only
    assert np.allclose(log.u_dc, expected, rtol=0.0, atol=1e-12)
    assert np.all(np.asarray(log.i_a) == 0.0)
    # a diode front end cannot pull the link down: it keeps its charge exactly
    emu = _emulator(DcLinkParams(capacitance=c, r_source=r, rectifier=True), faults=sag)
    for _ in range(40):
        emu.step(GateCommand(counter=0, vector=0))
    assert np.all(np.asarray(emu.log.u_dc) == 48.0)
    # the ideal source (no [dc_link]) is the sag itself, from t = 0 (as before)
    emu = _emulator(None, faults=sag)
    for _ in range(3):
        emu.step(GateCommand(counter=0, vector=0))
    assert list(emu.log.u_dc) == [24.0, 24.0, 24.0]


@pytest.mark.parametrize("rectifier", [0, 1])
def test_constant_regenerated_current_charges_the_link_analytically(rectifier: int) -> None:
    c, r, i = 1e-3, 0.5, -10.0  # 10 A fed back into the link
    u, t = 48.0, 0.0
    for _ in range(400):
        u, chop = dc_link_update(u, i, T_S, 48.0, c, r, rectifier, INF, INF)
        t += T_S
        assert chop == 0
        if rectifier:  # the supply's diode blocks: the capacitor alone, du/dt = -i / C
            assert u == pytest.approx(48.0 - i * t / c, rel=1e-12)
        else:  # the supply takes the current back through r: RC towards 48 - r i
            assert u == pytest.approx(48.0 - r * i * (1.0 - math.exp(-t / (r * c))), rel=1e-12)


def test_the_rectifier_starts_conducting_exactly_where_the_link_meets_the_supply() -> None:
    # a link below the supply charging from it: exponential towards u_s - r i (> u_s with
    # regeneration) until u = u_s, then the capacitor alone
    c, r, i = 1e-3, 0.5, -10.0
    u0, dt = 47.0, 2e-3
    u_inf, tau = 48.0 - r * i, r * c
    t_cross = tau * math.log((u_inf - u0) / (u_inf - 48.0))
    u, _ = dc_link_update(u0, i, dt, 48.0, c, r, 1, INF, INF)
    assert u == pytest.approx(48.0 - i * (dt - t_cross) / c, rel=1e-12)


def test_the_chopper_holds_the_link_at_its_threshold() -> None:
    c, r_ch, u_ch = 1e-3, 2.0, 60.0
    for i in (-5.0, -20.0):  # i * r_ch = 10, 40 V: below the threshold, the chopper holds it
        u, seen = 48.0, []
        for _ in range(20_000):
            u, _ = dc_link_update(u, i, T_S, 48.0, c, 0.05, 1, u_ch, r_ch)
            seen.append(u)
        band = np.asarray(seen[-4000:])
        # at most one period of charging above the threshold; at most one period of the
        # chopper's discharge (towards -i r_ch) below it
        rise = -i * T_S / c
        fall = (u_ch - (-i * r_ch)) * (1.0 - math.exp(-T_S / (r_ch * c))) + rise
        assert band.max() <= u_ch + rise + 1e-9
        assert band.min() >= u_ch - fall - 1e-9
    # a chopper too weak for the current: the link settles at -i r_ch (the chopper's RC)
    u = 48.0
    for _ in range(40_000):
        u, chop = dc_link_update(u, -40.0, T_S, 48.0, c, 0.05, 1, u_ch, r_ch)
    assert chop == 1
    assert u == pytest.approx(80.0, abs=1e-6)


def test_freewheeling_diodes_charge_the_link_instead_of_braking_into_the_source() -> None:
    # spinning at 800 rad/s (line back-EMF peak sqrt(3) p psi omega = 64.7 V, above the 48 V
    # supply), the inverter disabled (freewheel): the diodes rectify; with an ideal source
    # the braking current keeps flowing, with the link model the capacitor charges until
    # the line EMF no longer exceeds it and the current stops
    omega0 = 800.0
    emf = math.sqrt(3.0) * MOTOR.p * MOTOR.psi_p * omega0
    assert emf > 48.0
    safety = SafetyParams(safe_state=SafeState.FREEWHEEL)
    runs = {}
    for name, dc in (("ideal", None),
                     ("link", DcLinkParams(capacitance=200e-6, r_source=0.05))):
        emu = _emulator(dc, safety=safety, j_rotor=1.0)  # J large: omega stays ~constant
        emu.plant.f[12] = omega0  # layout.OMEGA
        for _ in range(800):
            emu.step(GateCommand(counter=0, vector=0, enable=False))
        runs[name] = emu.log
    ideal, link = runs["ideal"], runs["link"]
    assert np.all(np.asarray(ideal.u_dc) == 48.0)
    u = np.asarray(link.u_dc)
    assert u[-1] > 48.0 + 0.5 * (emf - 48.0)  # charged by the rectified back-EMF
    # charged through the motor's inductance, the link may overshoot the EMF peak (an LC
    # charged by a step from 48 V to the EMF reaches at most twice the step), and the
    # diodes keep what it reached
    assert u.max() <= 2.0 * emf - 48.0
    assert np.all(np.diff(u) >= 0.0)
    tail = slice(700, None)
    peak = np.max(np.abs([ideal.i_a, ideal.i_b, ideal.i_c]), axis=0)
    peak_link = np.max(np.abs([link.i_a, link.i_b, link.i_c]), axis=0)
    assert peak[tail].max() > 5.0  # the diode braking current into the ideal source
    assert peak_link[tail].max() < 0.2 * peak[tail].max()
    assert np.all(np.asarray(link.latch) == int(LatchCause.DISABLE))


def _regen(*, chopper: bool) -> tuple[BenchConfig, object]:
    config = BenchConfig.from_toml(ROOT / "bench_configs" / "servo_heavy_regen_dc_link.toml")
    assert config.dc_link is not None
    if not chopper:
        config = dataclasses.replace(config, dc_link=dataclasses.replace(
            config.dc_link, u_chopper=INF, r_chopper=INF))
    return config, simulate(config)


@pytest.mark.timeout(300)
def test_regeneration_charges_the_link_and_the_chopper_holds_it() -> None:
    config, run = _regen(chopper=True)
    dc = config.dc_link
    assert dc is not None
    log = run.plant
    u = np.asarray(log.u_dc)
    t = np.asarray(log.t)
    peak_i = float(np.max(np.abs([log.i_a, log.i_b, log.i_c])))
    # the overhauling load (from 0.15 s) and the braking (from 0.2 s) feed energy back:
    # the link rises above the supply to the chopper's threshold and is held there, at
    # most one period of the largest DC current (a phase current) above it
    assert u[(t > 0.15) & (t < 0.3)].max() >= dc.u_chopper
    assert u.max() <= dc.u_chopper + peak_i * T_S / dc.capacitance + 1e-9
    assert not np.any(np.asarray(log.latch))  # no trip: the cycle completes
    # motoring draws the link below the supply through r_source (a few volts)
    assert u[t < 0.1].min() < 48.0
    assert u[t < 0.1].min() > 48.0 - peak_i * dc.r_source - 1.0


@pytest.mark.timeout(300)
def test_without_a_chopper_regeneration_trips_over_voltage() -> None:
    config, run = _regen(chopper=False)
    dc = config.dc_link
    assert dc is not None
    latch = np.asarray(run.plant.latch)
    u = np.asarray(run.plant.u_dc)
    first = int(np.flatnonzero(latch)[0])
    assert latch[first] == int(LatchCause.OVER_VOLTAGE)
    assert u[first] >= dc.u_trip > u[first - 1]  # latched at the end of the crossing step
    assert 0.15 < first * T_S < 0.2  # during the overhauling load
