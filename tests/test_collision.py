"""Hand collision geometry: primitives, SDFs vs MuJoCo, self-collision, candidates."""

import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxgrasp import forward_kinematics, load_hand
from jaxgrasp.collision import (
    candidates_world,
    contact_candidates,
    contact_candidates_from_arrays,
    hand_geometry,
    hand_sdf,
    hand_surface_points,
    load_contact_candidates,
    primitive_sdf,
    save_contact_candidates,
    self_distances,
    self_penetration,
)
from jaxgrasp.collision._distance import _segment_distance
from jaxgrasp.collision._samples import _primitive_sdf_np
from jaxgrasp.hand import HandSpecError, resolve_hand_spec

SDF_TOL = 1e-9  # float64 agreement with closed forms / MuJoCo's exact primitives
MJ_TOL = 1e-6  # MuJoCo's box-sphere/capsule-sphere distance (its own float64 path)
F32_TOL = 1e-5  # float32 vs float64, metres
HULL_TOL = 2.5e-3  # exact mesh hull inside its 32-plane bounding polytope, at most

MENAGERIE = [
    "menagerie:wonik_allegro/right_hand",
    "menagerie:shadow_hand/right_hand",
    "menagerie:leap_hand/right_hand",
    "menagerie:robotiq_2f85/2f85",
]
HANDS = ["allegro", "parallel_jaw", *MENAGERIE]
# The mirrored Menagerie hands: no default was measured on them (they stand in for an
# unseen hand), and each must get what its right hand gets.
MENAGERIE_LEFT = [
    "menagerie:wonik_allegro/left_hand",
    "menagerie:shadow_hand/left_hand",
    "menagerie:leap_hand/left_hand",
]


def _needs(spec):
    if spec.startswith("menagerie:") and not os.environ.get("MENAGERIE_ROOT"):
        pytest.skip("MENAGERIE_ROOT not set")


@functools.cache
def _loaded(spec, mesh="bounding"):
    hand = load_hand(spec)
    return hand, hand_geometry(spec, hand, mesh=mesh)


@functools.cache
def _cands(spec, mesh="bounding"):
    hand, geom = _loaded(spec, mesh)
    return contact_candidates(geom, hand, n_per_link=8, include_palm=True, pool=200)


@functools.cache
def _fk(spec):
    """Jitted FK of a hand (one compile per input shape instead of op-by-op dispatch)."""
    hand, _ = _loaded(spec)
    return jax.jit(lambda q: forward_kinematics(hand, q))


def _q_mid(hand):
    lo, hi, ref = (np.asarray(a) for a in (hand.joint_lower, hand.joint_upper, hand.joint_ref))
    return np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), ref)


def _q_random(hand, rng, n):
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    return lo + (hi - lo) * rng.random((n, hand.n_joints))


# --------------------------------------------------------------------------------------
# Primitive distances
# --------------------------------------------------------------------------------------


def test_segment_distance_matches_dense_sampling(rng):
    P = rng.normal(size=(40, 4, 3)) * 0.05
    P[0, 3] = P[0, 2]  # zero-length second segment
    P[1, 1] = P[1, 0]  # zero-length first segment
    P[2, 2:] = P[2, :2] + np.array([0.0, 0.01, 0.0])  # parallel, overlapping
    P[3, 3] = P[3, 2] + 2.0 * (P[3, 1] - P[3, 0])  # parallel, shifted
    d = np.asarray(_segment_distance(*(jnp.asarray(P[:, k]) for k in range(4))))
    d_np = _segment_distance(*(P[:, k] for k in range(4)), xp=np)
    # Reference: dense samples on the first segment, exact point-segment distance to the
    # second.
    s = np.linspace(0, 1, 4001)
    a = P[:, None, 0] + s[None, :, None] * (P[:, None, 1] - P[:, None, 0])  # (40, S, 3)
    d2 = (P[:, 3] - P[:, 2])[:, None]
    t = np.clip(((a - P[:, None, 2]) * d2).sum(-1) / np.maximum((d2 * d2).sum(-1), 1e-300),
                0, 1)
    brute = np.linalg.norm(a - (P[:, None, 2] + t[..., None] * d2), axis=-1).min(axis=1)
    np.testing.assert_allclose(d, brute, atol=1e-6, err_msg="segment distance")
    assert np.all(d <= brute + 1e-12), "closed form must not exceed a sampled distance"
    np.testing.assert_allclose(d, d_np, atol=1e-12, err_msg="jax vs numpy closed form")


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_segment_distance_gradient_matches_finite_differences(rng, dtype):
    """The gradient holds the closest-point parameters fixed (Danskin); it must still be
    the distance's derivative, interior and clamped closest points alike (random
    segments mostly clamp at least one end)."""
    P = rng.normal(size=(64, 4, 3)) * 0.05
    f = jax.jit(lambda P: _segment_distance(P[:, 0], P[:, 1], P[:, 2], P[:, 3]))
    g = np.asarray(jax.jit(jax.grad(lambda P: f(P).sum()))(jnp.asarray(P, dtype)))
    assert g.dtype == dtype and np.all(np.isfinite(g))
    h = 1e-6
    fd = np.zeros_like(P)
    for idx in np.ndindex(4, 3):
        dP = np.zeros_like(P)
        dP[(slice(None), *idx)] = h
        fd[(slice(None), *idx)] = (np.asarray(f(jnp.asarray(P + dP)))
                                   - np.asarray(f(jnp.asarray(P - dP)))) / (2 * h)
    tol = 1e-6 if dtype == jnp.float64 else 2e-3
    np.testing.assert_allclose(g, fd, atol=tol, err_msg="segment distance gradient")


