"""The lab's temperature and what it does to the springs (thermoelastic effect)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.ground.quantities import SECONDS_PER_DAY


@dataclass(frozen=True)
class ThermalParams:
    """A daily swing of the lab temperature and the springs' response (estimates).

    The springs follow the lab's air (their temperature is the lab's); the DS3231's sensor
    reads it through a first-order lag, so what the bench measures trails what the springs
    feel.

    Attributes:
        mean_c: the lab's mean temperature (degrees C).
        amplitude_k: amplitude of the daily temperature swing (K); the swing is twice this
            from coldest to warmest.
        period_s: period of the swing (s).
        phase_rad: phase of the swing at t = 0 (rad).
        coefficient_per_k: relative change of Young's modulus per kelvin (1/K); about
            -2.5e-4 for spring steel, so a warmer lab means a softer spring, a longer period.
        sensor_lag_s: time constant of the sensor's first-order lag behind the springs (s).
        reference_c: the temperature at which the springs have the design's stiffness
            (degrees C): a lab held at another mean (a chronometer test's 8 or 38 C leg)
            shifts the rate by its difference.
    """

    mean_c: float = 22.0
    amplitude_k: float = 0.2
    period_s: float = SECONDS_PER_DAY
    phase_rad: float = 0.0
    coefficient_per_k: float = -2.5e-4
    sensor_lag_s: float = 120.0
    reference_c: float = 22.0

    def temperature_offset(self, t: np.ndarray | float) -> np.ndarray:
        """Temperature of the springs minus its mean (K) at simulated time ``t`` (s)."""
        return self.amplitude_k * np.sin(2 * np.pi * np.asarray(t) / self.period_s + self.phase_rad)

    def stiffness_scale(self, t: np.ndarray | float) -> np.ndarray:
        """Factor on the restoring torque at time ``t`` (s): 1 + coefficient * dT, dT the
        springs' temperature less reference_c."""
        return 1.0 + self.coefficient_per_k * (self.mean_c - self.reference_c
                                               + self.temperature_offset(t))

    def sensor_temperature(self, t: np.ndarray | float) -> np.ndarray:
        """What a sensor with lag ``sensor_lag_s`` reads (degrees C) at time ``t`` (s): the
        steady response of dT_s/dt = (T - T_s) / lag to the sinusoid, amplitude
        A / sqrt(1 + (w lag)^2), phase behind by atan(w lag)."""
        w = 2 * np.pi / self.period_s
        wl = w * self.sensor_lag_s
        amp = self.amplitude_k / np.sqrt(1.0 + wl * wl)
        return self.mean_c + amp * np.sin(w * np.asarray(t, dtype=float) + self.phase_rad
                                          - np.arctan(wl))

    def rate_coefficient(self) -> float:
        """The rate's temperature coefficient (s/day per K) of a linear restoring law, where
        the period goes as k^-1/2: rho = -86400 * coefficient / 2 per kelvin."""
        return -0.5 * self.coefficient_per_k * SECONDS_PER_DAY
