"""Firmware in the loop: the compiled counter sketch running in simavr, fed by the bench.

The harness (firmware/harness/sphbench-avr) bridges the AVR's UART to a pseudo-terminal,
so the counter driver opens it exactly as a real Uno. This twin streams the bench's
signals to the harness in AVR cycles (16 MHz): the 32768 Hz clock as rate segments (the
harness places every edge where the counter phase reaches it), the reference pulse on
ICP1, the encoder's A/B edges, the GPS receiver's 1 PPS on D2 (INT0) and the DS3231's temperature
conversions (the harness's DS3231 model on the AVR's I2C bus holds them for the firmware to
read, and reports the firmware's writes of the aging register, which the bench's RTC then
follows). It never lets the AVR run past the bench's time.
"""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path

import numpy as np

from sphbench.sim.twins.bench import COUNTS_PER_TURN, SimClock, SimulatedBench
from sphbench.sim.twins.rtc import COMPENSATION_INTERVAL_S

CPU_HZ = 16_000_000.0
PULSE_S = 20e-6  # width of the reference pulse
RECORD = np.dtype([("t", "<f8"), ("x", "<f8"), ("y", "<f8"), ("kind", "u1"), ("value", "u1"),
                   ("pad", "V6")])
K_RATE, K_REF, K_ENC, K_HORIZON, K_TEMP, K_PPS = 1, 2, 3, 4, 5, 6
PPS_PULSE_S = 20e-6  # width of a PPS pulse here (a receiver's is 1-100 ms; only the edge counts)
ROOT = Path(__file__).parents[2]  # the repository: this file is sim/twins/firmware.py


class FirmwareMissing(RuntimeError):
    """The harness or the firmware ELF is not built."""


def default_paths() -> tuple[Path, Path]:
    harness = Path(os.environ.get("SPHBENCH_AVR", ROOT / "firmware/harness/sphbench-avr"))
    elf = Path(os.environ.get("SPHBENCH_FIRMWARE_ELF", ROOT / "firmware/build-uno/firmware.elf"))
    return harness, elf


