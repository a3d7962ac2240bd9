"""The Keithley 2460 twin: a SCPI server on a loopback TCP socket (raw socket, LF ends).

It answers the subset of the 2450/2460/2461 SCPI set in bench-facts.md the way the
instrument does, keeps the error queue with SCPI codes, and sources its current into the
simulated motor. Reachable as ``TCPIP0::127.0.0.1::<port>::SOCKET``.
"""

from __future__ import annotations

import socket
import socketserver
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from sphbench.sim.twins.bench import SimulatedBench
from sphbench.sim.twins.scpi import ScpiError, ScpiParser

MAX_CURRENT_A = 7.35  # 7 A range with its 5 % over-range
CURRENT_RANGES = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 4.0, 5.0, 7.0)
QUEUE_DEPTH = 32


@dataclass
class KeithleyFaults:
    """Faults the twin can inject: silent queries, dropped connections, queued errors."""

    timeout_at: list[float] = field(default_factory=list)  # sim times: next query unanswered
    drop_at: list[float] = field(default_factory=list)  # sim times: close the connection
    error_at: list[float] = field(default_factory=list)  # sim times: push -221 to the queue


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
    the manual), the attribute of the state, how a value is read and written back, and
    whether a change reaches the simulated bench (``couples``)."""

    header: str
    attr: str
    parse: Callable[[str], object]
    render: Callable[[object], str]
    couples: bool = False
    doc: str = ""


def numeric(lo: float, hi: float, default: float) -> Callable[[str], float]:
    """A parameter parser for numbers from lo to hi (MIN, MAX and DEF accepted)."""
    return lambda text: _number(text, lo, hi, default)


def choice(**words: str) -> Callable[[str], str]:
    """A parameter parser for words (long and short forms) onto canonical values."""

    def parse(text: str) -> str:
        word = text.strip().strip("'\"").upper()
        if word not in words:
            raise ScpiError(-224, word)
        return words[word]

    return parse


def render_bool(value: object) -> str:
    return str(int(bool(value)))


PARAMETERS = (
    Param(":SOURce:FUNCtion[:MODE]", "source_func", choice(CURR="CURR", CURRENT="CURR",
          VOLT="VOLT", VOLTAGE="VOLT"), str, couples=True, doc="source function"),
    Param(":SOURce:CURRent:RANGe:AUTO", "range_auto", _boolean, render_bool,
          doc="automatic current source range"),
    Param(":SOURce:CURRent:VLIMit[:LEVel]", "vlim", numeric(0.02, 105.0, 21.0), fmt,
          couples=True, doc="voltage limit of the current source (V)"),
    Param(":SOURce:VOLTage[:LEVel][:IMMediate][:AMPLitude]", "vlevel",
          numeric(-105.0, 105.0, 0.0), fmt, doc="voltage source level (V); not sourced"),
    Param(":SOURce:VOLTage:ILIMit[:LEVel]", "ilim", numeric(1e-9, 7.35, 1.05e-4), fmt,
          doc="current limit of the voltage source (A)"),
    Param(":OUTPut[:STATe]", "output", _boolean, render_bool, couples=True,
          doc="output relay: the motor sees the source only when ON"),
    Param(":SENSe:VOLTage[:DC]:NPLCycles", "nplc", numeric(0.01, 10.0, 1.0), fmt,
          doc="integration time (power-line cycles)"),
    Param(":SENSe:CURRent[:DC]:NPLCycles", "nplc", numeric(0.01, 10.0, 1.0), fmt,
          doc="integration time (power-line cycles)"),
    Param(":SENSe:VOLTage[:DC]:RANGe:AUTO", "sense_auto", _boolean, render_bool,
          doc="automatic measurement range"),
    Param(":SENSe:CURRent[:DC]:RANGe:AUTO", "sense_auto", _boolean, render_bool,
          doc="automatic measurement range"),
)

# (header, method of KeithleyState) for what needs code: the physics, the buffer, the status
HANDLERS = (
    ("*IDN?", "_idn"), ("*LANG?", "_lang_q"), ("*LANG", "_lang"), ("*RST", "_rst"),
    ("*CLS", "_cls"), ("*OPC?", "_one_q"), ("*OPC", "_nothing"), ("*WAI", "_nothing"),
    ("*ESR?", "_zero_q"), ("*STB?", "_stb"), (":STATus:PRESet", "_nothing"),
    (":SYSTem:ERRor[:NEXT]?", "_err_next"), (":SYSTem:ERRor:COUNt?", "_err_count"),
    (":SYSTem:CLEar", "_err_clear"),
    (":SOURce:CURRent[:LEVel][:IMMediate][:AMPLitude]", "_level"),
    (":SOURce:CURRent[:LEVel][:IMMediate][:AMPLitude]?", "_level_q"),
    (":SOURce:CURRent:RANGe", "_range"), (":SOURce:CURRent:RANGe?", "_range_q"),
    (":SOURce:CURRent:VLIMit[:LEVel]:TRIPped?", "_tripped"),
    (":SENSe:FUNCtion[:ON]", "_sense_func"), (":SENSe:FUNCtion[:ON]?", "_sense_func_q"),
    (":READ?", "_read"), (":FETCh?", "_fetch"), (":MEASure?", "_meas_any"),
    (":MEASure:VOLTage[:DC]?", "_meas_volt"), (":MEASure:CURRent[:DC]?", "_meas_curr"),
    (":TRACe:ACTual?", "_trace_actual"), (":TRACe:POINts?", "_trace_points"),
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
        self.t0 = time.monotonic()
        self.reset()
        self._register()

    def reset(self) -> None:
        self.source_func = "CURR"
        self.level = 0.0
        self.range = 1e-1
        self.range_auto = True
        self.vlim = 2.0  # the 2460's default is 21 V; sphbench always sets it
        self.vlevel = 0.0
        self.ilim = 1.05e-4
        self.output = False
        self.sense_func = "VOLT"
        self.nplc = 1.0
        self.sense_auto = True
        self.buffer: list[tuple[float, float, float]] = []
        self.bench.set_drive(setpoint=0.0, vlim=self.vlim, output=False)

    def push_error(self, code: int, message: str) -> None:
        with self.lock:
            if len(self.errors) >= QUEUE_DEPTH - 1:
                self.errors[-1:] = [(-350, "Queue overflow")]
            else:
                self.errors.append((code, message))

    def _sync(self) -> None:
        on = self.output and self.source_func == "CURR"
        self.bench.set_drive(setpoint=self.level, vlim=self.vlim, output=on)

    def _measure(self, func: str | None = None) -> float:
        func = func or self.sense_func
        if func == "CURR":
            value = self.bench.actual_current if self.output else 0.0
        else:
            value = self.bench.terminal_voltage()
        src = self.level if self.output else 0.0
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
        _none(a)
        return f"KEITHLEY INSTRUMENTS,MODEL {self.model},{self.serial},1.7.16a"

    def _lang_q(self, a):
        return self.language

    def _lang(self, a):
        word = _one(a).upper()
        if word not in ("SCPI", "TSP", "SCPI2400"):
            raise ScpiError(-224, word)
        self.language = word  # takes effect after a power cycle on the real instrument

    def _rst(self, a):
        _none(a)
        self.reset()

    def _cls(self, a):
        _none(a)
        self.errors.clear()

    def _stb(self, a):
        return "4" if self.errors else "0"

    def _err_next(self, a):
        with self.lock:
            if not self.errors:
                return '0,"No error"'
            code, msg = self.errors.pop(0)
            return f'{code},"{msg}"'

    def _err_count(self, a):
        return str(len(self.errors))

    def _err_clear(self, a):
        self.errors.clear()

    def _level(self, a):
        top = MAX_CURRENT_A if self.range_auto else self.range * 1.05
        self.level = _number(_one(a), -top, top, 0.0)
        self._sync()

    def _level_q(self, a):
        return fmt(self.level)

    def _range(self, a):
        value = _number(_one(a), -7.0, 7.0, 1e-1)
        self.range = next(r for r in CURRENT_RANGES if r >= abs(value) * (1 - 1e-9))
        self.range_auto = False
        if abs(self.level) > self.range * 1.05:
            self.level = 0.0
            raise ScpiError(-221, "level exceeds new range")

    def _range_q(self, a):
        return fmt(self.range)

    def _tripped(self, a):
        return str(int(self.output and self.bench.tripped))

    def _sense_func(self, a):
        word = _one(a).upper().split(":")[0]
        if word in ("VOLT", "VOLTAGE"):
            self.sense_func = "VOLT"
        elif word in ("CURR", "CURRENT"):
            self.sense_func = "CURR"
        elif word in ("RES", "RESISTANCE"):
            raise ScpiError(-221, "resistance not supported by this twin")
        else:
            raise ScpiError(-224, word)

    def _sense_func_q(self, a):
        return f'"{self.sense_func}:DC"'

    def _read(self, a):
        self._check_buffer(a)
        self._measure()
        return self._elements(a, self.buffer[-1])

    def _fetch(self, a):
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

    _meas_any = property(lambda self: self._meas(None))
    _meas_volt = property(lambda self: self._meas("VOLT"))
    _meas_curr = property(lambda self: self._meas("CURR"))

    def _trace_actual(self, a):
        return str(len(self.buffer))

    def _trace_points(self, a):
        return "100000"

    def _trace_clear(self, a):
        self.buffer.clear()

    def _trace_data(self, a):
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
        return None

    @staticmethod
    def _one_q(a):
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
                twin._serve(self.connection, self.rfile, self.wfile)

        class Server(socketserver.ThreadingTCPServer):
            allow_reuse_address = True
            daemon_threads = True

        self.server = Server(("127.0.0.1", port), Handler)
        self.port = self.server.server_address[1]
        self.resource = f"TCPIP0::127.0.0.1::{self.port}::SOCKET"
        self._thread = threading.Thread(target=self.server.serve_forever, name="keithley-twin",
                                        daemon=True)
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
        for raw in rfile:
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
                wfile.write(reply.encode("ascii") + b"\n")
                wfile.flush()
