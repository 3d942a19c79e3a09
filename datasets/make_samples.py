"""Regenerate the tiny synthetic sample datasets shipped in ``datasets/`` (deterministic; < 1 MB together).

    python datasets/make_samples.py

* ``datasets/sample_drone/``: 4 top-down 384 × 384 drone images with YOLO labels, LabelImg VOC XML and points
  (the layout ``cropline synth drone`` writes), for trying ``cropline dataset tile|split|check|convert``.
* ``datasets/maize_uav/sample/``: 3 plot-like 1000 × 250 images with two horizontal seedling rows and
  ``points/`` only — the layout of ../shared/data/maize_uav — so that the maize_uav recipe runs without the
  real data: ``cropline dataset build datasets/maize_uav/recipe.yaml datasets/maize_uav/sample --out runs/x``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from cropline.synth.drone import DroneSpec, generate_drone_dataset

HERE = Path(__file__).resolve().parent


def main() -> None:
    os.chdir(HERE)  # relative output paths, so the VOC <path> elements hold no machine-specific prefix
    generate_drone_dataset(Path("sample_drone"), 4, seed=2024, spec=DroneSpec(width_px=384, height_px=384),
                           force=True, progress=False)
    plots = DroneSpec(width_px=1000, height_px=250, row_spacing_px=125, row_angle_deg=(0.0, 0.0),
                      leaf_length_px=(10.0, 16.0))
    with tempfile.TemporaryDirectory() as tmp:
        generate_drone_dataset(Path(tmp) / "plots", 3, seed=2024, spec=plots, progress=False, voc=False)
        target = Path("maize_uav") / "sample"
        shutil.rmtree(target, ignore_errors=True)
        for folder in ("images", "points"):
            shutil.copytree(Path(tmp) / "plots" / folder, target / folder)


if __name__ == "__main__":
    main()
