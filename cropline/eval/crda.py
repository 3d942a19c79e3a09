"""Crop Row Detection Accuracy (CRDA), the metric of the Crop Row Benchmark Dataset (CRBD).

Our own implementation of ``CRDA.m`` (Vidović & Cupec, 2015) and the definition in ``CRDB.pdf``. A method reports,
for every image row ``v``, the horizontal positions ``u`` of ``m`` adjacent crop rows. The ground truth gives, for
every image row from the first one where crops are visible (``v0``) to the bottom, the central row's position
``c*`` relative to the image centre and the spacing ``d*`` between adjacent rows, so ground-truth row ``k`` lies at
``u* = c* + k·d* + W/2``. Each reported point scores ``max(1 − ((u − u*) / (σ·d*))², 0)``: it counts only within
``σ·d*`` (10 % of the row spacing by default) of the truth. The image's CRDA is the mean over the ``m`` rows and
over the image rows ``v0 … H−1``, maximised over where the ``m`` reported rows sit among the ground-truth rows.

Details checked line by line against ``CRDA.m``:

- the placements are the shifts ``s = −⌊A/m⌋ … ⌊A/m⌋`` (``A = adjacentGTRows``, 9 by default, so ``s = −3 … 3``);
  reported column ``j`` (``j = 0 … m−1``) is scored against ground-truth row ``k = s + j − (m−1)/2``. With the
  defaults that covers the 9 rows ``k = −4 … 4``; note the .m file's count ``2⌊A/m⌋ + 1`` equals the pdf's
  ``A − m + 1`` only for the defaults;
- the mean is over all ``m · (H − v0)`` points of the ground-truth range, one flat average (not a mean of
  per-row means, which is the same thing here because every image row has ``m`` points);
- the ``.crp`` file's line ``i`` (0-based) belongs to image row ``v0 + i`` with ``v0 = H − lines``: the ground
  truth always ends at the image's last row;
- ``u`` is in the CRBD's pixel frame: ``createGTImage.m`` paints ground truth ``u*`` into the 0-based column
  ``⌊u*⌋``, i.e. origin at the left edge of the first pixel and pixel ``i`` covering ``[i, i+1)`` — the same
  frame as :mod:`cropline.detect.base`, so our detectors' ``u`` go in unchanged;
- a missing point (NaN) makes the MATLAB sum NaN and ``NaN > best`` is false, so in ``CRDA.m`` any NaN in the
  ground-truth range scores the whole image 0. ``missing="matlab"`` reproduces that; the default
  ``missing="zero"`` scores just that point 0, which is kinder to a method that abstains on a few rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from cropline.errors import InputError
from cropline.fileio import atomic_open

#: CRBD image size (all its images are resized to this; ``CRDA.m`` hard-codes it).
CRBD_IMAGE_WIDTH_PX = 320
CRBD_IMAGE_HEIGHT_PX = 240
#: CRDA.m defaults: rows evaluated, tolerance as a fraction of the row spacing, ground-truth rows searched.
DEFAULT_ROWS_EVALUATED = 3
DEFAULT_SIGMA = 0.1
DEFAULT_ADJACENT_GT_ROWS = 9


@dataclass(frozen=True)
class CropRowGroundTruth:
    """One CRBD ``.crp`` file: crop-row parameters for the image rows ``first_row_v … image_height_px − 1``.

    Attributes:
        center_offset_px: shape ``(N,)`` float64, ``c*``: the central crop row's ``u`` minus ``image_width_px / 2``
            in each image row, pixels.
        spacing_px: shape ``(N,)`` float64, ``d*``: horizontal distance between adjacent crop rows in each image
            row, pixels (positive).
        image_width_px, image_height_px: the image size the file refers to.
    """

    center_offset_px: np.ndarray
    spacing_px: np.ndarray
    image_width_px: int = CRBD_IMAGE_WIDTH_PX
    image_height_px: int = CRBD_IMAGE_HEIGHT_PX

    def __post_init__(self) -> None:
        c = np.asarray(self.center_offset_px, dtype=np.float64).reshape(-1)
        d = np.asarray(self.spacing_px, dtype=np.float64).reshape(-1)
        if c.shape != d.shape:
            raise ValueError(f"CropRowGroundTruth: center_offset_px shape {c.shape} != spacing_px shape {d.shape}")
        if not 0 < len(c) <= self.image_height_px:
            raise ValueError(f"CropRowGroundTruth: {len(c)} rows; expected 1 … {self.image_height_px}")
        object.__setattr__(self, "center_offset_px", c)
        object.__setattr__(self, "spacing_px", d)

    @property
    def first_row_v(self) -> int:
        """0-based image row of the first ground-truth line (``v0``); the ground truth runs to the last row."""
        return self.image_height_px - len(self.center_offset_px)

    @property
    def rows_v(self) -> np.ndarray:
        """Shape ``(N,)`` int64: the image row of each ground-truth line."""
        return np.arange(self.first_row_v, self.image_height_px, dtype=np.int64)

    def row_u_px(self, k: int | np.ndarray) -> np.ndarray:
        """``u`` of ground-truth crop row ``k`` (0 = central, −1 = left neighbour, …) in each GT image row.

        ``k`` a scalar gives shape ``(N,)``; an array of shape ``(K,)`` gives ``(N, K)``.
        """
        k_arr = np.asarray(k, dtype=np.float64)
        half = self.image_width_px / 2
        if k_arr.ndim == 0:
            return self.center_offset_px + float(k_arr) * self.spacing_px + half
        return self.center_offset_px[:, None] + k_arr[None, :] * self.spacing_px[:, None] + half


@dataclass(frozen=True)
class CrdaResult:
    """CRDA of one image.

    Attributes:
        value: the CRDA, in ``[0, 1]``; 1 is perfect.
        best_shift: the placement ``s`` that gave ``value`` (ground-truth rows ``s − (m−1)/2 … s + (m−1)/2``).
        shift_scores: shape ``(S,)`` float64, the score of every placement ``s = shifts[0] … shifts[-1]``.
        shifts: shape ``(S,)`` int64.
    """

    value: float
    best_shift: int
    shift_scores: np.ndarray
    shifts: np.ndarray


def crda(
    u_px: np.ndarray,
    truth: CropRowGroundTruth,
    *,
    sigma: float = DEFAULT_SIGMA,
    adjacent_gt_rows: int = DEFAULT_ADJACENT_GT_ROWS,
    missing: Literal["zero", "matlab"] = "zero",
) -> CrdaResult:
    """Score a method's rows against one image's ground truth, as ``CRDA.m`` does.

    Args:
        u_px: shape ``(H, m)`` float, ``H = truth.image_height_px``: ``u`` of ``m`` adjacent crop rows (left to
            right) in every image row ``v``; only the rows ``truth.first_row_v …`` are scored. NaN = not reported.
        truth: the image's ground truth.
        sigma: tolerance as a fraction of the row spacing ``d*``.
        adjacent_gt_rows: how many ground-truth rows the ``m`` reported rows may be placed among.
        missing: how NaN points count — see the module docstring.
    """
    u = np.asarray(u_px, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] != truth.image_height_px:
        raise ValueError(f"crda: u_px has shape {u.shape}; expected ({truth.image_height_px}, m)")
    m = u.shape[1]
    if m % 2 == 0:
        raise ValueError(f"crda: the number of rows evaluated must be odd, got m = {m}")
    if sigma <= 0:
        raise ValueError(f"crda: sigma must be positive, got {sigma}")
    half_span = adjacent_gt_rows // m
    shifts = np.arange(-half_span, half_span + 1, dtype=np.int64)
    u_scored = u[truth.first_row_v:]  # (N, m)
    columns = np.arange(m) - (m - 1) // 2  # row index k of each column at shift 0
    scores = np.empty(len(shifts))
    for i, shift in enumerate(shifts):
        u_truth = truth.row_u_px(shift + columns)  # (N, m)
        z = (u_truth - u_scored) / (sigma * truth.spacing_px[:, None])
        point = np.maximum(1.0 - z * z, 0.0)
        if missing == "matlab" and np.isnan(point).any():
            scores[i] = np.nan
            continue
        scores[i] = np.where(np.isnan(point), 0.0, point).mean()
    valid = ~np.isnan(scores)
    if not valid.any():
        return CrdaResult(0.0, int(shifts[len(shifts) // 2]), scores, shifts)
    best = int(np.nanargmax(scores))
    # CRDA.m starts from 0 and keeps a placement only if it is strictly better, so the value is never negative.
    return CrdaResult(max(float(scores[best]), 0.0), int(shifts[best]), scores, shifts)


def read_crp(path: str | Path, *, image_width_px: int = CRBD_IMAGE_WIDTH_PX,
             image_height_px: int = CRBD_IMAGE_HEIGHT_PX) -> CropRowGroundTruth:
    """Read a CRBD ground-truth ``.crp`` file: one ``c d`` line per image row, ending at the last image row."""
    rows = _read_table(path, columns=2)
    if len(rows) > image_height_px:
        raise InputError(f"{len(rows)} lines, more than the image's {image_height_px} rows", path=path,
                         hint="a .crp file has one 'c d' line per image row from the first visible crop row down")
    if np.any(~np.isfinite(rows)) or np.any(rows[:, 1] <= 0):
        bad = int(np.flatnonzero(~np.isfinite(rows).all(axis=1) | (rows[:, 1] <= 0))[0]) + 1
        raise InputError("spacing d must be a positive finite number", path=path, line=bad)
    return CropRowGroundTruth(rows[:, 0], rows[:, 1], image_width_px, image_height_px)


def read_tmg(path: str | Path, *, image_height_px: int = CRBD_IMAGE_HEIGHT_PX) -> np.ndarray:
    """Read a CRBD result ``.tmg`` file: shape ``(H, m)`` float64, ``u`` of ``m`` adjacent rows per image row."""
    rows = _read_table(path, columns=None)
    if len(rows) != image_height_px:
        raise InputError(f"{len(rows)} lines; expected one per image row ({image_height_px})", path=path)
    return rows


def write_tmg(path: str | Path, u_px: np.ndarray) -> None:
    """Write ``u_px`` (shape ``(H, m)``) in the ``.tmg`` layout (tab-separated, 6 decimals), atomically.

    NaN is written as ``NaN``, which MATLAB's ``load`` reads back, so the official ``CRDA.m`` can score our output.
    """
    u = np.asarray(u_px, dtype=np.float64)
    if u.ndim != 2:
        raise ValueError(f"write_tmg: u_px has shape {u.shape}; expected (H, m)")
    with atomic_open(path, "w") as fh:
        for row in u:
            fh.write("".join("NaN\t" if np.isnan(x) else f"{x:.6f}\t" for x in row) + "\n")


def _read_table(path: str | Path, *, columns: int | None) -> np.ndarray:
    """Whitespace-separated numbers, one record per non-empty line; errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read it: {exc}", path=path) from None
    records: list[list[float]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            values = [float(tok) for tok in line.split()]
        except ValueError:
            raise InputError(f"not a line of numbers: {line.strip()[:40]!r}", path=path, line=number) from None
        width = columns if columns is not None else (len(records[0]) if records else len(values))
        if len(values) != width:
            raise InputError(f"{len(values)} numbers; expected {width}", path=path, line=number)
        records.append(values)
    if not records:
        raise InputError("no data lines", path=path)
    return np.asarray(records, dtype=np.float64)