@pytest.mark.parametrize("kind,size", [("sphere", [0.02]), ("capsule", [0.01, 0.03]),
                                       ("box", [0.01, 0.02, 0.03])])
def test_primitive_sdf_closed_forms(kind, size, rng):
    x = rng.normal(size=(200, 3)) * 0.04
    d = np.asarray(primitive_sdf(kind, size, x))
    np.testing.assert_allclose(d, _primitive_sdf_np(kind, np.array(size), x), atol=SDF_TOL)
    if kind == "sphere":
        np.testing.assert_allclose(d, np.linalg.norm(x, axis=1) - 0.02, atol=SDF_TOL)


def _assert_custom_jvp_matches(f, q, pts, name, plain):
    """f(q, pts) and its derivatives (jacrev, jacfwd in q; gradient in the points) with
    the custom-JVP function `_sdf.<name>` equal those with `plain` (autodiff) in its
    place; returns the custom ones."""
    from jaxgrasp.collision import _sdf

    def all_of():
        return (f(q, pts), jax.jacrev(f)(q, pts), jax.jacfwd(f)(q, pts),
                jax.grad(lambda p: f(q, p).sum())(pts))

    got = all_of()
    orig = getattr(_sdf, name)
    try:
        setattr(_sdf, name, plain)
        want = all_of()
    finally:
        setattr(_sdf, name, orig)
    assert np.abs(np.asarray(got[3])).sum() > 0
    for a, b, what in zip(got, want, ("value", "jacrev", "jacfwd", "d/dpoints")):
        np.testing.assert_allclose(a, b, atol=1e-12, err_msg=what)
    return got


def _probe_model(spec):
    """The hand MJCF plus a tiny world sphere (the probe point for mj_geomDistance)."""
    s = mujoco.MjSpec.from_file(resolve_hand_spec(spec))
    g = s.worldbody.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_SPHERE
    g.size = [1e-4, 0, 0]
    g.contype = 0
    g.conaffinity = 0
    g.name = "jaxgrasp_probe"
    return s.compile()


def test_hand_sdf_matches_mujoco_geom_distance(rng):
    """Built-in Allegro: boxes and capsules, exact; MuJoCo is the reference."""
    hand, geom = _loaded("allegro")
    m = _probe_model("allegro")
    d = mujoco.MjData(m)
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "jaxgrasp_probe")
    q = _q_random(hand, rng, 1)[0]
    d.qpos[:] = q
    T = _fk("allegro")(q)
    # Points near the surface of random geoms (inside and outside), plus random points.
    mujoco.mj_kinematics(m, d)
    gids = rng.choice(list(geom.geom_ids), 30)
    pts = d.geom_xpos[gids] + rng.normal(size=(30, 3)) * 0.012
    ours = np.asarray(hand_sdf(geom, T, pts))
    # Geom ids of the probe model (the world probe shifts them): match by name.
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in geom.geom_names]
    gids = [ids[geom.geom_ids.index(g)] for g in gids]
    n_out = n_in = 0
    mujoco.mj_kinematics(m, d)
    for k, x in enumerate(pts):
        d.geom_xpos[probe] = x  # a world geom: mj_kinematics does not move it
        ref = min(mujoco.mj_geomDistance(m, d, g, probe, 1.0, None) for g in ids) + 1e-4
        if ref > 0:
            n_out += 1
            assert abs(ours[k] - ref) < MJ_TOL, f"hand_sdf at point {k}: {ours[k]} vs {ref}"
        else:  # MuJoCo reports contact depth, not the SDF, for a probe inside a box
            n_in += 1
            assert ours[k] < 1e-4, f"hand_sdf at point {k} should be inside: {ours[k]}"
    assert n_out >= 5 and n_in >= 3, (n_out, n_in)


