"""numba code both kernels (`_numba_point`, `_numba_exact`) share: log and 1 - exp(-x) of
float32 from its bits (a bitcast intrinsic, so that the loops calling them vectorise), the
interpolated masks of the k = `K` sample views, the side of a face the eye sees, the sum
s1 = sum a log a, the gradient accumulation (the sums' derivatives by the eye and by the
weights), the chunk test of the forward kernel's culling (`_cull`) and the sample views
nearest each eye. Imported on first use (importing numba takes ~0.5 s).

Every helper that runs inside a per-face loop is ``inline="always"``, so that the loop
still compiles to one loop body (the 27 accumulators of `add_grad` travel as one tuple).
Against the former copies pasted into each kernel, on lucy (100k faces, `best_view`'s
model of 400 sample views; medians of alternating runs of the old and the new code on a
shared 2-core machine): `SoftModel.sweep` of 2562 views (four measures) 0.651 against
0.659 s, `HostModel.sums_grad` of 256 eyes 0.176 against 0.184 s, `best_view` (kl,
512^2 re-scoring) 1.14 against 1.14 s warm and 4.9 against 5.0 s cold, same values.
"""

import numba as nb
import numpy as np
from numba import types
from numba.extending import intrinsic

from ._layout import K

if K != 6:  # the kernels unroll the sample views: w0..w5 below
    raise ImportError(f"the numba kernels interpolate 6 sample views, the layout says {K}")

f32 = np.float32
LN2, SQRT2, LOG2E = f32(np.log(2.0)), f32(np.sqrt(2.0)), f32(1.0 / np.log(2.0))
# log m = 2 atanh(s) = 2 s (1 + s^2 / 3 + s^4 / 5 + ...)
C3, C5, C7, C9 = f32(1 / 3), f32(1 / 5), f32(1 / 7), f32(1 / 9)
# (2^f - 1) / f on |f| <= 1/2 (`one_minus_exp`): Taylor coefficients ln2^j / j!, j = 1..7
# (truncation < 1e-9 relative)
Q2 = tuple(f32(np.log(2.0) ** j / np.prod(np.arange(1, j + 1))) for j in range(1, 8))
TINY = f32(1e-30)  # floor of a before its log (the log of 0 would be -inf)
# error_model="numpy": no zero-division checks (they stop the loops vectorising)
JIT = dict(fastmath=True, error_model="numpy", cache=True, nogil=True)


def _bitcast(source, target, doc: str):
    """A numba intrinsic reinterpreting a ``source`` value's bits as ``target`` (a bitcast:
    it vectorises inside loops)."""

    def cast(typingctx, x):
        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(target))

        return target(source), codegen

    cast.__doc__ = doc
    return intrinsic(cast)


float_bits = _bitcast(types.float32, types.int32, "The bits of float32 ``x`` as an int32.")
bits_float = _bitcast(types.int32, types.float32, "The float32 whose bits are int32 ``x``.")


@nb.njit(**JIT, inline="always")
def log_bits(k_bits, m):
    """log a from its exponent and mantissa as floats (`log_f32`): log a = k ln 2 + log m,
    a = 2^k m, m moved into [sqrt(1/2), sqrt(2)); log m = 2 atanh(s), s = (m - 1) / (m + 1),
    |s| < 0.172, odd series to s^9 (truncation < 2e-9). Branch-free, so that loops calling
    it vectorise."""
    one, half = f32(1.0), f32(0.5)
    k = k_bits - f32(8388608.0 + 127.0)
    big = f32(m > SQRT2)
    m *= one - half * big
    k += big
    s = (m - one) / (m + one)
    z = s * s
    return k * LN2 + f32(2.0) * s * (one + z * (C3 + z * (C5 + z * (C7 + z * C9))))


@nb.njit(**JIT, inline="always")
def log_f32(a):
    """log a for a normal float32 a > 0, from its bits: the mantissa as the float m in
    [1, 2) and the biased exponent E as the float 2^23 + E (the bits of 2^23 + E are
    E | 0x4B000000: no integer-to-float conversion), then `log_bits`."""
    b = float_bits(a)
    return log_bits(bits_float((b >> 23) | 0x4B000000), bits_float((b & 0x7FFFFF) | 0x3F800000))


