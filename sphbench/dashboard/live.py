"""What the dashboard shows of a run, kept up to date from only what was appended.

Each refresh takes the rows a :class:`~sphbench.runfile.RunTail` found since the last one and
updates running sums: cycle indexing per piece (the analysis' own kernel, continued from the
last kept passage), the least-squares period shared by the pieces, one point every
``DECIMATE`` cycles for the plots, the histogram of consecutive periods in counter ticks,
the drive readings and the event log. A refresh of a week-long run then costs what is new.

Times are counter seconds, rates s/day (rho = 86400 (T - T*)/T, positive when slow).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sphbench.analysis.indexing import PieceIndexer, estimate_period
from sphbench.analysis.running import CentredSums, shared_slope
from sphbench.ground.quantities import (
    COUNTER_HZ,
    RATE_WINDOW_CYCLES,
    SECONDS_PER_DAY,
    counter_seconds,
    daily_rate,
)
from sphbench.runfile import RunTail

DECIMATE = 64  # cycles between plotted points
RATE_WINDOW = RATE_WINDOW_CYCLES // DECIMATE  # decimated points in one rate window
MAX_DRIVE_POINTS = 5000


@dataclass
class _Piece:
    """A stretch of one counter session, indexed so far."""

    session: int
    first_tick: int
    indexer: PieceIndexer  # the analysis' indexing rule, fed block by block
    last_tick: int = 0  # the latest tick taken in, settled or not
    sums: CentredSums = field(default_factory=CentredSums)  # the analysis' running fit
    points_i: list = field(default_factory=list)  # decimated cycle index
    points_t: list = field(default_factory=list)  # decimated time from the piece start (s)


class LiveRun:
    """The dashboard's view of the run file at ``path``; :meth:`refresh` reads what is new."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.tail = RunTail(self.path)
        self.pieces: list[_Piece] = []
        self.frequency_hz = COUNTER_HZ  # until the file says (its /counter attribute)
        self.passages = self.missed = self.rejected = 0
        self.hist: Counter[int] = Counter()
        self.drive_t: list[float] = []
        self.drive_i: list[float] = []
        self.drive_v: list[float] = []
        self.env_t: list[float] = []  # temperature readings: counter s, C (NaN: unreadable)
        self.env_c: list[float] = []
        self.events: deque = deque(maxlen=200)
        self.event_counts: Counter[str] = Counter()
        self.attrs: dict = {}
        self.in_progress = False
        self.segments: dict = {}
        self._pending: list[np.ndarray] = []  # first ticks of a piece, until a period is known
        self._pending_session = 0
        self._session_base: dict[int, int] = {}

    # refresh -------------------------------------------------------------------------
    def refresh(self) -> bool:
        """Take in what was appended; True when anything was."""
        up = self.tail.poll()
        self.attrs, self.in_progress, self.frequency_hz = up.attrs, up.in_progress, up.frequency_hz
        c = up.new.get("counter", {})
        ticks = c.get("ticks", np.zeros(0, dtype=np.int64)).astype(np.int64)
        session = c.get("session", np.zeros(ticks.size, dtype=np.int64))
        if ticks.size:
            self._take_passages(ticks, np.asarray(session, dtype=np.int64))
        d = up.new.get("drive", {})
        if d.get("ticks") is not None and d["ticks"].size:
            self.drive_t.extend(counter_seconds(d["ticks"], self.frequency_hz).tolist())
            self.drive_i.extend(d["current_a"].tolist())
            self.drive_v.extend(d["voltage_v"].tolist())
        env = up.new.get("environment", {})
        if env.get("ticks") is not None and env["ticks"].size:
            self.env_t.extend(counter_seconds(env["ticks"], self.frequency_hz).tolist())
            self.env_c.extend(np.asarray(env["temperature_c"], dtype=float).tolist())
        e = up.new.get("events", {})
        if e.get("kind") is not None and len(e["kind"]):
            for t, k, det in zip(e["ticks"], e["kind"], e.get("detail", [""] * len(e["kind"]))):
                tf = float(t)  # a damaged file's NaN tick is an event at no known time
                when = tf / self.frequency_hz if math.isfinite(tf) else None
                self.events.append((when, str(k), str(det)))
                self.event_counts[str(k)] += 1
        if up.new.get("segments"):
            self.segments = up.new["segments"]
        return bool(ticks.size or e.get("kind") is not None and len(e["kind"]))

    def _take_passages(self, ticks: np.ndarray, session: np.ndarray) -> None:
        self.passages += ticks.size
        # split where the session changes or the counter goes backwards (a reset)
        cut = np.flatnonzero((np.diff(session) != 0) | (np.diff(ticks) < 0)) + 1
        for part_t, part_s in zip(np.split(ticks, cut), np.split(session, cut)):
            if part_t.size:
                self._take_piece_part(part_t, int(part_s[0]))

    def _take_piece_part(self, t: np.ndarray, session: int) -> None:
        p = self.pieces[-1] if self.pieces else None
        if p is None or p.session != session or t[0] < p.last_tick:
            # a new piece; its period comes from its first gaps (the analysis' estimate)
            self._pending = [t]
            self._pending_session = session
            p = None
        elif p is not None and not self._pending:
            self._extend(p, t)
            return
        else:
            self._pending.append(t)
        head = np.concatenate(self._pending)
        if head.size < 16:
            return
        self._pending = []
        period = estimate_period(head)  # the analysis' estimate
        new = _Piece(self._pending_session, int(head[0]), PieceIndexer(period), int(head[0]))
        self.pieces.append(new)
        self._extend(new, head)

    def _extend(self, p: _Piece, t: np.ndarray) -> None:
        ix = p.indexer
        p.last_tick = max(p.last_tick, int(t[-1]))
        lead = ix.last
        missed, rejected = ix.missed, ix.rejected
        kept, index = ix.feed(t)
        self.rejected += ix.rejected - rejected
        self.missed += ix.missed - missed
        if not kept.size:
            return
        ts = counter_seconds(kept, self.frequency_hz, p.first_tick)
        p.sums.add(index, ts)
        # consecutive periods (one cycle apart) into the histogram, in counter ticks
        full = np.concatenate([[lead[0]], kept]) if lead else kept
        fi = np.concatenate([[lead[1]], index]) if lead else index
        one = np.diff(fi) == 1
        self.hist.update(np.diff(full)[one].tolist())
        block = index // DECIMATE
        prev_block = lead[1] // DECIMATE if lead else -1
        first = np.flatnonzero(np.diff(np.concatenate([[prev_block], block])) != 0)
        p.points_i.extend(index[first].tolist())
        p.points_t.extend(ts[first].tolist())

    # what the page draws ----------------------------------------------------------------
    def period(self) -> float | None:
        """Least-squares period shared by the pieces (s), each with its own intercept."""
        return shared_slope([p.sums for p in self.pieces])

    def payload(self) -> dict:
        """Every series of the dashboard, decimated, as JSON-ready lists."""
        period = self.period()
        out: dict = {"status": self._status(period), "metadata": self._metadata(),
                     "rate": {"t": [], "rate": []}, "error": {"t": [], "e": []},
                     # the stability is /api/summary's: the analysis' own, never across
                     # drive steps (docs/dashboard.md)
                     "stability": None, "histogram": self._histogram(),
                     "drive": self._drive(), "events": list(self.events)[-60:],
                     "event_counts": dict(self.event_counts),
                     "temperature": self._temperature()}
        if period is None:
            return out
        span = sum((p.last_tick - p.first_tick) / self.frequency_hz for p in self.pieces) or 1.0
        base = 0.0
        for p in self.pieces:
            i = np.asarray(p.points_i, dtype=float)
            t = np.asarray(p.points_t)
            if i.size < 2:
                continue
            c = p.sums.intercept(period)
            start = (p.first_tick - self.pieces[0].first_tick) / self.frequency_hz \
                if p.session == self.pieces[0].session else base
            res = t - period * i - c
            out["error"]["t"].extend((start + t).tolist())
            out["error"]["e"].extend((SECONDS_PER_DAY / span * res).tolist())
            if i.size > RATE_WINDOW:
                w = RATE_WINDOW
                tw = (t[w:] - t[:-w]) / (i[w:] - i[:-w])
                out["rate"]["t"].extend((start + 0.5 * (t[w:] + t[:-w])).tolist())
                out["rate"]["rate"].extend(daily_rate(tw, period).tolist())
            base = start + t[-1]
        return out

    def _histogram(self) -> dict:
        if not self.hist:
            return {"ticks": [], "count": []}
        keys = sorted(self.hist)
        med = keys[len(keys) // 2]
        keys = [k for k in keys if abs(k - med) <= 40]
        return {"ticks": keys, "count": [self.hist[k] for k in keys],
                "tick_s": 1.0 / self.frequency_hz}

    def _drive(self) -> dict:
        n = len(self.drive_t)
        step = max(1, n // MAX_DRIVE_POINTS)
        return {"t": self.drive_t[::step], "current_a": self.drive_i[::step],
                "voltage_v": self.drive_v[::step]}

    def _temperature(self) -> dict | None:
        """The DS3231's readings (C against counter s), or None for a run without them."""
        if not self.env_t:
            return None
        c = np.asarray(self.env_c)
        good = np.isfinite(c)
        n = len(self.env_t)
        step = max(1, n // MAX_DRIVE_POINTS)
        return {"t": self.env_t[::step], "celsius": [v if math.isfinite(v) else None
                                                     for v in self.env_c[::step]],
                "last_c": float(c[good][-1]) if np.any(good) else None,
                "readings": int(np.count_nonzero(good)), "unreadable": int(n - good.sum())}

    def _status(self, period: float | None) -> dict:
        elapsed = _seconds(self.attrs.get("elapsed_s"))
        faults = {k: v for k, v in self.event_counts.items()
                  if k not in ("segment", "end", "resume", "warning")}
        return {"in_progress": self.in_progress, "status": self.attrs.get("status"),
                "counter_time_s": elapsed, "passages": self.passages, "missed": self.missed,
                "rejected": self.rejected, "pieces": len(self.pieces), "faults": faults,
                "period_s": period, "frequency_hz": 1 / period if period else None}

    def _metadata(self) -> dict:
        keys = ("start_utc", "stop_utc", "status", "end_reason", "keithley_identity",
                "keithley_resource", "counter_port", "firmware_version", "protocol_version",
                "sphbench_version", "simulated", "sim_seed", "description", "plan")
        return {k: _plain(self.attrs.get(k)) for k in keys if k in self.attrs}


def _seconds(v) -> float:
    """An attribute in seconds as a finite number, 0.0 for anything else (a crafted or
    damaged file's string or NaN is not drawn, and never stops the page)."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return 0.0
    return x if math.isfinite(x) else 0.0


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
