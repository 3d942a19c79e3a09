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
#: Image sizes a checkpoint may declare: a multiple of the largest stride (32), at most 8192.
MIN_IMG_SIZE, MAX_IMG_SIZE = 32, 8192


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
                    half: bool = False, metrics: dict | None = None, training: dict | None = None,
                    data: dict | None = None) -> Path:
    """Write a checkpoint atomically (a killed run never leaves a truncated ``last.pt``).

    ``data`` describes the training images (``image_wh_px``: their median size in source pixels), so inference
    can cut larger images into tiles of that size (:mod:`cropline.detect.sliced`).
    """
    weights = {k: (v.detach().half() if half and v.is_floating_point() else v.detach()).cpu()
               for k, v in state_dict.items()}
    payload = {"format": CHECKPOINT_FORMAT, "model": spec.to_dict(), "names": list(spec.names),
               "state_dict": weights, "metrics": metrics or {}}
    if training is not None:
        payload["training"] = training
    if data is not None:
        payload["data"] = data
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
        first = (str(exc).strip().splitlines() or [""])[0][:160]
        raise InputError(f"not a readable checkpoint ({type(exc).__name__}: {first})", path=path,
                         hint="expected a .pt file written by `cropline train`") from None
    if isinstance(payload, dict) and payload and all(isinstance(v, torch.Tensor) for v in payload.values()):
        raise ConfigError("is a bare state dict (weights without the model), not a cropline checkpoint", path=path,
                          hint="train one with `cropline train`")
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ConfigError(f"not a cropline checkpoint (format {found!r}, expected {CHECKPOINT_FORMAT!r})",
                          path=path, hint="train one with `cropline train`")
    return _validated_spec(payload, path), payload


def _validated_spec(payload: dict, path: Path) -> ModelSpec:
    """The :class:`ModelSpec` of a checkpoint payload; ConfigError naming the file and field when it is unusable."""
    m = payload.get("model")
    if not isinstance(m, dict) or not {"name", "config", "num_classes", "img_size"} <= set(m):
        raise ConfigError("missing or incomplete (needs name, config, num_classes, img_size)", path=path,
                          field="model")
    names = payload.get("names")
    if (not isinstance(names, list | tuple) or not names
            or not all(isinstance(n, str) and n.strip() for n in names)):
        raise ConfigError(f"expected a non-empty list of class names, got {names!r:.60}", path=path, field="names")
    for key in ("num_classes", "img_size"):
        if isinstance(m[key], bool) or not isinstance(m[key], int):
            raise ConfigError(f"expected an integer, got {m[key]!r:.40}", path=path, field=f"model.{key}")
    if m["num_classes"] != len(names):
        raise ConfigError(f"is {m['num_classes']} but the checkpoint names {len(names)} classes", path=path,
                          field="model.num_classes")
    if not MIN_IMG_SIZE <= m["img_size"] <= MAX_IMG_SIZE or m["img_size"] % MIN_IMG_SIZE:
        raise ConfigError(f"expected a multiple of {MIN_IMG_SIZE} in [{MIN_IMG_SIZE}, {MAX_IMG_SIZE}], got "
                          f"{m['img_size']}", path=path, field="model.img_size")
    if not isinstance(m["name"], str) or not isinstance(m["config"], dict):
        raise ConfigError("expected a name and a config mapping", path=path, field="model")
    try:
        config = YoloConfig.from_dict(m["config"])
    except (ConfigError, TypeError, ValueError) as exc:
        raise ConfigError(getattr(exc, "detail", str(exc)), path=path, field="model.config") from None
    state = payload.get("state_dict")
    if not isinstance(state, dict) or not state or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ConfigError("missing, empty or not a mapping of tensors", path=path, field="state_dict")
    bad = next((k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())), None)
    if bad is not None:
        raise ConfigError(f"weight {bad!r} holds NaN or infinite values", path=path, field="state_dict",
                          hint="the run diverged; retrain with a lower --lr0")
    return ModelSpec(name=m["name"], config=config, num_classes=m["num_classes"], img_size=m["img_size"],
                     names=tuple(names))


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
                           metrics=payload.get("metrics") if metrics is None else metrics, data=payload.get("data"))


def training_image_kind(path: str | Path) -> str | None:
    """How the training images were made, as the dataset YAML said (``"frames"``: whole camera frames resized,
    ``"tiles"``: native-scale crops; ``None`` when the checkpoint does not say). See
    :mod:`cropline.datasets.layout`."""
    _, payload = read_checkpoint(path)
    kind = (payload.get("data") or {}).get("image_kind")
    return kind if kind in ("frames", "tiles") else None


def training_image_wh(path: str | Path) -> tuple[int, int] | None:
    """The median training image size recorded in a checkpoint (``None`` for checkpoints that lack it)."""
    _, payload = read_checkpoint(path)
    wh = (payload.get("data") or {}).get("image_wh_px")
    if isinstance(wh, (list, tuple)) and len(wh) == 2 and all(isinstance(v, int) and 16 <= v <= 100_000 for v in wh):
        return int(wh[0]), int(wh[1])
    return None
