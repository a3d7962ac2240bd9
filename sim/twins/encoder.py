"""The encoder twin: A, B and index signals from the simulated crank angle.

Optional edge jitter (rad of angle noise) and disc eccentricity (a once-per-turn angle
error, rad) make the signals as imperfect as a real disc's.
"""

from __future__ import annotations

import numpy as np

from sphbench.ground.quantities import COUNTS_PER_TURN


def encoder_signals(phi: np.ndarray, eccentricity: float = 0.0, jitter: float = 0.0,
                    seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B, index (0/1 arrays) for crank angles ``phi`` (rad, from the reference)."""
    rng = np.random.default_rng([seed, 0xE1])
    seen = np.asarray(phi, dtype=np.float64)
    if eccentricity:
        seen = seen + eccentricity * np.sin(seen)
    if jitter:
        seen = seen + jitter * rng.standard_normal(seen.size)
    count = np.floor(seen / (2 * np.pi) * COUNTS_PER_TURN).astype(np.int64)
    quarter = np.mod(count, 4)
    a = np.isin(quarter, (1, 2)).astype(np.int8)
    b = np.isin(quarter, (2, 3)).astype(np.int8)
    index = (np.mod(count, COUNTS_PER_TURN) == 0).astype(np.int8)
    return a, b, index
