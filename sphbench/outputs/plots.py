"""PNG plots of an analysis: the paper's figures 28 to 30 (29 with the lab's temperature),
the rate against temperature, the stability, a histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sphbench.ground.quantities import RATE_WINDOW_CYCLES, daily_rate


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

    stamp = _run_stamp(a)

    def save(fig, name):
        path = directory / name
        # the run and its start on every figure: a plot read alone says where it came from
        fig.text(0.995, 0.003, stamp, ha="right", va="bottom", fontsize=6.5, color="0.35")
        # laid out while it is drawn, once (tight_layout draws the figure a second time)
        fig.set_layout_engine("constrained")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)

    step = max(1, ch.n // 20000)  # keep plots light for month-long runs
    # passages on their fitted line, and below what the line hides: the residual
    # t_i - T* i - C in ms (hundreds of thousands of points on a straight line show nothing)
    fig, (ax, rx) = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1]})
    for j, (q, c, r) in enumerate(zip(ch.pieces, ch.intercepts, ch.residuals)):
        label = f"piece {j + 1}" if j < 5 else None
        ax.plot(q.i[::step], q.t[::step], ".", ms=2, label=label)
        ii = np.array([q.i[0], q.i[-1]])
        ax.plot(ii, ch.period * ii + c, "k-", lw=0.8)
        rx.plot(q.i[::step], 1e3 * r[::step], ".", ms=1)
    ax.set(ylabel="t_i (s, from the piece's first passage)",
           title=f"Passages and linear fit, T* = {ch.period * 1e3:.6f} ms (cf. paper fig. 28)")
    rx.set(xlabel="cycle index i", ylabel="t_i - T* i - C (ms)")
    rx.axhline(0, color="k", lw=0.6)
    save(fig, "fig28_passages_fit.png")

    temps = _piece_temperatures(a)
    if temps is None:
        fig, ax = plt.subplots(figsize=(7, 4))
        tx = None
    else:
        fig, (ax, tx) = plt.subplots(2, 1, figsize=(7, 6), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 2]})
    offset = 0.0
    same = a.thermal is not None and a.thermal_pieces is ch.pieces
    for j, (q, e) in enumerate(zip(ch.pieces, ch.errors_s_per_day)):
        hours = (offset + q.t[::step]) / 3600
        ax.plot(hours, e[::step], "-", lw=0.8, color="C0",
                label="e_i" if j == 0 else None)
        if same:
            ax.plot(hours, a.thermal.errors_s_per_day[j][::step], "-", lw=0.8, color="C2",
                    label=f"temperature-corrected ({a.thermal.coefficient:+.2f} s/day/K)"
                    if j == 0 else None)
        if tx is not None and temps[j][0].size:
            tx.step((offset + temps[j][0]) / 3600, temps[j][1], where="post", lw=0.8,
                    color="C3")
        offset += q.t[-1]
    ax.set(ylabel="e_i (s/day)", title="Time error against the best-fit period "
                                       "(cf. paper fig. 29)")
    if same:
        ax.legend(fontsize=8)
    when = ("time (h, GPS reference)" if a.timebase is not None and a.timebase.referenced
            else "counter time (h)")
    if tx is None:
        ax.set(xlabel=when)
    else:
        tx.set(xlabel=when, ylabel="lab temperature (°C)")
        tx.grid(True, alpha=0.3)
    save(fig, "fig29_time_error.png")

    if a.thermal is not None:
        from sphbench.analysis.temperature import windowed_rates

        t = a.thermal
        x, y = windowed_rates(a.thermal_pieces, t.passage_c, t.period_s)
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(x, y, ".", ms=4, alpha=0.6, label="10-minute windows")
        if x.size:
            xx = np.linspace(x.min(), x.max(), 2)
            ax.plot(xx, t.coefficient * (xx - t.reference_c), "-", color="C3",
                    label=f"fit {t.coefficient:+.3f} +- {t.coefficient_u.stderr:.3f} s/day/K")
        ax.axhline(0, color="k", lw=0.5)
        ax.legend(fontsize=8)
        ax.set(xlabel="lab temperature (°C, DS3231)",
               ylabel=f"rate against T* at {t.reference_c:.2f} °C (s/day)",
               title="Rate against temperature")
        save(fig, "rate_vs_temperature.png")

    if a.iso is not None:
        save(isochronism_figure(plt, a.iso, a.prediction), "fig30_rate_vs_energy.png")

    if a.stability is not None:
        save(stability_figure(plt, a.stability), "allan_deviation.png")

    if a.timebase is not None and a.timebase.referenced:
        save(timebase_figure(plt, a.timebase), "timebase.png")

    if a.positions is not None:
        save(positions_figure(plt, a.positions), "rate_by_position.png")
        save(errors_by_position_figure(plt, a), "time_error_by_position.png")

    rate = rate_series(a)
    if rate is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        hours, rho = rate
        ax.plot(hours, rho, "-", lw=0.8, color="C0")
        ax.axhline(0, color="k", lw=0.5)
        ax.grid(True, alpha=0.3)
        ax.set(xlabel="counter time (h)", ylabel="rate (s/day, + = slow)",
               title=f"Rate over a moving window of {RATE_WINDOW_CYCLES} periods, against T*")
        save(fig, "rate_vs_time.png")

    if ch.periods.size:
        fig, (ax, rx) = plt.subplots(1, 2, figsize=(9, 4))
        # one bin a counter tick (30.5 us): the periods are whole numbers of ticks
        tick = 1.0 / a.run.frequency_hz
        k = np.rint(ch.periods / tick)
        lo, hi = int(k.min()), int(k.max())
        if hi - lo > 400:  # a stall or a gap: the core of the distribution
            lo, hi = (int(v) for v in np.percentile(k, [0.5, 99.5]))
        edges = (np.arange(lo, hi + 2) - 0.5) * tick * 1e3
        ax.hist(ch.periods * 1e3, bins=edges)
        ax.set(xlabel=f"period T_i (ms); bins are counter ticks ({tick * 1e6:.1f} us)",
               ylabel="count", title="Periods between passages")
        ax.locator_params(axis="x", nbins=4)
        # what the whole ticks hide: the passages' residuals, each piece about its own
        # quadratic (rate and rate trend, so that a drift does not fill the histogram), in us
        parts = []
        for q, res in zip(ch.pieces, ch.residuals):
            if q.t.size > 8:
                x = q.i - q.i.mean()
                parts.append(res - np.polyval(np.polyfit(x, res, 2), x))
        if parts:
            r = np.concatenate(parts) * 1e6
            lo_r, hi_r = np.percentile(r, [0.5, 99.5])
            rx.hist(r, bins=60, range=(lo_r, hi_r), color="C1")
        rx.set(xlabel="passage time about a quadratic (us)", ylabel="count",
               title="Residuals of the passages")
        save(fig, "period_histogram.png")
    return files


def rate_series(a) -> tuple[np.ndarray, np.ndarray] | None:
    """(counter hours, rate s/day + = slow) over a moving window of RATE_WINDOW_CYCLES
    periods, each piece on its own, against T*; None for a run shorter than a window."""
    ch = a.chrono
    hours, rates, offset = [], [], 0.0
    w = RATE_WINDOW_CYCLES
    for q in ch.pieces:
        if q.t.size > w:
            tw = (q.t[w:] - q.t[:-w]) / (q.i[w:] - q.i[:-w])
            step = max(1, tw.size // 4000)
            hours.append((offset + 0.5 * (q.t[w:] + q.t[:-w]))[::step] / 3600)
            rates.append(daily_rate(tw, ch.period)[::step])
        offset += float(q.t[-1])
    if not hours:
        return None
    return np.concatenate(hours), np.concatenate(rates)


def _run_stamp(a) -> str:
    """The run's file name and start (UTC), for a figure's corner."""
    start = str(a.run.attrs.get("start_utc") or "")[:19].replace("T", " ")
    return f"{Path(str(a.run.path)).name}" + (f", started {start} UTC" if start else "")


def _piece_temperatures(a):
    """Per piece of the chronometry, the readings as (time s in the piece, C); None for a
    run without readings."""
    env = a.run.environment
    if env is None or not np.any(np.isfinite(env["temperature_c"])):
        return None
    from sphbench.analysis.temperature import readings_of

    if a.readings is not None and a.trend is a.chrono:
        rd = a.readings  # the analysis took them for these very pieces
    else:
        sess = a.run.session
        piece_session = [None if sess is None else int(sess[p.first_event])
                         for p in a.indexed.pieces]
        rd = readings_of(a.run, a.chrono.pieces, piece_session)
    return list(zip(rd.times, rd.celsius))


def positions_figure(plt, pa):
    """Each position's rate against the reference with its 1-sigma bar, the model's beside."""
    model = [q.model_rate_s_per_day for q in pa.points]
    has_model = all(m is not None for m in model)
    if has_model:  # the differences from the model are where the error bars can be seen
        fig, (ax, rx) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True,
                                     gridspec_kw={"height_ratios": [3, 1.4]})
    else:
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
    x = np.arange(len(pa.points))
    y = np.array([q.rate_s_per_day for q in pa.points])
    e = np.array([q.rate_stderr_s_per_day for q in pa.points])
    if has_model:
        ax.plot(x, model, "s", mfc="none", ms=11, color="tab:orange", label="model", zorder=2)
        rx.errorbar(x, y - np.array(model), yerr=e, fmt="o", ms=5, capsize=4, color="tab:blue")
        rx.axhline(0, color="tab:orange", lw=1)
        rx.set(ylabel="measured - model\n(s/day)")
    ax.errorbar(x, y, yerr=e, fmt="o", ms=5, capsize=4, color="tab:blue",
                label="measured (1 sigma)", zorder=3)
    for xi, yi in zip(x, y):
        ax.annotate(f"{yi:+.3f}", (xi, yi), textcoords="offset points", xytext=(8, -3),
                    fontsize=8)
    (rx if has_model else ax).set_xticks(
        x, [f"{q.name}\n({q.position_class or 'vector'})" for q in pa.points])
    ax.axhline(0, color="k", lw=0.5)
    ax.set(ylabel=f"rate against {pa.reference} (s/day, + = slow)",
           title="Rate by position of the bench")
    ax.legend(fontsize=8)
    fig.set_layout_engine("constrained")
    return fig


def errors_by_position_figure(plt, a):
    """e_i against time, coloured by the position the bench was in (grey: turning and
    settling, left out of the positions' fits)."""
    ch = a.chrono
    seg = a.run.segments
    fig, ax = plt.subplots(figsize=(7, 4))
    colours = {q.name: f"C{k}" for k, q in enumerate(a.positions.points)}
    step = max(1, ch.n // 20000)
    offset = 0.0
    labelled = set()
    f = a.run.frequency_hz
    for q, e in zip(ch.pieces, ch.errors_s_per_day):
        ticks = q.t_origin_tick + np.rint(q.t * f).astype(np.int64)
        hours = (offset + q.t) / 3600
        ax.plot(hours[::step], e[::step], ".", ms=1, color="0.75")
        for k in range(len(seg)):
            name = str(seg["position"][k])
            end = int(seg["end_tick"][k]) if int(seg["end_tick"][k]) >= 0 else np.iinfo(np.int64).max
            sel = (ticks >= int(seg["settle_tick"][k])) & (ticks <= end)
            if np.any(sel):
                label = name if name not in labelled else None
                labelled.add(name)
                ax.plot(hours[sel][::step], e[sel][::step], ".", ms=1.5, color=colours.get(name, "k"),
                        label=label)
        offset += q.t[-1]
    ax.set(xlabel="time (h)", ylabel="e_i (s/day)",
           title="Time error by position (grey: turning and settling)")
    ax.legend(fontsize=8, markerscale=6)
    fig.set_layout_engine("constrained")
    return fig


def timebase_figure(plt, tb):
    """The counter against the 1 PPS: its frequency offset over each knot interval (ppm),
    gaps shaded, and the edges' residuals from the map (us: the counter's rounding, the
    receiver's jitter), glitched edges marked."""
    m = max(tb.maps.values(), key=lambda q: q.span_s)
    t0 = m.origin_tick / tb.frequency_hz
    fig, (ax, rx) = plt.subplots(2, 1, figsize=(7, 5.6), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 2]})
    mid, y = m.windowed_offset()
    ax.plot((t0 + mid) / 3600, 1e6 * y, ".", ms=3, color="0.6",
            label="in 256 s windows (the DS3231's 64 s steps and the rounding)")
    ax.step((t0 + m.knots) / 3600, 1e6 * np.append(m.y, m.y[-1]), where="post", color="C0",
            label="the map, per knot interval")
    ax.axhline(tb.offset_ppm, color="C3", lw=1,
               label=f"mean {tb.offset_ppm:+.4f} +- {tb.offset_u_ppm:.4f} ppm")
    for a_, b_ in m.gaps:
        for axis in (ax, rx):
            axis.axvspan((t0 + a_) / 3600, (t0 + b_) / 3600, color="0.85", zorder=0)
    ax.set(ylabel="frequency offset (ppm, fast > 0)",
           title=f"Time base: the DS3231 against the GPS 1 PPS ({tb.edges} edges, "
                 f"{tb.missing_edges} missing)")
    ax.legend(fontsize=8)
    step = max(1, m.c.size // 20000)
    r = (m.n - m.c) - m.correction(m.c)
    rx.plot((t0 + m.c[::step]) / 3600, 1e6 * r[::step], ".", ms=1, color="C0")
    if tb.glitches:
        g = (np.asarray(tb.glitch_ticks) - m.origin_tick) / tb.frequency_hz
        rx.plot((t0 + g) / 3600, np.zeros(g.size), "x", color="C3", ms=8,
                label="glitched edges (left out)")
        rx.legend(fontsize=8)
    rx.set(xlabel="counter time (h)", ylabel="edge residual (us)")
    fig.set_layout_engine("constrained")
    return fig


def isochronism_figure(plt, iso, prediction=None):
    """Paper fig. 30: the rate of each segment against 100 dE/E0 with its error bar, the
    weighted line that the summary prints (the headline), the model's rates beside, and
    the residuals from the line below. Each label sits once per current."""
    fig, (ax, ar) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 1.3]})
    x = np.array([s.energy_percent_e0 for s in iso.segments])
    y = np.array([s.rate_s_per_day for s in iso.segments])
    err = iso.rate_stderr
    fit = iso.e0
    if prediction:
        # open markers, larger and drawn first: visible around the measured points
        ax.plot(x, [p["rate_s_per_day"] for p in prediction], "s", mfc="none", ms=10,
                color="tab:orange", label="model", zorder=2)
    nom = np.array([bool(s.nominal) for s in iso.segments])
    fitted = ~nom if iso.off_nominal else np.ones_like(nom)
    ax.errorbar(x[fitted], y[fitted], yerr=err[fitted], fmt="o", ms=4, capsize=3,
                color="tab:blue", label="measured (1 sigma)", zorder=3)
    if not np.all(fitted):
        # a nominal segment's rate is zero by construction: the reference, not a point
        ax.errorbar(x[~fitted], y[~fitted], yerr=err[~fitted], fmt="D", ms=4, capsize=3,
                    color="tab:gray", label="nominal (the reference, not fitted)", zorder=3)
    labelled = set()
    for s, xi, yi in zip(iso.segments, x, y):
        key = round(s.set_current_a * 1e3, 3)
        if key in labelled:
            continue
        labelled.add(key)
        ax.annotate(f"{s.current_a * 1e3:.0f} mA", (xi, yi), textcoords="offset points",
                    xytext=(6, 6), fontsize=8)
    if np.isfinite(fit.slope):
        xx = np.linspace(x.min(), x.max(), 2)
        chi = f", chi2/dof {fit.chi2_dof:.3g}" if np.isfinite(fit.chi2_dof) else ""
        ax.plot(xx, fit.slope * xx + fit.intercept, "-", color="tab:green", zorder=1,
                label=f"fit {fit.slope:+.4f} +- {fit.slope_stderr:.2g} s/day per %{chi}")
        r = y - (fit.slope * x + fit.intercept)
        ar.errorbar(x[fitted], r[fitted], yerr=err[fitted], fmt="o", ms=4, capsize=3,
                    color="tab:blue")
        ar.axhline(0, color="tab:green", lw=1)
    ax.legend(fontsize=8)
    ax.set(ylabel="rate rho (s/day)",
           title="Daily rate against the maintaining energy (cf. paper fig. 30)")
    ar.set(xlabel="100 dE/E0 (% of the nominal segment's maintaining torque)",
           ylabel="residual (s/day)")
    fig.set_layout_engine("constrained")
    return fig