@pytest.mark.parametrize("spec", [MENAGERIE[1], MENAGERIE[2]])
def test_mesh_hulls_bound_the_mesh_and_match_mujoco(spec, rng):
    """Mesh geoms (Shadow's and LEAP's fingertips) are kept as their convex hull: the
    polytope of support planes contains every mesh vertex and touches it on each plane;
    the exact hull's surface lies close inside it (fingertips: 0.13-0.33 mm mean); its
    stored vertices are the polytope's corners; and against
    MuJoCo's own distance to the mesh geom (mj_geomDistance, which collides the mesh's
    hull), hand_sdf is a lower bound outside, within HULL_TOL of it 3 mm off the faces,
    and at most the exact hull's SDF inside."""
    from jaxgrasp.collision._samples import _hull_pool

    _needs(spec)
    hand, geom = _loaded(spec, "hull")
    assert geom.hull_body and all(k != "mesh->box" for k in geom.geom_kinds)
    m0 = mujoco.MjModel.from_xml_path(resolve_hand_spec(spec))
    N, off = np.asarray(geom.hull_normal), np.asarray(geom.hull_offset)
    np.testing.assert_allclose(np.linalg.norm(N, axis=-1), 1.0, atol=1e-12)
    for k, g in enumerate(geom.hull_geom):
        mid = int(m0.geom_dataid[g])
        a, n = int(m0.mesh_vertadr[mid]), int(m0.mesh_vertnum[mid])
        v = np.asarray(m0.mesh_vert[a:a + n], np.float64)
        s_v = v @ N[k].T - off[k]  # (n, F)
        assert s_v.max() < 1e-12, "a mesh vertex outside its polytope"
        np.testing.assert_allclose(s_v.max(axis=0), 0.0, atol=1e-12, err_msg="support planes")
        pts, _ = _hull_pool(v, 500)  # on the exact hull of the mesh
        gap = -(pts @ N[k].T - off[k]).max(axis=1)
        # hull_vert are the polytope's vertices: on the planes, inside all of them
        pv = np.asarray(geom.hull_vert[k]) @ N[k].T - off[k]
        assert pv.max() < 1e-9 and (np.abs(pv) < 1e-9).sum(axis=1).min() >= 3
        diameter = np.linalg.norm(v.max(0) - v.min(0))
        assert gap.min() > -1e-12, k
        # fingertips (~40 mm): at most 2.5 mm, 0.5 mm on average
        assert gap.max() < 0.06 * diameter and gap.mean() < 0.012 * diameter, (k, gap.max())
    # Against MuJoCo at a random posture, near the fingertip hulls.
    m = _probe_model(spec)
    d = mujoco.MjData(m)
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "jaxgrasp_probe")
    q = _q_random(hand, rng, 1)[0]
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    T = np.asarray(_fk(spec)(q))
    ids = {g: g + 1 for g in geom.hull_geom}  # the world probe comes first (unnamed geoms)
    assert int(m.geom_type[probe]) == int(mujoco.mjtGeom.mjGEOM_SPHERE) and probe < min(ids.values())
    for g, gp in ids.items():
        assert m.geom_dataid[gp] == m0.geom_dataid[g] and m.geom_type[gp] == m0.geom_type[g]
    body_geoms = {}  # every collision geom of a body (LEAP's tips are a mesh and boxes)
    for gid in geom.geom_ids:
        body_geoms.setdefault(int(m0.geom_bodyid[gid]) - 1, []).append(gid)
    n_out = n_in = 0
    for k, g in enumerate(geom.hull_geom[-4:]):
        kk = geom.hull_geom.index(g)
        Tbh = np.asarray(geom.hull_T[kk])
        Tw = T[geom.hull_body[kk]] @ Tbh
        pts, nrm = _hull_pool(np.asarray(geom.hull_vert[kk]), 12)
        for off_n in (-0.002, 0.003, 0.008):
            xh = pts + off_n * nrm  # hull frame
            x = xh @ Tw[:3, :3].T + Tw[:3, 3]  # world, for MuJoCo
            xb = xh @ Tbh[:3, :3].T + Tbh[:3, 3]  # body frame
            ours = _isolated_body_sdf(geom, geom.hull_body[kk], xb)
            exact = _exact_body_sdf_np(geom, geom.hull_body[kk], xb)
            for xi, oi, ei in zip(x, ours, exact):
                d.geom_xpos[probe] = xi
                ref = min(mujoco.mj_geomDistance(m, d, gb + 1, probe, 1.0, None)
                          for gb in body_geoms[geom.hull_body[kk]]) + 1e-4
                if off_n < 0:  # polytope SDF <= exact hull SDF (it bounds the hull)
                    n_in += ei < 0
                    assert oi <= ei + 1e-12, f"inside point of hull {kk}: {oi} vs {ei}"
                else:
                    n_out += 1
                    assert oi <= ref + 1e-6, f"not a lower bound: {oi} vs {ref}"
                    if off_n < 0.005:  # near the surface (farther out: only a bound)
                        assert oi > ref - HULL_TOL, f"too loose: {oi} vs {ref}"
    assert n_in > 20 and n_out > 40


