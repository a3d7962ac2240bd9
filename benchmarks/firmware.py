"""Firmware in the loop: simulated AVR seconds per wall second, the compiled sketch in
simavr fed by the simulated bench and read through the real counter driver.

Usage: python benchmarks/firmware.py [--seconds 120]
"""

from __future__ import annotations

import sys

# benchmarks/instruments.py would shadow the package: drop this folder from the path
sys.path[:] = [p for p in sys.path if not p.endswith("benchmarks")]

import argparse  # noqa: E402
import time  # noqa: E402

from sphbench.instruments.arduino_counter import ArduinoCounter  # noqa: E402
from sphbench.instruments.counter_protocol import Heartbeat, Passage  # noqa: E402
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench  # noqa: E402
from sphbench.sim.twins.firmware import FirmwareTwin  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds")
    a = ap.parse_args()
    bench = SimulatedBench(BenchParams(boot_delay=0.0), seed=1)
    bench.set_drive(0.08, 2.0, True)
    twin = FirmwareTwin(bench, SimClock(None)).start()
    try:
        with ArduinoCounter(twin.path, banner_timeout=10) as c:
            t0 = time.perf_counter()
            passages = 0
            last = 0
            while last < a.seconds * 32768:
                for e in c.read_events():
                    if isinstance(e, Passage):
                        passages += 1
                    elif isinstance(e, Heartbeat):
                        last = e.tick
            wall = time.perf_counter() - t0
    finally:
        twin.stop()
    sim_s = last / 32768
    print(f"firmware in simavr: {sim_s:.0f} simulated AVR seconds in {wall:.1f} s wall = "
          f"{sim_s / wall:.1f} x real time ({passages} passages, with encoder edges at "
          f"{4096 * 4.34:.0f} per second)")


if __name__ == "__main__":
    main()
