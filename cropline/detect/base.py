"""The detector interface shared by the classical and the YOLO detectors.

A detector takes one BGR ``uint8`` image of shape ``(H, W, 3)`` and returns :class:`Detections`: parallel arrays
in the image frame, pixels, origin at the top-left corner of the top-left pixel, ``u`` right, ``v`` down.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Detections:
    """Boxes found in one image.

    Attributes:
        xyxy_px: shape ``(N, 4)`` float64, ``(u1, v1, u2, v2)`` corners in image pixels, ``u1 <= u2``, ``v1 <= v2``.
        confidence: shape ``(N,)`` float64 in ``[0, 1]``.
        class_id: shape ``(N,)`` int64.
        names: class names indexed by ``class_id`` (``("maize",)`` for the one-class models).
    """

    xyxy_px: np.ndarray
    confidence: np.ndarray
    class_id: np.ndarray
    names: tuple[str, ...] = field(default=("maize",))

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy_px, dtype=np.float64).reshape(-1, 4) if np.size(self.xyxy_px) else np.zeros((0, 4))
        conf = np.asarray(self.confidence, dtype=np.float64).reshape(-1)
        cls = np.asarray(self.class_id, dtype=np.int64).reshape(-1)
        n = len(xyxy)
        if conf.shape != (n,) or cls.shape != (n,):
            raise ValueError(
                f"Detections: xyxy_px has {n} rows, confidence shape {conf.shape}, class_id shape {cls.shape}; "
                f"expected ({n},) for both"
            )
        if n and (np.any(xyxy[:, 2] < xyxy[:, 0]) or np.any(xyxy[:, 3] < xyxy[:, 1])):
            raise ValueError("Detections: xyxy_px needs u1 <= u2 and v1 <= v2 in every row")
        object.__setattr__(self, "xyxy_px", xyxy)
        object.__setattr__(self, "confidence", conf)
        object.__setattr__(self, "class_id", cls)
        object.__setattr__(self, "names", tuple(self.names))

    @classmethod
    def empty(cls, names: tuple[str, ...] = ("maize",)) -> Detections:
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64), names)

    def __len__(self) -> int:
        return len(self.xyxy_px)

    def __getitem__(self, index) -> Detections:
        """Filter by a boolean mask or index array; returns a new :class:`Detections`."""
        index = np.asarray(index)
        if index.dtype != bool:
            index = np.atleast_1d(index).astype(np.int64)
        return Detections(self.xyxy_px[index], self.confidence[index], self.class_id[index], self.names)

    @property
    def centers_uv_px(self) -> np.ndarray:
        """Box centres, shape ``(N, 2)`` — the paper's Eq. 5–6."""
        return np.column_stack(((self.xyxy_px[:, 0] + self.xyxy_px[:, 2]) / 2, (self.xyxy_px[:, 1] + self.xyxy_px[:, 3]) / 2))

    @property
    def bottom_centers_uv_px(self) -> np.ndarray:
        """Box bottom-centre points, shape ``(N, 2)``: where an upright plant meets the soil in a forward view."""
        return np.column_stack(((self.xyxy_px[:, 0] + self.xyxy_px[:, 2]) / 2, self.xyxy_px[:, 3]))

    @property
    def area_px2(self) -> np.ndarray:
        return (self.xyxy_px[:, 2] - self.xyxy_px[:, 0]) * (self.xyxy_px[:, 3] - self.xyxy_px[:, 1])


@runtime_checkable
class Detector(Protocol):
    """Anything that maps a BGR image to :class:`Detections`.

    ``names`` lists the class names; ``__call__`` must not keep references to the input image.
    """

    names: tuple[str, ...]

    def __call__(self, image_bgr: np.ndarray) -> Detections: ...
