"""The acquisition engine with scripted fakes: no pty, no socket, no compiled model.

A fake counter hands out a script of event batches, one batch a read; a fake clock moves
50 ms of host time with each read (the driver's serial timeout); a fake source records what
it was told. Every run here takes milliseconds.
"""

import subprocess
import sys

import pytest

from sphbench.acquisition import RunEngine, RunReducer
from sphbench.acquisition.engine import CounterLost
from sphbench.acquisition.reducer import Record, Row, SegmentEnd
from sphbench.ground.plan import Step, constant_plan, sweep_plan
from sphbench.instruments.counter_protocol import (
    Banner,
    Corrupt,
    Heartbeat,
    LinkEvent,
    Missing,
    Passage,
    PositionSample,
)
from sphbench.instruments.errors import InstrumentTimeout, InstrumentUnreachable

HZ = 32768
PERIOD = 7550  # ticks, about 230 ms


class FakeClock:
    def __init__(self) -> None:
        self.t = 1.8e9

    def wall(self) -> float:
        return self.t

    def monotonic(self) -> float:
        return self.t


class FakeCounter:
    """Hands out ``script`` one batch a read, then nothing (and time keeps running)."""

    port = "fake-counter"

    def __init__(self, clock: FakeClock, script, step_s: float = 0.05) -> None:
        self.clock = clock
        self.script = list(script)
        self.step_s = step_s
        self.reads = 0

    def read_events(self):
        self.reads += 1
        self.clock.t += self.step_s
        return self.script.pop(0) if self.script else []

    def drain(self):
        """What a driver holds at the end: ``held`` (a list of events), once."""
        out, self.held = getattr(self, "held", []), []
        return out


class FakeSource:
    resource = "fake-source"

    def __init__(self, fail=None, tripped=lambda: False) -> None:
        self.calls = []
        self.fail = fail or {}
        self.tripped = tripped
        self.errors_queued = []

    def _do(self, name, *args):
        self.calls.append((name, *args))
        exc = self.fail.get(name)
        if exc is not None:
            self.fail.pop(name)
            raise exc

    def open(self):
        self._do("open")

    def close(self):
        self._do("close")

    def configure_current_source(self, vlim):
        self._do("configure", vlim)

    def set_current(self, amps):
        self._do("set_current", amps)

    def output(self, on):
        self._do("output", on)

    def poll(self):
        self._do("poll")
        return 0.5, 0.08, self.tripped(), bool(self.errors_queued)

    def errors(self):
        out, self.errors_queued = self.errors_queued, []
        return out


class Collector:
    def __init__(self) -> None:
        self.out = []
        self.idles = 0

    def emit(self, out) -> None:
        self.out.append(out)

    def idle(self, engine) -> None:
        self.idles += 1

    def rows(self, table):
        return [o.values for o in self.out if isinstance(o, Row) and o.table == table]

    def kinds(self):
        return [o.kind for o in self.out if isinstance(o, Record)]


def passages(first_tick, n, seq0=0, period=PERIOD):
    return [Passage(seq0 + k, first_tick + k * period, first_tick + k * period, 0.0)
            for k in range(n)]


def engine(script, plan=None, source=None, **kw):
    clock = FakeClock()
    sink = Collector()
    e = RunEngine(plan or constant_plan(0.08, None), FakeCounter(clock, script),
                  source, [sink], counter_hz=HZ, clock=clock, **kw)
    return e, sink, clock


def test_every_passage_becomes_a_row_and_the_run_ends_at_its_duration():
    batches = [passages(1000 + k * 10 * PERIOD, 10, seq0=10 * k) for k in range(100)]
    e, sink, _ = engine(batches, plan=constant_plan(0.08, 60.0))
    end = e.run()
    assert (end.status, end.reason) == ("complete", "duration reached")
    rows = sink.rows("counter")
    # it ends at the first passage 60 counter seconds in, though that read brought more
    assert e.elapsed >= 60.0 and (rows[-2]["ticks"] - 1000) / HZ < 60.0 and len(rows) % 10
    assert [r["ticks"] for r in rows] == [1000 + k * PERIOD for k in range(len(rows))]
    assert sink.kinds()[0] == "segment" and sink.kinds()[-1] == "end"
    assert isinstance(sink.out[-2], SegmentEnd) and sink.out[-2].end_tick == rows[-1]["ticks"]
    assert e.stats.passages == len(rows)
    assert e.fit.period == pytest.approx(PERIOD / HZ)


