"""The numba code of `vpq_jax._converged`: the cells each contour segment passes through,
and the triangles whose interior some segment crosses. Module-level functions, so that
numba caches the compiled code on disk."""

import numba as nb
import numpy as np

EPS = 1e-6  # cells: a segment closer than this to a triangle's boundary only touches it


@nb.njit(cache=True, nogil=True, inline="always")
def _clip(a_u, a_v, du, dv, rows, cols):
    """Liang-Barsky: the parameters [t0, t1] of the segment inside [0, cols] x [0, rows]
    (t0 > t1: none)."""
    t0, t1 = 0.0, 1.0
    for p, q in ((-du, a_u), (du, cols - a_u), (-dv, a_v), (dv, rows - a_v)):
        if p == 0.0:
            if q < 0.0:
                return 1.0, 0.0
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
    return t0, t1


@nb.njit(cache=True, nogil=True)
def _walk(a_u, a_v, b_u, b_v, rows, cols, out, n):
    """Append to ``out[n:]`` the flat indices of the cells (r, c) (spanning [c, c + 1) x
    [r, r + 1)) that the segment a-b passes through, in order (Amanatides & Woo), and
    return the new length; with ``out`` None only count them."""
    t0, t1 = _clip(a_u, a_v, b_u - a_u, b_v - a_v, rows, cols)
    if t0 > t1:
        return n
    du, dv = b_u - a_u, b_v - a_v
    pu, pv = a_u + t0 * du, a_v + t0 * dv
    qu, qv = a_u + t1 * du, a_v + t1 * dv
    c = min(max(int(np.floor(pu)), 0), cols - 1)
    r = min(max(int(np.floor(pv)), 0), rows - 1)
    c_end = min(max(int(np.floor(qu)), 0), cols - 1)
    r_end = min(max(int(np.floor(qv)), 0), rows - 1)
    su = 1 if du > 0 else -1
    sv = 1 if dv > 0 else -1
    inf = np.inf
    tdu = abs(1.0 / du) if du != 0 else inf
    tdv = abs(1.0 / dv) if dv != 0 else inf
    if du != 0:
        nu = (c + 1 - pu) / du if du > 0 else (pu - c) / -du
    else:
        nu = inf
    if dv != 0:
        nv = (r + 1 - pv) / dv if dv > 0 else (pv - r) / -dv
    else:
        nv = inf
    limit = abs(c_end - c) + abs(r_end - r) + 1
    for _ in range(limit):
        if out is not None:
            out[n] = r * cols + c
        n += 1
        if c == c_end and r == r_end:
            break
        if nu < nv:
            c += su
            nu += tdu
        else:
            r += sv
            nv += tdv
        if c < 0 or c >= cols or r < 0 or r >= rows:
            break
    return n


@nb.njit(cache=True, nogil=True)
def cell_lists(u0, v0, u1, v1, rows, cols):
    """The segments through each cell, as a CSR table: ``start`` (rows * cols + 1) and
    ``segs``: cell k holds segs[start[k]:start[k + 1]]."""
    m = len(u0)
    total = 0
    for k in range(m):
        total = _walk(u0[k], v0[k], u1[k], v1[k], rows, cols, None, total)
    cells = np.empty(total, np.int64)
    owner = np.empty(total, np.int64)
    n = 0
    for k in range(m):
        n2 = _walk(u0[k], v0[k], u1[k], v1[k], rows, cols, cells, n)
        owner[n:n2] = k
        n = n2
    order = np.argsort(cells, kind="mergesort")
    start = np.zeros(rows * cols + 1, np.int64)
    for i in range(n):
        start[cells[i] + 1] += 1
    for i in range(rows * cols):
        start[i + 1] += start[i]
    return start, owner[order]


@nb.njit(cache=True, nogil=True, inline="always")
def _side(px, py, qx, qy, x, y):
    """Twice the signed area of (p, q, x): > 0 with x left of p->q."""
    return (qx - px) * (y - py) - (qy - py) * (x - px)


