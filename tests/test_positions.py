"""Positions of the bench: gravity in any direction in the model (its limits), a position
program in the engine (the operator, the held plan clock, the settle after a turn), on the
simulated bench end to end (rates against the model), and the chronometer certificate."""

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from test_engine import HZ, PERIOD, Collector, FakeClock, FakeCounter, passages

from sphbench.acquisition import RunEngine
from sphbench.acquisition.reducer import Row
from sphbench.analysis.certificate import COSC_LIMITS, Day, certify
from sphbench.ground.plan import Step, position_plan
from sphbench.sim.model.flexure import (
    FlexureParams,
    beam_column,
    design_torque_vector,
    polar_beam_restoring_torque,
)
from sphbench.sim.model.positions import (
    POSITIONS,
    PositionError,
    buckled,
    isotropy_defect_ppm,
    oriented,
    parse_position,
    predict,
)

import support.cli as cli
from support.shared import made_once

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


# the model -------------------------------------------------------------------------------
def test_the_paper_orientation_reproduces_todays_numbers_exactly():
    p = FlexureParams()
    assert p.polar_load == pytest.approx(p.mass * p.g, rel=1e-15)
    assert all(p.equatorial_load(k) == 0.0 for k in range(3))
    h = 1e-4
    assert polar_beam_restoring_torque(p, h) / h == pytest.approx(0.37310155859, rel=1e-10)
    k = -(design_torque_vector(p, h, 0.0) @ np.array([0.0, 0.0, 1.0])) / h
    assert k == pytest.approx(0.91451836, rel=1e-7)
    rows = {r.name: r for r in predict(p, ["i-up"], isotropy=False)}
    assert rows["i-up"].rate_s_per_day == 0.0


def test_without_gravity_every_position_is_the_same_oscillator():
    for r in predict(FlexureParams(g=0.0), isotropy=False):
        assert r.rate_s_per_day == pytest.approx(0.0, abs=1e-9) and r.buckled is None


def test_beam_column_functions_are_continuous_through_zero_load_and_buckle_at_pi():
    for rho in (-2e-4, -1.01e-4, -0.99e-4, 0.0, 0.99e-4, 1.01e-4, 2e-4):
        k11, k12, k22 = beam_column(rho)  # the series' next terms are of order rho^2
        assert k11 == pytest.approx(12 - 1.2 * rho, abs=1e-6)
        assert k12 == pytest.approx(-6 + rho / 10, abs=1e-6)
        assert k22 == pytest.approx(4 - 2 * rho / 15, abs=1e-6)
    for side in (1, -1):  # no step where the series hands over to the closed form
        inner, outer = beam_column(side * (1 - 1e-7)), beam_column(side * (1 + 1e-7))
        assert np.allclose(inner, outer, atol=1e-6)
    assert beam_column(np.pi**2)[0] == pytest.approx(0.0, abs=1e-9)  # sway buckling
    assert beam_column(-5.0)[0] > 12 > beam_column(5.0)[0]  # tension stiffens


def test_gravity_across_the_primary_axis_makes_the_law_elliptical_and_beams_buckle():
    p = FlexureParams()
    tilt = np.radians(1.0)
    tilted = oriented(p, (-np.cos(tilt), 0.0, -np.sin(tilt)))
    assert isotropy_defect_ppm(p) < 0.01  # the design's own, about 1e-3 ppm
    assert 1e4 < isotropy_defect_ppm(tilted) < 2e4  # 1.4 % from a 1 degree tilt
    loads = [oriented(p, (0, 0, -1)).equatorial_load(k) for k in range(3)]
    assert sum(loads) == pytest.approx(0.0, abs=1e-12)
    assert loads[0] == pytest.approx(2 / 3 * p.mass * p.g)
    assert "buckling" in buckled(oriented(p, (0, 0, -1)))
    assert buckled(oriented(p, (0, 0, 1))) is None and buckled(p) is None


def test_positions_are_names_or_directions_and_nonsense_is_one_error():
    assert parse_position("i-down")[0] == "i-down"
    assert parse_position("0,0,-2")[0] == "k-down"  # a named one by its direction
    name, u = parse_position("1,1,0")
    assert np.linalg.norm(u) == pytest.approx(1.0) and name.count(",") == 2
    for bad, why in (("sideways", "unknown"), ("0,0,0", "zero vector"), ("1,nan,0", "zero"),
                     ("1,2", "unknown")):
        with pytest.raises(PositionError, match=why):
            parse_position(bad)
    assert set(POSITIONS) >= {"i-up", "i-down", "k-up", "k-down", "j-up", "j-down"}


