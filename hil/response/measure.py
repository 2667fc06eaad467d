"""One frequency-response measurement: a config, a stimulus, a mode -> responses.

The measurement is a scenario of its own (written to the run folder as
``scenario.toml``): the config's seed, no moves (the drive holds its position, or the
stimulus's offset sets the operating point), the stimulus as ``[[stimuli]]`` and the
duration its analysis windows need. *offline* runs it in this process (``hil
simulate``'s loop, stopped as soon as the measured current reaches ``i_max``);
*lockstep* and *realtime* run ``hil bench CONFIG --scenario scenario.toml`` (plant and
firmware processes on the bus). Either way the analysis reads the run's ``trace.npz``,
so a lockstep measurement and its offline twin give the same bits.

What is measured (trace columns): for ``theta_ref`` / ``omega_ref`` from the total
reference (``theta_ref`` / ``omega_ref`` column, stimulus included) to each signal; for
``i_q_ref`` from the total current reference (``injection_total``); for ``t_load`` from
the true load torque (dynamic compliance); for ``u_q`` and ``i_q_ref`` also the open loop
``L = -(signal before the injection) / (signal after it)`` (``loop``: the current loop
from ``u_q``, the speed loop around the current loop from ``i_q_ref``), from the injected
stimulus (as the firmware computes it) and the total signal (``injection_total``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.errors import CheckFailedError, ConfigError, TransportError
from hil.plant import layout as lay
from hil.response import limits
from hil.response.estimate import Response, closed_loop, open_loop
from hil.runtime.offline import MemorySink
from hil.stimuli.stimulus import Plan, Stimulus, plan, stimulus_values, to_toml

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import NDArray

    from hil.config import BenchConfig
    from hil.runtime.progress import ProgressCallback

SIGNALS = ("theta", "omega", "i_q", "i_d", "theta_hat", "omega_hat")
"""Signals a response can be measured on (trace columns: true states, firmware estimates)."""
LOOP = "loop"
"""The open loop ``L`` of a ``u_q`` injection (a response of its own)."""
LOOP_POINTS = ("i_q_ref", "u_q")
"""Points where the loop broken by the injection is measured too (``loop``: the speed
loop seen from the current reference, the current loop seen from the voltage)."""
MODES = ("offline", "lockstep", "realtime")
_INPUT_COLUMN = {"theta_ref": "theta_ref", "omega_ref": "omega_ref",
                 "i_q_ref": "injection_total", "t_load": "t_load", "u_q": "injection_total"}


class CurrentLimitError(CheckFailedError):
    """The measured current reached ``i_max`` during a measurement (exit 1)."""


@dataclass(frozen=True, slots=True)
class Measurement:
    """What one measurement produced: the responses by signal name and where its run is."""

    config: BenchConfig
    plan: Plan
    responses: dict[str, Response]
    run_dir: Path


def scenario_text(config: BenchConfig, stim: Stimulus, p: Plan) -> str:
    """The measurement's scenario file: the config's seed, the stimulus, its duration."""
    steps = p.steps() + 1
    duration = steps * config.control_period
    return (f"# frequency-response measurement (hil response): {stim.signal} at {stim.point}\n"
            f"duration = {duration!r}\nseed = {config.scenario.seed}\n\n" + to_toml(stim))


def prepare(config: BenchConfig, stim: Stimulus) -> Plan:
    """The stimulus laid out on the config's control period, checked against the limits.

    Raises
    ------
    ConfigError
        A stimulus beyond ``i_max`` or the voltage limit (naming the largest amplitude
        allowed), a point the controller does not have, or frequencies that do not fit.
    """
    try:
        p = plan(stim, config.control_period)
    except ValueError as exc:
        raise ConfigError(f"{config.name}: {exc}") from exc
    why = limits.check(config, p)
    if why is not None:
        raise ConfigError(f"{config.name}: {why}")
    return p


class _GuardSink(MemorySink):
    """Keeps the run in memory and stops it when ``|i_dq|`` reaches ``i_max``."""

    def __init__(self, i_max: float, dt: float) -> None:
        super().__init__()
        self.i_max = i_max
        self.dt = dt
        self._d = lay.ROW_FIELDS.index("i_d")
        self._q = lay.ROW_FIELDS.index("i_q")
        self._t = lay.ROW_FIELDS.index("t")

    def write_chunk(self, rows: NDArray[np.float64], samples: NDArray[np.float64],
                    record: NDArray[np.float64], leg_transitions: int) -> None:
        super().write_chunk(rows, samples, record, leg_transitions)
        current = np.hypot(rows[:, self._d], rows[:, self._q])
        over = np.flatnonzero(current >= self.i_max)
        if len(over):
            j = int(over[0])
            raise CurrentLimitError(
                f"stopped at t = {rows[j, self._t]:.6f} s: the measured current "
                f"|i_dq| = {current[j]:.2f} A reached i_max = {self.i_max:g} A (lower the "
                "amplitude or the frequency range)")


def run_offline(config: BenchConfig, out: Path,
                progress: ProgressCallback | None = None) -> None:
    """Run the measurement's config offline into ``out`` (trace.npz, metrics.json, ...)."""
    from hil.report.metrics import compute_metrics  # noqa: PLC0415  (heavy imports)
    from hil.report.outputs import write_run  # noqa: PLC0415
    from hil.runtime.offline import simulate  # noqa: PLC0415

    sink = _GuardSink(config.firmware.i_max, config.control_period)
    result = simulate(config, progress, sink)
    if result.interrupted:
        raise KeyboardInterrupt
    plant, samples, record = sink.logs()
    record.profile = result.firmware.profile
    record.drive = result.firmware.drive
    metrics = compute_metrics(config, plant, samples, record, result.loop_wall_s)
    write_run(out, config, metrics, plant, samples, record)


