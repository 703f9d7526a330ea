"""The converged exact pass (`resolution="auto"`, issue 15) against known answers.

References, each independent of vpq_jax:
* closed forms: a face's unoccluded solid angle by Van Oosterom-Strackee
  (`conftest.triangle_solid_angle`); on a convex closed mesh every face turned to the eye
  is wholly visible and every other one hidden, so the visible solid angles, and from them
  KL, entropy and entropy with background (numpy, below), are known exactly;
* partly occluded faces: a face's visible solid angle is its own minus that of the part
  of it covered by the central projection (from the eye) of the faces in front, clipped
  to it (Sutherland-Hodgman: both are convex) and summed as a fan of triangles;
* interpenetrating solids, whose crossing curves have no closed form: a 2048^2 item
  buffer, whose own per-face error comes from the pixels along each face's outline.
"""

import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle

import vpq_jax as vq

MEASURES = ("kl", "entropy", "entropy_background")
DIRECTION = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])


# --- independent references -------------------------------------------------------------


def _measures(a: np.ndarray, areas: np.ndarray) -> dict[str, float]:
    """KL to the area distribution, entropy, and entropy with the background
    a_0 = 4 pi - sum a (Sbert et al. 2005, Eqs. 3 and 5), in numpy float64."""
    p, q = a / a.sum(), areas / areas.sum()
    nz = p > 0
    full = np.r_[4 * np.pi - a.sum(), a] / (4 * np.pi)
    fz = full > 0
    return {
        "kl": float(np.sum(p[nz] * np.log(p[nz] / q[nz]))),
        "entropy": float(-np.sum(p[nz] * np.log(p[nz]))),
        "entropy_background": float(-np.sum(full[fz] * np.log(full[fz]))),
    }


def _front_solid_angles(mesh: vq.Mesh, eye: np.ndarray) -> np.ndarray:
    """Convex closed mesh: the analytic solid angle of each face turned to the eye (wholly
    visible), 0 for the others (hidden behind the front)."""
    front = np.einsum("ij,ij->i", mesh.face_normals, eye - mesh.centroids) > 0
    return np.where(front, triangle_solid_angle(eye, mesh.triangles), 0.0)


def _fibonacci(n: int) -> np.ndarray:
    """n unit directions on a Fibonacci spiral."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    s = np.sqrt(1 - z * z)
    return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=1)


def _clip(poly: list[np.ndarray], tri: np.ndarray) -> list[np.ndarray]:
    """Sutherland-Hodgman: the convex polygon ``poly`` (3-D points in the plane of
    ``tri``) clipped to the triangle ``tri``, against the plane through each of its edges
    perpendicular to it."""
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    for i in range(3):
        a, b, c = tri[i], tri[(i + 1) % 3], tri[(i + 2) % 3]
        inward = np.cross(n, b - a)
        inward = inward if inward @ (c - a) > 0 else -inward
        out: list[np.ndarray] = []
        for j in range(len(poly)):
            p, q = poly[j], poly[(j + 1) % len(poly)]
            dp, dq = inward @ (p - a), inward @ (q - a)
            if dp >= 0:
                out.append(p)
            if dp * dq < 0:
                out.append(p + dp / (dp - dq) * (q - p))
        poly = out
        if not poly:
            break
    return poly


def _polygon_solid_angle(eye: np.ndarray, poly: list[np.ndarray]) -> float:
    """A planar convex polygon's solid angle: its fan of triangles from the first corner."""
    if len(poly) < 3:
        return 0.0
    fan = np.array([[poly[0], poly[k], poly[k + 1]] for k in range(1, len(poly) - 1)])
    return float(triangle_solid_angle(eye, fan).sum())


