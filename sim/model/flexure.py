"""Analytical model of the flexure design (paper section 3.3).

Three equatorial Euler-Bernoulli cantilever beams with Saint-Venant torsion, 120 degrees
apart about ``i``, and a polar beam under the sphere's weight. Each beam gives the torque
vector (N m) it applies to the sphere for an admissible (Listing) position (theta, phi).
The equations are the paper's as printed; docs/model.md records each convention and the
checks (energy finite differences) that confirm them.

Gravity may point anywhere in the mechanism's frame (``gx, gy, gz``; the paper's is along
-i, the primary axis up, the polar beam a column compressed by the whole weight). Its
component along i loads the polar beam axially (compression or tension), the rest loads
the three equatorial beams axially (they hold the sphere in their plane); each axial load
changes its beam's bending stiffness (the beam-column functions, ``beam_column``) and acts
at the beam's displaced tip (the parasitic shift under gravity: the paper's m g d sin theta
for the polar beam). docs/model.md, "Gravity in any direction", derives it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from sphbench.sim.model.listing import I_AXIS, listing_rotation, listing_rotations, rotation

J_AXIS = np.array([0.0, 1.0, 0.0])
K_AXIS = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class FlexureParams:
    """Parameters of the flexure design (Table 1 of the paper, plus mass and gravity).

    Attributes:
        I: moment of inertia of the moving body (kg m^2).
        L: length of each equatorial beam (m).
        Lp: length of the polar beam (m).
        r: radius of every beam's circular cross-section (m).
        Ly: y coordinate of an equatorial beam's tip on the sphere's arm (m).
        Lz: z coordinate of the equatorial beam's tip (m); the beam runs from z = Lz - L.
        E: Young's modulus (Pa).
        nu: Poisson ratio (dimensionless).
        mass: moving mass carried by the beams (kg).
        g: gravitational acceleration (m/s^2).
        gx, gy, gz: direction of gravity in the mechanism's frame (i, j, k), any length
            (normalised here): (-1, 0, 0), the paper's, has the primary axis up.
    """

    I: float = 1.23e-3
    L: float = 0.112
    Lp: float = 0.070
    r: float = 0.5e-3
    Ly: float = 0.045
    Lz: float = 0.041
    E: float = 210e9
    nu: float = 0.3
    mass: float = 1.79
    g: float = 9.81
    gx: float = -1.0
    gy: float = 0.0
    gz: float = 0.0

    @property
    def area_moment(self) -> float:
        """Second moment of area of a beam section, pi r^4 / 4 (m^4)."""
        return np.pi * self.r**4 / 4.0

    @property
    def polar_moment(self) -> float:
        """Torsion constant of a circular section, pi r^4 / 2 (m^4)."""
        return np.pi * self.r**4 / 2.0

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) (Pa)."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def polar_offset(self) -> float:
        """Distance d = Lp / 8 from the sphere centre to the polar beam's tip (m)."""
        return self.Lp / 8.0

    @property
    def gravity_direction(self) -> np.ndarray:
        """Unit vector of gravity in the mechanism's frame (i, j, k)."""
        v = np.array([self.gx, self.gy, self.gz], dtype=float)
        norm = float(np.linalg.norm(v))
        if not norm > 0:
            raise ValueError("gravity direction (gx, gy, gz) is the zero vector; give a "
                             "direction (the paper's is -1,0,0) or g = 0")
        return v / norm

    @property
    def polar_load(self) -> float:
        """Axial compression of the polar beam by the weight (N; negative: tension), the
        weight's component along -i."""
        if self.g == 0:
            return 0.0
        return float(-self.mass * self.g * (self.gravity_direction @ I_AXIS))

    @property
    def delta(self) -> float:
        """Dimensionless axial load of the polar beam, sqrt(m g Lp^2 / (E I_area)) in the
        paper's orientation (its compression P for P Lp^2 / EI in general; 0 in tension)."""
        return float(np.sqrt(max(self.polar_load, 0.0) * self.Lp**2 / (self.E * self.area_moment)))

    def equatorial_load(self, k: int) -> float:
        """Axial compression (N) of equatorial beam ``k`` by the weight's component in the
        equatorial plane: the three beams hold it together with no torque about i,
        C_k = -(2/3) m g_perp . e_k for e_k the beam's direction towards the sphere."""
        if self.g == 0:
            return 0.0
        g = self.mass * self.g * self.gravity_direction
        g_perp = g - (g @ I_AXIS) * I_AXIS
        e_k = K_AXIS @ _frame(k)
        return float(-2.0 / 3.0 * (g_perp @ e_k))

    def with_overrides(self, **values: float) -> FlexureParams:
        """A copy with some parameters replaced (SI units); unknown names raise KeyError."""
        known = {f.name for f in fields(self)}
        for name in values:
            if name not in known:
                raise KeyError(name)
        return replace(self, **{k: float(v) for k, v in values.items()})

    def check(self) -> None:
        """Raise ValueError naming the first parameter no beam can have: lengths, radius,
        modulus, inertia and mass must be positive, the Poisson ratio below 0.5."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name not in ("g", "gx", "gy", "gz") and not value > 0:
                raise ValueError(f"parameter {f.name} must be positive (SI units), got {value}")
        if self.nu >= 0.5:
            raise ValueError("parameter nu (Poisson ratio) must be below 0.5")
        if not all(np.isfinite([self.g, self.gx, self.gy, self.gz])):
            raise ValueError("parameters g, gx, gy, gz must be finite")
        if self.g != 0:
            _ = self.gravity_direction  # raises for the zero vector, which is no direction


# beam k's frame: beam 0's turned by 120 k degrees about i
_FRAMES = tuple(rotation(2.0 * np.pi * k / 3.0, I_AXIS) for k in range(3))
PARAM_NAMES = tuple(f.name for f in fields(FlexureParams))
PARAM_UNITS = {"I": "kg m^2", "L": "m", "Lp": "m", "r": "m", "Ly": "m", "Lz": "m", "E": "Pa",
               "nu": "", "mass": "kg", "g": "m/s^2", "gx": "", "gy": "", "gz": ""}  # SI units


@dataclass(frozen=True)
class BeamTip:
    """Kinematics of an equatorial beam's tip in the beam's own frame (beam along +z)."""

    tip: np.ndarray  # B' (m)
    fx: float  # tip deflection along i (m)
    fy: float  # tip deflection along j (m)
    alpha_x: float  # bending slope in the y-z plane, atan(k'.j / k'.k) (rad)
    alpha_y: float  # bending slope in the x-z plane, atan(k'.i / k'.k) (rad)
    beta: float  # Saint-Venant torsion angle beta' (rad)
    k_prime: np.ndarray


def _beam_tip(p: FlexureParams, m: np.ndarray) -> BeamTip:
    b = np.array([0.0, p.Ly, p.Lz])
    tip = b @ m
    jp, kp = J_AXIS @ m, K_AXIS @ m
    f = tip - b
    ax = float(np.arctan(kp[1] / kp[2]))
    ay = float(np.arctan(kp[0] / kp[2]))
    ref = np.array([0.0, np.cos(ax), -np.sin(ax)])
    beta = float(np.arcsin(np.clip(np.dot(np.cross(ref, jp), kp), -1.0, 1.0)))
    return BeamTip(tip, float(f[0]), float(f[1]), ax, ay, beta, kp)


def _frame(k: int) -> np.ndarray:
    """Row-vector rotation taking beam 0's frame to beam k's (120 degrees about i)."""
    return _FRAMES[k]


def _series(rho: float, terms: int = 24) -> tuple[float, float, float, float]:
    """D, N11, N12, N22 of beam_column divided by rho^2, as power series in rho (the closed
    forms cancel to nothing near rho = 0: D goes as rho^2 / 12)."""
    from math import factorial

    d = n11 = n12 = n22 = 0.0
    for n in range(terms):
        x = rho**n
        d += (-1) ** (n + 3) * (2.0 / factorial(2 * n + 4) - 1.0 / factorial(2 * n + 3)) * x
        n11 += (-1) ** n * x / factorial(2 * n + 1)
        n12 -= (-1) ** n * x / factorial(2 * n + 2)
        n22 += (-1) ** (n + 1) * x * (1.0 / factorial(2 * n + 3) - 1.0 / factorial(2 * n + 2))
    return d, n11, n12, n22


def beam_column(rho: float) -> tuple[float, float, float]:
    """The beam-column stiffness functions (k11, k12, k22) of a beam clamped at its base
    under an axial compression P, rho = P L^2 / (E I) (negative in tension), in the form
    the paper prints for the polar beam (eq. 3.3.3, delta = sqrt(rho)):

        k = delta / (2 (1 - cos delta) - delta sin delta)
            [[delta^2 sin delta, delta (cos delta - 1)], [., sin delta - delta cos delta]]

    so that (F L^2 / EI, M L / EI) = k (f / L, alpha). In tension delta is imaginary and the
    same expressions are real (cosh and sinh). For |rho| < 1 the numerators and the
    denominator are summed as power series in rho (their closed forms cancel there); at
    rho = 0 they give 12, -6, 4, the unloaded beam's."""
    if abs(rho) < 1.0:
        d, n11, n12, n22 = _series(rho)
        return n11 / d, n12 / d, n22 / d
    dl = np.sqrt(complex(rho))
    scale = dl / (2.0 * (1.0 - np.cos(dl)) - dl * np.sin(dl))
    k11 = scale * dl * dl * np.sin(dl)
    k12 = scale * dl * (np.cos(dl) - 1.0)
    k22 = scale * (np.sin(dl) - dl * np.cos(dl))
    return float(k11.real), float(k12.real), float(k22.real)


