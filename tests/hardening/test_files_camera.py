"""Hostile camera files: every one is one ConfigError naming the file and the field, never a traceback."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import ConfigError
from cropline.geometry import load_camera_file

# What OpenCV's calibration tutorial (samples/cpp/tutorial_code/calib3d/camera_calibration) writes as
# out_camera_data.yml, shortened to three views.
OPENCV_TUTORIAL = """%YAML:1.0
---
calibration_time: "Wed 08 Dec 2021 05:13:09 PM CET"
nr_of_frames: 3
image_width: 640
image_height: 480
board_width: 9
board_height: 6
square_size: 50.
fix_aspect_ratio: 1.
# flags:  +fix_aspectRatio +fix_principal_point +zero_tangent_dist
flags: 14
fisheye_model: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 6.5746697944293521e+02, 0., 3.1950000000000000e+02, 0.,
       6.5746697944293521e+02, 2.3950000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -4.1802327176423804e-01, 5.0715244063187526e-01, 0., 0.,
       -5.7843597214487474e-01 ]
avg_reprojection_error: 3.9257862542502583e-01
per_view_reprojection_errors: !!opencv-matrix
   rows: 3
   cols: 1
   dt: f
   data: [ 3.81742805e-01, 4.07547742e-01, 3.82945567e-01 ]
# a set of 6-tuples (rotation vector + translation vector) for each view
extrinsic_parameters: !!opencv-matrix
   rows: 3
   cols: 6
   dt: d
   data: [ -2.8e-01, 1.0e-01, -4.6e-02, -1.4e+02, -9.9e+01, 4.2e+02,
       -1.3e-01, -3.6e-01, 1.1e-02, -8.3e+01, -1.1e+02, 4.9e+02,
       3.2e-01, 3.3e-02, 6.0e-03, -1.5e+02, -7.0e+01, 5.1e+02 ]
