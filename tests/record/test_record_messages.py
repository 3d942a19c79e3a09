"""The channel messages use the published Foxglove schemas' field names, and the geometry is Foxglove's."""

from __future__ import annotations

import json

import numpy as np

from cropline.geometry.camera import CameraModel
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount
from cropline.record.messages import (
    CHANNELS,
    SCHEMAS,
    camera_calibration,
    csv_row_from_record,
    frame_transform,
    offset_record,
)


def _check(msg, schema: dict, where: str = "") -> None:
    """Every key of ``msg`` is a property of ``schema`` (recursively), and the required ones are there."""
    if isinstance(msg, dict):
        props = schema.get("properties", {})
        for key, value in msg.items():
            assert key in props, f"{where}.{key} is not a field of {schema.get('title')}"
            _check(value, props[key], f"{where}.{key}")
        for key in schema.get("required", []):
            assert key in msg, f"{where}: {schema.get('title')} requires {key}"
    elif isinstance(msg, list) and "items" in schema:
        for i, item in enumerate(msg):
            _check(item, schema["items"], f"{where}[{i}]")


def _model() -> CameraModel:
    intr = CameraIntrinsics.from_pinhole(600.0, 610.0, 320.0, 240.0, 640, 480, (0.1, -0.05, 0.001, 0.002))
    return CameraModel(intr, CameraMount(height_mm=2500.0, pitch_deg=30.0, lateral_mm=100.0, forward_mm=-500.0))


def test_schemas_are_json_and_every_channel_has_one() -> None:
    for topic, name in CHANNELS.items():
        assert SCHEMAS[name]["title"] == name, topic
        json.loads(json.dumps(SCHEMAS[name]))


def test_calibration_follows_foxglove_camera_calibration() -> None:
    model = _model()
    msg = camera_calibration(model, 1_500_000_000_123)
    _check(msg, SCHEMAS["foxglove.CameraCalibration"])
    assert msg["timestamp"] == {"sec": 1500, "nsec": 123}
    assert msg["K"] == [600.0, 0.0, 320.0, 0.0, 610.0, 240.0, 0.0, 0.0, 1.0]
    assert msg["distortion_model"] == "plumb_bob" and msg["D"] == [0.1, -0.05, 0.001, 0.002, 0.0]
    assert (msg["width"], msg["height"]) == (640, 480) and len(msg["P"]) == 12


def test_frame_transform_is_tractor_from_camera_in_metres() -> None:
    model = _model()
    msg = frame_transform(model, 0)
    _check(msg, SCHEMAS["foxglove.FrameTransform"])
    assert (msg["parent_frame_id"], msg["child_frame_id"]) == ("tractor", "camera")
    t = msg["translation"]
    assert np.allclose([t["x"], t["y"], t["z"]], [0.1, -0.5, 2.5])
    q = msg["rotation"]
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    assert np.allclose(r, model.mount.rotation_tractor_from_camera, atol=1e-9)


def test_offset_record_round_trips_to_the_csv_row() -> None:
    from cropline.offset.run import CSV_COLUMNS

    row = dict.fromkeys(CSV_COLUMNS, "")
    row.update(frame="7", time_s="0.7000", offset_mm="-12.30", heading_deg="0.004", plants="12", rows="5",
               state="coasting", status="ok", message="a, \"quoted\" message", t_total_ms="151.250")
    rec = offset_record(row, 0.5, 10**9)
    _check(rec, SCHEMAS["cropline.Offset"])
    assert rec["frame"] == 7 and rec["offset_mm"] == -12.3 and rec["raw_offset_mm"] is None
    back = csv_row_from_record(json.loads(json.dumps(rec)), CSV_COLUMNS)
    for key in CSV_COLUMNS:
        if row[key] == "" or key in ("state", "status", "message"):
            assert back[key] == row[key], key
        else:
            assert float(back[key]) == float(row[key]), key
