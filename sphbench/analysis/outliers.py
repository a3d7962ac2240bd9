"""Outliers: a passage displaced from its neighbours (a bounce, a knock on the bench, a
spurious trigger that replaced the true one) is found, counted and left out of the fits.

The statistic is each passage's displacement from the straight line through its two
neighbours, in cycle index,

    d_k = t_k - (t_{k-1} (i_{k+1} - i_k) + t_{k+1} (i_k - i_{k-1})) / (i_{k+1} - i_{k-1}),

computed from the integer ticks (exact whatever the run's length), and at the two ends of a
piece the displacement from the line through the next two. Its scale is robust: 1.4826
times the median absolute deviation of the interior d (a consistent estimate of the
standard deviation under Gaussian noise, and blind to the outliers themselves, which a
standard deviation is not). A passage is an outlier when |d_k| exceeds ``sigma`` times that
scale (twice that at the ends, whose d has twice the noise) and its neighbours show the
signature of a displaced passage: a passage late by D moves each neighbour's own d by
about -D/2, whereas a genuine rate change (a drive step, a knock that changes the
amplitude) bends the line once and leaves the neighbours' d near zero. So a step of the
period is never eaten.

A displaced passage is removed from its piece; its cycle keeps its number (the cycles
after it are counted as before), so the fits see one missing passage.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sphbench.analysis import _outliers
from sphbench.analysis.indexing import Indexed, Piece

# default threshold in robust standard deviations (--outlier-sigma): far out in a Gaussian
# tail (1e-15 a passage), since the ticks make d discrete and its MAD a coarse scale; a
# passage displaced by less moves T* by under a tenth of its uncertainty in a 20000-passage
# run, so leaving it in costs nothing that matters
OUTLIER_SIGMA = 8.0
MAD_TO_SIGMA = 1.4826
SAMPLE = 1_000_000  # displacements the scale is taken from (a strided sample beyond)


@dataclass
class Outlier:
    """One displaced passage: its piece, its cycle index within the piece, its counter time
    (s from the piece's first passage) and its displacement (s; positive when late)."""

    piece: int
    cycle: int
    time_s: float
    displacement_s: float


def displacements(ticks: np.ndarray, index: np.ndarray) -> np.ndarray:
    """d_k of every passage of one piece (ticks, float), the ends from the next two."""
    return _outliers.displacements(np.ascontiguousarray(ticks, dtype=np.int64),
                                  np.ascontiguousarray(index, dtype=np.int64))


def robust_scale(d: np.ndarray) -> float:
    """1.4826 times the median absolute deviation of ``d`` (a strided sample of at most
    SAMPLE values)."""
    s = d[:: max(1, d.size // SAMPLE)]
    return float(MAD_TO_SIGMA * np.median(np.abs(s - np.median(s))))


def find_outliers(ticks: np.ndarray, index: np.ndarray, sigma: float = OUTLIER_SIGMA
                  ) -> np.ndarray:
    """Positions (into the piece) of the displaced passages of one piece."""
    return displaced(displacements(ticks, index), sigma)


def displaced(d: np.ndarray, sigma: float = OUTLIER_SIGMA) -> np.ndarray:
    """Positions of the displaced passages, from the displacements ``d`` of one piece."""
    n = d.size
    if n < 5 or not sigma > 0:
        return np.zeros(0, dtype=np.int64)
    s = robust_scale(d[1:-1])
    if not s > 0:
        s = 1.0  # a run with no scatter at all: the tick (one count) is the scale
    # the ends, extrapolated from two neighbours, carry twice the scatter's limit
    cand = _outliers.exceeding(d, 1, n - 1, sigma * s)
    ends = [k for k in (0, n - 1) if abs(d[k]) > 2.0 * sigma * s]
    if ends:
        cand = np.sort(np.concatenate([cand, np.asarray(ends, dtype=np.int64)]))
    out: list[int] = []
    # the largest first: a displaced passage moves its neighbours' d by half its own, so
    # a neighbour of one already found is not judged on its own d
    for k in cand[np.argsort(-np.abs(d[cand]), kind="stable")]:
        if k - 1 in out or k + 1 in out:
            continue
        half = d[k] / 2.0
        near = [j for j in (k - 1, k + 1) if 0 <= j < n]
        # the neighbours' own d moved by about -d_k/2: a displaced passage, not a bend
        if sum(abs(d[j] + half) for j in near) < sum(abs(d[j]) for j in near):
            out.append(int(k))
    return np.asarray(sorted(out), dtype=np.int64)


def reject_outliers(ix: Indexed, frequency_hz: float, sigma: float = OUTLIER_SIGMA
                    ) -> tuple[Indexed, list[Outlier]]:
    """``ix`` without its displaced passages, and the passages removed."""
    found: list[Outlier] = []
    pieces = []
    for p_no, p in enumerate(ix.pieces):
        d = displacements(p.ticks, p.index)
        bad = displaced(d, sigma)
        if not bad.size:
            pieces.append(p)
            continue
        for k in bad:
            found.append(Outlier(p_no, int(p.index[k] - p.index[0]),
                                 float((p.ticks[k] - p.ticks[0]) / frequency_hz),
                                 float(d[k] / frequency_hz)))
        keep = np.ones(p.ticks.size, bool)
        keep[bad] = False
        first = p.first_event + (1 if not keep[0] else 0)
        pieces.append(Piece(p.ticks[keep], p.index[keep], first))
    if not found:
        return ix, found
    return replace(ix, pieces=pieces), found
