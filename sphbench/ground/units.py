"""Values with units on the command line: currents (``80m`` = 80 mA) and durations
(``30m`` = 30 minutes). A bare number is amperes for a current; a duration must carry a
unit, since ``30`` alone could mean seconds or minutes."""

from __future__ import annotations

import math
import re

from sphbench.ground.errors import ConfigError
from sphbench.ground.quantities import SECONDS_PER_DAY

_CURRENT = {"": 1.0, "a": 1.0, "m": 1e-3, "ma": 1e-3, "u": 1e-6, "ua": 1e-6, "µ": 1e-6,
            "µa": 1e-6}
_DURATION = {"s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0,
             "m": 60.0, "min": 60.0, "mins": 60.0, "minute": 60.0, "minutes": 60.0,
             "h": 3600.0, "hr": 3600.0, "hrs": 3600.0, "hour": 3600.0, "hours": 3600.0,
             "d": SECONDS_PER_DAY, "day": SECONDS_PER_DAY, "days": SECONDS_PER_DAY}
# SI prefixes a parameter's unit may carry on the command line (flexure.L=112mm)
_PREFIX = {"": 1.0, "G": 1e9, "M": 1e6, "k": 1e3, "c": 1e-2, "m": 1e-3, "u": 1e-6, "µ": 1e-6,
           "n": 1e-9}
_NUMBER = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-zµ]*)\s*$")


def parse_current(text: str, what: str = "current") -> float:
    """Amperes from ``0.08``, ``80m``, ``80mA``, ``500u``; a ConfigError otherwise."""
    m = _NUMBER.match(text)
    if not m or m.group(2).lower() not in _CURRENT or m.group(2) in ("M", "MA"):
        raise ConfigError(f"{what} {text!r}: give amperes (0.08) or milliamperes (80m)")
    value = float(m.group(1)) * _CURRENT[m.group(2).lower()]
    if not math.isfinite(value):
        raise ConfigError(f"{what} {text!r}: not a finite number")
    return value


def parse_duration(text: str, what: str = "duration", bare_unit: str | None = None,
                   signed: bool = False) -> float:
    """Seconds from ``30m``, ``90s``, ``1.5h``, ``2d``: the one duration grammar. A bare
    number is ambiguous, unless ``bare_unit`` says what it is (``"s"``). Negative only
    where ``signed`` (a lag, which may run either way)."""
    m = _NUMBER.match(text)
    if not m:
        raise ConfigError(f"{what} {text!r}: give a number and a unit (90s, 30m, 2h, 1d)")
    unit = m.group(2).lower() or (bare_unit or "")
    if unit == "":
        raise ConfigError(f"{what} {text!r}: ambiguous without a unit; write 30m, 90s or 2h")
    if unit not in _DURATION:
        raise ConfigError(f"{what} {text!r}: unknown unit {m.group(2)!r}; use s, m (min), h or d")
    value = float(m.group(1)) * _DURATION[unit]
    if not math.isfinite(value) or (value < 0 and not signed):
        raise ConfigError(f"{what} {text!r}: must be a finite, non-negative time")
    return value


def parse_current_list(text: str, what: str = "--sweep") -> list[float]:
    """A comma-separated list of currents (``60m,70m,80m``)."""
    items = [s for s in text.split(",") if s.strip()]
    if not items:
        raise ConfigError(f"{what} {text!r}: give currents separated by commas, e.g. 60m,80m")
    return [parse_current(s, what) for s in items]


def parse_quantity(name: str, text: str, unit: str) -> float:
    """A value in SI from ``text`` for parameter ``name`` whose SI unit is ``unit``: a bare
    number, or a number with the unit and an SI prefix (``112mm`` for m, ``210GPa`` for Pa,
    ``1790g`` for kg). A parameter without a unit takes a bare number only."""
    m = _NUMBER.match(text.replace(" ", ""))
    suffix = m.group(2) if m else None
    if m and suffix == "":
        value = float(m.group(1))
    elif m and unit and unit != "kg" and suffix.endswith(unit) and suffix[: -len(unit)] in _PREFIX:
        value = float(m.group(1)) * _PREFIX[suffix[: -len(unit)]]
    elif m and unit == "kg" and suffix in ("kg", "g"):
        value = float(m.group(1)) * (1.0 if suffix == "kg" else 1e-3)
    else:
        takes = f"SI ({unit}) or a prefixed unit, e.g. 112m{unit}" if unit in ("m", "Pa") else (
            f"SI ({unit})" if unit else "a bare number")
        raise ConfigError(f"--set {name}={text}: not a value for {name}; it takes {takes}")
    if not math.isfinite(value):
        raise ConfigError(f"--set {name}={text}: the value must be finite")
    return value
