"""``cropline bench``: per-stage latency of the whole offset pipeline, and model-only latency, for one backend.

Per frame, in the order the tractor runs them::

    capture   read + decode the frame (video) or copy it out of a pre-rendered pool (synthetic), and fit it to
              the calibration's size (centre crop to its aspect ratio, then resize)
    preprocess  letterbox + HWC→NCHW float (:mod:`cropline.detect.nms`)
    inference   the backend alone
    nms         decode + class-aware NMS + undo the letterbox
    project     detections → plant points on the ground            ┐
    fit         row fit + offset                                    │ :class:`~cropline.offset.pipeline.OffsetPipeline`
    filter      Kalman filter                                       ┘
    handoff     encode the offset frame and send it (in-memory transport: the cost of the host side)

The detector's time is split by timing :class:`~cropline.detect.backends.BackendDetector`'s three public steps
from inside the real pipeline (the pipeline itself is unchanged). Model-only latency runs the backend on one fixed
input. Both use ``warmup`` untimed runs first, then report p50/p90/p99/max/mean over the timed runs and FPS
(``1000 / mean`` of the per-frame total).

What the numbers depend on besides the machine: the weights. An untrained model (``--model yolov5n`` without a
checkpoint) finds few or no plants, so ``nms``/``project``/``fit`` are then faster than in the field; the report
carries the mean number of detections per frame so that this is visible.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cropline.errors import InputError
from cropline.export.machine import MachineInfo, machine_info
from cropline.fileio import atomic_dir

STAGES = ("capture", "preprocess", "inference", "nms", "project", "fit", "filter", "handoff")
#: Frames rendered up front for ``source="synthetic"`` and then cycled through.
SYNTHETIC_POOL = 12
#: Forward travel between synthetic frames (mm): 1.56 km/h, the paper's middle speed, at 30 fps.
SYNTHETIC_STEP_MM = 14.4
PERCENTILES = (50, 90, 99)


@dataclass(frozen=True)
class LatencyStats:
    """Summary of one stage's latencies in milliseconds."""

    p50: float
    p90: float
    p99: float
    max: float
    mean: float
    n: int

    @classmethod
    def from_samples(cls, samples_ms) -> LatencyStats:
        a = np.asarray(samples_ms, dtype=np.float64)
        if a.size == 0:
            return cls(math.nan, math.nan, math.nan, math.nan, math.nan, 0)
        p50, p90, p99 = (float(v) for v in np.percentile(a, PERCENTILES))
        return cls(p50, p90, p99, float(a.max()), float(a.mean()), int(a.size))


@dataclass(frozen=True)
class BenchConfig:
    """How to benchmark.

    Attributes:
        backend: backend name (:data:`cropline.detect.backends.BACKENDS`); ``None``: by file type.
        img_size: network input size (px).
        frames: timed pipeline frames (after ``warmup``).
        warmup: untimed runs before timing (pipeline frames and model-only runs alike).
        model_runs: timed model-only runs (0: skip).
        threads: CPU threads for the backend (``None``: the library default).
        pipeline: also time the full pipeline (``False``: model-only).
        spin: ONNX Runtime's idle threads spin (see :func:`cropline.detect.backends.load_backend_detector`).
    """

    backend: str | None = None
    img_size: int = 640
    frames: int = 100
    warmup: int = 10
    model_runs: int = 100
    threads: int | None = None
    pipeline: bool = True
    spin: bool = True

    def __post_init__(self) -> None:
        if self.frames < 1 or self.warmup < 0 or self.model_runs < 0:
            raise InputError(f"need frames >= 1, warmup >= 0, model_runs >= 0; got {self.frames}, {self.warmup}, "
                             f"{self.model_runs}", field="--frames")
        if self.img_size <= 0 or self.img_size % 32:
            raise InputError(f"img_size must be a positive multiple of 32, got {self.img_size}", field="--img")


