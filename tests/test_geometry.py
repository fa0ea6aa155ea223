"""Tests of jaxgrasp.geometry: objects, signed distances, samples, caches, validation.

Grids in these tests are small (16^3 - 32^3) to keep the suite fast; accuracy tolerances
are derived from the grid spacing ``h`` (see ``test_grid_sdf_accuracy_vs_trimesh``).
"""

from __future__ import annotations

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxgrasp import geometry as G
from jaxgrasp.geometry import _grid

SHARED = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "objects")
PRIMS = ["sphere", "box", "cylinder", "capsule"]

# Named tolerances.
EXACT_F64 = 1e-12  # analytic SDF vs closed form
# exact mesh distance vs trimesh: trimesh's own signed_distance is off by up to ~3e-5 m
# for points inside (measured on 5 shared meshes, where ours equals brute force)
TRIMESH_EXACT = 5e-5
F32_TOL = 1e-5  # float32 vs float64 result (metres)


def shared(name: str) -> str:
    path = os.path.join(SHARED, name + ".obj")
    if not os.path.exists(path):
        pytest.skip(f"shared object {name} not available")
    return path


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("sdfcache"))


@pytest.fixture(scope="module")
def prims(cache):
    return {k: G.load_object(k, cache_dir=cache) for k in PRIMS}


@pytest.fixture(scope="module")
def duck(cache):
    return G.load_object(shared("pb_duck"), cache_dir=cache, sdf_resolution=32)


@pytest.fixture(scope="module")
def bottle(cache):
    return G.load_object("bottle", cache_dir=cache, sdf_resolution=24)


@pytest.fixture(scope="module")
def mug(cache):
    return G.load_object("mug", cache_dir=cache, sdf_resolution=24)


def _closed_form(kind, params, p):
    p = np.asarray(p, np.float64)
    if kind == "sphere":
        return np.linalg.norm(p, axis=-1) - params[0]
    if kind == "box":
        q = np.abs(p) - params
        return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
    if kind == "cylinder":
        r, h = params
        d = np.stack(
            [np.linalg.norm(p[..., :2], axis=-1) - r, np.abs(p[..., 2]) - h], -1
        )
        return np.linalg.norm(np.maximum(d, 0), axis=-1) + np.minimum(d.max(-1), 0)
    r, h = params
    c = np.clip(p[..., 2], -h, h)
    return np.linalg.norm(p - np.stack([0 * c, 0 * c, c], -1), axis=-1) - r


def _special_points(obj):
    """Centre, edges/corners/rims, surface, far outside: where gradients could break."""
    b = np.asarray(obj.params)
    if obj.kind == "box":
        pts = [
            [0, 0, 0],
            b,
            [b[0], b[1], 0],
            [b[0], 0, 0],
            [0, 0, b[2]],
            2 * b,
            [b[0], 0, 0.5 * b[2]],
        ]
    elif obj.kind in ("cylinder", "capsule"):
        r, h = b
        pts = [[0, 0, 0], [r, 0, h], [0, 0, h], [r, 0, 0], [0, 0, 3 * h], [0, 0, -h]]
    elif obj.kind == "sphere":
        pts = [[0, 0, 0], [b[0], 0, 0], [0, 0, -b[0]]]
    else:
        pts = [[0, 0, 0], list(np.asarray(obj.params))]
    pts += [[1.0, -2.0, 0.5], [0.0, 0.0, 50.0]]
    return np.asarray(pts, np.float64)


# ------------------------------------------------------------------ analytic primitives


@pytest.mark.parametrize("kind", PRIMS)
def test_primitive_sdf_matches_closed_form(prims, kind, rng):
    obj = prims[kind]
    p = rng.uniform(-0.12, 0.12, size=(400, 3))
    d = np.asarray(G.object_sdf(obj, p))
    np.testing.assert_allclose(
        d, _closed_form(kind, np.asarray(obj.params), p), atol=EXACT_F64
    )


@pytest.mark.parametrize(
    "kind,sections_tol", [("box", 1e-9), ("cylinder", 3e-5), ("sphere", 4e-4)]
)
def test_primitive_sdf_vs_trimesh_exact(prims, kind, sections_tol, rng):
    """Against trimesh's exact distance to a mesh of the primitive. Tolerance = the mesh's
    tessellation error (cylinder: r (1 - cos(pi/128)); icosphere(4): measured < 4e-4)."""
    import trimesh

    b = np.asarray(prims[kind].params)
    mesh = {
        "box": lambda: trimesh.creation.box(extents=2 * b),
        "cylinder": lambda: trimesh.creation.cylinder(
            radius=b[0], height=2 * b[1], sections=128
        ),
        "sphere": lambda: trimesh.creation.icosphere(subdivisions=4, radius=b[0]),
    }[kind]()
    p = rng.uniform(-0.09, 0.09, size=(150, 3))
    ref = -trimesh.proximity.signed_distance(mesh, p)  # trimesh: positive inside
    d = np.asarray(G.object_sdf(prims[kind], p))
    np.testing.assert_allclose(d, ref, atol=sections_tol)