def _project(eye: np.ndarray, points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Central projection from ``eye`` of ``points`` onto the plane of ``tri``; the points
    must lie between the eye and that plane (the parameter along each ray >= 1)."""
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    t = ((tri[0] - eye) @ n) / ((points - eye) @ n)
    assert np.all(t >= 1 - 1e-12), "occluder not between the eye and the face"
    return eye + t[:, None] * (points - eye)


def _visible_behind(eye: np.ndarray, tri: np.ndarray, occluders: np.ndarray) -> float:
    """Visible solid angle of triangle ``tri`` behind the triangles ``occluders`` (whose
    interiors are disjoint, each wholly between the eye and ``tri``'s plane): its own
    solid angle minus that of the part their projections cover."""
    covered = sum(
        _polygon_solid_angle(eye, _clip(list(_project(eye, o, tri)), tri)) for o in occluders
    )
    return float(triangle_solid_angle(eye, tri[None])[0]) - covered


# --- 1. closed forms on spheres ----------------------------------------------------------


def _twisted_sphere(m: int, rings: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed convex triangulation of the unit sphere with 2 m (rings - 1) faces: two
    poles and rings - 1 circles of latitude of m points each, every other one turned by half
    a step, so that no two faces are coplanar (a uv-sphere's quads are). Each band between
    neighbouring circles is the antiprism of their points, hence a piece of the hull."""
    k = np.arange(1, rings)[:, None]
    theta = k * np.pi / rings
    phi = (np.arange(m)[None, :] + 0.5 * (k % 2)) * 2 * np.pi / m
    ring = np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta) + 0 * phi], -1
    )
    v = np.vstack([[0.0, 0.0, 1.0], ring.reshape(-1, 3), [0.0, 0.0, -1.0]])
    south = len(v) - 1
    j = np.arange(m)

    def at(r, i):  # vertex index of point i of circle r (1-based)
        return 1 + (r - 1) * m + i % m

    faces = [np.stack([0 * j, at(1, j), at(1, j + 1)], 1)]
    for r in range(1, rings - 1):
        if r % 2:  # circle r turned: point j + 1 of circle r + 1 lies between its j, j + 1
            faces += [
                np.stack([at(r, j), at(r + 1, j + 1), at(r, j + 1)], 1),
                np.stack([at(r, j), at(r + 1, j), at(r + 1, j + 1)], 1),
            ]
        else:  # circle r + 1 turned: its point j lies between r's j, j + 1
            faces += [
                np.stack([at(r, j), at(r + 1, j), at(r, j + 1)], 1),
                np.stack([at(r, j + 1), at(r + 1, j), at(r + 1, j + 1)], 1),
            ]
    faces.append(np.stack([0 * j + south, at(rings - 1, j + 1), at(rings - 1, j)], 1))
    return v, np.concatenate(faces)


def test_twisted_sphere_is_convex_and_closed():
    # the reference below rests on it (a small instance of the same construction)
    tm = trimesh.Trimesh(*_twisted_sphere(40, 21), process=False)
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    assert tm.is_convex and len(tm.faces) == 2 * 40 * 20


# (mesh, whether a 512^2 item buffer's KL is within 0.5 % of the closed form). Measured
# 512^2 KL errors at an eye 3 radii out: +0.013 % (1280 faces), +0.19 % (20480), +1.2 %
# (81920), +7.3 % (327680), +36 % (998000); twisted spheres put the 0.5 % crossing at
# ~3.5e4 faces (KL is convex in p: sub-pixel faces get 0 or 1 pixel, a bias).
SPHERES = {
    "ico3-1280": (lambda: trimesh.creation.icosphere(3), True),
    "ico5-20480": (lambda: trimesh.creation.icosphere(5), True),
    "ico6-81920": (lambda: trimesh.creation.icosphere(6), False),
    "ico7-327680": (lambda: trimesh.creation.icosphere(7), False),
    "twisted-998000": (lambda: _twisted_sphere(1000, 500), False),
}


@pytest.mark.parametrize("name", list(SPHERES))
def test_sphere_closed_form(name):
    """Default exact values within 0.5 % of the closed form (and within their own error
    estimate of it) at every tessellation from 1e3 to 1e6 faces; a 512^2 item buffer's KL
    is not above ~3.5e4 faces, nor its entropy above ~1.5e5."""
    build, coarse_ok = SPHERES[name]
    mesh = vq.load_mesh(build())
    eye = mesh.center + 3 * mesh.radius * DIRECTION
    a = _front_solid_angles(mesh, eye)
    ref = _measures(a, mesh.face_areas)
    view = vq.exact_view(mesh, eye)
    assert view.converged
    got = vq.view_measures(mesh, view)
    for k in MEASURES:
        dev = abs(got[k] - ref[k])
        assert dev <= 5e-3 * abs(ref[k]), (k, got[k], ref[k])
        assert dev <= got[f"{k}_error"], (k, dev, got[f"{k}_error"])
    # per face too: wholly visible faces get their analytic solid angle, hidden ones 0
    assert np.abs(view.solid_angles - a).sum() <= 1e-6 * a.sum()
    coarse = vq.view_measures(mesh, vq.exact_view(mesh, eye, resolution=512), errors=False)
    kl_dev = abs(coarse["kl"] - ref["kl"]) / ref["kl"]
    assert (kl_dev <= 5e-3) == coarse_ok, kl_dev
    if mesh.num_faces > 1.5e5:
        assert abs(coarse["entropy"] - ref["entropy"]) > 5e-3 * ref["entropy"]


