"""``cropline val`` as a library call: evaluate a checkpoint on a dataset split and write a report folder.

Report files: ``metrics.json`` (every number below), ``pr_curve.png``, for point-labelled images ``counts.csv``
(per image), with ``per_source=True`` ``plot_counts.csv`` (per source plot, tiles stitched back:
:mod:`cropline.engine.plots`).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from cropline.datasets.formats import load_dataset_yaml
from cropline.detect.nms import NmsConfig
from cropline.detect.yolo import YoloDetector
from cropline.engine.data import DetectionDataset, collate
from cropline.engine.evaluate import ValResult, plot_f1_curve, plot_pr_curve, validate, validate_detector
from cropline.engine.plots import PlotCounts, count_plots
from cropline.errors import ConfigError
from cropline.fileio import atomic_dir, atomic_open
from cropline.models.checkpoint import load_model


@dataclass(frozen=True)
class ValReport:
    """A validation run.

    Attributes:
        result: the metrics.
        plots: per-plot counts when asked for (``per_source=True``), else ``None``.
        out_dir: the report folder, or ``None`` when nothing was written.
    """

    result: ValResult
    plots: PlotCounts | None
    out_dir: Path | None
    sliced_tile_px: tuple[int, int] | None = None  # the tile size when the images were sliced

    def summary_dict(self) -> dict:
        out = {k: float(v) for k, v in self.result.as_dict().items()}
        out["images"] = self.result.detection.num_images
        out["targets"] = int(self.result.detection.num_targets.sum())
        if self.plots is not None:
            out.update(self.plots.as_dict())
        return out


def run_val(weights: str | Path, data: str | Path, *, split: str = "val", img_size: int | None = None,
            batch_size: int = 16, nms: NmsConfig | None = None, count_nms: NmsConfig | None = None,
            per_source: bool = False, figures: bool = False, mosaic_images: int = 16,
            device: str = "cpu", out_dir: str | Path | None = None, force: bool = False,
            progress: bool = True, slice_mode: str = "auto",
            slice_px: tuple[int, int] | None = None, augment: tuple[str, ...] = ()) -> ValReport:
    """Evaluate ``weights`` on ``split`` of the dataset YAML ``data``; write a report to ``out_dir`` if given.

    mAP uses ``nms`` (default conf 0.001, IoU 0.6); counts use ``count_nms`` (default conf 0.25, IoU 0.45:
    the boxes ``cropline predict`` would report). ``per_source`` also counts plants per source plot (tiles
    stitched back); ``figures`` adds ``f1_curve.png`` and ``predictions.jpg`` (a mosaic of the first
    ``mosaic_images`` images with the counting boxes) to the PR curve.

    ``slice_mode`` (``auto``/``on``/``off``, as ``cropline predict --slice``): images much larger than the
    training images (size recorded in the checkpoint, or ``slice_px``) are cut into tiles like the training
    tiles, detected per tile and stitched back (:class:`~cropline.detect.sliced.SlicedDetector`), so the
    metrics and counts are those of the whole image. ``auto`` does this only when some image of the split is
    more than 1.5x a tile along an axis; the batched letterbox path is used otherwise.

    ``augment``: test-time flips (:class:`~cropline.detect.yolo.YoloDetector`'s ``augment``) for the mAP, the
    counts and the per-plot counts; the images then go one by one through the deployed detector.
    """
    nms = nms or NmsConfig(conf_threshold=0.001, iou_threshold=0.6, max_det=300)
    count_nms = count_nms or NmsConfig()
    model, spec = load_model(weights, img_size)
    size = img_size or spec.img_size
    dataset_spec = load_dataset_yaml(data)
    if dataset_spec.nc != spec.num_classes:
        raise ConfigError(f"the dataset has {dataset_spec.nc} classes, the model {spec.num_classes}",
                          path=data, field="nc")
    images = dataset_spec.require_images(split)
    model = model.to(torch.device(device))
    augment = tuple(augment)
    sliced = _sliced_detectors(model, spec, size, nms, count_nms, device, images, weights, slice_mode, slice_px,
                               augment)
    if sliced is not None:
        result = validate_detector(*sliced, images, spec.names, progress=progress)
    elif augment:
        result = validate_detector(YoloDetector(model, spec.names, size, nms, device, augment=augment),
                                   YoloDetector(model, spec.names, size, count_nms, device, augment=augment),
                                   images, spec.names, progress=progress)
    else:
        dataset = DetectionDataset(images, size, num_classes=spec.num_classes, cache=False)
        loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate, num_workers=0)
        result = validate(model, loader, spec.names, nms, device=device, count_nms=count_nms, progress=progress)
    plot_counts = None
    if per_source:
        detector = YoloDetector(model, spec.names, size, count_nms, device, augment=augment)
        plot_counts = count_plots(detector, data, split, progress=progress)
    tile = tuple(sliced[0].tile_wh_px) if sliced is not None else None
    report = ValReport(result, plot_counts, None, tile)
    if out_dir is None:
        return report
    with atomic_dir(out_dir, force=force) as tmp:
        summary = {"weights": str(weights), "data": str(data), "split": split, "img_size": size,
                   "sliced": sliced is not None,
                   "slice_px": list(sliced[0].tile_wh_px) if sliced is not None else None,
                   "conf_threshold": nms.conf_threshold, "iou_threshold": nms.iou_threshold,
                   "count_conf_threshold": count_nms.conf_threshold, "count_iou_threshold": count_nms.iou_threshold,
                   "augment": list(augment),
                   **report.summary_dict()}
        with atomic_open(tmp / "metrics.json", "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2)
        plot_pr_curve(result.detection, tmp / "pr_curve.png")
        if figures:
            plot_f1_curve(result.detection, tmp / "f1_curve.png")
            detector = YoloDetector(model, spec.names, size, count_nms, device, augment=augment)
            write_mosaic(detector, dataset_spec.require_images(split)[:mosaic_images], tmp / "predictions.jpg")
        if result.counting is not None:
            _write_counts(tmp / "counts.csv", result.counting.keys, result.counting.true_counts,
                          result.counting.predicted_counts, "image")
        if plot_counts is not None:
            _write_counts(tmp / "plot_counts.csv", plot_counts.plots, plot_counts.true_counts,
                          plot_counts.predicted_counts, "plot")
    return ValReport(result, plot_counts, Path(out_dir), tile)


def _sliced_detectors(model, spec, size, nms, count_nms, device, images, weights, slice_mode, slice_px, augment=()):
    """The (mAP, counting) sliced detectors when this split is to be sliced, else ``None``."""
    from cropline.datasets.images import image_size_wh
    from cropline.detect.sliced import SlicedDetector, slicing_tile_px

    tile = slicing_tile_px(weights, slice_mode, tuple(slice_px) if slice_px else None)
    if tile is None:
        return None
    detectors = tuple(SlicedDetector(YoloDetector(model, spec.names, size, n, device, augment=augment), tile,
                                     mode=slice_mode)
                      for n in (nms, count_nms))
    if slice_mode == "auto" and all(detectors[0].grid(image_size_wh(p)) is None for p in images):
        return None
    return detectors


def _write_counts(path: Path, keys, true, pred, label: str) -> None:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([label, "true_count", "predicted_count", "error"])
        for k, t, p in zip(keys, true, pred, strict=True):
            w.writerow([k, int(t), int(p), int(p) - int(t)])


def write_mosaic(detector, images, path: Path, *, cell_px: int = 320, columns: int = 4) -> Path:
    """A grid of images with the detector's boxes drawn (what a person looks at first), as one JPEG."""
    import cv2
    import numpy as np

    from cropline.datasets.images import read_image_bgr
    from cropline.engine.predict import draw_detections
    from cropline.fileio import atomic_path

    cells = []
    for image_path in images:
        image = read_image_bgr(image_path)
        drawn = draw_detections(image, detector(image))
        scale = cell_px / max(drawn.shape[:2])
        drawn = cv2.resize(drawn, (max(int(drawn.shape[1] * scale), 1), max(int(drawn.shape[0] * scale), 1)))
        cell = np.full((cell_px, cell_px, 3), 40, np.uint8)
        cell[:drawn.shape[0], :drawn.shape[1]] = drawn
        cv2.putText(cell, Path(image_path).name[:40], (4, cell_px - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (255, 255, 255), 1, cv2.LINE_AA)
        cells.append(cell)
    if not cells:
        cells = [np.full((cell_px, cell_px, 3), 40, np.uint8)]
    while len(cells) % columns and len(cells) > columns:
        cells.append(np.full((cell_px, cell_px, 3), 40, np.uint8))
    rows = [np.hstack(cells[i:i + columns]) for i in range(0, len(cells), columns)]
    with atomic_path(path) as tmp:
        cv2.imwrite(str(tmp), np.vstack(rows))
    return path
