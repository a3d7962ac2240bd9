"""What the engine needs of the hardware and of time, as small Protocols.

The drivers in sphbench.instruments satisfy them (``ArduinoCounter``, ``Keithley2460``);
tests satisfy them with scripted fakes, so the engine runs without a pty, a socket or the
compiled model.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class PassageCounter(Protocol):
    """The counter: a stream of typed events (sphbench.instruments.counter_protocol)."""

    port: str

    def read_events(self) -> list:
        """Events available now; may wait briefly (the driver waits at most 50 ms)."""
        ...

    def drain(self) -> list:
        """At the run's end: the events the driver still holds (a line it keeps until the
        next one decides it), without reading more."""
        ...


@runtime_checkable
class CurrentSource(Protocol):
    """The motor's current source (a Keithley 2460 through its driver). Currents in A,
    voltages in V. Every method raises sphbench.instruments.errors.InstrumentError."""

    resource: str

    def open(self) -> object:
        """Connect and identify; returns the identity."""
        ...

    def close(self) -> str | None:
        """Put the output in its safe state (if this process drove it) and disconnect; the
        reason when the safe state could not be confirmed, else None."""
        ...

    def configure_current_source(self, vlim: float) -> None:
        """Source current with voltage limit ``vlim``; measure voltage."""
        ...

    def set_current(self, amps: float) -> None:
        ...

    def output(self, on: bool) -> None:
        ...

    def poll(self) -> tuple[float, float, bool, bool]:
        """(voltage V, current A, limit tripped, errors pending) in one round trip."""
        ...

    def errors(self) -> list[tuple[int, str]]:
        """Drain the error queue."""
        ...


class Operator(Protocol):
    """Whoever turns the bench between the positions of a program: told what to do, then
    asked (each turn of the engine's loop, never blocking) whether it is done."""

    def request(self, position: str, message: str) -> None:
        """Ask for the bench to be turned to ``position``; ``message`` says it for a person."""
        ...

    def confirmed(self) -> bool:
        """True once the bench is in the position last requested."""
        ...

    # optional: ``abandoned() -> str | None``, why the turn asked can never be confirmed
    # (the engine then stops the run and says so)


class Clock(Protocol):
    """Host time. ``wall`` is metadata (s since the epoch); ``monotonic`` (s) only measures
    how long the counter has been silent. Timing of the run comes from counter ticks."""

    def wall(self) -> float:
        ...

    def monotonic(self) -> float:
        ...


class SystemClock:
    """The host's clocks."""

    def wall(self) -> float:
        return time.time()

    def monotonic(self) -> float:
        return time.monotonic()


def bring_up(source: CurrentSource, vlim_v: float, current_a: float) -> None:
    """Configure the source, set the drive and switch the output on: the one bring-up used
    at the start of a run and after every reconnection."""
    source.configure_current_source(vlim_v)
    source.set_current(current_a)
    source.output(True)
