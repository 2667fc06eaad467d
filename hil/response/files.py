"""``response.csv``, ``response.json`` and the Bode figure of one or more measurements.

``response.csv``: ``frequency_hz`` and per signal ``<signal>_gain_db``,
``<signal>_phase_deg``, ``<signal>_coherence`` (full float precision, so two runs'
files compare byte for byte); with several runs (configs, amplitudes) a leading ``run``
column names each row's run. ``response.json``: ``bandwidth_hz``, ``peak_gain_db``,
``peak_frequency_hz`` of the first run's first signal (with a ``loop``: also
``gain_margin_db``, ``phase_margin_deg`` and their crossovers), and ``runs``: every run's
figures per signal. Several amplitudes of a nonlinear controller (FCS-MPC) add
``amplitude_spread``: the largest gain and phase differences between them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.response.margins import loop_margins, summary
from hil.response.measure import LOOP
from hil.stimuli.stimulus import UNITS
from hil.store.files import atomic_file, write_json

if TYPE_CHECKING:
    from pathlib import Path

    from hil.response.measure import Measurement

CSV = "response.csv"
JSON = "response.json"
FIGURE = "bode.png"
NONLINEAR_NOTE = ("FCS-MPC is a nonlinear controller (a finite set of voltage vectors, "
                  "a current limit in its cost): its response depends on the stimulus "
                  "amplitude; measure it at several amplitudes (--amplitude A1,A2,...) and "
                  "read the spread")


@dataclass(frozen=True, slots=True)
class Entry:
    """One run of a response command: its label and measurement."""

    label: str
    measurement: Measurement


def _fmt(x: float) -> str:
    return repr(float(x))


def run_figures(entry: Entry) -> dict[str, Any]:
    """The figures of one run: per signal, and the loop's margins."""
    m = entry.measurement
    stim = m.plan.stimulus
    signals = {name: summary(r) for name, r in m.responses.items()}
    out: dict[str, Any] = {
        "label": entry.label, "config": m.config.name,
        "controller": m.config.firmware.kind.value, "point": stim.point,
        "signal": stim.signal, "amplitude": stim.amplitude, "offset": stim.offset,
        "unit": UNITS[stim.point], "sim_time_s": m.plan.steps() * m.plan.dt,
        "signals": signals,
    }
    if LOOP in m.responses:
        out["loop_margins"] = loop_margins(m.responses[LOOP])
    return out


def amplitude_spread(entries: list[Entry]) -> dict[str, Any] | None:
    """Largest gain (dB) and phase (deg) differences between runs of one config at several
    amplitudes, per signal (None with fewer than two amplitudes of a config)."""
    by_config: dict[str, list[Entry]] = {}
    for e in entries:
        by_config.setdefault(e.measurement.config.name, []).append(e)
    out: dict[str, Any] = {}
    for name, group in by_config.items():
        if len({e.measurement.plan.stimulus.amplitude for e in group}) < 2:
            continue
        per: dict[str, Any] = {}
        for sig in group[0].measurement.responses:
            gains = np.array([e.measurement.responses[sig].gain_db for e in group])
            phases = np.array([e.measurement.responses[sig].phase_deg for e in group])
            per[sig] = {"gain_db_max": float(np.max(np.ptp(gains, axis=0))),
                        "phase_deg_max": float(np.max(np.ptp(phases, axis=0)))}
        out[name] = {"amplitudes": [e.measurement.plan.stimulus.amplitude for e in group],
                     "signals": per}
    return out or None


def write_csv(path: Path, entries: list[Entry]) -> None:
    """``response.csv`` of the runs (a ``run`` column with more than one)."""
    many = len(entries) > 1
    signals = list(entries[0].measurement.responses)
    head = ["run"] if many else []
    head += ["frequency_hz"] + [f"{s}_{c}" for s in signals
                                for c in ("gain_db", "phase_deg", "coherence")]
    lines = [",".join(head)]
    for e in entries:
        rs = e.measurement.responses
        f = rs[signals[0]].frequency_hz
        for i in range(len(f)):
            cells = [e.label] if many else []
            cells.append(_fmt(f[i]))
            for s in signals:
                r = rs[s]
                cells += [_fmt(r.gain_db[i]), _fmt(r.phase_deg[i]), _fmt(r.coherence[i])]
            lines.append(",".join(cells))
    with atomic_file(path) as handle:
        handle.write(("\n".join(lines) + "\n").encode())