grid_points: [ 0., 0., 0., 50., 0., 0., 100., 0., 0. ]
"""

OPENCV = """%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 421.5, 0., 332.4, 0., 411.4, 249.8, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ DIST ]
mount_height_mm: HEIGHT
mount_pitch_deg: PITCH
mount_roll_deg: ROLL
mount_yaw_deg: YAW
"""

ROS = """image_width: 640
image_height: 480
camera_name: ros_cam
camera_matrix:
  rows: 3
  cols: 3
  data: KDATA
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0.0, 0.0, 0.0]
cropline_mount: {height_mm: 2500, pitch_deg: 30}
"""


def _opencv(dist="0., 0., 0., 0., 0.", height="2500.", pitch="30.", roll="0.", yaw="0."):
    return (OPENCV.replace("DIST", dist).replace("HEIGHT", height).replace("PITCH", pitch).replace("ROLL", roll)
            .replace("YAW", yaw))


def _ros(kdata="[421.5, 0, 332.4, 0, 411.4, 249.8, 0, 0, 1]"):
    return ROS.replace("KDATA", kdata)


OPENCV_MATRIX_AS_STRING = _opencv().replace(
    "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 421.5, 0., 332.4, 0., 411.4, 249.8, "
    "0., 0., 1. ]", 'camera_matrix: "421.5 0 332.4 0 411.4 249.8 0 0 1"')
OPENCV_NESTED_WRONG = _opencv().replace(
    "camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 421.5, 0., 332.4, 0., 411.4, 249.8, "
    "0., 0., 1. ]", "camera_matrix: [[421.5, 0., 332.4], [0., 411.4], [249.8, 0., 0., 1.]]")
OPENCV_BAD_ROWS = _opencv().replace("rows: 3\n   cols: 3", "rows: 2\n   cols: 3", 1)
assert OPENCV_MATRIX_AS_STRING != _opencv() and OPENCV_NESTED_WRONG != _opencv()

CASES = {
    # name: (file content, expected fragment after the file name)
    "k_string_ros": (_ros('"421.5 0 332.4 0 411.4 249.8 0 0 1"'), "camera_matrix: expected a matrix of numbers, found a string"),
    "k_ragged_ros": (_ros("[[421.5, 0, 332.4], [0, 411.4], [249.8, 0, 0, 1]]"), "camera_matrix: matrix rows have different lengths"),
    "k_dict_ros": (_ros("{fx: 421.5}"), "camera_matrix: expected a matrix of numbers, found a mapping"),
    "k_element_string_ros": (_ros("[421.5, 0, 332.4, 0, 411.4, 249.8, 0, 0, one]"), "camera_matrix: expected a matrix of numbers, found a string 'one'"),
    "k_nan_ros": (_ros("[421.5, 0, 332.4, 0, .nan, 249.8, 0, 0, 1]"), "camera_matrix: contains a non-finite value"),
    "k_transposed_ros": (_ros("[421.5, 0, 0, 0, 411.4, 0, 332.4, 249.8, 1]"), "camera_matrix: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"),
    "k_string_opencv": (OPENCV_MATRIX_AS_STRING, "camera_matrix: expected a matrix of numbers, found a string"),
    "k_nested_wrong_opencv": (OPENCV_NESTED_WRONG, "camera_matrix: matrix rows have different lengths"),
    "k_bad_rows_opencv": (OPENCV_BAD_ROWS, "camera_matrix: could not be read as a matrix"),
    "dist_length": (_opencv(dist="0., 0., 0.").replace("cols: 5", "cols: 3"), "distortion_coefficients: expected 0, 4, 5, 8, 12 or 14 coefficients"),
    "dist_k1_1000": (_opencv(dist="1000., 0., 0., 0., 0."), "distortion_coefficients: distortion magnifies the image corners"),
    "dist_k1_minus_5": (_opencv(dist="-5., 0., 0., 0., 0."), "distortion_coefficients: radial distortion is not monotonic over the image"),
    "dist_inf": (_opencv(dist=".inf, 0., 0., 0., 0."), "distortion_coefficients: contains a non-finite value"),
    "roll_180": (_opencv(roll="180."), "mount_roll_deg: 180 is outside [-45, 45]"),
    "yaw_90": (_opencv(yaw="90."), "mount_yaw_deg: 90 is outside [-45, 45]"),
    "pitch_120": (_opencv(pitch="120."), "mount_pitch_deg: 120 is outside (0, 90]"),
    "pitch_nan": (_opencv(pitch=".nan"), "mount_pitch_deg: expected a finite number"),
    "height_30m": (_opencv(height="30000."), "mount_height_mm: 30000 is outside (0, 20000)"),
    "height_string": (_opencv(height="tall"), "mount_height_mm: expected a number, got 'tall'"),
    "width_nan": (_opencv().replace("image_width: 640", "image_width: .nan"), "image_width: expected a finite number"),
    "fisheye": (OPENCV_TUTORIAL.replace("fisheye_model: 0", "fisheye_model: 1"), "fisheye_model: is a fisheye calibration"),
    "reprojection_nan": (OPENCV_TUTORIAL.replace("avg_reprojection_error: 3.9257862542502583e-01", "avg_reprojection_error: .nan"),
                         "avg_reprojection_error: expected a finite number"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_camera_file(tmp_path: Path, case: str) -> None:
    content, expected = CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(content)
    with pytest.raises(ConfigError) as info:
        load_camera_file(path)
    assert f"{path}: {expected}" in str(info.value)


@pytest.mark.parametrize("case", ["k_ragged_ros", "dist_k1_minus_5", "roll_180", "k_string_opencv"])
def test_hostile_camera_file_cli_exit_2(tmp_path: Path, case: str) -> None:
    content, expected = CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(content)
    result = CliRunner().invoke(cli, ["geometry", "footprint", "--calib", str(path)])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)
    assert "Traceback" not in result.output and f"{path}: {expected}" in result.output


def test_binary_camera_file(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(ConfigError, match=r"cam\.yaml: not a text file"):
        load_camera_file(path)


def test_opencv_tutorial_output_loads(tmp_path: Path) -> None:
    path = tmp_path / "out_camera_data.yml"
    path.write_text(OPENCV_TUTORIAL)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every key the tutorial writes is known: no warning
        cam = load_camera_file(path, strict=True)
    assert cam.intrinsics.fx == pytest.approx(657.46697944293521)
    assert np.allclose(cam.intrinsics.dist_coeffs, [-0.41802327176423804, 0.50715244063187526, 0, 0,
                                                    -0.57843597214487474])
    assert cam.mount is None
    assert cam.metadata["nr_of_frames"] == 3 and cam.metadata["fisheye_model"] == 0
    assert cam.metadata["calibration_time"].startswith("Wed 08 Dec 2021")
    assert cam.metadata["extrinsic_parameters"].shape == (3, 6)


def test_unknown_key_warns_unless_strict(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(OPENCV_TUTORIAL + "lens_serial: 12345\n")
    with pytest.warns(UserWarning, match=r"cam\.yaml: lens_serial: unknown key"):
        load_camera_file(path)
    with pytest.raises(ConfigError, match=r"cam\.yaml: lens_serial: unknown key"):
        load_camera_file(path, strict=True)
    ros = tmp_path / "ros.yaml"
    ros.write_text(_ros() + "header: {frame_id: cam}\n")
    with pytest.warns(UserWarning, match=r"ros\.yaml: header: unknown key"):
        assert load_camera_file(ros).camera_name == "ros_cam"


def test_plausible_wide_angle_distortion_loads(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(_opencv(dist="-0.29, 0.107, 0.001, -0.0003, 0."))
    assert load_camera_file(path).intrinsics.dist_coeffs[0] == pytest.approx(-0.29)
