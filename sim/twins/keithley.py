"""The Keithley 2460 twin: a SCPI server on a loopback TCP socket (raw socket, LF ends).

It answers the subset of the 2450/2460/2461 SCPI set listed in docs/scpi.md the way the
instrument does, keeps the error queue with SCPI codes, and sources its current into the
simulated motor. Reachable as ``TCPIP0::127.0.0.1::<port>::SOCKET``.
"""

from __future__ import annotations

import logging
import socket
import socketserver
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sphbench.sim.twins.bench import SimulatedBench
from sphbench.sim.twins.scpi import ScpiError, ScpiParser

log = logging.getLogger(__name__)

MAX_CURRENT_A = 7.35  # 7 A range with its 5 % over-range
CURRENT_RANGES = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 4.0, 5.0, 7.0)
QUEUE_DEPTH = 32


@dataclass
class KeithleyFaults:
    """Faults the twin can inject: silent queries, dropped connections, queued errors, an
    over-long reply and a reply with a byte that is not ASCII (line noise)."""

    timeout_at: list[float] = field(default_factory=list)  # sim times: next query unanswered
    drop_at: list[float] = field(default_factory=list)  # sim times: close the connection
    error_at: list[float] = field(default_factory=list)  # sim times: push -221 to the queue
    babble_at: list[float] = field(default_factory=list)  # sim times: next reply BABBLE bytes long
    garble_at: list[float] = field(default_factory=list)  # sim times: next reply has a non-ASCII byte


BABBLE_BYTES = 300_000  # a reply no SCPI query asks for: the driver must not hold it


def _number(text: str, lo: float, hi: float, default: float) -> float:
    word = text.strip().upper()
    if word in ("MIN", "MINIMUM"):
        return lo
    if word in ("MAX", "MAXIMUM"):
        return hi
    if word in ("DEF", "DEFAULT"):
        return default
    try:
        value = float(text)
    except ValueError:
        raise ScpiError(-104, f"expected a number, got {text!r}") from None
    if not lo <= value <= hi:
        raise ScpiError(-222, f"{value:g} outside {lo:g} to {hi:g}")
    return value


def _boolean(text: str) -> bool:
    word = text.strip().upper()
    if word in ("1", "ON"):
        return True
    if word in ("0", "OFF"):
        return False
    raise ScpiError(-224, f"expected ON, OFF, 1 or 0, got {text!r}")


def _one(params: list[str]) -> str:
    if not params or params[0] == "":
        raise ScpiError(-109)
    if len(params) > 1:
        raise ScpiError(-108)
    return params[0]


def _none(params: list[str]) -> None:
    if params:
        raise ScpiError(-108)


def fmt(value: float) -> str:
    """A number as the 2400 family prints it: ``-1.375422E-11``."""
    return f"{value:.6E}"


@dataclass(frozen=True)
class Param:
    """A setting the twin only remembers and reports: its header (short and long forms as in
    the manual), the attribute of the state, its value after *RST, how a value is read and
    written back, and whether a change reaches the simulated bench (``couples``)."""

    header: str
    attr: str
    default: object
    parse: Callable[[str], object]
    render: Callable[[object], str]
    couples: bool = False
    doc: str = ""


def numeric(lo: float, hi: float, default: float) -> Callable[[str], float]:
    """A parameter parser for numbers from lo to hi (MIN, MAX and DEF accepted)."""
    return lambda text: _number(text, lo, hi, default)


def integer(lo: int, hi: int, default: int) -> Callable[[str], int]:
    """A parameter parser for whole numbers from lo to hi."""
    def parse(text: str) -> int:
        value = _number(text, lo, hi, default)
        if value != int(value):
            raise ScpiError(-224, f"{text} is not a whole number")
        return int(value)

    return parse


def choice(*words: str) -> Callable[[str], str]:
    """A parameter parser for words given by their long form with the short form in
    capitals (``FRONt`` takes FRON and FRONT); the short form is what queries return."""
    forms = {}
    for w in words:
        short = "".join(ch for ch in w if ch.isupper() or ch.isdigit())
        forms[short] = forms[w.upper()] = short

    def parse(text: str) -> str:
        word = text.strip().strip("'\"").upper()
        if word not in forms:
            raise ScpiError(-224, word)
        return forms[word]

    return parse


