"""The lab's temperature: the DS3231's reading through protocol v2, the twins, the run file
and the thermal analysis."""

import json
import logging
import math
import time

import h5py
import numpy as np
import pytest

from sphbench.acquisition.reducer import Record, RunReducer
from sphbench.analysis.chronometry import PieceFit
from sphbench.analysis.pipeline import analyze_run
from sphbench.analysis.temperature import Readings, fit_thermal
from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import Corrupt, Heartbeat, Temperature
from sphbench.outputs.export import export_csv
from sphbench.outputs.results import to_json
from sphbench.runfile import read_run
from sphbench.runfile.importer import import_log
from sphbench.sim.model.thermal import ThermalParams
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import TEMPERATURE_TICKS, CounterTwin, frame
from sphbench.sim.twins.firmware import default_paths
from sphbench.sim.twins.rtc import RtcParams, Thermometer, quarter_degrees

from support.cli import run_cli
from support.synthetic import F, write_run

ROOT_SAMPLES = __import__("pathlib").Path(__file__).parent.parent / "data_samples"
FIRMWARE = all(p.exists() for p in default_paths())


def parse(*payloads):
    c = ArduinoCounter("loop://")
    return c._parse([frame(p).rstrip(b"\n") for p in payloads])


# protocol ------------------------------------------------------------------------------
def test_a_temperature_line_is_a_reading_in_quarter_degrees():
    # 64 heartbeats apart (the lines between are lost: Missing events, left out here)
    events = parse("T 4 2097152 89", "T 68 4194304 -12", "T 132 6291456 ERR",
                   "T 196 8388608 2x", "T 260 10485760 65535")
    good, neg, silent, garbage, ffff = [e for e in events if isinstance(e, Temperature)]
    assert isinstance(good, Temperature) and good.seq == 4 and good.tick == 2097152
    assert good.quarter_c == 89 and good.celsius == 22.25 and good.valid
    assert neg.celsius == -3.0 and neg.valid
    for bad in (silent, garbage):
        assert bad.quarter_c is None and math.isnan(bad.celsius) and not bad.valid
    assert silent.text == "ERR" and garbage.text == "2x"
    assert ffff.celsius == 16383.75 and not ffff.valid  # a floating bus: outside -40..85 C


def test_a_temperature_line_without_its_field_is_corrupt_not_dropped():
    (ev,) = parse("T 4 2097152")
    assert isinstance(ev, Corrupt) and ev.reason == "malformed fields"


def test_the_register_holds_quarter_degrees_between_conversions():
    assert quarter_degrees(22.1) == 88 and quarter_degrees(22.13) == 89
    assert quarter_degrees(-0.3) == -1 and quarter_degrees(-200) == -512
    assert quarter_degrees(300) == 511
    th = Thermometer(ThermalParams(amplitude_k=3.0), RtcParams(temperature_noise_k=0.0))
    t = np.array([64.0, 100.0, 127.9, 128.0])
    r = th.register(t)
    assert r[0] == r[1] == r[2]  # one conversion until the next, 64 s later
    want = quarter_degrees(ThermalParams(amplitude_k=3.0).sensor_temperature(np.array([64.0, 128.0])))
    assert [r[0], r[3]] == list(want)


def test_the_sensor_lags_the_springs_as_a_first_order_system():
    p = ThermalParams(amplitude_k=1.0, sensor_lag_s=3600.0)
    t = np.linspace(0, 3 * 86400, 300001)
    dt = t[1] - t[0]
    exact = p.mean_c + p.temperature_offset(t)
    lagged = np.empty_like(t)
    lagged[0] = p.sensor_temperature(0.0)
    for k in range(1, t.size):  # dT_s/dt = (T - T_s) / lag, integrated step by step
        lagged[k] = lagged[k - 1] + dt * (exact[k - 1] - lagged[k - 1]) / p.sensor_lag_s
    assert np.max(np.abs(lagged - p.sensor_temperature(t))) < 2e-3


