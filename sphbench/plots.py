"""PNG plots of an analysis: the paper's figures 28 to 30, the Allan deviation, a histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_plots(a, directory: Path) -> list[Path]:
    """Write every plot of analysis ``a`` into ``directory``; returns the files."""
    plt = _plt()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    ch = a.chrono
    files: list[Path] = []

    def save(fig, name):
        path = directory / name
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)

    step = max(1, ch.n // 20000)  # keep plots light for month-long runs
    fig, ax = plt.subplots(figsize=(7, 4))
    for j, (q, c) in enumerate(zip(ch.pieces, ch.intercepts)):
        ax.plot(q.i[::step], q.t[::step], ".", ms=2, label=f"piece {j + 1}" if j < 5 else None)
        ii = np.array([q.i[0], q.i[-1]])
        ax.plot(ii, ch.period * ii + c, "k-", lw=0.8)
    ax.set(xlabel="cycle index i", ylabel="t_i (s, from the piece's first passage)",
           title=f"Passages and linear fit, T* = {ch.period * 1e3:.6f} ms (cf. paper fig. 28)")
    save(fig, "fig28_passages_fit.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    offset = 0.0
    for q, e in zip(ch.pieces, ch.errors_s_per_day):
        ax.plot((offset + q.t[::step]) / 3600, e[::step], "-", lw=0.6)
        offset += q.t[-1]
    ax.set(xlabel="counter time (h)", ylabel="e_i (s/day)",
           title="Time error against the best-fit period (cf. paper fig. 29)")
    save(fig, "fig29_time_error.png")

    if a.iso is not None:
        fig, ax = plt.subplots(figsize=(6, 4))
        x = np.array([s.energy_percent for s in a.iso.segments])
        y = np.array([s.rate_s_per_day for s in a.iso.segments])
        ax.plot(x, y, "o", label="measured")
        if np.isfinite(a.iso.slope):
            xx = np.linspace(x.min(), x.max(), 2)
            ax.plot(xx, a.iso.slope * xx + a.iso.intercept, "-",
                    label=f"fit {a.iso.slope:+.3f} s/day per %")
        if a.prediction:
            ax.plot(x, [p["rate_s_per_day"] for p in a.prediction], "x", label="model")
        ax.legend()
        ax.set(xlabel="E% = 100 dE/E", ylabel="rate rho (s/day)",
               title="Daily rate against relative energy (cf. paper fig. 30)")
        save(fig, "fig30_rate_vs_energy.png")

    if a.stability is not None:
        st = a.stability
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.errorbar(st.tau, st.adev, yerr=[st.adev - st.adev_lo, st.adev_hi - st.adev],
                    fmt="o-", ms=3, label="overlapping ADEV")
        ax.errorbar(st.tau, st.mdev, yerr=[st.mdev - st.mdev_lo, st.mdev_hi - st.mdev],
                    fmt="s-", ms=3, label="modified ADEV")
        ax.set(xscale="log", yscale="log", xlabel="tau (s)", ylabel="deviation",
               title="Stability of the time-error series")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        save(fig, "allan_deviation.png")

    if ch.periods.size:
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.hist(ch.periods * 1e3, bins=80)
        ax.set(xlabel="period T_i (ms)", ylabel="count", title="Periods between passages")
        save(fig, "period_histogram.png")
    return files
