"""The run engine: follows the drive plan, reads the counter, polls the source, and hands
every row and record to its subscribers.

Timing comes from counter ticks: elapsed time, segment changes and drive polls are all
counted in counter seconds. Host time (the injected clock) is metadata, and measures only
how long the counter has been silent. Signals belong to the command layer, which calls
:meth:`RunEngine.stop`.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from sphbench.acquisition.protocols import (
    Clock,
    CurrentSource,
    Operator,
    PassageCounter,
    SystemClock,
    bring_up,
)
from sphbench.acquisition.reducer import Output, RunReducer
from sphbench.ground.plan import Step, plan_duration, step_at, step_start
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.instruments.errors import InstrumentError, InstrumentUnreachable

SILENT_AFTER_S = 3.0  # host seconds without any line before the link is called silent
LINK_GIVE_UP_S = 600.0  # host seconds without the counter before the run is given up


class CounterLost(InstrumentError):
    """The counter stayed silent past the give-up time: the run cannot go on."""


class DriveLost(InstrumentError):
    """The measured drive stayed far below the set one: the run stops, the drive safe."""


class ForeignCounter(InstrumentError):
    """Another device (or other firmware) answers on the counter's port mid-run."""


class Subscriber(Protocol):
    """Receives every output of the engine, and a call between reads (``idle``)."""

    def emit(self, out: Output) -> None:
        ...

    def idle(self, engine: RunEngine) -> None:
        ...


@dataclass(frozen=True)
class RunEnd:
    """How the run ended: ``status`` complete, interrupted or failed, and why."""

    status: str
    reason: str


