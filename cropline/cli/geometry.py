"""``cropline geometry``: inspect a camera file's ground geometry."""

from __future__ import annotations

import click
import numpy as np

from cropline.cli.types import Grid, Number, OrKeyword
from cropline.geometry import exact_footprint, load_camera_file, paper_footprint
from cropline.geometry.footprint import DEFAULT_MAX_RANGE_MM, width_at


@click.group()
def geometry() -> None:
    """Camera-to-ground geometry of a mounted camera."""


@geometry.command()
@click.option("--calib", "calib_path", required=True, type=click.Path(dir_okay=False),
              help="Camera file (OpenCV YAML or ROS camera_info) with mount_* keys, or a shipped one by name (d435_paper).")
@click.option("--max-range-mm", type=Number(0, 1e6, min_open=True, unit="mm"), default=DEFAULT_MAX_RANGE_MM, show_default=True,
              help="Cut the far side of the view here when the horizon is in the image.")
@click.option("--paper-fov", type=OrKeyword(Grid(1, 179, metavar="HxV"), "intrinsics"), default="85x58", show_default=True,
              help="Horizontal×vertical FOV (deg) for the paper's Eq. 1–3; 'intrinsics' to use the camera's own.")
def footprint(calib_path: str, max_range_mm: float, paper_fov: str) -> None:
    """Print the exact ground footprint of the view next to the paper's Eq. 1–3.

    \b
    Example:
      cropline geometry footprint --calib calibration/d435_paper.yaml
    """
    from cropline.resources import find_shipped

    cam = load_camera_file(find_shipped("calibration", calib_path) or calib_path)  # a file, or a shipped name
    model = cam.model()
    fp = exact_footprint(model, max_range_mm=max_range_mm)
    fov_h, fov_v = cam.intrinsics.fov_deg
    if paper_fov != "intrinsics":
        fov_h, fov_v = paper_fov
    paper = paper_footprint(model.mount.height_mm, model.mount.pitch_deg, fov_h, fov_v)
    m = model.mount
    click.echo(f"camera {cam.camera_name}: {cam.intrinsics.width_px}x{cam.intrinsics.height_px}, "
               f"fx {cam.intrinsics.fx:.2f} fy {cam.intrinsics.fy:.2f}, FOV {cam.intrinsics.fov_deg[0]:.1f}° x "
               f"{cam.intrinsics.fov_deg[1]:.1f}°")
    click.echo(f"mount: height {m.height_mm:.0f} mm, pitch {m.pitch_deg:.2f}°, roll {m.roll_deg:.2f}°, "
               f"yaw {m.yaw_deg:.2f}°, lateral {m.lateral_mm:.0f} mm, forward {m.forward_mm:.0f} mm")
    click.echo(f"horizon at image row v = {fp.horizon_v_px:.1f} px "
               f"({'in view' if 0 <= fp.horizon_v_px < cam.intrinsics.height_px else 'outside the image'})")
    click.echo("exact footprint (camera model, tractor frame):")
    far = f"{fp.far_mm / 1000:.2f} m" + (f" (cut at the {fp.max_range_mm / 1000:.0f} m range limit)" if fp.far_clipped else "")
    click.echo(f"  near edge  {fp.near_mm / 1000:6.2f} m ahead, width {fp.width_near_mm / 1000:.2f} m")
    click.echo(f"  far edge   {far}, width {fp.width_far_mm / 1000:.2f} m")
    click.echo(f"  midway     width {fp.width_centre_mm / 1000:.2f} m; length {fp.length_mm / 1000:.2f} m")
    h = cam.intrinsics.height_px
    # image rows in the project's pixels (corner origin): the principal point is at (cx + 0.5, cy + 0.5)
    u0, v0 = cam.intrinsics.cx + 0.5, cam.intrinsics.cy + 0.5
    rows = [("bottom", h - 0.5), ("principal point", v0),
            ("upper quarter", max(fp.horizon_v_px + 0.25 * (h - fp.horizon_v_px), 0.5))]
    for label, v in rows:
        uv = np.array([[u0, v]])
        g = model.pixel_to_ground(uv)[0]
        res = model.ground_resolution_mm_per_px(uv)[0]
        width = width_at(fp.polygon_xy_tractor_mm, float(g[1]))
        click.echo(f"  row v={v:6.1f} ({label}): {g[1] / 1000:6.2f} m ahead, {width / 1000:5.2f} m wide, "
                   f"{res[0]:.1f} mm/px across, {res[1]:.1f} mm/px along")
    click.echo(f"paper's Eq. 1-3 (FOV {fov_h:g}° x {fov_v:g}°): W = {paper.width_mm / 1000:.2f} m, "
               f"H = {paper.length_mm / 1000:.2f} m  (paper prints 4.6 m x 1.25 m)")
