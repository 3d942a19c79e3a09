"""The forward-view (cab camera) detector against the classical one and the drone model, on data it never saw.

Four reports (issue 16's "must show"), each optional:

1. ``--heldout DIR``: a forward dataset rendered with a seed the training never used (``cropline synth
   forward-dataset --seed 99 ...``): mAP@0.5 and per-image count error (boxes at conf 0.25 vs labels) for the
   forward model and the drone model.
2. ``--video``: the real maize video (no calibration; never in training): boxes per frame, frames at the 300-box
   cap, annotated frames to check by eye (``video_frame_*.jpg``), and ``cropline offset`` in image space with each
   detector: frames with rows found, jitter (frame-to-frame std of the filtered offset).
3. ``--drives``: synthetic drives through the benchmark cameras (``benchmarks/cameras``, not drawn by the
   training data's random cameras) with the calibrated pipeline: offset RMSE filtered / raw, lost frames.
4. ``--crbd``: CRBD CRDA by class with the image-space rows fitted to the model's plant points (detection
   centres, as ``cropline offset`` does without a mask) against the ExG mask.
5. ``--eye``: real frames with plants boxed by eye (``datasets/maize_video_eye``), their ``test`` split: at conf
   0.25, the share of labelled plants with a box centre inside (recall) and of box centres inside a labelled
   plant (precision), on the whole frame and on the frame cut as for training; with ``--eye-dataset``, also
   mAP (``cropline val``). The eye boxes are rough, so the centre test is the fairer.

    python benchmarks/forward_detector.py --weights weights/yolov5n-forward.pt --heldout runs/fwd_heldout \\
        --video --drives --crbd --eye --eye-dataset runs/datasets/maize_video_eye --out runs/bench_forward
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / ".." / "shared" / "data"
VIDEO = DATA / "maize_video" / "field_rows_856x480_60fps.mp4"
CRBD = DATA / "crbd"
CAMERAS = REPO / "benchmarks" / "cameras"


def detector(spec: str, conf: float = 0.25):
    from cropline.detect.factory import build_detector

    return build_detector(spec, conf=conf if spec != "classical" else None)


def heldout_report(weights: dict[str, str], folder: Path) -> dict:
    """mAP (cropline val) and per-image count error at conf 0.25, per model."""
    from cropline.datasets.formats import label_path_for_image, load_dataset_yaml, read_yolo_labels
    from cropline.engine.val import run_val

    spec = load_dataset_yaml(folder / "dataset.yaml")
    split = "train" if spec.images("train") else "val"
    images = spec.images(split)
    out = {"images": len(images), "split": split}
    for name, w in weights.items():
        report = run_val(w, folder / "dataset.yaml", split=split, progress=False, slice_mode="off")
        det = detector(w)
        errors = []
        for path in images:
            truth = len(read_yolo_labels(label_path_for_image(path)).class_id)
            errors.append(len(det(cv2.imread(str(path)))) - truth)
        e = np.asarray(errors, float)
        d = report.result.detection
        out[name] = {"map50": d.map50, "map50_95": d.map50_95, "precision": d.precision, "recall": d.recall,
                     "count_mae": float(np.abs(e).mean()), "count_bias": float(e.mean()),
                     "boxes_truth_mean": float(np.mean([len(read_yolo_labels(label_path_for_image(p)).class_id)
                                                        for p in images]))}
    return out


def video_report(specs: dict[str, str], out: Path, annotate_frames: tuple[int, ...]) -> dict:
    from cropline.engine.predict import draw_detections
    from cropline.offset.image_space import ImageSpaceConfig
    from cropline.offset.run import image_space_pipeline, run_offset
    from cropline.sources import open_source

    cap = cv2.VideoCapture(str(VIDEO))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    result = {"frames": len(frames)}
    for name, spec in specs.items():
        det = detector(spec)
        counts = []
        for i, f in enumerate(frames):
            d = det(f)
            counts.append(len(d))
            if i in annotate_frames:
                cv2.imwrite(str(out / f"video_frame_{i:03d}_{name}.jpg"), draw_detections(f, d))
        run = run_offset(open_source(str(VIDEO)), image_space_pipeline(det, ImageSpaceConfig()),
                         out / f"video_offset_{name}", force=True, write_video=False, progress=False)
        c = np.asarray(counts)
        result[name] = {"boxes_per_frame_mean": float(c.mean()), "boxes_per_frame_min": int(c.min()),
                        "boxes_per_frame_max": int(c.max()), "frames_at_300_cap": int((c >= 300).sum()),
                        "tracking_frames": int(run.states.get("tracking", 0)), "states": run.states,
                        "jitter_mm": run.offset_jitter_mm}
    return result


def drives_report(specs: dict[str, str], out: Path, speed_kmh: float, duration_s: float) -> dict:
    from cropline.eval.offset_eval import evaluate_offset
    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import calibrated_pipeline, run_offset
    from cropline.sources import open_source
    from cropline.synth.drive import DriveSpec, render_drive
    from cropline.synth.field import FieldSpec
    from cropline.synth.trajectory import TrajectorySpec

    result = {}
    for cam_path in sorted(CAMERAS.glob("*.yaml")):
        seed = 7
        spec = DriveSpec(speed_kmh=speed_kmh, duration_s=duration_s, fps=30.0, seed=seed,
                         trajectory=TrajectorySpec(kinds=("constant", "sine"), initial_mm=40.0, amplitude_mm=50.0,
                                                   period_m=6.0),
                         field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed))
        drive = out / f"drive_{cam_path.stem}"
        if not (drive / "ground_truth.csv").is_file():
            render_drive(spec, cam_path, drive, force=True, progress=False)
        cam = load_camera_file(drive / "camera.yaml")
        for name, det_spec in specs.items():
            run_dir = out / f"run_{cam_path.stem}_{name}"
            imp = tuple(cam.implement_xy_tractor_mm)  # the truth is at the implement, as the CLI measures it
            config = PipelineConfig(speed_mps=speed_kmh / 3.6, implement_xy_tractor_mm=imp)
            run_offset(open_source(str(drive / "drive.mp4")), calibrated_pipeline(cam, detector(det_spec), config),
                       run_dir, force=True, write_video=False, progress=False, implement_xy_tractor_mm=imp)
            f = evaluate_offset(run_dir / "offsets.csv", drive / "ground_truth.csv")
            r = evaluate_offset(run_dir / "offsets.csv", drive / "ground_truth.csv", offset_column="raw_offset_mm",
                                heading_column="raw_heading_deg")
            result[f"{cam_path.stem}/{name}"] = {"rmse_filtered_mm": f.offset_mm.rmse, "rmse_raw_mm": r.offset_mm.rmse,
                                                 "p95_filtered_mm": f.offset_mm.p95_abs,
                                                 "lost_frames": f.lost_row_frames, "frames": f.frames_joined}
    return result


def crbd_report(weights: str) -> dict:
    from cropline.eval.crbd import ROWS_SCORED, _fill_above, list_crbd, run_crbd
    from cropline.eval.crda import crda, read_crp
    from cropline.rows.image_rows import ImageRowDetector

    mask_scores = {s.name: s.crda for s in run_crbd(CRBD, "ours", progress=False).scores}
    det = detector(weights)
    rows = ImageRowDetector()
    by_kind: dict[str, dict[str, list[float]]] = {}
    for item in list_crbd(CRBD):
        image = cv2.imread(str(item.image_path))
        truth = read_crp(item.gt_path)
        d = det(image)
        fit = rows.from_points(d.centers_uv_px, (image.shape[1], image.shape[0]), weights=d.confidence,
                               warm_start=False) if len(d) else None
        u = _fill_above(fit.adjacent_u_px(ROWS_SCORED)) if fit is not None else np.full(
            (truth.image_height_px, ROWS_SCORED), np.nan)
        k = by_kind.setdefault(item.kind, {"model": [], "exg_mask": []})
        k["model"].append(crda(u, truth).value)
        k["exg_mask"].append(mask_scores[item.name])
    out = {kind: {m: float(np.mean(v)) for m, v in d.items()} | {"images": len(d["model"])}
           for kind, d in by_kind.items()}
    allm = [x for d in by_kind.values() for x in d["model"]]
    alle = [x for d in by_kind.values() for x in d["exg_mask"]]
    out["all"] = {"model": float(np.mean(allm)), "exg_mask": float(np.mean(alle)), "images": len(allm)}
    return out


def eye_report(weights: dict[str, str], labels_dir: Path, src: Path, dataset: Path | None) -> dict:
    """The eye-labelled real test frames (split ``test``), per model and for the classical detector.

    ``full``: the whole frame is detected, as ``cropline offset`` does, and only box centres at or below the
    frame's ``v_cut`` are scored. ``cut``: the frame cut at ``v_cut`` first, as the training images are. With
    ``dataset`` (the ``cropline dataset build-eye`` folder), also ``cropline val``'s mAP on its cut test frames.
    """
    from cropline.datasets.eye_labels import centre_hits, labelled_frames
    from cropline.engine.val import run_val

    frames = list(labelled_frames(src, labels_dir, split="test"))
    out: dict = {"frames": [f.name for f in frames], "plants": int(sum(len(f.plants_xyxy_px) for f in frames))}
    for name, w in {**weights, "classical": "classical"}.items():
        det = detector(w)
        entry: dict = {}
        for mode in ("full", "cut"):
            per = {}
            for f in frames:
                v = f.labels.v_cut_px
                if mode == "full":  # the whole frame; only centres in the labelled rows count
                    per[f.name] = centre_hits(det(f.image_bgr).xyxy_px, f.plants_xyxy_px, v_min_px=v)
                else:
                    xyxy = det(np.ascontiguousarray(f.image_bgr[v:])).xyxy_px + [0, v, 0, v]
                    per[f.name] = centre_hits(xyxy, f.plants_xyxy_px)
            tot = {k: sum(p[k] for p in per.values()) for k in ("plants", "boxes", "plants_found", "boxes_on_plants")}
            entry[mode] = {"centre_recall": tot["plants_found"] / max(tot["plants"], 1),
                           "centre_precision": tot["boxes_on_plants"] / max(tot["boxes"], 1),
                           "boxes": tot["boxes"], "per_frame": per}
        if dataset is not None and w != "classical":
            d = run_val(w, dataset / "dataset.yaml", split="test", progress=False, slice_mode="off").result.detection
            entry["cut_val"] = {"map50": d.map50, "map50_95": d.map50_95, "precision": d.precision,
                                "recall": d.recall}
        out[name] = entry
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default="weights/yolov5n-forward.pt")
    ap.add_argument("--drone-weights", default="weights/yolov5n-maize.pt")
    ap.add_argument("--heldout", type=Path, default=None)
    ap.add_argument("--video", action="store_true")
    ap.add_argument("--drives", action="store_true")
    ap.add_argument("--crbd", action="store_true")
    ap.add_argument("--eye", action="store_true", help="the eye-labelled real test frames (--eye-labels, --eye-src)")
    ap.add_argument("--eye-labels", type=Path, default=REPO / "datasets" / "maize_video_eye")
    ap.add_argument("--eye-src", type=Path, default=DATA / "maize_video")
    ap.add_argument("--eye-dataset", type=Path, default=None, help="its `cropline dataset build-eye` folder (mAP)")
    ap.add_argument("--speed-kmh", type=float, default=5.0)
    ap.add_argument("--duration-s", type=float, default=4.0)
    ap.add_argument("--out", type=Path, default=Path("runs/bench_forward"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    report: dict = {"weights": args.weights}
    if args.heldout:
        report["heldout"] = heldout_report({"forward": args.weights, "drone": args.drone_weights}, args.heldout)
        print(json.dumps(report["heldout"], indent=1))
    specs = {"forward": args.weights, "classical": "classical"}
    if args.video:
        report["video"] = video_report({**specs, "drone": args.drone_weights}, args.out, (0, 90, 180, 270))
        print(json.dumps(report["video"], indent=1))
    if args.drives:
        report["drives"] = drives_report(specs, args.out, args.speed_kmh, args.duration_s)
        print(json.dumps(report["drives"], indent=1))
    if args.eye:
        report["eye"] = eye_report({"forward": args.weights, "drone": args.drone_weights}, args.eye_labels,
                                   args.eye_src, args.eye_dataset)
        for name, e in report["eye"].items():
            if isinstance(e, dict):
                print(name, {m: {k: round(v, 3) for k, v in x.items() if k != "per_frame"} for m, x in e.items()})
    if args.crbd:
        report["crbd"] = crbd_report(args.weights)
        print(json.dumps(report["crbd"], indent=1))
    path = args.out / "forward_detector.json"
    path.write_text(json.dumps(report, indent=2, default=lambda o: None if isinstance(o, float) and math.isnan(o)
                                   else str(o)))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
