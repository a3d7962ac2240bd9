"""Circular orbits (paper section 2.3): period, isochronism defect and daily rate.

The daily rate everywhere in sphbench is the paper's rho = 86400 (T - T0) / T, in seconds
per day, positive when the period is longer than the reference T0 (the clock loses).
"""

from __future__ import annotations

import numpy as np

from sphbench.ground.quantities import SECONDS_PER_DAY, daily_rate
from sphbench.sim.model.laws import RestoringLaw

__all__ = ["SECONDS_PER_DAY", "circular_energy", "circular_period", "circular_phi_dot",
           "daily_rate", "isochronism_defect", "small_angle_period"]


def circular_period(law: RestoringLaw, inertia: float, theta: np.ndarray) -> np.ndarray:
    """Period T(theta) = 2 pi sqrt(I sin theta / V'(theta)) (s) of the circular orbit."""
    th = np.asarray(theta, dtype=float)
    return 2.0 * np.pi * np.sqrt(inertia * np.sin(th) / np.asarray(law.dV(th)))


def small_angle_period(law: RestoringLaw, inertia: float) -> float:
    """Limit of T(theta) as theta -> 0: 2 pi sqrt(I / V''(0)) (s)."""
    return float(2.0 * np.pi * np.sqrt(inertia / law.small_angle_stiffness))


def isochronism_defect(period: np.ndarray, reference: float) -> np.ndarray:
    """Circular isochronism defect T / T0 - 1 (dimensionless)."""
    return np.asarray(period) / reference - 1.0


def circular_phi_dot(law: RestoringLaw, inertia: float, theta: float) -> float:
    """Angular speed phi_dot (rad/s) of the circular orbit at theta."""
    return float(np.sqrt(float(law.dV(theta)) / (inertia * np.sin(theta))))


def circular_energy(law: RestoringLaw, inertia: float, theta: float) -> float:
    """Total energy (J) of the circular orbit at theta: I/2 4 sin^2(theta/2) phi_dot^2 + V."""
    w = circular_phi_dot(law, inertia, theta)
    return float(2.0 * inertia * np.sin(theta / 2) ** 2 * w * w + law.potential(theta))
