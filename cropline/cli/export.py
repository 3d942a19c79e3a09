"""``cropline export``: a checkpoint → TensorRT-ready ONNX (or a TensorRT engine), checked against PyTorch."""

from __future__ import annotations

import click

from cropline.cli.types import IMG_SIZE, Count, Grid, Number


@click.command()
@click.argument("weights", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", type=click.Choice(["onnx", "engine"]), default="onnx", show_default=True,
              help="onnx, or a TensorRT engine (needs the tensorrt package: a Jetson or a CUDA machine).")
@click.option("--out", type=click.Path(dir_okay=False), default=None,
              help="Output file [default: beside WEIGHTS; engines get the TensorRT version in the name].")
@click.option("--img", "img_size", type=IMG_SIZE, default=None, help="Square input size [default: the training size].")
@click.option("--frame-size", "frame_wh", type=Grid(16, 16384), default=None,
              help="The camera's frame size: export a rectangular static input for it instead of a square (long "
                   "side --img, e.g. 856x480 at 416 -> 416x256: fewer padded pixels, the same boxes).")
@click.option("--opset", type=Count(13, 30), default=17, show_default=True, help="ONNX opset (>= 13).")
@click.option("--dynamic", is_flag=True, help="Symbolic batch/height/width (ONNX Runtime; not for static engines).")
@click.option("--half", is_flag=True, help="FP16 ONNX graph (engines are always built from the FP32 graph).")
@click.option("--simplify/--no-simplify", default=True, show_default=True, help="Fold constants, drop Identities.")
@click.option("--nms", "nms_in_graph", is_flag=True, help="Put TensorRT's EfficientNMS plugin in the graph.")
@click.option("--nms-conf", type=Number(0, 1), default=0.25, show_default=True, help="Score threshold of the in-graph NMS.")
@click.option("--nms-iou", type=Number(0, 1, min_open=True), default=0.45, show_default=True, help="IoU threshold of the in-graph NMS.")
@click.option("--max-det", type=Count(1, 100_000), default=300, show_default=True, help="Boxes kept by the in-graph NMS.")
@click.option("--exporter", type=click.Choice(["torchscript", "dynamo"]), default="torchscript", show_default=True,
              help="torch.onnx exporter (dynamo needs --opset 18).")
@click.option("--precision", type=click.Choice(["fp16", "fp32", "int8"]), default="fp16", show_default=True,
              help="Engine precision.")
@click.option("--calib-data", type=click.Path(exists=True), multiple=True,
              help="INT8 calibration images: a dataset YAML (val split), folders or files.")
@click.option("--calib-count", type=Count(1, 1_000_000), default=500, show_default=True, help="INT8 calibration images used.")
@click.option("--workspace", type=Number(0, 1024, min_open=True, unit="GiB"), default=2.0, show_default=True, help="TensorRT builder workspace (GiB).")
@click.option("--dla", "dla_core", type=Count(0, 7), default=None, help="Build for this DLA core (Xavier/Orin).")
@click.option("--check-images", type=click.Path(exists=True), multiple=True,
              help="Compare backends on these (files, folders, dataset YAML) [default: synthetic drone images].")
@click.option("--check-count", type=Count(1, 100_000), default=8, show_default=True, help="Images used by the check.")
@click.option("--no-check", is_flag=True, help="Skip the comparison against PyTorch.")
@click.option("--map-data", type=click.Path(exists=True, dir_okay=False), default=None,
              help="Dataset YAML: also report mAP of PyTorch, ONNX Runtime (and the engine) on its val split.")
