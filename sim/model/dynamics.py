"""Driven, damped dynamics of the oscillator (paper section 2.2 with generalized forces).

Lagrangian  L = I/2 (theta_dot^2 + 4 sin^2(theta/2) phi_dot^2) + J_m/2 phi_dot^2 - V(theta),
Rayleigh    R = c |omega|^2 / 2 with c = I omega0 / Q, so the damping forces are
            -c theta_dot on theta and -4 c sin^2(theta/2) phi_dot on phi,
crank       tau = k_t i(t) - tau_c tanh(phi_dot / omega_eps) - b phi_dot on phi.

The integrator returns the times at which the crank angle phi passes ref + 2 pi k / div.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sphbench.sim.model import _kernel
from sphbench.sim.model.laws import RestoringLaw
from sphbench.sim.model.motor import MotorParams

TWO_PI = 2.0 * np.pi
METHODS = {"dopri": _kernel.METHOD_DOPRI, "dop853": _kernel.METHOD_DOP853, "gbs": _kernel.METHOD_GBS}


def method_code(name: str) -> int:
    """The compiled kernel's code for the integrator ``name``; ValueError for an unknown one."""
    if name not in METHODS:
        raise ValueError(f"method {name!r}: use one of {', '.join(METHODS)}")
    return METHODS[name]


@dataclass(frozen=True)
class OscillatorParams:
    """The oscillating body and its losses.

    Attributes:
        inertia: moment of inertia I (kg m^2).
        quality_factor: Q (dimensionless); ``inf`` for no damping.
    """

    inertia: float = 1.23e-3
    quality_factor: float = 100.0


@dataclass
class State:
    """Generalized coordinates: theta (rad), theta_dot (rad/s), phi (rad, unwrapped),
    phi_dot (rad/s), at time t (s)."""

    theta: float
    theta_dot: float
    phi: float
    phi_dot: float
    t: float = 0.0


@dataclass
class Passages:
    """Crossings of the crank angle through ref + 2 pi k / div: times (s) and indices k."""

    times: np.ndarray
    index: np.ndarray


def _law_code(law: RestoringLaw) -> tuple[int, np.ndarray]:
    """The compiled kernel's (law kind, coefficients) for ``law``."""
    kind, coef = law.compiled_form()
    return kind, np.asarray(coef, dtype=np.float64)


