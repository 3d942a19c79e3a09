"""The trainer: YOLOv5's recipe in plain PyTorch, resumable to the batch and runnable under ``torchrun``.

Recipe (YOLOv5 ``hyp.scratch-low`` defaults, every number a :class:`TrainConfig` field):

* SGD (momentum 0.937, Nesterov) or AdamW; three parameter groups — weights with decay, BatchNorm weights and
  biases without; weight decay scaled by ``batch · accumulate / nominal_batch``;
* gradients accumulated to a nominal batch of 64 images (``accumulate = round(64 / batch)``), the optimizer
  stepping at the end of each epoch too (so that no half-accumulated gradient crosses an epoch boundary or a
  checkpoint); gradient norm clipped at 10;
* warmup over ``max(warmup_epochs · batches, min_warmup_steps)`` batches: learning rates ramp from 0 (biases
  from ``warmup_bias_lr``) and momentum from ``warmup_momentum``, accumulation from 1; then a linear or cosine
  decay to ``lr0 · lrf`` at the last epoch;
* EMA of the weights (:mod:`cropline.engine.ema`), which is what is validated and saved as ``best.pt``;
* AMP (float16 autocast + gradient scaling) on CUDA only.

Outputs in ``out_dir``: ``last.pt`` (with the whole trainer state), ``best.pt`` (best EMA weights by
``0.1·mAP50 + 0.9·mAP50-95``), ``metrics.csv``, ``curves.png``, ``pr_curve.png``, ``train_config.yaml``.

**Exact resume.** ``last.pt`` is rewritten atomically at every epoch end and every ``checkpoint_every`` optimizer
steps, always right after a step (no pending gradient). It holds the raw and EMA weights, optimizer and scaler
state, the position ``(epoch, next batch)``, the partial epoch's loss sums, the history and the RNG state. As the
sampler and the augmentations are functions of ``(seed, epoch, index)`` (:mod:`cropline.engine.data`), a resumed
run sees the same batches in the same order and ends with the same weights as one that never stopped (same
device, thread count and world size).

**Distributed.** Launched by ``torchrun --nproc-per-node N -m cropline train ...`` (or across nodes with the
usual ``--nnodes``/``--rdzv-*`` options), each rank trains on its shard of every epoch with ``batch / N`` images;
gradients are averaged by DDP (gloo on CPU, NCCL on CUDA) and the loss is multiplied by ``N`` as in YOLOv5 so
that the summed gradient matches a single process with the full batch. Rank 0 validates and writes files.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import yaml
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from cropline.detect.nms import NmsConfig
from cropline.engine.augment import AugmentConfig
from cropline.engine.data import DetectionDataset, EpochBatchSampler, collate
from cropline.engine.ema import ModelEMA, unwrap
from cropline.engine.evaluate import plot_pr_curve, validate
from cropline.engine.history import plot_curves, write_csv
from cropline.engine.loss import LossConfig, YoloLoss
from cropline.errors import ConfigError, InputError
from cropline.fileio import MARKER, atomic_open, check_writable, write_marker
from cropline.models.checkpoint import ModelSpec, read_checkpoint, save_checkpoint
from cropline.models.yolo import build_model, model_config

#: Thresholds used for validation mAP (YOLOv5's val.py: every box down to 0.001, NMS IoU 0.6).
VAL_NMS = NmsConfig(conf_threshold=0.001, iou_threshold=0.6, max_det=300)


@dataclass(frozen=True)
class TrainConfig:
    """A training run, as stored in ``last.pt`` and ``train_config.yaml``.

    Attributes:
        data: dataset YAML (absolute path). model: a registered model name. img_size: square input, px.
        epochs: total epochs. batch_size: images per optimizer micro-step over all ranks.
        nominal_batch: images per optimizer step (gradient accumulation; YOLOv5: 64).
        optimizer: ``"SGD"`` or ``"AdamW"``. lr0: initial learning rate (``None``: 0.01 SGD, 0.001 AdamW).
        lrf: final learning rate as a fraction of ``lr0``. momentum: SGD momentum / AdamW β1.
        weight_decay: at the nominal batch. schedule: ``"linear"`` or ``"cosine"``.
        warmup_epochs, min_warmup_steps, warmup_momentum, warmup_bias_lr: the warmup (module docstring).
        ema_decay, ema_tau: EMA. max_grad_norm: clip (0: off). amp: float16 autocast on CUDA.
        seed: everything random derives from it. workers: data-loading processes per rank.
        val_every: validate every this many epochs (and always after the last).
        checkpoint_every: optimizer steps between mid-epoch ``last.pt`` saves (0: epoch ends only).
        cache: keep resized images in RAM (``"auto"``: if under 4 GiB).
        device: ``"auto"``, ``"cpu"``, ``"cuda"`` (under torchrun: the local rank's GPU).
        augment, loss: see :class:`~cropline.engine.augment.AugmentConfig`, :class:`~cropline.engine.loss.LossConfig`.
        init_weights: a checkpoint to start from (transfer learning): every tensor whose name and shape match
            is copied, the rest keep their fresh initialisation (:func:`init_from_checkpoint`). A resumed run
            ignores it (its state comes from ``last.pt``).
    """

    data: str
    model: str = "tia-yolov5n"
    img_size: int = 640
    epochs: int = 100
    batch_size: int = 16
    nominal_batch: int = 64
    optimizer: Literal["SGD", "AdamW"] = "SGD"
    lr0: float | None = None
    lrf: float = 0.01
    momentum: float = 0.937
    weight_decay: float = 5e-4
    schedule: Literal["linear", "cosine"] = "linear"
    warmup_epochs: float = 3.0
    min_warmup_steps: int = 100
    warmup_momentum: float = 0.8
    warmup_bias_lr: float = 0.1
    ema_decay: float = 0.9999
    ema_tau: float = 2000.0
    max_grad_norm: float = 10.0
    amp: bool = True
    seed: int = 0
    workers: int = 2
    val_every: int = 1
    checkpoint_every: int = 50
    cache: bool | str = "auto"
    device: str = "auto"
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    init_weights: str | None = None

    def __post_init__(self) -> None:
        model_config(self.model)  # unknown names fail here, listing the valid ones
        if self.optimizer not in ("SGD", "AdamW"):
            raise ConfigError(f"unknown optimizer {self.optimizer!r}; expected SGD or AdamW", field="optimizer")
        if self.schedule not in ("linear", "cosine"):
            raise ConfigError(f"unknown schedule {self.schedule!r}; expected linear or cosine", field="schedule")
        for name in ("epochs", "batch_size", "nominal_batch", "img_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"must be >= 1, got {getattr(self, name)}", field=name)
        if self.img_size % 32:
            raise ConfigError(f"must be a multiple of 32, got {self.img_size}", field="img_size")

    @property
    def initial_lr(self) -> float:
        return self.lr0 if self.lr0 is not None else (0.01 if self.optimizer == "SGD" else 0.001)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["loss"]["level_balance"] = list(self.loss.level_balance)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown training options {unknown}")
        if "augment" in data:
            data["augment"] = AugmentConfig(**data["augment"])
        if "loss" in data:
            loss = dict(data["loss"])
            loss["level_balance"] = tuple(loss.get("level_balance", LossConfig().level_balance))
            data["loss"] = LossConfig(**loss)
        return cls(**data)


@dataclass(frozen=True)
class TrainResult:
    """Where a finished run put its files, and its final validation metrics."""

    out_dir: Path
    last: Path
    best: Path
    epochs: int
    best_fitness: float
    final_metrics: dict[str, float]
    history: tuple[dict, ...]
    rank: int = 0


class TrainingInterrupted(RuntimeError):
    """Raised by ``stop_after_batches``: the run stopped as if killed (nothing saved beyond the last checkpoint)."""


@dataclass(frozen=True)
class DistEnv:
    """This process's place in a ``torchrun`` job (rank 0 of 1 when not launched by torchrun)."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def distributed_env() -> DistEnv:
    """Read torchrun's ``RANK``, ``LOCAL_RANK`` and ``WORLD_SIZE`` (called when training starts, not on import)."""
    return DistEnv(int(os.environ.get("RANK", 0)), int(os.environ.get("LOCAL_RANK", 0)),
                   int(os.environ.get("WORLD_SIZE", 1)))


def lr_factor(schedule: str, epoch: float, epochs: int, lrf: float) -> float:
    """Learning-rate multiplier at ``epoch``: 1 at epoch 0, ``lrf`` at ``epochs`` (linear or half-cosine)."""
    x = epoch / epochs
    if schedule == "cosine":
        return ((1 - math.cos(x * math.pi)) / 2) * (lrf - 1) + 1
    return (1 - x) * (1.0 - lrf) + lrf


def build_optimizer(model: nn.Module, name: str, lr: float, momentum: float,
                    weight_decay: float) -> torch.optim.Optimizer:
    """Three named groups: ``"weights"`` (decay), ``"norm"`` (BatchNorm weights) and ``"bias"`` (no decay)."""
    decay, norm, bias = [], [], []
    for module in model.modules():
        for pname, p in module.named_parameters(recurse=False):
            if pname == "bias":
                bias.append(p)
            elif isinstance(module, nn.modules.batchnorm._BatchNorm):
                norm.append(p)
            else:
                decay.append(p)
    groups = [{"params": bias, "name": "bias", "weight_decay": 0.0},
              {"params": norm, "name": "norm", "weight_decay": 0.0},
              {"params": decay, "name": "weights", "weight_decay": weight_decay}]
    if name == "AdamW":
        return torch.optim.AdamW(groups, lr=lr, betas=(momentum, 0.999))
    return torch.optim.SGD(groups, lr=lr, momentum=momentum, nesterov=True)


def _device(config: TrainConfig, env: DistEnv) -> torch.device:
    if config.device == "auto":
        return torch.device(f"cuda:{env.local_rank}" if torch.cuda.is_available() else "cpu")
    if config.device == "cuda":
        return torch.device(f"cuda:{env.local_rank}")
    return torch.device(config.device)


def _worker_init(_worker_id: int) -> None:
    import cv2

    cv2.setNumThreads(0)  # the loader's processes already use the cores; no OpenCV thread pools on top


class _Run:
    """One training process's state; :meth:`fit` runs (or continues) the epochs."""

    def __init__(self, config: TrainConfig, out_dir: Path, *, progress: bool = True,
                 resuming: bool = False) -> None:
        from cropline.datasets.formats import load_dataset_yaml

        self.config, self.out_dir, self.progress = config, out_dir, progress
        self.env = distributed_env()
        self.device = _device(config, self.env)
        if self.env.distributed and not torch.distributed.is_initialized():
            backend = "nccl" if self.device.type == "cuda" else "gloo"
            if self.device.type == "cuda":
                torch.cuda.set_device(self.device)
            torch.distributed.init_process_group(backend)
        if config.batch_size % self.env.world_size:
            raise ConfigError(f"batch size {config.batch_size} does not split over {self.env.world_size} ranks",
                              field="batch_size")
        spec = load_dataset_yaml(config.data)
        spec.require_images("train")
        self.names = spec.names
        torch.manual_seed(config.seed)
        model = build_model(config.model, num_classes=len(self.names), img_size=config.img_size)
        self.init_report = init_from_checkpoint(model, config.init_weights) if config.init_weights and not resuming \
            else None
        if self.init_report and self.env.is_main:
            r = self.init_report
            tqdm.write(f"started from {r['from']}: {r['copied']} of {r['of']} tensors copied")
        model = model.to(self.device)
        self.spec = ModelSpec(config.model, model.config, len(self.names), config.img_size, self.names)
        self.data_info = {"image_wh_px": _median_image_wh(spec.images("train"))}
        if spec.image_kind is not None:
            self.data_info["image_kind"] = spec.image_kind
        self.model: nn.Module = model
        self.ema = ModelEMA(model, config.ema_decay, config.ema_tau)
        show = progress and self.env.is_main
        self.train_set = DetectionDataset(spec.images("train"), config.img_size, augment=config.augment,
                                          seed=config.seed, num_classes=len(self.names), cache=config.cache,
                                          progress=show)
        self.val_set = (DetectionDataset(spec.images("val"), config.img_size, num_classes=len(self.names),
                                         cache=config.cache, progress=show)
                        if self.env.is_main and spec.splits.get("val") else None)
        self.per_rank_batch = config.batch_size // self.env.world_size
        self.sampler = EpochBatchSampler(len(self.train_set), self.per_rank_batch, seed=config.seed,
                                         rank=self.env.rank, world_size=self.env.world_size)
        self.loader = DataLoader(self.train_set, batch_sampler=self.sampler, collate_fn=collate,
                                 num_workers=config.workers, worker_init_fn=_worker_init,
                                 pin_memory=self.device.type == "cuda")
        self.accumulate_full = max(round(config.nominal_batch / config.batch_size), 1)
        wd = config.weight_decay * config.batch_size * self.accumulate_full / config.nominal_batch
        self.optimizer = build_optimizer(model, config.optimizer, config.initial_lr, config.momentum, wd)
        self.amp = config.amp and self.device.type == "cuda"
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.amp)
        detect = model.detect
        self.loss_fn = YoloLoss(detect.anchors_px, detect.strides, len(self.names),
                                config.loss.scaled(len(self.names), detect.num_levels, config.img_size))
        if self.env.distributed:
            self.model = nn.parallel.DistributedDataParallel(
                model, device_ids=[self.device.index] if self.device.type == "cuda" else None)
        # position and bookkeeping
        self.epoch, self.next_batch, self.optimizer_steps = 0, 0, 0
        self.epoch_sums = np.zeros(4)  # box, obj, cls, batches — this rank, this epoch so far
        self.epoch_images, self.epoch_seconds = 0, 0.0
        self.best_fitness = -1.0
        self.history: list[dict] = []

    # ------------------------------------------------------------------------------------------- state
    def training_state(self) -> dict:
        return {
            "config": self.config.to_dict(), "epoch": self.epoch, "next_batch": self.next_batch,
            "optimizer_steps": self.optimizer_steps, "model": unwrap(self.model).state_dict(),
            "ema": self.ema.state_dict(), "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict(), "epoch_sums": self.epoch_sums.tolist(),
            "epoch_images": self.epoch_images, "epoch_seconds": self.epoch_seconds,
            "best_fitness": self.best_fitness, "history": self.history, "world_size": self.env.world_size,
            "torch_rng": torch.get_rng_state(),
        }

    def load_training_state(self, state: dict) -> None:
        unwrap(self.model).load_state_dict(state["model"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scaler.load_state_dict(state["scaler"])
        self.epoch, self.next_batch = int(state["epoch"]), int(state["next_batch"])
        self.optimizer_steps = int(state["optimizer_steps"])
        self.epoch_sums = np.asarray(state["epoch_sums"], dtype=np.float64)
        self.epoch_images, self.epoch_seconds = int(state["epoch_images"]), float(state["epoch_seconds"])
        self.best_fitness = float(state["best_fitness"])
        self.history = list(state["history"])
        torch.set_rng_state(state["torch_rng"])

    def save_last(self) -> None:
        if self.env.is_main:
            save_checkpoint(self.out_dir / "last.pt", self.spec, self.ema.module.state_dict(),
                            training=self.training_state(), data=self.data_info)

    # ------------------------------------------------------------------------------------------- steps
    def _schedule(self, ni: int, nw: int, epoch: int) -> int:
        """Set learning rates and momentum for global batch ``ni``; returns the accumulation count."""
        cfg = self.config
        target_lr = cfg.initial_lr * lr_factor(cfg.schedule, epoch, cfg.epochs, cfg.lrf)
        if ni >= nw:
            for g in self.optimizer.param_groups:
                g["lr"] = target_lr
                self._set_momentum(g, cfg.momentum)
            return self.accumulate_full
        xi = [0, nw]
        for g in self.optimizer.param_groups:
            g["lr"] = float(np.interp(ni, xi, [cfg.warmup_bias_lr if g["name"] == "bias" else 0.0, target_lr]))
            self._set_momentum(g, float(np.interp(ni, xi, [cfg.warmup_momentum, cfg.momentum])))
        return max(1, int(np.interp(ni, xi, [1, cfg.nominal_batch / cfg.batch_size]).round()))

    def _set_momentum(self, group: dict, value: float) -> None:
        if "betas" in group:
            group["betas"] = (value, group["betas"][1])
        else:
            group["momentum"] = value

    def _optimizer_step(self) -> None:
        self.scaler.unscale_(self.optimizer)
        if self.config.max_grad_norm > 0:
            nn.utils.clip_grad_norm_(self.model.parameters(), max_norm=self.config.max_grad_norm)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.optimizer.zero_grad(set_to_none=True)
        self.ema.update(self.model)
        self.optimizer_steps += 1

    # --------------------------------------------------------------------------------------------- fit
    def fit(self, *, stop_after_batches: int | None = None) -> TrainResult:
        cfg, env = self.config, self.env
        nb = self.sampler.batches_per_epoch()
        nw = max(round(cfg.warmup_epochs * nb), cfg.min_warmup_steps) if cfg.warmup_epochs > 0 else 0
        batches_run = 0
        last_val: dict[str, float] = {}
        while self.epoch < cfg.epochs:
            epoch = self.epoch
            self.sampler.set_epoch(epoch, self.next_batch)
            self.model.train()
            pending = 0
            bar = tqdm(self.loader, total=nb, initial=self.next_batch, desc=f"epoch {epoch + 1}/{cfg.epochs}",
                       disable=not (self.progress and env.is_main), leave=False)
            tic = time.perf_counter()
            for bi, batch in enumerate(bar, start=self.next_batch):
                if stop_after_batches is not None and batches_run >= stop_after_batches:
                    bar.close()
                    raise TrainingInterrupted(f"stopped after {batches_run} batches (epoch {epoch}, batch {bi})")
                ni = epoch * nb + bi
                accumulate = self._schedule(ni, nw, epoch)
                will_step = pending + 1 >= accumulate or bi == nb - 1
                x = batch.images.to(self.device, non_blocking=True).float() / 255
                sync = contextlib.nullcontext() if will_step or not env.distributed else self.model.no_sync()
                with sync:
                    with torch.autocast(self.device.type, dtype=torch.float16, enabled=self.amp):
                        pred = self.model(x)
                    loss, items = self.loss_fn(pred, batch.targets)
                    _check_finite_loss(items, epoch, bi)
                    if env.distributed:
                        loss = loss * env.world_size
                    self.scaler.scale(loss).backward()
                pending += 1
                self.epoch_sums += (items.box, items.obj, items.cls, 1)
                self.epoch_images += len(batch.samples)
                batches_run += 1
                self.next_batch = bi + 1
                if will_step:
                    self._optimizer_step()
                    pending = 0
                    if (cfg.checkpoint_every and self.optimizer_steps % cfg.checkpoint_every == 0
                            and self.next_batch < nb):
                        self.epoch_seconds += time.perf_counter() - tic
                        tic = time.perf_counter()
                        self.save_last()
                mean = self.epoch_sums[:3] / max(self.epoch_sums[3], 1)
                bar.set_postfix(box=f"{mean[0]:.4f}", obj=f"{mean[1]:.4f}", cls=f"{mean[2]:.4f}",
                                lr=f"{self.optimizer.param_groups[2]['lr']:.2e}")
            bar.close()
            self.epoch_seconds += time.perf_counter() - tic
            last_val = self._end_epoch(epoch, nb)
        if env.is_main and not last_val and self.history:
            last_val = {k[4:]: v for k, v in self.history[-1].items() if k.startswith("val_")}
        if env.is_main:
            write_marker(self.out_dir, command="cropline train", complete=True)
        return TrainResult(self.out_dir, self.out_dir / "last.pt", self.out_dir / "best.pt", self.epoch,
                           self.best_fitness, last_val, tuple(self.history), env.rank)

    def _end_epoch(self, epoch: int, nb: int) -> dict[str, float]:
        cfg, env = self.config, self.env
        sums = torch.tensor([*self.epoch_sums, self.epoch_images], dtype=torch.float64)
        if env.distributed:
            torch.distributed.all_reduce(sums)
        box, obj, cls = (sums[:3] / sums[3].clamp(min=1)).tolist()
        row = {"epoch": epoch + 1, "optimizer_steps": self.optimizer_steps, "train_box": box, "train_obj": obj,
               "train_cls": cls, "train_total": box + obj + cls, "lr": self.optimizer.param_groups[2]["lr"],
               "train_images_per_s": float(sums[4]) / max(self.epoch_seconds, 1e-9),
               "epoch_seconds": self.epoch_seconds}
        metrics: dict[str, float] = {}
        last_epoch = epoch + 1 == cfg.epochs
        _check_finite_weights(self.ema.module, epoch)
        if env.is_main and self.val_set is not None and ((epoch + 1) % cfg.val_every == 0 or last_epoch):
            val_loader = DataLoader(self.val_set, batch_size=max(self.per_rank_batch * 2, 1), shuffle=False,
                                    collate_fn=collate, num_workers=0)
            result = validate(self.ema.module, val_loader, self.names, VAL_NMS, device=self.device,
                              progress=self.progress, desc=f"val {epoch + 1}")
            metrics = result.detection.as_dict()
            row.update({f"val_{k}": v for k, v in metrics.items()})
            if result.detection.fitness > self.best_fitness:
                self.best_fitness = result.detection.fitness
                save_checkpoint(self.out_dir / "best.pt", self.spec, self.ema.module.state_dict(),
                                metrics={**metrics, "epoch": epoch + 1}, data=self.data_info)
                plot_pr_curve(result.detection, self.out_dir / "pr_curve.png")
        self.history.append(row)
        self.epoch, self.next_batch = epoch + 1, 0
        self.epoch_sums, self.epoch_images, self.epoch_seconds = np.zeros(4), 0, 0.0
        if env.is_main:
            if self.val_set is None:  # no validation split: the latest EMA weights are the best we know
                save_checkpoint(self.out_dir / "best.pt", self.spec, self.ema.module.state_dict(),
                                metrics={"epoch": epoch + 1}, data=self.data_info)
            write_csv(self.history, self.out_dir / "metrics.csv")
            if metrics or last_epoch:  # plotting costs ~1 s: only when there are new validation numbers
                plot_curves(self.history, self.out_dir / "curves.png")
            self.save_last()
        if env.distributed:
            torch.distributed.barrier()
        return metrics


def _check_finite_loss(items, epoch: int, batch: int) -> None:
    """Stop the run the moment the loss stops being a number: NaN weights must never become ``best.pt``."""
    total = float(items.box) + float(items.obj) + float(items.cls)
    if not math.isfinite(total):
        kind = "NaN" if math.isnan(total) else "infinite"
        raise InputError(f"loss became {kind} at epoch {epoch + 1}, iteration {batch + 1} (box {items.box:.4g}, "
                         f"obj {items.obj:.4g}, cls {items.cls:.4g}); lower --lr0", field="--lr0",
                         hint="also check the labels with `cropline dataset check`; no weights were written for "
                              "this epoch")


def _check_finite_weights(model: nn.Module, epoch: int) -> None:
    for name, tensor in model.state_dict().items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise InputError(f"weights became non-finite by the end of epoch {epoch + 1} ({name}); lower --lr0",
                             field="--lr0", hint="no weights were written for this epoch")


def _write_config(config: TrainConfig, out_dir: Path) -> None:
    with atomic_open(out_dir / "train_config.yaml", "w", encoding="utf-8") as fh:
        yaml.safe_dump(config.to_dict(), fh, sort_keys=False)


def train(config: TrainConfig, out_dir: str | Path, *, force: bool = False, progress: bool = True,
          stop_after_batches: int | None = None) -> TrainResult:
    """Train from scratch into ``out_dir`` (refused if it has files, unless ``force``).

    ``stop_after_batches`` stops the run after that many batches *as if it were killed* (raising
    :class:`TrainingInterrupted`, saving nothing more); it exists to test :func:`resume`.
    """
    out_dir = Path(out_dir)
    env = distributed_env()
    if env.is_main:
        # a run killed before its first checkpoint left only its marker and config: start it again in place
        restartable = (out_dir / MARKER).exists() and not (out_dir / "last.pt").exists()
        if not restartable:
            check_writable(out_dir, force=force)
        out_dir.mkdir(parents=True, exist_ok=True)
        write_marker(out_dir, command="cropline train", complete=False)
        for stale in ("last.pt", "best.pt", "metrics.csv", "curves.png", "pr_curve.png"):
            (out_dir / stale).unlink(missing_ok=True)
        _write_config(config, out_dir)
    run = _Run(config, out_dir, progress=progress)
    try:
        return run.fit(stop_after_batches=stop_after_batches)
    finally:
        if run.env.distributed and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def resume(last_pt: str | Path, *, progress: bool = True, stop_after_batches: int | None = None) -> TrainResult:
    """Continue the run whose ``last.pt`` this is, from the exact batch it was saved at, in the same folder."""
    last_pt = Path(last_pt)
    _, payload = read_checkpoint(last_pt)
    state = payload.get("training")
    if state is None:
        raise InputError("has no trainer state to resume from (a shipped or best.pt file?)", path=last_pt,
                         hint="resume from the run's last.pt")
    config = TrainConfig.from_dict(state["config"])
    if int(state["epoch"]) >= config.epochs:
        raise InputError(f"this run already finished its {config.epochs} epochs", path=last_pt)
    run = _Run(config, last_pt.parent, progress=progress, resuming=True)
    run.load_training_state(state)
    try:
        return run.fit(stop_after_batches=stop_after_batches)
    finally:
        if run.env.distributed and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def init_from_checkpoint(model: nn.Module, path: str | Path) -> dict:
    """Copy into ``model`` every tensor of checkpoint ``path`` whose name and shape match; returns the counts.

    The usual transfer start (YOLOv5's ``--weights``): a detector trained on drone tiles gives a forward-view
    model its low-level filters; a head with another number of classes keeps its fresh initialisation. Refuses
    a checkpoint that matches nothing, which is another architecture rather than a start.
    """
    _, payload = read_checkpoint(path)
    src = payload["state_dict"]
    own = model.state_dict()
    matched = {k: v.to(own[k].dtype) for k, v in src.items() if k in own and tuple(v.shape) == tuple(own[k].shape)}
    if not matched:
        raise ConfigError("no tensor of this checkpoint fits the model being trained", path=path,
                          field="--weights")
    model.load_state_dict(matched, strict=False)
    return {"copied": len(matched), "of": len(own), "from": str(path)}


def _median_image_wh(images, sample: int = 200) -> list[int]:
    """Median (width, height) of up to ``sample`` training images: the tile size inference should cut to."""
    from cropline.datasets.images import image_size_wh

    sizes = [image_size_wh(p) for p in list(images)[:: max(len(images) // sample, 1)][:sample]]
    return [int(np.median([w for w, _ in sizes])), int(np.median([h for _, h in sizes]))] if sizes else [0, 0]
