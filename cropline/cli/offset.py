"""``cropline offset``: a field video (or camera) in, the implement's lateral offset per frame out."""

from __future__ import annotations

import click

from cropline.cli.types import IMG_SIZE, Count, Number
from cropline.record.endpoint import HostPort
from cropline.rows.fit import FIT_METHODS
from cropline.rows.ground_map import DEFAULT_LENGTH_MM


@click.command()
@click.argument("source")
@click.option("--calib", "calib_path", default=None, type=click.Path(dir_okay=False),
              help="Camera file with intrinsics and mount (see calibration/). Without it: image-space mode.")
@click.option("--hfov-deg", type=Number(1, 179, unit="deg"), default=None,
              help="Image-space mode: horizontal field of view, to report heading (else heading is NaN).")
@click.option("--eval-v-frac", type=Number(0.05, 1.0), default=0.9, show_default=True,
              help="Image-space mode: image row (fraction of the height) where the offset is measured.")
@click.option("--detector", "detector_spec", default="classical", show_default=True,
              help="classical[:exg|exgr|hsv], forward (the shipped cab-camera model), drone (the shipped maize_uav "
                   "model), or trained weights (.pt, .onnx, .engine).")
@click.option("--work-scale", type=Number(0.1, 1.0), default=1.0, show_default=True,
              help="Classical detector: segment a copy of each frame resized by this factor and map the plants "
                   "back (0.5: about 1.4x the frames per second on one core; other detections, accuracy measured in "
                   "docs/performance.md). 1: the full frame.")
@click.option("--fit", "fit_method", type=click.Choice(FIT_METHODS), default="joint", show_default=True,
              help="Row fit on the ground plane.")
@click.option("--anchor", type=click.Choice(["mask", "bottom", "center"]), default="mask", show_default=True,
              help="Plant point: the mask's thickest point (classical detector; else box bottom), box bottom-centre "
                   "on the ground, or box centre (the paper's Eq. 5-6) at --point-height-mm.")
@click.option("--point-height-mm", type=Number(0, 2000, unit="mm"), default=None,
              help="Height above the ground of the mask/centre plant point [default: half the plants' height, "
                   "measured from their boxes].")
@click.option("--height-estimator", type=click.Choice(["rows", "boxes"]), default="rows", show_default=True,
              help="Plant point height: rows (the height that keeps the fitted rows at the known spacing) or boxes "
                   "(from the boxes' shape); ignored with --point-height-mm.")
@click.option("--curvature/--no-curvature", default=True, show_default=True,
              help="Let the row fit use a shared curvature when the data support it (model selection).")
@click.option("--filter", "filter_kind", type=click.Choice(["adaptive", "fixed"]), default="adaptive",
              show_default=True, help="adaptive: IMM of motion models with noise estimated online; fixed: one "
                                      "Kalman model with fixed noise.")
@click.option("--row-spacing-mm", type=Number(100, 3000, unit="mm"), default=600.0, show_default=True, help="Distance between crop rows.")
@click.option("--implement-forward-mm", type=Number(-50_000, 50_000, unit="mm"), default=None,
              help="Implement's forward position in the tractor frame (default: from the camera file, else 0).")
@click.option("--implement-lateral-mm", type=Number(-10_000, 10_000, unit="mm"), default=None, help="Implement's lateral position.")
@click.option("--speed-kmh", type=Number(0, 60, unit="km/h"), default=None, help="Forward speed, for the filter and delay compensation.")
@click.option("--yaw-log", "yaw_log_path", type=click.Path(dir_okay=False, exists=True), default=None,
              help="With --calib and --speed-kmh: a CSV of the tractor's turn on the video's clock (time_s and "
                   "yaw_rate_dps from a gyro, or heading_deg from an INS/GNSS), for the ground map: plant points "
                   "carried behind the view and fitted with each frame's (see docs/rows.md).")
@click.option("--yaw-stream", "yaw_stream_spec", default=None, metavar="LINK",
              help="Instead of --yaw-log, for a live source (a camera, or --play-live): a gyro's yaw rate streamed "
                   "live, one number per line in deg/s (positive turning right), from udp:HOST:PORT (listened on) "
                   "or serial:PORT[@BAUD]; timed on arrival (see cropline.offset.motion).")
@click.option("--ground-map-m", type=Number(0.1, 50, unit="m"), default=DEFAULT_LENGTH_MM / 1000.0,
              show_default=True,
              help="With --calib and --speed-kmh: how far behind the view's near edge the ground map keeps plant "
                   "points. The map turns with --yaw-log / --yaw-stream when given, else by the plants two frames "
                   "both saw.")
