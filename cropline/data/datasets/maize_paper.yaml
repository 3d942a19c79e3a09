# The paper's drone dataset layout (lateral-correction-weeder-2025, SPEC.md §A): 400 UAV photos of maize
# seedlings, each cut 3x3 into 9 tiles (3,600 tiles), split 7:2:1 (2,520 / 720 / 360), one class, LabelImg boxes.
#
#   cropline synth drone --out runs/drone400 -n 400 --seed 0
#   cropline dataset build datasets/maize_paper.yaml runs/drone400 --out runs/datasets/maize_paper
#
# The paper does not say how it split; here all 9 tiles of a photo stay in one split (group: true), which gives
# the same 2,520 / 720 / 360 because every photo has 9 tiles. Set group: false for a plain split over tiles,
# which lets tiles of one photo straddle train and test.
name: maize_paper
description: "paper layout: 400 photos -> 3x3 tiles -> 7:2:1"
labels: yolo
names: [maize]
tiling:
  rows: 3
  cols: 3
  overlap_px: 0
  min_visible: 0.25
split:
  ratios: [7, 2, 1]
  seed: 0
  group: true
  stratify: false
