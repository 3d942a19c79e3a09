"""Which OpenCV major this run tests, and that the 4.x/5.x API differences cropline relies on are covered.

cropline supports ``opencv-python-headless>=4.8,<6``; CI runs 4.x (constraints.txt), and the 5.x run is
described in docs/opencv5.md. ``record_property`` puts the version in the JUnit XML (``--junitxml``).
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from cropline.geometry.intrinsics import undistort_points_iter

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"


def test_records_the_opencv_major_version(record_property):
    major = int(cv2.__version__.split(".")[0])
    record_property("opencv_version", cv2.__version__)
    record_property("opencv_major", major)
    print(f"OpenCV {cv2.__version__} (major {major})")
    assert major in (4, 5), f"cropline is tested on OpenCV 4.x and 5.x, this is {cv2.__version__}"
    if PYPROJECT.is_file():
        bound = re.search(r'"opencv-python-headless>=4\.8,<(\d+)"', PYPROJECT.read_text())
        assert bound and major < int(bound.group(1))


def test_iterated_undistortion_on_this_opencv():
    k = np.array([[421.5, 0, 332.4], [0, 411.4, 249.8], [0, 0, 1.0]])
    dist = np.array([-0.3, 0.12, 0.001, -0.002, -0.02])
    xy = np.random.default_rng(0).uniform(-0.8, 0.8, (50, 2))
    uv, _ = cv2.projectPoints(np.column_stack((xy, np.ones(50))), np.zeros(3), np.zeros(3), k, dist)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    out = undistort_points_iter(uv.reshape(-1, 1, 2), k, dist, criteria).reshape(-1, 2)
    assert np.abs(out - xy).max() < 1e-10
    # the fixed 5-iteration default is visibly worse here: the criteria really reach OpenCV
    assert np.abs(cv2.undistortPoints(uv, k, dist).reshape(-1, 2) - xy).max() > 1e-6


def test_dnn_functions_cropline_uses_exist():
    for name in ("readNetFromONNX", "NMSBoxesBatched", "blobFromImage", "DNN_BACKEND_OPENCV", "DNN_TARGET_CPU"):
        assert hasattr(cv2.dnn, name), name
