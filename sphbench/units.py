"""Values with units on the command line: currents (``80m`` = 80 mA) and durations
(``30m`` = 30 minutes). A bare number is amperes for a current; a duration must carry a
unit, since ``30`` alone could mean seconds or minutes."""

from __future__ import annotations

import math
import re

from sphbench.errors import ConfigError
from sphbench.sim.model.quantities import SECONDS_PER_DAY

_CURRENT = {"": 1.0, "a": 1.0, "m": 1e-3, "ma": 1e-3, "u": 1e-6, "ua": 1e-6, "µ": 1e-6,
            "µa": 1e-6}
_DURATION = {"s": 1.0, "sec": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "hr": 3600.0,
             "d": SECONDS_PER_DAY, "day": SECONDS_PER_DAY}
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


def parse_duration(text: str, what: str = "duration") -> float:
    """Seconds from ``30m``, ``90s``, ``1.5h``, ``2d``; a bare number is ambiguous."""
    m = _NUMBER.match(text)
    if not m:
        raise ConfigError(f"{what} {text!r}: give a number and a unit (90s, 30m, 2h, 1d)")
    unit = m.group(2).lower()
    if unit == "":
        raise ConfigError(f"{what} {text!r}: ambiguous without a unit; write 30m, 90s or 2h")
    if unit not in _DURATION:
        raise ConfigError(f"{what} {text!r}: unknown unit {m.group(2)!r}; use s, m, h or d")
    value = float(m.group(1)) * _DURATION[unit]
    if not math.isfinite(value) or value < 0:
        raise ConfigError(f"{what} {text!r}: must be a finite, non-negative time")
    return value


def parse_current_list(text: str, what: str = "--sweep") -> list[float]:
    """A comma-separated list of currents (``60m,70m,80m``)."""
    items = [s for s in text.split(",") if s.strip()]
    if not items:
        raise ConfigError(f"{what} {text!r}: give currents separated by commas, e.g. 60m,80m")
    return [parse_current(s, what) for s in items]