def run_bus(config: BenchConfig, scenario: Path, out: Path, mode: str,
            extra: list[str] | None = None) -> None:
    """Run the measurement with ``hil bench`` (plant and firmware processes) into ``out``.

    Raises
    ------
    TransportError
        The bench failed without a trace.
    CurrentLimitError
        The measured current reached ``i_max``.
    """
    if config.path is None:
        raise ConfigError(f"{config.name}: a bus measurement needs a config file")
    cmd = [sys.executable, "-m", "hil.cli.main", "bench", str(config.path), "--scenario",
           str(scenario), "--out", str(out), "--mode", mode, "--no-progress", *(extra or [])]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                          env=dict(os.environ))
    (out / "bench.stderr.txt").write_text(proc.stderr, encoding="utf-8")
    if proc.returncode not in (0, 1) or not (out / "trace.npz").exists():
        tail = "\n".join(proc.stderr.strip().splitlines()[-8:])
        err = ConfigError if proc.returncode == 2 else TransportError
        raise err(f"hil bench exited {proc.returncode}:\n{tail}")
    trace = np.load(out / "trace.npz")
    current = np.hypot(trace["i_d"], trace["i_q"])
    if len(current) and float(np.max(current)) >= config.firmware.i_max:
        j = int(np.argmax(current >= config.firmware.i_max))
        raise CurrentLimitError(
            f"the measured current |i_dq| = {current[j]:.2f} A reached i_max = "
            f"{config.firmware.i_max:g} A at t = {trace['t'][j]:.6f} s")


def analyse(config: BenchConfig, p: Plan, trace: Any, signals: tuple[str, ...]
            ) -> dict[str, Response]:
    """The responses of a measurement's trace, by signal (``loop`` first for ``u_q``)."""
    point = p.stimulus.point
    total = np.asarray(trace[_INPUT_COLUMN[point]], dtype=np.float64)
    out: dict[str, Response] = {}
    try:
        if point in LOOP_POINTS:
            k = np.arange(len(total), dtype=np.float64)
            t_b = (k + config.timing.actuation_delay_steps) * config.control_period
            d = stimulus_values(p.rows, t_b, point)
            out[LOOP] = open_loop(p, d, total)
        for name in signals:
            out[name] = closed_loop(p, total, np.asarray(trace[name], dtype=np.float64))
    except ValueError as exc:
        raise CheckFailedError(f"{config.name}: {exc}") from exc
    return out


def measure(config: BenchConfig, stim: Stimulus, signals: tuple[str, ...], out: Path, *,
            mode: str = "offline", progress: ProgressCallback | None = None,
            bench_args: list[str] | None = None) -> Measurement:
    """Measure the response of ``config`` to ``stim`` on ``signals``; the run goes to
    ``out`` (created), with its ``scenario.toml``.

    Raises
    ------
    ConfigError
        A stimulus refused by the limits, an unknown signal or mode.
    CurrentLimitError
        The current reached ``i_max`` (offline: the run stops there).
    """
    unknown = [s for s in signals if s not in SIGNALS]
    if unknown:
        raise ConfigError(f"--measure: unknown signal(s) {', '.join(unknown)} (one of "
                          f"{', '.join(SIGNALS)})")
    if mode not in MODES:
        raise ConfigError(f"--mode: one of {', '.join(MODES)}, got {mode!r}")
    if not signals and stim.point != "u_q":
        raise ConfigError("--measure: name at least one signal")
    p = prepare(config, stim)
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "scenario.toml"
    scenario.write_text(scenario_text(config, stim, p), encoding="utf-8")
    run_config = config.with_scenario(scenario)
    if mode == "offline":
        run_offline(run_config, out, progress)
    else:
        run_bus(replace(run_config, path=config.path), scenario, out, mode, bench_args)
    with np.load(out / "trace.npz") as trace:
        responses = analyse(run_config, p, trace, signals)
    return Measurement(run_config, p, responses, out)
