"""Tests of the smooth force-closure metric (jaxgrasp/metrics.py, issue 3)."""

from __future__ import annotations

import importlib.util
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy.stats import spearmanr

import jaxgrasp
from jaxgrasp.metrics import onto_quality, smooth_internal_margin

MODELS = ("point_friction", "soft_finger", "frictionless")
GAMMA = 0.01  # torsion coefficient (a length, m) for soft_finger
F32_ATOL = 2e-4  # float32 vs float64 metric
GRAD_ATOL, GRAD_RTOL = 1e-5, 1e-4  # check_grads (finite differences of a solve)


def _study():
    path = os.path.join(os.path.dirname(__file__), "..", "experiments", "fc_agreement.py")
    spec = importlib.util.spec_from_file_location("fc_agreement", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _sphere(rng, shape, radius=1.0):
    p = rng.normal(size=shape + (3,))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    return radius * p, -p


def _metric(p, n, mu=0.5, model="point_friction"):
    gamma = GAMMA if model == "soft_finger" else None
    return jaxgrasp.force_closure_metric(p, n, mu, model=model, gamma=gamma)


def test_batched_equals_loop(rng):
    p, n = _sphere(rng, (2, 3, 4))
    mu = np.array([[0.3, 0.6, 1.0], [1.0, 0.6, 0.3]])
    batched = np.asarray(jaxgrasp.force_closure_metric(p, n, mu))
    assert batched.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            single = jaxgrasp.force_closure_metric(p[i, j], n[i, j], mu[i, j])
            assert single.shape == ()
            np.testing.assert_allclose(batched[i, j], single, rtol=1e-10, atol=1e-12)


def test_two_contact_example():
    """The notes' example: two opposite contacts on a sphere of radius r (theory 2.1.2).

    Point contacts with friction leave the torque about the axis unresisted (not
    closure, G has rank 5); soft fingers resist it (closure).
    """
    r = 0.03
    p = np.array([[0.0, 0.0, -r], [0.0, 0.0, r]])
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    assert not jaxgrasp.is_force_closure(p, n, 0.5)
    assert _metric(p, n) <= 0.0
    assert jaxgrasp.is_force_closure(p, n, 0.5, model="soft_finger", gamma=GAMMA)
    assert _metric(p, n, model="soft_finger") > 0.0


def test_margin_brackets_exact_margin(rng):
    """On closure grasps, V is within the barrier gap nu*eps below the exact t*."""
    p, n = _sphere(rng, (12, 5))
    mu = 0.6
    V = np.asarray(smooth_internal_margin(p, n, mu))
    t = np.asarray(jaxgrasp.internal_force_margin(p, n, mu, char_length=1.0))
    fc = t > 1e-3
    assert fc.sum() >= 4
    nu_eps = (2 * 5 + 2) * 1e-5
    assert np.all(V[fc] <= t[fc] + 1e-9)
    assert np.all(V[fc] >= t[fc] - nu_eps)


def test_invariant_to_rigid_motion_and_scale(rng):
    p, n = _sphere(rng, (4,))
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R *= np.sign(np.linalg.det(R))
    q = 2.5 * p @ R.T + np.array([0.3, -1.0, 2.0])
    np.testing.assert_allclose(_metric(q, n @ R.T), _metric(p, n), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("model", MODELS)
def test_check_grads_float64(rng, model):
    """First order, reverse mode: the custom VJP (implicit function theorem)."""
    p, n = _sphere(rng, (4,))
    if model == "frictionless":  # form closure needs K >= 7
        p, n = _sphere(rng, (7,))
    n = n * 1.3  # normals of non-unit length are allowed
    gamma = GAMMA if model == "soft_finger" else None

    def f(p, n, mu):
        return jaxgrasp.force_closure_metric(p, n, mu, model=model, gamma=gamma)

    args = (jnp.asarray(p), jnp.asarray(n), jnp.asarray(0.7))
    check_grads(f, args, order=1, modes=("rev",), atol=GRAD_ATOL, rtol=GRAD_RTOL)


def test_gradient_not_through_newton(rng):
    """The backward pass has no loop: the VJP is one KKT solve, not backprop through scan."""
    p, n = _sphere(rng, (4,))
    grad = jax.grad(lambda p: _metric(p, n))
    fwd = str(jax.make_jaxpr(lambda p: _metric(p, n))(p))
    both = str(jax.make_jaxpr(grad)(p))
    assert fwd.count("scan") == both.count("scan") == 1


def _degenerate_cases(rng):
    p, n = _sphere(rng, (4,), radius=0.04)
    return {
        "coincident": (np.tile(p[:1], (4, 1)), np.tile(n[:1], (4, 1))),
        "coincident_pairs": (p[[0, 0, 1, 1]], n[[0, 0, 1, 1]]),
        "collinear": (
            np.array([[0, 0, -0.04], [0, 0, 0.04], [0, 0, 0.02], [0, 0, 0.01]]),
            np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0], [0, 0, -1.0]]),
        ),
        "zero_normal": (p, np.concatenate([n[:3], np.zeros((1, 3))])),
        "all_zero_normals": (p, np.zeros((4, 3))),
        "at_centre": (np.zeros((4, 3)), n),
        "parallel_normals": (p * [1, 1, 0] + [0, 0, -0.04], np.tile([0, 0, 1.0], (4, 1))),
    }


