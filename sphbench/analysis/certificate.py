"""``sphbench certificate``: a chronometer-style test report (ISO 3159, COSC) from runs across
days, positions and temperatures.

The runs are cut into test days (``day_s``, 24 h by the standard) within each segment,
from its settle on; each day gets the oscillator's daily rate, in the chronometer's sign
(gain positive: r = -86400 (T - T_nom) / T s/day for the day's T* against the clock's
nominal period T_nom) with its standard uncertainty under the run's noise model. The days
are then taken as the standard takes them (docs/certificate.md):

- position days: the days at the reference temperature (23 C) before any thermal day, in
  each position the first two (the standard: days 1-10, two in each of five positions);
- thermal days: the first day at least THERMAL_STEP_K colder than the reference and the
  first warmer (the standard: 8 and 38 C); without them the thermal variation comes from
  the runs' measured thermal coefficient, and the report says so;
- the resumption day: the last day at the reference temperature after the thermal days
  (the standard: day 15).

Seven criteria follow, each with its uncertainty (from the days' by linear propagation;
for a maximum, that of the pair it picks) and a pass/fail against limits (COSC's for
movements over 20 mm by default; a TOML file replaces any of them).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sphbench.ground.errors import AnalysisError, ConfigError
from sphbench.ground.quantities import SECONDS_PER_DAY, daily_rate

DAY_S = 86400.0
REFERENCE_C = 23.0
THERMAL_STEP_K = 5.0  # a day this much colder or warmer than the reference is a thermal day
MIN_DAY_FRACTION = 0.5  # a day with less than this share of its length fitted is dropped
# COSC, movements over 20 mm (s/day; thermal in s/day per K): (low, high)
COSC_LIMITS: dict[str, tuple[float, float]] = {
    "mean_daily_rate": (-4.0, 6.0),
    "mean_variation": (0.0, 2.0),
    "greatest_variation": (0.0, 5.0),
    "vertical_minus_horizontal": (-6.0, 8.0),
    "largest_variation": (0.0, 10.0),
    "thermal_variation": (-0.6, 0.6),
    "rate_resumption": (-5.0, 5.0),
}
TITLES = {
    "mean_daily_rate": "mean daily rate (position days)",
    "mean_variation": "mean variation in rates",
    "greatest_variation": "greatest variation in rates",
    "vertical_minus_horizontal": "difference between horizontal and vertical positions (D)",
    "largest_variation": "largest variation in rates (P)",
    "thermal_variation": "thermal variation (s/day per K)",
    "rate_resumption": "rate resumption (R)",
}


@dataclass
class Day:
    """One test day: the run file, the segment's position and its class, the mean lab
    temperature (C), when it starts (UTC ISO text of the run's start plus the day's offset,
    and counter hours into the run), the passages, T* (s) and the daily rate (s/day, gain
    positive) with its standard uncertainty."""

    file: str
    position: str
    position_class: str | None
    temperature_c: float
    start_h: float
    passages: int
    period_s: float
    period_stderr_s: float
    rate_s_per_day: float = float("nan")
    rate_stderr_s_per_day: float = float("nan")
    order: int = 0
    role: str = ""


@dataclass
class Criterion:
    """One criterion: its value (s/day, or s/day per K) with its standard uncertainty, the
    limits, pass/fail (None: not determined), and how it was computed."""

    name: str
    title: str
    value: float | None
    stderr: float | None
    limits: tuple[float, float]
    passed: bool | None
    basis: str


@dataclass
class Certificate:
    days: list[Day]
    criteria: list[Criterion]
    nominal_period_s: float | None
    day_s: float
    reference_c: float
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool | None:
        """True when every criterion passed, False when one failed, None when one is
        undetermined and none failed."""
        states = [c.passed for c in self.criteria]
        if any(s is False for s in states):
            return False
        return None if any(s is None for s in states) else True

    def as_dict(self) -> dict:
        return {"passed": self.passed, "nominal_period_s": self.nominal_period_s,
                "day_s": self.day_s, "reference_c": self.reference_c,
                "rate_sign": "gain positive: -86400 (T - T_nom) / T s/day",
                "criteria": [asdict(c) for c in self.criteria],
                "days": [asdict(d) for d in self.days], "notes": self.notes}


def load_limits(path: Path | None) -> dict[str, tuple[float, float]]:
    """COSC's limits, with any of them replaced from a TOML file (``name = [low, high]``);
    ConfigError naming a bad entry."""
    limits = dict(COSC_LIMITS)
    if path is None:
        return limits
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--limits {path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"--limits {path}: not a TOML file ({exc})") from None
    for name, value in data.items():
        if name not in COSC_LIMITS:
            raise ConfigError(f"--limits {path}: unknown criterion {name!r}; known: "
                              + ", ".join(COSC_LIMITS))
        if (not isinstance(value, list) or len(value) != 2
                or not all(isinstance(v, int | float) and math.isfinite(v) for v in value)
                or value[0] > value[1]):
            raise ConfigError(f"--limits {path}: {name} must be [low, high] in s/day, low <= high")
        limits[name] = (float(value[0]), float(value[1]))
    return limits


def days_of(analysis, day_s: float, nominal: float | None) -> list[Day]:
    """The test days of one analysed run (sphbench.analysis.pipeline.Analysis): every segment (or the
    whole run when it has none) cut into ``day_s`` windows from its settle on."""
    from sphbench.analysis.chronometry import period_and_white_stderr
    from sphbench.analysis.estimates import period_uncertainty
    from sphbench.analysis.temperature import mean_temperature, readings_of
    from sphbench.sim.model.positions import position_class

    run = analysis.run
    f = run.frequency_hz
    segments = []
    seg_table = run.segments
    if analysis.segments:
        for sg in analysis.segments:
            pos = str(seg_table["position"][sg.index]) if seg_table is not None else ""
            segments.append((pos, sg.pieces))
    else:
        pos = str(run.attrs.get("position") or "")
        segments.append((pos, analysis.chrono.pieces))
    out = []
    for pos, pieces in segments:
        pieces = [q for q in pieces if q.t.size >= 3]
        if not pieces:
            continue
        starts = [q.t_origin_tick / f + q.t[0] for q in pieces]
        t0 = min(starts)
        span = max(q.t_origin_tick / f + q.t[-1] for q in pieces) - t0
        for k in range(int(span // day_s) + 1):
            lo, hi = t0 + k * day_s, t0 + (k + 1) * day_s
            sub = []
            for q in pieces:
                abs_t = q.t_origin_tick / f + q.t
                sel = (abs_t >= lo) & (abs_t < hi)
                if np.count_nonzero(sel) >= 3:
                    sub.append(type(q)(q.t[sel], q.i[sel], q.t_origin_tick, q.session))
            fitted = sum(float(q.t[-1] - q.t[0]) for q in sub)
            if fitted < MIN_DAY_FRACTION * day_s:
                continue
            period, white = period_and_white_stderr(sub)
            se = white
            if analysis.noise is not None:
                se = max(period_uncertainty(sub, white, analysis.noise).stderr, white)
            rd = readings_of(run, sub, [q.session for q in sub]) if run.environment is not None else None
            temp = mean_temperature(sub, rd) if rd is not None else float("nan")
            out.append(Day(str(run.path), pos, position_class(pos) if pos else None,
                           float(temp), lo / 3600.0, int(sum(q.t.size for q in sub)),
                           float(period), float(se)))
    for d in out:
        if nominal is not None:
            d.rate_s_per_day = float(-daily_rate(d.period_s, nominal))  # gain positive
            d.rate_stderr_s_per_day = float(SECONDS_PER_DAY * d.period_stderr_s * nominal
                                            / d.period_s**2)
    return out


def _criterion(name: str, value: float | None, stderr: float | None, limits: dict,
               basis: str) -> Criterion:
    lo, hi = limits[name]
    passed = None
    if value is not None and math.isfinite(value):
        passed = bool(lo <= value <= hi)
    return Criterion(name, TITLES[name], value, stderr, (lo, hi), passed, basis)


def certify(days: list[Day], limits: dict, nominal: float | None, day_s: float,
            reference_c: float = REFERENCE_C, thermal_coefficients: list[tuple] | None = None
            ) -> Certificate:
    """The seven criteria from ``days`` (in the order they were recorded)."""
    if not days:
        raise AnalysisError("no test day in the runs: each needs at least half a day "
                            f"({MIN_DAY_FRACTION * day_s / 3600:g} h) of fitted passages in one "
                            "segment (--day sets the day's length)")
    cert = Certificate(days, [], nominal, day_s, reference_c)
    if nominal is None:
        # rates against the position days' mean period: every criterion but the mean
        # daily rate is a difference of rates, the same to a part in 1e6
        cert.notes.append("no --nominal-period: the daily rates are against the mean period "
                          "of the position days, so the mean daily rate is not determined")
    for k, d in enumerate(days):
        d.order = k + 1
    at_ref = [d for d in days if not (abs(d.temperature_c - reference_c) > THERMAL_STEP_K)]
    cold = [d for d in days if d.temperature_c < reference_c - THERMAL_STEP_K]
    warm = [d for d in days if d.temperature_c > reference_c + THERMAL_STEP_K]
    first_thermal = min((d.order for d in cold + warm), default=None)
    before = [d for d in at_ref if first_thermal is None or d.order < first_thermal]
    position_days: list[Day] = []
    by_pos: dict[str, list[Day]] = {}
    for d in before:
        mine = by_pos.setdefault(d.position, [])
        if len(mine) < 2:
            mine.append(d)
            position_days.append(d)
            d.role = "position"
    if nominal is None and position_days:
        ref = float(np.mean([d.period_s for d in position_days]))
        for d in days:
            d.rate_s_per_day = float(-SECONDS_PER_DAY * (d.period_s - ref) / d.period_s)
            d.rate_stderr_s_per_day = float(SECONDS_PER_DAY * d.period_stderr_s * ref
                                            / d.period_s**2)
    r = {id(d): d.rate_s_per_day for d in days}
    u = {id(d): d.rate_stderr_s_per_day for d in days}
    crit = []
    n = len(position_days)
    if n:
        mean = float(np.mean([r[id(d)] for d in position_days]))
        se = float(np.sqrt(sum(u[id(d)] ** 2 for d in position_days)) / n)
        crit.append(_criterion("mean_daily_rate", mean if nominal is not None else None,
                               se if nominal is not None else None, limits,
                               f"mean of the {n} position days' rates"))
    else:
        crit.append(_criterion("mean_daily_rate", None, None, limits, "no position day"))
    pairs = [(p, ds) for p, ds in by_pos.items() if len(ds) == 2]
    if pairs:
        var = [(abs(r[id(a)] - r[id(b)]), math.hypot(u[id(a)], u[id(b)]), p) for p, (a, b) in pairs]
        crit.append(_criterion("mean_variation", float(np.mean([v for v, _, _ in var])),
                               float(np.sqrt(sum(s * s for _, s, _ in var)) / len(var)), limits,
                               f"mean over {len(var)} position(s) of |r1 - r2|, their two days"))
        big = max(var)
        crit.append(_criterion("greatest_variation", big[0], big[1], limits,
                               f"|r1 - r2| in position {big[2]}, the largest"))
    else:
        for name in ("mean_variation", "greatest_variation"):
            crit.append(_criterion(name, None, None, limits, "no position with two days"))
    hor = [d for d in position_days if d.position_class == "horizontal"]
    ver = [d for d in position_days if d.position_class == "vertical"]
    if hor and ver:
        # ISO 3159's D: the vertical positions' mean rate minus the horizontal ones'
        mh, mv = np.mean([r[id(d)] for d in hor]), np.mean([r[id(d)] for d in ver])
        se = math.hypot(np.sqrt(sum(u[id(d)] ** 2 for d in hor)) / len(hor),
                        np.sqrt(sum(u[id(d)] ** 2 for d in ver)) / len(ver))
        crit.append(_criterion("vertical_minus_horizontal", float(mv - mh), float(se), limits,
                               f"mean of {len(ver)} vertical day(s) ("
                               f"{', '.join(sorted({d.position for d in ver}))}) minus mean of "
                               f"{len(hor)} horizontal ({', '.join(sorted({d.position for d in hor}))})"))
    else:
        crit.append(_criterion("vertical_minus_horizontal", None, None, limits,
                               "needs position days in both a horizontal position (primary axis "
                               "vertical) and a vertical one"))
    if n >= 2:
        # ISO 3159's P: the largest departure of a position day's rate from their mean
        mean_r = float(np.mean([r[id(d)] for d in position_days]))
        far = max(position_days, key=lambda d: abs(r[id(d)] - mean_r))
        # the day's own error and, through the mean, every position day's
        var = sum(((1.0 if d is far else 0.0) - 1.0 / n) ** 2 * u[id(d)] ** 2
                  for d in position_days)
        crit.append(_criterion("largest_variation", abs(r[id(far)] - mean_r), math.sqrt(var),
                               limits, f"|rate of day {far.order} ({far.position}) - the mean "
                               f"daily rate of the {n} position days|, the largest"))
    else:
        crit.append(_criterion("largest_variation", None, None, limits, "fewer than 2 position days"))
    if cold and warm:
        c, w = cold[0], warm[0]
        c.role, w.role = "cold", "warm"
        dt = w.temperature_c - c.temperature_c
        crit.append(_criterion("thermal_variation", (r[id(w)] - r[id(c)]) / dt,
                               math.hypot(u[id(w)], u[id(c)]) / dt, limits,
                               f"(day {w.order} at {w.temperature_c:.1f} C minus day {c.order} at "
                               f"{c.temperature_c:.1f} C) / {dt:.1f} K, from the temperature legs"))
    elif thermal_coefficients:
        # the runs' own fitted coefficients, in the chronometer's sign, weighted
        vals = np.array([-k for k, _ in thermal_coefficients])
        ses = np.array([s for _, s in thermal_coefficients])
        w = 1.0 / ses**2
        crit.append(_criterion("thermal_variation", float(np.sum(w * vals) / w.sum()),
                               float(1.0 / np.sqrt(w.sum())), limits,
                               "from the runs' measured thermal coefficient (no temperature "
                               "legs colder and warmer than the reference)"))
    else:
        crit.append(_criterion("thermal_variation", None, None, limits,
                               "no temperature legs and no thermal coefficient in the runs"))
    after = [d for d in at_ref if first_thermal is not None and d.order > first_thermal]
    if after and len(position_days) >= 2:
        last = after[-1]
        last.role = "resumption"
        first_two = position_days[:2]
        m = float(np.mean([r[id(d)] for d in first_two]))
        se = math.hypot(float(np.sqrt(sum(u[id(d)] ** 2 for d in first_two)) / 2), u[id(last)])
        crit.append(_criterion("rate_resumption", r[id(last)] - m, se, limits,
                               f"day {last.order}, after the thermal days, minus the mean of days "
                               f"{first_two[0].order} and {first_two[1].order}"))
    else:
        crit.append(_criterion("rate_resumption", None, None, limits,
                               "needs a day at the reference temperature after the thermal days"))
    cert.criteria = crit
    for d in days:
        if not d.role:
            d.role = "unused"
    return cert


def certificate(paths: list[Path], day_s: float = DAY_S, nominal: float | None = None,
                limits_path: Path | None = None, reference_c: float = REFERENCE_C) -> Certificate:
    """The certificate of the run files ``paths``, in the order they were recorded (by
    their start_utc attribute)."""
    from sphbench.analysis.pipeline import analyze_run

    if not (day_s > 0 and math.isfinite(day_s)):
        raise ConfigError(f"--day {day_s:g} s: must be a positive time")
    if nominal is not None and not (nominal > 0 and math.isfinite(nominal)):
        raise ConfigError(f"--nominal-period {nominal!r}: must be a positive number of seconds")
    limits = load_limits(limits_path)
    analyses = [analyze_run(Path(p), with_stability=False, predict=False) for p in paths]
    analyses.sort(key=lambda a: str(a.run.attrs.get("start_utc") or ""))
    days: list[Day] = []
    coefficients = []
    without = []  # (run, why) of every run that gives no test day
    for a in analyses:
        mine = days_of(a, day_s, nominal)
        if not mine:
            without.append((a.run.path.name, _why_no_day(a, day_s)))
        days += mine
        if a.thermal is not None:
            coefficients.append((a.thermal.coefficient, a.thermal.coefficient_u.stderr))
    if not days:
        raise AnalysisError("no test day in the runs: " + "; ".join(f"{n}: {w}" for n, w in without))
    cert = certify(days, limits, nominal, day_s, reference_c, coefficients)
    for name, why in without:
        cert.notes.append(f"{name}: no test day ({why}); it is not in the certificate")
    if day_s != DAY_S:
        cert.notes.append(f"test days of {day_s / 3600:g} h, not the standard's 24 h")
    return cert


def _why_no_day(analysis, day_s: float) -> str:
    """Why a run gives no test day: its longest segment's fitted span against the least."""
    groups = [sg.pieces for sg in analysis.segments] if analysis.segments else [analysis.chrono.pieces]
    longest = max((sum(float(q.t[-1] - q.t[0]) for q in g if q.t.size >= 3) for g in groups),
                  default=0.0)
    return (f"its longest segment has {longest / 3600:.2f} h of fitted passages, a test day needs "
            f"{MIN_DAY_FRACTION * day_s / 3600:g} h (--day sets the day's length)")


