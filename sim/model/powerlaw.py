"""Power-law noise series: the flicker filter that both the runs of known truth
(sim/twins/truth.py) and the analysis' calibrated noise factors (sphbench.analysis.noise)
draw from, so the two simulate the same 1/f noise."""

from __future__ import annotations

import numpy as np


def flicker_noise(n: int, rng: np.random.Generator, draws: int = 1) -> np.ndarray:
    """``draws`` rows of n samples of flicker noise (spectrum 1/f) from unit white noise
    by the Kasdin and Walter (1992) filter h_0 = 1, h_k = h_{k-1} (k - 1/2) / k (FFT,
    length 2n). Its Allan variance is flat at 2 ln 2 / pi."""
    k = np.arange(1, n)
    h = np.concatenate([[1.0], np.cumprod((k - 0.5) / k)])
    size = 2 * n
    w = rng.standard_normal((draws, n))
    return np.fft.irfft(np.fft.rfft(h, size) * np.fft.rfft(w, size, axis=-1), size,
                        axis=-1)[:, :n]
