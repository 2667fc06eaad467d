"""Fault tests: short configs, and a lockstep run of the real plant and firmware nodes on an
in-process python-can ``virtual`` bus (two threads), to keep each run well under a second of
set-up."""

from __future__ import annotations

import threading
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import can
import pytest
from tomltext import set_keys

from hil.link.codec import Codec
from hil.report.outputs import trace_arrays
from hil.runtime.firmware_node import FirmwareNode
from hil.runtime.plant_node import PlantNode
from tests.shipped import config_text, shortened

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy as np

    from hil.config import BenchConfig

ROOT = Path(__file__).resolve().parents[2]
CONFIG_DIR = ROOT / "bench_configs"


def short_text(name: str, *, duration: float = 0.012) -> str:
    """A paper config cut to ``duration``: a 2 ms start to 60 rad/s, no load step."""
    return shortened(config_text(CONFIG_DIR / f"{name}.toml"), duration=duration, load_at=None)


@pytest.fixture
def short_path(tmp_path: Path) -> Callable[..., Path]:
    """Factory: a shortened copy of a shipped config in tmp_path, with ``keys``
    (``{table: {key: TOML value text}}``) set by :func:`tomltext.set_keys`, then ``extra``
    TOML text appended (for arrays of tables such as ``[[scenario.faults]]``)."""

    def make(name: str = "paper_mpc_position_designed", extra: str = "",
             duration: float = 0.012, keys: dict[str, dict[str, str]] | None = None) -> Path:
        text = short_text(name, duration=duration)
        for table, values in (keys or {}).items():
            text = set_keys(text, table, values)
        path = tmp_path / f"{name}_{uuid.uuid4().hex[:6]}.toml"
        path.write_text(text + extra, encoding="utf-8")
        return path

    return make


@dataclass
class LockstepRun:
    """What an in-process lockstep run left."""

    plant: PlantNode
    firmware: FirmwareNode
    trace: dict[str, np.ndarray]  # type: ignore[type-arg]


def run_lockstep(config: BenchConfig) -> LockstepRun:
    """Plant and firmware nodes on one ``virtual`` channel, each in a thread, lockstep."""
    channel = f"faults-{uuid.uuid4().hex}"
    bus_p = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    bus_f = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        plant = PlantNode(config, bus_p, Codec(), command_timeout=20.0)
        firmware = FirmwareNode(config, bus_f, Codec())
        errors: list[BaseException] = []

        def serve() -> None:
            try:
                firmware.run()
            except BaseException as exc:  # reported by the test
                errors.append(exc)

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        plant.wait_for_firmware()
        plant.run_lockstep(config.steps)
        thread.join(30.0)
        assert not thread.is_alive(), "firmware did not stop"
        assert not errors, errors
    finally:
        bus_p.shutdown()
        bus_f.shutdown()
    record = firmware.record
    record.pad_to(plant.emulator.steps)
    trace = trace_arrays(config, plant.emulator.log, record)
    return LockstepRun(plant=plant, firmware=firmware, trace=trace)
