"""``sphbench watch RUN.h5``: the live dashboard of a run, being recorded or finished."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def run_watch(run: Path, host: str, port: int, echo: Callable[[str], None]) -> int:
    from sphbench.dashboard.server import Dashboard
    from sphbench.runfile import read_run

    read_run(run)  # a file that is not a run is a one-line error here, not in the browser
    d = Dashboard(run, host=host, port=port)
    echo(f"sphbench watch: {d.url} (Ctrl-C stops it)")
    d.run()
    return 0