def format_certificate(c: Certificate) -> str:
    wr = max([len("role")] + [len(d.role) for d in c.days])
    wp = max([len("position")] + [len(d.position or "-") for d in c.days])
    wc = max([len("class")] + [len(d.position_class or "") for d in c.days])
    lines = [f"chronometer test (ISO 3159 / COSC criteria), {len(c.days)} test day(s) of "
             f"{c.day_s / 3600:g} h; rates gain positive (+ = fast), s/day",
             f"  day  {'role':<{wr}}  {'position':<{wp}}  {'class':<{wc}}  temp C  "
             "rate (s/day, + = fast)"]
    for d in c.days:
        lines.append(f"  {d.order:3d}  {d.role:<{wr}}  {d.position or '-':<{wp}}  "
                     f"{d.position_class or '':<{wc}}  {d.temperature_c:6.2f}  "
                     f"{d.rate_s_per_day:+9.3f} +- {d.rate_stderr_s_per_day:.3f}")
    values = ["n/a" if k.value is None else f"{k.value:+.3f} +- {k.stderr:.3f}" for k in c.criteria]
    bounds = [f"{k.limits[0]:+g} .. {k.limits[1]:+g}" for k in c.criteria]
    wt = max(len("criterion"), *(len(k.title) for k in c.criteria))
    wv = max(len("value"), *(len(v) for v in values))
    wl = max(len("limits"), *(len(b) for b in bounds))
    lines.append(f"  {'criterion':<{wt}}  {'value':<{wv}}  {'limits':<{wl}}  result")
    for k, value, bound in zip(c.criteria, values, bounds):
        result = {True: "pass", False: "FAIL", None: "not determined"}[k.passed]
        lines.append(f"  {k.title:<{wt}}  {value:<{wv}}  {bound:<{wl}}  {result}")
        lines.append(f"      {k.basis}")
    overall = {True: "PASS", False: "FAIL", None: "NOT DETERMINED"}[c.passed]
    lines.append(f"  overall: {overall}")
    for n in c.notes:
        lines.append(f"  note: {n}")
    return "\n".join(lines)


