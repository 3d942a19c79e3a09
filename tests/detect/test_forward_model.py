"""The shipped forward-view model finds seedlings in cab-camera views it never saw (new seed, new cameras)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
FORWARD = REPO / "weights" / "yolov5n-forward.pt"
DRONE = REPO / "weights" / "yolov5n-maize.pt"


def _views(n: int):
    from cropline.synth.forward_dataset import ForwardDatasetSpec, random_view, render_view

    spec = ForwardDatasetSpec(n_images=n, seed=424242, max_side_px=416, min_box_px=6.0)
    rng = np.random.default_rng(spec.seed)  # a seed the training set (seed 0) never drew
    out = []
    while len(out) < n:
        view = random_view(rng, spec, len(out))
        image, boxes = render_view(view, spec.min_box_px, crop_far=True)
        if image.shape[0] >= 0.3 * view.camera.intrinsics.height_px and len(boxes.xyxy_px) >= 5:
            out.append((image, boxes))
    return out


def _precision_recall(detector, views) -> tuple[float, float]:
    from cropline.engine.evaluate import match_detections

    tp = n_pred = n_true = 0
    for image, boxes in views:
        d = detector(image)
        hit = match_detections(d.xyxy_px, d.confidence, d.class_id, boxes.xyxy_px, boxes.class_id)[:, 0]
        tp, n_pred, n_true = tp + int(hit.sum()), n_pred + len(d), n_true + len(boxes.xyxy_px)
    return tp / max(n_pred, 1), tp / max(n_true, 1)


def test_forward_model_finds_plants_the_drone_model_misses() -> None:
    if not (FORWARD.is_file() and DRONE.is_file()):
        pytest.skip("no shipped weights in this checkout")
    from cropline.detect.factory import build_detector

    views = _views(4)
    p_fwd, r_fwd = _precision_recall(build_detector("forward", conf=0.25), views)
    p_drone, r_drone = _precision_recall(build_detector("drone", conf=0.25), views)
    assert p_fwd > 0.5 and r_fwd > 0.4, (p_fwd, r_fwd)
    # the drone model retrained at 320 px (session 6) finds more of them than the 256 px one did (0.43 against
    # the forward model's 0.70 on these four views), still far fewer
    assert r_fwd > 1.4 * r_drone, (r_fwd, r_drone)


def test_forward_model_finds_the_real_plants_boxed_by_eye() -> None:
    """The held-out real frames of datasets/maize_video_eye (47 plants): most plants get a box centre, and most box
    centres lie on a plant (the session-4 weights, trained on synthetic views only, found 49 %)."""
    from cropline.datasets.eye_labels import centre_hits, labelled_frames
    from cropline.detect.factory import build_detector
    from cropline.resources import PACKAGE_DATA

    src = REPO.parent / "shared" / "data" / "maize_video"
    if not (FORWARD.is_file() and (src / "frames").is_dir()):
        pytest.skip("needs the shipped weights and ../shared/data/maize_video")
    det = build_detector("forward", conf=0.25)
    found = plants = on_plant = boxes = 0
    for f in labelled_frames(src, PACKAGE_DATA / "datasets" / "maize_video_eye", split="test"):
        # only the labelled rows are scored
        hits = centre_hits(det(f.image_bgr).xyxy_px, f.plants_xyxy_px, v_min_px=f.labels.v_cut_px)
        found, plants = found + hits["plants_found"], plants + hits["plants"]
        on_plant, boxes = on_plant + hits["boxes_on_plants"], boxes + hits["boxes"]
    assert plants == 47
    assert found / plants > 0.7 and on_plant / boxes > 0.8, (found, plants, on_plant, boxes)
