"""The isochronism fit (sphbench.analysis.isochronism): the points' shared reference, the
between-point scatter, and slopes whose errors hold over many sweeps of known truth."""

import numpy as np
import pytest

from sphbench.analysis.isochronism import SegmentResult, isochronism, line_fit

PERIOD = 0.2303  # s
CURRENTS = [0.08, 0.06, 0.07, 0.09, 0.10, 0.08]  # the sample's sweep: nominal first and last
SLOPE = -0.67  # s/day per % of 100 dE/E0


def sweep(rng, own_s: np.ndarray, between_s_per_day: float = 0.0) -> list[SegmentResult]:
    """Segments of a sweep whose rate is SLOPE x 100 dE/E0 exactly, each T* off by its own
    error (``own_s``, s, the one quoted) and the off-nominal ones by a wander between
    segments (s/day, not quoted)."""
    out = []
    for k, c in enumerate(CURRENTS):
        e0 = 100 * (c - 0.08) / 0.08
        rho = SLOPE * e0 + between_s_per_day * rng.standard_normal() * (c != 0.08)
        t = PERIOD / (1 - rho / 86400) + own_s[k] * rng.standard_normal()
        out.append(SegmentResult(k, c, c, 1.07e-3 * c, t, float(own_s[k]), 1000,
                                 period_stderr_white_s=float(own_s[k])))
    return out


def slope_z(own_s, between=0.0, runs=1000, seed=1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    z = []
    for _ in range(runs):
        iso = isochronism(sweep(rng, np.asarray(own_s), between))
        z.append((iso.e0.slope - SLOPE) / iso.e0.slope_stderr)
    return np.array(z)


def test_the_reference_errors_are_in_the_slope():
    # nominal segments ten times noisier than the others: their errors move the points near
    # them more than those far off, and in a sweep that climbs in time that is a slope.
    # Each point's own error alone (all six points, Birge-scaled) under-quoted the slope
    # 5.5-fold; with the shared
    # reference's covariance z has unit spread (the random-effects widening keeps it
    # from falling below: chi2/dof is 1 or less for half the runs)
    own = np.array([1e-8, 1e-9, 1e-9, 1e-9, 1e-9, 1e-8])
    z = slope_z(own)
    assert 0.85 < np.std(z) < 1.15
    assert np.mean(np.abs(z) > 3) < 0.02


def test_a_wander_between_segments_widens_the_points_and_the_slope():
    # 0.003 s/day of wander between segments beside points quoted at 0.0004: the fit adds
    # the scatter it sees to every point (unwidened, z would spread 5-fold). That scatter
    # is estimated from two degrees of freedom, so z is Student's t with two: no variance,
    # but 95 % of the runs within the quoted 95 % factor (4.30)
    own = np.full(6, 1e-9)
    rng = np.random.default_rng(3)
    iso = isochronism(sweep(rng, own, 0.003))
    assert iso.e0.scaled and iso.e0.between > 0 and iso.e0.dof == 2
    assert iso.e0.coverage_95 == pytest.approx(4.303, abs=1e-3)
    off = ~np.array([s.nominal for s in iso.segments])
    assert np.all(iso.rate_stderr[off] >= iso.e0.between)
    z = slope_z(own, between=0.003, runs=1000)
    assert 0.03 < np.mean(np.abs(z) > iso.e0.coverage_95) < 0.07
    assert 0.26 < np.mean(np.abs(z) > 1.3213) < 0.38  # t2's 84.1 % point: a third beyond


def test_equal_errors_widen_as_the_birge_ratio_scales():
    rng = np.random.default_rng(7)
    x = np.linspace(-25, 25, 6)
    y = 0.3 * x + 0.05 * rng.standard_normal(6)
    sigma = np.full(6, 0.01)
    fit = line_fit(x, y, sigma)
    assert fit.scaled and fit.chi2_dof > 1
    plain = np.polyfit(x, y, 1, cov="unscaled", w=1 / sigma)
    assert fit.slope == pytest.approx(plain[0][0], rel=1e-9)
    birge = np.sqrt(plain[1][0, 0] * fit.chi2_dof)
    assert fit.slope_stderr == pytest.approx(birge, rel=1e-6)
    # tau^2 = sigma^2 (chi2/dof - 1) for equal errors
    assert fit.between == pytest.approx(0.01 * np.sqrt(fit.chi2_dof - 1), rel=1e-6)


def test_points_far_inside_their_errors_are_said_to_be_over_quoted():
    x = np.linspace(-25, 25, 6)
    fit = line_fit(x, 0.3 * x + 1e-5 * np.array([1, -1, 1, -1, 1, -1]), np.full(6, 0.01))
    assert not fit.scaled and fit.between == 0.0
    assert fit.errors_too_large
    assert not line_fit(x, 0.3 * x + 0.01 * np.array([1, -1, 1, -1, 1, -1]),
                        np.full(6, 0.01)).errors_too_large


@pytest.mark.parametrize("between", [0.003, 0.001])
def test_the_points_carry_the_scatter_raised_for_its_few_degrees_of_freedom(between):
    # the scatter is read from two residuals: with tau^2 itself in each point's error the
    # points were heavy-tailed (on 80 twin sweeps of the lab profile 3 % beyond 3); raised
    # by nu / (nu - 2) (5 for two), here z has unit spread and under 2 % beyond 3
    rng = np.random.default_rng(11)
    zp = []
    for _ in range(1500):
        iso = isochronism(sweep(rng, np.full(6, 1e-9), between))
        off = ~np.array([s.nominal for s in iso.segments])
        if iso.e0.scaled:
            assert iso.e0.point_factor == 5.0
            assert np.all(iso.rate_stderr[off] >= np.sqrt(5.0) * iso.e0.between)
        y = np.array([s.rate_s_per_day for s in iso.segments])
        truth = SLOPE * np.array([s.energy_percent_e0 for s in iso.segments])
        zp += list(((y - truth) / iso.rate_stderr)[off])
    zp = np.array(zp)
    assert 0.8 < np.std(zp) < 1.15
    assert np.mean(np.abs(zp) > 3) < 0.02