def tip_loads(p: FlexureParams, t: BeamTip, compression: float = 0.0
              ) -> tuple[np.ndarray, np.ndarray]:
    """Euler-Bernoulli force F (N) and moment M (N m) that hold an equatorial beam's tip at
    ``t``, as printed (paper eq. 3.3.2.1-3) for an unloaded beam:

        F = 12 EI/L^3 (fx, fy, 0) - 6 EI/L^2 (alpha_y, alpha_x, 0)
        M = -6 EI/L^2 (-fy, fx, 0) + 4 EI/L (-alpha_x, alpha_y, 0)

    They are the gradient of the beam's strain energy (bending_energy): F = dU/df,
    M_x = -dU/d(alpha_x) (alpha_x is dy/dz, the negative of the rotation about x) and
    M_y = dU/d(alpha_y); the stiffness is symmetric, as an elastic beam's must be. Under an
    axial ``compression`` (N) the 12, 6 and 4 become beam_column's k11, -k12 and k22."""
    ei, length = p.E * p.area_moment, p.L
    k11, k12, k22 = (12.0, -6.0, 4.0) if compression == 0 else beam_column(
        compression * length**2 / ei)
    force = k11 * ei / length**3 * np.array([t.fx, t.fy, 0.0]) + k12 * ei / length**2 * np.array(
        [t.alpha_y, t.alpha_x, 0.0]
    )
    moment = k12 * ei / length**2 * np.array([-t.fy, t.fx, 0.0]) + k22 * ei / length * np.array(
        [-t.alpha_x, t.alpha_y, 0.0]
    )
    return force, moment