@click.option("--no-ground-map", is_flag=True,
              help="Fit each frame on its own plants only (no ground map; see docs/rows.md).")
@click.option("--fps", type=Number(0.1, 1000, unit="Hz"), default=None, help="Frame rate for image folders (or to override a video's).")
@click.option("--max-frames", type=Count(1, 10**9), default=None, help="Stop after this many frames.")
@click.option("--conf", type=Number(0, 1), default=None, help="Detection confidence threshold for YOLO detectors.")
@click.option("--img", "--img-size", "img_size", type=IMG_SIZE, default=None, help="Network input size for YOLO detectors.")
@click.option("--send", "send_spec", default=None,
              help="Hand offsets to the controller: serial:/dev/ttyUSB0@115200, udp:HOST:PORT.")
@click.option("--delay-comp/--no-delay-comp", default=False, show_default=True,
              help="Send the view-centre offset with the paper's Eq. 12 wait instead of the implement offset now.")
@click.option("--gt", "gt_csv", type=click.Path(dir_okay=False, exists=True), default=None,
              help="Ground-truth CSV of a synthetic drive, drawn in the plot.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False), help="Output folder.")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--no-video", is_flag=True, help="Skip the annotated video (faster).")
@click.option("--play-live", "play_fps", type=Number(0.1, 1000, unit="Hz"), default=None, metavar="FPS",
              help="Play a video file as a live camera at FPS: newest frame first, late frames dropped and counted.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
@click.option("--check-mount", is_flag=True,
              help="With --calib: re-estimate the mount from the rows every 15th frame and warn when it has drifted "
                   "beyond the calibration's uncertainty (mount_check.csv; see docs/selfcal.md).")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), default=None,
              help="Also log the run as MCAP (camera, annotations, offsets, calibration; Foxglove schemas), "
                   "written as it goes; see docs/mcap.md.")
@click.option("--log-every", type=Count(1, 10_000), default=1, show_default=True, metavar="N",
              help="Camera frames and annotations of every N-th frame in --log/--foxglove (offsets: every frame).")
@click.option("--log-quality", type=Count(1, 100), default=75, show_default=True, help="JPEG quality of logged frames.")
@click.option("--foxglove", "foxglove_at", type=HostPort(), default=None,
              help="Serve the same channels live to Foxglove (WebSocket) at [HOST:]PORT (host 127.0.0.1).")
@click.option("--serve", "serve_at", type=HostPort(), default=None,
              help="Serve the cab display web page at [HOST:]PORT (host 127.0.0.1; port 0: a free one).")
@click.option("--serve-public", is_flag=True,
              help="Allow --serve/--foxglove on a non-loopback address (no authentication: a warning is printed).")
