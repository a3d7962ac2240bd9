"""A run's data for other tools: its tables as CSV and its phase data for Stable32 and
TimeLab (``sphbench export``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sphbench.ground.errors import RunFileError
from sphbench.ground.paths import output_dir, output_file
from sphbench.runfile import read_run


def export_csv(run_path: Path, directory: Path) -> list[Path]:
    """Every table of :meth:`RunData.frames` as ``NAME.csv`` in ``directory``, with exactly
    the frame's columns in its order (``counter/heartbeat`` becomes ``counter-heartbeat.csv``)."""
    run = read_run(run_path)
    directory = output_dir(directory, "--csv")
    files = []
    for name, frame in run.frames().items():
        path = directory / f"{name.replace('/', '-')}.csv"
        try:
            frame.to_csv(path, index=False)
        except OSError as exc:
            raise RunFileError(f"{path}: cannot write ({exc.strerror})") from None
        files.append(path)
    return files


def export_phase(run_path: Path, path: Path) -> tuple[Path, int, float]:
    """Phase data of the run as Stable32 and TimeLab read it: one time error x_i (s) a line,
    on the regular cycle grid at tau0 = T* (missed cycles filled linearly), the series the
    analysis' stability is computed from (the longest piece of the steady part, residual of
    the period fit). Returns (path, points, tau0 in s)."""
    from sphbench.analysis.pipeline import analyze_run

    path = output_file(path, "--phase")
    a = analyze_run(run_path, with_stability=False, predict=False)
    if a.phase is None:
        raise RunFileError(f"{run_path}: too few passages for phase data (at least 16 in one "
                           "piece are needed)")
    try:
        np.savetxt(path, a.phase, fmt="%.12e")
    except OSError as exc:
        raise RunFileError(f"{path}: cannot write ({exc.strerror})") from None
    return path, int(a.phase.size), float(a.trend.period)