def bending_energy(p: FlexureParams, fx: float, fy: float, alpha_x: float, alpha_y: float
                   ) -> float:
    """Bending strain energy (J) of a cantilever whose tip is deflected by (fx, fy) (m) with
    slopes (alpha_y, alpha_x) (rad) in the x-z and y-z planes:
    EI/L^3 (6 f^2 - 6 L f alpha + 2 L^2 alpha^2) per plane."""
    ei, length = p.E * p.area_moment, p.L

    def bend(f: float, a: float) -> float:
        return ei / length**3 * (6 * f * f - 6 * length * f * a + 2 * length**2 * a * a)

    return bend(fx, alpha_y) + bend(fy, alpha_x)


def equatorial_beam_torque(p: FlexureParams, theta: float, phi: float, k: int = 0) -> np.ndarray:
    """Torque vector (N m) of equatorial beam ``k`` (0, 1, 2) on the sphere at (theta, phi).

    tau = -B' x F - M - T k' with the Euler-Bernoulli tip force F and moment M (tip_loads)
    and the Saint-Venant torque T = G J beta' / L (paper eq. 3.3.2.1 and following). Under
    gravity the beam's axial compression C (FlexureParams.equatorial_load) stiffens or
    softens its bending (tip_loads) and pushes the sphere along the beam's axis at the
    displaced tip: + B' x C k.
    """
    q = _frame(k)
    m_local = q @ listing_rotation(theta, phi) @ q.T
    t = _beam_tip(p, m_local)
    compression = p.equatorial_load(k)
    force, moment = tip_loads(p, t, compression)
    twist = p.shear_modulus * p.polar_moment / p.L * t.beta
    tau_local = -np.cross(t.tip, force) - moment - twist * t.k_prime
    if compression:
        tau_local = tau_local + np.cross(t.tip, compression * K_AXIS)
    return tau_local @ q


