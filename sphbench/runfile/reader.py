"""The run file's validating reader: every dataset checked against the schema, one
RunFileError naming it for anything else; a file being written is read as of its last flush."""

from __future__ import annotations

import fcntl
import os
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sphbench.ground.errors import RunFileError
from sphbench.ground.quantities import counter_seconds
from sphbench.runfile.schema import SCHEMA, SCHEMA_VERSION, STR, TABLES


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
    reference: Table | None = None  # edges of the 1 PPS reference (ticks, host_time, session)
    heartbeats: Table | None = None  # about once a second: ticks, the encoder's position
    positions: Table | None = None  # the encoder's sampled turns: ticks, position (counts)

    @classmethod
    def from_passages(cls, ticks: np.ndarray, session: np.ndarray | None, frequency_hz: float,
                      name: str = "in-memory", readings: tuple | None = None,
                      sim_params: dict | None = None, reference: tuple | None = None
                      ) -> RunData:
        """A run of passages (counter values, sessions) held in memory: a run of known truth
        for the calibration, or a notebook's own data through the same analysis.
        ``readings`` (counter ticks, degrees C) is a temperature channel; ``sim_params``
        the simulated bench's dotted parameters, as a simulated run file carries them;
        ``reference`` the counter ticks of 1 PPS edges (and their sessions, or None)."""
        ticks = np.asarray(ticks, dtype=np.int64)
        cols = {"ticks": ticks, "seq": np.arange(ticks.size, dtype=np.int64) % 65536,
                "host_time": np.zeros(ticks.size)}
        if session is not None:
            cols["session"] = np.asarray(session, dtype=np.int64)
        attrs = {"status": "complete"}
        if sim_params is not None:
            import json

            attrs["sim_params"] = json.dumps(sim_params)
        env = None
        if readings is not None:
            rt = np.asarray(readings[0], dtype=np.int64)
            env = Table("environment", {"ticks": rt, "temperature_c": np.asarray(readings[1], float),
                                        "host_time": np.zeros(rt.size),
                                        "session": np.zeros(rt.size, dtype=np.int64)})
        ref = None
        if reference is not None:
            et = np.asarray(reference[0], dtype=np.int64)
            es = (np.zeros(et.size, np.int64) if len(reference) < 2 or reference[1] is None
                  else np.asarray(reference[1], np.int64))
            ref = Table("reference", {"ticks": et, "host_time": np.zeros(et.size),
                                      "session": es})
        return cls(Path(name), float(frequency_hz), Table("counter", cols), None, None, None,
                   attrs, [], environment=env, reference=ref)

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

        def timed(table: Table):
            frame = table.to_frame()
            frame.insert(1, "time_s", counter_seconds(frame["ticks"].to_numpy(), self.frequency_hz))
            return frame

        out["counter"] = timed(self.counter)
        if self.drive is not None:
            out["drive"] = self.drive.to_frame()
        if self.segments is not None:
            out["segments"] = self.segments.to_frame()
        for name, table in (("counter/heartbeat", self.heartbeats),
                            ("counter/position", self.positions),
                            ("environment", self.environment), ("reference", self.reference)):
            if table is not None:
                out[name] = timed(table)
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


# attributes that are text by the schema: another type (a status stored as an integer by
# another tool) is read as its text, never a crash further on
TEXT_ATTRS = ("status", "end_reason", "plan", "config", "start_utc", "stop_utc", "sim_params",
              "keithley_identity", "counter_port", "firmware_version", "sim_speed", "sim_faults")


def _text_attrs(obj) -> dict:
    out = {k: (v.decode(errors="replace") if isinstance(v, bytes) else v)
           for k, v in obj.attrs.items()}
    for k in TEXT_ATTRS:
        if k in out and not isinstance(out[k], str):
            out[k] = str(out[k])
    return out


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


def _read_table(f: h5py.File, group: str, path: Path, required: tuple[str, ...] = (),
                skip: tuple[str, ...] = ()) -> Table | None:
    """A group's datasets as columns, each checked: one-dimensional, numeric where the schema
    says so, and as long as the others (``skip``: columns left unread). None for an absent
    optional group."""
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
        if name in skip:
            continue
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
        cols[name] = read_checked(ds, path, want)
    lengths = {n: c.size for n, c in cols.items()}
    if len(set(lengths.values())) > 1:
        detail = ", ".join(f"{n} {k}" for n, k in lengths.items())
        raise RunFileError(f"{path}: the datasets of /{group} differ in length ({detail}); "
                           "the file is damaged")
    return Table(group, cols)


