"""The run file's schema (docs/run-format.md): its tables, their columns with dtype and unit.

The one home of what a run file holds: the writer creates every dataset from ``TABLES``
(with its ``units`` attribute and a fletcher32 checksum), the reader checks every dataset
against it, and the reducer's rows are checked against it by :func:`check_row` (the writer
refuses a row whose columns differ). Ticks are int64 counter values.
"""

from __future__ import annotations

import h5py
import numpy as np

SCHEMA = "sphbench.run"
SCHEMA_VERSION = 1
STR = h5py.string_dtype()
CHUNK_ROWS = 4096


class Column:
    """One dataset of a table: its dtype and its unit ("" for a count or an index)."""

    __slots__ = ("dtype", "unit")

    def __init__(self, dtype, unit: str) -> None:
        self.dtype = dtype
        self.unit = unit


_TICKS = Column(np.int64, "counter ticks")
_HOST = Column(np.float64, "s since the Unix epoch (host clock, metadata)")
_SESSION = Column(np.int32, "counter session number")

# group -> column name -> Column
COLUMNS: dict[str, dict[str, Column]] = {
    "counter": {"ticks": _TICKS, "seq": Column(np.int32, "line sequence number"),
                "host_time": _HOST, "session": _SESSION},
    "counter/heartbeat": {"ticks": _TICKS, "position": Column(np.int64, "encoder counts"),
                          "host_time": _HOST, "session": _SESSION},
    "counter/position": {"ticks": _TICKS, "position": Column(np.int64, "encoder counts"),
                         "host_time": _HOST, "session": _SESSION},
    "drive": {"ticks": _TICKS, "current_a": Column(np.float64, "A"),
              "voltage_v": Column(np.float64, "V"),
              "tripped": Column(np.int8, "1 when the voltage limit held the current"),
              "host_time": _HOST, "session": _SESSION},
    "segments": {"start_tick": _TICKS, "end_tick": _TICKS, "current_a": Column(np.float64, "A"),
                 "settle_tick": _TICKS, "session": _SESSION,
                 "position": Column(STR, "the bench's position (sim.model.positions)")},
    "events": {"ticks": _TICKS, "host_time": _HOST, "session": _SESSION,
               "kind": Column(STR, "text"), "detail": Column(STR, "text")},
    "environment": {"ticks": _TICKS, "temperature_c": Column(np.float64, "degrees C"),
                    "host_time": _HOST, "session": _SESSION},
    "reference": {"ticks": _TICKS, "host_time": _HOST, "session": _SESSION},
}
# group -> column name -> dtype (what the writer, the reader and the tail use)
TABLES: dict[str, dict[str, object]] = {g: {n: c.dtype for n, c in cols.items()}
                                        for g, cols in COLUMNS.items()}
# groups created at the first row written to them: a run without a thermometer (or without a
# 1 PPS reference) has none, and a schema v1 reader that never heard of them is unaffected
OPTIONAL = ("environment", "reference")


class SchemaError(ValueError):
    """A row whose table or columns are not the schema's (a defect of the caller)."""


# columns added to a table after it was first written, with the value a row that predates
# them means: a tool written for the older schema still writes valid rows
DEFAULTS: dict[str, dict[str, object]] = {"segments": {"position": ""}}


def with_defaults(table: str, row: dict) -> dict:
    """``row`` with the later columns of ``table`` it lacks at their DEFAULTS."""
    extra = DEFAULTS.get(table)
    if not extra or extra.keys() <= row.keys():
        return row
    return {**{k: v for k, v in extra.items() if k not in row}, **row}


def check_row(table: str, row: dict) -> None:
    """SchemaError unless ``row`` has exactly the columns of ``table``."""
    cols = TABLES.get(table)
    if cols is None:
        raise SchemaError(f"no table {table!r} in the run-file schema")
    if row.keys() != cols.keys():
        raise SchemaError(f"a row of {table} has columns {sorted(row)}; the schema's are "
                          f"{sorted(cols)}")
