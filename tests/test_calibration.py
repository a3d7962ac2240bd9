"""The uncertainties hold on runs of known truth (sphbench.sim.twins.truth), case by case, with
fixed seeds; the full Monte Carlo with more runs is benchmarks/calibration.py, whose table
is in docs/analysis.md (the full table in docs/notes/analysis-record.md). Also: outliers, the
tick's sawtooth, the noise identification's independence of the unit of time, and estimates
from a handful of passages."""

import numpy as np
import pytest

from sphbench.analysis.noise import identify_alpha
from sphbench.analysis.outliers import (
    OUTLIER_SIGMA,
    displacements,
    find_outliers,
    robust_scale,
)
from sphbench.analysis.pipeline import analyze_data
from sphbench.analysis.stability import stability
from sphbench.outputs.results import clean_json, to_json
from sphbench.outputs.summary import format_summary
from sphbench.runfile.reader import RunData
from sphbench.sim.twins.truth import BASE, CATALOGUE, Case, Noise, case_named, known_run

RUNS = 12
# cases whose z the analysis does not yet hold (docs/analysis.md says why)
KNOWN_SHORT = {"random-walk FM, weak"}


def analyse(truth):
    ref = None if truth.reference_ticks is None else (truth.reference_ticks, None)
    return analyze_data(RunData.from_passages(truth.ticks, truth.session, truth.frequency_hz,
                                              reference=ref),
                        with_stability=False, predict=False)


def zs(case: Case, runs: int = RUNS, seed0: int = 1000):
    zp, zt = [], []
    for k in range(runs):
        truth = known_run(case, seed0 + k)
        a = analyse(truth)
        zp.append((a.chrono.period - truth.period_s) / a.period_u.stderr)
        if a.trend_u is not None and a.trend_u.stderr > 0:
            zt.append((a.trend.rate_trend - truth.rate_trend) / a.trend_u.stderr)
    return np.array(zp), np.array(zt)


@pytest.mark.parametrize("case", [c for c in CATALOGUE if c.name not in KNOWN_SHORT],
                         ids=lambda c: c.name)
def test_uncertainties_hold_on_runs_of_known_truth(case):
    zp, zt = zs(case)
    # twelve runs: the std of z of an honest uncertainty lies in 0.55-1.45 with ~95 % odds;
    # with 3-20 passages z has Student's heavy tails (its scatter is itself estimated)
    few = case.n <= 20
    hi, top = (2.0, 6.0) if few else (1.45, 4.0)
    assert 0.45 < np.std(zp) < hi and np.max(np.abs(zp)) < top
    if zt.size:
        assert 0.45 < np.std(zt) < hi and np.max(np.abs(zt)) < top


@pytest.mark.parametrize("name", sorted(KNOWN_SHORT))
def test_known_short_cases_are_still_short(name):
    """A case the analysis does not yet hold: when it starts to, move it to the others."""
    zp, _ = zs(case_named(name))
    assert np.std(zp) > 1.45


def test_a_late_passage_is_flagged_counted_and_left_out():
    truth = known_run(case_named("one passage 5 ms late, middle"), 3)
    a = analyse(truth)
    assert len(a.outliers) == 1
    o = a.outliers[0]
    assert o.cycle == truth.displaced[0] and o.displacement_s == pytest.approx(5e-3, abs=1e-4)
    j = clean_json(to_json(a))
    assert j["outliers"]["count"] == 1 and j["outliers"]["list"][0]["cycle"] == o.cycle
    assert "outlier" in format_summary(j)
    assert j["fitted"] == truth.ticks.size - 1


def test_no_outlier_in_clean_runs_of_every_noise():
    for name in ("white PM", "white FM", "random-walk FM, strong", "flicker FM, strong"):
        for seed in range(3):
            assert analyse(known_run(case_named(name), seed)).outliers == [], name


