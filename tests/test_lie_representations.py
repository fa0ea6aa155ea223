"""jaxgrasp.lie: Euler angles, axis-angle, twists and screws, velocities, wrenches,
batch shapes and dtype preservation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jaxgrasp.lie as _lie

TOL64 = 1e-12


class _Jitted:
    """``L.f`` is ``jax.jit(jaxgrasp.lie.f)``, cached: compiling each function once per
    shape is several times cheaper on the 2-core CI machine than op-by-op dispatch."""

    def __init__(self, module, eager=()):
        self._module, self._eager, self._cache = module, eager, {}

    def __getattr__(self, name):
        obj = getattr(self._module, name)
        if not callable(obj) or isinstance(obj, type) or name in self._eager:
            return obj
        if name not in self._cache:
            self._cache[name] = jax.jit(obj)
        return self._cache[name]


# reciprocal_complement reads the numerical rank of a concrete S: not jitted here.
L = _Jitted(_lie, eager=("reciprocal_complement",))
PI = np.pi
BATCH_SHAPES = [(), (1,), (3, 1, 2, 1)]


def unit(rng, n):
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_T(rng, n):
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=rng.integers(1 << 30)).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


# --------------------------------------------------------------------------- Euler


def test_euler_zyz_against_scipy(rng):
    e = rng.uniform(-PI, PI, size=(16, 3))
    e[:, 1] = np.abs(e[:, 1])
    R = np.asarray(L.euler_zyz_to_matrix(e))
    np.testing.assert_allclose(R, Rotation.from_euler("ZYZ", e).as_matrix(), atol=TOL64)
    np.testing.assert_allclose(L.matrix_to_euler_zyz(R), e, atol=1e-10)
    a, b, c = e.T
    np.testing.assert_allclose(L.euler_zyz_to_matrix(a, b, c), R, atol=0)


def test_rpy_against_scipy(rng):
    e = rng.uniform(-PI, PI, size=(16, 3))
    e[:, 1] *= 0.5
    R = np.asarray(L.rpy_to_matrix(e))
    # Fixed axes x, y, z = SciPy extrinsic "xyz" = intrinsic "ZYX" with (yaw, pitch,
    # roll).
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", e).as_matrix(), atol=TOL64)
    np.testing.assert_allclose(
        R, Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix(), atol=TOL64
    )
    np.testing.assert_allclose(L.matrix_to_rpy(R), e, atol=1e-10)
    np.testing.assert_allclose(L.rpy_to_matrix(*e.T), R, atol=0)


@pytest.mark.parametrize("dt", [jnp.float64, jnp.float32])
def test_euler_singularities_defined_and_reproduce_R(dt):
    tol = 1e-12 if dt == jnp.float64 else 2e-6
    a, c = 0.3, 0.5
    # ZYZ at and next to b = 0 and b = pi.
    for b in (0.0, 1e-12, 1e-9, 1e-5, PI, PI - 1e-9, PI - 1e-5):
        R = L.euler_zyz_to_matrix(jnp.asarray([a, b, c], dt))
        out = L.matrix_to_euler_zyz(R)
        assert out.dtype == dt
        np.testing.assert_allclose(
            L.euler_zyz_to_matrix(out), R, atol=tol, err_msg=str(b)
        )
    out = np.asarray(
        L.matrix_to_euler_zyz(
            jnp.asarray(L.euler_zyz_to_matrix(jnp.asarray([a, 0.0, c])))
        )
    )
    np.testing.assert_allclose(out, [a + c, 0, 0], atol=TOL64)  # all rotation into a
    out = np.asarray(
        L.matrix_to_euler_zyz(L.euler_zyz_to_matrix(jnp.asarray([a, PI, c])))
    )
    np.testing.assert_allclose(out, [a - c, PI, 0], atol=TOL64)
    # RPY at and next to pitch = +-pi/2.
    for p in (PI / 2, PI / 2 - 1e-9, PI / 2 - 1e-5, -PI / 2, -PI / 2 + 1e-9):
        R = L.rpy_to_matrix(jnp.asarray([a, p, c], dt))
        out = L.matrix_to_rpy(R)
        np.testing.assert_allclose(L.rpy_to_matrix(out), R, atol=tol, err_msg=str(p))
    out = np.asarray(L.matrix_to_rpy(L.rpy_to_matrix(jnp.asarray([a, PI / 2, c]))))
    np.testing.assert_allclose(out, [a - c, PI / 2, 0], atol=TOL64)
    out = np.asarray(L.matrix_to_rpy(L.rpy_to_matrix(jnp.asarray([a, -PI / 2, c]))))
    np.testing.assert_allclose(out, [a + c, -PI / 2, 0], atol=TOL64)
    # Identity: all zeros, finite derivatives.
    np.testing.assert_array_equal(
        L.matrix_to_euler_zyz(jnp.eye(3, dtype=dt)), np.zeros(3)
    )
    for f in (L.matrix_to_euler_zyz, L.matrix_to_rpy):
        assert np.all(np.isfinite(jax.jacrev(f)(jnp.eye(3, dtype=dt))))


def test_axis_angle(rng):
    w = unit(rng, 8) * rng.uniform(0, PI, size=(8, 1))
    R = Rotation.from_rotvec(w).as_matrix()
    axis, angle = L.matrix_to_axis_angle(R)
    np.testing.assert_allclose(angle, np.linalg.norm(w, axis=-1), atol=1e-10)
    np.testing.assert_allclose(
        np.asarray(axis) * np.asarray(angle)[:, None], w, atol=1e-10
    )
    np.testing.assert_allclose(L.axis_angle_to_matrix(3 * axis, angle), R, atol=TOL64)
    axis0, angle0 = L.matrix_to_axis_angle(jnp.eye(3))
    np.testing.assert_array_equal(axis0, [0.0, 0, 1])
    assert angle0 == 0
    axis_pi, angle_pi = L.matrix_to_axis_angle(
        Rotation.from_rotvec([0, 0, PI]).as_matrix()
    )
    np.testing.assert_allclose(np.abs(axis_pi), [0, 0, 1], atol=TOL64)
    np.testing.assert_allclose(angle_pi, PI, atol=TOL64)
    assert np.all(
        np.isfinite(jax.jacrev(lambda x: L.matrix_to_axis_angle(x)[0])(jnp.eye(3)))
    )


# ------------------------------------------------------------------ twists and screws


def test_revolute_and_prismatic_twists(rng):
    w, q = unit(rng, 4), rng.normal(size=(4, 3))
    xi = np.asarray(L.revolute_twist(w, q))
    np.testing.assert_allclose(xi[:, :3], -np.cross(w, q), atol=0)
    T = L.se3_exp(xi * 0.7)
    np.testing.assert_allclose(
        L.se3_apply(T, q), q, atol=TOL64
    )  # axis points are fixed
    np.testing.assert_allclose(L.se3_apply(T, q + 2 * w), q + 2 * w, atol=TOL64)
    v = rng.normal(size=(4, 3))
    Tp = np.asarray(L.se3_exp(L.prismatic_twist(v)))
    np.testing.assert_allclose(Tp[:, :3, :3], np.tile(np.eye(3), (4, 1, 1)), atol=0)
    np.testing.assert_allclose(Tp[:, :3, 3], v, atol=TOL64)


def test_screw_round_trip_and_chasles(rng):
    xi = rng.normal(size=(6, 6))
    s = L.twist_to_screw(xi)
    assert isinstance(s, L.Screw)
    np.testing.assert_allclose(L.screw_to_twist(s), xi, atol=1e-12)
    w, v = xi[:, 3:], xi[:, :3]
    np.testing.assert_allclose(
        s.pitch, np.sum(w * v, -1) / np.sum(w * w, -1), atol=TOL64
    )
    np.testing.assert_allclose(s.magnitude, np.linalg.norm(w, axis=-1), atol=TOL64)
    # Chasles: the motion is a rotation by M about the axis plus h M along it, and a
    # point of the axis moves along the axis only.
    T = np.asarray(L.se3_exp(xi))
    moved = np.asarray(L.se3_apply(T, s.point))
    shift = np.asarray(s.pitch * s.magnitude)[:, None] * np.asarray(s.direction)
    np.testing.assert_allclose(moved, np.asarray(s.point) + shift, atol=1e-10)
    # Pytree: jit and tree_map work.
    s2 = jax.jit(L.twist_to_screw)(xi)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, atol=1e-14), s, s2
    )


def test_screw_pure_translation_and_zero():
    xi = jnp.asarray([[0.0, 3.0, 4.0, 0, 0, 0], [0, 0, 0, 0, 0, 0]])
    s = L.twist_to_screw(xi)
    assert np.all(np.isinf(s.pitch))
    np.testing.assert_allclose(s.direction, [[0, 0.6, 0.8], [0, 0, 1]], atol=TOL64)
    np.testing.assert_allclose(s.point, 0.0, atol=0)
    np.testing.assert_allclose(s.magnitude, [5.0, 0.0], atol=TOL64)
    np.testing.assert_allclose(L.screw_to_twist(s), xi, atol=TOL64)
    for leaf in jax.tree_util.tree_leaves(jax.jacrev(L.twist_to_screw)(xi)):
        assert np.all(np.isfinite(leaf))
    assert np.all(np.isfinite(jax.jacrev(L.screw_to_twist)(s).pitch))


# ------------------------------------------------------------------------ velocities


def test_velocities_and_composition(rng):
    xi_ab, xi_bc = rng.normal(size=(2, 6)), rng.normal(size=(2, 6))
    T0_ab, T0_bc = rand_T(rng, 2), rand_T(rng, 2)

    def T_ab(t):
        return L.se3_compose(L.se3_exp(t * xi_ab), T0_ab)

    def T_bc(t):
        return L.se3_compose(T0_bc, L.se3_exp(t * xi_bc))

    t0 = jnp.asarray(0.4)
    tab, dtab = jax.jvp(T_ab, (t0,), (jnp.ones(()),))
    tbc, dtbc = jax.jvp(T_bc, (t0,), (jnp.ones(()),))
    Vs_ab, Vb_ab = L.spatial_velocity(tab, dtab), L.body_velocity(tab, dtab)
    np.testing.assert_allclose(Vs_ab, xi_ab, atol=1e-12)  # d/dt exp(t xi) T0 = xi^ T
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", L.adjoint(tab), Vb_ab), Vs_ab, atol=1e-12
    )
    Vb_bc = L.body_velocity(tbc, dtbc)
    np.testing.assert_allclose(Vb_bc, xi_bc, atol=1e-12)
    Vs_bc = L.spatial_velocity(tbc, dtbc)
    tac, dtac = jax.jvp(
        lambda t: L.se3_compose(T_ab(t), T_bc(t)), (t0,), (jnp.ones(()),)
    )
    np.testing.assert_allclose(
        L.compose_spatial_velocity(tab, Vs_ab, Vs_bc),
        L.spatial_velocity(tac, dtac),
        atol=1e-11,
    )
    np.testing.assert_allclose(
        L.compose_body_velocity(tbc, Vb_ab, Vb_bc),
        L.body_velocity(tac, dtac),
        atol=1e-11,
    )
    # V^b_ab = -V^s_ba.
    tba, dtba = jax.jvp(lambda t: L.se3_inverse(T_ab(t)), (t0,), (jnp.ones(()),))
    np.testing.assert_allclose(
        Vb_ab, -np.asarray(L.spatial_velocity(tba, dtba)), atol=1e-11
    )


# -------------------------------------------------------------------------- wrenches


def test_wrench_transform_preserves_power(rng):
    T_ba = rand_T(rng, 5)
    F_b, V_a = rng.normal(size=(5, 6)), rng.normal(size=(5, 6))
    V_b = np.einsum(
        "nij,nj->ni", L.adjoint(T_ba), V_a
    )  # twist from A- to B-coordinates
    F_a = L.wrench_transform(T_ba, F_b)
    np.testing.assert_allclose(L.power(F_a, V_a), L.power(F_b, V_b), atol=1e-12)
    # Explicit form: force rotated, moment about A's origin.
    R, p = T_ba[:, :3, :3], T_ba[:, :3, 3]
    f_a = np.einsum("nji,nj->ni", R, F_b[:, :3])
    tau_a = np.einsum("nji,nj->ni", R, F_b[:, 3:] - np.cross(p, F_b[:, :3]))
    np.testing.assert_allclose(F_a, np.concatenate([f_a, tau_a], -1), atol=1e-12)


def test_reciprocal_complement(rng):
    S = rng.normal(size=(6, 2))
    C = np.asarray(L.reciprocal_complement(S))
    assert C.shape == (6, 4)
    np.testing.assert_allclose(C.T @ S, 0.0, atol=1e-12)  # F . V = 0 for all pairs
    np.testing.assert_allclose(C.T @ C, np.eye(4), atol=1e-12)
    # Rank-deficient input: a repeated column.
    S3 = np.concatenate([S, S[:, :1]], axis=1)
    assert L.reciprocal_complement(S3).shape == (6, 4)
    # Under jit the rank is static (assumed full unless given).
    assert jax.jit(_lie.reciprocal_complement)(S).shape == (6, 4)
    assert jax.jit(_lie.reciprocal_complement, static_argnames="rank")(
        S3, rank=2
    ).shape == (6, 4)
    # A revolute joint's twist: the reciprocal wrenches include every force through the
    # axis.
    xi = np.asarray(
        L.revolute_twist(jnp.asarray([0.0, 0, 1]), jnp.asarray([1.0, 0, 0]))
    )
    C1 = np.asarray(L.reciprocal_complement(xi[:, None]))
    F = np.asarray(
        [0.0, 1.0, 0, 0, 0, 1.0]
    )  # force along y through (1, 0, 0): tau = p x f
    np.testing.assert_allclose(C1 @ (C1.T @ F), F, atol=1e-12)
    assert L.reciprocal_complement(rng.normal(size=(3, 6, 1))).shape == (3, 6, 5)


# ------------------------------------------------------------- batching and dtypes

_BATCH_FUNCS = {
    # name: (function, core ndims of each argument, sampler)
    "so3_exp": (L.so3_exp, (1,), lambda r, b: (r.normal(size=b + (3,)),)),
    "so3_log": (L.so3_log, (2,), lambda r, b: (L.so3_exp(r.normal(size=b + (3,))),)),
    "se3_exp": (L.se3_exp, (1,), lambda r, b: (r.normal(size=b + (6,)),)),
    "se3_log": (L.se3_log, (2,), lambda r, b: (L.se3_exp(r.normal(size=b + (6,))),)),
    "adjoint": (L.adjoint, (2,), lambda r, b: (L.se3_exp(r.normal(size=b + (6,))),)),
    "quat_from_matrix": (
        L.quat_from_matrix,
        (2,),
        lambda r, b: (L.so3_exp(r.normal(size=b + (3,))),),
    ),
    "quat_slerp": (
        L.quat_slerp,
        (1, 1, 0),
        lambda r, b: (
            L.quat_exp(r.normal(size=b + (3,))),
            L.quat_exp(r.normal(size=b + (3,))),
            r.uniform(size=b),
        ),
    ),
    "matrix_to_euler_zyz": (
        L.matrix_to_euler_zyz,
        (2,),
        lambda r, b: (L.so3_exp(r.normal(size=b + (3,))),),
    ),
    "se3_apply": (
        L.se3_apply,
        (2, 1),
        lambda r, b: (L.se3_exp(r.normal(size=b + (6,))), r.normal(size=b + (3,))),
    ),
    "wrench_transform": (
        L.wrench_transform,
        (2, 1),
        lambda r, b: (L.se3_exp(r.normal(size=b + (6,))), r.normal(size=b + (6,))),
    ),
}


@pytest.mark.parametrize("batch", BATCH_SHAPES, ids=str)
def test_batched_equals_loop(batch, rng):
    for name, (f, _, sample) in _BATCH_FUNCS.items():
        args = [np.asarray(a) for a in sample(rng, batch)]
        out = np.asarray(f(*args))
        for idx in np.ndindex(*batch):
            single = np.asarray(f(*(a[idx] for a in args)))
            np.testing.assert_allclose(out[idx], single, atol=1e-13, err_msg=name)
        assert out.dtype == np.float64, name
        if batch == BATCH_SHAPES[-1]:  # one extra compile per function, not three
            res = f(*(jnp.asarray(a, jnp.float32) for a in args))
            assert res.dtype == jnp.float32, name
            assert res.shape == out.shape, name


def test_leading_axes_broadcast(rng):
    T = np.asarray(L.se3_exp(rng.normal(size=(3, 1, 6))))
    p = rng.normal(size=(4, 3))
    out = np.asarray(L.se3_apply(T, p))
    assert out.shape == (3, 4, 3)
    np.testing.assert_allclose(
        out[2, 1], np.asarray(L.se3_apply(T[2, 0], p[1])), atol=1e-14
    )
    q0 = L.quat_exp(rng.normal(size=(2, 1, 3)))
    assert L.quat_slerp(
        q0, L.quat_exp(rng.normal(size=(5, 3))), rng.uniform(size=(5,))
    ).shape == (2, 5, 4)
    assert L.se3_compose(T, np.eye(4)).shape == (3, 1, 4, 4)
    assert L.compose_spatial_velocity(T, np.zeros(6), np.ones((7, 1, 1, 6))).shape == (
        7,
        3,
        1,
        6,
    )
    assert L.power(np.ones((2, 6)), np.ones(6)).shape == (2,)
    assert L.make_transform(np.eye(3), np.zeros((5, 3))).shape == (5, 4, 4)


def test_jit_and_vmap(rng):
    xi = jnp.asarray(rng.normal(size=(4, 6)))
    f = jax.jit(lambda x: L.se3_log(L.se3_exp(x)))
    np.testing.assert_allclose(
        f(xi), jax.vmap(lambda x: L.se3_log(L.se3_exp(x)))(xi), atol=1e-12
    )
