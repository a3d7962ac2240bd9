"""What a person sees of a run: the live terminal panel, the warning lines of --quiet, and
the summary at the end."""

from __future__ import annotations

import logging
import math
import time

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


class RunLog:
    """The run's log: every line of the ``sphbench`` loggers at INFO and above into
    ``RUN.log`` beside ``RUN.h5`` (appended to on --resume), and with ``stream`` (--quiet, or
    output that is not a terminal) the same lines there."""

    def __init__(self, path, stream=None) -> None:
        self.handlers: list[logging.Handler] = [logging.FileHandler(path, encoding="utf-8")]
        if stream is not None:
            self.handlers.append(_PipeHandler(stream))
        for h in self.handlers:
            h.setFormatter(UtcFormatter())
            h.setLevel(logging.INFO)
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


class StatusLog:
    """A status line in the log every ``counter_every_s`` of counter time (and at least every
    ``wall_every_s`` of host time, for --quiet): elapsed, passages, period, rate, drive."""

    def __init__(self, counter_every_s: float = 600.0, wall_every_s: float = math.inf) -> None:
        self.counter_every_s = counter_every_s
        self.wall_every_s = wall_every_s
        self._next_counter = counter_every_s
        self._next_wall = time.monotonic() + wall_every_s
        self.log = logging.getLogger("sphbench.acquisition.status")

    def emit(self, out: Output) -> None:
        pass

    def idle(self, engine) -> None:
        el = engine.elapsed
        now = time.monotonic()  # the reader's pace, not the run's timing
        if el < self._next_counter and now < self._next_wall:
            return
        while self._next_counter <= el:
            self._next_counter += self.counter_every_s
        self._next_wall = now + self.wall_every_s
        self.log.info("%s", status_line(engine))


def status_line(engine) -> str:
    """One line of how the run is doing."""
    s, fit = engine.stats, engine.fit
    period = f"{fit.period * 1e3:.6f} ms" if fit.period else "n/a"
    rate = f"{fit.recent_rate:+.3f} s/day" if fit.recent_rate is not None else "n/a"
    return (f"status: counter time {fmt_duration(engine.elapsed)}, passages {s.passages}, "
            f"period {period}, recent rate {rate}, drive {s.current_a * 1e3:.3f} mA "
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
