"""Tracking and quality metrics of a run (SPEC §5, keys frozen).

Everything but the timing figures is computed from the true plant states sampled
every 5 µs, against the exact reference the firmware executed (the profile of the moves it
received, from its own log) at those instants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.config import ControllerKind
from firmware_model.jit import float_buffer
from firmware_model.ramp import RampGenerator

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from hil.config import BenchConfig
    from hil.plant.emulator import PlantLog
    from hil.plant.pmsm import SampleLog
    from hil.runtime.records import FirmwareRecord


@dataclass(frozen=True, slots=True, kw_only=True)
class MetricWindows:
    """Time windows (s) of the window-based metrics; SPEC §5 defaults."""

    ripple: tuple[float, float] = (0.10, 0.15)
    ripple_mean_width: float = 0.5e-3
    load_estimate: tuple[tuple[float, float], ...] = ((0.17, 0.20), (0.32, 0.35))


def reference_at(config: BenchConfig, t: NDArray[np.float64],
                 firmware: FirmwareRecord | None = None) -> tuple[
        NDArray[np.float64], NDArray[np.float64]]:
    """Exact position and speed references (rad, rad/s) at the instants ``t``.

    The reference the firmware executed (its log's profile of the moves it received)
    when the record has one; else the config's moves.
    """
    if firmware is not None and firmware.profile:
        return ExecutedProfile(firmware.profile).references(t)
    return RampGenerator(config.firmware.moves).references(t)


class ExecutedProfile(RampGenerator):
    """A :class:`RampGenerator` over given segments (the firmware's executed profile)."""

    def __init__(self, segments: list[tuple[float, float, float, float]]) -> None:
        super().__init__(())
        self._segments = tuple(segments)
        self._flat = float_buffer(v for seg in self._segments for v in seg)


def _moving_mean(x: NDArray[np.float64], width: int) -> NDArray[np.float64]:
    """Centred moving mean over ``width`` samples (odd), shrinking at the ends."""
    half = width // 2
    c = np.concatenate(([0.0], np.cumsum(x)))
    idx = np.arange(x.size)
    lo = np.maximum(idx - half, 0)
    hi = np.minimum(idx + half + 1, x.size)
    result: NDArray[np.float64] = (c[hi] - c[lo]) / (hi - lo)
    return result


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def compute_metrics(
    config: BenchConfig,
    plant: PlantLog,
    samples: SampleLog,
    firmware: FirmwareRecord,
    loop_wall_s: float,
    *,
    windows: MetricWindows | None = None,
) -> dict[str, Any]:
    """The ``metrics.json`` dictionary of a run (SPEC §5 keys; NaN becomes null)."""
    w = windows or MetricWindows()
    # an interrupted run may hold a few more plant rows than firmware entries: use both
    steps = min(len(plant.t), len(firmware))
    period = config.control_period
    duration = steps * period
    t = np.asarray(samples.t, dtype=np.float64)
    keep = t <= duration + 1e-12
    t = t[keep]
    i_d = np.asarray(samples.i_d, dtype=np.float64)[keep]
    i_q = np.asarray(samples.i_q, dtype=np.float64)[keep]
    omega = np.asarray(samples.omega, dtype=np.float64)[keep]
    theta = np.asarray(samples.theta, dtype=np.float64)[keep]
    theta_ref, omega_ref = reference_at(config, t, firmware)
    e_theta = theta_ref - theta
    e_omega = omega_ref - omega

    dt = float(np.median(np.diff(t))) if t.size > 1 else period
    width = max(1, round(w.ripple_mean_width / dt)) | 1
    in_ripple = (t >= w.ripple[0]) & (t <= w.ripple[1])
    ripple = math.nan
    if np.count_nonzero(in_ripple) > 1:
        ripple = float(np.std((i_q - _moving_mean(i_q, width))[in_ripple]))

    load_err = math.nan
    if config.firmware.kind is not ControllerKind.FOC:
        tk = np.asarray(plant.t, dtype=np.float64)[:steps]
        hat = np.asarray(firmware.t_load_hat, dtype=np.float64)[:steps]
        true = np.asarray(plant.t_load, dtype=np.float64)[:steps]
        errors = []
        for lo, hi in w.load_estimate:
            sel = (tk >= lo) & (tk <= hi)
            if np.any(sel):
                errors.append(abs(float(np.mean(hat[sel] - true[sel]))))
        if errors:
            load_err = max(errors)

    step_ns = np.asarray(firmware.step_ns, dtype=np.float64)
    step_us = step_ns[step_ns >= 0] / 1e3  # -1: a period without a measurement (lost)
    return {
        "controller": config.firmware.kind.value,
        "sim_time_s": duration,
        "steps": steps,
        "position_error_rms_rad": float(np.sqrt(np.mean(e_theta**2))),
        "position_error_max_rad": float(np.max(np.abs(e_theta))),
        "speed_error_rms_rad_s": float(np.sqrt(np.mean(e_omega**2))),
        "speed_error_max_rad_s": float(np.max(np.abs(e_omega))),
        "iq_ripple_a": _finite_or_none(ripple),
        "id_rms_a": float(np.sqrt(np.mean(i_d**2))),
        "current_peak_a": float(np.max(np.hypot(i_d, i_q))),
        "switching_frequency_hz": plant.leg_transitions / (6.0 * duration),
        "load_torque_estimate_error_nm": _finite_or_none(load_err),
        "firmware_step_median_us": float(np.median(step_us)) if step_us.size else None,
        "loop_wall_s": loop_wall_s,
    }


@dataclass(frozen=True, slots=True)
class LoadStepSettling:
    """How the load estimate followed one load step.

    ``settle_s`` is the time from the step until the estimate's trailing moving mean
    (``mean_width`` s) enters ``+-band`` times the step around the new load and stays
    there for ``hold`` s (None: never within the run).
    """

    t_step: float
    step: float
    settle_s: float | None
    mean_width: float = 0.5e-3
    band: float = 0.05
    hold: float = 10e-3


def load_step_settling(
    t: NDArray[np.float64], t_load_hat: NDArray[np.float64], t_load: NDArray[np.float64],
    *, mean_width: float = 0.5e-3, band: float = 0.05, hold: float = 10e-3,
) -> list[LoadStepSettling]:
    """Settling of the load estimate after every step of the true load (per control step).

    ``t`` (s) with a constant step; ``t_load_hat`` the firmware's estimate and ``t_load``
    the true load (N*m) at those instants. The window of each step ends at the next step
    (or the end of the run), so the estimate must stay ``hold`` s inside the band
    before anything else happens.
    """
    t = np.asarray(t, dtype=np.float64)
    est = np.asarray(t_load_hat, dtype=np.float64)
    true = np.asarray(t_load, dtype=np.float64)
    if t.size < 2:
        return []
    dt = float(t[1] - t[0])
    width = max(1, round(mean_width / dt))
    c = np.concatenate(([0.0], np.cumsum(est)))
    mean = np.full(est.size, np.nan)
    mean[width - 1:] = (c[width:] - c[:-width]) / width  # trailing: only the past
    stay = max(1, round(hold / dt))
    steps = np.nonzero(np.diff(true))[0] + 1
    bounds = [*steps.tolist(), true.size]
    out = []
    for i, k in enumerate(steps.tolist()):
        step = float(true[k] - true[k - 1])
        inside = np.abs(mean - true[k]) <= band * abs(step)
        end = bounds[i + 1]
        settle = None
        # first j in [k, end - stay] from which the next `stay` samples are all inside
        ok = inside[k:end].astype(np.int64)
        if ok.size >= stay:
            run = np.convolve(ok, np.ones(stay, dtype=np.int64), mode="valid")
            hits = np.nonzero(run == stay)[0]
            if hits.size:
                settle = float(t[k + hits[0]] - t[k])
        out.append(LoadStepSettling(t_step=float(t[k]), step=step, settle_s=settle,
                                    mean_width=mean_width, band=band, hold=hold))
    return out


def speed_dip(t: NDArray[np.float64], omega_ref: NDArray[np.float64],
              omega: NDArray[np.float64], window: tuple[float, float]) -> float:
    """Largest ``omega_ref - omega`` (rad/s) inside ``window`` (s): the dip after a load step."""
    t = np.asarray(t, dtype=np.float64)
    sel = (t >= window[0]) & (t <= window[1])
    return float(np.max(np.asarray(omega_ref)[sel] - np.asarray(omega)[sel]))