def read_checked(ds: h5py.Dataset, path: Path, dtype=None, sel=...) -> np.ndarray:
    """A dataset's values; a chunk whose fletcher32 checksum fails (files written since
    the checksums, docs/run-format.md) is a RunFileError naming the dataset."""
    try:
        return np.asarray(ds[sel], dtype=dtype)
    except OSError as exc:
        if "filter" in str(exc) or "checksum" in str(exc):
            raise RunFileError(f"{path}: {ds.name} fails its checksum: the file is damaged on "
                               "disk (restore it from a copy; the rest of the run is intact "
                               "in the other datasets)") from None
        raise


def read_run(path: Path, attempts: int = 5, host_times: bool = True) -> RunData:
    """Read any file with the required core (docs/run-format.md), even one left by a crash,
    or one that ``sphbench acquire`` is still writing (as of its last flush; ``in_progress``
    says so). ``host_times`` False leaves the passages' host times and line sequence
    numbers (metadata: the analysis reads ticks and sessions) unread: a week's are deflated
    columns of millions of rows.

    Every way a file can fail the schema (a missing group, a dataset of the wrong shape,
    type or length) is one RunFileError naming the dataset.
    """
    path = Path(path)
    live = writer_active(path)
    for attempt in range(attempts if live else 1):
        try:
            run = _read_run(path, host_times)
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


def _read_run(path: Path, host_times: bool = True) -> RunData:
    with _open_for_reading(path) as f:
        _check_schema(f, path)
        counter = _read_table(f, "counter", path, required=("ticks",),
                              skip=() if host_times else ("host_time", "seq"))
        freq = frequency_of(f, path)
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
            with_segment_defaults(segments.columns)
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
        reference = _read_table(f, "reference", path)
        if reference is not None:
            if len(reference) and "ticks" not in reference:
                raise RunFileError(f"{path}: /reference has no ticks dataset")
            if not len(reference):
                reference = None
        heartbeats = _timed_table(f, "counter/heartbeat", path)
        positions = _timed_table(f, "counter/position", path)
        return RunData(path, freq, counter, drive, segments, kt, _text_attrs(f), events,
                       environment=environment, reference=reference, heartbeats=heartbeats,
                       positions=positions)


def _timed_table(f: h5py.File, group: str, path: Path) -> Table | None:
    """An optional table keyed by counter ticks; None when absent or empty."""
    table = _read_table(f, group, path)
    if table is None or not len(table):
        return None
    if "ticks" not in table:
        raise RunFileError(f"{path}: /{group} has no ticks dataset")
    return table


def frequency_of(f: h5py.File, path: Path) -> float:
    """The counter's frequency (Hz), the /counter group's frequency_hz attribute: the one
    rule every reader of a run file applies (a file without a positive, finite one is
    refused, never read at an assumed 32768 Hz)."""
    freq = f["counter"].attrs.get("frequency_hz", 0)
    try:
        freq = float(freq)
    except (TypeError, ValueError):
        freq = 0.0
    if not freq > 0 or not np.isfinite(freq):
        raise RunFileError(f"{path}: /counter has no positive frequency_hz attribute")
    return freq


def with_segment_defaults(columns: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The segments' columns with those older files lack filled in, as every reader reads
    them: ``settle_tick`` (before the settle column) the start, ``position`` (before
    positions) "", as set up. In place; returns ``columns``."""
    n = len(next(iter(columns.values()))) if columns else 0
    if "start_tick" in columns and "settle_tick" not in columns:
        columns["settle_tick"] = np.asarray(columns["start_tick"]).copy()
    if "position" not in columns:
        columns["position"] = np.full(n, "", dtype=object)
    return columns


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
    try:
        version = int(attrs.get("schema_version", -1))
    except (TypeError, ValueError):
        version = -1
    if version != SCHEMA_VERSION:
        raise RunFileError(f"{path}: schema version {attrs.get('schema_version')!r}; this "
                           f"sphbench resumes version {SCHEMA_VERSION} only")
    if attrs.get("status") == "complete":
        raise RunFileError(f"{path}: the run is complete; start a new one")
    return attrs


