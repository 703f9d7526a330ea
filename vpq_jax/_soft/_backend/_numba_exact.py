"""The numba kernel of the soft model's sums over exact-form faces (host backend,
`_host_sums`), the counterpart of `_numba_point` in the same style: float32, branch-free
loops that vectorise, the log from the float bits (`_numba_shared`).

Per face, as the JAX functions `_solid_angle.signed_solid_angles(form="exact")`,
`smooth_abs` and `SoftModel._visibility_part`: with a = v0 - e, b = v1 - e, c = v2 - e,

    Omega = 2 atan2(N.(e - v0), |a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)

(Van Oosterom & Strackee; atan2 by the polynomial of `_solid_angle.atan2`, its
coefficients `_solid_angle.ATAN_Q`), om = |Omega|, t = om |e - centroid|^2 / (A width),
u = min(t, 1), mag = om u (2 - u), and a_i = mag times the interpolated mask of the side
the eye sees (num < 0: the back). Module-level functions, so that numba caches them on disk.
"""

import numba as nb
import numpy as np

from .._solid_angle import ATAN_Q
from ._numba_shared import (
    JIT,
    TINY,
    ZERO_GRAD,
    add_grad,
    buffers,
    sample_rows,
    seen,
    store_grad,
    sum_alog,
    sum_alog_grad,
)

f32 = np.float32
# atan(t) = t + t^3 Q(t^2) on [-1, 1]
Q0, Q1, Q2, Q3, Q4, Q5, Q6 = (f32(c) for c in ATAN_Q)
HALF_PI = f32(np.pi / 2)


@nb.njit(**JIT, inline="always")
def _atan2(y, x):
    """`_solid_angle.atan2`: 2 atan(s), s = y / (sqrt(x^2 + y^2) + |x|), folded for x < 0."""
    dd = np.sqrt(x * x + y * y) + abs(x)
    s = y / max(dd, TINY)
    z = s * s
    q = Q0 + z * (Q1 + z * (Q2 + z * (Q3 + z * (Q4 + z * (Q5 + z * Q6)))))
    a = s + s * z * q
    hp = HALF_PI - f32(2.0) * HALF_PI * f32(y < 0)
    neg = f32(x < 0)
    return f32(2.0) * (a + neg * (hp - f32(2.0) * a))


@nb.njit(**JIT, inline="always")
def _corners(e0, e1, e2, rows, i):
    """a, b, c (the corners of face ``i`` from the eye), their lengths and dot products,
    num = N.(e - v0) and den, the atan2 arguments of Omega / 2."""
    v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z, nx, ny, nz, d = rows[:13]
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
    return (ax, ay, az, bx, by, bz, qx, qy, qz), (la, lb, lc, ab, ac, bc), num, den


@nb.njit(**JIT, inline="always")
def _exact_form(e0, e1, e2, rows, inv_width, i):
    """(num, mag) of face ``i``: num = N.(e - v0) (< 0: the eye sees the back side) and
    the smoothed |Omega|."""
    cx, cy, cz, inn = rows[13:17]
    _, _, num, den = _corners(e0, e1, e2, rows, i)
    om = abs(f32(2.0) * _atan2(num, den))
    r0, r1, r2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
    r2s = r0 * r0 + r1 * r1 + r2 * r2
    t = om * r2s * inn[i] * inv_width
    u = min(t, f32(1.0))
    return num, u * (f32(2.0) - u) * om


@nb.njit(**JIT, inline="always")
def _exact_form_grad(e0, e1, e2, rows, inv_width, i):
    """(num, mag, d mag / d e) of face ``i`` (`_exact_form`).

    d Omega = 2 (den N - num d den) / (num^2 + den^2), with d|a| = -a / |a| and
    d(a.b) = -(a + b) by the eye; d om = sign(num) d Omega; d t = (d om d2 + 2 om r) inn iw
    (r = e - centroid, d2 = |r|^2); d mag = d om u (2 - u) + om (2 - 2u) d t (t < 1)."""
    nx, ny, nz = rows[9:12]
    cx, cy, cz, inn = rows[13:17]
    one, two = f32(1.0), f32(2.0)
    (ax, ay, az, bx, by, bz, qx, qy, qz), (la, lb, lc, ab, ac, bc), num, den = _corners(
        e0, e1, e2, rows, i
    )
    om = abs(two * _atan2(num, den))
    sg = one - two * f32(num < 0)
    # d den / d e from d|a| = -a / |a|, d(a.b) = -(a + b)
    ka = (lb * lc + bc) / la + lc + lb
    kb = (la * lc + ac) / lb + lc + la
    kc = (la * lb + ab) / lc + lb + la
    dd0 = -(ka * ax + kb * bx + kc * qx)
    dd1 = -(ka * ay + kb * by + kc * qy)
    dd2 = -(ka * az + kb * bz + kc * qz)
    g = two * sg / max(num * num + den * den, TINY)
    do0 = g * (den * nx[i] - num * dd0)
    do1 = g * (den * ny[i] - num * dd1)
    do2 = g * (den * nz[i] - num * dd2)
    r0, r1, r2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
    r2s = r0 * r0 + r1 * r1 + r2 * r2
    k = inn[i] * inv_width
    t = om * r2s * k
    u = min(t, one)
    fu = u * (two - u)
    kt = om * (two - two * u) * k * f32(t < one)
    p = fu + kt * r2s  # d mag = p d om + 2 kt om r
    q = two * kt * om
    return num, om * fu, p * do0 + q * r0, p * do1 + q * r1, p * do2 + q * r2


