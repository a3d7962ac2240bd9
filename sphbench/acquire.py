"""The acquisition loop: counter events and drive readings into a run file, unattended.

Timing comes from counter ticks: elapsed time, segment changes and drive polls are all
counted in counter seconds. Host time is stored beside each row as metadata and is used
only to bridge a counter reset (an Uno that rebooted starts counting from zero again).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import time
from collections import deque
from dataclasses import dataclass, field

from instruments.arduino_counter import ArduinoCounter
from instruments.counter_protocol import (
    Banner,
    Corrupt,
    Heartbeat,
    LinkEvent,
    Missing,
    Passage,
    PositionSample,
)
from instruments.errors import InstrumentError, InstrumentUnreachable
from instruments.keithley2460 import Keithley2460
from sphbench.config import BenchConfig
from sphbench.plan import Step, plan_duration, step_at, step_start
from sphbench.runfile import RunWriter

STALL_AFTER_S = 3.0  # counter seconds of heartbeats without a passage
SILENT_AFTER_S = 3.0  # host seconds without any line
LINK_GIVE_UP_S = 600.0  # host seconds without the counter before the run is given up


class CounterLost(InstrumentError):
    """The counter stayed silent past the give-up time: the run cannot go on."""


class RunningFit:
    """Online least-squares period of (cycle index, time) for the live display.

    Welford updates keep it stable for runs of weeks; a reset starts a new piece whose
    index is unknown, so the fit restarts (the analysis later fits all pieces together).
    """

    def __init__(self, frequency_hz: float) -> None:
        self.f = frequency_hz
        self.restart()

    def restart(self) -> None:
        self.n = 0
        self.mi = self.mt = self.cii = self.cit = 0.0
        self.first = self.last = None
        self.index = 0
        self.guess = None
        self.last_period = None
        self.recent: deque[float] = deque(maxlen=256)

    def add(self, tick: int) -> None:
        if self.first is None:
            self.first = self.last = tick
            self._update(0, 0.0)
            return
        gap = (tick - self.last) / self.f
        ref = self.period or self.guess or gap
        if gap < 0.5 * ref:
            return  # a double trigger; the analysis counts these
        k = max(1, round(gap / ref))
        if self.guess is None:
            self.guess = gap
        self.index += k
        self.last = tick
        if k == 1:
            self.last_period = gap
            self.recent.append(gap)
        self._update(self.index, (tick - self.first) / self.f)

    def _update(self, i: float, t: float) -> None:
        self.n += 1
        di = i - self.mi
        self.mi += di / self.n
        self.mt += (t - self.mt) / self.n
        self.cii += di * (i - self.mi)
        self.cit += di * (t - self.mt)

    @property
    def period(self) -> float | None:
        return self.cit / self.cii if self.n >= 3 and self.cii > 0 else None

    @property
    def recent_rate(self) -> float | None:
        """Rate of the last (up to) 256 periods against the run's best fit (s/day)."""
        p = self.period
        if p is None or len(self.recent) < 16:
            return None
        t = sum(self.recent) / len(self.recent)
        return 86400.0 * (t - p) / t


@dataclass
class Stats:
    """What happened so far, for the display and the summary."""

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
    current_a: float = math.nan
    voltage_v: float = math.nan
    tripped: bool = False
    warnings: list[str] = field(default_factory=list)
    warning_count: int = 0

    def warn(self, text: str) -> None:
        self.warning_count += 1
        self.warnings.append(text)
        del self.warnings[:-5]


