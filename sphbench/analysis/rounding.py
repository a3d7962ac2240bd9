"""The counter's rounding when the timing noise is below half a tick: not white noise but a
sawtooth set by the period and an unknown phase. Its pattern in a fit's residual (``sawtooth``,
with the whole-tick flips), and the exact variance of a linear estimate over that phase
(``quantisation_variance``)."""

from __future__ import annotations

import numpy as np

from sphbench.analysis.chronometry import PieceFit, period_weight_coefficients
from sphbench.analysis.estimates import Uncertainty

UNDITHERED = 0.5  # noise rms (in ticks) below which the tick's rounding is not white


QUANT_MAX_PASSAGES = 2_000_000  # beyond, the rounding is taken as white (and it is tiny)


SAW_BLOCKS = 64  # the rounding's phase is found anew in each of this many blocks of a piece


SAW_MIN_BLOCK = 256  # passages: fewer, and a block's phase is found from too few of them


FLIP_WINDOW = 15  # passages around each one whose median is its level, for the flips


WANDER_TICKS = 0.05  # rms of the blocks' phases about the whole series' beyond which it wanders


def _best_phase(frac: np.ndarray, r: np.ndarray, grid: int) -> tuple[float, float]:
    """The phase phi (ticks) whose sawtooth floor(frac + phi) - (frac + phi) leaves the
    least scatter in ``r`` (ticks), on a coarse grid and a fine one around its best; with
    that scatter's rms."""
    from sphbench.analysis._rounding import sawtooth_rms

    best, best_rms = 0.0, np.inf
    frac = np.ascontiguousarray(frac, dtype=np.float64)
    r = np.ascontiguousarray(r, dtype=np.float64)
    for phis in (np.arange(grid) / grid, None):
        if phis is None:
            phis = best + (np.arange(grid) - grid / 2) / grid**2
        rms = sawtooth_rms(frac, r, phis)
        k = int(np.argmin(rms))
        if rms[k] < best_rms:
            best, best_rms = float(phis[k]), float(rms[k])
    return best, best_rms


