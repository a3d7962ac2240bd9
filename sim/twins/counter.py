"""The Arduino Uno counter twin: protocol v3 (docs/protocol.md) on a pseudo-terminal.

The twin behaves as the firmware does: opening the port resets it (banner, counter from
zero), it streams reference passages, heartbeats (every 32768 counts), position samples
latched by the simulated RTC, the DS3231's temperature (every 64 heartbeats) and the GPS
receiver's pulses (``S`` lines, latched through the same RTC phase), and answers VERSION,
CONFIG POS, START, STOP and AGING (the DS3231's aging register). A closed
port (no process holds the slave side) is seen as POLLHUP on the master. What the line
does to the lines (dropped, garbled, noise, hostile lines) is the cable's
(``sim/twins/cable.py``); resets, missed and double pulses, a blocked crank and a silent
sensor are the Uno's and the bench's, here.
"""

from __future__ import annotations

import binascii
import errno
import logging
import math
import os
import threading
import tty
from array import array
from dataclasses import dataclass, field

import numpy as np

from sphbench.ground.quantities import HEARTBEAT_COUNTS, TEMPERATURE_COUNTS
from sphbench.sim.twins.bench import COUNTS_PER_TURN, SimClock, SimulatedBench
from sphbench.sim.twins.cable import NoisyCable, with_bad_crc
from sphbench.sim.twins.ttywatch import PortWatch

log = logging.getLogger(__name__)

PROTOCOL_VERSION = 3
FIRMWARE_VERSION = "1.2.0"
HEARTBEAT_TICKS = HEARTBEAT_COUNTS  # the protocol's (sphbench.ground.quantities)
TEMPERATURE_TICKS = TEMPERATURE_COUNTS  # the firmware reads the DS3231 every 64 s of counts
DEFAULT_DIV, DEFAULT_EVERY = 1, 64  # position samples after a reset (as the firmware)
MAX_COMMAND = 31  # characters of a command line the firmware keeps; longer ones are refused


def frame(payload: str) -> bytes:
    """One protocol line: payload, '*', CRC-16/XMODEM of the payload in 4 hex digits, LF."""
    data = payload.encode("ascii")
    return data + b"*%04X\n" % binascii.crc_hqx(data, 0)


@dataclass
class CounterFaults:
    """Line-level faults the twin can inject (rates are per line, times in sim seconds)."""

    garble_rate: float = 0.0
    truncate_rate: float = 0.0
    bad_crc_rate: float = 0.0
    drop_rate: float = 0.0
    noise_burst_at: list[float] = field(default_factory=list)
    reset_at: list[float] = field(default_factory=list)
    miss_rate: float = 0.0  # reference pulses the encoder never gives (per passage)
    double_rate: float = 0.0  # reference pulses that trigger twice (per passage)
    unplug_at: list[float] = field(default_factory=list)  # sim times the cable is pulled
    unplug_wall_s: float = 1.0  # how long it stays out (wall seconds)
    vanish_at: list[float] = field(default_factory=list)  # sim times the cable goes for good
    block_at: list[float] = field(default_factory=list)  # sim times the crank is blocked
    block_s: float = 20.0  # how long it stays blocked (sim seconds)
    sensor_silent_at: list[float] = field(default_factory=list)  # the DS3231 stops answering
    sensor_silent_s: float = 600.0  # for this long (sim seconds)
    sensor_garbage_rate: float = 0.0  # readings that come back as garbage (per reading)
    # sim times a hostile cable sends CRC-valid lines no counter sends: a passage whose
    # counter overflows 64 bits, a heartbeat at 4294967295, the last line twice
    hostile_at: list[float] = field(default_factory=list)
    # the GPS receiver (the bench's, seen by every counter twin): sim times its pulses stop
    # for pps_lost_s, and times of one edge moved by pps.jump_s (a receiver glitch)
    pps_lost_at: list[float] = field(default_factory=list)
    pps_lost_s: float = 600.0
    pps_jump_at: list[float] = field(default_factory=list)
    # resets (1 = the first, at the port's opening) whose banner arrives with a bad CRC:
    # the host gets no banner (at opening it asks VERSION; mid-run it must see the restart)
    bad_banners: list[int] = field(default_factory=list)


