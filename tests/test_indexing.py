"""One indexing rule: the running fit, the dashboard and the analysis number the cycles and
reject double triggers the same way, whatever blocks the passages arrive in."""

import numpy as np
import pytest

from sphbench.acquisition.fit import RunningFit
from sphbench.analysis._indexing import index_piece
from sphbench.analysis.indexing import REJECT_BELOW, PieceIndexer, index_cycles

F = 32768


def awkward_piece(rng, period=7550.0):
    """A piece with jitter, missed passages and double triggers on either side."""
    n = int(rng.integers(5, 400))
    t = np.cumsum(np.full(n, period) + rng.normal(0, 30, n)).astype(np.int64)
    t = t[rng.random(n) > 0.05]
    k = rng.integers(0, t.size, size=int(rng.integers(0, 10)))
    return np.sort(np.concatenate([t, t[k] + rng.integers(-2000, 2000, size=k.size)]))


@pytest.mark.parametrize("seed", range(8))
def test_blocks_of_any_size_index_as_the_whole_piece(seed):
    rng = np.random.default_rng(seed)
    for _ in range(40):
        t = awkward_piece(rng)
        period = 7550.0
        keep, index, missed = index_piece(t, period, REJECT_BELOW * period)
        ix = PieceIndexer(period)
        cuts = np.sort(rng.integers(0, t.size, size=int(rng.integers(0, 20))))
        got_t, got_i = zip(*(ix.feed(block) for block in np.split(t, cuts)))
        pt, pi, pm, pr = ix.pending()
        assert np.array_equal(np.concatenate([*got_t, pt]), t[keep])
        assert np.array_equal(np.concatenate([*got_i, pi]), index)
        assert ix.missed + pm == missed
        assert ix.rejected + pr == t.size - keep.sum()


def test_the_running_fit_is_the_analysis_fit_of_what_it_has_settled():
    rng = np.random.default_rng(2)
    t = 1 + 0.2304 * np.arange(5000) + 2e-5 * rng.standard_normal(5000)
    ticks = np.floor(t * F).astype(np.int64)
    ticks = np.sort(np.concatenate([ticks, ticks[[100, 2000]] + 300]))  # two double triggers
    fit = RunningFit(F)
    for k, x in enumerate(ticks):
        fit.add(int(x))
        if k % 700 == 0:
            assert fit.period is None or fit.period == pytest.approx(0.2304, rel=1e-5)
    piece = index_cycles(ticks).pieces[0]
    slope = np.polyfit(piece.index.astype(float), (piece.ticks - piece.ticks[0]) / F, 1)[0]
    assert fit.period == pytest.approx(slope, rel=1e-9)
    assert fit.sums.n == piece.ticks.size - 1  # the last kept passage is not settled yet
