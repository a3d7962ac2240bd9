"""Synthetic run files with known answers, written through the public run-file writer."""

import numpy as np

from sphbench.runfile import RunWriter

F = 32768.0


def write_run(path, ticks, session=None, segments=None, drive=None, kt=1.07e-3,
              environment=None):
    """A run file with the required core. segments: (start, end, current, settle) rows;
    drive: (tick, current, voltage) rows; kt None leaves out the torque constant;
    environment: (tick, celsius) temperature readings."""
    w = RunWriter(path)
    w.set_attrs("counter", frequency_hz=F)
    if kt is not None:
        w.set_attrs("drive", torque_constant_nm_per_a=kt)
    n = len(ticks)
    session = np.zeros(n, dtype=np.int64) if session is None else np.asarray(session)
    w.append_columns("counter", ticks=np.asarray(ticks, dtype=np.int64),
                     seq=np.arange(n) % 65536, host_time=np.zeros(n), session=session)
    for start, end, cur, settle in segments or []:
        w.append("segments", start_tick=int(start), end_tick=int(end), current_a=cur,
                 settle_tick=int(settle), session=0)
    for t, c, v in drive or []:
        w.append("drive", ticks=int(t), current_a=c, voltage_v=v, tripped=0, host_time=0.0,
                 session=0)
    for t, c in environment or []:
        w.append("environment", ticks=int(t), temperature_c=float(c), host_time=0.0, session=0)
    w.close("complete", "synthetic")
    return path


def passages(n, period=0.2304, t0=1.0, jitter=2e-5, seed=0):
    """Ticks of n passages: true times period*i + t0 with Gaussian jitter, latched by the
    counter (floor of time * 32768)."""
    rng = np.random.default_rng(seed)
    t = t0 + period * np.arange(n) + jitter * rng.standard_normal(n)
    return np.floor(t * F).astype(np.int64)