@pytest.mark.parametrize("kind", PRIMS + ["mesh"])
def test_gradients_finite_and_normals_unit(prims, duck, kind):
    obj = duck if kind == "mesh" else prims[kind]
    pts = jnp.asarray(_special_points(obj))
    grad = jax.vmap(jax.grad(lambda p: G.object_sdf(obj, p)))(pts)
    assert np.all(np.isfinite(np.asarray(grad))), f"{kind}: non-finite sdf gradient"
    d, n = G.object_sdf_and_normal(obj, pts)
    assert np.all(np.isfinite(np.asarray(d)))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(n), axis=-1), 1.0, atol=1e-12)
    # second order: the normal's Jacobian (used through contact frames) is finite too
    jac = jax.vmap(jax.jacfwd(lambda p: G.object_sdf_and_normal(obj, p)[1]))(pts)
    assert np.all(np.isfinite(np.asarray(jac))), f"{kind}: non-finite normal Jacobian"


@pytest.mark.parametrize("kind", PRIMS + ["mesh"])
def test_normal_is_normalized_gradient(prims, duck, kind, rng):
    obj = duck if kind == "mesh" else prims[kind]
    p = jnp.asarray(rng.uniform(-0.08, 0.08, size=(64, 3)))
    g = jax.vmap(jax.grad(lambda x: G.object_sdf(obj, x)))(p)
    _, n = G.object_sdf_and_normal(obj, p)
    g = np.asarray(g)
    ok = np.linalg.norm(g, axis=-1) > 1e-3
    np.testing.assert_allclose(
        np.asarray(n)[ok],
        g[ok] / np.linalg.norm(g[ok], axis=-1, keepdims=True),
        atol=1e-9,
    )


@pytest.mark.parametrize("kind", ["box", "mesh"])
def test_batched_equals_loop(prims, duck, kind, rng):
    obj = duck if kind == "mesh" else prims[kind]
    p = rng.uniform(-0.07, 0.07, size=(2, 3, 3))
    d, n = G.object_sdf_and_normal(obj, p)
    assert d.shape == (2, 3) and n.shape == (2, 3, 3)
    for i in range(2):
        for j in range(3):
            di, ni = G.object_sdf_and_normal(obj, p[i, j])
            assert di.shape == () and ni.shape == (3,)
            np.testing.assert_allclose(d[i, j], di, rtol=0, atol=1e-13)
            np.testing.assert_allclose(n[i, j], ni, rtol=0, atol=1e-13)


@pytest.mark.parametrize("kind", ["capsule", "mesh"])
def test_float32_keeps_dtype(prims, duck, kind, rng):
    obj = duck if kind == "mesh" else prims[kind]
    p64 = rng.uniform(-0.07, 0.07, size=(32, 3))
    d64, n64 = G.object_sdf_and_normal(obj, p64)
    d32, n32 = G.object_sdf_and_normal(obj, p64.astype(np.float32))
    assert d32.dtype == jnp.float32 and n32.dtype == jnp.float32
    np.testing.assert_allclose(d32, d64, atol=F32_TOL)
    np.testing.assert_allclose(n32, n64, atol=1e-3)


def test_jit_with_object_argument(prims, duck):
    f = jax.jit(G.object_sdf)
    p = jnp.asarray([[0.01, 0.02, 0.03], [0.2, 0.0, 0.0]])
    for obj in (prims["cylinder"], duck):
        np.testing.assert_allclose(f(obj, p), G.object_sdf(obj, p), atol=1e-15)
    hash(jax.tree_util.tree_structure(duck))  # static metadata is hashable


def test_objects_of_one_kind_and_shape_share_compiled_queries(bottle, mug, rng, traces_of):
    """Two meshes differ in their metadata (hence pytree structure) but not in their
    `jit_view`, so the jitted queries compile once for both, with unchanged values."""
    from jaxgrasp.geometry import _query

    tree = jax.tree_util.tree_structure
    assert tree(bottle) != tree(mug)
    assert tree(bottle.jit_view()) == tree(mug.jit_view())
    view = mug.jit_view()
    for a, b in zip(jax.tree_util.tree_leaves(view), jax.tree_util.tree_leaves(mug)):
        assert a is b  # the same arrays, no copy
    assert mug.name == "mug" and mug.mesh_path and view.mesh_path is None
    p = jnp.asarray(rng.uniform(-0.06, 0.06, (5, 3)))
    G.object_sdf_and_normal(bottle, p)
    with traces_of("_sdf_and_normal") as traces:
        d, nrm = G.object_sdf_and_normal(mug, p)
    assert not traces
    d_direct, nrm_direct = _query._sdf_and_normal(mug, p)  # the un-stripped object
    np.testing.assert_allclose(d, d_direct, atol=1e-15)
    np.testing.assert_allclose(nrm, nrm_direct, atol=1e-15)
    assert not np.allclose(d, G.object_sdf_and_normal(bottle, p)[0])


