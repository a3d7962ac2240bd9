"""Who turns the bench between the positions of a program (the engine's Operator Protocol):
a person at the terminal, who presses Enter, or the simulated bench's own operator."""

from __future__ import annotations

import os
import sys
import threading


class TerminalOperator:
    """A person at the terminal: told on stderr (and in the run's log), confirms a turn with
    Enter, or with the dashboard's button (``confirm``, acquire --watch). Reading stdin
    runs in a thread of its own: the run never waits on it.

    Only a line entered after a turn is asked for confirms it: input typed ahead (a second
    Enter at the last turn) is discarded. The end of input (``< /dev/null``, systemd, cron)
    is no answer: the dashboard's button (``button``) is then the only way to confirm, and
    without one the turn is ``abandoned`` and the engine stops the run safely."""

    def __init__(self, stream=None, echo=None, button: bool = False) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self.echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
        self.button = button  # a dashboard's button can confirm a turn (acquire --watch)
        self._lock = threading.Lock()
        self._done = threading.Event()
        self._wanted: str | None = None
        self._asked = False  # a turn is asked and no line has answered it yet
        self._eof = False
        self.lines_read = 0  # lines taken from the stream, answers or typed ahead
        # reading starts now: a line entered before the first turn is asked is typed ahead
        threading.Thread(target=self._read, daemon=True, name="operator").start()

    def request(self, position: str, message: str) -> None:
        self._discard_typed_ahead()
        with self._lock:
            self._done.clear()
            self._wanted = position
            self._asked = True
        how = "press Enter" if not self._eof else "confirm it on the dashboard"
        self.echo(f"\n>>> {message}: {how} when the bench is in {position}")

    def _discard_typed_ahead(self) -> None:
        """Throw away what a terminal holds unread: an Enter typed before the request."""
        try:
            import termios

            fd = self.stream.fileno()
            if os.isatty(fd):
                termios.tcflush(fd, termios.TCIFLUSH)
        except (OSError, ValueError, AttributeError, ImportError):
            pass  # not a terminal: the reader's rule (below) still holds

    def _read(self) -> None:
        """Every line of the stream; one read while a turn is asked confirms it, one read
        while none is asked is typed ahead and dropped."""
        while True:
            try:
                line = self.stream.readline()
            except (OSError, ValueError):
                line = ""
            if not line:
                with self._lock:
                    self._eof = True
                if self.button:
                    self.echo(">>> end of input: confirm each turn with the dashboard's button")
                return
            with self._lock:
                self.lines_read += 1
                if self._asked:
                    self._asked = False
                    self._done.set()

    def confirmed(self) -> bool:
        return self._done.is_set()

    def abandoned(self) -> str | None:
        """Why the turn asked can never be confirmed (no input and no button), or None."""
        if self._eof and not self.button and not self._done.is_set():
            return ("the turn cannot be confirmed: standard input ended (no terminal) and no "
                    "dashboard is watching; run at a terminal or with --watch PORT")
        return None

    def confirm(self) -> None:
        """The turn is done (the dashboard's button)."""
        with self._lock:
            if self._wanted is not None and not self._done.is_set():
                self._asked = False
                self._done.set()

    @property
    def awaiting(self) -> str | None:
        """The position asked for and not yet confirmed, or None."""
        return None if self._done.is_set() or self._wanted is None else self._wanted


class SimulatedOperator:
    """The simulated bench's operator: turns it (after the bench's operator_delay_s of
    simulated time) and is done when the bench says so. ``session`` is a SimSession or a
    ChildSimSession: ``turn_to(position)`` and ``position`` (where the bench is now)."""

    def __init__(self, session) -> None:
        self.session = session
        self._wanted: str | None = None

    def request(self, position: str, message: str) -> None:
        self._wanted = position
        self.session.turn_to(position)

    def confirmed(self) -> bool:
        return self._wanted is not None and self.session.position == self._wanted

    def confirm(self) -> None:
        """The simulated operator needs no button: the bench says when it is turned."""

    @property
    def awaiting(self) -> str | None:
        return None if self._wanted is None or self.confirmed() else self._wanted