class RunEngine:
    """One run of ``plan`` (drive steps), timed by ``counter``, driven through ``source``
    (None: no drive control). ``vlim_v`` is the source's voltage limit (V), ``drive_poll_s``
    the counter seconds between source readings, ``give_up_s`` the host seconds of silence
    after which the run stops. ``session0`` and ``elapsed0`` (s) continue a resumed run;
    ``driven`` says the source already drives the first segment's current. ``operator``
    turns the bench where the plan changes position (None: a plan in one position); the
    plan's clock stops while it is turned (``held0`` s already held, for a resumed run)."""

    def __init__(self, plan: Sequence[Step], counter: PassageCounter,
                 source: CurrentSource | None, subscribers: Sequence[Subscriber] = (), *,
                 counter_hz: float = COUNTER_HZ, vlim_v: float = 2.0, drive_poll_s: float = 10.0,
                 give_up_s: float = LINK_GIVE_UP_S, session0: int = 0, elapsed0: float = 0.0,
                 clock: Clock | None = None,
                 bring_up_source: Callable[[CurrentSource, float, float], None] = bring_up,
                 driven: bool = False, operator: Operator | None = None,
                 held0: float = 0.0, position0: str | None = None) -> None:
        self.plan = list(plan)
        self.duration = plan_duration(self.plan)
        self.counter = counter
        self.source = source
        self.subscribers = list(subscribers)
        self.clock = clock or SystemClock()
        self.vlim_v = vlim_v
        self.drive_poll_s = drive_poll_s
        self.give_up_s = give_up_s
        self.bring_up_source = bring_up_source
        # True: the command layer brought the source up at the first segment's current, so
        # entering that segment sends nothing (one command per change of drive)
        self._driven = driven
        self.reducer = RunReducer(counter_hz, session0=session0, elapsed0=elapsed0,
                                  now0=self.clock.wall())
        # the counter the run opened: a banner later on must be the same kind of counter
        self.reducer.banner = getattr(counter, "banner", None)
        self._stop_reason: str | None = None
        self._next_poll = 0.0
        self._last_line = self.clock.monotonic()
        self._silent = False
        self._source_lost = False
        self.operator = operator
        self.held = held0  # counter seconds the plan's clock stood while the bench was turned
        self._awaiting: tuple[int, float] | None = None  # (step, elapsed at the request)
        # where the bench is: the last position confirmed (a resumed run's, from its file),
        # else the one its plan is in
        self.position = (position0 if position0 is not None else
                         self.plan[step_at(self.plan, max(elapsed0 - held0, 0.0))].position)

    # what the display and the summary read ---------------------------------------
    @property
    def stats(self):
        return self.reducer.stats

    @property
    def fit(self):
        return self.reducer.fit

    @property
    def elapsed(self) -> float:
        """Counter seconds since the run began (s)."""
        return self.reducer.elapsed

    @property
    def plan_elapsed(self) -> float:
        """Counter seconds of the plan done (s): elapsed time less the turns' waits."""
        waiting = self.elapsed - self._awaiting[1] if self._awaiting is not None else 0.0
        return self.elapsed - self.held - waiting

    @property
    def awaiting_step(self) -> int:
        """The plan step whose turn is awaited, -1 for none (stored for --resume)."""
        return -1 if self._awaiting is None else self._awaiting[0]

    @property
    def awaiting(self) -> str | None:
        """The position the operator is asked to turn the bench to, or None."""
        return None if self._awaiting is None else self.plan[self._awaiting[0]].position

    def remaining(self) -> float:
        return max(self.duration - self.plan_elapsed, 0.0)

    def step_info(self) -> tuple[int, Step, float]:
        """(segment index, its step, counter seconds into it)."""
        j = max(self.reducer.segment, 0)
        return j, self.plan[j], self.plan_elapsed - step_start(self.plan, j)

    # control -----------------------------------------------------------------------
    def stop(self, reason: str) -> None:
        """Ask the run to end after the current read (safe from a signal handler)."""
        self._stop_reason = reason

    def note(self, kind: str, detail: str = "", level: int = logging.INFO,
             message: str | None = None) -> None:
        """Put an entry in the run's event log (the command layer's resume, warnings)."""
        self._emit([self.reducer.record(kind, detail, self.clock.wall(), level, message)])

    def _emit(self, outputs: list[Output]) -> None:
        for out in outputs:
            for s in self.subscribers:
                s.emit(out)

    # drive -------------------------------------------------------------------------
    def _enter_step(self, j: int, send: bool = True) -> None:
        step = self.plan[j]
        if step.position != self.position and self.operator is not None:
            # the bench must be turned first: the segment before ends, the plan waits
            self._awaiting = (j, self.elapsed)
            message = (f"turn the bench to position {step.position} (from "
                       f"{self.position or 'as set up'}), then confirm; the run goes on "
                       "recording meanwhile")
            self._emit(self.reducer.await_position(step.position, self.clock.wall(), message))
            self.operator.request(step.position, message)
            return
        self._start_step(j, send)

    def _confirm_position(self) -> None:
        j, since = self._awaiting
        self.held += self.elapsed - since
        self._awaiting = None
        self.position = self.plan[j].position
        self.note("position", json.dumps({"position": self.position,
                                          "turn_s": round(self.elapsed - since, 3)}),
                  logging.WARNING, f"bench in position {self.position}: settling, then "
                  "measuring")
        self._start_step(j, True)

    def _start_step(self, j: int, send: bool = True) -> None:
        step = self.plan[j]
        if self.source is not None and send:
            try:
                self.source.set_current(step.current_a)
            except InstrumentError as exc:
                self._source_problem(exc)
        self._emit(self.reducer.enter_segment(j, step, self.clock.wall()))

    def _source_problem(self, exc: Exception) -> None:
        self._emit(self.reducer.on_source_error(str(exc), self.clock.wall()))
        if isinstance(exc, InstrumentUnreachable):
            self._source_lost = True

    def _poll_source(self) -> None:
        src = self.source
        if src is None:
            return
        now = self.clock.wall
        try:
            if self._source_lost:
                src.close()
                src.open()
                self.bring_up_source(src, self.vlim_v, self.plan[max(self.reducer.segment, 0)].current_a)
                self._source_lost = False
                self.note("source-reconnect", src.resource, logging.WARNING, "source reconnected")
            v, i, tripped, pending = src.poll()
            for code, message in src.errors() if pending else ():
                self._emit(self.reducer.on_source_error(f"{code} {message}", now(), reported=True))
        except InstrumentError as exc:
            self._source_problem(exc)
            return
        self._emit(self.reducer.on_drive(v, i, tripped, self.vlim_v, now()))
        if self.reducer.drive_lost is not None:
            raise DriveLost(f"source {src.resource}: {self.reducer.drive_lost}; the run stops")

    # main loop ---------------------------------------------------------------------
    def run(self) -> RunEnd:
        """Run to the plan's end, a stop() or a lost counter (raised as CounterLost after the
        end is recorded). Instrument errors propagate after the end is recorded."""
        end = RunEnd("complete", "")
        self._enter_step(step_at(self.plan, self.plan_elapsed), send=not self._driven)
        self._poll_source()
        try:
            end = self._loop()
        except InstrumentError as exc:
            end = RunEnd("failed", str(exc))
            raise
        finally:
            self._drain_counter()
            self._emit(self.reducer.end(end.reason or end.status, self.clock.wall()))
            self.end = end
        return end

    def _drain_counter(self) -> None:
        """Record what the counter's driver still holds when the run ends (a line it kept
        until the next would decide it): received before the end, it is kept."""
        try:
            held = self.counter.drain()
        except InstrumentError:  # the driver has nothing more to say
            return
        if held:
            now = self.clock.wall()
            out: list[Output] = []
            for ev in held:
                out.extend(self.reducer.on_counter(ev, now))
            self._emit(out)

    def _loop(self) -> RunEnd:
        red = self.reducer
        clock = self.clock
        while self._stop_reason is None:
            events = self.counter.read_events()
            if events:
                self._last_line = clock.monotonic()
                now = clock.wall()
                if self._silent:
                    self._silent = False
                    self.note("link-alive")
                out: list[Output] = []
                for ev in events:
                    out.extend(red.on_counter(ev, now))
                    if red.foreign is not None:
                        self._emit(out)
                        raise ForeignCounter(f"counter {self.counter.port}: {red.foreign}; the "
                                             "run stops, its file holds everything before")
                    if self._awaiting is None and self.plan_elapsed >= self.duration:
                        # the run ends at its duration; lines read with this one are later
                        break
                self._emit(out)
            else:
                quiet = clock.monotonic() - self._last_line
                if not self._silent and quiet > SILENT_AFTER_S:
                    self._silent = True
                    self.note("link-silent", f"no line for {SILENT_AFTER_S:g} s", logging.WARNING,
                              "no line from the counter: check cable and power")
                elif quiet > self.give_up_s:
                    raise CounterLost(
                        f"counter {self.counter.port}: nothing received for "
                        f"{self.give_up_s:g} s; run stopped, file closed")
            if self._awaiting is not None:
                if self.operator.confirmed():
                    self._confirm_position()
                elif (why := getattr(self.operator, "abandoned", lambda: None)()) is not None:
                    # nobody can answer: stop safely rather than take silence for a turn
                    self.note("operator", why, logging.ERROR, why)
                    return RunEnd("interrupted", why)
            else:
                el = self.plan_elapsed
                if el >= self.duration:
                    return RunEnd("complete", "duration reached")
                j = step_at(self.plan, el)
                if j != red.segment:
                    self._enter_step(j)
            el = red.elapsed
            if el >= self._next_poll:
                self._next_poll = el + self.drive_poll_s
                self._poll_source()
            for s in self.subscribers:
                s.idle(self)
        return RunEnd("interrupted", f"stopped by {self._stop_reason}")