def test_design_prints_the_positions_table():
    r = subprocess.run([sys.executable, "-m", "sphbench", "design"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    table = r.stdout[r.stdout.index("positions"):]
    assert "i-down" in table and "-538.38" in table and "NOT HELD" in table
    r = subprocess.run([sys.executable, "-m", "sphbench", "design", "--set", "g=0", "--json"],
                       capture_output=True, text=True, timeout=300)
    rows = json.loads(r.stdout)["positions"]
    assert all(abs(q["rate_s_per_day"]) < 1e-9 for q in rows)


ROOT = Path(__file__).parents[1]


# the engine ----------------------------------------------------------------------------
class Operator:
    """Confirms a turn after ``after`` reads of the counter."""

    def __init__(self, counter, after=20):
        self.counter, self.after = counter, after
        self.requests = []
        self._at = None

    def request(self, position, message):
        self.requests.append(position)
        self._at = self.counter.reads + self.after

    def confirmed(self):
        return self._at is not None and self.counter.reads >= self._at


def test_a_turn_holds_the_plan_and_its_settle_starts_at_the_confirmation():
    plan = position_plan([Step(0.08, 60.0, 10.0)], ["i-up", "i-down"])
    batches = [passages(1000 + k * PERIOD, 1, seq0=k) for k in range(1200)]
    clock = FakeClock()
    counter = FakeCounter(clock, batches)
    op = Operator(counter, after=200)  # 200 passages (46 s) to turn the bench
    sink = Collector()
    e = RunEngine(plan, counter, None, [sink], counter_hz=HZ, clock=clock, operator=op)
    end = e.run()
    assert end.status == "complete" and op.requests == ["i-down"]
    segs = sink.rows("segments")
    assert [s["position"] for s in segs] == ["i-up", "i-down"]
    kinds = sink.kinds()
    assert kinds.index("position-turn") < kinds.index("position")
    # the second segment starts when the operator confirmed, not when the turn was asked
    ticks = [r["ticks"] for r in sink.rows("counter")]
    turn = next(o.ticks for o in sink.out if getattr(o, "kind", "") == "position-turn")
    assert (segs[1]["start_tick"] - turn) / HZ == pytest.approx(200 * PERIOD / HZ, abs=0.5)
    assert segs[1]["settle_tick"] - segs[1]["start_tick"] == 10 * HZ
    # the plan's clock stood while the bench was turned: 120 s of plan, 166 s of run
    assert e.held == pytest.approx(200 * PERIOD / HZ, abs=0.5)
    assert (ticks[-1] - ticks[0]) / HZ == pytest.approx(120 + e.held, abs=1.0)


def test_a_plan_in_one_position_never_asks_the_operator():
    plan = position_plan([Step(0.08, 30.0)], ["k-up"])
    clock = FakeClock()
    counter = FakeCounter(clock, [passages(1000 + k * PERIOD, 1, seq0=k) for k in range(300)])
    op = Operator(counter)
    sink = Collector()
    RunEngine(plan, counter, None, [sink], counter_hz=HZ, clock=clock, operator=op).run()
    assert op.requests == [] and [s["position"] for s in sink.rows("segments")] == ["k-up"]
    assert not any(isinstance(o, Row) and o.table == "segments" and o.values["position"] != "k-up"
                   for o in sink.out)


def _wait_for(cond, what, limit=30.0):
    import time

    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < limit, what
        time.sleep(0.001)


def test_the_end_of_input_confirms_no_turn_and_the_run_stops_saying_why():
    from sphbench.acquisition.operators import TerminalOperator

    plan = position_plan([Step(0.08, 30.0)], ["i-up", "i-down", "i-up"])
    clock = FakeClock()
    counter = FakeCounter(clock, [passages(1000 + k * PERIOD, 1, seq0=k) for k in range(600)])
    said = []
    op = TerminalOperator(stream=open(os.devnull), echo=said.append)  # < /dev/null, cron
    sink = Collector()
    end = RunEngine(plan, counter, None, [sink], counter_hz=HZ, clock=clock, operator=op).run()
    assert end.status == "interrupted" and "standard input ended" in end.reason
    assert [s["position"] for s in sink.rows("segments")] == ["i-up"]  # no turn taken
    assert "position" not in sink.kinds() and "operator" in sink.kinds()


def test_with_a_dashboard_the_end_of_input_leaves_the_button():
    from sphbench.acquisition.operators import TerminalOperator

    plan = position_plan([Step(0.08, 30.0)], ["i-up", "i-down"])
    clock = FakeClock()
    counter = FakeCounter(clock, [passages(1000 + k * PERIOD, 1, seq0=k) for k in range(600)])
    op = TerminalOperator(stream=open(os.devnull), echo=lambda *_: None, button=True)
    _wait_for(lambda: op._eof, "the reader saw the end of input")

    class Button(Collector):  # the operator presses the dashboard's button after a while
        waits = 0

        def idle(self, engine):
            if op.awaiting:
                self.waits += 1
                if self.waits == 50:
                    op.confirm()

    sink = Button()
    end = RunEngine(plan, counter, None, [sink], counter_hz=HZ, clock=clock, operator=op).run()
    assert end.status == "complete"
    assert [s["position"] for s in sink.rows("segments")] == ["i-up", "i-down"]


def test_an_enter_typed_ahead_confirms_no_later_turn():
    from sphbench.acquisition.operators import TerminalOperator

    r, w = os.pipe()
    op = TerminalOperator(stream=os.fdopen(r), echo=lambda *_: None)
    try:
        os.write(w, b"\n")  # before any turn is asked: typed ahead
        _wait_for(lambda: op.lines_read == 1, "the first line read")
        op.request("i-down", "turn")
        assert not op.confirmed() and op.awaiting == "i-down"
        os.write(w, b"\n\n")  # the answer, and one more Enter
        _wait_for(lambda: op.lines_read == 3, "both lines read")
        assert op.confirmed()
        op.request("k-up", "turn again")
        assert not op.confirmed() and op.awaiting == "k-up"  # the extra Enter was dropped
        os.write(w, b"\n")
        _wait_for(op.confirmed, "the answer to the second turn")
        assert op.abandoned() is None
    finally:
        os.close(w)


@pytest.mark.parametrize("gap_s", [0.0, 63.0])
def test_a_run_stopped_while_a_turn_is_awaited_asks_for_it_again_on_resume(tmp_path, gap_s):
    """SIGINT (gap 0) or kill -9 and a resume 63 s later, while i-down is awaited: the file
    says so, the resumed run asks for the turn again and i-down gets its whole dwell."""
    from sphbench.acquisition.sinks import RunFileSink
    from sphbench.commands.acquire import resumed_awaiting_step
    from sphbench.ground.plan import plan_to_json, resume_point
    from sphbench.runfile import RunWriter
    from sphbench.runfile.reader import read_resume_attrs

    plan = position_plan([Step(0.08, 60.0, 10.0)], ["i-up", "i-down"])
    clock = FakeClock()
    counter = FakeCounter(clock, [passages(1000 + k * PERIOD, 1, seq0=k) for k in range(600)])
    op = Operator(counter, after=10 ** 9)  # nobody turns it before the stop

    class StopWhileWaiting(Collector):
        waits = 0

        def idle(self, engine):
            self.waits += engine.awaiting is not None
            if self.waits == 40:
                engine.stop("SIGINT")

    writer = RunWriter(tmp_path / "run.h5", counter_hz=HZ)
    writer.set_attrs(plan=plan_to_json(plan))
    sink = RunFileSink(writer)
    e = RunEngine(plan, counter, None, [StopWhileWaiting(), sink], counter_hz=HZ, clock=clock,
                  operator=op)
    assert e.run().status == "interrupted"
    sink.mark(e)
    writer.close("interrupted", "SIGINT")
    attrs = read_resume_attrs(tmp_path / "run.h5")
    assert resumed_awaiting_step(attrs) == 1 and attrs["bench_position"] == "i-up"
    elapsed0, held0 = resume_point(plan, float(attrs["elapsed_s"]), float(attrs["held_s"]),
                                   gap_s, resumed_awaiting_step(attrs))
    assert elapsed0 - held0 == pytest.approx(60.0)  # the plan stands at i-down's start
    clock2 = FakeClock()
    counter2 = FakeCounter(clock2, [passages(500 + k * PERIOD, 1, seq0=k) for k in range(1200)])
    op2 = Operator(counter2, after=30)
    out = Collector()
    e2 = RunEngine(plan, counter2, None, [out], counter_hz=HZ, clock=clock2, operator=op2,
                   session0=1, elapsed0=elapsed0, held0=held0,
                   position0=attrs["bench_position"])
    assert e2.run().status == "complete" and op2.requests == ["i-down"]  # asked again
    segs = out.rows("segments")
    assert [s["position"] for s in segs] == ["i-down"]
    ticks = [r["ticks"] for r in out.rows("counter")]
    assert (ticks[-1] - segs[0]["start_tick"]) / HZ == pytest.approx(60.0, abs=1.0)  # whole


def test_without_a_turn_awaited_a_resume_counts_the_gap_as_plan_time():
    from sphbench.ground.plan import resume_point

    plan = position_plan([Step(0.08, 60.0)], ["i-up", "i-down"])
    assert resume_point(plan, 30.0, 5.0, 10.0) == (40.0, 5.0)
    assert resume_point(plan, 30.0, 5.0, 10.0, awaiting_step=7) == (40.0, 5.0)  # not a step


# the simulated bench, end to end ----------------------------------------------------------
def run_cli(*args):
    """``sphbench *args`` in this process, as a finished process would report it."""
    rc, out, err = cli.run_cli(*args)
    return SimpleNamespace(returncode=rc, stdout=out, stderr=err)


def _make_program(path):
    r = run_cli("acquire", "--sim", "--speed", "max", "--positions", "i-up,i-down,k-up,i-up",
                "--dwell", "12m", "--settle", "3m", "--seed", "4", "--set",
                "thermal.amplitude_k=0", "-o", str(path), "--quiet")
    assert r.returncode == 0, r.stderr
    path.with_suffix(".log").unlink(missing_ok=True)


@pytest.fixture(scope="session")
def program(tmp_path_factory):
    """Three positions of 12 minutes, 3 of settle, the first visited again at the end (the
    wander between segments measured by the two), the simulated operator taking 2 minutes
    of simulated time for each turn; a lab at constant temperature (no thermal drift to
    mix into the differences). Made once for every worker; the tests only read it."""
    return made_once(tmp_path_factory, "program.h5", _make_program)


def test_the_measured_rates_by_position_agree_with_the_model(program):
    j = json.loads(run_cli("analyze", str(program), "--json").stdout)
    pos = j["positions"]
    assert pos["reference"] == "i-up"
    assert [q["position"] for q in pos["points"]] == ["i-up", "i-down", "k-up"]
    for q in pos["points"][1:]:
        # the model's steady orbit of the turned design at the same drive, within three of
        # the rate's uncertainties (which carry the wander between the segments)
        assert abs(q["rate_s_per_day"] - q["model_rate_s_per_day"]) < 3 * q["rate_stderr_s_per_day"]
    assert pos["points"][0]["segments"] == [0, 3]
    assert pos["largest"]["b"] == "i-down" and pos["largest"]["difference_s_per_day"] < -500
    assert any("wander between segments, from the positions visited more than once" in n
               for n in j["notes"])


def test_the_wander_between_segments_is_measured_by_the_visits_again():
    """Paule and Mandel's between-segment variance over positions visited more than once:
    none without a second visit, zero where the visits agree within their errors, and with
    a wander, errors that hold (the position rates' z of unit scatter)."""
    from sphbench.analysis.noise import few_dof_factor
    from sphbench.analysis.positions import between_segment_variance

    names = ["i-up", "i-down", "k-up"]
    tau2, dof = between_segment_variance(np.array([1.0, 2.0, 3.0]), np.ones(3), names)
    assert np.isnan(tau2) and dof == 0
    program = names * 2
    assert between_segment_variance(np.array([0.0, 5.0, 9.0, 0.1, 5.1, 8.9]), np.ones(6),
                                    program) == (0.0, 3)
    rng = np.random.default_rng(7)
    sigma, tau, z = 0.3, 2.0, []
    for _ in range(2000):
        t = sigma * rng.standard_normal(6) + tau * rng.standard_normal(6)
        tau2, dof = between_segment_variance(t, np.full(6, sigma), program)
        se = np.sqrt(sigma**2 + few_dof_factor(dof) * tau2)
        # i-down against i-up, each the mean of its two visits (truth 0): the difference's
        # variance is se^2 / 2 twice
        z.append((t[[1, 4]].mean() - t[[0, 3]].mean()) / se)
    z = np.array(z)
    assert 0.85 < np.std(z) < 1.2 and np.mean(np.abs(z) > 3) < 0.03


def test_the_turn_and_its_settle_are_left_out_of_each_position(program):
    import h5py

    with h5py.File(program, "r") as f:
        seg = {k: f["segments"][k][...] for k in ("start_tick", "settle_tick", "end_tick")}
        positions = list(f["segments/position"].asstr()[...])
        kinds = list(f["events/kind"].asstr()[...])
        ticks = f["events/ticks"][...]
        assert json.loads(f.attrs["plan"])[1]["position"] == "i-down"
        assert f.attrs["position"] == "i-up"
    assert positions == ["i-up", "i-down", "k-up", "i-up"]
    turns = ticks[[k == "position-turn" for k in kinds]]
    done = ticks[[k == "position" for k in kinds]]
    assert len(turns) == len(done) == 3
    for k in (1, 2, 3):
        # the previous segment ends at the request; this one starts at the confirmation,
        # which comes once the simulated operator's 2 minutes are over (how much later
        # depends on the machine, not on the protocol), and is fitted from 3 minutes after it
        assert seg["end_tick"][k - 1] <= turns[k - 1] < seg["start_tick"][k]
        assert (seg["start_tick"][k] - turns[k - 1]) / 32768 >= 120 - 0.5
        assert (seg["settle_tick"][k] - seg["start_tick"][k]) / 32768 == pytest.approx(180, abs=0.1)


def test_acquire_refuses_bad_positions_in_one_line(tmp_path):
    for args, words in ((["--position", "sideways"], "unknown"),
                        (["--position", "0,0,0"], "zero vector"),
                        (["--positions", "i-up,i-down", "--dwell", "1h", "--settle", "2h"],
                         "shorter than --dwell"),
                        (["--positions", "i-up"], "two positions"),
                        (["--positions", "i-up,i-down"], "needs --dwell"),
                        (["--position", "k-down", "--hours", "0.01"], "buckling")):
        out = tmp_path / "x.h5"
        r = run_cli("acquire", "--sim", "--speed", "max", *args, "-o", str(out))
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1 and words in lines[0], (args, r.stderr)
        assert not out.exists()  # nothing recorded


# the certificate -------------------------------------------------------------------------
def day(position, cls, rate, temp=23.0, se=0.1):
    d = Day("run.h5", position, cls, temp, 0.0, 1000, 0.23, 1e-9)
    d.rate_s_per_day, d.rate_stderr_s_per_day = rate, se
    return d


def test_the_seven_criteria_as_the_standard_defines_them():
    days = [day("k-up", "vertical", 1.0), day("k-up", "vertical", 2.0),
            day("j-up", "vertical", 3.0), day("j-up", "vertical", 1.0),
            day("i-up", "horizontal", 4.0), day("i-up", "horizontal", 5.0),
            day("i-up", "horizontal", 9.0, temp=8.0), day("i-up", "horizontal", 3.0),
            day("i-up", "horizontal", -3.0, temp=38.0), day("i-up", "horizontal", 0.5)]
    c = certify(days, dict(COSC_LIMITS), 0.23, 86400.0)
    v = {k.name: k for k in c.criteria}
    assert v["mean_daily_rate"].value == pytest.approx(16.0 / 6)
    assert v["mean_variation"].value == pytest.approx((1 + 2 + 1) / 3)
    assert v["greatest_variation"].value == pytest.approx(2.0)
    # ISO 3159 by hand: D = vertical mean - horizontal mean; P = the largest |r - C|;
    # R = the resumption day - the mean of days 1 and 2
    assert v["vertical_minus_horizontal"].value == pytest.approx(7.0 / 4 - 4.5)
    assert v["largest_variation"].value == pytest.approx(5.0 - 16.0 / 6)
    assert v["largest_variation"].stderr == pytest.approx(0.1 * math.sqrt((5 / 6) ** 2 + 5 / 36))
    assert v["thermal_variation"].value == pytest.approx((-3.0 - 9.0) / 30.0)
    assert v["thermal_variation"].passed is True
    assert v["rate_resumption"].value == pytest.approx(0.5 - 1.5)
    # between +6 and +8 the sign decides: D = +7 passes (-6 .. +8), its opposite fails
    flip = [day("k-up", "vertical", 8.0), day("k-up", "vertical", 8.0),
            day("i-up", "horizontal", 1.0), day("i-up", "horizontal", 1.0)]
    d = {k.name: k for k in certify(flip, dict(COSC_LIMITS), 0.23, 86400.0).criteria}
    assert d["vertical_minus_horizontal"].value == pytest.approx(7.0)
    assert d["vertical_minus_horizontal"].passed is True
    assert v["mean_variation"].stderr == pytest.approx(math.sqrt(3 * 0.02) / 3)
    assert c.passed is True
    days[0].rate_s_per_day = -20.0  # a bad day fails the mean and the largest variation
    c = certify(days, dict(COSC_LIMITS), 0.23, 86400.0)
    assert c.passed is False


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium)")
def test_certificate_on_a_program_prints_json_and_a_page_a_browser_renders(program, tmp_path):
    page = tmp_path / "certificate.html"
    r = run_cli("certificate", str(program), "--day", "4m", "--nominal-period", "0.2303",
                "--json", "--html", str(page))
    assert r.returncode == 0, r.stderr
    j = json.loads(r.stdout)
    names = [c["name"] for c in j["criteria"]]
    assert names == list(COSC_LIMITS)
    hv = j["criteria"][names.index("vertical_minus_horizontal")]
    assert hv["value"] is not None and hv["passed"] is False  # i-down's -538 s/day
    assert j["passed"] is False and any("not the standard's 24 h" in n for n in j["notes"])
    dom = subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu",
                          "--dump-dom", page.as_uri()], capture_output=True, text=True,
                         timeout=300).stdout
    assert "Chronometer test report" in dom and dom.count("<tr") >= 8 and "FAIL" in dom


