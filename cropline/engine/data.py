"""The training/validation data pipeline over a dataset YAML (the YOLOv5 layout, read by
:func:`cropline.datasets.formats.load_dataset_yaml`).

Reproducibility is built into the indexing: the batch sampler yields ``(epoch, image_index)`` keys and the dataset
seeds one augmentation generator per ``(seed, epoch, image_index)``. A sample is therefore the same whichever
worker loads it, however many ranks share the epoch, and whether or not the run was resumed in the middle of
the epoch — which is what makes ``--resume`` exact.

Images are read once, resized so that their long side is ``img_size`` (as YOLOv5 does), and can be kept in RAM.
Every sample is a square ``img_size × img_size`` image (static shape, like the exported engines).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler
from tqdm import tqdm

from cropline.datasets.formats import label_path_for_image, read_yolo_labels
from cropline.datasets.images import read_image_bgr
from cropline.detect.nms import cxcywh_to_xyxy, letterbox, resize_image, xyxy_to_cxcywh
from cropline.engine.augment import (
    AugmentConfig,
    augment_hsv,
    copy_paste,
    flip_lr,
    flip_ud,
    mosaic4,
    motion_blur,
    random_affine,
)
from cropline.errors import InputError

#: Above this many bytes of resized images, ``cache="auto"`` leaves images on disk.
AUTO_CACHE_LIMIT_BYTES = 4 * 1024**3


@dataclass(frozen=True)
class Sample:
    """One network-ready sample.

    Attributes:
        image: ``(3, S, S)`` uint8, RGB.
        labels: ``(N, 5)`` float32, ``class, cx, cy, w, h`` normalised to the ``S × S`` sample.
        path: the source image.
        scale: sample pixels per original pixel (letterbox; meaningless for mosaics).
        pad_px: ``(left, top)`` letterbox padding in sample pixels.
        original_hw: ``(H, W)`` of the source image.
    """

    image: np.ndarray
    labels: np.ndarray
    path: Path
    scale: float
    pad_px: tuple[float, float]
    original_hw: tuple[int, int]


@dataclass(frozen=True)
class Batch:
    """Samples stacked for the network.

    Attributes:
        images: ``(B, 3, S, S)`` uint8 tensor (divide by 255 on the device).
        targets: ``(M, 6)`` float32 tensor, ``image_index, class, cx, cy, w, h`` (normalised).
        samples: the samples, for paths and letterbox parameters.
    """

    images: torch.Tensor
    targets: torch.Tensor
    samples: tuple[Sample, ...]


def collate(samples: Sequence[Sample]) -> Batch:
    images = torch.from_numpy(np.stack([s.image for s in samples]))
    targets = [np.column_stack((np.full(len(s.labels), i, dtype=np.float32), s.labels))
               for i, s in enumerate(samples)]
    return Batch(images, torch.from_numpy(np.concatenate(targets).reshape(-1, 6)), tuple(samples))


class DetectionDataset(Dataset):
    """Images and YOLO labels of one split; ``augment=None`` gives plain letterboxed samples (validation).

    Index with an int (epoch 0) or an ``(epoch, index)`` pair (what :class:`EpochBatchSampler` yields).
    """

    def __init__(self, image_paths: Sequence[Path], img_size: int, *, augment: AugmentConfig | None = None,
                 seed: int = 0, num_classes: int | None = None, cache: bool | str = "auto",
                 progress: bool = False) -> None:
        if not image_paths:
            raise InputError("the split lists no images", hint="check the dataset YAML's train/val entries")
        self.paths = tuple(Path(p) for p in image_paths)
        self.img_size = int(img_size)
        self.augment = augment
        self.seed = int(seed)
        self.labels: list[tuple[np.ndarray, np.ndarray]] = []
        for p in self.paths:
            lab = read_yolo_labels(label_path_for_image(p), num_classes=num_classes)
            self.labels.append((lab.class_id, lab.xywhn))
        self._cache: list[np.ndarray | None] = [None] * len(self.paths)
        self._original_hw: list[tuple[int, int] | None] = [None] * len(self.paths)
        if cache == "auto":
            first = self._load_resized_uncached(0)[0]
            cache = first.nbytes * len(self.paths) < AUTO_CACHE_LIMIT_BYTES
        if cache:
            for i in tqdm(range(len(self.paths)), desc="caching images", disable=not progress, leave=False):
                self._cache[i] = self._load_resized_uncached(i)[0]

    def __len__(self) -> int:
        return len(self.paths)

    @property
    def num_boxes(self) -> int:
        return sum(len(c) for c, _ in self.labels)

    def _load_resized_uncached(self, i: int) -> tuple[np.ndarray, tuple[int, int]]:
        image = read_image_bgr(self.paths[i])
        h, w = image.shape[:2]
        self._original_hw[i] = (h, w)
        r = self.img_size / max(h, w)
        if r != 1:  # the resize the detectors' letterbox makes at inference, so training sees the same pixels
            image = resize_image(image, (max(round(w * r), 1), max(round(h * r), 1)))
        return image, (h, w)

    def load_resized(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Image ``i`` with its long side ``img_size``, its boxes ``xyxy_px (N, 4)`` in it, and class ids."""
        image = self._cache[i]
        if image is None:
            image, _ = self._load_resized_uncached(i)
        cls, xywhn = self.labels[i]
        h, w = image.shape[:2]
        return image, cxcywh_to_xyxy(xywhn * [w, h, w, h]), cls

    def original_hw(self, i: int) -> tuple[int, int]:
        if self._original_hw[i] is None:
            self._load_resized_uncached(i)
        return self._original_hw[i]  # type: ignore[return-value]

    def __getitem__(self, key: int | tuple[int, int]) -> Sample:
        epoch, i = key if isinstance(key, tuple) else (0, key)
        if self.augment is None:
            image, xyxy, cls = self.load_resized(i)
            lb = letterbox(image, self.img_size)
            xyxy = xyxy * lb.scale + np.tile(lb.pad_input_px, 2)
            image_out = lb.image
            scale = lb.scale * self.img_size / max(self.original_hw(i))
            pad = (float(lb.pad_input_px[0]), float(lb.pad_input_px[1]))
        else:
            rng = np.random.default_rng([self.seed, epoch, i])
            image_out, xyxy, cls = self._augmented(i, rng)
            scale, pad = float("nan"), (0.0, 0.0)
        s = self.img_size
        labels = np.column_stack((cls, xyxy_to_cxcywh(xyxy) / s)).astype(np.float32).reshape(-1, 5)
        chw = np.ascontiguousarray(image_out[:, :, ::-1].transpose(2, 0, 1))
        return Sample(chw, labels, self.paths[i], scale, pad, self.original_hw(i))

    def _augmented(self, i: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        aug = self.augment
        assert aug is not None
        s = self.img_size
        geometric = dict(degrees=aug.degrees, translate=aug.translate, scale=aug.scale, shear=aug.shear)
        if rng.random() < aug.mosaic:
            picks = [i, *rng.integers(0, len(self), 3).tolist()]
            parts = [self.load_resized(j) for j in picks]
            canvas, xyxy, cls = mosaic4([p[0] for p in parts], [p[1] for p in parts], [p[2] for p in parts], s, rng)
            image, xyxy, cls = random_affine(canvas, xyxy, cls, rng, out_hw=(s, s), **geometric)
        else:
            image, xyxy, cls = self.load_resized(i)
            lb = letterbox(image, s)
            xyxy = xyxy * lb.scale + np.tile(lb.pad_input_px, 2)
            image, xyxy, cls = random_affine(lb.image, xyxy, cls, rng, out_hw=(s, s), **geometric)
        if rng.random() < aug.copy_paste:
            donor, donor_xyxy, donor_cls = self.load_resized(int(rng.integers(0, len(self))))
            image, xyxy, cls = copy_paste(image, xyxy, cls, donor, donor_xyxy, donor_cls, rng,
                                          max_objects=aug.copy_paste_max, exg_threshold=aug.copy_paste_exg,
                                          max_ioa=aug.copy_paste_max_ioa)
        image = augment_hsv(image, rng, aug.hsv_h, aug.hsv_s, aug.hsv_v)
        if aug.motion_blur and rng.random() < aug.motion_blur:
            image = motion_blur(image, rng, aug.motion_blur_max_px)
        if rng.random() < aug.fliplr:
            image, xyxy = flip_lr(image, xyxy)
        if rng.random() < aug.flipud:
            image, xyxy = flip_ud(image, xyxy)
        return image, xyxy, cls


class EpochBatchSampler(Sampler[list[tuple[int, int]]]):
    """Batches of ``(epoch, index)`` keys: a seeded permutation per epoch, sharded over ranks.

    The permutation depends only on ``(seed, epoch)``. With ``world_size`` ranks it is padded (wrapping around)
    to a multiple of ``world_size`` and rank ``r`` takes every ``world_size``-th key from ``r``, so every rank
    has the same number of batches. :meth:`set_epoch` picks the epoch and the batch to start from (resume).
    """

    def __init__(self, num_items: int, batch_size: int, *, seed: int = 0, shuffle: bool = True, rank: int = 0,
                 world_size: int = 1) -> None:
        self.num_items, self.batch_size = num_items, batch_size
        self.seed, self.shuffle, self.rank, self.world_size = seed, shuffle, rank, world_size
        self.epoch, self.start_batch = 0, 0

    def set_epoch(self, epoch: int, start_batch: int = 0) -> None:
        self.epoch, self.start_batch = epoch, start_batch

    def _keys(self) -> np.ndarray:
        order = (np.random.default_rng([self.seed, self.epoch]).permutation(self.num_items) if self.shuffle
                 else np.arange(self.num_items))
        padded = -(-self.num_items // self.world_size) * self.world_size
        order = np.resize(order, padded)
        return order[self.rank::self.world_size]

    def batches_per_epoch(self) -> int:
        return -(-len(self._keys()) // self.batch_size)

    def __len__(self) -> int:
        return self.batches_per_epoch() - self.start_batch

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        keys = self._keys()
        for b in range(self.start_batch, self.batches_per_epoch()):
            yield [(self.epoch, int(k)) for k in keys[b * self.batch_size:(b + 1) * self.batch_size]]
