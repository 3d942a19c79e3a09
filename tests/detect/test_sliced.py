"""Sliced inference: large images are cut like the training tiles, detected per tile and stitched back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cropline.detect.base import Detections
from cropline.detect.sliced import SlicedDetector

REPO = Path(__file__).resolve().parents[2]
PLOTS = REPO.parent / "shared" / "data" / "maize_uav"


class SquareFinder:
    """Finds the white squares of a test image exactly (a stand-in detector with known answers)."""

    names = ("maize",)

    def __init__(self) -> None:
        self.calls: list[tuple[int, int]] = []

    def __call__(self, image: np.ndarray) -> Detections:
        import cv2

        self.calls.append(image.shape[:2])
        mask = (image[..., 0] > 128).astype(np.uint8)
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask)
        boxes = np.array([[x, y, x + w, y + h] for x, y, w, h, _ in stats[1:]], float).reshape(-1, 4)
        return Detections(boxes, np.full(len(boxes), 0.9), np.zeros(len(boxes), np.int64), self.names)


def _image(w: int, h: int, squares: list[tuple[int, int]]) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    for x, y in squares:
        img[y:y + 20, x:x + 20] = 255
    return img


def test_small_images_are_detected_whole() -> None:
    finder = SquareFinder()
    sliced = SlicedDetector(finder, (500, 500))
    out = sliced(_image(600, 500, [(10, 10)]))
    assert finder.calls == [(500, 600)] and len(out) == 1 and sliced.last_tiles == 1


def test_a_plot_is_cut_like_the_training_tiles_and_stitched_back() -> None:
    squares = [(40 + 97 * i, 60 + 37 * (i % 9)) for i in range(20)]  # some straddle tile borders
    finder = SquareFinder()
    sliced = SlicedDetector(finder, (516, 458))
    out = sliced(_image(2067, 510, squares))
    assert sliced.last_tiles == 4 and all(abs(w - 516) < 80 for _, w in finder.calls)
    got = sorted(map(tuple, np.round(out.xyxy_px).astype(int).tolist()))
    assert got == sorted((x, y, x + 20, y + 20) for x, y in squares)  # every square once, whole


def test_modes() -> None:
    img = _image(2000, 500, [(10, 10)])
    assert SlicedDetector(SquareFinder(), (500, 500), mode="off").grid((2000, 500)) is None
    assert len(SlicedDetector(SquareFinder(), (500, 500), mode="auto").grid((2000, 500))) == 4
    assert SlicedDetector(SquareFinder(), (500, 500), mode="on").grid((600, 500)) is None  # one tile anyway
    assert len(SlicedDetector(SquareFinder(), (500, 500), mode="on")(img)) == 1


def test_shipped_model_counts_a_whole_plot_when_sliced() -> None:
    """A real 2000x500 maize_uav plot: whole (shrunk to the network's input), the drone model misses over a
    quarter of the plants; sliced like its training tiles, it counts within 20 %, and its error is under a third
    of the whole image's."""
    if not PLOTS.is_dir():
        pytest.skip(f"needs the shared maize_uav data at {PLOTS}")
    import cv2

    from cropline.detect.yolo import YoloDetector
    from cropline.models.checkpoint import training_image_wh

    weights = REPO / "weights" / "yolov5n-maize.pt"
    base = YoloDetector.from_checkpoint(weights, threads=1)
    sliced = SlicedDetector(base, training_image_wh(weights))
    for plot in ("500004", "500005"):
        image = cv2.imread(str(PLOTS / "images" / f"{plot}.jpg"))
        truth = len((PLOTS / "points" / f"{plot}.txt").read_text().split())
        whole, cut = len(base(image)), len(sliced(image))
        assert sliced.last_tiles >= 4
        assert whole < 0.75 * truth and abs(cut - truth) <= 0.2 * truth, (plot, whole, cut, truth)
        assert abs(cut - truth) < (truth - whole) / 3, (plot, whole, cut, truth)


def test_val_slices_whole_plots_and_counts_them(tmp_path: Path) -> None:
    """`cropline val` on whole plots: sliced by default (counts near the truth), letterboxed whole with --slice off."""
    if not PLOTS.is_dir():
        pytest.skip(f"needs the shared maize_uav data at {PLOTS}")
    import shutil

    import cv2
    from click.testing import CliRunner

    from cropline.cli import cli
    from cropline.models.checkpoint import training_image_wh

    for plot in ("500004", "500005"):
        for folder in ("images", "points", "labels"):
            (tmp_path / folder / "val").mkdir(parents=True, exist_ok=True)
        shutil.copy(PLOTS / "images" / f"{plot}.jpg", tmp_path / "images" / "val")
        shutil.copy(PLOTS / "points" / f"{plot}.txt", tmp_path / "points" / "val")
        h, w = cv2.imread(str(PLOTS / "images" / f"{plot}.jpg")).shape[:2]
        uv = np.loadtxt(PLOTS / "points" / f"{plot}.txt", delimiter=",", ndmin=2)
        lines = [f"0 {u / w:.6f} {v / h:.6f} {30 / w:.6f} {30 / h:.6f}" for u, v in uv]
        (tmp_path / "labels" / "val" / f"{plot}.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "data.yaml").write_text("path: .\ntrain: images/val\nval: images/val\nnames:\n  0: maize\n")
    weights = str(REPO / "weights" / "yolov5n-maize.pt")
    common = ["val", "--weights", weights, "--data", str(tmp_path / "data.yaml"), "--quiet"]
    sliced = CliRunner().invoke(cli, common + ["--out", str(tmp_path / "sliced")])
    whole = CliRunner().invoke(cli, common + ["--slice", "off", "--out", str(tmp_path / "whole")])
    assert sliced.exit_code == 0 and whole.exit_code == 0, sliced.output + whole.output
    w, h = training_image_wh(weights)
    assert f"sliced: images detected in {w}x{h} tiles" in sliced.output and "sliced:" not in whole.output
    import json

    s = json.loads((tmp_path / "sliced" / "metrics.json").read_text())
    wh = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    truth = np.mean([len((PLOTS / "points" / f"{p}.txt").read_text().split()) for p in ("500004", "500005")])
    assert s["sliced"] and not wh["sliced"]
    assert s["count_mae"] < 0.2 * truth < wh["count_mae"], (s["count_mae"], wh["count_mae"], truth)
    assert s["recall"] > 2 * wh["recall"]


def _checkpoint_with(tmp_path: Path, data: dict | None) -> Path:
    """A copy of the shipped drone checkpoint whose ``data`` block is ``data`` (None: no block)."""
    import torch

    payload = torch.load(REPO / "weights" / "yolov5n-maize.pt", weights_only=True)
    payload.pop("data", None)
    if data is not None:
        payload["data"] = data
    path = tmp_path / f"ckpt_{len(list(tmp_path.iterdir()))}.pt"
    torch.save(payload, path)
    return path


def test_slicing_follows_how_the_model_was_trained(tmp_path: Path) -> None:
    """Whole-frame models (forward view) are never sliced by auto; tile models are; --slice-px and on override."""
    from cropline.detect.sliced import slicing_tile_px
    from cropline.errors import InputError

    frames = _checkpoint_with(tmp_path, {"image_wh_px": [416, 185], "image_kind": "frames"})
    tiles = _checkpoint_with(tmp_path, {"image_wh_px": [516, 458], "image_kind": "tiles"})
    unknown = _checkpoint_with(tmp_path, {"image_wh_px": [516, 458]})
    bare = _checkpoint_with(tmp_path, None)
    assert slicing_tile_px(frames, "auto") is None
    assert slicing_tile_px(frames, "on") == (416, 185)
    assert slicing_tile_px(frames, "auto", (300, 200)) == (300, 200)
    assert slicing_tile_px(tiles, "auto") == slicing_tile_px(unknown, "auto") == (516, 458)
    assert slicing_tile_px(tiles, "off") is None and slicing_tile_px(bare, "auto") is None
    with pytest.raises(InputError, match="does not record its training image size"):
        slicing_tile_px(bare, "on")


def test_shipped_forward_model_sees_a_1080p_cab_frame_whole(tmp_path: Path) -> None:
    """`predict --weights forward` on a real 1920x1080 cab frame: resized whole as in training (not cut into ~30
    tiles at 4.6x the training scale, which boxed leaf fragments: ~1,150 boxes a frame)."""
    frame = REPO.parent / "shared" / "data" / "maize_video" / "frames" / "900.jpg"
    if not frame.is_file():
        pytest.skip(f"needs the shared maize_video frames at {frame.parent}")
    import json

    from click.testing import CliRunner

    from cropline.cli import cli

    runs = {}
    for mode in ("auto", "off", "on"):
        out = tmp_path / mode
        r = CliRunner().invoke(cli, ["predict", str(frame), "--weights", "forward", "--slice", mode, "--out",
                                     str(out), "--quiet", "--no-save-images"])
        assert r.exit_code == 0, r.output
        runs[mode] = len(json.loads((out / "detections.json").read_text()))
    # auto = off (the whole frame, resized); on cuts it into tiles, where the model sees leaves at 4.6x its scale
    assert runs["auto"] == runs["off"] and runs["on"] > runs["auto"], runs
