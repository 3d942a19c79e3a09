"""The calibration report: one PNG that shows whether to trust an intrinsic calibration.

Panels: per-view RMS error bars (outlier views that were dropped in red, the verdict thresholds as lines);
the corner coverage map (corners per image cell); the residual vectors of every corner, magnified; one view
before and after undistortion; and the parameters with their standard deviations and the verdict.
Drawn with matplotlib's object API (no pyplot), so nothing global changes.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cropline.calib.intrinsics import IntrinsicsResult
from cropline.calib.verdict import Verdict, VerdictThresholds
from cropline.fileio import atomic_path

# Residual arrows are drawn this many times longer than they are, or longer when residuals are tiny, so that
# the 95th-percentile arrow spans about RESIDUAL_ARROW_FRACTION of the image width.
RESIDUAL_ARROW_FRACTION = 0.05
REPORT_DPI = 100


def _short(name: str) -> str:
    return Path(name.split("#")[0]).stem + (("#" + name.split("#")[1]) if "#" in name else "")


def write_intrinsics_report(result: IntrinsicsResult, verdict: Verdict, path: str | Path, *,
                            preview_grey: np.ndarray | None = None,
                            thresholds: VerdictThresholds = VerdictThresholds()) -> Path:
    """Write the report PNG to ``path`` (atomically). ``preview_grey`` ``(H, W)`` uint8 is one view to undistort."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    w, h = result.intrinsics.size
    fig = Figure(figsize=(16, 9.5), dpi=REPORT_DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    colour = {"good": "tab:green", "acceptable": "tab:orange", "redo": "tab:red"}[verdict.level]
    fig.suptitle(f"Calibration {verdict.level.upper()} — RMS {result.rms_px:.3f} px, {len(result.views)} views, "
                 f"coverage {result.coverage.fraction:.0%}", color=colour, fontsize=14)

    # 1. per-view errors, used and rejected outliers
    ax = axes[0, 0]
    names = [_short(v.name) for v in result.views] + [_short(n) for n in result.outlier_rms_px]
    errors = list(result.per_view_rms_px) + list(result.outlier_rms_px.values())
    colours = ["tab:blue"] * len(result.views) + ["tab:red"] * len(result.outlier_rms_px)
    ax.bar(range(len(errors)), errors, color=colours)
    ax.axhline(result.rms_px, color="k", ls="--", lw=1, label=f"overall RMS {result.rms_px:.3f}")
    ax.axhline(thresholds.rms_good_px, color="tab:green", lw=1, label=f"good < {thresholds.rms_good_px:g}")
    ax.axhline(thresholds.rms_redo_px, color="tab:red", lw=1, label=f"redo > {thresholds.rms_redo_px:g}")
    ax.set_xticks(range(len(errors)), names, rotation=90, fontsize=7)
    ax.set_ylabel("RMS reprojection error (px)")
    ax.set_title("Per-view error (red: dropped as outlier)")
    ax.legend(fontsize=8)

    # 2. coverage
    ax = axes[0, 1]
    counts = result.coverage.counts
    im = ax.imshow(counts, extent=(0, w, h, 0), cmap="Greens", vmin=0, interpolation="nearest")
    corners = np.concatenate([v.corners_uv_px for v in result.views])
    ax.plot(corners[:, 0], corners[:, 1], ".", ms=1.5, color="tab:blue")
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_title(f"Corner coverage {result.coverage.fraction:.0%} of cells")
    fig.colorbar(im, ax=ax, fraction=0.035, label="corners per cell")

    # 3. residual vectors
    ax = axes[0, 2]
    res = result.residuals_uv_px.reshape(-1, 2)
    mag = np.linalg.norm(res, axis=1)
    p95 = float(np.percentile(mag, 95)) if mag.size else 0.0
    scale = RESIDUAL_ARROW_FRACTION * w / p95 if p95 > 0 else 1.0
    ax.quiver(corners[:, 0], corners[:, 1], res[:, 0] * scale, -res[:, 1] * scale, mag, angles="xy",
              scale_units="xy", scale=1.0, cmap="viridis", width=0.003)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    ax.set_title(f"Residuals ×{scale:.0f} (95th pct {p95:.2f} px)")

    # 4, 5. one view, raw and undistorted
    for ax in axes[1, :2]:
        ax.set_axis_off()
    if preview_grey is not None:
        intr = result.intrinsics
        new_k, _ = cv2.getOptimalNewCameraMatrix(intr.camera_matrix, intr.dist_coeffs, (w, h), 1.0)
        und = cv2.undistort(preview_grey, intr.camera_matrix, intr.dist_coeffs, None, new_k)
        axes[1, 0].imshow(preview_grey, cmap="gray")
        axes[1, 0].set_title("A view as taken")
        axes[1, 1].imshow(und, cmap="gray")
        axes[1, 1].set_title("Undistorted (all pixels kept): straight edges should look straight")

    # 6. parameters and verdict
    ax = axes[1, 2]
    ax.set_axis_off()
    k, s = result.intrinsics, result.std
    lines = [f"image {w} x {h} px, board {result.board.cols}x{result.board.rows} @ {result.board.square_mm:g} mm",
             f"fx = {k.fx:.2f} ± {s.fx:.2f} px", f"fy = {k.fy:.2f} ± {s.fy:.2f} px",
             f"cx = {k.cx:.2f} ± {s.cx:.2f} px", f"cy = {k.cy:.2f} ± {s.cy:.2f} px"]
    labels = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"]
    for name, value, dev in zip(labels, k.dist_coeffs, s.dist, strict=False):
        lines.append(f"{name} = {value:+.5f} ± {dev:.5f}")
    lines.append("")
    lines.append(f"verdict: {verdict.level.upper()}")
    lines.extend(verdict.findings)
    for tip in verdict.advice:
        lines.append("→ " + tip)
    ax.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace", fontsize=8.5, wrap=True,
            transform=ax.transAxes)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path
