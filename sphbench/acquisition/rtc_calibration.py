"""``sphbench calibrate-rtc``: the DS3231 measured against the 1 PPS reference, its aging
register set to cancel the offset, and measured again.

The counter is the only instrument it opens (the drive is not touched), under the bench's
lock like ``acquire``. Each measurement collects the PPS edges for the chosen time and fits
them with the analysis' own time base (sphbench.analysis.timebase), so the offset and its
uncertainty are those ``analyze`` would give. The register takes about 0.1 ppm per LSB (a
positive value slows the clock): the new value is the old plus the offset over that
sensitivity, rounded, within -128 to 127.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from sphbench.analysis.timebase import fit_timebase
from sphbench.ground.errors import ConfigError
from sphbench.ground.lock import BenchLock
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.instruments.counter_protocol import AGING_RANGE, Banner, Heartbeat, PpsEdge
from sphbench.instruments.errors import InstrumentError, InstrumentTimeout, ProtocolError
from sphbench.runfile import Table

PPM_PER_LSB = 0.1  # the DS3231's aging sensitivity at 25 C (ppm per LSB)
FIX_WAIT_S = 120.0  # counter seconds to wait for a receiver's first edges
SETTLE_S = 70.0  # counter seconds after a write: the next 64 s conversion has applied it
MIN_MEASURE_S = 300.0  # the shortest measurement whose offset is worth writing (counter s)
SIGNIFICANCE = 3.0  # an offset is written only beyond this many standard uncertainties
SILENT_S = 10.0  # host seconds without any line from the counter: unplugged or dead


class NoReference(InstrumentError):
    """No PPS edges reach the counter: nothing to calibrate against."""


@dataclass
class Measurement:
    """One measurement: the RTC's offset (ppm, fast > 0) with its standard uncertainty,
    the edges it used, over how long (counter s), and the aging register during it."""

    offset_ppm: float
    offset_u_ppm: float
    edges: int
    span_s: float
    aging: int

    def as_dict(self) -> dict:
        return {"offset_ppm": self.offset_ppm, "offset_stderr_ppm": self.offset_u_ppm,
                "edges": self.edges, "span_s": self.span_s, "aging": self.aging}


@dataclass
class Calibration:
    before: Measurement
    after: Measurement | None
    written: int | None  # the register value written (None: no change needed)
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"before": self.before.as_dict(),
                "after": None if self.after is None else self.after.as_dict(),
                "written": self.written, "ppm_per_lsb": PPM_PER_LSB, "notes": self.notes}


def aging_for(offset_ppm: float, current: int, ppm_per_lsb: float = PPM_PER_LSB) -> int:
    """The register value that cancels ``offset_ppm`` (fast > 0) from ``current``: a
    positive LSB slows the clock by ``ppm_per_lsb``; clipped to the register's range."""
    lo, hi = AGING_RANGE
    return int(min(max(current + round(offset_ppm / ppm_per_lsb), lo), hi))


def _edges_for(counter: ArduinoCounter, seconds: float) -> np.ndarray:
    """PPS edge ticks over ``seconds`` of counter time after the first edge; NoReference
    when none comes within FIX_WAIT_S of counter time. A counter reset restarts it."""
    edges: list[int] = []
    first_tick: int | None = None
    start_tick: int | None = None
    wall = heard = time.monotonic()
    while True:
        events = counter.read_events()
        now = time.monotonic()
        if events:
            heard = now
        elif now - heard > SILENT_S:
            raise InstrumentTimeout(f"counter on {counter.port}: no line for {SILENT_S:g} s; "
                                    "check its cable and power (nothing was written)")
        for ev in events:
            if isinstance(ev, Banner):  # a reset: its ticks start again from zero
                edges, first_tick, start_tick = [], None, None
            tick = getattr(ev, "tick", None)
            if tick is None:
                continue
            if start_tick is None:
                start_tick = tick
            if isinstance(ev, PpsEdge):
                edges.append(ev.tick)
                first_tick = ev.tick if first_tick is None else first_tick
            if first_tick is not None and tick - first_tick >= seconds * counter_hz(counter):
                return np.asarray(edges, dtype=np.int64)
            if (first_tick is None and isinstance(ev, Heartbeat)
                    and tick - start_tick > FIX_WAIT_S * counter_hz(counter)):
                raise NoReference(f"counter on {counter.port}: no PPS edge in "
                                  f"{FIX_WAIT_S:g} s; calibrate-rtc needs a GPS 1 PPS on D2 "
                                  "(docs/firmware.md, wiring)")
        if now - wall > 2 * (seconds + FIX_WAIT_S) + 60:  # lines, but never the time asked
            raise InstrumentTimeout(f"counter on {counter.port}: the measurement made no "
                                    "progress")


def counter_hz(counter: ArduinoCounter) -> float:
    return counter.banner.counter_hz if counter.banner else COUNTER_HZ


