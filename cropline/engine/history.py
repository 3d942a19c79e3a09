"""The training log: one row of metrics per epoch, written as ``metrics.csv`` and plotted as ``curves.png``.

Both files are rewritten atomically from the whole history after every epoch, so a killed run leaves a complete
CSV of the epochs it finished, and a resumed run continues the same file (the history is kept in ``last.pt``).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

from cropline.fileio import atomic_open, atomic_path

#: Columns of ``metrics.csv``, in order; missing values are written empty.
COLUMNS: tuple[str, ...] = (
    "epoch", "optimizer_steps", "train_box", "train_obj", "train_cls", "train_total", "lr",
    "val_precision", "val_recall", "val_mAP50", "val_mAP50-95", "train_images_per_s", "epoch_seconds",
)


def write_csv(rows: Sequence[dict], path: str | Path) -> Path:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in COLUMNS})
    return Path(path)


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def read_csv(path: str | Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [{k: (float(v) if v not in ("", None) else float("nan")) for k, v in row.items()}
                for row in csv.DictReader(fh)]


def plot_curves(rows: Sequence[dict], path: str | Path) -> Path:
    """Loss terms and validation metrics against epoch, one panel each, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = ("train_box", "train_obj", "train_cls", "lr", "val_precision", "val_recall", "val_mAP50",
              "val_mAP50-95")
    fig, axes = plt.subplots(2, 4, figsize=(14, 6), dpi=100)
    epochs = [r["epoch"] for r in rows]
    for ax, key in zip(axes.flat, panels, strict=True):
        values = [float("nan") if r.get(key) is None else r[key] for r in rows]
        ax.plot(epochs, values, marker=".", lw=1.2)
        ax.set_title(key)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return Path(path)
