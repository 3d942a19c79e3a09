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
Keys that OpenCV's calibration sample writes (``calibration_time``, ``nr_of_frames``, ``fisheye_model``,
``per_view_reprojection_errors``, ``extrinsic_parameters``, ``grid_points``, …) are read as information. Other
unknown keys are warned about (``warnings.warn`` naming the file and key) and ignored, or refused with
``strict=True``. Unknown ``mount_*`` / ``implement_*`` fields are always errors: a typo there must not silently
fall back to a default.

Every value is validated: matrices must be numbers of the right shape, nothing may be NaN or infinite, each mount
angle is checked against its own range, and the lens distortion must be invertible over the whole image
(the radial mapping increasing up to the image corners), else :class:`~cropline.errors.ConfigError` names the file
and the field.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_path, check_writable
from cropline.geometry.camera import CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount

MOUNT_FIELDS = ("height_mm", "pitch_deg", "roll_deg", "yaw_deg", "lateral_mm", "forward_mm")
IMPLEMENT_FIELDS = ("lateral_mm", "forward_mm")
#: Physically sensible range of each mount field, ``(low, high, low_inclusive, high_inclusive, what)``.
MOUNT_RANGES: dict[str, tuple[float, float, bool, bool, str]] = {
    "height_mm": (0.0, 20_000.0, False, False, "camera height above the ground, mm"),
    "pitch_deg": (0.0, 90.0, False, True, "down-tilt in degrees, positive looks down, 90 = straight down"),
    "roll_deg": (-45.0, 45.0, True, True, "turn about the optical axis, degrees"),
    "yaw_deg": (-45.0, 45.0, True, True, "turn about the vertical, degrees, positive left"),
    "lateral_mm": (-20_000.0, 20_000.0, True, True, "optical centre right of the tractor's centre line, mm"),
    "forward_mm": (-20_000.0, 20_000.0, True, True, "optical centre ahead of the tractor's reference point, mm"),
}
#: Implement reference point offsets beyond this many mm from the tractor's reference are refused.
IMPLEMENT_LIMIT_MM = 30_000.0
#: Largest image side accepted, pixels.
MAX_IMAGE_SIDE_PX = 65_536
#: Largest factor by which distortion may magnify or shrink the radius of the image corners.
DISTORTION_MAX_SCALE = 4.0
#: The image corners, undistorted and distorted again, must come back within this many pixels.
DISTORTION_ROUND_TRIP_PX = 0.5
# Keys that calibration tools write for information; read into ``metadata``, never interpreted. These include
# everything OpenCV's calibration samples (``calibration.cpp``, the tutorial's ``camera_calibration.cpp``) write.
INFO_KEYS = frozenset({
    "nframes", "nr_of_frames", "board_width", "board_height", "square_size", "aspectRatio", "flags",
    "fix_aspect_ratio", "avg_reprojection_error", "per_view_reprojection_errors", "extrinsic_parameters",
    "image_points", "grid_points", "fisheye_model", "calibration_time", "calibration_date", "rms",
    "reprojection_rms_px", "views_used", "source", "notes", "std_intrinsics", "verdict",
})
_OPENCV_KEYS = frozenset({"image_width", "image_height", "camera_matrix", "distortion_coefficients", "camera_name"})
_ROS_KEYS = frozenset({"image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
                       "distortion_coefficients", "rectification_matrix", "projection_matrix", "cropline_mount",
                       "cropline_implement"})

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


def _node_value(fs_node, key: str, path: Path):
    """An OpenCV FileNode as plain Python: str, float, list (recursively), ndarray (``!!opencv-matrix``) or dict."""
    if fs_node.isNone():
        return None
    if fs_node.isString():
        return fs_node.string()
    if fs_node.isReal() or fs_node.isInt():
        return fs_node.real()
    if fs_node.isSeq():
        return [_node_value(fs_node.at(i), key, path) for i in range(fs_node.size())]
    if fs_node.isMap():
        if "dt" in fs_node.keys():  # !!opencv-matrix {rows, cols, dt, data}
            try:
                return fs_node.mat()
            except cv2.error as exc:
                detail = str(exc).strip().splitlines()[-1].split("error:")[-1].strip()
                raise ConfigError(f"could not be read as a matrix ({detail})", path=path, field=key) from None
        return {k: _node_value(fs_node.getNode(k), key, path) for k in fs_node.keys()}
    return None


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
        if not root.isMap():
            raise ConfigError("expected a mapping of keys (camera_matrix, distortion_coefficients, …)", path=path)
        return {key: _node_value(fs.getNode(key), key, path) for key in root.keys()}
    finally:
        fs.release()


