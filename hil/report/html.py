"""``index.html``: one self-contained report of one or more runs (figures as data URIs).

Sections: summary table, paper-style plots (position, speed, currents, tracking errors,
T̂_l against T_l, every run overlaid), timing (latency histograms and a table), the
fault timeline (``faults`` sections of metrics.json / timing.json, heartbeat fault bits of
a recording), shadow conformance when a run directory holds ``shadow.json``, and notes.
Nothing is fetched: no scripts, no external style sheets, no remote images.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from hil import __version__
from hil.report import response_section
from hil.report.plots import TABLE_COLUMNS

if TYPE_CHECKING:
    from pathlib import Path

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hil.report.sources import RunData

_HTML_LABELS = {"load_torque_estimate_error_nm": "T̂_l err (N·m)"}
"""Where the page labels a column otherwise than the Markdown table (the page shows the hat)."""
METRIC_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("steps", "steps", "{:d}"),
    ("sim_time_s", "sim. time (s)", "{:.3f}"),
    *((key, _HTML_LABELS.get(key, label), fmt) for key, label, fmt in TABLE_COLUMNS),
)
"""The report page's metric columns: (metrics.json key, heading, format); the Markdown
table's (:data:`hil.report.plots.TABLE_COLUMNS`) after the run's length."""

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2em auto;max-width:1100px;
color:#222;line-height:1.4;padding:0 1em}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th:first-child,td:first-child{text-align:left}th{background:#f2f2f2}
img{max-width:100%;height:auto;display:block;margin:.4em 0}
.meta{color:#666;font-size:.9em}.pass{color:#176e2c;font-weight:bold}
.fail{color:#b00020;font-weight:bold}pre{background:#f7f7f7;padding:.6em;overflow-x:auto;
font-size:.8em}
"""


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=96)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _fmt(value: Any, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    try:
        return fmt.format(value)
    except (ValueError, TypeError):
        return html.escape(str(value))


def _figures(runs: list[RunData]) -> list[tuple[str, str, str]]:
    """(section, caption, data URI) of every figure."""
    import matplotlib as mpl  # noqa: PLC0415  (heavy; only the report needs it)

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    out: list[tuple[str, str, str]] = []

    def keep(fig: Figure, ax: Axes, section: str, caption: str, labels: tuple[str, str]) -> None:
        """Label (x, y), grid and legend a one-axes figure, then keep it as a data URI."""
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        out.append((section, caption, _png(fig)))

    def panel(caption: str, rows: list[tuple[str, str, bool]], section: str = "motion") -> None:
        fig, axes = plt.subplots(len(rows), 1, figsize=(10, 2.6 * len(rows)), sharex=True,
                                 constrained_layout=True, squeeze=False)
        for ax, (expr, ylabel, with_ref) in zip(axes[:, 0], rows, strict=True):
            for run in runs:
                s = run.series
                if expr == "t_load_pair":
                    ax.plot(s["t"], s["t_load"], lw=1.2, label=f"{run.label} T_l")
                    ax.plot(s["t"], s["t_load_hat"], "--", lw=0.9, label=f"{run.label} T̂_l")
                    continue
                ax.plot(s["t"], _expr(s, expr), lw=0.9, label=run.label)
                if with_ref:
                    ref = s[expr + "_ref"]
                    ax.plot(s["t"], ref, "--", lw=0.8, color="black",
                            label=f"{run.label} reference" if len(runs) > 1 else "reference")
            ax.set_ylabel(ylabel)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        axes[-1, 0].set_xlabel("t (s)")
        out.append((section, caption, _png(fig)))
        plt.close(fig)

    panel("Position and its reference; position error θ_ref − θ (paper Figs. 6-7)",
          [("theta", "θ (rad)", True), ("e_theta", "θ_ref − θ (rad)", False)])
    panel("Speed and its reference; speed error ω_ref − ω (paper Fig. 5)",
          [("omega", "ω (rad/s)", True), ("e_omega", "ω_ref − ω (rad/s)", False)])
    panel("q and d currents, true plant states (paper Figs. 3-4)",
          [("i_q", "i_q (A)", False), ("i_d", "i_d (A)", False)])
    panel("Load torque: EKF estimate T̂_l against the true T_l, and its error",
          [("t_load_pair", "T_l, T̂_l (N·m)", False), ("e_t_load", "T̂_l − T_l (N·m)", False)])

    fig, ax = plt.subplots(figsize=(10, 3.2), constrained_layout=True)
    drawn = 0
    for run in runs:
        if run.latency_us is not None and run.latency_us.size:
            hi = float(np.percentile(run.latency_us, 99.5))
            ax.hist(run.latency_us, bins=60, range=(0.0, max(hi, 1.0)), histtype="step",
                    lw=1.2, label=f"{run.label} (recording clock)")
            drawn += 1
        elif run.histogram is not None and len(run.histogram[1]):
            edges, counts = run.histogram
            ax.stairs(counts, edges, lw=1.2, label=f"{run.label} (timing.json)")
            drawn += 1
    if drawn:
        keep(fig, ax, "timing", "Latency histograms (measurement → command, echoed counter)",
             ("measurement → command latency (wall µs)", "frames"))
    plt.close(fig)

    events = [(run.label, e) for run in runs for e in run.faults]
    if events:
        kinds = sorted({f"{label}: {e.kind}" for label, e in events})
        fig, ax = plt.subplots(figsize=(10, 0.5 + 0.45 * len(kinds)), constrained_layout=True)
        end = max((float(r.series["t"][-1]) for r in runs if r.series["t"].size), default=1.0)
        for label, e in events:
            row = kinds.index(f"{label}: {e.kind}")
            width = e.duration_s if e.duration_s > 0 else end / 400
            ax.barh(row, width, left=e.start_s, height=0.6, color="#c0392b")
        ax.set_yticks(range(len(kinds)), kinds, fontsize=8)
        ax.set_xlim(0, end)
        ax.set_xlabel("t (s, simulated)")
        ax.grid(True, axis="x", alpha=0.3)
        out.append(("faults", "Fault timeline", _png(fig)))
        plt.close(fig)

    vec_runs = [r for r in runs if r.vector.size]
    if vec_runs:
        fig, ax = plt.subplots(figsize=(10, 2.8), constrained_layout=True)
        for run in vec_runs:
            t, v = run.vector_t, run.vector
            window = max(1, round(1e-3 / run.control_period)) if run.control_period > 0 else 1
            changes = np.zeros(v.size)
            xor = np.bitwise_xor(v[1:], v[:-1])
            changes[1:] = sum(((xor >> b) & 1) for b in range(3))
            rate = np.convolve(changes, np.ones(window), "same") / (6 * window
                                                                     * run.control_period)
            ax.plot(t, rate / 1e3, lw=0.8, label=run.label)
        keep(fig, ax, "motion", "Switching frequency (leg transitions / 6, 1 ms window)",
             ("t (s)", "f_sw over 1 ms (kHz)"))
        plt.close(fig)
    return out


def _expr(s: dict[str, Any], expr: str) -> Any:
    if expr == "e_theta":
        return s["theta_ref"] - s["theta"]
    if expr == "e_omega":
        return s["omega_ref"] - s["omega"]
    if expr == "e_t_load":
        return s["t_load_hat"] - s["t_load"]
    return s[expr]


def _table(head: list[str], rows: list[list[str]]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


def _timing_rows(runs: list[RunData]) -> list[list[str]]:
    rows = []
    for run in runs:
        t = run.timing
        if t is not None:
            lat, per, comp = (t.get(k) or {} for k in ("latency_us", "period_us", "compute_us"))
            ok = t.get("passed")
            verdict = ('<span class="pass">passed</span>' if ok else
                       '<span class="fail">failed</span>' if ok is not None else "n/a")
            rows.append([html.escape(run.label), html.escape(str(t.get("mode", "?"))),
                         _fmt(lat.get("p50"), "{:.0f}"), _fmt(lat.get("p99"), "{:.0f}"),
                         _fmt(lat.get("max"), "{:.0f}"), _fmt(per.get("p50"), "{:.0f}"),
                         _fmt(comp.get("p50"), "{:.1f}"),
                         _fmt(t.get("deadline_misses"), "{:d}"),
                         _fmt(t.get("frames_lost"), "{:d}"), _fmt(t.get("frames_corrupt"), "{:d}"),
                         verdict])
        elif run.latency_us is not None and run.latency_us.size:
            q = np.percentile(run.latency_us, [50, 99, 100])
            m = run.metrics
            rows.append([html.escape(run.label), "recording", f"{q[0]:.0f}", f"{q[1]:.0f}",
                         f"{q[2]:.0f}", "n/a", "n/a", "n/a", _fmt(m.get("frames_lost"), "{:d}"),
                         _fmt(m.get("frames_corrupt"), "{:d}"), "n/a"])
    return rows


def render_report(runs: list[RunData]) -> str:
    """The whole page as one string."""
    figures = _figures(runs)
    parts: list[str] = []
    title = "HIL bench report: " + ", ".join(r.label for r in runs)
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts.append(f"<h1>{html.escape(title)}</h1><p class='meta'>pmsm-hil-bench {__version__}, "
                 f"{now}; sources: "
                 + ", ".join(f"<code>{html.escape(str(r.source))}</code> ({r.kind})"
                             for r in runs) + "</p>")
    head = ["run", "controller", *(c[1] for c in METRIC_COLUMNS)]
    rows = [[html.escape(r.label), html.escape(str(r.metrics.get("controller", "n/a"))),
             *(_fmt(r.metrics.get(k), f) for k, _, f in METRIC_COLUMNS)] for r in runs]
    parts.append("<h2 id='summary'>Summary</h2>" + _table(head, rows))
    parts.append("<p class='meta'>Errors are reference − true plant state. A recording's "
                 "figures come from its 1 kHz truth and telemetry frames.</p>")
    sections = (("motion", "Tracking"), ("timing", "Timing"), ("faults", "Faults"))
    for key, name in sections:
        body = [f"<figure><img alt='{html.escape(cap)}' src='{uri}'>"
                f"<figcaption>{html.escape(cap)}</figcaption></figure>"
                for sec, cap, uri in figures if sec == key]
        if key == "timing":
            trows = _timing_rows(runs)
            if trows:
                body.append(_table(["run", "mode", "latency p50 (µs)", "p99", "max",
                                    "period p50 (µs)", "compute p50 (µs)", "deadline misses",
                                    "lost", "corrupt", "verdict"], trows))
        if key == "faults":
            events = [[html.escape(r.label), html.escape(e.kind), f"{e.start_s:.6f}",
                       f"{e.duration_s:.6f}", html.escape(e.detail)]
                      for r in runs for e in r.faults]
            if events:
                body.append(_table(["run", "fault", "start (s)", "duration (s)", "detail"],
                                   events))
            for r in runs:
                for src, data in (("metrics.json", r.metrics), ("timing.json", r.timing)):
                    if data and data.get("faults") is not None:
                        body.append(f"<p>{html.escape(r.label)}: <code>faults</code> of "
                                    f"{src}</p><pre>"
                                    + html.escape(json.dumps(data["faults"], indent=1))
                                    + "</pre>")
            if not body:
                body.append("<p>No fault was scheduled or reported in these runs.</p>")
        if body:
            parts.append(f"<h2 id='{key}'>{name}</h2>" + "".join(body))
    responses = [response_section.render(r.label, *r.response) for r in runs if r.response]
    if responses:
        parts.append("<h2 id='response'>Frequency response</h2>" + "".join(responses))
    shadows = [r for r in runs if r.shadow]
    if shadows:
        srows = []
        for r in shadows:
            s = r.shadow or {}
            first = s.get("first_divergence")
            srows.append([html.escape(r.label), _fmt(s.get("agreement"), "{:.6f}"),
                          _fmt(s.get("frames_compared"), "{:d}"),
                          _fmt(s.get("near_ties"), "{:d}"), _fmt(s.get("mismatches"), "{:d}"),
                          "none" if not first else html.escape(
                              f"step {first.get('step')}: {first.get('expected')} vs "
                              f"{first.get('got')}")])
        parts.append("<h2 id='shadow'>Shadow conformance</h2>" + _table(
            ["run", "agreement", "compared", "near-ties", "mismatches", "first divergence"],
            srows))
    notes = [f"<li>{html.escape(r.label)}: {html.escape(n)}</li>" for r in runs for n in r.notes]
    if notes:
        parts.append("<h2 id='notes'>Notes</h2><ul>" + "".join(notes) + "</ul>")
    return ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='viewport' content='width=device-width, initial-scale=1'>"
            "<link rel='icon' href='data:,'>"
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
            + "".join(parts) + "</body></html>\n")


def write_report(runs: list[RunData], out: Path) -> Path:
    """Write ``out/index.html`` atomically; returns its path."""
    page = render_report(runs)
    path = out / "index.html"
    tmp = out / "index.html.tmp"
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path
