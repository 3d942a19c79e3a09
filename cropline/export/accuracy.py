"""mAP of any backend on a dataset split, with the trainer's own evaluator — FP32 vs FP16/INT8 engines, ORT vs torch.

:func:`cropline.engine.evaluate.validate` runs a torch module over a validation loader. :class:`BackendModule`
makes any :class:`~cropline.detect.backends.InferenceBackend` look like one (image by image, batch 1, as the static
graphs need), so every backend is scored by the same data pipeline, NMS and COCO 101-point evaluator as
``cropline val``:

    a = backend_metrics("tia.onnx", "datasets/maize_uav/data.yaml", backend="onnxruntime")
    b = backend_metrics("tia.fp16.trt10.3.0.engine", "datasets/maize_uav/data.yaml", backend="tensorrt")
    print(b.detection.map50 - a.detection.map50)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cropline.errors import ConfigError


def _module(backend):
    import torch

    class BackendModule(torch.nn.Module):
        """``(B, 3, S, S)`` float tensor in [0, 1] → ``(B, N, 5 + nc)``, one backend call per image."""

        def __init__(self) -> None:
            super().__init__()
            self.backend = backend

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            outs = [np.array(self.backend.run(np.ascontiguousarray(xi[None].cpu().numpy(), dtype=np.float32)),
                             dtype=np.float32, copy=True) for xi in x]
            return torch.from_numpy(np.concatenate(outs))

    return BackendModule()


def backend_metrics(model_path: str | Path, data: str | Path, *, backend: str | None = None, split: str = "val",
                    img_size: int | None = None, conf_threshold: float = 0.001, iou_threshold: float = 0.6,
                    progress: bool = False):
    """Evaluate ``model_path`` (``.pt``, ``.onnx`` or ``.engine``) on ``split``; returns a ``ValResult``."""
    from torch.utils.data import DataLoader

    from cropline.datasets.layout import load_dataset_yaml
    from cropline.detect.backends import open_backend
    from cropline.detect.nms import NmsConfig
    from cropline.engine.data import DetectionDataset, collate
    from cropline.engine.evaluate import validate

    runtime, meta = open_backend(model_path, backend, img_size=img_size)
    if meta.output != "decoded":
        raise ConfigError("mAP needs the decoded output (NMS on the host); this graph has NMS inside",
                          path=model_path, hint="evaluate the export without --nms")
    size = meta.input_hw[0]
    spec = load_dataset_yaml(data)
    dataset = DetectionDataset(spec.require_images(split), size, num_classes=len(meta.names), cache=False)
    loader = DataLoader(dataset, batch_size=8, shuffle=False, collate_fn=collate, num_workers=0)
    nms = NmsConfig(conf_threshold=conf_threshold, iou_threshold=iou_threshold, max_det=300)
    return validate(_module(runtime), loader, meta.names, nms, progress=progress, desc=runtime.name)
