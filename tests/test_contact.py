"""Contact models, contact frames and friction cones (jaxgrasp.contact)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxgrasp as jg
from jaxgrasp import contact as C

ORTHO_TOL = 1e-12  # f64 orthonormality / identity checks
F32_TOL = 1e-5

MODELS = ["frictionless", "point_friction", "soft_finger"]


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_wrench_basis():
    assert jg.wrench_basis("frictionless").shape == (6, 1)
    np.testing.assert_array_equal(jg.wrench_basis("frictionless")[:, 0], np.eye(6)[2])
    B = np.asarray(jg.wrench_basis("point_friction"))
    np.testing.assert_array_equal(B, np.vstack([np.eye(3), np.zeros((3, 3))]))
    S = np.asarray(jg.wrench_basis("soft_finger"))
    assert S.shape == (6, 4)
    np.testing.assert_array_equal(S[:, :3], B)
    np.testing.assert_array_equal(S[:, 3], np.eye(6)[5])
    with pytest.raises(ValueError, match="unknown contact model"):
        jg.wrench_basis("sticky")


@pytest.mark.parametrize("batch", [(), (1,), (3, 1, 2)])
def test_contact_frames_orthonormal_and_batched(batch, rng):
    pts = rng.normal(size=batch + (4, 3))
    nrm = rng.normal(size=batch + (4, 3)) * rng.uniform(0.1, 5.0, size=batch + (4, 1))
    T = np.asarray(jg.contact_frames(pts, nrm))
    assert T.shape == batch + (4, 4, 4)
    R = T[..., :3, :3]
    np.testing.assert_allclose(
        np.swapaxes(R, -1, -2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=ORTHO_TOL
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=ORTHO_TOL)
    np.testing.assert_allclose(R[..., :, 2], _unit(nrm), atol=ORTHO_TOL, err_msg="z")
    np.testing.assert_allclose(T[..., :3, 3], pts, err_msg="origin")
    np.testing.assert_array_equal(
        T[..., 3, :], np.broadcast_to([0, 0, 0, 1.0], batch + (4, 4))
    )
    # batched equals a loop of single calls
    flat_p, flat_n = pts.reshape(-1, 3), nrm.reshape(-1, 3)
    loop = np.stack(
        [np.asarray(jg.contact_frames(p, n)) for p, n in zip(flat_p, flat_n)]
    )
    np.testing.assert_allclose(T.reshape(-1, 4, 4), loop, atol=1e-15)


def test_contact_frames_axis_normals_and_dtype():
    normals = np.vstack([np.eye(3), -np.eye(3)])
    T = np.asarray(jg.contact_frames(np.zeros((6, 3)), normals))
    np.testing.assert_allclose(T[..., :3, 2], normals, atol=ORTHO_TOL)
    # +z gives the identity frame
    np.testing.assert_allclose(T[2, :3, :3], np.eye(3), atol=ORTHO_TOL)
    T32 = jg.contact_frames(np.zeros((6, 3), np.float32), normals.astype(np.float32))
    assert T32.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(T32), T, atol=F32_TOL)


def _frame_sum(n):
    # a scalar of all frame entries, weighted so no derivative cancels by symmetry
    R = C.contact_rotations(n)
    w = jnp.arange(1.0, 10.0).reshape(3, 3)
    return jnp.sum(R * w)


def test_contact_frames_gradients_smooth(rng):
    n = rng.normal(size=(3,))
    check_grads(C.contact_rotations, (n,), order=2, modes=("fwd", "rev"))
    for axis in np.vstack([np.eye(3), -np.eye(3)]):  # far from the pole: smooth
        g = jax.grad(_frame_sum)(axis)
        assert np.all(np.isfinite(g)) and np.max(np.abs(g)) < 100.0


@pytest.mark.parametrize(
    "normal",
    [np.zeros(3), C.FRAME_POLE, C.FRAME_POLE * 3.0 + 1e-17, np.array([1e-200, 0, 0])],
    ids=["zero", "pole", "near_pole", "tiny"],
)
def test_contact_frames_degenerate_finite(normal):
    T = np.asarray(jg.contact_frames(np.zeros(3), normal))
    assert np.all(np.isfinite(T))
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=ORTHO_TOL)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=ORTHO_TOL)
    if np.linalg.norm(normal) < 1e-100:
        np.testing.assert_allclose(R[:, 2], C.FALLBACK_NORMAL)
    g = jax.grad(_frame_sum)(jnp.asarray(normal))
    assert np.all(np.isfinite(g))
    h = jax.hessian(_frame_sum)(jnp.asarray(normal))
    assert np.all(np.isfinite(h))


def test_contact_frames_near_pole_accuracy():
    # Pole-side formula keeps full precision: frames at 1e-6 rad from the pole.
    e = np.cross(C.FRAME_POLE, [1.0, 0, 0])
    e /= np.linalg.norm(e)
    for ang in [1e-3, 1e-6, 1e-9]:
        n = np.cos(ang) * C.FRAME_POLE + np.sin(ang) * e
        R = np.asarray(C.contact_rotations(n))
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=ORTHO_TOL)


def test_in_friction_cone():
    mu = 0.5
    f = np.array([[0.3, 0.3, 1.0], [0.4, 0.31, 1.0], [0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(
        jg.in_friction_cone(f, mu, "point_friction"), [True, False, False, True]
    )
    # per-contact mu broadcasts against the leading axes
    np.testing.assert_array_equal(
        jg.in_friction_cone(f, np.array([0.1, 1.0, 1.0, 1.0]), "point_friction"),
        [False, True, False, True],
    )
    fs = np.array([[0.1, 0.0, 1.0, 0.05], [0.1, 0.0, 1.0, -0.2]])
    np.testing.assert_array_equal(
        jg.in_friction_cone(fs, mu, "soft_finger", gamma=0.1), [True, False]
    )
    np.testing.assert_array_equal(
        jg.in_friction_cone(np.array([[1.0], [-1.0]]), None, "frictionless"),
        [True, False],
    )
    with pytest.raises(ValueError, match="gamma"):
        jg.in_friction_cone(fs, mu, "soft_finger")
    with pytest.raises(ValueError, match="last axis"):
        jg.in_friction_cone(f, mu, "soft_finger", gamma=0.1)


@pytest.mark.parametrize("model", MODELS)
def test_friction_lmi_eigenvalues_and_membership(model, rng):
    m = C.contact_dim(model)
    f = rng.normal(size=(200, m))
    mu, gamma = 0.7, 0.2
    P = np.asarray(jg.friction_lmi(f, mu, model, gamma=gamma))
    b = {1: 1, 3: 2, 4: 4}[m]
    assert P.shape == (200, b, b)
    np.testing.assert_allclose(P, np.swapaxes(P, -1, -2))
    eig = np.linalg.eigvalsh(P)
    closed = np.sort(np.asarray(jg.friction_cone_eigenvalues(f, mu, model, gamma)), -1)
    np.testing.assert_allclose(eig, closed, atol=1e-12)
    psd = eig.min(-1) >= 0.0
    inside = np.asarray(jg.in_friction_cone(f, mu, model, gamma=gamma))
    np.testing.assert_array_equal(psd, inside)
    if model == "point_friction":
        ft = np.hypot(f[:, 0], f[:, 1])
        np.testing.assert_allclose(eig[:, 0], mu * f[:, 2] - ft, atol=1e-12)
        np.testing.assert_allclose(eig[:, 1], mu * f[:, 2] + ft, atol=1e-12)
        np.testing.assert_allclose(P[:, 0, 0], mu * f[:, 2] + f[:, 0])
        np.testing.assert_allclose(P[:, 0, 1], f[:, 1])


def test_friction_cone_eigenvalues_gradient_at_axis():
    g = jax.grad(
        lambda f: jnp.sum(jg.friction_cone_eigenvalues(f, 0.5, "soft_finger", 0.1))
    )
    out = g(jnp.array([0.0, 0.0, 1.0, 0.0]))
    assert np.all(np.isfinite(out))


@pytest.mark.parametrize("model", MODELS)
def test_linearized_cone(model):
    mu, gamma, k = 0.4, 0.05, 8
    E = np.asarray(jg.linearized_cone(mu, k, model, gamma=gamma))
    m = C.contact_dim(model)
    kk = {"frictionless": 1, "point_friction": k, "soft_finger": 2 * k}[model]
    assert E.shape == (m, kk)
    fz = E[0] if model == "frictionless" else E[2]
    np.testing.assert_allclose(fz, 1.0)
    if model != "frictionless":
        # edges lie on the cone surface (inscribed pyramid)
        np.testing.assert_allclose(np.hypot(E[0], E[1]), mu)
        shrink = np.ones(m)
        shrink[[0, 1]] = 1 - 1e-9
        assert np.all(np.asarray(jg.in_friction_cone(E.T * shrink, mu, model, gamma)))
    if model == "soft_finger":
        np.testing.assert_allclose(np.abs(E[3]), gamma)
    Eb = jg.linearized_cone(jnp.array([0.1, 0.2]), k, "point_friction")
    assert Eb.shape == (2, 3, k)
    with pytest.raises(ValueError):
        jg.linearized_cone(mu, 2, "point_friction")
