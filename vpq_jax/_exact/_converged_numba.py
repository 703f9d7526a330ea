"""The numba code of `vpq_jax._exact._converged`: the cells each contour segment passes through,
and, per triangle, its projection and whether a segment crosses its interior; the
triangles' solid angles. Module-level functions, so that numba caches the compiled code
on disk."""

import numba as nb
import numpy as np

EPS = 1e-6  # cells: a segment closer than this to a triangle's boundary only touches it
# pixels: a pixel centre this close to an edge (where a ray may meet the face across it:
# Embree's float32, re-decided in float64 within `tol.grazing`, ~3e-3 pixels at 512^2)
# does not stand for the triangle
HOLD_MARGIN = 0.01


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
    ``segs``: cell k holds segs[start[k]:start[k + 1]] (a counting sort of the cells that
    `_walk` visits)."""
    m = len(u0)
    total = 0
    for k in range(m):
        total = _walk(u0[k], v0[k], u1[k], v1[k], rows, cols, None, total)
    cells = np.empty(total, np.int64)
    n = 0
    for k in range(m):
        n = _walk(u0[k], v0[k], u1[k], v1[k], rows, cols, cells, n)
    start = np.zeros(rows * cols + 1, np.int64)
    for i in range(n):
        start[cells[i] + 1] += 1
    for i in range(rows * cols):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    segs = np.empty(n, np.int64)
    n = 0
    for k in range(m):
        n2 = _walk(u0[k], v0[k], u1[k], v1[k], rows, cols, cells, n)
        for i in range(n, n2):
            segs[fill[cells[i]]] = k
            fill[cells[i]] += 1
        n = n2
    return start, segs


@nb.njit(cache=True, nogil=True, inline="always")
def _camera(px, py, pz, target, depth, right, up, forward):
    """p - e in the camera's basis (right, up, forward) for the eye e = target - depth
    forward, formed as (p - target) + depth forward: no large terms for a far eye."""
    x, y, z = px - target[0], py - target[1], pz - target[2]
    return (
        x * right[0] + y * right[1] + z * right[2],
        x * up[0] + y * up[1] + z * up[2],
        x * forward[0] + y * forward[1] + z * forward[2] + depth,
    )


@nb.njit(cache=True, nogil=True, inline="always")
def _cells(x, y, d, scale, grid):
    """Mask cells (u right, v down, one cell of margin: the image spans [1, grid + 1]) of
    the camera-frame point (x, y, d), ``scale`` cells per unit of the plane at depth 1."""
    return x / d * scale + grid / 2 + 1.0, grid / 2 + 1.0 - y / d * scale


@nb.njit(cache=True, nogil=True)
def flipped(a, b, side):
    """The indices k where ``side[a[k]]`` and ``side[b[k]]`` differ in sign (np.sign)."""
    out = np.empty(len(a), np.int64)
    n = 0
    for k in range(len(a)):
        if np.sign(side[a[k]]) != np.sign(side[b[k]]):
            out[n] = k
            n += 1
    return out[:n]


@nb.njit(cache=True, nogil=True)
def project_segments(p, q, target, depth, right, up, forward, scale, grid, near):
    """Segments p[k]-q[k] in mask cells (`_cells`), cut where they pass within ``near``
    of the eye plane (at depth 2 near): (u0, v0, u1, v1) of those not wholly behind it,
    and which those are."""
    n = p.shape[0]
    keep = np.zeros(n, np.bool_)
    out = np.empty((4, n))
    m = 0
    for k in range(n):
        px, py, dp = _camera(p[k, 0], p[k, 1], p[k, 2], target, depth, right, up, forward)
        qx, qy, dq = _camera(q[k, 0], q[k, 1], q[k, 2], target, depth, right, up, forward)
        if dp <= near and dq <= near:
            continue
        keep[k] = True
        if dp <= near or dq <= near:
            s = min(max((2.0 * near - dp) / (dq - dp), 0.0), 1.0)
            cx, cy, cd = px + s * (qx - px), py + s * (qy - py), dp + s * (dq - dp)
            if dp <= near:
                px, py, dp = cx, cy, cd
            else:
                qx, qy, dq = cx, cy, cd
        out[0, m], out[1, m] = _cells(px, py, dp, scale, grid)
        out[2, m], out[3, m] = _cells(qx, qy, dq, scale, grid)
        m += 1
    return out[:, :m], keep


@nb.njit(cache=True, nogil=True, inline="always")
def _side(px, py, qx, qy, x, y):
    """Twice the signed area of (p, q, x): > 0 with x left of p->q."""
    return (qx - px) * (y - py) - (qy - py) * (x - px)


@nb.njit(cache=True, nogil=True, inline="always")
def _crosses(ax, ay, bx, by, cx, cy, s, lab, lbc, lca, px, py, qx, qy, lpq):
    """Whether segment p-q (length ``lpq``) meets the open interior of triangle abc
    (orientation s, edge lengths ``lab``, ``lbc``, ``lca``): an endpoint strictly inside,
    or a proper crossing of an edge; touching the boundary, or running along an edge, is
    not."""
    for x, y in ((px, py), (qx, qy)):
        if (
            s * _side(ax, ay, bx, by, x, y) > EPS * lab
            and s * _side(bx, by, cx, cy, x, y) > EPS * lbc
            and s * _side(cx, cy, ax, ay, x, y) > EPS * lca
        ):
            return True
    tol_s = EPS * lpq
    for ex, ey, fx, fy, le in ((ax, ay, bx, by, lab), (bx, by, cx, cy, lbc), (cx, cy, ax, ay, lca)):
        d1 = _side(ex, ey, fx, fy, px, py)
        d2 = _side(ex, ey, fx, fy, qx, qy)
        tol_e = EPS * le
        if not ((d1 > tol_e and d2 < -tol_e) or (d1 < -tol_e and d2 > tol_e)):
            continue
        d3 = _side(px, py, qx, qy, ex, ey)
        d4 = _side(px, py, qx, qy, fx, fy)
        if (d3 > tol_s and d4 < -tol_s) or (d3 < -tol_s and d4 > tol_s):
            return True
    return False


@nb.njit(cache=True, nogil=True)
def bucket_table(start, cols):
    """Summed-area table of the segment entries per bucket (`cell_lists` with ``cols``
    buckets a row): table[r, c] = entries in buckets [0, r) x [0, c)."""
    rows = (len(start) - 1) // cols
    table = np.zeros((rows + 1, cols + 1), np.int64)
    for r in range(rows):
        run = 0
        for c in range(cols):
            run += start[r * cols + c + 1] - start[r * cols + c]
            table[r + 1, c + 1] = table[r, c + 1] + run
    return table


@nb.njit(cache=True, nogil=True)
def classify(tri, which, owner, target, depth, right, up, forward, scale, near, grid, bucket,
             start, segs, table, box, slen, su0, sv0, su1, sv1, p0, p1, normal, offset, shown,
             img_scale, min_size, flag, outside, size, centre):  # fmt: skip
    """For each triangle ``tri[which[k]]`` (3 corners, bounding-sphere frame, a piece of
    face ``owner[k]``): project it into mask cells (u right, v down; ``scale`` cells per
    unit of the image plane at depth 1, one cell of margin, the image spanning
    [1, grid + 1]; `cell_lists` buckets the segments by ``bucket`` x ``bucket`` cells,
    ``table`` is their `bucket_table`, ``box`` each entry's segment's u and v ranges in
    bucket order, ``slen`` each segment's length); ``flag[k]`` = 1 if a corner is within ``near`` of
    the eye plane or behind it, or a contour segment not wholly beyond the face's plane
    (``normal``, ``offset`` by face) crosses its interior (`_crosses`);
    ``outside[k]`` = 1 if it lies wholly outside the image (for one that reaches behind the
    eye: wholly outside the frustum, `_beyond_frustum`); ``size[k]`` its longest
    projected edge in cells (inf if it reaches behind the eye); and, if ``img_scale`` > 0,
    ``centre[k]`` = 1 + the flat index of a pixel centre of the image (``img_scale`` pixels
    per cell) that it holds, else 0 (not asked for a triangle that a segment crosses, or
    whose face the image ``shown``, by face, already shows). A triangle of ``size`` <=
    ``min_size`` is not tested for crossings (flag 0: a piece that small is cut no
    further, crossed or not), nor for pixel centres."""
    cols = (grid + 2 + bucket - 1) // bucket  # buckets of bucket x bucket cells
    rows = (len(start) - 1) // cols
    uu = np.empty(3)
    vv = np.empty(3)
    for k in range(which.shape[0]):
        f = owner[k]
        flag[k] = 0
        outside[k] = 0
        centre[k] = 0
        if _project(tri, which[k], target, depth, right, up, forward, near, scale, grid, uu, vv):
            if _beyond_frustum(
                tri, which[k], target, depth, right, up, forward, near, grid / (2.0 * scale)
            ):
                outside[k] = 1
                size[k] = 0.0
            else:
                flag[k] = 1
                size[k] = np.inf
            continue
        ax, ay, bx, by, cx, cy = uu[0], vv[0], uu[1], vv[1], uu[2], vv[2]
        umin, umax = min(ax, bx, cx), max(ax, bx, cx)
        vmin, vmax = min(ay, by, cy), max(ay, by, cy)
        if umax < 1.0 or vmax < 1.0 or umin > grid + 1.0 or vmin > grid + 1.0:
            outside[k] = 1
            size[k] = 0.0
            continue
        twice = _side(ax, ay, bx, by, cx, cy)
        lab = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
        lbc = np.sqrt((cx - bx) ** 2 + (cy - by) ** 2)
        lca = np.sqrt((ax - cx) ** 2 + (ay - cy) ** 2)
        size[k] = max(lab, lbc, lca)
        if twice == 0.0 or not np.isfinite(twice):
            continue
        s = 1.0 if twice > 0 else -1.0
        c0 = max(0, int(np.floor(umin / bucket)))
        c1 = min(cols - 1, int(np.floor(umax / bucket)))
        r0 = max(0, int(np.floor(vmin / bucket)))
        r1 = min(rows - 1, int(np.floor(vmax / bucket)))
        found = False
        if size[k] > min_size and (
            table[r1 + 1, c1 + 1] - table[r0, c1 + 1] - table[r1 + 1, c0] + table[r0, c0] > 0
        ):
            found = _any_crossing(
                f, ax, ay, bx, by, cx, cy, s, lab, lbc, lca, umin, umax, vmin, vmax,
                r0, r1, c0, c1, cols, start, segs, box, su0, sv0, su1, sv1, slen, p0, p1,
                normal, offset, target, depth, forward,
            )  # fmt: skip
        flag[k] = 1 if found else 0
        if img_scale > 0 and not found and size[k] > min_size and not shown[f]:
            centre[k] = _holds_in_image(ax, ay, bx, by, cx, cy, s, img_scale, grid)


@nb.njit(cache=True, nogil=True, inline="always")
def _beyond_frustum(tri, t, target, depth, right, up, forward, near, half):
    """Whether triangle ``tri[t]`` lies wholly outside one of the five planes that bound the
    image's frustum (its four sides, |x| <= half d and |y| <= half d, and the plane
    d = ``near`` before the eye): the frustum is convex, so it then holds no point of the
    triangle. (For a triangle that reaches behind the eye, which cannot be projected.)"""
    for plane in range(5):
        out = True
        for j in range(3):
            x, y, d = _camera(
                tri[t, j, 0], tri[t, j, 1], tri[t, j, 2], target, depth, right, up, forward
            )
            if plane == 0:
                o = x > half * d
            elif plane == 1:
                o = -x > half * d
            elif plane == 2:
                o = y > half * d
            elif plane == 3:
                o = -y > half * d
            else:
                o = d <= near
            if not o:
                out = False
                break
        if out:
            return True
    return False


@nb.njit(cache=True, nogil=True, inline="always")
def _project(tri, t, target, depth, right, up, forward, near, scale, grid, uu, vv):
    """The corners of triangle ``tri[t]`` in mask cells (`_cells`) into ``uu`` and ``vv``;
    whether one of them is within ``near`` of the eye plane or behind it (its cells are
    then those of depth 1, and meaningless)."""
    behind = False
    for j in range(3):
        x, y, d = _camera(
            tri[t, j, 0], tri[t, j, 1], tri[t, j, 2], target, depth, right, up, forward
        )
        if d <= near:
            behind = True
            d = 1.0
        uu[j], vv[j] = _cells(x, y, d, scale, grid)
    return behind


@nb.njit(cache=True, nogil=True, inline="always")
def _holds_in_image(ax, ay, bx, by, cx, cy, s, img_scale, grid):
    """`_holds` of the triangle with corners in mask cells (the image from cell 1, with
    ``img_scale`` pixels per cell)."""
    return _holds(
        (ax - 1.0) * img_scale,
        (ay - 1.0) * img_scale,
        (bx - 1.0) * img_scale,
        (by - 1.0) * img_scale,
        (cx - 1.0) * img_scale,
        (cy - 1.0) * img_scale,
        s,
        int(round(img_scale * grid)),
    )


@nb.njit(cache=True, nogil=True)
def _any_crossing(
    f, ax, ay, bx, by, cx, cy, s, lab, lbc, lca, umin, umax, vmin, vmax,
    r0, r1, c0, c1, cols, start, segs, box, su0, sv0, su1, sv1, slen, p0, p1,
    normal, offset, target, depth, forward,
):  # fmt: skip
    """Whether a segment of the buckets [r0, r1] x [c0, c1], not wholly beyond
    the plane of face ``f``, crosses the triangle (`classify`; a segment in several of
    the buckets may be tested more than once)."""
    n_t = normal[f, 0] * target[0] + normal[f, 1] * target[1] + normal[f, 2] * target[2]
    n_w = normal[f, 0] * forward[0] + normal[f, 1] * forward[1] + normal[f, 2] * forward[2]
    eye_side = 1.0 if n_t - depth * n_w - offset[f] > 0 else -1.0  # N . e - offset
    # 1e-6 radii: a crossing segment lies in its faces' planes, its ends are float32 hits
    n_len = np.sqrt(normal[f, 0] ** 2 + normal[f, 1] ** 2 + normal[f, 2] ** 2)
    tol = 1e-6 * n_len + 1e-12 * abs(offset[f])
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            cell = r * cols + c
            for j in range(start[cell], start[cell + 1]):
                # the entries' boxes lie in bucket order: read in sequence, most fail here
                if box[j, 1] <= umin or box[j, 0] >= umax:
                    continue
                if box[j, 3] <= vmin or box[j, 2] >= vmax:
                    continue
                g = segs[j]
                if _behind_side(p0[g], p1[g], normal, offset, eye_side, f, tol):
                    continue
                if _crosses(
                    ax, ay, bx, by, cx, cy, s, lab, lbc, lca,
                    su0[g], sv0[g], su1[g], sv1[g], slen[g],
                ):  # fmt: skip
                    return True
    return False


@nb.njit(cache=True, nogil=True, inline="always")
def _behind_side(p, q, normal, offset, eye_side, k, tol):
    """Whether p and q both lie beyond face k's plane, seen from the eye's side."""
    a = normal[k, 0] * p[0] + normal[k, 1] * p[1] + normal[k, 2] * p[2] - offset[k]
    b = normal[k, 0] * q[0] + normal[k, 1] * q[1] + normal[k, 2] * q[2] - offset[k]
    return eye_side * a < -tol and eye_side * b < -tol


@nb.njit(cache=True, nogil=True)
def _holds(ax, ay, bx, by, cx, cy, s, side):
    """1 + the flat index of a pixel centre that the triangle (image pixels, orientation
    s) holds inside, at least `HOLD_MARGIN` pixels from its edges, in an image of
    ``side`` pixels a side; 0 if none."""
    # twice the area of (edge, point) is the point's distance from the edge times its length
    mab = HOLD_MARGIN * np.sqrt((bx - ax) ** 2 + (by - ay) ** 2)
    mbc = HOLD_MARGIN * np.sqrt((cx - bx) ** 2 + (cy - by) ** 2)
    mca = HOLD_MARGIN * np.sqrt((ax - cx) ** 2 + (ay - cy) ** 2)
    c0 = max(0, int(np.ceil(min(ax, bx, cx) - 0.5)))
    c1 = min(side - 1, int(np.floor(max(ax, bx, cx) - 0.5)))
    r0 = max(0, int(np.ceil(min(ay, by, cy) - 0.5)))
    r1 = min(side - 1, int(np.floor(max(ay, by, cy) - 0.5)))
    for r in range(r0, r1 + 1):
        y = r + 0.5
        for c in range(c0, c1 + 1):
            x = c + 0.5
            if (
                s * _side(ax, ay, bx, by, x, y) > mab
                and s * _side(bx, by, cx, cy, x, y) > mbc
                and s * _side(cx, cy, ax, ay, x, y) > mca
            ):
                return 1 + r * side + c
    return 0


@nb.njit(cache=True, nogil=True)
def groups(a, b, n):
    """The connected components of n nodes joined by the edges (a[k], b[k]): each node's
    label, the smallest node of its component (union by smaller root, path halving)."""
    root = np.arange(n)
    for k in range(len(a)):
        x, y = a[k], b[k]
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        while root[y] != y:
            root[y] = root[root[y]]
            y = root[y]
        if x < y:
            root[y] = x
        elif y < x:
            root[x] = y
    for i in range(n):
        root[i] = root[root[i]]
    return root


@nb.njit(cache=True, nogil=True)
def rays_to(tri, which, target, depth, right, up, forward, skip, half, fits, near, org, dirs,
            length, inside):  # fmt: skip
    """Rays from the eye towards the centroid of each triangle ``tri[which[k]]``: float32
    origins ``skip`` radii out from the eye and unit directions, the float64 distance
    from the origin to the centroid, and whether the centroid lies in the image's frustum
    (always, if it ``fits``). The eye is e = target - depth forward: p - e is formed as
    (p - target) + depth forward, with no large terms for a far eye."""
    for k in range(which.shape[0]):
        t = which[k]
        px = (tri[t, 0, 0] + tri[t, 1, 0] + tri[t, 2, 0]) / 3.0
        py = (tri[t, 0, 1] + tri[t, 1, 1] + tri[t, 2, 1]) / 3.0
        pz = (tri[t, 0, 2] + tri[t, 1, 2] + tri[t, 2, 2]) / 3.0
        cx, cy, cz = _camera(px, py, pz, target, depth, right, up, forward)
        dist = np.sqrt(cx * cx + cy * cy + cz * cz)
        ux = (cx * right[0] + cy * up[0] + cz * forward[0]) / dist
        uy = (cx * right[1] + cy * up[1] + cz * forward[1]) / dist
        uz = (cx * right[2] + cy * up[2] + cz * forward[2]) / dist
        run = dist - skip
        org[k, 0] = px - run * ux
        org[k, 1] = py - run * uy
        org[k, 2] = pz - run * uz
        dirs[k, 0] = ux
        dirs[k, 1] = uy
        dirs[k, 2] = uz
        length[k] = run
        lim = half * cz
        inside[k] = fits or (cz > near and abs(cx) <= lim and abs(cy) <= lim)


@nb.njit(cache=True, nogil=True, inline="always")
def signed_solid_angle(tri, k, ex, ey, ez):
    """The signed solid angle of triangle k from (ex, ey, ez) (Van Oosterom & Strackee:
    tan(Omega / 2) = a.(b x c) / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)), positive
    when the eye sees the triangle's corners counter-clockwise."""
    ax, ay, az = tri[k, 0, 0] - ex, tri[k, 0, 1] - ey, tri[k, 0, 2] - ez
    bx, by, bz = tri[k, 1, 0] - ex, tri[k, 1, 1] - ey, tri[k, 1, 2] - ez
    cx, cy, cz = tri[k, 2, 0] - ex, tri[k, 2, 1] - ey, tri[k, 2, 2] - ez
    la = np.sqrt(ax * ax + ay * ay + az * az)
    lb = np.sqrt(bx * bx + by * by + bz * bz)
    lc = np.sqrt(cx * cx + cy * cy + cz * cz)
    # a . (b x c) = N . a with N = (b - a) x (c - a): small differences, no cancellation
    # of the large terms of a far eye
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    num = ax * (uy * vz - uz * vy) + ay * (uz * vx - ux * vz) + az * (ux * vy - uy * vx)
    den = (
        la * lb * lc
        + (ax * bx + ay * by + az * bz) * lc
        + (ax * cx + ay * cy + az * cz) * lb
        + (bx * cx + by * cy + bz * cz) * la
    )
    return 2.0 * np.arctan2(num, den)