class Acquisition:
    """One run: ``plan`` of drive steps, written by ``writer``; stop() ends it cleanly."""

    def __init__(self, cfg: BenchConfig, counter: ArduinoCounter, source: Keithley2460 | None,
                 writer: RunWriter, plan: list[Step], session0: int = 0,
                 elapsed0: float = 0.0, display=None) -> None:
        self.cfg = cfg
        self.counter = counter
        self.source = source
        self.writer = writer
        self.plan = plan
        self.duration = plan_duration(plan)
        self.session = session0
        self.elapsed0 = elapsed0
        self.display = display
        self.stats = Stats()
        self.fit = RunningFit(cfg.counter_hz)
        self.f = cfg.counter_hz
        self._stop_reason: str | None = None
        self._session_first: int | None = None
        self._session_base = elapsed0
        self.last_tick = 0
        self.last_host = time.time()
        self._step = -1
        self._next_poll = 0.0
        self._last_line_host = time.monotonic()
        self._last_passage_elapsed = elapsed0
        self._stalled = False
        self._silent = False
        self._source_lost = False
        self.link_give_up_s = LINK_GIVE_UP_S
        self.end_status = "complete"
        self.end_reason = ""

    # control ---------------------------------------------------------------------
    def stop(self, reason: str) -> None:
        self._stop_reason = reason

    @property
    def elapsed(self) -> float:
        """Counter seconds since the run began, bridging resets with host time."""
        if self._session_first is None:
            return self._session_base
        return self._session_base + (self.last_tick - self._session_first) / self.f

    def event(self, kind: str, detail: str = "") -> None:
        self.writer.append("events", ticks=self.last_tick, host_time=time.time(),
                           session=self.session, kind=kind, detail=detail)

    # drive --------------------------------------------------------------------------
    def _enter_step(self, j: int) -> None:
        step = self.plan[j]
        if self._step >= 0:
            self.writer.update_last_segment_end(self.last_tick)
        self._step = j
        if self.source is not None:
            try:
                self.source.set_current(step.current_a)
            except InstrumentError as exc:
                self._source_problem(exc)
        settle = self.last_tick + int(round(step.settle_s * self.f))
        self.writer.append("segments", start_tick=self.last_tick, end_tick=-1,
                           current_a=step.current_a, settle_tick=settle, session=self.session)
        self.event("segment", json.dumps({"index": j, "current_a": step.current_a,
                                          "settle_s": step.settle_s}))

    def _source_problem(self, exc: Exception) -> None:
        self.stats.source_errors += 1
        self.stats.warn(f"source: {exc}")
        self.event("source-error", str(exc))
        if isinstance(exc, InstrumentUnreachable):
            self._source_lost = True

    def _poll_source(self) -> None:
        src = self.source
        if src is None:
            return
        try:
            if self._source_lost:
                src.close()
                src.open()
                src.configure_current_source(self.cfg.vlim_v)
                src.set_current(self.plan[self._step].current_a)
                src.output(True)
                self._source_lost = False
                self.event("source-reconnect", src.resource)
                self.stats.warn("source reconnected")
            v, i, tripped, pending = src.poll()
            for code, message in src.errors() if pending else ():
                self.stats.source_errors += 1
                self.stats.warn(f"source reported {code} {message}")
                self.event("source-error", f"{code} {message}")
        except InstrumentError as exc:
            self._source_problem(exc)
            return
        s = self.stats
        s.voltage_v, s.current_a = v, i
        if tripped and not s.tripped:
            s.compliance += 1
            s.warn(f"compliance: voltage limit {self.cfg.vlim_v:g} V reached")
            self.event("compliance", f"limit {self.cfg.vlim_v:g} V, measured {v:.4g} V {i:.4g} A")
        elif s.tripped and not tripped:
            self.event("compliance-end", "")
        s.tripped = tripped
        self.writer.append("drive", ticks=self.last_tick, current_a=i, voltage_v=v,
                           tripped=int(tripped), host_time=time.time(), session=self.session)

    # counter --------------------------------------------------------------------------
    def _handle(self, ev) -> None:
        s = self.stats
        if isinstance(ev, Passage):
            self._tick(ev.tick)
            self.writer.append("counter", ticks=ev.tick, seq=ev.seq, host_time=ev.host_time,
                               session=self.session)
            s.passages += 1
            self.fit.add(ev.tick)
            self._last_passage_elapsed = self.elapsed
            if self._stalled:
                self._stalled = False
                self.event("restart", "passages again")
                s.warn("oscillator running again")
        elif isinstance(ev, Heartbeat):
            self._tick(ev.tick)
            s.heartbeats += 1
            self.writer.append("counter/heartbeat", ticks=ev.tick, position=ev.position,
                               host_time=ev.host_time, session=self.session)
            if not self._stalled and self.elapsed - self._last_passage_elapsed > STALL_AFTER_S:
                self._stalled = True
                self.event("stall", "heartbeats but no passage")
                s.warn("oscillator stalled: heartbeats arrive, passages do not")
        elif isinstance(ev, PositionSample):
            self._tick(ev.tick)
            s.positions += 1
            self.writer.append("counter/position", ticks=ev.tick, position=ev.position,
                               host_time=ev.host_time, session=self.session)
        elif isinstance(ev, Banner):
            if self._session_first is not None:
                s.resets += 1
                self._session_base = self.elapsed + max(time.time() - self.last_host, 0.0)
                self.session += 1
                self._session_first = None
                self.fit.restart()
                self.last_tick = 0
                self.event("reset", f"counter restarted from zero, firmware {ev.firmware}")
                s.warn("counter reset (banner); new piece")
        elif isinstance(ev, Corrupt):
            s.corrupt += 1
            self.event("corrupt", f"{ev.reason}: {ev.line[:80]!r}")
            s.warn(f"corrupt line ({ev.reason})")
        elif isinstance(ev, Missing):
            s.missing_lines += ev.count
            self.event("missing", f"{ev.count} line(s) before seq {ev.seq}")
            s.warn(f"{ev.count} line(s) missing")
        elif isinstance(ev, LinkEvent):
            if ev.what == "lost":
                s.link_losses += 1
                s.warn("counter link lost; reconnecting")
            else:
                s.reconnects += 1
                s.warn(f"counter reconnected on {ev.detail}")
            self.event(f"link-{ev.what}", ev.detail)

    def _tick(self, tick: int) -> None:
        if self._session_first is None:
            self._session_first = tick
        self.last_tick = tick
        self.last_host = time.time()

    # main loop --------------------------------------------------------------------------
    def run(self) -> Stats:
        handlers = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            handlers[sig] = signal.signal(sig, lambda n, _f: self.stop(signal.Signals(n).name))
        try:
            self._loop()
        finally:
            for sig, h in handlers.items():
                signal.signal(sig, h)
        return self.stats

    def _loop(self) -> None:
        w = self.writer
        self._enter_step(step_at(self.plan, self.elapsed))
        self._poll_source()
        try:
            while self._stop_reason is None:
                events = self.counter.read_events()
                if events:
                    self._last_line_host = time.monotonic()
                    if self._silent:
                        self._silent = False
                        self.event("link-alive", "")
                    for ev in events:
                        self._handle(ev)
                elif not self._silent and time.monotonic() - self._last_line_host > SILENT_AFTER_S:
                    self._silent = True
                    self.event("link-silent", f"no line for {SILENT_AFTER_S:g} s")
                    self.stats.warn("no line from the counter: check cable and power")
                elif time.monotonic() - self._last_line_host > self.link_give_up_s:
                    raise CounterLost(
                        f"counter {self.counter.port}: nothing received for "
                        f"{self.link_give_up_s:g} s; run stopped, file closed")
                el = self.elapsed
                if el >= self.duration:
                    self.end_reason = "duration reached"
                    break
                j = step_at(self.plan, el)
                if j != self._step:
                    self._enter_step(j)
                if el >= self._next_poll:
                    self._next_poll = el + self.cfg.drive_poll_s
                    self._poll_source()
                if w.maybe_flush():
                    w.set_attrs(elapsed_s=self.elapsed, last_host_time=self.last_host)
                    if self.display is not None:
                        self.display.update(self)
            if self._stop_reason is not None:
                self.end_status = "interrupted"
                self.end_reason = f"stopped by {self._stop_reason}"
        except InstrumentError as exc:
            self.end_status = "failed"
            self.end_reason = str(exc)
            raise
        finally:
            if not w.broken:
                w.update_last_segment_end(self.last_tick)
                w.set_attrs(elapsed_s=self.elapsed, last_host_time=self.last_host)
                self.event("end", self.end_reason or self.end_status)

    def remaining(self) -> float:
        return max(self.duration - self.elapsed, 0.0)

    def step_info(self) -> tuple[int, Step, float]:
        j = max(self._step, 0)
        return j, self.plan[j], self.elapsed - step_start(self.plan, j)


