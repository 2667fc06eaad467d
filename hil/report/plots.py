"""Comparison plots in the style of the paper's Figs. 3-7 and a Markdown table."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np
    from numpy.typing import NDArray

    from hil.config import BenchConfig


@dataclass(frozen=True, slots=True)
class RunSeries:
    """The 5 µs true-state series of one run, with its reference, for plotting."""

    label: str
    t: NDArray[np.float64]
    i_d: NDArray[np.float64]
    i_q: NDArray[np.float64]
    omega: NDArray[np.float64]
    theta: NDArray[np.float64]
    theta_ref: NDArray[np.float64]
    omega_ref: NDArray[np.float64]


FIGURES: tuple[tuple[str, str, str], ...] = (
    ("fig3_id", "i_d", "i_d (A)"),
    ("fig4_iq", "i_q", "i_q (A)"),
    ("fig5_speed", "omega", "omega (rad/s)"),
    ("fig6_position", "theta", "theta (rad)"),
    ("fig7_position_error", "e_theta", "theta_ref - theta (rad)"),
)

DETAIL_WINDOWS: dict[str, tuple[float, float]] = {
    "fig3_id": (0.145, 0.160),
    "fig4_iq": (0.145, 0.160),
    "fig5_speed": (0.040, 0.060),
    "fig6_position": (0.195, 0.255),
    "fig7_position_error": (0.140, 0.180),
}
"""Detail views: load step for currents and error, end of ramp for speed, braking."""


def _values(series: RunSeries, key: str) -> NDArray[np.float64]:
    if key == "e_theta":
        return series.theta_ref - series.theta
    value: NDArray[np.float64] = getattr(series, key)
    return value


def plot_comparison(runs: list[RunSeries], out: Path) -> list[Path]:
    """Write one PNG per figure (full cycle + detail view); returns the paths."""
    import matplotlib as mpl  # noqa: PLC0415  (heavy; only the compare command needs it)

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    written = []
    for name, key, ylabel in FIGURES:
        fig, (ax_full, ax_det) = plt.subplots(1, 2, figsize=(12, 4), constrained_layout=True)
        lo, hi = DETAIL_WINDOWS[name]
        for series in runs:
            y = _values(series, key)
            step = max(1, series.t.size // 20000)
            ax_full.plot(series.t[::step], y[::step], lw=0.8, label=series.label)
            sel = (series.t >= lo) & (series.t <= hi)
            ax_det.plot(series.t[sel], y[sel], lw=0.8, label=series.label)
        if key in ("omega", "theta") and runs:
            ref = runs[0].omega_ref if key == "omega" else runs[0].theta_ref
            ax_full.plot(runs[0].t, ref, "k--", lw=0.7, label="reference")
            sel = (runs[0].t >= lo) & (runs[0].t <= hi)
            ax_det.plot(runs[0].t[sel], ref[sel], "k--", lw=0.7, label="reference")
        for ax, title in ((ax_full, "working cycle"), (ax_det, f"detail {lo:.3f}-{hi:.3f} s")):
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
            ax.set_title(title)
            ax.grid(True, alpha=0.3)
        ax_full.legend(fontsize=8)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("position_error_rms_rad", "pos. err RMS (rad)", "{:.3e}"),
    ("position_error_max_rad", "pos. err max (rad)", "{:.3e}"),
    ("speed_error_rms_rad_s", "speed err RMS (rad/s)", "{:.3f}"),
    ("iq_ripple_a", "i_q ripple (A)", "{:.3f}"),
    ("id_rms_a", "i_d RMS (A)", "{:.3f}"),
    ("current_peak_a", "|i| peak (A)", "{:.1f}"),
    ("switching_frequency_hz", "f_sw (Hz)", "{:.0f}"),
    ("load_torque_estimate_error_nm", "T_l est. err (N*m)", "{:.4f}"),
    ("firmware_step_median_us", "fw step (µs)", "{:.1f}"),
)


def markdown_table(rows: list[tuple[BenchConfig, dict[str, Any]]]) -> str:
    """A Markdown table of the main metrics, one row per run."""
    head = "| config | controller | " + " | ".join(c[1] for c in TABLE_COLUMNS) + " |"
    sep = "|" + "---|" * (len(TABLE_COLUMNS) + 2)
    lines = [head, sep]
    for cfg, m in rows:
        cells = []
        for key, _, fmt in TABLE_COLUMNS:
            value = m.get(key)
            cells.append("n/a" if value is None else fmt.format(value))
        lines.append(f"| {cfg.name} | {m['controller']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_series(config: BenchConfig, samples: Any, label: str | None = None) -> RunSeries:
    """The plotting series of one run's 5 µs samples (a ``SampleLog``)."""
    import numpy as np  # noqa: PLC0415

    from hil.report.metrics import reference_at  # noqa: PLC0415

    t = np.asarray(samples.t, dtype=np.float64)
    theta_ref, omega_ref = reference_at(config, t)
    return RunSeries(label=label or config.name, t=t, i_d=np.asarray(samples.i_d),
                     i_q=np.asarray(samples.i_q), omega=np.asarray(samples.omega),
                     theta=np.asarray(samples.theta), theta_ref=theta_ref, omega_ref=omega_ref)