def equatorial_beam_energy(p: FlexureParams, theta: float, phi: float, k: int = 0) -> float:
    """Strain energy (J) of equatorial beam ``k``: bending in both planes plus torsion.

    Used to check the torque formula: -dU/dtheta must equal tau . n at small angles.
    """
    q = _frame(k)
    t = _beam_tip(p, q @ listing_rotation(theta, phi) @ q.T)
    torsion = 0.5 * p.shear_modulus * p.polar_moment / p.L * t.beta**2
    return bending_energy(p, t.fx, t.fy, t.alpha_x, t.alpha_y) + torsion


def equatorial_stiffness(p: FlexureParams) -> float:
    """Small-angle stiffness about n of the three equatorial beams (N m/rad), closed form:
    3 / (2 L^3) (4 EI L^2 - 12 EI L Lz + 12 EI (Ly^2 + Lz^2) + G J L^2)."""
    ei, gj, length = p.E * p.area_moment, p.shear_modulus * p.polar_moment, p.L
    return 1.5 / length**3 * (4 * ei * length**2 - 12 * ei * length * p.Lz
                              + 12 * ei * (p.Ly**2 + p.Lz**2) + gj * length**2)


def equatorial_i_torque(p: FlexureParams, theta: float) -> float:
    """The three equatorial beams' summed torque about i (N m) to second order in theta,
    closed form (docs/model.md): 9 EI Ly (L - 2 Lz) theta^2 / (2 L^3), the same at every
    phi (the terms in 2 phi cancel between beams 120 degrees apart; torsion adds nothing)."""
    ei = p.E * p.area_moment
    return 4.5 * ei * p.Ly * (p.L - 2.0 * p.Lz) * theta**2 / p.L**3


def polar_beam_shear_moment(p: FlexureParams, theta: float) -> tuple[float, float]:
    """Shear force F_p (N) and moment M_p (N m) at the polar beam's mobile end (eq. 3.3.3),
    under its axial load P (FlexureParams.polar_load: the paper's m g in compression)."""
    ei, lp, d = p.E * p.area_moment, p.Lp, p.polar_offset
    k11, k12, k22 = beam_column(p.polar_load * lp**2 / ei)
    u = d * np.sin(theta) / lp
    f_norm = k11 * u + k12 * theta
    m_norm = k12 * u + k22 * theta
    return f_norm * ei / lp**2, m_norm * ei / lp


def polar_beam_restoring_torque(p: FlexureParams, theta: float) -> float:
    """Restoring torque magnitude (N m) of the polar beam about O, tau_p = M_p + F_p d cos theta
    + P d sin theta with P its axial compression (m g in the paper's orientation, where this
    is the printed formula; negative when the sphere hangs from it); it acts about -n (the
    polar beam is isotropic)."""
    fp, mp = polar_beam_shear_moment(p, theta)
    d = p.polar_offset
    return float(mp + fp * d * np.cos(theta) + p.polar_load * d * np.sin(theta))