# --- 2. partly occluded faces ------------------------------------------------------------


def _square(center, half: float, angle: float, z: float) -> np.ndarray:
    """Two triangles of a square in the plane z, turned by ``angle`` about its centre."""
    c, s = np.cos(angle), np.sin(angle)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half @ [[c, s], [-s, c]]
    p = np.column_stack([corners + center, np.full(4, z)])
    return np.array([[p[0], p[1], p[2]], [p[0], p[2], p[3]]])


def _squares(angle_deg: float) -> np.ndarray:
    """Faces 0, 1: a square of side 2 at z = 0; faces 2, 3: one of side 0.7 at z = 0.5, off
    centre and turned by ``angle_deg``, whose shadow falls across the large one's diagonal."""
    back = _square([0.0, 0.0], 1.0, 0.0, 0.0)
    front = _square([0.15, -0.1], 0.35, np.radians(angle_deg), 0.5)
    return np.concatenate([back, front])


def _mesh_of(tri: np.ndarray) -> vq.Mesh:
    return vq.load_mesh((tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)))


def _squares_reference(eye: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Visible solid angles of `_squares` faces: those of the square nearer the eye wholly
    visible, those of the other one less what the nearer one's projection covers (from an
    eye between the planes neither hides the other)."""
    own = triangle_solid_angle(eye, tri)
    if 0.0 <= eye[2] <= 0.5:
        return own
    near, far = ([2, 3], [0, 1]) if eye[2] > 0.5 else ([0, 1], [2, 3])
    own[far] = [_visible_behind(eye, tri[i], tri[near]) for i in far]
    return own


SQUARE_EYES = {  # directions from the bounding sphere's centre, 3 radii out
    "on axis": np.array([0.0, 0.0, 1.0]),
    "off axis": DIRECTION,
    "from below": np.array([0.75, -0.55, -0.38]) / np.linalg.norm([0.75, -0.55, -0.38]),
}


@pytest.mark.parametrize("eye_name", list(SQUARE_EYES))
def test_partly_occluded_faces(eye_name):
    """A small square in front of a large one (reference: `_squares_reference`, closed
    form): the default per-face values within 1e-4 of the view's total (measured <= 2e-5),
    its KL and entropies within their error estimates and 0.5 %; a 128^2 item buffer errs
    more, and its estimate (distance to the converged values + their estimate) covers it."""
    tri = _squares(30.0)
    mesh = _mesh_of(tri)
    eye = mesh.center + 3 * mesh.radius * SQUARE_EYES[eye_name]
    ref = _squares_reference(eye, tri)
    frac = ref / triangle_solid_angle(eye, tri)
    assert np.any((frac > 0.05) & (frac < 0.95)), frac  # some face is partly hidden
    want = _measures(ref, mesh.face_areas)
    view = vq.exact_view(mesh, eye)
    assert np.abs(view.solid_angles - ref).max() <= 1e-4 * ref.sum()
    got = vq.view_measures(mesh, view)
    coarse = vq.view_measures(mesh, vq.exact_view(mesh, eye, resolution=128))
    for k in MEASURES:
        dev, dev128 = abs(got[k] - want[k]), abs(coarse[k] - want[k])
        assert dev <= got[f"{k}_error"] and dev <= 5e-3 * abs(want[k]), (k, dev)
        assert dev128 > dev and dev128 <= coarse[f"{k}_error"], (k, dev128, dev)


# --- 3. honest error bars on known answers -----------------------------------------------


def _honesty(mesh: vq.Mesh, reference, directions: np.ndarray):
    """Per measure, over eyes 3 radii out: the fraction of views whose error estimate
    covers the deviation from ``reference(eye)`` (visible solid angles), and the median of
    estimate / max(deviation, 1e-4 |value|) (issue 15: >= 95 %, <= 4)."""
    ratio = {k: [] for k in MEASURES}
    covered = {k: [] for k in MEASURES}
    for d in directions:
        eye = mesh.center + 3 * mesh.radius * d
        want = _measures(reference(eye), mesh.face_areas)
        got = vq.view_measures(mesh, vq.exact_view(mesh, eye))
        for k in MEASURES:
            dev, est = abs(got[k] - want[k]), got[f"{k}_error"]
            covered[k].append(dev <= est)
            ratio[k].append(est / max(dev, 1e-4 * abs(want[k])))
    return {k: np.mean(v) for k, v in covered.items()}, {k: np.median(v) for k, v in ratio.items()}


def test_error_bars_on_a_sphere():
    """Closed form (`_front_solid_angles`) at 8 eyes: every estimate covers the deviation,
    and is no more than 4 x max(deviation, 1e-4 |value|) in the median."""
    mesh = vq.load_mesh(trimesh.creation.icosphere(5))
    cover, ratio = _honesty(mesh, lambda e: _front_solid_angles(mesh, e), _fibonacci(8))
    assert all(c == 1.0 for c in cover.values()), cover
    assert all(r <= 4.0 for r in ratio.values()), ratio


def test_error_bars_with_partly_occluded_faces():
    """`_squares_reference` (closed form) at 16 eyes (7 with a face partly hidden): as on
    the sphere. Measured where a face is partly hidden: estimate / deviation 2.5..30, the
    deviations all below 1e-4 relative."""
    tri = _squares(30.0)
    mesh = _mesh_of(tri)
    cover, ratio = _honesty(mesh, lambda e: _squares_reference(e, tri), _fibonacci(16))
    assert all(c == 1.0 for c in cover.values()), cover
    assert all(r <= 4.0 for r in ratio.values()), ratio


@pytest.mark.xfail(
    strict=True,
    reason="package bug: where an occluder's edge runs parallel to the subdivision lattice of "
    "the face behind it, the finest pieces' centroid errors add up instead of cancelling and "
    "the last level's change (the estimate's basis) misses them (KL 1.8e-5 vs estimate 4e-6)",
)
def test_error_bars_with_an_aligned_occluder():
    """As above with the small square not turned: its edges parallel to the large one's."""
    tri = _squares(0.0)
    mesh = _mesh_of(tri)
    cover, _ = _honesty(mesh, lambda e: _squares_reference(e, tri), _fibonacci(16))
    assert all(c >= 0.95 for c in cover.values()), cover


