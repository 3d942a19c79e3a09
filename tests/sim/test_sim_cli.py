"""``cropline simulate fit-noise`` and ``simulate run --noise-model`` through click's CliRunner."""

from __future__ import annotations

import csv

import numpy as np
from click.testing import CliRunner

from cropline.cli import cli
from cropline.sim.noise import NoiseModel, NoiseSampler


def _drive(tmp_path, seed: int):
    """A recorded run and its ground truth: truth a sine, measured = truth + a known error model."""
    model = NoiseModel(white_mm=2.0, gm_sigma_mm=5.0, gm_length_m=1.0, bias_mm=3.0, heading_noise_deg=0.0)
    rng = np.random.default_rng(seed)
    s = NoiseSampler(model, rng)
    n, v = 600, 0.6
    t = np.arange(n) * 0.1
    x = v * t
    truth = 40 * np.sin(2 * np.pi * x / 8.0)
    gt, run = tmp_path / f"gt{seed}.csv", tmp_path / f"run{seed}.csv"
    with gt.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "distance_mm", "lateral_mm", "heading_deg", "offset_mm", "camera_offset_mm",
                    "n_plants_visible"])
        for k in range(n):
            w.writerow([k, t[k], x[k] * 1000, truth[k], 0.0, truth[k], truth[k], 10])
    with run.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "timestamp_s", "offset_mm", "heading_deg", "confidence", "state"])
        for k in range(n):
            w.writerow([k, t[k], truth[k] + s.error_mm(x[k], t[k], v, truth[k]), 0.0, 0.9, "tracking"])
    return run, gt


def test_fit_noise_writes_a_model_that_simulate_run_reads(tmp_path) -> None:
    pairs = [str(p) for k in range(2) for p in _drive(tmp_path, k)]
    out = tmp_path / "noise.yaml"
    r = CliRunner().invoke(cli, ["simulate", "fit-noise", *pairs, "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "gm_sigma_mm" in r.output and out.is_file()
    r = CliRunner().invoke(cli, ["simulate", "run", "--noise-model", str(out), "--speeds", "5", "--runs", "1",
                                 "--run-length-m", "5", "--loop", "world"])
    assert r.exit_code == 0, r.output
    assert "noise model" in r.output and "Eq. 14" in r.output


def test_fit_noise_needs_pairs_and_refuses_to_overwrite(tmp_path) -> None:
    run, gt = _drive(tmp_path, 0)
    r = CliRunner().invoke(cli, ["simulate", "fit-noise", str(run), "--out", str(tmp_path / "n.yaml")])
    assert r.exit_code != 0 and "pairs" in r.output
    (tmp_path / "n.yaml").write_text("x")
    r = CliRunner().invoke(cli, ["simulate", "fit-noise", str(run), str(gt), "--out", str(tmp_path / "n.yaml")])
    assert r.exit_code != 0 and "--force" in r.output
