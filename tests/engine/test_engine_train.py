"""The trainer end to end on a tiny toy dataset: exact resume, outputs, and the train/val/predict CLIs."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cropline.cli import cli
from cropline.detect.yolo import YoloDetector
from cropline.engine.augment import AugmentConfig
from cropline.engine.toydata import write_toy_dataset
from cropline.engine.train import TrainConfig, TrainingInterrupted, resume, train
from cropline.models.checkpoint import read_checkpoint

SIZE = 64


@pytest.fixture(scope="module")
def toy_yaml(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "data", train=8, val=2, size=SIZE, seed=0)


def _config(data, **kw):
    base = dict(data=str(data), model="yolov5n", img_size=SIZE, epochs=3, batch_size=4, nominal_batch=8,
                workers=0, warmup_epochs=1, min_warmup_steps=0, checkpoint_every=1, val_every=3,
                augment=AugmentConfig(mosaic=0.5, copy_paste=0.5))
    base.update(kw)
    return TrainConfig(**base)


def _weights(path):
    _, payload = read_checkpoint(path)
    return payload["training"]["model"], payload["state_dict"]


def test_killed_mid_epoch_and_resumed_gives_identical_weights(toy_yaml, tmp_path):
    # 4 batches of 2 per epoch; after the 1-epoch warmup, gradients accumulate over 2 batches (nominal 4).
    config = _config(toy_yaml, batch_size=2, nominal_batch=4, epochs=2)
    straight = train(config, tmp_path / "straight", progress=False)
    # Stop after 7 batches: epoch 1 has stepped after its batch 1 (checkpoint at batch 2) and has run its
    # batch 2 without stepping, so the run dies with a pending half-accumulated gradient, as a kill would.
    with pytest.raises(TrainingInterrupted):
        train(config, tmp_path / "killed", progress=False, stop_after_batches=7)
    _, state = read_checkpoint(tmp_path / "killed" / "last.pt")
    assert (state["training"]["epoch"], state["training"]["next_batch"]) == (1, 2)  # mid-epoch position
    resumed = resume(tmp_path / "killed" / "last.pt", progress=False)
    raw_a, ema_a = _weights(straight.last)
    raw_b, ema_b = _weights(resumed.last)
    assert raw_a.keys() == raw_b.keys()
    assert all(torch.equal(raw_a[k], raw_b[k]) for k in raw_a)
    assert all(torch.equal(ema_a[k], ema_b[k]) for k in ema_a)
    assert [r["train_total"] for r in straight.history] == [r["train_total"] for r in resumed.history]
    with pytest.raises(Exception, match="already finished"):
        resume(straight.last, progress=False)


def test_checkpoint_records_how_the_training_images_were_made(toy_yaml, tmp_path):
    """The dataset YAML's ``image_kind`` reaches the checkpoint, which ``predict``/``val`` read to decide slicing."""
    from cropline.models.checkpoint import training_image_kind

    data = Path(toy_yaml).parent / "frames.yaml"
    data.write_text(Path(toy_yaml).read_text() + "image_kind: frames\n")
    result = train(_config(data, epochs=1, val_every=1, checkpoint_every=0), tmp_path / "run", progress=False)
    assert training_image_kind(result.last) == "frames" == training_image_kind(result.best)
    plain = train(_config(toy_yaml, epochs=1, val_every=1, checkpoint_every=0), tmp_path / "plain", progress=False)
    assert training_image_kind(plain.last) is None


def test_outputs_and_detector_from_best(toy_yaml, tmp_path):
    result = train(_config(toy_yaml, epochs=2, val_every=1, checkpoint_every=0, schedule="cosine",
                           optimizer="AdamW"), tmp_path / "run", progress=False)
    for name in ("last.pt", "best.pt", "metrics.csv", "curves.png", "pr_curve.png", "train_config.yaml"):
        assert (tmp_path / "run" / name).is_file(), name
    rows = list(csv.DictReader((tmp_path / "run" / "metrics.csv").read_text().splitlines()))
    assert [r["epoch"] for r in rows] == ["1", "2"] and rows[-1]["val_mAP50"] != ""
    assert set(result.final_metrics) == {"precision", "recall", "mAP50", "mAP50-95"}
    _, best = read_checkpoint(result.best)
    assert "training" not in best  # best.pt carries weights only
    detector = YoloDetector.from_checkpoint(result.best, conf_threshold=0.0, max_det=5)
    det = detector(np.full((48, 80, 3), 100, np.uint8))
    assert len(det) <= 5 and det.names == ("seedling",)
    assert np.all(det.xyxy_px[:, [0, 2]] <= 80) and np.all(det.xyxy_px[:, [1, 3]] <= 48)
    with pytest.raises(Exception, match="refusing to overwrite"):
        train(_config(toy_yaml, epochs=1), tmp_path / "run", progress=False)


