"""Restoring laws: central potentials V(theta) and the flexure design.

Every law gives ``dV(theta)``, the derivative of its potential (N m; the generalized
restoring torque on theta is ``-dV``), ``potential(theta)`` (J) and
``torque_vector(theta, phi)`` (N m), the full torque the sphere feels, which for the ideal
laws is ``-dV n`` and for the flexure design carries the small off-axis parts.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.polynomial import chebyshev

from sphbench.sim.model.flexure import FlexureParams, design_torque_vector, design_torques
from sphbench.sim.model.listing import axis_n, listing_rotation

# How the compiled integrator (sim.model._kernel) evaluates dV: kind codes of compiled_form()
COMPILED_LINEAR = 0  # dV = c[0] theta
COMPILED_SCISSORS = 1  # dV = c[0] / 2 sin(theta)
COMPILED_ODD_SERIES = 2  # dV = theta sum_k c[k] theta^(2k)


@runtime_checkable
class RestoringLaw(Protocol):
    """What the model needs of a restoring law. Angles in rad, torques in N m, energies in J.

    A law is central when its potential depends on the tilt theta alone; ``torque_vector``
    gives the full torque, off-axis parts included, for laws (the flexure design) that are
    central only to first order.
    """

    def dV(self, theta: np.ndarray) -> np.ndarray:
        """dV/dtheta (N m): the generalized restoring torque on theta is -dV."""
        ...

    def potential(self, theta: np.ndarray) -> np.ndarray:
        """V(theta) (J), zero at theta = 0."""
        ...

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        """The torque on the sphere at position (theta, phi), in fixed axes (N m)."""
        ...

    @property
    def small_angle_stiffness(self) -> float:
        """d2V/dtheta2 at theta = 0 (N m/rad)."""
        ...

    def compiled_form(self) -> tuple[int, np.ndarray]:
        """(kind, coefficients) of dV for the compiled integrator: one of the COMPILED_*
        codes of this module and its coefficient array."""
        ...


@dataclass(frozen=True)
class LinearLaw:
    """V = kappa theta^2 / 2; ``kappa`` in N m/rad."""

    kappa: float

    def dV(self, theta: np.ndarray) -> np.ndarray:
        return self.kappa * np.asarray(theta, dtype=float)

    def potential(self, theta: np.ndarray) -> np.ndarray:
        return 0.5 * self.kappa * np.asarray(theta, dtype=float) ** 2

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        return -float(self.dV(theta)) * axis_n(phi)

    @property
    def small_angle_stiffness(self) -> float:
        """d2V/dtheta2 at 0 (N m/rad)."""
        return self.kappa

    def compiled_form(self) -> tuple[int, np.ndarray]:
        return COMPILED_LINEAR, np.array([self.kappa])


@dataclass(frozen=True)
class ScissorsLaw:
    """V = kappa sin^2(theta / 2); ``kappa`` in N m (small-angle stiffness kappa / 2)."""

    kappa: float

    def dV(self, theta: np.ndarray) -> np.ndarray:
        return 0.5 * self.kappa * np.sin(np.asarray(theta, dtype=float))

    def potential(self, theta: np.ndarray) -> np.ndarray:
        return self.kappa * np.sin(0.5 * np.asarray(theta, dtype=float)) ** 2

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        return -float(self.dV(theta)) * axis_n(phi)

    @property
    def small_angle_stiffness(self) -> float:
        return 0.5 * self.kappa

    def compiled_form(self) -> tuple[int, np.ndarray]:
        return COMPILED_SCISSORS, np.array([self.kappa])


@dataclass(frozen=True)
class EquatorialSprings:
    """N >= 3 zero-length linear springs of stiffness ``k`` (N/m) on the equator at radius
    ``radius`` (m), evenly spaced from ``phase`` (rad) (paper section 2.4.4).

    The torque is computed from the geometry (each spring's force at its moved anchor), not
    from the closed form, so that tests can prove it equals -(k N / 2) R^2 sin theta.
    """

    k: float
    n: int = 3
    radius: float = 1.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        if self.n < 3:
            raise ValueError("equatorial springs need N >= 3")

    def _anchors(self) -> np.ndarray:
        a = self.phase + 2.0 * np.pi * np.arange(self.n) / self.n
        return self.radius * np.stack([np.zeros_like(a), np.sin(a), np.cos(a)], axis=1)

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        anchors = self._anchors()
        moved = anchors @ listing_rotation(theta, phi)
        return np.cross(moved, self.k * (anchors - moved)).sum(axis=0)

    def dV(self, theta: np.ndarray) -> np.ndarray:
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        out = np.array([-self.torque_vector(t, 0.0) @ axis_n(0.0) for t in th])
        return out if np.ndim(theta) else float(out[0])

    def potential(self, theta: np.ndarray) -> np.ndarray:
        anchors = self._anchors()
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        out = np.array(
            [0.5 * self.k * np.sum((anchors - anchors @ listing_rotation(t, 0.0)) ** 2) for t in th]
        )
        return out if np.ndim(theta) else float(out[0])

    @property
    def small_angle_stiffness(self) -> float:
        return 0.5 * self.k * self.n * self.radius**2

    def compiled_form(self) -> tuple[int, np.ndarray]:
        # exactly a scissors law: V = (k N R^2 / 2) (1 - cos theta) (tested)
        return COMPILED_SCISSORS, np.array([self.k * self.n * self.radius**2])


@dataclass(frozen=True)
class OddSeriesLaw:
    """dV = theta sum_k a_k theta^(2k) (N m), ``coefficients`` a_k (N m/rad^(2k+1)): the form
    the compiled integrator evaluates for the design (DesignLaw.odd_series), as a law of its
    own, so that a model fitted to simulated runs (sphbench.analysis.model_fit) steps the law the simulator
    stepped, in microseconds rather than the beams' milliseconds."""

    coefficients: tuple[float, ...]

    def dV(self, theta: np.ndarray) -> np.ndarray:
        th = np.asarray(theta, dtype=float)
        return th * np.polynomial.polynomial.polyval(th * th, self.coefficients)

    def potential(self, theta: np.ndarray) -> np.ndarray:
        th = np.asarray(theta, dtype=float)
        c = np.asarray(self.coefficients, dtype=float)
        # V = sum_k a_k theta^(2k+2) / (2k+2)
        return th * th * np.polynomial.polynomial.polyval(th * th, c / (2.0 * np.arange(c.size) + 2.0))

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        return -float(self.dV(theta)) * axis_n(phi)

    @property
    def small_angle_stiffness(self) -> float:
        return float(self.coefficients[0])

    def compiled_form(self) -> tuple[int, np.ndarray]:
        return COMPILED_ODD_SERIES, np.asarray(self.coefficients, dtype=float)


@dataclass(frozen=True)
class DesignLaw:
    """The flexure design of section 3 as a central law.

    ``dV`` is the restoring torque about n at ``phi`` (default 0; the isotropy defect is at
    the ppm level). ``fit_max_theta`` (rad) bounds a Chebyshev fit of dV(theta)/theta in
    theta^2 used by the compiled integrator; ``coefficients`` returns its power series.
    """

    params: FlexureParams = field(default_factory=FlexureParams)
    phi: float = 0.0
    beams: str = "all"

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        return design_torque_vector(self.params, theta, phi, self.beams)

    def dV(self, theta: np.ndarray) -> np.ndarray:
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        out = -(design_torques(self.params, th, self.phi, self.beams) @ axis_n(self.phi))
        return out if np.ndim(theta) else float(out[0])

    def potential(self, theta: np.ndarray) -> np.ndarray:
        from scipy.integrate import quad

        th = np.atleast_1d(np.asarray(theta, dtype=float))
        out = np.array([quad(lambda x: float(self.dV(x)), 0.0, t, epsabs=1e-16)[0] for t in th])
        return out if np.ndim(theta) else float(out[0])

    @property
    def small_angle_stiffness(self) -> float:
        h = 1e-4
        return float(self.dV(h) / h)

    def compiled_form(self) -> tuple[int, np.ndarray]:
        return COMPILED_ODD_SERIES, self.odd_series()

    def odd_series(self, max_theta: float = 0.6, degree: int = 10) -> np.ndarray:
        """Coefficients a_k with dV(theta) = theta * sum_k a_k theta^(2k) on |theta| <= max_theta.

        Fitted at Chebyshev nodes; the fit error is checked by tests (below 1e-12 relative).
        """
        nodes = max_theta * np.cos(np.pi * (np.arange(64) + 0.5) / 64) ** 2 + 1e-6
        x = np.sqrt(nodes)
        y = np.asarray(self.dV(x)) / x
        series = chebyshev.Chebyshev.fit(nodes, y, degree).convert(kind=np.polynomial.Polynomial)
        return np.asarray(series.coef)


@dataclass(frozen=True)
class ScaledLaw:
    """``law`` with its whole restoring torque times ``factor``: the design in another
    position of the bench (sim.model.positions.stiffness_factor), to the orbit stiffness."""

    law: RestoringLaw
    factor: float

    def dV(self, theta: np.ndarray) -> np.ndarray:
        return self.factor * self.law.dV(theta)

    def potential(self, theta: np.ndarray) -> np.ndarray:
        return self.factor * self.law.potential(theta)

    def torque_vector(self, theta: float, phi: float) -> np.ndarray:
        return self.factor * self.law.torque_vector(theta, phi)

    @property
    def small_angle_stiffness(self) -> float:
        return self.factor * self.law.small_angle_stiffness

    def compiled_form(self) -> tuple[int, np.ndarray]:
        kind, coefficients = self.law.compiled_form()
        return kind, self.factor * np.asarray(coefficients)


LAWS = ("design", "linear", "scissors", "springs")


def law_by_name(name: str, params: FlexureParams | None = None) -> RestoringLaw:
    """The law called ``name`` (linear, scissors, springs, design) with the same small-angle
    stiffness as the flexure design built from ``params``."""
    params = params or FlexureParams()
    design = DesignLaw(params)
    k0 = design.small_angle_stiffness
    if name == "design":
        return design
    if name == "linear":
        return LinearLaw(k0)
    if name == "scissors":
        return ScissorsLaw(2.0 * k0)
    if name == "springs":
        return EquatorialSprings(k=2.0 * k0 / 3.0, n=3)
    raise ValueError(f"unknown law {name!r}: use one of {', '.join(LAWS)}")
