"""Resume check with a real kill: SIGKILL a `cropline train` process mid-epoch, `--resume` it, compare weights.

    .venv/bin/python benchmarks/resume_check.py [--epochs 3] [--images 16] [--img 64]

Runs the same toy training twice: once straight through, once killed with SIGKILL as soon as its ``last.pt``
records a mid-epoch position (after at least one full epoch), then resumed with ``cropline train --resume``.
Prints where the kill landed and whether the final raw and EMA weights of the two runs are bit-identical
(the maximum absolute difference otherwise).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from cropline.engine.toydata import write_toy_dataset


def _args(data: Path, out: Path, epochs: int, img: int) -> list[str]:
    return [sys.executable, "-m", "cropline", "train", "--data", str(data), "--model", "yolov5n", "--img", str(img),
            "--epochs", str(epochs), "--batch", "2", "--nominal-batch", "4", "--workers", "1", "--device", "cpu",
            "--warmup-epochs", "1", "--checkpoint-every", "1", "--val-every", str(epochs), "--out", str(out),
            "--quiet"]


def _position(last: Path) -> tuple[int, int] | None:
    try:
        state = torch.load(last, map_location="cpu", weights_only=True)["training"]
    except Exception:  # not written yet (atomic rename: never half-written)
        return None
    return int(state["epoch"]), int(state["next_batch"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--images", type=int, default=16)
    parser.add_argument("--img", type=int, default=64)
    args = parser.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        data = write_toy_dataset(root / "toy", train=args.images, val=4, size=args.img, seed=0)
        subprocess.run(_args(data, root / "straight", args.epochs, args.img), check=True, env=env)
        proc = subprocess.Popen(_args(data, root / "killed", args.epochs, args.img), env=env)
        killed_at = None
        while proc.poll() is None:
            pos = _position(root / "killed" / "last.pt")
            if pos is not None and pos[0] >= 1 and pos[1] > 0:
                time.sleep(0.3)  # let it run on past the checkpoint, so that work is lost as in a real crash
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                killed_at = pos
                break
            time.sleep(0.05)
        if killed_at is None:
            raise SystemExit("the run finished before it could be killed; use more --images")
        resumed_from = _position(root / "killed" / "last.pt")
        subprocess.run([sys.executable, "-m", "cropline", "train", "--resume", str(root / "killed" / "last.pt"),
                        "--quiet"], check=True, env=env)
        a = torch.load(root / "straight" / "last.pt", weights_only=True)
        b = torch.load(root / "killed" / "last.pt", weights_only=True)
    diffs = {}
    for part, sa, sb in (("raw", a["training"]["model"], b["training"]["model"]),
                         ("ema", a["state_dict"], b["state_dict"])):
        diffs[part] = max(float((sa[k].double() - sb[k].double()).abs().max()) for k in sa)
    print(json.dumps({"killed_after_checkpoint_at_epoch_batch": killed_at, "resumed_from": resumed_from,
                      "max_abs_weight_diff": diffs, "identical": all(v == 0.0 for v in diffs.values())}))


if __name__ == "__main__":
    main()
