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
from cropline.calib.stereo import StereoResult
from cropline.calib.verdict import Verdict, judge_stereo
from cropline.errors import InputError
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


STEREO_FILE = "stereo.yaml"
MAPS_FILE = "rectify_maps.npz"
RECTIFIED_FILE = "rectified.png"
PAIRS_FILE = "pairs.csv"
# Horizontal guide lines on the rectified preview, every this many pixels: matching points must share a line.
RECTIFIED_LINE_SPACING_PX = 32


def _write_stereo_yaml(result: StereoResult, path: Path) -> None:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    try:
        fs.write("board_width", result.board.cols)
        fs.write("board_height", result.board.rows)
        fs.write("square_size", result.board.square_mm)
        fs.write("pairs_used", len(result.pairs))
        fs.write("joint_intrinsics", int(result.joint))
        fs.write("rms", result.rms_px)
        fs.write("epipolar_rms_px", result.epipolar_rms_px)
        fs.write("baseline", result.baseline_mm)
        for key, intr in (("1", result.left), ("2", result.right)):
            fs.write(f"image_size{key}", np.array(intr.size, dtype=np.int32))
            fs.write(f"M{key}", intr.camera_matrix)
            fs.write(f"D{key}", intr.dist_coeffs.reshape(1, -1))
        fs.write("R", result.rotation_right_from_left)
        fs.write("T", result.translation_right_from_left_mm.reshape(3, 1))
        fs.write("E", result.essential)
        fs.write("F", result.fundamental)
        rect = result.rectification
        fs.write("R1", rect.r_left)
        fs.write("R2", rect.r_right)
        fs.write("P1", rect.p_left)
        fs.write("P2", rect.p_right)
        fs.write("Q", rect.q)
    finally:
        fs.release()


def _rectified_preview(result: StereoResult, maps: dict[str, np.ndarray]) -> np.ndarray:
    import cv2

    left_name, right_name = result.pairs[0]
    left = cv2.remap(load_view_grey(left_name), maps["left_x"], maps["left_y"], cv2.INTER_LINEAR)
    right = cv2.remap(load_view_grey(right_name), maps["right_x"], maps["right_y"], cv2.INTER_LINEAR)
    both = cv2.cvtColor(np.hstack((left, right)), cv2.COLOR_GRAY2BGR)
    for v in range(RECTIFIED_LINE_SPACING_PX // 2, both.shape[0], RECTIFIED_LINE_SPACING_PX):
        cv2.line(both, (0, v), (both.shape[1] - 1, v), (0, 200, 0), 1)
    return both


def write_stereo_outputs(result: StereoResult, out_dir: str | Path, *, force: bool = False) -> WrittenOutputs:
    """Write ``stereo.yaml``, ``left.yaml``/``right.yaml`` camera files, ``rectify_maps.npz``, ``rectified.png``
    and ``pairs.csv`` into ``out_dir`` atomically.

    A pair whose :func:`~cropline.calib.verdict.judge_stereo` verdict is ``redo`` (a degenerate baseline: the same
    images for both cameras) is not written: :class:`~cropline.errors.InputError` says why and nothing appears.
    """
    import cv2

    verdict = judge_stereo(result)
    if not verdict.ok:
        raise InputError(f"stereo calibration not written: verdict {verdict.line()}", path=out_dir)

    maps = result.rectification.maps(result.left, result.right)
    files = [STEREO_FILE, "left.yaml", "right.yaml", MAPS_FILE, RECTIFIED_FILE, PAIRS_FILE]
    with atomic_dir(out_dir, force=force) as tmp:
        _write_stereo_yaml(result, tmp / STEREO_FILE)
        for side, intr, cal in (("left", result.left, result.left_calibration),
                                ("right", result.right, result.right_calibration)):
            meta = {"nframes": len(result.pairs), "board_width": result.board.cols,
                    "board_height": result.board.rows, "square_size": result.board.square_mm,
                    "rms": float(result.rms_px), "reprojection_rms_px": float(cal.rms_px),
                    "notes": f"{side} camera of a stereo calibration; see {STEREO_FILE}"}
            save_camera_file(CameraFile(intr, None, camera_name=side, metadata=meta), tmp / f"{side}.yaml")
        np.savez_compressed(tmp / MAPS_FILE, **maps)
        cv2.imwrite(str(tmp / RECTIFIED_FILE), _rectified_preview(result, maps))
        with open(tmp / PAIRS_FILE, "w", newline="") as fh:
            out = csv.writer(fh)
            out.writerow(["left", "right", "status", "left_rms_px", "right_rms_px", "reason"])
            for (ln, rn), err in zip(result.pairs, result.per_pair_rms_px, strict=True):
                out.writerow([ln, rn, "used", f"{err[0]:.4f}", f"{err[1]:.4f}", ""])
            for rej in result.rejected:
                ln, _, rn = rej.name.partition(" | ")
                out.writerow([ln, rn, "rejected", "", "", rej.reason])
    return WrittenOutputs(Path(out_dir), tuple(files), True)
