"""The dashboard's refresh on a week-long run: CPU of the first load, of a refresh after a
second of new passages, and of building the page's data, on about 2.6 M passages.

Usage: python benchmarks/dashboard.py [--days 7]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from sphbench.dashboard.live import LiveRun
from sphbench.runfile import RunWriter

F = 32768.0


def week(path: Path, days: float) -> tuple[RunWriter, np.ndarray]:
    n = int(days * 86400 / 0.2304)
    rng = np.random.default_rng(1)
    t = 1.0 + 0.2304 * np.arange(n) + 2e-5 * rng.standard_normal(n)
    ticks = np.floor(t * F).astype(np.int64)
    w = RunWriter(path)
    # a week in one block of columns, no row loop
    w.append_columns("counter", ticks=ticks[:-5], seq=np.arange(n - 5) % 65536,
                     host_time=np.zeros(n - 5), session=np.zeros(n - 5, dtype=np.int64))
    w.flush()
    return w, ticks


def cpu(fn) -> tuple[float, object]:
    c0 = time.process_time()
    out = fn()
    return time.process_time() - c0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--days", type=float, default=7.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "week.h5"
        w, ticks = week(path, a.days)
        live = LiveRun(path)
        first, _ = cpu(live.refresh)
        for j, t in enumerate(ticks[-5:]):  # about a second more of passages
            w.append("counter", ticks=int(t), seq=j, host_time=0.0, session=0)
        w.flush()
        again, _ = cpu(live.refresh)
        build, payload = cpu(lambda: json.dumps(live.payload()))
        w.close("complete", "benchmark")
    print(f"{ticks.size:,} passages ({a.days:g} days)")
    print(f"first load (reads the whole file): {first:.2f} s CPU")
    print(f"refresh after new passages (reads only those): {again * 1e3:.1f} ms CPU")
    print(f"page data (decimated series, stability, JSON, {len(payload) / 1e6:.1f} MB): "
          f"{build * 1e3:.0f} ms CPU")
    print(f"one refresh of the dashboard: {(again + build) * 1e3:.0f} ms CPU (target <= 500 ms)")


if __name__ == "__main__":
    main()