def render_bool(value: object) -> str:
    return str(int(bool(value)))


def _ranges(func: str, lo: float, hi: float, default: float, what: str) -> tuple[Param, ...]:
    return (Param(f":SENSe:{func}[:DC]:RANGe[:UPPer]", f"{what}_range", default,
                  numeric(lo, hi, default), fmt, doc=f"{what} measurement range"),)


def _sense(func: str, name: str) -> tuple[Param, ...]:
    """The settings each measure function has of its own (CURRent, VOLTage, RESistance)."""
    return (
        Param(f":SENSe:{func}[:DC]:NPLCycles", f"{name}_nplc", 1.0, numeric(0.01, 10.0, 1.0), fmt,
              doc="integration time (power-line cycles)"),
        Param(f":SENSe:{func}[:DC]:RANGe:AUTO", f"{name}_range_auto", True, _boolean,
              render_bool, doc="automatic measurement range"),
        Param(f":SENSe:{func}[:DC]:AZERo[:STATe]", f"{name}_autozero", True, _boolean,
              render_bool, doc="automatic zero"),
        Param(f":SENSe:{func}[:DC]:AVERage[:STATe]", f"{name}_filter", False, _boolean,
              render_bool, doc="averaging filter on"),
        Param(f":SENSe:{func}[:DC]:AVERage:TCONtrol", f"{name}_filter_type", "REP",
              choice("REPeat", "MOVing"), str, doc="filter type"),
        Param(f":SENSe:{func}[:DC]:AVERage:COUNt", f"{name}_filter_count", 10,
              integer(1, 100, 10), str, doc="readings averaged"),
    )


def _source(func: str, name: str) -> tuple[Param, ...]:
    return (
        Param(f":SOURce:{func}:DELay", f"{name}_delay", 0.0, numeric(0.0, 10000.0, 0.0), fmt,
              doc="source delay (s)"),
        Param(f":SOURce:{func}:DELay:AUTO", f"{name}_delay_auto", True, _boolean, render_bool,
              doc="automatic source delay"),
        Param(f":SOURce:{func}:READ:BACK", f"{name}_readback", True, _boolean, render_bool,
              doc="measured, not programmed, source value in readings"),
        Param(f":OUTPut[1]:{func}:SMODe", f"{name}_off_mode", "NORM",
              choice("NORMal", "HIMPedance", "ZERO", "GUARd"), str,
              doc="what the output does when switched off"),
    )


PARAMETERS = (
    Param(":SOURce:FUNCtion[:MODE]", "source_func", "VOLT",
          choice("CURRent", "VOLTage"), str, couples=True, doc="source function"),
    Param(":SOURce:CURRent:RANGe:AUTO", "range_auto", True, _boolean, render_bool,
          doc="automatic current source range"),
    Param(":SOURce:CURRent:VLIMit[:LEVel]", "vlim", 21.0, numeric(0.02, 105.0, 21.0), fmt,
          couples=True, doc="voltage limit of the current source (V)"),
    Param(":SOURce:VOLTage[:LEVel][:IMMediate][:AMPLitude]", "vlevel", 0.0,
          numeric(-105.0, 105.0, 0.0), fmt, doc="voltage source level (V); not sourced"),
    Param(":SOURce:VOLTage:ILIMit[:LEVel]", "ilim", 1.05e-4, numeric(1e-9, 7.35, 1.05e-4), fmt,
          doc="current limit of the voltage source (A)"),
    Param(":SOURce:VOLTage:RANGe", "vrange", 2.0e-1, numeric(-105.0, 105.0, 0.2), fmt,
          doc="voltage source range (V)"),
    Param(":SOURce:VOLTage:RANGe:AUTO", "vrange_auto", True, _boolean, render_bool,
          doc="automatic voltage source range"),
    *_source("CURRent", "current"),
    *_source("VOLTage", "voltage"),
    Param(":OUTPut[1][:STATe]", "output", False, _boolean, render_bool, couples=True,
          doc="output relay: the motor sees the source only when ON"),
    *_sense("CURRent", "current"),
    *_sense("VOLTage", "voltage"),
    *_sense("RESistance", "resistance"),
    *_ranges("CURRent", -7.35, 7.35, 1.05e-4, "current"),
    *_ranges("VOLTage", -210.0, 210.0, 21.0, "voltage"),
    *_ranges("RESistance", 0.0, 210e6, 2.1e5, "resistance"),
    Param(":SENSe:RESistance:RSENse", "four_wire", False, _boolean, render_bool,
          doc="4-wire sense (the physics ignores it; the twin reports it)"),
    Param(":SENSe:COUNt", "sense_count", 1, integer(1, 300000, 1), str,
          doc="readings per trigger"),
    Param(":TRACe:POINts", "buffer_points", 100000, integer(10, 6875000, 100000), str,
          doc="capacity of defbuffer1"),
    Param(":ROUTe:TERMinals", "terminals", "FRON", choice("FRONt", "REAR"), str,
          doc="front or rear terminals"),
    Param(":DISPlay:LIGHt:STATe", "display_light", "ON50",
          choice("ON100", "ON75", "ON50", "ON25", "OFF", "BLACkout"), str,
          doc="front panel brightness"),
    Param(":FORMat[:DATA]", "data_format", "ASC", choice("ASCii", "REAL", "SREal"), str,
          doc="data format (the twin always answers in ASCII)"),
    Param("*ESE", "ese", 0, integer(0, 255, 0), str, doc="standard event status enable mask"),
    Param("*SRE", "sre", 0, integer(0, 255, 0), str, doc="service request enable mask"),
    Param(":STATus:MEASurement:ENABle", "meas_enable", 0, integer(0, 65535, 0), str,
          doc="measurement event enable mask"),
)

