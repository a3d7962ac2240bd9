"""The model's parameters from dotted names (``flexure.L``, ``motor.torque_constant``), as a
simulated run stores them in its file (``sim_params``)."""

from __future__ import annotations

import math
from dataclasses import asdict, fields, is_dataclass, replace

from sphbench.sim.model.dynamics import OscillatorParams
from sphbench.sim.model.flexure import FlexureParams
from sphbench.sim.model.laws import RestoringLaw, law_by_name
from sphbench.sim.model.motor import MotorParams


def flatten(params) -> dict:
    """A parameter dataclass as dotted names: its fields, and ``group.name`` for the fields
    of a nested parameter dataclass (``motor.torque_constant``)."""
    out: dict = {}
    for f in fields(params):
        value = getattr(params, f.name)
        if is_dataclass(value):
            out.update({f"{f.name}.{k}": v for k, v in asdict(value).items()})
        else:
            out[f.name] = value
    return out


def with_dotted(params, values: dict, ignore_unknown: bool = False):
    """The one mapper of dotted names onto a parameter dataclass: a copy of ``params`` with
    ``values`` (``name`` or ``group.name`` -> number or text) applied, each converted to the
    type of the field it replaces. KeyError naming an unknown name (unless
    ``ignore_unknown``), ValueError for a value the field cannot take."""
    top: dict = {}
    nested: dict[str, dict] = {}
    names = {f.name for f in fields(params)}
    for key, value in values.items():
        group, _, name = key.partition(".")
        sub = getattr(params, group, None) if group in names else None
        if name:
            if not is_dataclass(sub) or name not in {f.name for f in fields(sub)}:
                if ignore_unknown:
                    continue
                raise KeyError(key)
            nested.setdefault(group, {})[name] = _as_type(getattr(sub, name), value)
        else:
            if group not in names or is_dataclass(sub):
                if ignore_unknown:
                    continue
                raise KeyError(key)
            top[group] = _as_type(sub, value)
    for group, vals in nested.items():
        top[group] = replace(getattr(params, group), **vals)
    return replace(params, **top)


def _as_type(current, value):
    """``value`` as the type of the field's ``current`` value (text stays text)."""
    if isinstance(current, str):
        return str(value)
    if isinstance(current, bool):
        # 1/0, or the True/False a run file's table of parameters holds
        if isinstance(value, str) and value.strip().lower() in ("true", "false"):
            return value.strip().lower() == "true"
        return bool(float(value))
    if isinstance(current, int):
        number = float(value)
        if not number.is_integer():
            raise ValueError(f"{value!r} is not a whole number")
        return int(number)
    if isinstance(current, list | tuple):
        raise ValueError(f"{value!r}: a list cannot be set by name")
    return float(value)


def _group(flat: dict, prefix: str, default):
    values = {k.split(".", 1)[1]: v for k, v in flat.items() if k.startswith(prefix + ".")}
    return with_dotted(default, values, ignore_unknown=True)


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
