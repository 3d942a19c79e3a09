"""Kill `cropline offset` at a random frame and count what its folder kept.

For each signal (SIGKILL, SIGTERM, two SIGINTs) and each trial: start a real `cropline offset` subprocess on a
synthetic video, wait for a random number of CSV rows, note how many rows were on disk just before the signal
(``seen``), send it, and read the folder back: rows kept, whether the last row is whole, the marker's "complete",
summary.json's frame count (when the run could write it) and the exit code. "Processed" is the run's own count
(summary.json) when it has one, else the rows present just before the signal (a lower bound).

    python benchmarks/kill_check.py --trials 5
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from cropline.fileio import output_complete


def make_video(path: Path, frames: int) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    for i in range(frames):
        img = np.full((240, 320, 3), (60, 90, 120), np.uint8)
        for col in (80, 160, 240):
            for v in range(10 + (3 * i) % 30, 240, 30):
                cv2.circle(img, (col + int(0.25 * (v - 120)), v), 3 + v // 50, (40, 170, 60), -1)
        writer.write(img)
    writer.release()


def rows(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def trial(video: Path, out: Path, how: str, at_rows: int) -> dict:
    proc = subprocess.Popen([sys.executable, "-m", "cropline", "offset", str(video), "--out", str(out), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    seen = 0
    while proc.poll() is None:
        seen = len(rows(out / "offsets.csv"))
        if seen >= at_rows:
            break
        time.sleep(0.01)
    if how == "SIGKILL":
        proc.kill()
    elif how == "SIGTERM":
        proc.send_signal(signal.SIGTERM)
    else:
        proc.send_signal(signal.SIGINT)
        time.sleep(0.1)  # two signals sent back to back coalesce into one
        proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=120)
    kept = rows(out / "offsets.csv")
    summary = {}
    if (out / "summary.json").exists():
        summary = json.loads((out / "summary.json").read_text())
    processed = summary.get("frames") if summary.get("complete") else None
    return {"signal": how, "exit": proc.returncode, "seen": seen, "kept": len(kept),
            "processed": processed if processed is not None else seen,
            "whole_rows": all(r.get("t_capture_to_handoff_ms") is not None for r in kept),
            "complete": output_complete(out), "video": (out / "annotated.mp4").exists()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    root = Path(tempfile.mkdtemp(prefix="kill_"))
    video = root / "v.avi"
    make_video(video, args.frames)
    print(f"{'signal':8s} {'exit':>5s} {'seen':>5s} {'kept':>5s} {'processed':>9s} {'kept/proc':>9s} "
          f"{'whole':>6s} {'complete':>8s} {'video':>6s}")
    for how in ("SIGKILL", "SIGTERM", "2xSIGINT"):
        for t in range(args.trials):
            r = trial(video, root / f"{how}_{t}", how, rng.randint(5, args.frames // 2))
            frac = r["kept"] / r["processed"] if r["processed"] else float("nan")
            print(f"{r['signal']:8s} {r['exit']:5d} {r['seen']:5d} {r['kept']:5d} {r['processed']:9d} {frac:9.3f} "
                  f"{str(r['whole_rows']):>6s} {str(r['complete']):>8s} {str(r['video']):>6s}")


if __name__ == "__main__":
    main()
