"""HDF5 run files (docs/run-format.md): written in blocks, flushed every second.

The writer uses h5py's default file format (no SWMR): after ``kill -9`` the file opens
without repair and holds everything up to the last flush. Ticks are kept as int64.
"""

from __future__ import annotations

import fcntl
import json
import logging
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
from sphbench.sim.model.quantities import COUNTER_HZ

log = logging.getLogger(__name__)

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
    "environment": {"ticks": np.int64, "temperature_c": np.float64, "host_time": np.float64,
                    "session": np.int32},
}
# groups created at the first row written to them: a run without a thermometer has none,
# and a schema v1 reader that never heard of them is unaffected
OPTIONAL = ("environment",)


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
        # rows as they come (one dict each, cheap to keep), turned into columns when needed
        self._queued: dict[str, list[dict]] = {g: [] for g in TABLES}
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
        for group in TABLES:
            if group not in OPTIONAL:
                self._create_group(group)
        f["counter"].attrs["frequency_hz"] = float(self.counter_hz)

    def _create_group(self, group: str) -> h5py.Group:
        g = self.f.require_group(group)
        for name, dtype in TABLES[group].items():
            if name not in g:
                g.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype,
                                 chunks=(CHUNK_ROWS,))
        return g

    # metadata -------------------------------------------------------------------
    def set_attrs(self, group: str = "/", **attrs: object) -> None:
        g = self.f[group]
        for k, v in attrs.items():
            g.attrs[k] = json.dumps(v) if isinstance(v, dict | list) else v

    def last_value(self, group: str, column: str, default: int = 0) -> int:
        self._columns()
        ds = self.f[group][column]
        pending = self._rows[group][column]
        if pending:
            return int(pending[-1])
        return int(ds[-1]) if ds.shape[0] else default

    # rows -------------------------------------------------------------------------
    def append(self, group: str, **row: object) -> None:
        self.append_row(group, row)

    def append_row(self, group: str, row: dict) -> None:
        """Queue one row of ``group`` (a dict with every column of the schema); it reaches
        the file at the next flush. The caller must not change ``row`` afterwards."""
        self._queued[group].append(row)

    def _columns(self) -> None:
        """Move the queued rows into the pending columns (KeyError for a missing column)."""
        for group, rows in self._queued.items():
            if not rows:
                continue
            cols = self._rows[group]
            for name in TABLES[group]:
                cols[name].extend([r[name] for r in rows])
            rows.clear()

    def update_last_segment_end(self, end_tick: int) -> None:
        """Set end_tick of the latest segment (pending or written)."""
        self._columns()
        pending = self._rows["segments"]["end_tick"]
        if pending:
            pending[-1] = end_tick
        else:
            ds = self.f["segments"]["end_tick"]
            if ds.shape[0]:
                ds[-1] = end_tick

    def maybe_flush(self) -> bool:
        """Flush once a second, or sooner when a chunk's worth of passages is waiting: a
        fast (simulated) run then writes in pieces the disk can be checked for."""
        if (time.monotonic() - self._last_flush >= self.flush_interval
                or len(self._queued["counter"]) >= CHUNK_ROWS):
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
                if group in self.f:
                    ds = self.f[group][name]
                    old, dtype = ds.shape[0], ds.dtype
                else:  # an optional group not created yet
                    old, dtype = 0, np.dtype(TABLES[group][name]) if TABLES[group][name] is not STR else STR
                chunks = -(-(old + len(values)) // CHUNK_ROWS) - (-(-old // CHUNK_ROWS))
                size = 16 + max(len(str(v)) for v in values) if dtype == STR else dtype.itemsize
                need += chunks * CHUNK_ROWS * dtype.itemsize + len(values) * size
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
                n = len(next(iter(cols.values())))
                if not n:
                    continue
                g = self.f[group] if group in self.f else self._create_group(group)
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
class Table:
    """One group of a run file as columns of equal length (``columns[name]`` is an array)."""

    name: str
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def get(self, name: str, default: np.ndarray | None = None) -> np.ndarray | None:
        return self.columns.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def to_frame(self):
        """The table as a pandas DataFrame (one column a dataset)."""
        import pandas as pd

        return pd.DataFrame(self.columns)


@dataclass
class RunData:
    """A run file read into memory: the counter's passages, the drive readings and the
    segments as named tables (ticks int64, currents A, voltages V, host times s since the
    epoch), the file's attributes and its event log."""

    path: Path
    frequency_hz: float
    counter: Table
    drive: Table | None
    segments: Table | None
    torque_constant: float | None
    attrs: dict
    events: list[tuple[int, float, str, str]]
    in_progress: bool = False  # a writer still has the file open (read as of its last flush)
    environment: Table | None = None  # temperature readings (ticks, temperature_c in C)

    @property
    def ticks(self) -> np.ndarray:
        """Counter value of every passage (int64)."""
        return self.counter["ticks"]

    @property
    def session(self) -> np.ndarray | None:
        """Counter session of every passage (a reset or a resume starts the next one)."""
        return self.counter.get("session")

    def frames(self) -> dict:
        """Every table as a pandas DataFrame, with the counter's times in seconds: for
        notebooks and the CSV export."""
        import pandas as pd

        out = {}
        c = self.counter.to_frame()
        c.insert(1, "time_s", c["ticks"] / self.frequency_hz)
        out["counter"] = c
        if self.drive is not None:
            out["drive"] = self.drive.to_frame()
        if self.segments is not None:
            out["segments"] = self.segments.to_frame()
        if self.environment is not None:
            e = self.environment.to_frame()
            e.insert(1, "time_s", e["ticks"] / self.frequency_hz)
            out["environment"] = e
        out["events"] = pd.DataFrame(self.events, columns=["ticks", "host_time", "kind", "detail"])
        return out


def _open_for_reading(path: Path) -> h5py.File:
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such file")
    if path.is_dir():
        raise RunFileError(f"{path}: is a directory, not a run file")
    if not h5py.is_hdf5(path):
        raise RunFileError(f"{path}: not an HDF5 file")
    try:
        # read-only and without HDF5's lock: a run being written can be read as of its last
        # flush, and the writer is never disturbed (nothing is written, no lock is taken)
        return h5py.File(path, "r", locking=False)
    except OSError as exc:
        if "locking flag values don't match" in str(exc):
            # this process writes it (acquire --watch): HDF5 shares the open file
            try:
                return h5py.File(path, "r")
            except OSError as again:
                exc = again
        raise RunFileError(f"{path}: cannot open ({exc})") from None


def writer_active(path: Path) -> bool:
    """True while a process has the run file open for writing: the HDF5 library holds an
    exclusive lock on it for as long as the writer has it open (a killed writer's lock goes
    with its process)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def _text_attrs(obj) -> dict:
    return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in obj.attrs.items()}


def _check_schema(f: h5py.File, path: Path) -> None:
    schema = f.attrs.get("schema")
    if isinstance(schema, bytes):
        schema = schema.decode()
    if schema != SCHEMA:
        raise RunFileError(f"{path}: no schema attribute 'sphbench.run'; not a run file")
    try:
        version = int(f.attrs.get("schema_version", -1))
    except (TypeError, ValueError):
        raise RunFileError(f"{path}: bad schema_version {f.attrs.get('schema_version')!r}") from None
    if version > SCHEMA_VERSION:
        raise RunFileError(f"{path}: schema version {version} is newer than this sphbench "
                           f"reads ({SCHEMA_VERSION}); upgrade sphbench")
    if version < 1:
        raise RunFileError(f"{path}: bad schema_version {version}")


def _read_table(f: h5py.File, group: str, path: Path, required: tuple[str, ...] = ()) -> Table | None:
    """A group's datasets as columns, each checked: one-dimensional, numeric where the schema
    says so, and as long as the others. None for an absent optional group."""
    if group not in f:
        if required:
            raise RunFileError(f"{path}: no /{group} group")
        return None
    g = f[group]
    if not isinstance(g, h5py.Group):
        raise RunFileError(f"{path}: /{group} is not a group")
    schema = TABLES[group]
    cols: dict[str, np.ndarray] = {}
    for name in schema:
        if name not in g:
            if name in required:
                raise RunFileError(f"{path}: no /{group}/{name} dataset")
            continue
        ds = g[name]
        if not isinstance(ds, h5py.Dataset):
            raise RunFileError(f"{path}: /{group}/{name} is not a dataset")
        if ds.ndim != 1:
            raise RunFileError(f"{path}: /{group}/{name} has shape {ds.shape}; the schema "
                               "wants one dimension (one row per entry)")
        want = schema[name]
        if want is STR:
            if ds.dtype.kind not in "SOU":
                raise RunFileError(f"{path}: /{group}/{name} holds {ds.dtype}, not text")
            cols[name] = np.asarray(ds.asstr()[...], dtype=object)
            continue
        if ds.dtype.kind not in "iuf" or (np.dtype(want).kind in "iu" and ds.dtype.kind == "f"):
            raise RunFileError(f"{path}: /{group}/{name} holds {ds.dtype}; the schema wants "
                               f"{np.dtype(want).name}")
        cols[name] = np.asarray(ds[...], dtype=want)
    lengths = {n: c.size for n, c in cols.items()}
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{n} {k}" for n, k in lengths.items())
        raise RunFileError(f"{path}: the datasets of /{group} differ in length ({detail}); "
                           "the file is damaged")
    return Table(group, cols)


def read_run(path: Path, attempts: int = 5) -> RunData:
    """Read any file with the required core (docs/run-format.md), even one left by a crash,
    or one that ``sphbench acquire`` is still writing (as of its last flush; ``in_progress``
    says so).

    Every way a file can fail the schema (a missing group, a dataset of the wrong shape,
    type or length) is one RunFileError naming the dataset.
    """
    path = Path(path)
    live = writer_active(path)
    for attempt in range(attempts if live else 1):
        try:
            run = _read_run(path)
            run.in_progress = live and writer_active(path)
            return run
        except RunFileError:
            if not live or attempt == attempts - 1:
                raise
        except (OSError, KeyError, ValueError) as exc:
            # the writer changed the file under the read (it flushes every second)
            if not live or attempt == attempts - 1:
                raise RunFileError(f"{path}: being written and could not be read consistently "
                                   f"({exc}); try again") from None
        time.sleep(0.2)
    raise AssertionError("unreachable")


def _read_run(path: Path) -> RunData:
    with _open_for_reading(path) as f:
        _check_schema(f, path)
        counter = _read_table(f, "counter", path, required=("ticks",))
        freq = f["counter"].attrs.get("frequency_hz", 0)
        try:
            freq = float(freq)
        except (TypeError, ValueError):
            freq = 0.0
        if not freq > 0 or not np.isfinite(freq):
            raise RunFileError(f"{path}: /counter has no positive frequency_hz attribute")
        drive = _read_table(f, "drive", path)
        kt = None
        if "drive" in f:
            kt = f["drive"].attrs.get("torque_constant_nm_per_a")
            kt = float(kt) if kt is not None else None
        segments = _read_table(f, "segments", path)
        if segments is not None and len(segments):
            for need in ("start_tick", "end_tick", "current_a"):
                if need not in segments:
                    raise RunFileError(f"{path}: no /segments/{need} dataset")
            if "settle_tick" not in segments:  # files from before the settle column
                segments.columns["settle_tick"] = segments["start_tick"].copy()
        elif segments is not None:
            segments = None
        events = []
        ev = _read_table(f, "events", path)
        if ev is not None and "kind" in ev and "ticks" in ev:
            host = ev.get("host_time", np.full(len(ev), np.nan))
            detail = ev.get("detail", np.full(len(ev), "", dtype=object))
            events = [(int(t), float(h), str(k), str(d))
                      for t, h, k, d in zip(ev["ticks"], host, ev["kind"], detail)]
        environment = _read_table(f, "environment", path)
        if environment is not None:
            if len(environment) and not {"ticks", "temperature_c"} <= set(environment.columns):
                raise RunFileError(f"{path}: /environment needs both ticks and temperature_c")
            if not len(environment):
                environment = None
        return RunData(path, freq, counter, drive, segments, kt, _text_attrs(f), events,
                       environment=environment)


def read_resume_attrs(path: Path) -> dict:
    """The attributes a run needs to continue (plan, elapsed time, last host time) and the
    next counter session; a RunFileError for a file that cannot be resumed."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such file to resume")
    if writer_active(path):
        raise RunFileError(f"{path}: another sphbench acquire is recording it; stop that one "
                           "first (Ctrl-C or kill), then --resume")
    with _open_for_reading(path) as f:
        attrs = _text_attrs(f)
        sessions = np.asarray(f["counter"]["session"][...]) if "counter/session" in f else []
        attrs["next_session"] = int(max(sessions, default=-1)) + 1
        attrs["passages_before"] = int(f["counter/ticks"].shape[0]) if "counter/ticks" in f else 0
    if attrs.get("schema") != SCHEMA or "plan" not in attrs:
        raise RunFileError(f"{path}: not a run written by sphbench acquire; cannot resume")
    if attrs.get("status") == "complete":
        raise RunFileError(f"{path}: the run is complete; start a new one")
    return attrs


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

    GROUPS = ("counter", "drive", "segments", "events", "environment")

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
                    cols = {n: np.asarray(g[n][...]) for n in names}
                    start = 0
                new[group] = cols
                self.offsets[group] = end
            freq = float(f["counter"].attrs.get("frequency_hz", COUNTER_HZ))
            kt = f["drive"].attrs.get("torque_constant_nm_per_a") if "drive" in f else None
            return TailUpdate(new, _text_attrs(f), freq, None if kt is None else float(kt),
                              live and writer_active(self.path))
