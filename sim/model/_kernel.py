"""Compiled integrator of the Euler-Lagrange equations (numba, cached on disk).

Three adaptive one-step methods (Dormand-Prince 5(4), Dormand-Prince 8(5,3), Gragg-Bulirsch-
Stoer extrapolation) share one loop: Kahan-compensated time, the circular angle kept wrapped to
[0, 2 pi) with a turn counter, steps aimed at the crossings of the crank angle through a grid
of reference angles, and each crossing located by Newton iteration on real steps, so that it
is as accurate as the integrator itself. Units are SI throughout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sphbench.sim.model import _dop853
from sphbench.sim.model.laws import COMPILED_LINEAR, COMPILED_ODD_SERIES, COMPILED_SCISSORS

TWO_PI = 2.0 * math.pi

LAW_LINEAR = COMPILED_LINEAR
LAW_SCISSORS = COMPILED_SCISSORS
LAW_ODD_SERIES = COMPILED_ODD_SERIES

# Dormand-Prince 5(4) tableau.
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
B1, B3, B4, B5, B6 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
E1 = 71 / 57600
E3 = -71 / 16695
E4 = 71 / 1920
E5 = -17253 / 339200
E6 = 22 / 525
E7 = -1 / 40

D8_A = _dop853.A
D8_B = _dop853.B
D8_E5 = _dop853.E5
D8_E3 = _dop853.E3
D8_STAGES = _dop853.N_STAGES


@njit(cache=True)
def law_dv(theta, kind, coef):
    """dV/dtheta (N m) of the law coded by ``kind``."""
    if kind == LAW_LINEAR:
        return coef[0] * theta
    if kind == LAW_SCISSORS:
        return 0.5 * coef[0] * math.sin(theta)
    x = theta * theta
    acc = 0.0
    for j in range(coef.shape[0] - 1, -1, -1):
        acc = acc * x + coef[j]
    return theta * acc


@njit(cache=True)
def rhs(y, current, p, kind, coef, out):
    """Accelerations for state y = (theta, theta_dot, phi, phi_dot).

    p = (I, J_m, c, k_t, tau_coulomb, b_viscous, omega_eps, scale): inertia (kg m^2),
    motor+crank inertia on phi (kg m^2), damping coefficient c = I omega0 / Q (N m s), torque
    constant (N m/A), Coulomb friction (N m), viscous friction (N m s), friction smoothing
    speed (rad/s), and a factor on the restoring torque (1 = nominal; temperature).
    """
    th, thd, phd = y[0], y[1], y[3]
    inertia, jm, c = p[0], p[1], p[2]
    st = math.sin(th)
    s = math.sin(0.5 * th)
    s2 = s * s
    out[0] = thd
    out[1] = (inertia * st * phd * phd - p[7] * law_dv(th, kind, coef) - c * thd) / inertia
    out[2] = phd
    x = phd / p[6]
    # tanh saturates to +-1 in double precision beyond |x| = 19: skip the transcendental
    friction = p[4] * (math.tanh(x) if -19.0 < x < 19.0 else (1.0 if x > 0 else -1.0))
    drive = p[3] * current - friction - p[5] * phd
    out[3] = (drive - 4.0 * c * s2 * phd - 2.0 * inertia * st * thd * phd) / (
        4.0 * inertia * s2 + jm
    )


@njit(cache=True)
def dopri_step(y, f0, h, current, p, kind, coef, ynew, fnew, err, k2, k3, k4, k5, k6, tmp):
    """One Dormand-Prince step; fills ynew, fnew (FSAL) and the error estimate err."""
    n = 4
    for j in range(n):
        tmp[j] = y[j] + h * A21 * f0[j]
    rhs(tmp, current, p, kind, coef, k2)
    for j in range(n):
        tmp[j] = y[j] + h * (A31 * f0[j] + A32 * k2[j])
    rhs(tmp, current, p, kind, coef, k3)
    for j in range(n):
        tmp[j] = y[j] + h * (A41 * f0[j] + A42 * k2[j] + A43 * k3[j])
    rhs(tmp, current, p, kind, coef, k4)
    for j in range(n):
        tmp[j] = y[j] + h * (A51 * f0[j] + A52 * k2[j] + A53 * k3[j] + A54 * k4[j])
    rhs(tmp, current, p, kind, coef, k5)
    for j in range(n):
        tmp[j] = y[j] + h * (
            A61 * f0[j] + A62 * k2[j] + A63 * k3[j] + A64 * k4[j] + A65 * k5[j]
        )
    rhs(tmp, current, p, kind, coef, k6)
    for j in range(n):
        ynew[j] = y[j] + h * (B1 * f0[j] + B3 * k3[j] + B4 * k4[j] + B5 * k5[j] + B6 * k6[j])
    rhs(ynew, current, p, kind, coef, fnew)
    for j in range(n):
        err[j] = h * (
            E1 * f0[j] + E3 * k3[j] + E4 * k4[j] + E5 * k5[j] + E6 * k6[j] + E7 * fnew[j]
        )


@njit(cache=True)
def dop853_step(y, f0, h, current, p, kind, coef, ynew, fnew, err5, err3, k, tmp):
    """One Dormand-Prince 8(5,3) step; fills ynew, fnew (FSAL) and the fifth- and third-order
    error estimates err5, err3. k is (12, 4) scratch.

    Its stability region reaches about 6 along the imaginary axis, against 1.5 for the 5(4)
    pair: the driven steady state, stable-step-limited, needs 2 steps a period instead of 8.
    Written out stage by stage, skipping the tableau's zeros: the generic loops cost as much
    as the right-hand sides.
    """
    for q in range(4):
        k[0, q] = f0[q]
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[1, 0] * k[0, q])
    rhs(tmp, current, p, kind, coef, k[1])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[2, 0] * k[0, q] + D8_A[2, 1] * k[1, q])
    rhs(tmp, current, p, kind, coef, k[2])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[3, 0] * k[0, q] + D8_A[3, 2] * k[2, q])
    rhs(tmp, current, p, kind, coef, k[3])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[4, 0] * k[0, q] + D8_A[4, 2] * k[2, q] + D8_A[4, 3] * k[3, q])
    rhs(tmp, current, p, kind, coef, k[4])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[5, 0] * k[0, q] + D8_A[5, 3] * k[3, q] + D8_A[5, 4] * k[4, q])
    rhs(tmp, current, p, kind, coef, k[5])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[6, 0] * k[0, q] + D8_A[6, 3] * k[3, q] + D8_A[6, 4] * k[4, q]
            + D8_A[6, 5] * k[5, q])
    rhs(tmp, current, p, kind, coef, k[6])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[7, 0] * k[0, q] + D8_A[7, 3] * k[3, q] + D8_A[7, 4] * k[4, q]
            + D8_A[7, 5] * k[5, q] + D8_A[7, 6] * k[6, q])
    rhs(tmp, current, p, kind, coef, k[7])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[8, 0] * k[0, q] + D8_A[8, 3] * k[3, q] + D8_A[8, 4] * k[4, q]
            + D8_A[8, 5] * k[5, q] + D8_A[8, 6] * k[6, q] + D8_A[8, 7] * k[7, q])
    rhs(tmp, current, p, kind, coef, k[8])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[9, 0] * k[0, q] + D8_A[9, 3] * k[3, q] + D8_A[9, 4] * k[4, q]
            + D8_A[9, 5] * k[5, q] + D8_A[9, 6] * k[6, q] + D8_A[9, 7] * k[7, q]
            + D8_A[9, 8] * k[8, q])
    rhs(tmp, current, p, kind, coef, k[9])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[10, 0] * k[0, q] + D8_A[10, 3] * k[3, q] + D8_A[10, 4] * k[4, q]
            + D8_A[10, 5] * k[5, q] + D8_A[10, 6] * k[6, q] + D8_A[10, 7] * k[7, q]
            + D8_A[10, 8] * k[8, q] + D8_A[10, 9] * k[9, q])
    rhs(tmp, current, p, kind, coef, k[10])
    for q in range(4):
        tmp[q] = y[q] + h * (D8_A[11, 0] * k[0, q] + D8_A[11, 3] * k[3, q] + D8_A[11, 4] * k[4, q]
            + D8_A[11, 5] * k[5, q] + D8_A[11, 6] * k[6, q] + D8_A[11, 7] * k[7, q]
            + D8_A[11, 8] * k[8, q] + D8_A[11, 9] * k[9, q] + D8_A[11, 10] * k[10, q])
    rhs(tmp, current, p, kind, coef, k[11])
    for q in range(4):
        ynew[q] = y[q] + h * (D8_B[0] * k[0, q] + D8_B[5] * k[5, q] + D8_B[6] * k[6, q]
            + D8_B[7] * k[7, q] + D8_B[8] * k[8, q] + D8_B[9] * k[9, q] + D8_B[10] * k[10, q]
            + D8_B[11] * k[11, q])
        err5[q] = h * (D8_E5[0] * k[0, q] + D8_E5[5] * k[5, q] + D8_E5[6] * k[6, q]
            + D8_E5[7] * k[7, q] + D8_E5[8] * k[8, q] + D8_E5[9] * k[9, q] + D8_E5[10] * k[10, q]
            + D8_E5[11] * k[11, q])
        err3[q] = h * (D8_E3[0] * k[0, q] + D8_E3[5] * k[5, q] + D8_E3[6] * k[6, q]
            + D8_E3[7] * k[7, q] + D8_E3[8] * k[8, q] + D8_E3[9] * k[9, q] + D8_E3[10] * k[10, q]
            + D8_E3[11] * k[11, q])
    rhs(ynew, current, p, kind, coef, fnew)


@njit(cache=True)
def _error_norm853(y, ynew, err5, err3, rtol, atol, floor):
    """DOP853's blend of its fifth- and third-order estimates (Hairer's rule)."""
    s5 = 0.0
    s3 = 0.0
    for j in range(4):
        sc = atol + rtol * max(abs(y[j]), abs(ynew[j]), floor[j])
        s5 += (err5[j] / sc) ** 2
        s3 += (err3[j] / sc) ** 2
    if s5 == 0.0:
        return 0.0
    return s5 / math.sqrt((s5 + 0.01 * s3) * 4.0)


@njit(cache=True)
def _start(y, turns, t, sched_t, sched_i, ref, div):
    """Schedule position, current and the next crossing index at the start of a run."""
    js = 0
    while js + 1 < sched_t.shape[0] and sched_t[js + 1] <= t:
        js += 1
    phase = (y[2] - ref) / TWO_PI * div
    return js, sched_i[js], turns * div + int(math.floor(phase)) + 1


@njit(cache=True)
def _error_norm(y, ynew, err, rtol, atol, floor):
    en = 0.0
    for j in range(4):
        sc = atol + rtol * max(abs(y[j]), abs(ynew[j]), floor[j])
        en += (err[j] / sc) ** 2
    return math.sqrt(en / 4.0)


@njit(cache=True)
def _accept(y, f0, ynew, fnew, turns, t, tc, hh):
    """Take the step: compensated time update, new state, phi wrapped to [0, 2 pi)."""
    yk = hh + tc
    tn = t + yk
    tc = yk - (tn - t)
    for j in range(4):
        y[j] = ynew[j]
        f0[j] = fnew[j]
    while y[2] >= TWO_PI:
        y[2] -= TWO_PI
        turns += 1
    while y[2] < 0.0:
        y[2] += TWO_PI
        turns -= 1
    return turns, tn, tc


@njit(cache=True)
def _newton_done(dh, yl, fl):
    """Whether the crossing time is final once the correction dh (s) is applied.

    Newton's error after the update is about (phi_ddot / 2 phi_dot) dh^2, so a correction
    small enough makes that below 1e-18 s and saves the step that would only confirm it.
    """
    if abs(dh) < 1e-14:
        return True
    if yl[3] == 0.0:
        return False
    return dh * dh * abs(fl[3] / yl[3]) < 2e-18


# --- Gragg-Bulirsch-Stoer extrapolation ------------------------------------------------------
# The harmonic sequence n_j = 2, 4, ..., 2K: K columns of Richardson extrapolation in h^2
# give order 2K. For this smooth, nearly harmonic motion a high order pays for itself many
# times over at the tolerances a week-long run needs.
GBS_K = 8


@njit(cache=True)
def gbs_step(y, f0, H, current, p, kind, coef, ynew, err, table, z0, z1, fz):
    """One extrapolated step of length H from (y, f0 = f(y)); ynew and an error estimate.

    table is (K, 4) scratch; z0, z1, fz are (4,) scratch.
    """
    for j in range(GBS_K):
        n = 2 * (j + 1)
        h = H / n
        for q in range(4):
            z0[q] = y[q]
            z1[q] = y[q] + h * f0[q]
        for _ in range(1, n):
            rhs(z1, current, p, kind, coef, fz)
            for q in range(4):
                zn = z0[q] + 2.0 * h * fz[q]
                z0[q] = z1[q]
                z1[q] = zn
        rhs(z1, current, p, kind, coef, fz)
        for q in range(4):
            table[j, q] = 0.5 * (z1[q] + z0[q] + h * fz[q])
        # Aitken-Neville in place: table[j - k] becomes the k-times extrapolated value
        for k in range(1, j + 1):
            ratio = (n / (2.0 * (j - k + 1))) ** 2 - 1.0
            for q in range(4):
                table[j - k, q] = table[j - k + 1, q] + (table[j - k + 1, q] - table[j - k, q]) / ratio
    for q in range(4):
        ynew[q] = table[0, q]
        err[q] = table[0, q] - table[1, q]


# --- the integration loop shared by the three methods -----------------------------------------
METHOD_DOPRI = 0
METHOD_GBS = 1
METHOD_DOP853 = 2
AIM_STEPS = 16  # crossings further away than this many steps are not aimed at yet


@njit(cache=True)
def _crossing_offset(y, f0, ynew, fnew, hh, target, current, p, kind, coef, yl, fl, e2, k2, k3,
                     k4, k5, k6, tmp):
    """Time (s) from the start of the step (y, f0) -> (ynew, fnew) of length hh at which phi
    reaches target: Newton on short signed Dormand-Prince steps from the nearer end, whose
    error is negligible over so short a span; no iteration at all when the end is so close
    that the linear estimate is exact to 1e-18 s, as for a step aimed at the crossing."""
    back = abs(target - ynew[2]) < abs(target - y[2])
    yb = ynew if back else y
    fb = fnew if back else f0
    base_t = hh if back else 0.0
    dl = (target - yb[2]) / yb[3] if yb[3] != 0.0 else 0.0
    if _newton_done(dl, yb, fb):
        return base_t + dl
    for _ in range(8):
        dopri_step(yb, fb, dl, current, p, kind, coef, yl, fl, e2, k2, k3, k4, k5, k6, tmp)
        dh = (yl[2] - target) / yl[3] if yl[3] != 0.0 else 0.0
        dl -= dh
        if _newton_done(dh, yl, fl):
            break
    return base_t + dl


# nogil: a twin integrating the bench lets the host's thread parse what it already sent
@njit(cache=True, nogil=True)
def integrate(
    y, turns, t, tc, t_end, h, sched_t, sched_i, sched_s, p, kind, coef, ref, div, rtol, atol,
    floor, ev_t, ev_k, max_events, method,
):
    """Integrate from t to t_end, recording crossings of phi through ref + 2 pi k / div.

    method is METHOD_DOPRI (Dormand-Prince 5(4)), METHOD_DOP853 (Dormand-Prince 8(5,3)) or
    METHOD_GBS (extrapolation of order 2 GBS_K). y is updated in place; returns (turns, t,
    tc, h, n_events). Time is the compensated sum t + tc (tc the running rounding
    correction). The drive current and the factor on the restoring torque are piecewise
    constant, sched_i[j] and sched_s[j] from sched_t[j] on (p[7] holds the factor in force);
    steps never straddle a change. ev_t, ev_k receive crossing times (s) and global indices k.

    When the next crossing is predicted within reach, the way to it is split into equal steps
    no longer than h, the last one ending at the crossing: most crossings then cost nothing.
    """
    if method == METHOD_GBS:
        order_exp = 1.0 / (2 * GBS_K - 1)
        grow = 4.0
    elif method == METHOD_DOP853:
        order_exp = 1.0 / 8.0
        grow = 6.0
    else:
        order_exp = 0.2
        grow = 5.0
    f0 = np.empty(4)
    fnew = np.empty(4)
    ynew = np.empty(4)
    err = np.empty(4)
    table = np.empty((GBS_K, 4))
    z0 = np.empty(4)
    z1 = np.empty(4)
    fz = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    k5 = np.empty(4)
    k6 = np.empty(4)
    tmp = np.empty(4)
    yl = np.empty(4)
    fl = np.empty(4)
    e2 = np.empty(4)
    e3 = np.empty(4)
    k8 = np.empty((D8_STAGES, 4))
    n_ev = 0
    js, current, next_k = _start(y, turns, t, sched_t, sched_i, ref, div)
    p[7] = sched_s[js]
    rhs(y, current, p, kind, coef, f0)
    while t + tc < t_end and n_ev < max_events:
        limit = t_end
        if js + 1 < sched_t.shape[0] and sched_t[js + 1] < limit:
            limit = sched_t[js + 1]
        target = ref + TWO_PI * (next_k - turns * div) / div
        hh = h
        aimed = False
        if y[3] > 0.0:
            # predicted time to the next crossing, split into equal steps no longer than h
            to_cross = (target - y[2]) / y[3]
            if 0.0 < to_cross <= AIM_STEPS * hh:
                n_to = math.ceil(to_cross / hh)
                hh = to_cross / n_to
                aimed = n_to == 1
        clipped = False
        if (t + tc) + hh >= limit:
            hh = limit - (t + tc)
            clipped = True
            aimed = False
        if hh <= 0.0:
            hh = 0.0
        if method == METHOD_GBS:
            gbs_step(y, f0, hh, current, p, kind, coef, ynew, err, table, z0, z1, fz)
            en = _error_norm(y, ynew, err, rtol, atol, floor)
        elif method == METHOD_DOP853:
            dop853_step(y, f0, hh, current, p, kind, coef, ynew, fnew, err, e3, k8, tmp)
            en = _error_norm853(y, ynew, err, e3, rtol, atol, floor)
        else:
            dopri_step(y, f0, hh, current, p, kind, coef, ynew, fnew, err, k2, k3, k4, k5, k6,
                       tmp)
            en = _error_norm(y, ynew, err, rtol, atol, floor)
        if en > 1.0 and hh > 1e-12:
            h = hh * max(0.2, 0.9 * en ** -order_exp)
            continue
        if method == METHOD_GBS:
            rhs(ynew, current, p, kind, coef, fnew)
        while n_ev < max_events:
            target = ref + TWO_PI * (next_k - turns * div) / div
            # an aimed step may stop a rounding short of its crossing: count it all the same
            if ynew[2] < target and not (aimed and target - ynew[2] < 1e-6 * TWO_PI / div):
                break
            off = _crossing_offset(y, f0, ynew, fnew, hh, target, current, p, kind, coef, yl, fl,
                                   e2, k2, k3, k4, k5, k6, tmp)
            ev_t[n_ev] = t + (tc + off)
            ev_k[n_ev] = next_k
            n_ev += 1
            next_k += 1
        turns, t, tc = _accept(y, f0, ynew, fnew, turns, t, tc, hh)
        if not clipped and not aimed:
            fac = 0.9 * en ** -order_exp if en > 0.0 else grow
            h = hh * min(grow, max(0.2, fac))
        if clipped and (t + tc) >= limit and limit < t_end:
            js += 1
            current = sched_i[js]
            p[7] = sched_s[js]
            rhs(y, current, p, kind, coef, f0)
    return turns, t, tc, h, n_ev
