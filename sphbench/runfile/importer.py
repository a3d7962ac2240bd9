"""Text counter logs (and their temperature and PPS logs) into run files: ``sphbench import``."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sphbench.ground.errors import RunFileError
from sphbench.ground.paths import output_file
from sphbench.ground.quantities import COUNTER_HZ
from sphbench.runfile.writer import RunWriter

_SEP = r"[\s,;]+"
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_LINE = re.compile(rf"^\s*(?:(\d+){_SEP})?(\d+)(?:{_SEP}({_NUMBER}))?\s*$")
_TEMPERATURE_LINE = re.compile(rf"^\s*({_NUMBER}){_SEP}({_NUMBER})\s*$")


def _read_text(path: Path) -> str:
    try:
        return Path(path).read_text()
    except FileNotFoundError:
        raise RunFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise RunFileError(f"{path}: is a directory, not a log") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RunFileError(f"{path}: cannot read as text ({exc})") from None


def _lines(text: str):
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip() and not line.lstrip().startswith("#"):
            yield n, line


def read_temperature_log(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A temperature log for ``import --temperature``: ``time_s celsius`` per line, the time
    in seconds on the counter's time scale from the log's first passage (s, C)."""
    times, values = [], []
    for n, line in _lines(_read_text(path)):
        m = _TEMPERATURE_LINE.match(line)
        if not m:
            raise RunFileError(f"{path}:{n}: expected 'time_s celsius' (seconds from the first "
                               f"passage, degrees C), got {line[:40]!r}")
        times.append(float(m.group(1)))
        values.append(float(m.group(2)))
    if not values:
        raise RunFileError(f"{path}: no temperature readings")
    return np.array(times), np.array(values)


_PPS_LINE = re.compile(r"^\s*(\d+)\s*$")


def unwrap32(values: np.ndarray) -> np.ndarray:
    """A 32-bit counter's values unwrapped (a wrap is a fall of more than half its range)."""
    v = np.asarray(values, dtype=np.int64)
    wraps = np.cumsum(np.concatenate([[0], (np.diff(v) < -(2**31)).astype(np.int64)]))
    return v + wraps * 2**32


def read_pps_log(path: Path) -> np.ndarray:
    """A PPS log for ``import --pps``: the counter value latched at each rising edge of the
    1 PPS, one a line, from the same counter as the passages (int64, unwrapped)."""
    values = []
    for n, line in _lines(_read_text(path)):
        m = _PPS_LINE.match(line)
        if not m or len(m.group(1)) > 18:
            raise RunFileError(f"{path}:{n}: expected one counter value per line (the counter "
                               f"at a PPS edge), got {line[:40]!r}")
        values.append(int(m.group(1)))
    if len(values) < 3:
        raise RunFileError(f"{path}: {len(values)} PPS edge(s); a time base needs at least 3")
    ticks = unwrap32(np.array(values))
    if np.any(np.diff(ticks) <= 0):
        k = int(np.flatnonzero(np.diff(ticks) <= 0)[0]) + 2
        raise RunFileError(f"{path}: edge {k} does not come after the one before; the edges "
                           "must be in the order they were latched, from one counter")
    return ticks


def import_log(log: Path, out: Path, frequency_hz: float = COUNTER_HZ,
               temperature_log: Path | None = None, pps_log: Path | None = None) -> int:
    """Counter values, one per line (``value``, ``seq value``, or ``seq value celsius``
    with the lab's temperature at that passage), into a run file; ``temperature_log``
    gives the temperatures from a log of their own instead (read_temperature_log), and
    ``pps_log`` the counter values of a 1 PPS reference's edges (read_pps_log), which make
    the run's /reference group.

    Blank lines and ``#`` comments are skipped; a 32-bit counter that wraps is unwrapped;
    anything else is an error naming the line. Returns the number of passages.
    """
    text = _read_text(log)
    extra = read_temperature_log(temperature_log) if temperature_log is not None else None
    pps = read_pps_log(pps_log) if pps_log is not None else None
    out = output_file(out, "-o", overwrite=False)
    seqs, values, temps = [], [], []
    for n, line in _lines(text):
        m = _LINE.match(line)
        if not m:
            raise RunFileError(f"{log}:{n}: expected a counter value (or 'seq value', or "
                               f"'seq value celsius'), got {line[:40]!r}")
        if m.group(3) is not None and m.group(1) is None:
            raise RunFileError(f"{log}:{n}: a temperature column needs the seq column before "
                               "the counter value: 'seq value celsius'")
        seqs.append(int(m.group(1)) if m.group(1) else len(seqs))
        values.append(int(m.group(2)))
        if values[-1] >= 2**62 or seqs[-1] >= 2**31:
            raise RunFileError(f"{log}:{n}: a value of {len(m.group(2))} digits; a counter value "
                               "is below 2^62 (a 32-bit counter, unwrapped)")
        temps.append(float(m.group(3)) if m.group(3) is not None else np.nan)
    if not values:
        raise RunFileError(f"{log}: no counter values")
    t = np.array(temps)
    if np.any(np.isfinite(t)) and extra is not None:
        raise RunFileError(f"{log}: has a temperature column and --temperature was given too; "
                           "use one of them")
    ticks = unwrap32(np.array(values, dtype=np.int64))
    if pps is not None:
        # the two logs are one counter: a PPS log unwrapped on its own may be a wrap apart
        shift = np.rint((ticks[0] - pps[0]) / 2**32).astype(np.int64) * 2**32
        pps = pps + shift
        if pps[-1] < ticks[0] or pps[0] > ticks[-1]:
            raise RunFileError(f"{pps_log}: its edges do not overlap the passages of {log} "
                               "in counter time; is it the same counter and run?")
    w = RunWriter(out, counter_hz=float(frequency_hz))
    w.set_attrs(imported_from=str(log), simulated=False)
    for s, tk in zip(seqs, ticks):
        w.append("counter", ticks=int(tk), seq=s % 65536, host_time=np.nan, session=0)
    if extra is not None:
        rt, rc = extra
        for tk, c in zip(ticks[0] + np.rint(rt * frequency_hz).astype(np.int64), rc):
            w.append("environment", ticks=int(tk), temperature_c=float(c), host_time=np.nan,
                     session=0)
        w.set_attrs(temperature_from=str(temperature_log))
    else:
        for tk, c in zip(ticks[np.isfinite(t)], t[np.isfinite(t)]):
            w.append("environment", ticks=int(tk), temperature_c=float(c), host_time=np.nan,
                     session=0)
    if pps is not None:
        for tk in pps:
            w.append("reference", ticks=int(tk), host_time=np.nan, session=0)
        w.set_attrs(reference_from=str(pps_log))
    w.close("complete", f"imported from {log}")
    return int(ticks.size)
