"""Checkpoint files: a model's architecture and weights as plain data (no pickled classes).

A checkpoint is a ``torch.save`` dict readable with ``torch.load(weights_only=True)`` — loading it never runs code:

    format        "cropline-yolo/1"
    model         {"name", "config" (YoloConfig fields), "num_classes", "img_size"}
    names         list of class names
    state_dict    the weights to run (the EMA weights for a trained model); fp16 in shipped files
    metrics       optional dict of final metrics (for model cards)
    training      optional trainer state for ``--resume`` (optimizer, EMA, epoch, step, RNG); absent in shipped files
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from cropline.errors import ConfigError, InputError
from cropline.fileio import atomic_path
from cropline.models.yolo import YoloConfig, YoloV5

CHECKPOINT_FORMAT = "cropline-yolo/1"


@dataclass(frozen=True)
class ModelSpec:
    """What is needed to rebuild a model before loading its weights."""

    name: str
    config: YoloConfig
    num_classes: int
    img_size: int
    names: tuple[str, ...]

    def to_dict(self) -> dict:
        return {"name": self.name, "config": self.config.to_dict(), "num_classes": self.num_classes,
                "img_size": self.img_size}

    def build(self, img_size: int | None = None) -> YoloV5:
        return YoloV5(self.config, num_classes=self.num_classes, img_size=img_size or self.img_size)


def save_checkpoint(path: str | Path, spec: ModelSpec, state_dict: dict[str, torch.Tensor], *,
                    half: bool = False, metrics: dict | None = None, training: dict | None = None) -> Path:
    """Write a checkpoint atomically (a killed run never leaves a truncated ``last.pt``)."""
    weights = {k: (v.detach().half() if half and v.is_floating_point() else v.detach()).cpu()
               for k, v in state_dict.items()}
    payload = {"format": CHECKPOINT_FORMAT, "model": spec.to_dict(), "names": list(spec.names),
               "state_dict": weights, "metrics": metrics or {}}
    if training is not None:
        payload["training"] = training
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return Path(path)


def read_checkpoint(path: str | Path) -> tuple[ModelSpec, dict]:
    """Read and validate a checkpoint; returns its :class:`ModelSpec` and the whole payload."""
    path = Path(path)
    if not path.is_file():
        raise InputError("checkpoint not found", path=path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: say which, not a pickle traceback
        raise InputError(f"not a readable checkpoint ({type(exc).__name__}: {exc})", path=path) from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ConfigError(f"not a cropline checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})",
                          path=path, hint="train one with `cropline train`")
    m = payload["model"]
    spec = ModelSpec(name=m["name"], config=YoloConfig.from_dict(m["config"]), num_classes=int(m["num_classes"]),
                     img_size=int(m["img_size"]), names=tuple(payload["names"]))
    return spec, payload


def load_model(path: str | Path, img_size: int | None = None) -> tuple[YoloV5, ModelSpec]:
    """Rebuild the model in a checkpoint, in float32 and eval mode; ``img_size`` sets the head's constant grids."""
    spec, payload = read_checkpoint(path)
    model = spec.build(img_size)
    state = {k: v.float() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    missing, unexpected = model.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ConfigError(f"weights do not fit model {spec.name!r}: missing {missing[:3]}, "
                          f"unexpected {unexpected[:3]}", path=path)
    return model.eval(), spec


def strip_checkpoint(src: str | Path, dst: str | Path, *, half: bool = True, force: bool = False,
                     metrics: dict | None = None) -> Path:
    """Write a shippable copy of ``src``: its weights only (no trainer state), float16 by default.

    ``metrics`` replace the stored metrics (e.g. test-split numbers for a model card). float16 halves the file;
    :func:`load_model` restores float32 for inference.
    """
    from cropline.fileio import check_writable

    check_writable(dst, force=force)
    spec, payload = read_checkpoint(src)
    return save_checkpoint(dst, spec, payload["state_dict"], half=half,
                           metrics=payload.get("metrics") if metrics is None else metrics)
