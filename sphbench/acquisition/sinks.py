"""Subscribers of the run engine that keep what it produces: the run file and the log."""

from __future__ import annotations

import logging

from sphbench.acquisition.reducer import Output, Record, Row, SegmentEnd
from sphbench.runfile import RunWriter


class RunFileSink:
    """Writes every row and record into a :class:`~sphbench.runfile.RunWriter` and flushes it
    at the writer's interval, with the run's elapsed counter time and last host time."""

    def __init__(self, writer: RunWriter) -> None:
        self.writer = writer

    def emit(self, out: Output) -> None:
        w = self.writer
        if w.broken:
            return  # after a failed write nothing more goes in; the engine is told by flush
        if type(out) is Row:
            w.append_row(out.table, out.values)
        elif isinstance(out, Record):
            w.append("events", ticks=out.ticks, host_time=out.host_time, session=out.session,
                     kind=out.kind, detail=out.detail)
        elif isinstance(out, SegmentEnd):
            w.update_last_segment_end(out.end_tick)

    def idle(self, engine) -> None:
        if self.writer.maybe_flush():
            self.mark(engine)

    def mark(self, engine) -> None:
        """Store how far the run has come (for --resume)."""
        if not self.writer.broken:
            # where the bench is and which turn is awaited: a resume asks for it again
            self.writer.set_attrs(elapsed_s=engine.elapsed, last_host_time=engine.reducer.last_host,
                                  held_s=engine.held, bench_position=engine.position or "",
                                  awaiting_step=engine.awaiting_step)


class LogSink:
    """Every record of the event log as a ``logging`` record of ``logger`` (default
    ``sphbench.acquisition``), at the record's level: the plain message where there is one."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.log = logger or logging.getLogger("sphbench.acquisition")

    def emit(self, out: Output) -> None:
        if isinstance(out, Record):
            self.log.log(out.level, "%s", out.message or f"{out.kind} {out.detail}".strip())

    def idle(self, engine) -> None:
        pass
