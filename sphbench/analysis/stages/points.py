"""Stage 7: each segment's T* and its uncertainty (the steady segment's noise model, the
rounding over its own phase, the thermal correction's error, the time base's), the wander
between a position program's segments, the positions table and the isochronism."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from sphbench.analysis.chronometry import period_weight_coefficients
from sphbench.analysis.estimates import period_uncertainty, with_rounding
from sphbench.analysis.isochronism import LOW_CHI2_P, Isochronism, isochronism
from sphbench.analysis.noise import NoiseModel, few_dof_factor
from sphbench.analysis.noise_choice import pieces_uncertainty
from sphbench.analysis.positions import PositionAnalysis, by_position, model_periods
from sphbench.analysis.rounding import segment_rounding_uncertainty
from sphbench.analysis.sweep import correct_segments
from sphbench.analysis.temperature import ThermalFit
from sphbench.analysis.timebase import Timebase
from sphbench.analysis.unseen import segment_unseen_variance
from sphbench.ground.quantities import SECONDS_PER_DAY
from sphbench.ground.text import num
from sphbench.runfile import RunData

from .segments import SegmentsStage


@dataclass
class PointsStage:
    """``iso`` the isochronism of a sweep, ``positions`` a position program's table (each
    None otherwise); ``prediction`` the model's segments of a simulated sweep."""

    iso: Isochronism | None
    positions: PositionAnalysis | None
    prediction: list[dict] | None
    notes: list[str]

    def json(self) -> dict:
        return {"positions": self._positions_json(), "isochronism": self._iso_json()}

    def _positions_json(self) -> dict | None:
        """A position program's table: each position's T* and rate against the reference,
        the differences of every pair, the largest, and the model's beside each."""
        pa = self.positions
        if pa is None:
            return None
        big = pa.largest
        return {
            "reference": pa.reference,
            "points": [{"position": q.name, "class": q.position_class, "segments": q.segments,
                        "period_s": q.period_s, "period_stderr_s": q.period_stderr_s,
                        "events": q.events, "rate_s_per_day": q.rate_s_per_day,
                        "rate_stderr_s_per_day": q.rate_stderr_s_per_day,
                        "model_rate_s_per_day": q.model_rate_s_per_day} for q in pa.points],
            "differences": [{"a": d.a, "b": d.b, "difference_s_per_day": d.difference_s_per_day,
                             "stderr_s_per_day": d.stderr_s_per_day,
                             "model_s_per_day": d.model_s_per_day} for d in pa.differences],
            "largest": None if big is None else {"a": big.a, "b": big.b,
                                                  "difference_s_per_day": big.difference_s_per_day,
                                                  "stderr_s_per_day": big.stderr_s_per_day},
        }

    def _iso_json(self) -> dict | None:
        iso = self.iso
        if iso is None:
            return None
        return {
            "slope_s_per_day_per_percent": iso.paper.slope,
            "slope_stderr": iso.paper.slope_stderr,
            "residual_rms_s_per_day": iso.paper.residual_rms,
            "slope_e0_s_per_day_per_percent": iso.e0.slope,
            "slope_e0_stderr": iso.e0.slope_stderr,
            "residual_e0_rms_s_per_day": iso.e0.residual_rms,
            "headline": "slope_e0_s_per_day_per_percent",
            "chi2_dof": iso.paper.chi2_dof,
            "chi2_dof_e0": iso.e0.chi2_dof,
            "slope_stderr_scaled": iso.paper.scaled,
            "slope_e0_stderr_scaled": iso.e0.scaled,
            "intercept_e0_s_per_day": iso.e0.intercept,
            "intercept_s_per_day": iso.paper.intercept,
            "between_point_e0_s_per_day": iso.e0.between,
            "between_point_s_per_day": iso.paper.between,
            "between_point_factor_e0": iso.e0.point_factor,
            "coverage_95_e0": iso.e0.coverage_95,
            "coverage_95": iso.paper.coverage_95,
            "dof_e0": iso.e0.dof,
            "dof": iso.paper.dof,
            "fitted": "off_nominal" if iso.off_nominal else "all",
            "points": [{"current_a": s.current_a, "set_current_a": s.set_current_a,
                        "energy_percent": s.energy_percent,
                        "energy_percent_e0": s.energy_percent_e0,
                        "rate_s_per_day": s.rate_s_per_day,
                        "rate_stderr_s_per_day": float(err),
                        "period_s": s.period_s, "period_stderr_s": s.period_stderr_s,
                        "period_stderr_white_s": s.period_stderr_white_s,
                        "events": s.events, "nominal": bool(s.nominal),
                        "temperature_c": s.temperature_c,
                        "period_uncorrected_s": s.period_uncorrected_s,
                        "compliance": bool(s.compliance)}
                       for s, err in zip(iso.segments, iso.rate_stderr)],
            "model": self.prediction,
        }

    @staticmethod
    def isochronism_lines(j: dict) -> list[str]:
        iso = j["isochronism"]
        if not iso:
            return []

        def scaled(fit):
            flag, between = (iso.get(f"slope{fit}_stderr_scaled"),
                             iso.get(f"between_point{fit}_s_per_day"))
            return (f", error widened by a between-point scatter of {num(between, '.4f')} "
                    "s/day" if flag else "")

        lines = [f"isochronism    slope {num(iso.get('slope_e0_s_per_day_per_percent'), '+.4f')}"
                 f" +- {num(iso.get('slope_e0_stderr'), '.2g')} s/day per % of 100 dE/E0 "
                 f"(maintaining torque against the nominal; chi2/dof "
                 f"{num(iso.get('chi2_dof_e0'), '.3g')}, rms residual "
                 f"{num(iso.get('residual_e0_rms_s_per_day'), '.4f')} s/day"
                 f"{scaled('_e0')})",
                 f"               slope {num(iso['slope_s_per_day_per_percent'], '+.4f')} +- "
                 f"{num(iso['slope_stderr'], '.2g')} against the paper's 100 dE/E (chi2/dof "
                 f"{num(iso.get('chi2_dof'), '.3g')}, rms residual "
                 f"{num(iso.get('residual_rms_s_per_day'), '.4f')} s/day"
                 f"{scaled('')})"]
        model = iso.get("model") or [None] * len(iso["points"])
        for pt, m in zip(iso["points"], model):
            extra = f"   model {num(m['rate_s_per_day'], '+8.3f')} s/day" if m else ""
            flag = " (nominal)" if pt["nominal"] else ""
            flag += " COMPLIANCE" if pt["compliance"] else ""
            lines.append(f"  {num(pt['current_a'], '7.2f', 1e3)} mA  dE/E0 "
                         f"{num(pt.get('energy_percent_e0'), '+7.2f')} %  dE/E "
                         f"{num(pt['energy_percent'], '+7.2f')} %  rate "
                         f"{num(pt['rate_s_per_day'], '+8.4f')} +- "
                         f"{num(pt.get('rate_stderr_s_per_day'), '.4f')} s/day{extra}{flag}")
        return lines

    @staticmethod
    def positions_lines(j: dict) -> list[str]:
        pos = j.get("positions")
        if not pos:
            return []
        lines = [f"positions      rate against {pos['reference']} (s/day, + = slow), each "
                 "from its segments after the turn's settle:"]
        for q in pos["points"]:
            m = q.get("model_rate_s_per_day")
            model = f"   model {m:+9.3f}" if m is not None else ""
            lines.append(f"  {q['position']:<10} {q['class'] or '':<10} T* "
                         f"{num(q['period_s'], '.7f', 1e3)} ms +- "
                         f"{num(q['period_stderr_s'], '.2f', 1e9)} ns   rate "
                         f"{num(q['rate_s_per_day'], '+9.3f')} +- "
                         f"{num(q['rate_stderr_s_per_day'], '.3f')}{model}")
        big = pos.get("largest")
        if big:
            lines.append(f"               largest difference {big['b']} - {big['a']}: "
                         f"{num(big['difference_s_per_day'], '+.3f')} +- "
                         f"{num(big['stderr_s_per_day'], '.3f')} s/day")
        return lines


