"""A closed run file rewritten with its numeric columns deflated, or back to plain chunks.

While a run records, its file keeps plain chunks: a chunk is written in place, so a writer
killed in the middle of a flush leaves every chunk the last flush's index names intact (a
deflated chunk that grows is moved, and a kill between the move and the index's write
leaves an index to freed space: "filter returned failure" on read). Once the writer has
closed the file it is rewritten deflated (shuffle + gzip, fletcher32 kept: every HDF5
reader has these filters, h5dump too), a simulated day from 14 MB to about 1 MB; a resumed
run's file goes back to plain chunks first. The rewrite is to a temporary file beside the
run, flushed to disk, then renamed over it: a crash during it leaves the run as it was.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import h5py

from sphbench.runfile.schema import CHUNK_ROWS

log = logging.getLogger(__name__)

GZIP_LEVEL = 4  # deflate's level: most of the gain for little CPU


def is_deflated(path: Path) -> bool:
    """Whether the run's passages are stored deflated."""
    with h5py.File(path, "r") as f:
        ds = f.get("counter/ticks")
        return isinstance(ds, h5py.Dataset) and ds.compression == "gzip"


def rewrite(path: Path, deflate: bool = True) -> bool:
    """Rewrite the closed run file ``path`` with its numeric columns deflated (``deflate``)
    or plain, atomically; True when done, False (the file left as it was, said in the log)
    when the disk or the file system refuses."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.rewrite-{os.getpid()}")
    try:
        with h5py.File(path, "r") as src, h5py.File(tmp, "w") as dst:
            _copy_attrs(src, dst)

            def copy(name: str, obj) -> None:
                if isinstance(obj, h5py.Group):
                    _copy_attrs(obj, dst.require_group(name))
                    return
                numeric = obj.dtype.kind in "iuf"
                filters = ({"shuffle": True, "compression": "gzip",
                            "compression_opts": GZIP_LEVEL} if numeric and deflate else {})
                ds = dst.create_dataset(name, shape=obj.shape, maxshape=(None,) * obj.ndim,
                                        dtype=obj.dtype, chunks=(CHUNK_ROWS,) * obj.ndim,
                                        fletcher32=numeric, **filters)
                if obj.size:
                    ds[...] = obj[...]
                _copy_attrs(obj, ds)

            src.visititems(copy)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
        return True
    except (OSError, ValueError) as exc:
        tmp.unlink(missing_ok=True)
        log.warning("%s: not rewritten %s (%s); it stays as it was", path,
                    "deflated" if deflate else "in plain chunks", exc)
        return False


def _copy_attrs(src, dst) -> None:
    for k, v in src.attrs.items():
        dst.attrs[k] = v
