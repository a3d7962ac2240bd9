"""The driven, damped Euler-Lagrange integrator."""

import numpy as np
import pytest

from sphbench.sim.model.dynamics import Oscillator, OscillatorParams, State, circular_state
from sphbench.sim.model.laws import DesignLaw, LinearLaw, ScissorsLaw
from sphbench.sim.model.motor import MotorParams
from sphbench.sim.model.orbits import circular_period

INERTIA = 1.23e-3
FREE = OscillatorParams(inertia=INERTIA, quality_factor=np.inf)
NO_MOTOR = MotorParams(crank_inertia=0.0, coulomb_friction=0.0)


@pytest.mark.parametrize("law", [ScissorsLaw(1.83), LinearLaw(0.9145)], ids=["scissors", "linear"])
def test_free_motion_conserves_energy_and_p_phi(law):
    osc = Oscillator(law, FREE, NO_MOTOR, rtol=2e-14, atol=1e-17)
    osc.set_state(circular_state(law, INERTIA, np.radians(6), eccentricity=0.05))
    e0, l0 = osc.energy(), osc.p_phi()
    passages = osc.run(10_000 * 0.232)
    assert len(passages.times) >= 9_900
    assert abs(osc.energy() / e0 - 1) < 1e-10
    assert abs(osc.p_phi() / l0 - 1) < 1e-10


def test_circular_orbit_passes_at_the_circular_period():
    law = DesignLaw()
    theta = np.radians(4)
    osc = Oscillator(law, FREE, NO_MOTOR)
    osc.set_state(circular_state(law, INERTIA, theta))
    p = osc.run(50.0)
    period = float(circular_period(law, INERTIA, theta))
    i = np.arange(len(p.times))
    assert np.allclose(np.diff(p.times), period, rtol=1e-11)
    assert np.array_equal(p.index, i + 1)


def test_steady_state_energy_balance_scissors():
    law = ScissorsLaw(1.83)
    q = 80.0
    motor = MotorParams(coulomb_friction=1e-5, crank_inertia=1e-7)
    osc = Oscillator(law, OscillatorParams(INERTIA, q), motor)
    osc.set_state(circular_state(law, INERTIA, np.radians(3), eccentricity=0.1))
    current = 0.08
    osc.run(300.0, drive=current)
    s = osc.state
    tau = motor.torque_constant * current - motor.coulomb_friction * np.tanh(
        s.phi_dot / motor.friction_smoothing
    )
    e_osc = 0.5 * INERTIA * (s.theta_dot**2 + 4 * np.sin(s.theta / 2) ** 2 * s.phi_dot**2) + float(
        law.potential(s.theta)
    )
    assert tau * q == pytest.approx(e_osc, rel=1e-3)


def test_drive_schedule_changes_the_steady_amplitude():
    law = DesignLaw()
    osc = Oscillator(law, OscillatorParams(INERTIA, 100.0))
    osc.set_state(circular_state(law, INERTIA, np.radians(3)))
    osc.run(120.0, drive=[(0.0, 0.06), (60.0, 0.1)])
    high = osc.state.theta
    osc.run(240.0, drive=lambda t: 0.06)
    assert osc.state.theta < high


def test_passage_times_converge_as_tolerance_shrinks():
    law = DesignLaw()
    results = []
    for rtol in (1e-8, 1e-10, 1e-12):
        osc = Oscillator(law, OscillatorParams(INERTIA, 100.0), rtol=rtol, atol=rtol * 1e-3)
        osc.set_state(State(np.radians(5), 0.0, 0.0, 25.0))
        results.append(osc.run(60.0, drive=[(0.0, 0.08), (20.0, 0.1)]).times)
    n = min(len(r) for r in results)
    e1 = np.max(np.abs(results[0][:n] - results[2][:n]))
    e2 = np.max(np.abs(results[1][:n] - results[2][:n]))
    assert e2 < e1 / 10
    assert e2 < 1e-8


def test_the_compiled_dop853_step_is_the_tableau_s():
    """The kernel writes DOP853's stages out as literals; the step equals, bit for bit, the
    same sums taken from the tableau (sim/model/_dop853.py) in the order of its columns."""
    from sphbench.sim.model import _dop853, _kernel

    osc = Oscillator(DesignLaw(), OscillatorParams(1.23e-3, 100.0), MotorParams())
    p, kind, coef = osc._p, osc._kind, osc._coef
    y = np.array([0.07, 0.3, 1.0, 26.0])
    h, current = 0.05, 0.08

    def f(state: np.ndarray) -> np.ndarray:
        out = np.empty(4)
        _kernel.rhs(np.ascontiguousarray(state), current, p, kind, coef, out)
        return out

    k = [f(y)]
    for s in range(1, _dop853.N_STAGES):
        acc = _dop853.A[s, 0] * k[0]
        for j in range(1, s):
            if _dop853.A[s, j] != 0.0:
                acc = acc + _dop853.A[s, j] * k[j]
        k.append(f(y + h * acc))

    def combine(weights: np.ndarray) -> np.ndarray:
        acc = weights[0] * k[0]
        for j in range(1, _dop853.N_STAGES):
            if weights[j] != 0.0:
                acc = acc + weights[j] * k[j]
        return acc

    y_new, err5, err3 = _kernel.dop853_once(y, h, current, p, kind, coef)
    np.testing.assert_array_equal(y_new, y + h * combine(_dop853.B))
    np.testing.assert_array_equal(err5, h * combine(_dop853.E5))
    np.testing.assert_array_equal(err3, h * combine(_dop853.E3))