@pytest.mark.parametrize("spec", [MENAGERIE[1], MENAGERIE[2]])
def test_hull_sdf_derivative_is_the_attaining_planes(spec, rng):
    """The custom JVP of the boxes-and-hulls minimum equals autodiff of the plain minimum
    over primitives and maximum over planes, forward and reverse, in the joints and the
    points (Shadow: 26 boxes and capsules, 6 mesh hulls; LEAP: tips of a mesh and boxes)."""
    from jaxgrasp.collision import _sdf

    _needs(spec)
    hand, geom = _loaded(spec, "hull")
    q = jnp.asarray(_q_random(hand, rng, 1)[0])
    T0 = np.asarray(_fk(spec)(q))  # (FK does not depend on the geometry)
    tips = np.stack([T0[b, :3, 3] for b in geom.hull_body[1:]])
    pts = jnp.asarray(np.repeat(tips, 20, 0) + rng.normal(size=(20 * len(tips), 3)) * 0.012)

    def f(q, p):
        return hand_sdf(geom, forward_kinematics(hand, q), p)

    def plain(Rt, x, h, r, N, off):  # autodiff of min over boxes and max over planes
        G = h.shape[0]
        rel = x[..., :, None, :] - Rt[..., None, :G, :, 3]
        xl = jnp.einsum("...gji,...pgj->...pgi", Rt[..., :G, :, :3], rel)
        d_b = _sdf._rounded_box_local(xl, _sdf._bcast(h, xl.shape), _sdf._bcast(r, xl.shape[:-1]))
        rel = x[..., :, None, :] - Rt[..., None, G:, :, 3]
        xl = jnp.einsum("...gji,...pgj->...pgi", Rt[..., G:, :, :3], rel)  # (P, H, 3)
        s = jnp.einsum("...phi,hfi->...phf", xl, N)
        d_h = jnp.max(s - _sdf._bcast(off, s.shape), axis=-1)
        return jnp.minimum(jnp.min(d_b, axis=-1), jnp.min(d_h, axis=-1))

    got = _assert_custom_jvp_matches(f, q, pts, "_mixed_union_sdf", plain)
    # float32: the same values to float32 rounding, finite gradients
    f32 = jax.jit(lambda q, p: hand_sdf(geom, forward_kinematics(hand, q), p))
    d32 = f32(jnp.asarray(q, jnp.float32), jnp.asarray(pts, jnp.float32))
    assert d32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(d32), np.asarray(got[0]), atol=F32_TOL)
    g32 = jax.grad(lambda q: f32(q, jnp.asarray(pts, jnp.float32)).sum())(jnp.asarray(q, jnp.float32))
    assert np.isfinite(np.asarray(g32)).all()


def test_mesh_option_bounding_by_default_or_hull():
    spec = MENAGERIE[1]
    _needs(spec)
    hand, g = _loaded(spec)
    assert not g.hull_body and any(k.startswith("mesh->b") for k in g.geom_kinds)
    gh = _loaded(spec, "hull")[1]
    assert len(gh.hull_body) == sum(k.startswith("mesh->") for k in g.geom_kinds)
    assert gh.n_primitives == g.n_primitives and gh.self_pairs == g.self_pairs
    with pytest.raises(ValueError, match="mesh must be"):
        hand_geometry(spec, hand, mesh="convex")


def test_hand_sdf_batched_equals_loop(rng):
    hand, geom = _loaded("allegro")
    q = _q_random(hand, rng, 6).reshape(2, 3, -1)
    T = np.asarray(_fk("allegro")(q))
    pts = rng.normal(size=(2, 3, 7, 3)) * 0.05 + T[..., :1, :3, 3]
    sdf = jax.jit(lambda T, p: hand_sdf(geom, T, p))
    sdist = jax.jit(lambda T: self_distances(geom, T))
    batched = np.asarray(sdf(T, pts))
    assert batched.shape == (2, 3, 7)
    sd = np.asarray(sdist(T))
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(batched[i, j], sdf(T[i, j], pts[i, j]),
                                       atol=1e-12, err_msg=f"hand_sdf batch ({i}, {j})")
            np.testing.assert_allclose(sd[i, j], sdist(T[i, j]), atol=1e-12,
                                       err_msg=f"self_distances batch ({i}, {j})")
    # Broadcasting: one posture, a batch of point sets.
    b2 = np.asarray(sdf(T[0, 0], pts[0]))
    np.testing.assert_allclose(b2[1], sdf(T[0, 0], pts[0, 1]), atol=1e-12)
    assert self_penetration(geom, T).shape == (2, 3)


@pytest.mark.parametrize("spec", ["allegro", MENAGERIE[2]])
def test_self_distances_match_numpy_pairs_and_stay_small(spec, rng):
    """Every pair's distance equals the NumPy closed form on world end points, and the
    traced program does not grow with the pair count: the LEAP hand has 2,746 pairs,
    written as 11,000 slices they made XLA compile for ten minutes."""
    _needs(spec)
    hand, geom = _loaded(spec)
    T = np.asarray(_fk(spec)(_q_random(hand, rng, 2)))
    d = np.asarray(jax.jit(lambda T: self_distances(geom, T))(T))
    a, b = np.asarray(geom.self_a), np.asarray(geom.self_b)
    rad = np.asarray(geom.self_radius)
    body = np.asarray(geom.self_body)
    for n in range(2):
        R, t = T[n, body, :3, :3], T[n, body, :3, 3]
        A, B = np.einsum("qij,qj->qi", R, a) + t, np.einsum("qij,qj->qi", R, b) + t
        i = np.array([p[0] for p in geom.self_pairs])
        j = np.array([p[1] for p in geom.self_pairs])
        ref = _segment_distance(A[i], B[i], A[j], B[j], np) - rad[i] - rad[j]
        np.testing.assert_allclose(d[n], ref, atol=1e-12)
    jaxpr = jax.make_jaxpr(jax.grad(lambda T: self_penetration(geom, T).sum()))(T)
    assert len(jaxpr.jaxpr.eqns) < 2000, (len(geom.self_pairs), len(jaxpr.jaxpr.eqns))