def fmt_duration(seconds: float) -> str:
    if math.isinf(seconds):
        return "until stopped"
    s = int(seconds)
    return f"{s // 86400}d {s % 86400 // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def summary_lines(acq: Acquisition, path) -> list[str]:
    s = acq.stats
    period = acq.fit.period
    lines = [
        f"run file       {path}",
        f"ended          {acq.end_status}: {acq.end_reason}",
        f"counter time   {fmt_duration(acq.elapsed)}",
        f"passages       {s.passages}   heartbeats {s.heartbeats}   position samples {s.positions}",
        f"faults         corrupt lines {s.corrupt}, missing lines {s.missing_lines}, resets "
        f"{s.resets}, link losses {s.link_losses}, reconnects {s.reconnects}, compliance "
        f"{s.compliance}, source errors {s.source_errors}",
    ]
    if period:
        lines.append(f"running period {period * 1e3:.6f} ms ({1 / period:.6f} Hz); see "
                     "`sphbench analyze` for the full fit")
    return lines


class LiveDisplay:
    """A rich live panel, redrawn at each flush (about once a second)."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.live import Live

        self.console = Console(stderr=True)
        self.live = Live(console=self.console, refresh_per_second=2, transient=False)

    def __enter__(self) -> LiveDisplay:
        self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.live.__exit__(*exc)

    def update(self, acq: Acquisition) -> None:
        from rich.table import Table

        s = acq.stats
        t = Table(show_header=False, box=None, title="sphbench acquire")
        j, step, in_step = acq.step_info()
        t.add_row("elapsed (counter)", fmt_duration(acq.elapsed))
        t.add_row("remaining", fmt_duration(acq.remaining()))
        t.add_row("segment", f"{j + 1}/{len(acq.plan)} at {step.current_a * 1e3:.2f} mA, "
                             f"{fmt_duration(in_step)} in")
        t.add_row("passages", f"{s.passages}  (heartbeats {s.heartbeats})")
        if acq.fit.last_period:
            t.add_row("last period", f"{acq.fit.last_period * 1e3:.4f} ms")
        if acq.fit.period:
            p = acq.fit.period
            t.add_row("best-fit period", f"{p * 1e3:.6f} ms  ({1 / p:.6f} Hz)")
        if acq.fit.recent_rate is not None:
            t.add_row("recent rate", f"{acq.fit.recent_rate:+.3f} s/day (last 256 periods "
                                     "against the best fit; + = slow)")
        t.add_row("drive", f"{s.current_a * 1e3:.3f} mA, {s.voltage_v:.4f} V"
                           + ("  [red]COMPLIANCE[/red]" if s.tripped else ""))
        t.add_row("faults", f"corrupt {s.corrupt}, missing {s.missing_lines}, resets {s.resets},"
                            f" reconnects {s.reconnects}")
        for w in s.warnings[-3:]:
            t.add_row("[yellow]warning[/yellow]", w)
        self.live.update(t)


class QuietLog:
    """--quiet: one log line per new warning, on stderr."""

    def __init__(self) -> None:
        self._seen = 0

    def __enter__(self) -> QuietLog:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def update(self, acq: Acquisition) -> None:
        s = acq.stats
        new = min(s.warning_count - self._seen, len(s.warnings))
        for w in s.warnings[len(s.warnings) - new:]:
            print(f"sphbench: warning: {w}", file=sys.stderr)
        self._seen = s.warning_count
