"""A run's data for other tools: its tables as CSV and its phase data for Stable32 and
TimeLab (``sphbench export``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sphbench.ground.errors import ConfigError, RunFileError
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


def export_phase(run_path: Path, path: Path, segment: int | None = None
                 ) -> tuple[Path, int, float, str]:
    """Phase data of the run as Stable32 and TimeLab read it: one time error x_i (s) a line,
    on the regular cycle grid at tau0 = T* (missed cycles filled linearly), of the longest
    piece: by default the series the analysis' stability is computed from (a sweep's or a
    program's steady segment, else the whole run), or of segment ``segment`` (1-based, as
    ``analyze`` numbers them) after its settle, residual of its own period fit. Returns
    (path, points, tau0 in s, what the series is)."""
    from sphbench.analysis.chronometry import fit_shared_period
    from sphbench.analysis.pipeline import analyze_run
    from sphbench.analysis.stability import regular_phase
    from sphbench.analysis.sweep import segment_label, steady_segment

    path = output_file(path, "--phase")
    a = analyze_run(run_path, with_stability=False, predict=False)
    segs = a.segments or []
    positions = a.segments_stage.positions
    if segment is None:
        if a.phase is None:
            raise RunFileError(f"{run_path}: too few passages for phase data (at least 16 in "
                               "one piece are needed)")
        x, tau0 = a.phase, float(a.trend.period)
        steady = steady_segment(segs) if segs else None
        what = ("the whole run" if steady is None else
                f"segment {steady.index + 1} of {len(segs)} ({segment_label(steady, positions)}), "
                "the steady part the analysis' stability describes; --segment N chooses another")
    else:
        if not segs:
            raise ConfigError(f"--segment {segment}: {run_path} has no drive or position "
                              "steps; leave --segment out")
        if not 1 <= segment <= len(segs):
            raise ConfigError(f"--segment {segment}: the run has segments 1 to {len(segs)}")
        sg = segs[segment - 1]
        pieces = [q for q in (sg.pieces or []) if q.t.size >= 16]
        if not pieces:
            raise RunFileError(f"{run_path}: segment {segment} has too few passages after its "
                               "settle for phase data (at least 16 in one piece)")
        period, c, *_ = fit_shared_period(pieces)
        j = max(range(len(pieces)), key=lambda k: pieces[k].t.size)
        q = pieces[j]
        r = q.t - period * q.i - c[j]
        x, _ = regular_phase(r - r.mean(), q.i)
        tau0 = float(period)
        what = f"segment {segment} of {len(segs)} ({segment_label(sg, positions)}) after its settle"
    try:
        np.savetxt(path, x, fmt="%.12e")
    except OSError as exc:
        raise RunFileError(f"{path}: cannot write ({exc.strerror})") from None
    return path, int(np.size(x)), tau0, what