@click.option("--force", is_flag=True, help="Replace existing output files.")
@click.option("--quiet", is_flag=True, help="Less output (no TensorRT build log).")
def export(weights, fmt, out, img_size, frame_wh, opset, dynamic, half, simplify, nms_in_graph, nms_conf, nms_iou, max_det,
           exporter, precision, calib_data, calib_count, workspace, dla_core, check_images, check_count, no_check,
           map_data, force, quiet) -> None:
    """Export WEIGHTS (.pt; for --format engine also .onnx) and check the result.

    The ONNX is static 1x3xHxW by default and carries its class names, strides, input size and letterbox rule.
    At the end, ONNX Runtime and OpenCV DNN are run against PyTorch on the same images and the max abs
    difference and box agreement after NMS are printed.

    \b
    Examples:
      cropline export weights/tia-yolov5n-maize.pt --img 640 --check-images datasets/maize_uav/data.yaml
      cropline export yolov5n-forward --img 416 --frame-size 856x480 --out forward_416x256.onnx
      cropline export weights/tia-yolov5n-maize.pt --format engine --precision fp16     # on the Jetson
      cropline export tia.onnx --format engine --precision int8 --calib-data datasets/maize_uav/data.yaml
    """
    from pathlib import Path

    from cropline.errors import CroplineError
    from cropline.export.checked import ExportRequest, export_model, resolve_check_images
    from cropline.export.nms_plugin import EfficientNmsConfig
    from cropline.export.onnx_export import OnnxExportConfig
    from cropline.export.tensorrt import EngineBuildConfig
    from cropline.resources import resolve_shipped

    weights = resolve_shipped("weights", weights, field="WEIGHTS")  # a file, or shipped weights by name
    nms = EfficientNmsConfig(nms_conf, nms_iou, max_det) if nms_in_graph else None
    frame_hw = (frame_wh[1], frame_wh[0]) if frame_wh else None
    onnx_config = OnnxExportConfig(img_size=img_size, frame_hw=frame_hw, opset=opset, dynamic=dynamic, half=half, simplify=simplify,
                                   nms=nms, exporter=exporter)
    calib = tuple(resolve_check_images(calib_data, calib_count)) if calib_data else ()
    engine_config = EngineBuildConfig(precision=precision, workspace_gib=workspace, calibration_images=calib,
                                      dla_core=dla_core)
    summary = export_model(weights, ExportRequest(fmt, onnx_config, engine_config), out, check=not no_check,
                           check_images=check_images, check_count=check_count, map_data=map_data, force=force,
                           progress=not quiet)
    size_mb = Path(summary.path).stat().st_size / 1e6
    click.echo(f"wrote {summary.path} ({size_mb:.1f} MB)")
    if summary.onnx is not None:
        meta = summary.onnx.metadata
        click.echo(f"  {meta.model}, {meta.precision}, input 1x3x{meta.input_hw[0]}x{meta.input_hw[1]}"
                   f"{' (dynamic)' if meta.dynamic else ''}, output {meta.output}, classes {list(meta.names)}")
        click.echo(f"  graph: {summary.onnx.graph.summary()}")
        if summary.onnx.simplify is not None:
            s = summary.onnx.simplify
            click.echo(f"  simplified: {s.nodes_before} -> {s.nodes_after} nodes")
    if summary.engine is not None:
        m = summary.engine.metadata
        click.echo(f"  engine: TensorRT {m.versions.get('tensorrt')}, {m.precision}, {m.versions.get('gpu')}, "
                   f"built in {summary.engine.seconds:.0f} s")
    if summary.check_source:
        click.echo(f"check on {summary.check_source}:")
    for report in summary.checks:
        click.echo(f"  {report.summary()}")
    for line in summary.skipped:
        click.echo(f"  skipped {line}")
    for backend, m in summary.accuracy.items():
        click.echo(f"  mAP on {map_data} val, {backend}: mAP@0.5 {m['map50']:.4f}, mAP@0.5:0.95 {m['map50_95']:.4f}, "
                   f"P {m['precision']:.3f} R {m['recall']:.3f}")
    # An FP32 graph must give PyTorch's boxes (up to NMS near-tie swaps, which are reported above); FP16 graphs
    # and engines are reported, not judged.
    exact = [r for r in summary.checks if r.reference == "torch"]
    if not half and any(not r.identical_up_to_ties for r in exact):
        raise CroplineError("the exported model's boxes differ from PyTorch's (see above)", path=summary.path)
