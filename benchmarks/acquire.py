"""A simulated 24-hour run at --speed max, end to end through the real drivers and
transports: wall time, events written against events the bench produced, peak memory and
the writer's CPU time per event.

Usage: python benchmarks/acquire.py [--hours 24]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from sphbench.sim.twins.bench import BenchParams, SimulatedBench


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--hours", type=float, default=24.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.h5"
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "sphbench.cli", "acquire", "--sim", "--speed",
                            "max", "--hours", str(a.hours), "-o", str(path), "--quiet"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if r.returncode:
            sys.exit(r.stderr)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        with h5py.File(path, "r") as f:
            ticks = f["counter/ticks"][...]
            cpu = float(f.attrs["writer_cpu_s"])
            rows = int(f.attrs["writer_rows"])
            flat = json.loads(f.attrs["sim_params"])
    truth = produced_ticks(int(ticks[-1]), flat)
    same = ticks.size == truth.size and np.array_equal(ticks, truth)
    print(f"{a.hours:g} simulated hours in {wall:.1f} s wall (target <= 15 s for 24 h), "
          f"bench chunk {flat['chunk']:g} s")
    print(f"passages written {ticks.size}, produced by the bench {truth.size}: "
          f"{'identical' if same else 'DIFFERENT'}")
    print(f"peak memory of the acquire process {peak_mb:.0f} MB")
    print(f"writer CPU {cpu:.2f} s for {rows} rows = {1e6 * cpu / max(rows, 1):.2f} us per row")


if __name__ == "__main__":
    main()
