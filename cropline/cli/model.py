"""``cropline model``: list the registered detectors and report their size and cost."""

from __future__ import annotations

from pathlib import Path

import click

from cropline.cli.types import IMG_SIZE, Count


@click.group()
def model() -> None:
    """Detection models (YOLOv5, TIA-YOLOv5): list and inspect."""


@model.command("list")
def list_() -> None:
    """List the model names that --model accepts.

    \b
    Example:
      cropline model list
    """
    from cropline.models.yolo import list_models

    for name in list_models():
        click.echo(name)


@model.command()
@click.argument("name_or_weights")
@click.option("--img", "img_size", type=IMG_SIZE, default=640, show_default=True, help="Square input size (px) for GFLOPs.")
@click.option("--nc", "num_classes", type=Count(1, 10_000), default=1, show_default=True,
              help="Classes, for a model name (a checkpoint has its own).")
def info(name_or_weights: str, img_size: int, num_classes: int) -> None:
    """Parameters and GFLOPs of a model name or a trained checkpoint (.pt).

    \b
    Examples:
      cropline model info tia-yolov5n --img 640
      cropline model info yolov5s --nc 80
      cropline model info weights/tia-yolov5n-maize.pt
    """
    from cropline.models.checkpoint import load_model
    from cropline.models.info import model_info
    from cropline.models.yolo import build_model

    path = Path(name_or_weights)
    if path.suffix == ".pt" or path.is_file():
        net, spec = load_model(path, img_size)
        name = f"{spec.name} ({path.name}, classes {', '.join(spec.names)})"
    else:
        net = build_model(name_or_weights, num_classes=num_classes, img_size=img_size)
        name = name_or_weights
    click.echo(model_info(net, name, img_size).summary())


@model.command()
@click.argument("src", type=click.Path(exists=True, dir_okay=False))
@click.argument("dst", type=click.Path(dir_okay=False))
@click.option("--half/--no-half", default=True, show_default=True, help="Store the weights as float16.")
@click.option("--force", is_flag=True, help="Replace an existing DST.")
def strip(src: str, dst: str, half: bool, force: bool) -> None:
    """Copy a checkpoint without its trainer state (and in float16) for shipping.

    \b
    Example:
      cropline model strip runs/train/best.pt weights/tia-yolov5n-maize.pt
    """
    from cropline.models.checkpoint import strip_checkpoint

    out = strip_checkpoint(src, dst, half=half, force=force)
    click.echo(f"{out} ({out.stat().st_size / 1e6:.1f} MB)")
