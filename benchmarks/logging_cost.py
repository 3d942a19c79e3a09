"""The cost of ``cropline offset --log`` as a share of the frame time, measured side by side in one process.

The same decoded frames go through the ground-plane pipeline in alternating passes, without and with the MCAP
logger (A B A B ...: a drift in the machine's load hits both), each pass with a fresh pipeline and a fresh log
file. Per frame it times the pipeline and, in the logged passes, the logger's ``frame()`` (JPEG encoding, the
annotations' JSON, the chunk write and flush); it reports medians and the ratio, the log's size per frame and
per minute of driving, and the same for the live-server observers' pipeline-side cost (``--serve``: store under
a lock; ``--foxglove`` with no client: nothing encoded).

    python benchmarks/logging_cost.py --drive drive/            # a `cropline synth video` folder
    python benchmarks/logging_cost.py                           # renders a 3 s drive into a temporary folder
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2


def _frames(video: Path, limit: int) -> list:
    cap = cv2.VideoCapture(str(video))
    frames = []
    while len(frames) < limit:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    fps = cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FPS) or 30.0
    return frames, float(fps)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drive", type=Path, help="a `cropline synth video` folder (drive.mp4 + camera.yaml)")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=3, help="A/B pass pairs")
    ap.add_argument("--log-every", type=int, default=1)
    ap.add_argument("--quality", type=int, default=75)
    ap.add_argument("--json", type=Path, help="also write the result here")
    args = ap.parse_args(argv)

    from cropline.detect.factory import build_detector
    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import CSV_COLUMNS, RunSummary, _csv_row, calibrated_pipeline
    from cropline.record.cab import CabDisplay
    from cropline.record.mcap_log import McapLogger, scan_mcap

    tmp = Path(tempfile.mkdtemp(prefix="cropline-logcost-"))
    drive = args.drive
    if drive is None:
        from click.testing import CliRunner

        from cropline.cli import cli

        drive = tmp / "drive"
        r = CliRunner().invoke(cli, ["synth", "video", "--out", str(drive), "--duration-s", "3", "--speed-kmh", "2"])
        if r.exit_code:
            print(r.output, file=sys.stderr)
            return 1
    frames, fps = _frames(drive / "drive.mp4", args.frames)
    camera = load_camera_file(drive / "camera.yaml")
    factory = calibrated_pipeline(camera, build_detector("classical"), PipelineConfig(speed_mps=2 / 3.6))
    h, w = frames[0].shape[:2]

    pipeline_ms = {"plain": [], "logged": []}
    observer_ms = {"mcap": [], "cab": []}
    log_bytes, log_frames, counts = [], [], {}
    for p in range(2 * args.pairs):
        logged = p % 2 == 1
        pipeline, model, _ = factory(w, h)
        info = {"folder": tmp, "width": w, "height": h, "fps": fps, "camera": model, "source": "bench",
                "config": {"speed_mps": 2 / 3.6, "implement_xy_tractor_mm": [0.0, 0.0]}}
        logger = cab = None
        if logged:
            logger = McapLogger(tmp / f"pass{p}.mcap", every=args.log_every, quality=args.quality)
            logger.start(info)
        else:  # the cab display's pipeline-side cost, in the passes without the log (no viewer connected)
            cab = CabDisplay("127.0.0.1", 0)
            cab.start(info)
        for i, img in enumerate(frames):
            t0 = time.perf_counter()
            result = pipeline.process(img, i / fps, i, 0.0, "")
            row = dict(zip(CSV_COLUMNS, _csv_row(result, 0.0), strict=True))
            t1 = time.perf_counter()
            if logger is not None:
                logger.frame(img, result, row)
            if cab is not None:
                cab.frame(img, result, row)
            t2 = time.perf_counter()
            pipeline_ms["logged" if logged else "plain"].append((t1 - t0) * 1000)
            observer_ms["mcap" if logged else "cab"].append((t2 - t1) * 1000)
        summary = RunSummary(source="bench")
        if logger is not None:
            logger.close(summary)
            c = scan_mcap(logger.path)
            log_bytes.append(c.bytes)
            log_frames.append(len(frames))
            counts = dict(c.counts)
        if cab is not None:
            cab.stop()

    med = {k: statistics.median(v) for k, v in pipeline_ms.items()}
    obs = {k: statistics.median(v) for k, v in observer_ms.items()}
    per_frame_bytes = statistics.median(b / n for b, n in zip(log_bytes, log_frames, strict=True))
    out = {
        "frames": len(frames), "pairs": args.pairs, "fps": fps, "log_every": args.log_every, "quality": args.quality,
        "pipeline_ms_p50_plain_passes": med["plain"], "pipeline_ms_p50_logged_passes": med["logged"],
        "mcap_frame_ms_p50": obs["mcap"], "mcap_cost_over_frame_time": obs["mcap"] / med["logged"],
        # with --log-every N > 1 most frames log only their offset: the mean is the cost per frame on average
        "mcap_frame_ms_mean": statistics.fmean(observer_ms["mcap"]),
        "mcap_mean_cost_over_mean_frame_time": statistics.fmean(observer_ms["mcap"])
        / statistics.fmean(pipeline_ms["logged"]),
        "logged_over_plain_frame_time": (med["logged"] + obs["mcap"]) / med["plain"],
        "cab_frame_ms_p50": obs["cab"], "cab_cost_over_frame_time": obs["cab"] / med["plain"],
        "mcap_bytes_per_frame": per_frame_bytes, "mcap_mb_per_minute": per_frame_bytes * fps * 60 / 1e6,
        "mcap_messages_per_pass": counts,
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