@nb.njit(**JIT, inline="always")
def one_minus_exp(x):
    """1 - exp(-x) for x >= 0, branch-free and without cancellation for small x:
    y = -x log2(e) >= -126, y = k + f with k the nearest integer (2^k from the exponent
    bits) and |f| <= 1/2: 1 - 2^y = (1 - 2^k) - 2^k f Q(f), Q(f) = (2^f - 1) / f by its
    Taylor series (`Q2`)."""
    one, half = f32(1.0), f32(0.5)
    y = max(-x * LOG2E, f32(-126.0))
    k = np.floor(y + half)
    p = bits_float((np.int32(k) + 127) << 23)
    f = y - k
    q = Q2[4] + f * (Q2[5] + f * Q2[6])
    q = Q2[0] + f * (Q2[1] + f * (Q2[2] + f * (Q2[3] + f * q)))
    return (one - p) - p * f * q


@nb.njit(cache=True, nogil=True)
def buffers(n):
    """Scratch rows of one thread: the faces' a, and d(a log a)/da (`sum_alog_grad`)."""
    return np.empty(n, np.float32), np.empty(n, np.float32)


@nb.njit(**JIT, inline="always")
def sample_rows(masks, idx, col0):
    """The mask rows (from column ``col0``) of the K sample views ``idx``."""
    return (
        masks[idx[0]][col0:], masks[idx[1]][col0:], masks[idx[2]][col0:],
        masks[idx[3]][col0:], masks[idx[4]][col0:], masks[idx[5]][col0:],
    )  # fmt: skip


@nb.njit(**JIT, inline="always")
def mix(w, m, i):
    """sum_j w_j m_j[i]: face ``i``'s mask interpolated with the weights ``w`` (a K-tuple)."""
    return w[0] * m[0][i] + w[1] * m[1][i] + w[2] * m[2][i] + w[3] * m[3][i] + w[4] * m[4][i] + w[5] * m[5][i]  # fmt: skip  # noqa: E501


@nb.njit(**JIT, inline="always")
def seen(mag, num, w, front, back, i, open_):
    """a = mag times the interpolated mask of the side the eye sees (num < 0: the back;
    hidden when ``open_`` is 0, a closed mesh)."""
    vf = mix(w, front, i)
    side = f32(num < 0)
    return mag * (vf + side * (open_ * mix(w, back, i) - vf))


@nb.njit(**JIT)
def sum_alog(bufs, n):
    """s1 = sum a log a over the ``n`` values a (floored at `TINY`) in ``bufs``' a row."""
    a_f = bufs[0]
    s1 = f32(0.0)
    for i in range(n):
        s1 += a_f[i] * log_f32(a_f[i])
    return s1


@nb.njit(**JIT)
def sum_alog_grad(bufs, n):
    """`sum_alog`, and d(a log a)/da = log a + 1 into ``bufs``' second row (0 where a = 0,
    as the JAX `plogq`)."""
    a_f, d_f = bufs
    one = f32(1.0)
    s1 = f32(0.0)
    for i in range(n):
        a = a_f[i]
        la = log_f32(a)
        s1 += a * la
        d_f[i] = (la + one) * f32(a > f32(2e-30))
    return s1


ZERO_GRAD = (f32(0.0),) * 27  # the accumulators of `add_grad`: 3 x 3 by e, 3 x K by w


