"""The analysis pipeline on synthetic runs with known answers, and on bad input."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphbench.analysis.pipeline import analyze_run
from sphbench.outputs.results import to_json

from support.cli import run_cli
from support.synthetic import F, passages, write_run


def reference_fit(pieces):
    """Plain numpy: shared slope over pieces, one intercept each, by lstsq on each piece's
    centred data. pieces: list of (cycle index array, time array in s)."""
    x = np.concatenate([i - i.mean() for i, _ in pieces])
    y = np.concatenate([t - t.mean() for _, t in pieces])
    slope = np.linalg.lstsq(x[:, None], y, rcond=None)[0][0]
    residuals = [t - t.mean() - slope * (i - i.mean()) for i, t in pieces]
    span = sum(t[-1] - t[0] for _, t in pieces)
    return slope, [86400.0 / span * r for r in residuals], span


def test_recovers_period_through_missed_double_and_reset(tmp_path):
    n, period = 20000, 0.2304
    a = passages(n, period, seed=1)
    b = passages(8000, period, t0=3.3, seed=2)  # after a reset: counter from near zero
    keep_a = np.ones(n, dtype=bool)
    keep_a[[100, 101, 102, 5000, 12345]] = False  # missed passages
    clean_a_idx = np.flatnonzero(keep_a)
    ta = a[keep_a]
    doubles = np.sort(np.concatenate([ta, ta[[10, 400, 9000]] + 40]))  # double triggers
    ticks = np.concatenate([doubles, b])
    session = np.concatenate([np.zeros(doubles.size, int), np.ones(b.size, int)])
    path = write_run(tmp_path / "syn.h5", ticks, session)
    res = analyze_run(path, with_stability=False)
    ix = res.indexed
    assert ix.missed == 5 and ix.rejected == 3 and len(ix.pieces) == 2
    ref_t, ref_e, span = reference_fit([
        (clean_a_idx.astype(float), (ta - ta[0]) / F),
        (np.arange(b.size, dtype=float), (b - b[0]) / F),
    ])
    ch = res.chrono
    assert ch.period == pytest.approx(ref_t, rel=1e-12)
    assert abs(ch.period - period) < 5 * ch.period_stderr + 1e-9
    # e_i agree to 1e-12 of the run's time scale (86400 s/day over the span)
    for mine, ref in zip(ch.errors_s_per_day, ref_e):
        assert np.max(np.abs(mine - ref)) <= 1e-12 * 86400.0
    j = to_json(res)
    for key in ("events", "missed", "rejected", "pieces", "duration_s", "period_s",
                "period_stderr_s", "frequency_hz", "error_s_per_day",
                "rate_trend_s_per_day_per_day", "isochronism", "adev"):
        assert key in j
    assert j["events"] == ticks.size and j["pieces"] == 2


def test_isochronism_slope_matches_plain_numpy(tmp_path):
    period0, seg_n = 0.2304, 4000
    currents = [0.08, 0.06, 0.07, 0.09, 0.1, 0.08]
    slope_true = -0.6  # s/day per %
    ticks, segments, drive = [], [], []
    t = 1.0
    for c in currents:
        e_pct = 100 * (c - 0.08) / c
        rho = slope_true * e_pct + 0.01 * np.sin(7 * c)
        p = period0 / (1 - rho / 86400)
        seg_t = t + p * np.arange(seg_n)
        tk = np.floor(seg_t * F).astype(np.int64)
        settle = tk[500]
        segments.append((tk[0], tk[-1], c, settle))
        drive += [(x, c, 0.1) for x in tk[::400]]
        ticks.append(tk)
        t = seg_t[-1] + p
    ticks = np.concatenate(ticks)
    path = write_run(tmp_path / "sweep.h5", ticks, segments=segments, drive=drive)
    res = analyze_run(path, with_stability=False)
    iso = res.iso
    # plain numpy: per-segment polyfit after settle, rates, then the linear fit
    periods = []
    for _, end, _, settle in segments:
        sel = (ticks >= settle) & (ticks <= end)
        tt = (ticks[sel] - ticks[sel][0]) / F
        i = np.arange(tt.size, dtype=float)
        periods.append(np.polyfit(i - i.mean(), tt - tt.mean(), 1)[0])
    periods = np.array(periods)
    nominal = np.interp(np.arange(6), [0, 5], periods[[0, 5]])
    rho = 86400 * (periods - nominal) / periods
    tau = 1.07e-3 * np.array(currents)
    epct = 100 * (tau - tau[[0, 5]].mean()) / tau
    # the lines: generalised least squares over the segments off nominal, their rates
    # sharing the errors of the interpolated reference (d rho_k = 86400/T_k (dT_k - (1 - u)
    # dT_first - u dT_last), u = k / 5), with the between-point variance the fit reports
    se = np.array([s.period_stderr_s for s in iso.segments])
    u = np.arange(6) / 5.0
    jac = np.eye(6)
    jac[:, 0] -= 1 - u
    jac[:, 5] -= u
    jac *= (86400 / periods)[:, None]
    cov = (jac * se**2) @ jac.T
    off = slice(1, 5)
    for x, fit in ((epct, iso.paper),
                   (100 * (tau - tau[[0, 5]].mean()) / tau[[0, 5]].mean(), iso.e0)):
        c = cov[off, off] + fit.between**2 * np.eye(4)
        a = np.column_stack([x[off], np.ones(4)])
        ci = np.linalg.inv(c)
        coef = np.linalg.solve(a.T @ ci @ a, a.T @ ci @ rho[off])
        assert fit.slope == pytest.approx(coef[0], rel=1e-9)
        r = rho[off] - a @ coef
        if fit.scaled:  # the between-point variance brings chi2/dof to 1
            assert r @ ci @ r / 2 == pytest.approx(1.0, rel=1e-6)
        assert fit.slope_stderr == pytest.approx(np.sqrt(np.linalg.inv(a.T @ ci @ a)[0, 0]),
                                                 rel=1e-9)
    assert iso.paper.slope == pytest.approx(slope_true, rel=0.02)
    assert [s.period_s for s in iso.segments] == pytest.approx(list(periods), rel=1e-12)


def one_line_error(rc, err, *words):
    assert rc == 3, err  # a data error
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0]


def test_bad_files_are_one_line_errors(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    one_line_error(*run_cli("analyze", text)[::2], "not an HDF5 file")
    one_line_error(*run_cli("analyze", tmp_path / "missing.h5")[::2], "no such file")
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = [1, 2, 3]
    one_line_error(*run_cli("analyze", plain)[::2], "schema")
    newer = write_run(tmp_path / "newer.h5", passages(100))
    with h5py.File(newer, "a") as f:
        f.attrs["schema_version"] = 99
    one_line_error(*run_cli("analyze", newer)[::2], "newer")
    few = write_run(tmp_path / "few.h5", passages(2))
    one_line_error(*run_cli("analyze", few)[::2], "passages")
    tk = passages(1000)
    unsettled = write_run(tmp_path / "unsettled.h5", tk,
                          segments=[(tk[0], tk[499], 0.08, tk[499] + 10),
                                    (tk[500], tk[-1], 0.09, tk[500])])
    one_line_error(*run_cli("analyze", unsettled)[::2], "segment 1", "settling")
    no_kt = write_run(tmp_path / "nokt.h5", tk, kt=None,
                      segments=[(tk[0], tk[499], 0.08, tk[0]), (tk[500], tk[-1], 0.09, tk[500])],
                      drive=[(tk[10], 0.08, 0.1), (tk[600], 0.09, 0.1)])
    one_line_error(*run_cli("analyze", no_kt)[::2], "torque_constant")


def test_import_log_then_analyze_and_export(tmp_path):
    tk = passages(3000) % 2**32
    log = tmp_path / "counter.log"
    log.write_text("# old bench script\n" + "\n".join(f"{j} {v}" for j, v in enumerate(tk)))
    out = tmp_path / "log.h5"
    rc, o, e = run_cli("import", log, "-o", out)
    assert rc == 0, e
    rc, o, e = run_cli("analyze", out, "--json")
    assert rc == 0, e
    j = json.loads(o)
    assert j["events"] == 3000 and j["period_s"] == pytest.approx(0.2304, rel=1e-5)
    rc, o, e = run_cli("export", out, "--csv", tmp_path / "csv")
    assert rc == 0, e
    assert (tmp_path / "csv" / "counter.csv").read_text().startswith("ticks,time_s,seq")
    bad = tmp_path / "bad.log"
    bad.write_text("123\nabc\n")
    one_line_error(*run_cli("import", bad, "-o", tmp_path / "x.h5")[::2], "bad.log:2")


def test_plots_and_report(tmp_path):
    path = write_run(tmp_path / "r.h5", passages(5000))
    rc, o, e = run_cli("analyze", path, "--plots", tmp_path / "p", "--report", tmp_path / "r.html")
    assert rc == 0, e
    names = {p.name for p in (tmp_path / "p").iterdir()}
    assert {"fig28_passages_fit.png", "fig29_time_error.png", "allan_deviation.png",
            "period_histogram.png"} <= names
    html = (tmp_path / "r.html").read_text()
    assert html.count("data:image/png;base64") == len(names)


def test_a_spurious_passage_opening_a_piece_is_the_one_rejected():
    """A double trigger 16 ticks before the first genuine passage: the genuine one stays."""
    from sphbench.analysis.chronometry import chronometry
    from sphbench.analysis.indexing import index_cycles

    tk = passages(4000)
    clean = chronometry(index_cycles(tk), F)
    bounced = np.concatenate([[tk[0] - 16], tk])
    ix = index_cycles(bounced)
    assert ix.rejected == 1 and list(ix.rejected_positions) == [0]
    assert chronometry(ix, F).period == clean.period
    after = np.concatenate([tk[:1], [tk[0] + 16], tk[1:]])  # the bounce after it: also right
    ix = index_cycles(after)
    assert list(ix.rejected_positions) == [1]


def test_energy_against_e0_shows_which_fit_is_linear():
    from pathlib import Path

    j = to_json(analyze_run(Path(__file__).parent.parent / "data_samples" / "sweep.h5",
                            with_stability=False, predict=False))
    iso = j["isochronism"]
    assert iso["slope_e0_s_per_day_per_percent"] == pytest.approx(-0.669, abs=0.002)
    assert iso["residual_e0_rms_s_per_day"] < 0.01 < 1.0 < iso["residual_rms_s_per_day"]
    for pt in iso["points"]:
        e, e0 = pt["energy_percent"] / 100, pt["energy_percent_e0"] / 100
        assert e == pytest.approx(e0 / (1 + e0), abs=1e-12)  # dE/E = (dE/E0) / (1 + dE/E0)
    # the points' errors are the counter's rounding over each segment's phase and the
    # steady segment's frequency noises (0.012-0.015 s/day); the line misses them by
    # 0.0024 s/day, so chi2/dof against dE/E0 is below 1 and no scatter is added: the
    # default profile over-quoted about threefold, so that the lab profile's walk is not
    # under-quoted (docs/notes/analysis-record.md, isochronism). Against the paper's dE/E the points lie
    # on a curve, and that fit's error is widened, which the summary says
    assert iso["chi2_dof_e0"] < 1 and not iso["slope_e0_stderr_scaled"]
    assert iso["between_point_e0_s_per_day"] == 0
    for pt in iso["points"]:
        assert pt["period_stderr_s"] >= pt["period_stderr_white_s"]
        assert 0.005 < pt["rate_stderr_s_per_day"] < 0.05
    said = [n for n in j["notes"] if "between-point scatter" in n]
    assert len(said) == 1 and "the paper's 100 dE/E" in said[0]


def test_a_sweep_never_reports_a_trend_or_stability_across_its_drive_steps():
    from pathlib import Path

    j = to_json(analyze_run(Path(__file__).parent.parent / "data_samples" / "sweep.h5",
                            predict=False))
    assert any(n.startswith("sweep: the rate trend and the stability") for n in j["notes"])
    # across the steps the trend was -1700 s/day per day: the steps, not the oscillator
    assert abs(j["rate_trend_s_per_day_per_day"]) < 100
    assert j["adev"]["tau_s"][-1] < 5 * 60  # one segment of five minutes


def test_the_json_is_the_stages_own_parts_in_the_documented_order():
    """Each stage of the analysis owns its keys (no key is two stages'), and together they
    are the documented top-level keys in their order (sphbench.outputs.results.KEY_ORDER)."""
    from pathlib import Path

    from sphbench.analysis.pipeline import analyze_run
    from sphbench.outputs.results import KEY_ORDER

    a = analyze_run(Path(__file__).parent.parent / "data_samples" / "sweep.h5")
    parts = [a.notes_stage.json(a.run), a.indexing.json(a.run), a.timebase_stage.json(a.period_u),
             a.chronometry_stage.json(), a.segments_stage.json(),
             a.uncertainty_stage.json(a.chrono), a.thermal_stage.json(a.run, True),
             a.points_stage.json()]
    keys = [k for p in parts for k in p]
    assert len(keys) == len(set(keys)) and set(keys) == set(KEY_ORDER)
    assert list(to_json(a)) == list(KEY_ORDER)


def test_the_phase_export_of_a_sweep_says_which_segment_and_takes_another(tmp_path):
    sweep = Path(__file__).parents[1] / "data_samples" / "sweep.h5"
    out = tmp_path / "steady.txt"
    rc, o, e = run_cli("export", sweep, "--phase", out)
    assert rc == 0, e
    assert "segment 1 of 6 (80 mA), the steady part" in o and "--segment N" in o
    steady = np.loadtxt(out)
    rc, o, e = run_cli("export", sweep, "--phase", tmp_path / "s3.txt", "--segment", "3")
    assert rc == 0, e
    assert "segment 3 of 6 (70 mA) after its settle" in o
    third = np.loadtxt(tmp_path / "s3.txt")
    assert third.size > 1000 and third.size != steady.size
    assert abs(third.mean()) < 1e-6  # the residual of the segment's own period fit
    for args, words in ((["--phase", tmp_path / "x.txt", "--segment", "7"], "segments 1 to 6"),
                        (["--phase", tmp_path / "x.txt", "--segment", "0"], "segments 1 to 6"),
                        (["--csv", tmp_path / "c", "--segment", "2"], "give --phase")):
        rc, _, err = run_cli("export", sweep, *args)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert not (tmp_path / "c").exists()  # refused before anything is written


def test_a_sweeps_headline_is_its_steady_step_never_a_fit_across_steps():
    sweep = Path(__file__).parents[1] / "data_samples" / "sweep.h5"
    rc, out, err = run_cli("analyze", sweep, "--json")
    assert rc == 0, err
    j = json.loads(out)
    head = j["headline"]
    points = j["isochronism"]["points"]  # one a segment, in order
    k = max(range(len(points)), key=lambda i: points[i]["events"])
    assert head["segment"] == k + 1 and head["period_s"] == points[k]["period_s"]
    rc, text, err = run_cli("analyze", sweep)
    lines = text.splitlines()
    first = lines[:lines.index(next(x for x in lines if x.startswith("across steps")))]
    across = f"{j['period_s'] * 1e3:.7f}"
    assert not any(across in x for x in first)  # the fit across steps is not a headline
    assert any(x.startswith("period T*") and "segment 1 (80 mA), the steady one" in x for x in first)
    assert any(x.startswith("across steps") and across in x and "not one period" in x
               for x in lines)
    rc, out, _ = run_cli("analyze", Path(__file__).parents[1] / "data_samples" / "chronometry-1h.h5",
                         "--json")
    assert json.loads(out)["headline"] is None  # one drive: the run is its own headline


def test_a_notebook_reads_an_analysis_and_its_frames_in_one_time_unit():
    from sphbench.analysis.pipeline import analyze_run

    a = analyze_run(Path(__file__).parents[1] / "data_samples" / "sweep.h5")
    shown = repr(a)
    assert shown.count("\n") < 8 and "of segment 1 (80 mA), the steady one" in shown
    assert "one fit across the steps" in shown and "<td>" in a._repr_html_()
    e, r = a.errors_frame(), a.residuals_frame()
    assert list(e.columns) == ["piece", "cycle", "time_s", "error_s_per_day"]
    assert (e["time_s"] == r["time_s"]).all()  # one time unit in both
    assert e.attrs["units"]["time_s"].startswith("s") and "error_s_per_day" in r.attrs["units"]
