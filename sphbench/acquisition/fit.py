"""The running period fit shown while a run is recorded."""

from __future__ import annotations

from collections import deque

import numpy as np

from sphbench.analysis.indexing import PieceIndexer, estimate_period
from sphbench.analysis.running import CentredSums
from sphbench.ground.quantities import counter_seconds, daily_rate

HEAD = 16  # passages of a piece before its period is estimated and indexing starts


class RunningFit:
    """Least-squares period of (cycle index, time) for the live display and status lines.

    The passages are indexed by the analysis' own rule (:class:`PieceIndexer`: the same
    kernel and double-trigger rule as ``sphbench analyze``), lazily, when a figure is asked
    for, so a passage costs an append; the fit is the analysis' running one
    (:class:`~sphbench.analysis.running.CentredSums`). A reset or a new segment starts a new piece, whose index is
    unknown, so the fit restarts (the analysis later fits all pieces together). Times are
    counter ticks over ``frequency_hz``; periods in s.
    """

    def __init__(self, frequency_hz: float) -> None:
        self.f = frequency_hz
        self.restart()

    def restart(self) -> None:
        self.sums = CentredSums()
        self.first: int | None = None
        self._last_period: float | None = None
        self.recent: deque[float] = deque(maxlen=256)
        self._indexer: PieceIndexer | None = None
        self._new: list[int] = []
        self._head: list[int] = []
        self._prev: tuple[int, int] | None = None  # last settled (tick, index)

    def add(self, tick: int) -> None:
        self._new.append(tick)

    def _settle(self) -> None:
        if not self._new:
            return
        new, self._new = np.asarray(self._new, dtype=np.int64), []
        if self._indexer is None:
            self._head.extend(new.tolist())
            if len(self._head) < HEAD:
                return
            head = np.asarray(self._head, dtype=np.int64)
            self._head = []
            self._indexer = PieceIndexer(estimate_period(head))
            new = head
        t, i = self._indexer.feed(new)
        if t.size:
            self._merge(t, i)

    def _merge(self, ticks: np.ndarray, index: np.ndarray) -> None:
        if self.first is None:
            self.first = int(ticks[0])
        self.sums.add(index, counter_seconds(ticks, self.f, self.first))
        # consecutive periods (one cycle apart), the settled one before this block included
        full_t = np.concatenate([[self._prev[0]], ticks]) if self._prev else ticks
        full_i = np.concatenate([[self._prev[1]], index]) if self._prev else index
        one = np.flatnonzero(np.diff(full_i) == 1)
        if one.size:
            periods = counter_seconds(np.diff(full_t)[one], self.f)
            self.recent.extend(periods[-256:].tolist())
            self._last_period = float(periods[-1])
        self._prev = (int(ticks[-1]), int(index[-1]))

    @property
    def last_period(self) -> float | None:
        """The latest period of one cycle (s)."""
        self._settle()
        return self._last_period

    @property
    def period(self) -> float | None:
        """Best-fit period of the current piece (s), once three passages are settled."""
        self._settle()
        return self.sums.slope

    @property
    def recent_rate(self) -> float | None:
        """Rate of the last (up to) 256 periods against the piece's best fit (s/day)."""
        p = self.period
        if p is None or len(self.recent) < 16:
            return None
        return float(daily_rate(sum(self.recent) / len(self.recent), p))
