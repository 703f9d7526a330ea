"""The exact item-buffer pass against closed forms from geometry."""

import numpy as np
import pytest
import trimesh
from conftest import triangle_solid_angle
from scipy.stats import spearmanr

import vpq_jax as vq


@pytest.fixture(scope="module")
def cube():
    return vq.load_mesh(trimesh.creation.box())


def test_far_cube_along_diagonal(cube):
    # Far along (1,1,1) three faces (6 equal triangles) project to equal areas and the
    # other 6 triangles are hidden: p_i = 1/6 -> H = ln 6; q_i = 1/12 -> KL = ln 2.
    eye = cube.center + 1000.0 * np.ones(3) / np.sqrt(3)
    view = vq.exact_view(cube, eye, resolution=1024)
    m = vq.view_measures(cube, view)
    assert abs(m["entropy"] - np.log(6)) < 1e-4
    assert abs(m["kl"] - np.log(2)) < 1e-4
    assert m["visible_faces"] == 6


def test_cube_on_an_axis(cube):
    # From an axis only the facing square (2 mirror-image triangles) is visible:
    # H = ln 2, KL = ln(1/2 / (1/12)) = ln 6.
    for eye in ([0.0, 0.0, 5.0], [-3.0, 0.0, 0.0]):
        view = vq.exact_view(cube, np.array(eye), resolution=512)
        m = vq.view_measures(cube, view)
        assert abs(m["entropy"] - np.log(2)) < 1e-4
        assert abs(m["kl"] - np.log(6)) < 1e-4
        assert m["visible_faces"] == 2


def test_background_and_pixel_bookkeeping(cube):
    eye = cube.center + 3 * cube.radius * np.array([0.48, 0.6, 0.64])
    view = vq.exact_view(cube, eye, resolution=128)
    # a_0 = 4 pi - sum a_i (the paper's background term)
    assert np.isclose(view.background, 4 * np.pi - view.solid_angles.sum())
    # every non-background pixel counts for exactly one face
    assert view.pixel_counts.sum() == (view.item_buffer >= 0).sum()
    assert view.item_buffer.shape == (128, 128)
    # fov=None fits the bounding sphere: 2 asin(r/d) with d = 3 r
    assert np.isclose(view.fov, np.degrees(2 * np.arcsin(1 / 3)))


def _front_solid_angles(mesh, eye):
    ref = triangle_solid_angle(eye, mesh.triangles)
    front = np.einsum("ij,ij->i", mesh.face_normals, eye - mesh.centroids) > 0
    return np.where(front, ref, 0.0)


@pytest.mark.parametrize("subdivisions", [1])
def test_converges_to_analytic_triangle_solid_angles(subdivisions):
    # On a convex mesh every front face is wholly visible, so its visible solid angle is the
    # analytic triangle solid angle (Van Oosterom-Strackee). Pixel-centre quadrature errs
    # only along edges: O(1/R) at worst; the fitted rate must be at least that.
    mesh = vq.load_mesh(trimesh.creation.icosphere(subdivisions))
    d = np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])
    eye = mesh.center + 3 * mesh.radius * d
    ref = _front_solid_angles(mesh, eye)
    res = np.array([64, 128, 256, 512, 1024])
    err = []
    for r in res:
        sa = vq.exact_view(mesh, eye, resolution=int(r)).solid_angles
        err.append(np.abs(sa - ref).sum() / ref.sum())
    slope = np.polyfit(np.log(res), np.log(err), 1)[0]
    assert slope < -1.0, (slope, err)
    assert err[-1] < 5e-4, err


def test_no_back_face_culling(cube):
    # the same cube with every face's winding reversed (normals inward) must give the same
    # item buffer: visibility is the nearest hit, whatever the orientation
    flipped = vq.load_mesh((cube.vertices, cube.faces[:, ::-1]))
    eye = cube.center + 3 * cube.radius * np.array([0.48, 0.6, 0.64])
    a = vq.exact_view(cube, eye, resolution=96).item_buffer
    b = vq.exact_view(flipped, eye, resolution=96).item_buffer
    assert (a == b).mean() > 0.999


