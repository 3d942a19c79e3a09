"""The classical detector on synthetic scenes with known plants, and on real images (skipped without the data)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.detect.base import Detector
from cropline.detect.classical import (
    ClassicalDetector,
    default_morphology_px,
    otsu_threshold,
    vegetation_index,
    vegetation_mask,
)
from cropline.errors import InputError
from cropline.rows.points import mask_points_uv

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
SOIL_BGR = (70, 95, 120)
LEAF_BGR = (50, 150, 70)


def soil(h=240, w=320, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float64)
    img[:] = SOIL_BGR
    img += rng.normal(0, 6, (h, w, 1)) + rng.normal(0, 3, (h, w, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


def scene_with_discs(centres_uv, radius=6, seed=0) -> np.ndarray:
    img = soil(seed=seed)
    for u, v in centres_uv:
        cv2.circle(img, (int(u), int(v)), radius, LEAF_BGR, -1)
    return img


CENTRES = [(40, 50), (120, 60), (200, 45), (280, 70), (60, 150), (160, 170), (250, 190), (300, 120)]


@pytest.mark.parametrize("index", ["exg", "exgr", "hsv"])
def test_finds_each_plant_at_its_centre(index):
    img = scene_with_discs(CENTRES)
    det = ClassicalDetector(index=index)(img)
    assert len(det) == len(CENTRES)
    found = det.centers_uv_px
    for u, v in CENTRES:
        dist = np.hypot(found[:, 0] - (u + 0.5), found[:, 1] - (v + 0.5))
        assert dist.min() < 1.0, (index, u, v)
    assert np.all((det.confidence > 0.5) & (det.confidence <= 1.0))
    assert det.names == ("maize",) and np.all(det.class_id == 0)


def test_implements_the_detector_protocol_and_does_not_touch_the_input():
    img = scene_with_discs(CENTRES)
    copy = img.copy()
    det = ClassicalDetector()
    assert isinstance(det, Detector)
    det(img)
    np.testing.assert_array_equal(img, copy)


def test_index_values_follow_their_definitions():
    img = np.zeros((1, 3, 3), np.uint8)
    img[0, 0] = (40, 160, 40)  # B, G, R: r = b = 1/6, g = 2/3
    img[0, 1] = (60, 90, 150)  # reddish soil
    img[0, 2] = (5, 5, 5)  # too dark: index 0
    exg = vegetation_index(img, "exg")
    assert exg[0, 0] == pytest.approx(2 * 2 / 3 - 1 / 6 - 1 / 6, abs=1e-6)
    assert exg[0, 1] < 0.05 and exg[0, 2] == 0.0
    exgr = vegetation_index(img, "exgr")
    assert exgr[0, 0] == pytest.approx(1.0 - (1.4 / 6 - 2 / 3), abs=1e-6)
    assert exgr[0, 1] < 0
    hsv = vegetation_index(img, "hsv")
    assert hsv[0, 0] > 0.7 and hsv[0, 1] == 0.0


def test_otsu_splits_a_bimodal_sample_between_its_modes():
    rng = np.random.default_rng(1)
    low, high = rng.normal(0.0, 0.02, 5000), rng.normal(0.4, 0.05, 1000)
    t = otsu_threshold(np.concatenate([low, high]))
    assert np.mean(low < t) > 0.99 and np.all(high > t)


def test_bare_soil_and_black_frames_have_no_plants():
    """Otsu always splits a histogram; the floor keeps it from calling the greener half of the soil 'plants'
    (a few noise pixels pass it, and the confidence floor drops those specks)."""
    assert len(ClassicalDetector()(soil())) == 0
    assert vegetation_mask(soil()).mean() < 0.05  # measured 0.028 with this (strong) chroma noise
    assert len(ClassicalDetector()(np.zeros((120, 160, 3), np.uint8))) == 0
    assert len(ClassicalDetector(threshold="adaptive")(soil())) == 0


def test_fixed_and_adaptive_thresholds():
    img = scene_with_discs(CENTRES)
    assert len(ClassicalDetector(threshold=0.15)(img)) == len(CENTRES)
    assert len(ClassicalDetector(threshold=0.9)(img)) == 0  # above any leaf's ExG
    # uneven light: the left half dimmed to a third; chromaticity indices ignore it, adaptive too
    dim = img.copy()
    dim[:, :160] = (dim[:, :160] / 3).astype(np.uint8)
    assert len(ClassicalDetector(threshold="adaptive")(dim)) == len(CENTRES)


def test_a_long_row_strip_is_split_into_points_along_it():
    img = soil()
    # a row of touching plants from (100, 230) to (180, 20): one component 8 px wide
    cv2.line(img, (100, 230), (180, 20), LEAF_BGR, 8)
    for u, v in [(30, 40), (260, 60), (290, 200)]:  # a few separate plants set the plant size
        cv2.circle(img, (u, v), 5, LEAF_BGR, -1)
    analysis = ClassicalDetector().analyse(img)
    pieces = analysis.detections[analysis.split]
    assert len(pieces) >= 10
    c = pieces.centers_uv_px
    # every piece's centre lies on the strip's centre line
    direction = np.array([80.0, -210.0]) / np.hypot(80, -210)
    normal = np.array([-direction[1], direction[0]])
    off_line = (c - np.array([100.5, 230.5])) @ normal
    assert np.abs(off_line).max() < 2.0
    along = np.sort((c - np.array([100.5, 230.5])) @ direction)
    assert along[0] < 25 and along[-1] > 200  # spread over the whole strip
    assert np.diff(along).max() < 30
    assert (~analysis.split).sum() == 3


def test_one_cluster_of_merged_plants_does_not_set_the_plant_size():
    """Tall plants: most vegetation is in row strips, a few compact plants are left, and one compact cluster of
    merged near plants holds more area than all of them. It used to set the plant size alone (≈ 5× the plants),
    so the strips were cut into a few long pieces: on a rendered drive of 300 mm plants (a1280, 5 km/h) one frame
    in 30 had 132 boxes instead of ≈ 330, and its raw offset was 290 mm off."""
    img = soil()
    for u0 in (60, 160, 260):
        cv2.line(img, (u0, 230), (u0 + 10, 20), LEAF_BGR, 6)
    small = [(20, 40), (110, 60), (210, 90), (300, 120), (20, 200), (110, 150), (210, 210), (300, 40)]
    for u, v in small:
        cv2.circle(img, (u, v), 5, LEAF_BGR, -1)  # 11 px plants
    cv2.rectangle(img, (95, 185), (130, 225), LEAF_BGR, -1)  # the cluster: 36 × 41 px, not elongated
    analysis = ClassicalDetector().analyse(img)
    assert 9 <= analysis.plant_size_px <= 14
    pieces = analysis.detections[analysis.split]
    # each 211-px strip is cut into plant-sized pieces
    assert len(pieces) >= 3 * 211 / 14
    # and the size is still the area-weighted one where no single component dominates
    img2 = soil()
    for u, v in small:
        cv2.circle(img2, (u, v), 5, LEAF_BGR, -1)
    for u, v in [(60, 120), (160, 40), (260, 200)]:
        cv2.circle(img2, (u, v), 9, LEAF_BGR, -1)  # three 19-px plants: 3 × 255 px against 8 × 80
    assert ClassicalDetector().analyse(img2).plant_size_px == 19


def test_row_strips_are_cut_at_the_plant_size_of_their_distance():
    """A steep camera: plants 7 px near the top, 27 px near the bottom. One size for the image (the median, 27 px)
    left a far strip of touching 7-px plants whole (one point for ~8 plants); the size that follows the
    perspective cuts it into pieces, and still cuts the near strip at the near plants' size."""
    img = soil(h=480, w=640)
    for v, r in ((60, 3), (150, 6), (250, 9), (380, 13)):
        for u in (40, 200, 440, 600):
            cv2.circle(img, (u, v), r, LEAF_BGR, -1)
    cv2.line(img, (320, 40), (322, 100), LEAF_BGR, 4)  # far strip, 61 px
    cv2.line(img, (320, 330), (330, 460), LEAF_BGR, 24)  # near strip, 131 px
    analysis = ClassicalDetector(min_confidence=0.0).analyse(img)
    c = analysis.detections.centers_uv_px
    on_strip = analysis.split & (np.abs(c[:, 0] - 321) < 30)
    assert analysis.plant_size_px == 27
    assert (on_strip & (c[:, 1] < 110)).sum() >= 4
    assert 4 <= (on_strip & (c[:, 1] > 320)).sum() <= 7


