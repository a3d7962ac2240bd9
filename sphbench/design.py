"""The design calculator: section 3.2 of the paper from the analytical model in ``sim``."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from sphbench.sim.model.flexure import FlexureParams, design_torque_vector, polar_beam_restoring_torque
from sphbench.sim.model.laws import DesignLaw
from sphbench.sim.model.listing import I_AXIS, axis_m, axis_n
from sphbench.sim.model.orbits import circular_period, daily_rate, small_angle_period

RATE_THETAS_DEG = (1.0, 2.0, 5.0, 10.0)
TORQUE_THETAS_DEG = (1.0, 10.0)
PHI_DEG = np.arange(1.0, 361.0)


def normalized_torques(p: FlexureParams, theta: float, beams: str) -> np.ndarray:
    """Normalized restoring torques (N m/rad) about n, m, i for phi = 1..360 degrees.

    Shape (3, 360): -tau . axis / theta (positive when restoring about n).
    """
    out = np.empty((3, PHI_DEG.size))
    for j, phi in enumerate(np.radians(PHI_DEG)):
        tau = design_torque_vector(p, theta, phi, beams)
        out[:, j] = -np.array([tau @ axis_n(phi), tau @ axis_m(phi), tau @ I_AXIS]) / theta
    return out


def stiffness_curve(p: FlexureParams, beams: str, thetas: np.ndarray) -> np.ndarray:
    """Normalized restoring torque about n (N m/rad) against theta (rad), at phi = 0."""
    if beams == "polar":
        return np.array([polar_beam_restoring_torque(p, t) / t for t in thetas])
    return np.array([-(design_torque_vector(p, t, 0.0, beams) @ axis_n(0.0)) / t for t in thetas])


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
    k_polar = polar_beam_restoring_torque(p, h) / h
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
        fig.tight_layout()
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
    for j, ax_name in enumerate(axes):
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.plot(PHI_DEG, eq1[j], label="theta = 1 deg")
        if j:
            ax.plot(PHI_DEG, eq10[j], label="theta = 10 deg")
        ax.legend()
        ax.set(xlabel="phi (deg)", ylabel="N m/rad",
               title=f"Fig. {15 + j}: three equatorial beams, about {ax_name}")
        save(fig, f"fig{15 + j}_three_beams_{ax_name}.png")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(PHI_DEG, all1[0])
    ax.set(xlabel="phi (deg)", ylabel="N m/rad", title="Fig. 18: four beams about n, theta = 1 deg")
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
    return "\n".join(lines)
