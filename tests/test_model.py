"""The physics model: kinematics, restoring laws, circular orbits, the flexure design."""

import numpy as np
import pytest

from sphbench.sim.model.flexure import (
    BeamTip,
    FlexureParams,
    bending_energy,
    design_torque_vector,
    equatorial_beam_energy,
    equatorial_beam_torque,
    equatorial_i_torque,
    equatorial_stiffness,
    tip_loads,
)
from sphbench.sim.model.laws import DesignLaw, EquatorialSprings, LinearLaw, ScissorsLaw
from sphbench.sim.model.listing import (
    angular_velocity,
    axis_n,
    kinetic_energy,
    line_of_sight,
    listing_rotation,
    rotation_axis_angle,
)
from sphbench.sim.model.orbits import circular_period, daily_rate, isochronism_defect, small_angle_period

RNG = np.random.default_rng(7)
POSITIONS = [(RNG.uniform(0.01, 1.2), RNG.uniform(-np.pi, np.pi)) for _ in range(20)]


@pytest.mark.parametrize("theta,phi", POSITIONS)
def test_admissible_rotation_has_no_torsion(theta, phi):
    m = listing_rotation(theta, phi)
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-14)
    axis, angle = rotation_axis_angle(m)
    assert abs(axis[0]) < 1e-12  # axis in the y-z (Listing) plane
    assert angle == pytest.approx(theta, abs=1e-12)
    assert np.allclose(axis, axis_n(phi), atol=1e-12)
    assert np.allclose(np.array([1.0, 0, 0]) @ m, line_of_sight(theta, phi), atol=1e-14)


@pytest.mark.parametrize("theta,phi", POSITIONS[:8])
def test_angular_velocity_and_kinetic_energy_match_finite_differences(theta, phi):
    td, pd, inertia, h = 0.7, 3.1, 1.23e-3, 1e-6

    def m_at(t):
        return listing_rotation(theta + td * t, phi + pd * t)

    mdot = (m_at(h) - m_at(-h)) / (2 * h)
    w = m_at(0).T @ mdot  # x' = x W with W = [omega]x transposed
    omega = np.array([w[1, 2], w[2, 0], w[0, 1]])
    assert np.allclose(omega, angular_velocity(theta, phi, td, pd), rtol=1e-7, atol=1e-8)
    k_fd = 0.5 * inertia * omega @ omega
    assert kinetic_energy(inertia, theta, td, pd) == pytest.approx(k_fd, rel=1e-8)


@pytest.mark.parametrize("n", [3, 4, 5, 7])
def test_equatorial_springs_equal_scissors(n):
    springs = EquatorialSprings(k=0.3, n=n, radius=1.0, phase=0.37)
    for theta, phi in POSITIONS:
        tau = springs.torque_vector(theta, phi)
        expected = -(0.3 * n / 2) * np.sin(theta) * axis_n(phi)
        assert np.allclose(tau, expected, rtol=0, atol=1e-12 * 0.3 * n)
    th = np.linspace(0.01, 1.0, 17)
    assert np.allclose(springs.dV(th), ScissorsLaw(0.3 * n).dV(th), rtol=1e-12, atol=0)


def test_scissors_orbits_isochronous_and_linear_defect():
    inertia = 1.23e-3
    sc = ScissorsLaw(1.8)
    th = np.radians(np.array([0.5, 1, 2, 5, 10, 30, 60]))
    t0 = small_angle_period(sc, inertia)
    assert np.max(np.abs(isochronism_defect(circular_period(sc, inertia, th), t0))) < 1e-12
    lin = LinearLaw(0.9)
    small = np.array([1e-3, 3e-3, 1e-2])
    defect = isochronism_defect(circular_period(lin, inertia, small), small_angle_period(lin, inertia))
    assert np.allclose(defect / (-(small**2) / 12), 1.0, rtol=1e-4)


def test_rate_sign_convention():
    assert daily_rate(1.0001, 1.0) > 0  # a longer period is a positive (losing) rate
    assert daily_rate(1.0, 1.0) == 0


@pytest.mark.parametrize("k", [0, 1, 2])
@pytest.mark.parametrize("phi", [0.2, 1.3, 2.9, -2.0])
def test_beam_torque_is_minus_energy_gradient_at_small_angles(k, phi):
    p = FlexureParams()
    theta, h = 2e-3, 1e-7
    du = (equatorial_beam_energy(p, theta + h, phi, k) - equatorial_beam_energy(p, theta - h, phi, k)) / (2 * h)
    tau_n = equatorial_beam_torque(p, theta, phi, k) @ axis_n(phi)
    assert tau_n == pytest.approx(-du, rel=1e-5)


@pytest.mark.parametrize("phi", [0.0, 0.4, 1.7, -2.6])
def test_summed_i_torque_has_its_small_angle_closed_form(phi):
    p = FlexureParams()
    for theta in (2e-3, 5e-3):
        tau = design_torque_vector(p, theta, phi, "equatorial")
        assert tau[0] == pytest.approx(equatorial_i_torque(p, theta), rel=5e-3)
        assert -tau @ axis_n(phi) == pytest.approx(equatorial_stiffness(p) * theta, rel=1e-4)
    # the 3-beam i-ratio the model gives at 1 degree (docs/model.md: 0.1437 %)
    th = np.radians(1.0)
    assert 100 * equatorial_i_torque(p, th) / (equatorial_stiffness(p) * th) == pytest.approx(
        0.1437, abs=2e-4)


