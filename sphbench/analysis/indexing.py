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

from sphbench.ground.errors import AnalysisError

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


def estimate_period(ticks: np.ndarray) -> float:
    """Robust period (ticks): median of the gaps near the median gap (a gap across a reset
    or a stall is negative or odd and falls outside the window)."""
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


def index_cycles(ticks: np.ndarray, session: np.ndarray | None = None,
                 min_events: int = 3) -> Indexed:
    """Cycle numbers for every passage; raises AnalysisError for too few events."""
    ticks = np.asarray(ticks, dtype=np.int64)
    if ticks.size < min_events:
        raise AnalysisError(f"only {ticks.size} passages; at least {min_events} are needed")
    from sphbench.analysis._indexing import index_piece, piece_breaks

    # the period from a strided sample first: it only needs the gaps, and the breaks'
    # negative gaps fall outside its median window
    period = estimate_period(ticks)
    sess = (np.ascontiguousarray(session, dtype=np.int64) if session is not None
            else np.zeros(1, dtype=np.int64))
    # across a stall the oscillator's phase is lost, so its cycle count is unknowable
    breaks, long_gap = piece_breaks(ticks, sess, session is not None, LONG_GAP * period)
    resets = int(np.count_nonzero(breaks)) - 1
    breaks |= long_gap
    starts = np.flatnonzero(breaks)
    ends = np.append(starts[1:], ticks.size)
    pieces: list[Piece] = []
    missed = rejected = 0
    rejected_pos: list[np.ndarray] = []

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


class PieceIndexer:
    """The cycle indexing of one piece fed in blocks, as a run is read: the engine's running
    fit and the dashboard use it, and it decides exactly as :func:`index_cycles` does on the
    whole piece (the same kernel, the same double-trigger rule).

    A later passage can still reject the last kept one (a double trigger whose other half
    arrives in the next block), and a pair that opens a piece is decided by the passage
    after it; so the last kept passage and everything after it stay undecided until more
    arrive. :meth:`feed` returns what is settled; :meth:`pending` what is not yet.

    ``period_ticks`` is the period estimate (ticks), e.g. :func:`estimate_period` of the
    piece's first passages. Ticks are int64 counter values.
    """

    def __init__(self, period_ticks: float) -> None:
        self.period_ticks = float(period_ticks)
        self.limit = REJECT_BELOW * self.period_ticks
        self.missed = 0  # cycles without a passage among the settled ones
        self.rejected = 0  # settled passages rejected as double triggers
        self._lead: tuple[int, int] | None = None  # last settled kept passage (tick, index)
        self._open = np.zeros(0, dtype=np.int64)  # undecided ticks, from the last kept on

    @property
    def last(self) -> tuple[int, int] | None:
        """The last settled kept passage, (tick, cycle index)."""
        return self._lead

    def _run(self, ticks: np.ndarray):
        from sphbench.analysis._indexing import index_piece

        seq = np.concatenate([[self._lead[0]], self._open, ticks]).astype(np.int64) \
            if self._lead is not None else np.concatenate([self._open, ticks]).astype(np.int64)
        keep, index, _ = index_piece(seq, self.period_ticks, self.limit)
        kept_pos = np.flatnonzero(keep)
        if self._lead is not None:
            index = index + self._lead[1]  # the lead is kept (it is at a full gap from the rest)
        return seq, keep, kept_pos, index

    def feed(self, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Take a block of ticks; returns the passages now settled, (ticks, cycle index)."""
        ticks = np.asarray(ticks, dtype=np.int64)
        seq, keep, kept_pos, index = self._run(ticks)
        start = 1 if self._lead is not None else 0
        if kept_pos.size - start < 2:
            self._open = seq[start:]  # nothing can be settled yet
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        held = kept_pos[-1]  # the last kept passage: a later one may still reject it
        settled = kept_pos[start:-1]
        out_t, out_i = seq[settled], index[start:-1]
        self.rejected += int((held - start) - settled.size)
        prev = self._lead[1] if self._lead is not None else out_i[0]
        self.missed += int(out_i[-1] - prev) - (settled.size - (0 if self._lead is not None else 1))
        self._lead = (int(out_t[-1]), int(out_i[-1]))
        self._open = seq[held:]
        return out_t, out_i

    def pending(self) -> tuple[np.ndarray, np.ndarray, int, int]:
        """How the undecided passages would be indexed if nothing more came: (ticks, cycle
        index, missed, rejected) of them, the settled state unchanged."""
        if not self._open.size:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 0, 0
        seq, keep, kept_pos, index = self._run(np.zeros(0, dtype=np.int64))
        start = 1 if self._lead is not None else 0
        t, i = seq[kept_pos[start:]], index[start:]
        prev = self._lead[1] if self._lead is not None else (i[0] if i.size else 0)
        missed = int(i[-1] - prev) - (i.size - (0 if self._lead is not None else 1)) if i.size else 0
        return t, i, missed, int(self._open.size - t.size)
