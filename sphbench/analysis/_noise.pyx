# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""The compiled loops of the noise model (sphbench.analysis.noise, .estimates): the lag-1
autocorrelations of the identification, the weight forms of a linear estimate's variance, the
flicker and random-walk quadratic forms, and the exact NNLS of a level fit.

The loops release the GIL and take and return numpy arrays and floats, in the units their
callers document."""

import numpy as np

from sphbench.analysis._threads import LANES, THREADED_POINTS, executor, halves, over

from libc.math cimport INFINITY, fabs, log, sqrt

ctypedef long long i64


# the residual's rms, relative to the largest |z|, below which it is the rounding's alone
cdef double QUIET_RESIDUAL = 1e-14


cdef void _lag1_one(const double *x, Py_ssize_t nx, Py_ssize_t m, int dmax,
                    double *out) noexcept nogil:
    """decimated_lag1 into out[0..2]."""
    cdef Py_ssize_t n = (nx + m - 1) // m if m > 0 else 0, k
    cdef double c = (n - 1) / 2.0
    cdef double inv_h = 1.0 / (c if c > 1.0 else 1.0)
    cdef double s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, b0 = 0.0, b1 = 0.0, b2 = 0.0
    cdef double u, zk, u2, zmax = 0.0, quiet
    cdef double a[3][3]
    cdef double b[3]
    cdef double s[5]
    cdef double c0, c1, c2
    cdef double sv[3]
    cdef double svv[3]
    cdef double slag[3]
    cdef double first[3]
    cdef double last[3]
    cdef double r0, r1, v1, r, w1, w2, pr, pv1, pv2
    cdef double q0, l0, q1, l1, q2, l2, t0, t1, t2
    cdef double mean, den, num
    cdef int d, rr, qq
    cdef Py_ssize_t cnt
    out[0] = out[1] = out[2] = 0.0
    for k in range(n):
        u = (k - c) * inv_h
        zk = x[k * m]
        if fabs(zk) > zmax:
            zmax = fabs(zk)
        u2 = u * u
        s1 += u
        s2 += u2
        s3 += u2 * u
        s4 += u2 * u2
        b0 += zk
        b1 += u * zk
        b2 += u2 * zk
    s[0] = <double>n
    s[1] = s1
    s[2] = s2
    s[3] = s3
    s[4] = s4
    b[0] = b0
    b[1] = b1
    b[2] = b2
    for rr in range(3):
        for qq in range(3):
            a[rr][qq] = s[rr + qq]
    if not _solve3(a, b):
        return
    c0, c1, c2 = b[0], b[1], b[2]
    for d in range(3):
        sv[d] = svv[d] = slag[d] = first[d] = last[d] = 0.0
    u = (0 - c) * inv_h
    r0 = x[0] - c0 - c1 * u - c2 * u * u
    sv[0] = r0
    svv[0] = r0 * r0
    first[0] = r0
    last[0] = r0
    if n > 1:
        u = (1 - c) * inv_h
        r1 = x[m] - c0 - c1 * u - c2 * u * u
        v1 = r1 - r0
        sv[0] += r1
        svv[0] += r1 * r1
        slag[0] += r0 * r1
        sv[1] = v1
        svv[1] = v1 * v1
        first[1] = v1
        last[0] = r1
        last[1] = v1
        t0, q0, l0 = sv[0], svv[0], slag[0]
        t1, q1, l1 = sv[1], svv[1], 0.0
        t2, q2, l2 = 0.0, 0.0, 0.0
        pr, pv1, pv2 = r1, v1, 0.0
        for k in range(2, n):
            u = (k - c) * inv_h
            r = x[k * m] - c0 - c1 * u - c2 * u * u
            w1 = r - pr
            w2 = w1 - pv1
            t0 += r
            q0 += r * r
            l0 += pr * r
            t1 += w1
            q1 += w1 * w1
            l1 += pv1 * w1
            t2 += w2
            q2 += w2 * w2
            l2 += pv2 * w2
            pr, pv1, pv2 = r, w1, w2
        # the second difference's first value has no predecessor: l2 took 0 * v2[0]
        if n > 2:
            u = (2 - c) * inv_h
            first[2] = ((x[2 * m] - c0 - c1 * u - c2 * u * u) - r1) - v1
            last[2] = pv2
        last[0] = pr
        last[1] = pv1
        sv[0], svv[0], slag[0] = t0, q0, l0
        sv[1], svv[1], slag[1] = t1, q1, l1
        sv[2], svv[2], slag[2] = t2, q2, l2
    # a residual no larger than the rounding of z (a series constant to its last digits,
    # such as a rounding with nothing left beside it) has no correlation to measure: its
    # r1 would be the rounding's, anything in [-1, 1], and is taken as 0
    quiet = QUIET_RESIDUAL * zmax
    for d in range((dmax if dmax < 2 else 2) + 1):
        cnt = n - d
        if cnt < 3:
            break
        mean = sv[d] / cnt
        den = svv[d] - cnt * mean * mean
        num = slag[d] - mean * (2.0 * sv[d] - first[d] - last[d]) + (cnt - 1) * mean * mean
        out[d] = num / den if den > cnt * quiet * quiet else 0.0


cdef bint _solve3(double a[3][3], double b[3]) noexcept nogil:
    """Solve a z = b in place (b becomes z) by Gaussian elimination with partial pivoting;
    False for a singular a."""
    cdef int col, row, piv, j
    cdef double best, f, tmp
    for col in range(3):
        piv = col
        best = fabs(a[col][col])
        for row in range(col + 1, 3):
            if fabs(a[row][col]) > best:
                best = fabs(a[row][col])
                piv = row
        if best == 0.0:
            return False
        if piv != col:
            for j in range(3):
                tmp = a[col][j]
                a[col][j] = a[piv][j]
                a[piv][j] = tmp
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        for row in range(col + 1, 3):
            f = a[row][col] / a[col][col]
            for j in range(col, 3):
                a[row][j] -= f * a[col][j]
            b[row] -= f * b[col]
    for col in range(2, -1, -1):
        tmp = b[col]
        for j in range(col + 1, 3):
            tmp -= a[col][j] * b[j]
        b[col] = tmp / a[col][col]
    return True


def decimated_lag1(const double[::1] x, Py_ssize_t m, int dmax):
    """Lag-1 autocorrelations r1[d], d = 0..2, of the d-th differences of z = x[::m]
    after a quadratic in the index is removed from z (Riley & Greenhall's noise
    identification), in two passes and without copying z. ``dmax`` is at most 2."""
    out_arr = np.zeros(3)
    cdef double[::1] out = out_arr
    if x.shape[0] == 0:
        return out_arr
    with nogil:
        _lag1_one(&x[0], x.shape[0], m, dmax, &out[0])
    return out_arr


def _lag1_lane(const double[::1] x, const i64[::1] ms, const i64[::1] lane, i64 g, int dmax,
               double[:, ::1] out):
    cdef Py_ssize_t q
    with nogil:
        for q in range(ms.shape[0]):
            if lane[q] == g:
                _lag1_one(&x[0], x.shape[0], ms[q], dmax, &out[q, 0])


def decimated_lag1_many(x, ms, dmax):
    """decimated_lag1 at every averaging factor of ``ms``, one row each, the factors
    dealt to the threads by their work (n / m points each: m = 1 is half of an octave set)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    ms = np.ascontiguousarray(ms, dtype=np.int64)
    out = np.zeros((ms.size, 3))
    if x.size == 0 or ms.size == 0:
        return out
    lanes = LANES if x.size >= THREADED_POINTS else 1
    lanes = max(1, min(lanes, ms.size))
    lane = np.zeros(ms.size, dtype=np.int64)
    load = np.zeros(lanes)
    for q in np.argsort(ms, kind="stable"):  # the largest jobs first, each to the idlest lane
        g = int(np.argmin(load))
        lane[q] = g
        load[g] += x.shape[0] / max(int(ms[q]), 1)
    if lanes == 1:
        _lag1_lane(x, ms, lane, 0, dmax, out)
    else:
        jobs = [executor().submit(_lag1_lane, x, ms, lane, g, dmax, out) for g in range(lanes)]
        for j in jobs:
            j.result()
    return out


