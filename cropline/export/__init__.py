"""Deployment tooling: produce and check model files (ONNX export, TensorRT engine builds, parity) and benchmark.

    export_onnx(...)              checkpoint → self-describing, TensorRT-ready ONNX (:mod:`.onnx_export`)
    inspect_graph(...)            what a deployment target will choke on (:mod:`.inspect`)
    build_engine(...)             ONNX → TensorRT engine with FP16/INT8 (:mod:`.tensorrt`, needs ``tensorrt``)
    run_bench(...)                per-stage latency of the whole offset pipeline (:mod:`.bench`)

Running those files (ONNX Runtime, OpenCV DNN, TensorRT, torch) is the runtime's job:
:mod:`cropline.detect.backends` (``load_backend_detector``). This package imports from there, never the other way.

Nothing heavy is imported here; each module imports what it needs when it is used.
"""
