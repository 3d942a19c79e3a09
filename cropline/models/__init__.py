"""Detection models: YOLOv5 and TIA-YOLOv5 in plain PyTorch (see :mod:`cropline.models.yolo`)."""

from cropline.models.yolo import MODEL_CONFIGS, YoloConfig, YoloV5, build_model, list_models, model_config

__all__ = ["MODEL_CONFIGS", "YoloConfig", "YoloV5", "build_model", "list_models", "model_config"]
