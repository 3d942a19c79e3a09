"""Top-down, drone-style synthetic images of maize seedling rows with exact boxes and plant points.

The paper trained its detector on 400 UAV photos of maize seedlings cut into 3 × 3 tiles. This generator makes
such photos with exact ground truth, deterministically for a seed, so that tiling, splitting, stitching and
the detector can be tested against known answers. One image:

* soil: a random brown, fractal value noise (moisture), per-pixel grain, clods and light straw strands;
* rows of seedlings at ``row_spacing_px``, their direction rotated by a random angle, a random phase across the
  rows; plants at ``plant_spacing_px`` along a row with jitter, some missing;
* each seedling: 3–6 leaves radiating from the stem, each a tapering, slightly curved blade of its own shade of
  green, with a lighter midrib and a soft cast shadow; sizes vary per plant and per image (growth stage);
* weeds between and in the rows, NOT maize: broadleaf rosettes of round leaves and grass tufts of thin blades,
  unlabelled by default or labelled as class 1 ``weed`` (``label_weeds``);
* lighting: global gain, colour temperature, a linear brightness gradient and soft cloud shadows, sensor noise.

Ground truth, in the pixel frame of :mod:`cropline.datasets.boxes` (origin at the top-left corner of the top-left
pixel): a plant's box bounds exactly the pixels of its leaf mask (clipped to the image; plants whose stem is
outside the image are not drawn); its point is the stem position. Image ``i`` of a run with seed ``s`` depends
only on ``(s, i)``, so the first 10 images of ``-n 400`` equal those of ``-n 10``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from cropline.datasets.boxes import ImageBoxes
from cropline.errors import ConfigError

MAIZE, WEED = 0, 1
NAMES_MAIZE: tuple[str, ...] = ("maize",)
NAMES_WITH_WEED: tuple[str, ...] = ("maize", "weed")
_SUBPIXEL_BITS = 4  # fixed-point bits for cv2.fillPoly, so leaf shapes are not snapped to whole pixels
_SUBPIXEL = 1 << _SUBPIXEL_BITS
_DULL_GREEN = np.array([72, 96, 76], np.float32)  # BGR of maize seedlings in the maize_uav photos (median ExG mask)


@dataclass(frozen=True)
class DroneSpec:
    """What the synthetic drone images look like. Lengths in pixels, angles in degrees, colours BGR 0–255.

    Attributes:
        width_px, height_px: image size.
        row_spacing_px: distance between neighbouring seedling rows (across the rows).
        plant_spacing_px: mean distance between plants along a row.
        plant_jitter: standard deviation of a plant's position along the row, as a fraction of the spacing.
        row_wander_px: standard deviation of a plant's position across its row.
        missing_fraction: probability that a planting position is empty.
        leaf_length_px: (min, max) leaf length of the seedlings in an image; each image draws a growth stage in
            this range and each plant varies ±25 % around it.
        leaves: (min, max) number of leaves per seedling.
        row_angle_deg: (min, max) of the row direction, 0 = rows along the image's u axis.
        weeds_per_mpx: weeds per million pixels (0: none).
        label_weeds: label weeds as class 1 ``weed``; otherwise they are unlabelled distractors.
        gain: (min, max) global brightness factor.
        gradient: maximum relative brightness change across the image from a linear gradient.
        cloud_shadow: maximum relative darkening by soft cloud shadows.
        straw_per_mpx: light straw strands per million pixels.
        noise_sigma: sensor noise standard deviation, grey levels.
        leaf_vividness: (min, max) per image of how far leaf colours are from a dull grey-green (1: vivid
            green; real 12 m drone photos are dull, around 0.4–0.6, from haze and JPEG chroma subsampling).
    """

    width_px: int = 768
    height_px: int = 576
    row_spacing_px: float = 120.0
    plant_spacing_px: float = 46.0
    plant_jitter: float = 0.15
    row_wander_px: float = 2.5
    missing_fraction: float = 0.08
    leaf_length_px: tuple[float, float] = (8.0, 18.0)
    leaves: tuple[int, int] = (3, 6)
    row_angle_deg: tuple[float, float] = (-90.0, 90.0)
    weeds_per_mpx: float = 40.0
    label_weeds: bool = False
    gain: tuple[float, float] = (0.75, 1.25)
    gradient: float = 0.25
    cloud_shadow: float = 0.25
    straw_per_mpx: float = 900.0
    noise_sigma: float = 2.5
    leaf_vividness: tuple[float, float] = (0.35, 0.9)

    def __post_init__(self) -> None:
        if self.width_px < 16 or self.height_px < 16:
            raise ConfigError(f"image must be at least 16×16 px, got {self.width_px}×{self.height_px}", field="size")
        for name in ("row_spacing_px", "plant_spacing_px"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"must be positive, got {getattr(self, name)}", field=name)
        if not 0 < self.leaf_length_px[0] <= self.leaf_length_px[1]:
            raise ConfigError(f"need 0 < min <= max, got {self.leaf_length_px}", field="leaf_length_px")
        if not 1 <= self.leaves[0] <= self.leaves[1]:
            raise ConfigError(f"need 1 <= min <= max, got {self.leaves}", field="leaves")
        if not 0 <= self.missing_fraction < 1:
            raise ConfigError(f"must be in [0, 1), got {self.missing_fraction}", field="missing_fraction")

    @property
    def names(self) -> tuple[str, ...]:
        return NAMES_WITH_WEED if self.label_weeds else NAMES_MAIZE


@dataclass(frozen=True)
class DroneImage:
    """One synthetic drone image and its ground truth.

    Attributes:
        image_bgr: shape ``(H, W, 3)`` uint8 BGR.
        boxes: maize boxes (class 0), then weed boxes (class 1) when weeds are labelled.
        uv_px: shape ``(P, 2)`` float64 stem position of every maize plant, image pixels, same order as its box.
        weeds_uv_px: shape ``(Q, 2)`` float64 centre of every weed, labelled or not.
        row_angle_deg: row direction, degrees from the image's u axis.
    """

    image_bgr: np.ndarray
    boxes: ImageBoxes
    uv_px: np.ndarray
    weeds_uv_px: np.ndarray
    row_angle_deg: float


def image_rng(seed: int, index: int) -> np.random.Generator:
    """The generator for image ``index`` of a run with ``seed``: independent of how many images are made."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def render_drone_image(spec: DroneSpec, rng: np.random.Generator) -> DroneImage:
    """Render one image (module docstring for what is in it). Deterministic for the state of ``rng``."""
    w, h = spec.width_px, spec.height_px
    image = _soil(spec, rng).astype(np.float32)
    angle = float(rng.uniform(*spec.row_angle_deg))
    stems = _stem_positions(spec, angle, rng)
    sun = rng.uniform(0, 2 * math.pi)
    shadow_uv = np.array([math.cos(sun), math.sin(sun)]) * rng.uniform(1.0, 2.5)
    growth = rng.uniform(*spec.leaf_length_px)
    vivid = rng.uniform(*spec.leaf_vividness)

    weed_count = rng.poisson(spec.weeds_per_mpx * w * h / 1e6)
    weeds = np.column_stack((rng.uniform(0, w, weed_count), rng.uniform(0, h, weed_count)))
    boxes: list[np.ndarray] = []
    classes: list[int] = []
    kept_stems: list[np.ndarray] = []
    # Weeds first (plants then overlap them), but their boxes are listed after the maize boxes.
    weed_boxes = [_draw_weed(image, centre, growth, shadow_uv, vivid, rng) for centre in weeds]
    for stem in stems:
        box = _draw_seedling(image, stem, growth * rng.uniform(0.75, 1.25), shadow_uv, vivid, spec, rng)
        if box is not None:
            boxes.append(box)
            classes.append(MAIZE)
            kept_stems.append(stem)
    if spec.label_weeds:
        for box in weed_boxes:
            if box is not None:
                boxes.append(box)
                classes.append(WEED)
    image = _lighting(image, spec, rng)
    image = cv2.GaussianBlur(image, (0, 0), 0.6)
    image += rng.standard_normal(image.shape, dtype=np.float32) * np.float32(spec.noise_sigma)
    out = np.clip(image + 0.5, 0, 255).astype(np.uint8)
    return DroneImage(out, ImageBoxes(np.array(boxes).reshape(-1, 4), np.array(classes, dtype=np.int64), (w, h)),
                      np.array(kept_stems, dtype=np.float64).reshape(-1, 2), weeds, angle)


