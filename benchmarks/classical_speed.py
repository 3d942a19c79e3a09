"""Per-stage latency of the classical detector and its mask anchor, before and after the issue-15 speed-up.

The pre-change implementation lives in ``benchmarks/_classical_reference.py`` (a verbatim copy); both run over
the same frames in one process, interleaved round by round (old, new, old, new …) so that the ratios are fair on
a noisy shared machine. Stages: vegetation index, threshold (Otsu + compare), morphology, components (labelling
and per-component geometry), split (pieces, per-detection statistics, filters), mask points (the ``"mask"``
anchor), the whole detector (``analyse``), detector + projection (what ``cropline offset`` spends before the
row fit), and the whole per-frame pipeline with a calibration (ground plane) and without (image space).
``@0.5`` rows: the new detector at ``work_scale=0.5`` (opt-in, not the same detections; see its docstring).
OpenCV runs with one thread and with two (``cv2.setNumThreads``); NumPy is one thread throughout.
``--cpu-time`` reports each thread's CPU time instead of wall time: on a shared, overloaded machine that is
closer to what an idle core would take (wall time there includes waiting for a core).

Frames: a rendered drive at 640×480 (the paper's D435) and at 856×480 (the same camera, wider), and, if present,
the real maize video (856×480, no calibration: the calibrated pipeline is skipped). Every frame's old and new
detections are compared (count, max box corner difference) and the result is printed under the table.

    python benchmarks/classical_speed.py                      # 40 frames × 3 rounds per size
    python benchmarks/classical_speed.py --frames 60 --rounds 5 --threads 1
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before NumPy loads: small BLAS calls stall on a busy machine

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _classical_reference as ref  # noqa: E402

from cropline.detect import classical as new  # noqa: E402
from cropline.detect.base import Detections  # noqa: E402
from cropline.geometry import load_camera_file  # noqa: E402
from cropline.geometry.camera import CameraModel  # noqa: E402
from cropline.offset.image_space import ImageSpacePipeline  # noqa: E402
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig  # noqa: E402
from cropline.rows import points as points_module  # noqa: E402
from cropline.synth.drive import DriveSpec, drive_poses  # noqa: E402
from cropline.synth.field import FieldSpec, scene_for_drive  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CAMERA = ROOT / "calibration" / "d435_paper.yaml"
VIDEO = ROOT.parent / "shared" / "data" / "maize_video"
STAGES = ("index", "threshold", "morphology", "components", "split", "mask points", "detect", "detect+project",
          "pipeline calib", "pipeline no calib", "detect @0.5", "detect+project @0.5")
#: the opt-in reduced working resolution (``ClassicalDetector(work_scale=0.5)``), new only
HALF = new.ClassicalDetector(work_scale=0.5)
NEW_MASK_POINTS = points_module.mask_points_uv


def _ref_mask_points_uv(mask, xyxy_px, *, mask_scale_uv=(1.0, 1.0), **kw):
    """The reference's mask points under today's ``plant_points`` call (full-resolution masks only)."""
    assert tuple(mask_scale_uv) == (1.0, 1.0), "the reference has no working resolution"
    return ref.mask_points_uv(mask, xyxy_px, **kw)


# today's pipeline asks the detector's components for the mask its points are measured on
ref.PlantComponents.point_mask = lambda self: (self.mask, (1.0, 1.0))


def camera_file(width: int, tmp: Path) -> Path:
    """The paper's camera, or the same one with a wider sensor (same focal length, centred principal point)."""
    if width == 640:
        return CAMERA
    text = CAMERA.read_text().replace("image_width: 640", f"image_width: {width}")
    text = text.replace("332.45650000000001", f"{332.4565 + (width - 640) / 2:.8f}")
    path = tmp / f"camera_{width}.yaml"
    path.write_text(text)
    return path


def render_frames(path: Path, n: int, seed: int) -> tuple[list[np.ndarray], CameraModel]:
    cam = load_camera_file(path)
    spec = DriveSpec(speed_kmh=1.56, duration_s=n / 30.0, fps=30.0, seed=seed,
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=seed))
    poses = drive_poses(spec)
    scene = scene_for_drive(spec.field, cam.model(), float(poses.track.distance_mm.max()))
    tr = poses.track
    frames = [scene.render(float(tr.lateral_mm[i]), float(tr.distance_mm[i]), float(tr.heading_deg[i]),
                           noise_dn=2.0, noise_seed=i).image_bgr for i in range(len(poses))]
    return frames[:n], cam.model()