def response_json(entries: list[Entry]) -> dict[str, Any]:
    """The content of ``response.json``."""
    runs = [run_figures(e) for e in entries]
    first = runs[0]
    signal = next(iter(first["signals"]))
    head = first["signals"][signal if signal != LOOP or len(first["signals"]) == 1
                            else list(first["signals"])[1]]
    data: dict[str, Any] = {
        "point": first["point"], "unit": first["unit"], "signal": first["signal"],
        "bandwidth_hz": head["bandwidth_hz"], "peak_gain_db": head["peak_gain_db"],
        "peak_frequency_hz": head["peak_frequency_hz"],
    }
    if "loop_margins" in first:
        data.update(first["loop_margins"])
    data["runs"] = runs
    spread = amplitude_spread(entries)
    if spread is not None:
        data["amplitude_spread"] = spread
    if any(r["controller"] != "foc" for r in runs):
        data["note"] = NONLINEAR_NOTE
    return data


def bode_figure(path: Path, entries: list[Entry], title: str = "") -> None:
    """Gain, phase and coherence of every run and signal overlaid (PNG)."""
    import matplotlib  # noqa: PLC0415  (only to draw)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (ax_g, ax_p, ax_c) = plt.subplots(3, 1, figsize=(8, 8), sharex=True,
                                           gridspec_kw={"height_ratios": [3, 3, 1]})
    for e in entries:
        for sig, r in e.measurement.responses.items():
            label = f"{e.label}: {sig}"
            ax_g.semilogx(r.frequency_hz, r.gain_db, marker=".", label=label)
            ax_p.semilogx(r.frequency_hz, r.phase_deg, marker=".")
            ax_c.semilogx(r.frequency_hz, r.coherence, marker=".")
    ax_g.axhline(-3.0, color="grey", lw=0.8, ls="--")
    ax_g.set_ylabel("gain, dB")
    ax_p.set_ylabel("phase, deg")
    ax_c.set_ylabel("coherence")
    ax_c.set_ylim(0, 1.05)
    ax_c.set_xlabel("frequency, Hz")
    for ax in (ax_g, ax_p, ax_c):
        ax.grid(True, which="both", alpha=0.3)
    ax_g.legend(fontsize=7)
    ax_g.set_title(title)
    fig.tight_layout()
    with atomic_file(path) as handle:
        fig.savefig(handle, format="png", dpi=110)
    plt.close(fig)


def write_all(out: Path, entries: list[Entry], *, figure: bool = True) -> dict[str, Any]:
    """Write ``response.csv``, ``response.json`` (and ``bode.png``) into ``out``; returns
    the JSON content."""
    write_csv(out / CSV, entries)
    data = response_json(entries)
    write_json(out / JSON, data)
    if figure:
        stim = entries[0].measurement.plan.stimulus
        bode_figure(out / FIGURE, entries, f"{stim.signal} at {stim.point}")
    return data


def describe(data: dict[str, Any]) -> list[str]:
    """Lines that summarise ``response.json`` for the terminal."""
    lines = []
    for run in data["runs"]:
        for sig, s in run["signals"].items():
            if not s["coherence_min"] >= 0.0:  # NaN: the signal did not move at all
                lines.append(f"{run['label']}: {run['point']} -> {sig}: no response at some "
                             "frequencies (the signal did not move: raise the amplitude)")
                continue
            bw = s["bandwidth_hz"]
            lines.append(f"{run['label']}: {run['point']} -> {sig}: bandwidth "
                         f"{'> range' if bw is None else f'{bw:.1f} Hz'}, peak "
                         f"{s['peak_gain_db']:.2f} dB at {s['peak_frequency_hz']:.1f} Hz, "
                         f"coherence >= {s['coherence_min']:.3f}")
        lm = run.get("loop_margins")
        if lm:
            pm, gm = lm["phase_margin_deg"], lm["gain_margin_db"]
            fc = lm["gain_crossover_hz"]
            lines.append(
                f"{run['label']}: loop crossover "
                f"{'not in range' if fc is None else f'{fc:.1f} Hz'}, phase margin "
                f"{'-' if pm is None else f'{pm:.1f} deg'}, gain margin "
                f"{'-' if gm is None else f'{gm:.1f} dB'}")
    if "amplitude_spread" in data:
        for name, s in data["amplitude_spread"].items():
            for sig, v in s["signals"].items():
                lines.append(f"{name}: amplitudes {s['amplitudes']}: {sig} spread up to "
                             f"{v['gain_db_max']:.2f} dB, {v['phase_deg_max']:.1f} deg")
    if "note" in data:
        lines.append(data["note"])
    return lines
