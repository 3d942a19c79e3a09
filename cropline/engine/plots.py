"""Plant counts per source plot: run the detector on each tile, stitch the tiles back, count, compare.

Datasets cut from larger images by ``cropline dataset build`` (maize_uav: 1 × 4 tiles per drone plot) keep
``tiles.csv`` (each tile's source image and offset) and ``counts.csv`` (each source's true plant count, from
its point labels) beside the dataset YAML. Summing per-tile counts would count a plant cut by a tile border
twice; instead the tile detections are merged across borders with
:func:`cropline.datasets.stitch.stitch_detections` and counted once per plot.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cropline.datasets.formats import load_dataset_yaml
from cropline.datasets.images import read_image_bgr
from cropline.datasets.stitch import stitch_detections
from cropline.datasets.tiling import TileWindows
from cropline.detect.base import Detector
from cropline.engine.evaluate import count_errors
from cropline.errors import InputError


@dataclass(frozen=True)
class PlotCounts:
    """Per-plot counts of one split.

    Attributes:
        plots: source image names. true_counts, predicted_counts: ``(P,)`` int64 plants per plot.
        mae, rmse, bias: plants per plot (bias = mean predicted − true).
    """

    plots: tuple[str, ...]
    true_counts: np.ndarray
    predicted_counts: np.ndarray
    mae: float
    rmse: float
    bias: float

    def as_dict(self) -> dict[str, float]:
        return {"plot_count_mae": self.mae, "plot_count_rmse": self.rmse, "plot_count_bias": self.bias,
                "plots": len(self.plots)}


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        raise InputError("not found; per-plot counts need the tiles.csv and counts.csv that "
                         "`cropline dataset build` writes beside the dataset YAML", path=path)
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def count_plots(detector: Detector, data: str | Path, split: str = "val", *,
                progress: bool = True) -> PlotCounts:
    """Count plants per source plot of ``split`` with ``detector`` (its own confidence threshold applies)."""
    spec = load_dataset_yaml(data)
    root = spec.root
    tiles = [t for t in _read_csv(root / "tiles.csv") if t["tile"].split("/")[0] == split]
    sources = {r["source"]: r for r in _read_csv(root / "counts.csv") if r["split"] == split}
    by_source: dict[str, list[dict[str, str]]] = {}
    for t in tiles:
        by_source.setdefault(t["source"], []).append(t)
    if not by_source:
        raise InputError(f"no tiles of split {split!r} in tiles.csv", path=root / "tiles.csv")
    names, true, pred = [], [], []
    for source in tqdm(sorted(by_source), desc=f"plots ({split})", disable=not progress, leave=False):
        rows = by_source[source]
        info = sources.get(source)
        if info is None:
            raise InputError(f"source {source!r} has no row in counts.csv", path=root / "counts.csv")
        windows = TileWindows(
            np.array([[int(r["x0_px"]), int(r["y0_px"]), int(r["width_px"]), int(r["height_px"])] for r in rows]),
            np.array([int(r["row"]) for r in rows]), np.array([int(r["col"]) for r in rows]),
            (int(info["width_px"]), int(info["height_px"])))
        detections = [detector(read_image_bgr(root / "images" / r["tile"])) for r in rows]
        names.append(source)
        true.append(int(info["points"]))
        pred.append(len(stitch_detections(detections, windows)))
    mae, rmse, bias = count_errors(true, pred)
    return PlotCounts(tuple(names), np.array(true, np.int64), np.array(pred, np.int64), mae, rmse, bias)
