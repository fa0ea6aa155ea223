"""Grasp matrix and hand Jacobian (jaxgrasp.grasp), theory.md 2.1.2 and 2.3."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

import jaxgrasp as jg

G_TOL = 1e-12  # f64 closed forms
FD_STEP = 1e-6
FD_TOL = 1e-7  # central differences with FD_STEP in f64

MODELS = ["frictionless", "point_friction", "soft_finger"]


def _hat(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _frame(R, p):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def test_notes_two_contact_example():
    """The notes' example (MLS Ex. 5.2): two point contacts with friction at y = -+r."""
    r = 0.37
    # contact 1 at (0, -r, 0): inward normal +y, x_c1 = e_z, y_c1 = e_x
    R1 = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0.0]])
    # contact 2 at (0, r, 0): inward normal -y, x_c2 = e_x, y_c2 = e_z
    R2 = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0.0]])
    T = np.stack([_frame(R1, [0, -r, 0]), _frame(R2, [0, r, 0])])
    G_notes = np.array(
        [
            [0, 1, 0, 1, 0, 0],
            [0, 0, 1, 0, 0, -1],
            [1, 0, 0, 0, 1, 0],
            [-r, 0, 0, 0, r, 0],
            [0, 0, 0, 0, 0, 0],
            [0, r, 0, -r, 0, 0],
        ]
    )
    G = np.asarray(jg.grasp_matrix_from_frames(T, "point_friction"))
    np.testing.assert_allclose(G, G_notes, atol=G_TOL)
    # Our own frames differ only by a rotation about each normal: same normal columns,
    # same column space per contact (G_i G_i^T invariant).
    Gown = np.asarray(jg.grasp_matrix(T[:, :3, 3], T[:, :3, 2]))
    np.testing.assert_allclose(Gown[:, [2, 5]], G_notes[:, [2, 5]], atol=G_TOL)
    for i in range(2):
        b = slice(3 * i, 3 * i + 3)
        np.testing.assert_allclose(
            Gown[:, b] @ Gown[:, b].T, G_notes[:, b] @ G_notes[:, b].T, atol=G_TOL
        )
    # rank 5: the pair cannot resist torque about the contact axis (row tau_y = 0)
    assert np.linalg.matrix_rank(G) == 5
    # squeezing is an internal force: f1 = f2 = (0, 0, 1)
    f = np.array([0, 0, 1.0, 0, 0, 1.0])
    np.testing.assert_allclose(
        np.asarray(jg.contact_forces_to_wrench(G, f)), 0, atol=G_TOL
    )


@pytest.mark.parametrize("model", MODELS)
def test_grasp_matrix_columns(model, rng):
    K = 4
    p = rng.normal(size=(K, 3))
    n = rng.normal(size=(K, 3))
    c = rng.normal(size=3)
    L = 0.3
    G = np.asarray(jg.grasp_matrix(p, n, model, center=c, char_length=L))
    m = jg.contact_dim(model)
    assert G.shape == (6, K * m)
    T = np.asarray(jg.contact_frames(p, n))
    B = np.asarray(jg.wrench_basis(model))
    for i in range(K):
        R = T[i, :3, :3]
        Ad_T = np.block([[R, np.zeros((3, 3))], [_hat(p[i] - c) @ R, R]])  # Ad^-T
        Gi = Ad_T @ B
        Gi[3:] /= L
        np.testing.assert_allclose(G[:, i * m : (i + 1) * m], Gi, atol=G_TOL)
    # rows: total force, torque about c of forces at p (point_friction columns)
    f = rng.normal(size=K * m)
    F = G @ f
    fw = np.stack([T[i, :3, :3] @ (B[:3] @ f[i * m : (i + 1) * m]) for i in range(K)])
    np.testing.assert_allclose(F[:3], fw.sum(0), atol=G_TOL)
    tau = np.cross(p - c, fw).sum(0)
    if model == "soft_finger":
        tau = tau + sum(T[i, :3, 2] * f[i * m + 3] for i in range(K))
    np.testing.assert_allclose(F[3:] * L, tau, atol=G_TOL)


