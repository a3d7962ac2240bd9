"""The pure part of a run: events in; rows, log records and statistics out.

Nothing here reads a clock, a port or a file. The engine passes host time in (``now``, s
since the epoch, metadata only); elapsed time is counted in counter ticks, and a counter
reset is bridged with the host time between the last tick before it and the banner.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field

from sphbench.acquisition.fit import RunningFit
from sphbench.ground.plan import Step
from sphbench.instruments.counter_protocol import (
    Banner,
    Corrupt,
    Heartbeat,
    LinkEvent,
    Missing,
    Passage,
    PositionSample,
    PpsEdge,
    Temperature,
)

STALL_AFTER_S = 3.0  # counter seconds of heartbeats without a passage
PPS_LOST_AFTER_S = 3.0  # counter seconds of heartbeats without a PPS edge, once there were some
# an edge this many ticks from a whole number of seconds after the last good one (at the
# counter's measured rate) is a glitch
PPS_GLITCH_TICKS = 10
# a babbling cable must not grow the file without bound: of each kind of line fault, the
# first EVENTS_IN_FULL are each an event; after that one event every SUMMARY_EVERY, saying
# how many were counted since (the counts in the summary stay exact)
EVENTS_IN_FULL = 100
SUMMARY_EVERY = 1000
# the measured drive against the set one: a difference beyond DRIVE_TOLERANCE (relative, plus
# DRIVE_FLOOR_A) is an event; DRIVE_LOST_AFTER readings in a row below half the set current
# (the output switched off by someone else, a broken wire) end the run with the drive safe
DRIVE_TOLERANCE = 0.05
DRIVE_FLOOR_A = 1e-4
DRIVE_LOST_AFTER = 3


@dataclass(frozen=True, slots=True)
class Row:
    """One row for a table of the run file (docs/run-format.md): ``table`` and its columns."""

    table: str
    values: dict


@dataclass(frozen=True, slots=True)
class SegmentEnd:
    """The latest segment ended at counter value ``end_tick``."""

    end_tick: int


@dataclass(frozen=True, slots=True)
class Record:
    """An entry of the run's event log: what happened, when (counter tick, host time s),
    in which counter session; ``level`` is a logging level and ``message`` the plain text
    for a person (None for routine entries)."""

    kind: str
    detail: str
    ticks: int
    host_time: float
    session: int
    level: int = logging.INFO
    message: str | None = None


Output = Row | SegmentEnd | Record


@dataclass
class Stats:
    """What happened so far, for the display and the summary (currents A, voltages V)."""

    passages: int = 0
    heartbeats: int = 0
    positions: int = 0
    corrupt: int = 0
    missing_lines: int = 0
    resets: int = 0
    link_losses: int = 0
    reconnects: int = 0
    compliance: int = 0
    source_errors: int = 0
    temperatures: int = 0
    bad_temperatures: int = 0
    temperature_c: float = math.nan  # the latest good reading (degrees C)
    pps_edges: int = 0  # edges of the 1 PPS reference
    pps_outages: int = 0  # times the edges stopped
    current_a: float = math.nan
    voltage_v: float = math.nan
    tripped: bool = False
    warnings: list[str] = field(default_factory=list)
    warning_count: int = 0

    def warn(self, text: str) -> None:
        self.warning_count += 1
        self.warnings.append(text)
        del self.warnings[:-5]


class RunReducer:
    """Turns the run's inputs into outputs; keeps the counts and the running fit.

    ``session0`` and ``elapsed0`` (counter seconds) continue a resumed run.
    """

    def __init__(self, counter_hz: float, session0: int = 0, elapsed0: float = 0.0,
                 stall_after_s: float = STALL_AFTER_S, now0: float = math.nan) -> None:
        self.f = counter_hz
        self.session = session0
        self.stats = Stats()
        self.fit = RunningFit(counter_hz)
        self.stall_after_s = stall_after_s
        self.last_tick = 0
        self.last_host = now0  # host time of the latest tick (s since the epoch)
        self._session_first: int | None = None
        self._session_base = elapsed0
        self._last_passage_elapsed = elapsed0
        self._stalled = False
        self._sensor_bad = False
        self._last_pps_elapsed: float | None = None  # counter s of the latest PPS edge
        self._pps_lost = False
        # (session, first good tick, last good tick, seconds between them)
        self._pps_good: tuple[int, int, int, int] | None = None
        self._pps_odd = 0  # glitched edges in a row since it
        self.segment = -1
        self._fault_counts: dict[str, int] = {}
        self.set_current_a: float | None = None  # the segment's set level (A)
        self._drive_off = False  # the measured current is away from the set one
        self._drive_low = 0  # readings in a row below half the set current
        self.drive_lost: str | None = None  # why the drive is gone (the run must stop)
        self.banner: Banner | None = None  # the counter the run started with
        self.foreign: str | None = None  # why the counter on the port is not that one any more

    @property
    def elapsed(self) -> float:
        """Counter seconds since the run began, resets bridged with host time."""
        if self._session_first is None:
            return self._session_base
        return self._session_base + (self.last_tick - self._session_first) / self.f

    def record(self, kind: str, detail: str, now: float, level: int = logging.INFO,
               message: str | None = None) -> Record:
        """An event-log entry at the latest tick; a message at WARNING counts as a warning."""
        if message is not None and level >= logging.WARNING:
            self.stats.warn(message)
        return Record(kind, detail, self.last_tick, now, self.session, level, message)

    # counter ---------------------------------------------------------------------
    def _tick(self, tick: int, now: float) -> None:
        if self._session_first is None:
            self._session_first = tick
        self.last_tick = tick
        self.last_host = now

    def on_counter(self, ev: object, now: float) -> list[Output]:
        """One event from the counter driver."""
        s = self.stats
        W = logging.WARNING
        if isinstance(ev, Passage):
            self._tick(ev.tick, now)
            s.passages += 1
            self.fit.add(ev.tick)
            self._last_passage_elapsed = self.elapsed
            out: list[Output] = [Row("counter", {"ticks": ev.tick, "seq": ev.seq,
                                                 "host_time": ev.host_time,
                                                 "session": self.session})]
            if self._stalled:
                self._stalled = False
                out.append(self.record("restart", "passages again", now, W,
                                       "oscillator running again"))
            return out
        if isinstance(ev, Heartbeat):
            self._tick(ev.tick, now)
            s.heartbeats += 1
            out = [Row("counter/heartbeat", {"ticks": ev.tick, "position": ev.position,
                                             "host_time": ev.host_time, "session": self.session})]
            if not self._stalled and self.elapsed - self._last_passage_elapsed > self.stall_after_s:
                self._stalled = True
                out.append(self.record("stall", "heartbeats but no passage", now, W,
                                       "oscillator stalled: heartbeats arrive, passages do not"))
            last = self._last_pps_elapsed
            if (last is not None and not self._pps_lost
                    and self.elapsed - last > PPS_LOST_AFTER_S):
                self._pps_lost = True
                s.pps_outages += 1
                # a flapping receiver is rate-limited as a line fault is (counted in full)
                out += self._limited("pps-lost", f"no PPS edge for {self.elapsed - last:.0f} s",
                                     now, "GPS reference lost: no PPS edge; the analysis "
                                     "bridges the gap with the RTC")
            return out
        if isinstance(ev, PpsEdge):
            self._tick(ev.tick, now)
            s.pps_edges += 1
            out = [Row("reference", {"ticks": ev.tick, "host_time": ev.host_time,
                                     "session": self.session})]
            out += self._pps_glitch(ev.tick, now)
            if self._pps_lost:
                self._pps_lost = False
                out += self._limited("pps-back", f"after {self.elapsed - self._last_pps_elapsed:.0f} "
                                     "s without", now, "GPS reference back", logging.INFO)
            self._last_pps_elapsed = self.elapsed
            return out
        if isinstance(ev, PositionSample):
            self._tick(ev.tick, now)
            s.positions += 1
            return [Row("counter/position", {"ticks": ev.tick, "position": ev.position,
                                             "host_time": ev.host_time, "session": self.session})]
        if isinstance(ev, Temperature):
            return self._on_temperature(ev, now)
        if isinstance(ev, Banner):
            if self.banner is None:
                self.banner = ev
            elif (ev.protocol, ev.counter_hz) != (self.banner.protocol, self.banner.counter_hz):
                # another device, or other firmware, on the port: its ticks are another clock's
                self.foreign = (f"the counter now reports protocol v{ev.protocol} at "
                                f"{ev.counter_hz:g} Hz, the run began with v{self.banner.protocol} "
                                f"at {self.banner.counter_hz:g} Hz")
                return [self.record("foreign-counter", self.foreign, now, logging.ERROR,
                                    f"not the run's counter: {self.foreign}")]
            if self._session_first is None:
                return []  # the banner of the session we are in
            s.resets += 1
            gap = now - self.last_host if math.isfinite(self.last_host) else 0.0
            self._session_base = self.elapsed + max(gap, 0.0)
            self.session += 1
            self._session_first = None
            self.fit.restart()
            self.last_tick = 0
            if ev.inferred:
                return [self.record("reset", "counter restarted from zero; its banner did not "
                                    "come through (seen by the count starting again)", now, W,
                                    "counter reset (its banner lost on the line); new piece")]
            return [self.record("reset", f"counter restarted from zero, firmware {ev.firmware}",
                                now, W, "counter reset (banner); new piece")]
        if isinstance(ev, Corrupt):
            s.corrupt += 1
            return self._limited("corrupt", f"{ev.reason}: {ev.line[:80]!r}", now,
                                 f"corrupt line ({ev.reason})")
        if isinstance(ev, Missing):
            s.missing_lines += ev.count
            return self._limited("missing", f"{ev.count} line(s) before seq {ev.seq}", now,
                                 f"{ev.count} line(s) missing")
        if isinstance(ev, LinkEvent):
            if ev.what == "lost":
                s.link_losses += 1
                text = "counter link lost; reconnecting"
            else:
                s.reconnects += 1
                text = f"counter reconnected on {ev.detail}"
            return [self.record(f"link-{ev.what}", ev.detail, now, W, text)]
        return []  # replies to commands belong to whoever sent them

    def _pps_glitch(self, tick: int, now: float) -> list[Output]:
        """A PPS edge that is not a whole number of seconds after the last good one, counted
        at the counter's own rate (measured from the session's good edges, so that an outage
        of any length, at the DS3231's ppm, is no glitch): a receiver glitch (kept in
        /reference; the analysis leaves it out). Three in a row are a new phase of the
        receiver, taken as good from then on."""
        g = self._pps_good
        if g is None or g[0] != self.session:
            self._pps_good, self._pps_odd = (self.session, tick, tick, 0), 0
            return []
        _, first, last, seconds = g
        rate = (last - first) / seconds if seconds >= 16 else self.f
        d = tick - last
        steps = round(d / rate)
        off = abs(d - steps * rate)
        if steps >= 1 and off <= PPS_GLITCH_TICKS:
            self._pps_good, self._pps_odd = (self.session, first, tick, seconds + steps), 0
            return []
        self._pps_odd += 1
        if self._pps_odd >= 3:  # the receiver's new phase: counting starts again from it
            self._pps_good, self._pps_odd = (self.session, tick, tick, 0), 0
        return self._limited("pps-glitch", f"edge {off:.0f} ticks off the whole seconds", now,
                             "GPS reference glitch: a PPS edge off its second (left out of "
                             "the time base)")

    def _limited(self, kind: str, detail: str, now: float, message: str,
                 level: int = logging.WARNING) -> list[Output]:
        """An event of a fault that can repeat without end (a line, a flapping reference),
        rate-limited: EVENTS_IN_FULL, then one every SUMMARY_EVERY."""
        n = self._fault_counts[kind] = self._fault_counts.get(kind, 0) + 1
        if n <= EVENTS_IN_FULL:
            return [self.record(kind, detail, now, level, message)]
        if (n - EVENTS_IN_FULL) % SUMMARY_EVERY == 0:
            return [self.record(kind, f"{SUMMARY_EVERY} more since the last such event "
                                f"({n} in all); the latest: {detail}", now, level,
                                f"{n} {kind} line events so far (one event a {SUMMARY_EVERY})")]
        return []

    def _on_temperature(self, ev: Temperature, now: float) -> list[Output]:
        """A DS3231 reading: a row of /environment, NaN where the sensor gave nothing usable
        (the gap stays visible); the first bad reading of a run of them is a warning."""
        self._tick(ev.tick, now)
        s = self.stats
        good = ev.valid
        out: list[Output] = [Row("environment", {
            "ticks": ev.tick, "temperature_c": ev.celsius if good else math.nan,
            "host_time": ev.host_time, "session": self.session})]
        if good:
            s.temperatures += 1
            s.temperature_c = ev.celsius
            if self._sensor_bad:
                self._sensor_bad = False
                out.append(self.record("sensor-ok", f"{ev.celsius:.2f} C", now, logging.INFO))
            return out
        s.bad_temperatures += 1
        what = "no answer" if ev.text == "ERR" else f"garbage {ev.text!r}"
        if self._sensor_bad:
            out.append(self.record("sensor-bad", what, now))
        else:
            self._sensor_bad = True
            out.append(self.record("sensor-bad", what, now, logging.WARNING,
                                   f"temperature sensor: {what}; the run goes on"))
        return out

    # drive ------------------------------------------------------------------------
    def enter_segment(self, index: int, step: Step, now: float) -> list[Output]:
        """Segment ``index`` of the plan starts at the latest tick."""
        out: list[Output] = []
        if self.segment >= 0:
            out.append(SegmentEnd(self.last_tick))
            self.fit.restart()  # the running period is the segment's: drives are not mixed
        self.segment = index
        self.set_current_a = step.current_a
        self._drive_low = 0
        settle = self.last_tick + int(round(step.settle_s * self.f))
        out.append(Row("segments", {"start_tick": self.last_tick, "end_tick": -1,
                                    "current_a": step.current_a, "settle_tick": settle,
                                    "session": self.session, "position": step.position}))
        detail = {"index": index, "current_a": step.current_a, "settle_s": step.settle_s}
        if step.position:
            detail["position"] = step.position
        out.append(self.record("segment", json.dumps(detail), now))
        return out

    def await_position(self, position: str, now: float, message: str) -> list[Output]:
        """The bench is to be turned to ``position``: the running segment ends here (its
        passages after this belong to no segment: the turn and what follows it up to the
        operator's confirmation are in no fit)."""
        out: list[Output] = []
        if self.segment >= 0:
            out.append(SegmentEnd(self.last_tick))
            self.fit.restart()
        self.segment = -1
        out.append(self.record("position-turn", position, now, logging.WARNING, message))
        return out

    def on_drive(self, voltage_v: float, current_a: float, tripped: bool, vlim_v: float,
                 now: float) -> list[Output]:
        """One reading of the source."""
        s = self.stats
        out: list[Output] = []
        s.voltage_v, s.current_a = voltage_v, current_a
        if tripped and not s.tripped:
            s.compliance += 1
            out.append(self.record("compliance", f"limit {vlim_v:g} V, measured {voltage_v:.4g} V "
                                   f"{current_a:.4g} A", now, logging.WARNING,
                                   f"compliance: voltage limit {vlim_v:g} V reached"))
        elif s.tripped and not tripped:
            out.append(self.record("compliance-end", "", now))
        s.tripped = tripped
        out.extend(self._check_drive(current_a, tripped, now))
        out.append(Row("drive", {"ticks": self.last_tick, "current_a": current_a,
                                 "voltage_v": voltage_v, "tripped": int(tripped),
                                 "host_time": now, "session": self.session}))
        return out

    def _check_drive(self, current_a: float, tripped: bool, now: float) -> list[Output]:
        """The measured current against the set one (compliance explains a low one)."""
        want = self.set_current_a
        if want is None or tripped or not math.isfinite(current_a):
            return []
        off = abs(current_a - want) > DRIVE_TOLERANCE * abs(want) + DRIVE_FLOOR_A
        self._drive_low = self._drive_low + 1 if abs(current_a) < 0.5 * abs(want) else 0
        out: list[Output] = []
        if off and not self._drive_off:
            out.append(self.record("drive-mismatch", f"measured {current_a * 1e3:.3f} mA, set "
                                   f"{want * 1e3:.3f} mA", now, logging.WARNING,
                                   f"drive: measured {current_a * 1e3:.3f} mA, set {want * 1e3:.3f} mA"))
        elif not off and self._drive_off:
            out.append(self.record("drive-ok", f"measured {current_a * 1e3:.3f} mA", now))
        self._drive_off = off
        if self._drive_low >= DRIVE_LOST_AFTER and self.drive_lost is None:
            self.drive_lost = (f"the measured current stayed at {current_a * 1e3:.3f} mA for "
                               f"{DRIVE_LOST_AFTER} readings, the set one is {want * 1e3:.3f} mA "
                               "(the output switched off, or the motor circuit open)")
        return out

    def on_source_error(self, text: str, now: float, reported: bool = False) -> list[Output]:
        """A driver error (``reported`` False) or an entry of the instrument's error queue."""
        self.stats.source_errors += 1
        message = f"source reported {text}" if reported else f"source: {text}"
        return [self.record("source-error", text, now, logging.WARNING, message)]

    def end(self, reason: str, now: float) -> list[Output]:
        """The run ends: close the last segment, log why."""
        return [SegmentEnd(self.last_tick), self.record("end", reason, now)]