def test_stop_ends_the_run_as_interrupted_with_the_reason():
    e, sink, _ = engine([passages(0, 5)] * 3)
    e.stop("SIGTERM")
    end = e.run()
    assert end.status == "interrupted" and "SIGTERM" in end.reason
    assert sink.kinds()[-1] == "end"


def test_stall_and_restart_are_logged_once_each():
    hb = [Heartbeat(5 + k, (k + 1) * HZ, (k + 1) * HZ, 0, 0.0) for k in range(8)]
    script = [passages(0, 5), *[[h] for h in hb], passages(9 * HZ, 3, seq0=20)]
    e, sink, _ = engine(script, plan=constant_plan(0.08, 9.0 + 2 * PERIOD / HZ - 1e-6))
    assert e.run().status == "complete"
    kinds = sink.kinds()
    assert kinds.count("stall") == 1 and kinds.count("restart") == 1
    assert kinds.index("stall") < kinds.index("restart")
    assert any("stalled" in w for w in e.stats.warnings)


@pytest.mark.parametrize("inferred", [False, True])
def test_a_reset_starts_a_new_session_and_bridges_elapsed_with_host_time(inferred):
    # inferred: no banner came through; the driver saw the count start again
    banner = Banner(1, "1.0.0", 32768.0, 1, 64, 0.0, inferred=inferred)
    script = [passages(100_000, 20), [banner], passages(40_000, 20)]
    e, sink, clock = engine(script, give_up_s=1.0)
    with pytest.raises(CounterLost):  # the script ends; the fake counter falls silent
        e.run()
    rows = sink.rows("counter")
    assert {r["session"] for r in rows[:20]} == {0} and {r["session"] for r in rows[20:]} == {1}
    assert "reset" in sink.kinds() and e.stats.resets == 1
    said = [o.message for o in sink.out if isinstance(o, Record) and o.kind == "reset"]
    assert ("banner lost" in said[0]) == inferred
    # the second session continues from the first one's end plus the host gap (0.05 s a read)
    first_span = 19 * PERIOD / HZ
    assert e.elapsed == pytest.approx(first_span + 0.05 + 19 * PERIOD / HZ, abs=1e-6)


def test_corrupt_missing_and_link_events_are_recorded_not_dropped():
    script = [passages(0, 3), [Corrupt(b"R 4 xx*0000", "checksum mismatch", 0.0)],
              [Missing(4, 7, 3, 0.0)], [LinkEvent("lost", "gone", 0.0)],
              [LinkEvent("reconnected", "/dev/ttyACM1", 0.0)],
              [PositionSample(8, 9000, 9000, 512, 0.0)], passages(10 * PERIOD, 3, seq0=9)]
    e, sink, _ = engine(script)
    e.duration = 12 * PERIOD / HZ - 1e-9
    e.run()
    kinds = sink.kinds()
    for k in ("corrupt", "missing", "link-lost", "link-reconnected"):
        assert k in kinds
    s = e.stats
    assert (s.corrupt, s.missing_lines, s.link_losses, s.reconnects, s.positions) == (1, 3, 1, 1, 1)
    assert len(sink.rows("counter/position")) == 1 and len(sink.rows("counter")) == 6


def test_a_line_the_driver_still_holds_at_the_runs_end_is_recorded():
    """A line held until the next one decides it (the first of a new count?) is read
    before the end: the engine drains the driver at the end and keeps it, as corrupt."""
    e, sink, _ = engine([passages(0, 4)])
    e.duration = 3 * PERIOD / HZ - 1e-9
    e.counter.held = [Corrupt(b"R 3 40000*0000", "unconfirmed: the run ended", 0.0)]
    e.run()
    kinds = sink.kinds()
    assert e.stats.corrupt == 1 and "corrupt" in kinds
    assert kinds.index("corrupt") < len(kinds) - 1  # before the end's own record


