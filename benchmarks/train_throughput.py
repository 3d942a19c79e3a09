"""Training throughput on this machine: images/s of a full training step, and of the augmented data pipeline.

    .venv/bin/python benchmarks/train_throughput.py [--img 320 416] [--models yolov5n tia-yolov5n]
        [--batch 8] [--steps 6] [--repeats 3] [--threads 1]

One training step = forward + YOLOv5 loss + backward + SGD step (what ``cropline train`` does per batch, minus
data loading), on a fixed toy batch. Each (model, size) is timed in ``--repeats`` fresh processes, each taking
the median of ``--steps`` steps after one warm-up step; the median over processes is reported, with the ratio
to the first model at the same size measured in the same run (these machines are shared: absolute numbers
swing ±30–50 % between runs, ratios much less). The data pipeline (mosaic, affine, copy-paste, HSV, flips) is
timed the same way in samples/s per loader process.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _step_rate(model_name: str, img: int, batch: int, steps: int, threads: int) -> float:
    import numpy as np
    import torch

    from cropline.engine.loss import LossConfig, YoloLoss
    from cropline.engine.toydata import render_toy_image
    from cropline.engine.train import build_optimizer
    from cropline.models import build_model

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    model = build_model(model_name, num_classes=1, img_size=img).train()
    opt = build_optimizer(model, "SGD", 0.01, 0.937, 5e-4)
    loss_fn = YoloLoss(model.detect.anchors_px, model.detect.strides, 1, LossConfig().scaled(1, 3, img))
    rng = np.random.default_rng(0)
    images, targets = [], []
    for i in range(batch):
        image, xyxy, cls = render_toy_image(rng, img, 20, min_px=img // 24, max_px=img // 12)
        images.append(torch.from_numpy(image[:, :, ::-1].transpose(2, 0, 1).copy()))
        cxcywh = np.column_stack(((xyxy[:, :2] + xyxy[:, 2:]) / 2, xyxy[:, 2:] - xyxy[:, :2])) / img
        targets.append(np.column_stack((np.full(len(cls), i), cls, cxcywh)))
    x = torch.stack(images).float() / 255
    t = torch.from_numpy(np.concatenate(targets)).float()
    times = []
    for k in range(steps + 1):
        tic = time.perf_counter()
        loss, _ = loss_fn(model(x), t)
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        if k:  # the first step pays one-off allocation costs
            times.append(time.perf_counter() - tic)
    return batch / statistics.median(times)


def _data_rate(img: int, samples: int) -> float:
    from cropline.engine.augment import AugmentConfig
    from cropline.engine.data import DetectionDataset
    from cropline.engine.toydata import write_toy_dataset

    with tempfile.TemporaryDirectory() as tmp:
        write_toy_dataset(Path(tmp) / "toy", train=16, size=img, objects=(15, 25), seed=0)
        images = sorted((Path(tmp) / "toy" / "images" / "train").iterdir())
        ds = DetectionDataset(images, img, augment=AugmentConfig(), cache=True)
        ds[(0, 0)]
        tic = time.perf_counter()
        for i in range(samples):
            ds[(1, i % len(ds))]
        return samples / (time.perf_counter() - tic)


def _child(args: argparse.Namespace) -> None:
    if args.child == "data":
        print(json.dumps({"rate": _data_rate(args.img[0], args.steps * args.batch)}))
    else:
        print(json.dumps({"rate": _step_rate(args.child, args.img[0], args.batch, args.steps, args.threads)}))


def _measure(kind: str, img: int, args: argparse.Namespace) -> float:
    rates = []
    for _ in range(args.repeats):
        cmd = [sys.executable, __file__, "--child", kind, "--img", str(img), "--batch", str(args.batch),
               "--steps", str(args.steps), "--threads", str(args.threads)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        rates.append(json.loads(out.strip().splitlines()[-1])["rate"])
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--img", type=int, nargs="+", default=[320, 416])
    parser.add_argument("--models", nargs="+", default=["yolov5n", "tia-yolov5n"])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads per process")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(args)
        return
    results = []
    for img in args.img:
        base = None
        for name in args.models:
            rate = _measure(name, img, args)
            base = base or rate
            results.append({"what": f"train step {name}", "img": img, "images_per_s": rate,
                            "ratio_to_first": rate / base})
            print(f"{name:>12} @ {img}: {rate:6.2f} images/s (x{rate / base:.2f} of {args.models[0]})", flush=True)
        rate = _measure("data", img, args)
        results.append({"what": "augmented data pipeline", "img": img, "images_per_s": rate})
        print(f"{'data':>12} @ {img}: {rate:6.1f} samples/s per loader process", flush=True)
    print(json.dumps({"batch": args.batch, "threads": args.threads, "repeats": args.repeats, "results": results}))


if __name__ == "__main__":
    main()