def test_a_run_without_a_test_day_is_named_in_the_notes(program):
    """Twelve-minute segments give no 40-minute test day: the run is named, with why."""
    from sphbench.analysis.certificate import certificate

    sample = ROOT / "data_samples" / "chronometry-1h.h5"
    c = certificate([program, sample], day_s=2400.0)
    assert c.days and all(Path(d.file).name == sample.name for d in c.days)
    named = [n for n in c.notes if n.startswith(Path(program).name)]
    assert len(named) == 1 and "no test day" in named[0] and "needs 0.333333 h" in named[0]
    r = run_cli("certificate", str(program), str(sample), "--day", "40m", "--json")
    assert r.returncode == 0, r.stderr
    assert any(n.startswith(Path(program).name) for n in json.loads(r.stdout)["notes"])


def test_a_segment_without_a_second_visit_is_bounded_beside_the_noise_it_carries():
    """Without a second visit each segment carries the largest white FM its variances
    allow: beside the noise model its error already holds, not beside none, which counted
    the white FM the model sees a second time (dithered programs over-quoted tenfold)."""
    from sphbench.analysis.chronometry import PieceFit, period_and_white_stderr
    from sphbench.analysis.estimates import period_uncertainty
    from sphbench.analysis.noise_choice import noise_model
    from sphbench.analysis.stability import regular_phase, stability
    from sphbench.analysis.unseen import segment_unseen_variance

    for seed in range(4):
        rng = np.random.default_rng(seed)
        n, period = 2400, 0.2303  # a 9-minute segment: 20 us of white PM, 2 us a cycle of FM
        i = np.arange(n, dtype=float)
        t = period * i + 20e-6 * rng.standard_normal(n) + np.cumsum(2e-6 * rng.standard_normal(n))
        pieces = [PieceFit(t - t[0], i, 0)]
        per, white = period_and_white_stderr(pieces)
        r = pieces[0].t - per * i
        model = noise_model(stability(regular_phase(r - r.mean(), i)[0], per))
        seen = period_uncertainty(pieces, white, model).parts["white FM"]
        alone = segment_unseen_variance(pieces, white, per, 32768.0, False)
        beside = segment_unseen_variance(pieces, white, per, 32768.0, False, model)
        assert alone > seen  # the seen white FM, and more
        assert 0.0 <= beside < seen and beside < 0.3 * alone  # only what they allow beyond
