"""The soft model's two backends (`vpq_jax._soft._backend`): the host's numba CPU kernels
and the float32 JAX functions, put through the same checks against float64 JAX.

Reference: the JAX functions of the same model built in float64 (`SoftModel.sweep`,
backend="jax"); for the host an independent evaluation of the same formula (the kernels
have their own loops, their own log and exp from float bits and polynomials). Both agree
with it to float32 rounding.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

import vpq_jax as vq
from vpq_jax._soft._model import SOFT_MEASURES, SoftModel

pytest.importorskip("numba")


def _open_sphere():
    # an icosphere with a cap cut away: open, both sides of faces seen through the hole
    m = trimesh.creation.icosphere(3)
    keep = m.triangles_center[:, 2] < 0.6
    return trimesh.Trimesh(m.vertices, m.faces[keep], process=False)


def _torus():
    return trimesh.creation.torus(1.0, 0.35, major_sections=64, minor_sections=32)


def _mixed():
    # big box faces (exact form under "auto") and a fine sphere (point form), occluding,
    # plus two degenerate faces (zero area: no solid angle, not counted by the heuristic)
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    ball = trimesh.creation.icosphere(4, radius=0.4)
    ball.apply_translation([0.0, 0.0, 0.9])
    m = trimesh.util.concatenate([box, ball])
    faces = np.vstack([m.faces, [[20, 20, 21], [30, 31, 31]]])
    return trimesh.Trimesh(m.vertices, faces, process=False)


CASES = {  # mesh, form, width, closed (closed meshes skip back sides)
    "torus, closed, point form": (_torus, "point", 0.02, True),
    "open sphere, point form": (_open_sphere, "point", 0.02, False),
    # the degenerate faces' edges make the box and ball count as open
    "box and ball, auto form": (_mixed, "auto", 0.02, False),
    "torus, width 0": (_torus, "point", 0.0, True),
    # the exact-form kernel (`_numba_exact`) alone, closed and open
    "torus, closed, exact form": (_torus, "exact", 0.02, True),
    "open sphere, exact form": (_open_sphere, "exact", 0.02, False),
}


@pytest.mark.parametrize("backend", ["kernel", "jax"])
@pytest.mark.parametrize("case", list(CASES))
def test_sweep_matches_float64_jax_sweep(case, backend):
    make, form, width, closed = CASES[case]
    if case.startswith("box and ball"):
        with pytest.warns(vq.DegenerateFacesWarning, match="2"):
            mesh = vq.load_mesh(make())
    else:
        mesh = vq.load_mesh(make())
    opts = dict(samples=162, points=6000, form=form, width=width)
    model = SoftModel.build(mesh, **opts)
    ref_model = SoftModel.build(mesh, dtype=jnp.float64, **opts)
    assert model.host_unusable(jnp.zeros((1, 3), jnp.float32)) is None
    if form != "exact":
        assert model.num_faces - model.n_exact > 0  # the point kernel has faces to sum
    if form != "point":
        assert model.n_exact > 0  # and the exact-form kernel too
    assert model.closed == closed
    rng = np.random.default_rng(5)
    dirs = rng.normal(size=(96, 3))
    dist = (1.6 + 3.0 * rng.random((96, 1))) * mesh.radius
    eyes = mesh.center + dist * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    got = model.sweep(jnp.asarray(eyes, jnp.float32), backend=backend)
    ref = ref_model.sweep(jnp.asarray(eyes, jnp.float64), backend="jax")
    for name in SOFT_MEASURES:
        g, r = np.asarray(got[name], np.float64), np.asarray(ref[name])
        assert g.dtype == np.float64 and np.all(np.isfinite(g))
        # entropy ~1..8, KL ~0.1..3, heuristic ~0.5..1.5: float32 sums over ~1e4 faces
        np.testing.assert_allclose(g, r, rtol=2e-5, atol=2e-5 * np.abs(r).max(), err_msg=name)


def test_auto_backend_falls_back_to_jax_when_traced():
    mesh = vq.load_mesh(_torus())
    model = SoftModel.build(mesh, samples=162, points=4000)
    eyes = jnp.asarray(vq.viewpoints(mesh, vq.sphere_points(32)), jnp.float32)
    reasons = []

    def traced(e):
        reasons.append(model.host_unusable(e))
        return model.sweep(e, names=("kl",))["kl"]

    inside = jax.jit(traced)(eyes)
    assert "traced" in reasons[0]
    outside = model.sweep(eyes, names=("kl",))["kl"]  # the kernel
    # float32 sums over faces in two orders (XLA's, the kernels'): as the sweep test
    np.testing.assert_allclose(np.asarray(inside), np.asarray(outside), rtol=2e-5)


def test_kernel_backend_errors_name_the_reason():
    mesh = vq.load_mesh(_torus())
    eyes = jnp.asarray(vq.viewpoints(mesh, vq.sphere_points(8)), jnp.float32)
    model = SoftModel.build(mesh, samples=162, points=2000)
    with pytest.raises(ValueError, match="unknown sweep backend 'numba'"):
        model.sweep(eyes, backend="numba")
    with pytest.raises(ValueError, match="eyes contain NaN or inf: 1 values"):
        model.sweep(eyes.at[3, 1].set(jnp.nan))
    k4 = SoftModel.build(mesh, samples=162, points=2000, k=4)
    with pytest.raises(ValueError, match=r"k = 4 sample views \(the kernel does 6\)"):
        k4.sweep(eyes, backend="kernel")
    f64 = SoftModel.build(mesh, samples=162, points=2000, dtype=jnp.float64)
    with pytest.raises(ValueError, match="the model is float64"):
        f64.sweep(jnp.asarray(eyes, jnp.float64), backend="kernel")
    # auto takes JAX for those, with the same values as an explicit backend="jax"
    np.testing.assert_array_equal(
        np.asarray(k4.sweep(eyes)["kl"]), np.asarray(k4.sweep(eyes, backend="jax")["kl"])
    )


@pytest.mark.parametrize("backend", ["host", "jax"])
@pytest.mark.parametrize("case", list(CASES))
def test_measures_and_derivatives_match_float64_jax(case, backend):
    """The soft measures of each backend at one eye, as the searches and camera paths
    optimise them: `SoftModel.host_measures` (every face on the host,
    `_backend._host.model_sums`: the sample-view weights and their derivatives in numpy,
    both kernels with their analytic derivatives, chained, as a callback with a custom JVP)
    and `SoftModel.measures` in float32, against the JAX measures of the float64 model:
    values, forward-mode Jacobians and reverse-mode gradients, under jit and vmap."""
    import equinox as eqx

    make, form, width, closed = CASES[case]
    with __import__("warnings").catch_warnings():
        __import__("warnings").simplefilter("ignore", vq.DegenerateFacesWarning)
        mesh = vq.load_mesh(make())
    opts = dict(samples=162, points=6000, form=form, width=width)
    model = SoftModel.build(mesh, **opts)
    ref_model = SoftModel.build(mesh, dtype=jnp.float64, **opts)
    token = model.host_token()
    names = ("entropy", "entropy_background", "kl")
    coef = (0.3, 0.2, 1.0)

    def f_backend(e, m):
        v = m.host_measures(e, token, names) if backend == "host" else m.measures(e, names)
        return sum(c * v[n] for c, n in zip(coef, names, strict=True))

    def f_jax(e, m):
        v = m.measures(e, names)
        return sum(c * v[n] for c, n in zip(coef, names, strict=True))

    rng = np.random.default_rng(7)
    dirs = rng.normal(size=(12, 3))
    dist = (1.8 + 2.5 * rng.random((12, 1))) * mesh.radius
    eyes = mesh.center + dist * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    e32, e64 = jnp.asarray(eyes, jnp.float32), jnp.asarray(eyes, jnp.float64)
    val = eqx.filter_jit(jax.vmap(f_backend, in_axes=(0, None)))(e32, model)
    # the float64 reference under jit as well (op by op it took most of the test's time)
    reference = eqx.filter_jit(jax.vmap(jax.value_and_grad(f_jax), in_axes=(0, None)))
    ref, ref_g = reference(e64, ref_model)
    ref_g = np.asarray(ref_g)
    np.testing.assert_allclose(np.asarray(val), np.asarray(ref), rtol=3e-5, atol=1e-5)
    # forward and reverse mode in one jitted program (one compilation instead of two)
    both = jax.vmap(
        lambda e, m: (jax.jacfwd(f_backend)(e, m), jax.grad(f_backend)(e, m)), (0, None)
    )
    jac, grad = eqx.filter_jit(both)(e32, model)
    scale = np.abs(ref_g).max()
    np.testing.assert_allclose(np.asarray(jac), ref_g, atol=2e-4 * scale)
    np.testing.assert_allclose(np.asarray(grad), ref_g, atol=2e-4 * scale)
    if backend == "host":
        with pytest.raises(ValueError, match="does not compute the heuristic"):
            model.host_measures(e32[0], token, ("heuristic",))


def test_models_sharing_arrays_get_their_own_host_model():
    """VMI's search model is the base model with another log q and the same masks: the
    host registry must tell them apart (it once keyed on the masks alone, and a VMI search
    then ran on the base model's KL)."""
    import equinox as eqx

    from vpq_jax._soft._backend import _host

    mesh = vq.load_mesh(_torus())
    model = SoftModel.build(mesh, samples=162, points=2000)
    other = eqx.tree_at(lambda m: m.log_q, model, 0.5 * model.log_q)
    assert other.front_masks is model.front_masks
    t1, t2 = _host.register(model), _host.register(other)
    assert t1 != t2 and _host.register(model) == t1
    e = np.array([[0.0, 0.5, 3.0]])
    s1 = _host.host_model(model).sums(e)[0]
    s2 = _host.host_model(other).sums(e)[0]
    np.testing.assert_allclose(s2[:2], s1[:2], rtol=1e-6)  # same solid angles
    np.testing.assert_allclose(s2[2], 0.5 * s1[2], rtol=1e-5)  # sum a log q, q -> q^0.5


def _closed_mixed():
    # the box and ball of `_mixed` without the degenerate faces: closed, both forms under
    # "auto", and more point-form faces than one tile of the forward kernel
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    ball = trimesh.creation.icosphere(5, radius=0.4)
    ball.apply_translation([0.0, 0.0, 0.9])
    return trimesh.util.concatenate([box, ball])


def _eyes_around(mesh, n, seed):
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(n, 3))
    dist = (1.3 + 3.0 * rng.random((n, 1))) * mesh.radius
    return mesh.center + dist * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


