"""The lab's temperature and what it does to the springs (thermoelastic effect)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.sim.model.quantities import SECONDS_PER_DAY


@dataclass(frozen=True)
class ThermalParams:
    """A daily swing of the lab temperature and the springs' response (estimates).

    Attributes:
        amplitude_k: amplitude of the daily temperature swing (K).
        period_s: period of the swing (s).
        phase_rad: phase of the swing at t = 0 (rad).
        coefficient_per_k: relative change of Young's modulus per kelvin (1/K); about
            -2.5e-4 for spring steel, so a warmer lab means a softer spring, a longer period.
    """

    amplitude_k: float = 0.2
    period_s: float = SECONDS_PER_DAY
    phase_rad: float = 0.0
    coefficient_per_k: float = -2.5e-4

    def temperature_offset(self, t: np.ndarray | float) -> np.ndarray:
        """Temperature minus its mean (K) at simulated time ``t`` (s)."""
        return self.amplitude_k * np.sin(2 * np.pi * np.asarray(t) / self.period_s + self.phase_rad)

    def stiffness_scale(self, t: float) -> float:
        """Factor on the restoring torque at time ``t`` (s): 1 + coefficient * dT."""
        return float(1.0 + self.coefficient_per_k * self.temperature_offset(t))
