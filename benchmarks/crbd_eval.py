"""CRBD accuracy of the image-space row detector next to TMGEM, its stage costs, and its steadiness on the real video.

Three reports, from one process:

1. **CRDA** on every CRBD image (``../shared/data/crbd``): ours and the shipped TMGEM results, over the straight
   images, the curved ones and all of them, and so again within each of the two interleaved halves (defaults were
   chosen looking at the even-indexed half; the odd-indexed half is the held-out check).
2. **Stage cost** at CRBD's 320×240 and at 640×480 (real video frames resized): vegetation mask, the whole
   classical detector, the row detector; medians over frames, and each stage as a ratio of the detector's time
   *measured in the same run* (these machines are shared and noisy: ratios travel, absolute numbers do not).
3. **Steadiness** on the real maize video (no ground truth there): the frame-to-frame change of the centre row's
   ``u`` at 0.9 of the image height, modulo the row spacing (a relabelled row 0 is not jitter), as a fraction of
   the spacing; and the fraction of frames with rows found above a confidence of 0.05.

    python benchmarks/crbd_eval.py --out runs/bench/crbd_eval.json
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
from _report import emit_json

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
CRBD = DATA / "crbd"
VIDEO = DATA / "maize_video" / "field_rows_856x480_60fps.mp4"


def crda_report() -> dict:
    from cropline.eval.crbd import run_crbd

    report = run_crbd(CRBD, "ours", progress=True)
    scores = report.scores
    halves = {}
    for name, half in (("even_half_tuning", "even"), ("odd_half_held_out", "odd")):
        halves[name] = {"images": report.count(half=half),
                        **{f"{who}_{kind or 'all'}": report.mean(kind, tmgem=who == "tmgem", half=half)
                           for who in ("ours", "tmgem") for kind in ("straight", "curved", None)}}
    wins = float(np.mean([s.crda > s.crda_tmgem for s in scores]))
    return {**report.summary(), **halves, "fraction_of_images_ours_better": wins,
            "ours_seconds_per_image_median": statistics.median(s.seconds for s in scores)}


def video_frames(n: int, step: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(VIDEO))
    frames, i = [], 0
    while len(frames) < n:
        ok, frame = cap.read()
        if not ok:
            break
        if i % step == 0:
            frames.append(frame)
        i += 1
    cap.release()
    return frames


def stage_costs(images: list[np.ndarray], repeats: int) -> dict:
    from cropline.detect.classical import ClassicalDetector, vegetation_mask
    from cropline.rows.image_rows import ImageRowDetector

    detector, rows = ClassicalDetector(), ImageRowDetector()
    masks = [detector.mask(img) for img in images]
    times: dict[str, list[float]] = {"vegetation_mask": [], "classical_detector": [], "image_rows": []}
    for _ in range(repeats):
        for img, mask in zip(images, masks, strict=True):
            for stage, fn, arg in (("vegetation_mask", vegetation_mask, img),
                                   ("classical_detector", detector.analyse, img),
                                   ("image_rows", rows, mask)):
                t = time.perf_counter()
                fn(arg)
                times[stage].append((time.perf_counter() - t) * 1000)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"median_ms": med, "ratio_to_detector": {k: v / med["classical_detector"] for k, v in med.items()},
            "frames": len(images), "repeats": repeats}


def steadiness(frames: list[np.ndarray], fps_step: int) -> dict:
    from cropline.detect.classical import ClassicalDetector
    from cropline.rows.image_rows import ImageRowDetector

    detector, finder = ClassicalDetector(), ImageRowDetector()
    c, d, conf = [], [], []
    for frame in frames:
        rows = finder(detector.mask(frame))
        v = int(0.9 * frame.shape[0])
        c.append(rows.center_u_px[v] if rows is not None else np.nan)
        d.append(rows.spacing_px[v] if rows is not None else np.nan)
        conf.append(rows.confidence if rows is not None else 0.0)
    c, d, conf = np.array(c), np.array(d), np.array(conf)
    step = np.diff(c)
    step = step - np.round(step / d[1:]) * d[1:]
    rel = np.abs(step) / d[1:]
    return {"frames": len(frames), "frame_step": fps_step, "found_fraction": float(np.mean(conf >= 0.05)),
            "confidence_median": float(np.median(conf)), "spacing_px_median": float(np.nanmedian(d)),
            "center_step_over_spacing_median": float(np.nanmedian(rel)),
            "center_step_over_spacing_p90": float(np.nanpercentile(rel, 90)),
            "center_step_px_median": float(np.nanmedian(np.abs(step)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="Write the results as JSON here.")
    parser.add_argument("--frames", type=int, default=274, help="Video frames for the steadiness report.")
    parser.add_argument("--repeats", type=int, default=3, help="Timing rounds over the frames.")
    args = parser.parse_args()
    if not CRBD.is_dir() or not VIDEO.is_file():
        raise SystemExit(f"needs the real data beside the repo: {CRBD} and {VIDEO}")
    result = {"crda": crda_report()}
    from cropline.eval.crbd import list_crbd

    crbd_images = [cv2.imread(str(it.image_path)) for it in list_crbd(CRBD)[::10]]
    video_640 = [cv2.resize(f, (640, 480), interpolation=cv2.INTER_AREA) for f in video_frames(15, 18)]
    result["cost_320x240_crbd"] = stage_costs(crbd_images, args.repeats)
    result["cost_640x480_video"] = stage_costs(video_640, args.repeats)
    result["steadiness_video_856x480"] = steadiness(video_frames(args.frames, 1), 1)
    emit_json(result, args.out)


if __name__ == "__main__":
    main()
