"""Files that several tests read, made once per session across pytest-xdist's workers.

A fixture of module or session scope runs once per worker; with two workers a simulated run
that two tests read was made twice. ``made_once`` keeps the file under the temporary root
every worker shares, made by whichever worker asks first while the others wait on the
lock (a lock, not a sleep: they continue the moment it is made)."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Callable
from pathlib import Path


def shared_root(tmp_path_factory) -> Path:
    """The temporary folder that every worker of this session shares (pytest's own base
    temp without xdist)."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    path = root / "made-once"
    path.mkdir(exist_ok=True)
    return path


def made_once(tmp_path_factory, name: str, make: Callable[[Path], None]) -> Path:
    """The path ``name`` in the shared folder, ``make(path)`` called on a temporary name by
    the first worker to ask (an exception fails that worker's test and leaves no file, so
    the next asks again); the file appears whole, by rename."""
    root = shared_root(tmp_path_factory)
    path = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not path.exists():
            part = root / f"part-{os.getpid()}-{name}"
            make(part)
            part.rename(path)
    return path
