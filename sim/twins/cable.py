"""The cable between the simulated Uno and the host: what a USB serial line does to the
lines the firmware sends, apart from the Uno's own behaviour (sim/twins/counter.py).

Line faults (rates per line): a line dropped, one byte changed, cut short, or its checksum
wrong; bursts (at bench times): 300 random bytes of noise, or CRC-valid lines no counter
sends (a passage whose counter overflows, a heartbeat at 4294967295, the last line again),
as a hostile or broken device on the same port would. Each injection is counted in
``injected`` by kind, so tests compare what arrived with what was sent.
"""

from __future__ import annotations

import numpy as np


def with_bad_crc(line: bytes) -> bytes:
    """``line`` (a framed protocol line) with a checksum that does not match it."""
    crc = line[-5:-1]
    return line[:-5] + (b"0000" if crc != b"0000" else b"FFFF") + b"\n"


class NoisyCable:
    """The line faults of ``faults`` (a CounterFaults), drawn from ``rng``."""

    def __init__(self, faults, rng: np.random.Generator, injected: dict[str, int]) -> None:
        self.faults = faults
        self.rng = rng
        self.injected = injected

    def _count(self, kind: str, n: int = 1) -> None:
        self.injected[kind] = self.injected.get(kind, 0) + n

    @property
    def active(self) -> bool:
        """True when any per-line fault has a rate (else lines pass untouched, cheaply)."""
        f = self.faults
        return bool(f.garble_rate or f.truncate_rate or f.bad_crc_rate or f.drop_rate)

    def transmit(self, line: bytes) -> tuple[bytes, bool]:
        """The line as it arrives and whether it arrives intact."""
        f = self.faults
        if not self.active:
            return line, True
        u = self.rng.random()
        kind = None
        if u < f.drop_rate:
            kind, out = "drop", b""
        elif (u := u - f.drop_rate) < f.garble_rate:
            b = bytearray(line)
            j = int(self.rng.integers(0, len(b) - 1))
            new = int(self.rng.integers(0x20, 0x7F))
            b[j] = new if new != b[j] else (new + 1 - 0x20) % 0x5F + 0x20
            kind, out = "garble", bytes(b)
        elif (u := u - f.garble_rate) < f.truncate_rate:
            kind, out = "truncate", line[: int(self.rng.integers(1, len(line) - 1))] + b"\n"
        elif u - f.truncate_rate < f.bad_crc_rate:
            kind, out = "badcrc", with_bad_crc(line)
        if kind is None:
            return line, True
        self._count(kind)
        return out, False

    def bursts(self, t: float, seq_line, last_line: bytes | None) -> bytes:
        """What the cable adds of its own at bench time ``t`` (s): noise bursts and hostile
        lines now due (each once). ``seq_line(kind, fields)`` frames a line with the next
        sequence number, as the firmware would; ``last_line`` is the last line sent."""
        f = self.faults
        out = b""
        if f.noise_burst_at and t >= f.noise_burst_at[0]:
            f.noise_burst_at.pop(0)
            out += bytes(self.rng.integers(0, 256, 300, dtype=np.uint8)) + b"\n"
        if f.hostile_at and t >= f.hostile_at[0]:
            f.hostile_at.pop(0)
            self._count("hostile", 3)
            lines = seq_line("R", "99999999999999999999999") + seq_line("H", "4294967295 0")
            out += lines + (last_line or lines[-20:])
        return out