def test_pose_moves_the_object(cache, rng):
    pose = [0.1, -0.02, 0.03, np.cos(0.4), 0.0, np.sin(0.4), 0.0]
    a = G.load_object("box", cache_dir=cache)
    b = G.load_object("box", cache_dir=cache, pose=pose)
    t = np.asarray(b.pose)
    p = rng.uniform(-0.06, 0.06, size=(50, 3))
    pw = p @ t[:3, :3].T + t[:3, 3]
    np.testing.assert_allclose(G.object_sdf(b, pw), G.object_sdf(a, p), atol=1e-12)
    _, na = G.object_sdf_and_normal(a, p)
    _, nb = G.object_sdf_and_normal(b, pw)
    np.testing.assert_allclose(nb, np.asarray(na) @ t[:3, :3].T, atol=1e-12)
    np.testing.assert_allclose(G.object_sdf(b, b.surface_points), 0.0, atol=1e-12)
    np.testing.assert_allclose(
        G.load_object("box", cache_dir=cache, pose=t).pose, b.pose, atol=1e-15
    )


# --------------------------------------------------------------------------- sampling


@pytest.mark.parametrize("kind", PRIMS)
def test_primitive_samples_on_surface_with_outward_normals(prims, kind):
    obj = prims[kind]
    assert obj.surface_points.shape == (
        G.load_object.__kwdefaults__["num_surface_points"],
        3,
    )
    d, n = G.object_sdf_and_normal(obj, obj.surface_points)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    # away from edges the SDF normal equals the sample normal
    dots = np.sum(np.asarray(n) * np.asarray(obj.surface_normals), axis=-1)
    assert np.mean(dots > 1 - 1e-9) > 0.97


def test_sampling_is_area_weighted_and_reproducible(prims):
    obj = prims["box"]
    p1, n1 = G.sample_surface(obj, 20000, seed=3)
    p2, _ = G.sample_surface(obj, 20000, seed=3)
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, G.sample_surface(obj, 20000, seed=4)[0])
    b = np.asarray(obj.params)
    frac = np.mean(np.abs(n1), axis=0)  # fraction of samples on x/y/z faces
    area = np.array([b[1] * b[2], b[0] * b[2], b[0] * b[1]])
    np.testing.assert_allclose(frac, area / area.sum(), atol=0.02)


def test_mesh_samples_on_surface(duck, bottle, mug):
    # the mug's 4 mm wall is under one cell at this test resolution (h = 6 mm): only
    # check that its samples are near the surface
    assert np.max(np.abs(np.asarray(G.object_sdf(mug, mug.surface_points)))) < 0.003
    for obj in (duck, bottle):
        d = np.asarray(G.object_sdf(obj, obj.surface_points))
        h = float(obj.grid_spacing)
        assert np.mean(np.abs(d)) < 0.02 * h and np.max(np.abs(d)) < 0.5 * h, obj.name


# ----------------------------------------------------------------- mesh distance, grid


def test_exact_mesh_distance_vs_trimesh(rng):
    import trimesh

    from jaxgrasp.geometry._distance import MeshDistance

    m = trimesh.load(shared("pb_duck"), force="mesh")
    p = rng.uniform(m.bounds[0] - 0.02, m.bounds[1] + 0.02, size=(300, 3))
    ref = -trimesh.proximity.signed_distance(m, p)
    md = MeshDistance(m.vertices, m.faces)
    np.testing.assert_allclose(md.signed_distance(p), ref, atol=TRIMESH_EXACT)
    # far from the surface (outside the certified band): equal to brute force
    brute = md._exact(
        p[:20], np.broadcast_to(np.arange(len(m.faces)), (20, len(m.faces)))
    )
    np.testing.assert_allclose(
        md.signed_distance(p[:20], band=0.0), brute[1], atol=1e-15
    )


def test_grid_sdf_accuracy_vs_trimesh(duck, rng):
    """Points within 1 cm of pb_duck's surface, grid 32^3 (h = 3.8 mm).

    Derived tolerance: along a normal the SDF is linear, which Catmull-Rom reproduces;
    the error comes from the curvature of the level sets (|f''| ~ 1/rho for a radius of
    curvature rho) and from kinks, bounded by ~h^2 / (8 rho) per axis for a smooth
    region. With rho >= h for all but sharp features this gives 0.05 h on average and
    about h/2 at creases (allowed: 0.6 h); measured on pb_duck at 32^3 with 1500 points:
    mean 0.018 h, max 0.43 h.
    """
    import trimesh

    m = trimesh.load(shared("pb_duck"), force="mesh")
    pts, _ = G.sample_surface(duck, 400, seed=1)
    u = rng.normal(size=pts.shape)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    q = pts + u * rng.uniform(0, 0.01, size=(len(pts), 1))
    ref = -trimesh.proximity.signed_distance(m, q)
    err = np.abs(np.asarray(G.object_sdf(duck, q)) - ref)
    h = float(duck.grid_spacing)
    assert err.mean() < 0.05 * h, f"mean error {err.mean():.3g} m for h = {h:.3g} m"
    assert err.max() < 0.6 * h, f"max error {err.max():.3g} m for h = {h:.3g} m"