MAX_MESSAGE = 16384  # bytes of one SCPI message the twin reads; longer ones are -223
MAX_LIST_POINTS = 2500  # values a source list holds, as the 2460's (-225 beyond)

# (header, method of KeithleyState) for what needs code: the physics, the buffer, the status
HANDLERS = (
    ("*IDN?", "_idn"), ("*LANG?", "_lang_q"), ("*LANG", "_lang"), ("*RST", "_rst"),
    ("*CLS", "_cls"), ("*OPC?", "_one_q"), ("*OPC", "_nothing"), ("*WAI", "_nothing"),
    ("*ESR?", "_esr_q"), ("*STB?", "_stb"), (":STATus:PRESet", "_nothing"),
    ("*TRG", "_nothing"), ("*OPT?", "_options"), (":INITiate[:IMMediate]", "_initiate"),
    (":ABORt", "_nothing"), (":SENSe:AZERo:ONCE", "_nothing"),
    (":SYSTem:BEEPer[:IMMediate]", "_beep"), (":SYSTem:LFRequency?", "_line_frequency"),
    (":TRACe:STATistics:AVERage?", "_stat_mean"), (":TRACe:STATistics:MAXimum?", "_stat_max"),
    (":TRACe:STATistics:MINimum?", "_stat_min"), (":TRACe:STATistics:STDDev?", "_stat_std"),
    (":TRACe:ACTual:END?", "_trace_actual"), (":TRACe:ACTual:STARt?", "_trace_start"),
    (":SOURce:SWEep:CURRent:LINear", "_sweep_linear"),
    (":SOURce:SWEep:VOLTage:LINear", "_sweep_linear"),
    (":SOURce:LIST:CURRent", "_list"), (":SOURce:LIST:VOLTage", "_list"),
    (":SOURce:LIST:CURRent:APPend", "_list_append"), (":SOURce:LIST:VOLTage:APPend", "_list_append"),
    (":SOURce:SWEep:CURRent:LIST", "_sweep_list"), (":SOURce:SWEep:VOLTage:LIST", "_sweep_list"),
    (":SYSTem:ERRor[:NEXT]?", "_err_next"), (":SYSTem:ERRor:COUNt?", "_err_count"),
    (":SYSTem:CLEar", "_err_clear"),
    (":SOURce:CURRent[:LEVel][:IMMediate][:AMPLitude]", "_level"),
    (":SOURce:CURRent[:LEVel][:IMMediate][:AMPLitude]?", "_level_q"),
    (":SOURce:CURRent:RANGe", "_range"), (":SOURce:CURRent:RANGe?", "_range_q"),
    (":SOURce:CURRent:VLIMit[:LEVel]:TRIPped?", "_tripped"),
    (":SENSe:FUNCtion[:ON]", "_sense_func"), (":SENSe:FUNCtion[:ON]?", "_sense_func_q"),
    (":READ?", "_read"), (":FETCh?", "_fetch"), (":MEASure?", "_meas_any"),
    (":MEASure:VOLTage[:DC]?", "_meas_volt"), (":MEASure:CURRent[:DC]?", "_meas_curr"),
    (":TRACe:ACTual?", "_trace_actual"),
    (":TRACe:CLEar", "_trace_clear"), (":TRACe:DATA?", "_trace_data"),
)


