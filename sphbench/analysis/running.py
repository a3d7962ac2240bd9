"""Least squares of time against cycle index, kept as a run grows: one home for the running
period that the acquisition's status and the dashboard show.

Centred sums merged block by block (Chan, Golub and LeVeque, 1979): the means and the
centred second moments of each block are combined exactly, so a period fitted over weeks
of passages keeps its digits (raw sums of i^2 and i t lose them to cancellation)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class CentredSums:
    """n, the means of i and t, and the centred sums S_ii, S_it of the pairs taken in
    (cycle index i, time t in s)."""

    n: int = 0
    mean_i: float = 0.0
    mean_t: float = 0.0
    s_ii: float = 0.0
    s_it: float = 0.0

    def add(self, i: np.ndarray, t: np.ndarray) -> None:
        """Take in a block of pairs."""
        i = np.asarray(i, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        nb = i.size
        if not nb:
            return
        mib, mtb = float(i.mean()), float(t.mean())
        di_b = i - mib
        siib = float(di_b @ di_b)
        sitb = float(di_b @ (t - mtb))
        n = self.n + nb
        di, dt = mib - self.mean_i, mtb - self.mean_t
        self.s_ii += siib + di * di * self.n * nb / n
        self.s_it += sitb + di * dt * self.n * nb / n
        self.mean_i += di * nb / n
        self.mean_t += dt * nb / n
        self.n = n

    @property
    def slope(self) -> float | None:
        """dt/di (s a cycle) once three pairs and a spread of i are in, else None."""
        return self.s_it / self.s_ii if self.n >= 3 and self.s_ii > 0 else None

    def intercept(self, slope: float) -> float:
        """The line's t at i = 0 for a given slope (a period shared with other pieces)."""
        return self.mean_t - slope * self.mean_i


def shared_slope(sums: list[CentredSums]) -> float | None:
    """The slope shared by several pieces, each with its own intercept: sum S_it / sum S_ii."""
    s_ii = sum(s.s_ii for s in sums)
    s_it = sum(s.s_it for s in sums)
    n = sum(s.n for s in sums)
    return s_it / s_ii if n >= 3 and s_ii > 0 else None
