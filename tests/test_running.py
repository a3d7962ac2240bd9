"""The running least squares of time against cycle index (sphbench.analysis.running), the
one home of the period that the acquisition's status and the dashboard show: merged block
by block it is the whole fit's, and over weeks of counter seconds it keeps its digits."""

import numpy as np
import pytest

from sphbench.analysis.chronometry import PieceFit, fit_shared_period
from sphbench.analysis.running import CentredSums, shared_slope


def test_blocks_merged_are_the_whole_fit():
    rng = np.random.default_rng(4)
    i = np.arange(20000, dtype=float)
    t = 0.2304 * i + 3e-5 * rng.standard_normal(i.size)
    s = CentredSums()
    for a in range(0, i.size, 977):
        s.add(i[a:a + 977], t[a:a + 977])
    assert s.slope == pytest.approx(np.polyfit(i, t, 1)[0], rel=1e-13)
    assert s.n == i.size and s.mean_t == pytest.approx(t.mean(), rel=1e-14)


def test_a_week_of_counter_seconds_keeps_its_digits():
    """t up to 6e5 s: raw sums of i t and i^2 lose the period's last digits to cancellation
    (S_ii = sum i^2 - n mean^2 with sum i^2 ~ 1e17); the centred merge does not."""
    rng = np.random.default_rng(5)
    i = np.arange(2_600_000, dtype=float)
    t = 1e4 + 0.2304 * i + 2e-5 * rng.standard_normal(i.size)
    s = CentredSums()
    for a in range(0, i.size, 65536):
        s.add(i[a:a + 65536], t[a:a + 65536])
    exact = np.polyfit(i - i.mean(), t - t.mean(), 1)[0]
    assert s.slope == pytest.approx(exact, rel=1e-12)


def test_the_shared_slope_is_the_analysis_fit_of_the_pieces():
    rng = np.random.default_rng(6)
    pieces, sums = [], []
    for offset, n in ((0.0, 3000), (57.3, 5000), (-4.0, 1200)):
        i = np.arange(n, dtype=float) + 7 * n
        t = offset + 0.23 * i + 2e-5 * rng.standard_normal(n)
        pieces.append(PieceFit(t, i, 0, None))
        s = CentredSums()
        s.add(i, t)
        sums.append(s)
    assert shared_slope(sums) == pytest.approx(fit_shared_period(pieces)[0], rel=1e-12)
