"""Inverse kinematics on a real hand, and DH chains converted to twists."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxgrasp as jg
from jaxgrasp.dh import dh_forward, hand_from_dh
from jaxgrasp.ik import dls_inverse, pinv, solve_ik
from jaxgrasp.kinematics import contact_jacobians

from conftest import menagerie_root

TIPS = ("ff_tip", "mf_tip", "rf_tip", "th_tip")


@pytest.fixture(scope="module")
def allegro():
    if menagerie_root() is None:
        pytest.skip("no MENAGERIE_ROOT")
    return jg.load_hand("menagerie:wonik_allegro/right_hand")


@pytest.fixture(scope="module")
def reachable(allegro):
    rng = np.random.default_rng(0)
    q_true = rng.uniform(allegro.joint_lower, allegro.joint_upper, (32, allegro.n_joints))
    pts = np.zeros((4, 3))
    x, _ = contact_jacobians(allegro, q_true, TIPS, np.broadcast_to(pts, (32, 4, 3)), local=True)
    return q_true, np.asarray(x), pts


@pytest.mark.parametrize("method", ["dls", "pinv"])
def test_ik_reaches_fingertip_targets(allegro, reachable, method):
    _, x, pts = reachable
    res = solve_ik(allegro, x, TIPS, pts, method=method, max_iters=100)
    conv = np.asarray(res.converged)
    # A local method from one initial guess: nearly all reachable targets converge; the
    # rest are reported as not converged (never silently wrong).
    assert conv.mean() >= 0.9, conv.mean()
    assert np.all(np.asarray(res.error)[conv] < 1e-6)
    # The reported error is the true error of the returned configuration.
    xr, _ = contact_jacobians(allegro, res.q, TIPS, np.broadcast_to(pts, x.shape), local=True)
    np.testing.assert_allclose(np.max(np.linalg.norm(xr - x, axis=-1), -1), res.error, atol=1e-12)
    assert np.all(np.asarray(res.q) >= np.asarray(allegro.joint_lower)) and np.all(np.asarray(res.q) <= np.asarray(allegro.joint_upper))
    assert np.all(np.asarray(res.error)[~conv] > 1e-7)


def test_ik_transpose_reduces_error(allegro, reachable):
    _, x, pts = reachable
    q0 = np.broadcast_to((allegro.joint_lower + allegro.joint_upper) / 2, (32, 16))
    x0, _ = contact_jacobians(allegro, q0, TIPS, np.broadcast_to(pts, x.shape), local=True)
    start = np.max(np.linalg.norm(np.asarray(x0) - x, axis=-1), -1)
    res = solve_ik(allegro, x, TIPS, pts, method="transpose", max_iters=300)
    assert np.all(res.error < start)
    assert np.median(res.error) < 1e-3


def test_ik_unreachable_is_reported(allegro, reachable):
    _, x, pts = reachable
    res = solve_ik(allegro, x + np.array([0.5, 0.0, 0.0]), TIPS, pts, max_iters=100)
    assert not np.any(res.converged)
    assert np.all(res.error > 0.3)
    assert np.all(np.isfinite(res.q))
    assert np.all(np.asarray(res.q) >= np.asarray(allegro.joint_lower)) and np.all(np.asarray(res.q) <= np.asarray(allegro.joint_upper))


def test_ik_nullspace_centres_redundant_joints():
    # Planar 3R arm, 2D point target: one redundant joint, centring picks the solution
    # nearest the centre without disturbing the task.
    hand = hand_from_dh(np.array([[0.3, 0, 0, 0], [0.3, 0, 0, 0], [0.2, 0, 0, 0]]),
                        joint_lower=-np.full(3, 2.5), joint_upper=np.full(3, 2.5))
    target = np.array([[[0.45, 0.35, 0.0]]])
    q0 = np.array([[1.2, -0.6, 1.0]])
    a = solve_ik(hand, target, ("link3",), np.zeros((1, 3)), q0, method="pinv",
                 nullspace_gain=0.0, max_iters=200)
    b = solve_ik(hand, target, ("link3",), np.zeros((1, 3)), q0, method="pinv",
                 nullspace_gain=0.2, max_iters=400, tol=0.0)
    assert a.error[0] < 1e-7 and b.error[0] < 1e-7
    assert np.linalg.norm(b.q) < np.linalg.norm(a.q)


def test_pinv_and_dls_inverse_at_a_singularity():
    J = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 0.0]])  # rank 1
    np.testing.assert_allclose(pinv(J), np.linalg.pinv(J), atol=1e-12)
    D = dls_inverse(J, 0.1)
    assert np.all(np.isfinite(D))
    np.testing.assert_allclose(D, J.T @ np.linalg.inv(J @ J.T + 0.01 * np.eye(2)), atol=1e-12)
    g = jax.grad(lambda J: jnp.sum(dls_inverse(J, 0.1)))(jnp.asarray(J))
    assert np.all(np.isfinite(g))


def test_planar_3r_dh_matches_closed_form():
    l1, l2, l3 = 0.4, 0.3, 0.2
    dh = np.array([[l1, 0, 0, 0], [l2, 0, 0, 0], [l3, 0, 0, 0]])
    hand = hand_from_dh(dh)
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (50, 3))
    T = np.asarray(jg.forward_kinematics(hand, q))
    np.testing.assert_allclose(T, dh_forward(dh, q), atol=1e-12)
    t1, t12, t123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(1)
    x = l1 * np.cos(t1) + l2 * np.cos(t12) + l3 * np.cos(t123)
    y = l1 * np.sin(t1) + l2 * np.sin(t12) + l3 * np.sin(t123)
    np.testing.assert_allclose(T[:, 2, 0, 3], x, atol=1e-12)
    np.testing.assert_allclose(T[:, 2, 1, 3], y, atol=1e-12)
    np.testing.assert_allclose(np.arctan2(T[:, 2, 1, 0], T[:, 2, 0, 0]),
                               np.angle(np.exp(1j * t123)), atol=1e-12)
    # Closed-form planar Jacobian of the tip (rows x, y) and angular z.
    J = np.asarray(jg.point_jacobian(hand, q[0], 2, T[0, 2, :3, 3]))
    Jx = [-(l1 * np.sin(t1[0]) + l2 * np.sin(t12[0]) + l3 * np.sin(t123[0])),
          -(l2 * np.sin(t12[0]) + l3 * np.sin(t123[0])), -l3 * np.sin(t123[0])]
    Jy = [l1 * np.cos(t1[0]) + l2 * np.cos(t12[0]) + l3 * np.cos(t123[0]),
          l2 * np.cos(t12[0]) + l3 * np.cos(t123[0]), l3 * np.cos(t123[0])]
    np.testing.assert_allclose(J[0], Jx, atol=1e-12)
    np.testing.assert_allclose(J[1], Jy, atol=1e-12)
    np.testing.assert_allclose(J[5], np.ones(3), atol=1e-12)


def test_general_dh_chain_with_prismatic_joint():
    rng = np.random.default_rng(1)
    dh = rng.normal(size=(5, 4)) * np.array([0.2, 1.0, 0.2, 1.0])
    types = ("revolute", "prismatic", "revolute", "revolute", "prismatic")
    hand = hand_from_dh(dh, types)
    q = rng.normal(size=(20, 5))
    np.testing.assert_allclose(jg.forward_kinematics(hand, q), dh_forward(dh, q, types), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        hand_from_dh(np.zeros((3, 3)))