# The Shadow hand has all three primitive kinds (capsules, boxes, spheres).
@pytest.mark.parametrize("spec", ["allegro", "parallel_jaw", MENAGERIE[1]])
def test_hand_sdf_derivative_is_the_nearest_primitives(spec, rng):
    """hand_sdf's custom JVP (only the nearest primitive's derivative) equals autodiff of
    the plain minimum over primitives, forward and reverse, in the joints and points."""
    from jaxgrasp.collision import _sdf

    _needs(spec)
    hand, geom = _loaded(spec)
    q = jnp.asarray(_q_random(hand, rng, 1)[0])
    pts = jnp.asarray(rng.uniform(-0.12, 0.2, (120, 3)))

    def f(q, p):
        return hand_sdf(geom, forward_kinematics(hand, q), p)

    def plain(Rt, x, h, r):  # local coordinates R^T (x - t) of every point in every primitive
        rel = x[..., :, None, :] - Rt[..., None, :, :, 3]  # (P, G, 3)
        xl = jnp.einsum("...gji,...pgj->...pgi", Rt[..., :3], rel)
        d = _sdf._rounded_box_local(xl, _sdf._bcast(h, xl.shape), _sdf._bcast(r, xl.shape[:-1]))
        return jnp.min(d, axis=-1)

    _assert_custom_jvp_matches(f, q, pts, "_union_sdf", plain)


def test_gradients_finite_at_singular_points():
    hand, geom = _loaded("allegro")
    q = jnp.asarray(_q_mid(hand))
    T = _fk("allegro")(q)
    # On a capsule's axis (the fingertip capsule centre), at a box centre (the palm), and
    # on a surface (zero distance).
    Tc = np.asarray(T)[geom.capsule_body[0]] @ np.asarray(geom.capsule_T[0])
    Tb = np.asarray(T)[geom.box_body[0]] @ np.asarray(geom.box_T[0])
    surface = Tb[:3, 3] + Tb[:3, 0] * float(geom.box_size[0, 0])
    pts = jnp.asarray(np.stack([Tc[:3, 3], Tb[:3, 3], surface]))
    g_pts = jax.jit(jax.grad(lambda p: hand_sdf(geom, T, p).sum()))(pts)
    g_q = jax.jit(jax.grad(lambda q: hand_sdf(geom, forward_kinematics(hand, q), pts).sum()))(q)
    assert np.isfinite(np.asarray(g_pts)).all() and np.isfinite(np.asarray(g_q)).all()
    assert abs(float(hand_sdf(geom, T, pts[2:])[0])) < SDF_TOL
    # Self-penetration: at every pair coincident (all bodies at one pose: parallel and
    # coincident segments), and in a penetrating posture.
    T_same = jnp.broadcast_to(jnp.eye(4), (hand.n_bodies, 4, 4))
    g_T = jax.jit(jax.grad(lambda T: self_penetration(geom, T)))(T_same)
    assert np.isfinite(np.asarray(g_T)).all()
    assert float(self_penetration(geom, T_same)) > 0
    g_sq = jax.jit(jax.grad(lambda q: self_penetration(geom, forward_kinematics(hand, q),
                                                       smoothing=0.0)))(q)
    assert np.isfinite(np.asarray(g_sq)).all()


def test_self_penetration_gradient_matches_finite_differences(rng):
    hand, geom = _loaded("allegro")  # tip-tip pairs only (its contype/conaffinity)
    assert len(geom.self_pairs) == 6, "Allegro: fingertip capsules collide pairwise"
    qs = _q_random(hand, rng, 200)
    f = jax.jit(lambda q: self_penetration(geom, forward_kinematics(hand, q)))
    pen = np.asarray(f(qs))
    q = qs[int(np.argmax(pen))]
    assert pen.max() > 1e-3, "expected a posture with fingertips overlapping"
    g = np.asarray(jax.jit(jax.grad(f))(jnp.asarray(q)))
    e = np.eye(hand.n_joints) * 1e-6
    fd = (np.asarray(f(q[None] + e)) - np.asarray(f(q[None] - e))) / 2e-6
    np.testing.assert_allclose(g, fd, atol=1e-6, err_msg="self-penetration gradient")


def test_float32(rng):
    hand, geom = _loaded("allegro")
    q = _q_random(hand, rng, 3)
    pts = rng.normal(size=(3, 20, 3)) * 0.05

    @jax.jit
    def both(q, p):  # geometry cast to the inputs' dtype inside
        T = forward_kinematics(hand, q)
        return hand_sdf(geom, T, p), self_penetration(geom, T)

    d64, s64 = both(q, pts)
    d32, s32 = both(jnp.asarray(q, jnp.float32), jnp.asarray(pts, jnp.float32))
    assert d32.dtype == s32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(d32), np.asarray(d64), atol=F32_TOL)
    np.testing.assert_allclose(np.asarray(s32), np.asarray(s64), atol=F32_TOL)
    g32 = jax.jit(jax.grad(lambda p: both(jnp.asarray(q, jnp.float32), p)[0].sum()))(
        jnp.asarray(pts, jnp.float32))
    assert g32.dtype == jnp.float32 and np.isfinite(np.asarray(g32)).all()


