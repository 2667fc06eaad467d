"""Start a fresh bench per run, in the mode the session was asked for, and load its outputs.

*offline* runs the closed loop in this process (``hil simulate``'s code path);
*lockstep* and *realtime* start ``hil bench`` as a child (a fresh embedded hub on a free
port for ``interface = "auto"``, or the bus given on the command line), so every run is the
real two-process bench on the real DBC. Outputs go to the run's artefacts folder.
"""

from __future__ import annotations

import enum
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hil.testing.result import BenchRun

if TYPE_CHECKING:
    from collections.abc import Callable

    from hil.testing.response import ResponseRun


class HilMode(enum.Enum):
    """Where a test's runs go."""

    OFFLINE = "offline"
    """The offline twin, in-process (no bus)."""
    LOCKSTEP = "lockstep"
    """Plant and firmware processes on a bus, one control period per command frame."""
    REALTIME = "realtime"
    """Plant and firmware processes on a bus, on the wall clock (T_s * time_scale)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class HilOptions:
    """The session's ``--hil-*`` options."""

    mode: HilMode = HilMode.OFFLINE
    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    fd: bool = False
    data_bitrate: int | None = None
    node_id: int | None = None
    arm: bool = False
    artifacts: Path | None = None
    record: bool = True
    """Record the bus of lockstep / real-time runs (``bus.log``, candump format)."""
    plots: bool = True
    timeout_s: float = 600.0

    def bus_args(self) -> list[str]:
        """The bus options as ``hil bench`` takes them."""
        args: list[str] = []
        if self.interface:
            args += ["-i", self.interface]
        if self.channel:
            args += ["-c", self.channel]
        if self.bitrate:
            args += ["-b", str(self.bitrate)]
        if self.fd:
            args.append("--fd")
        if self.data_bitrate:
            args += ["--data-bitrate", str(self.data_bitrate)]
        if self.node_id is not None:
            args += ["--node-id", str(self.node_id)]
        if self.arm:
            args.append("--arm")
        return args


class BenchRunError(RuntimeError):
    """A run could not produce its outputs (bad config, bus failure, ...)."""


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")[:120] or "run"