cdef void _forms_range(const double *i, const double *w, const double *poly, bint use_poly,
                       Py_ssize_t k0, Py_ssize_t k1, double lo, double inv_width, double centre,
                       Py_ssize_t bins, double *wb, double *ib, double *cnt,
                       double *out) noexcept nogil:
    """The weight forms over passages k0..k1-1 with the prefix sums started at zero:
    out = (sum w^2, sum w (x p0 - p1), sum w, sum w x), the bins accumulated into wb, ib,
    cnt. The weights are ``w``, or with ``use_poly`` the polynomial ``poly`` = (mi, scale,
    c0, c1, c2)."""
    cdef double mi = poly[0], scale = poly[1], c0 = poly[2], c1 = poly[3], c2 = poly[4]
    cdef double s2 = 0.0, p0 = 0.0, p1 = 0.0, s = 0.0, u, wk, x
    cdef Py_ssize_t k, q
    for k in range(k0, k1):
        if use_poly:
            u = (i[k] - mi) / scale
            wk = c0 * u + c1 * u * u + c2
        else:
            wk = w[k]
        x = i[k] - centre
        s2 += wk * wk
        s += wk * (x * p0 - p1)
        p0 += wk
        p1 += wk * x
        q = <Py_ssize_t>((i[k] - lo) * inv_width)
        if q > bins - 1:
            q = bins - 1
        wb[q] += wk
        ib[q] += i[k]
        cnt[q] += 1.0
    out[0] = s2
    out[1] = s
    out[2] = p0
    out[3] = p1