def stability_figure(plt, st):
    """sigma_y(tau) for ADEV, MDEV, HDEV with their 68.3 % intervals and the noise type
    identified at each tau; TDEV (s) on its own panel below."""
    fig, (ax, tx) = plt.subplots(2, 1, figsize=(7, 7), sharex=True,
                                 gridspec_kw={"height_ratios": [3, 2]})
    tau = st.tau
    for dev, fmt, label in ((st.adev, "o-", "ADEV (overlapping Allan)"),
                            (st.mdev, "s-", "MDEV (modified Allan)"),
                            (st.hdev, "^-", "HDEV (overlapping Hadamard, drift-free)"),
                            (st.totdev, "v:", "TOTDEV (total, for the long taus)")):
        ok = np.isfinite(dev.value)
        ax.errorbar(tau[ok], dev.value[ok], yerr=[dev.value[ok] - dev.lo[ok],
                                                  dev.hi[ok] - dev.value[ok]],
                    fmt=fmt, ms=3, capsize=2, lw=1, label=label,
                    color="C7" if dev is st.totdev else None)
    floor = st.tick_floor
    if floor is not None:
        ax.plot(tau, floor, "--", color="0.4", lw=1,
                label="counter tick, white rounding: tick / (2 tau)")
        dom = st.tick_dominated
        if np.any(dom):
            ax.plot(tau[dom], st.adev.value[dom], "o", ms=9, mfc="none", color="0.3",
                    label="tick dominates (no noise type)")
    drift = st.drift_dominated
    if np.any(drift):
        ax.plot(tau[drift], st.adev.value[drift], "s", ms=10, mfc="none", color="C4",
                label="a frequency drift is most of the ADEV (read HDEV)")
    # the table's noise column, written once where it changes, above the ADEV points: the
    # noise identified, or the drift where it is most of the ADEV (not why none is named)
    last = None
    for t, a, v, d, name in zip(tau, st.alpha, st.adev.value, drift, st.noise_labels):
        if (np.isfinite(a) or d) and np.isfinite(v) and name != last:
            ax.annotate(name, (t, v), textcoords="offset points",
                        xytext=(2, 8), fontsize=7, ha="left", rotation=30)
            last = name
    ax.set(xscale="log", yscale="log", ylabel=r"$\sigma_y(\tau)$, fractional frequency",
           title="Frequency stability, from the time error x_i\n(bars: 68.3 % intervals, "
                 "Greenhall's edf)")
    tops = [d.hi[np.isfinite(d.hi)] for d in (st.adev, st.mdev, st.hdev, st.totdev)]
    tops = np.concatenate(tops)
    if tops.size:
        # room above the highest bar for the noise names, inside the axes, under the title
        ax.set_ylim(top=float(tops.max()) * 6)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    ok = np.isfinite(st.tdev.value)
    tx.errorbar(tau[ok], st.tdev.value[ok], yerr=[st.tdev.value[ok] - st.tdev.lo[ok],
                                                  st.tdev.hi[ok] - st.tdev.value[ok]],
                fmt="d-", ms=3, capsize=2, lw=1, color="C3", label="TDEV")
    tx.set(xscale="log", yscale="log", xlabel=r"averaging time $\tau$ (s)",
           ylabel=r"$\sigma_x(\tau)$, time deviation (s)")
    tx.grid(True, which="both", alpha=0.3)
    tx.legend(fontsize=8)
    return fig