@dataclass
class Oscillator:
    """The driven oscillator, integrated in chunks; keeps its state between calls.

    ``method`` is "dop853" (Dormand-Prince 8(5,3), the default: the fastest on driven runs),
    "gbs" (Gragg-Bulirsch-Stoer extrapolation of order 16: the fastest on eccentric free
    orbits) or "dopri" (Dormand-Prince 5(4): the fastest with several crossings a turn, as
    the bench's encoder grid). All locate crossings to their own accuracy.

    ``drive`` is a constant current (A), a schedule of (start time s, current A) pairs,
    or a callable i(t) sampled every ``drive_sample`` seconds (piecewise constant).
    """

    law: RestoringLaw
    body: OscillatorParams = field(default_factory=OscillatorParams)
    motor: MotorParams = field(default_factory=MotorParams)
    rtol: float = 1e-12
    atol: float = 1e-14
    drive_sample: float = 0.01
    method: str = "dop853"

    def __post_init__(self) -> None:
        self._method = method_code(self.method)
        self._kind, self._coef = _law_code(self.law)
        k0 = self.law.small_angle_stiffness
        self.omega0 = float(np.sqrt(k0 / self.body.inertia))
        q = self.body.quality_factor
        c = 0.0 if not np.isfinite(q) else self.body.inertia * self.omega0 / q
        m = self.motor
        self._p = np.array(
            [self.body.inertia, m.crank_inertia, c, m.torque_constant, m.coulomb_friction,
             m.viscous_friction, m.friction_smoothing, 1.0]
        )
        self.damping = c
        self._y = np.zeros(4)
        self._turns = 0
        self._t = 0.0
        self._tc = 0.0
        self._h = 1e-3

    @property
    def stiffness_scale(self) -> float:
        """Factor on the restoring torque (1 nominal), e.g. the thermoelastic change of E."""
        return float(self._p[7])

    @stiffness_scale.setter
    def stiffness_scale(self, value: float) -> None:
        self._p[7] = float(value)

    # state ---------------------------------------------------------------
    def set_state(self, state: State) -> None:
        turns = int(np.floor(state.phi / TWO_PI))
        self._y[:] = (state.theta, state.theta_dot, state.phi - TWO_PI * turns, state.phi_dot)
        self._turns = turns
        self._t, self._tc = float(state.t), 0.0

    @property
    def state(self) -> State:
        y = self._y
        return State(y[0], y[1], y[2] + TWO_PI * self._turns, y[3], self._t + self._tc)

    @property
    def wrapped_phi(self) -> float:
        """phi modulo 2 pi (rad), without the rounding of the unwrapped angle."""
        return float(self._y[2])

    def energy(self, state: State | None = None) -> float:
        """Total mechanical energy including the crank (J)."""
        s = state or self.state
        k = 0.5 * self.body.inertia * (
            s.theta_dot**2 + 4 * np.sin(s.theta / 2) ** 2 * s.phi_dot**2
        )
        v = self.stiffness_scale * self.law.potential(s.theta)
        return float(k + 0.5 * self.motor.crank_inertia * s.phi_dot**2 + v)

    def p_phi(self, state: State | None = None) -> float:
        """Generalized momentum on phi, (4 I sin^2(theta/2) + J_m) phi_dot (J s)."""
        s = state or self.state
        return float(
            (4 * self.body.inertia * np.sin(s.theta / 2) ** 2 + self.motor.crank_inertia)
            * s.phi_dot
        )

    # integration ---------------------------------------------------------
    def _schedule(self, drive, t0: float, t1: float,
                  stiffness) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell starts (s), currents (A) and restoring-torque factors, from t0 on."""
        if callable(drive):
            if stiffness is not None:
                raise ValueError("stiffness goes with a schedule of (time s, current A) pairs")
            ts = np.arange(t0, t1, self.drive_sample)
            cs = np.array([float(drive(t)) for t in ts])
            return ts, cs, np.full(ts.size, self.stiffness_scale)
        if isinstance(drive, int | float):
            if stiffness is not None:
                raise ValueError("stiffness goes with a schedule of (time s, current A) pairs")
            return np.array([t0]), np.array([float(drive)]), np.array([self.stiffness_scale])
        pairs = np.asarray(drive, dtype=float).reshape(-1, 2)
        if not pairs.size:
            raise ValueError("the drive schedule is empty: give (time s, current A) pairs")
        if stiffness is None:
            ss = np.full(pairs.shape[0], self.stiffness_scale)
        else:
            ss = np.asarray(stiffness, dtype=float)
            if ss.shape != (pairs.shape[0],):
                raise ValueError("stiffness needs one factor per cell of the drive schedule")
        order = np.argsort(pairs[:, 0], kind="stable")
        ts, cs, ss = pairs[order, 0], pairs[order, 1], ss[order]
        j = max(int(np.searchsorted(ts, t0, side="right")) - 1, 0)
        ts, cs, ss = ts[j:].copy(), cs[j:].copy(), ss[j:].copy()
        ts[0] = min(ts[0], t0)
        return ts, cs, ss

    def run(
        self,
        t_end: float,
        drive: float | Sequence[tuple[float, float]] | Callable[[float], float] = 0.0,
        ref: float = 0.0,
        div: int = 1,
        stiffness: Sequence[float] | np.ndarray | None = None,
    ) -> Passages:
        """Integrate to ``t_end`` (s) and return the crossings of ref + 2 pi k / div.

        ``drive`` is a current (A), a function of time, or a schedule of (start s, current
        A) cells; ``stiffness`` optionally gives each cell of such a schedule its factor on
        the restoring torque (else ``stiffness_scale`` holds throughout). Afterwards
        ``stiffness_scale`` is the factor of the last cell.
        """
        sched_t, sched_i, sched_s = self._schedule(drive, self._t + self._tc, t_end, stiffness)
        span = max(t_end - (self._t + self._tc), 0.0)
        cap = int(span * div * 2.0 * max(self.omega0, 1.0) / TWO_PI * 1.5) + 64
        theta_scale = max(abs(self._y[0]), 1e-3)
        floor = np.array([theta_scale, self.omega0 * theta_scale, 1.0, self.omega0])
        times, index = [], []
        while True:
            ev_t = np.empty(cap)
            ev_k = np.empty(cap, dtype=np.int64)
            turns, t, tc, h, n = _kernel.integrate(
                self._y, self._turns, self._t, self._tc, float(t_end), self._h, sched_t,
                sched_i, sched_s, self._p, self._kind, self._coef, float(ref % TWO_PI), int(div),
                self.rtol, self.atol, floor, ev_t, ev_k, cap, self._method,
            )
            self._turns, self._t, self._tc, self._h = int(turns), float(t), float(tc), float(h)
            times.append(ev_t[:n].copy())
            index.append(ev_k[:n].copy())
            if self._t + self._tc >= t_end or n < cap:
                break
        return Passages(np.concatenate(times), np.concatenate(index))


def circular_state(law, inertia: float, theta: float, eccentricity: float = 0.0) -> State:
    """Initial state on the circular orbit at ``theta`` (rad), with phi_dot scaled by
    (1 - eccentricity) to start an eccentric (non-circular) orbit."""
    from sphbench.sim.model.orbits import circular_phi_dot

    return State(theta, 0.0, 0.0, circular_phi_dot(law, inertia, theta) * (1.0 - eccentricity))


def steady_theta(law, body: OscillatorParams, motor: MotorParams, current: float) -> float:
    """Tilt (rad) of the circular orbit that the drive ``current`` (A) maintains: the crank's
    net torque k_t i - friction balances the damping torque 4 c sin^2(theta/2) phi_dot.

    Raises ValueError when the drive cannot overcome friction (the crank stalls).
    """
    from sphbench.sim.model.orbits import circular_phi_dot
    from sphbench.sim.model.roots import bracketed_root

    omega0 = np.sqrt(law.small_angle_stiffness / body.inertia)
    c = body.inertia * omega0 / body.quality_factor

    def balance(theta: float) -> float:
        w = circular_phi_dot(law, body.inertia, theta)
        net = (motor.torque_constant * current - motor.coulomb_friction
               * np.tanh(w / motor.friction_smoothing) - motor.viscous_friction * w)
        return net - 4.0 * c * np.sin(theta / 2) ** 2 * w

    lo, hi = 1e-5, 0.6
    if balance(lo) <= 0:
        raise ValueError(f"{current} A cannot overcome the crank's friction")
    if balance(hi) > 0:
        raise ValueError(f"{current} A drives the orbit beyond {np.degrees(hi):.0f} degrees")
    return bracketed_root(balance, lo, hi, xtol=1e-15)


def steady_period(law: RestoringLaw, body: OscillatorParams, motor: MotorParams, current: float,
                  theta_guess: float | None = None, settle_s: float = 120.0,
                  measure_s: float = 180.0) -> float:
    """Period (s) of the orbit that the drive ``current`` (A) maintains: started on the
    circular orbit at the steady tilt (or ``theta_guess``, rad, where no steady orbit
    exists), run ``settle_s`` then fitted over ``measure_s`` seconds of passages."""
    from sphbench.sim.model.orbits import circular_phi_dot

    osc = Oscillator(law, body, motor, rtol=1e-11, atol=1e-14)
    try:
        th = steady_theta(law, body, motor, current)
    except ValueError:
        th = theta_guess if theta_guess is not None else float(np.radians(3.0))
    osc.set_state(State(th, 0.0, 0.0, circular_phi_dot(law, body.inertia, th)))
    osc.run(settle_s, drive=current)
    p = osc.run(settle_s + measure_s, drive=current).times
    i = np.arange(p.size)
    return float(np.polyfit(i, p, 1)[0])