class KeithleyState:
    """The instrument's settings, buffer and error queue."""

    def __init__(self, bench: SimulatedBench, model: str = "2460", serial: str = "04686198",
                 language: str = "SCPI") -> None:
        self.bench = bench
        self.model = model
        self.serial = serial
        self.language = language
        self.lock = threading.RLock()
        self.errors: list[tuple[int, str]] = []
        self.parser = ScpiParser(self.push_error)
        self.esr = 0  # standard event status register
        self.t0 = time.monotonic()
        self.reset()
        self._register()

    def reset(self) -> None:
        """*RST: every setting to the instrument's default."""
        for row in PARAMETERS:
            setattr(self, row.attr, row.default)
        self.level = 0.0
        self.range = 1e-1
        self.sense_func = "CURR"
        self.sweep: list[float] = []  # source values of a configured sweep or list
        self.source_list: list[float] = []
        self.buffer: list[tuple[float, float, float]] = []
        self.bench.set_drive(setpoint=0.0, vlim=self.vlim, output=False)

    def push_error(self, code: int, message: str) -> None:
        """Queue an error and set its bit of the standard event register (IEEE 488.2):
        -1xx command error (CME, bit 5), -2xx execution (EXE, bit 4), -3xx device (DDE,
        bit 3), -4xx query (QYE, bit 2)."""
        with self.lock:
            for lo, bit in ((-199, 5), (-299, 4), (-399, 3), (-499, 2)):
                if lo <= code <= lo + 99:
                    self.esr |= 1 << bit
            if len(self.errors) >= QUEUE_DEPTH - 1:
                self.errors[-1:] = [(-350, "Queue overflow")]
            else:
                self.errors.append((code, message))

    def _sync(self) -> None:
        on = self.output and self.source_func == "CURR"
        self.bench.set_drive(setpoint=self.level, vlim=self.vlim, output=on)

    def _measure(self, func: str | None = None) -> float:
        func = func or self.sense_func
        sourcing = self.output and self.source_func == "CURR"
        current = self.bench.actual_current if sourcing else 0.0
        if func == "CURR":
            value = current
        elif func == "RES":
            # V / I of whatever the terminals see; 9.9e37 is the instrument's overflow
            value = self.bench.terminal_voltage() / current if current else 9.9e37
        else:
            value = self.bench.terminal_voltage()
        src = (self.level if self.source_func == "CURR" else self.vlevel) if self.output else 0.0
        self.buffer.append((value, src, time.monotonic() - self.t0))
        if len(self.buffer) > 100000:
            del self.buffer[:50000]
        return value

    def _elements(self, params: list[str], row: tuple[float, float, float]) -> str:
        names = [p.upper() for p in params[1:]] or ["READ"]
        out = []
        for name in names:
            if name in ("READ", "READING"):
                out.append(fmt(row[0]))
            elif name in ("SOUR", "SOURCE"):
                out.append(fmt(row[1]))
            elif name in ("REL", "RELATIVE"):
                out.append(fmt(row[2]))
            elif name == "UNIT":
                out.append({"CURR": "Amp DC", "RES": "Ohm"}.get(self.sense_func, "Volt DC"))
            else:
                raise ScpiError(-224, f"unknown buffer element {name}")
        return ",".join(out)

    def _check_buffer(self, params: list[str]) -> None:
        if params and params[0].lower() not in ("defbuffer1", "defbuffer2"):
            raise ScpiError(-224, f"unknown buffer {params[0]!r}")

    def _register(self) -> None:
        """The command set: the plain settings from PARAMETERS, then the handlers coupled to
        the physics, the buffer or the status system."""
        p = self.parser
        for row in PARAMETERS:
            p.add(row.header, self._setter(row))
            p.add(row.header + "?", self._getter(row))
        for header, name in HANDLERS:
            p.add(header, getattr(self, name))

    def _setter(self, row: Param):
        def set_(a: list[str]) -> None:
            setattr(self, row.attr, row.parse(_one(a)))
            if row.couples:
                self._sync()

        return set_

    def _getter(self, row: Param):
        return lambda a: row.render(getattr(self, row.attr))

    # handlers with code of their own ---------------------------------------------------
    def _idn(self, a):
        """identity: KEITHLEY INSTRUMENTS,MODEL <model>,<serial>,1.7.16a"""
        _none(a)
        return f"KEITHLEY INSTRUMENTS,MODEL {self.model},{self.serial},1.7.16a"

    def _lang_q(self, a):
        """command set (SCPI; TSP mode ignores SCPI commands)"""
        return self.language

    def _lang(self, a):
        """choose SCPI, TSP or SCPI2400 (takes effect after a power cycle)"""
        word = _one(a).upper()
        if word not in ("SCPI", "TSP", "SCPI2400"):
            raise ScpiError(-224, word)
        self.language = word  # takes effect after a power cycle on the real instrument

    def _rst(self, a):
        """every setting to its default, output off"""
        _none(a)
        self.reset()

    def _cls(self, a):
        """clear errors and *ESR"""
        _none(a)
        self.errors.clear()
        self.esr = 0

    def _esr_q(self, a):
        """standard event register, cleared by reading (CME 32, EXE 16, DDE 8, QYE 4)"""
        value, self.esr = self.esr, 0
        return str(value)

    def _options(self, a):
        """0 (no options)"""
        return "0"

    def _beep(self, a):
        """checks frequency and duration"""
        if len(a) != 2:
            raise ScpiError(-109 if len(a) < 2 else -108)
        _number(a[0], 20.0, 8000.0, 1000.0)
        _number(a[1], 0.001, 100.0, 1.0)

    def _line_frequency(self, a):
        """50"""
        return "50"

    def _values(self) -> list[float]:
        if not self.buffer:
            raise ScpiError(-230, "buffer empty")
        return [r[0] for r in self.buffer]

    def _stat_mean(self, a):
        """mean of the buffer's readings"""
        v = self._values()
        return fmt(sum(v) / len(v))

    def _stat_max(self, a):
        """largest reading"""
        return fmt(max(self._values()))

    def _stat_min(self, a):
        """smallest reading"""
        return fmt(min(self._values()))

    def _stat_std(self, a):
        """standard deviation of the readings"""
        v = self._values()
        m = sum(v) / len(v)
        return fmt((sum((x - m) ** 2 for x in v) / max(len(v) - 1, 1)) ** 0.5)

    def _trace_start(self, a):
        """index of the first reading"""
        return "1" if self.buffer else "0"

    def _sweep_linear(self, a):
        """start, stop, points: the next :INIT sources and measures each point"""
        if len(a) < 3:
            raise ScpiError(-109)
        start, stop = _number(a[0], -210.0, 210.0, 0.0), _number(a[1], -210.0, 210.0, 0.0)
        n = int(_number(a[2], 2, 1e6, 2))
        self.sweep = [start + (stop - start) * k / (n - 1) for k in range(n)]

    def _list(self, a):
        """source values of a list sweep"""
        if not a:
            raise ScpiError(-109)
        values = [_number(x, -210.0, 210.0, 0.0) for x in a]
        if len(values) > MAX_LIST_POINTS:
            raise ScpiError(-225)
        self.source_list = values

    def _list_append(self, a):
        """more values for the list, up to its 2500 points (then -225, out of memory)"""
        values = [_number(x, -210.0, 210.0, 0.0) for x in a]
        if len(self.source_list) + len(values) > MAX_LIST_POINTS:
            raise ScpiError(-225)
        self.source_list.extend(values)  # in place: a long list is not copied each time

    def _sweep_list(self, a):
        """the list becomes the next :INIT's sweep"""
        self.sweep = list(self.source_list)

    def _initiate(self, a):
        """a configured sweep, or :SENS:COUN readings, into defbuffer1"""
        if self.sweep:
            level, vlevel, points, self.sweep = self.level, self.vlevel, self.sweep, []
            for value in points:
                if self.source_func == "CURR":
                    self.level = value
                    self._sync()
                else:
                    self.vlevel = value
                self._measure()
            self.level, self.vlevel = level, vlevel
            self._sync()
            return
        for _ in range(self.sense_count):
            self._measure()

    def _stb(self, a):
        """status byte: EAV 4 (errors queued), ESB 32, MSS 64 per *ESE and *SRE"""
        stb = (4 if self.errors else 0) | (32 if self.esr & self.ese else 0)
        if stb & self.sre:
            stb |= 64
        return str(stb)

    def _err_next(self, a):
        """oldest error, 0,"No error" when empty"""
        with self.lock:
            if not self.errors:
                return '0,"No error"'
            code, msg = self.errors.pop(0)
            return f'{code},"{msg}"'

    def _err_count(self, a):
        """errors queued"""
        return str(len(self.errors))

    def _err_clear(self, a):
        """empty the error queue"""
        self.errors.clear()

    def _level(self, a):
        """current source level (A); the simulated motor gets it when the output is on"""
        top = MAX_CURRENT_A if self.range_auto else self.range * 1.05
        self.level = _number(_one(a), -top, top, 0.0)
        self._sync()

    def _level_q(self, a):
        """current source level (A)"""
        return fmt(self.level)

    def _range(self, a):
        """current source range (A), auto off"""
        value = _number(_one(a), -7.0, 7.0, 1e-1)
        self.range = next(r for r in CURRENT_RANGES if r >= abs(value) * (1 - 1e-9))
        self.range_auto = False
        if abs(self.level) > self.range * 1.05:
            self.level = 0.0
            raise ScpiError(-221, "level exceeds new range")

    def _range_q(self, a):
        """current source range (A)"""
        return fmt(self.range)

    def _tripped(self, a):
        """1 while the voltage limit holds the current below its level"""
        return str(int(self.output and self.bench.tripped))

    def _sense_func(self, a):
        """measure VOLT, CURR or RES"""
        word = _one(a).upper().split(":")[0]
        if word in ("VOLT", "VOLTAGE"):
            self.sense_func = "VOLT"
        elif word in ("CURR", "CURRENT"):
            self.sense_func = "CURR"
        elif word in ("RES", "RESISTANCE"):
            self.sense_func = "RES"
        else:
            raise ScpiError(-224, word)

    def _sense_func_q(self, a):
        """"VOLT:DC", "CURR:DC" or "RES" """
        return '"RES"' if self.sense_func == "RES" else f'"{self.sense_func}:DC"'

    def _read(self, a):
        """measure (motor voltage, current, or V/I) into the buffer; elements READ, SOUR, REL, UNIT"""
        self._check_buffer(a)
        self._measure()
        return self._elements(a, self.buffer[-1])

    def _fetch(self, a):
        """the latest reading again"""
        self._check_buffer(a)
        if not self.buffer:
            raise ScpiError(-221, "buffer empty")
        return self._elements(a, self.buffer[-1])

    def _meas(self, func: str | None):
        def run(a):
            self._check_buffer(a)
            if func:
                self.sense_func = func
            self._measure()
            return self._elements(a, self.buffer[-1])

        return run

    _meas_any = property(lambda self: self._meas(None), doc="measure the sense function")
    _meas_volt = property(lambda self: self._meas("VOLT"), doc="measure voltage (V)")
    _meas_curr = property(lambda self: self._meas("CURR"), doc="measure current (A)")

    def _trace_actual(self, a):
        """readings in the buffer"""
        return str(len(self.buffer))

    def _trace_clear(self, a):
        """empty the buffer"""
        self.buffer.clear()

    def _trace_data(self, a):
        """readings start..end with chosen elements"""
        if not a:  # older clients ask for the whole buffer
            a = ["1", str(len(self.buffer))]
        if len(a) < 2:
            raise ScpiError(-109)
        try:
            start, end = int(a[0]), int(a[1])
        except ValueError:
            raise ScpiError(-104) from None
        if not 1 <= start <= end <= len(self.buffer):
            raise ScpiError(-222, f"index {start}..{end} outside 1..{len(self.buffer)}")
        self._check_buffer(a[2:3])
        rows = self.buffer[start - 1 : end]
        return ",".join(self._elements(a[2:], r) for r in rows)

    @staticmethod
    def _nothing(a):
        """accepted, nothing to do"""
        return None

    @staticmethod
    def _one_q(a):
        """1 (operations complete at once)"""
        return "1"

    @staticmethod
    def _zero_q(a):
        return "0"

    def execute(self, message: str) -> str | None:
        with self.lock, self.bench.lock:
            return self.parser.execute(message)


