"""``cropline bench``: per-stage latency of the offset pipeline and model-only latency for one backend."""

from __future__ import annotations

import click

from cropline.cli.types import IMG_SIZE, Count


@click.command()
@click.option("--model", "model", required=True,
              help="A .pt/.onnx/.engine file, or an architecture name (yolov5n, tia-yolov5n, ...) with random weights.")
@click.option("--backend", type=click.Choice(["torch", "onnxruntime", "onnxruntime-cpu", "onnxruntime-cuda",
                                              "onnxruntime-tensorrt", "opencv", "tensorrt"]), default=None,
              help="Inference backend [default: by file type; .pt exported to ONNX on the fly for ONNX backends].")
@click.option("--img", "img_size", type=IMG_SIZE, default=640, show_default=True, help="Network input size (px).")
@click.option("--source", default="synthetic", show_default=True,
              help="A video file, or 'synthetic' (rendered forward-camera frames).")
@click.option("--calib", "camera_file", type=click.Path(dir_okay=False),
              default="calibration/d435_paper.yaml", show_default=True,
              help="Camera file (or a shipped one by name, from any folder); frames are fitted to its image size.")
@click.option("--frames", type=Count(1, 1_000_000), default=100, show_default=True, help="Timed pipeline frames.")
@click.option("--warmup", type=Count(0, 100_000), default=10, show_default=True, help="Untimed runs first.")
@click.option("--model-runs", type=Count(0, 1_000_000), default=100, show_default=True, help="Timed model-only runs (0: skip).")
@click.option("--threads", type=Count(1, 1024), default=None, help="CPU threads for the backend.")
@click.option("--no-spin", is_flag=True,
              help="ONNX Runtime threads sleep when idle (faster on a busy CPU; for torch set OMP_WAIT_POLICY=PASSIVE).")
@click.option("--model-only", is_flag=True, help="Skip the pipeline; time the network alone.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="runs/bench", show_default=True,
              help="Writes bench.json and bench.png here.")
@click.option("--force", is_flag=True, help="Replace an existing --out.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def bench(model, backend, img_size, source, camera_file, frames, warmup, model_runs, threads, no_spin, model_only,
          out_dir, force, quiet) -> None:
    """Time every stage of the offset pipeline (capture, preprocess, inference, NMS, projection, row fit,
    filter, hand-off) and the model alone; print p50/p90/p99/max and FPS with the machine's description.

    \b
    Examples:
      cropline bench --model weights/tia-yolov5n-maize.pt --backend onnxruntime --img 416 --threads 2
      cropline bench --model yolov5n --backend torch --source field.mp4 --frames 200 --out runs/bench_torch
      cropline bench --model tia.fp16.trt10.3.0.engine --backend tensorrt      # on the Jetson
    """
    from cropline.export.bench import BenchConfig, run_bench, write_bench
    from cropline.fileio import check_writable
    from cropline.geometry import load_camera_file

    check_writable(out_dir, force=force)
    from cropline.resources import find_shipped, resolve_shipped

    camera = load_camera_file(resolve_shipped("calibration", camera_file, field="--calib")).model()
    model = str(find_shipped("weights", model) or model)  # shipped weights by name; else a file or an architecture
    config = BenchConfig(backend=backend, img_size=img_size, frames=frames, warmup=warmup, model_runs=model_runs,
                         threads=threads, pipeline=not model_only, spin=not no_spin)
    report = run_bench(model, camera, config, source=source, progress=not quiet)
    path = write_bench(report, out_dir, force=force)
    click.echo(f"{report.model} on {report.backend} at {report.img_size} px, {report.source}")
    click.echo(f"machine: {report.machine.summary()}")
    click.echo(report.table())
    click.echo(f"-> {path}/bench.json, {path}/bench.png")