# the Python twin --------------------------------------------------------------------------
def test_the_python_twin_sends_the_register_every_64_seconds_of_counts():
    hot = ThermalParams(amplitude_k=5.0, period_s=3600.0)  # 0.5 K between readings
    bench = SimulatedBench(BenchParams(boot_delay=0.05, thermal=hot), seed=4)
    bench.set_drive(0.08, 2.0, True)
    tw = CounterTwin(bench, SimClock(None)).start()
    try:
        events = []
        with ArduinoCounter(tw.path) as c:
            t0 = time.monotonic()
            while not any(isinstance(e, Heartbeat) and e.tick >= 200 * 32768 for e in events):
                events += c.read_events()
                assert time.monotonic() - t0 < 120
        temps = [e for e in events if isinstance(e, Temperature)]
        assert [e.tick for e in temps] == [TEMPERATURE_TICKS * k for k in (1, 2, 3)]
        for e in temps:
            t = float(bench.rtc.time_of_phase(e.tick + tw._epoch_phase))
            assert e.quarter_c == bench.temperature_register(t)
        assert len({e.quarter_c for e in temps}) == 3  # the fast swing moves every reading
        # the line follows its heartbeat: sequence numbers stay one stream
        seqs = [e.seq for e in events if hasattr(e, "seq")]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    finally:
        tw.stop()


