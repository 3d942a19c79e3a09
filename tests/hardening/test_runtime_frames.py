"""Frames that cannot be measured are refused before any detector sees them: too small, colourless, odd shapes.

Both pipelines share :func:`cropline.offset.pipeline.frame_problem`; a refused frame is never "tracking", its
confidence is 0, and the filter coasts, then reports the row lost.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from cropline.detect.base import Detections
from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount
from cropline.offset.image_space import ImageSpacePipeline
from cropline.offset.pipeline import (
    BAD_FRAME,
    MIN_FRAME_SIDE_PX,
    NO_COLOUR,
    TOO_SMALL,
    OffsetPipeline,
    frame_problem,
    min_frame_side_px,
)
from cropline.sources import open_source


def soil(h: int = 480, w: int = 640, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(rng.normal((60, 90, 120), 6, (h, w, 3)), 0, 255).astype(np.uint8)


def field_frame(h: int = 480, w: int = 640, seed: int = 0) -> np.ndarray:
    """Green plants on seven perspective rows over brown soil."""
    img = soil(h, w, seed)
    v_h = -0.3 * h
    for k in range(-3, 4):
        u_bottom = w / 2 + 0.36 * w * k + 0.03 * w
        for z in np.arange(0, 1, 0.045):
            s = 1 / (1 + 4 * z)
            cv2.circle(img, (int(w / 2 + (u_bottom - w / 2) * s), int(v_h + (h - v_h) * s)),
                       max(1, int(0.022 * w * s)), (40, 150, 50), -1)
    return img


class Hallucinating:
    """A detector that 'sees' three straight rows of plants in any image (a network fooled by noise)."""

    names = ("maize",)

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        h, w = image_bgr.shape[:2]
        v = np.linspace(0.3 * h, 0.95 * h, 12)
        centres = np.array([(w / 2 + k * w / 4, vv) for k in (-1, 0, 1) for vv in v])
        r = max(w, h) * 0.01
        boxes = np.column_stack((centres - r, centres + r))
        return Detections(boxes, np.full(len(boxes), 0.9), np.zeros(len(boxes), dtype=np.int64))


def write_video(path: Path, frames: list[np.ndarray], *, fps: float = 30.0, color: bool = True) -> Path:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), isColor=color)
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    return path


@pytest.mark.parametrize(("shape", "status"), [
    ((16, 16, 3), TOO_SMALL), ((63, 400, 3), TOO_SMALL), ((400, 63, 3), TOO_SMALL), ((480, 640, 4), BAD_FRAME),
    ((480, 640), NO_COLOUR), ((480, 640, 1), NO_COLOUR), ((0, 640, 3), BAD_FRAME),
])
def test_shapes_that_cannot_be_measured(shape, status) -> None:
    img = np.full(shape, 100, np.uint8)
    assert frame_problem(img)[0] == status


def test_colour_rules() -> None:
    assert frame_problem(field_frame()) is None
    assert frame_problem(soil(64, 64)) is None  # the smallest frame measured
    assert frame_problem(np.full((480, 640, 3), (60, 90, 120), np.uint8)) is None  # bare soil: no_plants, later
    grey = cv2.cvtColor(cv2.cvtColor(field_frame(), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    assert frame_problem(grey)[0] == NO_COLOUR
    noisy = np.repeat(np.random.default_rng(1).integers(20, 230, (480, 640, 1), np.uint8), 3, axis=2)
    noisy[..., 2] = np.clip(noisy[..., 2].astype(int) + 2, 0, 255)  # codec-sized channel differences
    assert frame_problem(noisy)[0] == NO_COLOUR
    tinted = grey.astype(np.int16) + np.array([-10, 0, 15])  # a sepia-like tint over a textured grey image
    assert frame_problem(np.clip(tinted, 0, 255).astype(np.uint8))[0] == NO_COLOUR
    assert frame_problem(np.zeros((480, 640, 3), np.uint8))[0] == "black_frame"


def test_the_fast_frame_checks_agree_with_numpy() -> None:
    """A contiguous 8-bit frame is checked through OpenCV, any other layout by NumPy: the same verdicts (a frame
    cut out of a wider one is not contiguous, so it takes the NumPy path)."""
    rng = np.random.default_rng(7)
    grey = cv2.cvtColor(cv2.cvtColor(field_frame(), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    cases = [field_frame(seed=3), grey, (field_frame() * 0.04).astype(np.uint8), soil(97, 130),
             np.clip(grey.astype(np.int16) + (0, 0, 3), 0, 255).astype(np.uint8),  # barely tinted: colourless
             np.clip(grey.astype(np.int16) + (0, 0, 9), 0, 255).astype(np.uint8),  # one uniform tint
             np.ascontiguousarray(field_frame()[:, ::-1]), np.full((300, 500, 3), 11, np.uint8),
             np.full((300, 500, 3), 12, np.uint8)]
    for _ in range(20):
        h, w = (int(v) for v in rng.integers(64, 700, 2))
        img = cv2.resize(field_frame(seed=int(rng.integers(100))), (w, h))
        if rng.random() < 0.4:
            img = cv2.cvtColor(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
        cases.append(img)
    verdicts = set()
    for img in cases:
        wide = np.zeros((img.shape[0], img.shape[1] + 5, 3), np.uint8)
        wide[:, :img.shape[1]] = img
        view = wide[:, :img.shape[1]]
        assert not view.flags.c_contiguous and img.flags.c_contiguous
        fast, slow = frame_problem(img), frame_problem(view)
        assert fast == slow, (img.shape, fast, slow)
        verdicts.add(fast[0] if fast else None)
    assert verdicts == {None, NO_COLOUR, "black_frame"}  # every verdict was reached both ways


def test_detector_scale_sets_the_minimum_side() -> None:
    assert min_frame_side_px(None) == MIN_FRAME_SIDE_PX == 64
    assert min_frame_side_px(SimpleNamespace(img_size=640)) == 64
    assert min_frame_side_px(SimpleNamespace(img_size=1280)) == 128
    pipe = ImageSpacePipeline(SimpleNamespace(img_size=1280, names=("maize",), __call__=None))
    assert pipe.min_side_px == 128


def _statuses_image_space(video: Path, detector) -> list[tuple[str, str, float]]:
    src = open_source(str(video))
    pipe = ImageSpacePipeline(detector)
    out = [(r.status, r.output.state, r.output.confidence) for r in
           (pipe.process(f.image_bgr, f.time_s, f.index, f.decode_ms, f.error) for f in src)]
    src.close()
    return out


def test_tiny_video_is_never_tracking(tmp_path: Path) -> None:
    video = write_video(tmp_path / "tiny.avi", [cv2.resize(field_frame(seed=i), (16, 16)) for i in range(6)])
    for status, state, conf in _statuses_image_space(video, Hallucinating()):
        assert (status, state, conf) == (TOO_SMALL, "lost", 0.0)


@pytest.mark.parametrize("how", ["gray-writer", "bgr-of-gray", "colourless-bgr"])
def test_grayscale_videos_are_no_colour(tmp_path: Path, how: str) -> None:
    frames = [field_frame(seed=i) for i in range(6)]
    grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    if how == "gray-writer":  # OpenCV stores 3 equal channels
        video = write_video(tmp_path / "g.avi", grey, color=False)
    elif how == "bgr-of-gray":
        video = write_video(tmp_path / "g.avi", [cv2.cvtColor(g, cv2.COLOR_GRAY2BGR) for g in grey])
    else:  # an all-grey BGR scene: textured, but not a single coloured pixel
        video = write_video(tmp_path / "g.avi", [np.repeat(g[..., None], 3, axis=2) for g in grey])
    ok, first = cv2.VideoCapture(str(video)).read()
    assert ok and first.ndim == 3 and first.shape[2] == 3
    for status, state, conf in _statuses_image_space(video, Hallucinating()):
        assert (status, state, conf) == (NO_COLOUR, "lost", 0.0)


def test_the_same_detector_tracks_a_colour_video(tmp_path: Path) -> None:
    """The control for the two tests above: with colour and a real size the hallucinating detector does track."""
    video = write_video(tmp_path / "c.avi", [field_frame(seed=i) for i in range(6)])
    results = _statuses_image_space(video, Hallucinating())
    assert results[-1][:2] == ("ok", "tracking")


def test_ground_plane_pipeline_refuses_the_same_frames() -> None:
    intr = CameraIntrinsics.from_pinhole(421.5, 411.5, 8.0, 8.0, 16, 16)
    pipe = OffsetPipeline(Hallucinating(), CameraModel(intr, CameraMount(height_mm=2500, pitch_deg=30)))
    r = pipe.process(cv2.resize(field_frame(), (16, 16)), 0.0, 0)
    assert r.status == TOO_SMALL and r.output.state == "lost" and len(r.detections) == 0
    intr = CameraIntrinsics.from_pinhole(421.5, 411.5, 320.0, 240.0, 640, 480)
    pipe = OffsetPipeline(Hallucinating(), CameraModel(intr, CameraMount(height_mm=2500, pitch_deg=30)))
    grey = cv2.cvtColor(cv2.cvtColor(field_frame(), cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR)
    r = pipe.process(grey, 0.0, 0)
    assert r.status == NO_COLOUR and "grayscale" in r.message