@nb.njit(**JIT, inline="always")
def add_grad(acc, mag, num, de0, de1, de2, w, front, back, i, open_, dlog, log_q):
    """``acc`` (`ZERO_GRAD` layout) plus face ``i``'s terms: a = mag vis, d a / d e =
    vis d mag (``de``: d mag / d e) and d a / d w_j = mag m_j, the mask of the side the eye
    sees (num < 0: the back; closed meshes, ``open_`` 0, hide it); the sums s0, s1 and s2
    weigh them by 1, d(a log a)/da (``dlog``) and log q."""
    one = f32(1.0)
    side = f32(num < 0)
    keep = one - side * (one - open_)
    vf, vb = mix(w, front, i), mix(w, back, i)
    vis = (vf + side * (vb - vf)) * keep
    da0, da1, da2 = vis * de0, vis * de1, vis * de2
    mf, mb = mag * keep * (one - side), mag * keep * side
    f, b = front, back
    m0, m1, m2 = mf * f[0][i] + mb * b[0][i], mf * f[1][i] + mb * b[1][i], mf * f[2][i] + mb * b[2][i]  # fmt: skip  # noqa: E501
    m3, m4, m5 = mf * f[3][i] + mb * b[3][i], mf * f[4][i] + mb * b[4][i], mf * f[5][i] + mb * b[5][i]  # fmt: skip  # noqa: E501
    gl, gq = dlog, log_q
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = acc[0:9]
    h00, h01, h02, h03, h04, h05 = acc[9:15]
    h10, h11, h12, h13, h14, h15 = acc[15:21]
    h20, h21, h22, h23, h24, h25 = acc[21:27]
    return (
        g00 + da0, g01 + da1, g02 + da2,
        g10 + gl * da0, g11 + gl * da1, g12 + gl * da2,
        g20 + gq * da0, g21 + gq * da1, g22 + gq * da2,
        h00 + m0, h01 + m1, h02 + m2, h03 + m3, h04 + m4, h05 + m5,
        h10 + gl * m0, h11 + gl * m1, h12 + gl * m2, h13 + gl * m3, h14 + gl * m4, h15 + gl * m5,
        h20 + gq * m0, h21 + gq * m1, h22 + gq * m2, h23 + gq * m3, h24 + gq * m4, h25 + gq * m5,
    )  # fmt: skip


@nb.njit(**JIT, inline="always")
def store_grad(out, s0, s1, s2, acc):
    """The `_layout.GRAD_SIZE` outputs of one eye: the sums, then ``acc`` (`add_grad`)."""
    out[0], out[1], out[2] = s0, s1, s2
    for j in range(27):
        out[3 + j] = acc[j]


@nb.njit(**JIT)
def chunk_flags(e, cones, flags):
    """flags[c] = 0 where every face of chunk ``c`` turns its back to the eye ``e`` (so has
    a = 0 on a closed mesh), else 1, from the chunk's cone (`_cull.cones`: unit axis, the
    centroids' mean p, cos and sin of the half-angle alpha, the largest offset
    m = N.(p - c) of a face, N unit). With v = e - p at angle beta to the axis,
    N.(e - c) = N.v + N.(p - c) <= |v| cos(max(beta - alpha, 0)) + m for every face, a
    bound that is < 0 iff beta > alpha and v.axis cos(alpha) + |v x axis| sin(alpha) + m < 0."""
    ax, ay, az, px, py, pz, ca, sa, off = cones
    e0, e1, e2 = e[0], e[1], e[2]
    for c in range(flags.shape[0]):
        v0, v1, v2 = e0 - px[c], e1 - py[c], e2 - pz[c]
        vv = v0 * v0 + v1 * v1 + v2 * v2
        dot = ax[c] * v0 + ay[c] * v1 + az[c] * v2  # |v| cos(beta)
        perp = np.sqrt(max(vv - dot * dot, f32(0.0)))  # |v| sin(beta)
        behind = (dot < np.sqrt(vv) * ca[c]) & (dot * ca[c] + perp * sa[c] + off[c] < 0)
        flags[c] = np.uint8(1) - np.uint8(behind)


@nb.njit(parallel=True, cache=True, nogil=True)
def nearest(u, dirs, idx, sims):
    """The ``idx.shape[1]`` sample directions ``dirs`` nearest each unit direction ``u[v]``
    into ``idx[v]``, largest d . u first (ties to the lower index), and their d . u into
    ``sims[v]``; float64, products summed in the order x, y, z (as numpy's einsum)."""
    top = idx.shape[1]
    for v in nb.prange(u.shape[0]):
        u0, u1, u2 = u[v, 0], u[v, 1], u[v, 2]
        best, at = sims[v], idx[v]
        best[:] = -np.inf
        at[:] = -1
        for m in range(dirs.shape[0]):
            s = dirs[m, 0] * u0 + dirs[m, 1] * u1 + dirs[m, 2] * u2
            if s > best[top - 1]:
                j = top - 1
                while j > 0 and best[j - 1] < s:
                    best[j], at[j] = best[j - 1], at[j - 1]
                    j -= 1
                best[j], at[j] = s, m
