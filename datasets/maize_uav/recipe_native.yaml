# maize_uav at native scale (issue 16): the same points, boxes and grouped 7:2:1 split (same seed, so the same
# test plots) as recipe.yaml, but tiles of about the training size, so nothing is downscaled.
# Build: cropline dataset build datasets/maize_uav/recipe_native.yaml ../shared/data/maize_uav --out runs/datasets/maize_uav_native
name: maize_uav_native
description: "maize_uav (wliu374/Plant_Counting) plots: points -> ExG boxes -> 2x8 native-scale tiles -> 7:2:1 by plot"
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
  rows: 2                # native scale: ~2000x500 plots -> 2x8 tiles of ~260x260 px, trained at 256 without downscaling
  cols: 8
  overlap_px: 24          # a plant on a tile border is whole in one of its tiles
  min_visible: 0.25
split:
  ratios: [7, 2, 1]
  seed: 0
  group: true            # all tiles of a plot in one split
  stratify: false
