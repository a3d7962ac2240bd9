"""Driver for the Arduino Uno counter (firmware/, protocol v3 in docs/protocol.md; v1 and
v2 firmware, which send no temperature or no PPS edges, are read as well).

Opens any pyserial port or URL, waits out the Uno's reset for the banner, reads in
chunks, validates every line and the sequence numbers, unwraps the 32-bit counter and
yields typed events. Corrupt and missing lines become events, never silence. When the
port vanishes the driver reports it and reopens it (same path, or the same USB serial
number on another path) when it returns.
"""

from __future__ import annotations

import logging
import math
import os
import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import serial
import serial.tools.list_ports

from sphbench.ground.quantities import HEARTBEAT_COUNTS
from sphbench.instruments.counter_protocol import (
    AGING_RANGE,
    COUNTER_MODULUS,
    SEQ_MODULUS,
    SUPPORTED_PROTOCOLS,
    Banner,
    Corrupt,
    Heartbeat,
    LinkEvent,
    Missing,
    Passage,
    PositionSample,
    PpsEdge,
    Reply,
    Temperature,
    Unwrapper,
    check_frame,
)
from sphbench.instruments.errors import InstrumentTimeout, InstrumentUnreachable, ProtocolError

log = logging.getLogger(__name__)

DEFAULT_BAUD = 500000  # exact at 16 MHz, unlike 115200
MAX_LINE = 256
# counts between two consecutive lines: a heartbeat comes every 32768 counts, so a line whose
# counter value lies further from its predecessor than this (per line lost between them,
# plus one) did not come from the counter's own clock: a bogus value is refused at the door
# instead of being unwrapped into a 36-hour jump (docs/protocol.md, "Ranges")
MAX_ADVANCE = 2 * HEARTBEAT_COUNTS
MAX_BACKWARDS = HEARTBEAT_COUNTS  # a passage latched just before the heartbeat sent first
INT32 = 1 << 31
REPEAT_WINDOW = 64  # a sequence number this close behind the expected one is a repeat
BANNER_PROBE_S = 1.0  # s without a banner after opening before asking VERSION

Event = (Banner | Passage | Heartbeat | PositionSample | Temperature | PpsEdge | Reply | Corrupt
         | Missing | LinkEvent)


