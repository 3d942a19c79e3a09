"""Degenerate results are refused, not written: a stereo pair of identical images, a training run whose loss
became NaN."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cropline.calib.board import Board
from cropline.calib.outputs import write_stereo_outputs
from cropline.calib.stereo import calibrate_stereo
from cropline.calib.synthetic import random_board_poses, render_board
from cropline.calib.verdict import judge_stereo
from cropline.cli import cli
from cropline.engine import train as train_module
from cropline.engine.augment import AugmentConfig
from cropline.engine.toydata import write_toy_dataset
from cropline.engine.train import TrainConfig, train
from cropline.errors import InputError
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.models.checkpoint import read_checkpoint


@pytest.fixture(scope="module")
def identical_pairs(tmp_path_factory) -> Path:
    """Six board views written twice, as left and right: a "stereo pair" with baseline 0."""
    folder = tmp_path_factory.mktemp("pairs")
    board = Board(9, 6, 25.0)
    cam = CameraIntrinsics.from_pinhole(536.0, 533.0, 342.0, 236.0, 640, 480, (-0.27, 0.06, 0.001, -0.0005, 0.0))
    rng = np.random.default_rng(7)
    for i, pose in enumerate(random_board_poses(board, cam, 6, rng=rng)):
        view = render_board(board, cam, pose, blur_sigma_px=0.8, noise_sigma=2.0, supersample=2, rng=rng)
        cv2.imwrite(str(folder / f"left{i:02d}.png"), view.image)
        cv2.imwrite(str(folder / f"right{i:02d}.png"), view.image)
    return folder


def test_identical_stereo_images_are_redo_and_not_written(identical_pairs: Path, tmp_path: Path) -> None:
    result = calibrate_stereo(str(identical_pairs / "left*.png"), str(identical_pairs / "right*.png"),
                              Board(9, 6, 25.0), progress=False)
    verdict = judge_stereo(result)
    assert verdict.level == "redo" and result.verdict.level == "redo"
    assert "baseline" in verdict.line() and "degenerate" in verdict.line()
    out = tmp_path / "stereo"
    with pytest.raises(InputError, match=r"stereo: stereo calibration not written: verdict REDO: baseline .* is "
                                         r"degenerate"):
        write_stereo_outputs(result, out)
    assert not out.exists()
    result = CliRunner().invoke(cli, ["calibrate", "stereo", str(identical_pairs / "left*.png"),
                                      str(identical_pairs / "right*.png"), "--board", "9x6", "--square", "25mm",
                                      "--out", str(out), "--quiet"])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and "stereo calibration not written: verdict REDO" in result.output
    assert not out.exists()


@pytest.fixture(scope="module")
def toy_yaml(tmp_path_factory) -> Path:
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "data", train=4, val=2, size=64, seed=0)


def _config(data: Path, **kw) -> TrainConfig:
    base = dict(data=str(data), model="yolov5n", img_size=64, epochs=2, batch_size=2, nominal_batch=2, workers=0,
                warmup_epochs=0, min_warmup_steps=0, checkpoint_every=0, val_every=1,
                augment=AugmentConfig(mosaic=0.0, copy_paste=0.0))
    base.update(kw)
    return TrainConfig(**base)


def test_nan_loss_stops_training_without_writing_nan_weights(toy_yaml: Path, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    real = train_module.YoloLoss
    calls = {"n": 0}

    class PoisonedLoss(real):
        def __call__(self, pred, targets):
            loss, items = super().__call__(pred, targets)
            calls["n"] += 1
            if calls["n"] == 3:  # epoch 2, iteration 1 (2 iterations per epoch)
                return loss * float("nan"), type(items)(**{**items.__dict__, "box": float("nan")})
            return loss, items

    monkeypatch.setattr(train_module, "YoloLoss", PoisonedLoss)
    with pytest.raises(InputError, match=r"--lr0: loss became NaN at epoch 2, iteration 1 .*; lower --lr0"):
        train(_config(toy_yaml), tmp_path / "run", progress=False)
    _, best = read_checkpoint(tmp_path / "run" / "best.pt")  # epoch 1's weights: finite, and still readable
    assert best["metrics"]["epoch"] == 1
    assert all(bool(torch.isfinite(v).all()) for v in best["state_dict"].values() if v.is_floating_point())


def test_diverging_learning_rate_is_stopped(toy_yaml: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"lower --lr0"):
        train(_config(toy_yaml, epochs=3, lr0=1e6), tmp_path / "run", progress=False)
    best = tmp_path / "run" / "best.pt"
    if best.exists():  # whatever was written before the run diverged loads and is finite
        read_checkpoint(best)


def test_train_with_an_empty_train_split_names_the_yaml(tmp_path: Path) -> None:
    (tmp_path / "images" / "train").mkdir(parents=True)
    data = tmp_path / "data.yaml"
    data.write_text("train: images/train\nnames: [maize]\n")
    with pytest.raises(InputError, match=r"data\.yaml: train: the train split lists no images"):
        train(_config(data), tmp_path / "run", progress=False)


def test_calibration_with_non_invertible_distortion_is_redo(identical_pairs: Path) -> None:
    import dataclasses

    from cropline.calib.intrinsics import calibrate_from_files
    from cropline.calib.verdict import judge

    result = calibrate_from_files(sorted(identical_pairs.glob("left*.png")), Board(9, 6, 25.0), progress=False)
    assert judge(result).ok
    k = result.intrinsics
    bad = CameraIntrinsics(k.camera_matrix, np.array([-5.0, 0, 0, 0, 0]), k.width_px, k.height_px)
    verdict = judge(dataclasses.replace(result, intrinsics=bad))
    assert verdict.level == "redo" and "radial distortion is not monotonic over the image" in verdict.line()
