"""Is this calibration good? One verdict line, from documented thresholds, with what to do about each problem.

Levels, worst wins: ``good`` (use it), ``acceptable`` (usable; the advice says how to do better), ``redo``
(do not use it: the CLI then writes the report but no camera file unless told to accept a poor result).

Default thresholds, and why:

* RMS reprojection error < 0.5 px good, > 1 px redo: a sharp, flat printed board measured by ``cornerSubPix``
  gives 0.1–0.4 px; above 1 px something is wrong (a flexed board, blurred views, a wrong distortion model).
* Coverage (share of an ~8×6 grid of image cells holding a corner) ≥ 0.6 good, < 0.3 redo: distortion is only
  observable near the edges and corners; a board kept in the middle fits any ``k1`` there and extrapolates badly.
* At least 10 views good (the paper used 12), fewer is acceptable down to :data:`~cropline.calib.intrinsics.MIN_VIEWS`.
* Focal-length standard deviation ≤ 0.5 % of ``fx`` good, > 2 % redo: a loose focal length means too little tilt.
* Distortion that cannot be inverted over the whole image (:func:`cropline.geometry.camfile.distortion_problem`:
  the radial mapping turns back before the corners) is redo: the camera file would be refused when loaded.

A stereo pair (:func:`judge_stereo`) is ``redo`` when its baseline is degenerate — under 1 % of the board's width,
which is what the same images given for both cameras (baseline 0) or two views of one camera give — or when any
result is not a finite number; its stereo RMS and rectified vertical disparity are graded like the RMS above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cropline.calib.intrinsics import IntrinsicsResult

if TYPE_CHECKING:
    from cropline.calib.stereo import StereoResult

LEVELS = ("good", "acceptable", "redo")


@dataclass(frozen=True)
class VerdictThresholds:
    """The numbers behind the verdict (module doc)."""

    rms_good_px: float = 0.5
    rms_redo_px: float = 1.0
    coverage_good: float = 0.6
    coverage_redo: float = 0.3
    views_good: int = 10
    focal_std_good: float = 0.005
    focal_std_redo: float = 0.02


@dataclass(frozen=True)
class Verdict:
    """``level`` is one of :data:`LEVELS`; ``findings`` say what was measured, ``advice`` what to do."""

    level: str
    findings: tuple[str, ...]
    advice: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return self.level != "redo"

    def line(self) -> str:
        """One line for the terminal and the camera file's ``verdict`` key."""
        text = f"{self.level.upper()}: " + "; ".join(self.findings)
        return text + (f". To improve: {' '.join(self.advice)}" if self.advice else "")


def judge(result: IntrinsicsResult, thresholds: VerdictThresholds = VerdictThresholds()) -> Verdict:
    """Grade an intrinsic calibration against ``thresholds``."""
    t = thresholds
    levels: list[int] = []
    findings: list[str] = []
    advice: list[str] = []

    rms = result.rms_px
    level = 0 if rms < t.rms_good_px else (1 if rms <= t.rms_redo_px else 2)
    levels.append(level)
    findings.append(f"RMS {rms:.3f} px (good < {t.rms_good_px:g}, redo > {t.rms_redo_px:g})")
    if level:
        advice.append("Look at the residual plot: a pattern means a bent board or a too simple distortion model "
                      "(try --dist-model rational); scattered large residuals mean blur or bad light; "
                      "re-shoot with a flat, rigid board.")

    cov = result.coverage.fraction
    level = 0 if cov >= t.coverage_good else (1 if cov >= t.coverage_redo else 2)
    levels.append(level)
    findings.append(f"coverage {cov:.0%} of the image (good ≥ {t.coverage_good:.0%})")
    if level:
        advice.append("Add views with the board near the image edges and corners, where distortion shows.")

    n = len(result.views)
    level = 0 if n >= t.views_good else 1
    levels.append(level)
    findings.append(f"{n} views used of {result.n_candidates}")
    if level:
        advice.append(f"Take at least {t.views_good} sharp views of the whole board.")

    rel = result.std.fx / result.intrinsics.fx
    level = 0 if rel <= t.focal_std_good else (1 if rel <= t.focal_std_redo else 2)
    levels.append(level)
    findings.append(f"fx ± {result.std.fx:.2f} px ({rel:.2%})")
    if level:
        advice.append("Tilt the board more (30-45° in different directions): the focal length is only "
                      "observable from foreshortening.")

    from cropline.geometry.camfile import distortion_problem

    problem = distortion_problem(result.intrinsics)
    if problem is not None:  # the camera file would be refused when loaded
        levels.append(2)
        findings.append(problem.split(";")[0])
        advice.append("Add views with the board in the image corners, or use a simpler distortion model "
                      "(--dist-model k1k2).")
    return Verdict(LEVELS[max(levels)], tuple(findings), tuple(advice))


@dataclass(frozen=True)
class StereoThresholds:
    """The numbers behind the stereo verdict (module doc)."""

    min_baseline_board_widths: float = 0.01
    rms_good_px: float = 0.5
    rms_acceptable_px: float = 1.0
    epipolar_good_px: float = 0.5
    epipolar_acceptable_px: float = 1.0


def judge_stereo(result: StereoResult, thresholds: StereoThresholds = StereoThresholds()) -> Verdict:
    """Grade a stereo calibration: a degenerate baseline or a non-finite result is ``redo``."""
    t = thresholds
    levels: list[int] = []
    findings: list[str] = []
    advice: list[str] = []
    arrays = (result.rotation_right_from_left, result.translation_right_from_left_mm, result.rectification.q,
              result.rectification.p_left, result.rectification.p_right)
    if not all(np.all(np.isfinite(a)) for a in arrays) or not all(
            math.isfinite(v) for v in (result.rms_px, result.epipolar_rms_px)):
        levels.append(2)
        findings.append("the solution has non-finite values")
        advice.append("Check that the two image sets come from two different cameras of one rigid rig.")
    board_width = result.board.square_mm * max(result.board.cols - 1, 1)
    baseline = result.baseline_mm
    if not baseline >= t.min_baseline_board_widths * board_width:
        levels.append(2)
        findings.append(f"baseline {baseline:.3g} (board units) is degenerate: under "
                        f"{t.min_baseline_board_widths:.0%} of the board's width {board_width:g}")
        advice.append("The left and right images are the same or from one camera: give each camera's own images.")
    else:
        levels.append(0)
        findings.append(f"baseline {baseline:.4g} (board units)")
    for label, value, good, ok in (("stereo RMS", result.rms_px, t.rms_good_px, t.rms_acceptable_px),
                                   ("rectified vertical disparity RMS", result.epipolar_rms_px,
                                    t.epipolar_good_px, t.epipolar_acceptable_px)):
        if not math.isfinite(value):
            continue
        level = 0 if value < good else 1
        levels.append(level)
        findings.append(f"{label} {value:.3f} px (good < {good:g})")
        if level and value > ok and "Re-shoot" not in " ".join(advice):
            advice.append("Re-shoot the pairs with both cameras triggered together and the board held still.")
    return Verdict(LEVELS[max(levels)], tuple(findings), tuple(advice))
