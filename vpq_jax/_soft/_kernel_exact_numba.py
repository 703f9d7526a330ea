"""The numba code for the soft model's sums over exact-form faces (`vpq_jax._soft._host`), the
counterpart of `_kernel_numba` (point form), in the same style: float32, branch-free loops
that vectorise, the log from the float bits (`_kernel_numba._log_bits`).

Per face, as the JAX functions `_solid_angle.signed_solid_angles(form="exact")`,
`smooth_abs` and `SoftModel._visibility_part`: with a = v0 - e, b = v1 - e, c = v2 - e,

    Omega = 2 atan2(N.(e - v0), |a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)

(Van Oosterom & Strackee; atan2 by the polynomial of `_solid_angle.atan2`), om = |Omega|,
t = om |e - centroid|^2 / (A width), u = min(t, 1), mag = om u (2 - u), and a_i = mag times
the interpolated mask of the side the eye sees (num < 0: the back). Module-level
functions, so that numba caches them on disk.
"""

import numba as nb
import numpy as np

from ._kernel_numba import _log_bits, _split_bits

f32 = np.float32
# (views, values) of `views_grad`: s0, s1, s2, d s_k / d e (3 x 3) and d s_k / d w_j (3 x 6),
# the layout of `_kernel_numba.GRAD_SIZE`
GRAD_SIZE = 3 + 9 + 18
# `_solid_angle._ATAN_Q`: atan(t) = t + t^3 Q(t^2) on [-1, 1]
Q0, Q1, Q2, Q3 = f32(-0.33332391), f32(0.19974212), f32(-0.14041312), f32(0.09968428)
Q4, Q5, Q6 = f32(-0.06020245), f32(0.02473356), f32(-0.00482239)
HALF_PI = f32(np.pi / 2)


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True, inline="always")
def _atan2(y, x):
    """`_solid_angle.atan2`: 2 atan(s), s = y / (sqrt(x^2 + y^2) + |x|), folded for x < 0."""
    dd = np.sqrt(x * x + y * y) + abs(x)
    s = y / max(dd, f32(1e-30))
    z = s * s
    q = Q0 + z * (Q1 + z * (Q2 + z * (Q3 + z * (Q4 + z * (Q5 + z * Q6)))))
    a = s + s * z * q
    hp = HALF_PI - f32(2.0) * HALF_PI * f32(y < 0)
    neg = f32(x < 0)
    return f32(2.0) * (a + neg * (hp - f32(2.0) * a))


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True, inline="always")
def _exact_form(e0, e1, e2, rows, inv_width, i):
    """The per-face quantities of face ``i``: num = N.(e - v0), den, the vectors a, b, c
    and their lengths (for the derivative), om = |Omega|, r = e - centroid, t and mag."""
    v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z, nx, ny, nz, d, cx, cy, cz, inn, lq = rows
    ax, ay, az = v0x[i] - e0, v0y[i] - e1, v0z[i] - e2
    bx, by, bz = v1x[i] - e0, v1y[i] - e1, v1z[i] - e2
    qx, qy, qz = v2x[i] - e0, v2y[i] - e1, v2z[i] - e2
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(qx * qx + qy * qy + qz * qz)
    ab = ax * bx + ay * by + az * bz
    ac = ax * qx + ay * qy + az * qz
    bc = bx * qx + by * qy + bz * qz
    num = nx[i] * e0 + ny[i] * e1 + nz[i] * e2 - d[i]
    den = la * lb * lc + ab * lc + ac * lb + bc * la
    om = abs(f32(2.0) * _atan2(num, den))
    r0, r1, r2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
    r2s = r0 * r0 + r1 * r1 + r2 * r2
    t = om * r2s * inn[i] * inv_width
    u = min(t, f32(1.0))
    return num, om, u * (f32(2.0) - u) * om


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _view(e, idx, w, rows, front, back, closed, inv_width, scale, valid, bufs, out):
    """(s0, s1, s2, s3) over the exact-form faces (mask columns 0..n-1) at one eye."""
    lq = rows[17]
    a_f, a_i, m_f, m_i, k_f, k_i = bufs
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f0, f1, f2, f3, f4, f5 = front[idx[0]], front[idx[1]], front[idx[2]], front[idx[3]], front[idx[4]], front[idx[5]]  # fmt: skip  # noqa: E501
    b0, b1, b2, b3, b4, b5 = back[idx[0]], back[idx[1]], back[idx[2]], back[idx[3]], back[idx[4]], back[idx[5]]  # fmt: skip  # noqa: E501
    w0, w1, w2, w3, w4, w5 = w[0], w[1], w[2], w[3], w[4], w[5]
    open_ = f32(0.0) if closed else f32(1.0)
    s0 = f32(0.0)
    s2 = f32(0.0)
    for i in range(n):
        num, _, mag = _exact_form(e0, e1, e2, rows, inv_width, i)
        side = f32(num < 0)  # 1: the eye sees the back side
        vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
        vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
        a = mag * (vf + side * (open_ * vb - vf))
        a_f[i] = max(a, f32(1e-30))
        s0 += a
        s2 += a * lq[i]
    _split_bits(a_i, m_i, k_i, n)
    s1 = f32(0.0)
    for i in range(n):
        s1 += a_f[i] * _log_bits(k_f[i], m_f[i])
    s3 = f32(0.0)
    if scale > 0:  # few faces: the plain exponential
        for i in range(n):
            s3 += valid[i] * -np.expm1(-a_f[i] * scale)
    out[0], out[1], out[2], out[3] = s0, s1, s2, s3


