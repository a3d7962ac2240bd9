"""Parsing of ``--set NAME=VALUE`` overrides and parameter TOML files (SI units)."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from pathlib import Path

from sphbench.ground.errors import ConfigError
from sphbench.ground.units import parse_quantity


def parse_value(name: str, text: str, unit: str | None = None) -> float:
    """A finite float for parameter ``name`` from ``text``, with ``unit`` (SI) if the
    parameter has one (``112mm``); a ConfigError otherwise."""
    if unit is not None:
        return parse_quantity(name, text, unit)
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(f"--set {name}={text}: not a number (give SI units, e.g. 0.112)") from None
    if not math.isfinite(value):
        raise ConfigError(f"--set {name}={text}: the value must be finite")
    return value


def split_sets(items: Iterable[str], example: str = "L=0.112") -> dict[str, str]:
    """The one ``--set`` grammar: ``NAME=VALUE`` items (spaces around either trimmed) to
    ``{name: text}``, later items overriding earlier ones; ConfigError for anything else."""
    out: dict[str, str] = {}
    for item in items:
        name, eq, text = (part.strip() for part in item.partition("="))
        if not eq or not name or not text:
            raise ConfigError(f"--set {item}: expected NAME=VALUE, e.g. --set {example}")
        out[name] = text
    return out


def parse_sets(items: Iterable[str], allowed: Iterable[str],
               units: dict[str, str] | None = None) -> dict[str, float]:
    """``NAME=VALUE`` strings (:func:`split_sets`) to numbers, checking each name against
    ``allowed``; a name with a unit in ``units`` may carry it (SI prefixes allowed)."""
    allowed = tuple(allowed)
    out: dict[str, float] = {}
    for name, text in split_sets(items).items():
        if name not in allowed:
            raise ConfigError(f"--set {name}: unknown parameter; known: {', '.join(allowed)}")
        out[name] = parse_value(name, text, units.get(name) if units else None)
    return out


def read_param_file(path: Path, allowed: Iterable[str]) -> dict[str, float]:
    """Parameters from a TOML file (top-level keys, or a [design] table)."""
    allowed = tuple(allowed)
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory; give a TOML file of parameters") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    data = data.get("design", data)
    out: dict[str, float] = {}
    for name, value in data.items():
        if isinstance(value, dict):
            continue
        if name not in allowed:
            raise ConfigError(f"{path}: unknown parameter {name!r}; known: {', '.join(allowed)}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{path}: {name} must be a number in SI units")
        out[name] = float(value)
    return out
