"""The numba kernel of the soft model's sums over point-form faces (host backend, `_host_sums`).

Per view, sums over faces of the soft solid angles a_i:

    s0 = sum a_i,  s1 = sum a_i log a_i,  s2 = sum a_i log q_i,  s3 = sum v_i (1 - exp(-a_i k))

(s3, with v_i = 1 for non-degenerate faces, only for the heuristic). XLA on CPU computes
a_i in one fused loop, but then writes it out and reduces each sum in its own scalar,
windowed pass, so each extra sum costs about as much as a_i itself: H and KL took ~1.0 s
for lucy at 2562 views, ~4 ns per face-view pair. This kernel evaluates the same formula as
the JAX point form (`_solid_angle.signed_solid_angles(form="point")`, `smooth_abs` and
`SoftModel._visibility_part`) in vectorised loops per view that accumulate the sums as they
go, with log and exp computed from the float bits and a polynomial so that they vectorise
too (`_numba_shared`). `views_grad` adds the sums' derivatives by the eye and by the
interpolation weights (`_layout.GRAD_SIZE` values per view). Forward and derivatives on
CPU in float32; other devices and float64 use the JAX functions, and the tests compare the
two.

Module-level functions, so that numba caches the compiled code on disk (``cache=True``).
"""

import numba as nb
import numpy as np

from ._numba_shared import (
    JIT,
    TINY,
    ZERO_GRAD,
    add_grad,
    buffers,
    mix,
    sample_rows,
    store_grad,
    sum_alog,
    sum_alog_grad,
)

f32 = np.float32
LOG2E = f32(1.0 / np.log(2.0))
# (2^f - 1) / f on |f| <= 1/2: Taylor coefficients ln2^j / j!, j = 1..7 (truncation
# < 1e-9 relative)
Q2 = tuple(f32(np.log(2.0) ** j / np.prod(np.arange(1, j + 1))) for j in range(1, 8))


@nb.njit(**JIT, inline="always")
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


@nb.njit(**JIT, inline="always")
def _point_form_grad(e0, e1, e2, rows, inv_width, i):
    """(num, mag, d mag / d e) of face ``i`` (`_point_form`). With r = e - c, n = N.r,
    d2 = r.r, rho = d2^-1/2: om = |n| rho^3 / 2, d om = (s rho^3 N / 2 - 3 om rho^2 r)
    (s = sign n); t = om d2 inn iw = |n| rho inn iw / 2, d t = inn iw (s rho N - |n| rho^3 r)
    / 2; mag = om u (2 - u), u = min(t, 1): d mag = d om u (2 - u) + om (2 - 2u) d t (t < 1)."""
    nx, ny, nz, cx, cy, cz, inn, _ = rows
    one, two, half = f32(1.0), f32(2.0), f32(0.5)
    c0, c1, c2 = e0 - cx[i], e1 - cy[i], e2 - cz[i]
    num = nx[i] * c0 + ny[i] * c1 + nz[i] * c2
    d2 = c0 * c0 + c1 * c1 + c2 * c2
    rho = one / np.sqrt(d2)
    rho3 = rho * rho * rho
    sg = one - two * f32(num < 0)
    an = abs(num)
    om = half * an * rho3
    t = half * an * rho * inn[i] * inv_width
    u = min(t, one)
    fu = u * (two - u)
    # d om and d t as p N + q r
    pom, qom = half * sg * rho3, f32(-3.0) * om * rho * rho
    kt = half * inn[i] * inv_width * f32(t < one) * om * (two - two * u)
    p = pom * fu + kt * sg * rho
    q = qom * fu - kt * an * rho3
    return num, om * fu, p * nx[i] + q * c0, p * ny[i] + q * c1, p * nz[i] + q * c2


@nb.njit(**JIT)
def _heuristic_sum(bufs, n, scale, valid):
    """s3 = sum v_i (1 - exp(-a_i scale)) from the a row of ``bufs`` (which it overwrites).

    1 - exp(-a scale) = 1 - 2^y, y = -a scale log2(e) >= -126, y = k + f with k the
    nearest integer (2^k from the exponent bits) and |f| <= 1/2:
    1 - 2^y = (1 - 2^k) - 2^k f Q(f), Q(f) = (2^f - 1) / f by its Taylor series,
    with no cancellation for small a (where 1 - exp(x) loses digits)."""
    a_f, a_i, m_f, m_i, k_f, k_i = bufs
    one, half = f32(1.0), f32(0.5)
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
    return s3


