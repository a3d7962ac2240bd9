"""The time base: the counter against a GPS 1 PPS (sphbench.analysis.timebase), its map of
counter ticks to reference seconds, outages, glitches, the DS3231's systematic without a
reference, the RTC's aging register, and calibrate-rtc."""

import json
import subprocess
import sys

import numpy as np
import pytest

from sphbench.analysis.pipeline import analyze_data
from sphbench.analysis.timebase import fit_timebase, no_reference
from sphbench.outputs.results import to_json
from sphbench.outputs.summary import format_summary
from sphbench.runfile import Table
from sphbench.runfile.reader import RunData
from sphbench.sim.twins.rtc import COMPENSATION_INTERVAL_S, Rtc, RtcParams
from sphbench.sim.twins.truth import case_named, known_run

F = 32768.0


def pps_ticks(rtc, seconds, jitter=30e-9, seed=0):
    rng = np.random.default_rng(seed)
    t = np.asarray(seconds, float) + jitter * rng.standard_normal(len(seconds))
    return np.floor(rtc.phase(t)).astype(np.int64)


def reference(ticks):
    return Table("reference", {"ticks": np.asarray(ticks, np.int64)})


def test_the_map_gives_true_seconds_of_a_known_rtc_within_a_microsecond():
    rtc = Rtc(RtcParams(offset_ppm=1.5, step_ppm=0.02), seed=3)
    sec = np.arange(5, 4 * 3600)
    tb = fit_timebase(reference(pps_ticks(rtc, sec)), None, F)
    assert tb.referenced and tb.edges == sec.size and tb.missing_edges == 0
    # the RTC's own mean offset over the span, against the map's, within its uncertainty
    k = np.arange(int(sec[0] // 64) + 1, int(sec[-1] // 64))
    true_mean = 1e6 * float(np.mean(rtc._y[k]))
    assert abs(tb.offset_ppm - true_mean) < 3 * tb.offset_u_ppm
    assert tb.offset_u_ppm < 0.01
    # a passage latched at tick c (the instant t the counter reached c) is mapped to t
    # within a microsecond: the DS3231's 64 s steps walk its phase by 1.3 us each, and the
    # map follows them with knots a few hundred seconds apart (not the 30 us of one tick)
    c = np.linspace(100 * F, (4 * 3600 - 100) * F, 500).astype(np.int64)
    t = rtc.time_of_phase(c.astype(float))
    m = next(iter(tb.maps.values()))
    mapped = m.counter_s(c) + tb.correction(c, None)
    err = (mapped - mapped[0]) - (t - t[0])
    assert np.std(err) < 1e-6 and np.max(np.abs(err)) < 3e-6
    assert 64 <= np.median(np.diff(m.knots)) <= 1024
    # and the map's own uncertainty holds its error
    assert np.std(err) < m.knot_sd(m.knots.size // 2)


def test_a_short_runs_map_measures_the_wander_and_carries_it_exactly():
    """Twenty minutes of PPS: the RTC's wander is measured over shorter intervals (too few
    of KNOT_S for it; before, it was taken as none), the map stays one straight piece, and
    what the wander leaves in a weighted sum of passage times is the random walk's
    variance of sum_e h_e W(c_e) - sum_k w_k W(c_k), the same as the covariance
    min(c_i, c_j) gives."""
    from scipy.linalg import solveh_banded

    rtc = Rtc(RtcParams(offset_ppm=1.2, step_ppm=0.02), seed=6)
    tb = fit_timebase(reference(pps_ticks(rtc, np.arange(2, 1200))), None, F)
    m = next(iter(tb.maps.values()))
    # the steps' own diffusion, (0.02 ppm 64 s)^2 / 64 s, within its few degrees of freedom
    assert 0.2 < m.diffusion / ((0.02e-6 * 64) ** 2 / 64) < 5 and m.knots.size == 2
    rng = np.random.default_rng(1)
    c = np.sort(rng.uniform(m.c[0] - 5.0, m.c[-1] + 5.0, 60))  # a few beyond the edges
    w = rng.standard_normal(c.size)
    j, a = m.basis(c)
    g = np.bincount(j, w * (1 - a), m.knots.size) + np.bincount(j + 1, w * a, m.knots.size)
    z = solveh_banded(m.bands, g)
    je, ae = m.basis(m.c)
    coef = np.concatenate([z[je] * (1 - ae) + z[je + 1] * ae, -w])
    at = np.concatenate([m.c, c])
    brute = m.diffusion * coef @ (np.minimum.outer(at, at) - at.min()) @ coef
    assert m.wander_variance(g, c, w) == pytest.approx(brute, rel=1e-8)


def test_an_outage_is_bridged_with_an_uncertainty_that_grows_across_it():
    rtc = Rtc(RtcParams(offset_ppm=-0.8), seed=4)
    sec = np.arange(5, 3 * 3600)
    keep = (sec < 5000) | (sec >= 5600)
    tb = fit_timebase(reference(pps_ticks(rtc, sec[keep])), None, F)
    m = next(iter(tb.maps.values()))
    assert tb.missing_edges == 600 and 600 <= tb.largest_gap_s <= 602
    assert len(m.gaps) == 1 and any("bridged" in n for n in tb.notes)
    c0 = m.gaps[0][0]

    def interval_variance(c, c_ref):
        """The map's variance of the reference time from c_ref to c (counter s): the RTC's
        wander it does not follow, and the rounding at its knots."""
        cs, w = np.array([c, c_ref], float), np.array([1.0, -1.0])
        j, a = m.basis(cs)
        g = np.bincount(j, w * (1 - a), m.knots.size) + np.bincount(j + 1, w * a, m.knots.size)
        return m.wander_variance(g, cs, w), m.variance_of(g)

    c_ref = c0 - 4000.0
    inside = interval_variance(c0 + 300.0, c_ref)[0]
    edge = interval_variance(c0 + 1.0, c_ref)[0]
    outside = interval_variance(c0 - 100.0, c_ref)[0]
    # the gap's straight piece leaves the wander largest in its middle; where edges hold
    # the map, only the walk between its knots remains
    assert inside > edge > outside > 0
    # the bridge holds the true time within its own uncertainty (a few of them)
    t = np.array([5300.0])
    c = np.floor(rtc.phase(t)).astype(np.int64)
    t_ref = np.floor(rtc.phase(np.array([1000.0]))).astype(np.int64)
    got = (m.counter_s(c) + tb.correction(c, None)) - (m.counter_s(t_ref) + tb.correction(t_ref, None))
    var = sum(interval_variance(m.counter_s(c)[0], m.counter_s(t_ref)[0]))
    assert abs(got[0] - 4300.0) < 4 * np.sqrt(var) + 2e-6


def test_a_glitched_edge_is_flagged_and_left_out():
    rtc = Rtc(RtcParams(), seed=5)
    sec = np.arange(5, 2 * 3600, dtype=float)
    edges = sec.copy()
    edges[1000] += 2e-3  # a receiver glitch
    ticks = np.floor(rtc.phase(edges)).astype(np.int64)
    tb = fit_timebase(reference(ticks), None, F)
    assert tb.glitches == 1 and tb.glitch_ticks == [int(ticks[1000])]
    assert any("glitch" in n for n in tb.notes)
    clean = fit_timebase(reference(np.delete(ticks, 1000)), None, F)
    assert tb.offset_ppm == pytest.approx(clean.offset_ppm, abs=1e-4)


def test_too_few_edges_is_no_reference():
    assert not fit_timebase(reference([1, 32769]), None, F).referenced
    assert not fit_timebase(None, None, F).referenced


@pytest.mark.parametrize("hz", [1.1, 2.0, 10.0, 0.9, 1.001])
def test_a_pps_at_the_wrong_rate_is_refused_as_a_reference_and_said_so(hz):
    """A receiver's timepulse at 1.1, 2, 10, 0.9 or 1.001 Hz: never taken as
    true seconds (1.1 Hz put the DS3231 -90909 ppm off), the run analysed on the DS3231."""
    truth = known_run(case_named("PPS reference"), 3)
    rtc = Rtc(RtcParams(offset_ppm=1.5), seed=3)
    span = truth.ticks[-1] / F
    wrong = pps_ticks(rtc, np.arange(5, span - 1, 1.0 / hz))
    tb = fit_timebase(reference(wrong), None, F)
    assert not tb.referenced and "refused as a time base" in tb.notes[0]
    a = analyze_data(RunData.from_passages(truth.ticks, truth.session, F,
                                           reference=(wrong, None)),
                     with_stability=False, predict=False)
    j = to_json(a)
    assert j["timebase"]["source"] == "ds3231"
    assert any("refused as a time base" in n for n in j["notes"])
    # T* is the counter's, exactly as without any reference
    plain = analyze_data(RunData.from_passages(truth.ticks, truth.session, F),
                         with_stability=False, predict=False)
    assert a.chrono.period == plain.chrono.period


def test_a_true_pps_with_missing_edges_is_still_the_reference():
    rtc = Rtc(RtcParams(offset_ppm=-2.0), seed=1)
    sec = np.arange(5, 3600)
    sec = sec[(sec % 3 != 0)]  # a third of the edges missing: intervals of 1 and 2 s
    assert fit_timebase(reference(pps_ticks(rtc, sec)), None, F).referenced


def test_t_star_is_in_reference_seconds_and_the_counter_seconds_are_kept_beside():
    truth = known_run(case_named("PPS reference"), 3)
    with_ref = analyze_data(RunData.from_passages(truth.ticks, truth.session, F,
                                                  reference=(truth.reference_ticks, None)),
                            with_stability=False, predict=False)
    without = analyze_data(RunData.from_passages(truth.ticks, truth.session, F),
                           with_stability=False, predict=False)
    tb = with_ref.timebase
    assert abs(with_ref.chrono.period - truth.period_s) < 4 * with_ref.period_u.stderr
    # without the reference T* is the counter's: off by the DS3231's offset (here -2.0 ppm,
    # many of its sigma)
    assert abs(tb.offset_ppm) > 1.5
    assert abs(without.chrono.period - truth.period_s) > 10 * without.period_u.stderr
    assert with_ref.period_counter == pytest.approx(without.chrono.period, rel=1e-12)
    ratio = with_ref.period_counter / with_ref.chrono.period - 1
    assert 1e6 * ratio == pytest.approx(tb.offset_ppm, abs=3 * tb.offset_u_ppm + 1e-3)
    j = to_json(with_ref)
    assert j["timebase"]["source"] == "gps-pps" and j["timebase"]["systematic_ppm"] is None
    assert j["period_counter_s"] == with_ref.period_counter
    assert "reference" in with_ref.period_u.parts
    assert "GPS 1 PPS" in format_summary(j)


def test_a_run_without_reference_says_its_rates_are_the_ds3231s():
    truth = known_run(case_named("white FM"), 1)
    a = analyze_data(RunData.from_passages(truth.ticks, truth.session, F), with_stability=False,
                     predict=False)
    j = to_json(a)
    tb = j["timebase"]
    assert tb["source"] == "ds3231" and tb["systematic_ppm"] == 3.0
    assert tb["systematic_s_per_day"] == pytest.approx(0.2592)
    assert j["period_counter_s"] == j["period_s"]
    text = format_summary(j)
    assert "relative to it" in text and "systematic" in text
    # the systematic is never inside the statistical uncertainty
    assert "reference" not in a.period_u.parts
    assert no_reference(F).systematic_ppm == 3.0


def test_the_aging_register_moves_the_rtc_from_the_next_boundary_with_a_continuous_phase():
    rtc = Rtc(RtcParams(offset_ppm=1.5, step_ppm=0.0), seed=0)
    before = rtc.phase(np.array([500.0]))[0]
    k = rtc.set_aging(130.0, 15)
    assert k == 3 and rtc.aging == 15
    assert rtc.phase(np.array([500.0]))[0] != before  # later phases follow the new rate
    assert rtc.phase(np.array([100.0]))[0] == pytest.approx(100.0 * F * (1 + 1.5e-6))
    edge = k * COMPENSATION_INTERVAL_S
    lo, hi = rtc.phase(np.array([edge - 1e-6, edge + 1e-6]))
    assert hi - lo == pytest.approx(2e-6 * F, rel=1e-3)  # no jump at the boundary
    rate = (rtc.phase(np.array([400.0]))[0] - rtc.phase(np.array([300.0]))[0]) / 100.0
    assert rate / F - 1 == pytest.approx(0.0, abs=1e-9)  # 1.5 ppm - 15 x 0.1 ppm
    with pytest.raises(ValueError):
        rtc.set_aging(200.0, 128)


def run_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "sphbench", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_two_simulated_runs_of_different_rtc_offsets_agree_in_si_seconds(tmp_path):
    """The issue's check, shortened to 0.6 h: the counter-second T* differ by the RTC's
    1.5 ppm, the reference-second T* agree within their uncertainty, the offset is measured
    within its own; a 10-minute outage in one of them is bridged, flagged and loses nothing."""
    out = {}
    for name, sets, faults in (("a", ["--set", "rtc.offset_ppm=1.5"], ["--sim-faults",
                                                                       "pps-lost@12m"]),
                               ("b", ["--set", "rtc.offset_ppm=0"], [])):
        path = tmp_path / f"{name}.h5"
        r = run_cli("acquire", "--sim", "--speed", "max", "--hours", "0.6", "--seed", "7",
                    "--set", "pps.enabled=1", *sets, *faults, "-o", str(path), "--quiet")
        assert r.returncode == 0, r.stderr
        r = run_cli("analyze", str(path), "--json")
        assert r.returncode == 0, r.stderr
        out[name] = json.loads(r.stdout)
    a, b = out["a"], out["b"]
    ratio = a["period_counter_s"] / b["period_counter_s"] - 1
    assert 1e6 * ratio == pytest.approx(1.5, abs=0.02)
    assert abs(a["period_s"] - b["period_s"]) < np.hypot(a["period_stderr_s"], b["period_stderr_s"])
    tb = a["timebase"]
    assert abs(tb["offset_ppm"] - 1.5) < 3 * tb["offset_stderr_ppm"]
    assert b["timebase"]["missing_edges"] == 0
    assert tb["missing_edges"] == 600 and tb["largest_gap_s"] == pytest.approx(601, abs=1)
    assert a["events_log"].get("pps-lost") == 1 and a["events_log"].get("pps-back") == 1
    assert any("bridged" in n for n in a["notes"])
    assert a["events"] == b["events"]  # every passage kept through the outage


def test_calibrate_rtc_brings_the_simulated_offset_to_zero():
    r = run_cli("calibrate-rtc", "--sim", "--measure", "5m", "--set", "rtc.offset_ppm=1.23",
                "--json", "--yes")
    assert r.returncode == 0, r.stderr
    cal = json.loads(r.stdout)
    assert cal["before"]["offset_ppm"] == pytest.approx(1.23, abs=0.1)
    assert cal["written"] == 12 and cal["after"]["aging"] == 12
    assert abs(cal["after"]["offset_ppm"]) < 0.1


def test_calibrate_rtc_refuses_without_a_pps_in_one_line():
    r = run_cli("calibrate-rtc", "--sim", "--measure", "5m", "--set", "pps.enabled=0", "--yes")
    assert r.returncode == 4
    assert r.stderr.count("\n") == 1 and "no PPS edge" in r.stderr
    r = run_cli("calibrate-rtc")
    assert r.returncode == 2 and "--config bench.toml" in r.stderr


def test_import_takes_a_pps_log_into_the_reference_group(tmp_path):
    truth = known_run(case_named("PPS reference"), 3)
    log, pps, out = tmp_path / "passages.txt", tmp_path / "pps.txt", tmp_path / "imported.h5"
    # as a 32-bit counter sends them: both logs wrap (here, from an offset near the top)
    base = 2**32 - 40_000_000
    log.write_text("\n".join(str((int(t) + base) % 2**32) for t in truth.ticks) + "\n")
    pps.write_text("# the counter at each PPS edge\n"
                   + "\n".join(str((int(t) + base) % 2**32) for t in truth.reference_ticks))
    r = run_cli("import", str(log), "--pps", str(pps), "-o", str(out))
    assert r.returncode == 0, r.stderr
    r = run_cli("analyze", str(out), "--json")
    j = json.loads(r.stdout)
    assert j["timebase"]["source"] == "gps-pps"
    assert j["timebase"]["edges"] == truth.reference_ticks.size
    assert abs(j["period_s"] - truth.period_s) < 4 * j["period_stderr_s"]
    bad = tmp_path / "backwards.txt"
    bad.write_text("100\n50\n200\n")
    r = run_cli("import", str(log), "--pps", str(bad), "-o", str(tmp_path / "b.h5"))
    assert r.returncode == 3 and "edge 2 does not come after" in r.stderr


class FakeCounter:
    """A counter whose RTC is ``offset_ppm`` fast against true seconds, with a PPS of
    ``jitter_s`` and an aging register that reads back ``readback(value)``."""

    port = "fake"

    def __init__(self, offset_ppm, jitter_s=30e-9, readback=lambda v: v, silent=False):
        from sphbench.instruments.counter_protocol import Banner

        self.banner = Banner(3, "1.2.0", F, 1, 1, 0.0)
        self.offset, self.jitter, self.readback, self.silent = offset_ppm, jitter_s, readback, silent
        self.register, self.t, self.seq, self.writes = 0, 0.0, 0, []
        self.rng = np.random.default_rng(0)

    def aging(self):
        return self.register

    def set_aging(self, value):
        self.writes.append(value)
        self.register = value
        return self.readback(value)

    def read_events(self):
        from sphbench.instruments.counter_protocol import Heartbeat, PpsEdge

        if self.silent:
            return []
        out = []
        for _ in range(60):  # a minute a read
            self.t += 1.0
            y = (self.offset - 0.1 * self.register) * 1e-6
            tick = int(np.floor((self.t + self.jitter * self.rng.standard_normal()) * F * (1 + y)))
            self.seq += 1
            out += [PpsEdge(self.seq, tick, tick, 0.0), Heartbeat(self.seq, tick, tick, 0, 0.0)]
        return out


def test_calibrate_rtc_writes_only_a_significant_offset_within_range_once_asked():
    from sphbench.acquisition.rtc_calibration import calibrate

    quiet = lambda *_: None  # noqa: E731
    ok = calibrate(FakeCounter(1.23), 300.0, quiet, confirm=lambda q: True)
    assert ok.written == 12 and abs(ok.after.offset_ppm) < 0.1
    # a noisy reference: +-1 ms of jitter over 5 min is no measurement worth writing
    noisy = FakeCounter(0.6, jitter_s=1e-3)
    cal = calibrate(noisy, 300.0, quiet, confirm=lambda q: True)
    assert noisy.writes == [] and cal.written is None and "not significant" in cal.notes[0]
    # beyond what the register can cancel: nothing written, never the limit
    far = FakeCounter(40.0)
    cal = calibrate(far, 300.0, quiet, confirm=lambda q: True)
    assert far.writes == [] and "beyond its -128 to 127" in cal.notes[0]
    # declined at the question
    asked = []
    no = FakeCounter(1.23)
    cal = calibrate(no, 300.0, quiet, confirm=lambda q: asked.append(q) or False)
    assert no.writes == [] and "0 -> 12" in asked[0] and "declined" in cal.notes[0]


def test_calibrate_rtc_checks_the_read_back_and_a_silent_counter(monkeypatch):
    from sphbench.acquisition import rtc_calibration
    from sphbench.instruments.errors import InstrumentTimeout, ProtocolError

    liar = FakeCounter(2.5, readback=lambda v: v // 2)  # 'K AGING 12' to 'AGING 25'
    with pytest.raises(ProtocolError, match="asked to write aging 25, it reports 12"):
        rtc_calibration.calibrate(liar, 300.0, lambda *_: None)
    monkeypatch.setattr(rtc_calibration, "SILENT_S", 0.2)
    with pytest.raises(InstrumentTimeout, match="no line for 0.2 s"):
        rtc_calibration.calibrate(FakeCounter(1.0, silent=True), 300.0, lambda *_: None)


def test_calibrate_rtc_asks_or_takes_yes_and_refuses_a_short_measurement():
    from sphbench.commands.calibrate_rtc import confirmation
    from sphbench.ground.errors import ConfigError

    r = run_cli("calibrate-rtc", "--sim", "--measure", "3s", "--yes")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "at least 5 min" in r.stderr
    # under a pipe (cron, systemd) nobody can be asked: --yes or nothing is measured
    r = run_cli("calibrate-rtc", "--sim", "--measure", "5m")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--yes" in r.stderr
    assert confirmation(True)("write?") is True
    ask = lambda q: False  # noqa: E731
    assert confirmation(False, ask, interactive=True) is ask
    with pytest.raises(ConfigError, match="--yes"):
        confirmation(False, ask, interactive=False)
