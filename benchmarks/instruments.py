"""Instrument paths: protocol lines per second through a pty and the counter driver, SCPI
queries per second against the Keithley twin, and the simulated bench's speed-up at max.

Usage: python benchmarks/instruments.py
"""

from __future__ import annotations

import sys

# This file's name is the package's: drop its folder from the path so imports find the package.
sys.path[:] = [p for p in sys.path if not p.endswith("benchmarks")]

import os  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import tty  # noqa: E402

from sphbench.instruments.arduino_counter import ArduinoCounter  # noqa: E402
from sphbench.instruments.counter_protocol import Passage  # noqa: E402
from sphbench.instruments.keithley2460 import Keithley2460  # noqa: E402
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench  # noqa: E402
from sphbench.sim.twins.counter import CounterTwin, frame  # noqa: E402
from sphbench.sim.twins.keithley import KeithleyTwin  # noqa: E402


def driver_lines_per_second(n: int = 500_000) -> float:
    """A writer thread streams pre-framed protocol lines into a pty; the driver parses them."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    os.close(slave)
    banner = frame("B 1 1.0.0 32768 0 64")
    body = b"".join(frame(f"R {j % 65536} {7546 * j}") for j in range(n))

    def writer() -> None:
        time.sleep(0.2)
        os.write(master, banner)
        view = memoryview(body)
        while view:
            k = os.write(master, view[:65536])
            view = view[k:]

    c = ArduinoCounter(path)
    th = threading.Thread(target=writer, daemon=True)
    th.start()
    c.open()
    got, t0 = 0, time.perf_counter()
    while got < n:
        got += sum(isinstance(e, Passage) for e in c.read_events())
    wall = time.perf_counter() - t0
    c.close()
    os.close(master)
    return n / wall


def scpi_queries_per_second(n: int = 3000) -> float:
    tw = KeithleyTwin(SimulatedBench()).start()
    try:
        with Keithley2460(tw.resource) as k:
            t0 = time.perf_counter()
            for _ in range(n):
                k.query(":SOUR:CURR?")
            return n / (time.perf_counter() - t0)
    finally:
        tw.stop()


def bench_speedup(seconds: float = 10.0) -> tuple[float, float]:
    bench = SimulatedBench(BenchParams(boot_delay=0.0), seed=1)
    bench.set_drive(0.08, 2.0, True)
    tw = CounterTwin(bench, SimClock(None)).start()
    try:
        with ArduinoCounter(tw.path) as c:
            t0 = time.perf_counter()
            lines = 0
            while time.perf_counter() - t0 < seconds:
                lines += len(c.read_events())
            wall = time.perf_counter() - t0
        return bench.t / wall, lines / wall
    finally:
        tw.stop()


def main() -> None:
    print(f"counter protocol through pty + driver: {driver_lines_per_second():,.0f} lines/s "
          "(target >= 100,000)")
    print(f"SCPI queries against the Keithley twin (pyvisa-py): {scpi_queries_per_second():,.0f}"
          " queries/s")
    speed, lines = bench_speedup()
    print(f"simulated bench at --speed max, read through the driver: {speed:,.0f} x real time "
          f"({lines:,.0f} lines/s)")


if __name__ == "__main__":
    main()
