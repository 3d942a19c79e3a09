"""Deployment: ONNX export, TensorRT engines, inference backends and latency benchmarks.

    export_onnx(...)              checkpoint → self-describing, TensorRT-ready ONNX (:mod:`.onnx_export`)
    inspect_graph(...)            what a deployment target will choke on (:mod:`.inspect`)
    build_engine(...)             ONNX → TensorRT engine with FP16/INT8 (:mod:`.tensorrt`, needs ``tensorrt``)
    load_backend_detector(...)    any of those files → a :class:`~cropline.detect.base.Detector` (:mod:`.backends`)
    run_bench(...)                per-stage latency of the whole offset pipeline (:mod:`.bench`)

Nothing heavy is imported here; each module imports what it needs when it is used.
"""
