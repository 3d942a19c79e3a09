"""Inference backends behind one interface, and the detector that runs any of them (the runtime side).

Modules: :mod:`.base` (the interface), :mod:`.torch_backend`, :mod:`.onnxruntime_backend`, :mod:`.opencv_backend`,
:mod:`.tensorrt_backend` (loading and running an engine), :mod:`.metadata` (what a model file says about itself),
:mod:`.detector` (:class:`BackendDetector`, :func:`open_backend`, :func:`load_backend_detector`). Producing and
checking the files (ONNX export, parity, engine *building*) is :mod:`cropline.export`, which imports from here,
never the other way round.

    detector = load_backend_detector("tia.onnx", backend="onnxruntime", threads=2)
    detections = detector(image_bgr)

Every backend maps the same input to the same output:

    (1, 3, H, W) float32 RGB in [0, 1]  →  (1, N, 5 + nc) float32  (cx, cy, w, h input px, objectness, class probs)

and :class:`BackendDetector` wraps it between the *shared* pre- and post-processing of :mod:`cropline.detect.nms`
(``letterbox`` → ``to_input_array`` → backend → ``postprocess``), so PyTorch, ONNX Runtime, OpenCV DNN and TensorRT
differ only in the arithmetic of the network itself. Backends:

========================  ============================================================================
``torch``                 the checkpoint through :class:`cropline.detect.yolo.YoloDetector` (``channels_last``)
``onnxruntime``           ONNX Runtime; the CUDA execution provider when installed, else CPU
``onnxruntime-cpu/-cuda``  one execution provider explicitly
``onnxruntime-tensorrt``  ONNX Runtime's TensorRT execution provider (FP16, engine cache beside the ONNX)
``opencv``                ``cv2.dnn`` (CPU; CUDA target when OpenCV was built with it)
``tensorrt``              a ``.engine`` built by :mod:`cropline.export.tensorrt` (needs ``tensorrt``)
========================  ============================================================================

Zero-copy: ONNX Runtime runs through an I/O binding whose input is the caller's array and whose output is a buffer
allocated once per session (so :meth:`InferenceBackend.run`'s result is overwritten by the next call — copy it to
keep it); torch wraps the array with ``torch.from_numpy``. Threads: ``threads`` sets ONNX Runtime's intra-op pool
for that session; for torch and OpenCV it sets the process-wide pool (``torch.set_num_threads``,
``cv2.setNumThreads``), which is the only knob they have.
"""

from cropline.detect.backends.base import BACKENDS, InferenceBackend, NmsGraphOutput
from cropline.detect.backends.detector import (
    BackendDetector,
    load_backend_detector,
    onnx_metadata,
    open_backend,
    resolve_backend_name,
)
from cropline.detect.backends.metadata import ExportMetadata, LetterboxRule

__all__ = ["BACKENDS", "BackendDetector", "ExportMetadata", "InferenceBackend", "LetterboxRule", "NmsGraphOutput",
           "load_backend_detector", "onnx_metadata", "open_backend", "resolve_backend_name"]