@dataclass(frozen=True)
class BenchReport:
    """What :func:`run_bench` measured (also ``bench.json``).

    Attributes:
        model, backend, img_size, source: what ran.
        stages: stage → :class:`LatencyStats` (pipeline only; ``{}`` when it was not run).
        total: per-frame sum of the stages.
        fps: ``1000 / total.mean`` (pipeline); ``model_fps`` likewise for ``model_only``.
        model_only: the backend alone on one fixed input.
        detections_mean: mean detections per timed frame.
        statuses: pipeline frame statuses (``ok``, ``no_plants``, …) over the timed frames.
        machine: :class:`~cropline.export.machine.MachineInfo`.
        config: the :class:`BenchConfig`.
    """

    model: str
    backend: str
    img_size: int
    source: str
    stages: dict[str, LatencyStats]
    total: LatencyStats | None
    fps: float
    model_only: LatencyStats | None
    model_fps: float
    detections_mean: float
    statuses: dict[str, int]
    machine: MachineInfo
    config: BenchConfig = field(default_factory=BenchConfig)

    def as_dict(self) -> dict:
        return asdict(self)

    def table(self) -> str:
        """A plain-text table: one row per stage, then the total and model-only rows."""
        rows = [f"{'stage':<11} {'p50':>8} {'p90':>8} {'p99':>8} {'max':>8} {'mean':>8}  (ms)"]
        named = [*self.stages.items()]
        if self.total is not None:
            named.append(("total", self.total))
        if self.model_only is not None:
            named.append(("model-only", self.model_only))
        for name, s in named:
            rows.append(f"{name:<11} {s.p50:8.2f} {s.p90:8.2f} {s.p99:8.2f} {s.max:8.2f} {s.mean:8.2f}")
        fps = []
        if self.total is not None:
            fps.append(f"pipeline {self.fps:.1f} FPS")
        if self.model_only is not None:
            fps.append(f"model-only {self.model_fps:.1f} FPS")
        rows.append(", ".join(fps) + f"; {self.detections_mean:.1f} detections/frame")
        return "\n".join(rows)


# ----------------------------------------------------------------------------------------------- frame sources
def fit_frame(image_bgr: np.ndarray, width_px: int, height_px: int) -> np.ndarray:
    """Centre-crop ``image_bgr`` to ``width:height`` and resize to ``(height_px, width_px)`` (no distortion)."""
    h, w = image_bgr.shape[:2]
    target = width_px / height_px
    if w / h > target:
        cw = round(h * target)
        x0 = (w - cw) // 2
        image_bgr = image_bgr[:, x0:x0 + cw]
    elif w / h < target:
        ch = round(w / target)
        y0 = (h - ch) // 2
        image_bgr = image_bgr[y0:y0 + ch]
    if image_bgr.shape[:2] != (height_px, width_px):
        image_bgr = cv2.resize(image_bgr, (width_px, height_px), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image_bgr)


