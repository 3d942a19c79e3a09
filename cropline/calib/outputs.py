"""Writing a calibration's results: camera files (OpenCV YAML and ROS ``camera_info``), the report PNG and a
per-view CSV, all into one output folder that appears only when everything in it is complete.

A calibration whose verdict is ``redo`` gets its report and CSV (to see what went wrong) but no camera file,
unless ``accept_poor``: a file downstream tools would load must never be a result known to be bad.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.calib.images import load_view_grey
from cropline.calib.intrinsics import IntrinsicsResult
from cropline.calib.report import write_intrinsics_report
from cropline.calib.verdict import Verdict
from cropline.fileio import atomic_dir
from cropline.geometry.camfile import CameraFile, save_camera_file

CAMERA_FILE = "camera.yaml"
ROS_FILE = "camera_info.yaml"
REPORT_FILE = "report.png"
VIEWS_FILE = "views.csv"


@dataclass(frozen=True)
class WrittenOutputs:
    """What was written: ``folder``, the files in it, and whether the camera files are among them."""

    folder: Path
    files: tuple[str, ...]
    camera_written: bool


def camera_file_of(result: IntrinsicsResult, verdict: Verdict, *, camera_name: str, source: str = "") -> CameraFile:
    """The calibration as a :class:`CameraFile` (no mount yet), with its quality in the informational keys."""
    s = result.std
    metadata = {
        "nframes": len(result.views),
        "board_width": result.board.cols,
        "board_height": result.board.rows,
        "square_size": result.board.square_mm,
        "flags": int(result.model.flags),
        "avg_reprojection_error": float(result.rms_px),
        "per_view_reprojection_errors": np.asarray(result.per_view_rms_px, dtype=np.float64).reshape(-1, 1),
        "std_intrinsics": np.concatenate(([s.fx, s.fy, s.cx, s.cy], s.dist)).reshape(-1, 1),
        "verdict": verdict.line(),
    }
    if source:
        metadata["source"] = source
    return CameraFile(result.intrinsics, None, camera_name=camera_name, metadata=metadata)


def _write_views_csv(result: IntrinsicsResult, path: Path) -> None:
    used = {v.name: (v, e) for v, e in zip(result.views, result.per_view_rms_px, strict=True)}
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["view", "status", "rms_px", "detector", "edge_width_px", "subpix_half_window_px", "reason"])
        for view, err in used.values():
            out.writerow([view.name, "used", f"{err:.4f}", view.method, f"{view.edge_width_px:.2f}",
                          view.subpix_half_window_px, ""])
        for rej in result.rejected:
            err = result.outlier_rms_px.get(rej.name)
            out.writerow([rej.name, "rejected", "" if err is None else f"{err:.4f}", "", "", "", rej.reason])


def write_intrinsics_outputs(result: IntrinsicsResult, verdict: Verdict, out_dir: str | Path, *,
                             camera_name: str = "camera", source: str = "", force: bool = False,
                             accept_poor: bool = False) -> WrittenOutputs:
    """Write ``camera.yaml``, ``camera_info.yaml``, ``report.png`` and ``views.csv`` into ``out_dir`` atomically."""
    camera_written = verdict.ok or accept_poor
    median_view = result.views[int(np.argsort(result.per_view_rms_px)[len(result.views) // 2])]
    preview = load_view_grey(median_view.name)
    files = []
    with atomic_dir(out_dir, force=force) as tmp:
        if camera_written:
            cam = camera_file_of(result, verdict, camera_name=camera_name, source=source)
            save_camera_file(cam, tmp / CAMERA_FILE, fmt="opencv")
            save_camera_file(cam, tmp / ROS_FILE, fmt="ros")
            files += [CAMERA_FILE, ROS_FILE]
        write_intrinsics_report(result, verdict, tmp / REPORT_FILE, preview_grey=preview)
        _write_views_csv(result, tmp / VIEWS_FILE)
        files += [REPORT_FILE, VIEWS_FILE]
    return WrittenOutputs(Path(out_dir), tuple(files), camera_written)
