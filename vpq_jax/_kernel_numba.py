"""The numba code of `vpq_jax._kernel` (imported on first use: importing numba takes
~0.5 s). Module-level functions, so that numba can cache the compiled code on disk."""

import numba as nb
import numpy as np

f32 = np.float32
LN2, LOG2E, SQRT2 = f32(np.log(2.0)), f32(1.0 / np.log(2.0)), f32(np.sqrt(2.0))
# log m = 2 atanh(s) = 2 s (1 + s^2 / 3 + s^4 / 5 + ...)
C3, C5, C7, C9 = f32(1 / 3), f32(1 / 5), f32(1 / 7), f32(1 / 9)
# (2^f - 1) / f on |f| <= 1/2: Taylor coefficients ln2^j / j!, j = 1..7 (truncation
# < 1e-9 relative)
Q2 = tuple(f32(np.log(2.0) ** j / np.prod(np.arange(1, j + 1))) for j in range(1, 8))


# error_model="numpy": no zero-division checks (they stop the loops vectorising)
@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True, inline="always")
def _point_form(e0, e1, e2, rows, inv_width, i):
    """(N.(e - c), smoothed |omega|) of face ``i``: `_solid_angle.signed_solid_angles`'s
    point form A cos / d^2 = N.(e - c) / (2 d^3), smoothed by `smooth_abs` as
    |omega| u (2 - u), u = min(|omega| d^2 / (A width), 1)."""
    nx, ny, nz, cx, cy, cz, inn, _ = rows
    c0, c1, c2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
    num = nx[i] * c0 + ny[i] * c1 + nz[i] * c2  # < 0: the eye sees the back side
    d2 = c0 * c0 + c1 * c1 + c2 * c2
    r = f32(1.0) / np.sqrt(d2)
    om = abs(f32(0.5) * num * (r * r * r))
    u = min(om * (d2 * inn[i] * inv_width), f32(1.0))
    return num, om * u * (f32(2.0) - u)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _view(e, idx, w, rows, front, back, col0, closed, inv_width, scale, valid, bufs, out):
    """The sums (s0, s1, s2, s3) of one eye ``e`` into ``out`` (`_kernel.point_sums`)."""
    lq = rows[7]
    a_f, a_i, m_f, m_i, k_f, k_i = bufs  # float32 buffers and their int32 views
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f0, f1, f2 = front[idx[0]][col0:], front[idx[1]][col0:], front[idx[2]][col0:]
    f3, f4, f5 = front[idx[3]][col0:], front[idx[4]][col0:], front[idx[5]][col0:]
    w0, w1, w2, w3, w4, w5 = w[0], w[1], w[2], w[3], w[4], w[5]
    one, two, half, tiny = f32(1.0), f32(2.0), f32(0.5), f32(1e-30)
    s0 = f32(0.0)
    s2 = f32(0.0)
    if closed:  # back sides are hidden
        for i in range(n):
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            vis = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
            a = mag * vis * f32(num >= 0)
            a_f[i] = max(a, tiny)
            s0 += a
            s2 += a * lq[i]
    else:
        b0, b1, b2 = back[idx[0]][col0:], back[idx[1]][col0:], back[idx[2]][col0:]
        b3, b4, b5 = back[idx[3]][col0:], back[idx[4]][col0:], back[idx[5]][col0:]
        for i in range(n):
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
            vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
            a = mag * (vb if num < 0 else vf)
            a_f[i] = max(a, tiny)
            s0 += a
            s2 += a * lq[i]
    # log a = k ln 2 + log m, a = 2^k m, m in [sqrt(1/2), sqrt(2)): log m = 2 atanh(s),
    # s = (m - 1) / (m + 1), |s| < 0.172, odd series to s^9 (truncation < 2e-9)
    # (the exponent E goes through the float 2^23 + E, whose bits are E | 0x4B000000:
    # integer-to-float conversions would not vectorise)
    for i in range(n):
        m_i[i] = (a_i[i] & 0x7FFFFF) | 0x3F800000
        k_i[i] = (a_i[i] >> 23) | 0x4B000000
    s1 = f32(0.0)
    for i in range(n):
        k = k_f[i] - f32(8388608.0 + 127.0)
        m = m_f[i]
        big = f32(m > SQRT2)  # branch-free, so that the loop vectorises
        m *= one - half * big
        k += big
        s = (m - one) / (m + one)
        z = s * s
        lm = two * s * (one + z * (C3 + z * (C5 + z * (C7 + z * C9))))
        a = a_f[i]
        s1 += a * (k * LN2 + lm)
    out[0], out[1], out[2] = s0, s1, s2
    if scale <= 0:
        out[3] = f32(0.0)
        return
    # 1 - exp(-a scale) = 1 - 2^y, y = -a scale log2(e) >= -126, y = k + f with k the
    # nearest integer (2^k from the exponent bits) and |f| <= 1/2:
    # 1 - 2^y = (1 - 2^k) - 2^k f Q(f), Q(f) = (2^f - 1) / f by its Taylor series,
    # with no cancellation for small a (where 1 - exp(x) loses digits)
    for i in range(n):
        y = max(-a_f[i] * scale * LOG2E, f32(-126.0))
        k = np.floor(y + half)
        m_i[i] = (np.int32(k) + 127) << 23
        a_f[i] = y - k
    s3 = f32(0.0)
    for i in range(n):
        f = a_f[i]
        q = Q2[4] + f * (Q2[5] + f * Q2[6])
        q = Q2[0] + f * (Q2[1] + f * (Q2[2] + f * (Q2[3] + f * q)))
        p = m_f[i]
        s3 += valid[i] * ((one - p) - p * f * q)
    out[3] = s3


@nb.njit(parallel=True, fastmath=True, error_model="numpy", cache=True, nogil=True)
def views(eyes, idx, w, rows, front, back, col0, closed, inv_width, scales, valid, out, threads):
    """`_view` for every eye into ``out[v]``, the views interleaved over numba's threads
    (each with its own scratch rows). ``threads`` is passed in: `numba.get_num_threads`
    inside would stop numba caching the compiled code."""
    n = rows[0].shape[0]
    for t in nb.prange(threads):
        a_f = np.empty(n, np.float32)
        m_f = np.empty(n, np.float32)
        k_f = np.empty(n, np.float32)
        bufs = (a_f, a_f.view(np.int32), m_f, m_f.view(np.int32), k_f, k_f.view(np.int32))
        for v in range(t, eyes.shape[0], threads):
            _view(
                eyes[v],
                idx[v],
                w[v],
                rows,
                front,
                back,
                col0,
                closed,
                inv_width,
                scales[v],
                valid,
                bufs,
                out[v],
            )
