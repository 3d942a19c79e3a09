"""Eye labels on real frames → a detector dataset (cropline.datasets.eye_labels, `cropline dataset build-eye`)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.datasets.boxes import xywhn_to_xyxy_px
from cropline.datasets.eye_labels import EyeLabels, build_eye_labelled, read_eye_labels, snap_to_vegetation
from cropline.datasets.formats import label_path_for_image, read_yolo_labels
from cropline.datasets.layout import load_dataset_yaml
from cropline.errors import InputError
from cropline.resources import PACKAGE_DATA

SOIL_BGR = (60, 90, 120)
GREEN_BGR = (40, 170, 60)
#: Two "plants" (x0, y0, x1, y1, exclusive ends) on a 400 x 300 frame.
PLANTS = ((50, 120, 110, 200), (240, 150, 330, 280))


def _frame() -> np.ndarray:
    image = np.zeros((300, 400, 3), np.uint8)
    image[:] = SOIL_BGR
    rng = np.random.default_rng(0)
    image = np.clip(image + rng.normal(0, 4, image.shape), 0, 255).astype(np.uint8)
    for x0, y0, x1, y1 in PLANTS:
        image[y0:y1, x0:x1] = GREEN_BGR
    return image


def _write(path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def test_read_all_line_kinds(tmp_path):
    p = _write(tmp_path / "a.txt", "# note\nv_cut 100\nsnap off\nsplit test\n10 110 60.5 150  # a plant\n\n")
    lab = read_eye_labels(p)
    assert (lab.v_cut_px, lab.snap, lab.split) == (100, False, "test")
    np.testing.assert_array_equal(lab.xyxy_px, [[10, 110, 60.5, 150]])


@pytest.mark.parametrize("line", ["10 20 5 40", "10 20 30", "10 20 nan 40", "v_cut -3", "split holdout", "snap maybe",
                                  "a b c d"])
def test_malformed_line_names_file_and_line(tmp_path, line):
    p = _write(tmp_path / "bad.txt", f"v_cut 0\n{line}\n")
    with pytest.raises(InputError) as err:
        read_eye_labels(p)
    assert err.value.line == 2 and str(p) in str(err.value)


def test_snap_shrinks_rough_boxes_to_the_plants():
    rough = np.array([[p[0] - 25, p[1] - 20, p[2] + 30, p[3] + 15] for p in PLANTS], float)
    snapped = snap_to_vegetation(_frame(), EyeLabels(rough, v_cut_px=0), pad_px=0)
    np.testing.assert_allclose(snapped, np.array(PLANTS, float), atol=1.0)


def test_snap_off_and_v_cut_clip_the_drawn_box():
    rough = np.array([[40, 100, 120, 210]], float)
    out = snap_to_vegetation(_frame(), EyeLabels(rough, v_cut_px=150, snap=False))
    np.testing.assert_array_equal(out, [[40, 150, 120, 210]])
    # with the snap on, the cut box shrinks to the plant's part below the cut
    out = snap_to_vegetation(_frame(), EyeLabels(rough, v_cut_px=150), pad_px=0)
    np.testing.assert_allclose(out, [[50, 150, 110, 200]], atol=1.0)


def _boxes_px(image_path):
    image = cv2.imread(str(image_path))
    lab = read_yolo_labels(label_path_for_image(image_path))
    return image.shape, xywhn_to_xyxy_px(lab.xywhn, (image.shape[1], image.shape[0]))


def _src(tmp_path):
    src = tmp_path / "src"
    (src / "frames").mkdir(parents=True)
    cv2.imwrite(str(src / "frames" / "f1.png"), _frame())
    writer = cv2.VideoWriter(str(src / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (400, 300))
    for k in range(3):
        frame = _frame()
        if k == 1:
            frame = np.ascontiguousarray(frame[:, ::-1])  # frame 1 is mirrored: the plants sit elsewhere
        writer.write(frame)
    writer.release()
    return src


def test_build_cuts_halves_and_splits(tmp_path):
    src = _src(tmp_path)
    labels = tmp_path / "labels"
    _write(labels / "frames" / "f1.txt", "v_cut 100\n40 100 130 210\n230 140 340 290\n")
    _write(labels / "clip.avi@1.txt", "split test\nv_cut 100\n60 140 170 290\n")
    report = build_eye_labelled(src, labels, tmp_path / "out", progress=False)
    assert report.frames["train"] == 1 and report.images["train"] == 3
    assert report.frames["test"] == 1 and report.images["test"] == 1 and report.plants_drawn == 3
    spec = load_dataset_yaml(report.yaml_path)
    assert spec.image_kind == "frames"
    train = {p.stem: p for p in spec.images("train")}
    assert set(train) == {"frames_f1_full", "frames_f1_left", "frames_f1_right"}
    shape, full = _boxes_px(train["frames_f1_full"])
    assert shape[:2] == (200, 400)  # cut at row 100
    expected = np.array([[50, 20, 110, 100], [240, 50, 330, 180]], float)  # crop pixels, snapped (pad 4)
    np.testing.assert_allclose(full, expected + [-4, -4, 4, 4], atol=1.5)
    _, right = _boxes_px(train["frames_f1_right"])  # the half starts at x = 200
    np.testing.assert_allclose(right, expected[1:] + [-4 - 200, -4, 4 - 200, 4], atol=1.5)
    (test_image,) = spec.images("test")
    _, mirrored = _boxes_px(test_image)  # the mirrored video frame: plant 2 at x 70..160
    np.testing.assert_allclose(mirrored, [[70 - 4, 50 - 4, 160 + 4, 180 + 4]], atol=1.5)


def test_build_refuses_a_missing_frame_and_an_existing_output(tmp_path):
    src = _src(tmp_path)
    labels = tmp_path / "labels"
    _write(labels / "frames" / "nope.txt", "10 10 50 50\n")
    with pytest.raises(InputError, match="no image"):
        build_eye_labelled(src, labels, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    (labels / "frames" / "nope.txt").unlink()
    _write(labels / "frames" / "f1.txt", "10 10 50 50\n")
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("mine")
    with pytest.raises(InputError):
        build_eye_labelled(src, labels, keep, progress=False)
    assert (keep / "notes.txt").read_text() == "mine"


def test_cli_build_eye_and_a_bad_line(tmp_path):
    src = _src(tmp_path)
    labels = tmp_path / "labels"
    _write(labels / "frames" / "f1.txt", "v_cut 100\n40 100 130 210\n")
    runner = CliRunner()
    ok = runner.invoke(cli, ["dataset", "build-eye", "--src", str(src), "--labels", str(labels), "--out",
                             str(tmp_path / "out"), "--no-progress"])
    assert ok.exit_code == 0, ok.output
    assert "1 plants drawn by eye; train: 1 frames, 3 images" in ok.output
    _write(labels / "frames" / "f1.txt", "v_cut 100\n40 100 130\n")
    bad = runner.invoke(cli, ["dataset", "build-eye", "--src", str(src), "--labels", str(labels), "--out",
                              str(tmp_path / "out2"), "--no-progress"])
    assert bad.exit_code == 2 and "Traceback" not in bad.output
    assert "f1.txt:2: expected four finite numbers" in bad.output


def test_shipped_eye_labels_parse():
    folder = PACKAGE_DATA / "datasets" / "maize_video_eye"
    parsed = {p.relative_to(folder).as_posix(): read_eye_labels(p) for p in folder.rglob("*.txt")}
    assert sum(len(p.xyxy_px) for p in parsed.values()) >= 100
    tests = {name for name, p in parsed.items() if p.split == "test"}
    assert tests == {"frames/1139.txt", "field_rows_856x480_60fps.mp4@0.txt"}


def test_cli_build_eye_finds_the_shared_frames_from_any_folder(tmp_path, monkeypatch):
    from cropline.resources import CHECKOUT

    if not (CHECKOUT.parent / "shared" / "data" / "maize_video" / "frames").is_dir():
        pytest.skip("needs ../shared/data/maize_video beside the checkout")
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(cli, ["dataset", "build-eye", "--out", "eye", "--no-progress"])
    assert r.exit_code == 0, r.output
    spec = load_dataset_yaml(tmp_path / "eye" / "dataset.yaml")
    assert len(spec.images("test")) == 2 and len(spec.images("train")) == 9


@pytest.mark.parametrize("where", ["src", "labels", "inside src"])
def test_build_never_writes_over_or_into_its_inputs(tmp_path, where):
    src = _src(tmp_path)
    labels = tmp_path / "labels"
    _write(labels / "frames" / "f1.txt", "10 10 50 50\n")
    out = {"src": src, "labels": labels, "inside src": src / "out"}[where]
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    with pytest.raises(InputError, match="input"):
        build_eye_labelled(src, labels, out, force=True, progress=False)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
