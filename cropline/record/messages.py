"""One frame of a run as Foxglove messages: the channels that the MCAP log and the live server both carry.

Every message is JSON (``message_encoding="json"``) under a JSON schema (``encoding="jsonschema"``). The
Foxglove schemas below are written here with the field names of the published ``foxglove.*`` schemas (only the
fields cropline fills; Foxglove reads a message by field name). ``cropline.Offset`` is cropline's own.

Channels (topic → schema):

* ``/camera/image`` — ``foxglove.CompressedImage``: the camera frame as JPEG (every ``log_every``-th frame).
* ``/camera/annotations`` — ``foxglove.ImageAnnotations``: detection boxes (closed polygons), plant points, the
  fitted rows projected back into the image (line strips), and a text line; with the images.
* ``/cropline/offset`` — ``cropline.Offset``: every frame, the ``offsets.csv`` row with numbers as numbers
  (``null`` where the CSV is empty) plus the run's speed.
* ``/camera/calibration`` — ``foxglove.CameraCalibration`` (calibrated runs only), once at the start.
* ``/tf`` — ``foxglove.FrameTransform`` ``tractor`` → ``camera`` (calibrated runs only), once at the start.

Times: a frame's message time (log and publish time, and the ``timestamp`` fields) is the run's wall-clock start
plus the frame's ``time_s``, in nanoseconds, so a log plays back at the camera's rate. Pixels: cropline's and
Foxglove's image coordinates both put the origin at the top-left *corner* of the top-left pixel; no conversion.
Lengths in ``/tf`` are metres (Foxglove's unit); everything in ``/cropline/offset`` keeps the CSV's units.
"""

from __future__ import annotations

import base64
import json
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.offset.pipeline import FrameResult

TOPIC_IMAGE = "/camera/image"
TOPIC_ANNOTATIONS = "/camera/annotations"
TOPIC_OFFSET = "/cropline/offset"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_TF = "/tf"
CAMERA_FRAME = "camera"
TRACTOR_FRAME = "tractor"
OFFSET_SCHEMA_NAME = "cropline.Offset"

# --- JSON schemas (field names as in the published foxglove schemas) ---------------------------------------------

