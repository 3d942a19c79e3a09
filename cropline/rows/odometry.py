"""The tractor's turn between two frames from the plants both frames saw: a yaw rate for the ground map without a gyro.

The ground map (:mod:`cropline.rows.ground_map`) carries plant points behind the view by the tractor's motion: the
distance from the speed, the turn from a gyro. The row fit cannot stand in for the gyro: its heading is relative
to the rows, and turning a map by the filter's own estimate closes a loop (the map's rotation error moves the fit's
heading, which moves the estimate; tried, it diverged). The plants themselves are a better reference: they stand
still, so between two frames every plant seen in both moves by the tractor's rigid motion, whatever the rows do.

With the distance ``ds`` known (the speed), the previous frame's point ``(X, Y)`` appears at (small turn ``dθ``,
:func:`cropline.rows.ground_map.move_points`)::

    X' ≈ X − (Y − ds/2)·dθ,   Y' ≈ Y − ds

so the turn is one weighted least-squares slope of the lateral displacements ``X' − X`` against ``−(Y − ds/2)``:
far plants weigh most (a 0.1° turn moves a plant 10 m ahead by 17 mm). The plants are matched by their nearest
neighbour after the predicted motion (one to one: the nearest old plant keeps a current point), wide first and
then narrow, and the estimate is refined with the matches redone under it. Points of the classical detector's
split strips are not plants, but their lateral position along a strip is as steady as a plant's, which is what
the turn needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from cropline.rows.ground_map import move_points


@dataclass(frozen=True)
class Turn:
    """The turn between two frames: ``dtheta_rad`` (positive clockwise, to the right), its standard error, and
    the plants it was measured on."""

    dtheta_rad: float
    std_rad: float
    n_matches: int


def turn_between(previous_xy_mm: np.ndarray, current_xy_mm: np.ndarray, ds_mm: float, *,
                 guess_rad: float = 0.0, gates_mm: tuple[float, ...] = (150.0, 60.0, 60.0),
                 min_matches: int = 12) -> Turn | None:
    """The tractor's turn from the previous frame's plant points to the current frame's (tractor frame, ``(N, 2)``
    each), having driven ``ds_mm`` forward; ``None`` with fewer than ``min_matches`` plants seen in both.

    ``guess_rad``: the turn expected (the last one, say) for the first match; ``gates_mm``: the match radius of
    each round, wide first (a 1° turn moves a plant 10 m ahead by 175 mm; the plants stand 300 mm apart along a
    row) and then narrow, once the turn is roughly known."""
    prev = np.asarray(previous_xy_mm, dtype=np.float64).reshape(-1, 2)
    cur = np.asarray(current_xy_mm, dtype=np.float64).reshape(-1, 2)
    prev = prev[np.isfinite(prev).all(axis=1)]
    cur = cur[np.isfinite(cur).all(axis=1)]
    if len(prev) < min_matches or len(cur) < min_matches or not math.isfinite(ds_mm):
        return None
    tree = cKDTree(cur)
    dtheta, result = float(guess_rad) if math.isfinite(guess_rad) else 0.0, None
    for gate_mm in gates_mm:
        moved = move_points(prev, ds_mm, dtheta)
        dist, j = tree.query(moved, distance_upper_bound=gate_mm)
        ok = np.isfinite(dist)
        if ok.sum() < min_matches:
            return result
        # one to one: where several old plants fall on one current point, the nearest keeps it
        idx = np.flatnonzero(ok)
        idx = idx[np.argsort(dist[idx], kind="stable")]
        _, first = np.unique(j[idx], return_index=True)
        ok[:] = False
        ok[idx[first]] = True
        n = int(ok.sum())
        if n < min_matches:
            return result
        lever = -(prev[ok, 1] - 0.5 * ds_mm)  # ∂X'/∂dθ
        dx = cur[j[ok], 0] - prev[ok, 0]
        # X' − X = lever·dθ (+ noise): the slope through the origin, Tukey-weighted around the last estimate
        res = dx - lever * dtheta
        scale = 1.4826 * float(np.median(np.abs(res - np.median(res)))) + 1e-6
        u = res / (4.685 * scale)
        w = np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)
        sxx = float((w * lever * lever).sum())
        if sxx <= 0:
            return result
        dtheta = float((w * lever * dx).sum() / sxx)
        r = dx - lever * dtheta
        dof = max(float((w > 0).sum()) - 1.0, 1.0)
        sigma2 = float((w * r * r).sum()) / dof
        result = Turn(dtheta, math.sqrt(sigma2 / sxx), n)
    return result
