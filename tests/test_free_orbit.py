"""The exact free orbit (quadrature), and the integrator checked against it."""

import numpy as np
import pytest

from sphbench.sim.model.dynamics import Oscillator, OscillatorParams, State, circular_state
from sphbench.sim.model.free_orbit import FreeOrbit, FreeOrbitError
from sphbench.sim.model.laws import DesignLaw, LinearLaw, ScissorsLaw
from sphbench.sim.model.motor import MotorParams
from sphbench.sim.model.orbits import circular_period

INERTIA = 1.23e-3
FREE = OscillatorParams(inertia=INERTIA, quality_factor=np.inf)


def integrated(law, state, t_end, crank_inertia=0.0, method="dop853", rtol=1e-13, ref=0.0, div=1):
    motor = MotorParams(crank_inertia=crank_inertia, coulomb_friction=0.0)
    osc = Oscillator(law, FREE, motor, rtol=rtol, atol=rtol * 1e-3, method=method)
    osc.set_state(state)
    return osc.run(t_end, ref=ref, div=div)


@pytest.mark.parametrize("method", ["dop853", "gbs", "dopri"])
@pytest.mark.parametrize("law", [DesignLaw(), ScissorsLaw(1.83), LinearLaw(0.9145)],
                         ids=["design", "scissors", "linear"])
def test_integrator_matches_the_exact_eccentric_orbit(law, method):
    state = circular_state(law, INERTIA, np.radians(4), eccentricity=0.05)
    exact = FreeOrbit(law, INERTIA, state).passages(600.0)
    got = integrated(law, state, 600.0, method=method, rtol=1e-13 if method != "dopri" else 1e-14)
    n = min(exact.times.size, got.times.size)
    assert n > 2500 and abs(exact.times.size - got.times.size) <= 1
    assert np.array_equal(exact.index[:n], got.index[:n])
    assert np.max(np.abs(got.times[:n] - exact.times[:n])) < 1e-10


def test_general_start_with_crank_inertia_and_several_references():
    law = DesignLaw()
    # mid-swing (theta_dot != 0), a crank inertia on phi, phi not at a reference, t0 != 0
    state = State(np.radians(6), 0.02, 1.0, 24.0, t=5.0)
    orbit = FreeOrbit(law, INERTIA, state, crank_inertia=1e-7)
    assert orbit.theta_lo < state.theta < orbit.theta_hi
    exact = orbit.passages(120.0, ref=0.3, div=4)
    got = integrated(law, state, 120.0, crank_inertia=1e-7, ref=0.3, div=4)
    n = min(exact.times.size, got.times.size)
    assert np.array_equal(exact.index[:n], got.index[:n])
    assert exact.index[0] == 1  # phi = 1 rad lies between the references 0.3 and 0.3 + pi/2
    assert np.max(np.abs(got.times[:n] - exact.times[:n])) < 1e-10


def test_circular_orbit_gives_the_circular_period():
    law = DesignLaw()
    theta = np.radians(3)
    orbit = FreeOrbit(law, INERTIA, circular_state(law, INERTIA, theta))
    p = orbit.passages(100.0)
    period = float(circular_period(law, INERTIA, theta))
    assert np.allclose(p.times, period * p.index, rtol=1e-12)


def test_ellipse_precesses_slowly_and_the_radial_period_is_half_the_orbit():
    law = ScissorsLaw(1.83)
    orbit = FreeOrbit(law, INERTIA, circular_state(law, INERTIA, np.radians(4), eccentricity=0.02))
    # a nearly isotropic oscillator traces a nearly fixed ellipse: theta swings twice a turn
    assert orbit.angle_per_radial_period / np.pi == pytest.approx(1.0, abs=2e-3)
    assert orbit.angle_per_radial_period != np.pi
    t_orbit = 2 * np.pi / orbit.angle_per_radial_period * orbit.radial_period
    assert t_orbit == pytest.approx(2 * np.pi * np.sqrt(INERTIA / 0.915), rel=1e-2)


def test_unbounded_or_backward_orbits_are_refused():
    law = DesignLaw()
    with pytest.raises(FreeOrbitError, match="turn forwards"):
        FreeOrbit(law, INERTIA, State(0.05, 0.0, 0.0, -20.0))
    with pytest.raises(FreeOrbitError, match="0.6 rad"):
        FreeOrbit(law, INERTIA, State(0.05, 0.0, 0.0, 600.0))
