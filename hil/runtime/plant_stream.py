"""The plant's records streamed into its ``--out`` folder (:class:`PlantStream`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hil.plant import layout as lay
from hil.runtime.rt import normal_priority
from hil.store.records import (
    PLANT_ROWS,
    PLANT_SAMPLES,
    PLANT_STATUS,
    TIMING_COLUMNS,
    BackgroundWriter,
    TableWriter,
    counters_dict,
    link_counters_of,
    peak_rss_mib,
    write_status,
)

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import NDArray

    from hil.ending import EndReason
    from hil.plant.emulator import PlantEmulator
    from hil.runtime.node import NodeLink
    from hil.store.records import PlantTiming


class PlantStream:
    """The plant's records streamed into its ``--out`` folder (see :mod:`hil.store.records`).

    :meth:`flush` drains the emulator's rows and samples and the timing samples into
    append-only tables and rewrites ``plant_status.json``; memory stays flat and a
    plant killed outright leaves every step up to its last flush.
    """

    def __init__(self, out: Path) -> None:
        self.rows = TableWriter(out / PLANT_ROWS, lay.ROW_WIDTH)
        self.samples = TableWriter(out / PLANT_SAMPLES, lay.SAMPLE_WIDTH)
        self.timing = {name: TableWriter(out / f"plant_{name}.f64", 1)
                       for name in TIMING_COLUMNS}
        self.status_path = out / PLANT_STATUS
        self.background = BackgroundWriter("plant-writer", on_start=normal_priority)

    def close(self) -> None:
        """Finish the writes handed to the background, close every table."""
        try:
            self.background.close()
        finally:
            for writer in (self.rows, self.samples, *self.timing.values()):
                writer.close()

    def flush(self, emulator: PlantEmulator, timing: PlantTiming,
              link: NodeLink, ended_by: EndReason | None, error: str | None, *,
              background: bool) -> None:
        """Drain ``emulator``'s rows and samples and ``timing``'s samples into the tables
        and rewrite ``plant_status.json`` (in the background writer with ``background``)."""
        tables: list[tuple[TableWriter, NDArray[np.float64]]] = []
        if emulator.started:
            rows, samples = emulator.drain()
            tables += [(self.samples, samples), (self.rows, rows)]
        for name, writer in self.timing.items():
            values = getattr(timing, name)
            if values:
                tables.append((writer, np.asarray(values, dtype=np.float64).reshape(-1, 1)))
                values.clear()
        timing.cycles = emulator.steps
        timing.link = link_counters_of(link.receiver.stats)
        status = {
            "leg_transitions": emulator.leg_transitions if emulator.started else 0,
            "plant_intervals": emulator.intervals,
            "deadline_misses": timing.deadline_misses,
            "stale_commands": timing.stale_commands,
            "watchdog_tick": timing.watchdog_tick,
            "last_answered": timing.last_answered,
            "dropped_on_purpose": timing.dropped_on_purpose,
            "missed_ticks": list(timing.missed_ticks),
            "deadline_miss_ticks": list(timing.deadline_miss_ticks),
            "loop_cpu_s": timing.loop_cpu_s,
            "loop_wall_s": timing.loop_wall_s,
            "cycles": timing.cycles,
            "link": counters_dict(timing.link),
            "second_sender": dict(link.receiver.stats.second_sender),
            "state": link.state.name,
            "peak_rss_mib": peak_rss_mib(),
            "ended_by": None if ended_by is None else ended_by.value,
            "error": error,
        }

        def write() -> None:
            for writer, data in tables:
                writer.append(data)
            write_status(self.status_path, {"steps": self.rows.rows,
                                            "samples": self.samples.rows, **status})

        self.background.run(write, background=background)

