"""Positions of the bench: the direction of gravity in the mechanism's frame, and what it does
to the oscillator (the restoring stiffness about n, the frequency, the rate against the
paper's orientation, the isotropy defect).

The frame is the paper's: i the primary axis (the polar beam, the crank's pin), j and k
the equatorial plane. The paper's model loads the polar beam axially with the whole weight
(eq. 3.3.3, a column in compression): gravity along -i, the primary axis up. Named
positions, after the chronometer positions (ISO 3159, COSC): the two "horizontal" ones
have the primary axis vertical (like a watch dial up or down), the four "vertical" ones
have it horizontal, turned by 90 degrees about it (like crown down, left, up, right).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from sphbench.ground.quantities import daily_rate
from sphbench.sim.model.flexure import FlexureParams, design_torques

PAPER = "i-up"
# name -> gravity direction in (i, j, k), and the chronometer class of the position
POSITIONS: dict[str, tuple[tuple[float, float, float], str]] = {
    "i-up": ((-1.0, 0.0, 0.0), "horizontal"),  # the paper's: primary axis up, the pin on top
    "i-down": ((1.0, 0.0, 0.0), "horizontal"),  # primary axis down: the sphere hangs
    "k-down": ((0.0, 0.0, -1.0), "vertical"),  # primary axis horizontal, gravity along -k
    "j-down": ((0.0, -1.0, 0.0), "vertical"),  # the same turned 90 degrees about i
    "k-up": ((0.0, 0.0, 1.0), "vertical"),
    "j-up": ((0.0, 1.0, 0.0), "vertical"),
}
SMALL_THETA = 1e-3  # the tilt of the small-angle stiffness (rad)
PHI_SAMPLES = 72  # directions of n the stiffness is averaged over (a circular orbit's)
ISOTROPY_THETA = np.radians(1.0)


class PositionError(ValueError):
    """A position that is neither a known name nor a usable direction."""


def parse_position(text: str) -> tuple[str, np.ndarray]:
    """(canonical name, unit gravity vector in (i, j, k)) of a position: a name of
    POSITIONS, or three numbers ``gi,gj,gk`` (any length, not zero). PositionError names
    the fix."""
    t = text.strip()
    if t.lower() in POSITIONS:
        name = t.lower()
        return name, np.array(POSITIONS[name][0])
    parts = t.replace(";", ",").split(",")
    if len(parts) == 3:
        try:
            v = np.array([float(x) for x in parts])
        except ValueError:
            v = None
        if v is not None:
            norm = float(np.linalg.norm(v))
            if not np.all(np.isfinite(v)) or not norm > 0:
                raise PositionError(f"position {text!r}: the zero vector (or not finite) is no "
                                    "direction of gravity; give e.g. -1,0,0 or a name: "
                                    + ", ".join(POSITIONS))
            u = v / norm
            for name, (g, _) in POSITIONS.items():
                if np.allclose(u, g, atol=1e-12):
                    return name, u
            return ",".join(f"{x:.6g}" for x in u), u
    raise PositionError(f"position {text!r}: unknown; use one of {', '.join(POSITIONS)} or a "
                        "direction of gravity in the mechanism's frame, gi,gj,gk (e.g. 0,0,-1)")


def position_class(name: str) -> str | None:
    """"horizontal" (primary axis vertical) or "vertical" for a named position, else None."""
    return POSITIONS[name][1] if name in POSITIONS else None


def oriented(p: FlexureParams, direction: np.ndarray) -> FlexureParams:
    """``p`` with gravity along ``direction`` (i, j, k)."""
    d = np.asarray(direction, dtype=float)
    return replace(p, gx=float(d[0]), gy=float(d[1]), gz=float(d[2]))


def normalized_n(p: FlexureParams, theta: float, phis: np.ndarray) -> np.ndarray:
    """-tau . n / theta (N m/rad) of all four beams at tilt ``theta`` for each phi."""
    phis = np.asarray(phis, dtype=float)
    n = np.stack([np.zeros_like(phis), -np.sin(phis), np.cos(phis)], -1)  # axis_n of each
    return -np.sum(design_torques(p, theta, phis, "all") * n, axis=-1) / theta


def orbit_stiffness(p: FlexureParams) -> float:
    """The small-angle stiffness about n (N m/rad) averaged over the direction of n: what a
    circular orbit feels when gravity breaks the isotropy."""
    phis = 2 * np.pi * (np.arange(PHI_SAMPLES) + 0.5) / PHI_SAMPLES
    return float(np.mean(normalized_n(p, SMALL_THETA, phis)))


def isotropy_defect_ppm(p: FlexureParams, theta: float = ISOTROPY_THETA) -> float:
    """(k_max - k_min) / k_min about n over phi every 5 degrees (ppm), at ``theta`` (the
    defect gravity adds goes as cos 2 phi: the grid finds its extremes within 0.1 %)."""
    k = normalized_n(p, theta, np.radians(np.arange(0.0, 360.0, 5.0)))
    return float(1e6 * (k.max() - k.min()) / k.min())


def sway_limit(ei: float, length: float) -> float:
    """The compression (N) at which a beam clamped at its base, its tip held in angle by the
    sphere, loses its lateral stiffness: pi^2 EI / L^2 (beam_column's k11 = 0 at delta = pi)."""
    return float(np.pi**2 * ei / length**2)


def buckled(p: FlexureParams) -> str | None:
    """Why the design cannot hold the sphere with gravity as ``p`` has it (a beam
    compressed past its sway limit), or None."""
    ei = p.E * p.area_moment
    for k in range(3):
        c, limit = p.equatorial_load(k), sway_limit(ei, p.L)
        if c >= limit:
            return (f"equatorial beam {k} is compressed by {c:.1f} N, beyond its buckling load "
                    f"{limit:.1f} N")
    c, limit = p.polar_load, sway_limit(ei, p.Lp)
    if c >= limit:
        return f"the polar beam is compressed by {c:.1f} N, beyond its buckling load {limit:.1f} N"
    return None


@dataclass(frozen=True)
class PositionPrediction:
    """The model in one position: gravity direction, small-angle orbit stiffness (N m/rad),
    frequency (Hz) and period (s), the rate against the paper's orientation (s/day, + =
    slow), the stiffness's relative change against it, the isotropy defect (ppm), the
    chronometer class, and ``buckled`` (why the design cannot hold the sphere so: then the
    numbers describe no real oscillator), else None."""

    name: str
    gravity: tuple[float, float, float]
    stiffness_nm_per_rad: float
    frequency_hz: float
    period_s: float
    rate_s_per_day: float
    stiffness_change: float
    isotropy_defect_ppm: float
    position_class: str | None
    buckled: str | None = None


def predict(p: FlexureParams, names: list[str] | None = None, isotropy: bool = True
            ) -> list[PositionPrediction]:
    """The model in each position (default: every named one). The rate is against the same
    design in the paper's orientation; with g = 0 every position is the same oscillator."""
    names = list(POSITIONS) if names is None else names
    k0 = orbit_stiffness(oriented(p, POSITIONS[PAPER][0]))
    t0 = 2 * np.pi * np.sqrt(p.I / k0)
    out = []
    for spec in names:
        name, g = parse_position(spec)
        q = oriented(p, g)
        k = orbit_stiffness(q)
        period = 2 * np.pi * np.sqrt(p.I / k)
        out.append(PositionPrediction(
            name, tuple(float(x) for x in g), k, 1.0 / period, period,
            float(daily_rate(period, t0)), float(k / k0 - 1.0),
            isotropy_defect_ppm(q) if isotropy else float("nan"), position_class(name),
            buckled(q)))
    return out


def stiffness_factor(p: FlexureParams, position: str) -> float:
    """The factor by which ``position`` scales the orbit stiffness of ``p`` (whose own
    gravity direction the simulated bench's law is built for): what the bench applies when
    it is turned."""
    _, g = parse_position(position)
    return orbit_stiffness(oriented(p, g)) / orbit_stiffness(p)