@nb.njit(**JIT)
def _area_sums(e, ws, f, b, rows, open_, inv_width, a_f):
    """(s0, s2) over the exact-form faces at eye ``e``, each face's a_i (floored at
    `TINY`) into ``a_f``."""
    lq = rows[17]
    e0, e1, e2 = e[0], e[1], e[2]
    s0 = f32(0.0)
    s2 = f32(0.0)
    for i in range(lq.shape[0]):
        num, mag = _exact_form(e0, e1, e2, rows, inv_width, i)
        a = seen(mag, num, ws, f, b, i, open_)
        a_f[i] = max(a, TINY)
        s0 += a
        s2 += a * lq[i]
    return s0, s2


@nb.njit(**JIT)
def _view(e, idx, w, rows, front, back, closed, inv_width, scale, valid, bufs, out):
    """(s0, s1, s2, s3) over the exact-form faces (mask columns 0..n-1) at one eye; s3
    only for ``scale`` > 0 (the heuristic's pixels per steradian), else 0."""
    a_f = bufs[0]
    n = rows[17].shape[0]
    ws = (w[0], w[1], w[2], w[3], w[4], w[5])
    f, b = sample_rows(front, idx, 0), sample_rows(back, idx, 0)
    open_ = f32(0.0) if closed else f32(1.0)
    s0, s2 = _area_sums(e, ws, f, b, rows, open_, inv_width, a_f)
    s1 = sum_alog(bufs, n)
    s3 = f32(0.0)
    if scale > 0:  # few faces: the plain exponential
        for i in range(n):
            s3 += valid[i] * -np.expm1(-a_f[i] * scale)
    out[0], out[1], out[2], out[3] = s0, s1, s2, s3


@nb.njit(parallel=True, **JIT)
def views(eyes, idx, w, rows, front, back, closed, inv_width, scales, valid, out, threads):
    """`_view` for every eye into ``out[v]``, the views interleaved over ``threads``
    threads, each with its own scratch rows (as `_numba_point.views`)."""
    n = rows[17].shape[0]
    for t in nb.prange(threads):
        bufs = buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view(
                eyes[v], idx[v], w[v], rows, front, back, closed, inv_width, scales[v],
                valid, bufs, out[v],
            )  # fmt: skip


@nb.njit(**JIT)
def _view_grad(e, idx, w, rows, front, back, closed, inv_width, bufs, out):
    """(s0, s1, s2) of `_view` at one eye and their derivatives (`_layout.GRAD_SIZE`
    values into ``out``, `_numba_shared.add_grad`)."""
    lq = rows[17]
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    ws = (w[0], w[1], w[2], w[3], w[4], w[5])
    f, b = sample_rows(front, idx, 0), sample_rows(back, idx, 0)
    open_ = f32(0.0) if closed else f32(1.0)
    s0, s2 = _area_sums(e, ws, f, b, rows, open_, inv_width, bufs[0])
    s1 = sum_alog_grad(bufs, n)
    dlog = bufs[1]
    acc = ZERO_GRAD
    for i in range(n):
        num, mag, d0, d1, d2 = _exact_form_grad(e0, e1, e2, rows, inv_width, i)
        acc = add_grad(acc, mag, num, d0, d1, d2, ws, f, b, i, open_, dlog[i], lq[i])
    store_grad(out, s0, s1, s2, acc)


@nb.njit(parallel=True, **JIT)
def views_grad(eyes, idx, w, rows, front, back, closed, inv_width, out, threads):
    """`_view_grad` for every eye into ``out[v]`` (as `views`)."""
    n = rows[17].shape[0]
    for t in nb.prange(threads):
        bufs = buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view_grad(eyes[v], idx[v], w[v], rows, front, back, closed, inv_width, bufs, out[v])
