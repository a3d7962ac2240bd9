"""The tolerance study's throughput, on a LocalCluster and on a Dask cluster started by hand.

Runs ``sphbench study tolerance`` twice with the same seed: on a LocalCluster of this
machine's cores, then sent with ``--scheduler`` to a scheduler and two workers started with
``dask scheduler`` and ``dask worker`` (as on a real cluster: workers need only
``pip install sphbench``). Prints each wall time and variants per second per core, checks
the two Parquet files hold identical rows, and prints the ratio of the wall times.

First, the parallel efficiency from one worker to two on a LocalCluster (the study's own
time, after the cluster is up): t1 / (2 t2), target at least 80 %.

Usage: python benchmarks/study.py [--n 10000] [--efficiency-only]
"""

from __future__ import annotations

import argparse
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def study(n: int, out: Path, *extra: str, own: bool = False) -> float:
    """Wall seconds of one study run (``own``: the study's own, as it reports it)."""
    t0 = time.monotonic()
    r = subprocess.run([str(BIN / "sphbench"), "study", "tolerance", "--n", str(n), "-o", str(out),
                        *extra], capture_output=True, text=True)
    wall = time.monotonic() - t0
    if r.returncode:
        sys.exit(r.stderr)
    line = next(x for x in r.stdout.splitlines() if x.startswith("tolerance study"))
    print(line)
    if own:  # "... seed 0, 65.6 s on 2 worker(s): ..."
        return float(re.search(r", ([0-9.]+) s on \d+ worker", line).group(1))
    return wall


def efficiency(n: int, tmp: Path) -> float:
    """t1 / (2 t2) of the study on one and on two LocalCluster workers."""
    t1 = study(n, tmp / "one.parquet", "--workers", "1", own=True)
    t2 = study(n, tmp / "two.parquet", "--workers", "2", own=True)
    e = t1 / (2 * t2)
    print(f"one worker {t1:.1f} s, two {t2:.1f} s: parallel efficiency {100 * e:.0f} % "
          "(target >= 80 %)")
    return e


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--efficiency-only", action="store_true")
    args = ap.parse_args()
    n = args.n
    with tempfile.TemporaryDirectory() as tmp:
        efficiency(n, Path(tmp))
        if args.efficiency_only:
            return 0
        local = Path(tmp) / "local.parquet"
        remote = Path(tmp) / "remote.parquet"
        t_local = study(n, local)
        port = free_port()
        address = f"tcp://127.0.0.1:{port}"
        sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1",
                                  "--port", str(port), "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        workers = []
        try:
            for line in sched.stderr:  # the scheduler says when it listens
                if "Scheduler at" in line:
                    break
            workers = [subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1",
                                         "--no-dashboard"], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL) for _ in range(2)]
            from distributed import Client

            with Client(address, timeout="30s") as c:
                c.wait_for_workers(2, timeout=60)
            t_remote = study(n, remote, "--scheduler", address)
        finally:
            for p in workers + [sched]:
                p.terminate()
            for p in workers + [sched]:
                p.wait(timeout=30)
        a, b = pd.read_parquet(local), pd.read_parquet(remote)
        same = a.equals(b)
        print(f"LocalCluster {t_local:.1f} s, dask scheduler + 2 workers {t_remote:.1f} s: "
              f"ratio {t_remote / t_local:.2f}; rows identical: {same} ({len(a)} rows)")
        return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
