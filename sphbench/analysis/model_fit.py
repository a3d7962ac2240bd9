"""``sphbench fit RUN.h5``: the model's parameters identified from a sweep, by least squares on
the model's steady periods.

The model of a segment is the steady circular orbit that its measured current maintains
(``steady_theta``, ``circular_period``: the same period as the dynamics' steady orbit to
1e-10 s/day), for the run's restoring law modified by

- ``stiffness_scale`` s: the whole restoring torque times s (a modulus, a beam's radius,
  the DS3231's offset without a PPS: they all look alike here);
- ``isochronism`` b: the law's theta^2 coefficient, dV(theta) = s (dV_0(theta) + k0 db
  theta^3) with b = b_0 + db and b_0 the design's own (``DesignLaw.odd_series``; a scissors
  law's is -1/6): what makes the rate depend on the orbit's size;
- ``coulomb_friction`` (N m) of the crank, which sets how large an orbit a current keeps
  (with the motor's torque constant the data cannot tell it apart from, which stays as the
  run's); on a sweep of a few levels it correlates with the other two beyond 0.9999, so it
  is fitted only when asked (``--free``).

A drift of the rate over the sweep (its two nominal segments tell it) is fitted beside.
When the points scatter beyond their errors (chi2/dof > 1) the uncertainties are scaled
by sqrt(chi2/dof), the Birge ratio.

The damping coefficient stays the run's (the air's and the joints', not the springs'). A
parameter whose relative uncertainty exceeds UNCONSTRAINED, or that correlates with another
beyond CORRELATED, is reported as not constrained by the data, not given a number.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sphbench.ground.errors import AnalysisError, ConfigError
from sphbench.ground.quantities import SECONDS_PER_DAY, daily_rate

UNCONSTRAINED = 1.0  # relative standard uncertainty beyond which a parameter is not fitted
CORRELATED = 0.999
PARAMETERS = ("stiffness_scale", "isochronism", "coulomb_friction")
# friction and the stiffness both set the orbit's size a current keeps: on a sweep of a few
# drive levels the three correlate beyond 0.9999, so friction is fitted only when asked
DEFAULT_FREE = ("stiffness_scale", "isochronism")


@dataclass(frozen=True)
class FitLaw:
    """The law of the fit: ``s`` (dV_0(theta) + k0 db theta^3)."""

    base: object
    s: float
    db: float
    k0: float

    def dV(self, theta):
        th = np.asarray(theta, dtype=float)
        return self.s * (np.asarray(self.base.dV(th)) + self.k0 * self.db * th**3)

    @property
    def small_angle_stiffness(self) -> float:
        return self.s * self.k0


@dataclass
class FitResult:
    names: list[str]
    values: dict[str, float | None]
    stderr: dict[str, float | None]
    correlation: list[list[float]]
    chi2_dof: float
    dof: int
    points: list[dict]
    b0: float
    notes: list[str]
    truth: dict[str, float] | None = None

    def as_dict(self) -> dict:
        return {"parameters": {n: {"value": self.values[n], "stderr": self.stderr[n]}
                               for n in self.names},
                "correlation": self.correlation, "chi2_dof": self.chi2_dof, "dof": self.dof,
                "isochronism_design_b0": self.b0, "points": self.points, "notes": self.notes,
                "truth": self.truth}


def _model(law, body, motor):
    from sphbench.sim.model.dynamics import steady_theta
    from sphbench.sim.model.laws import COMPILED_ODD_SERIES, OddSeriesLaw
    from sphbench.sim.model.orbits import circular_period

    kind, coefficients = law.compiled_form()
    if kind == COMPILED_ODD_SERIES:
        # the series the simulator integrates (the design's beams cost milliseconds a call,
        # and the fit calls dV thousands of times)
        law = OddSeriesLaw(tuple(float(c) for c in coefficients))

    def period(x: dict, current: float) -> float:
        k0 = law.small_angle_stiffness
        f = FitLaw(law, x["stiffness_scale"], x["isochronism"], k0)
        # the damping coefficient c = I omega0 / Q stays: Q goes with sqrt(s)
        b = replace(body, quality_factor=body.quality_factor * math.sqrt(x["stiffness_scale"]))
        m = replace(motor, coulomb_friction=x["coulomb_friction"])
        th = steady_theta(f, b, m, current)
        return float(circular_period(f, body.inertia, np.array([th]))[0])

    return period


def fit_run(path: Path, free: list[str] | None = None) -> FitResult:
    """The fit of the sweep in ``path`` (its segments' T* and measured currents)."""
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.sim.model.laws import DesignLaw
    from sphbench.sim.model.params import model_from_flat

    a = analyze_run(Path(path), with_stability=False, predict=False)
    if a.iso is None or len(a.iso.segments) < 3:
        raise AnalysisError(f"{path}: not a sweep of 3 segments or more; fit needs the periods "
                            "of several drive levels")
    flat = {}
    if a.run.attrs.get("sim_params"):
        try:
            flat = json.loads(a.run.attrs["sim_params"])
        except ValueError:
            flat = {}
    law, body, motor, _ = model_from_flat(flat)
    series = DesignLaw(law.params).odd_series() if hasattr(law, "params") else None
    b0 = float(series[1] / series[0]) if series is not None else float("nan")
    period = _model(law, body, motor)
    segs = a.iso.segments
    cur = np.array([s.current_a for s in segs])
    t = np.array([s.period_s for s in segs])
    se = np.array([s.period_stderr_s for s in segs])
    names = [n for n in (free or list(DEFAULT_FREE)) if n in PARAMETERS]
    if not names:
        raise ConfigError(f"--free: give some of {', '.join(PARAMETERS)}")
    # when the segments were measured (days from the first): a drift of the rate over the
    # sweep (the springs' ageing, the lab) is fitted beside, as the two nominal ends allow
    f_hz = a.run.frequency_hz
    when = np.array([np.mean([q.t_origin_tick / f_hz + q.t.mean() for q in s.pieces])
                     for s in segs]) / SECONDS_PER_DAY
    when -= when[0]
    nuisance = ["drift"] if len(segs) >= 4 else []
    fitted = names + nuisance
    x0 = {"stiffness_scale": 1.0, "isochronism": 0.0, "coulomb_friction": motor.coulomb_friction,
          "drift": 0.0}
    scale = {"stiffness_scale": 1e-6, "isochronism": 1e-3, "coulomb_friction": 1e-6,
             "drift": 1e-6}

    def unpack(v):
        x = dict(x0)
        x.update(zip(fitted, v))
        return x

    def residuals(v):
        x = unpack(v)
        try:
            model = np.array([period(x, c) for c in cur]) * (1.0 + x["drift"] * when)
        except ValueError:  # a drive that cannot keep an orbit at these parameters
            return np.full(t.size, 1e6)
        return (model - t) / se

    from scipy.optimize import least_squares

    lo = {"stiffness_scale": 0.5, "isochronism": -1.0, "coulomb_friction": 0.0, "drift": -1.0}
    hi = {"stiffness_scale": 2.0, "isochronism": 1.0, "coulomb_friction": 1e-3, "drift": 1.0}
    sol = least_squares(residuals, [x0[n] for n in fitted], x_scale=[scale[n] for n in fitted],
                        bounds=([lo[n] for n in fitted], [hi[n] for n in fitted]),
                        method="trf", xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=400)
    x, r, j = unpack(sol.x), sol.fun, sol.jac
    dof = r.size - len(fitted)
    chi2 = float(r @ r)
    cov = np.linalg.pinv(j.T @ j)
    chi2_dof = chi2 / dof if dof > 0 else float("nan")
    birge = math.sqrt(chi2_dof) if dof > 0 and chi2_dof > 1 else 1.0
    sd = np.sqrt(np.diag(cov)) * birge
    corr = cov / np.outer(sd, sd) * birge**2
    notes = []
    values, errs = {}, {}
    for k, n in enumerate(names):
        scale_ref = abs(x[n]) if n != "isochronism" else max(abs(b0), 1e-12)
        bad = sd[k] / max(scale_ref, 1e-300) > UNCONSTRAINED or any(
            abs(corr[k, m]) > CORRELATED for m in range(len(fitted)) if m != k)
        if bad:
            values[n], errs[n] = None, None
            notes.append(f"{n}: not constrained by these data (uncertainty {sd[k]:.3g} or a "
                         "correlation beyond 0.999); fix it and fit the others (--free)")
        else:
            values[n] = x[n] if n != "isochronism" else b0 + x[n]
            errs[n] = float(sd[k])
    if birge > 1:
        notes.append(f"chi2/dof {chi2_dof:.3g}: the points scatter beyond their errors (the "
                     "lab's temperature, the drive's noise between segments); the "
                     f"uncertainties are scaled by sqrt(chi2/dof) = {birge:.3g}")
    model_t = [period(x, c) * (1.0 + x["drift"] * w) for c, w in zip(cur, when)]
    if nuisance:
        notes.append(f"a drift of the rate over the sweep was fitted beside: "
                     f"{-SECONDS_PER_DAY * x['drift']:+.4f} s/day per day")
    t_nom = t[0]
    e0 = [float(sg.energy_percent_e0) for sg in segs]
    points = [{"current_a": float(c), "energy_percent_e0": e, "period_s": float(ti),
               "period_stderr_s": float(s),
               "model_period_s": float(m),
               "rate_s_per_day": float(daily_rate(ti, t_nom)),
               "model_rate_s_per_day": float(daily_rate(m, t_nom)),
               "residual_sigma": float((ti - m) / s)}
              for c, e, ti, s, m in zip(cur, e0, t, se, model_t)]
    if a.timebase is not None and not a.timebase.referenced:
        notes.append("no PPS: the periods are the DS3231's, so the stiffness scale carries its "
                     "frequency offset (s = (1 + y)^2 for an offset y) beside the springs'")
    truth = None
    if flat:
        truth = {"stiffness_scale": 1.0, "isochronism": b0,
                 "coulomb_friction": float(motor.coulomb_friction)}
    return FitResult(names, values, errs, corr[:len(names), :len(names)].tolist(), chi2_dof, dof,
                     points, b0, notes, truth)


def format_fit(f: FitResult) -> str:
    lines = [f"model fit to {len(f.points)} segments (steady circular orbits), chi2/dof "
             f"{f.chi2_dof:.3g} ({f.dof} dof)"]
    for n in f.names:
        v, s = f.values[n], f.stderr[n]
        truth = f" (simulator's {f.truth[n]:.6g})" if f.truth else ""
        lines.append(f"  {n:<18} " + ("not constrained" if v is None else f"{v:.6g} +- {s:.2g}")
                     + truth)
    lines.append(f"  (the design's own isochronism coefficient b0 = {f.b0:.6g}; a scissors law's "
                 "is -1/6)")
    lines.append("  current (mA)  100 dE/E0 (%)  rate (s/day)   model (s/day)  residual (sigma)")
    for p in f.points:
        lines.append(f"  {p['current_a'] * 1e3:9.2f}  {p['energy_percent_e0']:+12.2f}  "
                     f"{p['rate_s_per_day']:+12.4f}  "
                     f"{p['model_rate_s_per_day']:+12.4f}  {p['residual_sigma']:+8.2f}")
    for n in f.notes:
        lines.append(f"  note: {n}")
    return "\n".join(lines)


def write_parameters(f: FitResult, path: Path, base_e: float) -> None:
    """A parameter file ``sphbench design --config`` reads: the stiffness scale as Young's
    modulus, the rest as comments (and the --set the simulator takes)."""
    lines = ["# sphbench fit: the model's parameters identified from a sweep"]
    s = f.values.get("stiffness_scale")
    if s is not None:
        lines.append(f"E = {base_e * s:.6e}  # Pa: the stiffness scale {s:.8g} as the modulus")
    b = f.values.get("isochronism")
    if b is not None:
        lines.append(f"# isochronism coefficient b = {b:.6g} (design's b0 = {f.b0:.6g})")
    mu = f.values.get("coulomb_friction")
    if mu is not None:
        lines.append(f"# coulomb friction {mu:.6g} N m: --set motor.coulomb_friction={mu:.6g}")
    try:
        Path(path).write_text("\n".join(lines) + "\n")
    except OSError as exc:
        raise ConfigError(f"--save {path}: cannot write ({exc.strerror})") from None
