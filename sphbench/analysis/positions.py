"""Analysis by position (a position program, ``acquire --positions``): the period and the
rate of each position of the bench, their differences with uncertainties, the largest, and
the model's prediction beside each (a simulated run, or any run whose design is known).

Each position's T* is the weighted mean of its segments' (each fitted from its settle
tick, after the operator's confirmation of the turn, to its end; corrected to one
temperature when the run has a thermal fit). The rate of position P is against the
reference position R (the paper's i-up when the program has it, else its first):
rho = 86400 (T_P - T_R) / T_P s/day, its standard uncertainty from both T*'s, which are
independent (different passages) but for the noise the model shares.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sphbench.ground.quantities import SECONDS_PER_DAY


@dataclass
class PositionPoint:
    """One position: its segments (indices), T* (s) and its standard uncertainty, the
    rate against the reference (s/day) and its uncertainty, passages fitted, the model's
    rate against the reference (s/day, None without a model) and the chronometer class."""

    name: str
    segments: list[int]
    period_s: float
    period_stderr_s: float
    events: int
    rate_s_per_day: float = 0.0
    rate_stderr_s_per_day: float = 0.0
    model_rate_s_per_day: float | None = None
    position_class: str | None = None


@dataclass
class PositionDifference:
    """Rate of ``b`` against ``a`` (s/day) with its uncertainty, and the model's."""

    a: str
    b: str
    difference_s_per_day: float
    stderr_s_per_day: float
    model_s_per_day: float | None


@dataclass
class PositionAnalysis:
    reference: str
    points: list[PositionPoint]
    differences: list[PositionDifference] = field(default_factory=list)

    @property
    def largest(self) -> PositionDifference | None:
        """The pair with the largest rate difference."""
        return max(self.differences, key=lambda d: abs(d.difference_s_per_day), default=None)


def _rate(t: float, t_ref: float, se: float, se_ref: float) -> tuple[float, float]:
    rate = SECONDS_PER_DAY * (t - t_ref) / t
    return float(rate), float(SECONDS_PER_DAY * np.hypot(se, se_ref) * t_ref / t**2)


def by_position(segs, positions: list[str], model_periods: dict[str, float] | None = None
                ) -> PositionAnalysis:
    """The analysis of ``segs`` (isochronism.SegmentResult, with their final
    ``period_stderr_s``) whose positions are ``positions`` (one a segment, the run file's
    /segments/position); ``model_periods`` the model's period (s) of each position."""
    from sphbench.sim.model.positions import PAPER, position_class

    names: list[str] = []
    for p in positions:
        if p not in names:
            names.append(p)
    points = []
    for name in names:
        mine = [s for s, p in zip(segs, positions) if p == name]
        w = np.array([1.0 / s.period_stderr_s**2 for s in mine])
        t = float(np.sum(w * np.array([s.period_s for s in mine])) / w.sum())
        points.append(PositionPoint(name, [s.index for s in mine], t, float(1.0 / np.sqrt(w.sum())),
                                    int(sum(s.events for s in mine)),
                                    position_class=position_class(name)))
    ref = PAPER if PAPER in names else names[0]
    r = next(q for q in points if q.name == ref)
    for q in points:
        if q is r:
            continue
        q.rate_s_per_day, q.rate_stderr_s_per_day = _rate(q.period_s, r.period_s,
                                                          q.period_stderr_s, r.period_stderr_s)
    if model_periods:
        tr = model_periods[ref]
        for q in points:
            q.model_rate_s_per_day = float(SECONDS_PER_DAY * (model_periods[q.name] - tr)
                                           / model_periods[q.name])
    out = PositionAnalysis(ref, points)
    for i, a in enumerate(points):
        for b in points[i + 1:]:
            d, se = _rate(b.period_s, a.period_s, b.period_stderr_s, a.period_stderr_s)
            m = None
            if model_periods:
                m = float(SECONDS_PER_DAY * (model_periods[b.name] - model_periods[a.name])
                          / model_periods[b.name])
            out.differences.append(PositionDifference(a.name, b.name, d, se, m))
    return out


def between_segment_variance(periods: np.ndarray, errors: np.ndarray, positions: list[str]
                             ) -> tuple[float, int]:
    """(tau^2 in s^2, degrees of freedom): the variance between segments that the visits
    of a position more than once show beyond their errors, the one that brings
    chi^2 = sum over positions of sum_s (T_s - T_P)^2 / (sigma_s^2 + tau^2), T_P the
    position's weighted mean, to its degrees of freedom sum (n_P - 1) (Paule and Mandel's
    random effects; 0 where the visits agree within their errors). (NaN, 0) when no
    position is visited twice: the wander between segments is then not measured."""
    from scipy.optimize import brentq

    periods, errors = np.asarray(periods, float), np.asarray(errors, float)
    groups = [np.flatnonzero([p == name for p in positions]) for name in dict.fromkeys(positions)]
    groups = [g for g in groups if g.size > 1]
    dof = int(sum(g.size - 1 for g in groups))
    if not dof:
        return float("nan"), 0

    def excess(t2: float) -> float:
        chi2 = 0.0
        for g in groups:
            w = 1.0 / (errors[g] ** 2 + t2)
            mean = np.sum(w * periods[g]) / w.sum()
            chi2 += float(np.sum(w * (periods[g] - mean) ** 2))
        return chi2 / dof - 1.0

    if not excess(0.0) > 0:
        return 0.0, dof
    hi = float(max(np.ptp(periods[g]) for g in groups)) ** 2 + float(np.max(errors)) ** 2
    return float(brentq(excess, 0.0, hi, xtol=1e-12 * hi, rtol=1e-10)), dof


def model_periods(flat: dict, names: list[str], current_a: float) -> dict[str, float]:
    """The model's period (s) of each position for a simulated run's parameters (its
    ``sim_params``) at the drive ``current_a`` (A): the steady orbit of the design with its
    stiffness scaled as the simulated bench scales it when turned (the orbit's amplitude
    follows the stiffness at the same drive, and the rate with it: not the small-angle
    ratio alone)."""
    from sphbench.sim.model.dynamics import steady_period
    from sphbench.sim.model.flexure import FlexureParams
    from sphbench.sim.model.laws import ScaledLaw
    from sphbench.sim.model.params import model_from_flat, with_dotted
    from sphbench.sim.model.positions import stiffness_factor

    law, body, motor, theta0 = model_from_flat(flat)
    values = {k.split(".", 1)[1]: v for k, v in flat.items() if k.startswith("flexure.")}
    p = with_dotted(FlexureParams(), values, ignore_unknown=True)
    out = {}
    for name in names:
        factor = stiffness_factor(p, name)
        # the damping is the air's and the joints', not the springs': its coefficient
        # c = I omega0 / Q stays, so Q goes with sqrt(factor), as in the simulated bench
        turned = replace(body, quality_factor=body.quality_factor * np.sqrt(factor))
        out[name] = steady_period(ScaledLaw(law, factor), turned, motor, current_a,
                                  theta_guess=theta0)
    return out
