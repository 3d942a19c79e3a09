"""Camera files: intrinsics + the mount on the tractor, in OpenCV FileStorage YAML or ROS ``camera_info`` YAML.

The project's own format is OpenCV's (what ``cv2.FileStorage`` and OpenCV's calibration sample write), plus
``mount_*`` keys for the pose on the tractor and optional ``implement_*`` keys for the implement's reference point::

    %YAML:1.0
    ---
    camera_name: d435_color
    image_width: 640
    image_height: 480
    camera_matrix: !!opencv-matrix {rows: 3, cols: 3, dt: d, data: [...]}
    distortion_coefficients: !!opencv-matrix {rows: 1, cols: 5, dt: d, data: [...]}
    mount_height_mm: 2500.
    mount_pitch_deg: 30.
    mount_roll_deg: 0.
    mount_yaw_deg: 0.
    mount_lateral_mm: 0.
    mount_forward_mm: 0.
    implement_lateral_mm: 0.
    implement_forward_mm: 0.

ROS ``camera_info`` YAML (``image_width``, ``camera_matrix: {rows, cols, data}``, ``distortion_model``, …) reads and
writes too; there the mount lives under a ``cropline_mount:`` mapping with the same names without the prefix.
Unknown keys are errors (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_open, atomic_path, check_writable
from cropline.geometry.camera import CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount

MOUNT_FIELDS = ("height_mm", "pitch_deg", "roll_deg", "yaw_deg", "lateral_mm", "forward_mm")
IMPLEMENT_FIELDS = ("lateral_mm", "forward_mm")
# Keys that calibration tools write for information; read into ``metadata``, never interpreted.
INFO_KEYS = frozenset({
    "nframes", "nr_of_frames", "board_width", "board_height", "square_size", "aspectRatio", "flags",
    "fix_aspect_ratio", "avg_reprojection_error", "per_view_reprojection_errors", "extrinsic_parameters",
    "image_points", "calibration_time", "calibration_date", "rms", "reprojection_rms_px", "views_used",
    "source", "notes", "std_intrinsics", "verdict",
})


@dataclass(frozen=True)
class CameraFile:
    """What a camera file holds. ``mount`` is ``None`` for an intrinsics-only file."""

    intrinsics: CameraIntrinsics
    mount: CameraMount | None = None
    implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)
    camera_name: str = "camera"
    metadata: dict = field(default_factory=dict)
    path: str | None = None

    def model(self) -> CameraModel:
        """The mounted camera; a file without a mount cannot map pixels to the ground."""
        if self.mount is None:
            raise ConfigError("has no mount_* keys, so pixels cannot be mapped to the ground", path=self.path,
                              hint="add the mount with `cropline calibrate mount` or mount_height_mm/mount_pitch_deg")
        return CameraModel(self.intrinsics, self.mount)


def _read_opencv(path: Path) -> dict:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except (cv2.error, SystemError) as exc:  # OpenCV's parser error arrives wrapped in a SystemError
        text = str(exc.__cause__ or exc)
        found = re.search(r"\((\d+)\): ([^'\n]+)", text)
        line, msg = (int(found.group(1)), found.group(2).strip()) if found else (None, "parse error")
        raise ConfigError(f"not a valid OpenCV YAML file: {msg}", path=path, line=line) from None
    if not fs.isOpened():
        raise ConfigError("could not be opened as OpenCV YAML", path=path)
    try:
        root = fs.root()
        out: dict = {}
        for key in root.keys():
            node = fs.getNode(key)
            try:
                if node.isString():
                    out[key] = node.string()
                elif node.isReal() or node.isInt():
                    out[key] = node.real()
                elif node.isSeq():
                    out[key] = [node.at(i).real() for i in range(node.size())]
                else:
                    out[key] = node.mat()
            except cv2.error as exc:
                detail = str(exc).strip().splitlines()[-1].split("error:")[-1].strip()
                raise ConfigError(f"could not be read as a matrix ({detail})", path=path, field=key) from None
        return out
    finally:
        fs.release()


def _number(value, key: str, path: Path) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"expected a number, got {value!r}", path=path, field=key) from None
    if not math.isfinite(v):
        raise ConfigError(f"expected a finite number, got {v}", path=path, field=key)
    return v


def _matrix(value, key: str, path: Path, shape: tuple[int, ...] | None) -> np.ndarray:
    if isinstance(value, dict):  # ROS style {rows, cols, data}
        data = value.get("data")
        if data is None:
            raise ConfigError("matrix has no 'data'", path=path, field=key)
        arr = np.asarray(data, dtype=np.float64)
        if "rows" in value and "cols" in value:
            try:
                arr = arr.reshape(int(value["rows"]), int(value["cols"]))
            except ValueError:
                raise ConfigError(f"data has {arr.size} values, not rows×cols = {value['rows']}×{value['cols']}",
                                  path=path, field=key) from None
    elif value is None:
        raise ConfigError("is empty or not a matrix", path=path, field=key)
    else:
        arr = np.asarray(value, dtype=np.float64)
    if shape is not None and arr.size != int(np.prod(shape)):
        raise ConfigError(f"expected {shape[0]}x{shape[1]} values, got {arr.size}", path=path, field=key)
    if not np.all(np.isfinite(arr)):
        raise ConfigError("contains a non-finite value", path=path, field=key)
    return arr.reshape(shape) if shape is not None else arr.reshape(-1)


def _build(raw: dict, path: Path, mount_raw: dict | None, implement_raw: dict | None, name: str,
           info: dict, validate_view: bool) -> CameraFile:
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in raw or raw[key] is None:
            raise ConfigError("missing required key", path=path, field=key)
    width = _number(raw["image_width"], "image_width", path)
    height = _number(raw["image_height"], "image_height", path)
    if width <= 0 or height <= 0 or width != int(width) or height != int(height):
        raise ConfigError(f"image size must be positive integers, got {width}x{height}", path=path, field="image_width")
    k = _matrix(raw["camera_matrix"], "camera_matrix", path, (3, 3))
    dist = np.zeros(0)
    if raw.get("distortion_coefficients") is not None:
        dist = _matrix(raw["distortion_coefficients"], "distortion_coefficients", path, None)
    try:
        intr = CameraIntrinsics(k, dist, int(width), int(height))
    except ValueError as exc:
        raise ConfigError(str(exc), path=path, field="camera_matrix") from None

    mount = None
    if mount_raw:
        values = {}
        for key, value in mount_raw.items():
            if key not in MOUNT_FIELDS:
                raise ConfigError(f"unknown mount field; expected one of {', '.join(MOUNT_FIELDS)}", path=path,
                                  field=f"mount_{key}")
            values[key] = _number(value, f"mount_{key}", path)
        for required in ("height_mm", "pitch_deg"):
            if required not in values:
                raise ConfigError("missing; a mount needs at least height and pitch", path=path,
                                  field=f"mount_{required}")
        if values["height_mm"] <= 0:
            raise ConfigError(f"must be positive (camera height above the ground), got {values['height_mm']}",
                              path=path, field="mount_height_mm")
        try:
            mount = CameraMount(**values)
        except ValueError as exc:
            raise ConfigError(str(exc), path=path, field="mount") from None
        if validate_view and not CameraModel(intr, mount).sees_ground():
            raise ConfigError(
                f"pitch {mount.pitch_deg:g}° puts the horizon below the image bottom: the camera sees no ground",
                path=path, field="mount_pitch_deg", hint="pitch is the down-tilt in degrees, positive looks down")
    implement = (0.0, 0.0)
    if implement_raw:
        for key in implement_raw:
            if key not in IMPLEMENT_FIELDS:
                raise ConfigError(f"unknown implement field; expected one of {', '.join(IMPLEMENT_FIELDS)}",
                                  path=path, field=f"implement_{key}")
        implement = (_number(implement_raw.get("lateral_mm", 0.0), "implement_lateral_mm", path),
                     _number(implement_raw.get("forward_mm", 0.0), "implement_forward_mm", path))
    return CameraFile(intr, mount, implement, name, info, str(path))


def load_camera_file(path: str | Path, *, validate_view: bool = True) -> CameraFile:
    """Read an OpenCV-YAML or ROS ``camera_info`` camera file, validating every key.

    Raises :class:`~cropline.errors.ConfigError` (exit code 2 in the CLI) naming the file and field.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such camera file", path=path, hint="see calibration/ for examples")
    head = path.read_bytes()[:64].lstrip()
    if head.startswith(b"%YAML"):
        raw = _read_opencv(path)
        known = {"image_width", "image_height", "camera_matrix", "distortion_coefficients", "camera_name"}
        mount_raw, impl_raw, info = {}, {}, {}
        for key, value in raw.items():
            if key.startswith("mount_"):
                mount_raw[key[len("mount_"):]] = value
            elif key.startswith("implement_"):
                impl_raw[key[len("implement_"):]] = value
            elif key in INFO_KEYS:
                info[key] = value
            elif key not in known:
                raise ConfigError("unknown key", path=path, field=key,
                                  hint="expected image_width, image_height, camera_matrix, distortion_coefficients, "
                                       "camera_name, mount_*, implement_*")
        name = str(raw.get("camera_name") or path.stem)
        return _build(raw, path, mount_raw, impl_raw, name, info, validate_view)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise ConfigError(f"not valid YAML: {getattr(exc, 'problem', exc)}", path=path, line=line) from None
    except UnicodeDecodeError:
        raise ConfigError("not a text file", path=path) from None
    if not isinstance(raw, dict):
        raise ConfigError("expected a YAML mapping (OpenCV '%YAML:1.0' or ROS camera_info)", path=path)
    known = {"image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
             "distortion_coefficients", "rectification_matrix", "projection_matrix", "cropline_mount",
             "cropline_implement"}
    for key in raw:
        if key not in known and key not in INFO_KEYS:
            raise ConfigError("unknown key", path=path, field=str(key),
                              hint="expected ROS camera_info keys and optionally cropline_mount/cropline_implement")
    model = raw.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", None):
        raise ConfigError(f"distortion model {model!r} is not supported (plumb_bob, rational_polynomial)",
                          path=path, field="distortion_model")
    for sub in ("cropline_mount", "cropline_implement"):
        if raw.get(sub) is not None and not isinstance(raw[sub], dict):
            raise ConfigError("expected a mapping", path=path, field=sub)
    info = {k: v for k, v in raw.items() if k in INFO_KEYS}
    return _build(raw, path, raw.get("cropline_mount"), raw.get("cropline_implement"),
                  str(raw.get("camera_name") or path.stem), info, validate_view)


