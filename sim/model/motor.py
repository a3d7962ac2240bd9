"""The DC motor on the crank: its parameters, and the current a voltage-limited source
drives through it (the electrical side; the torque enters sim.model.dynamics)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sphbench.ground.quantities import TORQUE_CONSTANT_NM_PER_A


@dataclass(frozen=True)
class MotorParams:
    """DC motor and crank on the phi axis (defaults: estimates for the bench's Maxon motor, 1.5 V winding).

    Attributes:
        torque_constant: k_t (N m/A); also the back-EMF constant (V s/rad).
        resistance: terminal resistance (ohm).
        inductance: winding inductance (H).
        coulomb_friction: dry friction torque of motor and gearless crank (N m).
        viscous_friction: viscous friction coefficient (N m s/rad).
        crank_inertia: rotor plus crank inertia J_m seen on phi (kg m^2).
        friction_smoothing: speed below which Coulomb friction is smoothed (rad/s).
    """

    torque_constant: float = TORQUE_CONSTANT_NM_PER_A
    resistance: float = 1.2
    inductance: float = 14e-6
    coulomb_friction: float = 2.0e-5
    viscous_friction: float = 0.0
    crank_inertia: float = 1.0e-7
    friction_smoothing: float = 0.05


def limited_current(motor: MotorParams, setpoint_a: float, vlim_v: float, output_on: bool,
                    phi_dot: float) -> tuple[float, bool]:
    """(current A, limit tripped) that a current source set to ``setpoint_a`` with voltage
    limit ``vlim_v`` (V) drives through the motor turning at ``phi_dot`` (rad/s).

    The winding needs R i + k_e omega; past the limit the source holds the voltage there and
    the current falls to (vlim - k_e omega) / R (never reversed). The inductance is ignored:
    its time constant (about 12 us) is far below anything the bench resolves.
    """
    want = setpoint_a if output_on else 0.0
    emf = motor.torque_constant * phi_dot
    need = motor.resistance * want + emf
    if output_on and abs(need) > vlim_v:
        sign = float(np.sign(want))
        return sign * max((vlim_v - sign * emf) / motor.resistance, 0.0), True
    return float(want), False


def terminal_voltage(motor: MotorParams, current_a: float, phi_dot: float) -> float:
    """Voltage across the motor (V): R i + k_e omega."""
    return motor.resistance * current_a + motor.torque_constant * phi_dot
