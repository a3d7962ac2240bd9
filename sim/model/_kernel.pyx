# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled integrator of the Euler-Lagrange equations (Cython, built at install).

Three adaptive one-step methods (Dormand-Prince 5(4), Dormand-Prince 8(5,3), Gragg-Bulirsch-
Stoer extrapolation) share one loop: Kahan-compensated time, the circular angle kept wrapped to
[0, 2 pi) with a turn counter, steps aimed at the crossings of the crank angle through a grid
of reference angles, and each crossing located by Newton iteration on real steps, so that it
is as accurate as the integrator itself. Units are SI throughout.

The loops are C: importing this module costs nothing (a just-in-time compiler spent 1.5 s of
every process loading its cache), and ``integrate`` releases the GIL, so a twin integrating
the bench lets the host's thread parse what it already sent.
"""

from libc.math cimport ceil, cos, fabs, floor, pow, sin, sqrt, tanh

import numpy as np

from sphbench.sim.model.laws import COMPILED_LINEAR, COMPILED_ODD_SERIES, COMPILED_SCISSORS

DEF NSTATE = 4
DEF GBSK = 8

cdef double C_TWO_PI = 6.283185307179586
TWO_PI = C_TWO_PI

cdef int C_LAW_LINEAR = COMPILED_LINEAR
cdef int C_LAW_SCISSORS = COMPILED_SCISSORS
LAW_LINEAR = COMPILED_LINEAR
LAW_SCISSORS = COMPILED_SCISSORS
LAW_ODD_SERIES = COMPILED_ODD_SERIES

# Dormand-Prince 5(4) tableau.
cdef double C2 = 1.0 / 5, C3 = 3.0 / 10, C4 = 4.0 / 5, C5 = 8.0 / 9
cdef double A21 = 1.0 / 5
cdef double A31 = 3.0 / 40, A32 = 9.0 / 40
cdef double A41 = 44.0 / 45, A42 = -56.0 / 15, A43 = 32.0 / 9
cdef double A51 = 19372.0 / 6561, A52 = -25360.0 / 2187, A53 = 64448.0 / 6561, A54 = -212.0 / 729
cdef double A61 = 9017.0 / 3168, A62 = -355.0 / 33, A63 = 46732.0 / 5247, A64 = 49.0 / 176
cdef double A65 = -5103.0 / 18656
cdef double B1 = 35.0 / 384, B3 = 500.0 / 1113, B4 = 125.0 / 192, B5 = -2187.0 / 6784
cdef double B6 = 11.0 / 84
cdef double E1 = 71.0 / 57600
cdef double E3 = -71.0 / 16695
cdef double E4 = 71.0 / 1920
cdef double E5 = -17253.0 / 339200
cdef double E6 = 22.0 / 525
cdef double E7 = -1.0 / 40

DEF M_DOPRI = 0
DEF M_GBS = 1
DEF M_DOP853 = 2
METHOD_DOPRI = M_DOPRI
METHOD_GBS = M_GBS
METHOD_DOP853 = M_DOP853
# The harmonic sequence n_j = 2, 4, ..., 2K: K columns of Richardson extrapolation in h^2
# give order 2K. For this smooth, nearly harmonic motion a high order pays for itself many
# times over at the tolerances a week-long run needs.
GBS_K = GBSK
AIM_STEPS = 16  # crossings further away than this many steps are not aimed at yet
cdef int C_AIM_STEPS = AIM_STEPS


cdef struct Model:
    double *p       # (I, J_m, c, k_t, tau_coulomb, b_viscous, omega_eps, scale)
    int kind
    const double *coef
    Py_ssize_t ncoef
    double current
    double inv_inertia    # 1 / p[0]
    double inv_smoothing  # 1 / p[6]


cdef inline void model_init(Model *m, double *p, int kind, const double[::1] coef,
                            double current) noexcept:
    m.p = p
    m.kind = kind
    m.coef = &coef[0]
    m.ncoef = coef.shape[0]
    m.current = current
    m.inv_inertia = 1.0 / p[0]
    m.inv_smoothing = 1.0 / p[6] if p[6] != 0.0 else 1e300


cdef inline double law_dv_c(double theta, const Model *m) noexcept nogil:
    """dV/dtheta (N m) of the law coded by ``kind``.

    The odd series is summed by Estrin's scheme (pairs, then pairs of pairs in x^2, x^4,
    x^8): its depth is log2 of the degree instead of Horner's whole chain, which for the
    design's eleven terms was a third of the time of a step.
    """
    cdef double x, x2, x4, x8
    cdef double b[16]
    cdef const double *a = m.coef
    cdef Py_ssize_t n = m.ncoef, j, half
    if m.kind == C_LAW_LINEAR:
        return a[0] * theta
    if m.kind == C_LAW_SCISSORS:
        return 0.5 * a[0] * sin(theta)
    x = theta * theta
    cdef double acc
    if n > 16:  # longer series than any law writes: Horner's rule
        acc = 0.0
        for j in range(n - 1, -1, -1):
            acc = acc * x + a[j]
        return theta * acc
    # level 1: b_j = a_2j + a_2j+1 x
    half = (n + 1) // 2
    for j in range(n // 2):
        b[j] = a[2 * j] + a[2 * j + 1] * x
    if n % 2:
        b[half - 1] = a[n - 1]
    # further levels: pairs in x^2, x^4, x^8
    x2 = x * x
    while half > 1:
        for j in range(half // 2):
            b[j] = b[2 * j] + b[2 * j + 1] * x2
        if half % 2:
            b[half // 2] = b[half - 1]
        half = (half + 1) // 2
        x2 = x2 * x2
    return theta * b[0]


cdef inline void rhs_c(const double *y, const Model *m, double *out) noexcept nogil:
    """Accelerations for state y = (theta, theta_dot, phi, phi_dot).

    p = (I, J_m, c, k_t, tau_coulomb, b_viscous, omega_eps, scale): inertia (kg m^2),
    motor+crank inertia on phi (kg m^2), damping coefficient c = I omega0 / Q (N m s), torque
    constant (N m/A), Coulomb friction (N m), viscous friction (N m s), friction smoothing
    speed (rad/s), and a factor on the restoring torque (1 = nominal; temperature).
    sin(theta) is 2 sin(theta/2) cos(theta/2): one sincos serves both.
    """
    cdef double th = y[0], thd = y[1], phd = y[3]
    cdef double *p = m.p
    cdef double inertia = p[0], jm = p[1], c = p[2]
    cdef double s = sin(0.5 * th)
    cdef double st = 2.0 * s * cos(0.5 * th)
    cdef double s2 = s * s
    cdef double x, friction, drive
    out[0] = thd
    out[1] = st * phd * phd - (p[7] * law_dv_c(th, m) + c * thd) * m.inv_inertia
    out[2] = phd
    x = phd * m.inv_smoothing
    # tanh saturates to +-1 in double precision beyond |x| = 19: skip the transcendental
    if -19.0 < x < 19.0:
        friction = p[4] * tanh(x)
    else:
        friction = p[4] * (1.0 if x > 0 else -1.0)
    drive = p[3] * m.current - friction - p[5] * phd
    out[3] = (drive - 4.0 * c * s2 * phd - 2.0 * inertia * st * thd * phd) / (
        4.0 * inertia * s2 + jm
    )


cdef void dopri_step(const double *y, const double *f0, double h, const Model *m,
                     double *ynew, double *fnew, double *err) noexcept nogil:
    """One Dormand-Prince step; fills ynew, fnew (FSAL) and the error estimate err."""
    cdef double k2[NSTATE]
    cdef double k3[NSTATE]
    cdef double k4[NSTATE]
    cdef double k5[NSTATE]
    cdef double k6[NSTATE]
    cdef double tmp[NSTATE]
    cdef int j
    for j in range(NSTATE):
        tmp[j] = y[j] + h * A21 * f0[j]
    rhs_c(tmp, m, k2)
    for j in range(NSTATE):
        tmp[j] = y[j] + h * (A31 * f0[j] + A32 * k2[j])
    rhs_c(tmp, m, k3)
    for j in range(NSTATE):
        tmp[j] = y[j] + h * (A41 * f0[j] + A42 * k2[j] + A43 * k3[j])
    rhs_c(tmp, m, k4)
    for j in range(NSTATE):
        tmp[j] = y[j] + h * (A51 * f0[j] + A52 * k2[j] + A53 * k3[j] + A54 * k4[j])
    rhs_c(tmp, m, k5)
    for j in range(NSTATE):
        tmp[j] = y[j] + h * (
            A61 * f0[j] + A62 * k2[j] + A63 * k3[j] + A64 * k4[j] + A65 * k5[j]
        )
    rhs_c(tmp, m, k6)
    for j in range(NSTATE):
        ynew[j] = y[j] + h * (B1 * f0[j] + B3 * k3[j] + B4 * k4[j] + B5 * k5[j] + B6 * k6[j])
    rhs_c(ynew, m, fnew)
    for j in range(NSTATE):
        err[j] = h * (
            E1 * f0[j] + E3 * k3[j] + E4 * k4[j] + E5 * k5[j] + E6 * k6[j] + E7 * fnew[j]
        )


cdef void dop853_step(const double *y, const double *f0, double h, const Model *m,
                      double *ynew, double *fnew, double *err5, double *err3) noexcept nogil:
    """One Dormand-Prince 8(5,3) step; fills ynew, fnew (FSAL) and the fifth- and third-order
    error estimates err5, err3.

    Its stability region reaches about 6 along the imaginary axis, against 1.5 for the 5(4)
    pair: the driven steady state, stable-step-limited, needs 2 steps a period instead of 8.
    The stages are written out with the tableau of sim/model/_dop853.py as literals, its zeros
    left out and each sum in the order of its columns (tests/test_dynamics.py holds the step
    equal, bit for bit, to the tableau's): a loop over the tableau spent a third of its time
    testing zeros and loading coefficients.
    """
    cdef double k1[NSTATE]
    cdef double k2[NSTATE]
    cdef double k3[NSTATE]
    cdef double k4[NSTATE]
    cdef double k5[NSTATE]
    cdef double k6[NSTATE]
    cdef double k7[NSTATE]
    cdef double k8[NSTATE]
    cdef double k9[NSTATE]
    cdef double k10[NSTATE]
    cdef double k11[NSTATE]
    cdef double tmp[NSTATE]
    cdef int q
    cdef const double *k0 = f0
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.05260015195876773 * k0[q])
    rhs_c(tmp, m, k1)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.0197250569845379 * k0[q] + 0.0591751709536137 * k1[q])
    rhs_c(tmp, m, k2)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.02958758547680685 * k0[q] + 0.08876275643042054 * k2[q])
    rhs_c(tmp, m, k3)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.2413651341592667 * k0[q] + -0.8845494793282861 * k2[q]
            + 0.924834003261792 * k3[q])
    rhs_c(tmp, m, k4)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.037037037037037035 * k0[q] + 0.17082860872947386 * k3[q]
            + 0.12546768756682242 * k4[q])
    rhs_c(tmp, m, k5)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.037109375 * k0[q] + 0.17025221101954405 * k3[q]
            + 0.06021653898045596 * k4[q] + -0.017578125 * k5[q])
    rhs_c(tmp, m, k6)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.03709200011850479 * k0[q] + 0.17038392571223998 * k3[q]
            + 0.10726203044637328 * k4[q] + -0.015319437748624402 * k5[q]
            + 0.008273789163814023 * k6[q])
    rhs_c(tmp, m, k7)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.6241109587160757 * k0[q] + -3.3608926294469414 * k3[q]
            + -0.868219346841726 * k4[q] + 27.59209969944671 * k5[q]
            + 20.154067550477894 * k6[q] + -43.48988418106996 * k7[q])
    rhs_c(tmp, m, k8)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (0.47766253643826434 * k0[q] + -2.4881146199716677 * k3[q]
            + -0.590290826836843 * k4[q] + 21.230051448181193 * k5[q]
            + 15.279233632882423 * k6[q] + -33.28821096898486 * k7[q]
            + -0.020331201708508627 * k8[q])
    rhs_c(tmp, m, k9)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (-0.9371424300859873 * k0[q] + 5.186372428844064 * k3[q]
            + 1.0914373489967295 * k4[q] + -8.149787010746927 * k5[q]
            + -18.52006565999696 * k6[q] + 22.739487099350505 * k7[q]
            + 2.4936055526796523 * k8[q] + -3.0467644718982196 * k9[q])
    rhs_c(tmp, m, k10)
    for q in range(NSTATE):
        tmp[q] = y[q] + h * (2.273310147516538 * k0[q] + -10.53449546673725 * k3[q]
            + -2.0008720582248625 * k4[q] + -17.9589318631188 * k5[q]
            + 27.94888452941996 * k6[q] + -2.8589982771350235 * k7[q]
            + -8.87285693353063 * k8[q] + 12.360567175794303 * k9[q]
            + 0.6433927460157636 * k10[q])
    rhs_c(tmp, m, k11)
    for q in range(NSTATE):
        ynew[q] = y[q] + h * (0.054293734116568765 * k0[q] + 4.450312892752409 * k5[q]
            + 1.8915178993145003 * k6[q] + -5.801203960010585 * k7[q]
            + 0.3111643669578199 * k8[q] + -0.1521609496625161 * k9[q]
            + 0.20136540080403034 * k10[q] + 0.04471061572777259 * k11[q])
        err5[q] = h * (0.01312004499419488 * k0[q] + -1.2251564463762044 * k5[q]
            + -0.4957589496572502 * k6[q] + 1.6643771824549864 * k7[q]
            + -0.35032884874997366 * k8[q] + 0.3341791187130175 * k9[q]
            + 0.08192320648511571 * k10[q] + -0.022355307863886294 * k11[q])
        err3[q] = h * (-0.18980075407240762 * k0[q] + 4.450312892752409 * k5[q]
            + 1.8915178993145003 * k6[q] + -5.801203960010585 * k7[q]
            + -0.4226823213237919 * k8[q] + -0.1521609496625161 * k9[q]
            + 0.20136540080403034 * k10[q] + 0.02265179219836082 * k11[q])
    rhs_c(ynew, m, fnew)


cdef inline double _error_norm853(const double *y, const double *ynew, const double *err5,
                                  const double *err3, double rtol, double atol,
                                  const double *floor) noexcept nogil:
    """DOP853's blend of its fifth- and third-order estimates (Hairer's rule)."""
    cdef double s5 = 0.0, s3 = 0.0, sc, a
    cdef int j
    for j in range(NSTATE):
        a = fabs(y[j])
        if fabs(ynew[j]) > a:
            a = fabs(ynew[j])
        if floor[j] > a:
            a = floor[j]
        sc = atol + rtol * a
        s5 += (err5[j] / sc) * (err5[j] / sc)
        s3 += (err3[j] / sc) * (err3[j] / sc)
    if s5 == 0.0:
        return 0.0
    return s5 / sqrt((s5 + 0.01 * s3) * 4.0)


cdef inline double _error_norm(const double *y, const double *ynew, const double *err,
                               double rtol, double atol, const double *floor) noexcept nogil:
    cdef double en = 0.0, sc, a
    cdef int j
    for j in range(NSTATE):
        a = fabs(y[j])
        if fabs(ynew[j]) > a:
            a = fabs(ynew[j])
        if floor[j] > a:
            a = floor[j]
        sc = atol + rtol * a
        en += (err[j] / sc) * (err[j] / sc)
    return sqrt(en / 4.0)


cdef inline bint _newton_done(double dh, const double *yl, const double *fl) noexcept nogil:
    """Whether the crossing time is final once the correction dh (s) is applied.

    Newton's error after the update is about (phi_ddot / 2 phi_dot) dh^2, so a correction
    small enough makes that below 1e-18 s and saves the step that would only confirm it.
    """
    if fabs(dh) < 1e-14:
        return True
    if yl[3] == 0.0:
        return False
    return dh * dh * fabs(fl[3] / yl[3]) < 2e-18


cdef void gbs_step(const double *y, const double *f0, double H, const Model *m,
                   double *ynew, double *err) noexcept nogil:
    """One extrapolated step of length H from (y, f0 = f(y)); ynew and an error estimate."""
    cdef double table[GBSK][NSTATE]
    cdef double z0[NSTATE]
    cdef double z1[NSTATE]
    cdef double fz[NSTATE]
    cdef int j, n, q, i, kk
    cdef double h, zn, ratio
    for j in range(GBSK):
        n = 2 * (j + 1)
        h = H / n
        for q in range(NSTATE):
            z0[q] = y[q]
            z1[q] = y[q] + h * f0[q]
        for i in range(1, n):
            rhs_c(z1, m, fz)
            for q in range(NSTATE):
                zn = z0[q] + 2.0 * h * fz[q]
                z0[q] = z1[q]
                z1[q] = zn
        rhs_c(z1, m, fz)
        for q in range(NSTATE):
            table[j][q] = 0.5 * (z1[q] + z0[q] + h * fz[q])
        # Aitken-Neville in place: table[j - k] becomes the k-times extrapolated value
        for kk in range(1, j + 1):
            ratio = (n / (2.0 * (j - kk + 1))) * (n / (2.0 * (j - kk + 1))) - 1.0
            for q in range(NSTATE):
                table[j - kk][q] = table[j - kk + 1][q] + (table[j - kk + 1][q]
                                                            - table[j - kk][q]) / ratio
    for q in range(NSTATE):
        ynew[q] = table[0][q]
        err[q] = table[0][q] - table[1][q]


cdef double _crossing_offset(const double *y, const double *f0, const double *ynew,
                             const double *fnew, double hh, double target,
                             const Model *m) noexcept nogil:
    """Time (s) from the start of the step (y, f0) -> (ynew, fnew) of length hh at which phi
    reaches target: Newton on short signed Dormand-Prince steps from the nearer end, whose
    error is negligible over so short a span; no iteration at all when the end is so close
    that the linear estimate is exact to 1e-18 s, as for a step aimed at the crossing."""
    cdef double yl[NSTATE]
    cdef double fl[NSTATE]
    cdef double e2[NSTATE]
    cdef bint back = fabs(target - ynew[2]) < fabs(target - y[2])
    cdef const double *yb = ynew if back else y
    cdef const double *fb = fnew if back else f0
    cdef double base_t = hh if back else 0.0
    cdef double dl = (target - yb[2]) / yb[3] if yb[3] != 0.0 else 0.0
    cdef double dh
    cdef int it
    if _newton_done(dl, yb, fb):
        return base_t + dl
    for it in range(8):
        dopri_step(yb, fb, dl, m, yl, fl, e2)
        dh = (yl[2] - target) / yl[3] if yl[3] != 0.0 else 0.0
        dl -= dh
        if _newton_done(dh, yl, fl):
            break
    return base_t + dl


def law_dv(double theta, int kind, const double[::1] coef):
    """dV/dtheta (N m) of the law coded by ``kind``."""
    cdef double p[8]
    cdef Model m
    p[0] = 1.0
    p[6] = 1.0
    model_init(&m, p, kind, coef, 0.0)
    return law_dv_c(theta, &m)


def rhs(const double[::1] y, double current, double[::1] p, int kind, const double[::1] coef,
        double[::1] out):
    """Accelerations for state y = (theta, theta_dot, phi, phi_dot) into ``out``."""
    cdef Model m
    model_init(&m, &p[0], kind, coef, current)
    rhs_c(&y[0], &m, &out[0])


def dop853_once(const double[::1] y, double h, double current, double[::1] p, int kind,
                const double[::1] coef):
    """One Dormand-Prince 8(5,3) step of length h (s) from y: (y_new, err5, err3) as arrays."""
    cdef Model m
    model_init(&m, &p[0], kind, coef, current)
    cdef double f0[NSTATE]
    cdef double fnew[NSTATE]
    out = np.empty((3, NSTATE))
    cdef double[:, ::1] o = out
    rhs_c(&y[0], &m, f0)
    dop853_step(&y[0], f0, h, &m, &o[0, 0], fnew, &o[1, 0], &o[2, 0])
    return out[0], out[1], out[2]


def integrate(double[::1] y, long long turns, double t, double tc, double t_end, double h,
              const double[::1] sched_t, const double[::1] sched_i, const double[::1] sched_s,
              double[::1] p, int kind, const double[::1] coef, double ref, long long div,
              double rtol, double atol, const double[::1] floors, double[::1] ev_t,
              long long[::1] ev_k, long long max_events, int method):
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
    cdef double order_exp, grow
    if method == M_GBS:
        order_exp = 1.0 / (2 * GBSK - 1)
        grow = 4.0
    elif method == M_DOP853:
        order_exp = 1.0 / 8.0
        grow = 6.0
    else:
        order_exp = 0.2
        grow = 5.0
    cdef double f0[NSTATE]
    cdef double fnew[NSTATE]
    cdef double ynew[NSTATE]
    cdef double err[NSTATE]
    cdef double e3[NSTATE]
    cdef double *yy = &y[0]
    cdef Model m
    model_init(&m, &p[0], kind, coef, 0.0)
    cdef long long n_ev = 0
    cdef Py_ssize_t nsched = sched_t.shape[0]
    cdef Py_ssize_t js = 0
    cdef long long next_k
    cdef double phase, limit, target, hh, to_cross, en, off, fac, yk, tn
    cdef long long n_to
    cdef bint aimed, clipped
    cdef int mcode = method
    cdef int j
    with nogil:
        # schedule position, current and the next crossing index at the start of the run
        while js + 1 < nsched and sched_t[js + 1] <= t:
            js += 1
        m.current = sched_i[js]
        phase = (yy[2] - ref) / C_TWO_PI * div
        next_k = turns * div + <long long>floor(phase) + 1
        m.p[7] = sched_s[js]
        rhs_c(yy, &m, f0)
        while t + tc < t_end and n_ev < max_events:
            limit = t_end
            if js + 1 < nsched and sched_t[js + 1] < limit:
                limit = sched_t[js + 1]
            target = ref + C_TWO_PI * (next_k - turns * div) / div
            hh = h
            aimed = False
            if yy[3] > 0.0:
                # predicted time to the next crossing, split into equal steps no longer than h
                to_cross = (target - yy[2]) / yy[3]
                if 0.0 < to_cross <= C_AIM_STEPS * hh:
                    n_to = <long long>ceil(to_cross / hh)
                    hh = to_cross / n_to
                    aimed = n_to == 1
            clipped = False
            if (t + tc) + hh >= limit:
                hh = limit - (t + tc)
                clipped = True
                aimed = False
            if hh <= 0.0:
                hh = 0.0
            if mcode == M_GBS:
                gbs_step(yy, f0, hh, &m, ynew, err)
                en = _error_norm(yy, ynew, err, rtol, atol, &floors[0])
            elif mcode == M_DOP853:
                dop853_step(yy, f0, hh, &m, ynew, fnew, err, e3)
                en = _error_norm853(yy, ynew, err, e3, rtol, atol, &floors[0])
            else:
                dopri_step(yy, f0, hh, &m, ynew, fnew, err)
                en = _error_norm(yy, ynew, err, rtol, atol, &floors[0])
            if en > 1.0 and hh > 1e-12:
                fac = 0.9 * pow(en, -order_exp)
                h = hh * (fac if fac > 0.2 else 0.2)
                continue
            if mcode == M_GBS:
                rhs_c(ynew, &m, fnew)
            while n_ev < max_events:
                target = ref + C_TWO_PI * (next_k - turns * div) / div
                # an aimed step may stop a rounding short of its crossing: count it all the same
                if ynew[2] < target and not (aimed and target - ynew[2] < 1e-6 * C_TWO_PI / div):
                    break
                off = _crossing_offset(yy, f0, ynew, fnew, hh, target, &m)
                ev_t[n_ev] = t + (tc + off)
                ev_k[n_ev] = next_k
                n_ev += 1
                next_k += 1
            # take the step: compensated time update, new state, phi wrapped to [0, 2 pi)
            yk = hh + tc
            tn = t + yk
            tc = yk - (tn - t)
            t = tn
            for j in range(NSTATE):
                yy[j] = ynew[j]
                f0[j] = fnew[j]
            while yy[2] >= C_TWO_PI:
                yy[2] -= C_TWO_PI
                turns += 1
            while yy[2] < 0.0:
                yy[2] += C_TWO_PI
                turns -= 1
            if not clipped and not aimed:
                fac = 0.9 * pow(en, -order_exp) if en > 0.0 else grow
                if fac < 0.2:
                    fac = 0.2
                if fac > grow:
                    fac = grow
                h = hh * fac
            if clipped and (t + tc) >= limit and limit < t_end:
                js += 1
                m.current = sched_i[js]
                m.p[7] = sched_s[js]
                rhs_c(yy, &m, f0)
    return turns, t, tc, h, n_ev