# ------------------------------------------------------------------------------------------------ scene parts
def _value_noise(h: int, w: int, cell_px: float, rng: np.random.Generator) -> np.ndarray:
    """Smooth noise in ``[0, 1]``, shape ``(h, w)`` float32, features about ``cell_px`` across."""
    gh, gw = max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2)
    grid = rng.random((gh, gw)).astype(np.float32)
    return np.clip(cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC), 0, 1)


def _soil(spec: DroneSpec, rng: np.random.Generator) -> np.ndarray:
    h, w = spec.height_px, spec.width_px
    base = np.array([70, 80, 94], np.float32) * rng.uniform(0.8, 1.2) + rng.normal(0, 4, 3).astype(np.float32)
    moist = sum(a * (_value_noise(h, w, c, rng) - 0.5) for a, c in ((0.5, 90), (0.3, 24), (0.2, 6)))
    grain = rng.random((h, w)).astype(np.float32) - 0.5
    soil = base[None, None, :] * (1 + 0.45 * moist + 0.35 * grain)[..., None]
    n_clods = int(rng.poisson(2500 * w * h / 1e6))
    centres = (np.column_stack((rng.uniform(0, w, n_clods), rng.uniform(0, h, n_clods))) * _SUBPIXEL).astype(int)
    axes = (np.column_stack((rng.uniform(1.5, 5, n_clods), rng.uniform(1, 3.5, n_clods))) * _SUBPIXEL).astype(int)
    shades = rng.choice(np.array([0.7, 0.82, 0.9, 1.15], np.float32), n_clods)
    tilts = rng.uniform(0, 180, n_clods)
    for c, ax, shade, tilt in zip(centres.tolist(), axes.tolist(), shades.tolist(), tilts.tolist(), strict=True):
        colour = (float(base[0] * shade), float(base[1] * shade), float(base[2] * shade))
        cv2.ellipse(soil, c, ax, tilt, 0, 360, colour, -1, cv2.LINE_AA, _SUBPIXEL_BITS)
    n_straw = int(rng.poisson(spec.straw_per_mpx * w * h / 1e6))
    p = np.column_stack((rng.uniform(0, w, n_straw), rng.uniform(0, h, n_straw)))
    a = rng.uniform(0, 2 * math.pi, n_straw)
    q = p + rng.uniform(4, 30, n_straw)[:, None] * np.column_stack((np.cos(a), np.sin(a)))
    bright = rng.uniform(0.7, 1.1, n_straw)
    straw = np.array([150, 170, 185], np.float32)
    for p0, p1, b in zip((p * _SUBPIXEL).astype(int).tolist(), (q * _SUBPIXEL).astype(int).tolist(),
                         bright.tolist(), strict=True):
        colour = (float(straw[0] * b), float(straw[1] * b), float(straw[2] * b))
        cv2.line(soil, p0, p1, colour, 1, cv2.LINE_AA, _SUBPIXEL_BITS)
    return soil