class HilBench:
    """Factory of bench runs for one test (the ``hil_bench`` fixture).

    Parameters
    ----------
    options : HilOptions
        Mode, bus and artefact options of the session.
    artifacts : Path
        This test's artefacts folder (each run gets a subfolder).
    base : Path
        Folder relative config and scenario paths are resolved against (the test file's).
    on_artifact : callable, optional
        Called as ``on_artifact(key, path)`` for every artefact (the plugin records them
        as JUnit XML properties).
    """

    def __init__(self, options: HilOptions, artifacts: Path, base: Path,
                 on_artifact: Callable[[str, str], None] | None = None) -> None:
        self.options = options
        self.artifacts = artifacts
        self.base = base
        self.on_artifact = on_artifact
        self.runs: list[BenchRun] = []

    @property
    def mode(self) -> HilMode:
        """The mode runs go to."""
        return self.options.mode

    def _path(self, path: str | Path) -> Path:
        p = Path(path)
        return p if p.is_absolute() else (self.base / p).resolve()

    def run(self, config: str | Path, *, scenario: str | Path | None = None,
            duration: float | None = None, seed: int | None = None,
            time_scale: float | None = None, name: str | None = None) -> BenchRun:
        """Run ``config`` (optionally with another scenario file, duration, seed) once.

        Relative paths are taken from the test file's folder. Returns the loaded run;
        raises :class:`BenchRunError` when the run produced no outputs.
        """
        cfg = self._path(config)
        scen = self._path(scenario) if scenario is not None else None
        label = name or _safe(cfg.stem + (f"-{scen.stem}" if scen else ""))
        if any(r.name == label for r in self.runs):
            label = f"{label}-{len(self.runs)}"
        out = self.artifacts / label
        out.mkdir(parents=True, exist_ok=True)
        if self.mode is HilMode.OFFLINE:
            code = self._offline(cfg, scen, duration, seed, out)
        else:
            code = self._bus(cfg, scen, duration, seed, time_scale, out)
        run = BenchRun.load(out, name=label, mode=self.mode.value, exit_code=code)
        if self.options.plots:
            from hil.testing.plots import plot_run  # noqa: PLC0415  (matplotlib: lazily)

            plot_run(run, out / "run.png")
        self.runs.append(run)
        if self.on_artifact is not None:
            self.on_artifact(f"hil_artifacts_{label}", str(out))
            for file in sorted(out.iterdir()):
                if file.is_file():
                    self.on_artifact(f"hil_{label}_{file.name}", str(file))
        return run

    def response(self, config: str | Path, *, inject: str,
                 measure: str | tuple[str, ...] = (),
                 amplitude: float, signal: str = "multisine", f_min_hz: float = 10.0,
                 f_max_hz: float = 1000.0, points: int = 20, offset: float = 0.0,
                 periods: int = 4, name: str | None = None) -> ResponseRun:
        """Measure a frequency response of ``config`` (``hil response``'s measurement, in the
        session's mode): the stimulus at ``inject``, the responses of ``measure``.

        Returns a :class:`~hil.testing.response.ResponseRun` with ``bandwidth_above``,
        ``phase_margin_above`` and ``gain_below``; raises :class:`BenchRunError` when the
        stimulus is refused or the run fails.
        """
        from hil.config import BenchConfig  # noqa: PLC0415
        from hil.errors import BenchError  # noqa: PLC0415
        from hil.response.files import Entry, write_all  # noqa: PLC0415
        from hil.response.measure import measure as run_measurement  # noqa: PLC0415
        from hil.stimuli.stimulus import Stimulus  # noqa: PLC0415
        from hil.testing.response import ResponseRun  # noqa: PLC0415

        cfg = self._path(config)
        signals = (tuple(s.strip() for s in measure.split(",") if s.strip())
                   if isinstance(measure, str) else tuple(measure))
        label = name or _safe(f"{cfg.stem}-{inject}-response")
        out = self.artifacts / label
        try:
            stim = Stimulus(point=inject, signal=signal, amplitude=amplitude, offset=offset,
                            f_min_hz=f_min_hz, f_max_hz=f_max_hz, points=points,
                            periods=periods)
            m = run_measurement(BenchConfig.from_toml(cfg), stim, signals, out / "run",
                                mode=self.mode.value, bench_args=self.options.bus_args())
            figures = write_all(out, [Entry(label, m)], figure=self.options.plots)
        except (BenchError, ValueError) as exc:
            raise BenchRunError(str(exc)) from exc
        if self.on_artifact is not None:
            self.on_artifact(f"hil_artifacts_{label}", str(out))
        return ResponseRun(label, self.mode.value, m, out, figures)

    def _offline(self, cfg: Path, scen: Path | None, duration: float | None,
                 seed: int | None, out: Path) -> int:
        from hil.config import BenchConfig  # noqa: PLC0415
        from hil.errors import BenchError  # noqa: PLC0415
        from hil.report.metrics import compute_metrics  # noqa: PLC0415
        from hil.report.outputs import write_run  # noqa: PLC0415
        from hil.runtime.offline import simulate  # noqa: PLC0415

        try:
            config = BenchConfig.from_toml(cfg)
            if scen is not None:
                config = config.with_scenario(scen)
            if duration is not None:
                config = config.with_duration(duration)
            if seed is not None:
                config = config.with_seed(seed)
        except BenchError as exc:
            raise BenchRunError(str(exc)) from exc
        result = simulate(config)
        metrics = compute_metrics(config, result.plant, result.samples, result.firmware,
                                  result.loop_wall_s)
        write_run(out, config, metrics, result.plant, result.samples, result.firmware)
        return 0

    def _bus(self, cfg: Path, scen: Path | None, duration: float | None, seed: int | None,  # noqa: PLR0917
             time_scale: float | None, out: Path) -> int:
        cmd = [sys.executable, "-m", "hil.cli.main", "bench", str(cfg), "--out", str(out),
               "--mode", self.mode.value, "--no-progress", *self.options.bus_args()]
        if scen is not None:
            cmd += ["--scenario", str(scen)]
        if duration is not None:
            cmd += ["--duration", repr(duration)]
        if seed is not None:
            cmd += ["--seed", str(seed)]
        if time_scale is not None:
            cmd += ["--time-scale", repr(time_scale)]
        if self.options.record:
            cmd += ["--log", str(out / "bus.log")]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False,
                              timeout=self.options.timeout_s, env=dict(os.environ))
        (out / "bench.stderr.txt").write_text(proc.stderr, encoding="utf-8")
        if proc.returncode not in (0, 1) or not (out / "trace.npz").exists():
            tail = "\n".join(proc.stderr.strip().splitlines()[-12:])
            raise BenchRunError(f"`{' '.join(cmd)}` exited {proc.returncode}:\n{tail}")
        return proc.returncode
