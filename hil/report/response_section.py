"""The report's frequency-response section: what ``hil response`` wrote in a folder
(``response.json``, ``bode.png``) as a table of figures and the Bode figure."""

from __future__ import annotations

import base64
import html
import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

RESPONSE_JSON = "response.json"
BODE_PNG = "bode.png"


def load_response(folder: Path) -> tuple[dict[str, Any], str | None] | None:
    """``(response.json, bode.png as a data URI or None)`` of a ``hil response`` folder, or
    None when ``folder`` is not one."""
    path = folder / RESPONSE_JSON
    if not path.is_file():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    png = folder / BODE_PNG
    uri = ("data:image/png;base64," + base64.b64encode(png.read_bytes()).decode()
           if png.is_file() else None)
    return data, uri


def first_run_dir(folder: Path) -> Path | None:
    """The first measurement's run folder (``runs/LABEL``) of a ``hil response`` folder."""
    runs = sorted(p for p in (folder / "runs").glob("*") if (p / "trace.npz").is_file())
    return runs[0] if runs else None


def _num(value: Any, fmt: str) -> str:
    return "–" if value is None else fmt.format(value)


def render(label: str, data: dict[str, Any], uri: str | None) -> str:
    """The section's HTML for one response folder."""
    rows = []
    for run in data.get("runs", []):
        lm = run.get("loop_margins") or {}
        for sig, s in run["signals"].items():
            rows.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in (
                run["label"], run["controller"], f"{run['point']} → {sig}",
                f"{run['signal']}, {run['amplitude']:g} {run['unit']}",
                _num(s["bandwidth_hz"], "{:.1f}"), _num(s["peak_gain_db"], "{:.2f}"),
                _num(s["peak_frequency_hz"], "{:.1f}"), _num(s["coherence_min"], "{:.3f}"),
                _num(lm.get("gain_crossover_hz") if sig == "loop" else None, "{:.1f}"),
                _num(lm.get("phase_margin_deg") if sig == "loop" else None, "{:.1f}"),
                _num(lm.get("gain_margin_db") if sig == "loop" else None, "{:.1f}"),
            )) + "</tr>")
    head = ("run", "controller", "response", "stimulus", "bandwidth −3 dB (Hz)",
            "peak (dB)", "at (Hz)", "coherence min", "crossover (Hz)", "phase margin (°)",
            "gain margin (dB)")
    table = ("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"
             + "".join(rows) + "</table>")
    parts = [f"<h3>{html.escape(label)}</h3>", table]
    for name, s in (data.get("amplitude_spread") or {}).items():
        for sig, v in s["signals"].items():
            parts.append(f"<p>{html.escape(name)}: amplitudes {s['amplitudes']}: {sig} differs "
                         f"by up to {v['gain_db_max']:.2f} dB and {v['phase_deg_max']:.1f}°</p>")
    if data.get("note"):
        parts.append(f"<p class='meta'>{html.escape(data['note'])}</p>")
    if uri is not None:
        parts.append(f"<figure><img alt='Bode: {html.escape(label)}' src='{uri}'>"
                     f"<figcaption>Bode: {html.escape(label)}</figcaption></figure>")
    return "".join(parts)