def test_nearest_hit_wins():
    # a small square in front of a big one, seen head-on: the small one's pixels show it,
    # the big one shows around it; solid angles follow the closed form of a square.
    def square(half, z, base):
        v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
        return v, np.array([[0, 1, 2], [0, 2, 3]]) + base

    v1, f1 = square(0.25, 0.5, 0)
    v2, f2 = square(1.0, 0.0, 4)
    mesh = vq.load_mesh((np.vstack([v1, v2]), np.vstack([f1, f2])))
    eye = np.array([0.0, 0.0, 10.0])
    # image rows tilted against the squares' edges: grid-aligned edges would alias
    up = np.array([np.sin(0.3), np.cos(0.3), 0.0])
    view = vq.exact_view(mesh, eye, resolution=512, up=up)
    # closed form: solid angle of a centred square of half-side h at distance D is
    # 4 asin(h^2 / (h^2 + D^2))
    small = 4 * np.arcsin(0.25**2 / (0.25**2 + 9.5**2))
    big = 4 * np.arcsin(1.0 / (1.0 + 10.0**2))
    occluded = 4 * np.arcsin(0.25**2 / (0.25**2 + 9.5**2))  # the small square's shadow
    assert np.isclose(view.solid_angles[:2].sum(), small, rtol=2e-3)
    assert np.isclose(view.solid_angles[2:].sum(), big - occluded, rtol=2e-3)


def test_batch_equals_single_views(cube):
    eyes = vq.viewpoints(cube, vq.sphere_points(5))
    batch = list(vq.exact_views(cube, eyes, resolution=64))
    for eye, b in zip(eyes, batch, strict=True):
        s = vq.exact_view(cube, eye, resolution=64)
        assert np.array_equal(s.item_buffer, b.item_buffer)
    sweep = vq.exact_sweep(cube, eyes, resolution=64)
    assert np.allclose(sweep["kl"], [vq.view_measures(cube, b)["kl"] for b in batch])


def split_cube(splits: tuple[int, ...]) -> trimesh.Trimesh:
    """Unit cube whose k-th face is an n x n grid of squares, 2 triangles each."""
    verts, faces = [], []
    for k, n in enumerate(splits):
        axis, sign = divmod(k, 2)
        s = 1.0 if sign == 0 else -1.0
        u, w = [i for i in range(3) if i != axis]
        g = np.linspace(-0.5, 0.5, n + 1)
        for i in range(n):
            for j in range(n):
                quad = []
                for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                    p = np.zeros(3)
                    p[axis], p[u], p[w] = 0.5 * s, g[a], g[b]
                    quad.append(p)
                base = len(verts)
                verts.extend(quad)
                tri = [[0, 1, 2], [0, 2, 3]]
                # outward normal: (p1-p0) x (p2-p0) = e_u x e_w, whose sign depends on axis
                e = np.cross(np.eye(3)[u], np.eye(3)[w])[axis] * s
                faces.extend([[base + t[0], base + t[c], base + t[3 - c]] for t in tri
                              for c in ((1,) if e > 0 else (2,))])
    return trimesh.Trimesh(np.array(verts), np.array(faces), process=False)


def test_split_cube_is_a_cube():
    m = split_cube((4, 1, 1, 1, 1, 1))
    assert len(m.faces) == 32 + 10
    assert np.isclose(m.area, 6.0)
    assert np.isclose(m.volume, 1.0)  # positive: outward winding


def test_discretisation_claim_of_the_paper():
    # Sbert et al. 2005, Figs. 2-3: KL does not care how finely a region is triangulated,
    # entropy and the heuristic do. Same cube, 2 triangles per face vs one face in 32,
    # over the 162 icosphere views. An independent item buffer gave rho_KL ~ 0.99,
    # rho_H ~ 0.57, rho_heuristic ~ 0.64 (issue 2).
    uniform = vq.load_mesh(split_cube((1,) * 6))
    split = vq.load_mesh(split_cube((4, 1, 1, 1, 1, 1)))
    eyes = vq.viewpoints(uniform, vq.sphere_points(162, "icosphere"))
    a = vq.exact_sweep(uniform, eyes, resolution=128)
    b = vq.exact_sweep(split, eyes, resolution=128)
    rho = {k: spearmanr(a[k], b[k])[0] for k in ("kl", "entropy", "heuristic")}
    assert rho["kl"] >= 0.98, rho
    assert rho["entropy"] < 0.8, rho
    assert rho["heuristic"] < 0.8, rho
