"""Dataset recipes: source labels → (point boxes) → tiles → grouped split → dataset YAML, from one config.

A recipe says *how* a dataset is built; the command line says *from where* and *to where*. Recipes ship as
YAML in the repository's ``datasets/`` folder (``maize_paper.yaml``: the paper's 3 × 3, 7:2:1 layout;
``maize_uav/recipe.yaml``: the real maize_uav build). :func:`maize_uav_recipe` is the same recipe in code, so
``cropline dataset build-maize-uav`` works from an installed package too; a test keeps the two identical.

.. code-block:: yaml

    name: maize_uav
    labels: points            # yolo | voc | points (auto-detected when absent)
    names: [maize]
    points_to_boxes: {method: exg, size_px: 32}      # PointBoxRule fields; points only
    tiling: {rows: 1, cols: 4, overlap_px: 0, min_visible: 0.25}   # TileGrid fields
    split: {ratios: "7:2:1", seed: 0, group: true, stratify: false, n_strata: 4}
"""

from __future__ import annotations

import shutil
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from cropline.datasets.point_boxes import PointBoxRule
from cropline.datasets.split import SplitReport, parse_ratios, split_into
from cropline.datasets.tile_folder import TilingReport, tile_into
from cropline.datasets.tiling import TileGrid
from cropline.errors import ConfigError
from cropline.fileio import atomic_dir, atomic_open

RECIPE_COPY = "recipe.yaml"


@dataclass(frozen=True)
class SplitConfig:
    """Split settings; see :func:`cropline.datasets.split.split_dataset`."""

    ratios: tuple[float, float, float] = (0.7, 0.2, 0.1)
    seed: int = 0
    group: bool = True
    stratify: bool = False
    n_strata: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "ratios", parse_ratios(self.ratios))


@dataclass(frozen=True)
class Recipe:
    """How to build a dataset (module docstring for the YAML form)."""

    name: str
    labels: str | None = None
    names: tuple[str, ...] = ("maize",)
    points_to_boxes: PointBoxRule = field(default_factory=PointBoxRule)
    tiling: TileGrid = field(default_factory=TileGrid)
    split: SplitConfig = field(default_factory=SplitConfig)
    description: str = ""

    @classmethod
    def from_dict(cls, data: dict, path: str | Path | None = None) -> Recipe:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown keys {unknown}; expected some of {sorted(known)}", path=path)
        if "name" not in data:
            raise ConfigError("missing key", path=path, field="name")
        try:
            return cls(
                name=str(data["name"]),
                labels=data.get("labels"),
                names=tuple(data.get("names") or ("maize",)),
                points_to_boxes=PointBoxRule.from_dict(data.get("points_to_boxes")),
                tiling=_build(TileGrid, data.get("tiling"), "tiling"),
                split=_build(SplitConfig, data.get("split"), "split"),
                description=str(data.get("description", "")).strip(),
            )
        except ConfigError as exc:
            raise ConfigError(exc.detail, path=path, field=exc.field, hint=exc.hint) from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> Recipe:
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise ConfigError(f"cannot read recipe: {exc.strerror}", path=path) from None
        except UnicodeDecodeError:
            raise ConfigError("not a text YAML file (binary content)", path=path) from None
        except yaml.YAMLError as exc:
            raise ConfigError(f"not valid YAML: {exc}", path=path) from None
        if not isinstance(data, dict):
            raise ConfigError("expected a mapping", path=path)
        return cls.from_dict(data, path)

    def to_dict(self) -> dict:
        data = asdict(self)
        data["names"] = list(self.names)
        data["split"]["ratios"] = list(self.split.ratios)
        return data


def _build(kind, data: dict | None, section: str):
    data = dict(data or {})
    known = {f.name for f in fields(kind)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"unknown keys {unknown}; expected some of {sorted(known)}", field=section)
    return kind(**data)


def maize_uav_recipe() -> Recipe:
    """The maize_uav recipe (mirrors ``datasets/maize_uav/recipe.yaml``).

    * Boxes: the ``exg`` rule (plant extent from the excess-green mask in the point's Voronoi cell, 32 px
      search radius, 32 px square fallback): on synthetic drone images with exact boxes it gives a higher IoU
      with the true boxes than any fixed square (see ``datasets/maize_uav/README.md``).
    * Grid 1 × 4 instead of 3 × 3: the plots are about 1,950 × 400 px with the two seedling rows running along
      the long side; 3 × 3 would give 650 × 135 px strips (5:1, mostly padding in a square detector input, and
      row cuts right through the seedling rows), while 1 × 4 gives about 490 × 400 px tiles that keep both rows.
    * Split 7:2:1 grouped by plot, seed 0: 70 / 20 / 10 plots.
    """
    return Recipe(
        name="maize_uav",
        labels="points",
        names=("maize",),
        points_to_boxes=PointBoxRule(method="exg", size_px=32.0, search_radius_px=32.0),
        tiling=TileGrid(rows=1, cols=4, overlap_px=0, min_visible=0.25),
        split=SplitConfig(ratios=(7, 2, 1), seed=0, group=True),
        description="maize_uav (wliu374/Plant_Counting) plots: points -> ExG boxes -> 1x4 tiles -> 7:2:1 by plot",
    )


@dataclass(frozen=True)
class BuildReport:
    recipe: Recipe
    tiling: TilingReport
    split: SplitReport

    def summary(self) -> str:
        lines = [f"recipe {self.recipe.name}", self.tiling.summary()]
        if self.recipe.labels == "points":
            lines.append(f"boxes from points: {self.recipe.points_to_boxes.describe()}")
        return "\n".join(lines + [self.split.summary(), f"dataset YAML: {self.split.yaml_path}"])


def build_dataset(recipe: Recipe, src: str | Path, out: str | Path, *, force: bool = False,
                  progress: bool = True) -> BuildReport:
    """Run a recipe on ``src`` into a new folder ``out`` (atomically: a failed build leaves nothing behind)."""
    out = Path(out)
    with atomic_dir(out, force=force) as tmp:
        flat = tmp / "_tiles"
        flat.mkdir()
        tiling = tile_into(src, flat, recipe.tiling, label_format=recipe.labels, names=recipe.names,
                           rule=recipe.points_to_boxes, progress=progress)
        comment = f"recipe {recipe.name}: {recipe.tiling.rows}x{recipe.tiling.cols} tiles of {Path(src).resolve()}"
        if recipe.labels == "points":
            comment += f"\nboxes derived from point labels: {recipe.points_to_boxes.describe()}"
        s = recipe.split
        split = split_into(flat, tmp, ratios=s.ratios, seed=s.seed, group=s.group, stratify=s.stratify,
                           n_strata=s.n_strata, names=recipe.names, mode="move", progress=progress,
                           yaml_comment=comment)
        shutil.rmtree(flat)
        with atomic_open(tmp / RECIPE_COPY, "w", encoding="utf-8") as fh:
            yaml.safe_dump(recipe.to_dict(), fh, sort_keys=False)
    return BuildReport(recipe, tiling, SplitReport(split.counts, split.shared_groups, split.grouped, split.seed,
                                                   split.ratios, out / split.yaml_path.name))