def offset(source: str, calib_path: str | None, work_scale: float, height_estimator: str, curvature: bool, filter_kind: str, hfov_deg: float | None, eval_v_frac: float, detector_spec: str, fit_method: str, anchor: str, point_height_mm: float | None, row_spacing_mm: float,
           implement_forward_mm: float | None, implement_lateral_mm: float | None, speed_kmh: float | None,
           fps: float | None, max_frames: int | None, conf: float | None, img_size: int | None,
           send_spec: str | None, delay_comp: bool, gt_csv: str | None, out_dir: str, force: bool, no_video: bool,
           play_fps: float | None, quiet: bool, log_path: str | None = None, log_every: int = 1,
           log_quality: int = 75, foxglove_at: tuple[str, int] | None = None, serve_at: tuple[str, int] | None = None,
           serve_public: bool = False, check_mount: bool = False, yaw_log_path: str | None = None,
           ground_map_m: float = DEFAULT_LENGTH_MM / 1000.0, yaw_stream_spec: str | None = None,
           no_ground_map: bool = False) -> None:
    """Lateral offset of the implement from the centre crop row, frame by frame.

    SOURCE is a video file, a folder of images, a camera index (0) or realsense[:SERIAL].
    Writes offsets.csv, annotated.mp4, offset_plot.png and summary.json into --out.
    Positive offset: the implement is right of the row (shift left).

    With --calib the plants are projected onto the ground and the rows fitted there (millimetres at the
    implement). Without it the rows are found in the image and scaled by the known --row-spacing-mm at the
    --eval-v-frac image row (see cropline.offset.image_space).

    \b
    Example:
      cropline synth video --out drive/ --speed-kmh 1.56
      cropline offset drive/drive.mp4 --calib drive/camera.yaml --gt drive/ground_truth.csv --out run/
    """
    from pathlib import Path

    from cropline.detect.factory import build_detector
    from cropline.geometry import load_camera_file
    from cropline.offset.image_space import ImageSpaceConfig
    from cropline.offset.pipeline import PipelineConfig
    from cropline.offset.run import calibrated_pipeline, image_space_pipeline, run_offset
    from cropline.rows.fit import RowFitConfig
    from cropline.sources import open_source

    if gt_csv is not None:  # a bad truth fails now, not after an hour of frames
        from cropline.eval.offset_eval import read_ground_truth_csv

        read_ground_truth_csv(gt_csv)
    speed_mps = None if speed_kmh is None else speed_kmh / 3.6
    detector = build_detector(detector_spec, conf=conf, img_size=img_size, work_scale=work_scale)
    camera = None
    if calib_path is not None:
        from cropline.resources import find_shipped

        camera = load_camera_file(find_shipped("calibration", calib_path) or calib_path)  # a file or a shipped name
        camera.model()  # a camera without a mount fails here, before any frame is read
        imp_x, imp_y = camera.implement_xy_tractor_mm
    else:
        imp_x, imp_y = 0.0, 0.0
    implement = (imp_x if implement_lateral_mm is None else implement_lateral_mm,
                 imp_y if implement_forward_mm is None else implement_forward_mm)
    yaw_rates = None
    gyro = yaw_log_path is not None or yaw_stream_spec is not None
    # the ground map needs the ground plane and the distance; its turn from the gyro, else from the plants
    mapped = camera is not None and speed_mps is not None and not no_ground_map
    if gyro and no_ground_map:
        raise click.UsageError("--yaw-log / --yaw-stream turn the ground map, which --no-ground-map turns off")
    if yaw_log_path is not None and yaw_stream_spec is not None:
        raise click.UsageError("--yaw-log and --yaw-stream are two sources of the same turn: give one")
    for given, name in ((yaw_log_path, "--yaw-log"), (yaw_stream_spec, "--yaw-stream")):
        if given is not None and (camera is None or speed_mps is None):
            raise click.UsageError(f"{name} needs --calib and --speed-kmh (the ground map is carried on the ground "
                                   "plane by the speed and the turn)")
    if yaw_log_path is not None:  # checked before any frame is read
        from cropline.offset.motion import YawRates, read_yaw_log

        yaw_rates = YawRates(read_yaw_log(yaw_log_path))
    run_config = {"detector": detector_spec, "work_scale": work_scale, "row_spacing_mm": row_spacing_mm,
                  "speed_mps": speed_mps, "implement_xy_tractor_mm": list(implement)}
    if camera is not None:
        from cropline.offset.filter import FilterConfig

        config = PipelineConfig(fit_method=fit_method, anchor=anchor, point_height_mm=point_height_mm,
                                row=RowFitConfig(row_spacing_mm=row_spacing_mm, fit_curvature=curvature),
                                filter=FilterConfig(adaptive=filter_kind == "adaptive"),
                                height_estimator=height_estimator, implement_xy_tractor_mm=implement,
                                speed_mps=speed_mps,
                                ground_map_mm=ground_map_m * 1000.0 if mapped else 0.0,
                                ground_map_yaw="gyro" if gyro else "points")
        factory = calibrated_pipeline(camera, detector, config)
        run_config.update(mode="ground-plane", camera=calib_path, fit_method=fit_method, anchor=anchor,
                          height_estimator=height_estimator, curvature=curvature, filter=filter_kind,
                          yaw_log=yaw_log_path, yaw_stream=yaw_stream_spec,
                          ground_map_m=ground_map_m if mapped else None,
                          ground_map_turn=("gyro" if gyro else "plants") if mapped else None)
    else:
        from cropline.offset.filter import FilterConfig

        factory = image_space_pipeline(detector, ImageSpaceConfig(
            row_spacing_mm=row_spacing_mm, eval_v_frac=eval_v_frac, hfov_deg=hfov_deg,
            filter=FilterConfig(adaptive=filter_kind == "adaptive")))
        run_config.update(mode="image-space", eval_v_frac=eval_v_frac, hfov_deg=hfov_deg, filter=filter_kind)
        click.echo("no --calib: image-space mode (rows in the image, scaled by the row spacing)", err=True)
    src = open_source(source, fps=fps, max_frames=max_frames)
    if yaw_stream_spec is not None:
        from cropline.control.transport import open_listener
        from cropline.offset.motion import YawStream

        try:  # the source is open: closed again when the stream cannot be had
            if not (getattr(src, "live", False) or play_fps is not None):
                raise click.UsageError("--yaw-stream times the rates on arrival, so it needs a live source (a "
                                       "camera, or --play-live FPS); for a recording give its --yaw-log")
            yaw_rates = YawStream(open_listener(yaw_stream_spec, field="--yaw-stream"))
        except BaseException:
            src.close()
            raise
    send = None
    transport = None
    if send_spec:
        from cropline.control.transport import open_transport
        from cropline.offset.handoff import HandOff

        transport = open_transport(send_spec)
        lookahead = 0.0
        if camera is not None:
            from cropline.geometry.footprint import exact_footprint

            fp = exact_footprint(camera.model())
            view_centre_mm = 0.5 * (fp.near_mm + min(fp.far_mm, fp.near_mm + 8000.0))
            lookahead = max(view_centre_mm - implement[1], 0.0)
        send = HandOff(transport, speed_mps=speed_mps, delay_compensation=delay_comp,
                       view_lookahead_mm=lookahead, implement_xy_tractor_mm=implement)
    click.echo(f"{src.description}; detector {detector_spec}" + (f", fit {fit_method}" if camera else ""), err=True)
    if check_mount and camera is None:
        raise click.UsageError("--check-mount needs --calib (it checks the calibrated mount)")
    from cropline.record.watchers import build_observers

    observers = build_observers(log=log_path, log_every=log_every, log_quality=log_quality, foxglove=foxglove_at,
                                serve=serve_at, serve_public=serve_public, handoff_stats=getattr(send, "stats", None),
                                echo=lambda line: click.echo(line, err=True))
    if check_mount:
        from cropline.calib.selfcal import MountCheck, calibration_std_from_metadata

        observers = [*observers, MountCheck(row_spacing_mm, calibration_std_from_metadata(camera.metadata))]
    try:
        summary = run_offset(src, factory, Path(out_dir), run_config=run_config, implement_xy_tractor_mm=implement,
                             force=force, write_video=not no_video, max_frames=max_frames, send=send,
                             progress=not quiet, ground_truth_csv=Path(gt_csv) if gt_csv else None,
                             play_fps=play_fps, observers=observers, yaw_rates=yaw_rates)
    finally:
        for obs in observers:  # servers stop here too when the run failed before its first frame
            getattr(obs, "stop", lambda: None)()
        if transport is not None:
            transport.close()
        getattr(yaw_rates, "close", lambda: None)()
    for warning in summary.warnings:
        click.echo(f"warning: {warning}", err=True)
    states = ", ".join(f"{k} {v}" for k, v in sorted(summary.states.items()))
    click.echo(f"{summary.frames} frames: {states}")
    if summary.offset_mean_mm == summary.offset_mean_mm:
        heading = (f"heading mean {summary.heading_mean_deg:+.2f} deg" if summary.heading_mean_deg == summary.heading_mean_deg
                   else "heading n/a (no calibration)")
        click.echo(f"offset mean {summary.offset_mean_mm:+.1f} mm, std {summary.offset_std_mm:.1f} mm, "
                   f"frame-to-frame jitter {summary.offset_jitter_mm:.2f} mm; {heading}")
    total = summary.latency_ms.get("total", {})
    if total:
        click.echo(f"latency per frame: p50 {total['p50']:.1f} ms, p99 {total['p99']:.1f} ms")
    if summary.mode == "live":
        click.echo(f"live: {summary.frames} frames processed, {summary.frames_dropped} dropped")
    cap = summary.latency_ms.get("capture_to_handoff", {})
    if cap:
        click.echo(f"capture to hand-off: p50 {cap['p50']:.1f} ms, p99 {cap['p99']:.1f} ms")
    if send is not None:
        stats = summary.handoff or {"sent": transport.stats.sent, "dropped": transport.stats.dropped}
        click.echo(f"hand-off {send_spec}: " + ", ".join(f"{k} {v}" for k, v in stats.items()
                                                          if isinstance(v, (int, float))))
    for name, path in summary.outputs.items():
        click.echo(f"{name}: {path}")
    if summary.exit_code:
        raise SystemExit(summary.exit_code)
