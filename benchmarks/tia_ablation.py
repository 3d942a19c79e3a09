"""TIA-YOLOv5 ablation: yolov5n vs tia-yolov5n, and TIA with one addition taken out, over several seeds.

Each (model, seed) is trained with the same recipe (``cropline train``, one torch thread), then validated on the
test split of the grouped split (``cropline val --split test --per-source``: mAP@0.5, per-plot count MAE with
the tiles stitched back). ``--equal-time`` adds yolov5n runs given as many epochs as fit in tia-yolov5n's median
training time (epoch time only, validation excluded), or in ``--time-ratio`` times its own (the per-image ratio
measured side by side by ``benchmarks/train_throughput.py``; runs trained hours apart on a shared machine saw
different loads), so the comparison is at equal epochs *and* at equal wall-clock. Every run is counted: a run that fails is listed as failed, never dropped. Finished runs are
skipped on a rerun (resumable): delete a run's folder to redo it.

    python benchmarks/tia_ablation.py --data runs/datasets/maize_uav/dataset.yaml --epochs 10 --seeds 0 1 2 \\
        --equal-time --out runs/ablation
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

MODELS = ("yolov5n", "tia-yolov5n", "tia-yolov5n-no-transformer", "tia-yolov5n-no-cffi", "tia-yolov5n-no-asff")
CLI = [sys.executable, "-m", "cropline"]


def train_and_val(model: str, seed: int, epochs: int, args: argparse.Namespace, tag: str) -> dict:
    run = args.out / f"{tag}_s{seed}"
    result = {"model": model, "tag": tag, "seed": seed, "epochs": epochs, "run": str(run)}
    done = run / "val" / "metrics.json"
    if not done.is_file():
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        train = CLI + ["train", "--data", str(args.data), "--model", model, "--img", str(args.img),
                       "--epochs", str(epochs), "--batch", str(args.batch), "--nominal-batch", str(args.batch),
                       "--warmup-epochs", "1", "--workers", "0", "--val-every", str(max(epochs, 1)),
                       "--seed", str(seed), "--quiet", "--out", str(run / "train")]
        if (run / "train" / "last.pt").is_file() and not (run / "train" / "best.pt").is_file():
            train = CLI + ["train", "--resume", str(run / "train" / "last.pt"), "--quiet"]
        elif (run / "train").exists():
            train.append("--force")
        p = subprocess.run(train, env=env, capture_output=True, text=True)
        if p.returncode != 0 or not (run / "train" / "best.pt").is_file():
            return {**result, "failed": f"train exit {p.returncode}: {p.stderr.strip().splitlines()[-1:]}"}
        v = subprocess.run(CLI + ["val", "--weights", str(run / "train" / "last.pt"), "--data", str(args.data),
                                  "--split", "test", "--per-source", "--quiet", "--out", str(run / "val"), "--force"],
                           env=env, capture_output=True, text=True)
        if v.returncode != 0:
            return {**result, "failed": f"val exit {v.returncode}: {v.stderr.strip().splitlines()[-1:]}"}
    metrics = json.loads(done.read_text())
    with open(run / "train" / "metrics.csv") as fh:
        seconds = sum(float(r["epoch_seconds"]) for r in csv.DictReader(fh))
    return {**result, "map50": metrics["mAP50"], "plot_mae": metrics.get("plot_count_mae"),
            "plot_rmse": metrics.get("plot_count_rmse"), "plot_bias": metrics.get("plot_count_bias"),
            "train_seconds": seconds}


def summarise(rows: list[dict]) -> list[str]:
    def ms(values: list[float]) -> str:
        if not values:
            return "—"
        sd = statistics.stdev(values) if len(values) > 1 else 0.0
        return f"{statistics.mean(values):.3f} ± {sd:.3f}"

    lines = ["| run | epochs | seeds ok / run | mAP@0.5 (test) | per-plot MAE | per-plot RMSE | train s |",
             "|---|---|---|---|---|---|---|"]
    for tag in dict.fromkeys(r["tag"] for r in rows):
        group = [r for r in rows if r["tag"] == tag]
        ok = [r for r in group if "failed" not in r]
        lines.append(f"| {tag} | {group[0]['epochs']} | {len(ok)} / {len(group)} | {ms([r['map50'] for r in ok])} | "
                     f"{ms([r['plot_mae'] for r in ok])} | {ms([r['plot_rmse'] for r in ok])} | "
                     f"{ms([r['train_seconds'] for r in ok])} |")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="A grouped maize_uav dataset (tiles.csv, counts.csv).")
    ap.add_argument("--models", nargs="+", default=list(MODELS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--img", type=int, default=256)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--equal-time", action="store_true", help="Add yolov5n runs at tia-yolov5n's training time.")
    ap.add_argument("--time-ratio", type=float, default=None,
                    help="tia-yolov5n's training time per image over yolov5n's, measured side by side "
                         "(benchmarks/train_throughput.py); default: the ratio of the runs' median epoch times")
    ap.add_argument("--out", type=Path, default=Path("runs/ablation"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for model in args.models:
        for seed in args.seeds:
            rows.append(train_and_val(model, seed, args.epochs, args, model))
            print(json.dumps(rows[-1]), flush=True)
    if args.equal_time:
        t = {m: [r["train_seconds"] for r in rows if r["model"] == m and "failed" not in r]
             for m in ("yolov5n", "tia-yolov5n")}
        # runs trained at different times saw different loads on a shared machine, so their wall times are not
        # comparable; a ratio measured side by side (--time-ratio) is the fairer budget
        ratio = args.time_ratio
        if ratio is None and t["yolov5n"] and t["tia-yolov5n"]:
            ratio = statistics.median(t["tia-yolov5n"]) / statistics.median(t["yolov5n"])
        if ratio is not None:
            epochs = max(1, round(args.epochs * ratio))
            for seed in args.seeds:
                rows.append(train_and_val("yolov5n", seed, epochs, args, "yolov5n-equal-time"))
                print(json.dumps(rows[-1]), flush=True)
    (args.out / "ablation.json").write_text(json.dumps(rows, indent=2))
    table = summarise(rows)
    (args.out / "ablation.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