def _plain_cubic(obj):
    """The tricubic value by plain autodiff (no custom derivative): the reference."""
    return lambda p: _grid.grid_sdf_and_grad(obj.grid, obj.grid_origin, obj.grid_spacing, p)[0]


def test_value_only_query_has_the_autodiff_derivatives(duck, rng):
    """`object_sdf` on a mesh takes the value-only path (`_grid.grid_sdf`, custom JVP):
    value, gradient, Hessian and the derivative in the grid samples and origin equal
    plain autodiff of the same interpolation; inside and outside the grid box."""
    p = jnp.asarray(np.concatenate([rng.uniform(-0.06, 0.06, (40, 3)),
                                    rng.uniform(-0.4, 0.4, (8, 3))]))
    ref = _plain_cubic(duck)
    np.testing.assert_allclose(G.object_sdf(duck, p), ref(p), rtol=0, atol=1e-15)
    np.testing.assert_allclose(G.object_sdf(duck, p), G.object_sdf_and_normal(duck, p)[0],
                               rtol=0, atol=1e-15)
    g = jax.grad(lambda x: G.object_sdf(duck, x).sum())(p)
    np.testing.assert_allclose(g, jax.grad(lambda x: ref(x).sum())(p), atol=1e-12)
    hess = jax.vmap(jax.hessian(lambda x: G.object_sdf(duck, x)))(p[:6])
    np.testing.assert_allclose(hess, jax.vmap(jax.hessian(ref))(p[:6]), atol=1e-9)
    jf = jax.vmap(jax.jacfwd(lambda x: G.object_sdf(duck, x)))(p[:6])
    np.testing.assert_allclose(jf, g[:6], atol=1e-12)
    grid = jnp.asarray(duck.grid, jnp.float64)
    o, h = jnp.asarray(duck.grid_origin), duck.grid_spacing
    for argnum, x0 in ((0, grid), (1, o)):
        def fast(a, argnum=argnum):
            args = [grid, o, h, p]
            args[argnum] = a
            return _grid.grid_sdf(*args).sum()

        def slow(a, argnum=argnum):
            args = [grid, o, h, p]
            args[argnum] = a
            return _grid.grid_sdf_and_grad(*args)[0].sum()

        np.testing.assert_allclose(jax.grad(fast)(x0), jax.grad(slow)(x0), atol=1e-11)


def test_linear_interpolation_exact_on_linear_fields_and_close_to_cubic(duck, rng):
    """Trilinear and tricubic both reproduce a linear field exactly (the distance field
    along a normal); near pb_duck's surface they differ within the accuracy bounds of
    `test_grid_sdf_accuracy_vs_trimesh` (mean 0.05 h, max 0.6 h; measured at 32^3:
    median 0.027 h)."""
    a, b = np.array([0.3, -0.5, 0.8]), 0.01
    shape = duck.grid.shape
    idx = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    x = np.asarray(duck.grid_origin) + float(duck.grid_spacing) * idx
    field = x @ a + b
    p = rng.uniform(-0.03, 0.03, (50, 3))
    for fn in (_grid.grid_sdf, _grid.grid_sdf_linear):
        v = fn(field, duck.grid_origin, duck.grid_spacing, jnp.asarray(p))
        np.testing.assert_allclose(v, p @ a + b, atol=1e-12)
        g = jax.vmap(jax.grad(lambda y, fn=fn: fn(field, duck.grid_origin,
                                                   duck.grid_spacing, y)))(jnp.asarray(p))
        np.testing.assert_allclose(g, np.broadcast_to(a, g.shape), atol=1e-9)
    pts, nrm = G.sample_surface(duck, 300, seed=2)
    q = pts + nrm * rng.uniform(-0.005, 0.005, (len(pts), 1))
    lin = np.asarray(G.object_sdf(duck, q, interpolation="linear"))
    cub = np.asarray(G.object_sdf(duck, q))
    h = float(duck.grid_spacing)
    assert np.abs(lin - cub).mean() < 0.05 * h and np.abs(lin - cub).max() < 0.6 * h
    far = jnp.asarray([[0.5, 0.0, 0.0], [0.0, 0.0, -3.0]])  # outside the box: same rule
    np.testing.assert_allclose(G.object_sdf(duck, far, interpolation="linear"),
                               G.object_sdf(duck, far), rtol=1e-3)
    with pytest.raises(ValueError, match="interpolation"):
        G.object_sdf(duck, far, interpolation="quintic")


