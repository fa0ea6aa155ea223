"""Exact grasp analysis (jaxgrasp.analysis): closed forms, second methods, batching."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

import jaxgrasp as jg
from jaxgrasp import analysis as A

SOLVER_ATOL = 1e-7  # Clarabel at SOLVER_TOL = 1e-10 on O(1) problems
HULL_ATOL = 1e-9


def _rotate(rng, p, n, t=None):
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.normal(size=3) if t is None else t
    return p @ R.T + t, n @ R.T, t


def _antipodal(r=0.5):
    p = np.array([[r, 0, 0], [-r, 0, 0.0]])
    return p, -p / r


def _tripod(r=0.04):
    a = 2 * np.pi * np.arange(3) / 3
    p = r * np.stack([np.cos(a), np.sin(a), 0 * a], -1)
    return p, -p / r


def _tetrahedron(r=1.0):
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1.0]]) / np.sqrt(3)
    face_centres = (
        -v * r / 3
    )  # face opposite vertex i sits at -v_i / 3 (unit circumradius)
    return face_centres, v  # inward normal of that face points to vertex i: +v_i


def _cube_contacts(a=0.5):
    """12 frictionless contacts on the unit cube [-1, 1]^3: two per face, offsets along
    a different axis on each pair of faces."""
    pts, nrm = [], []
    for axis in range(3):
        off_axis = (axis + 1) % 3
        for side in (1.0, -1.0):
            for s in (a, -a):
                p = np.zeros(3)
                p[axis] = side
                p[off_axis] = s
                n = np.zeros(3)
                n[axis] = -side
                pts.append(p)
                nrm.append(n)
    return np.array(pts), np.array(nrm)


# --- force closure: closed forms ------------------------------------------------------


@pytest.mark.parametrize("mu", [0.05, 0.5, 2.0])
def test_antipodal_point_vs_soft(mu, rng):
    p, n = _antipodal()
    p, n, c = _rotate(rng, p, n)
    # two point contacts cannot resist torque about the contact axis: rank 5, not FC
    assert np.linalg.matrix_rank(np.asarray(jg.grasp_matrix(p, n, center=c))) == 5
    assert not A.is_force_closure(p, n, mu, center=c)
    # the squeeze is still strictly internal: margin mu/2
    np.testing.assert_allclose(
        A.internal_force_margin(p, n, mu), mu / 2, atol=SOLVER_ATOL
    )
    # two soft fingers: FC for any mu, gamma > 0; margin min(mu, gamma) / 2
    gamma = 0.01
    assert A.is_force_closure(p, n, mu, "soft_finger", gamma=gamma, center=c)
    np.testing.assert_allclose(
        A.internal_force_margin(p, n, mu, "soft_finger", gamma),
        min(mu, gamma) / 2,
        atol=SOLVER_ATOL,
    )
    # pushing outward from inside (a ring) is a squeeze too; both pushing the same
    # way is not: no internal force with positive normal forces at all
    assert A.is_force_closure(p, -n, mu, "soft_finger", gamma=gamma)
    same = np.stack([n[0], n[0]])
    assert not A.is_force_closure(p, same, mu, "soft_finger", gamma=gamma)
    assert A.internal_force_margin(p, same, mu, "soft_finger", gamma) == -np.inf


def test_tripod_and_tetrahedron(rng):
    p, n = _tripod()
    p, n, c = _rotate(rng, p, n)
    for mu in [0.01, 0.4]:
        assert A.is_force_closure(p, n, mu, center=c)
        np.testing.assert_allclose(
            A.internal_force_margin(p, n, mu), mu / 3, atol=SOLVER_ATOL
        )
    assert not A.is_force_closure(p, n, 0.0)  # frictionless tripod
    assert not A.is_force_closure(p, n, None, "frictionless")
    pt, nt = _tetrahedron()
    pt, nt, _ = _rotate(rng, pt, nt)
    assert A.is_force_closure(pt, nt, 0.2)
    np.testing.assert_allclose(
        A.internal_force_margin(pt, nt, 0.2), 0.05, atol=SOLVER_ATOL
    )
    assert not A.is_form_closure(pt, nt)  # 4 < 7 contacts (Caratheodory)
    # one contact removed: 3 contacts on a tetrahedron do not squeeze
    assert not A.is_force_closure(pt[:3], nt[:3], 0.2)


def test_internal_force_is_the_margin_maximizer(rng):
    """The returned force balances (G f = 0), its normals sum to 1, every contact has at
    least the margin t*, and t* equals internal_force_margin; the tripod's optimum is the
    symmetric squeeze (1/3 along each normal, closed form)."""
    from jaxgrasp import contact

    p, n = _tripod()
    p, n, c = _rotate(rng, p, n)
    f, t = A.internal_force(p, n, 0.4, center=c)
    np.testing.assert_allclose(t, A.internal_force_margin(p, n, 0.4, center=c), atol=1e-9)
    np.testing.assert_allclose(t, 0.4 / 3, atol=SOLVER_ATOL)
    G = np.asarray(jg.grasp_matrix(p, n, center=c))
    assert np.abs(G @ f.reshape(-1)).max() < 1e-6
    np.testing.assert_allclose(f[:, 2].sum(), 1.0, atol=1e-7)
    margin = 0.4 * f[:, 2] - np.linalg.norm(f[:, :2], axis=-1)
    assert margin.min() >= t - 1e-6
    np.testing.assert_allclose(f[:, 2], 1 / 3, atol=1e-5)
    # contact-frame coordinates: R f is the world force; it sums to zero
    with jax.enable_x64(True):
        R = np.asarray(contact.contact_rotations(jnp.asarray(n)))
    assert np.abs(np.einsum("kij,kj->i", R, f)).max() < 1e-6
    # batched == loop, and no internal force -> nan force, -inf margin
    same = np.stack([n[0], n[0], n[0]])
    fb, tb = A.internal_force(np.stack([p, p]), np.stack([n, same]), 0.4)
    np.testing.assert_allclose(fb[0], A.internal_force(p, n, 0.4)[0], atol=1e-7)
    assert tb[1] == -np.inf and np.isnan(fb[1]).all()


def test_form_closure_cube_and_sphere(rng):
    p, n = _cube_contacts()
    p, n, _ = _rotate(rng, p, n)
    assert A.is_form_closure(p, n)
    assert A.is_force_closure(p, n, None, "frictionless")  # SOCP path agrees with LP
    # without the +x face nothing pushes along -x
    keep = ~np.all(np.isclose(n, n[0]), axis=1)
    assert not A.is_form_closure(p[keep], n[keep])
    assert not A.is_force_closure(p[keep], n[keep], None, "frictionless")
    # contacts on a sphere exert no torque about its centre: never form closure
    s = rng.normal(size=(10, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    assert not A.is_form_closure(s, -s)
    # but with friction they are
    assert A.is_force_closure(s, -s, 0.5)


def _pyramid_fc(p, n, mu, num_edges):
    """Second method: strictly internal force on the inscribed pyramids, LP (HiGHS)."""
    G = np.asarray(jg.grasp_matrix(p, n))
    K = len(p)
    E = np.asarray(jg.linearized_cone(mu, num_edges, "point_friction"))
    W = np.hstack([G[:, 3 * i : 3 * i + 3] @ E for i in range(K)])
    nl = W.shape[1]
    A_eq = np.vstack([np.hstack([W, np.zeros((6, 1))]), np.append(np.ones(nl), 0)])
    res = linprog(
        np.append(np.zeros(nl), -1.0),
        A_ub=np.hstack([-np.eye(nl), np.ones((nl, 1))]),
        b_ub=np.zeros(nl),
        A_eq=A_eq,
        b_eq=np.append(np.zeros(6), 1.0),
        bounds=[(None, None)] * nl + [(None, 1.0)],
    )
    return np.linalg.matrix_rank(G) == 6 and res.status == 0 and -res.fun > A.FC_TOL


def test_exact_vs_pyramid_lp(rng):
    """Random 3-contact grasps on a sphere: the pyramid LP is conservative, and with many
    edges agrees with the exact SOCP away from the boundary."""
    agree = 0
    for _ in range(12):
        d = rng.normal(size=(3, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        tilt = 0.3 * rng.normal(size=(3, 3))
        n = -(d + tilt)
        mu = 0.4
        exact = A.is_force_closure(d, n, mu)
        margin = A.internal_force_margin(d, n, mu)
        if _pyramid_fc(d, n, mu, 6):
            assert exact
        if abs(margin) > 1e-3:
            assert _pyramid_fc(d, n, mu, 64) == exact
            agree += 1
    assert agree >= 6


def test_batched_equals_loop(rng):
    p = rng.normal(size=(2, 2, 4, 3))
    n = -p + 0.2 * rng.normal(size=p.shape)
    mu = np.array([0.3, 0.6, 0.3, 0.6])
    fc = A.is_force_closure(p, n, mu)
    t = A.internal_force_margin(p, n, mu)
    eps = A.ferrari_canny(p, n, mu, num_edges=4)
    assert fc.shape == t.shape == eps.shape == (2, 2)
    for i in range(2):
        for j in range(2):
            assert fc[i, j] == A.is_force_closure(p[i, j], n[i, j], mu)
            np.testing.assert_allclose(
                t[i, j], A.internal_force_margin(p[i, j], n[i, j], mu)
            )
            np.testing.assert_allclose(
                eps[i, j], A.ferrari_canny(p[i, j], n[i, j], mu, num_edges=4)
            )


# --- planar antipodal theorem ---------------------------------------------------------


def test_planar_antipodal_theorem(rng):
    """Two planar point contacts with friction: FC iff the segment between them lies
    strictly inside both friction cones (theory 2.2)."""
    seen = {True: 0, False: 0}
    for _ in range(60):
        p = rng.normal(size=(2, 2))
        mu = rng.uniform(0.05, 1.0)
        d = p[1] - p[0]
        d /= np.linalg.norm(d)
        ang = np.arctan(mu) * rng.uniform(-2.0, 2.0, size=2)
        rot = lambda v, a: np.array(  # noqa: E731
            [np.cos(a) * v[0] - np.sin(a) * v[1], np.sin(a) * v[0] + np.cos(a) * v[1]]
        )
        n = np.stack([rot(d, ang[0]), rot(-d, ang[1])])  # inward normals
        half = np.arctan(mu)
        inside = bool(np.all(np.abs(ang) < half))
        if np.min(np.abs(np.abs(ang) - half)) < 1e-6:
            continue
        assert A.is_force_closure_planar(p, n, mu) == inside, (ang, half)
        seen[inside] += 1
    assert seen[True] >= 10 and seen[False] >= 10
    # batched
    P = np.stack([p, p])
    N = np.stack([n, -n])
    np.testing.assert_array_equal(A.is_force_closure_planar(P, N, mu), [inside, False])


def test_planar_grasp_matrix():
    p = np.array([[1.0, 2.0]])
    n = np.array([[0.0, -1.0]])
    G = A.planar_grasp_matrix(p, n)
    # tangent t = (1, 0): tau = p x t = -2; normal (0, -1): tau = -1
    np.testing.assert_allclose(G, [[1, 0], [0, -1], [-2, -1]])


# --- wrench-space measures ------------------------------------------------------------


def _edge_wrenches(p, n, mu, k, char_length=None):
    G = np.asarray(jg.grasp_matrix(p, n, char_length=char_length))
    E = np.asarray(jg.linearized_cone(mu, k, "point_friction"))
    return np.stack([(G[:, 3 * i : 3 * i + 3] @ E).T for i in range(len(p))])  # (K,k,6)


def _support(W, u, norm):
    """Support function h(u) of the L1 / Linf wrench space, straight from the edges."""
    dots = np.einsum("kec,uc->uke", W, u)
    if norm == "L1":
        return dots.max(axis=(1, 2))
    return np.maximum(dots.max(axis=2), 0).sum(axis=1)


@pytest.mark.parametrize("norm", ["L1", "Linf"])
def test_ferrari_canny_support_function(norm, rng):
    """Check qhull's answer against the support function h(u) of W computed straight
    from the edge wrenches (for Linf: the sum over contacts, which also checks the
    pruned Minkowski sum): h >= eps everywhere, h(u*) = eps at the weakest direction."""
    p, n = _tetrahedron(0.05)
    p, n, c = _rotate(rng, p, n)
    mu, L = 0.5, 0.05
    k = 6 if norm == "L1" else 4  # Linf hulls grow fast: 4 contacts x 8 edges ~ 30 s
    kw = dict(num_edges=k, char_length=L, center=c)
    eps = float(A.ferrari_canny(p, n, mu, norm, **kw))
    assert eps > 0
    W = _edge_wrenches(p - c, n, mu, k, L)
    u = rng.normal(size=(5000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert _support(W, u, norm).min() >= eps - HULL_ATOL
    us = A.weakest_wrench_direction(p, n, mu, norm, **kw)
    np.testing.assert_allclose(np.linalg.norm(us), 1.0, rtol=1e-12)
    np.testing.assert_allclose(_support(W, us[None], norm), eps, rtol=1e-9)
    # task ellipsoid with Sigma = I is the squared epsilon; Sigma = 4 I a quarter
    q = A.task_ellipsoid_quality(p, n, mu, np.eye(6), norm, **kw)
    np.testing.assert_allclose(q, eps**2, rtol=1e-9)
    q4 = A.task_ellipsoid_quality(p, n, mu, 4 * np.eye(6), norm, **kw)
    np.testing.assert_allclose(q4, eps**2 / 4, rtol=1e-9)
    # an ellipsoid stretched along the weakest direction shrinks to fit
    S = np.eye(6) + 3 * np.outer(us, us)
    assert A.task_ellipsoid_quality(p, n, mu, S, norm, **kw) <= eps**2 / 4 * (1 + 1e-9)
    assert A.wrench_space_volume(p, n, mu, norm, **kw) > 0


def test_ferrari_canny_relations(rng):
    p, n = _tripod(1.0)
    e1 = A.ferrari_canny(p, n, 0.5, "L1", num_edges=6)
    einf = A.ferrari_canny(p, n, 0.5, "Linf", num_edges=6)
    assert 0 < e1 <= einf + HULL_ATOL  # W_L1 is contained in W_Linf
    assert A.ferrari_canny(p, n, 0.8, "L1", num_edges=6) > e1  # monotone in mu
    assert A.is_force_closure(p, n, 0.5)  # epsilon > 0 implies force closure
    # rank-5 antipodal pair: flat wrench space, epsilon 0, volume 0
    pa, na = _antipodal()
    assert A.ferrari_canny(pa, na, 0.5) == 0.0
    assert A.wrench_space_volume(pa, na, 0.5) == 0.0
    # origin outside: 3 contacts on one hemisphere all pushing the same way
    pb = np.array([[0, 0, 1.0], [0.1, 0, 1.0], [0, 0.1, 1.0]])
    assert A.ferrari_canny(pb, np.tile([0, 0, -1.0], (3, 1)), 0.5) == 0.0
    with pytest.raises(ValueError):
        A.ferrari_canny(p, n, 0.5, "L2")


# --- virtual contacts and minimum forces ----------------------------------------------


def test_max_force_along_closed_forms():
    p, n = _antipodal(0.5)
    mu, gamma = 0.5, 0.1
    kw = dict(model="soft_finger", gamma=gamma)
    cases = {(1, 0, 0, 0, 0, 0): 1.0, (0, 1, 0, 0, 0, 0): mu, (0, 0, 0, 1, 0, 0): gamma}
    for F, alpha in cases.items():
        np.testing.assert_allclose(
            A.max_force_along(p, n, mu, F, **kw), alpha, atol=SOLVER_ATOL
        )
        # char_length only rescales coordinates
        np.testing.assert_allclose(
            A.max_force_along(p, n, mu, F, char_length=0.5, **kw),
            alpha,
            atol=SOLVER_ATOL,
        )
    # inscribed pyramid: lower bound, converging with the number of edges
    F = (0, 1, 0, 0, 0, 0)
    a16 = A.max_force_along(p, n, mu, F, num_edges=16, **kw)
    a256 = A.max_force_along(p, n, mu, F, num_edges=256, **kw)
    assert a16 <= mu + SOLVER_ATOL and a256 >= a16 and a256 >= mu * (1 - 1e-3)
    # point contacts cannot apply a torque about the axis
    np.testing.assert_allclose(
        A.max_force_along(p, n, mu, (1, 0, 0, 1, 0, 0)), 0, atol=SOLVER_ATOL
    )


def test_min_contact_forces(rng):
    p, n = _antipodal(0.5)
    mu, gamma, w = 0.5, 0.1, 2.0
    Fe = np.array([0, 0, -w, 0, 0, 0])  # e.g. gravity along -z
    f, cost = A.min_contact_forces(p, n, mu, Fe, model="soft_finger", gamma=gamma)
    np.testing.assert_allclose(cost, w / mu, rtol=1e-7)
    G = np.asarray(jg.grasp_matrix(p, n, "soft_finger"))
    np.testing.assert_allclose(G @ f, -Fe, atol=SOLVER_ATOL)
    fk = f.reshape(2, 4)
    assert np.all(np.hypot(fk[:, 0], fk[:, 1]) <= mu * fk[:, 2] + SOLVER_ATOL)
    # tripod on a small sphere, random wrench: feasible, balanced, in the cones
    pt, nt = _tripod(0.04)
    Fe2 = np.concatenate([rng.normal(size=3), 0.01 * rng.normal(size=3)])
    f2, c2 = A.min_contact_forces(pt, nt, 1.0, Fe2, char_length=0.04)
    np.testing.assert_allclose(
        np.asarray(jg.grasp_matrix(pt, nt)) @ f2, -Fe2, atol=1e-6
    )
    assert np.isfinite(c2) and np.all(
        jg.in_friction_cone(
            f2.reshape(3, 3) * (1 + 1e-6) + [0, 0, 1e-7], 1.0, "point_friction"
        )
    )
    # point contacts on the antipodal pair cannot hold a torque about the axis
    f3, c3 = A.min_contact_forces(p, n, mu, [0, 0, 0, 1.0, 0, 0])
    assert c3 == np.inf and np.all(np.isnan(f3))
    # batched
    fb, cb = A.min_contact_forces(
        np.stack([p, p]), np.stack([n, n]), mu, Fe, model="soft_finger", gamma=gamma
    )
    assert fb.shape == (2, 8) and cb.shape == (2,)
    np.testing.assert_allclose(cb, w / mu, rtol=1e-7)


# --- hand-side analysis ---------------------------------------------------------------


def test_null_spaces_and_manipulability(rng):
    G = rng.normal(size=(6, 9))
    N = A.internal_force_basis(G)
    assert N.shape == (9, 3)
    np.testing.assert_allclose(G @ N, 0, atol=1e-12)
    np.testing.assert_allclose(N.T @ N, np.eye(3), atol=1e-12)
    S = rng.normal(size=(6, 4))
    J_bad = np.hstack([G.T @ S, np.zeros((9, 5))])  # R(J_H) is 4-dim inside R(G^T)
    assert not A.is_manipulable(J_bad, G)
    J_full = np.hstack([G.T, rng.normal(size=(9, 3))])  # contains R(G^T), rank 9
    assert A.is_manipulable(J_full, G)
    J_exact = G.T @ rng.normal(size=(6, 8))  # R(J_H) = R(G^T) exactly, rank 6
    assert A.is_manipulable(J_exact, G)
    np.testing.assert_array_equal(
        A.is_manipulable(np.stack([J_full, J_bad]), G), [True, False]
    )
    Jlow = rng.normal(size=(9, 2)) @ rng.normal(size=(2, 5))
    M = A.internal_motions(Jlow)
    assert M.shape == (5, 3)
    np.testing.assert_allclose(Jlow @ M, 0, atol=1e-12)
    Sf = A.structural_forces(Jlow)
    assert Sf.shape == (9, 7)
    np.testing.assert_allclose(Jlow.T @ Sf, 0, atol=1e-12)


def test_hand_analysis_allegro(rng):
    hand = jg.load_hand("allegro")
    lo, hi = np.asarray(hand.joint_lower), np.asarray(hand.joint_upper)
    q = lo + (hi - lo) * rng.uniform(0.3, 0.7, size=hand.n_joints)
    T = np.asarray(jg.forward_kinematics(hand, q))
    b = hand.body_names.index("ff_tip")
    pts = T[b, :3, 3] + 0.003 * rng.normal(size=(2, 3))
    nrm = rng.normal(size=(2, 3))
    J = np.asarray(jg.hand_jacobian(hand, q, ("ff_tip", "ff_tip"), pts, nrm))
    # the index finger has 4 joints: 6 contact rows, rank 4
    assert np.linalg.matrix_rank(J) == 4
    assert A.internal_motions(J).shape == (16, 12)
    assert A.structural_forces(J).shape == (6, 2)
    G = np.asarray(jg.grasp_matrix(pts, nrm))
    assert not A.is_manipulable(J, G)  # one 4-joint finger cannot produce all 6 twists


def test_float64_without_x64():
    """analysis works in float64 even when the caller runs JAX in float32."""
    import jax

    p, n = _antipodal()
    with jax.enable_x64(False):
        assert not A.is_force_closure(p, n, 0.5)  # rank 5 stays rank 5
        assert A.is_force_closure(p, n, 0.5, "soft_finger", gamma=0.1)
