"""The design calculator: section 3.2 of the paper from the analytical model in ``sim``."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from sphbench.ground.errors import ConfigError
from sphbench.ground.params import parse_sets, read_param_file
from sphbench.sim.model.flexure import (
    PARAM_NAMES,
    PARAM_UNITS,
    FlexureParams,
    design_torques,
    polar_beam_restoring_torques,
)
from sphbench.sim.model.laws import LAWS, DesignLaw, law_by_name
from sphbench.sim.model.listing import I_AXIS, axis_n
from sphbench.sim.model.orbits import circular_period, daily_rate, isochronism_defect, small_angle_period
from sphbench.sim.model.positions import PAPER, predict

RATE_THETAS_DEG = (1.0, 2.0, 5.0, 10.0)
# a ratio T/T0 - 1 this close to zero is rounding: the law is isochronous there
ROUNDING = 8 * np.finfo(float).eps
TORQUE_THETAS_DEG = (1.0, 10.0)
PHI_DEG = np.arange(1.0, 361.0)


def normalized_torques(p: FlexureParams, theta: float, beams: str) -> np.ndarray:
    """Normalized restoring torques (N m/rad) about n, m, i for phi = 1..360 degrees.

    Shape (3, 360): -tau . axis / theta (positive when restoring about n).
    """
    phi = np.radians(PHI_DEG)
    tau = design_torques(p, theta, phi, beams)
    n = np.stack([np.zeros_like(phi), -np.sin(phi), np.cos(phi)], -1)  # axis_n
    m = np.cross(I_AXIS, n)  # axis_m
    return -np.stack([np.sum(tau * n, -1), np.sum(tau * m, -1), tau @ I_AXIS]) / theta


def stiffness_curve(p: FlexureParams, beams: str, thetas: np.ndarray) -> np.ndarray:
    """Normalized restoring torque about n (N m/rad) against theta (rad), at phi = 0."""
    thetas = np.asarray(thetas, dtype=float)
    if beams == "polar":
        return polar_beam_restoring_torques(p, thetas) / thetas
    return -(design_torques(p, thetas, 0.0, beams) @ axis_n(0.0)) / thetas


def fit_laws(thetas: np.ndarray, k: np.ndarray) -> dict[str, float]:
    """Least-squares fits of k(theta) by a scissors law a sin(theta)/theta and a constant."""
    shape = np.sin(thetas) / thetas
    a = float(shape @ k / (shape @ shape))
    return {
        "scissors_kappa_half_nm_per_rad": a,
        "linear_kappa_nm_per_rad": float(np.mean(k)),
        "scissors_rms_residual": float(np.sqrt(np.mean((k - a * shape) ** 2))),
        "linear_rms_residual": float(np.std(k)),
    }


def compute(p: FlexureParams) -> dict:
    """Every number of the design report; see docs/model.md for the definitions."""
    law = DesignLaw(p)
    k_all = law.small_angle_stiffness
    k_eq = DesignLaw(p, beams="equatorial").small_angle_stiffness
    h = 1e-4
    k_polar = float(polar_beam_restoring_torques(p, h)) / h
    t0 = small_angle_period(law, p.I)
    ratios, isotropy = [], []
    for theta_deg in TORQUE_THETAS_DEG:
        theta = np.radians(theta_deg)
        for beams in ("equatorial", "all"):
            kn, km, ki = normalized_torques(p, theta, beams)
            mean_n = float(np.mean(kn))
            ratios.append(
                {
                    "theta_deg": theta_deg,
                    "beams": beams,
                    "m_percent": float(100 * np.max(np.abs(km)) / mean_n),
                    "i_percent": float(100 * np.max(np.abs(ki)) / mean_n),
                }
            )
            isotropy.append(
                {
                    "theta_deg": theta_deg,
                    "beams": beams,
                    "value": float(1e6 * (kn.max() - kn.min()) / kn.min()),
                }
            )
    thetas = np.radians(np.array(RATE_THETAS_DEG))
    rates = daily_rate(circular_period(law, p.I, thetas), t0)
    curve_t = np.radians(np.linspace(0.5, 10.0, 20))
    curve_k = stiffness_curve(p, "all", curve_t)
    return {
        "parameters": asdict(p),
        "stiffness_nm_per_rad": k_all,
        "equatorial_stiffness_nm_per_rad": k_eq,
        "polar_stiffness_nm_per_rad": float(k_polar),
        "frequency_hz": 1.0 / t0,
        "period_s": t0,
        "circular_rate_s_per_day": [
            {"theta_deg": d, "rate_s_per_day": float(r)} for d, r in zip(RATE_THETAS_DEG, rates)
        ],
        "rate_definition": "rho = 86400 (T - T0) / T, T0 the small-angle period",
        "torque_ratios": ratios,
        "isotropy_defect_ppm": isotropy,
        "stiffness_fit": fit_laws(curve_t, curve_k),
        "positions": [asdict(r) for r in predict(p)],
        "positions_reference": PAPER,
    }


def write_plots(p: FlexureParams, directory: Path) -> list[Path]:
    """PNG figures matching the paper's figures 12 to 23; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig, name: str) -> None:
        path = directory / name
        fig.set_layout_engine("constrained")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    t1, t10 = np.radians(1.0), np.radians(10.0)
    one = normalized_torques(p, t1, "one")
    eq1, eq10 = normalized_torques(p, t1, "equatorial"), normalized_torques(p, t10, "equatorial")
    all1 = normalized_torques(p, t1, "all")
    axes = ("n", "m", "i")
    for j, ax_name in enumerate(axes):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(PHI_DEG, one[j])
        ax.set(xlabel="phi (deg)", ylabel="N m/rad",
               title=f"Fig. {12 + j}: one equatorial beam, about {ax_name}, theta = 1 deg")
        save(fig, f"fig{12 + j}_one_beam_{ax_name}.png")
    def about_its_mean(ax, k: np.ndarray, label: str | None = None) -> None:
        # a stiffness constant to the ppm: its variation in ppm of its mean, not an axis
        # offset like 1e-9+5.4140598e-1 that nobody can read
        mean = float(np.mean(k))
        ax.plot(PHI_DEG, 1e6 * (k - mean) / mean, label=label)
        ax.set(xlabel="phi (deg)", ylabel=f"ppm of the mean, {mean:.6f} N m/rad")

    for j, ax_name in enumerate(axes):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        if j == 0:
            about_its_mean(ax, eq1[0])
        else:
            ax.plot(PHI_DEG, eq1[j], label="theta = 1 deg")
            ax.plot(PHI_DEG, eq10[j], label="theta = 10 deg")
            ax.legend()
            ax.set(xlabel="phi (deg)", ylabel="N m/rad")
        ax.set_title(f"Fig. {15 + j}: three equatorial beams, about {ax_name}")
        save(fig, f"fig{15 + j}_three_beams_{ax_name}.png")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    about_its_mean(ax, all1[0])
    ax.set_title("Fig. 18: four beams about n, theta = 1 deg")
    save(fig, "fig18_four_beams_n.png")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(PHI_DEG, 1e6 * (all1[0] - all1[0].min()) / all1[0].min())
    ax.set(xlabel="phi (deg)", ylabel="ppm", title="Fig. 19: isotropy defect, theta = 1 deg")
    save(fig, "fig19_isotropy_defect.png")
    thetas = np.radians(np.linspace(0.25, 10.0, 40))
    deg = np.degrees(thetas)

    def stiffness_plot(params: FlexureParams, beams: str, number: int, title: str) -> None:
        k = stiffness_curve(params, beams, thetas)
        fit = fit_laws(thetas, k)
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(deg, k, "o", ms=3, label="model")
        ax.plot(deg, fit["scissors_kappa_half_nm_per_rad"] * np.sin(thetas) / thetas,
                label="best-fit scissors")
        ax.plot(deg, np.full_like(deg, fit["linear_kappa_nm_per_rad"]), "--",
                label="best-fit linear")
        ax.legend()
        ax.set(xlabel="theta (deg)", ylabel="stiffness about n (N m/rad)",
               title=f"Fig. {number}: {title}")
        save(fig, f"fig{number}_stiffness_{beams}.png")

    stiffness_plot(p, "equatorial", 20, "three equatorial beams")
    stiffness_plot(p, "polar", 21, "polar beam")
    stiffness_plot(p, "all", 22, "four beams")
    stiffness_plot(p.with_overrides(Ly=0.090, Lz=p.L / 2), "all", 23,
                   "four beams, Ly = 90 mm, Lz = L/2")
    written[-1] = written[-1].rename(directory / "fig23_stiffness_all_Ly90.png")
    return written


