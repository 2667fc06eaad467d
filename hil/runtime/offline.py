"""The offline closed loop: plant emulator and firmware model called directly.

It is the twin of a lockstep bench run: the same :class:`PlantEmulator`, the same
firmware, the same integer measurements and commands, only without the bus.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.config import ControllerKind
from firmware_model.firmware import build_firmware
from hil.plant.emulator import PlantEmulator, PlantLog
from hil.runtime.records import FirmwareRecord

if TYPE_CHECKING:
    from hil.config import BenchConfig
    from hil.plant.pmsm import SampleLog

ProgressCallback = Callable[[int, int], None]
"""Called as ``progress(done_steps, total_steps)`` every few hundred steps."""

PROGRESS_EVERY = 500


@dataclass(frozen=True, slots=True)
class RunResult:
    """Everything a run produced: plant rows and samples, firmware record, wall time."""

    config: BenchConfig
    plant: PlantLog
    samples: SampleLog
    firmware: FirmwareRecord
    loop_wall_s: float


def build_plant(config: BenchConfig) -> PlantEmulator:
    """The plant emulator of a config, with its noise generator seeded from the scenario."""
    return PlantEmulator(
        config.motor,
        config.inverter,
        config.sensors,
        config.scenario.load,
        control_period=config.control_period,
        pwm=config.firmware.kind is ControllerKind.FOC,
        actuation_delay_steps=config.timing.actuation_delay_steps,
        rng=np.random.default_rng(config.scenario.seed),
    )


def simulate(config: BenchConfig, progress: ProgressCallback | None = None) -> RunResult:
    """Run the scenario of ``config`` offline and return what it produced."""
    plant = build_plant(config)
    firmware = build_firmware(config.firmware)
    record = FirmwareRecord()
    steps = config.steps
    clock = time.perf_counter_ns
    append = record.append
    fw_step = firmware.step
    plant_step = plant.step
    start = time.perf_counter()
    meas = plant.start()
    for k in range(steps):
        t0 = clock()
        command = fw_step(meas)
        t1 = clock()
        append(firmware.log, t1 - t0)
        meas = plant_step(command)
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k, steps)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(steps, steps)
    return RunResult(config=config, plant=plant.log, samples=plant.plant.samples,
                     firmware=record, loop_wall_s=wall)
