"""The desk simulator: the world, the machine and the scoring around the run-time hand-off (:mod:`cropline.control`).

- :mod:`cropline.sim.field` — the row (straight, wavy, curved), the tractor's path, the speed, the perception
  model and the recorded-offsets reader; :mod:`cropline.sim.noise` — a perception error model (white +
  Gauss–Markov over distance + bias + scale + cab roll/pitch) fitted to recorded runs against ground truth.
- :mod:`cropline.sim.plant` — the relay valve + double-acting cylinder and the proportional valve + four-bar hitch.
- :mod:`cropline.sim.tracker` — the host-side row-line Kalman tracker used by the ``best`` loop.
- :mod:`cropline.sim.sim` — one closed-loop field run and sweeps; :mod:`cropline.sim.faults` injects faults and
  checks the answer; :mod:`cropline.sim.steptest` is the second paper's controller test.
- :mod:`cropline.sim.metrics` scores runs as the papers define it (Eq. 13, Eq. 14) and as a user needs it;
  :mod:`cropline.sim.report` / :mod:`cropline.sim.plots` print and draw them.

Nothing is imported here.
"""
