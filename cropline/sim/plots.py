"""PNG plots of simulated runs (matplotlib, Agg backend, imported only when a plot is drawn)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from cropline.fileio import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_field_run(run, path: str | Path) -> Path:
    """Three panels over time: implement offset from the row, cylinder position vs setpoint, valve command."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, gridspec_kw={"height_ratios": [3, 3, 1]})
    ax = axes[0]
    ax.plot(run.time_s, run.offset_mm, lw=1, label="implement offset from row")
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("offset (mm)\n+ = right of row")
    ax.set_title(f"{run.loop} loop, {run.speed_kmh:g} km/h, seed {run.seed}: A = {100 * run.accuracy:.1f} %, "
                 f"Eq. 14 T̄ {run.response_mean_s:.2f} s ({run.corrections_done} actions), RMSE {run.rmse_mm:.1f} mm, {run.switches} valve openings",
                 fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(run.time_s, run.position_mm, lw=1, label="cylinder position (true)")
    ax.plot(run.time_s, run.setpoint_mm, lw=0.8, ls="--", label="setpoint")
    ax.set_ylabel("extension (mm)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[2]
    ax.step(run.time_s, run.valve, where="post", lw=0.8)
    ax.set_yticks([-1, 0, 1], ["retract", "neutral", "extend"])
    ax.set_xlabel("time (s)")
    for f in run.fault_checks:
        for a in axes:
            a.axvspan(f.fault.start_s, f.fault.end_s, color="red", alpha=0.12)
    return _save(plt, fig, path)


def plot_step_test(traces: Sequence[tuple[str, np.ndarray, np.ndarray, float]], path: str | Path, title: str) -> Path:
    """Hitch angle over time for each step: ``(label, time_s, angle_deg, target_deg)`` per trace."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 5))
    for label, t, y, target in traces:
        line, = ax.plot(t, y, lw=1, label=label)
        ax.axhline(target, color=line.get_color(), lw=0.5, ls=":")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("hitch angle (deg from 90°)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return _save(plt, fig, path)


def _save(plt, fig, path: str | Path) -> Path:
    """Lay out, write atomically (PNG by suffix), close; returns the path."""
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
