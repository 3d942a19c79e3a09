"""Detectors: image → :class:`~cropline.detect.base.Detections` (boxes, scores, classes)."""

from cropline.detect.base import Detections, Detector

__all__ = ["Detections", "Detector"]