def test_the_reducer_keeps_every_reading_and_warns_once_for_a_run_of_bad_ones():
    r = RunReducer(32768.0)

    def reading(tick, q, text):
        return Temperature(tick // 32768, tick, tick, q, text, 0.0)

    outs = []
    for ev in (reading(2097152, 89, "89"), reading(4194304, None, "ERR"),
               reading(6291456, None, "ERR"), reading(8388608, 90, "90")):
        outs.append(r.on_counter(ev, 0.0))
    rows = [o for out in outs for o in out if not isinstance(o, Record)]
    assert [x.values["ticks"] for x in rows] == [2097152, 4194304, 6291456, 8388608]
    c = [x.values["temperature_c"] for x in rows]
    assert c[0] == 22.25 and math.isnan(c[1]) and math.isnan(c[2]) and c[3] == 22.5
    recs = [o for out in outs for o in out if isinstance(o, Record)]
    assert [(x.kind, x.level) for x in recs] == [("sensor-bad", logging.WARNING),
                                                 ("sensor-bad", logging.INFO),
                                                 ("sensor-ok", logging.INFO)]
    assert r.stats.warning_count == 1 and r.stats.bad_temperatures == 2
    assert r.stats.temperatures == 2 and r.stats.temperature_c == 22.5


def test_a_silent_or_garbled_sensor_is_logged_and_the_run_goes_on(tmp_path):
    out = tmp_path / "bad.h5"
    rc, text, err = run_cli("acquire", "--sim", "--speed", "max", "--hours", "0.12",
                            "--quiet", "-o", out,
                            "--sim-faults", "sensor-silent@2m,sensor-garbage=0.3")
    assert rc == 0, err
    assert "unreadable" in text and "temperature sensor: no answer" in text
    with h5py.File(out) as f:
        c = f["environment/temperature_c"][:]
        kinds = list(f["events/kind"].asstr()[:])
        assert f.attrs["status"] == "complete"
    assert c.size == 6 and np.isnan(c).any() and np.isfinite(c).any()
    assert "sensor-bad" in kinds
    j = to_json(analyze_run(out))
    assert j["temperature"]["bad_readings"] == int(np.isnan(c).sum())


# run files ------------------------------------------------------------------------------------
def test_a_run_file_without_the_group_reads_and_analyses_as_before():
    run = read_run(ROOT_SAMPLES / "chronometry-1h.h5")
    assert run.environment is None
    j = to_json(analyze_run(ROOT_SAMPLES / "chronometry-1h.h5"))
    assert j["temperature"] is None


def test_the_group_is_written_only_when_there_are_readings(tmp_path):
    ticks = np.arange(1, 2000) * 7547
    plain = write_run(tmp_path / "plain.h5", ticks)
    with h5py.File(plain) as f:
        assert "environment" not in f and f.attrs["schema_version"] == 1
    env = write_run(tmp_path / "env.h5", ticks, environment=[(2097152, 22.25), (4194304, 22.5)])
    with h5py.File(env) as f:
        assert f["environment/ticks"].dtype == np.int64
        assert list(f["environment/temperature_c"][:]) == [22.25, 22.5]
    files = export_csv(env, tmp_path / "csv")
    assert (tmp_path / "csv" / "environment.csv") in files


# the analysis ----------------------------------------------------------------------------------
def synthetic(hours=6.0, kappa=1.25e-4, amplitude=1.0, wfm=0.0, seed=0, quantize=True,
              period=0.2303, lag=0.0):
    """Passages of an oscillator whose period follows theta(t) = 22 + A sin(2 pi t / day),
    with white FM (a random walk of the phase, wfm s per cycle), and the readings every
    64 s (quantized to 0.25 C or not) of a sensor that trails the springs by ``lag`` s."""
    rng = np.random.default_rng(seed)
    n = int(hours * 3600 / period)
    th = ThermalParams(amplitude_k=amplitude, sensor_lag_s=0.0)
    t = np.zeros(n)
    p = period * (1 + kappa * th.temperature_offset(period * np.arange(n)))
    t[1:] = np.cumsum(p[:-1] + wfm * rng.standard_normal(n - 1))
    tick = np.floor((1.0 + t) * F).astype(np.int64)
    ts = (tick - tick[0]) / F
    rt = np.arange(64.0, ts[-1], 64.0)
    rc = th.mean_c + th.temperature_offset(rt + 1.0 - tick[0] / F - lag)
    if quantize:
        rc = 0.25 * np.rint(rc / 0.25)
    return PieceFit(ts, np.arange(n, dtype=float), int(tick[0])), Readings([rt], [rc])


def test_the_fit_recovers_the_coefficient_from_quantized_readings():
    q, rd = synthetic()
    fit = fit_thermal([q], rd, q.t[-1])
    assert fit.coefficient == pytest.approx(1.25e-4 * 86400, rel=0.03)  # 10.8 s/day/K
    raw = q.t - np.polyval(np.polyfit(q.i, q.t, 1), q.i)
    assert np.ptp(fit.residuals[0]) < np.ptp(raw) / 10
    assert fit.reference_c == pytest.approx(22.64, abs=0.05)


def test_an_unfitted_sensor_lag_biases_the_rise_as_the_fit_says_and_a_given_one_does_not():
    """Over the rise of a daily swing a lag of the register behind the springs biases
    kappa (it is not fitted beside the register's steps); the fit says by how much per
    second, and ``sensor_lag_s`` takes a lag measured apart."""
    lag, true = 600.0, 1.25e-4 * 86400
    q, rd = synthetic(lag=lag)
    plain = fit_thermal([q], rd, q.t[-1])
    assert np.isnan(plain.lag_s)
    given = fit_thermal([q], rd, q.t[-1], sensor_lag_s=lag)
    assert given.lag_s == lag
    # what the lag does, against what the fit says it does (600 s over a 6 h rise: -3.5 %;
    # the rest of either's error is the register curve's, the same in both)
    shift = plain.coefficient / given.coefficient - 1
    assert shift < -0.02
    assert shift == pytest.approx(lag * plain.lag_bias_per_s, abs=0.003)
    assert abs(given.coefficient - true) < 3 * given.coefficient_u.stderr
    assert abs(given.coefficient - true) < abs(plain.coefficient - true)
    # over a whole swing the lag term is orthogonal to the heat integral: nothing to say
    whole, rdw = synthetic(hours=24.0, lag=lag)
    assert abs(fit_thermal([whole], rdw, whole.t[-1]).lag_bias_per_s * lag) < 0.002


def test_analyze_takes_a_sensor_lag_and_refuses_one_without_a_unit(tmp_path):
    out = tmp_path / "warm.h5"
    rc, _, err = run_cli("acquire", "--sim", "--speed", "max", "--hours", "1", "--quiet",
                         "-o", out, "--set", "thermal.amplitude_k=1.0")
    assert rc == 0, err
    rc, text, err = run_cli("analyze", out, "--json", "--sensor-lag", "2m")
    assert rc == 0, err
    tp = json.loads(text)["temperature"]
    assert tp["sensor_lag_s"] == 120.0
    assert tp["lag_bias_percent_per_100_s"] < 0  # the first hour of a rise
    for bad, says in (("2", "ambiguous without a unit"), ("2d", "no sensor's lag"),
                      ("fast", "give a number and a unit")):
        rc, _, err = run_cli("analyze", out, "--sensor-lag", bad)
        assert rc != 0 and says in err and "Traceback" not in err


def test_no_coefficient_from_a_temperature_that_never_moved():
    q, rd = synthetic(amplitude=0.0)
    assert fit_thermal([q], rd, q.t[-1]) is None


def test_the_coefficient_uncertainty_holds_under_white_fm():
    from sphbench.analysis.stages.thermal import noise_of_residual as _noise_of_residual

    z = []
    for seed in range(12):
        q, rd = synthetic(hours=2.5, wfm=2e-6, seed=seed, quantize=False, amplitude=2.0)
        fit = fit_thermal([q], rd, q.t[-1], _noise_of_residual)
        z.append((fit.coefficient - 10.8) / fit.coefficient_u.stderr)
        # the white-residual figure is far too small under white FM
        assert fit.coefficient_u.white_stderr < fit.coefficient_u.stderr / 5
    assert 0.5 < np.std(z) < 1.6


def test_a_sweep_is_corrected_with_the_fitted_coefficient(tmp_path):
    kappa, period0, seg_n = 1.25e-4, 0.2304, 16000
    th = ThermalParams(amplitude_k=2.0, sensor_lag_s=0.0)
    ticks, segments, drive, t = [], [], [], 1.0
    for c in (0.08, 0.07, 0.08):
        tt = t + np.cumsum(np.full(seg_n, period0) * (1 + kappa * th.temperature_offset(
            t + period0 * np.arange(seg_n))))
        tk = np.floor(tt * F).astype(np.int64)
        segments.append((tk[0], tk[-1], c, tk[200]))
        drive += [(x, c, 0.1) for x in tk[::400]]
        ticks.append(tk)
        t = tt[-1] + period0
    ticks = np.concatenate(ticks)
    rt = np.arange(64.0, t, 64.0)
    env = list(zip(np.floor(rt * F).astype(np.int64),
                   0.25 * np.rint((th.mean_c + th.temperature_offset(rt)) / 0.25)))
    path = write_run(tmp_path / "sweep.h5", ticks, segments=segments, drive=drive,
                     environment=env)
    j = to_json(analyze_run(path, with_stability=False))
    assert any("corrected to" in n for n in j["notes"])
    pts = j["isochronism"]["points"]
    assert all(p["temperature_c"] is not None for p in pts)
    k = j["temperature"]["coefficient_s_per_day_per_k"] / 86400
    ref = j["temperature"]["reference_c"]
    for p in pts:
        assert p["period_s"] == pytest.approx(
            p["period_uncorrected_s"] / (1 + k * (p["temperature_c"] - ref)), rel=1e-12)
    assert j["temperature"]["describes"].startswith("the longest constant-drive segment")


def test_six_hours_of_a_1_k_swing_give_the_model_coefficient():
    """The issue's must-show: within 5 % of the model, corrected e_i within a third. The
    simulated bench's own passages and DS3231 readings (sim.twins.truth.thermal_run, every
    noise of the bench), without the wire: the acquisition of such a run is tested by
    test_analyze_takes_a_sensor_lag_and_refuses_one_without_a_unit."""
    from sphbench.analysis.pipeline import analyze_data
    from sphbench.outputs.results import clean_json, to_json
    from sphbench.runfile.reader import RunData
    from sphbench.sim.twins.truth import thermal_run

    tr = thermal_run(0, hours=6.0, swing_k=2.0)  # thermal.amplitude_k = 1.0
    run = RunData.from_passages(tr.ticks, None, tr.frequency_hz, "warm",
                                (tr.reading_ticks, tr.reading_c), sim_params=tr.params)
    j = clean_json(to_json(analyze_data(run)))
    tp = j["temperature"]
    assert tp["model_coefficient_s_per_day_per_k"] == pytest.approx(10.8)
    # 6 h from the swing's mean to its top: the register sits in one band for the last
    # 1.5 h, where the curve is the prior's and the sensor's 120 s lag is not fitted (the
    # calibration over 24 seeds: -1.4 % on average, std z 0.81; docs/notes/analysis-record.md)
    assert abs(tp["coefficient_s_per_day_per_k"] - 10.8) < 3 * tp["coefficient_stderr"]
    assert tp["coefficient_s_per_day_per_k"] == pytest.approx(10.8, rel=0.05)
    assert tp["coefficient_stderr"] < 0.04 * 10.8
    span = j["error_s_per_day"]["max"] - j["error_s_per_day"]["min"]
    corrected = tp["corrected_error_s_per_day"]["max"] - tp["corrected_error_s_per_day"]["min"]
    assert corrected <= span / 3
    assert tp["coefficient_stderr"] > tp["coefficient_stderr_white"]
    assert tp["min_c"] == 22.0 and tp["max_c"] == 23.0


@pytest.mark.skipif(not FIRMWARE, reason="firmware or simavr harness not built")
def test_the_firmware_reads_the_simavr_ds3231_into_the_run_file(tmp_path):
    # no encoder wired: its 17,600 edges a second are most of simavr's work, and the
    # temperature path needs none of them (tests/test_firmware.py runs them)
    out = tmp_path / "fw.h5"
    rc, text, err = run_cli("acquire", "--sim", "--firmware", "--speed", "max", "--hours",
                            "0.055", "--quiet", "-o", out, "--set", "thermal.amplitude_k=5",
                            "--set", "thermal.period_s=3600", "--set", "encoder_wired=0",
                            "--sim-faults", "sensor-silent@150s")
    assert rc == 0, err
    run = read_run(out)
    env = run.environment
    c = env["temperature_c"]
    assert list(env["ticks"]) == [TEMPERATURE_TICKS * k for k in range(1, 4)]
    assert np.isfinite(c[:2]).all() and np.isnan(c[2:]).all()  # silent from 150 s on
    th = Thermometer(ThermalParams(amplitude_k=5.0, period_s=3600.0), RtcParams())
    for k, v in zip(range(1, 3), c[:2]):
        # the conversion in force when the firmware read it, 64 k s after the counter began
        near = th.register(np.array([64.0 * k - 1, 64.0 * k + 1])) * 0.25
        assert v in near
    assert len(set(c[:2])) == 2
    with h5py.File(out) as f:
        assert "no answer" in list(f["events/detail"].asstr()[:])
        assert not f["counter/heartbeat/position"][:].any()  # nothing wired, nothing counted


def test_import_takes_a_temperature_column_or_a_log_of_its_own(tmp_path):
    log = tmp_path / "log.txt"
    log.write_text("".join(f"{k} {7547 * (k + 1)} {22 + 0.25 * (k // 500):.2f}\n"
                           for k in range(2000)))
    import_log(log, tmp_path / "a.h5")
    env = read_run(tmp_path / "a.h5").environment
    assert len(env) == 2000 and env["temperature_c"][-1] == 22.75
    plain = tmp_path / "plain.txt"
    plain.write_text("".join(f"{7547 * (k + 1)}\n" for k in range(2000)))
    temps = tmp_path / "temps.csv"
    temps.write_text("# time_s, celsius\n0, 21.5\n64, 21.75\n128.0, 22\n")
    import_log(plain, tmp_path / "b.h5", temperature_log=temps)
    env = read_run(tmp_path / "b.h5").environment
    assert list(env["ticks"]) == [7547, 7547 + 64 * 32768, 7547 + 128 * 32768]
    rc, _, err = run_cli("import", log, "-o", tmp_path / "c.h5", "--temperature", temps)
    assert rc == 3 and "use one of them" in err
    bad = tmp_path / "bad.csv"
    bad.write_text("0 warm\n")
    rc, _, err = run_cli("import", plain, "-o", tmp_path / "d.h5", "--temperature", bad)
    assert rc == 3 and "bad.csv:1" in err and "Traceback" not in err


def test_the_lab_profile_is_one_option_and_set_overrides_it():
    from sphbench.sim.twins.bench import profile_overrides

    lab = BenchParams().with_overrides(profile_overrides("lab"))
    assert lab.thermal.amplitude_k == 1.0 and lab.rate_walk_s_per_day > 0
    rc, _, err = run_cli("acquire", "--sim", "--profile", "hot", "--hours", "1")
    assert rc == 2 and "--profile hot" in err and "lab" in err
    rc, _, err = run_cli("acquire", "--profile", "lab", "--hours", "1")
    assert rc == 2 and "add --sim" in err


def test_the_dashboard_shows_the_temperature_where_the_run_has_it(tmp_path):
    from sphbench.dashboard.live import LiveRun

    ticks = np.arange(1, 3000) * 7547
    env = write_run(tmp_path / "env.h5", ticks,
                    environment=[(2097152, 22.25), (4194304, float("nan")), (6291456, 22.5)])
    live = LiveRun(env)
    live.refresh()
    tp = live.payload()["temperature"]
    assert tp["t"] == [64.0, 128.0, 192.0] and tp["celsius"] == [22.25, None, 22.5]
    assert tp["last_c"] == 22.5 and tp["readings"] == 2 and tp["unreadable"] == 1
    plain = LiveRun(write_run(tmp_path / "plain.h5", ticks))
    plain.refresh()
    assert plain.payload()["temperature"] is None


def test_the_lab_sample_reads_its_thermal_coefficient():
    j = to_json(analyze_run(ROOT_SAMPLES / "lab-3h.h5"))
    tp = j["temperature"]
    assert tp["readings"] == 168 and tp["bad_readings"] == 0
    k, se = tp["coefficient_s_per_day_per_k"], tp["coefficient_stderr"]
    assert abs(k - tp["model_coefficient_s_per_day_per_k"]) < 2 * se
    span = j["error_s_per_day"]["max"] - j["error_s_per_day"]["min"]
    assert tp["corrected_error_s_per_day"]["max"] - tp["corrected_error_s_per_day"]["min"] < span / 3


def test_the_driver_reads_v1_firmware_and_refuses_an_unknown_protocol(monkeypatch):
    """v2 only adds the T line (and v3 the S line): a v1 banner is accepted (no temperatures
    will come), a
    protocol this host does not know is a one-line ProtocolError naming the fix."""
    import sphbench.sim.twins.counter as twin_module
    from sphbench.instruments.errors import ProtocolError

    bench = SimulatedBench(BenchParams(boot_delay=0.05), seed=1)
    bench.set_drive(0.08, 2.0, True)
    monkeypatch.setattr(twin_module, "PROTOCOL_VERSION", 1)
    tw = CounterTwin(bench, SimClock(None)).start()
    try:
        with ArduinoCounter(tw.path) as c:
            assert c.banner.protocol == 1
    finally:
        tw.stop()
    monkeypatch.setattr(twin_module, "PROTOCOL_VERSION", 4)
    tw = CounterTwin(SimulatedBench(BenchParams(boot_delay=0.05), seed=1), SimClock(None)).start()
    try:
        c = ArduinoCounter(tw.path)
        with pytest.raises(ProtocolError, match="reads v1, v2 and v3"):
            c.open()
        c.close()
    finally:
        tw.stop()


def test_the_rate_trend_is_corrected_for_temperature_beside_the_uncorrected_one():
    """lab-3h warms through the morning: its uncorrected trend is the warming, the corrected
    one is the oscillator's (the simulated bench has none beyond its slow random walk)."""
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.outputs.results import clean_json, to_json
    from sphbench.outputs.summary import format_summary

    j = clean_json(to_json(analyze_run(ROOT_SAMPLES / "lab-3h.h5", predict=False)))
    tp = j["temperature"]
    corrected, err = tp["corrected_rate_trend_s_per_day_per_day"], tp["corrected_rate_trend_stderr"]
    assert abs(j["rate_trend_s_per_day_per_day"]) > 20 * j["rate_trend_stderr"]
    assert abs(corrected) < 3 * err and err >= j["rate_trend_stderr"]
    assert "rate trend corrected for temperature" in format_summary(j)
    # one noise model: the corrected T* is as uncertain as the uncorrected one
    assert tp["corrected_period_stderr_s"] == pytest.approx(j["period_stderr_s"], rel=0.05)


def test_the_sensor_steps_are_carried_in_the_coefficient_uncertainty():
    from sphbench.analysis.pipeline import analyze_run

    a = analyze_run(ROOT_SAMPLES / "lab-3h.h5", predict=False)
    u = a.thermal.coefficient_u
    assert u.parts["temperature steps"] > 0 and "0.25 C steps" in u.basis