@pytest.mark.parametrize("model", MODELS)
def test_finite_on_degenerate_contacts(rng, model):
    for name, (p, n) in _degenerate_cases(rng).items():
        p, n = jnp.asarray(p), jnp.asarray(n)
        val, grads = jax.value_and_grad(lambda p, n: _metric(p, n, model=model),
                                        argnums=(0, 1))(p, n)
        assert np.isfinite(val), (model, name)
        for g in grads:
            assert np.all(np.isfinite(g)), (model, name)
        if name in ("coincident", "all_zero_normals", "parallel_normals"):
            assert val < 0.0, (model, name)
        if name == "collinear" and model != "soft_finger":
            assert val <= 0.0, (model, name)  # squeeze force exists, G is not onto


def test_far_from_closure_gradient_ascent(rng):
    """Far from closure (all contacts on one side): nonzero gradient that improves M."""
    p, _ = _sphere(rng, (4,), radius=0.04)
    p = np.abs(p) * [1, 1, -1]  # lower hemisphere only
    p[:, 2] -= 0.01
    p = p / np.linalg.norm(p, axis=-1, keepdims=True) * 0.04
    n = jnp.asarray(-p / 0.04)
    p = jnp.asarray(p)

    def f(p, n):
        return _metric(p, n)

    v0 = f(p, n)
    assert not jaxgrasp.is_force_closure(np.asarray(p), np.asarray(n), 0.5)
    assert v0 < -0.1
    gp, gn = jax.grad(f, argnums=(0, 1))(p, n)
    assert np.linalg.norm(gn) > 1e-3
    v = v0
    for _ in range(3):  # a few descent steps on -M (normals only: slide the cones)
        gn = jax.grad(f, argnums=1)(p, n)
        n = n + 0.05 * gn / jnp.linalg.norm(gn)
        v_new = f(p, n)
        assert v_new > v
        v = v_new


@pytest.mark.parametrize("model", MODELS)
def test_float32(rng, model):
    K = 7 if model == "frictionless" else 4
    p, n = _sphere(rng, (5, K), radius=0.05)
    m64 = np.asarray(_metric(p, n, model=model))
    p32, n32 = p.astype(np.float32), n.astype(np.float32)
    m32 = _metric(p32, n32, mu=np.float32(0.5), model=model)
    assert m32.dtype == jnp.float32
    assert np.all(np.isfinite(m32))
    np.testing.assert_allclose(m32, m64, atol=F32_ATOL)
    g = jax.grad(lambda p: _metric(p, n32, mu=np.float32(0.5), model=model).sum())(p32)
    assert g.dtype == jnp.float32 and np.all(np.isfinite(g))


def test_float32_on_many_grasps_matches_float64(rng):
    """The float32 barrier solve (what synthesis runs) against float64 on 1,000 random
    4-contact grasps, from well inside closure to far from it: a few grasps in the
    handful of `test_float32` cannot show a solve that breaks down on 1 in 20. With
    `_newton_solve`'s pivots floored at float32's tiny instead of 8 eps, the p90 error
    measured 4.6e-5 (now 5e-7)."""
    B, K = 1000, 4
    p = rng.normal(size=(B, K, 3)) * 0.03
    n = (-p / np.linalg.norm(p, axis=-1, keepdims=True)
         + rng.uniform(0.0, 1.0, (B, 1, 1)) * rng.normal(size=(B, K, 3)))
    m64 = np.asarray(jaxgrasp.force_closure_metric(p, n, 0.6))
    m32 = np.asarray(jaxgrasp.force_closure_metric(p.astype(np.float32),
                                                   n.astype(np.float32), 0.6))
    assert 0.2 < np.mean(m64 > 0) < 0.8  # both verdicts well represented
    err = np.abs(m32 - m64)
    assert np.all(np.isfinite(m32))
    assert np.quantile(err, 0.9) < 1e-5 and np.quantile(err, 0.99) < 1e-3
    assert np.mean((m32 > 0) == (m64 > 0)) >= 0.995


