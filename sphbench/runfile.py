"""HDF5 run files (docs/run-format.md): written in blocks, flushed every second.

The writer uses h5py's default file format (no SWMR): after ``kill -9`` the file opens
without repair and holds everything up to the last flush. Ticks are kept as int64.
"""

from __future__ import annotations

import json
import os
import resource
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from sphbench import __version__
from sphbench.errors import RunFileError

SCHEMA = "sphbench.run"
SCHEMA_VERSION = 1
STR = h5py.string_dtype()
CHUNK_ROWS = 4096
# HDF5 cannot be trusted after a failed write (it may crash), so the writer refuses to
# flush unless this much room is left beyond what the new chunks need (bytes)
SPACE_MARGIN = 512 * 1024

# group/name -> dtype
TABLES: dict[str, dict[str, object]] = {
    "counter": {"ticks": np.int64, "seq": np.int32, "host_time": np.float64,
                "session": np.int32},
    "counter/heartbeat": {"ticks": np.int64, "position": np.int64, "host_time": np.float64,
                          "session": np.int32},
    "counter/position": {"ticks": np.int64, "position": np.int64, "host_time": np.float64,
                         "session": np.int32},
    "drive": {"ticks": np.int64, "current_a": np.float64, "voltage_v": np.float64,
              "tripped": np.int8, "host_time": np.float64, "session": np.int32},
    "segments": {"start_tick": np.int64, "end_tick": np.int64, "current_a": np.float64,
                 "settle_tick": np.int64, "session": np.int32},
    "events": {"ticks": np.int64, "host_time": np.float64, "session": np.int32,
               "kind": STR, "detail": STR},
}


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def default_name() -> str:
    """File name from the UTC start time: run-YYYYmmddTHHMMSSZ.h5."""
    return datetime.now(UTC).strftime("run-%Y%m%dT%H%M%SZ.h5")


