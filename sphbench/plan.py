"""Drive plans: constant drive, or an isochronism sweep of current steps (paper 4.3)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Step:
    """One constant-drive segment: current (A), dwell (s of counter time), settle (s)."""

    current_a: float
    dwell_s: float
    settle_s: float = 0.0


def constant_plan(current_a: float, duration_s: float | None) -> list[Step]:
    """One segment for the whole run (``None`` = until stopped)."""
    return [Step(current_a, math.inf if duration_s is None else duration_s)]


def sweep_plan(nominal_a: float, levels: list[float], dwell_s: float, settle_s: float) -> list[Step]:
    """Nominal, each level, nominal again: the two nominal ends separate drift from energy."""
    currents = [nominal_a, *levels, nominal_a]
    return [Step(c, dwell_s, settle_s) for c in currents]


def plan_duration(plan: list[Step]) -> float:
    return sum(s.dwell_s for s in plan)


def step_at(plan: list[Step], elapsed_s: float) -> int:
    """Index of the step running at ``elapsed_s`` (the last one past the end)."""
    t = 0.0
    for j, s in enumerate(plan):
        t += s.dwell_s
        if elapsed_s < t:
            return j
    return len(plan) - 1


def step_start(plan: list[Step], index: int) -> float:
    return sum(s.dwell_s for s in plan[:index])


def plan_to_json(plan: list[Step]) -> list[dict]:
    return [{k: (None if isinstance(v, float) and math.isinf(v) else v)
             for k, v in asdict(s).items()} for s in plan]


def plan_from_json(rows: list[dict]) -> list[Step]:
    """The plan of :func:`plan_to_json`; ValueError, TypeError or KeyError for anything else."""
    if not isinstance(rows, list):
        raise TypeError("a plan is a list of steps")
    return [Step(_number(r["current_a"]), math.inf if r["dwell_s"] is None else _number(r["dwell_s"]),
                 _number(r.get("settle_s", 0.0))) for r in rows]


def _number(value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{value!r} is not a number")
    return float(value)
