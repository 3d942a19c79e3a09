"""``cropline calibrate``: intrinsics (Zhang, with a verdict and report), the stereo pair, the mount on the tractor."""

from __future__ import annotations

import functools
from pathlib import Path

import click
import numpy as np

from cropline.calib.board import Board, parse_board, parse_length_mm
from cropline.calib.corners import METHODS, DetectorOptions
from cropline.calib.images import DEFAULT_VIDEO_EVERY
from cropline.calib.intrinsics import DIST_MODELS, ModelOptions, OutlierOptions
from cropline.cli.types import Count, Length, Number, Pair
from cropline.errors import InputError


def _board(board: str, square: str) -> Board:
    return parse_board(board, square_mm=parse_length_mm(square))


def board_options(square_default: str | None):
    """``--board`` and ``--square``; ``square_default`` None makes the square size required."""
    def deco(fn):
        fn = click.option("--square", type=Length(max_mm=10_000), default=square_default,
                          required=square_default is None,
                          show_default=square_default is not None,
                          help="Square side: 25mm, 2.5cm, 0.025m (a bare number is mm; 1 gives board squares).")(fn)
        return click.option("--board", required=True, help="Inner corners, COLSxROWS, e.g. 9x6.")(fn)
    return deco


def detector_options(fn):
    @click.option("--detector", type=click.Choice(METHODS), default="auto", show_default=True,
                  help="classic: findChessboardCorners; sb: the sector-based detector; auto: classic, then sb.")
    @click.option("--subpix-window", type=Count(1, 100), default=None,
                  help="Fixed cornerSubPix half-window (px); default adapts to the corner spacing. "
                       "11 reproduces OpenCV's calibration sample.")
    @click.option("--max-blur-px", type=Number(0, 1000, min_open=True, unit="px"), default=DetectorOptions.max_edge_width_px, show_default=True,
                  help="Reject views whose mean edge width exceeds this (px).")
    @functools.wraps(fn)
    def wrapper(*args, detector, subpix_window, max_blur_px, **kwargs):
        opts = DetectorOptions(method=detector, subpix_half_window_px=subpix_window, max_edge_width_px=max_blur_px)
        return fn(*args, detector_opts=opts, **kwargs)
    return wrapper


def model_options(fn):
    @click.option("--dist-model", type=click.Choice(DIST_MODELS), default="k1k2p1p2k3", show_default=True,
                  help="Distortion terms to estimate.")
    @click.option("--fix-aspect", is_flag=True, help="Keep fx = fy (CALIB_FIX_ASPECT_RATIO).")
    @click.option("--zero-tangent", is_flag=True, help="Fix p1 = p2 = 0.")
    @click.option("--keep-outliers", is_flag=True, help="Keep every detected view (no outlier-view rejection).")
    @functools.wraps(fn)
    def wrapper(*args, dist_model, fix_aspect, zero_tangent, keep_outliers, **kwargs):
        model = ModelOptions(dist_model=dist_model, fix_aspect=fix_aspect, zero_tangent=zero_tangent)
        return fn(*args, model=model, outliers=OutlierOptions(enabled=not keep_outliers), **kwargs)
    return wrapper


@click.group()
def calibrate() -> None:
    """Calibrate a camera: intrinsics, a stereo pair, and its mount on the tractor."""


@calibrate.command()
@click.argument("images", nargs=-1, required=True, type=click.Path(exists=True))
@board_options(square_default="1")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output folder: camera.yaml, camera_info.yaml (ROS), report.png, views.csv.")
@click.option("--name", "camera_name", default="camera", show_default=True, help="camera_name in the files.")
@click.option("--every", "video_every", type=Count(1, 100_000), default=DEFAULT_VIDEO_EVERY, show_default=True,
              help="From a video, try every Nth frame.")
