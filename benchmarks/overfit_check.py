"""Overfitting check: can each model learn 8 synthetic images perfectly? (mAP@0.5 ≥ 0.95 on those images)

    .venv/bin/python benchmarks/overfit_check.py [--models yolov5n tia-yolov5n] [--img 128] [--epochs 300]
        [--optimizer SGD] [--lr0 0.01] [--threads 1]

A trainer, loss or decoder bug usually shows up here first: a correct detector memorises 8 images of green
ellipses with exact boxes (:mod:`cropline.engine.toydata`). No augmentation, batch = nominal batch = 8 (one
optimizer step per epoch), no warmup; the EMA weights are evaluated on the same 8 images every 25 epochs.
Prints each model's mAP@0.5 curve, the first epoch at which it reached the target, and a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from cropline.engine.augment import AugmentConfig
from cropline.engine.toydata import write_toy_dataset
from cropline.engine.train import TrainConfig, train

TARGET_MAP50 = 0.95


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["yolov5n", "tia-yolov5n"])
    parser.add_argument("--img", type=int, default=128)
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--optimizer", choices=["SGD", "AdamW"], default="SGD")
    parser.add_argument("--lr0", type=float, default=0.01)
    parser.add_argument("--val-every", type=int, default=25)
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    summary = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = write_toy_dataset(Path(tmp) / "toy", train=8, size=args.img, same_val=True, seed=0)
        for name in args.models:
            config = TrainConfig(data=str(data), model=name, img_size=args.img, epochs=args.epochs, batch_size=8,
                                 nominal_batch=8, optimizer=args.optimizer, lr0=args.lr0, warmup_epochs=0,
                                 min_warmup_steps=0, workers=0, val_every=args.val_every, checkpoint_every=0,
                                 augment=AugmentConfig.off())
            tic = time.perf_counter()
            result = train(config, Path(tmp) / name, progress=False)
            curve = [(int(r["epoch"]), round(r["val_mAP50"], 4)) for r in result.history if "val_mAP50" in r]
            reached = next((e for e, m in curve if m >= TARGET_MAP50), None)
            summary[name] = {"final_mAP50": result.final_metrics["mAP50"],
                             "final_mAP50-95": result.final_metrics["mAP50-95"],
                             "first_epoch_at_target": reached, "seconds": round(time.perf_counter() - tic, 1),
                             "curve": curve}
            print(f"{name}: mAP@0.5 by epoch {curve}; >= {TARGET_MAP50} from epoch {reached}", flush=True)
    print(json.dumps({"img": args.img, "optimizer": args.optimizer, "lr0": args.lr0, "target": TARGET_MAP50,
                      "models": summary}))


if __name__ == "__main__":
    main()