class FirmwareTwin:
    """The counter as the real firmware in simavr; ``path`` is what the driver opens."""

    def __init__(self, bench: SimulatedBench, clock: SimClock, link_dir: str | None = None,
                 harness: Path | None = None, elf: Path | None = None,
                 probe_wraps: bool = False, sensor_silent: list[tuple[float, float]] | None = None
                 ) -> None:
        h, e = default_paths()
        harness, elf = Path(harness or h), Path(elf or e)
        for p, how in ((harness, "make -C firmware/harness"), (elf, "make -C firmware")):
            if not p.exists():
                raise FirmwareMissing(f"{p} not found; build it with `{how}`")
        self.bench = bench
        self.clock = clock
        # (start, end) bench times (s) when the DS3231 answers nothing on the bus
        self.sensor_silent = list(sensor_silent or [])
        # test aid: extra reference pulses just before and after every Timer1 overflow,
        # where a capture and an overflow race
        self.probe_wraps = probe_wraps
        self.proc = subprocess.Popen([str(harness), str(elf)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, bufsize=0)
        for _ in range(20):  # simavr's ELF loader chats on stdout first
            first = self.proc.stdout.readline().decode().split()
            if first[:1] == ["PTY"] or not first:
                break
        if len(first) != 2 or first[0] != "PTY":
            raise FirmwareMissing(f"{harness} did not start: {first}")
        self.tty = first[1]
        self.link = os.path.join(link_dir, "usb-sphbench_Uno_avr-if00") if link_dir else None
        if self.link:
            os.symlink(self.tty, self.link)
        self.counting_cycle: int | None = None
        self.t_open: float | None = None
        self.epoch: int | None = None  # floor of the RTC phase when the counter started
        self._opened = threading.Event()
        self._counting = threading.Event()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._feeder = threading.Thread(target=self._feed, daemon=True)
        self._edges: list[np.ndarray] = []  # reference edge times (s) sent to the AVR
        self._resets_at: list[float] = []  # bench times of each reset
        self._starts: list[tuple[int, float, int]] = []  # (reset no., counter start, epoch)
        self._probes: list[np.ndarray] = []
        self.resets = 0
        self.closes = 0  # times the harness saw the host close the port
        self._closed = threading.Condition()
        self.injected: dict[str, int] = {}
        self.injected_ticks: dict[str, list[int]] = {}
        self._last_count: int | None = None
        self.aging_writes: list[tuple[float, int]] = []  # (bench time s, value) of each write

    @property
    def path(self) -> str:
        return self.link or self.tty

    def start(self) -> FirmwareTwin:
        self._reader.start()
        self._feeder.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        if self.link and os.path.lexists(self.link):
            os.unlink(self.link)

    def _read_stdout(self) -> None:
        for raw in self.proc.stdout:
            words = raw.decode().split()
            if words[:1] == ["OPEN"]:
                # the first opening starts the AVR; a later one resets it (DTR)
                if self.t_open is None:
                    self.t_open = self.bench.t
                self.resets += 1
                self._counting.clear()
                self._resets_at.append(self.t_open + float(words[1]) / CPU_HZ)
                self._opened.set()
            elif words[:1] == ["AGING"] and len(words) == 3:
                # the firmware wrote the DS3231's aging register: the RTC follows it
                t = self.t_open + float(words[2]) / CPU_HZ
                self.aging_writes.append((t, int(words[1])))
                self.bench.set_aging(int(words[1]), t + self.bench.params.chunk)
            elif words[:1] == ["CLOSED"]:
                with self._closed:
                    self.closes += 1
                    self._closed.notify_all()
            elif words[:1] == ["COUNTING"]:
                self.counting_cycle = int(float(words[1]) - (self._resets_at[-1] - self.t_open)
                                          * CPU_HZ)
                t = self.t_open + float(words[1]) / CPU_HZ
                self.epoch = int(np.floor(self.bench.rtc.phase(t)))
                self._starts.append((self.resets, t, self.epoch))
                self._counting.set()

    def wait_closed(self, count: int, timeout: float = 60.0) -> bool:
        """Wait until the harness has seen the port closed ``count`` times (a reopen after
        that resets the AVR, as DTR does); False on timeout."""
        with self._closed:
            return self._closed.wait_for(lambda: self.closes >= count, timeout)

    # the signals ----------------------------------------------------------------------
    def _cycles(self, t: np.ndarray) -> np.ndarray:
        return (np.asarray(t, dtype=np.float64) - self.t_open) * CPU_HZ

    def _rate_records(self, t0: float, t1: float, first: bool) -> np.ndarray:
        """Clock-rate records at t0 (if first) and at every 64 s boundary in (t0, t1]."""
        rtc = self.bench.rtc
        k0 = int(np.floor(t0 / COMPENSATION_INTERVAL_S)) + 1
        k1 = int(np.floor(t1 / COMPENSATION_INTERVAL_S))
        times = [t0] if first else []
        times += [k * COMPENSATION_INTERVAL_S for k in range(k0, k1 + 1)]
        if not times:
            return np.zeros(0, RECORD)
        times = np.array(times)
        rec = np.zeros(times.size, RECORD)
        rec["t"] = self._cycles(times)
        rate = rtc.params.nominal_hz * (1.0 + rtc._y[np.floor(times / COMPENSATION_INTERVAL_S)
                                                     .astype(int)])
        rec["x"] = CPU_HZ / (2.0 * rate)
        base = np.floor(rtc.phase(np.array([self.t_open])))[0]
        rec["y"] = 2.0 * (rtc.phase(times) - base)
        rec["kind"] = K_RATE
        return rec

    def _temperature_records(self, t0: float, t1: float, first: bool) -> np.ndarray:
        """The DS3231's conversions at every 64 s of bench time in (t0, t1] (and the one in
        force at t0 when ``first``): degrees C, NaN while the sensor is silent."""
        th = self.bench.thermometer
        k0 = int(th.conversion_index(t0)) + (0 if first else 1)
        k1 = int(th.conversion_index(t1))
        if k1 < k0:
            return np.zeros(0, RECORD)
        k = np.arange(k0, k1 + 1)
        times = np.maximum(k * COMPENSATION_INTERVAL_S, t0)
        celsius = th.converted(k)
        for a, b in self.sensor_silent:
            celsius = np.where((times >= a) & (times < b), np.nan, celsius)
        rec = np.zeros(k.size, RECORD)
        rec["t"], rec["x"], rec["kind"] = self._cycles(times), celsius, K_TEMP
        return rec

    def _probe_times(self, t0: float, t1: float) -> np.ndarray:
        """One pulse near each 16-bit wrap in (t0, t1], cycling through offsets from 1.3
        counts before to 1.3 counts after it (pulses further apart than their width)."""
        if self.epoch is None:
            return np.zeros(0)
        rtc = self.bench.rtc
        # wraps a little either side of the chunk; keep the probes that fall inside it, so no
        # pulse reaches the AVR after its time has passed
        lo = int(np.floor(rtc.phase(np.array([t0]))[0] - self.epoch)) // 65536
        hi = int(np.floor(rtc.phase(np.array([t1]))[0] - self.epoch)) // 65536 + 1
        m = np.arange(max(lo, 1), hi + 1)
        if not m.size:
            return np.zeros(0)
        offsets = np.array([-1.3, -0.7, -0.1, 0.1, 0.7, 1.3])
        times = rtc.time_of_phase(m * 65536.0 + self.epoch + offsets[m % offsets.size])
        keep = (times >= t0) & (times < t1) & (m > self._last_probe)
        if np.any(keep):
            self._last_probe = int(m[keep][-1])
        return times[keep]

    def _chunk_records(self, cr, t0: float, t1: float, first: bool) -> np.ndarray:
        grid = self.bench.params.grid
        parts = [self._rate_records(t0, t1, first), self._temperature_records(t0, t1, first)]
        pps = self.bench.pps_edges(t0, t1)
        if pps.size:
            up = np.zeros(pps.size, RECORD)
            up["t"], up["kind"], up["value"] = self._cycles(pps), K_PPS, 1
            down = up.copy()
            down["t"], down["value"] = self._cycles(pps + PPS_PULSE_S), 0
            parts += [up, down]
        ref = cr.index % grid == 0
        te = cr.t_edge[ref]
        if self.probe_wraps:
            probes = self._probe_times(self._horizon, t1)
            self._probes.append(probes)
            te = np.sort(np.concatenate([te, probes]))
        if te.size:
            up = np.zeros(te.size, RECORD)
            up["t"], up["kind"], up["value"] = self._cycles(te), K_REF, 1
            down = up.copy()
            down["t"] = self._cycles(te + PULSE_S)
            down["value"] = 0
            parts += [up, down]
        # encoder edges between grid crossings, by linear interpolation of the crank angle
        # (none where the encoder is not wired: the lines stay as the pull-ups hold them)
        if cr.index.size:
            idx = np.concatenate([[self._last_grid[0]], cr.index.astype(np.float64)])
            tt = np.concatenate([[self._last_grid[1]], cr.t_true])
            self._last_grid = (int(idx[-1]), float(tt[-1]))
            per = COUNTS_PER_TURN // grid
            c_lo, c_hi = int(np.floor(idx[0] * per)) + 1, int(np.floor(idx[-1] * per))
            counts = np.arange(c_lo, c_hi + 1)
            if counts.size and self.bench.params.encoder_wired:
                times = np.interp(counts / per, idx.astype(np.float64), tt)
                enc = np.zeros(counts.size, RECORD)
                enc["t"], enc["kind"] = self._cycles(times), K_ENC
                q = counts % 4
                enc["value"] = np.where(np.isin(q, (1, 2)), 2, 0) + np.where(np.isin(q, (2, 3)), 1, 0)
                parts.append(enc)
        rec = np.concatenate([self._held, *parts])
        rec = rec[np.argsort(rec["t"], kind="stable")]
        # the AVR may run up to the last grid crossing: every encoder edge before it is known
        self._horizon = float(self._last_grid[1]) if cr.index.size else t1
        horizon = np.zeros(1, RECORD)
        horizon["t"], horizon["kind"] = self._cycles(np.array([self._horizon])), K_HORIZON
        # the harness applies records in the order sent: one beyond the horizon (a pulse's
        # fall, a PPS edge, a 64 s boundary after the last crossing) waits for the next
        # chunk, whose encoder edges before it would otherwise reach the AVR late, together
        later = rec["t"] > horizon["t"][0]
        self._held = rec[later]
        return np.concatenate([rec[~later], horizon])

    def _feed(self) -> None:
        self._horizon = 0.0
        self._held = np.zeros(0, RECORD)
        self._last_probe = 0
        while not self._opened.wait(0.05):
            if self._stop.is_set():
                return
        # where the crank is when the Uno starts: the bench's last known grid position
        gi, gt = self.bench._grid
        self._last_grid = (float(np.interp(self.t_open, gt, gi)) if gi.size > 1 else float(gi[-1]),
                           self.t_open)
        start_count = int(np.floor(self._last_grid[0] * COUNTS_PER_TURN / self.bench.params.grid))
        q = start_count % 4
        init = np.zeros(1, RECORD)
        init["kind"], init["value"] = K_ENC, (2 if q in (1, 2) else 0) + (1 if q in (2, 3) else 0)
        if not self.bench.params.encoder_wired:
            init["value"] = 3  # A and B held high by the Uno's pull-ups
        self.proc.stdin.write(init.tobytes())
        if self.probe_wraps:
            self._counting.wait(5)  # the probes need the counter's zero
        first = True
        try:
            while not self._stop.is_set():
                t0 = self.bench.t
                cr = self.bench.advance()
                self._record_truth(cr)
                self.proc.stdin.write(self._chunk_records(cr, t0, self.bench.t, first).tobytes())
                first = False
                self.clock.wait_until(self.bench.t, self._stop)
        except (BrokenPipeError, ValueError, OSError):
            return

    def _record_truth(self, cr) -> None:
        self._edges.append(cr.t_edge[cr.index % self.bench.params.grid == 0])

    @property
    def sent_passages(self) -> list[tuple[int, int, float]]:
        """(reset number, tick, edge time) the hardware latches for every passage after the
        counter started: the RTC edges between the start and the passage."""
        if not self._counting.wait(10) or not self._edges:
            return []
        te = np.sort(np.concatenate(self._edges + self._probes))
        out = []
        for reset, start, epoch in self._starts:
            # until the next reset; the edges between a reset and its counter start are lost
            end = self._resets_at[reset] if reset < len(self._resets_at) else np.inf
            sel = te[(te > start) & (te < end)]
            ticks = np.floor(self.bench.rtc.phase(sel)).astype(np.int64) - epoch
            out += [(reset, int(c), float(t)) for c, t in zip(ticks, sel) if c > 0]
        return out