def test_grasp_matrix_rigid_transform(rng):
    """Moving the object by T moves the wrench space by Ad_T^-T (frame-free check)."""
    K = 3
    p, n = rng.normal(size=(K, 3)), rng.normal(size=(K, 3))
    A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R = A * np.sign(np.linalg.det(A))
    t = rng.normal(size=3)
    G = np.asarray(jg.grasp_matrix(p, n, "soft_finger"))
    G2 = np.asarray(jg.grasp_matrix(p @ R.T + t, n @ R.T, "soft_finger"))
    AdT = np.block([[R, np.zeros((3, 3))], [_hat(t) @ R, R]])
    # per contact, tangents may rotate about the normal: compare G_i G_i^T
    for i in range(K):
        b = slice(4 * i, 4 * i + 4)
        np.testing.assert_allclose(
            G2[:, b] @ G2[:, b].T, AdT @ G[:, b] @ G[:, b].T @ AdT.T, atol=1e-11
        )
    # center moves with the object: same as translating the points
    G3 = np.asarray(jg.grasp_matrix(p + t, n, "soft_finger", center=t))
    np.testing.assert_allclose(G3, G, atol=G_TOL)


@pytest.mark.parametrize("batch", [(), (3, 1, 2)])
def test_grasp_matrix_batched_equals_loop(batch, rng):
    p = rng.normal(size=batch + (3, 3))
    n = rng.normal(size=batch + (3, 3))
    c = rng.normal(size=batch + (3,))
    G = np.asarray(jg.grasp_matrix(p, n, "point_friction", center=c, char_length=2.0))
    assert G.shape == batch + (6, 9)
    loop = [
        np.asarray(jg.grasp_matrix(pp, nn, center=cc, char_length=2.0))
        for pp, nn, cc in zip(
            p.reshape(-1, 3, 3), n.reshape(-1, 3, 3), c.reshape(-1, 3)
        )
    ]
    np.testing.assert_allclose(G.reshape(-1, 6, 9), np.stack(loop), atol=1e-15)
    G32 = jg.grasp_matrix(p.astype(np.float32), n.astype(np.float32))
    assert G32.dtype == jnp.float32


def test_grasp_matrix_gradients(rng):
    p, n = rng.normal(size=(2, 3)), rng.normal(size=(2, 3))
    check_grads(
        lambda p, n: jg.grasp_matrix(p, n, "soft_finger"),
        (p, n),
        order=1,
        modes=("rev",),
    )
    # coincident contacts and a zero normal: finite gradients
    g = jax.grad(lambda p, n: jnp.sum(jg.grasp_matrix(p, n) ** 2), argnums=(0, 1))(
        jnp.zeros((2, 3)), jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    )
    assert all(np.all(np.isfinite(x)) for x in g)


# --- hand Jacobian --------------------------------------------------------------------


