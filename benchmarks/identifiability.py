"""Can any uncertainty rule hold the weak random-walk FM? The most powerful test, told the rest.

The calibration's "random-walk FM, weak" case (20,000 passages, 20 us of white PM, 2 us a
cycle of white FM, a walk of the period by 1e-9 s steps a cycle) is quoted at std z 2.78:
the analysis finds the walk in a quarter of its runs. This asks how often *any* method
could find it. An oracle is told the white levels and the walk's level exactly; the drift
is its only unknown. It takes the passage times every ``step`` cycles, x_j (s), and their
second differences z_j = x_{j+1} - 2 x_j + x_{j-1}: stationary under every noise of the
case, with the drift their mean (projected out, as the analysis' Hadamard variance is blind
to it). Their covariance per unit level, lag 0, 1, 2 (``step`` = b, derived below):

- white PM (x's variance s^2): (6, -4, 1) s^2;
- white FM (a phase step of variance w^2 a cycle): (2b, -b, 0) w^2;
- random-walk FM (a period step of variance q^2 a cycle): z_j weighs the steps of the 2b
  cycles around x_j by a triangle 0, 1, ..., b, ..., 1, so (sum c^2, sum c_r c_{r+b}, 0) q^2.

The restricted (REML) Gaussian log-likelihood of z, with and without the walk, gives the
Neyman-Pearson statistic: no test of "the walk" against "no walk" at a given false-alarm
rate detects it in more runs. The benchmark prints that test's power against its false
alarms on the white FM and drift cases, and the std of z = (T* - truth) / u for the rule
"quote the true model where the test fires, the white model elsewhere": a rule that knows
every level and chooses by the best statistic there is. T* is the least-squares slope of the
passage times, truth the period at the run's start; its variance under each noise is exact.

Why a rule of another form does no better: a rule must not read the drift as noise (the
drift case's drift is truth), so it sees the run through z less its mean. Of T*'s error in
the weak case that view predicts a fifth (unseen_share: the best linear prediction, every
noise present); the rest, about 25 times the white noises' variance, is independent of all
the rule sees, so E[z^2] >= 25 E[V_white / u^2]. Std z 1.4 then asks quotes 3.6 times the
white model's figure (in the mean of 1/u^2), and a run of white FM or drift quoted so has
std z 0.28. The likelihood ratio is the best statistic to tell the runs that need it
from those that do not: the table.

Usage: python benchmarks/identifiability.py [--runs 200] [--step 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from sphbench.sim.twins.truth import COUNTER_HZ, case_named, known_run, phase_noise

WALK = "random-walk FM, weak"
NULLS = ("white FM", "drift")  # the same white noise, without the walk


def difference_covariances(points: int, step: int) -> dict[str, np.ndarray]:
    """Covariance matrices (points x points) of the second differences of x taken every
    ``step`` cycles, per unit level of white PM (s^2), white FM (s^2 a cycle) and
    random-walk FM (s^2 a cycle^2): see the module docstring."""
    b = step
    r = np.arange(1, 2 * b + 1)
    # x_i = sum_{l <= i} (i - l + 1) q_l; z's weight on the step l = a - b + r
    tri = np.where(r <= b, r - 1, 2 * b - r + 1).astype(float)
    lags = {"wpm": (6.0, -4.0, 1.0), "wfm": (2.0 * b, -1.0 * b, 0.0),
            "rwfm": (float(tri @ tri), float(tri[:b] @ tri[b:]), 0.0)}
    out = {}
    for k, (c0, c1, c2) in lags.items():
        m = c0 * np.eye(points)
        m += c1 * (np.eye(points, k=1) + np.eye(points, k=-1))
        m += c2 * (np.eye(points, k=2) + np.eye(points, k=-2))
        out[k] = m
    return out


def second_differences(x: np.ndarray, step: int) -> np.ndarray:
    """z_j = x_{j+1} - 2 x_j + x_{j-1} of x (s) taken every ``step`` cycles."""
    xs = x[::step]
    return xs[2:] - 2.0 * xs[1:-1] + xs[:-2]


def reml_loglik(z: np.ndarray, cov: np.ndarray) -> float:
    """Restricted log-likelihood of z ~ N(mu 1, cov), the mean (the drift) projected out."""
    cf = cho_factor(cov)
    ones = np.ones(z.size)
    si1 = cho_solve(cf, ones)
    a = float(ones @ si1)
    res = z - float(si1 @ z) / a
    logdet = 2.0 * float(np.sum(np.log(np.diag(cf[0]))))
    return -0.5 * (logdet + np.log(a) + float(res @ cho_solve(cf, res)))


def walk_levels() -> tuple[float, float, float]:
    """The weak case's levels as difference_covariances takes them: white PM with the
    tick's rounding (s^2), white FM (s^2 a cycle), the walk (s^2 a cycle^2)."""
    noise = case_named(WALK).noise
    return (noise.white_pm_s**2 + 1.0 / (12.0 * COUNTER_HZ**2), noise.white_fm_s**2,
            noise.rw_fm_s**2)


