"""One figure per run for the artefacts: position and its error, speed, load torque."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path

    from hil.testing.result import BenchRun


def plot_run(run: BenchRun, path: Path) -> Path:
    """Write ``path`` (PNG): four panels over the run's time axis."""
    import matplotlib as mpl  # noqa: PLC0415

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    t = run.signal("t")
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax = axes[0]
    ax.plot(t, run.signal("theta_ref"), label="theta_ref")
    ax.plot(t, run.signal("theta"), label="theta", lw=0.8)
    ax.set_ylabel("rad")
    ax.legend(loc="best")
    axes[1].plot(t, run.signal("position_error") * 1e3)
    axes[1].set_ylabel("pos. error (mrad)")
    axes[2].plot(t, run.signal("omega_ref"), label="omega_ref")
    axes[2].plot(t, run.signal("omega"), label="omega", lw=0.8)
    axes[2].set_ylabel("rad/s")
    axes[2].legend(loc="best")
    axes[3].plot(t, run.signal("t_load"), label="t_load")
    axes[3].plot(t, run.signal("t_load_hat"), label="t_load_hat", lw=0.8)
    axes[3].set_ylabel("N*m")
    axes[3].set_xlabel("t (s)")
    axes[3].legend(loc="best")
    for tr in run.transitions:
        for a in axes:
            a.axvline(tr["t_s"], color="grey", lw=0.5, ls="--")
    fig.suptitle(f"{run.name} ({run.mode})")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