def _mock_chain_points(theta, local_points):
    """A 3-joint mock finger: revolute z, revolute y, slide x (numpy)."""

    def Rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])

    def Ry(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    R = Rz(theta[0]) @ Ry(theta[1])
    return R, (R @ (local_points + [theta[2], 0, 0]).T).T


def _mock_point_jacobians(theta, local_points):
    """(K, 6, 3) by central differences of the mock chain (velocity and omega)."""
    cols = []
    for j in range(3):
        d = np.zeros(3)
        d[j] = FD_STEP
        Rp, xp = _mock_chain_points(theta + d, local_points)
        Rm, xm = _mock_chain_points(theta - d, local_points)
        R0, _ = _mock_chain_points(theta, local_points)
        v = (xp - xm) / (2 * FD_STEP)
        W = (Rp - Rm) / (2 * FD_STEP) @ R0.T
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        cols.append(np.concatenate([v, np.broadcast_to(w, v.shape)], axis=-1))
    return np.stack(cols, axis=-1)  # (K, 6, 3)


@pytest.mark.parametrize("model", MODELS)
def test_hand_jacobian_from_point_jacobians_mock(model, rng):
    K = 2
    local = rng.normal(size=(K, 3))
    theta = rng.normal(size=3)
    normals = rng.normal(size=(K, 3))
    J = _mock_point_jacobians(theta, local)
    JH = np.asarray(jg.hand_jacobian_from_point_jacobians(J, normals, model))
    m = jg.contact_dim(model)
    assert JH.shape == (K * m, 3)
    R = np.asarray(jg.contact_frames(np.zeros((K, 3)), normals))[:, :3, :3]
    B = np.asarray(jg.wrench_basis(model))
    for i in range(K):
        twist_c = np.concatenate([R[i].T @ J[i, :3], R[i].T @ J[i, 3:]])
        np.testing.assert_allclose(JH[i * m : (i + 1) * m], B.T @ twist_c, atol=G_TOL)
    # batched == loop
    Jb = np.stack([J, 2 * J])
    JHb = np.asarray(jg.hand_jacobian_from_point_jacobians(Jb, normals, model))
    np.testing.assert_allclose(JHb[1], 2 * JH, atol=G_TOL)


@pytest.fixture(scope="module")
def allegro():
    return jg.load_hand("allegro")


def _body_pose_fd(hand, q0, qdot, body):
    """Body twist V^b of T(q) T(q0)^-1 at q0 along qdot (central differences)."""
    b = hand.body_names.index(body)
    T0 = np.asarray(jg.forward_kinematics(hand, q0))[b]
    Tp = np.asarray(jg.forward_kinematics(hand, q0 + FD_STEP * qdot))[b]
    Tm = np.asarray(jg.forward_kinematics(hand, q0 - FD_STEP * qdot))[b]
    dT = (Tp - Tm) / (2 * FD_STEP) @ np.linalg.inv(T0)  # d/dt of T_wo, T_wo(q0) = I
    return np.concatenate([dT[:3, 3], [dT[2, 1], dT[0, 2], dT[1, 0]]])


def test_hand_jacobian_grasp_condition_allegro(allegro, rng):
    """J_H theta_dot = G^T V^b for an object rigidly attached to the ff distal link."""
    hand = allegro
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    q0 = lo + (hi - lo) * rng.uniform(0.3, 0.7, size=hand.n_joints)
    qdot = rng.normal(size=hand.n_joints)
    body = "ff_distal"
    T_b = np.asarray(jg.forward_kinematics(hand, q0))[hand.body_names.index(body)]
    K = 3
    pts = T_b[:3, 3] + 0.01 * rng.normal(size=(K, 3))
    nrm = rng.normal(size=(K, 3))
    # object frame = world frame at q0, so G (object frame) and J_H (world) share frames
    V = _body_pose_fd(hand, q0, qdot, body)
    for model in ["point_friction", "soft_finger"]:
        JH = np.asarray(jg.hand_jacobian(hand, q0, (body,) * K, pts, nrm, model))
        G = np.asarray(jg.grasp_matrix(pts, nrm, model))
        np.testing.assert_allclose(JH @ qdot, G.T @ V, atol=FD_TOL, err_msg=model)


def test_hand_jacobian_per_finger_allegro(allegro, rng):
    """Contacts on four different links: each row block is R_i^T times the FD point
    velocity; batched over configurations equals the loop."""
    hand = allegro
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    qs = lo + (hi - lo) * rng.uniform(0.2, 0.8, size=(2, hand.n_joints))
    bodies = ("ff_tip", "mf_distal", "rf_medial", "th_tip")
    idx = [hand.body_names.index(b) for b in bodies]
    qdot = rng.normal(size=hand.n_joints)
    nrm = rng.normal(size=(2, 4, 3))
    Ts = np.asarray(jg.forward_kinematics(hand, qs))[:, idx]  # (2, 4, 4, 4)
    offs = 0.005 * rng.normal(size=(4, 3))
    pts = Ts[..., :3, 3] + offs
    JH = np.asarray(jg.hand_jacobian(hand, qs, bodies, pts, nrm, "point_friction"))
    assert JH.shape == (2, 12, hand.n_joints)
    for s in range(2):
        local = np.einsum("kji,kj->ki", Ts[s, :, :3, :3], pts[s] - Ts[s, :, :3, 3])

        def world_points(q):
            T = np.asarray(jg.forward_kinematics(hand, q))[idx]
            return np.einsum("kij,kj->ki", T[:, :3, :3], local) + T[:, :3, 3]

        v = world_points(qs[s] + FD_STEP * qdot) - world_points(qs[s] - FD_STEP * qdot)
        v /= 2 * FD_STEP
        R = np.asarray(jg.contact_frames(pts[s], nrm[s]))[:, :3, :3]
        expect = np.einsum("kji,kj->ki", R, v).reshape(-1)
        np.testing.assert_allclose(JH[s] @ qdot, expect, atol=FD_TOL)
        single = np.asarray(jg.hand_jacobian(hand, qs[s], bodies, pts[s], nrm[s]))
        np.testing.assert_allclose(JH[s], single, atol=1e-14)
    with pytest.raises(ValueError):
        jg.hand_jacobian(hand, qs[0], bodies[:2], pts[0], nrm[0])