def test_the_paper_i_ratio_is_the_closed_form_with_l_plus_2lz():
    """Flipping the sign of f_y in M turns L - 2 Lz into -(L + 2 Lz) (docs/model.md): with
    Table 1 a factor 194/30 = 6.47, which gives the paper's 0.9292 % at 1 degree."""
    p = FlexureParams()
    th = np.radians(1.0)
    ei = p.E * p.area_moment
    flipped = 4.5 * ei * p.Ly * (p.L + 2 * p.Lz) * th**2 / p.L**3
    assert 100 * flipped / (equatorial_stiffness(p) * th) == pytest.approx(0.9292, abs=1e-3)


def test_the_printed_tip_loads_are_the_strain_energy_gradient_and_the_flip_is_not():
    """The strain energy decides the sign: the printed F and M are dU/d(tip coordinates)
    (a symmetric stiffness), the moment with f_y's sign flipped is not the gradient of any
    energy (its stiffness has an antisymmetric part)."""
    p = FlexureParams()
    rng = np.random.default_rng(3)
    ei, length = p.E * p.area_moment, p.L
    def gradient(x, k, h=1e-9):
        up, down = x.copy(), x.copy()
        up[k] += h
        down[k] -= h
        return (bending_energy(p, *up) - bending_energy(p, *down)) / (2 * h)

    for _ in range(5):
        fx, fy = rng.uniform(-1e-3, 1e-3, 2)
        ax, ay = rng.uniform(-2e-2, 2e-2, 2)
        force, moment = tip_loads(p, BeamTip(np.zeros(3), fx, fy, ax, ay, 0.0, np.zeros(3)))
        x = np.array([fx, fy, ax, ay])

        def d(k, x=x):
            return gradient(x, k)

        assert force[0] == pytest.approx(d(0), rel=1e-6)
        assert force[1] == pytest.approx(d(1), rel=1e-6)
        assert moment[0] == pytest.approx(-d(2), rel=1e-6)  # about x: -dU/d(dy/dz)
        assert moment[1] == pytest.approx(d(3), rel=1e-6)
        flipped_mx = -6 * ei / length**2 * fy - 4 * ei / length * ax
        assert abs(flipped_mx - (-d(2))) > 0.5 * abs(12 * ei / length**2 * fy)


def test_design_stiffness_and_series_fit():
    law = DesignLaw()
    # 1.5 tr(K) of one equatorial beam (0.5414) plus the polar beam (0.3731), see docs/model.md
    assert law.small_angle_stiffness == pytest.approx(0.9145, rel=2e-3)
    coef = law.odd_series()
    th = np.linspace(1e-3, 0.5, 40)
    approx = th * np.polyval(coef[::-1], th**2)
    assert np.max(np.abs(approx / law.dV(th) - 1)) < 1e-12


def test_overrides_reject_unknown_names():
    with pytest.raises(KeyError):
        FlexureParams().with_overrides(bogus=1.0)


def test_the_array_torques_are_the_scalar_equations_term_by_term():
    """design_torques, which design, positions and the law's dV call on arrays, gives the
    scalar equatorial_beam_torque and polar_beam_restoring_torque to rounding, in the
    paper's orientation and with gravity along j and k (compressed beams)."""
    from sphbench.sim.model.flexure import design_torques, polar_beam_restoring_torque
    from sphbench.sim.model.positions import oriented

    th = np.radians([0.5, 1.0, 4.0, 10.0, 20.0])
    ph = np.radians([0.0, 33.0, 120.0, 200.0, 359.0])
    for g in ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
        p = oriented(FlexureParams(), np.array(g))
        got = design_torques(p, th, ph, "all")
        want = np.array([sum(equatorial_beam_torque(p, t, f, k) for k in range(3))
                         - polar_beam_restoring_torque(p, t) * axis_n(f) for t, f in zip(th, ph)])
        assert np.max(np.abs(got - want)) < 1e-15 * np.max(np.abs(want))


def test_the_odd_series_law_is_the_design_the_integrator_steps():
    """OddSeriesLaw from the design's compiled form (what the simulator integrates, and what
    sphbench fit steps) gives the design's dV to 1e-12 and a potential whose derivative is
    its dV."""
    from sphbench.sim.model.laws import OddSeriesLaw

    design = DesignLaw()
    series = OddSeriesLaw(tuple(design.compiled_form()[1]))
    th = np.radians(np.linspace(0.5, 30.0, 12))
    assert np.allclose(series.dV(th), design.dV(th), rtol=1e-12, atol=0)
    h = 1e-6
    slope = (series.potential(th + h) - series.potential(th - h)) / (2 * h)
    assert np.allclose(slope, series.dV(th), rtol=1e-8)
    assert series.small_angle_stiffness == pytest.approx(design.small_angle_stiffness, rel=1e-9)
