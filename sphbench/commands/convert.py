"""``sphbench import`` (a text log of counter values into a run file) and ``sphbench
export`` (a run's tables as CSV, its phase data for Stable32 and TimeLab)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sphbench.ground.errors import ConfigError


def run_import(log: Path, output: Path, frequency: float, temperature: Path | None,
               pps: Path | None, echo: Callable[[str], None]) -> int:
    from sphbench.runfile.importer import import_log

    if not 0 < frequency <= 1e9:  # (False for NaN and infinity too)
        raise ConfigError(f"--frequency {frequency:g}: must be a positive number of Hz, at most "
                          "1e9 (a counter's clock)")
    n = import_log(log, output, frequency, temperature, pps)
    echo(f"{output}: {n} passages")
    return 0


def run_export(run: Path, csv: Path | None, phase: Path | None,
               echo: Callable[[str], None], segment: int | None = None) -> int:
    from sphbench.outputs.export import export_csv, export_phase

    if csv is None and phase is None:
        raise ConfigError("nothing to export: give --csv DIR, --phase FILE or both")
    if segment is not None and phase is None:
        raise ConfigError("--segment chooses the phase data's segment: give --phase FILE too")
    if csv is not None:
        for f in export_csv(run, csv):
            echo(str(f))
    if phase is not None:
        path, n, tau0, what = export_phase(run, phase, segment)
        echo(f"{path}: {n} phase points (s) at tau0 = {tau0:.12f} s (give Stable32 or "
             f"TimeLab this tau), of {what}")
    return 0
