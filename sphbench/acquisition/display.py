"""What a person sees of a run: the live terminal panel, the warning lines of --quiet, and
the summary at the end."""

from __future__ import annotations

import logging
import math
import sys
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
        t.add_row("faults", f"corrupt {s.corrupt}, missing {s.missing_lines}, resets {s.resets},"
                            f" reconnects {s.reconnects}")
        for w in s.warnings[-3:]:
            t.add_row("[yellow]warning[/yellow]", w)
        self.live.update(t)


class QuietLog:
    """--quiet: the engine's warnings as ``sphbench: warning: ...`` lines on stderr."""

    def __init__(self, stream=None) -> None:
        self.handler = logging.StreamHandler(stream or sys.stderr)
        self.handler.setLevel(logging.WARNING)
        self.handler.setFormatter(logging.Formatter("sphbench: warning: %(message)s"))
        self._logger = logging.getLogger("sphbench.acquisition")

    def __enter__(self) -> QuietLog:
        self._logger.addHandler(self.handler)
        self._level = self._logger.level
        if self._logger.getEffectiveLevel() > logging.WARNING:
            self._logger.setLevel(logging.WARNING)
        return self

    def __exit__(self, *exc: object) -> None:
        self._logger.removeHandler(self.handler)
        self._logger.setLevel(self._level)

    def emit(self, out: Output) -> None:
        pass

    def idle(self, engine) -> None:
        pass
