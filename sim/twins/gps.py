"""A GPS timing receiver's 1 PPS output: a rising edge at every whole second of true time.

The bench's time ``t`` (s) is true time (the oscillator's own), so the receiver's edges fall
at t = n (n = 1, 2, ...) plus the receiver's jitter (about 30 ns rms for a u-blox NEO-6/M8
class module with a fix, ../shared/bench-facts.md). Before its first fix (``warmup_s``) the
receiver sends no pulse; an outage (a lost antenna, a fault ``pps-lost``) sends none either;
a glitch (``pps-jump``) moves one edge by ``jump_s``. The counter twins latch the edges
through the same RTC phase as the passages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BLOCK = 4096  # seconds of jitter drawn at once


@dataclass(frozen=True)
class PpsParams:
    """Attributes:
    enabled: a receiver is wired to the counter's PPS input (1) or not (0).
    jitter_s: standard deviation of an edge about its whole second (s).
    warmup_s: true time before the first fix (s): no edge before it.
    jump_s: how far a glitch (fault ``pps-jump``) moves its one edge (s).
    """

    enabled: bool = True
    jitter_s: float = 30e-9
    warmup_s: float = 20.0
    jump_s: float = 2e-3

    def __post_init__(self) -> None:
        if not self.jitter_s >= 0 or not self.warmup_s >= 0:
            raise ValueError("pps.jitter_s and pps.warmup_s must be non-negative (s)")


class GpsReceiver:
    """Edge times (true s) of the receiver; deterministic for a seed. ``outages`` are
    (start, end) true times without pulses; ``jumps`` the true times of glitched edges."""

    def __init__(self, params: PpsParams, seed: int = 0) -> None:
        self.params = params
        self.seed = seed
        self.outages: list[tuple[float, float]] = []
        self.jumps: list[float] = []
        self._blocks: dict[int, np.ndarray] = {}

    def _jitter(self, n: np.ndarray) -> np.ndarray:
        """The jitter (s) of seconds ``n``: drawn in blocks of BLOCK seconds, each from its
        own stream, so an edge is the same whichever chunk (or twin) asks for it."""
        out = np.empty(n.size)
        for b in np.unique(n // BLOCK):
            if b not in self._blocks:
                self._blocks = {b: np.random.default_rng([self.seed, 0x6B5, int(b)])
                                .standard_normal(BLOCK)}
            sel = n // BLOCK == b
            out[sel] = self._blocks[b][n[sel] % BLOCK]
        return self.params.jitter_s * out

    def edges(self, t0: float, t1: float) -> np.ndarray:
        """Edge times (s) of the whole seconds n with t0 < n <= t1 (plus jitter)."""
        p = self.params
        if not p.enabled:
            return np.zeros(0)
        lo = max(int(np.floor(t0)) + 1, int(np.ceil(p.warmup_s)), 1)
        hi = int(np.floor(t1))
        if hi < lo:
            return np.zeros(0)
        n = np.arange(lo, hi + 1)
        keep = np.ones(n.size, bool)
        for a, b in self.outages:
            keep &= ~((n >= a) & (n < b))
        t = n + self._jitter(n)
        for j in self.jumps:
            t = np.where(n == int(np.ceil(j)), t + p.jump_s, t)
        return t[keep]
