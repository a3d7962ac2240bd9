"""``sphbench import`` (text counter logs to run files) and ``sphbench export`` (CSV)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sphbench.errors import RunFileError
from sphbench.paths import output_dir, output_file
from sphbench.runfile import RunWriter, read_run

_LINE = re.compile(r"^\s*(?:(\d+)[\s,;]+)?(\d+)\s*$")


def import_log(log: Path, out: Path, frequency_hz: float = 32768.0) -> int:
    """Counter values, one per line (optionally ``seq value``), into a run file.

    Blank lines and ``#`` comments are skipped; a 32-bit counter that wraps is unwrapped;
    anything else is an error naming the line. Returns the number of passages.
    """
    try:
        text = Path(log).read_text()
    except FileNotFoundError:
        raise RunFileError(f"{log}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunFileError(f"{log}: cannot read as text ({exc})") from None
    out = output_file(out, "-o", overwrite=False)
    seqs, values = [], []
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _LINE.match(line)
        if not m:
            raise RunFileError(f"{log}:{n}: expected a counter value (or 'seq value'), got {line[:40]!r}")
        seqs.append(int(m.group(1)) if m.group(1) else len(seqs))
        values.append(int(m.group(2)))
    if not values:
        raise RunFileError(f"{log}: no counter values")
    v = np.array(values, dtype=np.int64)
    wraps = np.cumsum(np.concatenate([[0], (np.diff(v) < -(2**31)).astype(np.int64)]))
    ticks = v + wraps * 2**32
    w = RunWriter(out, counter_hz=float(frequency_hz))
    w.set_attrs(imported_from=str(log), simulated=False)
    for s, t in zip(seqs, ticks):
        w.append("counter", ticks=int(t), seq=s % 65536, host_time=np.nan, session=0)
    w.close("complete", f"imported from {log}")
    return int(ticks.size)


def export_csv(run_path: Path, directory: Path) -> list[Path]:
    """The core tables as CSV files in ``directory`` (counter.csv with times in s,
    drive.csv, segments.csv, events.csv), written from the run's pandas view."""
    run = read_run(run_path)
    directory = output_dir(directory, "--csv")
    # the CSV columns of sphbench 0.1, in their order (ticks are "tick" there)
    columns = {"counter": ["ticks", "time_s", "session"],
               "drive": ["ticks", "current_a", "voltage_v"],
               "segments": ["start_tick", "end_tick", "current_a"],
               "events": ["ticks", "host_time", "kind", "detail"]}
    files = []
    for name, frame in run.frames().items():
        if name == "events" and frame.empty:
            continue
        frame = frame[[c for c in columns[name] if c in frame.columns]].rename(
            columns={"ticks": "tick"})
        path = directory / f"{name}.csv"
        try:
            frame.to_csv(path, index=False)
        except OSError as exc:
            raise RunFileError(f"{path}: cannot write ({exc.strerror})") from None
        files.append(path)
    return files