@nb.njit(**JIT)
def _view(e, idx, w, rows, front, back, col0, closed, inv_width, scale, valid, bufs, out):
    """The sums (s0, s1, s2, s3) of one eye ``e`` into ``out``; s3 only for ``scale`` > 0
    (the heuristic's pixels per steradian), else 0."""
    lq = rows[7]
    a_f = bufs[0]
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f = sample_rows(front, idx, col0)
    ws = (w[0], w[1], w[2], w[3], w[4], w[5])
    s0 = f32(0.0)
    s2 = f32(0.0)
    if closed:  # back sides are hidden: their masks are not read
        for i in range(n):
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            a = mag * mix(ws, f, i) * f32(num >= 0)
            a_f[i] = max(a, TINY)
            s0 += a
            s2 += a * lq[i]
    else:
        b = sample_rows(back, idx, col0)
        for i in range(n):
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            vf, vb = mix(ws, f, i), mix(ws, b, i)
            a = mag * (vb if num < 0 else vf)
            a_f[i] = max(a, TINY)
            s0 += a
            s2 += a * lq[i]
    out[0], out[1], out[2] = s0, sum_alog(bufs, n), s2
    out[3] = _heuristic_sum(bufs, n, scale, valid) if scale > 0 else f32(0.0)


@nb.njit(parallel=True, **JIT)
def views(eyes, idx, w, rows, front, back, col0, closed, inv_width, scales, valid, out, threads):
    """`_view` for every eye into ``out[v]``, the views interleaved over numba's threads
    (each with its own scratch rows). ``threads`` is passed in: `numba.get_num_threads`
    inside would stop numba caching the compiled code."""
    n = rows[0].shape[0]
    for t in nb.prange(threads):
        bufs = buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view(
                eyes[v], idx[v], w[v], rows, front, back, col0, closed, inv_width,
                scales[v], valid, bufs, out[v],
            )  # fmt: skip


@nb.njit(**JIT)
def _view_grad(e, idx, w, rows, front, back, col0, closed, inv_width, bufs, out):
    """(s0, s1, s2) of `_view` at one eye and their derivatives (`_layout.GRAD_SIZE` values
    into ``out``, `_numba_shared.add_grad`)."""
    lq = rows[7]
    a_f = bufs[0]
    n = lq.shape[0]
    e0, e1, e2 = e[0], e[1], e[2]
    f, b = sample_rows(front, idx, col0), sample_rows(back, idx, col0)
    ws = (w[0], w[1], w[2], w[3], w[4], w[5])
    open_ = f32(0.0) if closed else f32(1.0)
    s0 = f32(0.0)
    s2 = f32(0.0)
    for i in range(n):
        num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
        vf = mix(ws, f, i)
        a = mag * (vf + f32(num < 0) * (open_ * mix(ws, b, i) - vf))
        a_f[i] = max(a, TINY)
        s0 += a
        s2 += a * lq[i]
    s1 = sum_alog_grad(bufs, n)
    dlog = bufs[2]
    acc = ZERO_GRAD
    for i in range(n):
        num, mag, d0, d1, d2 = _point_form_grad(e0, e1, e2, rows, inv_width, i)
        acc = add_grad(acc, mag, num, d0, d1, d2, ws, f, b, i, open_, dlog[i], lq[i])
    store_grad(out, s0, s1, s2, acc)


@nb.njit(parallel=True, **JIT)
def views_grad(eyes, idx, w, rows, front, back, col0, closed, inv_width, out, threads):
    """`_view_grad` for every eye into ``out[v]`` (as `views`)."""
    n = rows[0].shape[0]
    for t in nb.prange(threads):
        bufs = buffers(n)
        for v in range(t, eyes.shape[0], threads):
            _view_grad(
                eyes[v], idx[v], w[v], rows, front, back, col0, closed, inv_width, bufs, out[v]
            )
