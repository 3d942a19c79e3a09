"""Synthetic field imagery with exact ground truth: the project's own generator for tests, benchmarks and demos.

* :mod:`cropline.synth.field` — a forward-looking tractor camera view of a maize field rendered through the real
  camera model (:class:`~cropline.synth.field.FieldSpec`, :class:`~cropline.synth.field.FieldScene`);
* :mod:`cropline.synth.drive` — a drive along the rows: trajectory → ``drive.mp4`` + per-frame ground-truth CSV;
* :mod:`cropline.synth.trajectory` — lateral-offset / heading trajectories (constant, step, sine, random walk);
* the parts: :mod:`~cropline.synth.texture` (field-frame straw/soil tile and its mip pyramid),
  :mod:`~cropline.synth.ground` (the ground per pixel for a fixed mount), :mod:`~cropline.synth.plants` (3-D maize
  seedlings and weeds), :mod:`~cropline.synth.paint` (projecting and painting them), :mod:`~cropline.synth.lighting`
  (sun, shadows, clouds, haze, motion blur, sensor noise).

The drone (top-down) generator lives in :mod:`cropline.synth.drone`.
"""
