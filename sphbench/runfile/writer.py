"""The run file's writer: rows queued as they come, written in blocks, flushed every second.

The writer uses h5py's default file format (no SWMR): after ``kill -9`` the file opens
without repair and holds everything up to the last flush.
"""

from __future__ import annotations

import json
import logging
import os
import resource
import time
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from sphbench import __version__
from sphbench.ground.errors import RunFileError
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.runfile.compact import is_deflated, rewrite
from sphbench.runfile.schema import (
    CHUNK_ROWS,
    COLUMNS,
    DEFAULTS,
    OPTIONAL,
    SCHEMA,
    SCHEMA_VERSION,
    STR,
    TABLES,
    SchemaError,
    check_row,
    with_defaults,
)

log = logging.getLogger(__name__)

# HDF5 cannot be trusted after a failed write (it may crash), so the writer refuses to
# flush unless this much room is left beyond what the new chunks need (bytes)
SPACE_MARGIN = 512 * 1024


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def default_name() -> str:
    """File name from the UTC start time: run-YYYYmmddTHHMMSSZ.h5."""
    return datetime.now(UTC).strftime("run-%Y%m%dT%H%M%SZ.h5")


class RunWriter:
    """Appends rows to a run file; ``flush()`` at least once a second keeps them safe."""

    def __init__(self, path: Path, resume: bool = False, flush_interval: float = 1.0,
                 counter_hz: float = COUNTER_HZ) -> None:
        self.path = Path(path)
        self.counter_hz = counter_hz
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        # rows as they come (one dict each, cheap to keep), turned into columns when needed;
        # the pending columns are blocks (lists, or arrays from append_columns) per column
        self._queued: dict[str, list[dict]] = {g: [] for g in TABLES}
        self._rows: dict[str, dict[str, list]] = {g: {c: [] for c in cols}
                                                  for g, cols in TABLES.items()}
        self._pending: dict[str, int] = dict.fromkeys(TABLES, 0)  # rows in _rows
        try:
            if resume:
                # a closed run is deflated; its chunks go back to plain ones before rows are
                # added (sphbench.runfile.compact: a deflated chunk is not kill-safe)
                if self.path.exists() and is_deflated(self.path) and not rewrite(self.path, False):
                    raise RunFileError(f"{path}: cannot be resumed here (no room to rewrite "
                                       "it in plain chunks); free some space")
                self.f = h5py.File(self.path, "a")
                if self.f.attrs.get("schema") != SCHEMA:
                    raise RunFileError(f"{path}: not a sphbench run file; cannot resume it")
            else:
                if self.path.exists():
                    raise RunFileError(f"{path}: exists; choose another -o or use --resume")
                self.f = h5py.File(self.path, "w")
                self._create()
        except OSError as exc:
            raise RunFileError(f"{path}: cannot open for writing ({exc})") from None
        self.rows_written = 0
        self.dropped_rows = 0  # rows a column could not hold (see _convert)
        self.cpu_s = 0.0  # CPU time spent appending and flushing (s), for benchmarks
        self.broken = False

    def _create(self) -> None:
        f = self.f
        f.attrs["schema"] = SCHEMA
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["sphbench_version"] = __version__
        f.attrs["start_utc"] = utc_now()
        f.attrs["status"] = "running"
        for group in TABLES:
            if group not in OPTIONAL:
                self._create_group(group)
        f["counter"].attrs["frequency_hz"] = float(self.counter_hz)

    def _create_group(self, group: str) -> h5py.Group:
        g = self.f.require_group(group)
        for name, col in COLUMNS[group].items():
            if name not in g:
                # fletcher32: every chunk of a numeric column carries a checksum that HDF5
                # verifies on read, so a flipped bit is an error naming the dataset, never a
                # silently wrong tick (HDF5 filters cannot take variable-length text)
                ds = g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=col.dtype,
                                      chunks=(CHUNK_ROWS,), fletcher32=col.dtype is not STR)
                ds.attrs["units"] = col.unit
        return g

    # metadata -------------------------------------------------------------------
    def set_attrs(self, group: str = "/", **attrs: object) -> None:
        g = self.f[group]
        for k, v in attrs.items():
            g.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v

    def last_value(self, group: str, column: str, default: int = 0) -> int:
        self._columns()
        ds = self.f[group][column]
        blocks = self._rows[group][column]
        if self._pending[group]:
            return int(blocks[-1][-1])
        return int(ds[-1]) if ds.shape[0] else default

    # rows -------------------------------------------------------------------------
    def append(self, group: str, **row: object) -> None:
        self.append_row(group, row)

    def append_row(self, group: str, row: dict) -> None:
        """Queue one row of ``group`` (a dict with every column of the schema); it reaches
        the file at the next flush. The caller must not change ``row`` afterwards. A row
        whose columns are not the schema's is a SchemaError at once, not a damaged file
        (a column added to the schema later, schema.DEFAULTS, may be left out)."""
        row = with_defaults(group, row)
        check_row(group, row)
        self._queued[group].append(row)

    def append_columns(self, group: str, **columns) -> None:
        """Queue a block of rows of ``group`` given as columns (every column of the schema,
        one array or sequence each, all of one length; schema.DEFAULTS may be left out),
        after the rows queued before it. A block whose columns are not the schema's, or
        differ in length, is a SchemaError at once; its values are checked against the
        columns' types at the flush, as single rows are."""
        names = set(TABLES[group])
        given = dict(columns)
        lengths = {len(v) for v in given.values()}
        if len(lengths) > 1:
            raise SchemaError(f"{group}: columns of different lengths {sorted(lengths)}")
        n = lengths.pop() if lengths else 0
        for name, value in DEFAULTS.get(group, {}).items():
            given.setdefault(name, [value] * n)
        if set(given) != names:
            raise SchemaError(f"{group}: columns {sorted(given)} are not the schema's "
                              f"{sorted(names)}")
        if not n:
            return
        self._columns()
        cols = self._rows[group]
        for name in TABLES[group]:
            cols[name].append(given[name])
        self._pending[group] += n

    def _columns(self) -> None:
        """Move the queued rows into the pending columns (KeyError for a missing column)."""
        for group, rows in self._queued.items():
            if not rows:
                continue
            cols = self._rows[group]
            for name in TABLES[group]:
                cols[name].append([r[name] for r in rows])
            self._pending[group] += len(rows)
            rows.clear()

    def update_last_segment_end(self, end_tick: int) -> None:
        """Set end_tick of the latest segment (pending or written)."""
        self._columns()
        blocks = self._rows["segments"]["end_tick"]
        if self._pending["segments"]:
            last = blocks[-1]
            if not isinstance(last, list):
                last = blocks[-1] = list(last)
            last[-1] = end_tick
        else:
            ds = self.f["segments"]["end_tick"]
            if ds.shape[0]:
                ds[-1] = end_tick

    def maybe_flush(self) -> bool:
        """Flush once a second, or sooner when a chunk's worth of passages is waiting: a
        fast (simulated) run then writes in pieces the disk can be checked for."""
        if (time.monotonic() - self._last_flush >= self.flush_interval
                or len(self._queued["counter"]) + self._pending["counter"] >= CHUNK_ROWS):
            self.flush()
            return True
        return False

    def _check_still_there(self) -> None:
        """A file deleted or replaced under a running writer would take every later row
        with it when the process ends: refuse to go on writing into it."""
        try:
            here = os.stat(self.path)
        except FileNotFoundError:
            raise OSError("the file was removed while the run was writing it "
                          "(rows up to the last flush were in it)") from None
        fd = self.f.id.get_vfd_handle()
        if isinstance(fd, int) and os.fstat(fd).st_ino != here.st_ino:
            raise OSError("the file was replaced by another while the run was writing it")

    def _room(self) -> int:
        """Bytes the file may still grow by: free disk space, and the process's file-size
        limit if it has one."""
        self._check_still_there()
        st = os.statvfs(self.path.parent if str(self.path.parent) else ".")
        room = st.f_bavail * st.f_frsize
        soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
        if soft != resource.RLIM_INFINITY:
            room = min(room, soft - self.path.stat().st_size)
        return room

    def _needed(self) -> int:
        need = SPACE_MARGIN
        for group, cols in self._rows.items():
            count = self._pending[group]
            if not count:
                continue
            for name, blocks in cols.items():
                if group in self.f:
                    ds = self.f[group][name]
                    old, dtype = ds.shape[0], ds.dtype
                else:  # an optional group not created yet
                    old, dtype = 0, np.dtype(TABLES[group][name]) if TABLES[group][name] is not STR else STR
                chunks = -(-(old + count) // CHUNK_ROWS) - (-(-old // CHUNK_ROWS))
                size = (16 + max(len(str(v)) for b in blocks for v in b) if dtype == STR
                        else dtype.itemsize)
                need += chunks * CHUNK_ROWS * dtype.itemsize + count * size
        return need

    def flush(self) -> None:
        """Append every pending block and flush the file to disk.

        Raises RunFileError, writing nothing, when the disk (or the file-size limit) has no
        room for the new rows: what was flushed before stays readable.
        """
        if self.broken:
            raise RunFileError(f"{self.path}: an earlier write failed; nothing more is written")
        t0 = time.thread_time()
        self._columns()
        try:
            room, need = self._room(), self._needed()
        except OSError as exc:
            self.broken = True
            raise RunFileError(f"{self.path}: write failed ({exc}); data flushed before this "
                               "point is safe") from None
        if room < need:
            self.broken = True
            log.error("%s: disk full (%d KiB left, %d KiB needed)", self.path, room // 1024,
                      need // 1024)
            raise RunFileError(f"{self.path}: write failed: disk full ({room // 1024} KiB left, "
                               f"{need // 1024} KiB needed); data flushed before this point is "
                               "safe; free some space and use --resume")
        try:
            for group, cols in self._rows.items():
                if not self._pending[group]:
                    continue
                g = self.f[group] if group in self.f else self._create_group(group)
                # every column converted before any dataset grows: a row is all or nothing
                arrays = self._convert(group, cols)
                n = len(next(iter(arrays.values())))
                for name, values in arrays.items():
                    ds = g[name]
                    old = ds.shape[0]
                    ds.resize((old + n,))
                    ds[old:] = values
                    cols[name].clear()
                self._pending[group] = 0
                self.rows_written += n
            self.f.flush()
        except (OSError, ValueError) as exc:
            self.broken = True
            raise RunFileError(f"{self.path}: write failed ({exc}); data flushed before this "
                               "point is safe") from None
        self._last_flush = time.monotonic()
        self.cpu_s += time.thread_time() - t0

    def _convert(self, group: str, cols: dict[str, list]) -> dict[str, object]:
        """The pending rows of ``group`` as one array a column. A row with a value its
        column cannot hold (a number beyond int64, say) is dropped whole and logged: the
        drivers check the wire's ranges, so this is a last guard, never a partial row."""
        types = TABLES[group]
        try:
            return {name: ([v for b in blocks for v in b] if types[name] is STR else
                           np.concatenate([np.asarray(b, dtype=types[name]) for b in blocks]))
                    for name, blocks in cols.items()}
        except (OverflowError, ValueError, TypeError):
            pass
        cols = {name: [v for b in blocks for v in b] for name, blocks in cols.items()}
        n = len(next(iter(cols.values())))
        good = []
        for k in range(n):
            try:
                for name, values in cols.items():
                    if types[name] is not STR:
                        np.asarray(values[k], dtype=types[name])
                good.append(k)
            except (OverflowError, ValueError, TypeError):
                log.error("%s: a row of %s that its columns cannot hold was dropped: %s",
                          self.path, group, {c: v[k] for c, v in cols.items()})
                self.dropped_rows += 1
        return {name: ([values[k] for k in good] if types[name] is STR
                       else np.asarray([values[k] for k in good], dtype=types[name]))
                for name, values in cols.items()}

    def close(self, status: str, reason: str) -> None:
        """Flush, mark the run's status and close. After a failed write only the status is
        recorded (the margin kept for it), never the pending rows."""
        if self.broken:
            try:
                self.f.attrs["status"] = "failed"
                self.f.attrs["end_reason"] = reason
                self.f.close()
            except (OSError, ValueError, RuntimeError):
                pass
            return
        try:
            self.f.attrs["status"] = status
            self.f.attrs["end_reason"] = reason
            self.f.attrs["stop_utc"] = utc_now()
            self.flush()
            self.f.attrs["writer_cpu_s"] = self.cpu_s
            self.f.attrs["writer_rows"] = self.rows_written
        finally:
            try:
                self.f.close()
            except (OSError, ValueError):
                pass
        # closed cleanly: the file deflated for keeping (atomically; kept plain on failure)
        rewrite(self.path, deflate=True)


