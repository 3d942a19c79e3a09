"""Per-plot plant counts on maize_uav's grouped split, next to IntegrateNet's 1.62 / 2.28 (MAE / RMSE).

The count is the number of boxes above a score threshold, per tile, stitched back to the plot
(:func:`cropline.engine.plots.count_plots`, as ``cropline val --per-source``). The threshold is a choice, so it
is chosen on the **val** plots (the one with the lowest per-plot MAE over a grid) and then applied once to the
**test** plots; the default 0.25 is reported beside it. Every test plot is counted. ``--ious`` adds the NMS IoU
to the choice (a grid of score threshold × IoU, both chosen on val; ties go to the lower threshold, then the
IoU listed first).

IntegrateNet's numbers are from its own paper on its own held-out plots of the same data; our split (7:2:1 by
plot, seed 0) is not theirs, so the comparison is of the same kind of number, not of the same plots.

    python benchmarks/drone_counts.py --weights weights/yolov5n-maize.pt --data runs/datasets/maize_uav/dataset.yaml
    python benchmarks/drone_counts.py --weights ... --data ... --ious 0.45 0.3 0.35 0.4 0.5 0.55 0.6
    python benchmarks/drone_counts.py --weights ... --data ... --augment     # test-time flips
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cropline.detect.base import Detections

THRESHOLDS = tuple(np.round(np.arange(0.10, 0.61, 0.025), 3))


class Cached:
    """A detector that runs once per tile at a low threshold and answers later calls at ``self.conf``."""

    def __init__(self, detector) -> None:
        self.detector, self.cache, self.conf = detector, {}, 0.25
        self.names = detector.names

    def __call__(self, image: np.ndarray) -> Detections:
        key = (image.shape, int(image[::7, ::7].sum()))
        if key not in self.cache:
            self.cache[key] = self.detector(image)
        d = self.cache[key]
        keep = d.confidence >= self.conf
        return Detections(d.xyxy_px[keep], d.confidence[keep], d.class_id[keep], d.names)


def main() -> None:
    from cropline.detect.yolo import AUGMENT_FLIPS, YoloDetector
    from cropline.engine.plots import count_plots

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=None, help="Write the results as JSON here.")
    ap.add_argument("--ious", type=float, nargs="+", default=[0.45],
                    help="NMS IoU values to choose among on val (default: predict's 0.45 only)")
    ap.add_argument("--augment", action="store_true",
                    help="test-time flips (predict/val --augment: left-right and up-down, one NMS over all)")
    args = ap.parse_args()
    augment = AUGMENT_FLIPS if args.augment else ()
    cached = {iou: Cached(YoloDetector.from_checkpoint(args.weights, threads=1, conf_threshold=min(THRESHOLDS),
                                                       iou_threshold=iou, augment=augment)) for iou in args.ious}
    val = {}
    for iou in args.ious:
        for t in THRESHOLDS:
            cached[iou].conf = float(t)
            val[(float(t), iou)] = count_plots(cached[iou], args.data, "val", progress=False)
    best_t, best_iou = min(val, key=lambda k: val[k].mae)  # first minimum: lower threshold, then listed IoU
    default = (0.25, args.ious[0])
    result = {"weights": args.weights, "data": str(args.data), "augment": list(augment),
              "threshold_chosen_on_val": best_t,
              "iou_chosen_on_val": best_iou, "ious": args.ious, "val_mae_at_chosen": val[(best_t, best_iou)].mae,
              "val_mae_at_0.25": val[default].mae,
              "val_mae_grid": {f"{t:g}@{iou:g}": c.mae for (t, iou), c in val.items()}}
    for name, (t, iou) in (("test_at_chosen", (best_t, best_iou)), ("test_at_0.25", default)):
        cached[iou].conf = t
        c = count_plots(cached[iou], args.data, "test", progress=False)
        result[name] = {"threshold": t, "iou": iou, "plots": len(c.plots), "mae": c.mae, "rmse": c.rmse,
                        "bias": c.bias}
    print(json.dumps(result, indent=1))
    print(f"test plots: MAE {result['test_at_chosen']['mae']:.2f} RMSE {result['test_at_chosen']['rmse']:.2f} "
          f"(threshold {best_t:g}, IoU {best_iou:g}, chosen on val) | at 0.25: MAE {result['test_at_0.25']['mae']:.2f} "
          f"RMSE {result['test_at_0.25']['rmse']:.2f} | IntegrateNet 1.62 / 2.28 (its own split)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
