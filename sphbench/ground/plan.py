"""Drive plans: constant drive, or an isochronism sweep of current steps (paper 4.3), and
position programs (each step in a position of the bench, ISO 3159 style)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace


@dataclass(frozen=True)
class Step:
    """One constant-drive segment: current (A), dwell (s of counter time), settle (s), and
    the bench's position (a name of sim.model.positions or gi,gj,gk; "" = as set up). A
    change of position between steps waits for the operator to turn the bench; the dwell
    counts from the turn's confirmation, and the settle after it is left out of the fits."""

    current_a: float
    dwell_s: float
    settle_s: float = 0.0
    position: str = ""


def constant_plan(current_a: float, duration_s: float | None) -> list[Step]:
    """One segment for the whole run (``None`` = until stopped)."""
    return [Step(current_a, math.inf if duration_s is None else duration_s)]


def sweep_plan(nominal_a: float, levels: list[float], dwell_s: float, settle_s: float,
               brackets: bool = True) -> list[Step]:
    """Each level, bracketed (``brackets``) by a step at the nominal current before and
    after: the two nominal ends separate the oscillator's drift from the energy's effect."""
    currents = [nominal_a, *levels, nominal_a] if brackets else list(levels)
    return [Step(c, dwell_s, settle_s) for c in currents]


def plan_table(plan: list[Step]) -> list[str]:
    """The plan as a person reads it: one line a step (current, dwell, settle, position)."""
    has_pos = any(s.position for s in plan)
    head = "  step  current    dwell       settle" + ("      position" if has_pos else "")
    lines = [head]
    for j, s in enumerate(plan, 1):
        dwell = "until stopped" if math.isinf(s.dwell_s) else f"{s.dwell_s:g} s"
        line = f"  {j:4d}  {s.current_a * 1e3:6.3g} mA  {dwell:<10}  {s.settle_s:g} s"
        if has_pos:
            line = f"{line:<40}  {s.position or '-'}"
        lines.append(line)
    return lines


def position_plan(steps: list[Step], positions: list[str]) -> list[Step]:
    """The steps (a constant drive, or a sweep) repeated in each of ``positions``."""
    return [replace(s, position=p) for p in positions for s in steps]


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


def resume_point(plan: list[Step], elapsed_s: float, held_s: float, gap_s: float,
                 awaiting_step: int = -1) -> tuple[float, float]:
    """(elapsed, held) counter seconds a resumed run starts from: the file's elapsed time
    plus the gap. A run stopped while a turn of the bench was awaited (``awaiting_step``)
    resumes at that step's start: the turn is asked again and the step gets its whole dwell
    (the wait and the gap were no measurement); otherwise the gap counts as plan time."""
    elapsed = elapsed_s + gap_s
    if 0 <= awaiting_step < len(plan):
        return elapsed, elapsed - step_start(plan, awaiting_step)
    return elapsed, held_s


def plan_to_json(plan: list[Step]) -> list[dict]:
    return [{k: (None if isinstance(v, float) and math.isinf(v) else v)
             for k, v in asdict(s).items()} for s in plan]


def plan_from_json(rows: list[dict]) -> list[Step]:
    """The plan of :func:`plan_to_json`; ValueError, TypeError or KeyError for anything else."""
    if not isinstance(rows, list):
        raise TypeError("a plan is a list of steps")
    return [Step(_number(r["current_a"]), math.inf if r["dwell_s"] is None else _number(r["dwell_s"]),
                 _number(r.get("settle_s", 0.0)), _text(r.get("position", ""))) for r in rows]


def _text(value) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{value!r} is not a position")
    return value


def _number(value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TypeError(f"{value!r} is not a number")
    return float(value)