def test_outside_grid_is_finite_and_points_away(duck):
    far = jnp.asarray([[0.5, 0.0, 0.0], [-0.3, 0.4, -0.2], [0.0, 0.0, 3.0]])
    d, n = G.object_sdf_and_normal(duck, far)
    assert np.all(np.isfinite(np.asarray(d))) and np.all(np.asarray(d) > 0.1)
    dist_to_centre = np.linalg.norm(np.asarray(far), axis=1)
    assert np.all(np.asarray(d) <= dist_to_centre)
    assert np.all(np.sum(np.asarray(n) * np.asarray(far), axis=1) > 0)  # away from it
    # continuous across the grid boundary
    o = np.asarray(duck.grid_origin)
    edge = o + [0.0, 0.05, 0.04]
    inside = G.object_sdf(duck, edge + [1e-9, 0, 0])
    outside = G.object_sdf(duck, edge - [1e-9, 0, 0])
    np.testing.assert_allclose(inside, outside, atol=1e-8)


def test_grid_cache_hit_and_key(cache):
    path = shared("pb_toy_prism")
    before = dict(_grid.STATS)
    a = G.load_object(path, cache_dir=cache, sdf_resolution=16)
    assert _grid.STATS["builds"] == before["builds"] + 1
    b = G.load_object(path, cache_dir=cache, sdf_resolution=16)
    assert _grid.STATS["builds"] == before["builds"] + 1, "second load rebuilt the grid"
    assert _grid.STATS["hits"] == before["hits"] + 1
    np.testing.assert_array_equal(a.grid, b.grid)
    assert a.mesh_hash == b.mesh_hash
    c = G.load_object(path, cache_dir=cache, sdf_resolution=16, scale=0.5)
    assert c.mesh_hash != a.mesh_hash and _grid.STATS["builds"] == before["builds"] + 2
    G.load_object(
        path, cache_dir=cache, sdf_resolution=16, pose=[0, 0, 0.1, 1, 0, 0, 0]
    )
    assert _grid.STATS["builds"] == before["builds"] + 2, "a pose must not rebuild"
    assert not [f for f in os.listdir(cache) if f.startswith(".tmp-")]


def test_corrupt_cache_entry_is_rebuilt(tmp_path):
    path = shared("pb_toy_prism")
    a = G.load_object(path, cache_dir=str(tmp_path), sdf_resolution=12)
    (sdf_file,) = [f for f in os.listdir(tmp_path) if f.startswith("sdf-")]
    with open(tmp_path / sdf_file, "wb") as fh:
        fh.write(b"truncated")
    before = _grid.STATS["builds"]
    b = G.load_object(path, cache_dir=str(tmp_path), sdf_resolution=12)
    assert _grid.STATS["builds"] == before + 1
    np.testing.assert_array_equal(a.grid, b.grid)


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "x.npz"

    def boom(fh, **arrays):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(_grid.np, "savez", boom)
    with pytest.raises(OSError):
        _grid.atomic_write_npz(str(target), a=np.zeros(3))
    assert os.listdir(tmp_path) == []


# ------------------------------------------------------------------------- built-ins


def test_builtin_objects_listed_and_loadable(cache):
    names = G.builtin_objects()
    assert set(PRIMS) <= set(names) and {"bottle", "mug"} <= set(names)
    assert all(isinstance(v, str) and v for v in names.values())


@pytest.mark.parametrize("name", ["bottle", "mug"])
def test_builtin_meshes_watertight_sized_centred(request, name):
    import trimesh

    obj = request.getfixturevalue(name)
    v, f = G.object_mesh(obj)
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    ext = v.max(0) - v.min(0)
    assert 0.05 < ext.max() <= 0.101, ext
    np.testing.assert_allclose(0.5 * (v.max(0) + v.min(0)), 0.0, atol=1e-12)
    # the SDF agrees with the mesh: vertices are on the surface (up to the grid error)
    d = np.asarray(G.object_sdf(obj, v[::7]))
    assert np.max(np.abs(d)) < 0.5 * float(obj.grid_spacing)


def test_builtin_convex_pieces(bottle, mug):
    import trimesh
    from scipy.spatial import Delaunay

    pieces = G.convex_pieces(bottle)
    vol = sum(trimesh.Trimesh(v, f).volume for v, f in pieces)
    v, f = G.object_mesh(bottle)
    np.testing.assert_allclose(vol, trimesh.Trimesh(v, f).volume, rtol=1e-9)  # exact
    for obj in (bottle, mug):
        pcs = G.convex_pieces(obj)
        for pv, pf in pcs:
            assert trimesh.Trimesh(pv, pf).is_convex
        # every surface sample is in (or within 1 mm of) some piece
        pts = np.asarray(obj.surface_points)
        covered = np.zeros(len(pts), bool)
        for pv, _ in pcs:
            c = pv.mean(0)
            grown = c + (pv - c) * (1 + 0.001 / np.linalg.norm(pv - c, axis=1).min())
            covered |= Delaunay(grown).find_simplex(pts) >= 0
        assert covered.mean() > 0.99, f"{obj.name}: {covered.mean():.3f} covered"