@nb.njit(cache=True, nogil=True)
def _buffers(n):
    """Scratch rows: a, mantissas and exponents as float32 with int32 views."""
    a_f = np.empty(n, np.float32)
    m_f = np.empty(n, np.float32)
    k_f = np.empty(n, np.float32)
    return a_f, a_f.view(np.int32), m_f, m_f.view(np.int32), k_f, k_f.view(np.int32)


@nb.njit(parallel=True, fastmath=True, error_model="numpy", cache=True, nogil=True)
def views(eyes, idx, w, rows, front, back, closed, inv_width, scales, valid, out, threads):
    """`_view` for every eye into ``out[v]``, the views interleaved over ``threads``
    threads, each with its own scratch rows (as `_kernel_numba.views`)."""
    n = rows[17].shape[0]
    for t in nb.prange(threads):
        bufs = _buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view(
                eyes[v], idx[v], w[v], rows, front, back, closed, inv_width, scales[v],
                valid, bufs, out[v],
            )  # fmt: skip


@nb.njit(fastmath=True, error_model="numpy", cache=True, nogil=True)
def _view_grad(e, idx, w, rows, front, back, closed, inv_width, bufs, out):
    """(s0, s1, s2) of `_view` at one eye and their derivatives (`GRAD_SIZE` values).

    d Omega = 2 (den N - num d den) / (num^2 + den^2), with d|a| = -a / |a| and
    d(a.b) = -(a + b) by the eye; d om = sign(num) d Omega; d t = (d om d2 + 2 om r) inn iw
    (r = e - centroid, d2 = |r|^2); d mag = d om u (2 - u) + om (2 - 2u) d t (t < 1);
    d a / d e = vis d mag and d a / d w_j = mag m_j. d(a log a)/da = log a + 1 for a > 0,
    0 at a = 0, as the JAX `plogq`."""
    v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z, nx, ny, nz, d, cx, cy, cz, inn, lq = rows
    a_f, a_i, m_f, m_i, k_f, k_i = bufs
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f0, f1, f2, f3, f4, f5 = front[idx[0]], front[idx[1]], front[idx[2]], front[idx[3]], front[idx[4]], front[idx[5]]  # fmt: skip  # noqa: E501
    b0, b1, b2, b3, b4, b5 = back[idx[0]], back[idx[1]], back[idx[2]], back[idx[3]], back[idx[4]], back[idx[5]]  # fmt: skip  # noqa: E501
    w0, w1, w2, w3, w4, w5 = w[0], w[1], w[2], w[3], w[4], w[5]
    one, two, zero = f32(1.0), f32(2.0), f32(0.0)
    open_ = zero if closed else one
    s0 = zero
    s2 = zero
    for i in range(n):
        num, _, mag = _exact_form(e0, e1, e2, rows, inv_width, i)
        side = f32(num < 0)
        vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
        vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
        a = mag * (vf + side * (open_ * vb - vf))
        a_f[i] = max(a, f32(1e-30))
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
        ax, ay, az = v0x[i] - e0, v0y[i] - e1, v0z[i] - e2
        bx, by, bz = v1x[i] - e0, v1y[i] - e1, v1z[i] - e2
        qx, qy, qz = v2x[i] - e0, v2y[i] - e1, v2z[i] - e2
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(qx * qx + qy * qy + qz * qz)
        ab = ax * bx + ay * by + az * bz
        ac = ax * qx + ay * qy + az * qz
        bc = bx * qx + by * qy + bz * qz
        num = nx[i] * e0 + ny[i] * e1 + nz[i] * e2 - d[i]
        den = la * lb * lc + ab * lc + ac * lb + bc * la
        om = abs(f32(2.0) * _atan2(num, den))
        sg = one - two * f32(num < 0)
        # d den / d e from d|a| = -a / |a|, d(a.b) = -(a + b)
        ka = (lb * lc + bc) / la + lc + lb
        kb = (la * lc + ac) / lb + lc + la
        kc = (la * lb + ab) / lc + lb + la
        dd0 = -(ka * ax + kb * bx + kc * qx)
        dd1 = -(ka * ay + kb * by + kc * qy)
        dd2 = -(ka * az + kb * bz + kc * qz)
        g = two * sg / max(num * num + den * den, f32(1e-30))
        do0 = g * (den * nx[i] - num * dd0)
        do1 = g * (den * ny[i] - num * dd1)
        do2 = g * (den * nz[i] - num * dd2)
        r0, r1, r2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
        r2s = r0 * r0 + r1 * r1 + r2 * r2
        k = inn[i] * inv_width
        t = om * r2s * k
        inside = f32(t < one)
        u = min(t, one)
        fu = u * (two - u)
        mag = om * fu
        kt = om * (two - two * u) * k * inside
        p = fu + kt * r2s  # d mag = p d om + 2 kt om r
        q = two * kt * om
        side = f32(num < 0)
        vf = w0 * f0[i] + w1 * f1[i] + w2 * f2[i] + w3 * f3[i] + w4 * f4[i] + w5 * f5[i]
        vb = w0 * b0[i] + w1 * b1[i] + w2 * b2[i] + w3 * b3[i] + w4 * b4[i] + w5 * b5[i]
        keep = one - side * (one - open_)  # closed meshes hide back sides
        vis = (vf + side * (vb - vf)) * keep
        da0 = vis * (p * do0 + q * r0)
        da1 = vis * (p * do1 + q * r1)
        da2 = vis * (p * do2 + q * r2)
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
def views_grad(eyes, idx, w, rows, front, back, closed, inv_width, out, threads):
    """`_view_grad` for every eye into ``out[v]`` (as `views`)."""
    n = rows[17].shape[0]
    for t in nb.prange(threads):
        bufs = _buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view_grad(eyes[v], idx[v], w[v], rows, front, back, closed, inv_width, bufs, out[v])