# --- 4. coinciding faces -----------------------------------------------------------------

TRIANGLE = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.2, 0.9, 0.0]])
FLOOR = _square([0.0, 0.0], 1.0, 0.0, 0.0)
_W = np.array([[0.0, -0.5, 0.0], [0.0, 0.5, 0.0], [0.0, 0.5, 0.6], [0.0, -0.5, 0.6]])
WALL = np.array([[_W[0], _W[1], _W[2]], [_W[0], _W[2], _W[3]]])  # at x = 0, on the floor


@pytest.mark.parametrize("d", [DIRECTION, -DIRECTION], ids=["front", "back"])
def test_duplicated_face_is_counted_once(d):
    """A triangle and an identical copy of it: the two share the triangle's solid angle
    (Van Oosterom-Strackee) between them, whichever one each ray meets, to 1e-3
    (measured <= 8e-5: the item buffer decides coinciding faces)."""
    mesh = _mesh_of(np.stack([TRIANGLE, TRIANGLE]))
    eye = mesh.center + 3 * mesh.radius * d
    omega = triangle_solid_angle(eye, TRIANGLE[None])[0]
    view = vq.exact_view(mesh, eye)
    assert abs(view.solid_angles.sum() - omega) <= 1e-3 * omega


@pytest.mark.parametrize("d", [DIRECTION, -DIRECTION], ids=["front", "back"])
def test_a_face_modelled_for_both_sides_is_seen_as_its_copy_turned_to_the_eye(d):
    """A triangle and a copy wound the other way (two-sided modelling): the copy turned
    towards the eye takes the triangle's solid angle (Van Oosterom-Strackee) and every
    pixel, in the item buffer and in the converged values, from either side; rays meet
    the two as rounding decides, the rule does not."""
    mesh = _mesh_of(np.stack([TRIANGLE, TRIANGLE[::-1]]))
    eye = mesh.center + 3 * mesh.radius * np.asarray(d)
    facing = int(np.dot(mesh.face_normals[1], eye - mesh.centroids[1]) > 0)
    omega = triangle_solid_angle(eye, TRIANGLE[None])[0]
    view = vq.exact_view(mesh, eye)
    assert abs(view.solid_angles[facing] - omega) <= 1e-6 * omega
    assert view.solid_angles[1 - facing] == 0.0 and view.pixel_counts[1 - facing] == 0
    image = vq.exact_view(mesh, eye, resolution=256)
    assert image.pixel_counts[1 - facing] == 0 and image.pixel_counts[facing] > 1000
    assert set(np.unique(image.item_buffer)) == {-1, facing}