@nb.njit(cache=True, nogil=True)
def solid_angles(tri, e, out):
    """``out[k]`` = |Omega| of triangle k from ``e`` (`signed_solid_angle`)."""
    for k in range(tri.shape[0]):
        out[k] = abs(signed_solid_angle(tri, k, e[0], e[1], e[2]))


@nb.njit(cache=True, nogil=True, inline="always")
def _root(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]  # path halving
        x = parent[x]
    return x


@nb.njit(cache=True, nogil=True)
def components(f, g, n):
    """The connected components of the graph on ``n`` nodes with edges ``f[i]``-``g[i]``,
    by union-find: each node's component, numbered 0, 1, ... in the order of their first
    node (scipy's connected_components numbers them otherwise: the same partition)."""
    parent = np.arange(n)
    for i in range(len(f)):
        a, b = _root(parent, f[i]), _root(parent, g[i])
        if a != b:
            parent[max(a, b)] = min(a, b)
    label = np.full(n, -1, np.int64)
    comp = np.empty(n, np.int64)
    k = 0
    for x in range(n):
        r = _root(parent, x)
        if label[r] < 0:
            label[r] = k
            k += 1
        comp[x] = label[r]
    return comp


@nb.njit(cache=True, nogil=True)
def clip_to_frustum(tri, eye, planes, out, owner):
    """Clip each triangle ``tri[k]`` to the convex cone {p : planes[j] . (p - eye) >= 0}
    (the frustum's four sides, through the eye; Sutherland & Hodgman) and write the fan
    of each clipped polygon (at most 7 corners: 5 triangles) into ``out``, with ``k`` in
    ``owner``; a triangle wholly inside is written as it is. Returns how many were
    written (``out`` holds 5 per triangle)."""
    n = 0
    poly = np.empty((8, 3))
    nxt = np.empty((8, 3))
    for k in range(tri.shape[0]):
        m = 3
        for j in range(3):
            poly[j, 0], poly[j, 1], poly[j, 2] = tri[k, j, 0], tri[k, j, 1], tri[k, j, 2]
        for q in range(planes.shape[0]):
            if m == 0:
                break
            px, py, pz = planes[q, 0], planes[q, 1], planes[q, 2]
            c = 0
            for j in range(m):
                i = (j + 1) % m
                sa = (
                    px * (poly[j, 0] - eye[0])
                    + py * (poly[j, 1] - eye[1])
                    + pz * (poly[j, 2] - eye[2])
                )
                sb = (
                    px * (poly[i, 0] - eye[0])
                    + py * (poly[i, 1] - eye[1])
                    + pz * (poly[i, 2] - eye[2])
                )
                if sa >= 0.0:
                    nxt[c, 0], nxt[c, 1], nxt[c, 2] = poly[j, 0], poly[j, 1], poly[j, 2]
                    c += 1
                if (sa >= 0.0) != (sb >= 0.0):
                    t = sa / (sa - sb)
                    for d in range(3):
                        nxt[c, d] = poly[j, d] + t * (poly[i, d] - poly[j, d])
                    c += 1
            m = c
            for j in range(m):
                poly[j, 0], poly[j, 1], poly[j, 2] = nxt[j, 0], nxt[j, 1], nxt[j, 2]
        for j in range(1, m - 1):
            for d in range(3):
                out[n, 0, d] = poly[0, d]
                out[n, 1, d] = poly[j, d]
                out[n, 2, d] = poly[j + 1, d]
            owner[n] = k
            n += 1
    return n
