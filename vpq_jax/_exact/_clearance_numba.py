"""Numba kernels of `_clearance`: the distance from points to the nearest triangle, and the
winding number of closed surfaces about points."""

from __future__ import annotations

import numba as nb
import numpy as np

from ._converged_numba import signed_solid_angle


@nb.njit(cache=True, nogil=True, inline="always")
def _closest_sq(px, py, pz, tri, k):
    """Squared distance from p to triangle k (Ericson, Real-Time Collision Detection,
    5.1.5: the Voronoi region of p among the triangle's vertices, edges and face)."""
    ax, ay, az = tri[k, 0, 0], tri[k, 0, 1], tri[k, 0, 2]
    abx, aby, abz = tri[k, 1, 0] - ax, tri[k, 1, 1] - ay, tri[k, 1, 2] - az
    acx, acy, acz = tri[k, 2, 0] - ax, tri[k, 2, 1] - ay, tri[k, 2, 2] - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz  # vertex a
    bpx, bpy, bpz = apx - abx, apy - aby, apz - abz
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz  # vertex b
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)  # edge ab
        qx, qy, qz = apx - v * abx, apy - v * aby, apz - v * abz
        return qx * qx + qy * qy + qz * qz
    cpx, cpy, cpz = apx - acx, apy - acy, apz - acz
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz  # vertex c
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)  # edge ac
        qx, qy, qz = apx - w * acx, apy - w * acy, apz - w * acz
        return qx * qx + qy * qy + qz * qz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))  # edge bc
        bcx, bcy, bcz = acx - abx, acy - aby, acz - abz
        qx, qy, qz = bpx - w * bcx, bpy - w * bcy, bpz - w * bcz
        return qx * qx + qy * qy + qz * qz
    den = 1.0 / (va + vb + vc)  # inside the face
    v, w = vb * den, vc * den
    qx = apx - v * abx - w * acx
    qy = apy - v * aby - w * acy
    qz = apz - v * abz - w * acz
    return qx * qx + qy * qy + qz * qz


@nb.njit(cache=True, nogil=True, parallel=True)
def nearest(tri, centre, reach, points, dist, face):
    """``dist[j]``, ``face[j]``: the distance from ``points[j]`` to the nearest of the
    triangles ``tri`` (F, 3, 3) and that triangle (-1 if there is none). ``centre`` (F, 3)
    and ``reach`` (F,) bound each triangle by a sphere, so a triangle whose sphere is
    farther than the best distance so far is skipped."""
    for j in nb.prange(points.shape[0]):
        px, py, pz = points[j, 0], points[j, 1], points[j, 2]
        best, arg = np.inf, -1
        for k in range(tri.shape[0]):
            dx, dy, dz = centre[k, 0] - px, centre[k, 1] - py, centre[k, 2] - pz
            lim = np.sqrt(best) + reach[k]
            if dx * dx + dy * dy + dz * dz >= lim * lim:
                continue
            d = _closest_sq(px, py, pz, tri, k)
            if d < best:
                best, arg = d, k
        dist[j] = np.sqrt(best)
        face[j] = arg


@nb.njit(cache=True, nogil=True, parallel=True)
def winding(tri, sign, points, out):
    """``out[j]`` = sum over the triangles with ``sign[k] != 0`` of sign[k] times their
    signed solid angle from ``points[j]`` (`_converged_numba.signed_solid_angle`), over
    4 pi: the generalised winding number, 1 inside a closed surface whose normals point
    out, 0 outside."""
    for j in nb.prange(points.shape[0]):
        total = 0.0
        for k in range(tri.shape[0]):
            if sign[k] != 0:
                omega = signed_solid_angle(tri, k, points[j, 0], points[j, 1], points[j, 2])
                total += sign[k] * omega
        out[j] = total / (4.0 * np.pi)


@nb.njit(cache=True, nogil=True, parallel=True)
def winding_parts(tri, sign, faces, start, lo, hi, pad, points, out):
    """`winding` over closed surfaces only where it can be nonzero: surface j (the faces
    ``faces[start[j]:start[j + 1]]``) counts for a point inside its bounding box
    [lo[j], hi[j]] padded by ``pad``; outside it its winding number is 0."""
    for j in nb.prange(points.shape[0]):
        px, py, pz = points[j, 0], points[j, 1], points[j, 2]
        total = 0.0
        for c in range(start.shape[0] - 1):
            if (
                px < lo[c, 0] - pad
                or px > hi[c, 0] + pad
                or py < lo[c, 1] - pad
                or py > hi[c, 1] + pad
                or pz < lo[c, 2] - pad
                or pz > hi[c, 2] + pad
            ):
                continue
            for i in range(start[c], start[c + 1]):
                k = faces[i]
                total += sign[k] * signed_solid_angle(tri, k, px, py, pz)
        out[j] = total / (4.0 * np.pi)
