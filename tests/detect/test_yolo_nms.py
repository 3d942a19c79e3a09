"""Letterbox, decoding and class-aware NMS (the functions every inference backend shares)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cropline.detect.nms import (
    NmsConfig,
    box_iou,
    decode_candidates,
    letterbox,
    nms,
    postprocess,
    rect_input_hw,
    resize_image,
    to_input_array,
)


def test_letterbox_shape_and_round_trip():
    image = np.zeros((100, 300, 3), np.uint8)
    lb = letterbox(image, 96)
    assert lb.image.shape == (96, 96, 3)
    assert lb.scale == pytest.approx(96 / 300)
    assert lb.pad_input_px.tolist() == [0, 32]  # (96 - 32) / 2 rows above
    xyxy = np.array([[30.0, 10.0, 150.0, 90.0]])
    back = lb.to_original_xyxy(xyxy * lb.scale + np.tile(lb.pad_input_px, 2))
    assert np.allclose(back, xyxy)
    assert (lb.image[:32] == 114).all() and (lb.image[64:] == 114).all()


@pytest.mark.parametrize(("frame_hw", "new_wh", "period"), [((480, 856), (416, 233), 2), ((1080, 1920), (416, 234), 3)])
def test_resize_image_averages_fine_texture_like_area(frame_hw, new_wh, period):
    """A shrink by 2.06 or 4.6 (the real video and a 1080p camera at 416 px): stripes one or two pixels wide come out
    as the grey INTER_AREA makes of them, where INTER_LINEAR alone samples a few columns and aliases them into
    bands (std 74–85 counts)."""
    image = np.zeros((*frame_hw, 3), np.uint8)
    image[:, ::period] = 255
    ours = resize_image(image, new_wh).astype(np.float64)
    area = cv2.resize(image, new_wh, interpolation=cv2.INTER_AREA).astype(np.float64)
    linear = cv2.resize(image, new_wh, interpolation=cv2.INTER_LINEAR).astype(np.float64)
    assert ours.shape == area.shape
    assert abs(ours.mean() - area.mean()) < 1.0
    assert ours.std() < area.std() + 2.0 < linear.std() / 3


def test_resize_image_is_exactly_opencv_where_that_is_fast():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (480, 856, 3), dtype=np.uint8)
    # a whole factor: OpenCV's exact block means
    assert np.array_equal(resize_image(image, (428, 240)), cv2.resize(image, (428, 240), interpolation=cv2.INTER_AREA))
    # a shrink by less than 2 stays INTER_AREA; an enlargement is INTER_LINEAR
    assert np.array_equal(resize_image(image, (640, 359)), cv2.resize(image, (640, 359), interpolation=cv2.INTER_AREA))
    assert np.array_equal(resize_image(image, (1000, 561)),
                          cv2.resize(image, (1000, 561), interpolation=cv2.INTER_LINEAR))
    # otherwise close to INTER_AREA on natural texture (smoothed noise), never far on any pixel
    smooth = cv2.GaussianBlur(image, (0, 0), 2.0)
    diff = np.abs(resize_image(smooth, (416, 233)).astype(int) - cv2.resize(smooth, (416, 233),
                                                                           interpolation=cv2.INTER_AREA).astype(int))
    assert diff.mean() < 1.5 and diff.max() <= 12


def test_nms_backends_agree_and_are_class_aware():
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 300, (300, 2))
    boxes = np.column_stack((xy, xy + rng.uniform(5, 60, (300, 2))))
    score, cls = rng.uniform(0, 1, 300), rng.integers(0, 3, 300)
    a = nms(boxes, score, cls, 0.45, backend="opencv")
    b = nms(boxes, score, cls, 0.45, backend="torch")
    assert a.tolist() == b.tolist() == nms(boxes, score, cls, 0.45).tolist()  # the default "auto" too
    # past the prefix "auto" goes to numpy; dense, heavily overlapping candidates, a zero score among them
    xy = rng.uniform(0, 100, (3000, 2))
    dense = np.column_stack((xy, xy + rng.uniform(5, 40, (3000, 2))))
    dense_score = np.round(rng.uniform(0, 1, 3000), 2)  # ties: the lower index wins in every backend
    dense_score[5] = 0.0
    kept = {be: nms(dense, dense_score, np.zeros(3000, int), 0.5, max_det=3000, backend=be).tolist()
            for be in ("opencv", "numpy", "auto")}
    assert kept["opencv"] == kept["numpy"] == kept["auto"] and len(kept["auto"]) > 50
    lone = np.array([[0, 0, 10, 10], [50, 50, 60, 60]], float)
    odd = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [np.nan, 0, 5, 5], [0, 0, np.inf, 5], [20, 20, 30, 30]])
    for be in ("opencv", "numpy", "auto"):
        assert nms(lone, np.array([0.5, 0.0]), np.zeros(2, int), 0.5, backend=be).tolist() == [0, 1]
        # a box without finite corners or score is never kept, and does not shift the others' indices
        assert nms(odd, np.array([0.9, 0.8, 0.7, 0.6, np.nan]), np.zeros(5, int), 0.45, backend=be).tolist() == [0]
        assert nms(odd[2:], np.array([0.7, 0.6, 0.5]), np.zeros(3, int), 0.45, backend=be).tolist() == [2]
    assert np.all(np.diff(score[a]) <= 0)  # best first
    kept = boxes[a]
    for c in range(3):  # no two kept boxes of one class overlap beyond the threshold
        iou = box_iou(kept[cls[a] == c], kept[cls[a] == c])
        np.fill_diagonal(iou, 0)
        assert iou.max() <= 0.45
    # Identical boxes of different classes are both kept; of the same class, one is.
    same = np.array([[0, 0, 10, 10], [0, 0, 10, 10]], float)
    assert len(nms(same, np.array([0.9, 0.8]), np.array([0, 1]), 0.5)) == 2
    assert nms(same, np.array([0.8, 0.9]), np.array([0, 0]), 0.5).tolist() == [1]
    assert len(nms(boxes, score, cls, 0.45, max_det=7)) == 7


def test_decode_and_postprocess_to_original_pixels():
    # Two candidates in a 64 px letterbox of a 128x64 image (scale 0.5, 16 px top padding).
    pred = np.array([[32, 32, 10, 10, 0.9, 0.2, 0.9],    # score 0.81 for class 1
                     [32, 32, 10, 10, 0.9, 0.1, 0.2],    # same box, lower score: suppressed
                     [10, 20, 4, 4, 0.1, 0.9, 0.1]])     # score 0.09: below threshold
    xyxy, score, cls = decode_candidates(pred, 0.25)
    assert np.allclose(xyxy, [[27, 27, 37, 37]]) and cls.tolist() == [1]
    assert score == pytest.approx([0.81])
    lb = letterbox(np.zeros((64, 128, 3), np.uint8), 64)
    det = postprocess(pred[None], lb, NmsConfig(conf_threshold=0.1), names=("a", "b"))
    assert len(det) == 1
    assert np.allclose(det.xyxy_px, [[54, 22, 74, 42]])  # (27 - 0) / 0.5, (27 - 16) / 0.5
    multi = decode_candidates(pred, 0.15, multi_label=True)
    assert sorted(multi[2].tolist()) == [0, 1, 1]


def _greedy_reference(xyxy, score, cls, thr):
    order = np.argsort(-score, kind="stable")
    keep = []
    for i in order:
        if all(cls[k] != cls[i] or box_iou(xyxy[k], xyxy[i])[0, 0] <= thr for k in keep):
            keep.append(i)
    return np.array(keep, dtype=np.int64)


@pytest.mark.parametrize("seed", range(6))
def test_sweep_nms_is_exactly_greedy_nms(seed):
    """Clustered, heavily overlapping boxes (long suppression chains), several classes, ties in x."""
    rng = np.random.default_rng(seed)
    n = 400
    centres = rng.uniform(0, 640, (12, 2))[rng.integers(0, 12, n)] + rng.normal(0, 6, (n, 2))
    wh = rng.uniform(8, 40, (n, 2))
    boxes = np.column_stack((centres - wh / 2, centres + wh / 2))
    boxes[::17, 0::2] += (boxes[0, 0] - boxes[::17, 0])[:, None]  # equal x1 values (shifted boxes)
    score, cls = rng.uniform(0, 1, n), rng.integers(0, 1 + seed % 3, n)
    ref = _greedy_reference(boxes, score, cls, 0.45)
    for backend in ("numpy", "opencv"):
        assert nms(boxes, score, cls, 0.45, max_det=n, backend=backend).tolist() == ref.tolist(), backend


def test_sweep_nms_handles_thousands_of_candidates_without_a_matrix():
    rng = np.random.default_rng(0)
    n = 4032
    xy = rng.uniform(0, 640, (n, 2))
    boxes = np.column_stack((xy, xy + rng.uniform(4, 64, (n, 2))))
    score = rng.uniform(0, 1, n)
    keep = nms(boxes, score, np.zeros(n, np.int64), 0.45, max_det=n)
    assert keep.tolist() == nms(boxes, score, np.zeros(n, np.int64), 0.45, max_det=n, backend="opencv").tolist()
    assert nms(np.zeros((0, 4)), np.zeros(0), np.zeros(0, np.int64), 0.45).tolist() == []


@pytest.mark.parametrize("frame_hw", [(480, 856), (480, 640), (720, 1280), (600, 800), (1080, 1920), (576, 1024),
                                      (640, 480), (2000, 500), (33, 17)])
@pytest.mark.parametrize("size", [128, 416, 640])
def test_rect_input_hw_is_the_rect_letterbox_shape(frame_hw, size):
    """The shape a graph is exported at for a camera (``cropline export --frame-size``) is exactly what the
    eager path's rectangular letterbox makes of that camera's frames."""
    lb = letterbox(np.zeros((*frame_hw, 3), np.uint8), size, stride=32)
    assert rect_input_hw(frame_hw, size) == lb.image.shape[:2]
    assert max(lb.image.shape[:2]) == size and lb.image.shape[0] % 32 == 0 and lb.image.shape[1] % 32 == 0


def test_rect_letterbox_pads_to_the_stride_only():
    image = np.zeros((480, 640, 3), np.uint8)
    lb = letterbox(image, 640, stride=32)
    assert lb.image.shape == (480, 640, 3) and lb.pad_input_px.tolist() == [0, 0]
    lb = letterbox(image, 416, stride=32)  # 416 x 312 → 416 x 320, 4 px above and below
    assert lb.image.shape == (320, 416, 3) and lb.pad_input_px.tolist() == [0, 4]
    assert letterbox(image, 416).image.shape == (416, 416, 3)  # static shape without a stride


def test_to_input_array_matches_the_plain_numpy_conversion():
    image = np.random.default_rng(0).integers(0, 256, (64, 96, 3), dtype=np.uint8)
    expected = np.ascontiguousarray(image[:, :, ::-1].transpose(2, 0, 1), dtype=np.float32)[None] / 255.0
    out = to_input_array(image)
    assert out.dtype == np.float32 and out.flags.c_contiguous and np.array_equal(out, expected)
    buf = np.empty((1, 3, 64, 96), np.float32)
    assert to_input_array(image, out=buf) is buf and np.array_equal(buf, expected)
