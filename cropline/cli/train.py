"""``cropline train``: train a YOLOv5 / TIA-YOLOv5 detector on a dataset YAML (or resume a run)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import click

from cropline.cli.boundary import out_exists_ok
from cropline.cli.types import IMG_SIZE, Count, Device, Number
from cropline.engine.augment import AugmentConfig


@click.command()
@click.option("--data", type=click.Path(exists=True, dir_okay=False), help="Dataset YAML (YOLOv5 layout).")
@click.option("--model", "model_name", default="tia-yolov5n", show_default=True,
              help="Model name (see `cropline model list`).")
@click.option("--img", "img_size", type=IMG_SIZE, default=640, show_default=True, help="Square training size (px, multiple of 32).")
@click.option("--epochs", type=Count(1, 100_000), default=100, show_default=True)
@click.option("--batch", "batch_size", type=Count(1, 4096), default=16, show_default=True, help="Images per step over all ranks.")
@click.option("--nominal-batch", type=Count(1, 65_536), default=64, show_default=True, help="Accumulate gradients to this many images.")
@click.option("--optimizer", type=click.Choice(["SGD", "AdamW"]), default="SGD", show_default=True)
@click.option("--lr0", type=Number(0, 1, min_open=True), default=None, help="Initial learning rate [default: 0.01 SGD, 0.001 AdamW].")
@click.option("--lrf", type=Number(0, 1, min_open=True), default=0.01, show_default=True, help="Final learning rate as a fraction of lr0.")
@click.option("--schedule", type=click.Choice(["linear", "cosine"]), default="linear", show_default=True)
@click.option("--warmup-epochs", type=Number(0, 1000), default=3.0, show_default=True)
@click.option("--seed", type=Count(0, 2**31), default=0, show_default=True)
@click.option("--workers", type=Count(0, 64), default=2, show_default=True, help="Data-loading processes per rank.")
@click.option("--device", type=Device(allow_auto=True), default="auto", show_default=True, help="auto, cpu, cuda or cuda:N.")
@click.option("--val-every", type=Count(1, 100_000), default=1, show_default=True, help="Validate every N epochs (and after the last).")
@click.option("--checkpoint-every", type=Count(1, 100_000), default=50, show_default=True,
              help="Also save last.pt every N optimizer steps inside an epoch (0: at epoch ends only).")
@click.option("--cache/--no-cache", default=None, help="Keep resized images in RAM [default: if under 4 GiB].")
@click.option("--mosaic", type=Number(0, 1), default=AugmentConfig.mosaic, show_default=True, help="Mosaic probability.")
@click.option("--copy-paste", type=Number(0, 1), default=AugmentConfig.copy_paste, show_default=True,
              help="Probability of pasting plant pixels from another image.")
@click.option("--flipud", type=Number(0, 1), default=AugmentConfig.flipud, show_default=True, help="Vertical flip probability.")
@click.option("--motion-blur", type=Number(0, 1), default=AugmentConfig.motion_blur, show_default=True,
              help="Probability of a straight motion blur (cab video at speed).")
@click.option("--no-augment", is_flag=True, help="Turn every augmentation off.")
@click.option("--weights", "init_weights", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Start from this checkpoint (transfer): tensors whose name and shape match are copied.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/train", show_default=True)
@click.option("--force", is_flag=True, help="Replace the contents of a non-empty --out.")
@click.option("--resume", "resume_path", type=click.Path(exists=True, dir_okay=False),
              help="Continue the run of this last.pt exactly where it stopped (other options are ignored).")
@click.option("--quiet", is_flag=True, help="No progress bars.")
@out_exists_ok("resume_path")
def train(data, model_name, img_size, epochs, batch_size, nominal_batch, optimizer, lr0, lrf, schedule,
          warmup_epochs, seed, workers, device, val_every, checkpoint_every, cache, mosaic, copy_paste, flipud,
          motion_blur, no_augment, init_weights, out_dir, force, resume_path, quiet) -> None:
    """Train a detector; writes last.pt, best.pt, metrics.csv and curves.png to --out.

    \b
    Examples:
      cropline train --data runs/datasets/maize_uav/dataset.yaml --model tia-yolov5n --img 640 --epochs 100
      cropline train --resume runs/train/last.pt
      torchrun --nproc-per-node 2 -m cropline train --data data.yaml --model yolov5n --device cpu
    """
    from cropline.engine.train import TrainConfig, resume
    from cropline.engine.train import train as train_run

    if resume_path:
        result = resume(resume_path, progress=not quiet)
    else:
        if not data:
            raise click.UsageError("--data is required (or --resume)")
        augment = AugmentConfig.off() if no_augment else dataclasses.replace(
            AugmentConfig(), mosaic=mosaic, copy_paste=copy_paste, flipud=flipud, motion_blur=motion_blur)
        config = TrainConfig(
            data=str(Path(data).resolve()), model=model_name, img_size=img_size, epochs=epochs,
            batch_size=batch_size, nominal_batch=nominal_batch, optimizer=optimizer, lr0=lr0, lrf=lrf,
            schedule=schedule, warmup_epochs=warmup_epochs, seed=seed, workers=workers, device=device,
            val_every=val_every, checkpoint_every=checkpoint_every, cache="auto" if cache is None else cache,
            augment=augment, init_weights=str(Path(init_weights).resolve()) if init_weights else None)
        result = train_run(config, out_dir, force=force, progress=not quiet)
    if result.rank != 0:  # under torchrun only rank 0 reports
        return
    if result.final_metrics:
        m = result.final_metrics
        click.echo(f"epochs {result.epochs}: P {m['precision']:.3f} R {m['recall']:.3f} "
                   f"mAP@0.5 {m['mAP50']:.3f} mAP@0.5:0.95 {m['mAP50-95']:.3f}")
    click.echo(f"weights: {result.best} (best), {result.last} (last)")
