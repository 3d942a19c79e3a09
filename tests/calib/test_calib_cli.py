"""``cropline calibrate`` through click's CliRunner: good runs write loadable files; bad input is one clear line."""

from __future__ import annotations

import cv2
import numpy as np
from click.testing import CliRunner
from conftest import need_real_data

from cropline.calib.board import Board
from cropline.calib.mount import GroundBoardPlacement
from cropline.calib.synthetic import render_ground_board
from cropline.cli import cli
from cropline.geometry import CameraIntrinsics, CameraModel, CameraMount, load_camera_file
from cropline.geometry.camfile import CameraFile, save_camera_file


def _run(*args):
    return CliRunner().invoke(cli, ["calibrate", *map(str, args)])


def test_intrinsics_writes_camera_files_and_report(tmp_path, board_folder):
    out = tmp_path / "calib"
    res = _run("intrinsics", board_folder, "--board", "9x6", "--square", "25mm", "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    # 8 views: usable, but fewer than the 10 the verdict asks for
    assert "verdict ACCEPTABLE" in res.output and "Take at least 10" in res.output and "fx " in res.output
    cam = load_camera_file(out / "camera.yaml")
    assert abs(cam.intrinsics.fx - 536.0) < 2 and cam.mount is None
    assert cam.metadata["verdict"].startswith("ACCEPTABLE")
    ros = load_camera_file(out / "camera_info.yaml")
    np.testing.assert_allclose(ros.intrinsics.camera_matrix, cam.intrinsics.camera_matrix)
    assert (out / "report.png").stat().st_size > 10_000
    assert (out / "views.csv").read_text().count("used") == 8
    again = _run("intrinsics", board_folder, "--board", "9x6", "--out", out, "--quiet")
    assert again.exit_code == 2 and "--force" in again.output


def test_folder_without_boards(tmp_path):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for i in range(3):
        cv2.imwrite(str(imgs / f"blank{i}.png"), np.full((120, 160), 128, np.uint8))
    res = _run("intrinsics", imgs, "--board", "9x6", "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 2
    assert "no 9x6 board found in any of the 3 images" in res.output and "blank0.png" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_wrong_board_size_suggests_the_right_one(tmp_path, rendered_views):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for i, view in enumerate(rendered_views[:3]):
        cv2.imwrite(str(imgs / f"v{i}.png"), view.image)
    res = _run("intrinsics", imgs, "--board", "7x5", "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 2
    assert "no 7x5 board found" in res.output and "try --board 9x6" in res.output
    assert not (tmp_path / "o").exists()


def test_fewer_than_three_usable_views_names_them(tmp_path, rendered_views):
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for i, view in enumerate(rendered_views[:2]):
        cv2.imwrite(str(imgs / f"good{i}.png"), view.image)
    cv2.imwrite(str(imgs / "empty.png"), np.full((480, 640), 90, np.uint8))
    res = _run("intrinsics", imgs, "--board", "9x6", "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 2
    assert "only 2 usable view(s) of 3" in res.output and "empty.png (no 9x6 board found)" in res.output
    assert not (tmp_path / "o").exists()


def test_mixed_image_sizes_name_both_files(tmp_path, rendered_views):
    cv2.imwrite(str(tmp_path / "a.png"), rendered_views[0].image)
    cv2.imwrite(str(tmp_path / "b.png"), cv2.resize(rendered_views[1].image, (320, 240)))
    res = _run("intrinsics", tmp_path / "a.png", tmp_path / "b.png", "--board", "9x6", "--out", tmp_path / "o",
               "--quiet")
    assert res.exit_code == 2
    assert "b.png" in res.output and "a.png is 640x480" in res.output and "320x240" in res.output
    assert "Traceback" not in res.output and not (tmp_path / "o").exists()


def test_bad_board_text_is_one_line(tmp_path, board_folder):
    res = _run("intrinsics", board_folder, "--board", "nine", "--out", tmp_path / "o")
    assert res.exit_code == 2 and "COLSxROWS" in res.output and "Traceback" not in res.output


def test_intrinsics_from_a_video(tmp_path, rendered_views):
    path = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for view in rendered_views:
        for _ in range(3):  # each pose held for 3 frames: the duplicates must go
            writer.write(cv2.cvtColor(view.image, cv2.COLOR_GRAY2BGR))
    writer.release()
    res = _run("intrinsics", path, "--every", "1", "--board", "9x6", "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 0, res.output
    assert f"views: {len(rendered_views)} used of {3 * len(rendered_views)}" in res.output
    assert "duplicate of" in res.output


def test_mount_measured_and_from_ground_board(tmp_path):
    intr = CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480)
    calib = tmp_path / "cam.yaml"
    save_camera_file(CameraFile(intr, camera_name="d435"), calib)
    res = _run("mount", "--calib", calib, "--height-mm", 2500, "--pitch-deg", 30)
    assert res.exit_code == 2 and "--out" in res.output  # the input is never updated in place
    res = _run("mount", "--calib", calib, "--height-mm", 2500, "--pitch-deg", 30, "--out", calib, "--force")
    assert res.exit_code == 2 and "is the input" in res.output
    res = _run("mount", "--calib", calib, "--height-mm", 2500, "--pitch-deg", 30, "--out", tmp_path / "m.txt")
    assert res.exit_code == 2 and ".yaml" in res.output and not (tmp_path / "m.yaml").exists()
    res = _run("mount", "--calib", calib, "--height-mm", 2500, "--pitch-deg", 30, "--out", tmp_path / "m.yaml")
    assert res.exit_code == 0, res.output
    assert "mm/px across" in res.output and "near" in res.output and "far" in res.output
    assert load_camera_file(tmp_path / "m.yaml").mount == CameraMount(2500, 30)

    truth = CameraMount(2450, 31.0, 0.5, 1.0, -20, -100)
    board = Board(9, 6, 200)
    view = render_ground_board(board, CameraModel(intr, truth), GroundBoardPlacement.from_centre(board, (0, 2800)),
                               blur_sigma_px=0.7, noise_sigma=1.0, supersample=3, rng=np.random.default_rng(0))
    cv2.imwrite(str(tmp_path / "ground.png"), view.image)
    res = _run("mount", "--calib", calib, "--ground-image", tmp_path / "ground.png", "--board", "9x6", "--square",
               "200mm", "--board-centre-mm", "0,2800", "--out", tmp_path / "g.yaml")
    assert res.exit_code == 0, res.output
    solved = load_camera_file(tmp_path / "g.yaml").mount
    assert abs(solved.pitch_deg - 31.0) < 0.2 and abs(solved.height_mm - 2450) < 10
    assert "±" in res.output
    res = _run("mount", "--calib", calib, "--ground-image", tmp_path / "ground.png", "--board", "9x6", "--square",
               "200mm", "--out", tmp_path / "h.yaml")
    assert res.exit_code == 2 and "--board-centre-mm" in res.output


def test_stereo_on_opencv_sample(tmp_path):
    data = need_real_data()
    out = tmp_path / "stereo"
    res = _run("stereo", data / "left*.jpg", data / "right*.jpg", "--board", "9x6", "--out", out, "--quiet")
    assert res.exit_code == 0, res.output
    assert "baseline 3.3" in res.output and "squares" in res.output
    for name in ("stereo.yaml", "left.yaml", "right.yaml", "rectify_maps.npz", "rectified.png", "pairs.csv"):
        assert (out / name).is_file(), name
    assert load_camera_file(out / "left.yaml").intrinsics.width_px == 640
    fs = cv2.FileStorage(str(out / "stereo.yaml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("P2").mat().shape == (3, 4)
    fs.release()


def test_board_size_one_too_small_is_caught(tmp_path, rendered_views):
    """OpenCV's classic detector matches an 8x6 patch of a 9x6 board; that must not be calibrated."""
    imgs = tmp_path / "imgs"
    imgs.mkdir()
    for i, view in enumerate(rendered_views[:3]):
        cv2.imwrite(str(imgs / f"v{i}.png"), view.image)
    res = _run("intrinsics", imgs, "--board", "8x6", "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 2
    assert "9x6" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_real_board_one_too_small_names_the_file(tmp_path):
    data = need_real_data()
    res = _run("intrinsics", data / "left01.jpg", data / "left02.jpg", data / "left03.jpg", "--board", "8x6",
               "--out", tmp_path / "o", "--quiet")
    assert res.exit_code == 2
    assert "left02.jpg" in res.output and "holds a 9x6 board" in res.output