def video_frames(path: Path, width_px: int, height_px: int) -> Iterator[tuple[np.ndarray, float]]:
    """Frames of a video, looping at its end, each with its read + decode + fit time in ms."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError("cannot open this video", path=path)
    try:
        looped_empty = False
        while True:
            t0 = time.perf_counter()
            ok, image = cap.read()
            if not ok:
                if looped_empty:
                    raise InputError("no frame could be decoded", path=path)
                cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                looped_empty = True
                continue
            looped_empty = False
            image = fit_frame(image, width_px, height_px)
            yield image, (time.perf_counter() - t0) * 1000
    finally:
        cap.release()


def synthetic_pool(camera_model, n: int = SYNTHETIC_POOL) -> list[np.ndarray]:
    """``n`` forward-camera frames of a maize field along a drive (:mod:`cropline.synth.field`), rendered now."""
    try:
        from cropline.synth.field import FieldScene, FieldSpec
    except ImportError:  # no forward renderer in this install: synthetic drone images, fitted to the frame size
        from cropline.export.checked import synthetic_check_images

        w, h = camera_model.intrinsics.size
        return [fit_frame(img, w, h) for img in synthetic_check_images(n)]
    scene = FieldScene(FieldSpec(seed=0), camera_model)
    return [scene.render(0.0, i * SYNTHETIC_STEP_MM, 0.0).image_bgr for i in range(n)]


def pool_frames(pool: list[np.ndarray]) -> Iterator[tuple[np.ndarray, float]]:
    """Cycle through pre-rendered frames; "capture" is the copy out of the pool (a frame grab from a buffer)."""
    i = 0
    while True:
        t0 = time.perf_counter()
        image = pool[i % len(pool)].copy()
        yield image, (time.perf_counter() - t0) * 1000
        i += 1


# ---------------------------------------------------------------------------------------------- model resolution
def prepare_model(model: str, backend: str | None, img_size: int, work_dir: Path) -> Path:
    """A file the backend can open: ``model`` as is, a checkpoint exported to ONNX for an ONNX backend, or a
    registered architecture name (``yolov5n``, ``tia-yolov5n``, …) built with seeded random weights."""
    from cropline.detect.backends import resolve_backend_name

    path = Path(model)
    if not path.is_file():
        import torch

        from cropline.models.checkpoint import ModelSpec, save_checkpoint
        from cropline.models.yolo import build_model, model_config

        config = model_config(model)  # an unknown name lists the valid ones
        path = work_dir / f"{model}.pt"
        if not path.is_file():  # made earlier in this work_dir: reuse it
            torch.manual_seed(0)
            net = build_model(model, img_size=img_size)
            save_checkpoint(path, ModelSpec(model, config, 1, img_size, ("maize",)), net.state_dict())
    name = resolve_backend_name(path, backend)
    if path.suffix == ".pt" and name not in ("torch", "tensorrt"):
        from cropline.export.onnx_export import OnnxExportConfig, export_onnx

        target = work_dir / f"{path.stem}-{img_size}.onnx"
        if not target.is_file():
            export_onnx(path, target, OnnxExportConfig(img_size=img_size))
        path = target
    return path


# ------------------------------------------------------------------------------------------------------ timing
class _TimedDetector:
    """Wraps a BackendDetector and records the time of its three steps for the last call."""

    def __init__(self, detector) -> None:
        self.detector = detector
        self.names = detector.names
        self.last_ms = (0.0, 0.0, 0.0)
        self.last_count = 0

    def __call__(self, image_bgr: np.ndarray):
        t0 = time.perf_counter()
        lb, x = self.detector.preprocess(image_bgr)
        t1 = time.perf_counter()
        raw = self.detector.infer(x)
        t2 = time.perf_counter()
        dets = self.detector.postprocess(raw, lb)
        t3 = time.perf_counter()
        self.last_ms = ((t1 - t0) * 1000, (t2 - t1) * 1000, (t3 - t2) * 1000)
        self.last_count = len(dets)
        return dets


def time_model_only(detector, image_bgr: np.ndarray, runs: int, warmup: int) -> LatencyStats:
    """The backend alone on the letterboxed ``image_bgr``: ``warmup`` untimed runs, then ``runs`` timed ones."""
    _, x = detector.preprocess(image_bgr)
    for _ in range(warmup):
        detector.infer(x)
    samples = []
    for _ in range(runs):
        t0 = time.perf_counter()
        detector.infer(x)
        samples.append((time.perf_counter() - t0) * 1000)
    return LatencyStats.from_samples(samples)


def run_bench(model: str, camera_model, config: BenchConfig | None = None, *, source: str = "synthetic",
              progress: bool = True, work_dir: str | Path | None = None, conf_threshold: float = 0.25
              ) -> BenchReport:
    """Benchmark ``model`` (a ``.pt``/``.onnx``/``.engine`` file or an architecture name) on ``source``.

    Args:
        model: what to run (see :func:`prepare_model`).
        camera_model: the mounted camera (:class:`~cropline.geometry.camera.CameraModel`); frames are fitted to its
            image size.
        config: :class:`BenchConfig`.
        source: a video file, or ``"synthetic"`` (:func:`synthetic_pool`).
        work_dir: where on-the-fly checkpoints/ONNX files go (a temporary folder by default).
    """
    from tqdm import tqdm

    from cropline.control.transport import open_transport
    from cropline.detect.backends import load_backend_detector
    from cropline.offset.handoff import HandOff
    from cropline.offset.pipeline import OffsetPipeline

    config = config or BenchConfig()
    w, h = camera_model.intrinsics.size
    with tempfile.TemporaryDirectory(prefix="cropline-bench-") as tmp:
        path = prepare_model(model, config.backend, config.img_size, Path(work_dir or tmp))
        detector = load_backend_detector(path, backend=config.backend, img_size=config.img_size,
                                         conf_threshold=conf_threshold, threads=config.threads, spin=config.spin)
        if source == "synthetic":
            if config.pipeline:
                frames = pool_frames(synthetic_pool(camera_model))
                source_name = f"synthetic forward-camera frames ({SYNTHETIC_POOL} cycled), {w}x{h}"
            else:  # model-only: one frame is enough, and a drone image is much cheaper to make than a field scene
                from cropline.export.checked import synthetic_check_images

                frames = pool_frames([fit_frame(synthetic_check_images(1)[0], w, h)])
                source_name = f"one synthetic drone image, {w}x{h}"
        else:
            frames = video_frames(Path(source), w, h)
            source_name = f"{Path(source).name}, fitted to {w}x{h}"
        first, _ = next(frames)
        samples: dict[str, list[float]] = {s: [] for s in STAGES}
        totals: list[float] = []
        counts: list[int] = []
        statuses: dict[str, int] = {}
        if config.pipeline:
            timed = _TimedDetector(detector)
            pipeline = OffsetPipeline(timed, camera_model)
            transport = open_transport("memory:")
            handoff = HandOff(transport)
            bar = tqdm(total=config.warmup + config.frames, desc=f"bench {detector.name}", unit="frame",
                       disable=not progress, leave=False)
            try:
                for k in range(config.warmup + config.frames):
                    image, capture_ms = next(frames)
                    timed.last_ms, timed.last_count = (0.0, 0.0, 0.0), 0  # a black frame skips the detector
                    result = pipeline.process(image, k / 30.0, k, capture_ms)
                    t0 = time.perf_counter()
                    handoff(result)
                    handoff_ms = (time.perf_counter() - t0) * 1000
                    bar.update(1)
                    if k < config.warmup:
                        continue
                    pre, inf, post = timed.last_ms
                    lat = result.latency_ms
                    row = {"capture": capture_ms, "preprocess": pre, "inference": inf, "nms": post,
                           "project": lat["project"], "fit": lat["fit"], "filter": lat["filter"],
                           "handoff": handoff_ms}
                    for s in STAGES:
                        samples[s].append(row[s])
                    totals.append(sum(row.values()))
                    counts.append(timed.last_count)
                    statuses[result.status] = statuses.get(result.status, 0) + 1
            finally:
                bar.close()
                transport.close()
        model_only = time_model_only(detector, first, config.model_runs, config.warmup) if config.model_runs else None
    stages = {s: LatencyStats.from_samples(v) for s, v in samples.items()} if config.pipeline else {}
    total = LatencyStats.from_samples(totals) if config.pipeline else None
    return BenchReport(
        model=Path(model).name if Path(model).is_file() else f"{model} (random weights)", backend=detector.name,
        img_size=config.img_size, source=source_name, stages=stages, total=total,
        fps=1000.0 / total.mean if total and total.mean > 0 else math.nan, model_only=model_only,
        model_fps=1000.0 / model_only.mean if model_only and model_only.mean > 0 else math.nan,
        detections_mean=float(np.mean(counts)) if counts else math.nan, statuses=statuses, machine=machine_info(),
        config=config)


# ------------------------------------------------------------------------------------------------------ outputs
def plot_bench(report: BenchReport, png_path: Path) -> None:
    """Per-stage p50 and p90 bars, total and model-only, with the machine in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    named = [*report.stages.items()]
    if report.total is not None:
        named.append(("total", report.total))
    if report.model_only is not None:
        named.append(("model-only", report.model_only))
    labels = [n for n, _ in named]
    y = np.arange(len(named))
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(named) + 1.8))
    ax.barh(y - 0.2, [s.p50 for _, s in named], 0.4, label="p50", color="tab:blue")
    ax.barh(y + 0.2, [s.p90 for _, s in named], 0.4, label="p90", color="tab:orange")
    ax.scatter([s.p99 for _, s in named], y + 0.2, marker="|", s=120, color="k", label="p99", zorder=3)
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_xlabel("latency (ms, symlog)")
    fps = f"{report.fps:.1f} FPS pipeline, " if report.total is not None else ""
    ax.set_title(f"{report.model} · {report.backend} · {report.img_size}px: {fps}{report.model_fps:.1f} FPS model\n"
                 f"{report.machine.summary()}", fontsize=9)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def _json_safe(value):
    """NaN/inf → ``null`` (strict JSON has no NaN), recursively."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def write_bench(report: BenchReport, out_dir: str | Path, *, force: bool = False) -> Path:
    """``bench.json`` and ``bench.png`` in ``out_dir`` (built atomically; an existing folder needs ``force``)."""
    with atomic_dir(out_dir, force=force) as tmp:
        with open(tmp / "bench.json", "w", encoding="utf-8") as fh:
            json.dump(_json_safe(report.as_dict()), fh, indent=2, default=str, allow_nan=False)
        plot_bench(report, tmp / "bench.png")
    return Path(out_dir)
