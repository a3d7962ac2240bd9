"""Reading a run file as it grows: only the rows appended since the last poll."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sphbench.ground.errors import RunFileError
from sphbench.runfile.reader import (
    _check_schema,
    _open_for_reading,
    _text_attrs,
    frequency_of,
    with_segment_defaults,
    writer_active,
)
from sphbench.runfile.schema import STR, TABLES


@dataclass
class TailUpdate:
    """What a poll of a growing run file found: the rows appended since the last poll (per
    table, per column), the attributes, and whether a writer still has the file open."""

    new: dict[str, dict[str, np.ndarray]]
    attrs: dict
    frequency_hz: float
    torque_constant: float | None
    in_progress: bool


class RunTail:
    """Reads a run file as it grows: each :meth:`poll` reads only the rows appended since
    the previous one (as of the writer's last flush), so a refresh of a week-long run costs
    what is new, not the week. Opened read-only without HDF5's lock, like read_run."""

    GROUPS = ("counter", "counter/heartbeat", "counter/position", "drive", "segments", "events",
              "environment", "reference")

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.offsets = {g: 0 for g in self.GROUPS}

    def poll(self) -> TailUpdate:
        live = writer_active(self.path)
        for attempt in range(5 if live else 1):
            try:
                return self._poll(live)
            except (OSError, KeyError, ValueError) as exc:
                if not live or attempt == 4:
                    raise RunFileError(f"{self.path}: cannot read ({exc})") from None
                time.sleep(0.2)
        raise AssertionError("unreachable")

    def _poll(self, live: bool) -> TailUpdate:
        with _open_for_reading(self.path) as f:
            _check_schema(f, self.path)
            if "counter" not in f or "ticks" not in f["counter"]:
                raise RunFileError(f"{self.path}: no /counter/ticks dataset")
            new: dict[str, dict[str, np.ndarray]] = {}
            for group in self.GROUPS:
                if group not in f:
                    new[group] = {}
                    continue
                g = f[group]
                names = [n for n in TABLES[group] if n in g and g[n].ndim == 1]
                if not names:
                    new[group] = {}
                    continue
                end = min(g[n].shape[0] for n in names)
                start = self.offsets[group]
                cols = {}
                for n in names:
                    ds = g[n]
                    cols[n] = (np.asarray(ds.asstr()[start:end], dtype=object)
                               if TABLES[group][n] is STR else np.asarray(ds[start:end]))
                if group == "segments":  # end ticks of the latest segment change in place
                    cols = with_segment_defaults({
                        n: (np.asarray(g[n].asstr()[...], dtype=object) if TABLES[group][n] is STR
                            else np.asarray(g[n][...])) for n in names})
                    start = 0
                new[group] = cols
                self.offsets[group] = end
            freq = frequency_of(f, self.path)
            kt = f["drive"].attrs.get("torque_constant_nm_per_a") if "drive" in f else None
            return TailUpdate(new, _text_attrs(f), freq, None if kt is None else float(kt),
                              live and writer_active(self.path))