_TIME = {"type": "object", "title": "time",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_COLOR = {"title": "foxglove.Color", "type": "object",
          "properties": {c: {"type": "number"} for c in "rgba"}, "required": list("rgba")}
_POINT2 = {"title": "foxglove.Point2", "type": "object",
           "properties": {"x": {"type": "number"}, "y": {"type": "number"}}, "required": ["x", "y"]}
_VECTOR3 = {"title": "foxglove.Vector3", "type": "object",
            "properties": {c: {"type": "number"} for c in "xyz"}, "required": list("xyz")}
_QUATERNION = {"title": "foxglove.Quaternion", "type": "object",
               "properties": {c: {"type": "number"} for c in "xyzw"}, "required": list("xyzw")}


def _obj(title: str, properties: dict, required: list[str] | None = None) -> dict:
    out = {"title": title, "type": "object", "properties": properties}
    if required:
        out["required"] = required
    return out


SCHEMAS: dict[str, dict] = {
    "foxglove.CompressedImage": _obj("foxglove.CompressedImage", {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"}, "format": {"type": "string"}}),
    "foxglove.ImageAnnotations": _obj("foxglove.ImageAnnotations", {
        "circles": {"type": "array", "items": _obj("foxglove.CircleAnnotation", {
            "timestamp": _TIME, "position": _POINT2, "diameter": {"type": "number"},
            "thickness": {"type": "number"}, "fill_color": _COLOR, "outline_color": _COLOR})},
        "points": {"type": "array", "items": _obj("foxglove.PointsAnnotation", {
            "timestamp": _TIME,
            "type": {"title": "foxglove.PointsAnnotationType",
                     "oneOf": [{"title": t, "const": i} for i, t in
                               enumerate(("UNKNOWN", "POINTS", "LINE_LOOP", "LINE_STRIP", "LINE_LIST"))]},
            "points": {"type": "array", "items": _POINT2}, "outline_color": _COLOR,
            "outline_colors": {"type": "array", "items": _COLOR}, "fill_color": _COLOR,
            "thickness": {"type": "number"}})},
        "texts": {"type": "array", "items": _obj("foxglove.TextAnnotation", {
            "timestamp": _TIME, "position": _POINT2, "text": {"type": "string"}, "font_size": {"type": "number"},
            "text_color": _COLOR, "background_color": _COLOR})}}),
    "foxglove.CameraCalibration": _obj("foxglove.CameraCalibration", {
        "timestamp": _TIME, "frame_id": {"type": "string"},
        "width": {"type": "integer", "minimum": 0}, "height": {"type": "integer", "minimum": 0},
        "distortion_model": {"type": "string"}, "D": {"type": "array", "items": {"type": "number"}},
        "K": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
        "R": {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9},
        "P": {"type": "array", "items": {"type": "number"}, "minItems": 12, "maxItems": 12}}),
    "foxglove.FrameTransform": _obj("foxglove.FrameTransform", {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VECTOR3, "rotation": _QUATERNION},
        ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]),
}

# cropline.Offset: the offsets.csv columns. Numbers where the CSV has numbers, null where it is empty.
OFFSET_INTEGER_FIELDS = ("frame", "plants", "rows")
OFFSET_STRING_FIELDS = ("state", "status", "message")


def _offset_schema(columns: tuple[str, ...]) -> dict:
    props: dict = {"timestamp": _TIME, "speed_mps": {"type": ["number", "null"],
                                                     "description": "forward speed the run was given (m/s)"},
                   "handoff_sent": {"type": ["boolean", "null"],
                                    "description": "the frame went out to the controller (null: no hand-off)"}}
    for c in columns:
        if c in OFFSET_INTEGER_FIELDS:
            props[c] = {"type": "integer"}
        elif c in OFFSET_STRING_FIELDS:
            props[c] = {"type": "string"}
        else:
            props[c] = {"type": ["number", "null"]}
    return {"title": OFFSET_SCHEMA_NAME,
            "description": "cropline's per-frame offset: the offsets.csv row (units in the column names; "
                           "offset + = implement right of the row), null where the CSV cell is empty",
            "type": "object", "properties": props, "required": list(columns)}


def _csv_columns() -> tuple[str, ...]:
    from cropline.offset.run import CSV_COLUMNS

    return CSV_COLUMNS


SCHEMAS[OFFSET_SCHEMA_NAME] = _offset_schema(_csv_columns())

#: topic → schema name, in the order the channels are registered
CHANNELS: dict[str, str] = {
    TOPIC_IMAGE: "foxglove.CompressedImage",
    TOPIC_ANNOTATIONS: "foxglove.ImageAnnotations",
    TOPIC_OFFSET: OFFSET_SCHEMA_NAME,
    TOPIC_CALIBRATION: "foxglove.CameraCalibration",
    TOPIC_TF: "foxglove.FrameTransform",
}


def schema_bytes(name: str) -> bytes:
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()


# --- messages ------------------------------------------------------------------------------------------------------

def stamp(t_ns: int) -> dict:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def _color(b: int, g: int, r: int, a: float = 1.0) -> dict:
    return {"r": r / 255.0, "g": g / 255.0, "b": b / 255.0, "a": a}


# BGR like cropline.offset.draw
GREEN, YELLOW, RED, CYAN, WHITE = (60, 220, 60), (0, 220, 255), (40, 40, 230), (230, 200, 0), (255, 255, 255)
STATE_COLOURS = {"tracking": GREEN, "coasting": YELLOW, "lost": RED}
_CLEAR = {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}


def offset_record(row: dict, speed_mps: float | None, t_ns: int) -> dict:
    """The ``cropline.Offset`` message for one CSV row (``row``: column → the CSV's text)."""
    out: dict = {"timestamp": stamp(t_ns), "speed_mps": speed_mps}
    for key, text in row.items():
        if key == "handoff_sent":
            out[key] = None if text is None else bool(text)
        elif key in OFFSET_STRING_FIELDS:
            out[key] = str(text)
        elif key in OFFSET_INTEGER_FIELDS:
            out[key] = int(text)
        else:
            out[key] = None if text in ("", None) else float(text)
    return out


def csv_row_from_record(record: dict, columns: tuple[str, ...]) -> dict[str, str]:
    """Back to an ``offsets.csv`` row (text cells; numbers in their shortest exact form, empty for null)."""
    row = {}
    for c in columns:
        v = record.get(c)
        row[c] = "" if v is None else (str(v) if not isinstance(v, float) else repr(v))
    return row


def _json_color(bgr: tuple[int, int, int], a: float = 1.0) -> str:
    b, g, r = bgr
    return f'{{"r":{r / 255:.4g},"g":{g / 255:.4g},"b":{b / 255:.4g},"a":{a:.4g}}}'


def _json_points(uv_px: np.ndarray) -> str:
    """``(N, 2)`` finite pixels → a JSON array of ``foxglove.Point2`` (0.1 px)."""
    n = len(uv_px)
    return "[" + ('{"x":%.1f,"y":%.1f},' * n)[:-1] % tuple(uv_px.ravel().tolist()) + "]" if n else "[]"


def _json_strip(ts: str, kind: int, uv_px: np.ndarray, colour, thickness: float) -> str:
    return (f'{{"timestamp":{ts},"type":{kind},"points":{_json_points(uv_px)},"outline_color":{_json_color(colour)},'
            f'"outline_colors":[],"fill_color":{_CLEAR_JSON},"thickness":{thickness:.4g}}}')


_CLEAR_JSON = '{"r":0,"g":0,"b":0,"a":0}'


def _rows_px(model: CameraModel, lines: list[tuple[float, float]], y_range_mm: tuple[float, float],
             n: int = 24) -> list[np.ndarray]:
    """Ground lines ``x = x0_mm + slope · y`` over ``y_range_mm`` → image polylines, one projection for all."""
    if not lines:
        return []
    ys = np.linspace(*y_range_mm, n)
    xy = np.concatenate([np.column_stack((x0 + slope * ys, ys)) for x0, slope in lines])
    uv = model.ground_to_pixel(xy).reshape(len(lines), n, 2)
    return [line[np.isfinite(line).all(axis=1)] for line in uv]


def annotations(result: FrameResult, model: CameraModel | None, height_px: int, t_ns: int,
                implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)) -> bytes:
    """``foxglove.ImageAnnotations`` for one frame, as JSON: boxes (closed polygons), plant points, the fitted rows
    and the filtered target row (line strips), a text line; the colours of ``annotated.mp4``.

    Written straight as text (a few hundred boxes a frame: building dicts and ``json.dumps`` cost ~15 ms here).
    """
    ts = f'{{"sec":{t_ns // 1_000_000_000},"nsec":{t_ns % 1_000_000_000}}}'
    parts: list[str] = []
    boxes = np.asarray(result.detections.xyxy_px, dtype=np.float64).reshape(-1, 4)
    boxes = boxes[np.isfinite(boxes).all(axis=1)]
    if len(boxes):
        x0, y0, x1, y1 = boxes.T
        corners = np.column_stack((x0, y0, x1, y0, x1, y1, x0, y1))
        box = (f'{{"timestamp":{ts},"type":2,"points":[' + ",".join(['{"x":%.1f,"y":%.1f}'] * 4) +
               f'],"outline_color":{_json_color(GREEN)},"outline_colors":[],"fill_color":{_CLEAR_JSON},'
               '"thickness":1}')
        parts.append(",".join([box] * len(boxes)) % tuple(corners.ravel().tolist()))
    if result.points is not None and len(result.points):
        uv = np.asarray(result.points.uv_px, dtype=np.float64)
        k = (np.asarray(result.fit.row_index) if result.fit is not None else np.full(len(uv), -1))
        ok = np.isfinite(uv).all(axis=1)
        uv, k = uv[ok], k[ok]
        cyan, white = _json_color(CYAN), _json_color(WHITE)
        colours = ",".join(cyan if int(i) == 0 else white for i in k)
        parts.append(f'{{"timestamp":{ts},"type":1,"points":{_json_points(uv)},"outline_color":{white},'
                     f'"outline_colors":[{colours}],"fill_color":{white},"thickness":5}}')
    out = result.output
    if model is not None:
        near = model.pixel_to_ground(np.array([[model.intrinsics.cx, height_px - 1.0]]))[0]
        y0 = float(near[1]) if np.isfinite(near[1]) else model.mount.forward_mm + 1000.0
        lines, styles = [], []
        for row in (result.fit.rows if result.fit is not None else ()):
            lines.append((row.line.x0_mm, row.line.slope))
            styles.append((RED, 2.0) if row.index == 0 else (YELLOW, 1.0))
        if math.isfinite(out.offset_mm) and math.isfinite(out.heading_deg):
            imp_x, imp_y = implement_xy_tractor_mm
            slope = -math.tan(math.radians(out.heading_deg))
            lines.append((imp_x - out.offset_mm - slope * imp_y, slope))
            styles.append((STATE_COLOURS.get(out.state, RED), 1.0))
        for line, (colour, thick) in zip(_rows_px(model, lines, (y0, y0 + 8000.0)), styles, strict=True):
            if len(line) >= 2:
                parts.append(_json_strip(ts, 3, line, colour, thick))
    elif result.image_rows is not None:
        rows = result.image_rows
        v = np.arange(rows.u_px.shape[0]) + 0.5
        step = max(rows.u_px.shape[0] // 24, 1)
        for j, k in enumerate(rows.k):
            u = rows.u_px[::step, j]
            ok = np.isfinite(u)
            if ok.sum() >= 2:
                parts.append(_json_strip(ts, 3, np.column_stack((u[ok], v[::step][ok])),
                                         RED if k == 0 else YELLOW, 2.0 if k == 0 else 1.0))
    label = (f"{out.offset_mm:+.0f} mm  {out.state}" if math.isfinite(out.offset_mm)
             else f"ROW LOST ({result.status})")
    text = {"timestamp": stamp(t_ns), "position": {"x": 8.0, "y": 22.0}, "text": f"frame {result.index}  {label}",
            "font_size": 16.0, "text_color": _color(*STATE_COLOURS.get(out.state, RED)),
            "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.6}}
    return ('{"circles":[],"points":[' + ",".join(parts) + '],"texts":[' + json.dumps(text) + "]}").encode()


def compressed_image(image_bgr: np.ndarray, t_ns: int, quality: int) -> dict:
    ok, buf = cv2.imencode(".jpg", image_bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return {"timestamp": stamp(t_ns), "frame_id": CAMERA_FRAME, "data": base64.b64encode(buf.tobytes()).decode(),
            "format": "jpeg"}


def camera_calibration(model: CameraModel, t_ns: int) -> dict:
    intr = model.intrinsics
    k = np.asarray(intr.camera_matrix, dtype=np.float64)
    d = [float(x) for x in np.asarray(intr.dist_coeffs, dtype=np.float64).ravel()]
    # OpenCV's 0/4/5 coefficients are plumb_bob (k1, k2, p1, p2, k3), 8 are rational_polynomial
    model_name = "rational_polynomial" if len(d) == 8 else "plumb_bob"
    if model_name == "plumb_bob":
        d = (d + [0.0] * 5)[:5]
    p = np.zeros((3, 4))
    p[:, :3] = k
    return {"timestamp": stamp(t_ns), "frame_id": CAMERA_FRAME, "width": int(intr.width_px),
            "height": int(intr.height_px), "distortion_model": model_name, "D": d,
            "K": [float(x) for x in k.ravel()], "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": [float(x) for x in p.ravel()]}


def _quaternion_xyzw(r: np.ndarray) -> list[float]:
    """Shape ``(3, 3)`` rotation → unit quaternion ``[x, y, z, w]``."""
    rvec, _ = cv2.Rodrigues(np.asarray(r, dtype=np.float64))
    angle = float(np.linalg.norm(rvec))
    if angle < 1e-12:
        return [0.0, 0.0, 0.0, 1.0]
    axis = rvec.ravel() / angle
    s = math.sin(angle / 2)
    return [float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), math.cos(angle / 2)]


def frame_transform(model: CameraModel, t_ns: int) -> dict:
    """``tractor`` → ``camera``: the camera's pose in the tractor frame (``tractor_from_camera``), metres."""
    tractor_from_camera = model.mount.tractor_from_camera
    t_m = tractor_from_camera[:3, 3] / 1000.0
    x, y, z, w = _quaternion_xyzw(tractor_from_camera[:3, :3])
    return {"timestamp": stamp(t_ns), "parent_frame_id": TRACTOR_FRAME, "child_frame_id": CAMERA_FRAME,
            "translation": {"x": float(t_m[0]), "y": float(t_m[1]), "z": float(t_m[2])},
            "rotation": {"x": x, "y": y, "z": z, "w": w}}


@dataclass
class FrameMessages:
    """What one frame publishes: ``(topic, JSON bytes)`` pairs at one message time."""

    index: int
    t_ns: int
    messages: list[tuple[str, bytes]]


def _dump(msg: dict) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


class RunEncoder:
    """Turns a run (``RunObserver.start`` info, then frames) into channel messages.

    One encoder may be shared by several observers (the MCAP log and the live server): a frame is encoded once.
    ``every``: images and annotations of every ``every``-th frame processed (the offset record goes out every frame).
    ``quality``: JPEG quality 1-100 (the size and the encoding time of the images).
    """

    def __init__(self, *, every: int = 1, quality: int = 75,
                 implement_xy_tractor_mm: tuple[float, float] | None = None) -> None:
        if every < 1 or not 1 <= quality <= 100:
            raise ValueError(f"every >= 1 and 1 <= quality <= 100 expected, got every={every}, quality={quality}")
        self.every, self.quality = int(every), int(quality)
        self.implement_xy_tractor_mm = implement_xy_tractor_mm
        self.model: CameraModel | None = None
        self.height_px = 0
        self.speed_mps: float | None = None
        self.t0_ns = 0
        self.static: list[tuple[str, bytes]] = []
        self._last: FrameMessages | None = None
        self._last_key: tuple | None = None
        self._started = False
        self._frames_seen = 0  # frames encoded so far (live runs skip frame numbers: count, don't use the index)
        self._last_index: int | None = None

    def start(self, info: dict) -> None:
        if self._started:
            return
        self._started = True
        self.t0_ns = time.time_ns()
        self.model = info.get("camera")
        self.height_px = int(info.get("height") or 0)
        config = info.get("config") or {}
        self.speed_mps = config.get("speed_mps")
        if self.implement_xy_tractor_mm is None:
            imp = config.get("implement_xy_tractor_mm") or (0.0, 0.0)
            self.implement_xy_tractor_mm = (float(imp[0]), float(imp[1]))
        if self.model is not None:
            self.static = [(TOPIC_CALIBRATION, _dump(camera_calibration(self.model, self.t0_ns))),
                           (TOPIC_TF, _dump(frame_transform(self.model, self.t0_ns)))]

    def frame(self, image_bgr: np.ndarray | None, result: FrameResult, row: dict) -> FrameMessages:
        key = (result.index, id(result), image_bgr is None)
        if key == self._last_key and self._last is not None:
            return self._last
        t_ns = self.t0_ns + int(round(result.time_s * 1e9))
        if result.index != self._last_index:
            self._last_index = result.index
            self._frames_seen += 1
        msgs = []
        if image_bgr is not None and (self._frames_seen - 1) % self.every == 0:
            msgs.append((TOPIC_IMAGE, _dump(compressed_image(image_bgr, t_ns, self.quality))))
            msgs.append((TOPIC_ANNOTATIONS, annotations(result, self.model, self.height_px, t_ns,
                                                        self.implement_xy_tractor_mm)))
        msgs.append((TOPIC_OFFSET, _dump(offset_record(row, self.speed_mps, t_ns))))
        self._last, self._last_key = FrameMessages(result.index, t_ns, msgs), key
        return self._last
