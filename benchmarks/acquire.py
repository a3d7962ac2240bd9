"""A simulated 24-hour run at --speed max, end to end through the real drivers and
transports: wall time, events written against events the bench produced, peak memory and
the writer's CPU time per event; then where the time goes, each stage run alone on the
same day: start and stop, the bench's integration, the counter twin's lines, and the host
(driver, engine and run file) reading those lines from a pty as fast as it can.

Usage: python benchmarks/acquire.py [--hours 24] [--no-breakdown]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

import h5py
import numpy as np

from sphbench.acquisition import RunEngine
from sphbench.acquisition.sinks import RunFileSink
from sphbench.ground.plan import constant_plan
from sphbench.instruments.arduino_counter import ArduinoCounter
from sphbench.runfile import RunWriter
from sphbench.sim.twins.bench import BenchParams, SimClock, SimulatedBench
from sphbench.sim.twins.counter import CounterTwin
from sphbench.sim.twins.ttywatch import PortWatch


def produced_ticks(last_tick: int, flat: dict, seed: int = 0) -> np.ndarray:
    """Every passage the bench produces up to counter value ``last_tick``, for the run's own
    parameters ``flat`` (its sim_params: the chunk at --speed max is not the default's),
    seed and drive."""
    params = BenchParams().with_overrides({k: str(v) for k, v in flat.items()})
    b = SimulatedBench(params, seed)
    b.set_drive(0.08, 2.0, True)
    while b.rtc.phase(b.t) <= last_tick + 32768:
        b.advance()
    gt = b.ground_truth()
    ticks = np.floor(b.rtc.phase(gt[:, 1])).astype(np.int64)
    return ticks[ticks <= last_tick]


def acquire(hours: float, path: Path) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "sphbench.cli", "acquire", "--sim", "--speed",
                        "max", "--hours", str(hours), "-o", str(path), "--quiet"],
                       capture_output=True, text=True)
    if r.returncode:
        sys.exit(r.stderr)
    return time.perf_counter() - t0, r


def twin_stream(flat: dict, hours: float) -> tuple[float, float, bytes, bytes]:
    """The bench's integration time (s), the twin's formatting time (s), the banner and
    every line the counter twin sends over ``hours``, without a host."""
    params = BenchParams().with_overrides({k: str(v) for k, v in flat.items()})
    bench = SimulatedBench(params, 0)
    bench.set_drive(0.08, 2.0, True)
    twin = CounterTwin(bench, SimClock(None))
    banner = twin._reset()
    advance, spent = bench.advance, [0.0]

    def timed_advance(*args):
        t = time.perf_counter()
        out = advance(*args)
        spent[0] += time.perf_counter() - t
        return out

    bench.advance = timed_advance
    parts = []
    t0 = time.perf_counter()
    while bench.t < hours * 3600 + 60:
        parts.append(twin._chunk_lines())
    total = time.perf_counter() - t0
    twin.stop()
    return spent[0], total - spent[0], banner, b"".join(parts)


def host_alone(banner: bytes, stream: bytes, hours: float, path: Path) -> float:
    """Wall seconds for the driver, the engine and the run file to take in ``stream`` from
    a pty that always has the next line ready."""
    master, slave = os.openpty()
    tty.setraw(slave)
    watch = PortWatch(slave, os.ttyname(slave))

    def feed() -> None:
        while "open" not in watch.poll():
            watch.wait(0.05)
        # as a Uno boots before its banner: pyserial's flush at opening would eat it
        time.sleep(0.2)
        os.write(master, banner)
        view = memoryview(stream)
        while view:
            try:
                view = view[os.write(master, view[:65536]):]
            except OSError:  # the host closed the port at the end of its run
                return

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    counter = ArduinoCounter(os.ttyname(slave))
    counter.open()
    writer = RunWriter(path)
    t0 = time.perf_counter()
    RunEngine(constant_plan(0.08, hours * 3600), counter, None, [RunFileSink(writer)]).run()
    writer.close("complete", "duration reached")
    wall = time.perf_counter() - t0
    counter.close()
    os.close(master)
    watch.close()
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--no-breakdown", action="store_true", help="the end-to-end run only")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.h5"
        wall, _ = acquire(a.hours, path)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        file_mb = path.stat().st_size / 1e6
        with h5py.File(path, "r") as f:
            ticks = f["counter/ticks"][...]
            cpu = float(f.attrs["writer_cpu_s"])
            rows = int(f.attrs["writer_rows"])
            flat = json.loads(f.attrs["sim_params"])
    truth = produced_ticks(int(ticks[-1]), flat)
    same = ticks.size == truth.size and np.array_equal(ticks, truth)
    print(f"{a.hours:g} simulated hours in {wall:.1f} s wall (target <= 4 s for 24 h), "
          f"bench chunk {flat['chunk']:g} s")
    print(f"passages written {ticks.size}, produced by the bench {truth.size}: "
          f"{'identical' if same else 'DIFFERENT'}")
    print(f"peak memory of the acquire process {peak_mb:.0f} MB")
    print(f"run file {file_mb:.2f} MB for {a.hours:g} h (target <= {5 * a.hours / 24:g} MB: "
          "5 MB a day)")
    print(f"writer CPU {cpu:.2f} s for {rows} rows = {1e6 * cpu / max(rows, 1):.2f} us per row")
    if a.no_breakdown:
        return
    with tempfile.TemporaryDirectory() as tmp:
        start_stop, _ = acquire(0.001, Path(tmp) / "short.h5")
        bench_s, lines_s, banner, stream = twin_stream(flat, a.hours)
        host_s = host_alone(banner, stream, a.hours, Path(tmp) / "host.h5")
    n_lines = stream.count(b"\n")
    print(f"where the time goes, each stage alone (the bench process and the host run "
          f"side by side, one core each):\n"
          f"  start and stop of acquire (a 3.6 s run)    {start_stop:5.1f} s\n"
          f"  bench: integration of the dynamics          {bench_s:5.1f} s\n"
          f"  counter twin: latching and formatting lines {lines_s:5.1f} s "
          f"({n_lines} lines, {len(stream) / 1e6:.1f} MB)\n"
          f"  host: driver, engine, run file (no source) {host_s:5.1f} s")


if __name__ == "__main__":
    main()
