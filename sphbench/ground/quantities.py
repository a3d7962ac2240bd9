"""The bench's constants and the rate rho, shared by the model, the drivers, the twins, the
run files and the analysis: one home each (the model keeps its own physics constants).

The daily rate everywhere in sphbench is the paper's rho = 86400 (T - T0) / T, in seconds
per day, positive when the period T is longer than the reference T0 (the clock loses).
"""

from __future__ import annotations

import numpy as np

SECONDS_PER_DAY = 86400.0
# the moving window of every rate-against-time view (the dashboard's, analyze's plot), cycles
RATE_WINDOW_CYCLES = 256
"""Seconds in a day (s): the scale of every rate in s/day."""

COUNTER_HZ = 32768.0
"""Nominal frequency of the DS3231's 32 kHz output that the counter counts (Hz)."""

ENCODER_LINES = 1024
"""Lines per turn of the Maxon ENX10 EASY 1024IMP encoder."""

COUNTS_PER_TURN = 4 * ENCODER_LINES
"""Quadrature counts per crank turn: four edges a line (4096)."""

HEARTBEAT_COUNTS = 32768
"""Counts of the counter between two heartbeat lines (protocol, docs/protocol.md): about a
second of the DS3231's clock."""

TEMPERATURE_COUNTS = 64 * HEARTBEAT_COUNTS
"""Counts between two temperature readings: the firmware reads the DS3231's register every
64 s of counts (the chip converts every 64 s)."""

TORQUE_CONSTANT_NM_PER_A = 1.07e-3
"""The Maxon motor's torque constant k_t (N m/A), the catalogue value for the 1.5 V
winding: the bench configuration's default and the model's."""


def counter_seconds(ticks: np.ndarray | int, frequency_hz: float, origin_tick: int = 0
                    ) -> np.ndarray:
    """Counter seconds of counter values ``ticks`` from ``origin_tick``: (ticks - origin) /
    f, f the counter's nominal frequency (Hz). The counter's own seconds, before any time
    base (sphbench.analysis.timebase maps them to the reference's)."""
    return (np.asarray(ticks, dtype=np.int64) - origin_tick) / frequency_hz


def daily_rate(period: np.ndarray | float, reference: float) -> np.ndarray:
    """rho = 86400 (T - T0) / T (s/day) of ``period`` T (s) against ``reference`` T0 (s);
    positive when T is longer than T0. An exact zero stays an exact zero."""
    p = np.asarray(period, dtype=float)
    return SECONDS_PER_DAY * (p - reference) / p
