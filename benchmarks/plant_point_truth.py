"""Plant points and ground-map points against the renderer's rows: how far off the row line each lies, by where.

For a rendered straight-row drive of ``benchmarks/rows_curved.py`` (``drive.mp4``, ``ground_truth.csv``,
``plants.csv``), every frame's plant points (tractor frame, as the pipeline projects them) and, with the map on,
the ground map's points behind the view are put back into the field with the frame's true pose (``lateral_mm``,
``distance_mm``, ``heading_deg``). Each point's residual is its field ``x`` minus the nearest row's (the mean
``x`` of that row's maize plants). Medians are printed per band of distance past the view's near edge (own points)
or behind it (map points), left and right of the tractor; points over 100 mm off (weeds, leaf pieces of the next
row) are left out. The renderer's plants carry an across-row jitter of ±12 mm, so a single plant's residual is
noise; a median over many plants of the same band is a bias.

Why: the ground map takes each plant from the strip at the view's near edge, where plants are cut by the image
border, and keeps it for metres; a bias there is a bias at the implement. See docs/rows.md ("plant points at the
near edge").

    python benchmarks/plant_point_truth.py --drive runs/bench_curved/a1280_straight_1.56kmh_h150
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import ground_map  # noqa: E402  (the drives' yaw rate with gyro error)

from cropline.detect.classical import ClassicalDetector  # noqa: E402
from cropline.geometry import field_from_tractor_xy, load_camera_file  # noqa: E402
from cropline.offset.pipeline import OffsetPipeline, PipelineConfig  # noqa: E402
from cropline.synth.drive import read_ground_truth  # noqa: E402

OWN_BANDS_MM = (0, 30, 60, 100, 200, 500, 1000, 2000, 4000, 8000)
MAP_BANDS_MM = (0, 200, 500, 1000, 3000)
MAX_RESIDUAL_MM = 100.0


def row_residuals(xy_tractor_mm: np.ndarray, pose: tuple[float, float, float], rows_x_mm: np.ndarray) -> np.ndarray:
    """Field ``x`` of tractor-frame points minus the nearest row's, for the pose ``(lateral, distance, heading°)``."""
    x_field = field_from_tractor_xy(xy_tractor_mm, *pose)[:, 0]
    nearest = np.abs(x_field[:, None] - rows_x_mm[None, :]).argmin(axis=1)
    return x_field - rows_x_mm[nearest]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", type=Path, required=True, help="a rendered straight-row drive folder")
    ap.add_argument("--map-m", type=float, default=3.0, help="ground map length (0: off)")
    args = ap.parse_args()
    drive = args.drive
    info = json.loads((drive / "drive.json").read_text())
    if info["drive"]["field"]["row_shape"]["kind"] != "straight":
        sys.exit("plant_point_truth.py: straight-row drives only (the row lines are the plants' mean x)")
    cam = load_camera_file(drive / "camera.yaml")
    gt = read_ground_truth(drive / "ground_truth.csv")
    plants = np.genfromtxt(drive / "plants.csv", delimiter=",", names=True, dtype=None, encoding=None)
    x = np.sort(np.asarray(plants["x_field_mm"], dtype=np.float64)[plants["kind"] == "maize"])
    rows_x = np.array([g.mean() for g in np.split(x, np.flatnonzero(np.diff(x) > 200.0) + 1)])
    speed = float(info["drive"]["speed_kmh"]) / 3.6
    yaw = ground_map.yaw_rate_dps(drive)
    cfg = PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=tuple(cam.implement_xy_tractor_mm),
                         ground_map_mm=args.map_m * 1000.0)
    pipe = OffsetPipeline(ClassicalDetector(), cam.model(), cfg)
    cap = cv2.VideoCapture(str(drive / "drive.mp4"))
    own, mapped = [], []
    for i in range(len(gt["time_s"])):
        ok, image = cap.read()
        if not ok:
            break
        r = pipe.process(image, float(gt["time_s"][i]), i, yaw_rate_dps=float(yaw[i]))
        pose = (float(gt["lateral_mm"][i]), float(gt["distance_mm"][i]), float(gt["heading_deg"][i]))
        near = pipe._near_edge_mm(r.point_height_mm)
        if r.points is not None and len(r.points):
            xy = r.points.xy_tractor_mm
            own.append(np.column_stack((row_residuals(xy, pose, rows_x), xy[:, 1] - near, xy[:, 0])))
        if pipe.ground_map is not None:
            mxy, _ = pipe.ground_map.behind(near, r.point_height_mm)
            if len(mxy):
                mapped.append(np.column_stack((row_residuals(mxy, pose, rows_x), near - mxy[:, 1], mxy[:, 0])))
    print(f"{drive.name}: {i + 1} frames; residual = field x minus the nearest row's, median mm (points), "
          f"|residual| < {MAX_RESIDUAL_MM:g} mm")
    for label, rows, bands in (("own points, past the near edge", own, OWN_BANDS_MM),
                               ("map points, behind the near edge", mapped, MAP_BANDS_MM)):
        if not rows:
            print(f"{label}: none")
            continue
        a = np.concatenate(rows)
        a = a[np.abs(a[:, 0]) < MAX_RESIDUAL_MM]
        print(f"{label}: all {np.median(a[:, 0]):+.1f} ({len(a)})")
        for lo, hi in zip(bands[:-1], bands[1:], strict=True):
            cells = []
            for side, sel in (("left", a[:, 2] < -150.0), ("right", a[:, 2] > 150.0)):
                m = sel & (a[:, 1] >= lo) & (a[:, 1] < hi)
                cells.append(f"{side} {np.median(a[m, 0]):+6.1f} ({int(m.sum()):4d})" if m.sum() >= 10 else
                             f"{side}      — ({int(m.sum()):4d})")
            print(f"  {lo:5d}–{hi:5d} mm: " + "   ".join(cells))


if __name__ == "__main__":
    main()