def sawtooth(residual: np.ndarray, frequency_hz: float, grid: int = 256, sample: int = 1024
             ) -> tuple[np.ndarray, float]:
    """The counter's rounding in a fit's residual (s, one per cycle) on a counter of
    ``frequency_hz`` ticks a second: the sawtooth floor(f_k + phi) - (f_k + phi), f_k the
    fractional part of the counter's phase at the fitted passage time (in ticks: the
    count c_k less the residual, so f_k = frac(-r_k), c_k being whole), whose phase phi (the
    passages' offset within a tick) is found for the whole series and in each of SAW_BLOCKS blocks
    (from strided samples: 16 ``sample`` and ``sample`` passages) as the one that leaves
    the least scatter. A phase found once for the whole series fails where the timing
    noise is below a tick from passage to passage but wanders by a tick over the run
    (white FM under the tick): the rounding's
    pattern then moves with the wander, and one sawtooth left a tick's worth of misfit
    that hid the wander from the noise model (T* quoted 100 times too small). The blocks'
    phases are used where they wander from the whole series' one. Returns (the rounding in
    s, sawtooth and whole-tick flips: _with_flips; the rms in ticks of what the sawtooth
    leaves, each block's mean taken out with the blocks' phases: the timing noise beside
    the rounding from passage to passage, flips included).

    The phase is the fitted passage times' through the counter's own time: f_k follows the
    fit's curvature (a rate trend) and, with a PPS time base, the counter's rate against
    the reference and its wander. frac(k T F), the pattern before this one, took the
    period in reference seconds for ticks of the nominal rate: on a DS3231 1.5 ppm fast
    that slips the pattern by 0.011 tick a cycle, and the misfit passed for a white FM of
    3.4 us a cycle (a simulated 5-minute run's T* quoted at 35 times its error)."""
    r = residual * frequency_hz
    frac = np.mod(-r, 1.0)
    n = r.size
    step = max(1, n // (16 * sample))
    phi0, _ = _best_phase(frac[::step], r[::step], grid)
    v = frac + phi0
    whole = np.floor(v) - v
    whole_rms = float(np.std(r - whole))
    blocks = max(1, min(SAW_BLOCKS, n // SAW_MIN_BLOCK))
    edges = np.linspace(0, n, blocks + 1).astype(int)
    if blocks < 2:
        return _with_flips(whole, r) / frequency_hz, whole_rms
    saw = np.empty(n)
    spread = 0.0
    moved = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        step = max(1, (hi - lo) // sample)
        phi, _ = _best_phase(frac[lo:hi:step], r[lo:hi:step], grid)
        moved.append((phi - phi0 + 0.5) % 1.0 - 0.5)
        v = frac[lo:hi] + phi
        saw[lo:hi] = np.floor(v) - v
        left = r[lo:hi] - saw[lo:hi]
        spread += float(np.sum((left - left.mean()) ** 2))
    # the blocks' own phases only where they wander from the whole series' one: without a
    # wander each block's phase differs from it by its own small error (1e-5 tick with no
    # noise, 0.01 with 2 us), and those steps between blocks would pass for a white FM
    if float(np.sqrt(np.mean(np.square(moved)))) > WANDER_TICKS:
        return _with_flips(saw, r) / frequency_hz, float(np.sqrt(spread / n))
    return _with_flips(whole, r) / frequency_hz, whole_rms


def _with_flips(saw: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``saw`` (ticks) with the whole-tick flips of the residual ``r`` (ticks) added: where
    the timing noise carries a passage across a tick's edge the sawtooth predicts, the count
    differs from it by one, and r - saw jumps by a whole tick from the level of the
    passages around it.
    Those flips are the rounding's too: left in the series they pass for a white PM of a
    quarter tick that hides a white FM wandering under it (their effect on the fit is in
    the scatter quantisation_variance carries)."""
    left = r - saw
    if left.size < FLIP_WINDOW:
        return saw + np.rint(left - np.median(left))
    # the level from the passages around each one (a flip is one passage off by a tick;
    # a block's median would take a wander of more than half a tick for flips)
    half = FLIP_WINDOW // 2
    padded = np.pad(left, half, mode="edge")
    level = np.median(np.lib.stride_tricks.sliding_window_view(padded, FLIP_WINDOW), axis=1)
    return saw + np.rint(left - level)


def quantisation_variance(weights: list[tuple], cycles: list[np.ndarray], period: float,
                          frequency_hz: float, scatter: float) -> float:
    """Variance (s^2) of sum_p sum_k w_k e_k, e_k the timing error of passage k when the
    counter rounds the passage times down and the timing noise is below half a tick: the
    rounding is then not white noise but a sawtooth set by the period and an unknown phase
    phi (one per piece: a reset or a stall gives a new one), plus the ``scatter`` that the
    sawtooth leaves (rms, ticks; the noise and the whole-tick flips it causes near a tick's
    edge) as white noise. ``weights`` as in noise.linear_estimate_variance.

    With f_k the fractional part of k ticks-a-cycle, passage k's error is
    floor(f_k + phi) - f_k - phi ticks, so a piece's sum_k w_k e_k is, as a function of phi,
    E(phi) = -sum_k w_k f_k - phi sum_k w_k + sum_{k: f_k >= 1 - phi} w_k: linear between
    the breakpoints 1 - f_k. Its variance over phi uniform in [0, 1) is computed exactly
    from those pieces (64 random phases, the estimate before this one, left std z 1.2-1.4
    and 3 % beyond 3 on the tick alone: a variance from 64 draws of a long-tailed sawtooth
    sum is mostly low)."""
    ratio = period * frequency_hz  # ticks a cycle
    var = 0.0
    white = 0.0
    for (mean, scale, c0, c1, c2), i in zip(weights, cycles):
        u = (i - mean) / scale
        w = c0 * u + c1 * u * u + c2
        white += float(w @ w)
        var += _sawtooth_variance(np.mod(i * ratio, 1.0), w)
    return (var + scatter * scatter * white) / frequency_hz**2


def _sawtooth_variance(frac: np.ndarray, w: np.ndarray) -> float:
    """Variance over phi ~ U(0, 1) of E(phi) = -w.frac - phi sum(w) + sum of w_k over
    1 - frac_k <= phi (ticks^2): exact, E being linear between its breakpoints."""
    order = np.argsort(-frac, kind="stable")  # breakpoints 1 - frac ascending
    a = 1.0 - frac[order]
    big_w = float(w.sum())
    c = -float(w @ frac) + np.concatenate(([0.0], np.cumsum(w[order])))  # E + phi W on each
    lo = np.concatenate(([0.0], a))
    hi = np.concatenate((a, [1.0]))
    d1, d2, d3 = hi - lo, (hi**2 - lo**2) / 2.0, (hi**3 - lo**3) / 3.0
    m1 = float(np.sum(c * d1 - big_w * d2))
    m2 = float(np.sum(c * c * d1 - 2.0 * c * big_w * d2 + big_w * big_w * d3))
    return max(m2 - m1 * m1, 0.0)


def segment_rounding_uncertainty(pieces: list[PieceFit], white_stderr: float, period: float,
                                 frequency_hz: float, scatter: float) -> Uncertainty:
    """The period's uncertainty (s) of a short segment (a sweep's point) whose rounding is
    not dithered: the counter's rounding over the segment's unknown phase with the
    ``scatter`` (rms, ticks) the sawtooth leaves as white noise (quantisation_variance),
    never below the white figure: the white PM of the segment's T*, beside which analyze
    keeps the steady segment's frequency noises. The oscillator's wander between segments
    shows in the scatter of the points about their line, which the line fit's
    between-point variance carries (isochronism.line_fit)."""
    var = quantisation_variance(period_weight_coefficients(pieces), [p.i for p in pieces],
                                period, frequency_hz, scatter)
    s = max(float(np.sqrt(var)), white_stderr)
    return Uncertainty(s, white_stderr, {"white PM": s * s},
                       "the counter's rounding over the segment's unknown phase, computed "
                       "(the timing noise is below half a tick); the oscillator's noise "
                       "is in the points' scatter about their line")