def format_report(r: dict) -> str:
    """The design numbers as readable text."""
    lines = [
        "Flexure design (paper section 3), analytical model",
        f"  stiffness about n (all beams, small angle)  {r['stiffness_nm_per_rad']:.6f} N m/rad",
        f"    three equatorial beams                     "
        f"{r['equatorial_stiffness_nm_per_rad']:.6f} N m/rad",
        f"    polar beam under gravity                   "
        f"{r['polar_stiffness_nm_per_rad']:.6f} N m/rad",
        f"  frequency {r['frequency_hz']:.5f} Hz, period {1e3 * r['period_s']:.4f} ms",
        "  circular isochronism, rate rho = 86400 (T - T0)/T (s/day, + = slow):",
    ]
    for row in r["circular_rate_s_per_day"]:
        lines.append(f"    theta {row['theta_deg']:5.1f} deg   {row['rate_s_per_day']:+10.3f} s/day")
    lines.append("  off-axis torques (max |tau_m|, |tau_i| over phi, % of mean tau_n):")
    for row in r["torque_ratios"]:
        lines.append(
            f"    theta {row['theta_deg']:4.1f} deg {row['beams']:>10}:  m {row['m_percent']:.4e} %"
            f"   i {row['i_percent']:.4f} %"
        )
    lines.append("  isotropy defect (k_max - k_min)/k_min about n:")
    for row in r["isotropy_defect_ppm"]:
        lines.append(f"    theta {row['theta_deg']:4.1f} deg {row['beams']:>10}:  {row['value']:.3e} ppm")
    fit = r["stiffness_fit"]
    lines.append(
        f"  stiffness 0.5-10 deg: rms residual scissors fit {fit['scissors_rms_residual']:.3e},"
        f" linear fit {fit['linear_rms_residual']:.3e} N m/rad"
    )
    lines.append(f"  positions (gravity in the frame i, j, k; rate against {r['positions_reference']}, "
                 "the paper's orientation, of a circular orbit's mean stiffness):")
    lines.append("    position  class       gravity           stiffness     rate (s/day)  "
                 "isotropy defect (gravity's)")
    for q in r["positions"]:
        g = ",".join(f"{x + 0.0:.4g}" for x in q["gravity"])  # (+ 0.0: no -0)
        line = (f"    {q['name']:<9} {q['position_class'] or '':<11} {g:<17} "
                f"{q['stiffness_nm_per_rad']:.6f}  {q['rate_s_per_day']:+12.3f}  "
                f"{q['isotropy_defect_ppm']:.3g} ppm")
        if q["buckled"]:
            line += f"  NOT HELD: {q['buckled']}"
        lines.append(line)
    return "\n".join(lines)