def _stem_positions(spec: DroneSpec, angle_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Stem positions ``(N, 2)`` px of all seedlings whose stem falls inside the image."""
    w, h = spec.width_px, spec.height_px
    a = math.radians(angle_deg)
    along = np.array([math.cos(a), math.sin(a)])
    across = np.array([-math.sin(a), math.cos(a)])
    centre = np.array([w / 2, h / 2])
    reach = math.hypot(w, h) / 2
    phase = rng.uniform(0, spec.row_spacing_px)
    rows = np.arange(-math.ceil(reach / spec.row_spacing_px) - 1, math.ceil(reach / spec.row_spacing_px) + 2)
    stems = []
    for k in rows:
        offset = k * spec.row_spacing_px + phase - spec.row_spacing_px / 2
        start = rng.uniform(0, spec.plant_spacing_px)
        t = np.arange(-reach - start, reach + spec.plant_spacing_px, spec.plant_spacing_px)
        t = t + rng.normal(0, spec.plant_jitter * spec.plant_spacing_px, len(t))
        t = t[rng.random(len(t)) >= spec.missing_fraction]
        wander = rng.normal(0, spec.row_wander_px, len(t))
        pts = centre + offset * across + t[:, None] * along + wander[:, None] * across
        stems.append(pts)
    pts = np.concatenate(stems) if stems else np.zeros((0, 2))
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    return pts[inside]


_LEAF_S = np.linspace(0.0, 1.0, 9)[:, None]  # positions along a leaf, base (0) to tip (1)
_LEAF_PROFILE = np.sin(np.pi * _LEAF_S ** 0.75)  # blade half-width profile: widest past the middle, pointed tip


def _leaf_polygon(base: np.ndarray, angle: float, length: float, width: float, bend: float) -> np.ndarray:
    """A tapering, curved blade from ``base`` as a closed polygon ``(18, 2)`` px."""
    d = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-d[1], d[0]])
    centre = base + (_LEAF_S * length) * d + (bend * length * _LEAF_S ** 2) * n
    half = width / 2 * _LEAF_PROFILE + 0.35
    return np.concatenate((centre + half * n, (centre - half * n)[::-1]))


def _draw_plant(image: np.ndarray, polys: list[np.ndarray], colours: list[np.ndarray], shadow_uv: np.ndarray,
                midribs: list[np.ndarray] | None = None) -> np.ndarray | None:
    """Composite one plant's leaves (and their shadow) into ``image`` in place; return its exact box or None.

    The box bounds the plant's binary leaf mask: the pixels whose colour the plant sets.
    """
    h, w = image.shape[:2]
    allpts = np.concatenate(polys)
    x0 = int(max(math.floor(allpts[:, 0].min() - abs(shadow_uv[0]) - 2), 0))
    y0 = int(max(math.floor(allpts[:, 1].min() - abs(shadow_uv[1]) - 2), 0))
    x1 = int(min(math.ceil(allpts[:, 0].max() + abs(shadow_uv[0]) + 3), w))
    y1 = int(min(math.ceil(allpts[:, 1].max() + abs(shadow_uv[1]) + 3), h))
    if x1 <= x0 or y1 <= y0:
        return None
    patch = image[y0:y1, x0:x1]
    offset = np.array([x0, y0])
    shadow = np.zeros(patch.shape[:2], np.uint8)
    fixed = [np.round((p - offset) * _SUBPIXEL).astype(np.int32) for p in polys]
    shifted = [np.round((p - offset + shadow_uv) * _SUBPIXEL).astype(np.int32) for p in polys]
    cv2.fillPoly(shadow, shifted, 255, cv2.LINE_AA, _SUBPIXEL_BITS)
    patch *= (1 - 0.35 * cv2.GaussianBlur(shadow, (0, 0), 1.2).astype(np.float32) / 255)[..., None]
    mask = np.zeros(patch.shape[:2], np.uint8)
    for poly, colour in zip(fixed, colours, strict=True):
        leaf = np.zeros_like(mask)
        cv2.fillPoly(leaf, [poly], 1, cv2.LINE_8, _SUBPIXEL_BITS)
        patch[leaf > 0] = colour
        mask |= leaf
    for rib in midribs or []:
        line = np.round((rib - offset) * _SUBPIXEL).astype(np.int32)
        rib_layer = patch.copy()
        cv2.polylines(rib_layer, [line], False, (0, 0, 0), 1, cv2.LINE_AA, _SUBPIXEL_BITS)
        lighter = (rib_layer.sum(axis=2) < patch.sum(axis=2) - 1) & (mask > 0)
        patch[lighter] = np.minimum(patch[lighter] * 1.18 + 8, 255)
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return None
    return np.array([xs.min() + x0, ys.min() + y0, xs.max() + x0 + 1, ys.max() + y0 + 1], dtype=np.float64)


def _muted(green_bgr: np.ndarray, vivid: float) -> np.ndarray:
    """Blend a leaf colour toward the dull grey-green of a hazy drone photo (``vivid`` 1: unchanged)."""
    return _DULL_GREEN + vivid * (green_bgr - _DULL_GREEN)


def _draw_seedling(image: np.ndarray, stem: np.ndarray, leaf_length: float, shadow_uv: np.ndarray,
                   vivid: float, spec: DroneSpec, rng: np.random.Generator) -> np.ndarray | None:
    n = int(rng.integers(spec.leaves[0], spec.leaves[1] + 1))
    start = rng.uniform(0, 2 * math.pi)
    base_green = _muted(np.array([rng.uniform(40, 70), rng.uniform(130, 170), rng.uniform(60, 95)], np.float32),
                        vivid)
    polys, colours, ribs = [], [], []
    for i in range(n):
        angle = start + 2 * math.pi * i / n + rng.normal(0, 0.25)
        length = leaf_length * rng.uniform(0.6, 1.0) * (0.7 if i == n - 1 else 1.0)  # the youngest leaf is short
        width = max(length * rng.uniform(0.2, 0.32), 2.0)
        bend = rng.normal(0, 0.15)
        poly = _leaf_polygon(stem, angle, length, width, bend)
        polys.append(poly)
        colours.append(np.clip(base_green * rng.uniform(0.8, 1.15), 0, 255))
        ribs.append((poly[:9] + poly[::-1][:9]) / 2)
    return _draw_plant(image, polys, colours, shadow_uv, ribs)


def _draw_weed(image: np.ndarray, centre: np.ndarray, size: float, shadow_uv: np.ndarray, vivid: float,
               rng: np.random.Generator) -> np.ndarray | None:
    polys, colours = [], []
    if rng.random() < 0.6:  # broadleaf rosette: round leaves, yellower or bluer than maize
        green = _muted(np.array([rng.uniform(30, 80), rng.uniform(120, 175), rng.uniform(90, 140)], np.float32), vivid)
        for i in range(int(rng.integers(2, 6))):
            a = 2 * math.pi * i / 5 + rng.normal(0, 0.4)
            r = size * rng.uniform(0.2, 0.45)
            c = centre + r * np.array([math.cos(a), math.sin(a)])
            t = np.linspace(0, 2 * math.pi, 12, endpoint=False)
            polys.append(c + np.column_stack((np.cos(t), np.sin(t))) * r * rng.uniform(0.7, 1.0))
            colours.append(np.clip(green * rng.uniform(0.85, 1.1), 0, 255))
    else:  # grass tuft: many thin blades
        green = _muted(np.array([rng.uniform(50, 80), rng.uniform(140, 170), rng.uniform(100, 130)], np.float32), vivid)
        for _ in range(int(rng.integers(4, 9))):
            a = rng.uniform(0, 2 * math.pi)
            polys.append(_leaf_polygon(centre, a, size * rng.uniform(0.5, 1.1), 1.2, rng.normal(0, 0.2)))
            colours.append(np.clip(green * rng.uniform(0.85, 1.1), 0, 255))
    return _draw_plant(image, polys, colours, shadow_uv)


def _lighting(image: np.ndarray, spec: DroneSpec, rng: np.random.Generator) -> np.ndarray:
    h, w = image.shape[:2]
    gain = rng.uniform(*spec.gain)
    temperature = np.array([rng.uniform(0.9, 1.1), 1.0, rng.uniform(0.9, 1.1)], np.float32)  # B, G, R
    a = rng.uniform(0, 2 * math.pi)
    half_diagonal = math.hypot(w, h) / 2
    ramp_u = (np.arange(w, dtype=np.float32) - w / 2) * np.float32(math.cos(a) / half_diagonal)
    ramp_v = (np.arange(h, dtype=np.float32) - h / 2) * np.float32(math.sin(a) / half_diagonal)
    field = 1 + np.float32(spec.gradient * rng.uniform(0, 1)) * (ramp_v[:, None] + ramp_u[None, :])
    clouds = 1 - np.float32(spec.cloud_shadow * rng.uniform(0, 1)) * np.clip(
        _value_noise(h, w, max(w, h) / 3, rng) * 2 - 0.8, 0, 1)
    image *= (np.float32(gain) * field * clouds)[..., None]
    image *= temperature[None, None, :]
    return image


# ------------------------------------------------------------------------------------------------ whole runs
@dataclass(frozen=True)
class DroneRunReport:
    images: int
    boxes: int
    weeds: int
    names: tuple[str, ...]
    out: Path

    def summary(self) -> str:
        weeds = "labelled as class 1" if "weed" in self.names else "not labelled"
        return (f"{self.images} images, {self.boxes} boxes ({self.weeds} weeds drawn, {weeds}) → {self.out}\n"
                f"  images/ labels/ (YOLO) annotations/ (VOC) points/ classes.txt scenes.csv")


def generate_drone_dataset(out: str | Path, n: int, seed: int = 0, spec: DroneSpec = DroneSpec(), *,
                           force: bool = False, progress: bool = True, voc: bool = True) -> DroneRunReport:
    """Write ``n`` drone images with YOLO labels, VOC XML, plant points and ``scenes.csv`` into a new folder.

    Layout: ``images/drone_0000.jpg``, ``labels/drone_0000.txt``, ``annotations/drone_0000.xml``,
    ``points/drone_0000.txt`` (``x,y`` per maize plant), ``classes.txt``, ``scenes.csv`` (row angle, counts).
    """
    from cropline.datasets.formats import boxes_to_yolo, write_points, write_voc_xml, write_yolo_labels
    from cropline.datasets.images import write_image
    from cropline.fileio import atomic_dir, atomic_open

    if n < 1:
        raise ConfigError(f"need at least one image, got {n}", field="n")
    out = Path(out)
    total_boxes = total_weeds = 0
    rows = []
    with atomic_dir(out, force=force) as tmp:
        for i in tqdm(range(n), desc="synth drone", unit="img", disable=not progress):
            scene = render_drone_image(spec, image_rng(seed, i))
            name = f"drone_{i:04d}"
            image_path = tmp / "images" / f"{name}.jpg"
            write_image(image_path, scene.image_bgr, atomic=False)
            write_yolo_labels(tmp / "labels" / f"{name}.txt", boxes_to_yolo(scene.boxes), atomic=False)
            if voc:
                write_voc_xml(tmp / "annotations" / f"{name}.xml", scene.boxes, spec.names,
                              image_path=out / "images" / f"{name}.jpg", atomic=False)
            write_points(tmp / "points" / f"{name}.txt", scene.uv_px, decimals=2, atomic=False)
            total_boxes += len(scene.boxes)
            total_weeds += len(scene.weeds_uv_px)
            rows.append(dict(image=f"images/{name}.jpg", row_angle_deg=f"{scene.row_angle_deg:.2f}",
                             maize=len(scene.uv_px), weeds=len(scene.weeds_uv_px), boxes=len(scene.boxes)))
        with atomic_open(tmp / "classes.txt", "w", encoding="utf-8") as fh:
            fh.write("".join(f"{name}\n" for name in spec.names))
        with atomic_open(tmp / "scenes.csv", "w", encoding="utf-8", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return DroneRunReport(n, total_boxes, total_weeds, spec.names, out)
