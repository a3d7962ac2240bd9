"""``sphbench instruments``: VISA resources and serial ports, and what answers on them."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def run_instruments(config: Path | None, visa_backend: str | None, probe_all: bool,
                    echo: Callable[[str], None]) -> int:
    from sphbench.acquisition.discover import serial_lines, visa_lines
    from sphbench.ground.config import BenchConfig, load_config

    backend = visa_backend or (load_config(config) if config else BenchConfig()).visa_backend
    for line in visa_lines(backend) + serial_lines(probe_all):
        echo(line)
    return 0