def points_stage(run: RunData, seg: SegmentsStage, tb: Timebase, model: NoiseModel | None,
                 undithered: bool, dither: float, count_hz: float, thermal: ThermalFit | None,
                 predict: bool) -> PointsStage:
    """Each segment's uncertainty, then the positions table or the isochronism."""
    notes: list[str] = []
    if not seg.stepped:
        return PointsStage(None, None, seg.prediction, notes)
    segs, moved, sweep = seg.segments, seg.moved, seg.sweep
    if thermal is not None:
        correct_segments(segs, run, thermal)
        notes.append(f"{'position program' if moved else 'sweep'}: each segment's T* is "
                     f"corrected to {thermal.reference_c:.2f} C with the fitted coefficient "
                     f"{thermal.coefficient:+.3f} s/day/K before the "
                     f"{'positions are compared' if moved else 'isochronism fit'}")
    for sg in segs:
        # one noise model for every point, the steady segment's (a segment's own, from
        # a few thousand passages, names its noises by chance and its errors spread),
        # under the tick with each segment's own rounding for its white PM. The wander between
        # segments is in neither: the isochronism's line carries it (its random
        # effects), a position program its repeated visits (below)
        if undithered:
            u = segment_rounding_uncertainty(sg.pieces, sg.period_stderr_white_s,
                                             sg.period_s, count_hz, dither)
            if model is not None:
                # the frequency noises the steady segment shows, beside the rounding:
                # near half a tick of timing noise (the lab profile) the oscillator's
                # own white FM is most of a point's error, and the rounding alone
                # left the slope of 16 such sweeps at std z 1.8
                u = with_rounding(period_uncertainty(sg.pieces, sg.period_stderr_white_s,
                                                     model), u.stderr**2, "T* uncertainty")
        elif model is not None:
            u = period_uncertainty(sg.pieces, sg.period_stderr_white_s, model)
        else:
            u = pieces_uncertainty(sg.pieces, sg.period_s, sg.period_stderr_white_s)
        se = max(u.stderr, sg.period_stderr_white_s)  # never below its white figure
        if thermal is not None and np.isfinite(sg.temperature_c):
            # the correction's own error: the coefficient's, times the distance from
            # the reference temperature (s/day per K x K -> fractional -> s)
            dt = abs(sg.temperature_c - thermal.reference_c)
            se = float(np.hypot(se, thermal.coefficient_u.stderr * dt / SECONDS_PER_DAY
                                * sg.period_s))
        if tb.referenced:
            se = float(np.hypot(se, tb.reference_stderr(
                sg.pieces, period_weight_coefficients(sg.pieces))))
        sg.period_stderr_s = se
    positions = None
    if moved:
        _wander_between_segments(segs, seg.positions, notes, lambda sg: (
            segment_unseen_variance(sg.pieces, sg.period_stderr_white_s, sg.period_s,
                                    count_hz, undithered, model)))
        positions = _by_position(run, segs, seg.positions, predict, notes)
    iso = isochronism(segs) if sweep and not moved else None
    if iso is not None and sum(r.nominal for r in iso.segments) < 2:
        first = iso.segments[0]
        notes.append(f"sweep: one segment at its reference current ({first.set_current_a * 1e3:g} "
                     "mA, the first): without a second (acquire brackets the levels with the "
                     "nominal current unless --no-brackets), a drift of the oscillator over the "
                     "sweep is in the rates and the slope")
    if sweep and moved:
        notes.append("a sweep in several positions: the isochronism is not fitted across "
                     "positions (the rate of each position is in the positions table)")
    for name, fit in (() if iso is None else
                      (("100 dE/E0", iso.e0), ("the paper's 100 dE/E", iso.paper))):
        if fit.scaled:
            notes.append(f"isochronism against {name}: the points scatter beyond their "
                         f"errors (chi2/dof {fit.chi2_dof:.3g}): a between-point scatter "
                         f"of {fit.between:.3g} s/day (the oscillator's wander between "
                         "segments, a bend of the curve) widens the slope's error; "
                         f"estimated from {fit.dof} degree(s) of freedom, a 95 % interval "
                         f"is {fit.coverage_95:.2f} times it"
                         + ("" if fit is not iso.e0 else
                            f"; each point's error holds it times "
                            f"{np.sqrt(fit.point_factor):.3g} (its variance times "
                            f"{fit.point_factor:.3g} for so few degrees of freedom)"))
        elif fit.errors_too_large:
            notes.append(f"isochronism against {name}: the points scatter far less than "
                         f"their errors (chi2/dof {fit.chi2_dof:.3g}, less than one fit in "
                         f"{round(1 / LOW_CHI2_P):d} would give by chance): their errors, "
                         "and the slope's, are likely upper bounds"
                         + ("" if undithered and not moved else
                            " (a noise model read from one segment serves every point)"))
    return PointsStage(iso, positions, seg.prediction, notes)


