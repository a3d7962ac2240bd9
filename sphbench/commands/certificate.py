"""``sphbench certificate RUNS...``: a chronometer-style test report (ISO 3159, COSC's seven
criteria) from runs across days, positions and temperatures."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.paths import output_file
from sphbench.ground.units import parse_duration


def run_certificate(runs: list[Path], day: str, nominal_period: float | None,
                    limits: Path | None, reference_c: float, as_json: bool, html: Path | None,
                    echo: Callable[[str], None]) -> int:
    from sphbench.analysis.certificate import certificate, format_certificate, write_html

    day_s = parse_duration(day, "--day")
    if not math.isfinite(reference_c):
        raise ConfigError(f"--reference-c {reference_c}: must be a temperature in C")
    if html is not None:
        html = output_file(html, "--html")
    cert = certificate(runs, day_s, nominal_period, limits, reference_c)
    if html is not None:
        write_html(cert, html)
    if as_json:
        from sphbench.outputs.results import clean_json

        echo(json.dumps(clean_json(cert.as_dict()), indent=2))
    else:
        echo(format_certificate(cert))
    return 0
