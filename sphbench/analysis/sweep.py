"""The steps of a sweep's analysis (paper 4.3): telling a sweep from a run cut into pieces,
the steady segment the trend and stability describe, each segment referred to one
temperature, and the model's prediction of every segment of a simulated sweep."""

from __future__ import annotations

import numpy as np

from sphbench.analysis.chronometry import Chronometry, chronometry
from sphbench.analysis.indexing import Indexed, Piece
from sphbench.analysis.temperature import ThermalFit, mean_temperature, readings_of
from sphbench.ground.quantities import SECONDS_PER_DAY, daily_rate
from sphbench.runfile import RunData


def correct_segments(segs, run: RunData, thermal: ThermalFit) -> None:
    """Each segment's T* referred to the thermal fit's reference temperature: the period
    at the segment's mean temperature theta_s, divided by 1 + kappa (theta_s - theta_ref)."""
    table = run.segments
    kappa = thermal.coefficient / SECONDS_PER_DAY
    for sg in segs:
        sess = None if table.get("session") is None else int(table["session"][sg.index])
        rd = readings_of(run, sg.pieces, [sess] * len(sg.pieces))
        theta = mean_temperature(sg.pieces, rd)
        sg.temperature_c = theta
        if np.isfinite(theta):
            sg.period_uncorrected_s = sg.period_s
            sg.period_s = sg.period_s / (1.0 + kappa * (theta - thermal.reference_c))


def segment_label(sg, positions: list[str]) -> str:
    """A segment as a person names it: its current, and its position where the run moved
    (``positions``, one per segment; several different ones for a position program)."""
    name = f"{sg.set_current_a * 1e3:g} mA"
    if len(set(positions)) > 1 and sg.index < len(positions) and positions[sg.index]:
        name += f", {positions[sg.index]}"
    return name


def steady_segment(segs):
    """The segment a run's rate trend and stability describe: the one with the most
    passages after settling (the longest at one drive, in one position)."""
    return max(segs, key=lambda s: s.events)


def steady_part(ix: Indexed, run: RunData, segs, settle, timebase=None, moved: bool = False
                 ) -> tuple[Chronometry, str, list[int | None]]:
    """The chronometry of the longest constant-drive segment after settling: a trend or a
    stability across drive steps (or, ``moved``, the positions of a position program)
    would measure the steps, not the oscillator."""
    best = steady_segment(segs)
    k = best.index
    table = run.segments
    start = int(settle[k]) if settle is not None else int(table["settle_tick"][k])
    end = int(table["end_tick"][k]) if int(table["end_tick"][k]) >= 0 else np.iinfo(np.int64).max
    sess = None if table.get("session") is None else int(table["session"][k])
    pieces, sessions = [], []
    for p in ix.pieces:
        ps = None if run.session is None else int(run.session[p.first_event])
        if sess is not None and ps is not None and ps != sess:
            continue
        sel = (p.ticks >= start) & (p.ticks <= end)
        if np.count_nonzero(sel) >= 3:
            pieces.append(Piece(p.ticks[sel], p.index[sel], p.first_event))
            sessions.append(ps)
    sub = Indexed(pieces, ix.period_ticks, 0, 0, np.zeros(0, dtype=np.int64), 0, 0)
    steps = "positions" if moved else "drive steps"
    note = (f"{'position program' if moved else 'sweep'}: the rate trend and the stability "
            f"are those of segment {k + 1} ({best.set_current_a * 1e3:g} mA) after settling, "
            f"the longest {'in one position' if moved else 'at one drive'}; across the "
            f"{steps} they would measure the steps")
    return chronometry(sub, run.frequency_hz, timebase), note, sessions


def is_sweep(currents: np.ndarray, rtol: float = 1e-6) -> bool:
    """True when the segments' set currents (A) differ: an isochronism sweep, not a run at
    one drive that was resumed or cut into pieces."""
    c = np.asarray(currents, dtype=float)
    return bool(c.size > 1 and np.ptp(c) > rtol * max(float(np.max(np.abs(c))), 1e-12))


def predict_segments(flat: dict, currents: list[float]) -> list[dict]:
    """The model's steady-state period and rate for each segment's current (simulated runs),
    from the run file's ``sim_params`` (dotted names, SI units)."""
    from sphbench.sim.model.dynamics import steady_period
    from sphbench.sim.model.params import model_from_flat

    law, body, motor, theta0 = model_from_flat(flat)
    periods = [steady_period(law, body, motor, c, theta_guess=theta0) for c in currents]
    nominal = [p for p, c in zip(periods, currents) if np.isclose(c, currents[0], rtol=0.02)]
    t0 = float(np.mean(nominal)) if nominal else periods[0]
    return [{"current_a": c, "period_s": p, "rate_s_per_day": float(daily_rate(p, t0))}
            for c, p in zip(currents, periods)]