def test_newton_solve(rng):
    """`_newton_solve`: the exact solve of a positive definite system in float64, and
    a finite descent direction in float32 where H is singular to float32 (a rank-6
    Gram matrix plus a 1e-9 ridge: condition ~1e10), where a plain Cholesky's pivots
    underflow."""
    from jaxgrasp.metrics import _newton_solve

    m = 13
    A = rng.normal(size=(20, m, m))
    H = A @ np.swapaxes(A, -1, -2) + 0.5 * np.eye(m)
    g = rng.normal(size=(20, m))
    x = np.asarray(jax.vmap(_newton_solve)(H, g))
    np.testing.assert_allclose(x, np.linalg.solve(H, g[..., None])[..., 0], rtol=1e-9,
                               atol=1e-12)
    U = rng.normal(size=(20, m, 6))
    H32 = (U @ np.swapaxes(U, -1, -2) + 1e-9 * np.eye(m)).astype(np.float32)
    x32 = np.asarray(jax.vmap(_newton_solve)(H32, g.astype(np.float32)))
    assert x32.dtype == np.float32 and np.all(np.isfinite(x32))
    assert np.all(np.sum(g * x32, axis=-1) > 0)  # -x32 descends along -g


def test_onto_quality_sign():
    p = np.array([[0, 0, -1.0], [0, 0, 1.0], [0, 0, 0.5]])
    n = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0]])
    assert onto_quality(p, n) <= 0.0  # collinear: no torque about the line
    p2 = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    assert onto_quality(p2, -p2) > 0.0


def test_dexgraspnet_energy():
    r = 0.05
    p = np.array([[0, 0, -r], [0, 0, r]])
    n = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    # Zero for an antipodal pair, which is not force closure with any friction: the
    # baseline cannot see the missing torque resistance.
    assert jaxgrasp.dexgraspnet_fc_energy(p, n) == pytest.approx(0.0, abs=1e-20)
    q = np.array([[r, 0, 0], [0, r, 0.0]])
    m = np.array([[-1.0, 0, 0], [0, -1.0, 0]])
    expected = 2.0  # net force (-1, -1, 0); torques r e_x x -e_x = 0
    assert jaxgrasp.dexgraspnet_fc_energy(q, 3.0 * m) == pytest.approx(expected)


def test_agreement_and_ranking_small():
    """A 384-set version of experiments/fc_agreement.py (sphere, box, duck, soup can)."""
    study = _study()
    rng = np.random.default_rng(1)
    pools = study.object_pools(rng, n=1500)
    M_all, lab_all, fc_m, fc_e, fc_eps = [], [], [], [], []
    for obj in pools:
        R = study.object_radius(pools[obj])
        for K, mu in ((3, 0.3), (4, 0.6), (5, 1.0), (6, 0.6)):
            P, N, _, lab, _ = study.sample_balanced(rng, pools[obj], K, mu, 24)
            M = np.asarray(jaxgrasp.force_closure_metric(P, N, mu))
            E = np.asarray(jaxgrasp.dexgraspnet_fc_energy(P, N))
            eps = jaxgrasp.ferrari_canny(P[lab], N[lab], mu, norm="L1", char_length=R)
            M_all.append(M)
            lab_all.append(lab)
            fc_m.append(M[lab])
            fc_e.append(E[lab])
            fc_eps.append(eps)
    M, lab = np.concatenate(M_all), np.concatenate(lab_all)
    assert len(M) == 384 and lab.sum() == 192
    assert np.mean((M > 0) == lab) >= 0.98
    rho = spearmanr(np.concatenate(fc_m), np.concatenate(fc_eps))[0]
    assert rho >= 0.8
    rho_dgn = spearmanr(-np.concatenate(fc_e), np.concatenate(fc_eps))[0]
    assert rho > rho_dgn


# ------------------------------------------------------------------ need_to_hold


def _need_lp(points, normals, mu, center, num_edges=8):
    """SciPy oracle: the same pyramid edges (tangents from `contact_rotations`), exact LP."""
    from scipy.optimize import linprog

    from jaxgrasp.contact import contact_rotations

    R = np.asarray(contact_rotations(jnp.asarray(normals, jnp.float64)))
    a = 2 * np.pi * np.arange(num_edges) / num_edges
    cols = []
    for k in range(len(points)):
        for aj in a:
            e = R[k, :, 2] + mu * (np.cos(aj) * R[k, :, 0] + np.sin(aj) * R[k, :, 1])
            cols.append(np.r_[e, np.cross(points[k] - center, e)])
    A = np.array(cols).T
    out = []
    for d in np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]]):
        r = linprog(np.ones(A.shape[1]), A_eq=A, b_eq=-np.r_[d, 0, 0, 0], bounds=(0, None),
                    method="highs")
        out.append(r.fun if r.status == 0 else np.inf)
    return np.array(out)