def test_a_step_of_the_period_is_not_eaten():
    """A drive step, or a knock that changes the amplitude: the period changes at once."""
    rng = np.random.default_rng(5)
    n = 4000
    i = np.arange(n)
    # a step of 1.2 ms in the period: the passage at the step sits 24 robust sigma off the
    # line through its neighbours, far past the threshold; the neighbours' pattern saves it
    period = np.where(i < n // 2, 0.2378, 0.2378 * (1 + 5e-3))
    t = 1.0 + np.concatenate([[0.0], np.cumsum(period[:-1])]) + 20e-6 * rng.standard_normal(n)
    ticks = np.floor(t * 32768).astype(np.int64)
    d = displacements(ticks, i)
    assert np.max(np.abs(d[1:-1])) > 3 * OUTLIER_SIGMA * robust_scale(d[1:-1])
    assert find_outliers(ticks, i).size == 0


def test_outlier_sigma_changes_the_threshold():
    truth = known_run(case_named("one passage 5 ms late, middle"), 4)
    run = RunData.from_passages(truth.ticks, truth.session, truth.frequency_hz)
    assert len(analyze_data(run, predict=False).outliers) == 1
    assert analyze_data(run, predict=False, outlier_sigma=1e6).outliers == []


def test_three_collinear_passages_never_quote_zero():
    ticks = np.array([1000, 1000 + 7792, 1000 + 2 * 7792], dtype=np.int64)
    a = analyze_data(RunData.from_passages(ticks, None, 32768.0), predict=False)
    assert a.period_u.stderr > 0
    # the tick's floor (Sxx = 2) times Student's 84.13 % point for one degree of freedom:
    # the scatter behind a residual the rounding made vanish is known from one residual
    floor = 1 / 32768 / np.sqrt(12) / np.sqrt(2)
    assert a.period_u.stderr == pytest.approx(floor * 1.8373, rel=1e-4)
    assert "tick's floor times Student's factor 1.84" in a.period_u.basis


def test_the_tick_alone_is_a_sawtooth_not_white_noise():
    truth = known_run(case_named("the tick alone"), 2)
    a = analyse(truth)
    assert a.period_u.stderr < 0.3 * a.period_u.white_stderr  # far below the white figure
    assert "sawtooth" in " ".join(a.notes) and "rounding" in a.period_u.basis


def test_noise_type_does_not_depend_on_the_unit_of_time():
    """Pure random-walk FM: the same alpha at tau0 = 1 s (PHASE.DAT's) and 0.2378 s (the
    oscillator's), at every averaging factor, the B1 range included."""
    rng = np.random.default_rng(11)
    y = np.cumsum(rng.standard_normal(2000))
    for tau0 in (1.0, 0.2378):
        x = np.concatenate([[0.0], np.cumsum(y * 1e-9 * tau0)])
        st = stability(x, tau0)
        if tau0 == 1.0:
            first = st.alpha
        else:
            assert np.array_equal(np.isnan(first), np.isnan(st.alpha))
            ok = np.isfinite(first)
            assert st.alpha[ok].tolist() == first[ok].tolist()
    ms = st.m[np.isfinite(st.adev.value)]
    b1_range = ms[x.size // ms < 30]
    assert b1_range.size  # the test reaches the B1 branch
    alpha = identify_alpha(x, b1_range, st.adev.value[: ms.size][x.size // ms < 30],
                           st.mdev.value[: ms.size][x.size // ms < 30], 0.2378)
    assert np.all(alpha[np.isfinite(alpha)] <= -1)  # FM, never PM


def test_truth_generator_levels_are_what_they_say():
    rng = np.random.default_rng(0)
    from sphbench.sim.twins.truth import phase_noise

    x = phase_noise(Noise(white_fm_s=2e-6), 100_000, rng)
    assert np.std(np.diff(x)) == pytest.approx(2e-6, rel=0.02)
    x = phase_noise(Noise(rw_fm_s=1e-9), 100_000, rng)
    assert np.std(np.diff(x, 2)) == pytest.approx(1e-9, rel=0.02)


@pytest.mark.parametrize("level", [{"wpm": 1e-10}, {"wfm": 1e-12}, {"ffm": 1e-14},
                                   {"rwfm": 1e-16}], ids=lambda d: next(iter(d)))
def test_a_noise_models_simulated_phase_has_its_allan_levels(level):
    """noise.simulate_phase, the series behind the calibrated factors, gives each level's
    Allan variance (40 series: within 8 % at four taus)."""
    from sphbench.analysis.noise import NoiseModel, model_variance, simulate_phase
    from sphbench.analysis.stability import oadev

    model = NoiseModel(0.2378, **{"wpm": 0.0, "wfm": 0.0, "ffm": 0.0, "rwfm": 0.0, **level})
    ms = np.array([4, 16, 64, 256])
    x = simulate_phase(model, 20_000, np.random.default_rng(1), 40)
    avar = np.mean([oadev(row, model.tau0, ms) ** 2 for row in x], axis=0)
    assert avar / model_variance(model, ms, "allan") == pytest.approx(np.ones(4), rel=0.08)


def test_the_batched_nnls_is_the_exhaustive_one():
    from itertools import combinations

    from sphbench.analysis.noise import nnls_small

    rng = np.random.default_rng(3)
    m = 2.0 ** np.arange(14)
    basis = np.column_stack([1 / m**2, 1 / m, np.ones_like(m), m])
    for _ in range(200):
        truth = np.array([1e-10, 1e-12, 1e-14, 1e-16]) * rng.uniform(0, 2, 4) * (
            rng.uniform(size=4) > 0.3)
        w = 1.0 / (basis @ np.array([1e-10, 1e-12, 1e-14, 1e-16]))
        a = basis * w[:, None]
        b = (basis @ truth) * np.exp(0.3 * rng.standard_normal(m.size)) * w
        best = min((float(np.sum((b - a[:, list(c)] @ np.linalg.lstsq(a[:, list(c)], b,
                                                                        rcond=None)[0]) ** 2)),
                    c) for k in range(1, 5) for c in combinations(range(4), k)
                   if np.all(np.linalg.lstsq(a[:, list(c)], b, rcond=None)[0] >= 0))[0]
        got = nnls_small(a, b)
        assert np.all(got >= 0)
        assert float(np.sum((b - a @ got) ** 2)) == pytest.approx(best, rel=1e-9)


def test_a_walk_read_from_few_long_taus_gets_its_calibrated_factor():
    """The strong random walk's level rests on a few correlated long taus: the factor on
    its part of T*'s variance comes from simulating the model through the same fit (more
    than the summed edf's nu / (nu - 2), which left std z 1.21, 3 % beyond 3), is the
    same every time, and a model of white noises only gets none."""
    from sphbench.analysis.noise import NoiseModel, few_dof_factor
    from sphbench.analysis.noise_choice import calibrated_factors

    a = analyse(known_run(case_named("random-walk FM, strong"), 0))
    model = a.noise
    assert model.rwfm > 0 and set(model.factors) == {"slope", "trend"}
    assert 1.0 <= model.factors["trend"] <= 5.0
    assert few_dof_factor(model.edf["rwfm"]) < model.factors["slope"] <= 5.0
    again = analyse(known_run(case_named("random-walk FM, strong"), 0))
    assert again.period_u.stderr == a.period_u.stderr
    assert model.level_factor("rwfm", "slope") == model.factors["slope"]
    white = NoiseModel(model.tau0, 1e-10, 1e-12, 0.0, 0.0)
    assert calibrated_factors(white, stability(a.phase, a.trend.period), {"wpm", "wfm"}) == {}


def test_a_white_fm_too_weak_for_a_short_run_to_see_is_bounded_and_said():
    """300 passages of 20 us white PM and a 2 us a cycle walk: the white FM is under the
    white PM at every tau and most of T*'s error; the quoted uncertainty cannot know it,
    the bound with the largest white FM the variances allow covers it, and the summary says
    so where it matters."""
    case = Case("white FM under the white PM, 300 passages", BASE, n=300)
    zb, fired = [], 0
    for seed in range(12):
        truth = known_run(case, 2000 + seed)
        a = analyse(truth)
        assert np.isfinite(a.period_unseen_fm) and a.period_unseen_fm >= a.period_u.stderr
        zb.append((a.chrono.period - truth.period_s) / a.period_unseen_fm)
        fired += any("too short to exclude" in n for n in a.notes)
    assert np.std(zb) < 1.45 and np.max(np.abs(zb)) < 4
    assert fired >= 2
    j = clean_json(to_json(a))
    assert j["period_stderr_unseen_fm_s"] == pytest.approx(a.period_unseen_fm)


def test_a_white_fm_hidden_under_the_tick_is_bounded_and_said():
    """1160 passages of 2 us white PM and a 0.36 us a cycle walk (the simulated bench's
    sizes; a sweep segment's length): the passages are under half a tick and the walk a
    third of one over the run, so the rounded counts carry nothing of it but a few flips;
    the bound takes the variances as the tick's floor, not as measured small."""
    case = Case("white FM under the tick, 1160 passages", Noise(white_pm_s=2e-6,
                                                                 white_fm_s=3.6e-7), n=1160)
    zb, fired = [], 0
    for seed in range(12):
        truth = known_run(case, 3000 + seed)
        a = analyse(truth)
        zb.append((a.chrono.period - truth.period_s) / a.period_unseen_fm)
        fired += any("too short to exclude" in n for n in a.notes)
    assert np.max(np.abs(zb)) < 3
    assert fired >= 8


def test_a_white_fm_under_the_tick_is_not_read_as_white_pm_from_the_long_taus():
    """5000 passages of 2 us white PM and 2 us a cycle of white FM, undithered: the taus the
    tick dominates are left out of the fit, and the three long ones left fell as white PM
    does in one run (seed 48): the model read 20 us of white PM and no white FM, and T* was
    quoted 119 times too small. The shortest tau bounds the white PM (every noise of the
    series is in its variance), and the rest is frequency noise."""
    case = case_named("white FM under the tick, 5000 passages")
    z = []
    for seed in range(40, 52):
        truth = known_run(case, seed)
        a = analyse(truth)
        z.append((a.chrono.period - truth.period_s) / a.period_u.stderr)
        if seed == 48:
            assert "white FM dominates" in a.period_u.basis
    assert np.max(np.abs(z)) < 3 and 0.45 < np.std(z) < 1.45


def test_the_roundings_variance_over_the_phase_is_exact():
    """The variance over a uniform phase of a weighted sum of roundings, from its linear
    pieces, equals a Monte Carlo over 100,000 phases (with weights that sum to zero, as a
    fit's do, and with weights that do not)."""
    from sphbench.analysis.rounding import _sawtooth_variance

    rng = np.random.default_rng(7)
    frac = rng.uniform(size=40)
    for w in (rng.normal(size=40), np.linspace(-1, 1, 40)):
        phi = rng.uniform(size=100_000)[:, None]
        e = (np.floor(frac + phi) - frac - phi) @ w
        assert _sawtooth_variance(frac, w) == pytest.approx(np.var(e), rel=0.02)


def test_white_fm_named_at_one_b1_tau_alone_is_chance_not_admitted():
    """B1 reads white FM by chance at one of the few-point long taus of white PM (a quarter
    of 20,000-passage runs), and a level within the variances' scatter then multiplied T*'s
    error 30-80 times: B1's 0 at one tau alone does not admit it; two B1 taus, one tau of
    the lag-1 method (30 points or more), or R(n)'s 1 do."""
    from types import SimpleNamespace

    from sphbench.analysis.noise_choice import white_fm_named

    m = 2.0 ** np.arange(14)
    pm = np.full(m.size, 2.0)

    def named(at):
        alpha = pm.copy()
        alpha[-1] = np.nan  # the longest tau: too few points
        for k, a in at.items():
            alpha[k] = a
        return white_fm_named(SimpleNamespace(alpha=alpha, m=m, n=20_000))

    assert not named({})
    assert not named({10: 0})  # 19 points: B1
    assert not named({12: 0})
    assert named({10: 0, 12: 0})
    assert named({12: 1})  # R(n)'s flicker PM: where white PM gives way to white FM
    assert named({9: 0})  # 39 points: lag-1
    # fewer than 30 passages: every tau is B1's, and one of them is all there is
    short = SimpleNamespace(alpha=np.array([2.0, 2.0, 0.0, np.nan]), m=m[:4], n=20)
    assert white_fm_named(short)
    # seed 3 of the white PM case: B1 names white FM at m = 2048 alone
    a = analyse(known_run(case_named("white PM"), 3))
    assert a.noise.wfm == 0.0
    assert a.period_u.stderr == pytest.approx(a.chrono.period_stderr, rel=0.05)
    # seed 111 of the 1160 passages: the white FM that is most of T*'s error is named by
    # R(n)'s 1 at m = 128 alone (left out, z was -12)
    truth = known_run(case_named("white FM below the white PM, 1160 passages"), 111)
    a = analyse(truth)
    assert a.noise.wfm > 0
    assert abs(a.chrono.period - truth.period_s) < 3 * a.period_u.stderr


def _identifiability():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "benchmarks" / "identifiability.py"
    spec = importlib.util.spec_from_file_location("identifiability", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_rule_could_hold_the_weak_walk():
    """Why the weak walk is still short (benchmarks/identifiability.py): the most powerful
    test, told every level, at a threshold that fires on half the runs of white FM and
    drift, still misses the walk in more than the 3 % of runs that std z 1.4 allows."""
    ident = _identifiability()
    for lag0, lag1 in ident.covariance_check(50).values():
        assert lag0 == pytest.approx(1, abs=0.04) and lag1 == pytest.approx(1, abs=0.04)
    # 50 runs of each (the benchmark runs 1000): the walk missed in 8 % of these
    lr1, _ = ident.statistics(ident.WALK, 50, 50, 5000)
    lr0 = np.concatenate([ident.statistics(nm, 50, 50, 5000)[0] for nm in ident.NULLS])
    missed = np.mean(lr1 <= np.median(lr0))
    assert missed > 0.03  # 0.2 over 1000 runs (docs/notes/analysis-record.md)
    # and what a rule blind to the drift cannot see of T*'s error is most of it (from every
    # 100th passage: 25.2 times the white noises' variance, as from every 10th or 50th)
    n = case_named(ident.WALK).n
    wpm, wfm, q = ident.walk_levels()
    white, wander = ident.slope_variances(n, wpm, wfm, q)
    unseen = ident.unseen_share(n, 100, wpm, wfm, q)
    assert 20 * white < unseen < white + wander
    assert 0.5 * white < ident.unseen_share(n, 100, wpm, wfm, 0.0) < white