def video_frames(n: int) -> list[np.ndarray]:
    videos = sorted(VIDEO.glob("*.mp4"))
    if not videos:
        return []
    cap = cv2.VideoCapture(str(videos[0]))
    out = []
    while len(out) < n:
        ok, img = cap.read()
        if not ok:
            break
        out.append(img)
    return out


class Clock:
    """Per-stage milliseconds of one run."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = self.ms.get(stage, 0.0) + (now - self._t) * 1000
        self._t = now

    def skip(self) -> None:
        self._t = time.perf_counter()


def old_stages(img: np.ndarray, det: ref.ClassicalDetector, clock: Clock) -> Detections:
    """``ref.ClassicalDetector.analyse`` cut at the stage boundaries, plus the old mask points."""
    values = ref.vegetation_index(img, det.index, min_brightness=det.min_brightness)
    clock.lap("index")
    thr = max(ref.otsu_threshold(values), ref.DEFAULT_MIN_INDEX[det.index])
    mask = values > thr
    clock.lap("threshold")
    auto_open, auto_close = ref.default_morphology_px(values.shape)
    mask_u8 = mask.astype(np.uint8)
    for size, op in ((auto_open, cv2.MORPH_OPEN), (auto_close, cv2.MORPH_CLOSE)):
        if size > 1:
            mask_u8 = cv2.morphologyEx(mask_u8, op, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    mask = mask_u8.astype(bool)
    clock.lap("morphology")
    h, w = mask.shape
    min_area = max(det.min_area_px_floor, det.min_area_frac * h * w)
    max_area = det.max_area_frac * h * w
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA].astype(np.float64)
    keep = np.flatnonzero(areas >= min_area) + 1
    if len(keep) == 0:
        clock.lap("components")
        return Detections.empty()
    pixels = ref._pixels_by_label(labels, keep)
    axes = [ref._major_axis(p) for p in pixels]
    lengths = np.array([ref._extent_along_px(p, c, a) for p, (c, a) in zip(pixels, axes, strict=True)])
    thickness = areas[keep - 1] / lengths
    elongated = lengths > det.split_length_ratio * thickness
    sizes = np.maximum(stats[keep, cv2.CC_STAT_WIDTH], stats[keep, cv2.CC_STAT_HEIGHT]).astype(np.float64)
    compact = ~elongated if (~elongated).any() else np.ones(len(keep), bool)
    plant_size = max(ref._weighted_median(sizes[compact], areas[keep - 1][compact]), 1.0)
    clock.lap("components")
    contrast = ref.DEFAULT_CONTRAST_SCALE[det.index]
    boxes, conf = [], []
    for pts_vu, (centre, axis), length, thick in zip(pixels, axes, lengths, thickness, strict=True):
        piece_px = max(float(thick), plant_size)
        pieces = ref._split_along(pts_vu, centre, axis, piece_px) if length > det.split_length_ratio * piece_px \
            else [pts_vu]
        for piece in pieces:
            if len(piece) < min_area or len(piece) > max_area:
                continue
            if len(pieces) > 1 and ref._extent_across_px(piece, axis) > det.max_piece_aspect * piece_px:
                continue
            v, u = piece[:, 0], piece[:, 1]
            greenness = np.clip((float(values[v, u].mean()) - thr) / contrast, 0.0, 1.0)
            size = min(1.0, len(piece) / (det.size_saturation * min_area))
            if greenness * size < det.min_confidence:
                continue
            boxes.append(np.array([u.min(), v.min(), u.max() + 1, v.max() + 1], dtype=np.float64))
            conf.append(float(greenness * size))
    dets = Detections(np.stack(boxes), np.asarray(conf), np.zeros(len(boxes), np.int64)) if boxes \
        else Detections.empty()
    clock.lap("split")
    ref.mask_points_uv(mask, dets.xyxy_px)
    clock.lap("mask points")
    return dets


def new_stages(img: np.ndarray, det: new.ClassicalDetector, clock: Clock) -> Detections:
    """``new.ClassicalDetector.analyse`` cut at the stage boundaries, plus the new mask points."""
    values = new.vegetation_index(img, det.index, min_brightness=det.min_brightness)
    clock.lap("index")
    thr = max(new.otsu_threshold(values), new.DEFAULT_MIN_INDEX[det.index])
    mask_u8 = cv2.compare(values, thr, cv2.CMP_GT)
    clock.lap("threshold")
    auto_open, auto_close = new.default_morphology_px(values.shape)
    for size, op in ((auto_open, cv2.MORPH_OPEN), (auto_close, cv2.MORPH_CLOSE)):
        if size > 1:
            mask_u8 = cv2.morphologyEx(mask_u8, op, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
    mask_u8 = cv2.bitwise_and(mask_u8, 1)
    clock.lap("morphology")
    h, w = mask_u8.shape
    min_area = max(det.min_area_px_floor, det.min_area_frac * h * w)
    max_area = det.max_area_frac * h * w
    n_labels, labels = cv2.connectedComponents(mask_u8, connectivity=8)
    runs = new._Runs.of(mask_u8, labels)
    if runs is None:
        clock.lap("components")
        return Detections.empty()
    comps = new._Components(runs, n_labels)
    keep = np.flatnonzero(comps.area >= min_area)
    if len(keep) == 0:
        clock.lap("components")
        return Detections.empty()
    area = comps.area[keep]
    length, cand = comps.lengths(keep, det.split_length_ratio)
    thickness = area / length
    elongated = cand & (length > det.split_length_ratio * thickness)
    sizes = np.maximum(comps.right[keep] - comps.left[keep], comps.bottom[keep] - comps.top[keep]) + 1.0
    compact = ~elongated if (~elongated).any() else np.ones(len(keep), bool)
    plant_size = max(new._weighted_median(sizes[compact], area[compact]), 1.0)
    clock.lap("components")
    piece_px = np.maximum(thickness, plant_size)
    split = elongated & (length > det.split_length_ratio * piece_px)
    n_pieces = np.where(split, np.maximum(1, np.rint(length / piece_px)).astype(np.int64), 1)
    units = comps.units(keep, split, n_pieces, length, cv2.integral(values, sdepth=cv2.CV_64F))
    ok = (units.count >= min_area) & (units.count <= max_area)
    ok &= ~units.split | (units.across <= det.max_piece_aspect * np.repeat(piece_px, n_pieces))
    with np.errstate(invalid="ignore", divide="ignore"):
        greenness = np.clip((units.index_sum / units.count - thr) / new.DEFAULT_CONTRAST_SCALE[det.index], 0.0, 1.0)
    conf = greenness * np.minimum(1.0, units.count / (det.size_saturation * min_area))
    ok &= conf >= det.min_confidence
    dets = Detections(units.xyxy[ok], conf[ok], np.zeros(int(ok.sum()), np.int64))
    clock.lap("split")
    NEW_MASK_POINTS(mask_u8.view(bool), dets.xyxy_px)
    clock.lap("mask points")
    return dets


def run_variant(name: str, frames: list[np.ndarray], model: CameraModel | None, times: dict[str, list[float]],
                checks: list) -> None:
    """One pass over the frames with the old or the new implementation, appending per-frame milliseconds."""
    old = name == "old"
    det = ref.ClassicalDetector() if old else new.ClassicalDetector()
    points_module.mask_points_uv = _ref_mask_points_uv if old else NEW_MASK_POINTS  # what plant_points calls
    try:
        staged = old_stages if old else new_stages
        for img in frames:
            clock = Clock()
            dets = staged(img, det, clock)
            for stage, ms in clock.ms.items():
                times[stage].append(ms)
            t0 = time.perf_counter()
            comp = det.analyse(img)
            times["detect"].append((time.perf_counter() - t0) * 1000)
            checks.append(dets)
            if model is not None:
                t0 = time.perf_counter()
                comp = det.analyse(img)
                points_module.plant_points(comp.detections, model, anchor="mask", mask=comp.mask,
                                           point_height_mm=points_module.DEFAULT_POINT_HEIGHT_MM)
                times["detect+project"].append((time.perf_counter() - t0) * 1000)
            if not old:
                t0 = time.perf_counter()
                comp = HALF.analyse(img)
                times["detect @0.5"].append((time.perf_counter() - t0) * 1000)
                if model is not None:
                    points_module.plant_points(comp.detections, model, anchor="mask", mask=comp.mask,
                                               point_height_mm=points_module.DEFAULT_POINT_HEIGHT_MM)
                    times["detect+project @0.5"].append((time.perf_counter() - t0) * 1000)
        if model is not None:
            pipe = OffsetPipeline(det, model, PipelineConfig(speed_mps=0.43))
            for i, img in enumerate(frames):
                t0 = time.perf_counter()
                pipe.process(img, i / 30.0, i)
                times["pipeline calib"].append((time.perf_counter() - t0) * 1000)
        flat = ImageSpacePipeline(det)
        for i, img in enumerate(frames):
            t0 = time.perf_counter()
            flat.process(img, i / 30.0, i)
            times["pipeline no calib"].append((time.perf_counter() - t0) * 1000)
    finally:
        points_module.mask_points_uv = NEW_MASK_POINTS


def compare(old: list[Detections], new_: list[Detections]) -> tuple[int, float]:
    """Frames whose detection counts differ, and the largest box corner difference over the others (px)."""
    count_diff, worst = 0, 0.0
    for a, b in zip(old, new_, strict=True):
        if len(a) != len(b):
            count_diff += 1
        elif len(a):
            worst = max(worst, float(np.abs(a.xyxy_px - b.xyxy_px).max()))
    return count_diff, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--sizes", type=int, nargs="+", default=[640, 856], help="rendered frame widths (480 high)")
    ap.add_argument("--no-video", action="store_true", help="skip the real video even if present")
    ap.add_argument("--cpu-time", action="store_true", help="thread CPU time instead of wall time (one thread)")
    args = ap.parse_args()
    if args.cpu_time:
        time.perf_counter = time.thread_time  # every timing below reads perf_counter
    with tempfile.TemporaryDirectory() as tmp:
        sets = [(f"synthetic {w}x480", *render_frames(camera_file(w, Path(tmp)), args.frames, args.seed))
                for w in args.sizes]
    real = [] if args.no_video else video_frames(args.frames)
    if real:
        sets.append((f"real video {real[0].shape[1]}x{real[0].shape[0]}", real, None))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
          f"{os.getloadavg()[0]:.1f}; OpenCV {cv2.__version__}, NumPy {np.__version__}; {args.frames} frames x "
          f"{args.rounds} rounds per set, old and new interleaved; "
          f"{'thread CPU' if args.cpu_time else 'wall'} ms per frame")
    for threads in args.threads:
        cv2.setNumThreads(threads)
        for label, frames, model in sets:
            times = {v: {s: [] for s in STAGES} for v in ("old", "new")}
            checks: dict[str, list[Detections]] = {"old": [], "new": []}
            for r in range(args.rounds):
                for variant in ("old", "new") if r % 2 == 0 else ("new", "old"):
                    run_variant(variant, frames, model, times[variant], checks[variant] if r == 0 else [])
            print(f"\n{label}, OpenCV threads {threads}")
            print("| stage | old p50 | old p99 | new p50 | new p99 | old/new p50 | new FPS (p50) |")
            print("|---|---|---|---|---|---|---|")
            for s in STAGES:
                o, n = times["old"][s], times["new"][s]
                if not n:
                    continue
                n50, n99 = float(np.percentile(n, 50)), float(np.percentile(n, 99))
                fps = f"{1000 / n50:.0f}" if s.startswith(("detect", "pipeline")) else ""
                if o:
                    o50, o99 = float(np.percentile(o, 50)), float(np.percentile(o, 99))
                    print(f"| {s} | {o50:.2f} | {o99:.2f} | {n50:.2f} | {n99:.2f} | {o50 / n50:.1f}x | {fps} |")
                else:
                    print(f"| {s} | — | — | {n50:.2f} | {n99:.2f} | — | {fps} |")
            count_diff, worst = compare(checks["old"], checks["new"])
            n_det = sum(len(d) for d in checks["new"])
            print(f"same result: {len(frames)} frames, {n_det} detections; frames with a different count: "
                  f"{count_diff}; max box corner difference {worst:.3g} px")


if __name__ == "__main__":
    main()