def save_camera_file(camera: CameraFile, path: str | Path, *, fmt: str = "opencv", force: bool = False) -> Path:
    """Write ``camera`` as OpenCV YAML (``fmt='opencv'``) or ROS ``camera_info`` (``fmt='ros'``), atomically."""
    path = check_writable(path, force=force)
    intr = camera.intrinsics
    if fmt == "opencv":
        with atomic_path(path.with_suffix(".yaml") if path.suffix not in (".yaml", ".yml") else path) as tmp:
            fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
            fs.write("camera_name", camera.camera_name)
            fs.write("image_width", intr.width_px)
            fs.write("image_height", intr.height_px)
            fs.write("camera_matrix", intr.camera_matrix)
            fs.write("distortion_coefficients", intr.dist_coeffs.reshape(1, -1) if intr.dist_coeffs.size
                     else np.zeros((1, 5)))
            if camera.mount is not None:
                for name in MOUNT_FIELDS:
                    fs.write(f"mount_{name}", float(getattr(camera.mount, name)))
            if camera.implement_xy_tractor_mm != (0.0, 0.0):
                fs.write("implement_lateral_mm", float(camera.implement_xy_tractor_mm[0]))
                fs.write("implement_forward_mm", float(camera.implement_xy_tractor_mm[1]))
            for key, value in camera.metadata.items():
                if key in INFO_KEYS and value is not None:
                    fs.write(key, np.asarray(value) if isinstance(value, list | tuple | np.ndarray) else value)
            fs.release()
        return path
    if fmt == "ros":
        dist = intr.dist_coeffs if intr.dist_coeffs.size else np.zeros(5)
        p = np.hstack((intr.camera_matrix, np.zeros((3, 1))))
        doc = {
            "image_width": intr.width_px,
            "image_height": intr.height_px,
            "camera_name": camera.camera_name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": intr.camera_matrix.reshape(-1).tolist()},
            "distortion_model": "plumb_bob" if dist.size <= 5 else "rational_polynomial",
            "distortion_coefficients": {"rows": 1, "cols": int(dist.size), "data": dist.tolist()},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).reshape(-1).tolist()},
            "projection_matrix": {"rows": 3, "cols": 4, "data": p.reshape(-1).tolist()},
        }
        if camera.mount is not None:
            doc["cropline_mount"] = {name: float(getattr(camera.mount, name)) for name in MOUNT_FIELDS}
        if camera.implement_xy_tractor_mm != (0.0, 0.0):
            doc["cropline_implement"] = dict(zip(IMPLEMENT_FIELDS, map(float, camera.implement_xy_tractor_mm),
                                                 strict=True))
        with atomic_open(path) as fh:
            yaml.safe_dump(doc, fh, sort_keys=False)
        return path
    raise InputError(f"unknown camera file format {fmt!r}; expected 'opencv' or 'ros'")
