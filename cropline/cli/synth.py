"""``cropline synth``: synthetic field imagery with ground truth (forward-view drives and frames, drone images)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import click
import cv2

from cropline.cli.types import Count, Number, RowGap
from cropline.errors import InputError
from cropline.fileio import atomic_path, check_writable


@click.group()
def synth() -> None:
    """Synthetic maize-field imagery with exact ground truth."""


def _field_options(f):
    """Options shared by ``video`` and ``frame``: the camera and the field."""
    options = [
        click.option("--calib", "calib_path", type=click.Path(exists=True, dir_okay=False),
                     help="Camera file with mount_* keys [default: the paper's D435, 2.5 m, 30° pitch]."),
        click.option("--stage", default="V4", show_default=True, help="Maize growth stage, V1 … V6."),
        click.option("--row-spacing-mm", default=600.0, show_default=True, type=Number(100, 3000, unit="mm")),
        click.option("--plant-spacing-mm", default=300.0, show_default=True, type=Number(10, 5000, unit="mm")),
        click.option("--missing", default=0.1, show_default=True, type=click.FloatRange(0, 1, max_open=True),
                     help="Fraction of seed positions without a plant."),
        click.option("--weeds", default=1.0, show_default=True, type=Number(0, 1000, unit="per m²"),
                     help="Weeds per square metre between the rows."),
        click.option("--rows", "n_rows", type=Count(1, 100),
                     help="Planted rows [default: enough to fill the view]."),
        click.option("--brightness", default=1.0, show_default=True, type=Number(0.05, 20)),
        click.option("--colour-temperature", default=0.0, show_default=True, type=click.FloatRange(-1, 1),
                     help="-1 cool … +1 warm."),
        click.option("--sun-elevation-deg", default=50.0, show_default=True, type=click.FloatRange(1, 90)),
        click.option("--sun-azimuth-deg", type=Number(-360, 360, unit="deg"), default=200.0, show_default=True,
                     help="Clockwise from the row direction; 180 = behind the tractor."),
        click.option("--cloud-shadow", default=0.0, show_default=True, type=click.FloatRange(0, 1)),
        click.option("--tractor-shadow", default=0.0, show_default=True, type=click.FloatRange(0, 1)),
        click.option("--plant-range-m", default=15.0, show_default=True, type=Number(1, 200, unit="m"),
                     help="Plants farther than this are not drawn (the rows go on as a green tint)."),
        click.option("--texel-mm", default=2.0, show_default=True, type=click.FloatRange(0.5, 20),
                     help="Ground texture resolution; coarser starts faster (a quick preview)."),
        click.option("--noise", "noise_dn", default=2.0, show_default=True, type=Number(0, 255),
                     help="Sensor noise sigma at mid grey, 8-bit counts."),
        click.option("--seed", default=0, show_default=True, type=Count(0, 2**31),
                     help="Fixes the field, the random walk and the noise."),
        click.option("--row-radius-m", type=Number(-1e6, 1e6, unit="m"),
                     help="Curved rows: a constant radius (positive bends right; |R| >= 20 m) [default: straight]."),
        click.option("--s-curve", "s_curve", metavar="AMPLITUDE_MM,WAVELENGTH_M",
                     help="Curved rows: an S-curve x = A·sin(2πy/λ), e.g. 300,60."),
        click.option("--plant-height-mm", type=Number(0, 2000, unit="mm"),
                     help="Stretch the maize vertically to this median height (0: flat) [default: the stage's]."),
        click.option("--gap", "gaps", type=RowGap(), multiple=True,
                     help="A stretch of one row without plants, ROW:FROM_M:TO_M along the rows from the drive's "
                          "start (row 0 is the centre row, 1 the next to the right); repeat for more, e.g. "
                          "--gap 0:0:9 (an emergence gap in the target row)."),
    ]
    for option in reversed(options):
        f = option(f)
    return f


def _field_spec(o: dict):
    from cropline.synth.field import FieldSpec
    from cropline.synth.lighting import LightingSpec
    from cropline.synth.plants import GROWTH_STAGES
    from cropline.synth.texture import TextureSpec

    if o["stage"].upper() not in GROWTH_STAGES:
        raise click.BadParameter(f"expected one of {', '.join(GROWTH_STAGES)}, got {o['stage']!r}",
                                 param_hint="--stage")
    light = LightingSpec(brightness=o["brightness"], colour_temperature=o["colour_temperature"],
                         sun_azimuth_deg=o["sun_azimuth_deg"], sun_elevation_deg=o["sun_elevation_deg"],
                         cloud_shadow=o["cloud_shadow"], tractor_shadow=o["tractor_shadow"])
    return FieldSpec(row_spacing_mm=o["row_spacing_mm"], plant_spacing_mm=o["plant_spacing_mm"],
                     n_rows=o["n_rows"], stage=o["stage"].upper(), missing_rate=o["missing"],
                     weeds_per_m2=o["weeds"], plant_range_mm=o["plant_range_m"] * 1000.0,
                     texture=TextureSpec(texel_mm=o["texel_mm"]), lighting=light, seed=o["seed"],
                     row_shape=_row_shape(o), plant_height_mm=o["plant_height_mm"],
                     gaps_mm=tuple((row, a * 1000.0, b * 1000.0) for row, a, b in o.get("gaps", ())))


def _row_shape(o: dict):
    from cropline.synth.curves import RowShape

    radius, s_curve = o.get("row_radius_m"), o.get("s_curve")
    if radius is not None and s_curve:
        raise click.BadParameter("give --row-radius-m or --s-curve, not both", param_hint="--s-curve")
    try:
        if radius is not None:
            return RowShape(kind="arc", radius_m=radius)
        if s_curve:
            parts = [float(v) for v in str(s_curve).split(",")]
            if len(parts) != 2:
                raise ValueError(f"expected AMPLITUDE_MM,WAVELENGTH_M, got {s_curve!r}")
            return RowShape(kind="s_curve", amplitude_mm=parts[0], wavelength_m=parts[1])
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--row-radius-m" if radius is not None else "--s-curve") \
            from None
    return RowShape()


def _trajectory_kinds(values: tuple[str, ...]) -> tuple[str, ...]:
    from cropline.synth.trajectory import TRAJECTORY_KINDS

    kinds: list[str] = []
    for value in values:
        for part in value.replace(",", "+").split("+"):
            part = part.strip().replace("-", "_")
            if part not in TRAJECTORY_KINDS:
                raise click.BadParameter(f"expected any of {', '.join(TRAJECTORY_KINDS)} (joined with +), "
                                         f"got {part!r}", param_hint="--trajectory")
            if part not in kinds:
                kinds.append(part)
    return tuple(kinds) or ("constant",)


@synth.command()
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="New folder for drive.mp4, ground_truth.csv, plants.csv, boxes.csv, camera.yaml, drive.json.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--speed-kmh", default=1.56, show_default=True, type=Number(0, 60, min_open=True, unit="km/h"))
@click.option("--fps", default=30.0, show_default=True, type=Number(0.5, 240, unit="Hz"))
@click.option("--duration-s", default=10.0, show_default=True, type=Number(0, 600, min_open=True, unit="s"))
@click.option("--distance-m", type=Number(0, 10_000, min_open=True, unit="m"),
              help="Drive this far along the rows instead of --duration-s.")
@click.option("--trajectory", "trajectory_kinds", multiple=True, default=("constant",), show_default=True,
              help="constant, step, sine, random_walk; combine with + (e.g. step+sine) or repeat the option.")
@click.option("--initial-mm", type=Number(-5000, 5000, unit="mm"), default=0.0, show_default=True, help="Constant lateral offset of the tractor.")
@click.option("--step-mm", type=Number(-5000, 5000, unit="mm"), default=40.0, show_default=True)
@click.option("--step-at-m", type=Number(0, 10_000, unit="m"), default=3.0, show_default=True, help="Where the step starts, along the rows.")
@click.option("--step-ramp-m", default=1.0, show_default=True, type=Number(0, 1000, unit="m"),
              help="Length of the step's transition; 0 (instant) needs --heading fixed.")
@click.option("--amplitude-mm", type=Number(-5000, 5000, unit="mm"), default=80.0, show_default=True)
@click.option("--period-m", default=8.0, show_default=True, type=Number(0, 10_000, min_open=True, unit="m"))
@click.option("--walk-mm", default=30.0, show_default=True, type=Number(0, 2000, unit="mm"),
              help="Random walk: standard deviation after 1 m of travel.")
@click.option("--heading", "heading_mode", default="follow", show_default=True,
              type=click.Choice(["follow", "fixed"]),
              help="follow: point along the path; fixed: constant --heading-deg.")
@click.option("--heading-deg", default=0.0, show_default=True, type=click.FloatRange(-44.9, 44.9))
@click.option("--exposure-ms", default=0.0, show_default=True, type=Number(0, 1000, unit="ms"),
              help="Exposure time for motion blur (0: sharp).")
@_field_options
@click.option("--boxes/--no-boxes", default=True, show_default=True,
              help="Write boxes.csv (every plant's box in every frame; large).")
@click.option("--progress/--no-progress", default=True, show_default=True)
def video(out: Path, force: bool, speed_kmh: float, fps: float, duration_s: float, distance_m: float | None,
          trajectory_kinds: tuple[str, ...], initial_mm: float, step_mm: float, step_at_m: float,
          step_ramp_m: float, amplitude_mm: float, period_m: float, walk_mm: float, heading_mode: str,
          heading_deg: float, exposure_ms: float, boxes: bool, progress: bool, **field_opts) -> None:
    """Render a drive along the rows to an mp4 with per-frame ground truth.

    \b
    Example:
      cropline synth video --calib calibration/d435_paper.yaml --speed-kmh 1.56 --fps 30 --duration-s 10 \\
          --trajectory sine --amplitude-mm 80 --weeds 2 --missing 0.1 --seed 0 --out drive/
    """
    from cropline.synth.drive import DriveSpec, render_drive
    from cropline.synth.trajectory import TrajectorySpec

    check_writable(out, force=force)
    kinds = _trajectory_kinds(trajectory_kinds)
    try:
        traj = TrajectorySpec(kinds=kinds, initial_mm=initial_mm, step_mm=step_mm, step_at_m=step_at_m,
                              step_ramp_m=step_ramp_m, amplitude_mm=amplitude_mm, period_m=period_m,
                              walk_mm_per_sqrt_m=walk_mm, heading=heading_mode, heading_deg=heading_deg)
    except ValueError as exc:
        raise InputError(str(exc), field="trajectory") from None
    spec = DriveSpec(speed_kmh=speed_kmh, fps=fps, duration_s=duration_s, distance_m=distance_m, trajectory=traj,
                     field=_field_spec(field_opts), exposure_ms=exposure_ms, noise_dn=field_opts["noise_dn"],
                     seed=field_opts["seed"])
    result = render_drive(spec, field_opts["calib_path"], out, force=force, progress=progress, write_boxes=boxes)
    gt = result.ground_truth
    click.echo(f"wrote {len(result.poses)} frames ({result.poses.time_s[-1]:.2f} s, "
               f"{(result.poses.track.distance_mm[-1] - result.poses.track.distance_mm[0]) / 1000:.2f} m) "
               f"to {result.out_dir}/drive.mp4; {result.n_rows} rows")
    click.echo(f"ground truth: offset {gt.offset_mm.min():+.1f} … {gt.offset_mm.max():+.1f} mm, "
               f"{gt.n_plants_visible.mean():.0f} maize plants visible per frame")


@synth.command()
@click.option("--out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="PNG or JPEG file.")
@click.option("--force", is_flag=True, help="Replace an existing file.")
@click.option("--lateral-mm", type=Number(-10_000, 10_000, unit="mm"), default=0.0, show_default=True, help="Tractor origin right of the centre row.")
@click.option("--forward-mm", type=Number(-1e6, 1e6, unit="mm"), default=0.0, show_default=True, help="Tractor origin along the rows.")
@click.option("--heading-deg", default=0.0, show_default=True, type=click.FloatRange(-44.9, 44.9),
              help="Positive: pointing right of the rows.")
@click.option("--motion-blur-mm", default=0.0, show_default=True, type=Number(0, 1000, unit="mm"),
              help="Ground travel during the exposure.")
@_field_options
def frame(out: Path, force: bool, lateral_mm: float, forward_mm: float, heading_deg: float, motion_blur_mm: float,
          **field_opts) -> None:
    """Render one frame for a tractor pose (for a quick look, or a detector's test image).

    \b
    Example:
      cropline synth frame --lateral-mm 50 --heading-deg 2 --weeds 2 --out frame.png
    """
    from cropline.geometry.camfile import load_camera_file
    from cropline.synth.drive import paper_d435_camera
    from cropline.synth.field import FieldScene

    check_writable(out, force=force)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise InputError("expected a .png or .jpg output file", path=out)
    cam = load_camera_file(field_opts["calib_path"]) if field_opts["calib_path"] else paper_d435_camera()
    spec = _field_spec(field_opts)
    spec = replace(spec, y_start_mm=min(spec.y_start_mm, forward_mm - 3000.0),
                   length_mm=spec.plant_range_mm + 3000.0 + max(forward_mm - spec.y_start_mm, 0.0))
    scene = FieldScene(spec, cam.model())
    from cropline.synth.curves import world_poses

    lat_w, head_w = world_poses(spec.row_shape, [forward_mm], [lateral_mm], [heading_deg])  # row-relative pose
    rendered = scene.render(float(lat_w[0]), forward_mm, float(head_w[0]), motion_blur_mm=motion_blur_mm,
                            noise_dn=field_opts["noise_dn"])
    with atomic_path(out) as tmp:
        if not cv2.imwrite(str(tmp), rendered.image_bgr):
            raise InputError("OpenCV could not write the image", path=out)
    click.echo(f"wrote {out}: {rendered.image_bgr.shape[1]}x{rendered.image_bgr.shape[0]}, "
               f"{rendered.n_maize_visible()} maize plants visible, {len(rendered.plants)} plants drawn")


@synth.command("forward-dataset")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="New dataset folder.")
@click.option("-n", "n_images", type=Count(1, 1_000_000), default=1000, show_default=True, help="Images to render.")
@click.option("--seed", type=Count(0, 2**31), default=0, show_default=True,
              help="Every draw follows from it (the same seed and -n give the same dataset).")
@click.option("--val-fraction", type=Number(0, 1, max_open=True), default=0.15, show_default=True)
@click.option("--max-side-px", type=Count(64, 4096), default=None, help="Downscale each drawn camera to this side.")
@click.option("--min-box-px", type=Number(0, 100), default=4.0, show_default=True,
              help="Drop plant boxes whose short side is smaller (near the horizon).")
@click.option("--crop-far/--keep-far", default=True, show_default=True,
              help="Cut each image below its lowest dropped plant, so no plant in the picture is unlabelled.")
@click.option("--force", is_flag=True, help="Replace an earlier dataset folder.")
@click.option("--progress/--no-progress", default=True, show_default=True)
def forward_dataset(out: Path, n_images: int, seed: int, val_fraction: float, max_side_px: int | None,
                    min_box_px: float, crop_far: bool, force: bool, progress: bool) -> None:
    """A YOLO dataset of forward (cab-camera) views: random cameras, mounts, fields, light; exact maize boxes.

    Writes images/, labels/, dataset.yaml and views.csv (every image's draw). See cropline.synth.forward_dataset.

    \b
    Example:
      cropline synth forward-dataset --out runs/datasets/forward -n 2000 --seed 0
      cropline train --data runs/datasets/forward/dataset.yaml --model yolov5n --img 416
    """
    from cropline.synth.forward_dataset import ForwardDatasetSpec, build_forward_dataset

    counts = build_forward_dataset(out, ForwardDatasetSpec(n_images=n_images, seed=seed, val_fraction=val_fraction,
                                                           max_side_px=max_side_px, min_box_px=min_box_px,
                                                           crop_far=crop_far),
                                   force=force, progress=progress)
    redrawn = counts.pop("redrawn", 0)
    if redrawn:
        click.echo(f"{redrawn} views drawn again: their far-field crop left under 30% of the image")
    for split, c in counts.items():
        click.echo(f"{split}: {c['images']} images, {c['boxes']} maize boxes")
    click.echo(f"wrote {out}/dataset.yaml")


try:
    from cropline.cli.synth_drone import drone
except ModuleNotFoundError as exc:  # the drone command is built separately; skip only its own absence
    if exc.name != "cropline.cli.synth_drone":
        raise
else:
    synth.add_command(drone)