LONG_TAUS = (1.0, 0.3, 0.1, 0.03, 0.01, 3e-3, 1e-3, 3e-4, 1e-4, 3e-5, 1e-5)


def test_need_to_hold_matches_the_lp(rng):
    from jaxgrasp.metrics import need_to_hold

    p, n = _sphere(rng, (6, 4), radius=0.04)
    p = p + rng.normal(size=p.shape) * 0.01  # not all through the centre
    center = np.array([0.003, -0.002, 0.004])
    ref = np.array([_need_lp(p[i], n[i], 0.6, center) for i in range(6)])
    fin = np.isfinite(ref)
    assert fin.mean() > 0.7
    # A stiff penalty and a long barrier path: the LP's value.
    tight = np.asarray(need_to_hold(p, n, 0.6, center, rho=1e6, taus=LONG_TAUS))
    np.testing.assert_allclose(tight[fin], ref[fin], rtol=1e-3)
    # The defaults (rho 1e3, float32-safe path to tau = 0.008) are a smooth proxy: the
    # penalty lets the balance fall short (most where the need, hence the dual, is
    # large), the barrier adds at most its gap N tau; the ranking is the LP's.
    dflt = np.asarray(need_to_hold(p, n, 0.6, center))
    gap = 4 * 8 * 0.008
    assert np.all(dflt[fin] <= ref[fin] + gap)
    assert np.all(dflt[fin] >= 0.8 * ref[fin])
    assert spearmanr(dflt[fin], ref[fin])[0] > 0.95
    assert np.all(np.isfinite(dflt)) and np.all(dflt[~fin] > 20)  # cannot hold: large, finite


def test_need_to_hold_closed_form():
    # Four contacts on the faces x = +-a, y = +-a of a cube, level with its centre:
    # a push along x is held by the opposite face alone (1 N per N; friction of the y
    # contacts gives only mu per unit normal force), a push along z by friction only:
    # 1 / mu with an edge of each pyramid along z.
    from jaxgrasp.metrics import need_to_hold

    a = 0.03
    p = np.array([[a, 0, 0], [-a, 0, 0], [0, a, 0], [0, -a, 0.0]])
    v = np.asarray(need_to_hold(p, -p / a, 0.6, np.zeros(3), rho=1e6, taus=LONG_TAUS))
    np.testing.assert_allclose(v[:4], 1.0, rtol=1e-3)
    assert np.all(v[4:] >= 1 / 0.6 * (1 - 1e-3))
    assert np.all(v[4:] <= 1 / (0.6 * np.cos(np.pi / 8)) * (1 + 1e-3))
    # Moving the centre of mass away from the contacts' plane makes the pushes harder.
    w = np.asarray(need_to_hold(p, -p / a, 0.6, np.array([0, 0, 0.05]), rho=1e6,
                                   taus=LONG_TAUS))
    assert np.all(w[:4] > v[:4] + 0.5)


def test_need_to_hold_batched_grads_float32(rng):
    from jaxgrasp.metrics import need_to_hold

    p, n = _sphere(rng, (3, 4), radius=0.04)
    c = np.array([0.002, 0.0, -0.003])
    batched = np.asarray(need_to_hold(p, n, 0.6, c))
    loop = np.stack([np.asarray(need_to_hold(p[i], n[i], 0.6, c)) for i in range(3)])
    np.testing.assert_allclose(batched, loop, rtol=1e-12)
    # Envelope-theorem gradient vs finite differences of the (converged) solve.
    f = lambda x, nn: need_to_hold(x, nn, 0.6, c, taus=LONG_TAUS).max(-1).sum()
    check_grads(lambda x: f(x, n), (p,), order=1, modes=["rev"], atol=1e-4, rtol=5e-3,
                eps=1e-6)
    check_grads(lambda nn: f(p, nn), (n,), order=1, modes=["rev"], atol=1e-4, rtol=5e-3,
                eps=1e-6)
    # float32: finite, close to float64; degenerate contacts stay finite too.
    v32 = np.asarray(need_to_hold(p.astype(np.float32), n.astype(np.float32), 0.6,
                                     c.astype(np.float32)))
    assert v32.dtype == np.float32 and np.all(np.isfinite(v32))
    np.testing.assert_allclose(v32, batched, rtol=2e-2)
    bad_p = np.zeros((2, 4, 3), np.float32)
    bad_n = np.zeros((2, 4, 3), np.float32)
    bad_n[1] = [0, 0, 1]
    val, g = jax.value_and_grad(lambda x: need_to_hold(x, bad_n, 0.6, np.zeros(3, np.float32)
                                                          ).sum())(bad_p)
    assert np.isfinite(val) and np.all(np.isfinite(g))
