"""Runs of known truth: the ticks a 32768 Hz counter latches for passages of a known period,
a known frequency drift and known power-law noise, with the mishaps a bench has (a late
passage, a reset, a gap, missed or doubled passages). The calibration of the analysis'
uncertainties (benchmarks/calibration.py, tests/test_calibration.py) runs on these.

The phase noise x (s) added to the ideal passage times t_i = t0 + T i + D (T i)^2 is a sum
of power laws of the fractional frequency y, each given by its size in seconds:

- white PM: x_i = s e_i (``white_pm_s`` = s, the rms of x);
- white FM: x is a random walk, step rms ``white_fm_s`` (s per cycle);
- flicker FM: y has a 1/f spectrum; x_i = s sum_{j<=i} z_j with z unit-variance flicker
  noise of the Kasdin & Walter (1992) filter, ``flicker_fm_s`` = s (s per cycle);
- random-walk FM: x is the double sum of steps of rms ``rw_fm_s`` (s per cycle^2).

With D the drift coefficient (1/s), the rate trend is 2 D 86400^2 s/day per day.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from sphbench.ground.quantities import COUNTER_HZ
from sphbench.sim.model.powerlaw import flicker_noise

SECONDS_PER_DAY = 86400.0


@dataclass(frozen=True)
class Noise:
    """Sizes of the four power laws of the phase noise (see the module docstring), in s."""

    white_pm_s: float = 0.0
    white_fm_s: float = 0.0
    flicker_fm_s: float = 0.0
    rw_fm_s: float = 0.0


@dataclass(frozen=True)
class Case:
    """One kind of run: ``n`` passages of a period drawn in [period_lo_s, period_hi_s] (so the
    tick's phase differs from run to run), ``noise``, a drift coefficient ``drift`` (1/s) and
    the mishaps (each off at its default):

    late_s: one passage at ``late_at`` (fraction of the run) that much late (s);
    gap_cycles: that many passages absent from the middle (the counter runs on);
    reset: the counter restarts from another value at the middle (a new session);
    missing: share of passages absent at random; double: one passage latched twice 0.5 ms apart;
    reference: the counter counts a DS3231 (an offset drawn in +-2 ppm, its 64 s steps) and a
    GPS 1 PPS (30 ns jitter) is latched beside the passages: the truth is in true seconds;
    pps_outage_s: that long without PPS edges from the middle of the run (s).
    """

    name: str
    noise: Noise
    n: int = 20_000
    drift: float = 0.0
    late_s: float = 0.0
    late_at: float = 0.5
    gap_cycles: int = 0
    reset: bool = False
    missing: float = 0.0
    double: bool = False
    period_lo_s: float = 0.2370
    period_hi_s: float = 0.2386
    reference: bool = False
    pps_outage_s: float = 0.0


@dataclass
class KnownRun:
    """The ticks (int64) and counter sessions of a run, and the truth it was made from:
    the period (s), the rate trend (s/day per day) and the index of a displaced passage."""

    ticks: np.ndarray
    session: np.ndarray
    period_s: float
    rate_trend: float
    frequency_hz: float = COUNTER_HZ
    displaced: list[int] = field(default_factory=list)
    reference_ticks: np.ndarray | None = None  # counter ticks of the PPS edges, if any


def phase_noise(noise: Noise, n: int, rng: np.random.Generator) -> np.ndarray:
    """The phase noise x (s) of n passages, the four power laws summed."""
    x = np.zeros(n)
    if noise.white_pm_s:
        x += noise.white_pm_s * rng.standard_normal(n)
    if noise.white_fm_s:
        x += np.cumsum(noise.white_fm_s * rng.standard_normal(n))
    if noise.flicker_fm_s:
        x += np.cumsum(noise.flicker_fm_s * flicker_noise(n, rng)[0])
    if noise.rw_fm_s:
        x += np.cumsum(np.cumsum(noise.rw_fm_s * rng.standard_normal(n)))
    return x


def known_run(case: Case, seed: int) -> KnownRun:
    """One run of ``case`` with the random draws of ``seed``."""
    rng = np.random.default_rng(seed)
    period = float(rng.uniform(case.period_lo_s, case.period_hi_s))
    n = case.n
    i = np.arange(n, dtype=float)
    t = 1.0 + float(rng.uniform(0, 1)) + period * i + case.drift * (period * i) ** 2
    ideal = t.copy()
    t += phase_noise(case.noise, n, rng)
    keep = np.ones(n, bool)
    displaced = []
    if case.late_s:
        k = min(max(int(case.late_at * n), 1), n - 2)
        t[k] += case.late_s
        displaced.append(k)
    if case.gap_cycles:
        a = n // 2 - case.gap_cycles // 2
        keep[a:a + case.gap_cycles] = False
    if case.missing:
        keep &= rng.uniform(size=n) >= case.missing
        keep[0] = keep[-1] = True
    reference = None
    if case.reference:
        # the counter's clock is a DS3231: latched through its phase, as the twins latch
        from sphbench.sim.twins.rtc import Rtc, RtcParams

        rtc = Rtc(RtcParams(offset_ppm=float(rng.uniform(-2.0, 2.0))), seed)
        ticks = np.floor(rtc.phase(t)).astype(np.int64)
        sec = np.arange(1, int(t[-1]) + 1, dtype=float)
        if case.pps_outage_s:
            mid = 0.5 * (t[0] + t[-1])
            sec = sec[(sec < mid) | (sec >= mid + case.pps_outage_s)]
        edges = sec + 30e-9 * rng.standard_normal(sec.size)
        reference = np.floor(rtc.phase(edges)).astype(np.int64)
    else:
        ticks = np.floor(t * COUNTER_HZ).astype(np.int64)
    session = np.zeros(n, dtype=np.int64)
    if case.reset:
        # the Uno restarts: its counter starts from zero at an instant nobody knows
        k = n // 2
        start = ticks[k] - int(rng.integers(1000, 100_000))
        ticks[k:] -= start
        session[k:] = 1
    ticks, session = ticks[keep], session[keep]
    if case.double:
        k = ticks.size // 3
        ticks = np.insert(ticks, k + 1, ticks[k] + int(0.0005 * COUNTER_HZ))
        session = np.insert(session, k + 1, session[k])
    if case.drift:
        # with a drift the period changes; T* estimates the run's mean, the least-squares
        # slope of the ideal times over the passages kept
        period = float(np.polyfit(i[keep], ideal[keep], 1)[0])
    trend = 2.0 * case.drift * SECONDS_PER_DAY**2
    return KnownRun(ticks, session, period, trend, COUNTER_HZ, displaced, reference)


BASE = Noise(white_pm_s=20e-6, white_fm_s=2e-6)

CATALOGUE = [
    Case("white PM", Noise(white_pm_s=20e-6)),
    Case("white FM", Noise(white_pm_s=20e-6, white_fm_s=2e-6)),
    Case("random-walk FM, strong", replace(BASE, rw_fm_s=1e-8)),
    Case("random-walk FM, weak", replace(BASE, rw_fm_s=1e-9)),
    Case("flicker FM, strong", replace(BASE, flicker_fm_s=2e-6)),
    Case("flicker FM, weak", replace(BASE, flicker_fm_s=3e-7)),
    Case("drift", BASE, drift=2e-11),
    Case("missing passages (1 %)", BASE, missing=0.01),
    Case("a double passage", BASE, double=True),
    Case("a counter reset", BASE, reset=True),
    Case("a gap of 2000 cycles", BASE, gap_cycles=2000),
    Case("one passage 5 ms late, middle", BASE, late_s=5e-3),
    Case("one passage 5 ms late, near the end", BASE, late_s=5e-3, late_at=0.999),
    Case("one passage 60 ms late", BASE, late_s=60e-3),
    # a sweep segment's length: the white FM crosses the white PM near 300 cycles and is
    # most of no tau, yet 30 times the white PM in T*'s error
    Case("white FM below the white PM, 1160 passages", BASE, n=1160),
    Case("3 passages", BASE, n=3),
    Case("5 passages", BASE, n=5),
    Case("20 passages", BASE, n=20),
    Case("the tick alone", Noise()),
    # the oscillator's noise under half a tick: the counter's rounding is not dithered, and
    # dominates the short taus (with 20,000 passages and a 1e-8 s walk: std z 1.26 in 100
    # runs, heavy-tailed like the strong random walk's; docs/notes/analysis-record.md)
    # white FM under the tick: 0.2 us a cycle wanders the phase by about a tick over the
    # run while the passages scatter by 2 us: the rounding's pattern moves with the wander
    Case("white FM under the tick", Noise(white_pm_s=2e-6, white_fm_s=2e-7)),
    # 2 us a cycle of white FM under the tick, 5000 passages: the taus the tick dominates
    # are left out of the model's fit, and the three long ones left can fall as white PM
    # does (std z 11.9, one run z = 119, until the shortest tau bounded the white PM)
    Case("white FM under the tick, 5000 passages", Noise(white_pm_s=2e-6, white_fm_s=2e-6),
         n=5000),
    Case("random-walk FM under the tick, 100000 passages", Noise(white_pm_s=2e-6, rw_fm_s=3e-9),
         n=100_000),
    Case("PPS reference", BASE, reference=True),
    Case("PPS reference, a 10-minute outage", BASE, reference=True, pps_outage_s=600.0),
    # under the tick with a PPS: the rounding's pattern is set by the DS3231's ticks a
    # cycle, not the nominal rate's (T* quoted at 8 times its error while it was), and the
    # DS3231's 64 s steps wander the counter's phase by microseconds that a 20-minute map
    # must measure (a rate trend quoted at a seventh of its error while it did not)
    Case("PPS reference under the tick, 5000 passages",
         Noise(white_pm_s=2e-6, white_fm_s=2e-7), n=5000, reference=True),
]


def case_named(name: str) -> Case:
    """The catalogue's case called ``name``."""
    for c in CATALOGUE:
        if c.name == name:
            return c
    raise KeyError(f"no case {name!r}; known: " + ", ".join(c.name for c in CATALOGUE))


@dataclass
class ThermalRun:
    """A simulated bench's run under a temperature swing: the reference passages' ticks
    (int64), the DS3231's readings (counter ticks int64, degrees C), the bench's parameters
    as dotted names, and the linear law's rate coefficient (s/day per K)."""

    ticks: np.ndarray
    reading_ticks: np.ndarray
    reading_c: np.ndarray
    params: dict
    linear_coefficient: float
    frequency_hz: float = COUNTER_HZ


def thermal_run(seed: int, hours: float = 6.0, swing_k: float = 1.0,
                period_s: float = 86400.0) -> ThermalRun:
    """A run of the simulated bench (sim/twins/bench.py, every one of its noises) whose lab
    temperature swings by ``swing_k`` from coldest to warmest over ``period_s`` (the run
    starts at the swing's mean: 6 h of a daily swing rise to its top), latched
    by its RTC as the counter twin latches them, with the DS3231's readings every 64 s of
    counts: for the calibration of the thermal coefficient."""
    from sphbench.sim.model.thermal import ThermalParams
    from sphbench.sim.twins.bench import BenchParams, SimulatedBench

    span = hours * 3600.0
    thermal = ThermalParams(amplitude_k=swing_k / 2.0, period_s=period_s)
    params = BenchParams(thermal=thermal)
    bench = SimulatedBench(params, seed=seed)
    bench.set_drive(setpoint=params.start_current_a, output=True)
    t = 0.0
    while t < span:  # chunks of a minute: the drive follows the crank as the twins' does
        t = min(t + 60.0, span)
        bench.advance(t)
    ticks = bench.ground_truth()[:, 2].astype(np.int64)
    # the firmware reads every 64 s of counts, at a phase of the chip's own 64 s conversions
    # that is set when both start and unknown: drawn for each run (fixed, every reading would
    # be as old as the last conversion could be, a 64 s lag of the temperature in every seed)
    phase = int(np.random.default_rng([seed, 0x64]).integers(0, 64 * 32768))
    counts = np.arange(64 * 32768 + phase, int(ticks[-1]), 64 * 32768, dtype=np.int64)
    when = bench.rtc.time_of_phase(counts.astype(float))
    celsius = bench.thermometer.register(when) * 0.25
    return ThermalRun(ticks, counts, celsius, params.flat(), thermal.rate_coefficient())
