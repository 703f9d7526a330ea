"""The numba code of `vpq_jax._soft._kernel` (imported on first use: importing numba takes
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


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True, inline="always")
def _split_bits(a_i, m_i, k_i, n):
    """Write each a's mantissa as the float m in [1, 2) into ``m_i`` and its biased exponent
    E as the float 2^23 + E into ``k_i`` (int32 views of float32 buffers): the bits of
    2^23 + E are E | 0x4B000000, since integer-to-float conversions would not vectorise."""
    for i in range(n):
        m_i[i] = (a_i[i] & 0x7FFFFF) | 0x3F800000
        k_i[i] = (a_i[i] >> 23) | 0x4B000000


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True, inline="always")
def _log_bits(k_bits, m):
    """log a from `_split_bits`'s floats: log a = k ln 2 + log m, a = 2^k m, m moved into
    [sqrt(1/2), sqrt(2)); log m = 2 atanh(s), s = (m - 1) / (m + 1), |s| < 0.172, odd
    series to s^9 (truncation < 2e-9). Branch-free, so that loops calling it vectorise."""
    one, half = f32(1.0), f32(0.5)
    k = k_bits - f32(8388608.0 + 127.0)
    big = f32(m > SQRT2)
    m *= one - half * big
    k += big
    s = (m - one) / (m + one)
    z = s * s
    return k * LN2 + f32(2.0) * s * (one + z * (C3 + z * (C5 + z * (C7 + z * C9))))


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
    one, half, tiny = f32(1.0), f32(0.5), f32(1e-30)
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
    _split_bits(a_i, m_i, k_i, n)
    s1 = f32(0.0)
    for i in range(n):
        s1 += a_f[i] * _log_bits(k_f[i], m_f[i])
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


# Outputs of `_view_grad` per eye: the sums s0, s1, s2, their derivatives by the eye
# (3 x 3, row k = d s_k / d e) and by the k = 6 interpolation weights (3 x 6).
GRAD_SIZE = 3 + 9 + 18


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _view_grad(e, idx, w, rows, front, back, col0, closed, inv_width, bufs, out):
    """(s0, s1, s2) of `_view` at one eye and their derivatives (`GRAD_SIZE` values into
    ``out``). d(a log a)/da = log a + 1 for a > 0 and 0 at a = 0, as the JAX `plogq`.

    With r = e - c, n = N.r, d2 = r.r, rho = d2^-1/2: om = |n| rho^3 / 2,
    d om = (s rho^3 N / 2 - 3 om rho^2 r) (s = sign n); t = om d2 inn iw = |n| rho inn iw / 2,
    d t = inn iw (s rho N - |n| rho^3 r) / 2; mag = om u (2 - u), u = min(t, 1):
    d mag = d om u (2 - u) + om (2 - 2u) d t (t < 1); a = mag vis: d a / d e = vis d mag,
    d a / d w_j = mag m_j (the mask of the side the eye sees)."""
    nx, ny, nz, cx, cy, cz, inn, lq = rows
    a_f, a_i, m_f, m_i, k_f, k_i = bufs
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f0, f1, f2 = front[idx[0]][col0:], front[idx[1]][col0:], front[idx[2]][col0:]
    f3, f4, f5 = front[idx[3]][col0:], front[idx[4]][col0:], front[idx[5]][col0:]
    b0, b1, b2 = back[idx[0]][col0:], back[idx[1]][col0:], back[idx[2]][col0:]
    b3, b4, b5 = back[idx[3]][col0:], back[idx[4]][col0:], back[idx[5]][col0:]
    w0, w1, w2, w3, w4, w5 = w[0], w[1], w[2], w[3], w[4], w[5]
    one, two, half, tiny, zero = f32(1.0), f32(2.0), f32(0.5), f32(1e-30), f32(0.0)
    open_ = f32(0.0) if closed else f32(1.0)
    s0 = zero
    s2 = zero
    for i in range(n):
        num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
        side = f32(num < 0)  # 1: the eye sees the back side
        vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
        vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
        a = mag * (vf + side * (open_ * vb - vf))
        a_f[i] = max(a, tiny)
        s0 += a
        s2 += a * lq[i]
    _split_bits(a_i, m_i, k_i, n)
    s1 = zero
    for i in range(n):
        a = a_f[i]
        la = _log_bits(k_f[i], m_f[i])
        s1 += a * la
        m_f[i] = (la + one) * f32(a > f32(2e-30))  # d(a log a)/da, 0 where a = 0
    g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = zero
    h00 = h01 = h02 = h03 = h04 = h05 = zero
    h10 = h11 = h12 = h13 = h14 = h15 = zero
    h20 = h21 = h22 = h23 = h24 = h25 = zero
    for i in range(n):
        c0, c1, c2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
        num = nx[i] * c0 + ny[i] * c1 + nz[i] * c2
        d2 = c0 * c0 + c1 * c1 + c2 * c2
        rho = one / np.sqrt(d2)
        rho3 = rho * rho * rho
        sg = one - two * f32(num < 0)
        an = abs(num)
        om = half * an * rho3
        t = half * an * rho * inn[i] * inv_width
        inside = f32(t < one)
        u = min(t, one)
        fu = u * (two - u)
        mag = om * fu
        # d om and d t as p N + q r
        pom, qom = half * sg * rho3, f32(-3.0) * om * rho * rho
        kt = half * inn[i] * inv_width * inside * om * (two - two * u)
        p = pom * fu + kt * sg * rho
        q = qom * fu - kt * an * rho3
        side = f32(num < 0)
        vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
        vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
        keep = one - side * (one - open_)  # closed meshes hide back sides
        vis = (vf + side * (vb - vf)) * keep
        da0 = vis * (p * nx[i] + q * c0)
        da1 = vis * (p * ny[i] + q * c1)
        da2 = vis * (p * nz[i] + q * c2)
        gl = m_f[i]
        gq = lq[i]
        g00 += da0
        g01 += da1
        g02 += da2
        g10 += gl * da0
        g11 += gl * da1
        g12 += gl * da2
        g20 += gq * da0
        g21 += gq * da1
        g22 += gq * da2
        mf = mag * keep * (one - side)
        mb = mag * keep * side
        m0, m1, m2 = mf * f0[i] + mb * b0[i], mf * f1[i] + mb * b1[i], mf * f2[i] + mb * b2[i]
        m3, m4, m5 = mf * f3[i] + mb * b3[i], mf * f4[i] + mb * b4[i], mf * f5[i] + mb * b5[i]
        h00 += m0
        h01 += m1
        h02 += m2
        h03 += m3
        h04 += m4
        h05 += m5
        h10 += gl * m0
        h11 += gl * m1
        h12 += gl * m2
        h13 += gl * m3
        h14 += gl * m4
        h15 += gl * m5
        h20 += gq * m0
        h21 += gq * m1
        h22 += gq * m2
        h23 += gq * m3
        h24 += gq * m4
        h25 += gq * m5
    out[0], out[1], out[2] = s0, s1, s2
    out[3], out[4], out[5] = g00, g01, g02
    out[6], out[7], out[8] = g10, g11, g12
    out[9], out[10], out[11] = g20, g21, g22
    out[12], out[13], out[14], out[15], out[16], out[17] = h00, h01, h02, h03, h04, h05
    out[18], out[19], out[20], out[21], out[22], out[23] = h10, h11, h12, h13, h14, h15
    out[24], out[25], out[26], out[27], out[28], out[29] = h20, h21, h22, h23, h24, h25


@nb.njit(parallel=True, fastmath=True, error_model="numpy", cache=True, nogil=True)
def views_grad(eyes, idx, w, rows, front, back, col0, closed, inv_width, out, threads):
    """`_view_grad` for every eye into ``out[v]`` (as `views`)."""
    n = rows[0].shape[0]
    for t in nb.prange(threads):
        a_f = np.empty(n, np.float32)
        m_f = np.empty(n, np.float32)
        k_f = np.empty(n, np.float32)
        bufs = (a_f, a_f.view(np.int32), m_f, m_f.view(np.int32), k_f, k_f.view(np.int32))
        for v in range(t, eyes.shape[0], threads):
            _view_grad(
                eyes[v], idx[v], w[v], rows, front, back, col0, closed, inv_width, bufs, out[v]
            )