def test_train_val_predict_cli(toy_yaml, tmp_path):
    runner = CliRunner()
    out = tmp_path / "cli_run"
    r = runner.invoke(cli, ["train", "--data", str(toy_yaml), "--model", "yolov5n", "--img", str(SIZE),
                            "--epochs", "1", "--batch", "4", "--workers", "0", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "mAP@0.5" in r.output and (out / "best.pt").is_file()
    r = runner.invoke(cli, ["val", "--weights", str(out / "best.pt"), "--data", str(toy_yaml), "--quiet",
                            "--out", str(tmp_path / "val")])
    assert r.exit_code == 0, r.output
    metrics = json.loads((tmp_path / "val" / "metrics.json").read_text())
    assert metrics["images"] == 2 and 0 <= metrics["mAP50"] <= 1
    r = runner.invoke(cli, ["val", "--weights", str(out / "best.pt"), "--data", str(toy_yaml), "--quiet",
                            "--augment", "--out", str(tmp_path / "val_aug")])
    assert r.exit_code == 0, r.output
    metrics = json.loads((tmp_path / "val_aug" / "metrics.json").read_text())
    assert metrics["augment"] == ["lr", "ud"] and metrics["images"] == 2 and 0 <= metrics["mAP50"] <= 1
    images = toy_yaml.parent / "images" / "val"
    r = runner.invoke(cli, ["predict", str(images), "--weights", str(out / "best.pt"), "--conf", "0.0",
                            "--max-det", "3", "--out", str(tmp_path / "pred"), "--quiet"])
    assert r.exit_code == 0, r.output
    records = json.loads((tmp_path / "pred" / "predictions.json").read_text())["results"]
    assert len(records) == 2 and all(len(rec["boxes"]) <= 3 for rec in records)
    r = runner.invoke(cli, ["predict", str(images), "--weights", str(out / "best.pt"), "--conf", "0.0",
                            "--max-det", "3", "--augment", "--out", str(tmp_path / "pred_aug"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert len(json.loads((tmp_path / "pred_aug" / "predictions.json").read_text())["results"]) == 2
    coco = json.loads((tmp_path / "pred" / "detections.json").read_text())  # COCO results format
    assert len(coco) == sum(len(rec["boxes"]) for rec in records)
    assert all(set(d) == {"image_id", "category_id", "bbox", "score"} and len(d["bbox"]) == 4 for d in coco)
    assert len(list((tmp_path / "pred" / "labels").glob("*.txt"))) == 2
    assert len(list((tmp_path / "pred" / "images").glob("*.png"))) == 2
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 5, (SIZE, SIZE))
    for path in sorted(images.iterdir()) * 2:
        writer.write(cv2.imread(str(path)))
    writer.release()
    r = runner.invoke(cli, ["predict", str(video), "--weights", str(out / "best.pt"), "--conf", "0.0",
                            "--max-det", "2", "--nms", "torch", "--out", str(tmp_path / "pred_video"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "4 video frames" in r.output
    assert len(list((tmp_path / "pred_video" / "labels").glob("clip_*.txt"))) == 4
    assert cv2.VideoCapture(str(tmp_path / "pred_video" / "clip.mp4")).get(cv2.CAP_PROP_FRAME_COUNT) == 4
    # two sources with the same file name both get written (a/plot.png, b/plot.png)
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
        cv2.imwrite(str(tmp_path / sub / "plot.png"), cv2.imread(str(sorted(images.iterdir())[0])))
    r = runner.invoke(cli, ["predict", str(tmp_path / "a" / "plot.png"), str(tmp_path / "b" / "plot.png"),
                            "--weights", str(out / "best.pt"), "--out", str(tmp_path / "pred_same"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in (tmp_path / "pred_same" / "labels").iterdir()) == ["a__plot.txt", "b__plot.txt"]
    assert len(list((tmp_path / "pred_same" / "images").iterdir())) == 2
    bad = runner.invoke(cli, ["train", "--data", str(toy_yaml), "--model", "yolov7"])
    assert bad.exit_code == 2 and "valid models" in bad.output


def test_train_killed_before_its_first_checkpoint_restarts_in_place(toy_yaml, tmp_path):
    """A run killed before any checkpoint leaves only its marker and config: the same command starts again,
    no --force; a folder with a checkpoint still needs --force, and a user's folder is never taken."""
    out = tmp_path / "run"
    with pytest.raises(TrainingInterrupted):
        train(_config(toy_yaml, epochs=1, checkpoint_every=100), out, progress=False, stop_after_batches=1)
    assert not (out / "last.pt").exists()
    args = ["train", "--data", str(toy_yaml), "--model", "yolov5n", "--img", str(SIZE), "--epochs", "1",
            "--batch", "4", "--workers", "0", "--out", str(out), "--quiet"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert (out / "last.pt").exists()
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "--force" in r.output
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    r = CliRunner().invoke(cli, [*args[:-3], "--out", str(mine), "--quiet", "--force"])
    assert r.exit_code == 2 and "did not write" in r.output and (mine / "notes.txt").exists()


@pytest.mark.parametrize("layout", ["ultralytics", "roboflow"])
def test_exports_people_have_train_and_validate_as_they_are(toy_yaml, tmp_path, monkeypatch, layout):
    """An Ultralytics-style dataset (relative ``path:`` from the working directory) and a Roboflow export
    (``train: ../train/images``) go through `cropline train` and `cropline val` without being rearranged."""
    import shutil

    src = toy_yaml.parent
    if layout == "ultralytics":
        root = tmp_path / "work" / "datasets" / "toy"
        for split in ("train", "val"):
            shutil.copytree(src / "images" / split, root / "images" / split)
            shutil.copytree(src / "labels" / split, root / "labels" / split)
        data = tmp_path / "configs" / "toy.yaml"
        data.parent.mkdir()
        data.write_text("path: datasets/toy\ntrain: images/train\nval: images/val\nnames:\n  0: seedling\n")
        monkeypatch.chdir(tmp_path / "work")
    else:
        root = tmp_path / "toy.v1i.yolov5pytorch"
        for split, name in (("train", "train"), ("val", "valid")):
            shutil.copytree(src / "images" / split, root / name / "images")
            shutil.copytree(src / "labels" / split, root / name / "labels")
        data = root / "data.yaml"
        data.write_text("train: ../train/images\nval: ../valid/images\n\nnc: 1\nnames: ['seedling']\n\n"
                        "roboflow:\n  workspace: lab\n  project: toy\n  version: 1\n  license: CC BY 4.0\n")
        monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    r = CliRunner().invoke(cli, ["train", "--data", str(data), "--model", "yolov5n", "--img", str(SIZE), "--epochs",
                                 "1", "--batch", "4", "--workers", "0", "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(cli, ["val", "--weights", str(out / "best.pt"), "--data", str(data), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "val: 2 images" in r.output


def test_transfer_start_copies_matching_tensors(tmp_path):
    """--weights: a fresh model takes every tensor whose name and shape match; TIA takes the shared backbone."""
    from pathlib import Path

    from cropline.engine.train import init_from_checkpoint
    from cropline.models.yolo import build_model

    shipped = Path(__file__).resolve().parents[2] / "weights" / "yolov5n-maize.pt"
    if not shipped.is_file():
        pytest.skip("no shipped weights in this checkout")
    _, payload = read_checkpoint(shipped)
    plain = build_model("yolov5n", num_classes=1, img_size=SIZE)
    report = init_from_checkpoint(plain, shipped)
    assert report["copied"] == report["of"] == len(payload["state_dict"])
    assert all(torch.equal(v, payload["state_dict"][k].float()) for k, v in plain.state_dict().items())
    tia = build_model("tia-yolov5n", num_classes=1, img_size=SIZE)
    part = init_from_checkpoint(tia, shipped)
    assert 0 < part["copied"] < part["of"]
    stem = "stage1.conv.weight" if "stage1.conv.weight" in payload["state_dict"] else next(iter(payload["state_dict"]))
    assert torch.equal(tia.state_dict()[stem], payload["state_dict"][stem].float())


def test_train_cli_starts_from_weights(toy_yaml, tmp_path):
    from pathlib import Path

    shipped = Path(__file__).resolve().parents[2] / "weights" / "yolov5n-maize.pt"
    if not shipped.is_file():
        pytest.skip("no shipped weights in this checkout")
    r = CliRunner().invoke(cli, ["train", "--data", str(toy_yaml), "--model", "yolov5n", "--img", str(SIZE),
                                 "--epochs", "1", "--batch", "4", "--workers", "0", "--weights", str(shipped),
                                 "--quiet", "--out", str(tmp_path / "t")])
    assert r.exit_code == 0, r.output
    assert "tensors copied" in r.output
    _, state = read_checkpoint(tmp_path / "t" / "last.pt")
    assert state["training"]["config"]["init_weights"] == str(shipped.resolve())
