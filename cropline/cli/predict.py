"""``cropline predict``: detect seedlings in images, folders and videos with a trained checkpoint."""

from __future__ import annotations

import click

from cropline.cli.types import IMG_SIZE, Count, Device, Grid, Number


@click.command()
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True))
@click.option("--weights", required=True, type=click.Path(dir_okay=False),
              help="Checkpoint (.pt), or shipped weights by name or role (yolov5n-maize, forward, drone).")
@click.option("--img", "img_size", type=IMG_SIZE, default=None, help="Input size [default: the training size].")
@click.option("--conf", "conf_threshold", type=Number(0, 1), default=0.25, show_default=True, help="Lowest score kept.")
@click.option("--iou", "iou_threshold", type=Number(0, 1, min_open=True), default=0.45, show_default=True, help="NMS IoU (class-aware).")
@click.option("--max-det", type=Count(1, 100_000), default=300, show_default=True, help="At most this many boxes per image.")
@click.option("--classes", type=Count(0, 10_000), multiple=True, help="Keep only these class ids (repeatable).")
@click.option("--nms", "nms_backend", type=click.Choice(["auto", "numpy", "opencv", "torch"]), default="auto",
              show_default=True, help="Exact greedy NMS, the same boxes from each: numpy (vectorised), opencv "
              "(cv2.dnn.NMSBoxesBatched), auto (opencv up to 1,024 candidates, numpy above: the faster), torch "
              "(alias of numpy).")
@click.option("--device", type=Device(), default="cpu", show_default=True)
@click.option("--save-txt/--no-save-txt", default=True, show_default=True, help="YOLO txt per image (+ conf).")
@click.option("--save-json/--no-save-json", default=True, show_default=True, help="detections.json (COCO results) and predictions.json (boxes, sources, names).")
@click.option("--save-images/--no-save-images", default=True, show_default=True, help="Annotated images/videos.")
@click.option("--slice", "slice_mode", type=click.Choice(["auto", "on", "off"]), default="auto", show_default=True,
              help="Cut images much larger than the training images into tiles of their size, detect per tile "
                   "and stitch (auto: when larger than 1.5x a training image).")
@click.option("--slice-px", type=Grid(32, 100_000, metavar="WxH"), default=None,
              help="Tile size for --slice [default: the training images' median size, from the checkpoint].")
@click.option("--augment", is_flag=True,
              help="Test-time flips: also detect on the left-right and up-down flipped input, one NMS over all "
                   "(3x the network time; lowered the drone model's val per-plot count error 2.70 -> 2.40).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/predict", show_default=True)
@click.option("--force", is_flag=True, help="Replace an existing --out.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def predict(sources, weights, img_size, conf_threshold, iou_threshold, max_det, classes, nms_backend, device,
            save_txt, save_json, save_images, slice_mode, slice_px, augment, out_dir, force, quiet) -> None:
    """Run a detector on images, folders and videos; write boxes and annotated copies to --out.

    \b
    Example:
      cropline predict field.jpg plots/ drive.mp4 --weights weights/tia-yolov5n-maize.pt --conf 0.3 --out runs/p
    """
    from cropline.detect.nms import NmsConfig
    from cropline.detect.yolo import AUGMENT_FLIPS, YoloDetector
    from cropline.engine.predict import predict_sources

    nms = NmsConfig(conf_threshold=conf_threshold, iou_threshold=iou_threshold, max_det=max_det,
                    classes=tuple(classes) or None, backend=nms_backend)
    from cropline.resources import resolve_shipped

    weights = resolve_shipped("weights", weights, field="--weights")
    detector = YoloDetector.from_checkpoint(weights, img_size=img_size, nms=nms, device=device,
                                            augment=AUGMENT_FLIPS if augment else ())
    from cropline.detect.sliced import SlicedDetector, slicing_tile_px

    tile = slicing_tile_px(weights, slice_mode, tuple(slice_px) if slice_px else None)
    if tile is not None:
        detector = SlicedDetector(detector, tile, mode=slice_mode)
    summary = predict_sources(detector, sources, out_dir, save_txt=save_txt, save_json=save_json,
                              save_images=save_images, force=force, progress=not quiet)
    click.echo(f"{summary.images} images, {summary.frames} video frames, {summary.detections} boxes -> "
               f"{summary.out_dir}")