class CounterTwin:
    """A simulated Uno behind a pty; ``path`` is what the driver opens."""

    def __init__(self, bench: SimulatedBench, clock: SimClock, counter_preset: int = 0,
                 faults: CounterFaults | None = None, seed: int = 0,
                 link_dir: str | None = None, counter_start_s: float = 0.0,
                 read_ahead: bool = False, hold_until_driven: bool = False) -> None:
        self.bench = bench
        # the bench's time stands (after the banner, commands still answered) until its
        # drive is first switched on: a host that checks the counter before it drives the
        # motor then finds the same bench whatever its own timing (docs/simulator.md)
        self.hold_until_driven = hold_until_driven
        self.clock = clock
        self.preset = counter_preset  # sim-only: start the counter near a wrap for tests
        # the firmware starts Timer1 this long after reset (its boot); 0 = at reset
        self.counter_start_s = counter_start_s
        self._pos_zero: int | None = None
        self._t_start = 0.0
        self.faults = faults or CounterFaults()
        self._rng = np.random.default_rng([seed, 0xC0])
        self._io = threading.Lock()
        self._vanished = False
        self._unplugging = threading.Event()
        self.link = os.path.join(link_dir, "usb-sphbench_Uno_twin_SPHB0001-if00") if link_dir else None
        self._open_pty()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="counter-twin", daemon=True)
        self.div = DEFAULT_DIV  # position samples per turn (0 = off)
        self.every = DEFAULT_EVERY  # sample one turn in this many
        self.running = True
        self.resets = 0
        self.lines_sent = 0
        # what was sent intact, as compact columns: a week of passages in tens of megabytes
        self._sent_reset = array("q")
        self._sent_tick = array("q")
        self._sent_edge = array("d")
        self.produced_passages = 0
        self.injected: dict[str, int] = {}
        self.cable = NoisyCable(self.faults, self._rng, self.injected)  # the line's own faults
        self.injected_ticks: dict[str, list[int]] = {}  # counter values of miss/double faults
        self._epoch_phase = 0.0
        self._seq = 0
        self._last_line: bytes | None = None  # the last line sent (a hostile cable repeats it)
        self._cmd = b""
        self._next_hb = HEARTBEAT_TICKS
        self._opened = False
        # False: the next chunk waits until the host has read the last one (a command then
        # acts within a chunk of the last tick it read); True: until it has read the one
        # before, so that the bench computes while the host reads (a run at one current)
        self.read_ahead = read_ahead
        self._last_chunk = 0  # bytes of the last chunk written

    def _open_pty(self) -> None:
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.tty = os.ttyname(slave)
        # the twin keeps the slave side: through it the kernel tells of every opening,
        # closing and read by the host, and how much the host has not read yet
        self.watch = PortWatch(slave, self.tty)
        os.set_blocking(self.master, False)
        if self.link:
            tmp = self.link + ".new"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.tty, tmp)
            os.replace(tmp, self.link)

    @property
    def path(self) -> str:
        """What a driver opens: the by-id style link if there is one, else the pty."""
        return self.link or self.tty

    def vanish(self) -> None:
        """Unplug: the pty disappears (the driver's reads fail), the link goes away."""
        self._unplugging.set()  # a write waiting for a reader must give up the port
        with self._io:
            self._unplugging.clear()
            self._vanished = True
            if self.link and os.path.lexists(self.link):
                os.unlink(self.link)
            self._close_pty()

    def _close_pty(self) -> None:
        os.close(self.master)
        self.watch.close()

    def _unplug(self, forever: bool = False) -> None:
        """Called with the I/O lock held: vanish now, come back after unplug_wall_s."""
        self._vanished = True
        if self.link and os.path.lexists(self.link):
            os.unlink(self.link)
        self._close_pty()
        if forever:
            return
        timer = threading.Timer(self.faults.unplug_wall_s, self.reappear)
        timer.daemon = True
        timer.start()

    def reappear(self) -> None:
        """Plug back in: a new pty (likely another /dev/pts number), the link follows it."""
        with self._io:
            if self._stop.is_set() or not self._vanished:
                return
            self._open_pty()
            self._vanished = False

    # lifecycle ---------------------------------------------------------------
    def start(self) -> CounterTwin:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:  # (a twin never started has no thread to wait)
            self._thread.join(timeout=30)
        if self._thread.is_alive():
            # closing its descriptors under a running thread would hand their numbers to the
            # next pty opened in this process; leave them to the process's end instead
            log.warning("counter twin did not stop within 30 s; its pty stays open")
            return
        if not self._vanished:
            try:
                self._close_pty()
            except OSError:
                pass
        if self.link and os.path.lexists(self.link):
            os.unlink(self.link)

    # helpers -----------------------------------------------------------------
    def _port_events(self) -> None:
        """Take in what the host did to the port: a closing drops what it had not read (a
        USB port keeps nothing while closed); an opening asks for a reset (DTR)."""
        events = self.watch.poll()
        if "close" in events:
            self.watch.discard()
        if "open" in events:
            self._opened = True


    def _write(self, data: bytes) -> bool:
        """Write all of ``data``; False when the port closed meanwhile."""
        view = memoryview(data)
        while view:
            if self._stop.is_set() or self._unplugging.is_set():
                return False
            try:
                n = os.write(self.master, view)
                view = view[n:]
            except BlockingIOError:
                self.watch.wait(0.05)
                self._port_events()
                if not self.watch.is_open or self._opened:
                    return False
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EBADF):
                    return False
                raise
        return True

    def _line(self, payload: str) -> bytes:
        return frame(payload)

    def _seq_line(self, kind: str, fields: str) -> bytes:
        s = self._seq
        self._seq = (self._seq + 1) & 0xFFFF
        return self._line(f"{kind} {s} {fields}")

    def _reset(self) -> bytes:
        """Uno reset: counter and sequence from zero, banner after the boot delay."""
        self._stop.wait(self.bench.params.boot_delay)
        with self.bench.lock:
            self._t_start = self.bench.t + self.counter_start_s
            self._epoch_phase = float(np.floor(self.bench.rtc.phase(self._t_start))) - self.preset
            self._pos_zero = None
        self._seq = 0
        self.div, self.every = DEFAULT_DIV, DEFAULT_EVERY  # a reset forgets CONFIG POS
        # the first multiple of 32768 counts after the start value (0, or a test's preset)
        self._next_hb = (self.preset // HEARTBEAT_TICKS + 1) * HEARTBEAT_TICKS
        self.running = True
        self.resets += 1
        # an LF first, as the firmware does: a half line left from before cannot eat the banner
        banner = self._line(f"B {PROTOCOL_VERSION} {FIRMWARE_VERSION} 32768 {self.div} "
                            f"{self.every}")
        if self.resets in self.faults.bad_banners:
            self.injected["bad-banner"] = self.injected.get("bad-banner", 0) + 1
            banner = with_bad_crc(banner)
        return b"\n" + banner

    def _commands(self) -> bytes:
        try:
            data = os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""
        self._cmd += data
        out = b""
        while b"\n" in self._cmd:
            raw, self._cmd = self._cmd.split(b"\n", 1)
            raw = raw.rstrip(b"\r")
            if len(raw) > MAX_COMMAND:
                out += self._line("N line-too-long")
                continue
            words = raw.strip().decode("ascii", "replace").split()
            if not words:
                continue
            cmd = words[0].upper()
            if cmd == "VERSION":
                out += self._line(f"V {PROTOCOL_VERSION} {FIRMWARE_VERSION} 32768 {self.div} "
                                  f"{self.every} {int(self.running)}")
            elif cmd == "START":
                self.running = True
                out += self._line("K START")
            elif cmd == "STOP":
                self.running = False
                out += self._line("K STOP")
            elif cmd == "AGING" and len(words) <= 2:
                out += self._aging(words[1:])
            elif cmd == "CONFIG" and len(words) == 4 and words[1].upper() == "POS":
                if not (words[2].isdigit() and words[3].isdigit()):
                    out += self._line("N CONFIG bad-number")
                    continue
                div, every = int(words[2]), int(words[3])
                grid = self.bench.params.grid
                # the firmware takes any division of 4096 up to 64; the twin computes `grid`
                # crossings a turn (--set grid=64 for the finest)
                if div > 64 or not 1 <= every <= 65535 or (div and grid % div):
                    out += self._line("N CONFIG bad-division")
                else:
                    self.div, self.every = div, every
                    out += self._line(f"K CONFIG POS {div} {every}")
            else:
                out += self._line("N unknown-command")
        return out

    def _aging(self, args: list[str]) -> bytes:
        """AGING [value]: read or write the DS3231's aging register over I2C, as the
        firmware does (a silent sensor is a bus that does not answer)."""
        value = None
        if args:
            text = args[0]
            body = text[1:] if text[:1] == "-" else text
            if not body.isdigit() or len(body) > 4 or not -128 <= int(text) <= 127:
                return self._line("N AGING bad-number")
            value = int(text)
        f = self.faults
        t = self.bench.t
        if any(a <= t < a + f.sensor_silent_s for a in f.sensor_silent_at):
            return self._line("N AGING i2c-error")
        if value is not None:
            self.bench.set_aging(value)
        return self._line(f"K AGING {self.bench.rtc.aging}")

    def _chunk_lines(self) -> bytes:
        """Advance the bench one chunk and format what the firmware would send."""
        bench = self.bench
        t_prev = bench.t
        cr = bench.advance()
        grid = bench.params.grid
        parts: list[tuple[float, str, str, int]] = []
        if self.running:
            # the bench latched every crossing already: the twin's counter is the same count
            # from its own zero (epoch_phase is a whole number of ticks)
            counter = cr.tick - int(self._epoch_phase)
            turn, sub = cr.index // grid, cr.index % grid
            valid = (counter >= 0) & (cr.t_edge > self._t_start)
            if self._pos_zero is None:
                # the firmware's position count starts at zero when it starts counting
                self._pos_zero = bench.encoder_count(self._t_start)
            ref = valid & (sub == 0)
            f = self.faults
            if not (f.miss_rate or f.double_rate):
                parts = [(t, "R", str(c & 0xFFFFFFFF), c)
                         for t, c in zip(cr.t_edge[ref].tolist(), counter[ref].tolist())]
            else:
                for t, c in zip(cr.t_edge[ref].tolist(), counter[ref].tolist()):
                    if f.miss_rate and self._rng.random() < f.miss_rate:
                        self.injected["miss"] = self.injected.get("miss", 0) + 1
                        self.injected_ticks.setdefault("miss", []).append(c)
                        continue
                    parts.append((t, "R", str(c & 0xFFFFFFFF), c))
                    if f.double_rate and self._rng.random() < f.double_rate:
                        self.injected["double"] = self.injected.get("double", 0) + 1
                        c2 = c + 16  # a bounce half a millisecond later
                        self.injected_ticks.setdefault("double", []).append(c2)
                        parts.append((t + 16 / 32768, "R", str(c2 & 0xFFFFFFFF), c2))
            if self.div and bench.params.encoder_wired:
                sample = valid & (turn % self.every == 0) & ((sub * self.div) % grid == 0)
                for t, c, k in zip(cr.t_edge[sample].tolist(), counter[sample].tolist(),
                                   cr.index[sample].tolist()):
                    pos = (k * COUNTS_PER_TURN // grid - self._pos_zero) & 0xFFFFFFFF
                    parts.append((t, "P", f"{c & 0xFFFFFFFF} {pos}", 0))
            # the GPS receiver's pulses, latched by the same counter (INT0, D2)
            te = bench.pps_edges(max(t_prev, self._t_start), bench.t)
            if te.size:
                pc = np.floor(bench.rtc.phase(te)).astype(np.int64) - int(self._epoch_phase)
                parts += [(t, "S", str(c & 0xFFFFFFFF), 0)
                          for t, c in zip(te.tolist(), pc.tolist()) if c >= 0]
            # heartbeats at every multiple of 32768 counts inside the chunk
            top = math.floor(bench.rtc.phase_at(bench.t) - self._epoch_phase)
            if self._next_hb <= top:
                hb = np.arange(self._next_hb, top + 1, HEARTBEAT_TICKS, dtype=np.int64)
                th = bench.rtc.time_of_phase(hb + self._epoch_phase)
                pos = ((bench.encoder_counts(th) - self._pos_zero) & 0xFFFFFFFF
                       if bench.params.encoder_wired else np.zeros(hb.size, dtype=np.int64))
                for n, t, q in zip(hb.tolist(), th.tolist(), pos.tolist()):
                    parts.append((t, "H", f"{n & 0xFFFFFFFF} {q}", 0))
                    if n % TEMPERATURE_TICKS == 0:
                        # read in the firmware's loop right after this heartbeat's line
                        parts.append((math.nextafter(t, math.inf), "T",
                                      f"{n & 0xFFFFFFFF} {self._temperature(t)}", 0))
                self._next_hb = int(hb[-1]) + HEARTBEAT_TICKS
        parts.sort(key=lambda x: x[0])
        out = []
        plain = not self.cable.active
        for t, kind, fields, c64 in parts:
            line = self._seq_line(kind, fields)
            intact = True
            if not plain:
                line, intact = self.cable.transmit(line)
            out.append(line)
            if kind == "R":
                self.produced_passages += 1
                if intact:
                    self._sent_reset.append(self.resets)
                    self._sent_tick.append(c64)
                    self._sent_edge.append(t)
        self.lines_sent += len(out)
        return b"".join(out)

    def _temperature(self, t: float) -> str:
        """The temperature field the firmware sends for a read at bench time ``t`` (s): the
        register in quarter degrees, ``ERR`` when the sensor does not answer."""
        f = self.faults
        while f.sensor_silent_at and t >= f.sensor_silent_at[0] + f.sensor_silent_s:
            f.sensor_silent_at.pop(0)
        if f.sensor_silent_at and t >= f.sensor_silent_at[0]:
            self.injected["sensor-silent"] = self.injected.get("sensor-silent", 0) + 1
            return "ERR"
        if f.sensor_garbage_rate and self._rng.random() < f.sensor_garbage_rate:
            # a bus that floats reads all ones: 0xFFFF as the firmware sends it
            self.injected["sensor-garbage"] = self.injected.get("sensor-garbage", 0) + 1
            return "65535"
        return str(self.bench.temperature_register(t))

    @property
    def sent_passages(self) -> list[tuple[int, int, float]]:
        """(reset number, tick, edge time s) of every passage sent intact."""
        return list(zip(self._sent_reset, self._sent_tick, self._sent_edge))

    # main loop ---------------------------------------------------------------
    def _run(self) -> None:
        was_open = False
        while not self._stop.is_set():
            if self._unplugging.is_set():  # let vanish() take the port first
                self._stop.wait(0.001)
                continue
            with self._io:
                if self._vanished:
                    was_open = False
                    gone = True
                else:
                    gone = False
                    was_open = self._step(was_open)
            if gone:
                self._stop.wait(0.01)

    def _step(self, was_open: bool) -> bool:
        """One turn of the firmware's loop; returns whether the port is (still) open."""
        self._port_events()
        if not self.watch.is_open:
            self.watch.wait(0.01)
            return False
        if not was_open or self._opened:
            self._opened = False
            self.watch.discard()
            if not self._write(self._reset()):
                return False
        f = self.faults
        if f.unplug_at and self.bench.t >= f.unplug_at[0]:
            f.unplug_at.pop(0)
            self.injected["unplug"] = self.injected.get("unplug", 0) + 1
            self._unplug()
            return False
        if f.vanish_at and self.bench.t >= f.vanish_at[0]:
            f.vanish_at.pop(0)
            self.injected["vanish"] = self.injected.get("vanish", 0) + 1
            self._unplug(forever=True)
            return False
        if f.block_at and self.bench.t >= f.block_at[0]:
            f.block_at.pop(0)
            self.injected["block"] = self.injected.get("block", 0) + 1
            self.bench.block_until(self.bench.t + f.block_s)
        if f.reset_at and self.bench.t >= f.reset_at[0]:
            f.reset_at.pop(0)
            if not self._write(self._reset()):
                return False
        burst = self.cable.bursts(self.bench.t, self._seq_line, self._last_line)
        if burst and not self._write(burst):
            return False
        reply = self._commands()
        if reply and not self._write(reply):
            return False
        if self.hold_until_driven and not self.bench.driven:
            self.watch.wait(0.01)  # (a command wakes it)
            return True
        if self.watch.unread() > (self._last_chunk if self.read_ahead else 0):
            # a USB link holds a few lines, not seconds of them: the next chunk waits until
            # the host has read this one, so a command it sends acts within a chunk of the
            # last tick it read (and a drive change lands where the host thinks it does)
            self.watch.wait(0.05)
            return True
        delay = self.clock.delay_until(self.bench.t)
        if delay > 0:
            # wait for the chunk's time, but wake for a command: a Uno answers in
            # milliseconds, not at the next half second
            self.watch.wait(min(delay, 0.05))
            return True
        data = self._chunk_lines()
        self._last_chunk = len(data)
        if data:
            self._last_line = data[data.rstrip(b"\n").rfind(b"\n") + 1:]
        return self._write(data)