def design_params(sets: list[str] | None = None, config: Path | None = None) -> FlexureParams:
    """Table 1 with the overrides of a parameter file and ``--set NAME=VALUE`` (SI units);
    every bad name or value is one ConfigError."""
    values: dict[str, float] = {}
    if config is not None:
        values.update(read_param_file(config, PARAM_NAMES))
    values.update(parse_sets(sets or [], PARAM_NAMES, PARAM_UNITS))
    params = FlexureParams().with_overrides(**values)
    try:
        params.check()
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return params


def parse_thetas(text: str) -> list[float]:
    """Tilt angles in degrees from ``1,2,5``; each between 0 and 90."""
    try:
        degs = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--theta {text}: give degrees separated by commas, e.g. 1,2,5") from None
    if not degs or any(not 0 < d < 90 for d in degs):
        raise ConfigError(f"--theta {text}: each angle must lie between 0 and 90 degrees")
    return degs


def orbit_table(law_name: str, thetas_deg: list[float], params: FlexureParams) -> tuple[float, list[dict]]:
    """(small-angle period s, rows) of the circular orbits of ``law_name`` at each tilt:
    period (s), isochronism defect T/T0 - 1 and rate (s/day). A defect within rounding of
    zero is reported as exactly 0 (the scissors law is isochronous)."""
    if law_name not in LAWS:
        raise ConfigError(f"--law {law_name}: unknown law; use {', '.join(LAWS)}")
    law = law_by_name(law_name, params)
    t0 = small_angle_period(law, params.I)
    period = circular_period(law, params.I, np.radians(thetas_deg))
    rows = []
    for d, p, e, r in zip(thetas_deg, period, isochronism_defect(period, t0), daily_rate(period, t0)):
        exact = abs(e) < ROUNDING
        rows.append({"theta_deg": d, "period_s": float(p), "defect": 0.0 if exact else float(e),
                     "rate_s_per_day": 0.0 if exact else float(r)})
    return t0, rows


