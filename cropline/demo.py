"""``make demo`` / ``python -m cropline.demo``: the main job end to end on a synthetic drive.

Renders a drive with the paper's camera (D435 at 2.5 m, 30° down), the paper's field (600 mm rows, 300 mm
plants, 10 % missing, weeds) and a wandering tractor; runs ``cropline offset`` on the video with the classical
detector; prints the error against the ground truth and where the outputs are.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cropline.detect.classical import ClassicalDetector
from cropline.eval.offset_eval import evaluate_offset
from cropline.geometry import load_camera_file
from cropline.geometry.footprint import exact_footprint, paper_footprint
from cropline.offset.motion import YawRates, read_yaw_log
from cropline.offset.pipeline import PipelineConfig
from cropline.offset.run import calibrated_pipeline, run_offset
from cropline.rows.ground_map import DEFAULT_LENGTH_MM
from cropline.sources import open_source
from cropline.synth.drive import DriveSpec, render_drive
from cropline.synth.field import FieldSpec
from cropline.synth.trajectory import TrajectorySpec

REPO_CAMERA = Path(__file__).resolve().parents[1] / "calibration" / "d435_paper.yaml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo_out", help="folder for the drive and the run (replaced)")
    parser.add_argument("--speed-kmh", type=float, default=1.56)
    parser.add_argument("--duration-s", type=float, default=6.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    out = Path(args.out)
    camera_path = REPO_CAMERA if REPO_CAMERA.exists() else None
    camera = load_camera_file(camera_path) if camera_path else None
    spec = DriveSpec(speed_kmh=args.speed_kmh, duration_s=args.duration_s, seed=args.seed,
                     trajectory=TrajectorySpec(kinds=("constant", "sine", "random_walk"), initial_mm=40.0,
                                               amplitude_mm=60.0, period_m=6.0, walk_mm_per_sqrt_m=20.0),
                     field=FieldSpec(missing_rate=0.1, weeds_per_m2=2.0, seed=args.seed))
    print(f"1/3 rendering a {args.duration_s:g} s drive at {args.speed_kmh:g} km/h into {out / 'drive'} ...")
    drive = render_drive(spec, camera, out / "drive", force=True)
    cam = load_camera_file(out / "drive" / "camera.yaml")
    fp = exact_footprint(cam.model())
    paper = paper_footprint(cam.mount.height_mm, cam.mount.pitch_deg, 85, 58)
    print(f"    camera footprint: near edge {fp.near_mm / 1000:.2f} m ahead, {fp.width_near_mm / 1000:.2f} m wide "
          f"(paper's Eq. 1-3: {paper.width_mm / 1000:.2f} m x {paper.length_mm / 1000:.2f} m)")

    print("2/3 cropline offset (classical detector, joint row fit, ground map turned by the plants, Kalman "
          "filter) ...")
    speed = args.speed_kmh / 3.6
    config = PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=cam.implement_xy_tractor_mm,
                            ground_map_mm=DEFAULT_LENGTH_MM, ground_map_yaw="points")  # what `cropline offset` does
    summary = run_offset(open_source(str(out / "drive" / "drive.mp4")),
                         calibrated_pipeline(cam, ClassicalDetector(), config), out / "run", force=True,
                         run_config={"mode": "ground-plane", "detector": "classical", "fit_method": "joint",
                                     "ground_map_m": DEFAULT_LENGTH_MM / 1000.0, "ground_map_turn": "plants"},
                         implement_xy_tractor_mm=cam.implement_xy_tractor_mm,
                         ground_truth_csv=out / "drive" / "ground_truth.csv")
    print("3/3 error against the ground truth:")
    ev = evaluate_offset(out / "run" / "offsets.csv", out / "drive" / "ground_truth.csv")
    for line in ev.lines():
        print(f"    {line}")
    paper_ev = evaluate_offset(out / "run" / "offsets.csv", out / "drive" / "ground_truth.csv",
                               offset_column="paper_offset_mm")
    print(f"    the paper's image-space Eq. 7-10 on the same frames: offset RMSE {paper_ev.offset_mm.rmse:.1f} mm, "
          f"max {paper_ev.offset_mm.max_abs:.0f} mm")
    # the same drive with the map turned by the renderer's heading log (a gyro), and with no map at all
    for folder, label, cfg, yaw in (
            ("run_ground_map", "with the drive's heading log (--yaw-log drive/yaw.csv: the ground map)",
             PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=cam.implement_xy_tractor_mm,
                            ground_map_mm=DEFAULT_LENGTH_MM), YawRates(read_yaw_log(out / "drive" / "yaw.csv"))),
            ("run_no_map", "each frame on its own plants (--no-ground-map)",
             PipelineConfig(speed_mps=speed, implement_xy_tractor_mm=cam.implement_xy_tractor_mm), None)):
        run_offset(open_source(str(out / "drive" / "drive.mp4")), calibrated_pipeline(cam, ClassicalDetector(), cfg),
                   out / folder, force=True, write_video=False, progress=False,
                   run_config={"mode": "ground-plane", "detector": "classical"},
                   implement_xy_tractor_mm=cam.implement_xy_tractor_mm, yaw_rates=yaw)
        other = evaluate_offset(out / folder / "offsets.csv", out / "drive" / "ground_truth.csv")
        print(f"    {label}: offset RMSE {other.offset_mm.rmse:.1f} mm, max {other.offset_mm.max_abs:.0f} mm")
    total = summary.latency_ms.get("total", {})
    if total:
        print(f"    latency per frame on this machine: p50 {total['p50']:.0f} ms, p99 {total['p99']:.0f} ms")
    print("outputs:")
    print(f"    drive video   {drive.video_path}")
    print(f"    ground truth  {drive.ground_truth_path}")
    for name, path in summary.outputs.items():
        print(f"    {name:<13} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
