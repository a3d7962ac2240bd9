"""The running period fit shown while a run is recorded."""

from __future__ import annotations

from collections import deque

from sphbench.sim.model.quantities import daily_rate


class RunningFit:
    """Online least-squares period of (cycle index, time) for the live display.

    Welford updates keep it stable for runs of weeks; a reset starts a new piece whose
    index is unknown, so the fit restarts (the analysis later fits all pieces together).
    Times are counter ticks over ``frequency_hz``; periods in s.
    """

    def __init__(self, frequency_hz: float) -> None:
        self.f = frequency_hz
        self.restart()

    def restart(self) -> None:
        self.n = 0
        self.mi = self.mt = self.cii = self.cit = 0.0
        self.first = self.last = None
        self.index = 0
        self.guess = None
        self.last_period = None
        self.recent: deque[float] = deque(maxlen=256)

    def add(self, tick: int) -> None:
        if self.first is None:
            self.first = self.last = tick
            self._update(0, 0.0)
            return
        gap = (tick - self.last) / self.f
        ref = self.period or self.guess or gap
        if gap < 0.5 * ref:
            return  # a double trigger; the analysis counts these
        k = max(1, round(gap / ref))
        if self.guess is None:
            self.guess = gap
        self.index += k
        self.last = tick
        if k == 1:
            self.last_period = gap
            self.recent.append(gap)
        self._update(self.index, (tick - self.first) / self.f)

    def _update(self, i: float, t: float) -> None:
        self.n += 1
        di = i - self.mi
        self.mi += di / self.n
        self.mt += (t - self.mt) / self.n
        self.cii += di * (i - self.mi)
        self.cit += di * (t - self.mt)

    @property
    def period(self) -> float | None:
        """Best-fit period of the current piece (s), once three passages are in."""
        return self.cit / self.cii if self.n >= 3 and self.cii > 0 else None

    @property
    def recent_rate(self) -> float | None:
        """Rate of the last (up to) 256 periods against the run's best fit (s/day)."""
        p = self.period
        if p is None or len(self.recent) < 16:
            return None
        return float(daily_rate(sum(self.recent) / len(self.recent), p))
