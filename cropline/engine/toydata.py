"""A toy detection dataset with exact labels: green ellipses ("seedlings") and, with two classes, blue squares,
on brown noise, in the YOLOv5 layout with a dataset YAML.

It exists so that tests and benchmarks can train and evaluate a detector in seconds with a known answer
(a perfect detector scores mAP 1.0 on it), without any real data. The plants are green so that the copy-paste
augmentation's excess-green mask finds them.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from cropline.fileio import atomic_dir

#: Soil colour (BGR) the noise is centred on; its excess green (2G − R − B) is −20/255.
SOIL_BGR = (50, 80, 130)
#: Soil texture: brightness noise shared by the three channels (no effect on excess green) …
SOIL_BRIGHTNESS_STD = 20.0
#: … plus a little independent noise per channel, so that soil stays well below the plant threshold.
SOIL_CHANNEL_STD = 4.0


def render_toy_image(rng: np.random.Generator, size: int, objects: int, num_classes: int = 1,
                     min_px: int = 12, max_px: int = 36) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One ``(size, size, 3)`` BGR image with ``objects`` non-overlapping objects.

    Returns ``(image, xyxy_px (N, 4) float64 tight boxes, class_id (N,) int64)``.
    """
    noise = rng.normal(0, SOIL_BRIGHTNESS_STD, (size, size, 1)) + rng.normal(0, SOIL_CHANNEL_STD, (size, size, 3))
    image = np.clip(np.array(SOIL_BGR, dtype=np.float64) + noise, 0, 255).astype(np.uint8)
    boxes: list[list[float]] = []
    classes: list[int] = []
    for _ in range(objects * 20):
        if len(boxes) == objects:
            break
        w, h = (int(v) for v in rng.integers(min_px, max_px + 1, 2))
        u1, v1 = int(rng.integers(0, size - w)), int(rng.integers(0, size - h))
        box = [u1, v1, u1 + w, v1 + h]
        if any(not (box[2] <= b[0] or b[2] <= box[0] or box[3] <= b[1] or b[3] <= box[1]) for b in boxes):
            continue
        cls = int(rng.integers(0, num_classes))
        if cls == 0:
            green = (int(rng.integers(20, 60)), int(rng.integers(150, 230)), int(rng.integers(20, 70)))
            cv2.ellipse(image, ((u1 + w / 2, v1 + h / 2), (w, h), 0), green, -1)
        else:
            cv2.rectangle(image, (u1, v1), (u1 + w - 1, v1 + h - 1), (200, 80, 40), -1)
        boxes.append([float(v) for v in box])
        classes.append(cls)
    return image, np.array(boxes, dtype=np.float64).reshape(-1, 4), np.array(classes, dtype=np.int64)


def write_toy_dataset(out_dir: str | Path, *, train: int = 8, val: int | None = None, size: int = 128,
                      objects: tuple[int, int] = (2, 5), num_classes: int = 1, seed: int = 0,
                      same_val: bool = False, force: bool = False) -> Path:
    """Write images, YOLO labels and ``data.yaml`` under ``out_dir``; returns the YAML's path.

    ``same_val=True`` makes the validation split the training images themselves (an overfitting check).
    """
    rng = np.random.default_rng(seed)
    names = ["seedling", "square"][:num_classes]
    counts = {"train": train, "val": train if same_val else (val if val is not None else max(train // 4, 1))}
    with atomic_dir(out_dir, force=force) as tmp:
        for split, n in counts.items():
            if split == "val" and same_val:
                continue
            (tmp / "images" / split).mkdir(parents=True)
            (tmp / "labels" / split).mkdir(parents=True)
            for i in range(n):
                image, xyxy, cls = render_toy_image(rng, size, int(rng.integers(objects[0], objects[1] + 1)),
                                                    num_classes)
                cv2.imwrite(str(tmp / "images" / split / f"{split}{i:04d}.png"), image)
                cxcywh = np.column_stack(((xyxy[:, :2] + xyxy[:, 2:]) / 2, xyxy[:, 2:] - xyxy[:, :2])) / size
                lines = [f"{c} {x:.6f} {y:.6f} {w:.6f} {h:.6f}" for c, (x, y, w, h) in zip(cls, cxcywh, strict=True)]
                (tmp / "labels" / split / f"{split}{i:04d}.txt").write_text("\n".join(lines) + "\n")
        data = {"path": ".", "train": "images/train", "val": "images/train" if same_val else "images/val",
                "nc": num_classes, "names": names}
        (tmp / "data.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return Path(out_dir) / "data.yaml"