def test_a_large_compact_mat_is_dropped():
    img = soil()
    cv2.rectangle(img, (0, 0), (319, 60), LEAF_BGR, -1)  # a green verge along the top: 25 % of the image
    for u, v in CENTRES[4:]:
        cv2.circle(img, (u, v), 6, LEAF_BGR, -1)
    det = ClassicalDetector()(img)
    assert len(det) == 4
    assert det.xyxy_px[:, 1].min() > 100


def test_morphology_defaults_scale_with_the_image():
    assert default_morphology_px((240, 320)) == (1, 3)
    assert default_morphology_px((1080, 1920)) == (3, 9)


def test_bad_input_is_a_clear_error():
    with pytest.raises(InputError, match=r"expected a \(H, W, 3\) uint8 BGR image"):
        ClassicalDetector()(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError, match="expected a"):
        ClassicalDetector()(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(InputError, match="unknown vegetation index 'ndvi'"):
        ClassicalDetector(index="ndvi")
    with pytest.raises(InputError, match="unknown threshold 'magic'"):
        vegetation_mask(soil(), threshold="magic")


UAV = DATA / "maize_uav"


@pytest.mark.skipif(not (UAV / "points").is_dir(), reason=f"real maize_uav data not found at {UAV}")
def test_real_uav_plots_every_labelled_plant_is_inside_a_detection():
    """Real drone images with one point per plant: the detector must cover the plants (recall) without
    burying them in boxes (at most a few boxes per plant)."""
    for stem in ("500001", "500004", "500007"):
        img = cv2.imread(str(UAV / "images" / f"{stem}.jpg"))
        pts = np.loadtxt(UAV / "points" / f"{stem}.txt", delimiter=",").reshape(-1, 2)
        det = ClassicalDetector()(img)
        b = det.xyxy_px
        margin = 3.0
        inside = [np.any((b[:, 0] - margin <= x) & (x <= b[:, 2] + margin) & (b[:, 1] - margin <= y)
                         & (y <= b[:, 3] + margin)) for x, y in pts]
        assert np.mean(inside) >= 0.95, stem  # measured 1.00 on all three
        assert 0.7 * len(pts) <= len(det) <= 3 * len(pts), (stem, len(det), len(pts))


VIDEO_FRAMES = DATA / "maize_video" / "frames"


@pytest.mark.skipif(not VIDEO_FRAMES.is_dir(), reason=f"real maize_video frames not found at {VIDEO_FRAMES}")
def test_real_forward_view_frame_finds_plants_in_the_lower_half():
    img = cv2.imread(str(VIDEO_FRAMES / "548.jpg"))
    img = cv2.resize(img, (640, 360), interpolation=cv2.INTER_AREA)
    analysis = ClassicalDetector().analyse(img)
    assert 0.05 < analysis.mask.mean() < 0.5
    lower = analysis.detections.centers_uv_px[:, 1] > 180
    assert lower.sum() >= 30
    assert analysis.split.any()  # rows of touching plants are cut into pieces


# --- same results as the plain per-pixel definitions (issue 15: the vectorised detector must not change them) ---


def _numpy_exg(img: np.ndarray, min_brightness: float = 30.0) -> np.ndarray:
    """The plain NumPy ExG formula the fast index must reproduce bit for bit."""
    bgr = img.astype(np.float32)
    total = bgr.sum(axis=2)
    dark = total < min_brightness
    safe = np.where(dark, np.float32(1.0), total)
    b, g, r = (bgr[..., i] / safe for i in range(3))
    return np.where(dark, np.float32(0.0), 2.0 * g - r - b).astype(np.float32)


VIDEO = DATA / "maize_video" / "field_rows_856x480_60fps.mp4"


@pytest.mark.skipif(not VIDEO.is_file(), reason=f"real maize video not found at {VIDEO}")
def test_real_video_plant_size_is_never_set_by_one_mat_of_vegetation():
    """On these frames of the real video one merged mat outweighed every other compact component, and the plant
    size was 392 / 480 / 480 px (480: the frame's height) against the video's median of 24.5 px."""
    cap = cv2.VideoCapture(str(VIDEO))
    sizes = {}
    for i in range(143):
        ok, frame = cap.read()
        assert ok, i
        if i in (93, 106, 142):
            sizes[i] = ClassicalDetector().analyse(frame).plant_size_px
    cap.release()
    assert all(8 <= s <= 80 for s in sizes.values()), sizes


def test_exg_is_bit_identical_to_the_numpy_formula():
    rng = np.random.default_rng(5)
    img = rng.integers(0, 256, (64, 80, 3)).astype(np.uint8)
    img[:4] = rng.integers(0, 12, (4, 80, 3))  # dark pixels, a few exactly black
    img[0, :3] = 0
    np.testing.assert_array_equal(vegetation_index(img, "exg"), _numpy_exg(img))
    scene = scene_with_discs(CENTRES)
    np.testing.assert_array_equal(vegetation_index(scene, "exg"), _numpy_exg(scene))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_otsu_fast_path_equals_the_float64_computation(seed):
    """float32 input takes the fast path (exact tail percentiles, 8-bit histogram); float64 the NumPy one."""
    rng = np.random.default_rng(seed)
    soil_px = rng.normal(0.0, 0.03, 40_000)
    plant_px = rng.normal(0.3, 0.08, 8_000)
    values = np.concatenate([soil_px, plant_px, np.zeros(3_000)]).astype(np.float32)  # repeated values too
    values = np.round(values * 4096) / 4096  # many ties, as a vegetation index has
    values = values.astype(np.float32).reshape(255, 200)
    assert otsu_threshold(values) == otsu_threshold(values.astype(np.float64))
    index = vegetation_index(scene_with_discs(CENTRES, seed=seed))
    assert otsu_threshold(index) == otsu_threshold(index.astype(np.float64))


def _split_reference(mask: np.ndarray, plant_size_px: float, ratio: float = 2.5) -> list[tuple[int, int, int, int]]:
    """Boxes of the pieces of every elongated component, cut pixel by pixel as the module docstring defines it."""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    boxes = []
    for lab in range(1, n):
        v, u = np.nonzero(labels == lab)
        cv, cu = v.mean(), u.mean()
        dv, du = v - cv, u - cu
        angle = 0.5 * np.arctan2(2 * np.mean(dv * du), np.mean(dv * dv) - np.mean(du * du))
        t = dv * np.cos(angle) + du * np.sin(angle)
        span = t.max() - t.min() + 1.0
        piece = max(len(v) / span, plant_size_px)
        if span <= ratio * piece:
            continue
        k = int(round(span / piece))
        which = np.minimum(((t - t.min()) / span * k).astype(int), k - 1)
        for i in range(k):
            sel = which == i
            if sel.any():
                boxes.append((u[sel].min(), v[sel].min(), u[sel].max() + 1, v[sel].max() + 1))
    return sorted(boxes)


def test_vertical_strip_is_cut_into_exact_plant_length_pieces():
    """A 6 px wide, 120 px long vertical row with 20 px plants: six pieces, each exactly 20 rows of the strip."""
    img = soil()
    img[60:180, 100:106] = LEAF_BGR
    analysis = ClassicalDetector(plant_size_px=20.0, min_confidence=0.0).analyse(img)
    pieces = analysis.detections[analysis.split]
    expected = np.array([[100, 60 + 20 * k, 106, 80 + 20 * k] for k in range(6)], float)
    np.testing.assert_array_equal(pieces.xyxy_px, expected)


DISCS = [(60, 40), (250, 40), (40, 130), (260, 150)]


def test_pieces_and_plants_match_the_per_pixel_definition():
    """Diagonal, curved and touching rows plus single plants: every box (whole plants and pieces) is what the
    per-pixel definition gives — same count, same corners — in the detector's order (label order, pieces along
    the axis)."""
    img = soil(seed=3)
    cv2.line(img, (30, 230), (120, 15), LEAF_BGR, 7)  # a diagonal row
    cv2.ellipse(img, (230, 260), (90, 200), 0, 200, 260, LEAF_BGR, 9)  # a curved row
    cv2.line(img, (300, 20), (300, 220), LEAF_BGR, 5)  # a vertical row: exactly symmetric moments
    cv2.line(img, (150, 200), (260, 200), LEAF_BGR, 4)  # a horizontal one
    for u, v in DISCS:
        cv2.circle(img, (u, v), 6, LEAF_BGR, -1)
    det = ClassicalDetector(plant_size_px=18.0, min_confidence=0.0, max_piece_aspect=100.0)
    analysis = det.analyse(img)
    pieces = analysis.detections[analysis.split]
    assert sorted(map(tuple, pieces.xyxy_px.astype(int))) == _split_reference(analysis.mask, 18.0)
    assert len(pieces) >= 25
    whole = analysis.detections[~analysis.split]
    assert len(whole) == 4  # the discs
    for u, v in DISCS:
        assert np.any(np.all(np.abs(whole.xyxy_px - [u - 6, v - 6, u + 7, v + 7]) <= 1, axis=1)), (u, v)


def test_reduced_working_resolution_maps_results_back_to_the_input():
    img = scene_with_discs(CENTRES)
    analysis = ClassicalDetector(work_scale=0.5).analyse(img)
    assert analysis.mask.shape == img.shape[:2] and analysis.mask.dtype == bool
    det = analysis.detections
    assert len(det) == len(CENTRES)
    for u, v in CENTRES:  # boxes in input pixels, within the working pixel size
        assert np.any(np.all(np.abs(det.xyxy_px - [u - 6, v - 6, u + 7, v + 7]) <= 2, axis=1)), (u, v)
    with pytest.raises(InputError, match="work_scale"):
        ClassicalDetector(work_scale=0.0)
    # the plant points are measured on the working mask, and land on the discs in input pixels
    mask, scale = analysis.point_mask()
    assert mask.shape == (img.shape[0] // 2, img.shape[1] // 2) and scale == (0.5, 0.5)
    uv = mask_points_uv(mask, det.xyxy_px, mask_scale_uv=scale)
    for u, v in CENTRES:
        assert np.min(np.hypot(uv[:, 0] - u - 0.5, uv[:, 1] - v - 0.5)) < 1.5, (u, v)
    assert ClassicalDetector().analyse(img).point_mask()[1] == (1.0, 1.0)


@pytest.mark.parametrize("work_scale", [1.0, 0.01])
def test_a_one_pixel_image_gives_no_detections_not_an_opencv_error(work_scale):
    # OpenCV takes a 1 × 1 array for a scalar: its compare and bitwise_and raised on a 1 × 1 index (a 1-pixel
    # image, or a 99 × 99 one at work_scale 0.01)
    green = np.zeros((1, 1, 3), np.uint8)
    green[..., 1] = 255
    for image in (green, np.zeros((1, 1, 3), np.uint8), np.full((99, 99, 3), (30, 160, 40), np.uint8)):
        comp = ClassicalDetector(work_scale=work_scale).analyse(image)
        assert len(comp.detections) == 0
    assert vegetation_mask(green).shape == (1, 1)  # (Otsu on one value: its threshold is that value)
