"""A detector dataset of forward (cab-camera) views with exact plant boxes, varied widely.

The shipped detectors learned maize from a drone, straight down; from the cab the plants are seen obliquely,
shrink towards the horizon and overlap. This renders views through random cameras and mounts, over random
fields and light, and writes a YOLO dataset (``images/{train,val}``, ``labels/{train,val}``, ``dataset.yaml``)
plus ``views.csv`` with every image's draw (camera, mount, field, light, blur, noise, JPEG quality), so a model
card can say what the model saw, and a held-out set can be drawn from looks the training set lacks.

Varied per image (ranges in :class:`ForwardDatasetSpec` and :func:`random_view`):

* camera: image size, horizontal field of view, principal point, barrel/pincushion distortion;
* mount: height, pitch, roll, yaw; the tractor's lateral position and heading relative to the rows;
* field: growth stage V1–V6, row and plant spacing, missing plants, weed density, soil colour (bare, wet),
  straw cover and age;
* light: brightness, colour temperature, sun elevation and azimuth, cloud and tractor shadows;
* sensor: motion blur, noise, JPEG artefacts.

Labels: one class, ``maize``; weeds are drawn but not labelled (they are what the detector must ignore). Boxes
smaller than ``min_box_px`` on their short side are dropped: near the horizon a seedling is a few pixels, and
a box there teaches noise. Dropping a box but keeping its plant in the picture would teach the opposite lie
(a plant labelled as background), so by default (``crop_far``) the image is cut below the lowest dropped plant:
what remains is the near field, where every maize plant is labelled. A first run that kept the far field
(600 images, ~280 boxes an image, most under 8 px) plateaued at val mAP@0.5 0.16; the row fit needs the near
plants, not the horizon.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from cropline.datasets.boxes import ImageBoxes
from cropline.datasets.formats import boxes_to_yolo, write_yolo_labels
from cropline.errors import InputError
from cropline.fileio import atomic_dir, atomic_open
from cropline.geometry.camfile import CameraFile
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount
from cropline.synth.field import FieldScene, FieldSpec
from cropline.synth.lighting import LightingSpec
from cropline.synth.plants import KIND_MAIZE
from cropline.synth.texture import TextureSpec

SIZES_PX = ((640, 480), (856, 480), (800, 600), (1280, 720))
STAGES = ("V1", "V2", "V3", "V4", "V5", "V6")
ROW_SPACINGS_MM = (450.0, 500.0, 600.0, 750.0, 762.0, 900.0)
MIN_KEPT_SHARE = 0.3  # a far-field crop must keep this share of the image height, else the view is drawn again
MAX_REDRAWS = 20
SOILS_RGB = ((140, 130, 120), (120, 100, 82), (96, 82, 70), (150, 120, 95), (110, 108, 104))  # BGR-ish tones


@dataclass(frozen=True)
class ForwardDatasetSpec:
    """How many views, how they are split, and the sensor-side ranges."""

    n_images: int = 1000
    seed: int = 0
    val_fraction: float = 0.15
    sizes_px: tuple[tuple[int, int], ...] = SIZES_PX
    max_side_px: int | None = None  # downscale every draw to at most this (fast tests, small models)
    min_box_px: float = 4.0
    crop_far: bool = True  # cut the image below the lowest dropped (too small) plant; see the module docstring
    jpeg_quality: tuple[int, int] = (55, 95)

    def __post_init__(self) -> None:
        if not 1 <= self.n_images <= 1_000_000:
            raise InputError(f"n_images must be in [1, 1000000], got {self.n_images}", field="-n")
        if not 0.0 <= self.val_fraction < 1.0:
            raise InputError(f"must be in [0, 1), got {self.val_fraction}", field="--val-fraction")


@dataclass(frozen=True)
class View:
    """One image's draw (what ``views.csv`` records)."""

    camera: CameraFile
    field: FieldSpec
    lateral_mm: float
    forward_mm: float
    heading_deg: float
    motion_blur_mm: float
    noise_dn: float
    jpeg_quality: int


