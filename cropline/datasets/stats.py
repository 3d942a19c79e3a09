"""Dataset statistics: a summary table per split and a PNG of box sizes and boxes per image.

Box sizes matter for the detector (anchors, input size, tiling); boxes per image for the loss balance and for
counting. Both come from a :class:`~cropline.datasets.check.DatasetScan`, so that ``stats`` and ``check`` see
the same data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cropline.datasets.check import DatasetScan, SplitScan
from cropline.fileio import atomic_path

#: Bins of the histograms (box side in px is binned on a log scale because sizes span 2 decades).
HISTOGRAM_BINS = 40


def summary_table(scan: DatasetScan) -> str:
    """One row per split: images, labelled, background, boxes, boxes/image, median box size, per class."""
    head = (f"{'split':<6} {'images':>7} {'bad':>4} {'labelled':>8} {'empty':>6} {'boxes':>7} {'box/img':>8} "
            f"{'median w×h px':>14}  per class")
    lines = [head, "-" * len(head)]
    for s in scan.splits:
        lines.append(_row(s, scan.names))
    if len(scan.splits) > 1:
        lines.append(_row(_combined(scan.splits), scan.names))
    lines.append(f"label format {scan.label_format}; class names {list(scan.names)} (from {scan.names_from})")
    counts = scan.issue_counts()
    lines.append(f"issues: {scan.errors} errors, {scan.warnings} warnings"
                 + (" — " + ", ".join(f"{k} {v}" for k, v in counts.items()) if counts else ""))
    return "\n".join(lines)


def _row(s: SplitScan, names: tuple[str, ...]) -> str:
    per_img = f"{s.boxes_per_image.mean():.2f}" if len(s.boxes_per_image) else "-"
    med = np.median(s.box_wh_px, axis=0) if s.boxes else None
    size = f"{med[0]:.1f}×{med[1]:.1f}" if med is not None else "-"
    per_class = ", ".join(f"{names[c] if c < len(names) else c}: {n}"
                          for c, n in enumerate(np.bincount(s.box_class, minlength=len(names))) if n)
    return (f"{s.name:<6} {s.images:>7} {s.bad_images:>4} {s.labelled:>8} {s.background:>6} {s.boxes:>7} "
            f"{per_img:>8} {size:>14}  {per_class}")


def _combined(splits: tuple[SplitScan, ...]) -> SplitScan:
    return SplitScan(
        "total", images=sum(s.images for s in splits), bad_images=sum(s.bad_images for s in splits),
        labelled=sum(s.labelled for s in splits), background=sum(s.background for s in splits),
        box_wh_px=np.concatenate([s.box_wh_px for s in splits]),
        box_class=np.concatenate([s.box_class for s in splits]),
        boxes_per_image=np.concatenate([s.boxes_per_image for s in splits]),
        image_wh_px=np.concatenate([s.image_wh_px for s in splits]))


def plot_stats(scan: DatasetScan, path: str | Path, *, title: str = "") -> Path:
    """Write a PNG: box width, box height, width vs height, and boxes-per-image histograms, split by split."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    all_wh = np.concatenate([s.box_wh_px for s in scan.splits])
    lo = max(float(all_wh.min()) if len(all_wh) else 1.0, 0.5)
    hi = max(float(all_wh.max()) if len(all_wh) else 2.0, lo * 2)
    size_bins = np.geomspace(lo, hi, HISTOGRAM_BINS)
    max_count = max((int(s.boxes_per_image.max()) for s in scan.splits if len(s.boxes_per_image)), default=1)
    count_bins = np.arange(-0.5, max_count + 1.5, max(1, (max_count + 1) // HISTOGRAM_BINS))
    for s in scan.splits:
        if s.boxes:
            axes[0, 0].hist(s.box_wh_px[:, 0], bins=size_bins, histtype="step", label=s.name)
            axes[0, 1].hist(s.box_wh_px[:, 1], bins=size_bins, histtype="step", label=s.name)
            axes[1, 0].scatter(s.box_wh_px[:, 0], s.box_wh_px[:, 1], s=3, alpha=0.3, label=s.name)
        if len(s.boxes_per_image):
            axes[1, 1].hist(s.boxes_per_image, bins=count_bins, histtype="step", label=s.name)
    for ax, xlabel in ((axes[0, 0], "box width (px)"), (axes[0, 1], "box height (px)")):
        ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel("boxes")
    axes[1, 0].set_xscale("log")
    axes[1, 0].set_yscale("log")
    axes[1, 0].set_xlabel("box width (px)")
    axes[1, 0].set_ylabel("box height (px)")
    axes[1, 1].set_xlabel("boxes per image")
    axes[1, 1].set_ylabel("images")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend()
    total = sum(s.boxes for s in scan.splits)
    fig.suptitle(title or f"{sum(s.images for s in scan.splits)} images, {total} boxes")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
    return path
