"""A 30-day run (about 11 million passages): `sphbench analyze --json` as a whole process
with the whole stability set (wall time and peak memory), and each deviation against
allantools on the same data in the same process.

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

from sphbench.analysis import stability as stab
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.runfile import RunWriter


def make_run(path: Path, days: float, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    period = 0.23776
    n = int(days * 86400 / period)
    wander = np.cumsum(rng.standard_normal(n)) * 2e-7
    t = 1.0 + period * np.arange(n) + wander + 1e-5 * rng.standard_normal(n)
    ticks = np.floor(t * COUNTER_HZ).astype(np.int64)
    w = RunWriter(path)  # the run file as acquire writes it: its schema, chunks and checksums
    w.append_columns("counter", ticks=ticks, seq=np.arange(n) % 65536, host_time=np.zeros(n),
                     session=np.zeros(n, dtype=np.int64))
    w.close("complete", "benchmark")
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--days", type=float, default=30.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "month.h5"
        n = make_run(path, a.days)
        walls = []
        for _ in range(2):  # the first run may find the files outside the page cache
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "sphbench.cli", "analyze", str(path),
                                "--json"], capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            if r.returncode:
                sys.exit(r.stderr)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        out = json.loads(r.stdout)
        st = out["stability"]
        print(f"{n:,} passages: sphbench analyze --json in {walls[1]:.2f} s wall (first run "
              f"{walls[0]:.2f} s), peak memory {peak_mb:.0f} MB (targets <= 1.5 s, <= 1024 MB); "
              f"T* = {out['period_s']:.9f} s +- {out['period_stderr_s']:.2e} s, "
              f"{len(st['tau_s'])} taus of ADEV, MDEV, HDEV, TDEV, TOTDEV with noise "
              f"identification and intervals")
        with h5py.File(path, "r") as f:
            ticks = f["counter/ticks"][...]
    tau0 = out["period_s"]
    t = (ticks - ticks[0]) / COUNTER_HZ
    i = np.arange(t.size, dtype=float)
    x = t - tau0 * i
    x -= x.mean()
    ms = stab.octave_factors(x.size)
    import allantools

    print(f"each deviation at {ms.size} octave taus (target: sphbench >= 5x faster):")
    for mine, ref in ((stab.oadev, allantools.oadev), (stab.mdev, allantools.mdev),
                      (stab.ohdev, allantools.ohdev), (stab.tdev, allantools.tdev),
                      (stab.totdev, allantools.totdev)):
        mine(x[:1000], tau0, ms[:2])  # load the compiled loops outside the timing
        t0 = time.perf_counter()
        v = mine(x, tau0, ms)
        t_mine = time.perf_counter() - t0
        t0 = time.perf_counter()
        _, w, _, _ = ref(x, rate=1 / tau0, data_type="phase", taus=ms * tau0)
        t_ref = time.perf_counter() - t0
        rel = np.max(np.abs(v[:len(w)] / w - 1))
        print(f"  {mine.__name__:7s} sphbench {t_mine:6.2f} s, allantools {t_ref:6.2f} s: "
              f"{t_ref / t_mine:5.1f}x faster, largest relative difference {rel:.1e}")
    t0 = time.perf_counter()
    stab.stability(x, tau0)
    print(f"the whole set with noise identification and intervals: "
          f"{time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
