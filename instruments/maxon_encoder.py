"""The Maxon ENX10 EASY 1024IMP encoder as both sides see it.

1024 lines per turn on channels A and B in quadrature: 4096 counts per turn. The reference
is a hardware index pulse once per turn, or, where the encoder has none, a count measured
from a homing point. Angles are radians, speeds rad/s, times seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.ground.quantities import COUNTS_PER_TURN, ENCODER_LINES

LINES_PER_TURN = ENCODER_LINES

# Gray-code order of (A, B) states going forward: 00 -> 10 -> 11 -> 01 -> 00
_STATE = {(0, 0): 0, (1, 0): 1, (1, 1): 2, (0, 1): 3}


@dataclass
class Reference:
    """How the turn reference is defined: ``kind`` "index" (hardware pulse) or "homing"
    (``offset_counts`` from the homing point)."""

    kind: str = "index"
    offset_counts: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("index", "homing"):
            raise ValueError(f"reference kind {self.kind!r}: use index or homing")


class QuadratureDecoder:
    """Decodes A/B samples into a signed count; a two-step jump is an illegal transition
    (an edge was missed) and is counted, not guessed."""

    def __init__(self, counts_per_turn: int = COUNTS_PER_TURN) -> None:
        self.counts_per_turn = counts_per_turn
        self.count = 0
        self.illegal = 0
        self._state: int | None = None
        self.index_count: int | None = None

    def feed(self, a: int, b: int, index: int = 0) -> int:
        s = _STATE[(int(a) & 1, int(b) & 1)]
        if self._state is not None:
            step = (s - self._state) % 4
            if step == 1:
                self.count += 1
            elif step == 3:
                self.count -= 1
            elif step == 2:
                self.illegal += 1
        self._state = s
        if index:
            self.index_count = self.count
        return self.count

    def feed_arrays(self, a: np.ndarray, b: np.ndarray, index: np.ndarray | None = None) -> np.ndarray:
        """Decode whole sample arrays (vectorized); returns the count after each sample."""
        s = np.array([0, 3, 1, 2])[(np.asarray(a) & 1) * 2 + (np.asarray(b) & 1)]
        prev = np.concatenate([[s[0] if self._state is None else self._state], s[:-1]])
        step = (s - prev) % 4
        inc = np.where(step == 1, 1, np.where(step == 3, -1, 0))
        self.illegal += int(np.count_nonzero(step == 2))
        counts = self.count + np.cumsum(inc)
        self.count = int(counts[-1]) if counts.size else self.count
        self._state = int(s[-1]) if s.size else self._state
        if index is not None and np.any(index):
            self.index_count = int(counts[np.flatnonzero(index)[-1]])
        return counts


def count_to_angle(count: np.ndarray, reference: Reference | None = None,
                   counts_per_turn: int = COUNTS_PER_TURN) -> np.ndarray:
    """Crank angle (rad) from counts, relative to the reference."""
    ref = reference or Reference()
    return 2.0 * np.pi * (np.asarray(count) - ref.offset_counts) / counts_per_turn


def direction(counts: np.ndarray) -> int:
    """+1 forward, -1 backward, 0 standing, from a run of counts."""
    c = np.asarray(counts)
    return int(np.sign(c[-1] - c[0])) if c.size > 1 else 0


def speed_profile(ticks: np.ndarray, positions: np.ndarray, counter_hz: float,
                  counts_per_turn: int = COUNTS_PER_TURN) -> tuple[np.ndarray, np.ndarray]:
    """Crank speed within a turn from position samples: (angle in the turn (rad), speed rad/s).

    Each speed is the finite difference between consecutive samples, placed at their mid
    angle, so an eccentric disc or a non-uniform crank shows as a profile over the turn.
    """
    t = np.asarray(ticks, dtype=np.float64) / counter_hz
    p = np.asarray(positions, dtype=np.float64)
    dt, dp = np.diff(t), np.diff(p)
    ok = dt > 0
    mid = (p[:-1] + p[1:])[ok] / 2.0
    angle = 2.0 * np.pi * np.mod(mid, counts_per_turn) / counts_per_turn
    return angle, 2.0 * np.pi * dp[ok] / counts_per_turn / dt[ok]
