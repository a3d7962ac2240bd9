"""Instrument settings declared as data, in the manner of PyMeasure's ``Instrument.control``.

A :class:`Setting` is one row: the SCPI query, the command that sets it, how a value is
checked and written, the unit and a line of documentation. As a class attribute of a driver
it becomes a property: reading it sends the query, assigning it validates the value, sends
the command and raises the first error the instrument queued (the driver's ``checked``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field


class OutOfRange(ValueError):
    """A value a setting does not accept; the message names the setting and its range."""


def in_range(lo: float, hi: float) -> Callable[[str, float], float]:
    """A validator for numbers from ``lo`` to ``hi`` (inclusive)."""

    def check(name: str, value: float) -> float:
        v = float(value)
        if not lo <= v <= hi:
            raise OutOfRange(f"{name} {v:g} outside {lo:g} to {hi:g}")
        return v

    check.__doc__ = f"{lo:g} to {hi:g}"
    return check


def one_of(*choices: str) -> Callable[[str, str], str]:
    """A validator for one of ``choices`` (case-insensitive; the canonical form is kept)."""

    def check(name: str, value: str) -> str:
        for c in choices:
            if str(value).upper() == c.upper():
                return c
        raise OutOfRange(f"{name} {value!r}: use one of {', '.join(choices)}")

    check.__doc__ = " | ".join(choices)
    return check


def boolean(name: str, value: bool) -> bool:
    """ON/OFF."""
    return bool(value)


def parse_bool(reply: str) -> bool:
    return reply.strip() in ("1", "ON")


def parse_quoted(reply: str) -> str:
    """``"VOLT:DC"`` -> ``VOLT``."""
    return reply.strip().strip("'\"").split(":")[0]


@dataclass(frozen=True)
class Setting:
    """One setting of an instrument.

    Attributes:
        query: the query that reads it (``:SOUR:CURR:VLIM?``).
        command: the command that sets it, a format string of the value
            (``:SOUR:CURR:VLIM {:.9g}``); empty for a read-only value.
        validator: (name, value) -> value to send; raises OutOfRange.
        unit: the SI unit of the value ("" for none).
        doc: what it is, for a person.
        parse: reply -> value.
        render: value -> the text that goes into ``command``.
    """

    query: str
    command: str = ""
    validator: Callable = field(default=lambda name, value: value)
    unit: str = ""
    doc: str = ""
    parse: Callable[[str], object] = float
    render: Callable[[object], object] = field(default=lambda value: value)

    def __set_name__(self, owner: type, name: str) -> None:
        object.__setattr__(self, "name", name)

    def __get__(self, inst, owner=None):
        if inst is None:
            return self
        return self.parse(inst.query(self.query))

    def __set__(self, inst, value) -> None:
        if not self.command:
            raise AttributeError(f"{self.name} is read-only ({self.query})")
        inst.checked(self.command_for(value))

    def command_for(self, value) -> str:
        """The exact command that sets ``value`` (validated)."""
        return self.command.format(self.render(self.validator(self.name, value)))

    def row(self) -> dict[str, str]:
        """The setting as a table row (docs/scpi.md)."""
        check = getattr(self.validator, "__doc__", "") or ""
        return {"name": self.name, "query": self.query, "command": self.command,
                "range": check.strip(), "unit": self.unit, "doc": self.doc}
