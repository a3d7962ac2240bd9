"""HDF5 run files (docs/run-format.md), one module a job: ``schema`` (tables, columns,
dtypes, units), ``writer`` (RunWriter), ``reader`` (read_run, the validating reader) and
``tail`` (RunTail, a growing file read as it grows). Ticks are kept as int64."""

from sphbench.runfile.reader import (
    RunData,
    Table,
    read_resume_attrs,
    read_run,
    writer_active,
)
from sphbench.runfile.schema import OPTIONAL, SCHEMA, SCHEMA_VERSION, STR, TABLES
from sphbench.runfile.tail import RunTail, TailUpdate
from sphbench.runfile.writer import RunWriter, default_name, utc_now

__all__ = ["OPTIONAL", "SCHEMA", "SCHEMA_VERSION", "STR", "TABLES", "RunData", "RunTail",
           "RunWriter", "Table", "TailUpdate", "default_name", "read_resume_attrs", "read_run",
           "utc_now", "writer_active"]
