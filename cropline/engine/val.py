"""``cropline val`` as a library call: evaluate a checkpoint on a dataset split and write a report folder.

Report files: ``metrics.json`` (every number below), ``pr_curve.png``, and for point-labelled images
``counts.csv`` (per image, and per group when ``group_regex`` is given — e.g. the tiles of one drone plot).
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from cropline.datasets.formats import load_dataset_yaml
from cropline.detect.nms import NmsConfig
from cropline.engine.data import DetectionDataset, collate
from cropline.engine.evaluate import ValResult, count_errors, group_counts, plot_pr_curve, validate
from cropline.errors import ConfigError
from cropline.fileio import atomic_dir, atomic_open
from cropline.models.checkpoint import load_model


@dataclass(frozen=True)
class ValReport:
    """A validation run.

    Attributes:
        result: the metrics.
        groups: per-group ``(names, true counts, predicted counts)`` when a ``group_regex`` was given.
        group_errors: ``(MAE, RMSE, bias)`` over groups, or ``None``.
        out_dir: the report folder, or ``None`` when nothing was written.
    """

    result: ValResult
    groups: tuple[tuple[str, ...], np.ndarray, np.ndarray] | None
    group_errors: tuple[float, float, float] | None
    out_dir: Path | None

    def summary_dict(self) -> dict:
        out = {k: float(v) for k, v in self.result.as_dict().items()}
        out["images"] = self.result.detection.num_images
        out["targets"] = int(self.result.detection.num_targets.sum())
        if self.group_errors is not None:
            out.update(dict(zip(("group_count_mae", "group_count_rmse", "group_count_bias"), self.group_errors,
                                strict=True)))
            out["groups"] = len(self.groups[0]) if self.groups else 0
        return out


def group_key_function(pattern: str):
    """A function mapping an image stem to its group: the first capture group of ``pattern`` (or the match)."""
    try:
        regex = re.compile(pattern)
    except re.error as exc:
        raise ConfigError(f"not a valid regular expression: {exc}", field="--group-regex") from None

    def key(stem: str) -> str:
        m = regex.search(stem)
        if m is None:
            return stem
        return m.group(1) if m.groups() else m.group(0)

    return key


def run_val(weights: str | Path, data: str | Path, *, split: str = "val", img_size: int | None = None,
            batch_size: int = 16, nms: NmsConfig | None = None, count_conf: float = 0.25,
            group_regex: str | None = None, device: str = "cpu", out_dir: str | Path | None = None,
            force: bool = False, progress: bool = True) -> ValReport:
    """Evaluate ``weights`` on ``split`` of the dataset YAML ``data``; write a report to ``out_dir`` if given."""
    nms = nms or NmsConfig(conf_threshold=0.001, iou_threshold=0.6, max_det=300)
    model, spec = load_model(weights, img_size)
    size = img_size or spec.img_size
    dataset_spec = load_dataset_yaml(data)
    if dataset_spec.nc != spec.num_classes:
        raise ConfigError(f"the dataset has {dataset_spec.nc} classes, the model {spec.num_classes}",
                          path=data, field="nc")
    dataset = DetectionDataset(dataset_spec.images(split), size, num_classes=spec.num_classes, cache=False)
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate, num_workers=0)
    model = model.to(torch.device(device))
    result = validate(model, loader, spec.names, nms, device=device, count_conf=count_conf, progress=progress)
    groups = group_err = None
    if group_regex and result.counting is not None:
        groups = group_counts(result.counting, group_key_function(group_regex))
        group_err = count_errors(groups[1], groups[2])
    report = ValReport(result, groups, group_err, None)
    if out_dir is None:
        return report
    with atomic_dir(out_dir, force=force) as tmp:
        summary = {"weights": str(weights), "data": str(data), "split": split, "img_size": size,
                   "conf_threshold": nms.conf_threshold, "iou_threshold": nms.iou_threshold,
                   "count_conf": count_conf, **report.summary_dict()}
        with atomic_open(tmp / "metrics.json", "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2)
        plot_pr_curve(result.detection, tmp / "pr_curve.png")
        if result.counting is not None:
            _write_counts(tmp / "counts.csv", result.counting.keys, result.counting.true_counts,
                          result.counting.predicted_counts, "image")
        if groups is not None:
            _write_counts(tmp / "group_counts.csv", *groups, "group")
    return ValReport(result, groups, group_err, Path(out_dir))


def _write_counts(path: Path, keys, true, pred, label: str) -> None:
    with atomic_open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([label, "true_count", "predicted_count", "error"])
        for k, t, p in zip(keys, true, pred, strict=True):
            w.writerow([k, int(t), int(p), int(p) - int(t)])