# --------------------------------------------------------------------------------------
# Extraction and bad inputs
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("spec", HANDS)
def test_geometry_extraction(spec):
    _needs(spec)
    hand, geom = _loaded(spec)
    assert geom.n_primitives == len(geom.geom_ids) > 0
    assert all(0 <= b < hand.n_bodies for b in geom.capsule_body + geom.box_body)
    # Primitive geoms keep MuJoCo's pose: FK-placed centres match MuJoCo's geom_xpos.
    m = mujoco.MjModel.from_xml_path(resolve_hand_spec(spec))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    T = np.asarray(_fk(spec)(hand.joint_ref))
    for k, (g, b) in enumerate(zip(geom.box_geom, geom.box_body)):
        if geom.geom_kinds[geom.geom_ids.index(g)] == "box":
            c = T[b] @ np.asarray(geom.box_T[k])
            np.testing.assert_allclose(c[:3, 3], d.geom_xpos[g], atol=1e-9,
                                       err_msg=f"box geom {g} position")
    for i, j in geom.self_pairs:
        assert geom.self_body[i] != geom.self_body[j]


def test_no_collision_geoms_is_a_clear_error(tmp_path):
    path = tmp_path / "visual_only.xml"
    path.write_text("""<mujoco><worldbody><body name="palm">
      <geom type="box" size=".02 .02 .02" contype="0" conaffinity="0"/>
      <body name="f" pos="0 0 .03"><joint name="j" axis="0 1 0"/>
        <geom type="capsule" size=".01 .02" contype="0" conaffinity="0"/></body>
    </body></worldbody></mujoco>""")
    with pytest.raises(HandSpecError, match="no collision geoms.*contype"):
        hand_geometry(str(path))
    with pytest.raises(ValueError, match=r"\(\.\.\., 21, 4, 4\)"):
        hand_sdf(_loaded("allegro")[1], np.eye(4), np.zeros((1, 3)))


# --------------------------------------------------------------------------------------
# Surface samples and contact candidates
# --------------------------------------------------------------------------------------


def _exact_body_sdf_np(geom, body, x):
    """Exact SDF (inside and on the surface) of a body's primitives, mesh hulls as the
    convex hull of their polytope's vertices (SciPy's Qhull facets, independent of the
    planes jaxgrasp evaluates)."""
    from scipy.spatial import ConvexHull

    from jaxgrasp.collision._samples import _primitives

    d = np.full(len(x), np.inf)
    for kind, b, T, size in _primitives(geom):
        if b != body:
            continue
        xl = (x - T[:3, 3]) @ T[:3, :3]
        if kind == "hull":
            eq = ConvexHull(np.unique(size[2], axis=0)).equations  # n . x + c <= 0 inside
            val = (xl @ eq[:, :3].T + eq[:, 3]).max(axis=1)
        else:
            val = _primitive_sdf_np(kind, size, xl)
        d = np.minimum(d, val)
    return d


def _isolated_body_sdf(geom, body, x):
    """SDF to body's primitives alone: every other body moved 100 m away."""
    T = np.broadcast_to(np.eye(4), (geom.n_bodies, 4, 4)).copy()
    T[:, 0, 3] = 100.0
    T[body, 0, 3] = 0.0
    return np.asarray(hand_sdf(geom, T, x))


@pytest.mark.parametrize("spec,mesh", [(h, "bounding") for h in HANDS + MENAGERIE_LEFT]
                         + [(MENAGERIE[1], "hull"), (MENAGERIE[2], "hull")])
def test_contact_candidates(spec, mesh):
    _needs(spec)
    hand, geom = _loaded(spec, mesh)
    c = _cands(spec, mesh)
    P, N = np.asarray(c.points), np.asarray(c.normals)
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0, atol=1e-12, err_msg="unit normals")
    for b in set(c.body):
        sel = np.array(c.body) == b
        d = _exact_body_sdf_np(geom, b, P[sel])
        assert np.abs(d).max() < SDF_TOL, f"{hand.body_names[b]}: candidates off the surface"
        d_jax = _isolated_body_sdf(geom, b, P[sel])  # hand_sdf: the same surface
        assert np.abs(d_jax).max() < SDF_TOL, f"{hand.body_names[b]}: hand_sdf {d_jax}"
    # Every finger has candidates on its distal link (the body named after the finger or
    # a body welded to it), including tip-cap candidates.
    kind, finger = np.array(c.kind), np.array(c.finger)
    for f, name in enumerate(c.finger_names):
        fb = {c.body_names[b] for b, ff in zip(c.body, c.finger) if ff == f}
        assert name in fb, f"finger {name}: no candidates on its distal body"
        assert ((finger == f) & (kind == "tip")).any(), f"finger {name}: no tip candidates"
        assert ((finger == f) & (kind == "pad")).any(), f"finger {name}: no pad candidates"
    assert len(c.finger_names) >= 2
    # Normals face the palm side at the mid-range posture.
    Pw, Nw = (np.asarray(a) for a in candidates_world(c, _fk(spec)(_q_mid(hand))))
    palm_centre = Pw[kind == "palm"].mean(axis=0)
    facing = ((palm_centre - Pw) * Nw).sum(axis=1) > 0
    assert facing[kind == "pad"].mean() >= 0.8, f"{spec}: pads facing the palm {facing.mean()}"


