"""Core tests of jaxgrasp.lie: SO(3), SE(3), quaternions; numerics and derivatives.

Representations (Euler, axis-angle), screws, velocities, wrenches and batching are in
test_lie_representations.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from jax.test_util import check_grads
from scipy.spatial.transform import Rotation, Slerp

import jaxgrasp.lie as _lie
from jaxgrasp.lie import _numerics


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
# The derivative tests call the raw functions (``_lie``): check_grads transforms them
# many ways, and op-by-op dispatch shares its compiled kernels across those transforms.
L = _Jitted(_lie)

# Named tolerances.
TOL64 = 1e-12  # float64 identities and oracle comparisons
TOL32_REL = 1e-6  # float32 vs float64, relative (the bound)
SMALL_THETAS = (1e-8, 1e-6, 1e-4, 3e-3, 1e-2, 0.1)
PI = np.pi


def unit(rng, n=None):
    v = rng.normal(size=(3,) if n is None else (n, 3))
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rand_T(rng, n, angle=None):
    w = unit(rng, n) * (rng.uniform(0, PI, size=(n, 1)) if angle is None else angle)
    R = Rotation.from_rotvec(w).as_matrix()
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = rng.normal(size=(n, 3))
    return T


def relerr(a, b):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


# --------------------------------------------------------------------------- numerics


def test_thresholds_cover_all_float_dtypes():
    for dt in (jnp.float16, jnp.bfloat16, jnp.float32, jnp.float64):
        assert 0 < _numerics.small_angle_sq(dt) <= 1
        assert 0 < _numerics.small_half_tan_sq(dt) <= 0.1
        assert 0 < _numerics.euler_singular(dt) < 0.1


@pytest.mark.parametrize("dt", [jnp.float16, jnp.bfloat16, jnp.float32])
def test_low_precision_dtypes_preserved_and_finite(dt):
    w = jnp.asarray([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [PI, 0.0, 0.0]], dtype=dt)
    xi = jnp.concatenate([w, w[::-1]], axis=-1)

    @jax.jit  # one compile per dtype for all the functions
    def all_outputs(w, xi):
        return {
            "so3_exp": _lie.so3_exp(w),
            "so3_log": _lie.so3_log(_lie.so3_exp(w)),
            "jl": _lie.so3_left_jacobian(w),
            "jlinv": _lie.so3_left_jacobian_inverse(w),
            "se3_exp": _lie.se3_exp(xi),
            "se3_log": _lie.se3_log(_lie.se3_exp(xi)),
            "quat": _lie.quat_exp(w),
            "quat_log": _lie.quat_log(_lie.quat_exp(w)),
            "slerp": _lie.quat_slerp(
                _lie.quat_exp(w), _lie.quat_exp(w[::-1]), jnp.asarray(0.5, dt)
            ),
            "qfm": _lie.quat_from_matrix(_lie.so3_exp(w)),
            "euler": _lie.matrix_to_euler_zyz(_lie.so3_exp(w)),
            "rpy": _lie.matrix_to_rpy(_lie.so3_exp(w)),
            "screw": _lie.screw_to_twist(_lie.twist_to_screw(xi)),
        }

    outs = all_outputs(w, xi)
    for name, out in outs.items():
        assert out.dtype == dt, name
        assert np.all(np.isfinite(np.asarray(out, np.float32))), name
    w64 = np.asarray(w, np.float64)
    tol = {jnp.float16: 3e-3, jnp.bfloat16: 3e-2, jnp.float32: 1e-6}[dt]
    np.testing.assert_allclose(
        np.asarray(outs["so3_exp"], np.float64),
        Rotation.from_rotvec(w64).as_matrix(),
        atol=tol,
    )


def test_safe_norm_gradient_at_zero():
    g = jax.grad(lambda x: L.safe_norm(x))(jnp.zeros(3))
    assert np.all(g == 0)
    h = jax.hessian(lambda x: L.safe_norm(x))(jnp.zeros(3))
    assert np.all(np.isfinite(h))


@pytest.mark.parametrize("dtype, tol", [(jnp.float32, 6e-7), (jnp.float64, 3e-15)])
def test_sin_1mcos_matches_libm(dtype, tol):
    """The polynomial (sin x, 1 - cos x) of the kinematics against numpy in float64,
    from tiny to large angles (1 - cos also relatively at small angles, where the
    naive form cancels), with NaN for non-finite input."""
    rng = np.random.default_rng(3)
    x = np.concatenate(
        [rng.uniform(-r, r, 4000) for r in (1e-6, 1e-2, np.pi, 20.0)]
        + [np.array([0.0, np.pi, -np.pi, np.pi / 2, 2 * np.pi, -7.5 * np.pi])]
    ).astype(dtype)
    s, v = jax.jit(_numerics.sin_1mcos)(jnp.asarray(x))
    assert s.dtype == v.dtype == dtype
    x64 = x.astype(np.float64)
    v_ref = 2.0 * np.sin(0.5 * x64) ** 2
    np.testing.assert_allclose(np.asarray(s, np.float64), np.sin(x64), rtol=0, atol=tol)
    np.testing.assert_allclose(np.asarray(v, np.float64), v_ref, rtol=0, atol=tol)
    small = np.abs(x64) < 1e-2
    np.testing.assert_allclose(np.asarray(v, np.float64)[small], v_ref[small], rtol=10 * tol)
    bad = _numerics.sin_1mcos(jnp.array([np.nan, np.inf, -np.inf], dtype))
    assert np.all(np.isnan(np.asarray(bad)))


@pytest.mark.parametrize("x0", [0.0, 1e-9, np.pi, -2.5, 40.0])
def test_sin_1mcos_gradients_are_exact(x0):
    f = lambda x: jnp.stack(_numerics.sin_1mcos(x))  # noqa: E731
    check_grads(f, (jnp.float64(x0),), order=2, modes=("fwd", "rev"))
    d1 = jax.jacfwd(f)(jnp.float64(x0))
    d2 = jax.jacfwd(jax.jacfwd(f))(jnp.float64(x0))
    np.testing.assert_allclose(d1, [np.cos(x0), np.sin(x0)], atol=1e-15)
    np.testing.assert_allclose(d2, [-np.sin(x0), np.cos(x0)], atol=1e-15)


# ------------------------------------------------------- float32 vs float64 (issue)

# Functions whose float32 output must be within 1e-6 relative of float64. Each maps a
# rotation vector ``w`` (angle theta) and a fixed ``v`` to the quantity compared; inputs
# are rounded to float32 first and the float64 reference is computed from the same
# rounded inputs, so only the function's own error is measured.
F32_CASES = {
    "so3_exp": lambda w, v: L.so3_exp(w),
    "so3_exp_skew": lambda w, v: L.vee(L.so3_exp(w)),
    "so3_log": lambda w, v: L.so3_log(L.so3_exp(w.astype(jnp.float64)).astype(w.dtype)),
    "so3_left_jacobian": lambda w, v: L.so3_left_jacobian(w),
    "so3_left_jacobian_inverse": lambda w, v: L.so3_left_jacobian_inverse(w),
    "se3_exp_translation": lambda w, v: L.se3_exp(jnp.concatenate([v, w]))[:3, 3],
    "se3_exp": lambda w, v: L.se3_exp(jnp.concatenate([v, w])),
    "se3_log": lambda w, v: L.se3_log(
        L.se3_exp(jnp.concatenate([v, w]).astype(jnp.float64)).astype(w.dtype)
    ),
    "quat_exp": lambda w, v: L.quat_exp(w),
    "quat_exp_vector": lambda w, v: L.quat_exp(w)[1:],
    "quat_log": lambda w, v: L.quat_log(
        L.quat_exp(w.astype(jnp.float64)).astype(w.dtype)
    ),
}


def test_float32_matches_float64_at_small_angles(rng):
    axis = unit(rng)
    v = np.asarray([0.3, -1.2, 0.7])
    run_all = jax.jit(lambda w, v: {k: f(w, v) for k, f in F32_CASES.items()})
    worst = {}
    for theta in SMALL_THETAS:
        w32 = jnp.asarray(axis * theta, jnp.float32)
        v32 = jnp.asarray(v, jnp.float32)
        out = run_all(w32, v32)
        ref = run_all(w32.astype(jnp.float64), v32.astype(jnp.float64))
        for name in F32_CASES:
            assert out[name].dtype == jnp.float32, name
            worst[name] = max(worst.get(name, 0.0), relerr(out[name], ref[name]))
    bad = {k: e for k, e in worst.items() if not e < TOL32_REL}
    assert not bad, f"float32 relative errors above {TOL32_REL}: {bad}"


def test_float64_exp_matches_matrix_exponential():
    """The float64 branches (series and closed form) against scipy.linalg.expm."""
    rng = np.random.default_rng(1)
    axis, v = unit(rng), rng.normal(size=3)
    for theta in SMALL_THETAS + (0.5, 2.0, PI - 1e-6, PI, 4.0):
        xi = np.concatenate([v, axis * theta])
        ref = scipy.linalg.expm(np.asarray(L.hat6(xi)))
        np.testing.assert_allclose(L.se3_exp(xi), ref, atol=1e-14, rtol=1e-13)
        # The translation relative to its own size (the part jaxlie gets wrong).
        p = np.asarray(L.se3_exp(xi))[:3, 3]
        assert relerr(p, ref[:3, 3]) < 1e-13, theta


# --------------------------------------------------------------------------- oracles


def test_so3_against_scipy(rng):
    w = unit(rng, 8) * rng.uniform(0, PI, size=(8, 1))
    R = np.asarray(L.so3_exp(w))
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=TOL64)
    np.testing.assert_allclose(L.so3_log(R), w, atol=1e-10)
    np.testing.assert_allclose(
        L.rodrigues(
            w / np.linalg.norm(w, axis=-1, keepdims=True), np.linalg.norm(w, axis=-1)
        ),
        R,
        atol=TOL64,
    )
    np.testing.assert_allclose(L.hat(w) @ w[..., None], 0.0, atol=TOL64)
    np.testing.assert_allclose(L.vee(L.hat(w)), w, atol=0)


def test_quaternions_against_scipy(rng):
    rot = Rotation.random(16, random_state=1)
    q = rot.as_quat(scalar_first=True)
    np.testing.assert_allclose(L.quat_to_matrix(q), rot.as_matrix(), atol=TOL64)
    qc = np.asarray(L.quat_from_matrix(rot.as_matrix()))
    ref = np.where(q[:, :1] < 0, -q, q)
    np.testing.assert_allclose(qc, ref, atol=TOL64)
    assert np.all(qc[:, 0] >= 0)
    # Product order: Q_ab Q_bc = Q_ac, like matrices.
    p = Rotation.random(16, random_state=2)
    np.testing.assert_allclose(
        L.quat_to_matrix(L.quat_mul(q, p.as_quat(scalar_first=True))),
        (rot * p).as_matrix(),
        atol=TOL64,
    )
    np.testing.assert_allclose(L.quat_log(q), rot.as_rotvec(), atol=1e-10)
    np.testing.assert_allclose(
        L.quat_to_matrix(L.quat_exp(rot.as_rotvec())), rot.as_matrix(), atol=TOL64
    )
    np.testing.assert_allclose(
        L.quat_mul(q, L.quat_inverse(q)), np.tile([1.0, 0, 0, 0], (16, 1)), atol=TOL64
    )
    np.testing.assert_allclose(
        L.quat_inverse(2 * q), 0.5 * np.asarray(L.quat_conjugate(q)), atol=TOL64
    )


def test_quat_from_matrix_every_branch_and_near_pi(rng):
    # Rotations by ~pi about each axis exercise Shepperd's x, y, z branches.
    for axis in np.eye(3):
        for d in (0.0, 1e-9, 1e-4):
            rot = Rotation.from_rotvec(axis * (PI - d))
            q = np.asarray(L.quat_from_matrix(rot.as_matrix()))
            np.testing.assert_allclose(L.quat_to_matrix(q), rot.as_matrix(), atol=TOL64)
            assert q[0] >= 0
    # A non-orthogonal input still gives a finite unit quaternion.
    q = L.quat_from_matrix(np.zeros((3, 3)))
    np.testing.assert_allclose(np.linalg.norm(q), 1.0)


def test_quat_canonical_tie_breaks():
    q = jnp.asarray(
        [[0.0, -1, 0, 0], [0, 0, -1, 0], [0, 0, 0, -1], [0, 0, 1, -1], [-1, 0, 0, 0]]
    )
    out = np.asarray(L.quat_canonical(q))
    np.testing.assert_array_equal(
        out, [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 1, -1], [1, 0, 0, 0]]
    )
    np.testing.assert_array_equal(L.quat_normalize(jnp.zeros(4)), [1.0, 0, 0, 0])


def test_slerp_against_scipy():
    rots = Rotation.random(2, random_state=3)
    ts = np.linspace(0, 1, 7)
    ref = Slerp([0, 1], rots)(ts).as_matrix()
    q = rots.as_quat(scalar_first=True)
    out = L.quat_slerp(q[0], q[1], ts)
    assert out.shape == (7, 4)
    np.testing.assert_allclose(L.quat_to_matrix(out), ref, atol=1e-12)
    # Short way: interpolating to -q1 gives the same path.
    out_neg = L.quat_slerp(q[0], -q[1], ts)
    np.testing.assert_allclose(L.quat_to_matrix(out_neg), ref, atol=1e-12)
    np.testing.assert_allclose(L.quat_slerp(q[0], q[1], 0.0), q[0], atol=TOL64)


# ----------------------------------------------------------------- group properties


def test_exp_log_round_trips_random_and_near_pi(rng):
    for angle in (None, PI, PI - 1e-9, PI - 1e-5, 1e-9, 0.0):
        T = rand_T(rng, 6, angle)
        xi = L.se3_log(T)
        assert np.all(np.linalg.norm(np.asarray(xi)[:, 3:], axis=-1) <= PI + 1e-12)
        np.testing.assert_allclose(L.se3_exp(xi), T, atol=1e-11, err_msg=str(angle))
        R = T[:, :3, :3]
        np.testing.assert_allclose(L.so3_exp(L.so3_log(R)), R, atol=1e-11)
    xi = np.concatenate([rng.normal(size=(6, 3)), unit(rng, 6) * 3.0], axis=-1)
    np.testing.assert_allclose(L.se3_log(L.se3_exp(xi)), xi, atol=1e-10)


def test_group_axioms(rng):
    T1, T2, T3 = (rand_T(rng, 4) for _ in range(3))
    c = L.se3_compose
    np.testing.assert_allclose(c(c(T1, T2), T3), c(T1, c(T2, T3)), atol=TOL64)
    np.testing.assert_allclose(c(T1, np.eye(4)), T1, atol=0)
    np.testing.assert_allclose(
        c(T1, L.se3_inverse(T1)), np.tile(np.eye(4), (4, 1, 1)), atol=TOL64
    )
    np.testing.assert_allclose(L.se3_inverse(T1), np.linalg.inv(T1), atol=1e-12)
    assert np.abs(np.asarray(c(T1, T2) - c(T2, T1))).max() > 1e-3  # not commutative
    R1 = T1[:, :3, :3]
    np.testing.assert_allclose(
        L.so3_compose(R1, L.so3_inverse(R1)), np.tile(np.eye(3), (4, 1, 1)), atol=TOL64
    )
    p = rng.normal(size=(4, 3))
    np.testing.assert_allclose(
        L.se3_apply(c(T1, T2), p), L.se3_apply(T1, L.se3_apply(T2, p)), atol=TOL64
    )
    np.testing.assert_allclose(
        L.so3_apply(R1, p), np.einsum("nij,nj->ni", R1, p), atol=TOL64
    )
    np.testing.assert_allclose(L.make_transform(R1, T1[:, :3, 3]), T1, atol=0)
    xi = rng.normal(size=(4, 6))
    np.testing.assert_allclose(L.vee6(L.hat6(xi)), xi, atol=0)


def test_adjoint_identities(rng):
    T, T2 = rand_T(rng, 5), rand_T(rng, 5)
    xi = rng.normal(size=(5, 6))
    Ad = np.asarray(L.adjoint(T))
    conj = L.vee6(T @ np.asarray(L.hat6(xi)) @ np.linalg.inv(T))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", Ad, xi), conj, atol=1e-12)
    small = 0.1 * xi
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", Ad, small),
        L.se3_log(T @ np.asarray(L.se3_exp(small)) @ np.asarray(L.se3_inverse(T))),
        atol=1e-11,
    )
    np.testing.assert_allclose(L.adjoint_inverse(T), np.linalg.inv(Ad), atol=1e-12)
    np.testing.assert_allclose(
        L.adjoint_inverse(T), L.adjoint(L.se3_inverse(T)), atol=TOL64
    )
    np.testing.assert_allclose(
        L.adjoint(T @ T2), Ad @ np.asarray(L.adjoint(T2)), atol=1e-12
    )


def test_left_jacobian_definition(rng):
    """exp(w + dw) = exp(J_l(w) dw) exp(w) to first order, and J_l^-1 J_l = I."""
    for theta in (0.0, 1e-5, 0.7, 3.0):
        w = jnp.asarray(unit(rng) * theta)
        R0 = L.so3_exp(w)
        f = lambda e: L.so3_log(L.so3_exp(w + e) @ R0.T)  # noqa: E731
        J = jax.jacfwd(f)(jnp.zeros(3))
        np.testing.assert_allclose(L.so3_left_jacobian(w), J, atol=1e-10)
        np.testing.assert_allclose(
            L.so3_left_jacobian_inverse(w) @ L.so3_left_jacobian(w),
            np.eye(3),
            atol=1e-12,
        )


def test_no_nan_at_exact_zeros_pi_and_empty():
    z3, z6 = jnp.zeros(3), jnp.zeros(6)
    pi_w = jnp.asarray([0.0, PI, 0.0])
    Rpi = L.so3_exp(pi_w)
    outs = [
        L.so3_exp(z3), L.so3_log(jnp.eye(3)), L.so3_log(Rpi), L.so3_left_jacobian(z3),
        L.so3_left_jacobian_inverse(z3), L.se3_exp(z6), L.se3_log(jnp.eye(4)),
        L.se3_log(L.make_transform(Rpi, jnp.ones(3))), L.quat_exp(z3),
        L.quat_log(jnp.asarray([1.0, 0, 0, 0])), L.quat_log(jnp.zeros(4)),
        L.quat_slerp(jnp.asarray([1.0, 0, 0, 0]), jnp.asarray([0.0, 1, 0, 0]), 0.5),
    ]  # fmt: skip
    for i, o in enumerate(outs):
        assert np.all(np.isfinite(o)), i
    np.testing.assert_allclose(np.abs(L.so3_log(Rpi)), [0, PI, 0], atol=1e-12)
    # Derivatives at the same points (one-sided at pi, but finite), in one compiled
    # call.
    Tpi = L.make_transform(Rpi, jnp.ones(3))

    def f(R, xi, T, q):
        return (
            L.so3_log(R),
            L.se3_exp(xi),
            L.se3_log(T),
            L.quat_from_matrix(R),
            L.quat_log(q),
        )

    R2 = jnp.stack([jnp.eye(3), Rpi])
    args = (R2, jnp.zeros((2, 6)), jnp.stack([jnp.eye(4), Tpi]), jnp.zeros((2, 4)))
    for jac in (jax.jacfwd, jax.jacrev):
        leaves = jax.tree_util.tree_leaves(jax.jit(jac(f, argnums=(0, 1, 2, 3)))(*args))
        assert all(np.all(np.isfinite(x)) for x in leaves), jac.__name__
    # Zero-length batches.
    assert L.so3_exp(jnp.zeros((0, 3))).shape == (0, 3, 3)
    assert L.se3_log(jnp.zeros((0, 4, 4))).shape == (0, 6)
    assert L.quat_slerp(
        jnp.zeros((0, 4)), jnp.zeros((0, 4)), jnp.zeros((0,))
    ).shape == (0, 4)


# ------------------------------------------------------------------ derivatives (x64)

# Each check runs on one batch holding every test point (the functions act per element,
# so the check covers each point; one call instead of six keeps the suite fast).
GRAD_KW = dict(order=2, modes=("fwd", "rev"))
_AX = np.asarray([0.6, -0.48, 0.64])  # unit; away from Shepperd branch ties near pi
ANGLES = {
    "identity": 0.0,
    "tiny": 1e-6,
    "small": 1e-3,
    "medium": 0.8,
    "below_pi": PI - 1e-2,
    "pi": PI,
}
_W_ALL = _AX[None] * np.asarray(list(ANGLES.values()))[:, None]
# The log is discontinuous at exactly pi (see the one-sided test): its batch has
# pi - 1e-3 there instead (same batch size: the compiled primitives are shared).
_W_LOG = _AX[None] * np.asarray(list(ANGLES.values())[:-1] + [PI - 1e-3])[:, None]
_V = np.asarray([0.2, -0.1, 0.4])


def _twists(w):
    return jnp.asarray(np.concatenate([np.tile(_V, (len(w), 1)), w], axis=-1))


def _grad_case(name):
    w_all, w_log = jnp.asarray(_W_ALL), jnp.asarray(_W_LOG)
    T_log = _lie.se3_exp(_twists(_W_LOG))
    q0 = jnp.asarray(Rotation.from_rotvec([0.3, 0.2, -0.1]).as_quat(scalar_first=True))
    q0 = jnp.tile(q0, (len(_W_LOG), 1))
    return {
        "so3_exp": (_lie.so3_exp, (w_all,)),
        "se3_exp": (_lie.se3_exp, (_twists(_W_ALL),)),
        "adjoint": (_lie.adjoint, (_lie.se3_exp(_twists(_W_ALL)),)),
        "so3_log": (_lie.so3_log, (T_log[:, :3, :3],)),
        "se3_log": (_lie.se3_log, (T_log,)),
        "quat_from_matrix": (_lie.quat_from_matrix, (T_log[:, :3, :3],)),
        "quat_slerp": (
            _lie.quat_slerp,
            (q0, _lie.quat_mul(q0, _lie.quat_exp(w_log)), jnp.full(len(_W_LOG), 0.3)),
        ),
    }[name]


@pytest.mark.parametrize(
    "name",
    ["so3_exp", "se3_exp", "adjoint", "so3_log", "se3_log", "quat_from_matrix",
     "quat_slerp"],
)  # fmt: skip
def test_check_grads_order2(name):
    """check_grads(order=2, fwd+rev) at identity, 1e-6, 1e-3, 0.8, pi - 1e-2 and exactly
    pi (pi - 1e-3 for the logs, quat_from_matrix and slerp)."""
    f, args = _grad_case(name)
    check_grads(f, args, **GRAD_KW)


def test_grads_logs_one_sided_at_pi():
    """At exactly pi the log has two valid values; along the manifold from below the
    derivative of log(exp(w)) is the identity (checked with a one-sided difference)."""
    d = jnp.asarray(_AX)
    f = jax.jit(lambda s: _lie.so3_log(_lie.so3_exp(d * s)))
    g = jax.jit(jax.jacfwd(f))(jnp.asarray(PI))
    np.testing.assert_allclose(np.abs(np.asarray(g)), np.abs(_AX), atol=1e-8)
    h = 1e-6
    one_sided = (f(PI) - f(PI - h)) / h
    np.testing.assert_allclose(one_sided, g, atol=1e-5)
    # se3_log at pi: finite derivatives with respect to T (second order: see
    # test_check_grads_order2 at pi - 1e-3).
    T = _lie.se3_exp(jnp.concatenate([jnp.ones(3), d * PI]))
    assert np.all(np.isfinite(jax.jit(jax.jacrev(_lie.se3_log))(T)))


def test_se3_log_gradient_finite_at_identity():
    """jaxlie's jlog is NaN here; a metric through se3_log must differentiate."""

    @jax.jit
    def grads(T, xi):
        g = jax.grad(lambda T: jnp.sum(_lie.se3_log(T) ** 2))(T)
        g2 = jax.grad(lambda xi: jnp.sum(_lie.se3_log(_lie.se3_exp(xi))))(xi)
        return g, g2

    g, g2 = grads(jnp.eye(4), jnp.zeros(6))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g2, np.ones(6), atol=1e-12)