def design_torque_vector(
    p: FlexureParams, theta: float, phi: float, beams: str = "all"
) -> np.ndarray:
    """Total torque vector (N m): ``beams`` is "one", "equatorial" or "all" (with polar)."""
    return design_torques(p, np.array([theta]), np.array([phi]), beams)[0]


def equatorial_beam_torques(p: FlexureParams, theta: np.ndarray, phi: np.ndarray, k: int = 0
                            ) -> np.ndarray:
    """:func:`equatorial_beam_torque` for arrays of (theta, phi) (rad, broadcast
    together): torque vectors (N m) of shape S + (3,), the same equations term by term."""
    q = _frame(k)
    m = q @ listing_rotations(theta, phi) @ q.T
    b = np.array([0.0, p.Ly, p.Lz])
    tip = b @ m  # B' (m)
    jp, kp = m[..., 1, :], m[..., 2, :]
    fx, fy = tip[..., 0] - b[0], tip[..., 1] - b[1]
    ax = np.arctan(kp[..., 1] / kp[..., 2])
    ay = np.arctan(kp[..., 0] / kp[..., 2])
    ref = np.stack([np.zeros_like(ax), np.cos(ax), -np.sin(ax)], -1)
    beta = np.arcsin(np.clip(np.sum(np.cross(ref, jp) * kp, axis=-1), -1.0, 1.0))
    compression = p.equatorial_load(k)
    ei, length = p.E * p.area_moment, p.L
    k11, k12, k22 = (12.0, -6.0, 4.0) if compression == 0 else beam_column(
        compression * length**2 / ei)
    zero = np.zeros_like(fx)
    force = (k11 * ei / length**3 * np.stack([fx, fy, zero], -1)
             + k12 * ei / length**2 * np.stack([ay, ax, zero], -1))
    moment = (k12 * ei / length**2 * np.stack([-fy, fx, zero], -1)
              + k22 * ei / length * np.stack([-ax, ay, zero], -1))
    twist = p.shear_modulus * p.polar_moment / p.L * beta
    tau = -np.cross(tip, force) - moment - twist[..., None] * kp
    if compression:
        tau = tau + np.cross(tip, compression * K_AXIS)
    return tau @ q


def polar_beam_restoring_torques(p: FlexureParams, theta: np.ndarray) -> np.ndarray:
    """:func:`polar_beam_restoring_torque` for an array of tilts (rad): N m."""
    ei, lp, d = p.E * p.area_moment, p.Lp, p.polar_offset
    k11, k12, k22 = beam_column(p.polar_load * lp**2 / ei)
    theta = np.asarray(theta, dtype=float)
    u = d * np.sin(theta) / lp
    fp = (k11 * u + k12 * theta) * ei / lp**2
    mp = (k12 * u + k22 * theta) * ei / lp
    return mp + fp * d * np.cos(theta) + p.polar_load * d * np.sin(theta)


def design_torques(p: FlexureParams, theta: np.ndarray, phi: np.ndarray, beams: str = "all"
                   ) -> np.ndarray:
    """:func:`design_torque_vector` for arrays of (theta, phi) (rad, broadcast together):
    torque vectors (N m) of shape S + (3,)."""
    if beams not in ("one", "equatorial", "all"):
        raise ValueError(f"beams must be one, equatorial or all, not {beams!r}")
    if beams == "one":
        return equatorial_beam_torques(p, theta, phi, 0)
    tau = sum(equatorial_beam_torques(p, theta, phi, k) for k in range(3))
    if beams == "all":
        theta, phi = np.broadcast_arrays(np.asarray(theta, dtype=float),
                                         np.asarray(phi, dtype=float))
        n = np.stack([np.zeros_like(phi), -np.sin(phi), np.cos(phi)], -1)
        tau = tau - polar_beam_restoring_torques(p, theta)[..., None] * n
    return tau
