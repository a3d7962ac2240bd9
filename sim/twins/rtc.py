"""The DS3231 real-time clock feeding the counter: 32768 Hz with offset, 64 s steps, drift;
and its temperature sensor, converted every 64 s to quarter degrees.

The RTC's fractional frequency y (dimensionless) is piecewise constant over 64-second
compensation intervals: y_k = offset + drift * t_k + step noise. The counter phase
(ticks, float) is then piecewise linear in true time and exactly invertible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sphbench.ground.quantities import SECONDS_PER_DAY

COMPENSATION_INTERVAL_S = 64.0


@dataclass(frozen=True)
class RtcParams:
    """Attributes:
    nominal_hz: nominal counter frequency (Hz).
    offset_ppm: constant frequency offset (ppm, positive = fast).
    drift_ppm_per_day: slow linear drift of the offset (ppm/day).
    step_ppm: standard deviation of the 64 s temperature-compensation steps (ppm).
    temperature_noise_k: standard deviation of one temperature conversion (K), before the
        register's 0.25 K quantization.
    aging: the aging offset register 0x10 at the start (signed LSB, -128 to 127).
    aging_ppm_per_lsb: frequency change of one LSB of the aging register (ppm; a positive
        value slows the oscillator, as in the datasheet).
    """

    nominal_hz: float = 32768.0
    offset_ppm: float = 1.5
    drift_ppm_per_day: float = 0.0
    step_ppm: float = 0.02
    temperature_noise_k: float = 0.03
    aging: int = 0
    aging_ppm_per_lsb: float = 0.1

    def __post_init__(self) -> None:
        if not -128 <= self.aging <= 127:
            raise ValueError("rtc.aging is a signed byte: -128 to 127")


class Rtc:
    """Counter phase of the simulated RTC against true bench time (s)."""

    def __init__(self, params: RtcParams, seed: int = 0) -> None:
        self.params = params
        self._rng = np.random.default_rng([seed, 0x3231])
        self._y = np.zeros(0)
        self._phase = np.zeros(1)  # phase at the start of each interval (ticks)
        self.aging = params.aging  # the aging register now (LSB)

    def _aging_y(self, value: int) -> float:
        """Fractional frequency of an aging register value (positive slows)."""
        return -1e-6 * self.params.aging_ppm_per_lsb * value

    def set_aging(self, t: float, value: int) -> int:
        """Write the aging register at true time ``t`` (s): the frequency changes at the next
        64 s compensation boundary (a chip applies it at its next conversion, which CONV
        forces within milliseconds; the twin's boundary is at most 64 s later). Returns the
        interval it takes effect from."""
        if not -128 <= value <= 127:
            raise ValueError(f"aging {value}: a signed byte, -128 to 127")
        k = int(math.floor(t / COMPENSATION_INTERVAL_S)) + 1
        self._extend(k + 2)
        delta = self._aging_y(value) - self._aging_y(self.aging)
        self.aging = int(value)
        self._y[k:] += delta
        inc = self.params.nominal_hz * COMPENSATION_INTERVAL_S * (1.0 + self._y[k:])
        self._phase[k + 1:] = self._phase[k] + np.cumsum(inc)
        return k

    def _extend(self, n: int) -> None:
        have = self._y.size
        if n <= have:
            return
        n = max(n, 2 * have, 64)
        p = self.params
        t = np.arange(have, n) * COMPENSATION_INTERVAL_S
        y = 1e-6 * (p.offset_ppm + p.drift_ppm_per_day * t / SECONDS_PER_DAY
                    + p.step_ppm * self._rng.standard_normal(n - have)) + self._aging_y(self.aging)
        self._y = np.concatenate([self._y, y])
        inc = p.nominal_hz * COMPENSATION_INTERVAL_S * (1.0 + y)
        self._phase = np.concatenate([self._phase, self._phase[-1] + np.cumsum(inc)])

    def phase(self, t: np.ndarray) -> np.ndarray:
        """Counter phase (ticks, float) at true times ``t`` (s, >= 0)."""
        t = np.asarray(t, dtype=float)
        k = np.floor(t / COMPENSATION_INTERVAL_S).astype(np.int64)
        # times come in order (within microseconds of it): the last is the largest but for
        # a jitter across a 64 s boundary, which one more interval covers
        last = int(k[-1]) if k.ndim == 1 and k.size else int(k.max(initial=0))
        self._extend(last + 3)
        dt = t - k * COMPENSATION_INTERVAL_S
        return self._phase[k] + self.params.nominal_hz * (1.0 + self._y[k]) * dt

    def phase_at(self, t: float) -> float:
        """phase() of one time (s), in plain floats: the same operations, the same result,
        without the cost of arrays for the twin's once-a-chunk questions."""
        k = int(math.floor(t / COMPENSATION_INTERVAL_S))
        if k + 2 > self._y.size:
            self._extend(k + 2)
        dt = t - k * COMPENSATION_INTERVAL_S
        return float(self._phase[k]) + self.params.nominal_hz * (1.0 + float(self._y[k])) * dt

    def ticks(self, t: np.ndarray) -> np.ndarray:
        """Counter value latched at true times ``t``: rising edges since t = 0 (int64)."""
        return np.floor(self.phase(t)).astype(np.int64)

    def time_of_phase(self, phase: np.ndarray) -> np.ndarray:
        """True time (s) at which the counter phase reaches ``phase`` (ticks)."""
        phase = np.asarray(phase, dtype=float)
        guess = int(phase.max(initial=0) / (self.params.nominal_hz * COMPENSATION_INTERVAL_S)) + 4
        self._extend(guess)
        k = np.searchsorted(self._phase, phase, side="right") - 1
        rate = self.params.nominal_hz * (1.0 + self._y[k])
        return k * COMPENSATION_INTERVAL_S + (phase - self._phase[k]) / rate


TEMPERATURE_LSB_C = 0.25  # resolution of registers 0x11-0x12 (degrees C)
TEMPERATURE_RANGE_C = (-40.0, 85.0)  # the DS3231's rated operating range (degrees C)


def quarter_degrees(celsius: np.ndarray | float) -> np.ndarray:
    """The temperature register's content as a signed count of 0.25 degrees C (int64): the
    nearest quarter degree, within the 10-bit register's -128.00 ... +127.75."""
    q = np.rint(np.asarray(celsius, dtype=float) / TEMPERATURE_LSB_C)
    return np.clip(q, -512, 511).astype(np.int64)


class Thermometer:
    """The DS3231's temperature sensor: a conversion every 64 s of bench time of what the
    lab model's sensor reads (ThermalParams.sensor_temperature) plus conversion noise; the
    register holds the latest conversion until the next."""

    def __init__(self, thermal, params: RtcParams, seed: int = 0) -> None:
        self.thermal = thermal
        self.params = params
        self._rng = np.random.default_rng([seed, 0x7E3])
        self._noise = np.zeros(0)

    def conversion_index(self, t: np.ndarray | float) -> np.ndarray:
        """Number of the latest conversion at bench time ``t`` (s)."""
        return np.floor(np.asarray(t, dtype=float) / COMPENSATION_INTERVAL_S).astype(np.int64)

    def converted(self, k: np.ndarray | int) -> np.ndarray:
        """Temperature (degrees C, unquantized) of conversions ``k``, at k * 64 s."""
        k = np.asarray(k, dtype=np.int64)
        need = int(k.max(initial=0)) + 1
        if need > self._noise.size:
            more = max(need, 2 * self._noise.size, 64) - self._noise.size
            self._noise = np.concatenate([self._noise, self._rng.standard_normal(more)])
        noise = self.params.temperature_noise_k * self._noise[np.maximum(k, 0)]
        return self.thermal.sensor_temperature(k * COMPENSATION_INTERVAL_S) + noise

    def register(self, t: np.ndarray | float) -> np.ndarray:
        """The register read at bench time ``t`` (s): quarter degrees C (int64)."""
        return quarter_degrees(self.converted(self.conversion_index(t)))
