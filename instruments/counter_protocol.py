"""Counter protocol v3 (docs/protocol.md): line framing and parsing, host side.

Each device line is ``PAYLOAD*CCCC\\n`` with CCCC the CRC-16/XMODEM of PAYLOAD in
uppercase hex. Payload kinds: ``B`` banner, ``R`` reference passage, ``H`` heartbeat,
``P`` position sample, ``T`` temperature reading (v2), ``S`` a pulse of the 1 PPS
reference (v3), ``V`` version reply, ``K`` acknowledgement, ``N`` refusal. v2 added only the
``T`` line and v3 only the ``S`` line (and the AGING command), so the host reads v1 and v2
firmware (which send neither) unchanged.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass

PROTOCOL_VERSION = 3
SUPPORTED_PROTOCOLS = (1, 2, 3)  # the versions this host reads (v1 lacks temperature lines,
# v1 and v2 the PPS input)
AGING_RANGE = (-128, 127)  # the DS3231's aging offset register 0x10, a signed byte (LSB)
TEMPERATURE_LSB_C = 0.25  # the DS3231's register resolution (degrees C)
TEMPERATURE_VALID_C = (-40.0, 85.0)  # its rated range: a reading outside is garbage
SEQ_MODULUS = 1 << 16
COUNTER_MODULUS = 1 << 32


@dataclass(frozen=True, slots=True)
class Banner:
    """Sent after every reset: protocol and firmware versions, counter frequency (Hz),
    position-sample division and turn interval. ``inferred``: no banner line came through;
    the driver saw the count start again from zero (the fields are the last banner's)."""

    protocol: int
    firmware: str
    counter_hz: float
    div: int
    every: int
    host_time: float
    inferred: bool = False


@dataclass(frozen=True, slots=True)
class Passage:
    """A reference passage: line sequence number, 32-bit latched counter, unwrapped tick."""

    seq: int
    raw: int
    tick: int
    host_time: float


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """About once a second (every 32768 counts): counter and encoder position (counts)."""

    seq: int
    raw: int
    tick: int
    position: int
    host_time: float


@dataclass(frozen=True, slots=True)
class PositionSample:
    """The counter latched when the encoder position crossed a division of a turn."""

    seq: int
    raw: int
    tick: int
    position: int
    host_time: float


@dataclass(frozen=True, slots=True)
class Temperature:
    """The DS3231's temperature, read after its 64 s conversion (protocol v2): line sequence
    number, 32-bit counter and unwrapped tick of the reading, the register in quarter
    degrees C (None when the sensor did not answer) and the field as sent."""

    seq: int
    raw: int
    tick: int
    quarter_c: int | None
    text: str
    host_time: float

    @property
    def celsius(self) -> float:
        """The reading in degrees C; NaN for a sensor that did not answer."""
        return float("nan") if self.quarter_c is None else self.quarter_c * TEMPERATURE_LSB_C

    @property
    def valid(self) -> bool:
        """A reading within the sensor's rated range."""
        lo, hi = TEMPERATURE_VALID_C
        return self.quarter_c is not None and lo <= self.celsius <= hi


@dataclass(frozen=True, slots=True)
class PpsEdge:
    """A rising edge of the 1 PPS reference on D2 (INT0; protocol v3): line sequence number, the
    32-bit counter latched in its pin-change interrupt, and the unwrapped tick."""

    seq: int
    raw: int
    tick: int
    host_time: float


@dataclass(frozen=True, slots=True)
class Reply:
    """A reply to a host command (kinds V, K, N) with its words."""

    kind: str
    words: tuple[str, ...]
    host_time: float


@dataclass(frozen=True, slots=True)
class Corrupt:
    """A line that failed framing or its integrity check; kept, never dropped silently."""

    line: bytes
    reason: str
    host_time: float


@dataclass(frozen=True, slots=True)
class Missing:
    """Sequence numbers skipped: ``count`` lines lost before ``seq``."""

    expected: int
    seq: int
    count: int
    host_time: float


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """The port vanished, or came back (``what`` is 'lost' or 'reconnected')."""

    what: str
    detail: str
    host_time: float


def crc16(data: bytes) -> int:
    """CRC-16/XMODEM (poly 0x1021, init 0), the firmware's _crc_xmodem_update."""
    return binascii.crc_hqx(data, 0)


def check_frame(line: bytes) -> tuple[bytes | None, str]:
    """The payload of a framed line (without LF), or None and the reason it is bad."""
    star = line.rfind(b"*")
    if star < 0 or len(line) - star != 5:
        return None, "no checksum"
    digits = line[star + 1 :]
    if digits.strip(b"0123456789ABCDEF"):  # uppercase only: 'a' for 'A' is a changed byte
        return None, "bad checksum digits"
    want = int(digits, 16)
    payload = line[:star]
    if binascii.crc_hqx(payload, 0) != want:
        return None, "checksum mismatch"
    return payload, ""


class Unwrapper:
    """Extends the 32-bit counter to 64 bits across wraps (one per 36.4 h at 32768 Hz)."""

    def __init__(self) -> None:
        self.offset = 0
        self.last: int | None = None

    def reset(self) -> None:
        self.offset, self.last = 0, None

    def __call__(self, raw: int) -> int:
        last = self.last
        if last is not None and raw < last and last - raw > COUNTER_MODULUS // 2:
            self.offset += COUNTER_MODULUS
        self.last = raw
        return raw + self.offset
