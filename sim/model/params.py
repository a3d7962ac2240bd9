"""The model's parameters from dotted names (``flexure.L``, ``motor.torque_constant``), as a
simulated run stores them in its file (``sim_params``)."""

from __future__ import annotations

import math
from dataclasses import fields, replace

from sphbench.sim.model.dynamics import OscillatorParams
from sphbench.sim.model.flexure import FlexureParams
from sphbench.sim.model.laws import RestoringLaw, law_by_name
from sphbench.sim.model.motor import MotorParams


def _group(flat: dict, prefix: str, default):
    names = {f.name for f in fields(default)}
    values = {k.split(".", 1)[1]: float(v) for k, v in flat.items()
              if k.startswith(prefix + ".") and k.split(".", 1)[1] in names}
    return replace(default, **values)


def model_from_flat(flat: dict) -> tuple[RestoringLaw, OscillatorParams, MotorParams, float | None]:
    """(law, body, motor, initial tilt in rad or None) from dotted-name parameters; names the
    model does not use (the twins' own: grid, rtc.*, noise) are ignored. The body's inertia
    is the flexure's I, as in the simulated bench."""
    flexure = _group(flat, "flexure", FlexureParams())
    body = replace(_group(flat, "body", OscillatorParams()), inertia=flexure.I)
    motor = _group(flat, "motor", MotorParams())
    law = law_by_name(str(flat.get("law", "design")), flexure)
    theta0 = float(flat.get("theta0_deg", 0.0) or 0.0)
    return law, body, motor, math.radians(theta0) if theta0 > 0 else None
