"""Cycle indexing: give every passage its cycle number, as the paper's fit needs.

A gap of about k periods is k - 1 missed passages; a gap far shorter than a period is a
spurious passage (a double trigger) and the one further from the expected time is
rejected; a counter that goes backwards (an Uno reset), a new session, or a gap longer than
LONG_GAP periods (a stalled oscillator) starts a new piece, whose cycle numbers are unknown
relative to the others.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.errors import AnalysisError

REJECT_BELOW = 0.5  # gaps shorter than this many periods are spurious
LONG_GAP = 50  # a gap of more periods than this (a stall) cannot be counted: new piece


@dataclass
class Piece:
    """A stretch of one counter session: ticks (int64) and their cycle index (int64)."""

    ticks: np.ndarray
    index: np.ndarray
    first_event: int  # position of its first passage in the file


@dataclass
class Indexed:
    """The pieces, the period estimate (ticks) and every decision made."""

    pieces: list[Piece]
    period_ticks: float
    missed: int
    rejected: int
    rejected_positions: np.ndarray
    resets: int
    long_gaps: int = 0


def estimate_period(ticks: np.ndarray, breaks: np.ndarray) -> float:
    """Robust period (ticks): median of the gaps near the median gap, within pieces."""
    # a strided sample of at most a million gaps is as robust and keeps month-long runs fast;
    # gaps across a reset are negative or odd and fall outside the median window below
    stride = max(1, ticks.size // 1_000_000)
    d = np.diff(ticks[::stride]).astype(np.float64) / stride
    d = d[d > 0]
    if d.size < 2:
        raise AnalysisError("too few passages to estimate a period")
    m = np.median(d)
    near = d[(d > 0.75 * m) & (d < 1.25 * m)]
    return float(np.median(near)) if near.size else float(m)


def _piece_breaks(ticks: np.ndarray, session: np.ndarray | None) -> np.ndarray:
    """Boolean per passage: True where a new piece starts (first passage included)."""
    b = np.zeros(ticks.size, dtype=bool)
    if ticks.size:
        b[0] = True
    b[1:] |= ticks[1:] <= ticks[:-1]
    if session is not None:
        b[1:] |= session[1:] != session[:-1]
    return b


def index_cycles(ticks: np.ndarray, session: np.ndarray | None = None,
                 min_events: int = 3) -> Indexed:
    """Cycle numbers for every passage; raises AnalysisError for too few events."""
    ticks = np.asarray(ticks, dtype=np.int64)
    if ticks.size < min_events:
        raise AnalysisError(f"only {ticks.size} passages; at least {min_events} are needed")
    breaks = _piece_breaks(ticks, session)
    period = estimate_period(ticks, breaks)
    resets = int(np.count_nonzero(breaks)) - 1
    # across a stall the oscillator's phase is lost, so its cycle count is unknowable
    long_gap = np.zeros_like(breaks)
    long_gap[1:] = (np.diff(ticks) > LONG_GAP * period) & ~breaks[1:]
    breaks |= long_gap
    starts = np.flatnonzero(breaks)
    ends = np.append(starts[1:], ticks.size)
    pieces: list[Piece] = []
    missed = rejected = 0
    rejected_pos: list[np.ndarray] = []
    from sphbench.analysis._kernels import index_piece

    for a, b in zip(starts, ends):
        t = ticks[a:b]
        keep, index, lost = index_piece(t, period, REJECT_BELOW * period)
        if index.size < t.size:
            rejected_pos.append(a + np.flatnonzero(~keep))
            rejected += t.size - index.size
        missed += int(lost)
        pieces.append(Piece(t[keep] if index.size < t.size else t, index, int(a)))
    rp = np.concatenate(rejected_pos) if rejected_pos else np.zeros(0, dtype=np.int64)
    return Indexed(pieces, period, missed, rejected, rp, resets,
                   int(np.count_nonzero(long_gap)))
