"""The bench's lock: one process at a time owns a bench, before it sends anything.

A second ``sphbench acquire`` (or a dry run) beside a running one must not touch the
running run's instruments: it would reconfigure the source, and its exit would switch the
drive off. The counter's serial port is the bench's identity, so the lock is an exclusive
``flock`` on a file named after the port's real path (a ``/dev/serial/by-id`` link and the
``/dev/ttyACM0`` it points to are one bench), taken before the source or the counter is
opened and held until the run has made the drive safe. The kernel drops it when the
process dies, even by ``kill -9``, so a killed run never leaves a stale lock.

The file is removed on release (a simulated bench's port is a new pseudo-terminal each
time, and every run used to leave its own file in the temporary directory). Removing a
lock file races a process that opened it just before: it would lock the removed file
while a third locks a new one at the same path. So an acquirer, once it holds the flock,
checks that the path still names the file it locked, and starts again if not.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import tempfile
from pathlib import Path

from sphbench.ground.errors import ConfigError


class BenchBusy(ConfigError):
    """Another process owns the bench."""


def lock_path(counter_port: str) -> Path:
    """The lock file of the bench whose counter is on ``counter_port``."""
    # a device under /dev by its real node (by-id link and ttyACM0 are one bench); anything
    # else (a pyserial URL, a simulated bench's port) by the name given
    real = os.path.realpath(counter_port) if counter_port.startswith("/dev/") else counter_port
    digest = hashlib.sha1(real.encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"sphbench-bench-{digest}.lock"


ACQUIRE_ATTEMPTS = 8  # lock files replaced under an acquirer before it gives up


def names_file(path: Path, fd: int) -> bool:
    """Whether ``path`` is (still) the file open on ``fd``: the same device and inode."""
    try:
        on_path = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (on_path.st_dev, on_path.st_ino) == (held.st_dev, held.st_ino)


class BenchLock:
    """``with BenchLock(port):`` owns the bench or raises :class:`BenchBusy` at once."""

    def __init__(self, counter_port: str) -> None:
        self.port = counter_port
        self.path = lock_path(counter_port)
        self._fd: int | None = None

    def acquire(self) -> BenchLock:
        for _ in range(ACQUIRE_ATTEMPTS):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                try:
                    holder = os.read(fd, 64).decode(errors="replace").strip() or "another process"
                finally:
                    os.close(fd)
                raise BenchBusy(f"the bench of counter {self.port} is in use by sphbench (pid "
                                f"{holder}); nothing was sent to it. Stop that run first, or "
                                "give this one another bench") from None
            if not names_file(self.path, fd):
                os.close(fd)  # its holder removed it as we locked it: lock the new one
                continue
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            self._fd = fd
            return self
        raise BenchBusy(f"the lock file of the bench of counter {self.port} ({self.path}) "
                        f"was replaced {ACQUIRE_ATTEMPTS} times while it was being taken: "
                        "other processes are starting on this bench; try again") from None

    def release(self) -> None:
        if self._fd is not None:
            # removed while still held, so no other process can own the bench through it
            with contextlib.suppress(FileNotFoundError):
                if names_file(self.path, self._fd):
                    os.unlink(self.path)
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = None

    def __enter__(self) -> BenchLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