class KeithleyTwin:
    """SCPI server for one KeithleyState on 127.0.0.1 (``port`` 0 lets the OS choose)."""

    def __init__(self, bench: SimulatedBench, port: int = 0, model: str = "2460",
                 language: str = "SCPI", faults: KeithleyFaults | None = None) -> None:
        self.state = KeithleyState(bench, model=model, language=language)
        self.faults = faults or KeithleyFaults()
        self.bench = bench
        twin = self

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                try:
                    twin._serve(self.connection, self.rfile, self.wfile)
                except (ConnectionError, TimeoutError):
                    # a client that reset or dropped its connection: the instrument waits
                    # for the next, as a 2460's socket does, without a word on the console
                    log.debug("keithley twin: a client's connection ended abruptly")

        class Server(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self.server = Server(("127.0.0.1", port), Handler)
        self.port = self.server.server_address[1]
        self.resource = f"TCPIP0::127.0.0.1::{self.port}::SOCKET"
        # a short poll lets stop() return at once instead of after serve_forever's 0.5 s
        self._thread = threading.Thread(target=self.server.serve_forever, args=(0.02,),
                                        name="keithley-twin", daemon=True)
        self.queries = 0

    def start(self) -> KeithleyTwin:
        self._thread.start()
        return self

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()

    def _due(self, times: list[float]) -> bool:
        if times and self.bench.t >= times[0]:
            times.pop(0)
            return True
        return False

    def _serve(self, conn: socket.socket, rfile, wfile) -> None:
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while True:
            # a bounded read: a client that never sends LF cannot grow this process without
            # end (the 2460's input buffer is finite too); the rest of such a line is skipped
            raw = rfile.readline(MAX_MESSAGE + 1)
            if not raw:
                return
            if len(raw) > MAX_MESSAGE and not raw.endswith(b"\n"):
                while raw and not raw.endswith(b"\n"):
                    raw = rfile.readline(MAX_MESSAGE + 1)
                self.state.push_error(-223, "Too much data")
                continue
            if self._due(self.faults.drop_at):
                return
            if self._due(self.faults.error_at):
                self.state.push_error(-221, "Settings conflict; simulated instrument fault")
            message = raw.decode("ascii", "replace").strip()
            if not message:
                continue
            if self.state.language == "TSP" and not message.startswith("*"):
                continue  # TSP mode ignores SCPI; common commands still answer
            reply = self.state.execute(message)
            if reply is not None:
                self.queries += 1
                if self._due(self.faults.timeout_at):
                    continue
                data = reply.encode("ascii")
                if self._due(self.faults.babble_at):
                    data = b"9" * BABBLE_BYTES  # the reply's tail, then the line's end
                if self._due(self.faults.garble_at):
                    data = data[:1] + b"\xff" + data[1:]
                wfile.write(data + b"\n")
                wfile.flush()




def handler_doc(name: str) -> str:
    """What the handler ``name`` of KeithleyState does: its docstring, on one line (docs/scpi.md)."""
    return " ".join((getattr(KeithleyState, name).__doc__ or "").split())


def scpi_rows() -> list[tuple[str, str, str]]:
    """(header, range or values, what the twin does) of every command, for docs/scpi.md."""
    rows = []
    for row in PARAMETERS:
        default = fmt(row.default) if isinstance(row.default, float) else str(row.default)
        rows.append((f"`{row.header}` / `?`", f"default {default}", row.doc))
    for header, name in HANDLERS:
        rows.append((f"`{header}`", "", handler_doc(name)))
    return rows


if __name__ == "__main__":  # python -m sphbench.sim.twins.keithley > docs/scpi-table.md
    print("| command | range, default | what the twin does |\n| --- | --- | --- |")
    for header, rng, doc in scpi_rows():
        print(f"| {header} | {rng} | {doc} |")
