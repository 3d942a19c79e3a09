"""``cropline val``: mAP, P/R and (for point-labelled images) counting errors of a trained checkpoint."""

from __future__ import annotations

import click

from cropline.cli.types import IMG_SIZE, Count, Device, Grid, Number


@click.command()
@click.option("--weights", required=True,
              help="Checkpoint (.pt), or shipped weights by name or role (yolov5n-maize, forward, drone).")
@click.option("--data", required=True, type=click.Path(exists=True, dir_okay=False), help="Dataset YAML.")
@click.option("--split", default="val", show_default=True, help="Split to evaluate (train, val, test, …).")
@click.option("--img", "img_size", type=IMG_SIZE, default=None, help="Input size [default: the training size].")
@click.option("--batch", "batch_size", type=Count(1, 4096), default=16, show_default=True)
@click.option("--conf", "conf_threshold", type=Number(0, 1), default=0.001, show_default=True, help="Lowest score kept for mAP.")
@click.option("--iou", "iou_threshold", type=Number(0, 1, min_open=True), default=0.6, show_default=True, help="NMS IoU.")
@click.option("--max-det", type=Count(1, 100_000), default=300, show_default=True)
@click.option("--count-conf", type=Number(0, 1), default=0.25, show_default=True, help="Score above which a box counts as a plant.")
@click.option("--count-iou", type=Number(0, 1, min_open=True), default=0.45, show_default=True, help="NMS IoU for counting (as in predict).")
@click.option("--per-source", is_flag=True,
              help="Also count plants per source plot, tiles stitched back (needs tiles.csv + counts.csv).")
@click.option("--plots", is_flag=True, help="With --out: also draw the F1 curve and a mosaic of predictions.")
@click.option("--slice", "slice_mode", type=click.Choice(["auto", "on", "off"]), default="auto", show_default=True,
              help="Cut images much larger than the training images into tiles like them, detect per tile, stitch "
                   "(auto: when an image is over 1.5x a training image along an axis).")
@click.option("--slice-px", type=Grid(32, 100_000, metavar="WxH"), default=None,
              help="Tile size for --slice [default: the training images' median size, from the checkpoint].")
@click.option("--augment", is_flag=True,
              help="Test-time flips: also detect on the left-right and up-down flipped input, one NMS over all "
                   "(3x the network time; lowered the drone model's val per-plot count error 2.70 -> 2.40).")
@click.option("--device", type=Device(), default="cpu", show_default=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Write metrics.json, pr_curve.png and counts CSVs here (--plots: f1_curve.png, predictions.jpg).")
@click.option("--force", is_flag=True, help="Replace an existing --out.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def val(weights, data, split, img_size, batch_size, conf_threshold, iou_threshold, max_det, count_conf, count_iou,
        per_source, plots, slice_mode, slice_px, augment, device, out_dir, force, quiet) -> None:
    """Evaluate a checkpoint on a dataset split.

    \b
    Example:
      cropline val --weights weights/tia-yolov5n-maize.pt --data runs/datasets/maize_uav/dataset.yaml \\
        --split test --per-source --plots --out runs/val
    """
    from cropline.detect.nms import NmsConfig
    from cropline.detect.yolo import AUGMENT_FLIPS
    from cropline.engine.val import run_val
    from cropline.resources import resolve_shipped

    weights = resolve_shipped("weights", weights, field="--weights")
    nms = NmsConfig(conf_threshold=conf_threshold, iou_threshold=iou_threshold, max_det=max_det)
    count_nms = NmsConfig(conf_threshold=count_conf, iou_threshold=count_iou, max_det=max_det)
    report = run_val(weights, data, split=split, img_size=img_size, batch_size=batch_size, nms=nms,
                     count_nms=count_nms, per_source=per_source, figures=plots, device=device, out_dir=out_dir, force=force,
                     progress=not quiet, slice_mode=slice_mode, slice_px=slice_px,
                     augment=AUGMENT_FLIPS if augment else ())
    d = report.result.detection
    if report.sliced_tile_px is not None:
        tw, th = report.sliced_tile_px
        click.echo(f"sliced: images detected in {tw}x{th} tiles and stitched (--slice off to letterbox them whole)")
    click.echo(f"{split}: {d.num_images} images, {int(d.num_targets.sum())} boxes: P {d.precision:.3f} "
               f"R {d.recall:.3f} mAP@0.5 {d.map50:.3f} mAP@0.5:0.95 {d.map50_95:.3f}")
    c = report.result.counting
    if c is not None:
        click.echo(f"counting (conf >= {count_conf:g}, NMS IoU {count_iou:g}, {len(c.keys)} images): "
                   f"MAE {c.mae:.2f} RMSE {c.rmse:.2f} bias {c.bias:+.2f} plants/image; "
                   f"point hits P {c.hit_precision:.3f} R {c.hit_recall:.3f}")
    p = report.plots
    if p is not None:
        click.echo(f"per plot ({len(p.plots)} plots, tiles stitched): MAE {p.mae:.2f} RMSE {p.rmse:.2f} "
                   f"bias {p.bias:+.2f} plants/plot")
    if report.out_dir is not None:
        click.echo(f"report: {report.out_dir}")