class RunWriter:
    """Appends rows to a run file; ``flush()`` at least once a second keeps them safe."""

    def __init__(self, path: Path, resume: bool = False, flush_interval: float = 1.0) -> None:
        self.path = Path(path)
        self.flush_interval = flush_interval
        self._last_flush = time.monotonic()
        self._rows: dict[str, dict[str, list]] = {g: {c: [] for c in cols}
                                                  for g, cols in TABLES.items()}
        try:
            if resume:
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
        self.cpu_s = 0.0  # CPU time spent appending and flushing (s), for benchmarks
        self.broken = False

    def _create(self) -> None:
        f = self.f
        f.attrs["schema"] = SCHEMA
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["sphbench_version"] = __version__
        f.attrs["start_utc"] = utc_now()
        f.attrs["status"] = "running"
        for group, cols in TABLES.items():
            g = f.require_group(group)
            for name, dtype in cols.items():
                g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                 chunks=(CHUNK_ROWS,))
        f["counter"].attrs["frequency_hz"] = 32768.0

    # metadata -------------------------------------------------------------------
    def set_attrs(self, group: str = "/", **attrs: object) -> None:
        g = self.f[group]
        for k, v in attrs.items():
            g.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v

    def last_value(self, group: str, column: str, default: int = 0) -> int:
        ds = self.f[group][column]
        pending = self._rows[group][column]
        if pending:
            return int(pending[-1])
        return int(ds[-1]) if ds.shape[0] else default

    # rows -------------------------------------------------------------------------
    def append(self, group: str, **row: object) -> None:
        t0 = time.thread_time()
        cols = self._rows[group]
        for name in TABLES[group]:
            cols[name].append(row[name])
        self.cpu_s += time.thread_time() - t0

    def update_last_segment_end(self, end_tick: int) -> None:
        """Set end_tick of the latest segment (pending or written)."""
        pending = self._rows["segments"]["end_tick"]
        if pending:
            pending[-1] = end_tick
        else:
            ds = self.f["segments"]["end_tick"]
            if ds.shape[0]:
                ds[-1] = end_tick

    def maybe_flush(self) -> bool:
        if time.monotonic() - self._last_flush >= self.flush_interval:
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
            for name, values in cols.items():
                if not values:
                    continue
                ds = self.f[group][name]
                old = ds.shape[0]
                chunks = -(-(old + len(values)) // CHUNK_ROWS) - (-(-old // CHUNK_ROWS))
                size = 16 + max(len(str(v)) for v in values) if ds.dtype == STR else ds.dtype.itemsize
                need += chunks * CHUNK_ROWS * ds.dtype.itemsize + len(values) * size
        return need

    def flush(self) -> None:
        """Append every pending block and flush the file to disk.

        Raises RunFileError, writing nothing, when the disk (or the file-size limit) has no
        room for the new rows: what was flushed before stays readable.
        """
        if self.broken:
            raise RunFileError(f"{self.path}: an earlier write failed; nothing more is written")
        t0 = time.thread_time()
        try:
            room, need = self._room(), self._needed()
        except OSError as exc:
            self.broken = True
            raise RunFileError(f"{self.path}: write failed ({exc}); data flushed before this "
                               "point is safe") from None
        if room < need:
            self.broken = True
            raise RunFileError(f"{self.path}: write failed: disk full ({room // 1024} KiB left, "
                               f"{need // 1024} KiB needed); data flushed before this point is "
                               "safe; free some space and use --resume")
        try:
            for group, cols in self._rows.items():
                n = len(next(iter(cols.values())))
                if not n:
                    continue
                g = self.f[group]
                for name, values in cols.items():
                    ds = g[name]
                    old = ds.shape[0]
                    ds.resize((old + n,))
                    ds[old:] = np.asarray(values, dtype=ds.dtype) if ds.dtype != STR else values
                    values.clear()
                self.rows_written += n
            self.f.flush()
        except (OSError, ValueError) as exc:
            self.broken = True
            raise RunFileError(f"{self.path}: write failed ({exc}); data flushed before this "
                               "point is safe") from None
        self._last_flush = time.monotonic()
        self.cpu_s += time.thread_time() - t0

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


@dataclass
class RunData:
    """The core of a run file, as arrays (ticks int64, times s, currents A)."""

    path: Path
    frequency_hz: float
    ticks: np.ndarray
    session: np.ndarray | None
    drive_ticks: np.ndarray | None
    drive_current: np.ndarray | None
    drive_voltage: np.ndarray | None
    drive_session: np.ndarray | None
    drive_tripped: np.ndarray | None
    torque_constant: float | None
    seg_start: np.ndarray | None
    seg_end: np.ndarray | None
    seg_current: np.ndarray | None
    seg_session: np.ndarray | None
    attrs: dict
    events: list[tuple[int, float, str, str]]


def read_run(path: Path) -> RunData:
    """Read any file with the required core (docs/run-format.md), even one left by a crash."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise RunFileError(f"{path}: not an HDF5 file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise RunFileError(f"{path}: cannot open ({exc})") from None
    with f:
        schema = f.attrs.get("schema")
        if isinstance(schema, bytes):
            schema = schema.decode()
        if schema != SCHEMA:
            raise RunFileError(f"{path}: no schema attribute 'sphbench.run'; not a run file")
        version = int(f.attrs.get("schema_version", -1))
        if version > SCHEMA_VERSION:
            raise RunFileError(f"{path}: schema version {version} is newer than this sphbench "
                               f"reads ({SCHEMA_VERSION}); upgrade sphbench")
        if version < 1:
            raise RunFileError(f"{path}: bad schema_version {version}")
        if "counter" not in f or "ticks" not in f["counter"]:
            raise RunFileError(f"{path}: no /counter/ticks dataset")
        c = f["counter"]
        freq = float(c.attrs.get("frequency_hz", 0))
        if not freq > 0:
            raise RunFileError(f"{path}: /counter has no positive frequency_hz attribute")
        ticks = np.asarray(c["ticks"][...], dtype=np.int64)
        session = np.asarray(c["session"][...]) if "session" in c else None

        def opt(group: str, name: str):
            return np.asarray(f[group][name][...]) if group in f and name in f[group] else None

        kt = None
        if "drive" in f:
            kt = f["drive"].attrs.get("torque_constant_nm_per_a")
            kt = float(kt) if kt is not None else None
        events = []
        if "events" in f and "kind" in f["events"]:
            e = f["events"]
            for t, h, k, d in zip(e["ticks"][...], e["host_time"][...], e["kind"].asstr()[...],
                                  e["detail"].asstr()[...]):
                events.append((int(t), float(h), str(k), str(d)))
        attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
        return RunData(
            path, freq, ticks, session,
            opt("drive", "ticks"), opt("drive", "current_a"), opt("drive", "voltage_v"),
            opt("drive", "session"), opt("drive", "tripped"), kt,
            opt("segments", "start_tick"), opt("segments", "end_tick"),
            opt("segments", "current_a"), opt("segments", "session"), attrs, events,
        )