def _forms_part(const double[::1] i, const double[::1] w, const double[::1] poly, bint use_poly,
                Py_ssize_t k0, Py_ssize_t k1, double lo, double inv_width, double centre,
                Py_ssize_t bins):
    """_forms_range of one part, into bins of its own: (the four sums, wb, ib, cnt)."""
    wb = np.zeros(bins)
    ib = np.zeros(bins)
    cnt = np.zeros(bins)
    sums = np.zeros(4)
    cdef double[::1] wbv = wb, ibv = ib, cntv = cnt, sv = sums
    cdef const double *wp = &w[0] if w.shape[0] else NULL
    with nogil:
        _forms_range(&i[0], wp, &poly[0], use_poly, k0, k1, lo, inv_width, centre, bins,
                     &wbv[0], &ibv[0], &cntv[0], &sv[0])
    return sums, wb, ib, cnt


def _weight_forms(i, w, poly, bint use_poly, Py_ssize_t bins):
    """weight_forms, the halves of a long piece in two threads: each part's prefix sums start
    at zero, and sum w (x (P0 + p0) - (P1 + p1)) = s_part + P0 sum w x - P1 sum w puts
    the parts together exactly (P the sums of the parts before)."""
    cdef Py_ssize_t n = i.shape[0]
    if n == 0:
        return 0.0, 0.0, np.zeros(bins), np.zeros(bins)
    lo = float(i[0])
    width = (float(i[n - 1]) - lo) / bins + 1e-12
    inv_width = 1.0 / width
    centre = float(i[n // 2])
    parts = over(lambda k0, k1: _forms_part(i, w, poly, use_poly, k0, k1, lo, inv_width, centre,
                                            bins), halves(n))
    s2 = s = p0 = p1 = 0.0
    for sums, _, _, _ in parts:
        s2 += sums[0]
        s += sums[1] + p0 * sums[3] - p1 * sums[2]
        p0 += sums[2]
        p1 += sums[3]
    wb, ib, cnt = parts[0][1], parts[0][2], parts[0][3]
    for _, b, c, k in parts[1:]:
        wb += b
        ib += c
        cnt += k
    q = np.arange(bins)
    ib = np.where(cnt > 0, ib / np.where(cnt > 0, cnt, 1.0), lo + (q + 0.5) * width)
    return s2, -s, wb, ib


def weight_forms(i, w, bins):
    """For weights ``w`` over cycle indices ``i`` (sorted): sum w^2, -1/2 sum sum w_a w_b
    |i_a - i_b| (the variance of sum w x for a random walk x of unit step when sum w = 0, by
    prefix sums in one pass), and ``w`` summed into ``bins`` equal bins along i with the
    mean i of each bin (for binned_form)."""
    return _weight_forms(np.ascontiguousarray(i, dtype=np.float64),
                         np.ascontiguousarray(w, dtype=np.float64), np.zeros(5), False,
                         int(bins))


def polynomial_weight_forms(i, mi, scale, c0, c1, c2, bins):
    """weight_forms for the polynomial weights w = c0 u + c1 u^2 + c2, u = (i - mi) / scale
    (computed in the pass, never stored)."""
    poly = np.array([mi, scale, c0, c1, c2], dtype=np.float64)
    return _weight_forms(np.ascontiguousarray(i, dtype=np.float64), np.zeros(0), poly, True,
                         int(bins))


def lag_forms(const double[::1] centre, const double[::1] wb):
    """(sum_ab w_a w_b d^2 ln d, sum_ab w_a w_b d^3), d = |centre_a - centre_b|: the
    quadratic forms of binned weights under the generalised covariances of flicker and
    random-walk FM (noise.linear_estimate_variance), without the bins-by-bins matrices."""
    cdef Py_ssize_t n = centre.shape[0], a, b
    cdef double f = 0.0, r = 0.0, d, ww, fa, ra
    with nogil:
        for a in range(n):
            fa = 0.0
            ra = 0.0
            for b in range(a + 1, n):
                d = fabs(centre[a] - centre[b])
                if d > 0:
                    fa += wb[b] * d * d * log(d)
                    ra += wb[b] * d * d * d
            f += wb[a] * fa
            r += wb[a] * ra
    return 2.0 * f, 2.0 * r


cdef bint _solve_small(double *g, double *x, int k) noexcept nogil:
    """Solve the k x k system g x = x (g row-major, overwritten; x the right-hand side,
    replaced by the solution) by Gaussian elimination with partial pivoting; False where a
    pivot vanishes."""
    cdef int col, row, piv, j
    cdef double best, f, tmp
    for col in range(k):
        piv = col
        best = fabs(g[col * k + col])
        for row in range(col + 1, k):
            if fabs(g[row * k + col]) > best:
                best = fabs(g[row * k + col])
                piv = row
        if best <= 1e-300:
            return False
        if piv != col:
            for j in range(k):
                tmp = g[col * k + j]
                g[col * k + j] = g[piv * k + j]
                g[piv * k + j] = tmp
            tmp = x[col]
            x[col] = x[piv]
            x[piv] = tmp
        for row in range(col + 1, k):
            f = g[row * k + col] / g[col * k + col]
            for j in range(col, k):
                g[row * k + j] -= f * g[col * k + j]
            x[row] -= f * x[col]
    for col in range(k - 1, -1, -1):
        tmp = x[col]
        for j in range(col + 1, k):
            tmp -= g[col * k + j] * x[j]
        x[col] = tmp / g[col * k + col]
    return True


def nnls_subsets(const double[:, ::1] a, const double[::1] b, const unsigned char[:, ::1] masks):
    """Non-negative least squares of a x = b for a handful of columns (at most 8), exactly:
    the best of the unconstrained fits on each subset of columns (the rows of ``masks``, in
    order) whose coefficients are all >= 0, from the normal equations of the columns scaled
    to unit norm; a subset whose system is singular is passed over (its fitted values are
    some smaller subset's). Zeros where no subset fits better than nothing."""
    cdef Py_ssize_t m = a.shape[0], k = a.shape[1], s, i, j, q, p, ns = masks.shape[0]
    if k > 8:
        raise ValueError("nnls_subsets: at most 8 columns")
    out_arr = np.zeros(k)
    cdef double[::1] out = out_arr
    cdef double norm[8]
    cdef double gram[64]
    cdef double rhs[8]
    cdef double g[64]
    cdef double x[8]
    cdef double c[8]
    cdef int idx[8]
    cdef double bb = 0.0, ssr, best = INFINITY, v
    cdef bint ok
    with nogil:
        for j in range(k):
            v = 0.0
            for i in range(m):
                v += a[i, j] * a[i, j]
            norm[j] = sqrt(v) if v > 0 else 1.0
        for i in range(m):
            bb += b[i] * b[i]
        for j in range(k):
            v = 0.0
            for i in range(m):
                v += a[i, j] / norm[j] * b[i]
            rhs[j] = v
            for q in range(j, k):
                v = 0.0
                for i in range(m):
                    v += (a[i, j] / norm[j]) * (a[i, q] / norm[q])
                gram[j * k + q] = v
                gram[q * k + j] = v
        for s in range(ns):
            p = 0
            for j in range(k):
                if masks[s, j]:
                    idx[p] = <int>j
                    p += 1
            for i in range(p):
                x[i] = rhs[idx[i]]
                for j in range(p):
                    g[i * p + j] = gram[idx[i] * k + idx[j]]
            if not _solve_small(g, x, <int>p):
                continue
            ok = True
            for j in range(k):
                c[j] = 0.0
            for i in range(p):
                c[idx[i]] = x[i]
                if x[i] < 0:
                    ok = False
            if not ok:
                continue
            ssr = bb
            for i in range(k):
                ssr -= 2.0 * c[i] * rhs[i]
                for j in range(k):
                    ssr += c[i] * gram[i * k + j] * c[j]
            if ssr < bb and ssr < best:
                best = ssr
                for j in range(k):
                    out[j] = c[j] / norm[j]
    return out_arr
