"""The root of a continuous function in a bracket, for the model's one-dimensional balances
(the steady orbit a drive keeps).

The Illinois variant of false position (Dowell & Jarratt, BIT 11, 1971): each step takes the
secant through the bracket's ends and keeps the sign change, halving the weight of an end
that stays twice, so it converges superlinearly (order 1.44) and never leaves the bracket.
It is here, not scipy.optimize.brentq, because importing scipy.optimize costs a simulated
bench 0.9 s of its start, for a root that takes ten evaluations.
"""

from __future__ import annotations

from collections.abc import Callable

EPS = 2.220446049250313e-16


class NoBracket(ValueError):
    """f(lo) and f(hi) have the same sign: no root is bracketed."""


def bracketed_root(f: Callable[[float], float], lo: float, hi: float, xtol: float = 1e-15,
                   max_steps: int = 200) -> float:
    """x in [lo, hi] with f(x) = 0, to within ``xtol`` + 4 eps |x| (the same tolerance as
    scipy.optimize.brentq's), for f(lo) and f(hi) of opposite signs."""
    a, b = float(lo), float(hi)
    fa, fb = float(f(a)), float(f(b))
    if fa == 0.0:
        return a
    if fb == 0.0:
        return b
    if (fa > 0) == (fb > 0):
        raise NoBracket(f"f({a:g}) = {fa:g} and f({b:g}) = {fb:g} have the same sign")
    side = 0
    x = b
    for _ in range(max_steps):
        x = (a * fb - b * fa) / (fb - fa)
        if not min(a, b) < x < max(a, b):  # rounding at a converged bracket: bisect
            x = 0.5 * (a + b)
        fx = float(f(x))
        if fx == 0.0 or abs(b - a) <= 2.0 * (xtol + 4.0 * EPS * abs(x)):
            return x
        if (fx > 0) == (fb > 0):
            b, fb = x, fx
            if side == -1:
                fa *= 0.5  # a stays a second time: weaken it
            side = -1
        else:
            a, fa = x, fx
            if side == 1:
                fb *= 0.5
            side = 1
        if abs(b - a) <= 2.0 * (xtol + 4.0 * EPS * abs(x)):
            return 0.5 * (a + b) if fa != fb else x
    return x
