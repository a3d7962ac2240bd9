"""How numbers read in the text a person sees: one rule for a missing one."""

from __future__ import annotations

import math


def num(value, fmt: str, scale: float = 1.0) -> str:
    """``value`` times ``scale`` formatted by ``fmt``, or n/a where there is none (null in
    the JSON, NaN or an infinity)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "n/a"
    return format(value * scale, fmt)