def test_a_box_modelled_for_both_sides():
    """A box whose every face is modelled twice, outward and inward (a soup): seen from
    outside, the outward copies are the box, so the visible solid angles are the single
    box's (closed form: its faces turned to the eye) on them and 0 on the inward ones;
    entropy is the single box's and KL exceeds it by ln 2 exactly (each area fraction
    halves)."""
    box = trimesh.creation.box(extents=[1.0, 0.7, 0.5])
    tri = box.triangles
    double = _mesh_of(np.concatenate([tri, tri[:, ::-1]]))
    single = _mesh_of(tri)
    n = len(tri)
    for d in _fibonacci(5):
        eye = single.center + 3 * single.radius * d
        want = _front_solid_angles(single, eye)
        view = vq.exact_view(double, eye)
        assert np.abs(view.solid_angles[:n] - want).max() <= 1e-6 * want.sum()
        assert np.all(view.solid_angles[n:] == 0.0)
        got = vq.view_measures(double, view)
        ref = _measures(want, single.face_areas)
        assert abs(got["kl"] - (ref["kl"] + np.log(2.0))) <= 1e-5
        assert abs(got["entropy"] - ref["entropy"]) <= 1e-5


@pytest.mark.parametrize("d", [[0.6, 0.2, 0.77], [-0.5, -0.3, 0.8]], ids=["front", "back"])
def test_wall_from_both_sides(d):
    """A wall modelled from both sides (its two triangles and the same two wound the other
    way), standing on a floor square: the visible surface is the wall (Van
    Oosterom-Strackee) and the floor less what the wall's projection covers
    (`_visible_behind`). The total within 1e-3 (measured <= 3.4e-4); the wall's four faces
    share the wall's solid angle once (within 3e-3: they take the 512^2 image's values)."""
    tri = np.concatenate([FLOOR, WALL, WALL[:, ::-1]])
    mesh = _mesh_of(tri)
    d = np.asarray(d) / np.linalg.norm(d)
    eye = mesh.center + 3 * mesh.radius * d
    wall = triangle_solid_angle(eye, WALL).sum()
    floor = sum(_visible_behind(eye, t, WALL) for t in FLOOR)
    view = vq.exact_view(mesh, eye)
    assert abs(view.solid_angles.sum() - (wall + floor)) <= 1e-3 * (wall + floor)
    assert abs(view.solid_angles[2:].sum() - wall) <= 3e-3 * wall


# --- 5. interpenetrating solids ----------------------------------------------------------


@pytest.fixture(scope="module")
def boxes():
    """A unit cube and a turned 0.7 x 0.5 x 1.5 box through it, concatenated (no union):
    their faces cross along curves that are no edge of either."""
    a = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    b = trimesh.creation.box(extents=[0.7, 0.5, 1.5])
    b.apply_transform(trimesh.transformations.rotation_matrix(np.radians(25), [1, 2, 3]))
    b.apply_translation([0.45, 0.3, 0.2])
    return vq.load_mesh(trimesh.util.concatenate([a, b]))


def _outline_pixels(ids: np.ndarray, faces: int) -> np.ndarray:
    """Per face, its pixels with a 4-neighbour that shows something else (its outline)."""
    pad = np.pad(ids, 1, constant_values=-2)
    inner = pad[1:-1, 1:-1]
    edge = np.zeros(ids.shape, bool)
    for shifted in (pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]):
        edge |= shifted != inner
    return np.bincount(inner[edge & (inner >= 0)], minlength=faces)