@pytest.mark.parametrize("make", [_closed_mixed, _open_sphere], ids=["closed", "open"])
def test_block_sweep_equals_per_eye_sweep(make):
    """The host sweep sums the faces for blocks of neighbouring eyes at a time, tile by
    tile, and on closed meshes skips the chunks of faces whose backs the eye sees
    (`_backend._cull`). The same eyes swept together (blocks of 8, in another order), one
    at a time (blocks of 1) and in reverse give the same measures, and those of the JAX
    backend in float64 (an independent computation) to float32 rounding."""
    from vpq_jax._soft._backend import _numba_point

    mesh = vq.load_mesh(make())
    model = SoftModel.build(mesh, samples=162, points=8000)
    ref_model = SoftModel.build(mesh, samples=162, points=8000, dtype=jnp.float64)
    point_faces = model.num_faces - model.n_exact
    if model.closed:
        assert point_faces > _numba_point.TILE and model.n_exact > 0
    eyes = jnp.asarray(_eyes_around(mesh, 37, 3), jnp.float32)
    together = model.sweep(eyes, backend="kernel")
    backwards = model.sweep(eyes[::-1], backend="kernel")
    alone = [model.sweep(eyes[i : i + 1], backend="kernel") for i in range(len(eyes))]
    ref = ref_model.sweep(jnp.asarray(eyes, jnp.float64), backend="jax")
    for name in SOFT_MEASURES:
        g = np.asarray(together[name], np.float64)
        one = np.concatenate([np.asarray(a[name], np.float64) for a in alone])
        np.testing.assert_allclose(one, g, rtol=2e-6, err_msg=name)
        np.testing.assert_allclose(np.asarray(backwards[name])[::-1], g, rtol=2e-6, err_msg=name)
        r = np.asarray(ref[name])
        np.testing.assert_allclose(g, r, rtol=2e-5, atol=2e-5 * np.abs(r).max(), err_msg=name)