def _clearance_oracle(spec, mesh, c, r):
    """Per candidate: MuJoCo's distance (mj_geomDistance) from a sphere of radius r
    touching the candidate from outside (centre p + r n, mid-range posture) to the
    collision geoms of the candidate's link, i.e. its body and the bodies welded to it.
    MuJoCo collides the real meshes, which lie inside jaxgrasp's bounding primitives
    and hull polytopes, so a sphere clear of jaxgrasp's shapes is clear of MuJoCo's."""
    from jaxgrasp.collision._candidates import _link_of

    hand, geom = _loaded(spec, mesh)
    s = mujoco.MjSpec.from_file(resolve_hand_spec(spec))
    g = s.worldbody.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_SPHERE
    g.size = [r, 0, 0]
    g.contype = g.conaffinity = 0
    g.name = "jaxgrasp_probe"
    m = s.compile()
    d = mujoco.MjData(m)
    probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "jaxgrasp_probe")
    q = _q_mid(hand)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    P, N = (np.asarray(a) for a in candidates_world(c, _fk(spec)(q)))
    link = _link_of(hand)
    # The probe is the world body's last geom: the hand's geoms after it shift by one.
    ids = [g + (g >= probe) for g in geom.geom_ids]
    body_of = {g: hand.body_names.index(m.body(m.geom_bodyid[g]).name) for g in ids}
    out = np.empty(len(P))
    for k, (p, n, b) in enumerate(zip(P, N, c.body)):
        d.geom_xpos[probe] = p + r * n  # a world geom: mj_kinematics does not move it
        out[k] = min(mujoco.mj_geomDistance(m, d, g, probe, 1.0, None)
                     for g in ids if link[body_of[g]] == link[b])
    return out


@pytest.mark.parametrize("spec,mesh", [("allegro", "bounding"),
                                       (MENAGERIE[0], "bounding"),
                                       (MENAGERIE[2], "bounding"),
                                       (MENAGERIE[2], "hull")])
def test_contact_clearance_keeps_candidates_an_object_can_reach(spec, mesh):
    """With clearance r, a sphere of radius r touching a kept candidate from outside
    overlaps no geom of the candidate's link by more than 0.5 mm (MuJoCo measures); the
    unfiltered candidates of these hands include some that fail this (so the filter
    has work to do), and every finger keeps pad and tip candidates."""
    _needs(spec)
    hand, geom = _loaded(spec, mesh)
    r, tol = 0.02, 5e-4
    before = contact_candidates(geom, hand, n_per_link=8, pool=200)
    after = contact_candidates(geom, hand, n_per_link=8, pool=200, clearance=r)
    d_before = _clearance_oracle(spec, mesh, before, r)
    d_after = _clearance_oracle(spec, mesh, after, r)
    assert (d_before < -tol - 1e-3).sum() >= 3, f"{spec}: nothing to filter"
    assert d_after.min() >= -tol - 1e-6, f"{spec}: blocked candidates {d_after.min()}"
    kind, finger = np.array(after.kind), np.array(after.finger)
    assert after.finger_names == before.finger_names
    for f, name in enumerate(after.finger_names):
        for k in ("pad", "tip"):
            assert ((finger == f) & (kind == k)).any(), f"finger {name}: no {k}"


@pytest.mark.parametrize("left", MENAGERIE_LEFT)
def test_mirrored_hands_get_the_candidates_of_their_right_hands(left):
    """Nothing in candidate generation knows which hand it sees: the left Menagerie
    hands get the same fingers and, finger for finger, as many candidates on the same
    links as the right hands they mirror (names compared without the Shadow's rh_/lh_
    prefixes). (Not a point-by-point mirror: the left MJCFs are not exact reflections.)"""
    right = left.replace("left_hand", "right_hand")
    _needs(left)

    def per_finger(spec):
        c = _cands(spec)
        strip = lambda s: s[3:] if s[:3] in ("rh_", "lh_") else s  # noqa: E731
        out = {}
        for f, name in enumerate(c.finger_names):
            links = [strip(c.body_names[b]) for b, ff in zip(c.body, c.finger) if ff == f]
            out[strip(name)] = sorted((lk, links.count(lk)) for lk in set(links))
        return out

    assert per_finger(left) == per_finger(right)