def test_convex_pieces_hull_and_primitives(prims, duck):
    import trimesh

    assert all(G.convex_pieces(o) == [] for o in prims.values())
    ((hv, hf),) = G.convex_pieces(duck)
    hull = trimesh.Trimesh(hv, hf)
    assert hull.is_convex and hull.is_watertight
    v, _ = G.object_mesh(duck)
    assert np.all(
        hull.contains(v[::50]) | (np.abs(hull.nearest.signed_distance(v[::50])) < 1e-9)
    )
    with pytest.raises(G.ObjectError, match="hull"):
        G.convex_pieces(duck, method="vhacd")


def test_coacd_missing_says_how_to_install(duck, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "coacd", None)  # import coacd raises ImportError
    with pytest.raises(G.ObjectError, match="pip install coacd"):
        G.convex_pieces(duck, method="coacd", cache_dir=str(tmp_path))


def test_coacd_pieces_follow_a_concave_mesh(tmp_path, monkeypatch):
    """The CoACD decomposition of the torus (the test extras install coacd): convex,
    closed pieces whose union is the mesh, not its hull (oracle: trimesh's containment
    and volumes); cached by content (a second call does not run CoACD); and the
    collision object built from them (what synthesis optimizes against with
    ``object_collision="coacd"``) is outside the mesh in the torus's hole, where its
    hull is inside. The validation scene collides one mesh geom per piece."""
    coacd = pytest.importorskip("coacd")
    import trimesh
    from scipy.spatial import Delaunay

    monkeypatch.setenv("JAXGRASP_CACHE", str(tmp_path))  # build_scene's default cache
    cache = G.default_cache_dir()
    assert cache == os.path.join(str(tmp_path), "sdf")
    torus = G.load_object(shared("pb_torus"), cache_dir=cache, sdf_resolution=32,
                          num_surface_points=256)
    pieces = G.convex_pieces(torus, method="coacd", cache_dir=cache)
    v, f = G.object_mesh(torus)
    mesh = trimesh.Trimesh(v, f)
    assert 3 <= len(pieces) <= 64
    vols = []
    for pv, pf in pieces:
        tm = trimesh.Trimesh(pv, pf)
        assert tm.is_watertight and tm.is_convex
        vols.append(tm.volume)
    # CoACD's pieces barely overlap: their volumes add up to the mesh's, well under the
    # hull's (the torus's hole is 21% of its hull).
    assert abs(sum(vols) / mesh.volume - 1.0) < 0.05
    assert sum(vols) < 0.9 * mesh.convex_hull.volume
    rng = np.random.default_rng(0)
    x = rng.uniform(*mesh.bounds, size=(4000, 3))
    inside = mesh.contains(x)
    in_piece = np.zeros(len(x), bool)
    for pv, _ in pieces:
        in_piece |= Delaunay(pv).find_simplex(x) >= 0
    assert inside.sum() > 500
    assert (in_piece == inside).mean() > 0.97  # the union is the mesh, up to its facets
    centre = mesh.bounds.mean(0)
    assert not mesh.contains([centre])[0]
    assert not any(Delaunay(pv).find_simplex(centre[None])[0] >= 0 for pv, _ in pieces)

    # Cached by content: the second call reads the file (CoACD must not run).
    def no_run(*a, **k):
        raise AssertionError("CoACD ran although its result is cached")

    monkeypatch.setattr(coacd, "run_coacd", no_run)
    again = G.convex_pieces(torus, method="coacd", cache_dir=cache)
    assert len(again) == len(pieces)
    for (a, af), (b, bf) in zip(pieces, again):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(af, bf)

    coll = G.collision_object(torus, "coacd", cache_dir=cache)
    hull = G.collision_object(torus, "hull", cache_dir=cache)
    tube = np.array([[0.0, 0.0, 0.5 * (centre[2] + mesh.bounds[1, 2])]])  # ring's core
    assert mesh.contains(tube)[0]
    d_c = np.asarray(G.object_sdf(coll, np.r_[centre[None], tube]))
    d_h = np.asarray(G.object_sdf(hull, np.r_[centre[None], tube]))
    assert d_c[0] > 0.01 and d_h[0] < -0.01  # the hole: outside the pieces, in the hull
    assert d_c[1] < 0 and d_h[1] < 0

    from jaxgrasp.validate import build_scene

    scene = build_scene("allegro", shared("pb_torus"), convex_method="coacd")  # cached
    assert len(scene.obj_geoms) == len(pieces)

    # A grasp file remembers what it was synthesized against; validation follows it.
    from jaxgrasp.io import GraspSet
    from jaxgrasp.validate import collision_method, validate_grasps

    q = np.r_[0.0, 0.0, -0.5, 1.0, 0.0, 0.0, 0.0, 0.02, 0.02][None]  # far from it
    gs = GraspSet(hand="parallel_jaw", joint_names=("left_slide", "right_slide"),
                  obj_path=shared("pb_torus"), obj_scale=1.0,
                  obj_pose=np.r_[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                  pregrasp_qpos=q, grasp_qpos=q, squeeze_qpos=q,
                  meta={"settings": {"object_collision": "coacd"}})
    assert collision_method(gs) == "coacd"
    v = validate_grasps(gs, stop_at_first_failure=True)
    assert v.meta["validation"]["convex_method"] == "coacd"
    assert not v.extras["valid/success"][0]
    plain = GraspSet(**{**gs.__dict__, "meta": {}})
    assert collision_method(plain) == "hull"
    # ``jaxgrasp validate``: the file's own shape by default, or the one asked for.
    from jaxgrasp.cli import main as cli_main
    from jaxgrasp.io import load_grasps, save_grasps

    f = str(tmp_path / "far.npz")
    save_grasps(f, gs)
    for flag, method in ((), "coacd"), (("--collision", "hull"), "hull"), ((), "hull"):
        assert cli_main(["validate", f, "--quiet", *flag]) == 0
        labelled = load_grasps(f)
        assert labelled.meta["validation"]["convex_method"] == method
        assert collision_method(labelled) == method  # as last validated (show uses it)
    odd = GraspSet(**{**gs.__dict__,
                      "meta": {"settings": {"object_collision": "vhacd"}}})
    with pytest.raises(ValueError, match="object_collision='vhacd'"):
        collision_method(odd)


@pytest.mark.parametrize("tol", [5e-4, 2e-3])
def test_simplify_hull_stays_within_tolerance(duck, tol):
    """simplify_hull keeps a subset of the hull's vertices, its surface within ``tol`` of
    every input vertex (oracle: trimesh's exact closest points), and fewer vertices."""
    import trimesh

    ((hv, hf),) = G.convex_pieces(duck)
    sv, sf = G.simplify_hull(hv, tol)
    simple = trimesh.Trimesh(sv, sf)
    assert simple.is_convex and simple.is_watertight and simple.volume > 0
    # A subset of the input: the simplified hull lies inside the original one.
    d_in = np.min(np.linalg.norm(sv[:, None] - hv[None], axis=-1), axis=1)
    assert d_in.max() == 0.0
    _, dist, _ = trimesh.proximity.closest_point(simple, hv)
    assert dist.max() <= tol * (1 + 1e-9)
    assert dist.max() > 0.3 * tol  # the tolerance is used, not ignored
    assert len(sv) < 0.6 * len(hv)
    # A tetrahedron cannot be simplified; bad tolerances are refused.
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    assert len(G.simplify_hull(tet, 1e-3)[0]) == 4
    for bad in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="tol must be > 0"):
            G.simplify_hull(hv, bad)
    for bad in (hv[:, :2], hv[:3], np.where(np.arange(len(hv))[:, None] == 5, np.nan, hv)):
        with pytest.raises(ValueError, match="finite"):
            G.simplify_hull(bad, tol)