def measure(counter: ArduinoCounter, seconds: float) -> Measurement:
    """The RTC's offset against the PPS over ``seconds`` of counter time."""
    aging = counter.aging()
    ticks = _edges_for(counter, seconds)
    tb = fit_timebase(Table("reference", {"ticks": ticks}), None, counter_hz(counter))
    if not tb.referenced:
        why = tb.notes[0] if tb.notes and "refused" in tb.notes[0] else "too few PPS edges"
        raise NoReference(f"counter on {counter.port}: {why}; nothing was written")
    m = next(iter(tb.maps.values()))
    return Measurement(tb.offset_ppm, tb.offset_u_ppm, int(ticks.size), m.span_s, aging)


def calibrate(counter: ArduinoCounter, seconds: float, echo=print,
              ppm_per_lsb: float = PPM_PER_LSB, confirm=None) -> Calibration:
    """Measure, write the aging register, let a conversion apply it, measure again.

    Only an offset beyond SIGNIFICANCE standard uncertainties, at least half an LSB, and
    within what the register can cancel is written, and only once ``confirm(question)``
    says yes (None: yes); the firmware's read-back must be the value written."""
    if counter.banner is not None and counter.banner.protocol < 3:
        raise ConfigError(f"counter on {counter.port}: firmware {counter.banner.firmware} "
                          f"speaks protocol v{counter.banner.protocol}; the PPS input and the "
                          "AGING command need v3 (flash firmware/)")
    echo(f"measuring the DS3231 against the PPS for {seconds / 60:g} min of counter time")
    before = measure(counter, seconds)
    echo(f"before: offset {before.offset_ppm:+.4f} +- {before.offset_u_ppm:.4f} ppm "
         f"(aging register {before.aging}, {before.edges} edges)")
    cal = Calibration(before, None, None)
    if not abs(before.offset_ppm) > SIGNIFICANCE * before.offset_u_ppm:
        cal.notes.append(f"the offset is not significant (within {SIGNIFICANCE:g} standard "
                         "uncertainties): the register stays as it is; measure longer")
        return cal
    step = round(before.offset_ppm / ppm_per_lsb)
    value = before.aging + step
    lo, hi = AGING_RANGE
    if not lo <= value <= hi:
        cal.notes.append(f"the offset ({before.offset_ppm:+.2f} ppm) needs the register at "
                         f"{value}, beyond its {lo} to {hi}: nothing was written; check the "
                         "reference and the RTC")
        return cal
    if value == before.aging:
        cal.notes.append("the offset is within half an LSB: the register stays as it is")
        return cal
    question = (f"write the DS3231's aging register {before.aging} -> {value} "
                f"({before.offset_ppm:+.3f} ppm at {ppm_per_lsb:g} ppm per LSB)?")
    if confirm is not None and not confirm(question):
        cal.notes.append(f"not written (declined): the register stays at {before.aging}")
        return cal
    echo(f"writing the aging register: {before.aging} -> {value} ({ppm_per_lsb:g} ppm per LSB)")
    written = counter.set_aging(value)
    if written != value:
        raise ProtocolError(f"counter on {counter.port}: asked to write aging {value}, it "
                            f"reports {written}; the register holds what the firmware says, "
                            "check it with the AGING? command")
    cal.written = written
    _edges_for(counter, SETTLE_S)  # the next conversion applies it
    cal.after = measure(counter, seconds)
    a = cal.after
    if a.aging != value:
        raise ProtocolError(f"counter on {counter.port}: the aging register reads {a.aging} "
                            f"after {value} was written")
    echo(f"after:  offset {a.offset_ppm:+.4f} +- {a.offset_u_ppm:.4f} ppm "
         f"(aging register {a.aging}, {a.edges} edges)")
    if abs(a.offset_ppm) > ppm_per_lsb:
        cal.notes.append(f"the offset after ({a.offset_ppm:+.3f} ppm) is more than an LSB: the "
                         "register's sensitivity differs from "
                         f"{ppm_per_lsb:g} ppm per LSB at this temperature; run it again")
    return cal


def check_measure(seconds: float) -> None:
    """ConfigError for a measurement too short to be worth writing."""
    if not (seconds >= MIN_MEASURE_S and math.isfinite(seconds)):
        raise ConfigError(f"--measure {seconds:g} s: at least {MIN_MEASURE_S / 60:g} min; a "
                          "shorter measurement's offset is mostly noise")


def run_calibrate_rtc(counter_port: str, seconds: float, echo=print, baudrate: int = 500000,
                      confirm=None) -> Calibration:
    """Open the counter under the bench's lock and calibrate."""
    check_measure(seconds)
    with BenchLock(counter_port):
        with ArduinoCounter(counter_port, baudrate=baudrate, banner_timeout=10) as c:
            return calibrate(c, seconds, echo, confirm=confirm)
