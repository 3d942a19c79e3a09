"""DDP check: 2 CPU processes (gloo, launched by torchrun) against one process, same seed and global batch.

    .venv/bin/python benchmarks/ddp_check.py [--epochs 4] [--images 16] [--img 64]

Trains yolov5n on a toy dataset three ways — one process (seed 0), one process (seed 1: the run-to-run noise
a seed change alone causes), and ``torchrun --nproc-per-node 2`` (seed 0, the same global batch split 2 × 4) —
and prints the per-epoch training loss of each, with the DDP − single difference next to the seed-to-seed one.
DDP cannot be bit-identical to one process: each rank's BatchNorm normalises over its own 4 images instead of
all 8. "Within noise" means the DDP difference is of the order of the seed difference or smaller.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from cropline.engine.toydata import write_toy_dataset


def _train_args(data: Path, out: Path, epochs: int, img: int, seed: int) -> list[str]:
    return ["train", "--data", str(data), "--model", "yolov5n", "--img", str(img), "--epochs", str(epochs),
            "--batch", "8", "--nominal-batch", "8", "--workers", "0", "--device", "cpu", "--seed", str(seed),
            "--warmup-epochs", "0", "--val-every", str(epochs), "--checkpoint-every", "0", "--out", str(out),
            "--quiet", "--force"]


def _losses(run: Path) -> list[float]:
    with open(run / "metrics.csv", newline="") as fh:
        return [float(r["train_total"]) for r in csv.DictReader(fh)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=4)
    parser.add_argument("--images", type=int, default=16)
    parser.add_argument("--img", type=int, default=64)
    args = parser.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # torchrun's per-process default; the same for the single runs
    torchrun = str(Path(sys.executable).with_name("torchrun"))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data = write_toy_dataset(root / "toy", train=args.images, val=4, size=args.img, seed=0)
        single = [sys.executable, "-m", "cropline"]
        subprocess.run(single + _train_args(data, root / "single0", args.epochs, args.img, 0), check=True, env=env)
        subprocess.run(single + _train_args(data, root / "single1", args.epochs, args.img, 1), check=True, env=env)
        ddp = [torchrun, "--standalone", "--nproc-per-node", "2", "-m", "cropline"]
        subprocess.run(ddp + _train_args(data, root / "ddp", args.epochs, args.img, 0), check=True, env=env)
        s0, s1, d = _losses(root / "single0"), _losses(root / "single1"), _losses(root / "ddp")
    print(f"{'epoch':>5} {'single seed0':>13} {'single seed1':>13} {'ddp 2x4 seed0':>14} {'|ddp-s0|':>9} "
          f"{'|s1-s0|':>9}")
    for e, (a, b, c) in enumerate(zip(s0, s1, d, strict=True), start=1):
        print(f"{e:>5} {a:13.5f} {b:13.5f} {c:14.5f} {abs(c - a):9.5f} {abs(b - a):9.5f}")
    rel_ddp = [abs(c - a) / a for a, c in zip(s0, d, strict=True)]
    rel_seed = [abs(b - a) / a for a, b in zip(s0, s1, strict=True)]
    print(json.dumps({"max_rel_diff_ddp_vs_single": max(rel_ddp), "max_rel_diff_seed1_vs_seed0": max(rel_seed),
                      "final_loss": {"single_seed0": s0[-1], "single_seed1": s1[-1], "ddp_seed0": d[-1]}}))


if __name__ == "__main__":
    main()
