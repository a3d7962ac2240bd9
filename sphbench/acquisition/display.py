"""What a person sees of a run: the live terminal panel, the warning lines of --quiet, and
the summary at the end."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

from sphbench.acquisition.reducer import Output


def fmt_duration(seconds: float) -> str:
    """``1d 02:03:04`` from seconds; ``until stopped`` for infinity."""
    if math.isinf(seconds):
        return "until stopped"
    s = int(seconds)
    return f"{s // 86400}d {s % 86400 // 3600:02d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def summary_lines(engine, path, passages_before: int = 0) -> list[str]:
    """The end-of-run summary; ``passages_before`` are those a resumed file already held."""
    s = engine.stats
    period = engine.fit.period
    end = getattr(engine, "end", None)
    lines = [
        f"run file       {path}",
        f"run log        {Path(path).with_suffix('.log')}",
        f"ended          {end.status}: {end.reason}" if end else "ended          (not started)",
        f"counter time   {fmt_duration(engine.elapsed)}" + ("  (whole run)" if passages_before else ""),
        f"passages       {s.passages}" + (f" this part, {s.passages + passages_before} in the whole run"
                                          if passages_before else "")
        + f"   heartbeats {s.heartbeats}   position samples {s.positions}",
        f"faults         corrupt lines {s.corrupt}, missing lines {s.missing_lines}, resets "
        f"{s.resets}, link losses {s.link_losses}, reconnects {s.reconnects}, compliance "
        f"{s.compliance}, source errors {s.source_errors}",
    ]
    if s.temperatures or s.bad_temperatures:
        last = (f"{s.temperature_c:.2f} C last of {s.temperatures} readings" if s.temperatures
                else "no good reading")
        lines.append(f"temperature    {last}"
                     + (f", {s.bad_temperatures} unreadable" if s.bad_temperatures else ""))
    lines.append(f"reference      {s.pps_edges} PPS edges, {s.pps_outages} outage(s)"
                 if s.pps_edges else "reference      no PPS edges: rates will be the DS3231's")
    if period:
        lines.append(f"running period {period * 1e3:.6f} ms ({1 / period:.6f} Hz); see "
                     "`sphbench analyze` for the full fit")
    return lines


class LiveDisplay:
    """A rich live panel on stderr, redrawn about once a second."""

    def __init__(self, interval_s: float = 1.0) -> None:
        from rich.console import Console
        from rich.live import Live

        self.console = Console(stderr=True)
        self.live = Live(console=self.console, refresh_per_second=2, transient=False)
        self.interval_s = interval_s
        self._next = 0.0

    def __enter__(self) -> LiveDisplay:
        self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.live.__exit__(*exc)

    def emit(self, out: Output) -> None:
        pass

    def idle(self, engine) -> None:
        now = time.monotonic()  # the screen's own pace, not the run's timing
        if now < self._next:
            return
        self._next = now + self.interval_s
        self.update(engine)

    def update(self, engine) -> None:
        from rich.table import Table

        s = engine.stats
        fit = engine.fit
        t = Table(show_header=False, box=None, title="sphbench acquire")
        j, step, in_step = engine.step_info()
        t.add_row("elapsed (counter)", fmt_duration(engine.elapsed))
        t.add_row("remaining", fmt_duration(engine.remaining()))
        t.add_row("segment", f"{j + 1}/{len(engine.plan)} at {step.current_a * 1e3:.2f} mA, "
                             f"{fmt_duration(in_step)} in")
        t.add_row("passages", f"{s.passages}  (heartbeats {s.heartbeats})")
        if fit.last_period:
            t.add_row("last period", f"{fit.last_period * 1e3:.4f} ms")
        if fit.period:
            p = fit.period
            t.add_row("best-fit period", f"{p * 1e3:.6f} ms  ({1 / p:.6f} Hz)")
        if fit.recent_rate is not None:
            t.add_row("recent rate", f"{fit.recent_rate:+.3f} s/day (last 256 periods "
                                     "against the best fit; + = slow)")
        t.add_row("drive", f"{s.current_a * 1e3:.3f} mA, {s.voltage_v:.4f} V"
                           + ("  [red]COMPLIANCE[/red]" if s.tripped else ""))
        if s.temperatures or s.bad_temperatures:
            t.add_row("temperature", (f"{s.temperature_c:.2f} C" if s.temperatures else "n/a")
                      + f" (DS3231, {s.temperatures} "
                                     "readings" + (f", {s.bad_temperatures} unreadable" if
                                                   s.bad_temperatures else "") + ")")
        t.add_row("reference", f"GPS PPS, {s.pps_edges} edges"
                  + (f", {s.pps_outages} outage(s)" if s.pps_outages else "")
                  if s.pps_edges else "no PPS edges (rates will be the DS3231's)")
        t.add_row("faults", f"corrupt {s.corrupt}, missing {s.missing_lines}, resets {s.resets},"
                            f" reconnects {s.reconnects}")
        for w in s.warnings[-3:]:
            t.add_row("[yellow]warning[/yellow]", w)
        self.live.update(t)


class UtcFormatter(logging.Formatter):
    """``2026-12-15 10:15:00Z INFO message``: host time in UTC, for the run's log."""

    converter = time.gmtime

    def __init__(self) -> None:
        super().__init__("%(asctime)sZ %(levelname)s %(message)s", "%Y-%m-%d %H:%M:%S")


