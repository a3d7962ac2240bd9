"""``sphbench import`` (text counter logs to run files) and ``sphbench export`` (CSV)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import h5py
import numpy as np

from sphbench.errors import RunFileError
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
    w = RunWriter(out)
    w.set_attrs(imported_from=str(log), simulated=False)
    w.set_attrs("counter", frequency_hz=float(frequency_hz))
    for s, t in zip(seqs, ticks):
        w.append("counter", ticks=int(t), seq=s % 65536, host_time=np.nan, session=0)
    w.close("complete", f"imported from {log}")
    return int(ticks.size)


def export_csv(run_path: Path, directory: Path) -> list[Path]:
    """The core tables as CSV files in ``directory``."""
    run = read_run(run_path)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    files = []

    def write(name: str, header: list[str], cols: list[np.ndarray]) -> None:
        path = directory / name
        with path.open("w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(header)
            wr.writerows(zip(*[c.tolist() for c in cols]))
        files.append(path)

    f = run.frequency_hz
    cols = [run.ticks, run.ticks / f]
    header = ["tick", "time_s"]
    if run.session is not None:
        cols.append(run.session)
        header.append("session")
    write("counter.csv", header, cols)
    if run.drive_ticks is not None:
        write("drive.csv", ["tick", "current_a", "voltage_v"],
              [run.drive_ticks, run.drive_current, run.drive_voltage])
    if run.seg_start is not None:
        write("segments.csv", ["start_tick", "end_tick", "current_a"],
              [run.seg_start, run.seg_end, run.seg_current])
    if run.events:
        path = directory / "events.csv"
        with path.open("w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(["tick", "host_time", "kind", "detail"])
            wr.writerows(run.events)
        files.append(path)
    with h5py.File(run_path, "r"):
        pass
    return files
