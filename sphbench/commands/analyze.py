"""``sphbench analyze RUN.h5``: its options' rules, the analysis, and where its outputs go
(the summary or the JSON on stdout; plots and the report in files)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.paths import output_dir, output_file
from sphbench.ground.units import parse_duration

SENSOR_LAG_MAX_S = 6 * 3600.0  # --sensor-lag beyond this is a mistyped unit, not a lag


def sensor_lag(text: str | None) -> float | None:
    """``--sensor-lag`` in seconds (signed: negative where the springs lag the sensor)."""
    if text is None:
        return None
    lag_s = parse_duration(text, "--sensor-lag", signed=True)
    if abs(lag_s) > SENSOR_LAG_MAX_S:
        raise ConfigError(f"--sensor-lag {text}: a lag of more than "
                          f"{SENSOR_LAG_MAX_S / 3600:g} h is no sensor's lag; give it in "
                          "s or min (2m)")
    return lag_s


def check_outlier_sigma(value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"--outlier-sigma {value:g}: give a positive number of "
                          "standard deviations (8 is the default; 1e9 keeps every passage)")
    return value


def run_analyze(run: Path, as_json: bool, plots: Path | None, report: Path | None,
                settle: str | None, no_model: bool, outlier_sigma: float,
                lag: str | None, echo: Callable[..., None]) -> int:
    """Analyse ``run``; the summary (or JSON) through ``echo``, plots and report to files.
    Messages about the files go to stderr under --json, so that stdout stays JSON."""
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.outputs.results import clean_json, to_json
    from sphbench.outputs.summary import format_summary

    settle_s = parse_duration(settle, "--settle") if settle else None
    check_outlier_sigma(outlier_sigma)
    lag_s = sensor_lag(lag)
    if plots is not None:
        output_dir(plots, "--plots")
    if report is not None:
        output_file(report, "--report")
    result = analyze_run(run, settle_s=settle_s, predict=not no_model,
                         outlier_sigma=outlier_sigma, sensor_lag_s=lag_s)
    data = clean_json(to_json(result))
    if plots is not None or report is not None:
        from sphbench.outputs.plots import write_plots

        files = write_plots(result, plots) if plots is not None else None
        if report is not None:
            from sphbench.outputs.report import write_report

            write_report(result, data, report, files)
        if files is not None:
            echo(f"plots written to {plots}/ ({len(files)} files)", err=as_json)
        if report is not None:
            echo(f"report written to {report}", err=as_json)
    echo(json.dumps(data, indent=2) if as_json else format_summary(data))
    return 0
