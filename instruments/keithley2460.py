"""Driver for the Keithley 2460 SourceMeter as the motor's current source (SCPI over pyvisa).

Works with any pyvisa resource: ``USB0::0x05E6::0x2460::<serial>::INSTR``,
``TCPIP0::<host>::5025::SOCKET``, ``TCPIP0::<host>::inst0::INSTR`` or ``GPIB0::18::INSTR``.
After every configuration step the error queue is drained and the first instrument error
raised as :class:`KeithleyError`. Leaving the context puts the output in the safe state.
Replies are read with a bound (MAX_REPLY bytes) and must be ASCII, so a wire that babbles
costs a refused reply (ProtocolError), never the run's memory.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import pyvisa
from pyvisa import constants

from sphbench.instruments.errors import (
    InstrumentError,
    InstrumentTimeout,
    InstrumentUnreachable,
    ProtocolError,
    WrongInstrument,
)
from sphbench.instruments.settings import Setting, boolean, in_range, one_of, parse_bool, parse_quoted

log = logging.getLogger(__name__)

SUPPORTED = "2460"
# The longest reply the driver asks for (*IDN?, a four-part poll) is under 100 bytes; a reply
# is read to at most MAX_REPLY bytes, and an over-long one discarded up to MAX_DISCARD before
# the connection is called lost (and reopened by the engine): memory stays bounded whatever
# the wire sends
MAX_REPLY = 4096
MAX_DISCARD = 1 << 20
ACCEPTED_WITH_WARNING = ("2450", "2461")
MAX_CURRENT_A = 7.0
MAX_VOLTAGE_V = 100.0
READING_LIMIT = 1.1  # a measured value beyond 1.1x the source's range is not a reading


class KeithleyError(InstrumentError):
    """An error the instrument reported in its queue."""

    def __init__(self, resource: str, code: int, message: str, command: str) -> None:
        super().__init__(f"Keithley at {resource}: error {code} {message!r} after {command!r}")
        self.code = code
        self.message = message


@dataclass(frozen=True)
class Identity:
    """What ``*IDN?`` reported."""

    manufacturer: str
    model: str
    serial: str
    firmware: str

    def __str__(self) -> str:
        return f"{self.manufacturer} {self.model} s/n {self.serial} fw {self.firmware}"


@dataclass(frozen=True)
class SafeState:
    """What the output does when the driver is closed: off, or held at ``current_a`` (A)."""

    output_on: bool = False
    current_a: float = 0.0

    def describe(self) -> str:
        return f"output on at {self.current_a * 1e3:g} mA" if self.output_on else "output off"


def open_resource_manager(backend: str = "@py") -> pyvisa.ResourceManager:
    """A resource manager on pyvisa-py by default (``@ivi`` for NI-VISA); an
    InstrumentUnreachable naming the backend when its library cannot be loaded."""
    try:
        return pyvisa.ResourceManager(backend)
    except Exception as exc:  # noqa: BLE001 - pyvisa raises ValueError, OSError, LibraryError...
        why = (str(exc).splitlines() or [type(exc).__name__])[0].strip() or type(exc).__name__
        raise InstrumentUnreachable(
            f"VISA backend {backend}: cannot be loaded ({why}); use @py (pyvisa-py, installed "
            "with sphbench) or install the vendor's VISA for @ivi") from None


class Keithley2460:
    """The SourceMeter on ``resource``, sourcing current with a voltage limit."""

    def __init__(self, resource: str, rm: pyvisa.ResourceManager | None = None,
                 timeout_s: float = 2.0, safe_state: SafeState | None = None) -> None:
        self.resource = resource
        self.timeout_s = timeout_s
        self.safe_state = safe_state or SafeState()
        self._rm = rm
        self._own_rm = rm is None
        self.inst = None
        self.identity: Identity | None = None
        # True once this driver has changed the source (configured, set, switched): only then
        # does close() apply the safe state, so a process that never drove the bench (a second
        # acquire, a dry run) never switches off the output another process turned on
        self.driving = False
        self.safe_state_error: str | None = None  # why the last close could not make it safe

    # connection ------------------------------------------------------------------
    def open(self) -> Identity:
        """Open the resource, check it is a 2460 speaking SCPI, clear its error queue."""
        if self._rm is None:
            self._rm = open_resource_manager()
        try:
            self.inst = self._rm.open_resource(
                self.resource, read_termination="\n", write_termination="\n",
                timeout=int(self.timeout_s * 1000))
        except pyvisa.errors.VisaIOError as exc:
            raise InstrumentUnreachable(f"Keithley at {self.resource}: cannot open ({exc.description})") from None
        except ValueError as exc:
            raise InstrumentUnreachable(
                f"Keithley at {self.resource}: cannot open ({exc}); check the resource string, "
                "the cable and, for USB, docs/bench.md (pyusb, libusb, the udev rule)") from None
        idn = self.query("*IDN?")
        parts = [p.strip() for p in idn.split(",")]
        if len(parts) < 4 or "KEITHLEY" not in parts[0].upper():
            raise WrongInstrument(f"{self.resource} answered {idn!r}: not a Keithley SourceMeter")
        model = parts[1].upper().replace("MODEL", "").strip()
        if model != SUPPORTED:
            if model in ACCEPTED_WITH_WARNING:
                warnings.warn(f"{self.resource} is a model {model}; sphbench is written for the "
                              "2460 (same SCPI set)", stacklevel=2)
            else:
                raise WrongInstrument(
                    f"{self.resource} is a Keithley model {model}; sphbench drives a 2460 "
                    "(2450 and 2461 also accepted)")
        self.identity = Identity(parts[0], model, parts[2], parts[3])
        lang = self.query("*LANG?").strip().upper()
        if lang != "SCPI":
            raise WrongInstrument(
                f"Keithley at {self.resource} is in {lang} mode; switch it to SCPI (MENU > "
                "System > Settings > Command Set > SCPI, or send *LANG SCPI) and power-cycle it")
        self.write("*CLS")
        log.debug("source %s: %s", self.resource, self.identity)
        return self.identity

    def close(self) -> str | None:
        """Put the output in the safe state (only if this driver drove it) and release the
        resource. Returns None when the safe state was confirmed (``*OPC?``) or nothing was
        driven; otherwise the reason it could not be set, which is also logged as an error
        and kept in ``safe_state_error``: a failed safe state is never silent."""
        if self.inst is None:
            return None
        failure = None
        try:
            if self.driving:
                if self.safe_state.output_on:
                    self.write(f":SOUR:CURR {self.safe_state.current_a:.9g}")
                    self.write(":OUTP ON")
                else:
                    self.write(":OUTP OFF")
                self.query("*OPC?")  # the safe state is in effect before we let go
                self.driving = False
        except InstrumentError as exc:
            failure = f"safe state ({self.safe_state.describe()}) not confirmed: {exc}"
            log.error("source %s: %s", self.resource, failure)
        finally:
            try:
                self.inst.close()
            except Exception:  # noqa: BLE001 - closing a dead session must not mask the cause
                pass
            self.inst = None
            if self._own_rm and self._rm is not None:
                self._rm.close()
                self._rm = None
        self.safe_state_error = failure
        return failure

    def __enter__(self) -> Keithley2460:
        if self.inst is None:
            self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # transport ---------------------------------------------------------------------
    def _io(self, fn, text: str):
        if self.inst is None:
            raise InstrumentUnreachable(f"Keithley at {self.resource}: not open")
        try:
            return fn(text)
        except pyvisa.errors.VisaIOError as exc:
            if exc.error_code == constants.StatusCode.error_timeout:
                raise InstrumentTimeout(
                    f"Keithley at {self.resource}: no answer to {text!r} within "
                    f"{self.timeout_s:g} s") from None
            raise InstrumentUnreachable(
                f"Keithley at {self.resource}: connection failed on {text!r} "
                f"({exc.description})") from None
        except (OSError, ConnectionError) as exc:
            raise InstrumentUnreachable(f"Keithley at {self.resource}: connection lost ({exc})") from None
        except UnicodeDecodeError:
            # SCPI replies are ASCII: a byte beyond it is line noise or another device
            raise ProtocolError(f"Keithley at {self.resource}: a reply to {text!r} is not ASCII "
                                "(line noise, or another device on this resource)") from None

    def write(self, text: str) -> None:
        self._io(self.inst.write if self.inst else None, text)

    def query(self, text: str) -> str:
        """Send ``text`` and read its reply, at most MAX_REPLY bytes (module docstring)."""
        self.write(text)
        return self._io(self._read_reply, text).strip()

    def _read_reply(self, text: str) -> str:
        # read_bytes stops at the termination character or the message's end; a reply that
        # fills MAX_REPLY without one is not SCPI: the rest is discarded up to its "\n" (so
        # the next query reads its own reply, not this one's tail) and the reply is refused
        raw = self.inst.read_bytes(MAX_REPLY, break_on_termchar=True)
        if len(raw) < MAX_REPLY or raw.endswith(b"\n"):
            return raw.decode("ascii")
        dropped = len(raw)
        while dropped < MAX_DISCARD:
            try:
                tail = self.inst.read_bytes(MAX_REPLY, break_on_termchar=True)
            except pyvisa.errors.VisaIOError:
                tail = b""  # the tail stopped without a terminator: the next reply starts clean
            dropped += len(tail)
            if len(tail) < MAX_REPLY or tail.endswith(b"\n"):
                raise ProtocolError(
                    f"Keithley at {self.resource}: the reply to {text!r} is {dropped} bytes, "
                    f"beyond the {MAX_REPLY} any SCPI reply needs; discarded")
        raise InstrumentUnreachable(
            f"Keithley at {self.resource}: the reply to {text!r} ran past {dropped} bytes "
            "without a terminator (another device, or a babbling connection); reconnecting")

    def errors(self) -> list[tuple[int, str]]:
        """Drain the error queue: every (code, message) until 0,"No error"."""
        out = []
        for _ in range(64):
            reply = self.query(":SYST:ERR?")
            code_text, _, msg = reply.partition(",")
            try:
                code = int(code_text)
            except ValueError:
                raise InstrumentError(f"Keithley at {self.resource}: odd error reply {reply!r}") from None
            if code == 0:
                break
            out.append((code, msg.strip().strip('"')))
            # DEBUG: the run's event log is where a person reads it, once (the engine's record)
            log.debug("source %s reported %d %s", self.resource, code, out[-1][1])
        return out

    def checked(self, command: str) -> None:
        """Send a configuration command and raise the first error it left in the queue."""
        self.write(command)
        errs = self.errors()
        if errs:
            raise KeithleyError(self.resource, errs[0][0], errs[0][1], command)

    # settings: one row each (instruments/settings.py) ----------------------------------
    source_function = Setting(":SOUR:FUNC?", ":SOUR:FUNC {}", one_of("CURR", "VOLT"), "",
                              "what the output sources", parse=str.strip)
    source_current = Setting(":SOUR:CURR?", ":SOUR:CURR {:.9g}",
                             in_range(-MAX_CURRENT_A, MAX_CURRENT_A), "A", "source level")
    source_current_range_auto = Setting(":SOUR:CURR:RANG:AUTO?", ":SOUR:CURR:RANG:AUTO {:d}",
                                        boolean, "", "source range chosen by the instrument",
                                        parse=parse_bool)
    voltage_limit = Setting(":SOUR:CURR:VLIM?", ":SOUR:CURR:VLIM {:.9g}",
                            in_range(0.02, MAX_VOLTAGE_V), "V",
                            "the highest voltage the current source may apply")
    voltage_limit_tripped = Setting(":SOUR:CURR:VLIM:TRIP?", "", unit="",
                            doc="the voltage limit holds the current below its level",
                            parse=parse_bool)
    sense_function = Setting(":SENS:FUNC?", ':SENS:FUNC "{}"', one_of("VOLT", "CURR"), "",
                             "what the meter measures", parse=parse_quoted)
    voltage_range_auto = Setting(":SENS:VOLT:RANG:AUTO?", ":SENS:VOLT:RANG:AUTO {:d}", boolean,
                                 "", "measurement range chosen by the instrument",
                                 parse=parse_bool)
    voltage_nplc = Setting(":SENS:VOLT:NPLC?", ":SENS:VOLT:NPLC {:.9g}", in_range(0.01, 10.0),
                           "PLC", "integration time of a voltage reading, in power-line cycles")
    output_enabled = Setting(":OUTP?", ":OUTP {}", boolean, "", "the output relay",
                             parse=parse_bool, render=lambda on: "ON" if on else "OFF")

    SETTINGS = ("source_function", "source_current_range_auto", "voltage_limit",
                "sense_function", "voltage_range_auto", "voltage_nplc", "source_current",
                "output_enabled", "voltage_limit_tripped")

    def snapshot(self) -> dict[str, dict]:
        """Every declared setting as the instrument reports it now: ``{name: {"value",
        "unit"}}``, for the run file's record of how the source was set (ranges, NPLC,
        limit, level, output)."""
        out = {}
        for name in self.SETTINGS:
            row = getattr(type(self), name)
            out[name] = {"value": getattr(self, name), "unit": row.unit}
        return out

    # sourcing ----------------------------------------------------------------------
    def configure_current_source(self, vlim: float, nplc: float = 1.0) -> None:
        """Source current (auto range) with voltage limit ``vlim`` (V); measure voltage."""
        self.driving = True
        self.source_function = "CURR"
        self.source_current_range_auto = True
        self.voltage_limit = vlim
        self.sense_function = "VOLT"
        self.voltage_range_auto = True
        self.voltage_nplc = nplc

    def set_current(self, amps: float) -> None:
        """Source level (A)."""
        self.driving = True
        self.source_current = amps

    def set_vlim(self, volts: float) -> None:
        """Voltage limit (V)."""
        self.driving = True
        self.voltage_limit = volts

    def output(self, on: bool) -> None:
        self.driving = True
        self.output_enabled = on

    def output_is_on(self) -> bool:
        return self.output_enabled

    def limit_tripped(self) -> bool:
        """True when the voltage limit holds the current below its level (compliance)."""
        return self.voltage_limit_tripped

    def measure(self) -> tuple[float, float]:
        """Measured (voltage V, current A); each reading selects its function first."""
        v = float(self.query(":MEAS:VOLT?"))
        i = float(self.query(":MEAS:CURR?"))
        return v, i

    def poll(self) -> tuple[float, float, bool, bool]:
        """One round trip: (voltage V, current A, limit tripped, error queue not empty).

        The status byte's bit 2 (EAV) tells whether ``errors()`` has anything to drain.
        """
        reply = self.query(":MEAS:VOLT?;:MEAS:CURR?;:SOUR:CURR:VLIM:TRIP?;*STB?")
        try:
            v, i, trip, stb = reply.split(";")
            volts, amps, status = float(v), float(i), int(stb)
        except ValueError:
            raise InstrumentError(f"Keithley at {self.resource}: odd poll reply {reply!r}") from None
        # NaN, infinity or the 2460's overflow (9.9E37) is no reading: a source error,
        # never a number in the run's /drive
        if not (abs(volts) <= READING_LIMIT * MAX_VOLTAGE_V and abs(amps) <= READING_LIMIT * MAX_CURRENT_A
                and 0 <= status < 256):
            raise InstrumentError(f"Keithley at {self.resource}: a reading beyond the 2460's "
                                  f"ranges ({reply!r}); not stored")
        return volts, amps, trip.strip() == "1", bool(status & 4)


def list_visa_resources(backend: str = "@py") -> list[str]:
    """VISA resources the backend can see (USB, GPIB; TCPIP sockets are never listed)."""
    try:
        rm = open_resource_manager(backend)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # pyvisa-py's hints about optional packages
                return list(rm.list_resources())
        finally:
            rm.close()
    except Exception:  # noqa: BLE001 - discovery is best effort on machines without buses
        return []