class _PipeHandler(logging.StreamHandler):
    """A stream that may go away (``sphbench acquire ... | head``): the run goes on, its
    file log too; only these lines stop."""

    def handleError(self, record: logging.LogRecord) -> None:
        self.stream = None

    def emit(self, record: logging.LogRecord) -> None:
        if self.stream is not None:
            super().emit(record)

    def flush(self) -> None:
        if self.stream is not None:
            try:
                super().flush()
            except OSError:
                self.stream = None


class ThrottleStatus(logging.Filter):
    """Lets through at most one status line (logger ``sphbench.acquisition.status``) every
    ``every_s`` seconds of host time, and every other line: what a terminal or a pipe shows of
    a run that writes a status line every 10 minutes of counter time, at any speed."""

    def __init__(self, every_s: float = 60.0) -> None:
        super().__init__()
        self.every_s = every_s
        self._last = -math.inf

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name != STATUS_LOGGER:
            return True
        now = time.monotonic()  # the reader's pace, not the run's timing
        if now - self._last < self.every_s:
            return False
        self._last = now
        return True


class RunLog:
    """The run's log: every line of the ``sphbench`` loggers at INFO and above into
    ``RUN.log`` beside ``RUN.h5`` (appended to on --resume), every status line included.

    ``stream`` (output that is not a terminal) gets the same lines with the status lines
    throttled to one a minute of host time; with ``quiet`` only warnings and errors."""

    def __init__(self, path, stream=None, quiet: bool = False, status_every_s: float = 60.0) -> None:
        self.handlers: list[logging.Handler] = [logging.FileHandler(path, encoding="utf-8")]
        for h in self.handlers:
            h.setLevel(logging.INFO)
        if stream is not None:
            h = _PipeHandler(stream)
            h.setLevel(logging.WARNING if quiet else logging.INFO)
            h.addFilter(ThrottleStatus(status_every_s))
            self.handlers.append(h)
        for h in self.handlers:
            h.setFormatter(UtcFormatter())
        self._logger = logging.getLogger("sphbench")

    def __enter__(self) -> RunLog:
        self._level = self._logger.level
        if self._logger.getEffectiveLevel() > logging.INFO:
            self._logger.setLevel(logging.INFO)
        for h in self.handlers:
            self._logger.addHandler(h)
        return self

    def __exit__(self, *exc: object) -> None:
        for h in self.handlers:
            self._logger.removeHandler(h)
            h.close()
        self._logger.setLevel(self._level)


STATUS_LOGGER = "sphbench.acquisition.status"


class StatusLog:
    """A status line in the log every ``counter_every_s`` of counter time: elapsed,
    passages, the current segment's period and rate, drive (see :func:`status_line`)."""

    def __init__(self, counter_every_s: float = 600.0) -> None:
        self.counter_every_s = counter_every_s
        self._next_counter = counter_every_s
        self.log = logging.getLogger(STATUS_LOGGER)

    def emit(self, out: Output) -> None:
        pass

    def idle(self, engine) -> None:
        el = engine.elapsed
        if el < self._next_counter:
            return
        while self._next_counter <= el:
            self._next_counter += self.counter_every_s
        self.log.info("%s", status_line(engine))


def status_line(engine) -> str:
    """One line of how the run is doing; the period and rate are the current segment's own
    (a sweep's drives are never mixed in one fit)."""
    s, fit = engine.stats, engine.fit
    period = f"{fit.period * 1e3:.6f} ms" if fit.period else "n/a"
    rate = f"{fit.recent_rate:+.3f} s/day" if fit.recent_rate is not None else "n/a"
    j, step, _ = engine.step_info()
    segment = (f"segment {j + 1}/{len(engine.plan)} at {step.current_a * 1e3:g} mA: "
               if len(engine.plan) > 1 else "")
    return (f"status: counter time {fmt_duration(engine.elapsed)}, passages {s.passages}, "
            f"{segment}period {period}, recent rate {rate}, drive {s.current_a * 1e3:.3f} mA "
            f"{s.voltage_v:.4f} V, faults: corrupt {s.corrupt} missing {s.missing_lines} "
            f"resets {s.resets} reconnects {s.reconnects} compliance {s.compliance}")


class Quiet:
    """No panel: what a person sees is the run's log (RunLog's stream)."""

    def __enter__(self) -> Quiet:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def emit(self, out: Output) -> None:
        pass

    def idle(self, engine) -> None:
        pass
