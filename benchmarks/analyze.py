"""A 30-day run (about 11 million passages): `sphbench analyze --json` as a whole process
(wall time and peak memory), and the Allan-deviation step against allantools on the same
data in the same process.

Usage: python benchmarks/analyze.py [--days 30]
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

from sphbench.analysis.stability import allan, octave_factors


def make_run(path: Path, days: float, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    period = 0.23776
    n = int(days * 86400 / period)
    wander = np.cumsum(rng.standard_normal(n)) * 2e-7
    t = 1.0 + period * np.arange(n) + wander + 1e-5 * rng.standard_normal(n)
    ticks = np.floor(t * 32768).astype(np.int64)
    with h5py.File(path, "w") as f:
        f.attrs["schema"] = "sphbench.run"
        f.attrs["schema_version"] = 1
        g = f.create_group("counter")
        g.attrs["frequency_hz"] = 32768.0
        g.create_dataset("ticks", data=ticks, chunks=(1 << 16,))
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--days", type=float, default=30.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "month.h5"
        n = make_run(path, a.days)
        walls = []
        for _ in range(2):  # the first run may fill numba's on-disk cache
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "sphbench.cli", "analyze", str(path),
                                "--json"], capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            if r.returncode:
                sys.exit(r.stderr)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        out = json.loads(r.stdout)
        print(f"{n:,} passages: sphbench analyze --json in {walls[1]:.2f} s wall (first run "
              f"{walls[0]:.2f} s), peak memory {peak_mb:.0f} MB (targets < 3 s, < 1536 MB); "
              f"T* = {out['period_s']:.9f} s, {len(out['adev']['tau_s'])} Allan taus")
        with h5py.File(path, "r") as f:
            ticks = f["counter/ticks"][...]
    tau0 = out["period_s"]
    t = (ticks - ticks[0]) / 32768.0
    i = np.arange(t.size, dtype=float)
    x = t - tau0 * i
    x -= x.mean()
    ms = octave_factors(x.size)
    allan(x[:1000], tau0, ms[:2])  # load the compiled loops outside the timing
    t0 = time.perf_counter()
    mine = allan(x, tau0, ms)
    t_mine = time.perf_counter() - t0
    import allantools

    t0 = time.perf_counter()
    _, ad, _, _ = allantools.oadev(x, rate=1 / tau0, data_type="phase", taus=ms * tau0)
    _, md, _, _ = allantools.mdev(x, rate=1 / tau0, data_type="phase", taus=ms * tau0)
    t_ref = time.perf_counter() - t0
    rel = max(np.max(np.abs(mine.adev / ad - 1)), np.max(np.abs(mine.mdev / md - 1)))
    print(f"Allan + modified Allan at {ms.size} octave taus: sphbench {t_mine:.2f} s, allantools "
          f"{t_ref:.2f} s ({t_ref / t_mine:.1f}x faster; target >= 3x), largest relative "
          f"difference {rel:.1e} (target <= 1e-10)")


if __name__ == "__main__":
    main()