def test_export_mesh_roundtrip(tmp_path, mug, prims):
    import trimesh

    for obj in (mug, prims["capsule"]):
        out = G.export_mesh(obj, tmp_path / f"{obj.name}.obj")
        m = trimesh.load(out, force="mesh", process=False)
        v, f = G.object_mesh(obj)
        np.testing.assert_allclose(m.vertices, v, atol=1e-8)
        np.testing.assert_array_equal(m.faces, f)
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".tmp-")]


# ----------------------------------------------------------------------- bad inputs


def _write_obj(path, v, f):
    with open(path, "w") as fh:
        for x in v:
            fh.write("v %r %r %r\n" % tuple(float(c) for c in x))
        for t in f:
            fh.write("f %d %d %d\n" % tuple(int(i) + 1 for i in t))
    return str(path)


def _box_mesh(h=0.03):
    import trimesh

    m = trimesh.creation.box(extents=[2 * h] * 3)
    return np.asarray(m.vertices), np.asarray(m.faces)


@pytest.mark.parametrize(
    "name,text,match",
    [
        ("missing.obj", None, "not found"),
        ("empty.obj", "", "is empty"),
        ("junk.obj", "hello\nworld\n", "no triangles"),
        ("random.stl", "\x00\x13 solid? 12 34", "no triangles|could not be read"),
        ("x.step", "x", "unsupported"),
        ("", None, "folder"),
    ],
)
def test_bad_files(tmp_path, name, text, match):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(G.ObjectError, match=match):
        G.load_object(str(path), cache_dir=str(tmp_path / "c"))


def test_nan_vertices(tmp_path):
    v, f = _box_mesh()
    v[3, 1] = np.nan
    with pytest.raises(G.ObjectError, match="NaN or infinite.*index 3"):
        G.load_object(_write_obj(tmp_path / "nan.obj", v, f), cache_dir=str(tmp_path))