@click.option("--accept-poor", is_flag=True, help="Write the camera files even when the verdict is REDO.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@detector_options
@model_options
def intrinsics(images, board, square, out_dir, camera_name, video_every, accept_poor, force, quiet,
               detector_opts, model, outliers) -> None:
    """Zhang calibration from checkerboard images, a folder of them, or a video.

    Prints the parameters with standard deviations and a verdict (RMS < 0.5 px good, > 1 px redo; coverage;
    view count; focal uncertainty) with what to do. A REDO result writes the report but no camera file.

    \b
    Example:
      cropline calibrate intrinsics shots/ --board 9x6 --square 25mm --out calib/
      cropline calibrate intrinsics board.mp4 --every 15 --board 9x6 --square 25mm --out calib/
    """
    from cropline.calib.intrinsics import calibrate_from_files
    from cropline.calib.outputs import write_intrinsics_outputs
    from cropline.calib.verdict import judge
    from cropline.fileio import check_writable

    check_writable(out_dir, force=force)
    result = calibrate_from_files(images, _board(board, square), detector=detector_opts, model=model,
                                  outliers=outliers, video_every=video_every, progress=not quiet)
    verdict = judge(result)
    written = write_intrinsics_outputs(result, verdict, out_dir, camera_name=camera_name,
                                       source=", ".join(map(str, images))[:200], force=force, accept_poor=accept_poor)
    k, s = result.intrinsics, result.std
    click.echo(f"views: {len(result.views)} used of {result.n_candidates}")
    for rej in result.rejected:
        click.echo(f"  left out {rej.name}: {rej.reason}")
    click.echo(f"fx {k.fx:.3f} ± {s.fx:.3f}  fy {k.fy:.3f} ± {s.fy:.3f}  cx {k.cx:.3f} ± {s.cx:.3f}  "
               f"cy {k.cy:.3f} ± {s.cy:.3f} px")
    click.echo("distortion " + " ".join(f"{d:+.5f}" for d in k.dist_coeffs))
    click.echo(f"RMS reprojection error {result.rms_px:.4f} px; worst view {result.per_view_rms_px.max():.3f} px")
    click.echo(f"verdict {verdict.line()}")
    click.echo(f"wrote {', '.join(str(Path(out_dir) / f) for f in written.files)}")
    if not written.camera_written:
        raise click.ClickException("verdict is REDO: no camera file written (see report.png; --accept-poor to "
                                   "write it anyway)")


@calibrate.command()
@click.argument("left")
@click.argument("right")
@board_options(square_default="1")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Output folder: stereo.yaml, left.yaml, right.yaml, rectify_maps.npz, rectified.png, pairs.csv.")
@click.option("--joint", is_flag=True, help="Refine both cameras' intrinsics with the extrinsics (default: fixed).")
@click.option("--same-focal", is_flag=True, help="With --joint: one focal length for both (CALIB_SAME_FOCAL_LENGTH).")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@detector_options
@model_options
def stereo(left, right, board, square, out_dir, joint, same_focal, force, quiet, detector_opts, model,
           outliers) -> None:
    """Calibrate a stereo pair (e.g. the D435's two imagers): extrinsics, baseline, rectification maps.

    LEFT and RIGHT are folders, files or quoted glob patterns; images pair by the numbers in their names.

    \b
    Example:
      cropline calibrate stereo 'pairs/left*.jpg' 'pairs/right*.jpg' --board 9x6 --square 25mm --out stereo/
    """
    from cropline.calib.outputs import write_stereo_outputs
    from cropline.calib.stereo import calibrate_stereo
    from cropline.fileio import check_writable

    if same_focal and not joint:
        raise click.BadParameter("only applies with --joint (fixed intrinsics keep their own focal lengths)",
                                 param_hint="--same-focal")
    check_writable(out_dir, force=force)
    b = _board(board, square)
    result = calibrate_stereo(left, right, b, detector=detector_opts, model=model, outliers=outliers, joint=joint,
                              same_focal=same_focal, progress=not quiet)
    written = write_stereo_outputs(result, out_dir, force=force)
    unit = "squares" if square == 1.0 else "mm"
    click.echo(f"pairs: {len(result.pairs)} used")
    for rej in result.rejected:
        click.echo(f"  left out {rej.name}: {rej.reason}")
    for side, k in (("left ", result.left), ("right", result.right)):
        click.echo(f"{side} fx {k.fx:.3f} fy {k.fy:.3f} cx {k.cx:.3f} cy {k.cy:.3f}")
    t = result.translation_right_from_left_mm
    angle = float(np.degrees(np.linalg.norm(cv2_rodrigues(result.rotation_right_from_left))))
    click.echo(f"T right_from_left [{t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}] {unit}; rotation {angle:.3f}°")
    click.echo(f"baseline {result.baseline_mm:.4f} {unit}" +
               (f" ({result.baseline_mm / b.square_mm:.3f} squares)" if unit == "mm" else ""))
    click.echo(f"stereo RMS {result.rms_px:.4f} px; rectified vertical disparity RMS {result.epipolar_rms_px:.4f} px")
    click.echo(f"wrote {', '.join(str(Path(out_dir) / f) for f in written.files)}")


def cv2_rodrigues(rotation: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(rotation)[0].reshape(3)


def _xy(text: str | None, name: str) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise click.BadParameter(f"expected X,Y in mm like 0,3000, got {text!r}", param_hint=name) from None
    return (x, y)


@calibrate.command()
@click.option("--calib", "calib_path", required=False, type=click.Path(exists=True, dir_okay=False),
              help="Camera file with the intrinsics (from `calibrate intrinsics`); with --from-video it may be "
                   "left out (pycolmap then refines a guessed focal length).")
@click.option("--out", "out_path", required=True, type=click.Path(dir_okay=False),
              help="New camera file (.yaml/.yml); --calib, an input, is never overwritten.")
@click.option("--height-mm", type=Number(0, 20_000, min_open=True, unit="mm"), help="Measured: optical centre above the ground.")
@click.option("--pitch-deg", type=Number(0, 90, min_open=True, unit="deg"), help="Measured: down-tilt, positive looks down.")
@click.option("--roll-deg", type=Number(-45, 45, unit="deg"), default=0.0, show_default=True, help="Measured: roll about the optical axis.")
@click.option("--yaw-deg", type=Number(-45, 45, unit="deg"), default=0.0, show_default=True, help="Measured: yaw, positive to the left.")
@click.option("--lateral-mm", type=Number(-10_000, 10_000, unit="mm"), default=0.0, show_default=True, help="Measured: right of the centre line.")
@click.option("--forward-mm", type=Number(-50_000, 50_000, unit="mm"), default=0.0, show_default=True,
              help="Measured: ahead of the tractor's reference point.")
@click.option("--ground-image", "ground_images", multiple=True, type=click.Path(exists=True, dir_okay=False),
              help="Image(s) of a board lying flat on the ground, tractor standing still (repeat to average).")
@click.option("--board", help="Ground board's inner corners, COLSxROWS (one odd, one even count).")
@click.option("--square", type=Length(max_mm=10_000), help="Ground board's square side, e.g. 200mm.")
@click.option("--board-origin-mm", type=Pair(-1e6, 1e6, unit="mm"), help="Tractor-frame X,Y (mm) of the board's origin corner (far left, next to the "
                                        "black corner squares).")
@click.option("--board-centre-mm", type=Pair(-1e6, 1e6, unit="mm"), help="Or: tractor-frame X,Y (mm) of the centre of the board's corner grid.")
@click.option("--board-heading-deg", type=Number(-360, 360, unit="deg"), default=0.0, show_default=True,
              help="Angle of the board's X axis from the tractor's X (right), counter-clockwise from above.")
@click.option("--max-range-mm", type=Number(0, 1e6, min_open=True, unit="mm"), default=20_000.0, show_default=True, help="Cut the footprint here.")
@click.option("--from-video", "from_video", type=click.Path(exists=True, dir_okay=False),
              help="Or: self-calibrate height, pitch, roll and yaw from a drive along the rows (needs --row-spacing-mm).")
@click.option("--row-spacing-mm", type=Number(100, 3000, unit="mm"), help="With --from-video: distance between crop rows.")
@click.option("--every", "video_every", type=Count(1, 1000), default=3, show_default=True,
              help="With --from-video: use every Nth frame.")
@click.option("--start-frame", type=Count(0, 10**9), default=0, show_default=True, help="With --from-video: first frame.")
@click.option("--frames", "max_frames", type=Count(3, 10_000), default=60, show_default=True,
              help="With --from-video: frames for the row method.")
@click.option("--colmap/--no-colmap", "use_colmap", default=None,
              help="With --from-video: also reconstruct with pycolmap [default: when installed].")
@click.option("--speed-kmh", type=Number(0, 60, min_open=True, unit="km/h"),
              help="With --from-video: forward speed, for pycolmap's metric scale (else from the row spacing).")
@click.option("--focal-guess-px", type=Number(1, 100_000, unit="px"),
              help="With --from-video and no --calib: starting focal length [default: 1.2 x image width].")
@click.option("--accept-poor", is_flag=True, help="With --from-video: write the file even when the verdict is REDO.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--force", is_flag=True, help="Overwrite the output camera file.")
def mount(calib_path, out_path, height_mm, pitch_deg, roll_deg, yaw_deg, lateral_mm, forward_mm, ground_images, board,
          square, board_origin_mm, board_centre_mm, board_heading_deg, max_range_mm, from_video, row_spacing_mm,
          video_every, start_frame, max_frames, use_colmap, speed_kmh, focal_guess_px, accept_poor, quiet,
          force) -> None:
    """Put the camera's pose on the tractor into its camera file: measured, or solved from a board on the ground.

    Prints the mount, the ground footprint and mm per pixel at the near, centre and far image rows.

    \b
    Examples:
      cropline calibrate mount --calib calib/camera.yaml --height-mm 2500 --pitch-deg 30 --out cam_mounted.yaml
      cropline calibrate mount --calib calib/camera.yaml --ground-image board.png --board 9x6 --square 200mm \\
          --board-centre-mm 0,3000 --out cam_mounted.yaml
    """
    from cropline.calib.mount import GroundBoardPlacement, solve_mount_from_images, view_geometry, write_mount
    from cropline.geometry import CameraModel, CameraMount, load_camera_file

    if calib_path is None and not from_video:
        raise click.UsageError("--calib (the intrinsics) is required unless --from-video is given")
    camera = load_camera_file(calib_path, validate_view=False) if calib_path else None
    fmt = "opencv" if calib_path is None or Path(calib_path).read_bytes()[:5] == b"%YAML" else "ros"
    target = Path(out_path)
    if target.suffix.lower() not in (".yaml", ".yml"):
        raise InputError("a camera file is YAML: give a name ending in .yaml or .yml", path=target, field="--out")
    if target.exists() and not force:
        raise InputError("already exists; refusing to overwrite it", path=target,
                         hint="pass --force to replace it, or --out NEW.yaml")
    if calib_path and target.resolve() == Path(calib_path).resolve():
        raise InputError("is the input (--calib); it is never overwritten", path=target, field="--out")
    if from_video:
        if height_mm is not None or pitch_deg is not None or ground_images:
            raise click.UsageError("give one of measured values, --ground-image or --from-video")
        if row_spacing_mm is None:
            raise click.UsageError("--from-video needs --row-spacing-mm (the scale comes from it)")
        from cropline.calib.selfcal import calibrate_mount_from_video, print_from_video

        result = calibrate_mount_from_video(from_video, target, camera=camera, row_spacing_mm=row_spacing_mm,
                                            every=video_every, start=start_frame, max_frames=max_frames,
                                            use_colmap=use_colmap, speed_kmh=speed_kmh, focal_guess_px=focal_guess_px,
                                            fmt=fmt, force=True, progress=not quiet, accept_poor=accept_poor)
        print_from_video(result, click.echo)
        if result.written is None:
            raise click.ClickException("verdict is REDO: no camera file written (--accept-poor to write it anyway)")
        return
    std = None
    if ground_images:
        if height_mm is not None or pitch_deg is not None:
            raise click.UsageError("give either measured values (--height-mm/--pitch-deg) or --ground-image, not both")
        if not board or not square:
            raise click.UsageError("--ground-image needs --board and --square")
        origin, centre = board_origin_mm, board_centre_mm
        if (origin is None) == (centre is None):
            raise click.UsageError("give exactly one of --board-origin-mm and --board-centre-mm")
        b = _board(board, square)
        placement = (GroundBoardPlacement(origin, board_heading_deg) if origin is not None
                     else GroundBoardPlacement.from_centre(b, centre, board_heading_deg))
        solution = solve_mount_from_images(camera.intrinsics, list(ground_images), b, placement)
        mounted, std = solution.mount, solution.std
        note = (f"mount from a {b.cols}x{b.rows} ground board in {len(ground_images)} image(s): reprojection RMS "
                f"{solution.rms_px:.3f} px, pitch ± {std.pitch_deg:.3f} deg, height ± {std.height_mm:.1f} mm")
    else:
        if height_mm is None or pitch_deg is None:
            raise click.UsageError("give --height-mm and --pitch-deg (measured), or --ground-image with the board")
        try:
            mounted = CameraMount(height_mm, pitch_deg, roll_deg, yaw_deg, lateral_mm, forward_mm)
        except ValueError as exc:
            raise InputError(str(exc), field="mount") from None
        note = "mount from measured values"
    written = write_mount(camera, mounted, target, fmt=fmt, force=True, note=note)
    m = mounted
    pm = (lambda v, unit: f" ± {v:.2f}{unit}") if std is not None else (lambda v, unit: "")
    click.echo(f"mount: height {m.height_mm:.1f}{pm(std.height_mm if std else 0, '')} mm, "
               f"pitch {m.pitch_deg:.3f}{pm(std.pitch_deg if std else 0, '')}°, "
               f"roll {m.roll_deg:.3f}{pm(std.roll_deg if std else 0, '')}°, "
               f"yaw {m.yaw_deg:.3f}{pm(std.yaw_deg if std else 0, '')}°, "
               f"lateral {m.lateral_mm:.1f}{pm(std.lateral_mm if std else 0, '')} mm, "
               f"forward {m.forward_mm:.1f}{pm(std.forward_mm if std else 0, '')} mm")
    if ground_images:
        click.echo(f"ground board fit: reprojection RMS {solution.rms_px:.3f} px")
    fp, rows = view_geometry(CameraModel(camera.intrinsics, mounted), max_range_mm=max_range_mm)
    click.echo(f"footprint: near edge {fp.near_mm / 1000:.2f} m ahead, {fp.width_near_mm / 1000:.2f} m wide; far edge "
               f"{fp.far_mm / 1000:.2f} m{' (range limit)' if fp.far_clipped else ''}, "
               f"{fp.width_far_mm / 1000:.2f} m wide")
    for row in rows:
        click.echo(f"  {row.label:6s} row v={row.v_px:6.1f}: {row.forward_mm / 1000:6.2f} m ahead, "
                   f"{row.across_mm_per_px:.1f} mm/px across, {row.along_mm_per_px:.1f} mm/px along")
    click.echo(f"wrote {written}")
