"""Plant emulator core: PMSM, two-level inverter, sensors, load (pure, no I/O)."""

from hil.plant.emulator import PlantEmulator, PlantLog
from hil.plant.motor import PmsmPlant
from hil.plant.params import InverterParams, LoadProfile, PmsmParams, SensorParams
from hil.plant.pmsm import PlantState

__all__ = [
    "InverterParams",
    "LoadProfile",
    "PlantEmulator",
    "PlantLog",
    "PlantState",
    "PmsmParams",
    "PmsmPlant",
    "SensorParams",
]
