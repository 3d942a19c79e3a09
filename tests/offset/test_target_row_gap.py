"""A target row without plants in view (an emergence gap, plants the detector missed): the joint fit's rows either
side place it (cropline.offset.measure.gap_centre), never a neighbour taken for it, never outwards past an edge."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.offset.measure import fit_confidence, gap_centre, measure_offset
from cropline.rows.fit import RowFitConfig, fit_rows

SPACING = 600.0
IMPLEMENT = (0.0, -1500.0)  # 1.5 m behind the tractor's reference point, as a weeder's hitch


def _rows(x0: float, heading_deg: float, rows: tuple[int, ...], *, noise: float = 12.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    slope = -math.tan(math.radians(heading_deg))
    pts = []
    for k in rows:
        y = np.arange(1800.0, 9000.0, 250.0) + rng.normal(0, 20, 29)
        pts.append(np.column_stack((x0 + k * SPACING + slope * y + rng.normal(0, noise, len(y)), y)))
    return np.vstack(pts)


@pytest.mark.parametrize(("x0", "heading"), [(0.0, 0.0), (37.0, 1.0), (-140.0, -2.5), (220.0, 4.0)])
def test_the_rows_either_side_place_the_target_row(x0: float, heading: float) -> None:
    xy = _rows(x0, heading, (-2, -1, 1, 2), seed=int(abs(x0)))
    cfg = RowFitConfig(row_spacing_mm=SPACING)
    fit = fit_rows(xy, method="joint", config=cfg, reference_xy_mm=(x0 * 0.5, 0.0))
    assert fit.centre is None  # no plants on it: it is not among the fitted rows
    m = measure_offset(fit, IMPLEMENT, cfg, xy, None)
    assert m is not None and m.n_points == 0
    truth = IMPLEMENT[0] - (x0 - math.tan(math.radians(heading)) * IMPLEMENT[1])
    assert m.offset_mm == pytest.approx(truth, abs=6.0)
    assert m.heading_deg == pytest.approx(heading, abs=0.15)
    # its own error is the pattern's, finite; it keeps at most half the confidence (a row with its plants: ~1)
    assert math.isfinite(m.offset_std_mm) and 0 < m.offset_std_mm < 20
    full = _rows(x0, heading, (-2, -1, 0, 1, 2), seed=int(abs(x0)))
    with_plants = measure_offset(fit_rows(full, method="joint", config=cfg), IMPLEMENT, cfg, full, None)
    assert with_plants.confidence > 0.9 and 0.2 <= m.confidence <= 0.5


def test_never_outwards_past_the_last_row() -> None:
    """Rows only on one side: the target may be past the field's edge; no offset (the filter coasts)."""
    xy = _rows(0.0, 0.0, (-3, -2, -1))
    cfg = RowFitConfig(row_spacing_mm=SPACING)
    fit = fit_rows(xy, method="joint", config=cfg)
    assert fit.centre is None and gap_centre(fit) is None
    assert measure_offset(fit, IMPLEMENT, cfg, xy, None) is None
    assert fit_confidence(fit, cfg) == 0.0


@pytest.mark.parametrize("method", ["lstsq", "ransac", "hough"])
def test_only_the_joint_fit_places_it(method: str) -> None:
    """The other methods fit each row alone (no shared spacing and slope): nothing to place a missing row by."""
    xy = _rows(20.0, 0.5, (-2, -1, 1, 2))
    cfg = RowFitConfig(row_spacing_mm=SPACING)
    fit = fit_rows(xy, method=method, config=cfg)
    assert fit.centre is None and gap_centre(fit) is None
    assert measure_offset(fit, IMPLEMENT, cfg, xy, None) is None


def test_a_rendered_drive_over_a_gap_follows_the_target_row_not_its_neighbour(tmp_path) -> None:
    """The centre row has no plants from 0 to 9 m ahead (the far plants beyond are few and small). Before, the
    neighbour became the target and the drive was tracked, confidently, 600 mm off: filtered RMSE 599 mm on every
    frame (the hand-off would have put the implement on the next row). Now 7 mm."""
    import cv2
    from click.testing import CliRunner

    from cropline.cli import cli
    from cropline.detect.classical import ClassicalDetector
    from cropline.eval.offset_eval import read_ground_truth_csv
    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import OffsetPipeline, PipelineConfig
    drive = tmp_path / "drive"
    res = CliRunner().invoke(cli, ["synth", "video", "--out", str(drive), "--speed-kmh", "5", "--duration-s", "1",
                                   "--gap", "0:0:9", "--no-progress"])
    assert res.exit_code == 0, res.output
    plants = np.genfromtxt(drive / "plants.csv", delimiter=",", names=True, dtype=None, encoding="utf-8")
    row0 = (plants["kind"] == "maize") & (np.abs(plants["x_field_mm"]) < 300.0)
    in_gap = row0 & (plants["y_field_mm"] >= 0.0) & (plants["y_field_mm"] <= 9000.0)
    assert in_gap.sum() >= 25 and np.all(plants["missing"][in_gap] == 1)  # the gap: every seed of it
    assert np.mean(plants["missing"][row0 & ~in_gap]) < 0.3  # and only there
    truth = read_ground_truth_csv(drive / "ground_truth.csv")["offset_mm"]
    pipe = OffsetPipeline(ClassicalDetector(), load_camera_file(drive / "camera.yaml").model(), PipelineConfig())
    cap = cv2.VideoCapture(str(drive / "drive.mp4"))
    errors, raw = [], []
    k = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        r = pipe.process(frame, k / 30.0, k)
        assert r.output.state == "tracking", k
        errors.append(r.output.offset_mm - truth[k])
        if r.measurement is not None:
            raw.append(r.measurement.offset_mm - truth[k])
        k += 1
    assert k == 30
    assert math.sqrt(np.mean(np.square(errors))) < 20.0
    assert np.max(np.abs(raw)) < 100.0  # never a row off
