"""Exact passage times of the free orbit: no drive, no damping, no friction.

The integrator's own convergence test (a run against one with a tighter tolerance) cannot see
an error that both runs share. The free orbit can be solved without stepping, which gives an
independent reference for the passage times of non-circular motion.

With a central law the crank angle is cyclic, so two quantities are constant:
    p_phi = M(theta) phi_dot,                 M = 4 I sin^2(theta/2) + J_m,
    E     = I theta_dot^2 / 2 + U(theta),     U = s V(theta) + p_phi^2 / (2 M),
and theta swings between two turning points theta_lo < theta_hi. On the radial anomaly u,
theta = theta_c - a cos u, time and crank angle follow from two quadratures:
    dt/du   = a sin u / sqrt(2 (E - U(theta)) / I),
    dphi/du = p_phi / M(theta) dt/du.
Written with E - U = (theta - theta_lo) G(theta) (and from theta_hi on the upper half), both
integrands are smooth, even and 2 pi periodic in u, with no singularity at the turning points:
the midpoint rule gives their cosine series to rounding, and
    t(u) = c_0 u + sum_n c_n sin(n u) / n,   phi(u) = d_0 u + sum_n d_n sin(n u) / n.
Every difference U(theta) - U(theta_lo) is formed from exact factorizations (x^n - y^n,
sin^2 x - sin^2 y), so it keeps full relative precision however close theta is to the turning
point. Units are SI: rad, rad/s, s, kg m^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from sphbench.sim.model import _kernel
from sphbench.sim.model.dynamics import Passages, State, _law_code

TWO_PI = 2.0 * math.pi


class FreeOrbitError(ValueError):
    """The state is not a bounded free orbit the quadrature can represent."""


def _dv_over_delta(kind: int, coef: np.ndarray, theta: np.ndarray, base: float, delta: np.ndarray):
    """(V(theta) - V(base)) / (theta - base) without cancellation; delta = theta - base."""
    if kind == _kernel.LAW_LINEAR:  # V = k theta^2 / 2
        return 0.5 * coef[0] * (theta + base)
    if kind == _kernel.LAW_SCISSORS:  # V = k sin^2(theta/2); sin^2 x - sin^2 y = sin(x-y) sin(x+y)
        return coef[0] * _sinc_half(delta) * np.sin(0.5 * (theta + base))
    # V = sum_k a_k x^(k+1) / (2k+2) in x = theta^2, and x^(k+1) - y^(k+1) = (x - y) S_k with
    # S_k = sum_i x^i y^(k-i) = y S_(k-1) + x^k
    x = theta * theta
    xb = base * base
    total = np.zeros_like(theta)
    s_k = np.zeros_like(theta)
    x_k = np.ones_like(theta)
    for k, a in enumerate(coef):
        s_k = s_k * xb + x_k
        x_k = x_k * x
        total = total + a / (2 * k + 2) * s_k
    return total * (theta + base)


def _sinc_half(delta: np.ndarray) -> np.ndarray:
    """sin(delta/2) / delta, finite at delta = 0."""
    half = 0.5 * np.asarray(delta, dtype=float)
    out = np.full_like(half, 0.5)
    big = np.abs(half) > 1e-8
    out[big] = np.sin(half[big]) / (2.0 * half[big])
    return out


@dataclass
class FreeOrbit:
    """The free orbit through ``state`` for a central law, solved by quadrature.

    Attributes:
        law: a restoring law with a compiled form (linear, scissors, springs, design).
        inertia: I (kg m^2).
        state: the initial state; theta (rad), theta_dot (rad/s), phi (rad), phi_dot (rad/s),
            t (s). phi_dot must be positive.
        crank_inertia: J_m on phi (kg m^2).
        stiffness_scale: factor s on the restoring torque.
        max_nodes: most quadrature nodes on a half radial period before giving up.

    A start at a turning point (theta_dot = 0) sits exactly on the anomaly scale; a start
    mid-swing is placed by an arccosine, which costs a few digits of the start's phase when
    it is close to a turning point.
    """

    law: object
    inertia: float
    state: State
    crank_inertia: float = 0.0
    stiffness_scale: float = 1.0
    max_nodes: int = 4096

    def __post_init__(self) -> None:
        self._kind, self._coef = _law_code(self.law)
        s = self.state
        if not s.phi_dot > 0.0:
            raise FreeOrbitError(f"phi_dot = {s.phi_dot} rad/s: the orbit must turn forwards")
        self.p_phi = self._mass(np.array([s.theta]))[0] * s.phi_dot
        kinetic = 0.5 * self.inertia * s.theta_dot**2
        lo, hi = self._turning_points(s.theta, kinetic)
        self.theta_lo, self.theta_hi = lo, hi
        self._a = 0.5 * (hi - lo)
        self._series()
        self._u0 = self._anomaly(s.theta, s.theta_dot)

    # the radial problem ---------------------------------------------------------------
    def _mass(self, theta: np.ndarray) -> np.ndarray:
        return 4.0 * self.inertia * np.sin(0.5 * theta) ** 2 + self.crank_inertia

    def _du_over_delta(self, theta: np.ndarray, base: float, delta: np.ndarray) -> np.ndarray:
        """(U(theta) - U(base)) / (theta - base), U = s V + p^2 / (2 M)."""
        dv = _dv_over_delta(self._kind, self._coef, theta, base, delta)
        # M(theta) - M(base) = 4 I sin((theta - base)/2) sin((theta + base)/2)
        dm = 4.0 * self.inertia * _sinc_half(delta) * np.sin(0.5 * (theta + base))
        mb = self._mass(np.array([base]))[0]
        return self.stiffness_scale * dv - 0.5 * self.p_phi**2 * dm / (self._mass(theta) * mb)

    def _gap(self, theta: float, base: float, kinetic: float) -> float:
        """E - U(theta) with E = kinetic + U(base)."""
        d = np.array([theta - base])
        return kinetic - float(d[0] * self._du_over_delta(np.array([theta]), base, d)[0])

    def _turning_points(self, theta0: float, kinetic: float) -> tuple[float, float]:
        def gap(x: float) -> float:
            return self._gap(x, theta0, kinetic)

        def root(direction: float) -> float:
            """The turning point on one side of theta0: widen a bracket, then Brent."""
            step = 1e-9 * theta0
            inner = theta0
            while True:
                outer = theta0 + direction * step
                if not 0.0 < outer < 0.6:
                    raise FreeOrbitError("the free orbit does not stay within 0 < theta < 0.6 rad")
                if gap(outer) < 0.0:
                    break
                inner = outer
                step *= 2.0
            if inner == theta0 and kinetic == 0.0:
                return theta0  # circular to 1e-9 on this side
            a, b = sorted((inner, outer))
            return float(brentq(gap, a, b, xtol=1e-20, rtol=4 * np.finfo(float).eps))

        if kinetic > 0.0:
            return root(-1.0), root(1.0)
        # theta0 is a turning point itself; the sign of dU/dtheta says which one
        slope = float(self._du_over_delta(np.array([theta0]), theta0, np.array([0.0]))[0])
        if slope > 0.0:
            return root(-1.0), theta0
        if slope < 0.0:
            return theta0, root(1.0)
        return theta0, theta0

    def _integrands(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dt/du (s) and dphi/du at radial anomalies u in (0, pi)."""
        a, lo, hi = self._a, self.theta_lo, self.theta_hi
        if a == 0.0:  # circular: let u run as time itself
            w = self.p_phi / self._mass(np.array([lo]))[0]
            return np.ones_like(u), np.full_like(u, w)
        dt = np.empty_like(u)
        theta = np.empty_like(u)
        # each half measured from its own turning point: E - U = |delta| G there, with G > 0
        lower = u < 0.5 * math.pi
        sl, cl = np.sin(0.5 * u[lower]), np.cos(0.5 * u[lower])
        delta = 2.0 * a * sl**2
        theta[lower] = lo + delta
        g_lo = -self._du_over_delta(theta[lower], lo, delta)
        su, cu = np.sin(0.5 * u[~lower]), np.cos(0.5 * u[~lower])
        delta = -2.0 * a * cu**2
        theta[~lower] = hi + delta
        g_hi = self._du_over_delta(theta[~lower], hi, delta)
        if np.any(g_lo <= 0.0) or np.any(g_hi <= 0.0):
            raise FreeOrbitError("the radial motion is not a simple libration between two turning points")
        # a sin u / sqrt(2 |delta| G / I), with sin u = 2 sin(u/2) cos(u/2)
        dt[lower] = cl * np.sqrt(a * self.inertia / g_lo)
        dt[~lower] = su * np.sqrt(a * self.inertia / g_hi)
        return dt, self.p_phi / self._mass(theta) * dt

    def _series(self) -> None:
        """Cosine series of dt/du and dphi/du from the midpoint rule, doubling the nodes until
        the coefficients have decayed to rounding (about 1e-15 of the mean)."""
        m = 32
        while True:
            u = (np.arange(m) + 0.5) * math.pi / m
            ft, fp = self._integrands(u)
            basis = np.cos(np.multiply.outer(np.arange(m), u)) * (2.0 / m)
            basis[0] *= 0.5
            c, d = basis @ ft, basis @ fp
            tail = max(np.abs(c[3 * m // 4:]).max() / abs(c[0]), np.abs(d[3 * m // 4:]).max() / abs(d[0]))
            if tail < 1e-13:
                break
            if m >= self.max_nodes:
                raise FreeOrbitError(
                    f"the series has not converged with {m} nodes (tail {tail:.1e}): the orbit is "
                    "too eccentric for the quadrature")
            m *= 2
        big = (np.abs(c) > 1e-15 * abs(c[0])) | (np.abs(d) > 1e-15 * abs(d[0]))
        keep = int(np.flatnonzero(big).max()) + 1
        self._c, self._d = c[:keep], d[:keep]

    def _anomaly(self, theta: float, theta_dot: float) -> float:
        if self._a == 0.0:
            return 0.0
        if theta == self.theta_lo:
            return 0.0
        if theta == self.theta_hi:
            return math.pi
        c = min(max((0.5 * (self.theta_lo + self.theta_hi) - theta) / self._a, -1.0), 1.0)
        u = math.acos(c)
        return u if theta_dot >= 0.0 else TWO_PI - u

    # the solution -----------------------------------------------------------------------
    @staticmethod
    def _eval(coef: np.ndarray, u: np.ndarray, slope: bool = False):
        """coef[0] u + sum_n coef[n] sin(n u) / n, and with ``slope`` its derivative too."""
        n = np.arange(1, coef.size)
        arg = np.multiply.outer(u, n)
        value = coef[0] * u + np.sin(arg) @ (coef[1:] / n)
        if not slope:
            return value
        return value, coef[0] + np.cos(arg) @ coef[1:]

    @property
    def radial_period(self) -> float:
        """Time (s) from one inner turning point to the next."""
        return TWO_PI * float(self._c[0])

    @property
    def angle_per_radial_period(self) -> float:
        """Crank angle (rad) swept in one radial period; pi for an unprecessing ellipse."""
        return TWO_PI * float(self._d[0])

    def passages(self, t_end: float, ref: float = 0.0, div: int = 1) -> Passages:
        """Times (s) at which phi passes ref + 2 pi k / div, from the state's time to t_end."""
        s = self.state
        u0 = np.array([self._u0])
        t_u0 = float(self._eval(self._c, u0)[0])
        phi_u0 = float(self._eval(self._d, u0)[0])
        mean_rate = self._d[0] / self._c[0]  # rad/s
        k_first = math.floor((s.phi - ref) / TWO_PI * div) + 1
        k_last = math.floor((s.phi - ref + (t_end - s.t) * mean_rate * 1.01 + 1.0) / TWO_PI * div) + 1
        k = np.arange(k_first, k_last + 1, dtype=np.int64)
        # phi(u) on the anomaly scale: the crank angle to reach, measured from u = 0
        target = (ref - s.phi) + TWO_PI * (k / div) + phi_u0
        turn = TWO_PI * self._d[0]
        m = np.floor(target / turn)
        psi = target - m * turn  # the angle to go within the radial period
        t_in = np.empty_like(psi)  # time from u = 0 within the radial period
        for j in range(0, psi.size, 8192):  # in blocks: the sine table is (block, terms)
            t_in[j:j + 8192] = self._eval(self._c, self._invert_phi(psi[j:j + 8192]))
        t = s.t + (m * self.radial_period + (t_in - t_u0))
        keep = t <= t_end
        return Passages(t[keep], k[keep])

    def _invert_phi(self, psi: np.ndarray) -> np.ndarray:
        """u in [0, 2 pi) with phi(u) = psi, by Newton's method (phi is increasing)."""
        v = psi / self._d[0]
        for _ in range(40):
            phi, rate = self._eval(self._d, v, slope=True)
            step = (phi - psi) / rate
            v = v - step
            if np.max(np.abs(step), initial=0.0) < 1e-12:
                break  # quadratic convergence: this last step took it to rounding
        else:
            raise FreeOrbitError("Newton's method did not converge on the crank angle")
        return v
