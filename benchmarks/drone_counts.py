"""Per-plot plant counts on maize_uav's grouped split, next to IntegrateNet's 1.62 / 2.28 (MAE / RMSE).

The count is the number of boxes above a score threshold, per tile, stitched back to the plot
(:func:`cropline.engine.plots.count_plots`, as ``cropline val --per-source``). The threshold is a choice, so it
is chosen on the **val** plots (the one with the lowest per-plot MAE over a grid) and then applied once to the
**test** plots; the default 0.25 is reported beside it. Every test plot is counted.

IntegrateNet's numbers are from its own paper on its own held-out plots of the same data; our split (7:2:1 by
plot, seed 0) is not theirs, so the comparison is of the same kind of number, not of the same plots.

    python benchmarks/drone_counts.py --weights weights/yolov5n-maize.pt --data runs/datasets/maize_uav/dataset.yaml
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
    from cropline.detect.yolo import YoloDetector
    from cropline.engine.plots import count_plots

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, default=None, help="Write the results as JSON here.")
    args = ap.parse_args()
    base = YoloDetector.from_checkpoint(args.weights, threads=1, conf_threshold=min(THRESHOLDS))
    cached = Cached(base)
    val = {}
    for t in THRESHOLDS:
        cached.conf = float(t)
        val[float(t)] = count_plots(cached, args.data, "val", progress=False)
    best = min(val, key=lambda t: val[t].mae)
    result = {"weights": args.weights, "data": str(args.data), "threshold_chosen_on_val": best,
              "val_mae_at_chosen": val[best].mae, "val_mae_at_0.25": val[0.25].mae}
    for name, t in (("test_at_chosen", best), ("test_at_0.25", 0.25)):
        cached.conf = t
        c = count_plots(cached, args.data, "test", progress=False)
        result[name] = {"threshold": t, "plots": len(c.plots), "mae": c.mae, "rmse": c.rmse, "bias": c.bias}
    print(json.dumps(result, indent=1))
    print(f"test plots: MAE {result['test_at_chosen']['mae']:.2f} RMSE {result['test_at_chosen']['rmse']:.2f} "
          f"(threshold {best:g}, chosen on val) | at 0.25: MAE {result['test_at_0.25']['mae']:.2f} "
          f"RMSE {result['test_at_0.25']['rmse']:.2f} | IntegrateNet 1.62 / 2.28 (its own split)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