def _wander_between_segments(segs, positions: list[str], notes: list[str], unseen) -> None:
    """Each segment's period_stderr_s with the wander between the segments of a position
    program, which no segment's own error holds (the oscillator's rate walks while the
    bench is turned): measured from the positions visited more than once where there are
    any, else bounded by ``unseen(segment)``, the T* variance (s^2) of the white FM the
    segment's own variances cannot exclude."""
    from sphbench.analysis.positions import between_segment_variance

    errors = np.array([s.period_stderr_s for s in segs])
    # a visit again is the same position at the same drive (a sweep in several positions
    # visits each at several energies, which differ by the isochronism, not by a wander)
    visits = [f"{p} {s.set_current_a:.6g}" for p, s in zip(positions, segs)]
    tau2, dof = between_segment_variance(np.array([s.period_s for s in segs]), errors, visits)
    if dof:
        # read from a few visits, tau^2 is as often low as high, and a low one under-quotes:
        # scaled as a noise level read from few taus is, by nu / (nu - 2) (the mean of
        # nu / chi2; at most MAX_LEVEL_FACTOR, which also serves one or two dof)
        factor = few_dof_factor(dof)
        for s in segs:
            s.period_stderr_s = float(np.sqrt(s.period_stderr_s**2 + factor * tau2))
        t = float(np.sqrt(tau2))
        notes.append(f"position program: the wander between segments, from the positions "
                     f"visited more than once ({dof} degree(s) of freedom), is "
                     f"{t * SECONDS_PER_DAY / segs[0].period_s:.3g} s/day ({t:.3g} s in T*), "
                     f"added to every segment's T* times {factor:.2g} (random effects, its "
                     "few degrees of freedom allowed for)")
        return
    for s in segs:
        v = unseen(s)
        if np.isfinite(v) and v > 0:
            s.period_stderr_s = float(np.sqrt(s.period_stderr_s**2 + v))
    notes.append("position program: no position is visited twice, so the wander between "
                 "segments is not measured; each segment's T* carries the largest white FM "
                 "its own variances allow (a rate walk slower than a segment shows in none "
                 "of them). Visit a position again (the first at the end: i-up,i-down,k-up,"
                 "i-up) to measure it")


def _by_position(run: RunData, segs, seg_positions: list[str], predict: bool,
                 notes: list[str]) -> PositionAnalysis:
    """The positions table of a position program, with the model's rates for a simulated
    run."""
    periods = None
    names = list(dict.fromkeys(seg_positions))
    if predict and run.attrs.get("sim_params"):
        try:
            periods = model_periods(json.loads(run.attrs["sim_params"]), names,
                                    float(np.median([sg.current_a for sg in segs])))
        except (ValueError, TypeError, AttributeError, KeyError):
            notes.append("sim_params is not the table of parameters sphbench writes: no "
                         "model prediction for the positions")
    out = by_position(segs, seg_positions, periods)
    notes.append(f"position program: {len(names)} positions, rates against "
                 f"{out.reference}; each position's segments from the settle after the "
                 "operator's confirmation of the turn")
    return out