def test_chunk_culling_skips_only_faces_turned_away():
    """A chunk `_numba_shared.chunk_flags` rules out for an eye holds only faces whose
    backs that eye sees (N.(e - c) < 0 in float64, so a = 0 on a closed mesh), from eyes
    near the surface to far ones; and the test does rule chunks out."""
    from vpq_jax._soft._backend import _host
    from vpq_jax._soft._backend._numba_shared import chunk_flags

    mesh = vq.load_mesh(_torus())
    model = SoftModel.build(mesh, samples=162, points=4000, form="point")
    point = _host.host_model(model).point
    n = np.stack(point.rows[0:3], axis=1).astype(np.float64)
    c = np.stack(point.rows[3:6], axis=1).astype(np.float64)
    c0, r = np.asarray(model.center, np.float64), float(model.radius)
    eyes = (_eyes_around(mesh, 200, 11) - c0) / r
    eyes[:50] *= 0.45  # a few inside the ball of the torus, near its surface
    cones, chunk = point.cull
    flags = np.empty(len(cones[0]), np.uint8)
    culled = 0
    for e in eyes.astype(np.float32):
        chunk_flags(e, cones, flags)
        off = np.repeat(flags == 0, chunk)[: len(n)]
        culled += off.sum()
        facing = np.einsum("fi,fi->f", n[off], e.astype(np.float64) - c[off])
        assert np.all(facing < 0)
    assert culled > 0.2 * len(eyes) * len(n)


@pytest.mark.parametrize(("d", "bits"), [(3, 10), (3, 5), (2, 7)])
def test_morton_code_interleaves_the_cells_bits(d, bits):
    """Reference: the definition, bit b of coordinate j's cell index at bit d b + j, one
    bit at a time; points outside [-1, 1]^d fall into the edge cells."""
    from vpq_jax._soft._backend._cull import morton

    x = np.random.default_rng(3).uniform(-1.2, 1.2, (2000, d))
    top = (1 << bits) - 1
    q = np.clip(np.floor((x + 1.0) * 0.5 * top + 0.5), 0, top).astype(np.int64)
    ref = np.zeros(len(x), np.int64)
    for b in range(bits):
        for j in range(d):
            ref |= ((q[:, j] >> b) & 1) << (d * b + j)
    np.testing.assert_array_equal(morton(x, bits), ref)
    assert ref.max() < 1 << (d * bits) and len(np.unique(ref)) > 100
