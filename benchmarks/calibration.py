"""Are the quoted uncertainties honest? Monte Carlo over runs of known truth.

For every case of the catalogue (sphbench.sim.twins.truth.CATALOGUE: the basic power-law noises,
drift, missing and doubled passages, a reset, a gap, late passages, 3/5/20 passages, the
tick alone, and a counter on a DS3231 of unknown offset with a GPS 1 PPS beside it, with and
without an outage) it makes ``--runs`` runs with their own seeds, analyses each as ``sphbench
analyze`` does (sphbench.analysis.pipeline.analyze_data), and prints for T* and for the rate trend the
standard deviation of z = (estimate - truth) / quoted uncertainty and the share of runs with
|z| > 3. An honest uncertainty gives std(z) near 1 and about 0.3 % beyond 3.

With ``--thermal`` it also runs the simulated bench (6 h and 24 h from the mean of a daily
swing of ``--swing`` K, coldest to warmest: a rise to the swing's top, and a whole swing)
over ``--seeds`` seeds and prints the same figures for the thermal coefficient against the
model's; ``--lag-known`` gives the fit the sensor's lag behind the springs (the bench's own).

Usage: python benchmarks/calibration.py [--runs 200] [--case NAME] [--markdown]
       [--thermal --seeds 24 --swing 2 --swing-period 86400 --hours 6 --hours 24
        --lag-known]
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from sphbench.analysis.pipeline import analyze_data
from sphbench.runfile.reader import RunData
from sphbench.sim.twins.truth import CATALOGUE, Case, case_named, known_run


def z_scores(case: Case, runs: int, seed0: int = 0) -> dict[str, np.ndarray]:
    """z of T* and of the rate trend (NaN where a run has no trend) over ``runs`` runs."""
    zp, zt = [], []
    for k in range(runs):
        truth = known_run(case, seed0 + k)
        ref = None if truth.reference_ticks is None else (truth.reference_ticks, None)
        a = analyze_data(RunData.from_passages(truth.ticks, truth.session, truth.frequency_hz,
                                               reference=ref),
                         with_stability=False, predict=False)
        zp.append((a.chrono.period - truth.period_s) / a.period_u.stderr)
        tu = a.trend_u
        if tu is not None and np.isfinite(tu.stderr) and tu.stderr > 0:
            zt.append((a.trend.rate_trend - truth.rate_trend) / tu.stderr)
        else:
            zt.append(np.nan)
    return {"T*": np.array(zp), "rate trend": np.array(zt)}


def summarise(z: np.ndarray) -> tuple[float, float, int]:
    """(std of z, share of |z| > 3 in %, runs) over the finite z."""
    z = z[np.isfinite(z)]
    if z.size < 2:
        return float("nan"), float("nan"), int(z.size)
    return float(np.std(z)), float(100 * np.mean(np.abs(z) > 3)), int(z.size)


def thermal_z(seeds: int, hours: float = 6.0, swing_k: float = 2.0, period_s: float = 86400.0,
              lag_known: bool = False) -> tuple[np.ndarray, np.ndarray, float]:
    """(z, coefficient / model - 1, model coefficient) of the thermal coefficient over
    simulated runs with their own seeds (sphbench.sim.twins.truth.thermal_run), against the
    model's coefficient, -86400 c / 2 (the bench scales its restoring torque by 1 + c dT).
    ``lag_known``: the analysis is given the sensor's lag behind the springs (the bench's
    own, as a lab that measured it would give it: ``analyze --sensor-lag``)."""
    from sphbench.sim.twins.truth import thermal_run

    zs, rel, model = [], [], float("nan")
    for seed in range(seeds):
        tr = thermal_run(seed, hours, swing_k, period_s)
        model = tr.linear_coefficient
        run = RunData.from_passages(tr.ticks, None, tr.frequency_hz, f"thermal-{seed}",
                                    (tr.reading_ticks, tr.reading_c))
        lag = float(tr.params["thermal.sensor_lag_s"]) if lag_known else None
        a = analyze_data(run, with_stability=False, predict=False, sensor_lag_s=lag)
        th = a.thermal
        zs.append((th.coefficient - model) / th.coefficient_u.stderr)
        rel.append(th.coefficient / model - 1)
    return np.array(zs), np.array(rel), model


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--case", action="append", help="only this case (repeatable)")
    ap.add_argument("--thermal", action="store_true", help="also the thermal coefficient")
    ap.add_argument("--seeds", type=int, default=24)
    ap.add_argument("--swing", type=float, default=2.0,
                    help="coldest to warmest (K); 2 K is thermal.amplitude_k=1.0")
    ap.add_argument("--swing-period", type=float, default=86400.0, help="s")
    ap.add_argument("--hours", type=float, action="append",
                    help="run length from the swing's mean (repeatable; default 6 and 24: a "
                         "rise to the top, and a whole daily swing)")
    ap.add_argument("--lag-known", action="store_true",
                    help="give the thermal fit the bench's sensor lag (analyze --sensor-lag)")
    ap.add_argument("--markdown", action="store_true", help="a table for docs/notes/analysis-record.md")
    args = ap.parse_args(argv)
    args.hours = args.hours or [6.0, 24.0]
    cases = [case_named(c) for c in args.case] if args.case else CATALOGUE
    if args.runs == 0:  # --runs 0 --thermal: the thermal coefficient alone
        cases = []
    rows = []
    t0 = time.perf_counter()
    for case in cases:
        z = z_scores(case, args.runs)
        p, t = summarise(z["T*"]), summarise(z["rate trend"])
        rows.append((case.name, case.n, p, t))
        print(f"{case.name:40s} n={case.n:6d}  T*: std z {p[0]:5.2f}, |z|>3 {p[1]:4.1f} %   "
              f"trend: std z {t[0]:5.2f}, |z|>3 {t[1]:4.1f} % ({t[2]} runs)", flush=True)
    print(f"{len(cases)} cases x {args.runs} runs in {time.perf_counter() - t0:.0f} s")
    if args.thermal:
        for hours in args.hours:
            t1 = time.perf_counter()
            z, rel, model = thermal_z(args.seeds, hours, args.swing, args.swing_period,
                                      args.lag_known)
            print(f"thermal coefficient{', the sensor lag given' if args.lag_known else ''}, "
                  f"{hours:g} h of a {args.swing:g} K swing over "
                  f"{args.swing_period:g} s, over {z.size} seeds: std z {np.std(z):.2f}, |z|>3 "
                  f"{100 * np.mean(np.abs(z) > 3):.1f} %, mean {100 * np.mean(rel):+.2f} % "
                  f"of the model's {model:+.4f} s/day/K (spread {100 * np.std(rel):.2f} %) "
                  f"in {time.perf_counter() - t1:.0f} s", flush=True)
    if args.markdown:
        print("\n| case | passages | T*: std z | T*: \\|z\\| > 3 | trend: std z | "
              "trend: \\|z\\| > 3 |\n| --- | --- | --- | --- | --- | --- |")
        for name, n, p, t in rows:
            tt = ("-", "-") if not np.isfinite(t[0]) else (f"{t[0]:.2f}", f"{t[1]:.1f} %")
            print(f"| {name} | {n} | {p[0]:.2f} | {p[1]:.1f} % | {tt[0]} | {tt[1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
