"""The numba kernel of the soft model's sums over point-form faces (host backend, `_host_sums`).

Per view, sums over faces of the soft solid angles a_i:

    s0 = sum a_i,  s1 = sum a_i log a_i,  s2 = sum a_i log q_i,  s3 = sum v_i (1 - exp(-a_i k))

(s3, with v_i = 1 for non-degenerate faces, only for the heuristic). XLA on CPU computes
a_i in one fused loop, but then writes it out and reduces each sum in its own scalar,
windowed pass, so each extra sum costs about as much as a_i itself: H and KL took ~1.0 s
for lucy at 2562 views, ~4 ns per face-view pair. This kernel evaluates the same formula as
the JAX point form (`_solid_angle.signed_solid_angles(form="point")`, `smooth_abs` and
`SoftModel._visibility_part`) in vectorised loops that accumulate the sums as they go, with
log and exp computed from the float bits and a polynomial so that they vectorise too
(`_numba_shared`).

`views` takes the eyes in blocks of neighbours and the faces in tiles (`TILE`): each tile
is summed for every eye of a block in turn while its rows are in cache, and on a closed
mesh only over the chunks of faces (`_cull.CHUNK`) that the eye may see the front of
(`_cull`; runs of such chunks, gaps of up to `GAP` chunks bridged). `views_grad` adds
the sums' derivatives by the eye and by the interpolation weights (`_layout.GRAD_SIZE`
values per view). Forward and derivatives on CPU in float32; other devices and float64 use
the JAX functions, and the tests compare the two.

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
    chunk_flags,
    log_f32,
    mix,
    one_minus_exp,
    sample_rows,
    store_grad,
    sum_alog_grad,
)

f32 = np.float32
GAP = 3
TILE = 8192  # faces summed for every eye of a block in turn (rounded to whole chunks)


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


@nb.njit(**JIT, inline="always")
def _run(e, ws, f, b, rows, closed, inv_width, lo, hi, a_f):
    """(s0, s1, s2) over the faces lo..hi-1 at eye ``e``, and their a into ``a_f[:hi - lo]``
    (unsigned indices: no negative-index wrap, which would stop the loops vectorising)."""
    lq = rows[7]
    e0, e1, e2 = e
    base = np.uint64(lo)
    s0, s1, s2 = f32(0.0), f32(0.0), f32(0.0)
    if closed:  # back sides are hidden: their masks are not read
        for k in range(hi - lo):
            i = base + np.uint64(k)
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            a = mag * mix(ws, f, i) * f32(num >= 0)
            a_f[k] = max(a, TINY)
            s0 += a
            s2 += a * lq[i]
    else:
        for k in range(hi - lo):
            i = base + np.uint64(k)
            num, mag = _point_form(e0, e1, e2, rows, inv_width, i)
            vf, vb = mix(ws, f, i), mix(ws, b, i)
            a = mag * (vb if num < 0 else vf)
            a_f[k] = max(a, TINY)
            s0 += a
            s2 += a * lq[i]
    for k in range(hi - lo):
        s1 += a_f[k] * log_f32(a_f[k])
    return s0, s1, s2


@nb.njit(**JIT)
def _heuristic(a_f, n, scale, valid, lo):
    """s3 = sum v_i (1 - exp(-a_i scale)) over the faces lo..lo+n-1 (their a in ``a_f``)."""
    base = np.uint64(lo)
    s3 = f32(0.0)
    for k in range(n):
        s3 += valid[base + np.uint64(k)] * one_minus_exp(a_f[k] * scale)
    return s3


@nb.njit(**JIT)
def _eye_tile(e, idx, w, masks, rows, opts, t0, t1, seen, scale, valid, a_f, acc):
    """Add the sums (s0, s1, s2, s3) of the faces t0..t1-1 at eye ``e`` to ``acc``, over the
    runs of chunks that ``seen`` (`_numba_shared.chunk_flags`) does not rule out; s3 only
    for ``scale`` > 0 (the heuristic's pixels per steradian). ``opts``: (closed, 1 / width,
    faces per chunk)."""
    front, back, col0 = masks
    closed, inv_width, chunk = opts
    f, b = sample_rows(front, idx, col0), sample_rows(back, idx, col0)
    ws = (w[0], w[1], w[2], w[3], w[4], w[5])
    c, stop = t0 // chunk, -(-t1 // chunk)
    while c < stop:
        if seen[c] == 0:
            c += 1
            continue
        first = last = c
        while c + 1 < stop and c - last <= GAP:  # bridge gaps of up to GAP chunks
            c += 1
            if seen[c] != 0:
                last = c
        c = last + 1
        lo, hi = first * chunk, min(c * chunk, t1)
        s0, s1, s2 = _run((e[0], e[1], e[2]), ws, f, b, rows, closed, inv_width, lo, hi, a_f)
        acc[0] += s0
        acc[1] += s1
        acc[2] += s2
        if scale > 0:
            acc[3] += _heuristic(a_f, hi - lo, scale, valid, lo)


@nb.njit(**JIT)
def _block(eyes, idx, w, masks, rows, cones, opts, scales, valid, v0, v1, out):
    """The sums of the eyes v0..v1-1 into ``out``: their chunk flags, then the faces tile
    by tile (`TILE`), each tile for every eye of the block while its rows are in cache."""
    n = rows[0].shape[0]
    chunk = opts[2]
    chunks = cones[0].shape[0]
    tile = max(TILE // chunk, 1) * chunk
    seen = np.empty((v1 - v0, chunks), np.uint8)
    for j in range(v1 - v0):
        chunk_flags(eyes[v0 + j], cones, seen[j])
    acc = np.zeros((v1 - v0, 4), np.float64)
    a_f = np.empty(tile, np.float32)
    for t0 in range(0, n, tile):
        t1 = min(t0 + tile, n)
        for j in range(v1 - v0):
            v = v0 + j
            _eye_tile(
                eyes[v], idx[v], w[v], masks, rows, opts, t0, t1, seen[j], scales[v], valid,
                a_f, acc[j],
            )  # fmt: skip
    for j in range(v1 - v0):
        for k in range(4):
            out[v0 + j, k] = acc[j, k]


@nb.njit(parallel=True, **JIT)
def views(eyes, idx, w, masks, rows, cones, opts, scales, valid, starts, out):
    """The sums (s0, s1, s2, s3) of every eye into ``out[v]``, by blocks of eyes
    ``starts[b]:starts[b + 1]`` (`_cull.view_blocks`) over numba's threads; s3 only where
    ``scales[v]`` > 0. ``masks``: (front, back, first column of these faces); ``cones``:
    those of the chunks (`_cull.cones`); ``opts``: (closed, 1 / width, faces per chunk:
    an argument, not a constant, so that it is the one the cones were built for)."""
    for blk in nb.prange(starts.shape[0] - 1):
        _block(
            eyes, idx, w, masks, rows, cones, opts, scales, valid, starts[blk],
            starts[blk + 1], out,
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
    dlog = bufs[1]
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