def test_a_wider_pad_cone_reaches_round_the_links():
    """pad_cos 0.2 (78 degrees) against 0.5 (60): every pad link keeps candidates, and
    their normals spread wider about the link's mean pad normal (they reach round the
    link's sides and edges, where flexed fingers often touch)."""
    hand, geom = _loaded("allegro")
    spread = {}
    for cos in (0.5, 0.2):
        c = contact_candidates(geom, hand, n_per_link=12, pool=400, pad_cos=cos)
        N, body, kind = np.asarray(c.normals), np.array(c.body), np.array(c.kind)
        out = {}
        for b in sorted(set(body[kind == "pad"])):
            n = N[(body == b) & (kind == "pad")]
            mean = n.mean(0) / np.linalg.norm(n.mean(0))
            out[b] = np.degrees(np.arccos(np.clip(n @ mean, -1, 1))).max()
        spread[cos] = out
    assert set(spread[0.2]) == set(spread[0.5]) and len(spread[0.5]) >= 8
    info = {hand.body_names[b]: (spread[0.5][b], spread[0.2][b]) for b in spread[0.5]}
    # Box links whose side faces stand at 90 degrees to the closing motion keep one face.
    assert all(spread[0.2][b] >= spread[0.5][b] - 1e-6 for b in spread[0.5]), info
    assert sum(spread[0.2][b] > spread[0.5][b] + 5.0 for b in spread[0.5]) >= len(spread[0.5]) / 3, info


def test_parallel_jaw_pads_face_each_other():
    hand, _ = _loaded("parallel_jaw")
    c = _cands("parallel_jaw")
    N = np.asarray(c.normals)
    for name, sign in (("left_finger", -1.0), ("right_finger", 1.0)):
        sel = (np.array(c.link_names) == name) & (np.array(c.kind) == "pad")
        np.testing.assert_allclose(N[sel, 1], sign, atol=1e-12, err_msg=f"{name} pad normal")


def test_candidates_world_batched_and_user_candidates(tmp_path, rng):
    hand, geom = _loaded("allegro")
    c = _cands("allegro")
    q = _q_random(hand, rng, 4).reshape(2, 2, -1)
    T = _fk("allegro")(q)
    P, N = candidates_world(c, T)
    assert P.shape == N.shape == (2, 2, len(c), 3)
    np.testing.assert_allclose(P[1, 0], candidates_world(c, T[1, 0])[0], atol=1e-12)
    # World candidates sit on the world hand surface (or inside a neighbouring link
    # where flexed links overlap), never outside it.
    sd = np.asarray(hand_sdf(geom, T, P))
    assert sd.max() < SDF_TOL and np.median(np.abs(sd)) < SDF_TOL
    path = tmp_path / "cands.json"
    save_contact_candidates(c, path)
    c2 = load_contact_candidates(path, hand)
    np.testing.assert_allclose(c2.points, c.points, atol=0)
    assert c2.link_names == c.link_names
    u = contact_candidates_from_arrays(hand, ["ff_tip"], [[0.012, 0, 0]], [[2.0, 0, 0]])
    np.testing.assert_allclose(u.normals, [[1.0, 0, 0]])
    with pytest.raises(KeyError, match="unknown body"):
        contact_candidates_from_arrays(hand, ["nope"], [[0, 0, 0]], [[1, 0, 0]])
    bad = tmp_path / "bad.json"
    bad.write_text('{"bodies": ["ff_tip"]}')
    with pytest.raises(ValueError, match="missing"):
        load_contact_candidates(bad, hand)


def test_hand_core_points_measure_penetration():
    """Cores are exact for capsules (and the middle of box faces, plus box edges at
    radius 0): a plane pushed into a capsule link by d is seen as depth d."""
    from jaxgrasp.collision import hand_core_points

    hand, geom = _loaded("allegro")
    cores = hand_core_points(geom, 0.006)
    P, r = np.asarray(cores.points), np.asarray(cores.radius)
    assert len(cores) == len(r) and r.min() >= 0 and (r > 0).any()
    # every core ball lies inside its body's primitives: sdf(point) <= -radius + tol
    for b in set(cores.body):
        sel = np.array(cores.body) == b
        assert (_isolated_body_sdf(geom, b, P[sel]) <= -r[sel] + 1e-9).all()
    # a capsule link: the plane x = -(r - d) in the capsule frame cuts it d deep; the
    # cores' depth max(r - sdf_plane) equals d to rounding
    k = 0
    Tc = np.asarray(geom.capsule_T[k], np.float64)
    rad, half = np.asarray(geom.capsule_size[k], np.float64)
    sel = np.array(cores.body) == geom.capsule_body[k]
    local = (P[sel] - Tc[:3, 3]) @ Tc[:3, :3]
    on_axis = np.linalg.norm(local[:, :2], axis=1) < 1e-9
    for d in (0.0005, 0.002):
        sdf_plane = local[on_axis, 0] + (rad - d)
        np.testing.assert_allclose((r[sel][on_axis] - sdf_plane).max(), d, atol=1e-12)
    with pytest.raises(ValueError, match="spacing"):
        hand_core_points(geom, 0.0)


@pytest.mark.parametrize("spec,mesh", [("allegro", "bounding"), (MENAGERIE[1], "hull")])
def test_hand_surface_points(spec, mesh):
    _needs(spec)
    hand, geom = _loaded(spec, mesh)
    s = hand_surface_points(geom, 8)
    assert len(s) > 8 * 10
    P = np.asarray(s.points)
    for b in set(s.body):
        sel = np.array(s.body) == b
        assert np.abs(_exact_body_sdf_np(geom, b, P[sel])).max() < SDF_TOL
    Pw, _ = candidates_world(s, _fk(spec)(hand.joint_ref))
    assert Pw.shape == (len(s), 3)
