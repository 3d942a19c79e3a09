"""Synthetic field imagery with exact ground truth: the project's own generator for tests, benchmarks and demos.

* :mod:`cropline.synth.field` — a forward-looking tractor camera view of a maize field rendered through the real
  camera model (:class:`~cropline.synth.field.FieldSpec`, :class:`~cropline.synth.field.FieldScene`);
* :mod:`cropline.synth.drive` — a drive along the rows: trajectory → ``drive.mp4`` + per-frame ground-truth CSV;
* :mod:`cropline.synth.trajectory` — lateral-offset / heading trajectories (constant, step, sine, random walk);
* :mod:`cropline.synth.texture`, :mod:`cropline.synth.plants`, :mod:`cropline.synth.lighting` — the parts.

The drone (top-down) generator lives in :mod:`cropline.synth.drone`.
"""