def format_orbits(law_name: str, t0: float, rows: list[dict]) -> str:
    """The orbits table as text; zeros print as 0, never -0.000."""
    lines = [f"law {law_name}: small-angle period {t0 * 1e3:.6f} ms; rate = 86400 (T - T0)/T"]
    for r in rows:
        defect = "0" if r["defect"] == 0 else f"{r['defect']:+.3e}"
        rate = "0" if r["rate_s_per_day"] == 0 else f"{r['rate_s_per_day']:+9.3f}"
        lines.append(f"  theta {r['theta_deg']:6.2f} deg  T {r['period_s'] * 1e3:.6f} ms  "
                     f"defect {defect:>10}  rate {rate:>9} s/day")
    return "\n".join(lines)


# tuning the geometry ---------------------------------------------------------------------
TUNABLE = ("L", "Lp", "r", "Ly", "Lz")  # what a designer can move (m)
ISO_THETA_DEG = 5.0


def target_value(p: FlexureParams, name: str, t_ref: float) -> float:
    """The value of a tuning target for design ``p``: ``isochronism`` (the circular orbit's
    rate at 5 degrees against its small-angle period, s/day; 0 for a scissors law),
    ``period`` (small-angle, s), ``rate`` (s/day against Table 1's period t_ref), or
    ``position:NAME`` (the rate in that position against the paper's, s/day)."""
    from sphbench.sim.model.positions import predict

    law = DesignLaw(p)
    t0 = small_angle_period(law, p.I)
    if name == "isochronism":
        return float(daily_rate(circular_period(law, p.I, np.radians([ISO_THETA_DEG]))[0], t0))
    if name == "period":
        return float(t0)
    if name == "rate":
        return float(daily_rate(t0, t_ref))
    if name.startswith("position:"):
        return float(predict(p, [name.split(":", 1)[1]], isotropy=False)[0].rate_s_per_day)
    raise ConfigError(f"--target {name}: unknown; use isochronism, period, rate or "
                      "position:NAME (a position of docs/model.md)")


