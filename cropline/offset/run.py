"""Run the offset pipeline over a frame source and write its outputs.

A field run lasts hours, so the run folder is written *as the run goes* and keeps every frame processed when the
run is killed: ``offsets.csv`` gets a flushed row per frame (fsynced about once a second), ``summary.json`` says
``"complete": false`` until the end, the annotated video is ``annotated.partial.mp4`` until it is closed and
renamed ``annotated.mp4``. Ctrl-C and SIGTERM stop the run after the current frame and finish the folder
(plot, summary); a second one aborts at once (the CSV is already on disk). An interrupted run reports the
signal so the CLI exits with 130 / 143. An unexpected error in one frame is recorded for that frame (status
``internal_error``, traceback in ``errors.log``) and the run goes on; a failure after the last frame (the plot)
is a warning, never a lost run.

A full (or failing) disk loses nothing already written either. The annotated video stops, with a warning, while
:data:`VIDEO_RESERVE_BYTES` are still free (looked at every :data:`VIDEO_SPACE_CHECK_FRAMES` frames), so the
space left goes to the offsets; a row of ``offsets.csv`` that cannot be written stops the run with the file cut back
to its last complete row, and the run ends with one line that says how many frames the CSV holds
(:class:`~cropline.errors.StorageError`, exit 1).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cropline.detect.base import Detector
from cropline.errors import InputError, StorageError
from cropline.fileio import atomic_open, free_bytes, open_video_writer, stream_dir
from cropline.geometry.camera import CameraModel
from cropline.geometry.camfile import CameraFile
from cropline.offset.draw import annotate
from cropline.offset.filter import FilterOutput
from cropline.offset.image_space import ImageSpaceConfig, ImageSpacePipeline
from cropline.offset.pipeline import (
    SCALE_CONTRADICTION,
    SPACING_MESSAGE_PREFIX,
    STAGES,
    FrameResult,
    OffsetPipeline,
    PipelineConfig,
)
from cropline.offset.runstats import RunningMoments, StreamQuantiles
from cropline.offset.stream import BackgroundWriter, FrameReader
from cropline.sources import FrameSource

INTERNAL_ERROR = "internal_error"  # frame status: the pipeline raised on this frame (see errors.log)
MAX_CONSECUTIVE_ERRORS = 50  # then the run stops: something is broken for good
#: The annotated video stops while this much is still free on the output's disk: at 60 fps a row of offsets.csv
#: is ~15 kB a second, so the space kept holds the offsets of about half an hour more.
VIDEO_RESERVE_BYTES = 32 << 20
VIDEO_SPACE_CHECK_FRAMES = 10  # the free space is looked at before the first frame, then every this many frames

# (width, height) of the first frame → (pipeline, camera model or None, warning or None)
PipelineFactory = Callable[[int, int], tuple[object, CameraModel | None, str | None]]

CSV_COLUMNS = (
    "frame", "time_s", "offset_mm", "heading_deg", "plants", "rows", "confidence", "state", "status",
    "raw_offset_mm", "raw_heading_deg", "paper_offset_mm", "offset_std_mm", "message",
    "curvature_1pm", "raw_curvature_1pm", "extrapolation_mm", "point_height_mm", "map_points",
    *(f"t_{s}_ms" for s in STAGES), "t_handoff_ms", "t_total_ms", "t_capture_to_handoff_ms",
)


@dataclass
class RunSummary:
    """What a run did (also written as ``summary.json``)."""

    source: str
    frames: int = 0
    fps: float = 0.0
    states: dict[str, int] = field(default_factory=dict)
    statuses: dict[str, int] = field(default_factory=dict)
    offset_mean_mm: float = math.nan
    offset_std_mm: float = math.nan
    offset_jitter_mm: float = math.nan
    heading_mean_deg: float = math.nan
    latency_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    outputs: dict[str, str] = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    handoff: dict = field(default_factory=dict)
    complete: bool = False
    interrupted_by: str = ""  # "SIGINT" / "SIGTERM" when a signal stopped the run
    exit_code: int = 0  # what the CLI should exit with (130/143 interrupted, 70 internal errors)
    internal_errors: int = 0
    frames_dropped: int = 0  # live sources: frames the pipeline was too busy to take
    mode: str = "file"  # "file" (every frame) or "live" (newest frame)
    extra: dict = field(default_factory=dict)  # observers' results (mount check, log files ...)


def match_resolution(camera: CameraFile, width: int, height: int) -> tuple[CameraModel, str | None]:
    """The camera model for frames of ``width × height``: scaled when only the resolution differs.

    A stream at another resolution of the same sensor keeps its aspect ratio; anything else is a different
    camera or a cropped stream, and the calibration does not apply.
    """
    intr = camera.intrinsics
    if (intr.width_px, intr.height_px) == (width, height):
        return camera.model(), None
    if abs(intr.width_px / intr.height_px - width / height) < 0.01:
        scaled = CameraFile(intr.scaled(width, height), camera.mount, camera.implement_xy_tractor_mm,
                            camera.camera_name, camera.metadata, camera.path)
        return scaled.model(), (f"calibration is {intr.width_px}x{intr.height_px} but frames are {width}x{height}: "
                                f"intrinsics scaled by {width / intr.width_px:.4g}")
    raise InputError(f"calibration is for {intr.width_px}x{intr.height_px} images but the frames are "
                     f"{width}x{height} (a different aspect ratio: another camera or a cropped stream)",
                     path=camera.path, hint="calibrate this camera with `cropline calibrate intrinsics`")


#: A run whose frames contradict the configured spacing at least this often is told to check its configuration.
SCALE_WARNING_SHARE = 0.5


def scale_warning(count: int, frames: int, example: str) -> str:
    """The summary's line for ``count`` frames of ``frames`` not measured because their rows contradicted the
    configured spacing (status ``scale_contradiction``; ``example``: one frame's reason). Most frames: the row
    spacing or the mount height is wrong (760 mm rows run as 600: 116 of 120 frames). A few: the frames' own
    points (leaves that fill the rows at growth stage V6: 23–44 of 120), which a configuration does not fix."""
    if frames and count >= SCALE_WARNING_SHARE * frames:
        return (f"{count} of {frames} frames not measured: {example}: check the row spacing (--row-spacing-mm) and "
                "the camera's mount height")
    return (f"{count} of {frames} frames not measured: their rows fitted the configured spacing only at a plant "
            f"point height the plants cannot have, or showed another spacing (e.g. {example})")


def _fmt(value: float, digits: int = 2) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _csv_row(r: FrameResult, handoff_ms: float, capture_to_handoff_ms: float = math.nan) -> list:
    m, o = r.measurement, r.output
    total = sum(r.latency_ms.values()) + handoff_ms
    return [
        r.index, f"{r.time_s:.4f}", _fmt(o.offset_mm), _fmt(o.heading_deg, 3), len(r.detections),
        0 if r.fit is None else r.fit.n_rows, _fmt(o.confidence, 3), o.state, r.status,
        _fmt(m.offset_mm) if m else "", _fmt(m.heading_deg, 3) if m else "",
        _fmt(r.paper.offset_mm) if r.paper else "", _fmt(o.offset_std_mm), r.message,
        _fmt(getattr(o, "curvature_1pm", math.nan), 6), _fmt(getattr(m, "curvature_1pm", math.nan), 6) if m else "",
        _fmt(getattr(m, "extrapolation_mm", math.nan), 1) if m else "",
        _fmt(getattr(r, "point_height_mm", math.nan), 1), getattr(r, "map_points", 0),
        *(_fmt(r.latency_ms[s], 3) for s in STAGES), _fmt(handoff_ms, 3), _fmt(total, 3),
        _fmt(capture_to_handoff_ms, 3),
    ]


def _latency_stats(values: dict[str, StreamQuantiles]) -> dict[str, dict[str, float]]:
    out = {}
    for stage, q in values.items():
        if len(q):
            out[stage] = {"p50": q.quantile(0.5), "p90": q.quantile(0.9), "p99": q.quantile(0.99), "max": q.max,
                          "mean": q.mean}
    return out


#: :func:`plot_run` draws at most about this many frames (a 10 h run has millions; a picture shows a few thousand).
PLOT_MAX_FRAMES = 40_000
_PLOT_COLUMNS = ("time_s", "raw_offset_mm", "paper_offset_mm", "offset_mm", "raw_heading_deg", "heading_deg")


def _read_plot_columns(csv_path: Path) -> tuple[dict[str, np.ndarray], int]:
    """The plotted columns of ``offsets.csv`` (and ``lost``: 1 where not tracking), read row by row and thinned as
    they come (every frame, then every 2nd, 4th … once :data:`PLOT_MAX_FRAMES` would be passed), so a run of any
    length is plotted in bounded memory. Returns the columns and the stride."""
    kept: dict[str, list[float]] = {name: [] for name in (*_PLOT_COLUMNS, "lost")}
    stride = 1
    with open(csv_path, newline="", encoding="utf-8") as fh:  # as _CsvRows writes it
        reader = csv.reader(fh)
        header = next(reader, [])
        where = {name: header.index(name) for name in (*_PLOT_COLUMNS, "state") if name in header}
        for i, row in enumerate(reader):
            if i % stride:
                continue
            for name in _PLOT_COLUMNS:
                j = where.get(name)
                value = row[j] if j is not None and j < len(row) else ""
                kept[name].append(float(value) if value not in ("", None) else math.nan)
            j = where.get("state")
            kept["lost"].append(float(j is None or j >= len(row) or row[j] != "tracking"))
            if len(kept["lost"]) >= 2 * PLOT_MAX_FRAMES:
                kept = {name: values[::2] for name, values in kept.items()}
                stride *= 2
    return {name: np.asarray(values, dtype=np.float64) for name, values in kept.items()}, stride


def plot_run(csv_path: Path, png_path: Path, title: str, ground_truth_csv: Path | None = None) -> None:
    """Offset and heading against time (filtered, raw, the paper's method; ground truth when given). A run of more
    than :data:`PLOT_MAX_FRAMES` frames is drawn from one frame in ``k`` (said in the title)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols, stride = _read_plot_columns(csv_path)
    t = cols["time_s"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax1.plot(t, cols["raw_offset_mm"], ".", ms=2, color="0.6", label="per-frame measurement")
    ax1.plot(t, cols["paper_offset_mm"], "-", lw=0.8, color="tab:orange", alpha=0.7, label="paper's Eq. 7-10 (may leave the axis)")
    ax1.plot(t, cols["offset_mm"], "-", lw=1.5, color="tab:blue", label="filtered")
    ax2.plot(t, cols["raw_heading_deg"], ".", ms=2, color="0.6")
    ax2.plot(t, cols["heading_deg"], "-", lw=1.5, color="tab:blue")
    if ground_truth_csv is not None:
        from cropline.eval.offset_eval import read_ground_truth_csv

        gt = read_ground_truth_csv(ground_truth_csv)
        ax1.plot(gt["time_s"], gt["offset_mm"], "--", lw=1.2, color="k", label="ground truth")
        ax2.plot(gt["time_s"], gt["heading_deg"], "--", lw=1.2, color="k")
    # the paper's Eq. 7 explodes for near-vertical rows; keep the axis on what the filter and truth span
    span = np.concatenate([cols["offset_mm"], cols["raw_offset_mm"]])
    span = span[np.isfinite(span)]
    if span.size:
        lo, hi = np.percentile(span, [1, 99])
        pad = max(0.3 * (hi - lo), 20.0)
        ax1.set_ylim(lo - pad, hi + pad)
    lost = cols["lost"] > 0
    for ax in (ax1, ax2):
        if lost.any():
            ax.fill_between(t, 0, 1, where=lost, transform=ax.get_xaxis_transform(), color="red", alpha=0.12,
                            step="mid", label="not tracking" if ax is ax1 else None)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("offset (mm, + = implement right of row)")
    ax2.set_ylabel("heading (deg)")
    ax2.set_xlabel("time (s)")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title if stride == 1 else f"{title} (1 frame in {stride})")
    fig.tight_layout()
    try:
        with atomic_open(png_path, "wb") as fh:  # a full disk leaves no half-written picture
            fig.savefig(fh, dpi=110, format="png")
    finally:
        plt.close(fig)


def calibrated_pipeline(camera: CameraFile, detector: Detector, config: PipelineConfig) -> PipelineFactory:
    """A factory for :func:`run_offset` that builds the ground-plane pipeline once the frame size is known."""

    def make(width: int, height: int) -> tuple[OffsetPipeline, CameraModel, str | None]:
        model, warning = match_resolution(camera, width, height)
        return OffsetPipeline(detector, model, config), model, warning

    return make


def image_space_pipeline(detector: Detector, config: ImageSpaceConfig) -> PipelineFactory:
    """A factory for :func:`run_offset` without a calibration (see :mod:`cropline.offset.image_space`)."""

    def make(width: int, height: int) -> tuple[ImageSpacePipeline, None, str | None]:
        return ImageSpacePipeline(detector, config), None, None

    return make


class _Signals:
    """SIGINT/SIGTERM → finish after the current frame; a second signal aborts at once (KeyboardInterrupt)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    def _handle(self, signum, _frame) -> None:
        if self.signum is not None:
            exc = KeyboardInterrupt(f"second {signal.Signals(signum).name}")
            exc.exit_code = 128 + signum  # type: ignore[attr-defined]
            raise exc
        self.signum = signum

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @property
    def name(self) -> str:
        return "" if self.signum is None else signal.Signals(self.signum).name


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT/SIGTERM inside this block abort when it ends, not inside it (main thread only).

    For the plot, drawn after the frame loop (and its :class:`_Signals`) has ended. Its first matplotlib import
    loads C extensions, and a KeyboardInterrupt raised in the middle of that leaves one half initialised
    ("ImportError: initialization failed"). The interpreter then aborted at exit (SIGABRT, "Fatal Python error:
    PyThreadState_Get", seen once in CI after a double Ctrl-C). Deferred, the abort comes a few hundred
    milliseconds later, from a point where it is clean. A signal mask would not do: the signal is delivered to
    another thread, and Python runs the handler in the main thread all the same."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    old = {sig: signal.signal(sig, lambda signum, _frame: got.append(signum)) for sig in (signal.SIGINT,
                                                                                        signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if got:
            exc = KeyboardInterrupt(f"{signal.Signals(got[0]).name} while the plot was drawn")
            exc.exit_code = 128 + got[0]  # type: ignore[attr-defined]
            raise exc


def _error_result(pipeline, frame, exc: BaseException) -> FrameResult:
    """A frame on which the pipeline raised: no measurement, the filter coasts (or is left alone if it raised)."""
    lat = dict.fromkeys(STAGES, 0.0)
    lat["decode"] = frame.decode_ms
    reason = f"internal error: {type(exc).__name__}: {str(exc)[:120]}"
    try:
        out = pipeline.filter.step(frame.time_s, None, reason_if_none=reason)
    except Exception:  # noqa: BLE001 - the filter itself is broken: report "lost", never a number
        out = FilterOutput("lost", math.nan, math.nan, math.nan, 0.0, False, reason)
    from cropline.detect.base import Detections

    return FrameResult(frame.index, frame.time_s, INTERNAL_ERROR, Detections.empty(("maize",)), None, None, None,
                       out, None, lat, reason)


class RunObserver:
    """Something that watches a run as it goes (an MCAP log, a live viewer, the mount drift check).

    Observers are called from the pipeline's thread and must be quick: anything slow belongs in their own thread
    (drop frames for a viewer, never for the controller). Every method has a default, so an observer implements
    only what it needs. An observer that raises is switched off for the rest of the run, with a warning: watching
    a run never breaks it.
    """

    name = "observer"

    def start(self, info: dict) -> None:
        """Once, before the first frame: ``info`` has ``folder``, ``width``, ``height``, ``fps``, ``camera``
        (:class:`~cropline.geometry.camera.CameraModel` or ``None``), ``config`` (the run config), ``source``."""

    def frame(self, image_bgr: np.ndarray | None, result: FrameResult, row: dict) -> None:
        """Every processed frame: the image, the pipeline's result and the CSV row as a dict (same keys, plus
        ``handoff_sent``: True/False when a hand-off is configured, else None)."""

    def close(self, summary: RunSummary) -> None:
        """Once, at the end (also after an interrupt); may add to ``summary.warnings`` / ``summary.extra``."""

    def abort(self) -> None:
        """Instead of :meth:`close` when the run ends by an error or a second Ctrl-C: release what you hold."""


class _CsvRows:
    """``offsets.csv`` written one whole row at a time, unbuffered: a killed run's file ends with a complete row,
    and a row that cannot be written (disk full, file too large, I/O error) is cut off again, so the file still
    ends with the last complete row when the error is raised. ``rows`` counts the rows after the header."""

    def __init__(self, path: Path) -> None:
        self._fh = open(path, "wb", buffering=0)  # noqa: SIM115 - closed by the run's exit stack
        self._line = io.StringIO()
        self._csv = csv.writer(self._line)
        self.size = 0
        self.rows = -1

    def write(self, row: list | tuple) -> None:
        self._line.seek(0)
        self._line.truncate()
        self._csv.writerow(row)
        data = memoryview(self._line.getvalue().encode())
        written = 0
        try:
            while written < len(data):
                written += self._fh.write(data[written:])
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(self._fh.fileno(), self.size)
            raise
        self.size += len(data)
        self.rows += 1

    def sync(self) -> None:
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _write_summary(folder: Path, summary: RunSummary) -> None:
    with atomic_open(folder / "summary.json") as fh:
        json.dump(asdict(summary), fh, indent=2, default=float)


def run_offset(source: FrameSource, make_pipeline: PipelineFactory, out_dir: Path, *, run_config: dict | None = None,
               implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0), force: bool = False, write_video: bool = True, max_frames: int | None = None,
               send: Callable[[FrameResult], None] | None = None, progress: bool = True,
               ground_truth_csv: Path | None = None, live: bool | None = None,
               play_fps: float | None = None, observers: list[RunObserver] | None = None,
               yaw_rates: Callable[[float, float], float | None] | None = None) -> RunSummary:
    """Process ``source`` into ``out_dir``; returns the summary (also written there as ``summary.json``).

    ``live`` (default: the source's own ``live`` attribute) processes the newest frame and counts dropped ones;
    ``play_fps`` plays a file as a live source at that rate. ``observers`` watch the run (:class:`RunObserver`).
    ``yaw_rates(time_s, capture_s)``: the tractor's mean yaw rate since the previous processed frame, by frame
    time (:class:`cropline.offset.motion.YawRates`, a log) or capture instant (:class:`~cropline.offset.motion.
    YawStream`, a live gyro), for the ground-plane pipeline's ground map.
    See the module docstring for what a killed run keeps.
    """
    from tqdm import tqdm

    summary = RunSummary(source=source.description, fps=source.fps, config=dict(run_config or {}))
    states, statuses = Counter(), Counter()
    scale_messages: dict[bool, str] = {}  # the last SCALE_CONTRADICTION messages, for the summary
    # bounded memory for any length of run (runstats): exact for up to 1e5 frames, within 0.25 % beyond
    lat = {s: StreamQuantiles() for s in (*STAGES, "handoff", "total", "capture_to_handoff")}
    offsets, headings = RunningMoments(), RunningMoments()  # of the tracking frames
    total_frames = len(source) if max_frames is None else min(len(source) or max_frames, max_frames)
    reader = FrameReader(source, live=live, play_fps=play_fps, max_frames=max_frames)
    summary.mode = "live" if reader.live else "file"
    source_warnings = getattr(source, "warnings", None)
    seen_warnings = len(source_warnings or [])
    summary.warnings.extend(source_warnings or [])
    pipeline = None
    model: CameraModel | None = None
    frame_size = (0, 0)
    folder: Path | None = None
    stack = contextlib.ExitStack()
    rows_file: _CsvRows | None = None
    writer = video = None
    storage_error: OSError | None = None  # offsets.csv could not be written: the run stops there
    video_stopped = False  # the output's disk is nearly full: no more annotated frames
    consecutive_errors = 0
    bar = tqdm(total=total_frames or None, unit="frame", desc="offset", disable=not progress, leave=False)
    last_sync = time.monotonic()
    signals = _Signals()
    watchers = list(observers or [])
    started = False
    observer_ms = StreamQuantiles()

    def notify(method: str, *args) -> None:
        for obs in list(watchers):
            try:
                getattr(obs, method)(*args)
            except Exception as exc:  # noqa: BLE001 - watching a run never breaks it
                watchers.remove(obs)
                summary.warnings.append(f"{getattr(obs, 'name', type(obs).__name__)} switched off: "
                                        f"{type(exc).__name__}: {exc}")

    def open_outputs() -> None:
        nonlocal folder, rows_file, writer
        try:
            folder = stack.enter_context(stream_dir(out_dir, force=force, command="cropline offset"))
            summary.outputs = {"csv": str(out_dir / "offsets.csv"), "summary": str(out_dir / "summary.json")}
            _write_summary(folder, summary)
            rows_file = _CsvRows(folder / "offsets.csv")
            stack.callback(rows_file.close)
            rows_file.write(CSV_COLUMNS)
        except OSError as exc:
            raise StorageError(f"cannot write the run folder: {exc.strerror or exc}", path=out_dir) from None
        if write_video:
            free = free_bytes(folder)
            if free >= VIDEO_RESERVE_BYTES:
                writer = BackgroundWriter(draw_frame, max_pending=16, drop=reader.live)
            else:
                summary.warnings.append(f"no annotated video: {free / 2**20:.1f} MB free on the output's disk, "
                                        f"kept for offsets.csv (the video needs {VIDEO_RESERVE_BYTES >> 20} MB free)")

    def draw_frame(item) -> None:
        nonlocal video
        image, result = item
        blank = np.zeros((frame_size[1], frame_size[0], 3), np.uint8)
        canvas = annotate(image if image is not None else blank, result, model,
                          implement_xy_tractor_mm=implement_xy_tractor_mm)
        if video is None:
            video = open_video_writer(folder / "annotated.partial.mp4", "mp4v", max(min(source.fps, 240.0), 1.0),
                                      (canvas.shape[1], canvas.shape[0]))
        video.write(canvas)

    try:
        with signals:
            for item in reader:
                frame = item.frame
                if signals.signum is not None:
                    break
                if pipeline is None and frame.image_bgr is not None:
                    h, w = frame.image_bgr.shape[:2]
                    pipeline, model, warning = make_pipeline(w, h)
                    frame_size = (w, h)
                    if warning:
                        summary.warnings.append(warning)
                    open_outputs()
                    notify("start", {"folder": folder, "width": w, "height": h, "fps": source.fps,
                                     "camera": model, "config": summary.config, "source": source.description,
                                     "mode": summary.mode, "play_fps": play_fps,
                                     "handoff_stats": getattr(send, "stats", None)})
                    started = True
                if pipeline is None:  # undecodable frames before the first good one
                    statuses["bad_frame"] += 1
                    continue
                image = frame.image_bgr
                if image is not None and (image.shape[1], image.shape[0]) != frame_size:
                    image, frame_error = None, f"frame size {image.shape[1]}x{image.shape[0]} changed mid-stream"
                else:
                    frame_error = frame.error
                try:
                    motion = {} if yaw_rates is None else {"yaw_rate_dps": yaw_rates(frame.time_s, item.capture_s)}
                    result = pipeline.process(image, frame.time_s, frame.index, frame.decode_ms, frame_error, **motion)
                    consecutive_errors = 0
                except Exception as exc:  # noqa: BLE001 - recorded per frame; the run goes on
                    summary.internal_errors += 1
                    consecutive_errors += 1
                    if summary.internal_errors <= 20:
                        with contextlib.suppress(OSError), open(folder / "errors.log", "a") as log:
                            log.write(f"frame {frame.index}:\n{traceback.format_exc()}\n")
                    result = _error_result(pipeline, frame, exc)
                t0 = time.perf_counter()
                handoff_sent = None
                if send is not None:
                    handoff_sent = send(result)
                t1 = time.perf_counter()
                handoff_ms = (t1 - t0) * 1000
                capture_ms = (t1 - item.capture_s) * 1000
                row = _csv_row(result, handoff_ms, capture_ms)
                try:
                    rows_file.write(row)
                    if time.monotonic() - last_sync > 1.0:
                        rows_file.sync()
                        last_sync = time.monotonic()
                    look = summary.frames % VIDEO_SPACE_CHECK_FRAMES == VIDEO_SPACE_CHECK_FRAMES - 1
                    if writer is not None and not video_stopped and look:
                        free = free_bytes(folder)  # one statvfs, a few µs
                        if free < VIDEO_RESERVE_BYTES:
                            video_stopped = True
                            summary.warnings.append(
                                f"annotated video stopped after frame {frame.index}: {free / 2**20:.1f} MB free on "
                                f"the output's disk, kept for offsets.csv")
                except OSError as exc:  # the frame is not counted: its row is not in the file
                    storage_error = exc
                    break
                states[result.output.state] += 1
                statuses[result.status] += 1
                if result.status == SCALE_CONTRADICTION:  # the last of each kind; one naming a spacing first
                    scale_messages[result.message.startswith(SPACING_MESSAGE_PREFIX)] = result.message
                for s in STAGES:
                    lat[s].add(result.latency_ms[s])
                lat["handoff"].add(handoff_ms)
                lat["total"].add(sum(result.latency_ms.values()) + handoff_ms)
                lat["capture_to_handoff"].add(capture_ms)
                if result.output.state == "tracking":
                    offsets.add(result.output.offset_mm)
                    headings.add(result.output.heading_deg)
                if writer is not None and not video_stopped:
                    writer.submit((image, result))
                if watchers:
                    t_obs = time.perf_counter()
                    record = dict(zip(CSV_COLUMNS, row, strict=True))
                    record["handoff_sent"] = handoff_sent
                    notify("frame", image, result, record)
                    observer_ms.add((time.perf_counter() - t_obs) * 1000)
                summary.frames += 1
                bar.update(1)
                if consecutive_errors >= MAX_CONSECUTIVE_ERRORS:
                    summary.warnings.append(f"stopped after {consecutive_errors} frames in a row raised an internal "
                                            f"error (see errors.log)")
                    break
        if storage_error is not None:
            summary.warnings.append(f"stopped after {summary.frames} frames: cannot write offsets.csv: "
                                    f"{storage_error.strerror or storage_error}; it holds those {summary.frames} "
                                    f"frames, every row complete")
            summary.exit_code = 1
        summary.interrupted_by = signals.name
        if signals.signum is not None:
            summary.warnings.append(f"interrupted by {signals.name} after {summary.frames} frames")
            summary.exit_code = 128 + signals.signum
    finally:
        bar.close()
        reader.stop()
        if started and (folder is None or sys.exc_info()[0] is not None):
            # the run did not reach its end (an error, a second Ctrl-C): let observers stop their servers
            for obs in list(watchers):
                with contextlib.suppress(Exception):
                    getattr(obs, "abort", lambda: None)()
        with contextlib.suppress(Exception):
            source.close()
        if writer is not None:
            writer.close()
        if video is not None:
            video.release()
        if folder is not None and video is not None:
            os.replace(folder / "annotated.partial.mp4", folder / "annotated.mp4")
        if rows_file is not None:
            with contextlib.suppress(OSError):  # a failing disk: the rows written are what there is
                rows_file.sync()
        if folder is None:
            stack.close()
    if folder is None:
        raise InputError("no frame could be decoded from the source", path=source.description)
    try:
        with stack:
            summary.warnings.extend((source_warnings or [])[seen_warnings:])  # those raised while reading
            summary.frames_dropped = reader.dropped
            if writer is not None and writer.error is not None:
                summary.warnings.append(f"annotated video: {writer.error}; no annotated video")
            if writer is not None and writer.dropped:
                summary.warnings.append(f"annotated video skips {writer.dropped} frames (the writer fell behind)")
            if summary.frames_dropped:
                summary.warnings.append(f"live source: {summary.frames_dropped} frames dropped (the pipeline took "
                                        f"the newest frame)")
            if summary.internal_errors:
                summary.warnings.append(f"{summary.internal_errors} frames raised an internal error (status "
                                        f"{INTERNAL_ERROR}; tracebacks in errors.log) — please report it")
                summary.exit_code = summary.exit_code or 70
            summary.states, summary.statuses = dict(states), dict(statuses)
            if statuses[SCALE_CONTRADICTION]:  # a configuration error the user must hear about, not a CSV detail
                summary.warnings.append(scale_warning(statuses[SCALE_CONTRADICTION], summary.frames,
                                                      scale_messages.get(True) or scale_messages.get(False, "")))
            if offsets.count:
                summary.offset_mean_mm, summary.offset_std_mm = offsets.mean, offsets.std
                summary.offset_jitter_mm = offsets.diff_std if offsets.count > 2 else math.nan
                summary.heading_mean_deg = headings.mean
            if len(observer_ms):
                lat["observers"] = observer_ms  # watching costs pipeline time in live mode: shown, not hidden
            summary.latency_ms = _latency_stats(lat)
            stats = getattr(send, "stats", None)
            if callable(stats):
                with contextlib.suppress(Exception):
                    summary.handoff = dict(stats())
            yaw_stats = getattr(yaw_rates, "stats", None)  # a live gyro stream: what it sent, what it missed
            if yaw_stats is not None:
                summary.extra["yaw_stream"] = asdict(yaw_stats)
                if yaw_stats.frames_without_rate:
                    summary.warnings.append(f"yaw stream: {yaw_stats.frames_without_rate} frames without a rate (the "
                                            f"stream was silent; the ground map was cleared)")
            try:
                with _signals_deferred():
                    plot_run(folder / "offsets.csv", folder / "offset_plot.png", f"cropline offset: {source.description}",
                             ground_truth_csv)
                summary.outputs["plot"] = str(out_dir / "offset_plot.png")
            except Exception as exc:  # noqa: BLE001 - the frames are kept; the plot is a convenience
                summary.warnings.append(f"no offset plot: {type(exc).__name__}: {exc}")
            if (folder / "annotated.mp4").exists():
                summary.outputs["video"] = str(out_dir / "annotated.mp4")
            summary.complete = True
            notify("close", summary)
            _write_summary(folder, summary)
    except OSError as exc:  # summary.json or the folder's marker: the disk filled up at the end
        stopped = ("" if storage_error is None else
                   f"stopped after {summary.frames} frames: cannot write offsets.csv "
                   f"({storage_error.strerror or storage_error}); ")
        raise StorageError(f"{stopped}offsets.csv holds {summary.frames} frames, every row complete; summary.json "
                           f"not updated ({exc.strerror or exc})", path=out_dir) from None
    return summary
