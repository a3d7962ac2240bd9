"""Who turns the bench between the positions of a program (the engine's Operator Protocol):
a person at the terminal, who presses Enter, or the simulated bench's own operator."""

from __future__ import annotations

import sys
import threading


class TerminalOperator:
    """A person at the terminal: told on stderr (and in the run's log), confirms a turn with
    Enter, or with the dashboard's button (``confirm``, acquire --watch). Reading stdin
    runs in a thread of its own: the run never waits on it."""

    def __init__(self, stream=None, echo=None) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self.echo = echo or (lambda text: print(text, file=sys.stderr, flush=True))
        self._done = threading.Event()
        self._wanted: str | None = None

    def request(self, position: str, message: str) -> None:
        self._done.clear()
        self._wanted = position
        self.echo(f"\n>>> {message}: press Enter when the bench is in {position}")
        threading.Thread(target=self._wait, daemon=True, name="operator").start()

    def _wait(self) -> None:
        try:
            self.stream.readline()
        except (OSError, ValueError):
            return  # no terminal any more: the run waits (and says so in its log)
        self._done.set()

    def confirmed(self) -> bool:
        return self._done.is_set()

    def confirm(self) -> None:
        """The turn is done (the dashboard's button)."""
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