def random_view(rng: np.random.Generator, spec: ForwardDatasetSpec, index: int) -> View:
    """A camera that sees the ground, a field and light, drawn from the module docstring's ranges."""
    for _ in range(100):
        w, h = spec.sizes_px[int(rng.integers(len(spec.sizes_px)))]
        if spec.max_side_px and max(w, h) > spec.max_side_px:
            s = spec.max_side_px / max(w, h)
            w, h = int(round(w * s / 2) * 2), int(round(h * s / 2) * 2)
        hfov = rng.uniform(50.0, 90.0)
        fx = w / 2 / math.tan(math.radians(hfov / 2))
        dist = (rng.uniform(-0.25, 0.05), rng.uniform(0.0, 0.04), 0.0, 0.0, 0.0) if rng.random() < 0.6 else ()
        intr = CameraIntrinsics.from_pinhole(fx, fx * rng.uniform(0.98, 1.02), w / 2 * rng.uniform(0.97, 1.03),
                                             h / 2 * rng.uniform(0.97, 1.03), w, h, dist)
        mount = CameraMount(rng.uniform(1200.0, 3000.0), rng.uniform(15.0, 50.0), rng.uniform(-3.0, 3.0),
                            rng.uniform(-5.0, 5.0))
        camera = CameraFile(intr, mount, camera_name=f"forward_{index}")
        if camera.model().sees_ground():
            break
    else:  # pragma: no cover - the ranges always admit a camera that sees the ground
        raise RuntimeError("no camera that sees the ground was drawn")
    spacing = float(rng.choice(ROW_SPACINGS_MM))
    soil = SOILS_RGB[int(rng.integers(len(SOILS_RGB)))]
    texture = replace(TextureSpec(), soil_rgb=soil, soil_dark_rgb=tuple(int(c * 0.6) for c in soil),
                      straw_cover=float(rng.uniform(0.0, 0.9)), straw_age=float(rng.uniform(0.1, 0.9)),
                      texel_mm=4.0)
    lighting = replace(LightingSpec(), brightness=float(rng.uniform(0.6, 1.4)),
                       colour_temperature=float(rng.uniform(-0.5, 0.5)),
                       sun_elevation_deg=float(rng.uniform(10.0, 80.0)),
                       sun_azimuth_deg=float(rng.uniform(0.0, 360.0)),
                       cloud_shadow=float(rng.uniform(0.2, 0.8)) if rng.random() < 0.4 else 0.0,
                       tractor_shadow=float(rng.uniform(0.2, 0.8)) if rng.random() < 0.3 else 0.0)
    weeds = float(rng.uniform(0.0, 8.0)) if rng.random() < 0.8 else 0.0
    field = FieldSpec(row_spacing_mm=spacing, plant_spacing_mm=float(rng.uniform(150.0, 350.0)),
                      stage=STAGES[int(rng.integers(len(STAGES)))], missing_rate=float(rng.uniform(0.0, 0.3)),
                      weeds_per_m2=weeds, texture=texture, lighting=lighting, seed=int(rng.integers(2**31)),
                      y_start_mm=-3000.0, length_mm=18_000.0)
    lo, hi = spec.jpeg_quality
    return View(camera, field, lateral_mm=float(rng.uniform(-spacing / 2, spacing / 2)),
                forward_mm=float(rng.uniform(0.0, 2000.0)), heading_deg=float(rng.uniform(-8.0, 8.0)),
                motion_blur_mm=float(rng.uniform(0.0, 30.0)) if rng.random() < 0.5 else 0.0,
                noise_dn=float(rng.uniform(0.0, 6.0)), jpeg_quality=int(rng.integers(lo, hi + 1)))


def render_view(view: View, min_box_px: float, crop_far: bool = False) -> tuple[np.ndarray, ImageBoxes]:
    """The image (after JPEG round trip) and its maize boxes; ``crop_far`` cuts off the rows of the image that
    hold maize smaller than ``min_box_px``, so no plant left in the picture is unlabelled."""
    scene = FieldScene(view.field, view.camera.model())
    frame = scene.render(view.lateral_mm, view.forward_mm, view.heading_deg, motion_blur_mm=view.motion_blur_mm,
                         noise_dn=view.noise_dn, noise_seed=view.field.seed)
    ok, jpg = cv2.imencode(".jpg", frame.image_bgr, [cv2.IMWRITE_JPEG_QUALITY, view.jpeg_quality])
    image = cv2.imdecode(jpg, cv2.IMREAD_COLOR) if ok else frame.image_bgr
    p = frame.plants
    xyxy = p.xyxy_px
    side = np.minimum(xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]) if len(xyxy) else np.zeros(0)
    maize = p.kind == KIND_MAIZE
    keep = maize & (side >= min_box_px)
    h, w = image.shape[:2]
    xyxy = xyxy[keep]
    # a plant cut by the image border is small only because it is cut: it does not mark the far field
    inside = (p.xyxy_px[:, 0] > 1) & (p.xyxy_px[:, 1] > 1) & (p.xyxy_px[:, 2] < w - 1) & (p.xyxy_px[:, 3] < h - 1)
    small = maize & ~keep & inside
    if crop_far and small.any():
        y_cut = int(min(h - 1, max(0.0, np.ceil(p.xyxy_px[small, 3].max()))))
        image = np.ascontiguousarray(image[y_cut:])
        xyxy = xyxy.copy()
        xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]] - y_cut, 0.0, h - y_cut)
        # a large plant cut by the line stays labelled when enough of it is left to look like a plant
        xyxy = xyxy[(xyxy[:, 3] - xyxy[:, 1]) >= min_box_px]
        h = h - y_cut
    return image, ImageBoxes(xyxy, np.zeros(len(xyxy), np.int64), (w, h))