class ArduinoCounter:
    """The counter on ``port`` (a path such as /dev/ttyACM0, a by-id path, or a pyserial URL).

    ``clock`` gives host time (s) for metadata only; timing comes from the counter.
    """

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUD, banner_timeout: float = 5.0,
                 clock: Callable[[], float] = time.time) -> None:
        self.port = port
        self.baudrate = baudrate
        self.banner_timeout = banner_timeout
        self.clock = clock
        self.serial: serial.Serial | None = None
        self.banner: Banner | None = None
        self.serial_number: str | None = None
        self._buf = b""
        self._expect: int | None = None
        self._unwrap = Unwrapper()
        # the counter value of the line last seen with each sequence number: a line behind
        # the sequence is a repeat only if it says what that line said
        self._recent = array("q", [-1]) * SEQ_MODULUS
        self._pending: list[Event] = []
        # a line that looks like the first of a new count (a reset whose banner was lost),
        # held until the next line says whether it continues it: (line, seq, raw)
        self._held: tuple[bytes, int, int] | None = None
        self.lines = 0
        self.corrupt = 0
        self.missing = 0

    # connection ------------------------------------------------------------
    def open(self) -> Banner:
        """Open the port and wait for the banner (the Uno resets when its port opens)."""
        self._pending = []  # nothing read before this opening belongs to it
        self._open_port(self.port)
        return self._await_banner()

    def _open_port(self, port: str) -> None:
        try:
            self.serial = serial.serial_for_url(port, baudrate=self.baudrate, timeout=0.05,
                                                exclusive=True) if "://" in port else serial.Serial(
                port, baudrate=self.baudrate, timeout=0.05, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise InstrumentUnreachable(f"counter port {port}: cannot open ({exc})") from None
        self.port_in_use = port
        self.serial_number = self.serial_number or _serial_number(port)
        # nothing read before this opening belongs to it: the line buffer, the sequence and
        # the unwrapping start again from the first line read
        self._buf = b""
        self._expect = None
        self._held = None
        self._unwrap.reset()

    def _await_banner(self) -> Banner:
        """Read until the banner, or until a VERSION reply where none comes. Lines before a
        banner are the board's life before this opening's reset (another count's zero) and
        are dropped; where no banner comes (a board whose auto-reset is disabled, or a banner
        lost to pyserial's flush of its input on opening, or garbled) every line read before
        the VERSION reply belongs to the run: no reset came between, so they are counted
        from the same zero as the lines after it."""
        start = time.monotonic()
        deadline = start + self.banner_timeout
        asked = False
        early: list[Event] = []  # read since the opening, before any banner or reply
        while time.monotonic() < deadline:
            if self.serial is None:
                # the port went away while the board booted (a USB glitch, a pty the other
                # side was still reopening): open it again within the banner's time
                try:
                    self._open_port(self.port_in_use or self.port)
                except InstrumentUnreachable:
                    time.sleep(0.05)
                    continue
                asked = False
                early = []  # a new opening: what the last one read is not its
            if not asked and time.monotonic() - start > min(BANNER_PROBE_S, self.banner_timeout / 2):
                # no banner: a board whose auto-reset is disabled sends none, and one sent
                # in the instant between the port's opening and pyserial's flush of its input
                # is lost; the VERSION reply says the same
                asked = True
                self._send("VERSION")
            events = self._read_chunk()
            for j, ev in enumerate(events):
                if isinstance(ev, Reply) and ev.kind == "V" and len(ev.words) >= 5:
                    try:  # the banner's fields, checked by the banner's own ranges
                        ev = banner_of([w.encode() for w in ev.words[:5]], ev.host_time)
                    except (ValueError, IndexError, UnicodeError) as exc:
                        self.close()
                        raise ProtocolError(
                            f"counter on {self.port}: its VERSION reply {' '.join(ev.words)!r} "
                            f"is out of the protocol's ranges ({exc}); flash the firmware in "
                            "firmware/") from None
                    # the sequence and the unwrapping go on from the lines read before it
                    self.banner = ev
                    log.warning("counter on %s sent no banner; identified by VERSION (%d "
                                "events read before its reply kept)", self.port, len(early))
                elif not isinstance(ev, Banner):
                    early.append(ev)
                    continue
                elif early:
                    log.debug("counter on %s: %d events before its banner dropped (before "
                              "its reset)", self.port, len(early))
                    early = []
                if ev.protocol not in SUPPORTED_PROTOCOLS:
                    names = [f"v{v}" for v in SUPPORTED_PROTOCOLS]
                    speaks = ", ".join(names[:-1]) + " and " + names[-1]
                    raise ProtocolError(
                        f"counter on {self.port}: protocol v{ev.protocol}, this sphbench "
                        f"reads {speaks}; flash the firmware in firmware/")
                log.debug("counter on %s: protocol v%d, firmware %s, %g Hz", self.port,
                          ev.protocol, ev.firmware, ev.counter_hz)
                # whatever followed the banner in the same read belongs to the caller
                self._pending.extend(early)
                self._pending.extend(events[j + 1:])
                return ev
        self.close()
        raise InstrumentTimeout(
            f"counter on {self.port}: no banner within {self.banner_timeout:g} s; is the "
            "sphbench firmware flashed and the baud rate right?")

    def close(self) -> None:
        if self.serial is not None:
            try:
                self.serial.close()
            except (serial.SerialException, OSError):
                pass
            self.serial = None

    def __enter__(self) -> ArduinoCounter:
        if self.serial is None:
            self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # commands ----------------------------------------------------------------
    def command(self, text: str, timeout: float = 2.0) -> Reply:
        """Send a host command (VERSION, CONFIG POS d e, START, STOP) and await its reply.

        Events arriving meanwhile are kept and returned by the next ``read_events``.
        """
        self._send(text)
        deadline = time.monotonic() + timeout
        reply: Reply | None = None
        while reply is None and time.monotonic() < deadline:
            for ev in self._read_chunk():
                if reply is None and isinstance(ev, Reply):
                    reply = ev
                else:
                    self._pending.append(ev)
        if reply is not None:
            if reply.kind == "N":
                raise ProtocolError(f"counter refused {text!r}: {' '.join(reply.words)}")
            return reply
        raise InstrumentTimeout(f"counter on {self.port}: no reply to {text!r} in {timeout:g} s")

    def _send(self, text: str) -> None:
        if self.serial is None:
            raise InstrumentUnreachable(f"counter port {self.port}: not open")
        try:
            self.serial.write(text.strip().encode("ascii") + b"\n")
        except (serial.SerialException, OSError) as exc:
            raise InstrumentUnreachable(f"counter port {self.port}: write failed ({exc})") from None

    def configure_positions(self, div: int, every: int) -> None:
        """Position samples at ``div`` points of one turn in every ``every`` turns (0 = off)."""
        self.command(f"CONFIG POS {div} {every}")

    def aging(self) -> int:
        """The DS3231's aging offset register 0x10 (signed LSB; about 0.1 ppm each, a
        positive value slowing the 32768 Hz clock). Protocol v3 firmware."""
        return self._aging_reply(self.command("AGING"))

    def set_aging(self, value: int) -> int:
        """Write the aging register (-128 to 127 LSB) and force a temperature conversion so
        that it takes effect; returns the value the firmware reports written."""
        lo, hi = AGING_RANGE
        if not lo <= int(value) <= hi:
            raise ValueError(f"aging {value}: the register is a signed byte, {lo} to {hi}")
        return self._aging_reply(self.command(f"AGING {int(value)}"))

    def _aging_reply(self, reply: Reply) -> int:
        w = reply.words
        try:
            if reply.kind != "K" or len(w) != 2 or w[0].upper() != "AGING":
                raise ValueError
            value = int(w[1])
        except ValueError:
            raise ProtocolError(f"counter on {self.port}: unexpected reply to AGING: "
                                f"{reply.kind} {' '.join(w)}") from None
        lo, hi = AGING_RANGE
        if not lo <= value <= hi:
            raise ProtocolError(f"counter on {self.port}: aging {value} out of its range")
        return value

    # reading -------------------------------------------------------------------
    def read_events(self, reconnect_timeout: float = 0.0) -> list[Event]:
        """Events available now (waits at most one serial timeout, 50 ms, for more).

        A vanished port yields a LinkEvent('lost'); later calls try to reopen it and yield
        LinkEvent('reconnected') followed by the new Banner.
        """
        if self._pending:
            out, self._pending = self._pending, []
            return out
        if self.serial is None:
            return self._try_reconnect()
        return self._read_chunk()

    def _try_reconnect(self) -> list[Event]:
        for port in self._candidates():
            if self.serial_number and _serial_number(port) not in (None, self.serial_number):
                # another board plugged in where the run's was: never its passages in the file
                log.debug("counter port %s now has USB serial %s, not %s: not reopened", port,
                          _serial_number(port), self.serial_number)
                continue
            try:
                self._open_port(port)
                banner = self._await_banner()
            except (InstrumentUnreachable, InstrumentTimeout):
                self.close()
                continue
            now = self.clock()
            log.debug("counter reconnected on %s", port)
            return [LinkEvent("reconnected", port, now), banner]
        time.sleep(0.1)
        return []

    def _candidates(self) -> list[str]:
        ports = [self.port]
        if self.serial_number:
            for info in serial.tools.list_ports.comports():
                if info.serial_number == self.serial_number and info.device not in ports:
                    ports.append(info.device)
        return ports

    def _read_chunk(self) -> list[Event]:
        ser = self.serial
        if ser is None:
            return []
        try:
            n = ser.in_waiting
            data = ser.read(n if n else 1)
            if data and not n:
                data += ser.read(ser.in_waiting)
        except (serial.SerialException, OSError) as exc:
            self.close()
            self._expect = None
            log.debug("counter on %s lost: %s", self.port, exc)
            now = self.clock()
            return [*self._unconfirmed(now), LinkEvent("lost", str(exc), now)]
        if not data:
            return []
        buf = self._buf + data
        lines = buf.split(b"\n")
        self._buf = lines.pop()
        if len(self._buf) > MAX_LINE:
            lines.append(self._buf)
            self._buf = b""
        return self._parse(lines)

    def _parse(self, lines: list[bytes]) -> list[Event]:
        now = self.clock()
        out: list[Event] = []
        append = out.append
        unwrap = self._unwrap
        todo = deque(lines)
        while todo:
            line = todo.popleft().rstrip(b"\r")
            if not line:
                continue
            self.lines += 1
            payload, why = check_frame(line)
            if payload is None:
                self.corrupt += 1
                append(Corrupt(line, why, now))
                continue
            words = payload.split(b" ")
            kind = words[0]
            try:
                if kind in (b"R", b"H", b"P", b"T", b"S"):
                    seq = _ranged(words[1], 0, SEQ_MODULUS)
                    if self._held is not None:
                        held, self._held = self._held, None
                        if self._continues(held, seq, words[2]):
                            # the count from zero goes on: the counter did start again, and
                            # its banner did not come through (a reset's banner hit on the
                            # line). A new count, said so; the held line and this one then
                            # read in it (counted once: they were counted when they came)
                            unwrap.reset()
                            self._expect = None
                            b = self.banner
                            if b is not None:  # (always, once the port is open)
                                append(Banner(b.protocol, b.firmware, b.counter_hz, b.div,
                                              b.every, now, inferred=True))
                            todo.extendleft((line, held[0]))
                            self.lines -= 2
                            continue
                        # one line that no counter sent, the CRC passed by chance or a
                        # writer's: the count goes on where it was
                        self.corrupt += 1
                        append(Corrupt(held[0], "a line like the first of a new count that "
                                                "the next line did not continue", now))
                    exp = self._expect
                    lost = 0
                    if seq <= REPEAT_WINDOW and unwrap.last is not None and \
                            self._restarted(seq, words[2]):
                        # the start of a new count, or one bogus line: the next line tells
                        self._held = (line, seq, _ranged(words[2], 0, COUNTER_MODULUS))
                        continue
                    if exp is not None and seq != exp:
                        if (exp - seq) % SEQ_MODULUS <= REPEAT_WINDOW:
                            # a line already counted, again (a cable or buffer that repeats):
                            # not 65535 lines lost
                            self.corrupt += 1
                            append(Corrupt(line, f"repeated line (seq {seq} already seen)", now))
                            continue
                        lost = (seq - exp) % SEQ_MODULUS
                        self.missing += lost
                        append(Missing(exp, seq, lost, now))
                    self._expect = (seq + 1) % SEQ_MODULUS
                    # the sequence is counted before the other fields are: a line with a bad
                    # field is one corrupt line, not a corrupt line and a missing one
                    raw = _ranged(words[2], 0, COUNTER_MODULUS)
                    if unwrap.last is not None:
                        step = (raw - unwrap.last + COUNTER_MODULUS // 2) % COUNTER_MODULUS \
                            - COUNTER_MODULUS // 2
                        if not -MAX_BACKWARDS <= step <= MAX_ADVANCE * (lost + 1):
                            self.corrupt += 1
                            append(Corrupt(line, f"counter value out of sequence ({step:+d} "
                                                 "counts from the line before)", now))
                            continue
                    tick = unwrap(raw)
                    self._recent[seq] = raw
                    if kind == b"R":
                        append(Passage(seq, raw, tick, now))
                    elif kind == b"S":
                        if len(words) != 3:
                            raise ValueError
                        append(PpsEdge(seq, raw, tick, now))
                    elif kind == b"H":
                        append(Heartbeat(seq, raw, tick, _position(words[3]), now))
                    elif kind == b"T":
                        field = words[3].decode("ascii")
                        # "ERR": the sensor did not answer; anything but a signed integer is
                        # garbage, kept as an unreadable reading rather than a corrupt line
                        body = field[1:] if field[:1] in "+-" else field
                        q = int(field) if body.isdigit() and len(body) <= 20 else None
                        append(Temperature(seq, raw, tick, q, field, now))
                    else:
                        append(PositionSample(seq, raw, tick, _position(words[3]), now))
                elif kind == b"B":
                    if self._held is not None:  # a real banner: the held line was neither
                        self.corrupt += 1
                        append(Corrupt(self._held[0], "a line like the first of a new count "
                                                      "before a banner", now))
                        self._held = None
                    unwrap.reset()
                    self._expect = 0
                    b = banner_of(words[1:6], now)
                    self.banner = b
                    append(b)
                elif kind in (b"V", b"K", b"N"):
                    append(Reply(kind.decode(), tuple(w.decode() for w in words[1:]), now))
                else:
                    self.corrupt += 1
                    append(Corrupt(line, "unknown line kind", now))
            except (IndexError, ValueError, UnicodeDecodeError, OverflowError) as exc:
                self.corrupt += 1
                why = "field out of range" if isinstance(exc, _OutOfRange) else "malformed fields"
                append(Corrupt(line, why, now))
        return out

    def _unconfirmed(self, now: float, why: str = "the link was lost before the next line"
                     ) -> list[Event]:
        """The held line, if any, as a corrupt line: the link went (or the run ended) before
        the line after it could say whether it began a new count (kept, as every line
        received is)."""
        if self._held is None:
            return []
        held, self._held = self._held, None
        self.corrupt += 1
        return [Corrupt(held[0], f"a line like the first of a new count, unconfirmed: {why}",
                        now)]

    def drain(self) -> list[Event]:
        """What the driver still holds, as events, without reading: at a run's end, a line
        held until the next one says whether it begins a new count, kept as corrupt ("the
        run ended before the next line"). Empty when nothing is held."""
        return self._unconfirmed(self.clock(), "the run ended before the next line")

    @staticmethod
    def _continues(held: tuple[bytes, int, int], seq: int, word: bytes) -> bool:
        """Whether the line numbered ``seq`` with counter field ``word`` continues the count
        the ``held`` line started: a few numbers after it, its value ahead by no more than
        the lines between allow (or behind by as much as a line may be: a passage latched
        just before the heartbeat sent first)."""
        _, hseq, hraw = held
        try:
            raw = _ranged(word, 0, COUNTER_MODULUS)
        except ValueError:
            return False
        ahead = seq - hseq
        return 0 < ahead <= REPEAT_WINDOW and -MAX_BACKWARDS <= raw - hraw <= MAX_ADVANCE * ahead

    def _restarted(self, seq: int, word: bytes) -> bool:
        """Whether a line numbered ``seq`` (a low number) with counter field ``word`` is the
        start of a new count: its value is far behind the last line's, as low as a count
        from zero can be after seq + 1 lines, and not what the line of that number said (a
        cable repeating a line from the count's first seconds)."""
        try:
            raw = _ranged(word, 0, COUNTER_MODULUS)
        except ValueError:
            return False
        step = (raw - self._unwrap.last + COUNTER_MODULUS // 2) % COUNTER_MODULUS \
            - COUNTER_MODULUS // 2
        return (step < -MAX_BACKWARDS and raw <= MAX_ADVANCE * (seq + 1)
                and self._recent[seq] != raw)


class _OutOfRange(ValueError):
    """A number outside what the protocol allows for its field."""


def banner_of(words, now: float) -> Banner:
    """The banner from its five fields (protocol, firmware, counter Hz, divider, every),
    each checked against the protocol's range, whether a B line or a VERSION reply sent
    them: a count in NaN or infinite Hz is no count. ValueError (_OutOfRange) otherwise."""
    protocol, firmware, hz, div, every = words
    counter_hz = float(hz)
    if not (math.isfinite(counter_hz) and 0 < counter_hz < 1e9):
        raise _OutOfRange(hz)
    return Banner(_ranged(protocol, 0, 100), firmware.decode("ascii"), counter_hz,
                  _ranged(div, 0, INT32), _ranged(every, 0, INT32), now)


def _ranged(word: bytes, lo: int, hi: int) -> int:
    """The decimal field ``word`` as an int in [lo, hi): the protocol's range for it."""
    if len(word) > 20:
        raise _OutOfRange(word)
    value = int(word)
    if not lo <= value < hi:
        raise _OutOfRange(word)
    return value


def _position(word: bytes) -> int:
    """The encoder position field: the firmware's int32 count sent as an unsigned 32-bit
    value (docs/protocol.md), back to its signed value. At 17,800 counts a second it passes
    2^31 after 33.5 h: a week-long run's positions wrap, its heartbeats stay good lines.
    (A signed value, as older twins sent, is read too.)"""
    if word[:1] == b"-":
        return _ranged(word, -INT32, 0)
    value = _ranged(word, 0, COUNTER_MODULUS)
    return value - COUNTER_MODULUS if value >= INT32 else value


def _serial_number(port: str) -> str | None:
    """USB serial number of ``port`` if the system knows it (used to find it again)."""
    try:
        for info in serial.tools.list_ports.comports():
            if info.device == port and info.serial_number:
                return info.serial_number
    except OSError:
        return None
    return None


def list_counter_ports() -> list[str]:
    """Serial ports the system lists (candidates for the counter)."""
    return [p.device for p in serial.tools.list_ports.comports()]


# USB vendor IDs of boards that run the counter: Arduino LLC and Arduino SRL (Uno, Uno R4),
# and the WCH CH340 of most Uno clones
ARDUINO_VIDS = {0x2341: "Arduino", 0x2A03: "Arduino", 0x1A86: "CH340 (Uno clone)"}
BY_ID = "/dev/serial/by-id"


@dataclass(frozen=True)
class SerialPort:
    """A serial port as the system lists it: device, USB vendor and product IDs (None off
    USB), its description, and the stable /dev/serial/by-id link to it (None where udev
    made none)."""

    device: str
    vid: int | None
    pid: int | None
    description: str
    by_id: str | None

    @property
    def arduino(self) -> str | None:
        """The kind of board, when the USB IDs are one that runs the counter firmware."""
        return ARDUINO_VIDS.get(self.vid) if self.vid is not None else None


def serial_ports(by_id_dir: str = BY_ID) -> list[SerialPort]:
    """Every serial port with its USB IDs and by-id link; opening none of them (opening a
    Uno's port resets it)."""
    links: dict[str, str] = {}
    try:
        for name in sorted(os.listdir(by_id_dir)):
            link = os.path.join(by_id_dir, name)
            links.setdefault(os.path.realpath(link), link)
    except OSError:
        pass
    out = []
    for p in serial.tools.list_ports.comports():
        out.append(SerialPort(p.device, p.vid, p.pid, p.description or "",
                              links.get(os.path.realpath(p.device))))
    return out
