"""The acquisition engine: counter events and drive readings into rows, log records and
statistics, in the manner of Bluesky's run engine.

- :mod:`.protocols`: the small Protocols the engine needs of the hardware (a passage
  counter, a current source) and of time (a clock).
- :mod:`.reducer`: a pure reducer: events in, rows, records and statistics out; no I/O.
- :mod:`.engine`: the loop that reads the counter, polls the source, follows the plan and
  hands every output to its subscribers.
- :mod:`.sinks`: subscribers: the run file, the log.
- :mod:`.display`: the live terminal panel and the end-of-run summary.
"""

from sphbench.acquisition.engine import RunEnd, RunEngine
from sphbench.acquisition.protocols import Clock, CurrentSource, PassageCounter, SystemClock
from sphbench.acquisition.reducer import Record, Row, RunReducer, SegmentEnd, Stats

__all__ = ["Clock", "CurrentSource", "PassageCounter", "Record", "Row", "RunEnd", "RunEngine",
           "RunReducer", "SegmentEnd", "Stats", "SystemClock"]
