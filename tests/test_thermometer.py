"""The temperature behind the DS3231's quarter-degree register (analysis/thermometer.py)."""

from __future__ import annotations

import numpy as np

from sphbench.analysis.thermometer import fit_register


def register(t: np.ndarray, true: np.ndarray, noise_k: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return 0.25 * np.rint((true + noise_k * rng.standard_normal(t.size)) / 0.25)


def test_the_curve_follows_a_ramp_where_the_staircase_does_not():
    t = np.arange(0, 20000, 64.0)
    true = 22.0 + t / 20000.0
    stairs = register(t, true, 0.0)
    curve = fit_register(t, stairs)
    mid = (t > 1000) & (t < 19000)
    assert np.max(np.abs(curve(t) - true)[mid]) < 0.02
    assert np.max(np.abs(stairs - true)[mid]) > 0.12


def test_a_flickering_register_gives_a_smooth_curve_within_its_posterior():
    t = np.arange(0, 86400, 64.0)
    true = 22.0 + np.sin(2 * np.pi * t / 86400)
    errors, z = [], []
    for seed in range(4):
        curve = fit_register(t, register(t, true, 0.03, seed))
        e = curve(t) - true
        errors.append(e)
        z.append(e / curve.stderr(t))
        # the conversion noise is found from the width of the flicker at each step
        assert 0.015 < curve.noise_k < 0.05
    errors, z = np.concatenate(errors), np.concatenate(z)
    assert np.sqrt(np.mean(errors**2)) < 0.02  # against 0.072 K for the register itself
    assert np.mean(np.abs(z) < 2) > 0.85


def test_too_few_readings_give_no_curve():
    t = np.arange(5, dtype=float) * 64
    assert fit_register(t, np.full(5, 22.0)) is None
