"""CRDA against known answers: hand-computed cases, a line-by-line transcription of CRDA.m, and the real CRBD."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cropline.errors import InputError
from cropline.eval.crda import CropRowGroundTruth, crda, read_crp, read_tmg, write_tmg

CRBD = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "crbd"
needs_crbd = pytest.mark.skipif(not (CRBD / "gt").is_dir(), reason=f"real CRBD data not found at {CRBD}")


def truth(first_row: int = 40, c: float = -7.0, d0: float = 30.0, slope: float = 0.3) -> CropRowGroundTruth:
    v = np.arange(first_row, 240) + 0.5
    return CropRowGroundTruth(np.full(len(v), c) + 0.02 * v, d0 + slope * (v - first_row))


def exact_rows(gt: CropRowGroundTruth, ks=(-1, 0, 1)) -> np.ndarray:
    u = np.full((240, len(ks)), np.nan)
    u[gt.first_row_v:] = gt.row_u_px(np.array(ks))
    return u


def crda_matlab(U: np.ndarray, gt_crp: np.ndarray, m: int = 3, sigma: float = 0.1, adjacent: int = 9) -> float:
    """CRDA.m transcribed statement by statement (1-based loops kept), the reference for our vectorised one."""
    CRDA_value = 0.0
    imgHeight, imgWidth = 240, 320
    halfWidth = imgWidth / 2
    iShiftStart, iShiftEnd = -(adjacent // m), adjacent // m
    iRowStart, iRowEnd = -(m - 1) // 2, (m - 1) // 2
    v0 = imgHeight - gt_crp.shape[0]
    cGT, dGT = gt_crp[:, 0], gt_crp[:, 1]
    for iShift in range(iShiftStart, iShiftEnd + 1):
        CRDA_temp = 0.0
        for v in range(1, imgHeight - v0 + 1):
            for iRow in range(iRowStart, iRowEnd + 1):
                uGT = cGT[v - 1] + (iShift + iRow) * dGT[v - 1] + halfWidth
                u = U[v + v0 - 1, iRow - iRowStart]
                distance = 1 - ((uGT - u) / (sigma * dGT[v - 1])) * ((uGT - u) / (sigma * dGT[v - 1]))
                if distance < 0:
                    distance = 0
                CRDA_temp = CRDA_temp + distance
        CRDA_temp = CRDA_temp / (m * (imgHeight - v0))
        if CRDA_temp > CRDA_value:  # NaN > x is False in MATLAB and Python alike
            CRDA_value = CRDA_temp
    return CRDA_value


def test_ground_truth_scored_against_itself_is_one():
    gt = truth()
    result = crda(exact_rows(gt), gt)
    assert result.value == pytest.approx(1.0, abs=1e-12)
    assert result.best_shift == 0


def test_point_score_is_one_minus_squared_error_in_tenths_of_spacing():
    gt = truth()
    d = np.full((240, 1), np.nan)
    d[gt.first_row_v:, 0] = gt.spacing_px
    # half the tolerance off everywhere: 1 - 0.5² = 0.75; the full tolerance off: 0
    assert crda(exact_rows(gt) + 0.05 * d, gt).value == pytest.approx(0.75, abs=1e-12)
    assert crda(exact_rows(gt) - 0.1 * d, gt).value == pytest.approx(0.0, abs=1e-12)


def test_placement_searches_nine_ground_truth_rows():
    gt = truth()
    # rows 1, 2, 3 are the placement with shift 2; rows 3, 4, 5 lie beyond the nine rows -4 … 4
    shifted = crda(exact_rows(gt, (1, 2, 3)), gt)
    assert shifted.value == pytest.approx(1.0, abs=1e-12) and shifted.best_shift == 2
    assert list(shifted.shifts) == [-3, -2, -1, 0, 1, 2, 3]
    assert crda(exact_rows(gt, (3, 4, 5)), gt).value == pytest.approx(0.0, abs=1e-12)
    # one good row of three scores a third
    assert crda(exact_rows(gt, (0, 5, 6)), gt).value == pytest.approx(1 / 3, abs=1e-12)


def test_only_the_ground_truth_range_counts():
    gt = truth(first_row=100)
    u = exact_rows(gt)
    u[:100] = -999.0  # garbage above the first ground-truth row is ignored
    assert crda(u, gt).value == pytest.approx(1.0, abs=1e-12)


def test_missing_points_score_zero_or_poison_the_image_like_matlab():
    gt = truth(first_row=40)
    u = exact_rows(gt)
    u[100:150, 1] = np.nan  # 50 of the 200 rows lose their middle point
    assert crda(u, gt).value == pytest.approx(1 - 50 / (3 * 200), abs=1e-12)
    assert crda(u, gt, missing="matlab").value == 0.0
    assert crda_matlab(u, np.column_stack((gt.center_offset_px, gt.spacing_px))) == 0.0


def test_matches_a_literal_transcription_of_crda_m_on_random_inputs():
    rng = np.random.default_rng(3)
    for trial in range(4):
        gt = truth(first_row=int(rng.integers(0, 120)), c=float(rng.normal(0, 20)), d0=float(rng.uniform(15, 60)))
        shift = int(rng.integers(-2, 3))
        u = exact_rows(gt, (shift - 1, shift, shift + 1)) + rng.normal(0, 3.0, (240, 3))
        u[:gt.first_row_v] = 0.0
        ours = crda(u, gt).value
        ref = crda_matlab(u, np.column_stack((gt.center_offset_px, gt.spacing_px)))
        assert ours == pytest.approx(ref, abs=1e-12), trial
        assert 0.0 < ours < 1.0


def test_bad_arguments_are_rejected():
    gt = truth()
    with pytest.raises(ValueError, match="expected \\(240, m\\)"):
        crda(np.zeros((200, 3)), gt)
    with pytest.raises(ValueError, match="odd"):
        crda(np.zeros((240, 2)), gt)


def test_crp_and_tmg_readers_round_trip_and_name_bad_lines(tmp_path):
    gt = truth(first_row=200)
    crp = tmp_path / "x.crp"
    crp.write_text("".join(f"{c:.6f}\t{d:.6f}\n" for c, d in zip(gt.center_offset_px, gt.spacing_px, strict=True)))
    back = read_crp(crp)
    assert back.first_row_v == 200
    np.testing.assert_allclose(back.spacing_px, gt.spacing_px, atol=1e-6)
    u = exact_rows(gt)
    write_tmg(tmp_path / "x.tmg", u)
    np.testing.assert_allclose(read_tmg(tmp_path / "x.tmg"), u, atol=1e-6, equal_nan=True)

    bad = tmp_path / "bad.crp"
    bad.write_text("1.0 20.0\n2.0 abc\n")
    with pytest.raises(InputError, match=r"bad\.crp:2: not a line of numbers"):
        read_crp(bad)
    bad.write_text("1.0 20.0\n2.0 0.0\n")
    with pytest.raises(InputError, match=r"bad\.crp:2: spacing d must be a positive"):
        read_crp(bad)
    bad.write_text("1.0 20.0 3.0\n")
    with pytest.raises(InputError, match="3 numbers; expected 2"):
        read_crp(bad)
    short = tmp_path / "short.tmg"
    short.write_text("1 2 3\n")
    with pytest.raises(InputError, match="1 lines; expected one per image row"):
        read_tmg(short)
    with pytest.raises(InputError, match="file not found"):
        read_crp(tmp_path / "missing.crp")


@needs_crbd
def test_real_crbd_ground_truth_scores_one_and_tmgem_matches_the_published_level():
    """Anchor: the data README says TMGEM scores about 0.74 over the dataset, the issue ≈ 0.76 on this half."""
    kinds = dict(line.split() for line in (CRBD / "classification.txt").read_text().splitlines() if line.strip())
    values, straight = [], []
    for name, kind in kinds.items():
        stem = Path(name).stem
        gt = read_crp(CRBD / "gt" / f"{stem}.crp")
        assert crda(exact_rows(gt), gt).value == pytest.approx(1.0, abs=1e-12)
        tm = read_tmg(CRBD / "tmgem" / f"{stem}.tmg")
        value = crda(tm, gt).value
        if stem.endswith("1"):  # the slow literal transcription on a tenth of them
            ref = crda_matlab(tm, np.column_stack((gt.center_offset_px, gt.spacing_px)))
            assert value == pytest.approx(ref, abs=1e-12)
        values.append(value)
        if kind == "straight":
            straight.append(value)
    assert len(values) == 141 and len(straight) == 24
    assert 0.74 <= float(np.mean(values)) <= 0.77  # measured 0.7559
    assert 0.74 <= float(np.mean(straight)) <= 0.77  # measured 0.7573
    assert not any(math.isnan(v) for v in values)
