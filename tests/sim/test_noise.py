"""The perception error model: sampling, fitting back a synthetic series, the YAML file, and the sim using it."""

from __future__ import annotations

import numpy as np
import pytest

from cropline.errors import InputError
from cropline.sim.noise import (
    SYNTHETIC_FIT,
    ErrorSeries,
    NoiseModel,
    NoiseSampler,
    fit_gauss_markov,
    fit_noise_model,
    load_noise_model,
    save_noise_model,
)

TRUTH = NoiseModel(white_mm=3.0, gm_sigma_mm=6.0, gm_length_m=1.5, bias_mm=4.0, scale_error=0.05,
                   heading_noise_deg=0.1)


def _series(model: NoiseModel, seed: int, n: int = 3000, v: float = 0.5) -> ErrorSeries:
    rng = np.random.default_rng(seed)
    s = NoiseSampler(model, rng)
    t = np.arange(n) * 0.1
    x = v * t
    true = 60 * np.sin(2 * np.pi * x / 9.0)
    e = np.array([s.error_mm(x[i], t[i], v, true[i]) for i in range(n)])
    return ErrorSeries(x, t, true, e, rng.normal(0, model.heading_noise_deg, n), None, None, v, 0.0, n)


def test_fit_recovers_the_parameters_of_a_synthetic_error_series() -> None:
    m = fit_noise_model([_series(TRUTH, k) for k in range(4)])
    assert m.white_mm == pytest.approx(3.0, abs=0.6)
    assert m.gm_sigma_mm == pytest.approx(6.0, rel=0.15)
    assert m.gm_length_m == pytest.approx(1.5, rel=0.25)
    assert m.bias_mm == pytest.approx(4.0, abs=1.0)
    assert m.scale_error == pytest.approx(0.05, abs=0.01)
    assert m.heading_noise_deg == pytest.approx(0.1, rel=0.1)
    assert "not identified" in m.fit["roll_sigma_deg"]


def test_gauss_markov_fit_on_white_noise_finds_no_correlation() -> None:
    w, g, length = fit_gauss_markov(np.random.default_rng(0).normal(0, 4.0, 4000), 0.05)
    assert w == pytest.approx(4.0, rel=0.1) and g < 1.5


def test_white_noise_grows_with_speed_when_runs_differ_in_speed() -> None:
    model = NoiseModel(white_mm=2.0, white_per_mps=2.0, gm_sigma_mm=0.0)
    m = fit_noise_model([_series(model, 0, v=0.5), _series(model, 1, v=2.0), _series(model, 2, v=4.0)])
    assert m.white_per_mps == pytest.approx(2.0, rel=0.2)


def test_yaml_round_trip_and_refusals(tmp_path) -> None:
    p = save_noise_model(SYNTHETIC_FIT, tmp_path / "noise.yaml")
    back = load_noise_model(p)
    assert back.gm_sigma_mm == pytest.approx(SYNTHETIC_FIT.gm_sigma_mm) and back.source == SYNTHETIC_FIT.source
    (tmp_path / "bad.yaml").write_text("white_mm: 1\nwhite_noise: 2\n")
    with pytest.raises(InputError, match="white_noise"):
        load_noise_model(tmp_path / "bad.yaml")
    (tmp_path / "neg.yaml").write_text("gm_sigma_mm: -1\n")
    with pytest.raises(InputError, match="gm_sigma_mm"):
        load_noise_model(tmp_path / "neg.yaml")


def test_roll_is_fitted_when_the_truth_has_the_cab_attitude() -> None:
    model = NoiseModel(white_mm=2.0, roll_sigma_deg=0.5, attitude_time_s=0.8, heading_noise_deg=0.0)
    series = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        s = NoiseSampler(model, rng)
        n, v = 2000, 1.0
        t = np.arange(n) * 0.1
        x = v * t
        true = np.zeros(n)
        err, roll = np.empty(n), np.empty(n)
        for i in range(n):
            err[i] = s.error_mm(x[i], t[i], v, 0.0)
            roll[i] = s._roll  # the cab's attitude, as a ground truth with a roll_deg column would give it
        series.append(ErrorSeries(x, t, true, err, np.zeros(n), roll, None, v, 0.0, n))
    m = fit_noise_model(series)
    assert m.roll_sigma_deg == pytest.approx(0.5, rel=0.2)
    assert m.attitude_time_s == pytest.approx(0.8, rel=0.3)
    assert "roll_gain" in m.fit and m.white_mm == pytest.approx(2.0, rel=0.2)
