# maize_uav detector dataset: `cropline dataset build-maize-uav` runs exactly this (the same recipe is built
# into cropline.datasets.recipe.maize_uav_recipe; tests/datasets keep the two identical).
# Equivalent: cropline dataset build datasets/maize_uav/recipe.yaml ../shared/data/maize_uav --out runs/datasets/maize_uav
name: maize_uav
description: "maize_uav (wliu374/Plant_Counting) plots: points -> ExG boxes -> 1x4 tiles -> 7:2:1 by plot"
labels: points
names: [maize]
points_to_boxes:
  method: exg            # plant extent from the excess-green mask around each point (see README.md)
  size_px: 32.0          # fallback square where no vegetation is found near a point
  search_radius_px: 32.0
  seed_radius_px: 4.0
  exg_threshold: null    # Otsu per image, clamped to [exg_min, exg_max]
  exg_min: 0.05
  exg_max: 0.2
  min_size_px: 6.0
  pad_px: 1.0
tiling:
  rows: 1                # plots are ~1950x400 px with two rows along the long side: 1x4 -> ~490x400 tiles
  cols: 4
  overlap_px: 0
  min_visible: 0.25
split:
  ratios: [7, 2, 1]
  seed: 0
  group: true            # all tiles of a plot in one split
  stratify: false