def _number(value, key: str, path: Path) -> float:
    if isinstance(value, bool) or value is None:
        raise ConfigError(f"expected a number, got {value!r}", path=path, field=key)
    try:
        v = float(value)
    except (TypeError, ValueError):
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise ConfigError(f"expected a number, got {shown}", path=path, field=key) from None
    if not math.isfinite(v):
        raise ConfigError(f"expected a finite number, got {v}", path=path, field=key)
    return v


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_numeric_tree(value, key: str, path: Path, depth: int = 0) -> None:
    """Refuse anything in a matrix's data that is not a number or a list of numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ConfigError(f"expected numbers, got {value.dtype} data", path=path, field=key)
        return
    if isinstance(value, bool) or not isinstance(value, (int, float, list, tuple)):
        kind = "a string" if isinstance(value, str) else ("a mapping" if isinstance(value, dict)
                                                           else type(value).__name__)
        raise ConfigError(f"expected a matrix of numbers, found {kind} {_short(value)}", path=path, field=key)
    if isinstance(value, (list, tuple)):
        if depth >= 3:
            raise ConfigError("matrix data nested too deep (expected a flat list or a list of rows)", path=path,
                              field=key)
        for item in value:
            _check_numeric_tree(item, key, path, depth + 1)


def _matrix(value, key: str, path: Path, shape: tuple[int, ...] | None) -> np.ndarray:
    rows = cols = None
    if isinstance(value, np.ndarray):
        data = value
    elif isinstance(value, dict):  # ROS style {rows, cols, data}
        if "data" not in value or value["data"] is None:
            raise ConfigError("matrix has no 'data'", path=path, field=key)
        data = value["data"]
        if "rows" in value or "cols" in value:
            try:
                rows, cols = int(_number(value.get("rows"), key, path)), int(_number(value.get("cols"), key, path))
            except ConfigError:
                raise ConfigError(f"rows and cols must be integers, got rows={_short(value.get('rows'))}, "
                                  f"cols={_short(value.get('cols'))}", path=path, field=key) from None
    elif value is None:
        raise ConfigError("is empty or not a matrix", path=path, field=key)
    else:
        data = value
    _check_numeric_tree(data, key, path)
    try:
        arr = np.asarray(data, dtype=np.float64)
    except (ValueError, TypeError):
        raise ConfigError("matrix rows have different lengths (ragged data)", path=path, field=key) from None
    if rows is not None:
        if rows * cols != arr.size or rows <= 0 or cols <= 0:
            raise ConfigError(f"data has {arr.size} values, not rows×cols = {rows}×{cols}", path=path,
                              field=key) from None
        arr = arr.reshape(rows, cols)
    if shape is not None and arr.size != int(np.prod(shape)):
        raise ConfigError(f"expected {'x'.join(map(str, shape))} values, got {arr.size}", path=path, field=key)
    if not np.all(np.isfinite(arr)):
        raise ConfigError("contains a non-finite value (NaN or infinity)", path=path, field=key)
    return arr.reshape(shape) if shape is not None else arr.reshape(-1)


def distortion_problem(intr: CameraIntrinsics) -> str | None:
    """Why ``intr``'s distortion cannot describe a real lens over its image, or ``None`` when it can.

    Three checks: (1) the radial mapping ``r_distorted(r_undistorted)`` must increase from the centre out to the
    image corners' undistorted radius (a mapping that turns back folds two directions onto one pixel: a
    polynomial fitted beyond its data, or a typo like ``k1 = -5``); (2) the corners' radius may change by at most
    :data:`DISTORTION_MAX_SCALE` (``k1 = 1000`` squeezes the whole view into a few degrees); (3) every image corner and edge midpoint,
    undistorted and distorted again, must come back within :data:`DISTORTION_ROUND_TRIP_PX` (the iterative
    undistortion diverges for absurd coefficients such as ``k1 = 1000``).
    """
    d = intr.dist_coeffs
    if d.size == 0 or not np.any(d):
        return None
    c = np.zeros(14)
    c[: d.size] = d
    k1, k2, _p1, _p2, k3, k4, k5, k6 = c[:8]
    w, h = intr.width_px, intr.height_px
    edge = np.array([[0, 0], [w, 0], [0, h], [w, h], [w / 2, 0], [w / 2, h], [0, h / 2], [w, h / 2]], dtype=float)
    xd = (edge[:, 0] - intr.cx) / intr.fx
    yd = (edge[:, 1] - intr.cy) / intr.fy
    r_corner = float(np.max(np.hypot(xd, yd)))
    r = np.linspace(0.0, 20.0, 40_001)  # up to 87° off axis, steps of 5e-4
    r2 = r * r
    den = 1 + k4 * r2 + k5 * r2**2 + k6 * r2**3
    rd = r * (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / np.where(den > 0, den, np.nan)
    reach = np.flatnonzero(rd >= r_corner)
    end = int(reach[0]) if reach.size else len(r) - 1
    seg_den, seg = den[: end + 1], rd[: end + 1]
    if np.any(seg_den <= 0) or not np.all(np.isfinite(seg)):
        return "radial distortion has a pole inside the image (1 + k4 r² + k5 r⁴ + k6 r⁶ reaches 0)"
    step = np.diff(seg)
    if np.any(step <= 0) or not reach.size:
        peak = int(np.nanargmax(rd[: end + 1]))
        return (f"radial distortion is not monotonic over the image: r_distorted peaks at {rd[peak]:.3f} "
                f"(undistorted r = {r[peak]:.3f}) before the image corners at r_distorted {r_corner:.3f}, so "
                "pixels near the edge have two or no directions; these coefficients describe no real lens")
    scale = r_corner / r[end]
    if not 1 / DISTORTION_MAX_SCALE <= scale <= DISTORTION_MAX_SCALE:
        return (f"distortion {'magnifies' if scale > 1 else 'shrinks'} the image corners {max(scale, 1 / scale):.1f}x "
                f"against the pinhole (undistorted r = {r[end]:.3f}, distorted {r_corner:.3f}); real lenses stay "
                f"within {DISTORTION_MAX_SCALE:g}x, these coefficients describe no real lens")
    try:
        back = intr.distort_normalized(intr.undistort_to_normalized(edge))
    except (cv2.error, ValueError):
        return None  # tilted-sensor models are not round-tripped here
    err = np.hypot(*(back - edge).T)
    worst = int(np.argmax(np.where(np.isfinite(err), err, np.inf)))
    if not np.isfinite(err[worst]) or err[worst] > DISTORTION_ROUND_TRIP_PX:
        return (f"distortion cannot be inverted over the image: the image point ({edge[worst, 0]:g}, "
                f"{edge[worst, 1]:g}) px, undistorted and distorted again, comes back "
                f"{err[worst]:.3g} px off; these coefficients describe no real lens")
    return None


def _check_in_range(value: float, key: str, path: Path, low: float, high: float, low_in: bool, high_in: bool,
                    what: str) -> None:
    ok_low = value >= low if low_in else value > low
    ok_high = value <= high if high_in else value < high
    if not (ok_low and ok_high):
        interval = f"{'[' if low_in else '('}{low:g}, {high:g}{']' if high_in else ')'}"
        raise ConfigError(f"{value:g} is outside {interval} ({what})", path=path, field=key)


def _check_info(info: dict, path: Path) -> None:
    for key, value in info.items():
        if key == "fisheye_model":
            if _number(value, key, path) != 0:
                raise ConfigError("is a fisheye calibration; only the pinhole model with OpenCV's "
                                  "(k1, k2, p1, p2, k3, …) distortion is supported", path=path, field=key,
                                  hint="calibrate without the fisheye model")
        elif isinstance(value, bool):
            continue
        elif isinstance(value, (int, float)):
            _number(value, key, path)
        elif isinstance(value, np.ndarray) and value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise ConfigError("contains a non-finite value (NaN or infinity)", path=path, field=key)


def _build(raw: dict, path: Path, mount_raw: dict | None, implement_raw: dict | None, name: str,
           info: dict, validate_view: bool) -> CameraFile:
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in raw or raw[key] is None:
            raise ConfigError("missing required key", path=path, field=key)
    size = {}
    for key in ("image_width", "image_height"):
        v = _number(raw[key], key, path)
        if v <= 0 or v != int(v) or v > MAX_IMAGE_SIDE_PX:
            raise ConfigError(f"must be a positive integer number of pixels (at most {MAX_IMAGE_SIDE_PX}), got {v:g}",
                              path=path, field=key)
        size[key] = int(v)
    width, height = size["image_width"], size["image_height"]
    k = _matrix(raw["camera_matrix"], "camera_matrix", path, (3, 3))
    if not np.allclose(k[2], [0.0, 0.0, 1.0]) or k[1, 0] != 0:
        raise ConfigError(f"expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got last row {k[2].tolist()} "
                          "(a transposed matrix?)", path=path, field="camera_matrix")
    if not (k[0, 0] > 0 and k[1, 1] > 0):
        raise ConfigError(f"focal lengths must be positive, got fx={k[0, 0]:g}, fy={k[1, 1]:g}", path=path,
                          field="camera_matrix")
    if not (0 <= k[0, 2] <= width and 0 <= k[1, 2] <= height):
        raise ConfigError(f"principal point ({k[0, 2]:g}, {k[1, 2]:g}) is outside the {width}x{height} image "
                          "(a matrix for another resolution?)", path=path, field="camera_matrix")
    dist = np.zeros(0)
    if raw.get("distortion_coefficients") is not None:
        dist = _matrix(raw["distortion_coefficients"], "distortion_coefficients", path, None)
    if dist.size not in (0, 4, 5, 8, 12, 14):
        raise ConfigError(f"expected 0, 4, 5, 8, 12 or 14 coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6 …]]), got "
                          f"{dist.size}", path=path, field="distortion_coefficients")
    model = raw.get("distortion_model")
    if model == "plumb_bob" and dist.size > 5:
        raise ConfigError(f"has {dist.size} coefficients but distortion_model is plumb_bob (at most 5: "
                          "k1 k2 p1 p2 k3)", path=path, field="distortion_coefficients")
    try:
        intr = CameraIntrinsics(k, dist, width, height)
    except ValueError as exc:
        field_name = "distortion_coefficients" if "dist" in str(exc) else "camera_matrix"
        raise ConfigError(str(exc), path=path, field=field_name) from None
    problem = distortion_problem(intr)
    if problem is not None:
        raise ConfigError(problem, path=path, field="distortion_coefficients",
                          hint="recalibrate with views that reach the image corners, or a simpler model")
    for key, shape in (("rectification_matrix", (3, 3)), ("projection_matrix", (3, 4))):
        if raw.get(key) is not None:
            _matrix(raw[key], key, path, shape)
    _check_info(info, path)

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
            raise ConfigError(f"must be positive (camera height above the ground), got {values['height_mm']:g}",
                              path=path, field="mount_height_mm")
        for key, value in values.items():
            _check_in_range(value, f"mount_{key}", path, *MOUNT_RANGES[key])
        try:
            mount = CameraMount(**values)
        except ValueError as exc:
            bad = next((f for f in MOUNT_FIELDS if str(exc).startswith(f)), None)
            raise ConfigError(str(exc), path=path, field=f"mount_{bad}" if bad else "mount") from None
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
        for key, value in zip(IMPLEMENT_FIELDS, implement, strict=True):
            _check_in_range(value, f"implement_{key}", path, -IMPLEMENT_LIMIT_MM, IMPLEMENT_LIMIT_MM, True, True,
                            "implement reference point from the tractor's, mm")
    return CameraFile(intr, mount, implement, name, info, str(path))


def _unknown_key(path: Path, key: str, strict: bool, expected: str) -> None:
    if strict:
        raise ConfigError("unknown key", path=path, field=key, hint=f"expected {expected}")
    warnings.warn(f"{path}: {key}: unknown key, ignored (expected {expected})", UserWarning, stacklevel=3)


def _camera_name(raw: dict, path: Path) -> str:
    name = raw.get("camera_name")
    if name is None or name == "":
        return path.stem
    if not isinstance(name, str | int | float) or isinstance(name, bool):
        raise ConfigError(f"expected a name, got {_short(name)}", path=path, field="camera_name")
    return str(name)


#: What ``strict=None`` means in :func:`load_camera_file`; ``cropline --strict`` sets it for the whole command.
STRICT_KEYS = [False]


def load_camera_file(path: str | Path, *, validate_view: bool = True, strict: bool | None = None) -> CameraFile:
    """Read an OpenCV-YAML or ROS ``camera_info`` camera file, validating every key.

    Keys OpenCV's calibration samples write are read into ``metadata``; other unknown keys are warned about
    (``warnings.warn``) and ignored, or refused when ``strict``.

    Raises :class:`~cropline.errors.ConfigError` (exit code 2 in the CLI) naming the file and field.
    """
    strict = STRICT_KEYS[0] if strict is None else strict
    path = Path(path)
    if not path.is_file():
        raise InputError("no such camera file", path=path, hint="see calibration/ for examples")
    try:
        head = path.read_bytes()[:64].lstrip()
    except OSError as exc:
        raise InputError(f"cannot read camera file: {exc.strerror}", path=path) from None
    if head.startswith(b"%YAML"):
        raw = _read_opencv(path)
        mount_raw, impl_raw, info = {}, {}, {}
        for key, value in raw.items():
            if key.startswith("mount_"):
                mount_raw[key[len("mount_"):]] = value
            elif key.startswith("implement_"):
                impl_raw[key[len("implement_"):]] = value
            elif key in INFO_KEYS:
                info[key] = value
            elif key not in _OPENCV_KEYS:
                _unknown_key(path, key, strict, "image_width, image_height, camera_matrix, distortion_coefficients, "
                                                "camera_name, mount_*, implement_*")
        return _build(raw, path, mount_raw, impl_raw, _camera_name(raw, path), info, validate_view)
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = None if mark is None else mark.line + 1
        raise ConfigError(f"not valid YAML: {getattr(exc, 'problem', exc)}", path=path, line=line) from None
    except UnicodeDecodeError:
        raise ConfigError("not a text file (binary content); expected OpenCV '%YAML:1.0' or ROS camera_info YAML",
                          path=path) from None
    if not isinstance(raw, dict):
        raise ConfigError("expected a YAML mapping (OpenCV '%YAML:1.0' or ROS camera_info)", path=path)
    for key in raw:
        if key not in _ROS_KEYS and key not in INFO_KEYS:
            _unknown_key(path, str(key), strict, "ROS camera_info keys and optionally cropline_mount/"
                                                 "cropline_implement")
    model = raw.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial", None):
        raise ConfigError(f"distortion model {model!r} is not supported (plumb_bob, rational_polynomial)",
                          path=path, field="distortion_model")
    for sub in ("cropline_mount", "cropline_implement"):
        if raw.get(sub) is not None and not isinstance(raw[sub], dict):
            raise ConfigError("expected a mapping", path=path, field=sub)
    info = {k: v for k, v in raw.items() if k in INFO_KEYS}
    return _build(raw, path, raw.get("cropline_mount"), raw.get("cropline_implement"), _camera_name(raw, path),
                  info, validate_view)


def save_camera_file(camera: CameraFile, path: str | Path, *, fmt: str = "opencv", force: bool = False) -> Path:
    """Write ``camera`` as OpenCV YAML (``fmt='opencv'``) or ROS ``camera_info`` (``fmt='ros'``), atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        raise InputError("a camera file is YAML: give a name ending in .yaml or .yml", path=path)
    path = check_writable(path, force=force)
    intr = camera.intrinsics
    if fmt == "opencv":
        with atomic_path(path) as tmp:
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
            _readable_or_refuse(tmp, path)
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
        with atomic_path(path) as tmp:
            with open(tmp, "w") as fh:
                yaml.safe_dump(doc, fh, sort_keys=False)
            _readable_or_refuse(tmp, path)
        return path
    raise InputError(f"unknown camera file format {fmt!r}; expected 'opencv' or 'ros'")


def _readable_or_refuse(tmp: Path, path: Path) -> None:
    """Write only what :func:`load_camera_file` reads back: a file the loader would refuse is never published."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            load_camera_file(tmp, validate_view=False)
    except ConfigError as exc:
        raise ConfigError(f"not written, it would not load: {exc.detail}", path=path, field=exc.field) from None
