"""Maize seedlings and weeds as small 3-D meshes standing on the field plane.

Why 3-D: in a pitched forward view a seedling's leaves rise above its ground point, so its image box centre sits
above the point where the stem meets the soil. A detector-based pipeline must cope with that (the "ground-contact
point" option); flat stickers on the ground would hide the problem.

A plant is a stem plus leaves. Each leaf is a ribbon around a centre line that leaves the stem at a node height,
climbs at ``theta0`` and bends over to ``theta1`` at the tip (maize leaves arch and droop), with a width profile
per leaf shape. Maize leaves alternate in two opposite ranks (distichous), so a seedling seen from above is a
two-sided fan; broadleaf weeds are flat rosettes of ovate leaves; grass weeds are a few narrow, upright blades.

Everything here is in the FIELD frame (mm, ``x_field`` across the rows, ``y_field`` along them, ``z`` up, ground
``z = 0``); :mod:`cropline.synth.field` moves it into the tractor frame for each pose. Azimuths are clockwise from
``+y_field`` (the same sense as the tractor heading).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

KIND_NAMES = ("maize", "weed")
KIND_MAIZE, KIND_WEED = 0, 1
SPECIES = ("maize", "broadleaf", "grass")

# Points along a leaf's centre line; its outline polygon has twice as many.
LEAF_POINTS = 7
# Leaves that would dip below the soil are laid on it, this high (mm) so they stay in front of the ground.
_GROUND_CLEARANCE_MM = 0.5


@dataclass(frozen=True)
class GrowthStage:
    """A maize vegetative stage, as a seedling looks at it.

    Attributes:
        name: ``"V1"`` … ``"V6"`` (V-n: n leaves with a visible collar).
        n_leaves: leaves drawn, including the youngest, still-rolled whorl leaf.
        longest_leaf_mm: length of the longest (not the youngest) leaf.
        stem_mm: height of the youngest leaf's node above the soil.
    """

    name: str
    n_leaves: int
    longest_leaf_mm: float
    stem_mm: float


# Seedling sizes from field guides for maize V-stages (longest leaf ~ 7 cm at V1 to ~ 37 cm at V6).
GROWTH_STAGES: dict[str, GrowthStage] = {s.name: s for s in (
    GrowthStage("V1", 2, 70.0, 12.0),
    GrowthStage("V2", 3, 110.0, 22.0),
    GrowthStage("V3", 4, 160.0, 32.0),
    GrowthStage("V4", 5, 220.0, 45.0),
    GrowthStage("V5", 6, 290.0, 60.0),
    GrowthStage("V6", 7, 370.0, 80.0),
)}


def growth_stage(name: str) -> GrowthStage:
    """Look up a stage by name (case-insensitive); the error lists the valid ones."""
    key = name.strip().upper()
    if key not in GROWTH_STAGES:
        raise ValueError(f"unknown growth stage {name!r}; expected one of {', '.join(GROWTH_STAGES)}")
    return GROWTH_STAGES[key]


@dataclass(frozen=True)
class PlantLayout:
    """Where every plant of a field stands, one entry per plant (plant id = index).

    Attributes:
        xy_field_mm: shape ``(P, 2)`` float64, ground (stem) point in the field frame, mm.
        kind: shape ``(P,)`` int8, :data:`KIND_MAIZE` or :data:`KIND_WEED`.
        species: shape ``(P,)`` str, one of :data:`SPECIES`.
        stage: shape ``(P,)`` str, the growth stage (``"V4"``) for maize, ``""`` for weeds.
        size_factor: shape ``(P,)`` float64, multiplies every length of the plant (plant-to-plant variation).
        azimuth_deg: shape ``(P,)`` float64, direction of the first leaf, clockwise from ``+y_field``.
        row_index: shape ``(P,)`` int64, the seed row (0 = centre row at ``x_field = 0``, positive to the right);
            for weeds the nearest row.
        missing: shape ``(P,)`` bool, a seed position where no plant came up (kept for the ground truth, not drawn).
    """

    xy_field_mm: np.ndarray
    kind: np.ndarray
    species: np.ndarray
    stage: np.ndarray
    size_factor: np.ndarray
    azimuth_deg: np.ndarray
    row_index: np.ndarray
    missing: np.ndarray

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy_field_mm, dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        casts = {"kind": np.int8, "species": str, "stage": str, "size_factor": np.float64,
                 "azimuth_deg": np.float64, "row_index": np.int64, "missing": bool}
        object.__setattr__(self, "xy_field_mm", xy)
        for name, dtype in casts.items():
            arr = np.asarray(getattr(self, name)).astype(dtype).reshape(-1)
            if arr.shape != (n,):
                raise ValueError(f"PlantLayout: xy_field_mm has {n} rows but {name} has shape {arr.shape}; "
                                 f"expected ({n},)")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.xy_field_mm)

    @classmethod
    def single(cls, xy_field_mm: np.ndarray, *, species: str = "maize", stage: str = "V4",
               azimuth_deg: float = 0.0) -> PlantLayout:
        """One plant of a kind at each of the given field points ``(N, 2)`` mm (for tests and markers)."""
        xy = np.asarray(xy_field_mm, dtype=np.float64).reshape(-1, 2)
        n = len(xy)
        kind = KIND_MAIZE if species == "maize" else KIND_WEED
        return cls(xy, np.full(n, kind), np.full(n, species), np.full(n, stage if kind == KIND_MAIZE else ""),
                   np.ones(n), np.full(n, azimuth_deg), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool))


def row_positions_mm(n_rows: int, row_spacing_mm: float) -> np.ndarray:
    """``x_field`` of the seed rows, shape ``(n_rows,)``: row 0 at 0, the extra row of an even count on the right."""
    k = np.arange(n_rows) - (n_rows - 1) // 2
    return k * row_spacing_mm


def layout_field(*, n_rows: int, row_spacing_mm: float, plant_spacing_mm: float, y_range_mm: tuple[float, float],
                 stage: str, missing_rate: float, jitter_along_mm: float, jitter_across_mm: float,
                 size_jitter: float, weeds_per_m2: float, weed_row_clearance_mm: float,
                 rng: np.random.Generator) -> PlantLayout:
    """Seed the rows and scatter the weeds. Deterministic for the state of ``rng``.

    Maize: one seed every ``plant_spacing_mm`` along each row, each moved by Gaussian jitter along and across the
    row; a seed is ``missing`` with probability ``missing_rate``. Weeds: a Poisson number over the planted width
    (``weeds_per_m2``), uniform, but kept ``weed_row_clearance_mm`` away from the seed rows, two thirds broadleaf,
    one third grass.
    """
    growth_stage(stage)
    if not 0.0 <= missing_rate < 1.0:
        raise ValueError(f"missing_rate must be in [0, 1), got {missing_rate}")
    y0, y1 = y_range_mm
    rows_x = row_positions_mm(n_rows, row_spacing_mm)
    n_per_row = max(int(math.floor((y1 - y0) / plant_spacing_mm)) + 1, 0)
    ys = y0 + np.arange(n_per_row) * plant_spacing_mm + rng.uniform(0, plant_spacing_mm)
    ys = ys[ys <= y1]
    row_idx = np.repeat(np.arange(n_rows) - (n_rows - 1) // 2, len(ys))
    x = np.repeat(rows_x, len(ys)) + rng.normal(0.0, jitter_across_mm, len(row_idx)) if jitter_across_mm > 0 \
        else np.repeat(rows_x, len(ys)).astype(np.float64)
    y = np.tile(ys, n_rows) + (rng.normal(0.0, jitter_along_mm, len(row_idx)) if jitter_along_mm > 0 else 0.0)
    n_maize = len(x)
    missing = rng.random(n_maize) < missing_rate
    size = np.exp(rng.normal(0.0, size_jitter, n_maize)) if size_jitter > 0 else np.ones(n_maize)
    azim = rng.uniform(0.0, 360.0, n_maize)

    x_lo, x_hi = rows_x[0] - row_spacing_mm / 2, rows_x[-1] + row_spacing_mm / 2
    area_m2 = (x_hi - x_lo) * (y1 - y0) / 1e6
    n_cand = rng.poisson(max(weeds_per_m2, 0.0) * area_m2 / max(1e-9, 1 - 2 * weed_row_clearance_mm / row_spacing_mm))
    wx = rng.uniform(x_lo, x_hi, n_cand)
    wy = rng.uniform(y0, y1, n_cand)
    nearest = np.clip(np.round(wx / row_spacing_mm), rows_x[0] / row_spacing_mm, rows_x[-1] / row_spacing_mm)
    keep = np.abs(wx - nearest * row_spacing_mm) >= weed_row_clearance_mm
    wx, wy, nearest = wx[keep], wy[keep], nearest[keep].astype(np.int64)
    n_weed = len(wx)
    species_w = np.where(rng.random(n_weed) < 2 / 3, "broadleaf", "grass")
    size_w = np.exp(rng.normal(0.0, 0.35, n_weed))
    azim_w = rng.uniform(0.0, 360.0, n_weed)

    return PlantLayout(
        xy_field_mm=np.vstack((np.column_stack((x, y)), np.column_stack((wx, wy)))),
        kind=np.concatenate((np.full(n_maize, KIND_MAIZE), np.full(n_weed, KIND_WEED))),
        species=np.concatenate((np.full(n_maize, "maize"), species_w)),
        stage=np.concatenate((np.full(n_maize, growth_stage(stage).name), np.full(n_weed, ""))),
        size_factor=np.concatenate((size, size_w)),
        azimuth_deg=np.concatenate((azim, azim_w)),
        row_index=np.concatenate((row_idx, nearest)),
        missing=np.concatenate((missing, np.zeros(n_weed, dtype=bool))),
    )


@dataclass(frozen=True)
class PlantMeshes:
    """Drawable parts (leaves and stems) of a layout's plants, in the field frame.

    Parts of one plant are contiguous and ``part_plant`` is non-decreasing; missing plants have no parts.

    Attributes:
        outline_field_mm: shape ``(M, 2 * LEAF_POINTS, 3)`` float64, each part's outline polygon ``(x, y, z)``, mm.
        midrib_field_mm: shape ``(M, LEAF_POINTS, 3)`` float64, each part's centre line.
        part_plant: shape ``(M,)`` int64, index of the part's plant in the layout.
        colour_bgr: shape ``(M, 3)`` uint8, the part's colour in full sun.
        height_mm: shape ``(P,)`` float64, highest point of each plant above the soil (0 when missing).
        reach_mm: shape ``(P,)`` float64, largest horizontal distance of any part from the plant's ground point.
    """

    outline_field_mm: np.ndarray
    midrib_field_mm: np.ndarray
    part_plant: np.ndarray
    colour_bgr: np.ndarray
    height_mm: np.ndarray
    reach_mm: np.ndarray


@dataclass(frozen=True)
class _PartParams:
    """Per-part shape parameters, one entry per part (private; built in bulk, then turned into polygons).

    ``base`` ``(m, 3)`` mm; angles in degrees (``theta0``/``theta1``: elevation at base / tip, ``roll``: twist of
    the blade about its centre line); ``shape`` indexes :func:`_width_profiles`; ``colour_rgb`` ``(m, 3)``.
    """

    plant: np.ndarray
    base: np.ndarray
    azimuth: np.ndarray
    length: np.ndarray
    width: np.ndarray
    theta0: np.ndarray
    theta1: np.ndarray
    roll: np.ndarray
    shape: np.ndarray
    colour_rgb: np.ndarray

    @classmethod
    def grid(cls, plant: np.ndarray, **fields: np.ndarray) -> _PartParams:
        """Parts laid out as ``(P, n)`` arrays (``base``/``colour_rgb`` ``(P, n, 3)``), flattened plant by plant."""
        p, n = np.broadcast_shapes(*(np.shape(v)[:2] for k, v in fields.items() if k not in ("base", "colour_rgb")))
        flat = {k: np.broadcast_to(v, (p, n, 3) if k in ("base", "colour_rgb") else (p, n)).reshape(
            (p * n, 3) if k in ("base", "colour_rgb") else (p * n,)) for k, v in fields.items()}
        return cls(plant=np.repeat(plant, n), **flat)

    @classmethod
    def concat(cls, groups: list[_PartParams]) -> _PartParams:
        names = [f for f in cls.__dataclass_fields__]
        if not groups:
            empty3 = np.zeros((0, 3))
            return cls(*(empty3 if f in ("base", "colour_rgb") else np.zeros(0) for f in names))
        merged = {f: np.concatenate([getattr(g, f) for g in groups]) for f in names}
        order = np.argsort(merged["plant"], kind="stable")
        return cls(**{f: v[order] for f, v in merged.items()})


# Width profiles along a part, t in [0, 1] from base to tip: 0 maize leaf, 1 ovate weed leaf, 2 grass blade, 3 stem.
SHAPE_MAIZE_LEAF, SHAPE_OVATE, SHAPE_GRASS, SHAPE_STEM = 0, 1, 2, 3


def _width_profiles(t: np.ndarray) -> np.ndarray:
    """Relative width of each part shape at positions ``t`` ``(K,)``: shape ``(4, K)``."""
    maize = np.where(t < 0.35, 0.45 + 0.55 * np.sin(0.5 * np.pi * t / 0.35), ((1 - t) / 0.65) ** 0.8)
    ovate = np.where(t < 0.18, 0.12, np.clip(np.sin(np.pi * (t - 0.18) / 0.82), 0.0, 1.0) ** 0.7)
    grass = 0.25 + 0.75 * (1 - t) ** 0.9 - 0.25 * t
    stem = np.ones_like(t)
    return np.stack((maize, ovate, grass, stem))


def _build_parts(parts: _PartParams) -> tuple[np.ndarray, np.ndarray]:
    """Outline polygons ``(M, 2K, 3)`` and centre lines ``(M, K, 3)`` for all parts at once."""
    m = len(parts.plant)
    if m == 0:
        return np.zeros((0, 2 * LEAF_POINTS, 3)), np.zeros((0, LEAF_POINTS, 3))
    az = np.radians(parts.azimuth)[:, None]
    th0 = np.radians(parts.theta0)[:, None]
    th1 = np.radians(parts.theta1)[:, None]
    roll = np.radians(parts.roll)[:, None]
    t = np.linspace(0.0, 1.0, LEAF_POINTS)
    # Elevation bends from theta0 to theta1, mostly in the outer half (a leaf arches over).
    theta = th0 + (th1 - th0) * t[None, :] ** 1.5
    step = (parts.length / (LEAF_POINTS - 1))[:, None, None]
    d = np.stack((np.cos(theta) * np.sin(az), np.cos(theta) * np.cos(az), np.sin(theta)), axis=-1)
    centre = parts.base[:, None, :] + np.concatenate(
        (np.zeros((m, 1, 3)), np.cumsum(step * d[:, :-1], axis=1)), axis=1)
    side = np.stack((np.cos(az) * np.cos(roll), -np.sin(az) * np.cos(roll), np.sin(roll)), axis=-1)
    half = 0.5 * parts.width[:, None] * _width_profiles(t)[parts.shape.astype(np.int64)]
    left = centre + half[..., None] * side
    right = centre - half[..., None] * side
    outline = np.concatenate((left, right[:, ::-1]), axis=1)
    outline[..., 2] = np.maximum(outline[..., 2], _GROUND_CLEARANCE_MM)
    centre[..., 2] = np.maximum(centre[..., 2], _GROUND_CLEARANCE_MM)
    return outline, centre


def _maize_parts(ids: np.ndarray, layout: PlantLayout, stage: GrowthStage, rng: np.random.Generator) -> _PartParams:
    """A stem and ``stage.n_leaves`` leaves for each plant in ``ids`` (all at ``stage``)."""
    p, n = len(ids), stage.n_leaves
    xy, size, azim = layout.xy_field_mm[ids], layout.size_factor[ids], layout.azimuth_deg[ids]
    hue = rng.normal(0.0, 1.0, p)[:, None]
    base_rgb = np.column_stack((96.0 + 8 * hue[:, 0], 138.0 + 10 * hue[:, 0], 88.0 + 5 * hue[:, 0]))
    stem_top = stage.stem_mm * size
    k = np.arange(n)[None, :]
    frac = k / max(n - 2, 1)
    youngest = (k == n - 1) & (n > 1)
    length = np.where(youngest, 0.6, 0.5 + 0.5 * frac) * stage.longest_leaf_mm
    width = np.where(youngest, 0.07, 0.14) * length
    th0 = np.where(youngest, rng.uniform(78, 88, (p, n)), rng.uniform(45, 65, (p, n)) + 10 * frac)
    th1 = np.where(youngest, rng.uniform(55, 72, (p, n)), rng.uniform(-45, -15, (p, n)) + 10 * frac)
    shade = np.where(youngest, 1.0, 0.86 + 0.14 * np.minimum(frac, 1.0))[..., None]
    rgb = base_rgb[:, None, :] * shade + youngest[..., None] * np.array([20.0, 16.0, 2.0])
    rgb = rgb * rng.uniform(0.88, 1.1, (p, n, 1))
    node_z = stem_top[:, None] * (k / max(n - 1, 1))
    base = np.stack((np.broadcast_to(xy[:, :1], (p, n)), np.broadcast_to(xy[:, 1:], (p, n)), node_z), axis=-1)
    # Two opposite ranks with a few tens of degrees of scatter; each leaf twisted a little about its axis.
    leaves = _PartParams.grid(
        ids, base=base, azimuth=azim[:, None] + 180.0 * k + rng.normal(0.0, 18.0, (p, n)),
        length=length * size[:, None] * rng.uniform(0.9, 1.1, (p, n)), width=width * size[:, None],
        theta0=th0, theta1=th1, roll=rng.normal(0.0, 20.0, (p, n)), shape=np.full((p, n), SHAPE_MAIZE_LEAF),
        colour_rgb=rgb)
    stems = _PartParams.grid(
        ids, base=np.column_stack((xy, np.zeros(p)))[:, None, :], azimuth=np.zeros((p, 1)),
        length=(stem_top + 6.0)[:, None], width=(7.0 * size)[:, None], theta0=np.full((p, 1), 90.0),
        theta1=np.full((p, 1), 90.0), roll=np.zeros((p, 1)), shape=np.full((p, 1), SHAPE_STEM),
        colour_rgb=(base_rgb * np.array([1.12, 1.06, 1.15]))[:, None, :])
    return _PartParams.concat([stems, leaves])


def _weed_parts(ids: np.ndarray, layout: PlantLayout, species: str, n: int,
                rng: np.random.Generator) -> _PartParams:
    """``n`` leaves for each weed in ``ids``: flat ovate rosettes (broadleaf) or narrow upright blades (grass)."""
    p = len(ids)
    xy, size, azim = layout.xy_field_mm[ids], layout.size_factor[ids], layout.azimuth_deg[ids]
    k = np.arange(n)[None, :]
    if species == "broadleaf":
        rgb = np.array([122.0, 152.0, 72.0]) * rng.uniform(0.8, 1.1, (p, 1, 1)) * rng.uniform(0.9, 1.1, (p, n, 1))
        length = rng.uniform(14, 42, (p, n)) * size[:, None]
        return _PartParams.grid(
            ids, base=np.column_stack((xy, 4.0 * size))[:, None, :],
            azimuth=azim[:, None] + k * 360.0 / n + rng.normal(0, 12, (p, n)), length=length, width=0.65 * length,
            theta0=rng.uniform(15, 35, (p, n)), theta1=rng.uniform(-15, 5, (p, n)), roll=rng.normal(0, 10, (p, n)),
            shape=np.full((p, n), SHAPE_OVATE), colour_rgb=rgb)
    rgb = np.array([104.0, 142.0, 84.0]) * rng.uniform(0.85, 1.1, (p, 1, 1)) * rng.uniform(0.9, 1.1, (p, n, 1))
    return _PartParams.grid(
        ids, base=np.column_stack((xy, np.zeros(p)))[:, None, :], azimuth=rng.uniform(0, 360, (p, n)),
        length=rng.uniform(50, 130, (p, n)) * size[:, None], width=rng.uniform(3.5, 6.0, (p, n)) * size[:, None],
        theta0=rng.uniform(60, 85, (p, n)), theta1=rng.uniform(10, 45, (p, n)), roll=rng.normal(0, 25, (p, n)),
        shape=np.full((p, n), SHAPE_GRASS), colour_rgb=rgb)


# Leaves per weed: broadleaf rosettes and grass tufts, drawn uniformly from these ranges (inclusive).
_WEED_LEAVES = {"broadleaf": (4, 8), "grass": (3, 6)}


def build_meshes(layout: PlantLayout, rng: np.random.Generator) -> PlantMeshes:
    """3-D parts for every present plant of ``layout``. Deterministic for the state of ``rng``."""
    present = ~layout.missing
    groups = []
    for stage in GROWTH_STAGES.values():
        ids = np.flatnonzero(present & (layout.species == "maize") & (layout.stage == stage.name))
        if len(ids):
            groups.append(_maize_parts(ids, layout, stage, rng))
    for species, (lo, hi) in _WEED_LEAVES.items():
        ids = np.flatnonzero(present & (layout.species == species))
        counts = rng.integers(lo, hi + 1, len(ids))
        for n in np.unique(counts):
            groups.append(_weed_parts(ids[counts == n], layout, species, int(n), rng))
    return _finish(layout, _PartParams.concat(groups))


def rosette_meshes(layout: PlantLayout, *, n_leaves: int = 8, leaf_length_mm: float = 60.0,
                   leaf_width_mm: float = 24.0, colour_rgb: tuple[int, int, int] = (70, 150, 55)) -> PlantMeshes:
    """Flat, point-symmetric rosettes lying on the soil at the layout's points: a target whose image centroid is
    (to second order in its size) the projection of its ground point, for checking where plants land in the frame.
    """
    ids = np.flatnonzero(~layout.missing)
    p, k = len(ids), np.arange(n_leaves)[None, :]
    parts = _PartParams.grid(
        ids, base=np.column_stack((layout.xy_field_mm[ids], np.zeros(p)))[:, None, :],
        azimuth=layout.azimuth_deg[ids][:, None] + k * 360.0 / n_leaves, length=np.full((p, 1), leaf_length_mm),
        width=np.full((p, 1), leaf_width_mm), theta0=np.zeros((p, 1)), theta1=np.zeros((p, 1)),
        roll=np.zeros((p, 1)), shape=np.full((p, 1), SHAPE_OVATE),
        colour_rgb=np.array(colour_rgb, dtype=np.float64)[None, None, :])
    return _finish(layout, parts)


def _finish(layout: PlantLayout, parts: _PartParams) -> PlantMeshes:
    outline, midrib = _build_parts(parts)
    plant = parts.plant.astype(np.int64)
    rgb = np.clip(parts.colour_rgb, 0, 255)
    colour_bgr = np.round(rgb[:, ::-1]).astype(np.uint8)
    p = len(layout)
    height = np.zeros(p)
    reach = np.zeros(p)
    if len(plant):
        np.maximum.at(height, plant, outline[..., 2].max(axis=1))
        d = np.linalg.norm(outline[..., :2] - layout.xy_field_mm[plant][:, None, :], axis=-1).max(axis=1)
        np.maximum.at(reach, plant, d)
    return PlantMeshes(outline, midrib, plant, colour_bgr, height, reach)