@pytest.mark.parametrize("k", [0, 1, 2, 3], ids=lambda k: f"eye{k}")
def test_interpenetrating_boxes(boxes, k):
    """Reference: a 2048^2 item buffer (no closed form for the crossing curves). Its error
    for a face is that of the pixel centres along the face's outline, each misassigning a
    fraction of a pixel, roughly uniform in [-1/2, 1/2] and independent along a generic
    outline: ~0.3 sqrt(P) pixels for P outline pixels (measured against 4096^2: <= 2e-5 of
    the total). Per face the default must agree within 2 sqrt(P) of the largest pixel's
    solid angle, and in total within 1e-3; faces missing a crossing curve would be decided
    whole, an error of >= 10 % of a face's solid angle for the partly visible faces."""
    mesh = boxes
    eye = mesh.center + 3 * mesh.radius * _fibonacci(4)[k]
    ref = vq.exact_view(mesh, eye, resolution=2048)
    view = vq.exact_view(mesh, eye)
    total = ref.solid_angles.sum()
    assert abs(view.solid_angles.sum() - total) <= 1e-3 * total
    f = ref.fov / 2  # the largest pixel: the image's centre, focal length 1
    pixel = (2 * np.tan(np.radians(f)) / ref.resolution) ** 2
    tol = 2.0 * np.sqrt(_outline_pixels(ref.item_buffer, mesh.num_faces)) * pixel
    omega = triangle_solid_angle(eye, mesh.triangles)
    frac = ref.solid_angles / omega
    partial = (frac > 0.1) & (frac < 0.9)
    assert np.any(partial & (0.1 * omega > tol))  # the tolerance can tell
    bad = np.abs(view.solid_angles - ref.solid_angles) > tol
    assert not bad.any(), (np.flatnonzero(bad), (view.solid_angles - ref.solid_angles)[bad])


def test_crossings_do_not_depend_on_chunks_or_threads(boxes, monkeypatch):
    """The crossing curves of interpenetrating boxes, found 5 faces at a time on two
    threads, are those found in one chunk on one thread (same segments, same order:
    `_join` sorts them), and there are some."""
    from vpq_jax._exact import _converged
    from vpq_jax._exact._view import renderer

    r = renderer(boxes)
    geo = r.geometry()
    whole = _converged.find_crossings(geo, r.scene, 1)
    monkeypatch.setattr(_converged, "_CROSS_CHUNK", 5)
    chunked = _converged.find_crossings(geo, r.scene, 2)
    assert len(whole) >= 4
    np.testing.assert_array_equal(chunked, whole)


@pytest.mark.parametrize("far", [False, True], ids=["unit", "beyond_one"])
def test_plane_groups_are_those_of_the_rounded_rows(far):
    """Reference: numpy, ``np.unique(np.round(key, 6), axis=0, return_inverse=True)``, on
    rows that round together, rows that do not, the extremes +-1 and signed zeros; with
    ``far`` a row beyond 1 takes the general way."""
    from vpq_jax._exact._converged import _plane_groups

    rng = np.random.default_rng(5)
    key = rng.integers(-3, 4, (3000, 4)) / 3 + rng.normal(0, 1e-9, (3000, 4))
    key[:10] = [[1.0, -0.0, 0.0, -1.0]] * 5 + [[1.0, 0.0, -0.0, -1.0]] * 5
    if far:
        key[10, 3] = 7.5
    _, ref = np.unique(np.round(key, 6), axis=0, return_inverse=True)
    np.testing.assert_array_equal(_plane_groups(key), ref.reshape(-1))
    assert len(np.unique(ref)) < len(key) - 100  # rows do round together


def test_face_components_are_scipys_partition():
    """`_converged_numba.components` (union-find) against scipy's connected_components on
    random graphs: the same partition (labels map one to one), numbered by first node."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    from vpq_jax._exact._converged_numba import components

    rng = np.random.default_rng(5)
    for n, m in ((1, 0), (10, 0), (200, 150), (500, 2000), (1000, 400)):
        f, g = rng.integers(0, n, m), rng.integers(0, n, m)
        got = components(f, g, n)
        k, want = connected_components(coo_matrix((np.ones(m), (f, g)), shape=(n, n)))
        assert got.max() + 1 == k
        pairs = set(zip(got.tolist(), want.tolist(), strict=True))
        assert len(pairs) == k  # one scipy label per label, and back
        first = [int(np.flatnonzero(got == c)[0]) for c in range(k)]
        assert first == sorted(first)