def slope_weights(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least-squares slope of n passage times as weights on the white PM samples, on
    the white FM's phase steps (a step at k moves every x_i, i >= k) and on the walk's
    period steps (a step at k moves x_i by i - k + 1, i >= k)."""
    i = np.arange(n, dtype=float)
    u = i - i.mean()
    w = u / (u @ u)
    tail = np.cumsum(w[::-1])[::-1]
    walk = np.cumsum((w * i)[::-1])[::-1] - (i - 1.0) * tail
    return w, tail, walk


def slope_variances(n: int, wpm_s2: float, wfm_s2: float, rwfm_s2: float) -> tuple[float, float]:
    """Exact variance (s^2) of the least-squares slope of n passage times under the white PM
    and white FM together, and under the walk alone (levels as difference_covariances)."""
    w, tail, walk = slope_weights(n)
    return wpm_s2 * float(w @ w) + wfm_s2 * float(tail @ tail), rwfm_s2 * float(walk @ walk)


def unseen_share(n: int, step: int, wpm_s2: float, wfm_s2: float, rwfm_s2: float) -> float:
    """The variance of T*'s error (s^2) that the drift-free second differences cannot
    predict: Var(e) less the best linear prediction of e from the contrasts of z (z less
    its mean, which a drift moves), all three noises present (levels as
    difference_covariances). Gaussian, so that part is independent of everything a rule
    blind to the drift sees."""
    w, tail, walk = slope_weights(n)
    at = np.arange(0, n, step)
    pts = at.size - 2
    steps = np.arange(n)[None, :]
    # z_j as weights on the white PM samples, the white FM steps and the walk's steps
    zpm, zfm, zrw = (np.zeros((pts, n)) for _ in range(3))
    for k, c in ((2, 1.0), (1, -2.0), (0, 1.0)):
        off = at[k:k + pts][:, None]
        zpm[np.arange(pts), at[k:k + pts]] += c
        zfm += c * (steps <= off)
        zrw += c * np.where(steps <= off, off - steps + 1, 0)
    contrast = np.diff(np.eye(pts), axis=0)
    cov_ze = contrast @ (wpm_s2 * zpm @ w + wfm_s2 * zfm @ tail + rwfm_s2 * zrw @ walk)
    cov_z = (wpm_s2 * zpm @ zpm.T + wfm_s2 * zfm @ zfm.T + rwfm_s2 * zrw @ zrw.T)
    cov_z = contrast @ cov_z @ contrast.T
    var_e = sum(slope_variances(n, wpm_s2, wfm_s2, rwfm_s2))
    return var_e - float(cov_ze @ np.linalg.solve(cov_z, cov_ze))


def statistics(name: str, runs: int, step: int, seed0: int) -> tuple[np.ndarray, np.ndarray]:
    """For ``runs`` runs of the case ``name``: 2 ln LR (walk at the weak case's level against
    none, the white levels known) and T*'s error (s) against the truth."""
    case = case_named(name)
    n = case.n
    cov = difference_covariances((n - 1) // step + 1 - 2, step)
    wpm, wfm, q2 = walk_levels()
    base = wpm * cov["wpm"] + wfm * cov["wfm"]
    with_walk = base + q2 * cov["rwfm"]
    i = np.arange(n, dtype=float)
    lr, err = np.empty(runs), np.empty(runs)
    for k in range(runs):
        run = known_run(case, seed0 + k)
        x = run.ticks / run.frequency_hz
        z = second_differences(x, step)
        lr[k] = 2.0 * (reml_loglik(z, with_walk) - reml_loglik(z, base))
        err[k] = np.polyfit(i, x, 1)[0] - run.period_s
    return lr, err


def covariance_check(step: int, draws: int = 2000) -> dict[str, tuple[float, float]]:
    """Simulated over modelled variance of z at lag 0 and lag 1, per noise (1 where the
    covariances of difference_covariances are right)."""
    from sphbench.sim.twins.truth import Noise

    rng = np.random.default_rng(7)
    n = 40 * step
    cov = difference_covariances((n - 1) // step - 1, step)
    out = {}
    for k, noise in (("wpm", Noise(white_pm_s=1.0)), ("wfm", Noise(white_fm_s=1.0)),
                     ("rwfm", Noise(rw_fm_s=1.0))):
        z = np.array([second_differences(phase_noise(noise, n, rng), step)
                      for _ in range(draws)])
        out[k] = (float(np.mean(z * z)) / cov[k][0, 0],
                  float(np.mean(z[:, 1:] * z[:, :-1])) / cov[k][0, 1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=200, help="runs of each case")
    ap.add_argument("--step", type=int, default=50, help="cycles between the x taken")
    args = ap.parse_args()
    t0 = time.perf_counter()
    check = covariance_check(args.step)
    print("simulated / model variance of z, lag 0 / lag 1: "
          + ", ".join(f"{k} {a:.3f}/{b:.3f}" for k, (a, b) in check.items()))
    n = case_named(WALK).n
    wpm, wfm, q2 = walk_levels()
    white, wander = slope_variances(n, wpm, wfm, q2)
    unseen = [unseen_share(n, args.step, wpm, wfm, q) for q in (q2, 0.0)]
    print(f"T*'s error variance the drift-free shape cannot predict: {unseen[0] / white:.1f} "
          f"times the white noises' with the walk ({100 * (1 - unseen[0] / (white + wander)):.0f} "
          f"% predictable), {unseen[1] / white:.2f} without")
    lr1, e1 = statistics(WALK, args.runs, args.step, 5000)
    nulls = [statistics(nm, args.runs, args.step, 5000) for nm in NULLS]
    lr0 = np.concatenate([n[0] for n in nulls])
    print(f"T*'s error: white noises {np.sqrt(white):.3g} s, the walk {np.sqrt(wander):.3g} s "
          f"(a missed walk's E[z^2] = {1 + wander / white:.1f}); measured std z with the true "
          f"model: {np.std(e1) / np.sqrt(white + wander):.2f} ({WALK}), "
          + ", ".join(f"{nm} {np.std(e) / np.sqrt(white):.2f}" for nm, (_, e) in
                      zip(NULLS, nulls)))
    print(f"median 2 ln LR: {WALK} {np.median(lr1):.2f}, white FM and drift "
          f"{np.median(lr0):.2f}")
    print()
    print("| false alarms | detected | T*: std z, weak walk | > 3 | "
          + " | ".join(f"{nm}: std z" for nm in NULLS) + " |")
    print("| --- | --- | --- | --- | " + " | ".join("---" for _ in NULLS) + " |")
    for fa in (0.0, 0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0):
        th = np.inf if fa == 0 else (-np.inf if fa == 1 else float(np.quantile(lr0, 1 - fa)))

        def z(lr: np.ndarray, e: np.ndarray, th: float = th) -> np.ndarray:
            return e / np.sqrt(white + np.where(lr > th, wander, 0.0))

        z1 = z(lr1, e1)
        row = [f"{100 * fa:.0f} %", f"{100 * np.mean(lr1 > th):.0f} %",
               f"{np.sqrt(np.mean(z1**2)):.2f}", f"{100 * np.mean(np.abs(z1) > 3):.1f} %"]
        row += [f"{np.sqrt(np.mean(z(lr, e) ** 2)):.2f}" for lr, e in nulls]
        print("| " + " | ".join(row) + " |")
    print(f"\n{args.runs} runs a case, x every {args.step} cycles; "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