def test_segments_follow_the_plan_in_counter_time_and_set_the_source():
    plan = sweep_plan(0.08, [0.06], dwell_s=10.0, settle_s=2.0)  # 3 segments of 10 s
    batches = [passages(k * PERIOD, 1, seq0=k) for k in range(200)]
    src = FakeSource()
    e, sink, _ = engine(batches, plan=plan, source=src, drive_poll_s=5.0)
    e.run()
    segs = sink.rows("segments")
    assert [s["current_a"] for s in segs] == [0.08, 0.06, 0.08]
    starts = [s["start_tick"] / HZ for s in segs]
    assert starts[0] == 0 and 10.0 <= starts[1] < 10.3 and 20.0 <= starts[2] < 20.3
    assert all(s["settle_tick"] - s["start_tick"] == 2 * HZ for s in segs)
    assert [c[1] for c in src.calls if c[0] == "set_current"] == [0.08, 0.06, 0.08]
    ends = [o.end_tick for o in sink.out if isinstance(o, SegmentEnd)]
    assert ends[:2] == [segs[1]["start_tick"], segs[2]["start_tick"]]
    # a drive reading every 5 counter seconds, from the start
    drive = sink.rows("drive")
    assert 6 <= len(drive) <= 8 and drive[0]["current_a"] == 0.08


def test_compliance_is_recorded_when_it_begins_and_ends():
    state = {"n": 0}

    def tripped():
        state["n"] += 1
        return 2 <= state["n"] <= 3

    batches = [passages(k * PERIOD, 1, seq0=k) for k in range(120)]
    e, sink, _ = engine(batches, plan=constant_plan(0.08, 25.0), source=FakeSource(tripped=tripped),
                        drive_poll_s=5.0, vlim_v=0.3)
    e.run()
    kinds = sink.kinds()
    assert kinds.count("compliance") == 1 and kinds.count("compliance-end") == 1
    assert e.stats.compliance == 1
    assert [r["tripped"] for r in sink.rows("drive")][:5] == [0, 1, 1, 0, 0]


def test_source_errors_are_logged_and_a_lost_source_is_brought_up_again():
    src = FakeSource(fail={"poll": InstrumentUnreachable("fake-source: connection lost")})
    src.errors_queued = []
    brought = []

    def bring_up(source, vlim, current):
        brought.append((vlim, current))

    batches = [passages(k * PERIOD, 1, seq0=k) for k in range(120)]
    e, sink, _ = engine(batches, plan=constant_plan(0.07, 25.0), source=src, drive_poll_s=5.0,
                        vlim_v=1.5, bring_up_source=bring_up)
    e.run()
    kinds = sink.kinds()
    assert kinds.count("source-error") == 1 and kinds.count("source-reconnect") == 1
    assert brought == [(1.5, 0.07)]  # the same bring-up as at the start of a run
    assert [c[0] for c in src.calls].count("open") == 1


def test_errors_the_instrument_queued_are_each_an_event():
    src = FakeSource()
    src.errors_queued = [(-221, "Settings conflict"), (-222, "Data out of range")]
    batches = [passages(k * PERIOD, 1, seq0=k) for k in range(40)]
    e, sink, _ = engine(batches, plan=constant_plan(0.08, 5.0), source=src)
    e.run()
    errs = [o.detail for o in sink.out if isinstance(o, Record) and o.kind == "source-error"]
    assert errs == ["-221 Settings conflict", "-222 Data out of range"]


def test_a_timeout_of_the_source_does_not_stop_the_run():
    src = FakeSource(fail={"set_current": InstrumentTimeout("no answer")})
    batches = [passages(k * PERIOD, 1, seq0=k) for k in range(40)]
    e, sink, _ = engine(batches, plan=constant_plan(0.08, 5.0), source=src)
    assert e.run().status == "complete"
    assert "source-error" in sink.kinds()