def parse_targets(texts: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` targets (isochronism=0, period=0.23 or 230ms, position:i-down=0)."""
    from sphbench.ground.units import parse_quantity
    from sphbench.sim.model.positions import PositionError, parse_position

    out = {}
    for text in texts:
        name, sep, value = text.partition("=")
        name = name.strip()
        if not sep:
            raise ConfigError(f"--target {text}: expected NAME=VALUE, e.g. isochronism=0")
        if name.startswith("position:"):
            try:
                name = "position:" + parse_position(name.split(":", 1)[1])[0]
            except PositionError as exc:
                raise ConfigError(f"--target {text}: {exc}") from None
        elif name not in ("isochronism", "period", "rate"):
            raise ConfigError(f"--target {text}: unknown target {name!r}; use isochronism, "
                              "period, rate or position:NAME")
        out[name] = parse_quantity(name, value.strip(), "s" if name == "period" else "")
    if not out:
        raise ConfigError("--tune needs at least one --target, e.g. --target isochronism=0")
    return out


def parse_free(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    bad = [n for n in names if n not in TUNABLE]
    if not names or bad:
        raise ConfigError(f"--free {text}: give some of {', '.join(TUNABLE)} (the geometry)")
    return names


def tune(p: FlexureParams, free: list[str], targets: dict[str, float],
         iterations: int = 30, tol: float = 1e-9) -> dict:
    """The geometry change that brings ``targets`` to their values: Gauss-Newton in
    parameters scaled by their nominal values, the minimum-norm step where the free
    parameters outnumber the targets (the solution nearest Table 1), least squares where
    they are fewer. Returns the new parameters, the targets before and after and the
    sensitivity of each target to each free parameter at the solution (per unit)."""
    t_ref = small_angle_period(DesignLaw(FlexureParams()), FlexureParams().I)
    names = list(targets)
    goal = np.array([targets[n] for n in names])
    x0 = np.array([getattr(p, f) for f in free])

    def values(x):
        q = p.with_overrides(**dict(zip(free, x)))
        return np.array([target_value(q, n, t_ref) for n in names])

    def jacobian(x):
        j = np.empty((len(names), len(free)))
        for k in range(len(free)):
            h = 1e-6 * x0[k]
            up, dn = x.copy(), x.copy()
            up[k] += h
            dn[k] -= h
            j[:, k] = (values(up) - values(dn)) / (2 * h)
        return j

    before = values(x0)
    scale = np.where(np.abs(goal) > 0, np.abs(goal), 1.0)
    x, r = x0.copy(), before - goal
    for _ in range(iterations):
        if np.all(np.abs(r) <= tol * np.maximum(scale, 1.0)):
            break
        j = jacobian(x) * x0  # per relative change of each parameter
        step = -np.linalg.pinv(j) @ r
        lam = 1.0
        while lam > 1e-4:
            trial = x + lam * step * x0
            if np.all(trial > 0):
                rt = values(trial) - goal
                if np.linalg.norm(rt / scale) < np.linalg.norm(r / scale):
                    x, r = trial, rt
                    break
            lam /= 2
        else:
            break
    after = values(x)
    sens = jacobian(x)
    q = p.with_overrides(**dict(zip(free, x)))
    return {"free": free, "targets": targets,
            "before": dict(zip(names, before.tolist())), "after": dict(zip(names, after.tolist())),
            "parameters_before": dict(zip(free, x0.tolist())),
            "parameters_after": dict(zip(free, x.tolist())),
            "converged": bool(np.all(np.abs(after - goal) <= 1e-6 * np.maximum(scale, 1.0))),
            "sensitivity": {n: dict(zip(free, sens[i].tolist())) for i, n in enumerate(names)},
            "period_after_s": float(small_angle_period(DesignLaw(q), q.I)),
            "unit": {n: ("s" if n == "period" else "s/day") for n in names}}


def format_tune(t: dict) -> str:
    lines = ["Tuned geometry (Gauss-Newton, the change nearest Table 1):"]
    for f in t["free"]:
        a, b = t["parameters_before"][f], t["parameters_after"][f]
        lines.append(f"  {f:<3} {a * 1e3:9.4f} mm -> {b * 1e3:9.4f} mm  ({(b - a) * 1e6:+.1f} um)")
    for n in t["targets"]:
        u = t["unit"][n]
        lines.append(f"  {n:<22} {t['before'][n]:+.6g} -> {t['after'][n]:+.6g} {u} "
                     f"(target {t['targets'][n]:g})")
    lines.append(f"  small-angle period after {t['period_after_s'] * 1e3:.4f} ms")
    lines.append("  sensitivities at the solution:")
    for n, row in t["sensitivity"].items():
        u = t["unit"][n]
        lines.append("    " + n + ": " + ", ".join(
            f"{v * 1e-6:+.4g} {u} per um of {f}" for f, v in row.items()))
    sets = " ".join(f"--set flexure.{f}={v * 1e3:.4f}mm" for f, v in t["parameters_after"].items())
    lines.append(f"  simulate it: sphbench acquire --sim ... {sets}")
    if not t["converged"]:
        lines.append("  note: not converged: the targets cannot all be met with these free "
                     "parameters (least squares shown)")
    return "\n".join(lines)