def test_wrong_scale(tmp_path):
    v, f = _box_mesh(30.0)  # a 6 cm box written in millimetres
    path = _write_obj(tmp_path / "mm.obj", v, f)
    with pytest.raises(G.ObjectError, match="millimetres: pass scale=0.001"):
        G.load_object(path, cache_dir=str(tmp_path))
    obj = G.load_object(path, scale=0.001, cache_dir=str(tmp_path), sdf_resolution=12)
    np.testing.assert_allclose(obj.params, 0.03, rtol=1e-12)
    with pytest.raises(G.ObjectError, match="too small"):
        G.load_object(path, scale=1e-7, cache_dir=str(tmp_path))
    with pytest.raises(G.ObjectError, match="metres"):
        G.load_object("sphere:35", cache_dir=str(tmp_path))


def test_open_mesh_repaired_or_rejected(tmp_path):
    import trimesh

    v, f = _box_mesh()
    path = _write_obj(
        tmp_path / "hole.obj", v, f[1:]
    )  # one triangle missing: repairable
    obj = G.load_object(path, cache_dir=str(tmp_path), sdf_resolution=12)
    assert trimesh.Trimesh(*G.object_mesh(obj)).is_watertight
    tube = trimesh.creation.cylinder(radius=0.03, height=0.08, sections=24)
    side = np.abs(tube.face_normals[:, 2]) < 0.5  # drop both caps: big holes
    path = _write_obj(tmp_path / "tube.obj", tube.vertices, tube.faces[side])
    with pytest.raises(G.ObjectError, match="not watertight.*allow_open=True"):
        G.load_object(path, cache_dir=str(tmp_path))
    G.load_object(path, cache_dir=str(tmp_path), sdf_resolution=12, allow_open=True)


def test_zero_volume(tmp_path):
    v = np.array([[0, 0, 0], [0.05, 0, 0], [0, 0.05, 0], [0.015, 0.015, 0.0]])
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    with pytest.raises(G.ObjectError, match="no volume"):
        G.load_object(_write_obj(tmp_path / "flat.obj", v, f), cache_dir=str(tmp_path))


@pytest.mark.parametrize(
    "spec,match",
    [
        ("teapot", "Known built-in names: .*bottle.*mug"),
        ("sphere:abc", "numbers"),
        ("box:0.1,0.2", "3 size"),
        ("cylinder:-0.03,0.06", "positive"),
        ("", "non-empty"),
    ],
)
def test_bad_specs(spec, match, tmp_path):
    with pytest.raises(G.ObjectError, match=match):
        G.load_object(spec, cache_dir=str(tmp_path))


@pytest.mark.parametrize(
    "pose", [[0, 0, 0, 0, 0, 0, 0], np.diag([2.0, 1, 1, 1]), [1, 2, 3]]
)
def test_bad_pose(pose, tmp_path):
    with pytest.raises(G.ObjectError, match="pose"):
        G.load_object("sphere", pose=pose, cache_dir=str(tmp_path))


def test_primitive_specs_parse(tmp_path):
    o = G.load_object("sphere:0.02", cache_dir=str(tmp_path))
    assert o.kind == "sphere" and float(o.params[0]) == 0.02
    o = G.load_object("box:0.03", scale=2.0, cache_dir=str(tmp_path))
    np.testing.assert_allclose(o.params, [0.06] * 3)
    o = G.load_object("capsule:0.02,0.04", cache_dir=str(tmp_path))
    assert o.kind == "capsule" and o.grid is None and o.mesh_path is None


def test_import_does_not_load_trimesh():
    code = "import sys, jaxgrasp, jaxgrasp.geometry; sys.exit('trimesh' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_collision_object_is_the_hull():
    """The physics shape of a mesh: its hull contains the mesh (sdf_hull <= sdf_mesh at
    any point), matches trimesh's exact hull distance near the surface, and keeps the
    source so that validation loads the same file; primitives pass through."""
    import trimesh

    geometry = G
    path = shared("ycb_005_tomato_soup_can")
    obj = geometry.load_object(path, sdf_resolution=32)
    hull = geometry.collision_object(obj, "hull")
    assert hull.source == obj.source and hull.mesh_hash != obj.mesh_hash
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(obj.surface_points).min(0), np.asarray(obj.surface_points).max(0)
    x = rng.uniform(lo - 0.01, hi + 0.01, (400, 3))
    d_mesh = np.asarray(geometry.object_sdf(obj, jnp.asarray(x)))
    d_hull = np.asarray(geometry.object_sdf(hull, jnp.asarray(x)))
    assert (d_hull <= d_mesh + 2e-3).all()
    exact = -trimesh.proximity.signed_distance(trimesh.load(path, force="mesh").convex_hull, x)
    near = np.abs(exact) < 0.01
    assert np.abs(d_hull - exact)[near].max() < 1.5e-3
    sphere = geometry.load_object("sphere:0.03")
    assert geometry.collision_object(sphere) is sphere
    with pytest.raises(geometry.ObjectError, match="hull"):
        geometry.collision_object(obj, "bogus")