def test_silence_is_noted_and_then_the_run_gives_up():
    e, sink, clock = engine([passages(0, 3)], give_up_s=10.0)
    with pytest.raises(CounterLost, match="nothing received for 10 s"):
        e.run()
    kinds = sink.kinds()
    assert kinds.count("link-silent") == 1 and kinds[-1] == "end"
    assert e.end.status == "failed"


def test_lines_after_silence_are_noted_as_alive():
    script = [passages(0, 3)] + [[]] * 70 + [passages(3 * PERIOD, 3, seq0=3)]
    e, sink, _ = engine(script, plan=constant_plan(0.08, 5 * PERIOD / HZ - 1e-6))
    e.run()
    kinds = sink.kinds()
    assert kinds.index("link-silent") < kinds.index("link-alive")


def test_a_resumed_run_continues_its_session_and_elapsed_time():
    e, sink, _ = engine([[p] for p in passages(500, 40)], plan=constant_plan(0.08, 100.0), session0=2,
                        elapsed0=95.0)
    e.run()
    rows = sink.rows("counter")
    assert {r["session"] for r in rows} == {2}
    assert e.elapsed >= 100.0
    assert len(rows) < 40  # only 5 more counter seconds were wanted


def test_the_reducer_alone_is_pure():
    r = RunReducer(HZ)
    out = r.on_counter(Passage(0, 10, 10, 1.0), now=5.0)
    assert out == [Row("counter", {"ticks": 10, "seq": 0, "host_time": 1.0, "session": 0})]
    assert r.on_counter(object(), now=5.0) == []
    seg = r.enter_segment(0, Step(0.08, 10.0, 1.0), now=6.0)
    assert seg[0].values["settle_tick"] == 10 + HZ and seg[1].kind == "segment"


