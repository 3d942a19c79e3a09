"""Augmentations keep boxes on their objects; samples are a pure function of (seed, epoch, index)."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.engine.augment import (
    AugmentConfig,
    augment_hsv,
    copy_paste,
    excess_green_mask,
    flip_lr,
    flip_ud,
    mosaic4,
    motion_blur,
    random_affine,
)
from cropline.engine.data import DetectionDataset, EpochBatchSampler
from cropline.engine.toydata import render_toy_image, write_toy_dataset


def _green_fraction(image, xyxy):
    """Fraction of plant (excess-green) pixels inside each box."""
    out = []
    for u1, v1, u2, v2 in np.round(xyxy).astype(int):
        patch = image[max(v1, 0):v2, max(u1, 0):u2]
        out.append(excess_green_mask(patch, 0.1).mean() if patch.size else 0.0)
    return np.array(out)


@pytest.fixture(scope="module")
def toy():
    rng = np.random.default_rng(3)
    return render_toy_image(rng, 96, 4)


def test_toy_boxes_are_tight_on_the_plants(toy):
    image, xyxy, _ = toy
    assert len(xyxy) == 4
    assert (_green_fraction(image, xyxy) > 0.6).all()  # an ellipse fills pi/4 of its box
    assert excess_green_mask(image, 0.1).sum() <= sum((b[2] - b[0]) * (b[3] - b[1]) for b in xyxy)


def test_flips_move_boxes_with_pixels(toy):
    image, xyxy, _ = toy
    for flip in (flip_lr, flip_ud):
        out, boxes = flip(image, xyxy)
        assert np.allclose(_green_fraction(out, boxes), _green_fraction(image, xyxy))
        assert np.array_equal(flip(out, boxes)[0], image)


def test_affine_identity_and_zoom(toy):
    image, xyxy, cls = toy
    rng = np.random.default_rng(0)
    out, boxes, c = random_affine(image, xyxy, cls, rng, out_hw=(96, 96), translate=0, scale=0)
    assert np.array_equal(out, image) and np.allclose(boxes, xyxy) and np.array_equal(c, cls)
    out, boxes, c = random_affine(image, xyxy, cls, np.random.default_rng(5), out_hw=(96, 96), translate=0.1,
                                  scale=0.3, degrees=10)
    assert len(boxes) >= 1 and (_green_fraction(out, boxes) > 0.3).all()


def test_mosaic_boxes_stay_on_plants():
    rng = np.random.default_rng(1)
    parts = [render_toy_image(rng, 64, 3) for _ in range(4)]
    canvas, boxes, cls = mosaic4([p[0] for p in parts], [p[1] for p in parts], [p[2] for p in parts], 64, rng)
    assert canvas.shape == (128, 128, 3)
    assert len(boxes) >= 3 and len(cls) == len(boxes)
    assert (_green_fraction(canvas, boxes) > 0.3).all()


def test_copy_paste_adds_plant_pixels_with_their_boxes(toy):
    image, xyxy, cls = toy
    donor, donor_xyxy, donor_cls = render_toy_image(np.random.default_rng(9), 96, 5)
    out, boxes, c = copy_paste(image, xyxy, cls, donor, donor_xyxy, donor_cls, np.random.default_rng(2),
                               max_objects=5, max_ioa=0.3)
    assert len(boxes) > len(xyxy) and np.allclose(boxes[: len(xyxy)], xyxy)
    assert (_green_fraction(out, boxes[len(xyxy):]) > 0.6).all()  # the hull of the pasted pixels
    # Only plant pixels were written: soil outside the pasted masks is unchanged.
    changed = np.any(out != image, axis=2)
    assert excess_green_mask(out, 0.1)[changed].all()


def test_hsv_with_zero_gain_is_identity(toy):
    image = toy[0]
    assert np.array_equal(augment_hsv(image, np.random.default_rng(0), 0, 0, 0), image)
    assert not np.array_equal(augment_hsv(image, np.random.default_rng(0), 0.015, 0.7, 0.4), image)


def test_motion_blur_smears_along_the_vertical_and_keeps_the_light():
    image = np.zeros((64, 64, 3), np.uint8)
    image[32, 32] = 255
    for seed in range(20):
        out = motion_blur(image, np.random.default_rng(seed), 12)
        rows, cols = np.nonzero(out[:, :, 0])
        assert abs(int(out[:, :, 0].sum()) - 255) <= 12  # the smear's weights sum to one (uint8 rounding aside)
        assert np.ptp(rows) >= np.ptp(cols) and 2 <= np.ptp(rows) <= 12
        assert rows.min() <= 32 <= rows.max() and cols.min() <= 32 <= cols.max()


def test_motion_blur_is_off_by_default_and_seeded(tmp_path):
    write_toy_dataset(tmp_path / "toy", train=4, size=64, seed=2)
    images = sorted((tmp_path / "toy" / "images" / "train").iterdir())
    plain = DetectionDataset(images, 64, augment=AugmentConfig(), seed=3)
    off = DetectionDataset(images, 64, augment=AugmentConfig(motion_blur=0.0, motion_blur_max_px=30), seed=3)
    assert AugmentConfig().motion_blur == 0 and AugmentConfig.off().motion_blur == 0
    assert np.array_equal(plain[(0, 1)].image, off[(0, 1)].image)  # earlier recipes give the same samples
    on = DetectionDataset(images, 64, augment=AugmentConfig(motion_blur=1.0), seed=3)
    again = DetectionDataset(images, 64, augment=AugmentConfig(motion_blur=1.0), seed=3)
    assert np.array_equal(on[(0, 1)].image, again[(0, 1)].image)
    assert not np.array_equal(on[(0, 1)].image, plain[(0, 1)].image)


def test_samples_depend_only_on_seed_epoch_and_index(tmp_path):
    yaml_path = write_toy_dataset(tmp_path / "toy", train=6, size=64, seed=1)
    images = sorted((tmp_path / "toy" / "images" / "train").iterdir())
    a = DetectionDataset(images, 64, augment=AugmentConfig(), seed=7, cache=True)
    b = DetectionDataset(images, 64, augment=AugmentConfig(), seed=7, cache=False)
    assert yaml_path.is_file()
    for key in [(0, 2), (3, 5)]:
        sa, sb = a[key], b[key]
        assert np.array_equal(sa.image, sb.image) and np.array_equal(sa.labels, sb.labels)
    assert not np.array_equal(a[(0, 2)].image, a[(1, 2)].image)
    plain = DetectionDataset(images, 64)[1]
    assert plain.image.shape == (3, 64, 64) and plain.labels.shape[1] == 5


def test_sampler_shards_and_resumes():
    full = EpochBatchSampler(10, 3, seed=4)
    full.set_epoch(2)
    batches = list(full)
    assert sorted(i for b in batches for _, i in b) == list(range(10))
    assert all(e == 2 for b in batches for e, _ in b)
    full.set_epoch(2, start_batch=2)
    assert list(full) == batches[2:]
    ranks = [EpochBatchSampler(10, 3, seed=4, rank=r, world_size=2) for r in range(2)]
    for r in ranks:
        r.set_epoch(2)
    shards = [[i for b in r for _, i in b] for r in ranks]
    assert len(shards[0]) == len(shards[1]) == 5 and set(shards[0]) | set(shards[1]) == set(range(10))


def test_plain_samples_are_the_pixels_the_detector_sees(tmp_path):
    """Training and validation resize as the detectors' letterbox does at inference: a 997×601 image shrunk to
    256 (a non-whole factor, where OpenCV's own ``INTER_AREA`` takes another path) gives the same pixels."""
    import cv2

    from cropline.detect.nms import letterbox

    rng = np.random.default_rng(5)
    image = rng.integers(0, 256, (601, 997, 3), dtype=np.uint8)
    image = cv2.GaussianBlur(image, (0, 0), 1.5)
    folder = tmp_path / "images"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), image)
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "a.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    sample = DetectionDataset([folder / "a.png"], 256)[0]
    want = letterbox(image, 256).image[:, :, ::-1].transpose(2, 0, 1)
    assert sample.image.shape == want.shape
    assert np.array_equal(sample.image, want)