@nb.njit(cache=True, nogil=True, inline="always")
def _crosses(ax, ay, bx, by, cx, cy, s, px, py, qx, qy):
    """Whether segment p-q meets the open interior of triangle abc (orientation s): an
    endpoint strictly inside, or a proper crossing of an edge; touching the boundary, or
    running along an edge, is not."""
    lab = np.hypot(bx - ax, by - ay)
    lbc = np.hypot(cx - bx, cy - by)
    lca = np.hypot(ax - cx, ay - cy)
    for x, y in ((px, py), (qx, qy)):
        if (
            s * _side(ax, ay, bx, by, x, y) > EPS * lab
            and s * _side(bx, by, cx, cy, x, y) > EPS * lbc
            and s * _side(cx, cy, ax, ay, x, y) > EPS * lca
        ):
            return True
    lpq = np.hypot(qx - px, qy - py)
    for ex, ey, fx, fy, le in ((ax, ay, bx, by, lab), (bx, by, cx, cy, lbc), (cx, cy, ax, ay, lca)):
        d1 = _side(ex, ey, fx, fy, px, py)
        d2 = _side(ex, ey, fx, fy, qx, qy)
        d3 = _side(px, py, qx, qy, ex, ey)
        d4 = _side(px, py, qx, qy, fx, fy)
        tol_e, tol_s = EPS * le, EPS * lpq
        if ((d1 > tol_e and d2 < -tol_e) or (d1 < -tol_e and d2 > tol_e)) and (
            (d3 > tol_s and d4 < -tol_s) or (d3 < -tol_s and d4 > tol_s)
        ):
            return True
    return False


@nb.njit(cache=True, nogil=True, inline="always")
def _behind(p, q, normal, offset, eye_side, k):
    """Whether both ends of a segment lie beyond triangle k's plane, seen from the eye
    (the eye on side ``eye_side`` of n . x = offset): then it cannot hide any of it."""
    a = normal[k, 0] * p[0] + normal[k, 1] * p[1] + normal[k, 2] * p[2] - offset[k]
    b = normal[k, 0] * q[0] + normal[k, 1] * q[1] + normal[k, 2] * q[2] - offset[k]
    tol = 1e-9 * (abs(offset[k]) + np.sqrt(normal[k, 0] ** 2 + normal[k, 1] ** 2 + normal[k, 2] ** 2))
    return eye_side[k] * a < -tol and eye_side[k] * b < -tol


@nb.njit(cache=True, nogil=True)
def crossed(u, v, start, segs, su0, sv0, su1, sv1, p0, p1, normal, offset, eye_side, cols, out):
    """``out[k]`` = 1 where a segment listed in a cell under triangle k's bounding box
    (`cell_lists`) meets the triangle's open interior (`_crosses`) and does not lie wholly
    beyond its plane (``p0``, ``p1``: the segments' ends in 3-D; ``normal``, ``offset``,
    ``eye_side``: each triangle's plane and the side the eye is on)."""
    rows = (len(start) - 1) // cols
    for k in range(u.shape[0]):
        out[k] = 0
        ax, ay, bx, by, cx, cy = u[k, 0], v[k, 0], u[k, 1], v[k, 1], u[k, 2], v[k, 2]
        area = _side(ax, ay, bx, by, cx, cy)
        if area == 0.0 or not np.isfinite(area):
            continue
        s = 1.0 if area > 0 else -1.0
        c0 = max(0, int(np.floor(min(ax, bx, cx))))
        c1 = min(cols - 1, int(np.floor(max(ax, bx, cx))))
        r0 = max(0, int(np.floor(min(ay, by, cy))))
        r1 = min(rows - 1, int(np.floor(max(ay, by, cy))))
        found = False
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                cell = r * cols + c
                for j in range(start[cell], start[cell + 1]):
                    g = segs[j]
                    if _behind(p0[g], p1[g], normal, offset, eye_side, k):
                        continue
                    if _crosses(ax, ay, bx, by, cx, cy, s, su0[g], sv0[g], su1[g], sv1[g]):
                        found = True
                        break
                if found:
                    break
            if found:
                break
        out[k] = 1 if found else 0