def test_the_engine_imports_no_transport_no_twin_and_no_compiled_model():
    code = ("import sys, sphbench.acquisition; bad = [m for m in sys.modules if m.split('.')[0] "
            "in ('serial', 'pyvisa', 'h5py') or m.startswith(('sphbench.sim.twins', "
            "'sphbench.sim.model._kernel'))]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_log_is_a_subscriber_with_the_records_levels(caplog):
    import logging

    from sphbench.acquisition.sinks import LogSink

    script = [passages(0, 3), [Missing(3, 5, 2, 0.0)], passages(5 * PERIOD, 2, seq0=5)]
    clock = FakeClock()
    e = RunEngine(constant_plan(0.08, 6 * PERIOD / HZ - 1e-6), FakeCounter(clock, script), None,
                  [LogSink()], counter_hz=HZ, clock=clock)
    with caplog.at_level(logging.INFO, logger="sphbench.acquisition"):
        e.run()
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert warnings == ["2 line(s) missing"]
    assert any(r.getMessage().startswith("end ") for r in caplog.records)


def test_a_driven_source_is_not_sent_the_first_current_again():
    """The command layer brought the source up at the segment the run resumes in: the engine
    sends the drive once per change, never the plan's first current on top of it."""
    src = FakeSource()
    plan = sweep_plan(0.08, [0.06], 10.0, 0.0)  # 80, 60, 80 mA, 10 s each
    e, sink, _ = engine([[p] for p in passages(500, 100)], plan=plan, source=src, elapsed0=12.0,
                        driven=True)
    e.run()
    sets = [c[1] for c in src.calls if c[0] == "set_current"]
    assert sets == [0.08]  # only the change into segment 3; segment 2's 60 mA was brought up
    assert [r["current_a"] for r in sink.rows("segments")] == [0.06, 0.08]


def test_status_lines_of_a_sweep_are_the_segments_own():
    """The running period restarts at every drive step: a status line never mixes drives."""
    from sphbench.acquisition.display import status_line

    plan = sweep_plan(0.08, [0.06], 10.0, 0.0)  # 80, 60, 80 mA, 10 s each
    slow = 7580  # ticks: the 60 mA segment's period, far from the others' 7550
    ticks, t = [], 500
    while t < 30 * HZ + 10 * PERIOD:
        ticks.append(t)
        t += slow if 10 * HZ <= t < 20 * HZ else PERIOD
    events = [Passage(k, x, x, 0.0) for k, x in enumerate(ticks)]
    e, _, _ = engine([[p] for p in events], plan=plan)
    e.run()
    line = status_line(e)
    assert "segment 3/3 at 80 mA" in line
    assert f"period {PERIOD / HZ * 1e3:.6f} ms" in line  # segment 3 alone, not the mixture


def test_a_babbling_cable_gives_a_bounded_number_of_events():
    from sphbench.acquisition.reducer import EVENTS_IN_FULL, SUMMARY_EVERY

    n = EVENTS_IN_FULL + 2 * SUMMARY_EVERY + 7
    garbage = [Corrupt(b"\x00garbage", "no checksum", 0.0) for _ in range(n)]
    e, sink, _ = engine([garbage, *[[p] for p in passages(500, 20)]], plan=constant_plan(0.08, 4.0))
    e.run()
    assert e.stats.corrupt == n  # every one counted
    corrupt = [o for o in sink.out if isinstance(o, Record) and o.kind == "corrupt"]
    assert len(corrupt) == EVENTS_IN_FULL + 2  # the first ones, then one a SUMMARY_EVERY
    assert f"({EVENTS_IN_FULL + 2 * SUMMARY_EVERY} in all)" in corrupt[-1].detail


def test_another_counter_on_the_port_mid_run_stops_the_run():
    from sphbench.acquisition.engine import ForeignCounter

    first = Banner(2, "1.1.0", 32768.0, 1, 64, 0.0)
    other = Banner(2, "9.9.9", 16000000.0, 1, 64, 0.0)
    e, sink, _ = engine([[first], [p for p in passages(500, 10)], [other], passages(100, 10)])
    with pytest.raises(ForeignCounter, match="1.6e.07 Hz"):
        e.run()
    assert "foreign-counter" in sink.kinds() and e.end.status == "failed"
    assert len(sink.rows("counter")) == 10  # nothing of the other device's


def test_the_measured_drive_is_compared_with_the_set_one():
    """A current away from the set level is an event; one that stays near zero (someone
    switched the output off) ends the run with the drive made safe (issue 22, item 2)."""
    from sphbench.acquisition.engine import DriveLost

    readings = iter([0.08, 0.0795, 0.070, 0.080, 0.0, 0.0, 0.0, 0.0])
    src = FakeSource()
    src.poll = lambda: (0.5, next(readings), False, False)
    e, sink, _ = engine([[p] for p in passages(500, 400)], source=src, drive_poll_s=1.0)
    with pytest.raises(DriveLost, match="0.000 mA"):
        e.run()
    kinds = sink.kinds()
    assert kinds.count("drive-mismatch") == 2 and kinds.count("drive-ok") == 1
    assert e.end.status == "failed"


def test_a_flapping_pps_gives_a_bounded_number_of_events():
    """A receiver that loses and finds its fix every 5 s (120k outages a week): every outage
    counted, its events limited as a line fault's are."""
    from sphbench.acquisition.reducer import EVENTS_IN_FULL, SUMMARY_EVERY
    from sphbench.instruments.counter_protocol import Heartbeat, PpsEdge

    r = RunReducer(HZ)
    n = EVENTS_IN_FULL + SUMMARY_EVERY + 3
    out, seq, t = [], 0, 0
    for _ in range(n):  # an edge, then 5 s of heartbeats without one
        out += r.on_counter(PpsEdge(seq, t, t, 0.0), now=0.0)
        for _ in range(5):
            seq, t = seq + 1, t + HZ
            out += r.on_counter(Heartbeat(seq, t, t, 0, 0.0), now=0.0)
        seq += 1
    assert r.stats.pps_outages == n
    lost = [o for o in out if isinstance(o, Record) and o.kind == "pps-lost"]
    back = [o for o in out if isinstance(o, Record) and o.kind == "pps-back"]
    assert len(lost) == EVENTS_IN_FULL + 1 and f"({EVENTS_IN_FULL + SUMMARY_EVERY} in all)" in lost[-1].detail
    assert len(back) <= EVENTS_IN_FULL + 1
