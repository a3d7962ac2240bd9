"""What a simulated USB serial device sees of its host through a pseudo-terminal.

A real Uno resets on every opening of its port (DTR) and the USB link keeps only a few
lines in flight. A twin behind a pty sees neither by itself: the kernel buffers tens of
kilobytes, and the master side learns of a closed port only when the last opener leaves.
:class:`PortWatch` keeps the slave side open and asks the kernel (inotify) for every open,
close and read of it, so a twin can reset at each opening, drop what a closed port would
have lost, and write only when the host has read what it was sent.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import select
import struct
import termios

IN_ACCESS = 0x001
IN_MODIFY = 0x002
IN_CLOSE_WRITE = 0x008
IN_CLOSE_NOWRITE = 0x010
IN_OPEN = 0x020
IN_NONBLOCK = 0o4000

_libc = ctypes.CDLL(None, use_errno=True)


class PortWatch:
    """Opens and reads of the pty slave ``slave_fd`` (at ``path``) by other processes.

    ``opens`` counts the openings seen so far; :meth:`poll` returns the events since the
    last call in order, each ``"open"``, ``"close"``, ``"read"`` or ``"write"`` (the host
    wrote a command).
    """

    def __init__(self, slave_fd: int, path: str) -> None:
        self.slave_fd = slave_fd
        self.path = path
        self.fd = _libc.inotify_init1(IN_NONBLOCK)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), "inotify_init1 failed")
        mask = IN_OPEN | IN_CLOSE_WRITE | IN_CLOSE_NOWRITE | IN_ACCESS | IN_MODIFY
        if _libc.inotify_add_watch(self.fd, path.encode(), mask) < 0:
            err = ctypes.get_errno()
            os.close(self.fd)
            raise OSError(err, f"inotify_add_watch {path} failed")
        self.openers = 0  # processes that have the port open now
        self.opens = 0

    def poll(self) -> list[str]:
        """Events since the last call (several reads or writes in a row coalesce)."""
        try:
            data = os.read(self.fd, 65536)
        except BlockingIOError:
            return []
        out = []
        i = 0
        while i + 16 <= len(data):
            _, mask, _, length = struct.unpack_from("iIII", data, i)
            i += 16 + length
            if mask & IN_OPEN:
                self.openers += 1
                self.opens += 1
                out.append("open")
            if mask & (IN_CLOSE_WRITE | IN_CLOSE_NOWRITE):
                self.openers = max(self.openers - 1, 0)
                out.append("close")
            if mask & IN_ACCESS:
                out.append("read")
            if mask & IN_MODIFY:
                out.append("write")
        return out

    def wait(self, timeout_s: float) -> None:
        """Block until there is an event (or ``timeout_s`` seconds pass)."""
        select.select([self.fd], [], [], timeout_s)

    @property
    def is_open(self) -> bool:
        return self.openers > 0

    def unread(self) -> int:
        """Bytes sent that the host has not read yet."""
        return struct.unpack("i", fcntl.ioctl(self.slave_fd, termios.FIONREAD, b"\0\0\0\0"))[0]

    def discard(self) -> None:
        """Drop what the host did not read: a closed USB port keeps nothing."""
        termios.tcflush(self.slave_fd, termios.TCIFLUSH)

    def close(self) -> None:
        for fd in (self.fd, self.slave_fd):
            try:
                os.close(fd)
            except OSError:
                pass