VIEW_COLUMNS = ("image", "split", "width_px", "height_px", "kept_height_px", "fx_px", "k1", "height_mm", "pitch_deg", "roll_deg",
                "yaw_deg", "lateral_mm", "heading_deg", "stage", "row_spacing_mm", "plant_spacing_mm",
                "weeds_per_m2", "missing_rate", "straw_cover", "brightness", "sun_elevation_deg", "cloud_shadow",
                "tractor_shadow", "motion_blur_mm", "noise_dn", "jpeg_quality", "boxes")


def build_forward_dataset(out: str | Path, spec: ForwardDatasetSpec, *, force: bool = False,
                          progress: bool = True) -> dict:
    """Render ``spec.n_images`` views into a YOLO dataset at ``out`` (atomically); returns counts per split."""
    from tqdm import tqdm

    rng = np.random.default_rng(spec.seed)
    n_val = int(round(spec.n_images * spec.val_fraction))
    counts = {"train": [0, 0], "val": [0, 0]}  # images, boxes
    redrawn = 0
    with atomic_dir(out, force=force) as tmp:
        with open(tmp / "views.csv", "w", newline="") as fh:
            table = csv.writer(fh)
            table.writerow(VIEW_COLUMNS)
            for i in tqdm(range(spec.n_images), desc="forward dataset", unit="img", disable=not progress):
                split = "val" if i < n_val else "train"  # every draw is independent: the first ones are val
                for _ in range(MAX_REDRAWS):  # a crop that leaves a sliver (tiny seedlings everywhere): draw again
                    view = random_view(rng, spec, i)
                    image, boxes = render_view(view, spec.min_box_px, spec.crop_far)
                    if image.shape[0] >= MIN_KEPT_SHARE * view.camera.intrinsics.height_px:
                        break
                    redrawn += 1
                name = f"fwd_{spec.seed}_{i:06d}"
                (tmp / "images" / split).mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(tmp / "images" / split / f"{name}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 97])
                write_yolo_labels(tmp / "labels" / split / f"{name}.txt", boxes_to_yolo(boxes), atomic=False)
                counts[split][0] += 1
                counts[split][1] += len(boxes.class_id)
                c, m, f = view.camera.intrinsics, view.camera.mount, view.field
                k1 = float(c.dist_coeffs[0]) if c.dist_coeffs.size else 0.0
                table.writerow([f"images/{split}/{name}.jpg", split, c.width_px, c.height_px, image.shape[0], round(c.fx, 2),
                                round(k1, 4), round(m.height_mm), round(m.pitch_deg, 2), round(m.roll_deg, 2),
                                round(m.yaw_deg, 2), round(view.lateral_mm, 1), round(view.heading_deg, 2), f.stage,
                                f.row_spacing_mm, round(f.plant_spacing_mm), round(f.weeds_per_m2, 2),
                                round(f.missing_rate, 3), round(f.texture.straw_cover, 2),
                                round(f.lighting.brightness, 2), round(f.lighting.sun_elevation_deg, 1),
                                round(f.lighting.cloud_shadow, 2), round(f.lighting.tractor_shadow, 2),
                                round(view.motion_blur_mm, 1), round(view.noise_dn, 2), view.jpeg_quality,
                                len(boxes.class_id)])
        for split in ("train", "val"):  # every split named, even when empty
            (tmp / "images" / split).mkdir(parents=True, exist_ok=True)
            (tmp / "labels" / split).mkdir(parents=True, exist_ok=True)
        with atomic_open(tmp / "dataset.yaml", "w") as fh:
            fh.write("# cropline synth forward-dataset: forward-view maize seedlings, exact boxes (views.csv)\n"
                     f"# seed {spec.seed}, {spec.n_images} images\n"
                     "path: .\ntrain: images/train\nval: images/val\nnames:\n  0: maize\n"
                     "image_kind: frames  # whole camera frames, resized: never tile a larger frame\n")
    out_counts: dict = {split: {"images": n, "boxes": b} for split, (n, b) in counts.items()}
    out_counts["redrawn"] = redrawn
    return out_counts