def write_html(c: Certificate, path: Path) -> None:
    """One self-contained page: the days and the criteria with pass/fail."""
    import html

    e = html.escape
    rows = "".join(
        f"<tr><td>{d.order}</td><td>{e(d.role)}</td><td>{e(d.position or '-')}</td>"
        f"<td>{e(d.position_class or '')}</td><td>{d.temperature_c:.2f}</td>"
        f"<td>{d.rate_s_per_day:+.3f} ± {d.rate_stderr_s_per_day:.3f}</td>"
        f"<td>{e(Path(d.file).name)}</td></tr>" for d in c.days)
    crit = "".join(
        f"<tr class='{ {True: 'pass', False: 'fail', None: 'nd'}[k.passed] }'><td>{e(k.title)}</td>"
        f"<td>{'n/a' if k.value is None else f'{k.value:+.3f} ± {k.stderr:.3f}'}</td>"
        f"<td>{k.limits[0]:+g} … {k.limits[1]:+g}</td>"
        f"<td>{ {True: 'pass', False: 'FAIL', None: 'not determined'}[k.passed] }</td>"
        f"<td>{e(k.basis)}</td></tr>" for k in c.criteria)
    overall = {True: "PASS", False: "FAIL", None: "NOT DETERMINED"}[c.passed]
    notes = "".join(f"<li>{e(n)}</li>" for n in c.notes)
    page = f"""<!doctype html><html lang="en"><head><meta charset="utf-8">
<title>sphbench chronometer certificate</title><style>
body {{ font-family: system-ui, sans-serif; margin: 2em; color: #222; max-width: 70em; }}
table {{ border-collapse: collapse; margin: .6em 0 1.4em 0; }}
td, th {{ border-bottom: 1px solid #ddd; padding: .25em .7em; text-align: left; }}
tr.pass td:nth-child(4) {{ color: #186a18; font-weight: bold; }}
tr.fail td:nth-child(4) {{ color: #b00; font-weight: bold; }}
tr.nd td:nth-child(4) {{ color: #777; }}
.overall {{ font-size: 1.3em; font-weight: bold; }}
</style></head><body>
<h1>Chronometer test report</h1>
<p>ISO 3159 / COSC criteria from {len(c.days)} test day(s) of {c.day_s / 3600:g} h; daily
rates gain positive (s/day), each ± its standard uncertainty; reference temperature
{c.reference_c:g} °C.</p>
<p class="overall">Overall: {overall}</p>
<h2>Criteria</h2><table><tr><th>criterion</th><th>value</th><th>limits</th><th>result</th>
<th>how</th></tr>{crit}</table>
<h2>Test days</h2><table><tr><th>day</th><th>role</th><th>position</th><th>class</th>
<th>temperature (°C)</th><th>rate (s/day)</th><th>run</th></tr>{rows}</table>
<ul>{notes}</ul></body></html>"""
    try:
        Path(path).write_text(page)
    except OSError as exc:
        raise ConfigError(f"--html {path}: cannot write ({exc.strerror})") from None
