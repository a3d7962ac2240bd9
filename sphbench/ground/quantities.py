"""Quantities shared by the model, the twins, the drivers and the analysis: one home each.

The daily rate everywhere in sphbench is the paper's rho = 86400 (T - T0) / T, in seconds
per day, positive when the period T is longer than the reference T0 (the clock loses).
"""

from __future__ import annotations

import numpy as np

SECONDS_PER_DAY = 86400.0
"""Seconds in a day (s): the scale of every rate in s/day."""

COUNTER_HZ = 32768.0
"""Nominal frequency of the DS3231's 32 kHz output that the counter counts (Hz)."""

ENCODER_LINES = 1024
"""Lines per turn of the Maxon ENX10 EASY 1024IMP encoder."""

COUNTS_PER_TURN = 4 * ENCODER_LINES
"""Quadrature counts per crank turn: four edges a line (4096)."""


def daily_rate(period: np.ndarray | float, reference: float) -> np.ndarray:
    """rho = 86400 (T - T0) / T (s/day) of ``period`` T (s) against ``reference`` T0 (s);
    positive when T is longer than T0. An exact zero stays an exact zero."""
    p = np.asarray(period, dtype=float)
    return SECONDS_PER_DAY * (p - reference) / p
