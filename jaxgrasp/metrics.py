"""Smooth log-barrier force-closure metric (theory.md 2.2, 2.2.4) and a baseline.

See :func:`force_closure_metric` for the design and its defence.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .contact import contact_dim
from .grasp import grasp_matrix_from_frames

__all__ = [
    "force_closure_metric",
    "smooth_internal_margin",
    "onto_quality",
    "dexgraspnet_fc_energy",
    "need_to_hold",
]


class _Config(NamedTuple):
    """Static configuration of the inner barrier solve (hashable)."""

    model: str
    kappa: float
    eps: float
    eps0: float
    n_stages: int
    steps_per_stage: int
    n_final: int


# --------------------------------------------------------------------------------------
# Geometry shared by the inner problem and the onto term
# --------------------------------------------------------------------------------------


def _safe_unit(v):
    """v / |v| along the last axis, e_z where |v| ~ 0 (double-where: finite gradients)."""
    tiny = jnp.finfo(v.dtype).eps
    sq = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = sq > tiny * tiny
    unit = v / jnp.sqrt(jnp.where(ok, sq, 1.0))
    ez = jnp.zeros_like(v).at[..., 2].set(1.0)
    return jnp.where(ok, unit, ez)


def _reference(points):
    """Default torque reference: centroid ``c`` of the contacts and their RMS radius ``L``.

    With these, the metric is invariant to translating, rotating and uniformly scaling
    the contact set (and to the object frame's origin). ``L`` is floored at a tiny
    multiple of the point scale so that coincident contacts stay finite and well scaled.
    """
    c = jnp.mean(points, axis=-2)
    d2 = jnp.mean(jnp.sum((points - c[..., None, :]) ** 2, axis=-1), axis=-1)
    scale2 = jnp.mean(jnp.sum(points * points, axis=-1), axis=-1)
    # Floor: 1e-3 of the points' distance from the origin (and a tiny absolute term):
    # only contact sets whose spread is below that see it.
    L = jnp.sqrt(d2 + 1e-6 * scale2 + 1e-6)
    return c, L


def _object_frame_grasp_matrix(points, center, L):
    """``G`` (6, 3K) acting on forces given in *object-frame* coordinates.

    This is :func:`jaxgrasp.grasp.grasp_matrix_from_frames` with identity contact
    rotations. Working in object-frame force coordinates makes the metric independent of
    the tangent frame: no hairy-ball pole in the gradient with respect to the normals.
    """
    K = points.shape[-2]
    T = jnp.broadcast_to(jnp.eye(4, dtype=points.dtype), (K, 4, 4))
    T = T.at[:, :3, 3].set(points)
    return grasp_matrix_from_frames(T, "point_friction", center=center, char_length=L)


def _unpack(x, K, model):
    """Split the inner variables x into (contact coordinates, t, s)."""
    m = contact_dim(model)
    return x[: K * m].reshape(K, m), x[K * m], x[K * m + 1]


def _forces(c, n, model):
    """Object-frame forces F (K, 3) and torsions tau (K,) from contact coordinates."""
    if model == "frictionless":
        return c[:, 0:1] * n, jnp.zeros_like(c[:, 0])
    if model == "point_friction":
        return c, jnp.zeros_like(c[:, 0])
    return c[:, :3], c[:, 3]


def _wrench(c, points, n, center, L, model):
    F, tau = _forces(c, n, model)
    G = _object_frame_grasp_matrix(points, center, L)
    w = G @ F.reshape(-1)
    return w.at[3:].add(jnp.sum(tau[:, None] * n, axis=0) / L)


def _normal_sum(c, n, model):
    F, _ = _forces(c, n, model)
    return jnp.sum(F * n)


def _blocks(x, theta, cfg):
    """The cone blocks (a_j, b_j): block j is a_j > |b_j|, barrier log(a_j^2 - |b_j|^2).

    Both are linear in x (no constant term): a (n_blocks,), b (n_blocks, 6), each b_j
    zero-padded to 6 components. point_friction: a = mu f_n - t, b = tangential force
    (Coulomb cone shifted by t); soft_finger adds a = gamma (f_n - t), b = tau (torsion:
    |tau| / gamma <= f_n - t); the virtual-wrench block is a = s, b = w; frictionless
    blocks are half-lines f_n - t > 0, written as a = f_n - t, b = 0 (their barrier
    log(a^2) = 2 log a counts twice, see ``_degree``).
    """
    points, normals, mu, gamma = theta
    K = points.shape[0]
    n = _safe_unit(normals)
    c, t, s = _unpack(x, K, cfg.model)
    center, L = _reference(points)
    F, tau = _forces(c, n, cfg.model)
    fn = jnp.sum(F * n, axis=-1)

    def pad(v):
        return jnp.pad(v, ((0, 0), (0, 6 - v.shape[-1])))

    if cfg.model == "frictionless":
        a, b = [fn - t], [jnp.zeros((K, 6), x.dtype)]
    else:
        a, b = [mu * fn - t], [pad(F - fn[:, None] * n)]
        if cfg.model == "soft_finger":
            a.append(gamma * (fn - t))
            b.append(pad(tau[:, None]))
    w = _wrench(c, points, n, center, L, cfg.model)
    a.append(s[None])
    b.append(w[None])
    return jnp.concatenate(a), jnp.concatenate(b)


def _barrier_args(x, theta, cfg):
    """(a_j, |b_j|^2) of the cone blocks (`_blocks`)."""
    a, b = _blocks(x, theta, cfg)
    return a, jnp.sum(b * b, axis=-1)


def _degree(K, model):
    """Barrier parameter nu (sum of the blocks' degrees): duality gap is nu * eps."""
    per = {"frictionless": 1, "point_friction": 2, "soft_finger": 4}[model]
    return per * K + 2


def _psi(x, theta, eps, cfg):
    """Convex objective minimised by Newton: -(t - kappa s)/eps - barrier."""
    K = theta[0].shape[0]
    _, t, s = _unpack(x, K, cfg.model)
    a, b2 = _barrier_args(x, theta, cfg)
    ok = (a > 0.0) & (a * a - b2 > 0.0)
    q = jnp.where(ok, a * a - b2, 1.0)
    barrier = jnp.sum(jnp.log(q))
    val = -(t - cfg.kappa * s) / eps - barrier
    return jnp.where(jnp.all(ok), val, jnp.inf)


def _constraint_vector(x, theta, cfg):
    """``a`` with ``a . x = sum of normal forces`` (the normalisation, linear in x)."""
    return jax.grad(lambda y: _normal_sum(_unpack(y, theta[0].shape[0], cfg.model)[0],
                                          _safe_unit(theta[1]), cfg.model))(x)


def _kkt_solve(H, a, rhs):
    n = H.shape[0]
    Kmat = jnp.zeros((n + 1, n + 1), H.dtype)
    Kmat = Kmat.at[:n, :n].set(H).at[:n, n].set(a).at[n, :n].set(a)
    sol = jnp.linalg.solve(Kmat, jnp.concatenate([rhs, jnp.zeros((1,), H.dtype)]))
    return sol[:n], sol[n]


def _initial_point(theta, cfg):
    points, normals, mu, gamma = theta
    K = points.shape[0]
    n = _safe_unit(normals)
    dtype = points.dtype
    if cfg.model == "frictionless":
        c = jnp.full((K, 1), 1.0 / K, dtype)
    elif cfg.model == "point_friction":
        c = n / K
    else:
        c = jnp.concatenate([n / K, jnp.zeros((K, 1), dtype)], axis=-1)
    coef = 1.0 if cfg.model == "frictionless" else jnp.minimum(mu, 1.0)
    t = coef / K - 1.0
    center, L = _reference(points)
    w = _wrench(c, points, n, center, L, cfg.model)
    s = jnp.sqrt(jnp.sum(w * w)) + 1.0
    return jnp.concatenate([c.reshape(-1), jnp.stack([t, s]).astype(dtype)])


class _Reduced(NamedTuple):
    """The inner problem of one grasp on the plane a_norm . x = 1, x = x0 + Z z
    (`_reduced`): the blocks are affine in z, a = a0 + Az z, b = b0 + Mz z, and every
    Newton step's gradient and Hessian are sums of these fixed maps scaled by the
    step's slacks."""

    x0: jax.Array  # (n,) the initial point (on the plane)
    Z: jax.Array  # (n, n - 1) orthonormal basis of the plane's directions
    a0: jax.Array  # (nb,)
    b0: jax.Array  # (nb, 6)
    Az: jax.Array  # (nb, n - 1)
    Mz: jax.Array  # (nb, 6, n - 1)
    C: jax.Array  # (nb, n - 1, n - 1): 2 (Mz_j^T Mz_j - Az_j Az_j^T)
    c_obj: jax.Array  # (n - 1,): the objective t - kappa s = c_obj . z + const


def _plane_basis(a):
    """(n, n - 1) orthonormal columns orthogonal to ``a`` (n,): the last n - 1 columns
    of the Householder reflection taking ``a`` to a multiple of e_1."""
    sign = jnp.where(a[0] >= 0.0, 1.0, -1.0).astype(a.dtype)
    v = a.at[0].add(sign * jnp.sqrt(jnp.sum(a * a)))
    Q = jnp.eye(a.shape[0], dtype=a.dtype) - 2.0 * jnp.outer(v, v) / jnp.sum(v * v)
    return Q[:, 1:]


def _reduced(theta, cfg, x0):
    zero = jnp.zeros_like(x0)
    A, M = jax.jacfwd(lambda y: _blocks(y, theta, cfg))(zero)  # exact: linear in x
    Z = _plane_basis(_constraint_vector(x0, theta, cfg))
    Az = A @ Z
    Mz = M @ Z
    C = 2.0 * (jnp.einsum("jdn,jdm->jnm", Mz, Mz) - Az[:, :, None] * Az[:, None, :])
    c_obj = zero.at[-2].set(1.0).at[-1].set(-cfg.kappa) @ Z
    return _Reduced(x0, Z, A @ x0, M @ x0, Az, Mz, C, c_obj)


def _slacks(z, red):
    """a (nb,), b (nb, 6) and q = a^2 - |b|^2 of the blocks at z."""
    a = red.a0 + red.Az @ z
    b = red.b0 + red.Mz @ z
    return a, b, a * a - jnp.sum(b * b, axis=-1)


def _newton_step(z, red, eps):
    """One damped (Nesterov) Newton step on psi (`_psi`) on the plane a_norm . x = 1.

    With q_j = a_j^2 - |b_j|^2 and r_j = grad q_j = 2 (a_j Az_j - Mz_j^T b_j):
    grad psi = -c/eps - sum_j r_j / q_j and hess psi = sum_j C_j / q_j + r_j r_j^T /
    q_j^2, exactly the derivatives of `_psi` on the plane, from the fixed maps of
    `_reduced` (no autodiff per step), and the Newton system is (n-1) x (n-1) positive
    definite (`_newton_solve`). The step length 1/(1+lambda), lambda the Newton
    decrement, keeps the iterate inside the Dikin ellipsoid of the self-concordant
    barrier, hence strictly feasible, without a line search (branch-free, fixed cost).
    Where `_newton_solve` raised a pivot it solved with some H' >= H, and lambda^2 =
    -g . dz = dz^T H' dz >= dz^T H dz still bounds the step's H-norm. A numerical guard
    keeps z if it would not be strictly feasible.
    """
    a, b, q = _slacks(z, red)
    r = 2.0 * (a[:, None] * red.Az - jnp.einsum("jdn,jd->jn", red.Mz, b))  # (nb, n-1)
    g = -red.c_obj / eps - jnp.sum(r / q[:, None], axis=0)
    H = (jnp.einsum("j,jnm->nm", 1.0 / q, red.C)
         + jnp.einsum("jn,jm,j->nm", r, r, 1.0 / (q * q)))
    dz = -_newton_solve(H, g)
    lam = jnp.sqrt(jnp.maximum(-(g @ dz), 0.0))  # sqrt(dz^T H dz)
    z_new = z + dz / (1.0 + lam)
    a_new, _, q_new = _slacks(z_new, red)
    ok = jnp.all(a_new > 0.0) & jnp.all(q_new > 0.0) & jnp.all(jnp.isfinite(z_new))
    return jnp.where(ok, z_new, z)


#: Smallest pivot of `_newton_solve`'s Cholesky, relative to the diagonal, in units of
#: the dtype's epsilon (float32: 9.5e-7).
_PIVOT_FLOOR = 8.0


def _newton_solve(H, g):
    """H^-1 g for the Newton system's H (m, m), positive definite in exact arithmetic.

    An unrolled Cholesky of the Jacobi-scaled H, S = D H D with unit diagonal:
    elementwise over the batch, no batched LAPACK call (that was half the metric's
    time). Near the end of the path S can have eigenvalues below float32's resolution,
    and a pivot can come out <= 0. A modified Cholesky (Gill and Murray's rule for a
    unit diagonal) then takes pivot j as the largest of its computed value, the
    squares of the column's entries below it, and ``_PIVOT_FLOOR`` epsilons: the
    exact factor of S plus a small diagonal, with every |L_ij| <= 1, hence finite. For
    a matrix that is positive definite in floating point nothing changes (there
    L_ij^2 <= S_ii = 1 already). Measured on 4,000 random 4-contact grasps, float32
    against the float64 metric: p99 error 1.3e-4 (the pivoted LU of the KKT system
    before: 8e-5), sign agreement 99.95% (99.97%); pivots floored at float32's tiny
    instead: 99.8%, p90 error 4.6e-5 against 5e-7.
    """
    m = H.shape[-1]
    d = 1.0 / jnp.sqrt(jnp.maximum(jnp.diagonal(H), jnp.finfo(H.dtype).tiny))
    S = H * d[:, None] * d[None, :]
    floor = _PIVOT_FLOOR * jnp.finfo(H.dtype).eps
    L = [[None] * m for _ in range(m)]
    for j in range(m):
        piv = S[j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        col = [S[i, j] - sum(L[i][k] * L[j][k] for k in range(j))
               for i in range(j + 1, m)]
        for c in col:
            piv = jnp.maximum(piv, c * c)
        L[j][j] = jnp.sqrt(jnp.maximum(piv, floor))
        for i, c in zip(range(j + 1, m), col):
            L[i][j] = c / L[j][j]
    b = g * d
    y = [None] * m
    for i in range(m):
        y[i] = (b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * m
    for i in reversed(range(m)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, m))) / L[i][i]
    return d * jnp.stack(x)


def _solve(theta, cfg):
    """Central-path point x(eps) by a fixed path-following schedule (no autodiff)."""
    x0 = _initial_point(theta, cfg)
    red = _reduced(theta, cfg, x0)
    dtype = x0.dtype
    ratio = (cfg.eps / cfg.eps0) ** (1.0 / max(cfg.n_stages - 1, 1))
    epss = [cfg.eps0 * ratio**k for k in range(cfg.n_stages)]
    sched = [e for e in epss for _ in range(cfg.steps_per_stage)]
    sched += [cfg.eps] * cfg.n_final
    sched = jnp.asarray(sched, dtype)

    def body(z, eps):
        return _newton_step(z, red, eps), None

    z, _ = jax.lax.scan(body, jnp.zeros_like(red.c_obj), sched)
    return x0 + red.Z @ z


def _margin_from_x(x, theta, cfg):
    K = theta[0].shape[0]
    _, t, s = _unpack(x, K, cfg.model)
    # The objective of a strictly feasible point: a certified lower bound of V*, within
    # nu eps of it (central-path duality gap). Not the bracket's centre c.x + nu eps / 2:
    # t* = 0 exactly is common (the best internal force leaves one contact unloaded) and
    # must come out negative; measured, the centre gives ~0.5% false positives there.
    del K
    return t - cfg.kappa * s


@functools.partial(jax.custom_vjp, nondiff_argnums=(1,))
def _margin(theta, cfg):
    x = _solve(jax.lax.stop_gradient(theta), cfg)
    return _margin_from_x(x, theta, cfg)


def _margin_fwd(theta, cfg):
    x = _solve(theta, cfg)
    return _margin_from_x(x, theta, cfg), (x, theta)


def _margin_bwd(cfg, res, ybar):
    """Implicit differentiation of the central-path point x(eps; theta).

    KKT of min psi(x; theta) s.t. a(theta).x = 1:  r(x, nu; theta) = 0 with
    r = (grad psi + nu a, a.x - 1). Output y = c.x (c = e_t - kappa e_s, no theta).
    dy/dtheta = -(u, eta)^T dr/dtheta where [H a; a^T 0](u, eta) = (c, 0).
    """
    x, theta = res
    eps = cfg.eps
    H = jax.hessian(_psi)(x, theta, eps, cfg)
    a = _constraint_vector(x, theta, cfg)
    g = jax.grad(_psi)(x, theta, eps, cfg)
    nu = -(a @ g) / (a @ a)
    K = theta[0].shape[0]
    cvec = jnp.zeros_like(x)
    cvec = cvec.at[-2].set(1.0).at[-1].set(-cfg.kappa)
    u, eta = _kkt_solve(H, a, cvec)
    u, eta, nu = jax.lax.stop_gradient((u, eta, nu))
    del K

    def lagrangian_dot(th):
        gx = jax.grad(_psi)(x, th, eps, cfg)
        ax = _constraint_vector(x, th, cfg)
        return u @ (gx + nu * ax) + eta * (ax @ x)

    gtheta = jax.grad(lagrangian_dot)(theta)
    gtheta = jax.tree_util.tree_map(lambda gg: -ybar * gg, gtheta)
    return (gtheta,)


_margin.defvjp(_margin_fwd, _margin_bwd)


# --------------------------------------------------------------------------------------
# The onto term
# --------------------------------------------------------------------------------------


def _model_grasp_matrix(points, normals, model):
    """Grasp matrix of the model (6, K m) in object-frame coordinates, default reference."""
    n = _safe_unit(normals)
    center, L = _reference(points)
    G = _object_frame_grasp_matrix(points, center, L)  # (6, 3K)
    K = points.shape[0]
    if model == "frictionless":
        G = jnp.einsum("wkj,kj->wk", G.reshape(6, K, 3), n)
    elif model == "soft_finger":
        torsion = jnp.concatenate([jnp.zeros((3, K), G.dtype), n.T / L], axis=0)
        G = jnp.concatenate([G, torsion], axis=1)
    return G


def _onto_quality(points, normals, model, delta):
    """Smooth lower bound of lambda_min(G G^T / K), shifted to be <= 0 when G is not onto.

    ``q = 1 / tr((G G^T / K + delta I)^-1) - delta``. The harmonic-mean form satisfies
    ``(lambda_min + delta) / 6 <= q + delta <= lambda_min + delta``, so q <= 0 whenever G
    is rank deficient and q > 0 once lambda_min > 5 delta. Unlike lambda_min from an
    eigendecomposition it is smooth where eigenvalues repeat (coincident contacts give a
    triple zero eigenvalue), and delta keeps the inverse and its gradient finite.
    """
    G = _model_grasp_matrix(points, normals, model)
    K = points.shape[0]
    S = G @ G.T / K + delta * jnp.eye(6, dtype=G.dtype)
    return 1.0 / jnp.trace(jnp.linalg.inv(S)) - delta


def _smoothstep(x):
    """C^1 step: 0 for x <= 0, 1 for x >= 1, 3x^2 - 2x^3 between."""
    x = jnp.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _combine(V, q, ref, tau):
    """Metric from the smooth margin V and the onto quality q (see force_closure_metric).

    ``M = V (1 - w (1 - h))`` with ``h = q / (q + ref)`` (< 1; <= 0 iff G is not onto)
    and ``w = smoothstep(V / (tau h))`` rising from 0 at V = 0 to 1 at V = tau h. So
    M = V exactly where V <= 0, M = V h where V >= tau h, and in between a C^1 blend
    whose factor stays in [h, 1]. Where h <= 0 the blend degenerates to the switch
    ``M = V h`` for V > 0 (continuous, <= 0): a non-onto G is never judged closure.
    """
    h = q / (q + ref)
    width = tau * jnp.maximum(h, 0.0)
    pos = width > 0.0
    r = jnp.where(pos, V / jnp.where(pos, width, 1.0), jnp.where(V > 0.0, 1.0, 0.0))
    w = _smoothstep(r)
    return V * (1.0 - w * (1.0 - h))


# --------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------


def _prepare(points, normals, mu, gamma, model):
    points = jnp.asarray(points)
    normals = jnp.asarray(normals)
    dtype = jnp.result_type(points, normals)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    shape = jnp.broadcast_shapes(points.shape, normals.shape)
    if len(shape) < 2 or shape[-1] != 3:
        raise ValueError(f"points/normals must be (..., K, 3), got {shape}")
    contact_dim(model)  # validates the model name
    if model == "soft_finger" and gamma is None:
        raise ValueError("model='soft_finger' needs the torsion coefficient gamma")
    batch = shape[:-2]
    mu = jnp.broadcast_to(jnp.asarray(mu, dtype), batch)
    gamma = jnp.broadcast_to(jnp.asarray(1.0 if gamma is None else gamma, dtype), batch)
    points = jnp.broadcast_to(points.astype(dtype), shape)
    normals = jnp.broadcast_to(normals.astype(dtype), shape)
    return points, normals, mu, gamma, batch


@functools.partial(jax.jit, static_argnums=(0,))
def _batched(fun, points, normals, mu, gamma):
    """vmap of ``fun`` (a hashable, static per-grasp function) over the batch, jitted."""
    batch, K = points.shape[:-2], points.shape[-2]
    flat = (
        points.reshape(-1, K, 3),
        normals.reshape(-1, K, 3),
        mu.reshape(-1),
        gamma.reshape(-1),
    )
    n = flat[0].shape[0]
    if n <= _CHUNK:
        return jax.vmap(fun)(*flat).reshape(batch)
    # Large batches: vmap within chunks, loop over chunks. Measured on the 2-core CPU
    # box (jax 0.10.2): one vmap over 4096 grasps of the gradient intermittently
    # deadlocks in the XLA CPU runtime (all threads parked on a futex); chunks of 512
    # never did, and cost nothing in throughput.
    return jax.lax.map(lambda a: fun(*a), flat, batch_size=_CHUNK).reshape(batch)


#: Grasps per vmapped chunk in :func:`_batched` (see the comment there).
_CHUNK = 512


@dataclasses.dataclass(frozen=True)
class _MarginFn:
    cfg: _Config

    def __call__(self, p, n, m, g):
        return _margin((p, n, m, g), self.cfg)


@dataclasses.dataclass(frozen=True)
class _OntoFn:
    model: str
    delta: float

    def __call__(self, p, n, m, g):
        del m, g
        return _onto_quality(p, n, self.model, self.delta)


@dataclasses.dataclass(frozen=True)
class _MetricFn:
    cfg: _Config
    delta: float
    ref: float
    blend: float

    def __call__(self, p, n, m, g):
        V = _margin((p, n, m, g), self.cfg)
        q = _onto_quality(p, n, self.cfg.model, self.delta)
        return _combine(V, q, self.ref, self.blend)


@dataclasses.dataclass(frozen=True)
class _EnergyFn:
    """Per-grasp DexGraspNet energy (frozen dataclasses: jit-static, compare by class)."""

    def __call__(self, p, n, m, g):
        del m, g
        K = p.shape[0]
        T = jnp.broadcast_to(jnp.eye(4, dtype=p.dtype), (K, 4, 4)).at[:, :3, 3].set(p)
        G = grasp_matrix_from_frames(T, "point_friction")
        w = G @ _safe_unit(n).reshape(-1)
        return jnp.sum(w * w)


def smooth_internal_margin(
    points, normals, mu, *, model="point_friction", gamma=None, kappa=10.0, eps=1e-5,
    n_stages=14, steps_per_stage=3, n_final=8,
):
    """Smooth internal-force margin ``V`` (...,): the barrier part of the metric.

    ``V ~ max_{sum_i f_in = 1} min_i lambda_min(P_i(f)) - kappa |G f|`` (see
    :func:`force_closure_metric`), computed on the central path of its log-barrier
    problem with parameter ``eps``: a lower bound within ``nu eps`` (``nu = 2K + 2``).
    """
    points, normals, mu, gamma, _ = _prepare(points, normals, mu, gamma, model)
    cfg = _Config(model, float(kappa), float(eps), 1.0, int(n_stages),
                  int(steps_per_stage), int(n_final))
    return _batched(_MarginFn(cfg), points, normals, mu, gamma)


def onto_quality(points, normals, *, model="point_friction", delta=1e-6):
    """Smooth ontoness ``q`` (...,) of G: ``1/tr((G G^T/K + delta I)^-1) - delta``.

    ``q <= 0`` whenever G is rank deficient; ``q ~ lambda_min(G G^T / K)`` otherwise
    (within a factor 6). Torques about the contacts' centroid, divided by their RMS radius.
    """
    points, normals, mu, gamma, _ = _prepare(points, normals, 1.0, 1.0, model)
    return _batched(_OntoFn(model, float(delta)), points, normals, mu, gamma)


def force_closure_metric(
    points, normals, mu, *, model="point_friction", gamma=None, kappa=10.0, eps=1e-5,
    onto_delta=1e-6, onto_ref=1.0, blend=1e-2, n_stages=14, steps_per_stage=3,
    n_final=8,
):
    """Smooth log-barrier force-closure metric; positive exactly when judged closure.

    Batched over leading axes, differentiable (custom VJP), NaN-free.

    Design. Force closure <=> G is onto and there is a strictly internal force
    (theory.md 2.2). The metric has one term for each, ``M = combine(V, q)``:

    * ``V``, the internal-force margin, is the log-barrier (theory.md 2.2.4) solution
      of the phase-1 problem

          V* = max_{f, t, s}  t - kappa s
               s.t.  P_i(f) - t I  >= 0     (every contact's LMI block, shifted by t)
                     |G f| <= s,  sum_i f_in = 1,

      i.e. the largest eigenvalue margin ``min_i (mu f_in - |f_it|)`` of a force with
      unit total normal force, less kappa times the net wrench it leaves. Without the
      slack ``s`` the problem is the exact margin t* (``G f = 0``), but that is
      infeasible, t* = -inf, for e.g. coincident or all-parallel contacts; the slack
      makes it feasible everywhere, so V is finite and has a gradient toward closure
      far from it. It is an *exact* penalty: V* = t* whenever kappa exceeds the
      multiplier of ``G f = 0`` (kappa = 10 reproduces the exact verdict on >99% of
      random grasps, see experiments/fc_agreement.py). The barrier problem
      ``min -(t - kappa s)/eps - sum_i log det(P_i - t I) - log(s^2 - |G f|^2)``
      (``log det`` of the 2x2 friction block is ``log((mu f_n - t)^2 - |f_t|^2)``) is
      solved by path following: eps from 1 down to ``eps`` in ``n_stages`` geometric
      stages of ``steps_per_stage`` damped Newton steps, then ``n_final`` more, all a
      fixed, branch-free count. We return ``t - kappa s`` at that strictly feasible
      point: a certified lower bound of V*, within the central-path duality gap
      ``nu eps`` (nu = 2K + 2 the barrier parameter; 1.4e-4 for K = 6). A lower bound,
      not the gap's centre, because t* = 0 exactly is common (the best internal force
      leaves a contact unloaded) and must come out negative: measured, the centre gave
      ~0.5% false positives, eps = 1e-4 ~0.5% false negatives, eps = 1e-5 ~0.1% in all.
      (Returning the barrier *value*, as the envelope theorem would favour, is biased by
      ``eps sum log(slack)``, which varies across grasps and spoils the sign.)
    * ``q`` (:func:`onto_quality`) is a smooth lower bound of ``lambda_min(G G^T / K)``
      that is <= 0 when G is not onto. V alone cannot see ontoness: three collinear
      contacts squeezing have V > 0 but cannot resist a torque about their line.
    * ``combine``: ``M = V`` where ``V <= 0`` (no onto influence far from closure,
      where its gradient would pull toward degenerate grasps), ``M = V h`` with
      ``h = q / (q + onto_ref)`` where ``V >= blend h``, and a C^1 blend in between.
      The product mirrors the bound ``eps_FC >~ t* sigma_min(G)`` (perturbing an
      internal force to resist a wrench w costs ``|G^+ w| <= |w| / sigma_min``) and
      ranks grasps much better than V alone (Spearman with Ferrari-Canny L1: ~0.9 vs
      ~0.8 in the study). Its sign is the verdict: positive iff V > 0 and q > 0.

    Coordinates. Forces are taken in *object-frame* coordinates (the grasp matrix of
    :func:`jaxgrasp.grasp.grasp_matrix_from_frames` with identity rotations); the
    cones depend on the normal only, so no tangent frame (with its unavoidable
    hairy-ball pole) enters the metric or its gradient. Torques are about the contacts'
    centroid, divided by their RMS distance from it, so M is invariant to rigid motions
    and scaling of the contact set. Zero normals are replaced by e_z (finite, meaningless).

    Gradients. The custom VJP differentiates the central-path point by the implicit
    function theorem on the KKT system (one (n+1)x(n+1) solve and a mixed second
    derivative), never through the Newton iterations; the onto term is ordinary autodiff.
    First order only: ``jax.test_util.check_grads(..., order=1, modes=("rev",))``.

    Args:
      points: (..., K, 3) contact points, object frame.
      normals: (..., K, 3) inward normals (into the object), any positive length.
      mu: friction coefficient, scalar or (...).
      model: "point_friction" (default), "soft_finger" or "frictionless" (static).
      gamma: torsion coefficient (a length) for soft_finger, scalar or (...).
      kappa: penalty on the net wrench of the internal force (exact-penalty weight).
      eps: final barrier parameter; smaller is closer to the exact margin, less smooth.
      onto_delta, onto_ref: regulariser and scale of the onto term.
      blend: width (in units of h) of the C^1 blend between ``V`` and ``V h``.
      n_stages, steps_per_stage, n_final: the fixed Newton schedule.

    Returns:
      (...,) metric, dtype of the inputs; > 0 iff judged force closure.
    """
    points, normals, mu, gamma, _ = _prepare(points, normals, mu, gamma, model)
    cfg = _Config(model, float(kappa), float(eps), 1.0, int(n_stages),
                  int(steps_per_stage), int(n_final))
    fun = _MetricFn(cfg, float(onto_delta), float(onto_ref), float(blend))
    return _batched(fun, points, normals, mu, gamma)


def dexgraspnet_fc_energy(points, normals):
    """Baseline: DexGraspNet's force-closure energy ``E_fc = |G n|^2`` (...,); lower better.

    The squared norm of the net object wrench of unit normal forces (no friction, no
    cone): ``G`` the point-contact grasp matrix in object-frame coordinates, torques
    about the object origin, unscaled, ``n`` the stacked unit normals (Wang et al., 2023,
    "DexGraspNet", Eq. for E_fc). Provided for comparison: it is zero for many grasps
    that are not force closure (e.g. two antipodal contacts without friction) and has no
    sign verdict.
    """
    points, normals, mu, gamma, _ = _prepare(points, normals, 1.0, None, "point_friction")
    return _batched(_EnergyFn(), points, normals, mu, gamma)


# --------------------------------------------------------------------------------------
# Holding a test force at the centre of mass (the DexGraspBench shake)
# --------------------------------------------------------------------------------------

_TEST_DIRECTIONS = (
    (1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
    (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0),
)


def _chol_solve(A, b):
    """Solve A x = b for small SPD A (..., n, n), b (..., n): an unrolled Cholesky.

    Elementwise over the batch (XLA fuses it into a few loops), unlike a batched
    ``linalg.solve`` that the CPU backend runs matrix by matrix.
    """
    n = A.shape[-1]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = A[..., j, j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(jnp.maximum(s, jnp.finfo(A.dtype).tiny))
        for i in range(j + 1, n):
            L[i][j] = (A[..., i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[..., i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x, axis=-1)


def _barrier_objective(W, b, lam, rho, tau):
    r = jnp.einsum("...ij,...j->...i", W, lam) - b
    return jnp.sum(lam - tau * jnp.log(lam), -1) + 0.5 * rho * jnp.sum(r * r, -1)


def _penalized_lp(W, b, rho, taus, steps_per_tau):
    """min_{lam >= 0} 1^T lam + rho/2 |W lam - b|^2 by barrier Newton steps.

    W (..., 6, N), b (..., 6). Each Newton step solves with H = rho W^T W + diag(tau /
    lam^2) through the Woodbury identity (a 6 x 6 Cholesky), then a fraction-to-boundary
    step. Returns lam (..., N) at the last (smallest) tau.
    """
    N = W.shape[-1]
    lam = jnp.full(W.shape[:-2] + (N,), 1.0 / N, W.dtype)
    eye = jnp.broadcast_to(jnp.eye(W.shape[-2], dtype=W.dtype), W.shape[:-1] + W.shape[-2:-1])
    for tau in taus:
        for _ in range(steps_per_tau):
            r = jnp.einsum("...ij,...j->...i", W, lam) - b
            g = 1.0 + rho * jnp.einsum("...ij,...i->...j", W, r) - tau / lam
            Dinv = lam * lam / tau  # (..., N)
            WD = W * Dinv[..., None, :]  # W D^-1
            M = eye / rho + jnp.einsum("...in,...jn->...ij", WD, W)
            u = _chol_solve(M, jnp.einsum("...in,...n->...i", WD, g))
            dlam = -(Dinv * g - jnp.einsum("...in,...i->...n", WD, u))
            ratio = jnp.where(dlam < 0, -lam / jnp.where(dlam < 0, dlam, -1.0), jnp.inf)
            alpha = jnp.minimum(1.0, 0.95 * jnp.min(ratio, axis=-1))
            # Branch-free line search: the best of four step lengths (and of not
            # moving), so every step decreases the barrier objective.
            best_lam = lam
            best_phi = _barrier_objective(W, b, lam, rho, tau)
            for frac in (1.0, 0.5, 0.25, 0.1):
                cand = jnp.maximum(lam + (frac * alpha)[..., None] * dlam, 1e-30)
                phi = _barrier_objective(W, b, cand, rho, tau)
                better = phi < best_phi  # False for NaN
                best_lam = jnp.where(better[..., None], cand, best_lam)
                best_phi = jnp.where(better, phi, best_phi)
            lam = best_lam
    return lam


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def _lp_value(W, b, rho, taus, steps_per_tau):
    lam = _penalized_lp(W, b, rho, taus, steps_per_tau)
    r = jnp.einsum("...ij,...j->...i", W, lam) - b
    return jnp.sum(lam, -1) + 0.5 * rho * jnp.sum(r * r, -1)


def _lp_value_fwd(W, b, rho, taus, steps_per_tau):
    lam = jax.lax.stop_gradient(_penalized_lp(W, b, rho, taus, steps_per_tau))
    r = jnp.einsum("...ij,...j->...i", W, lam) - b
    v = jnp.sum(lam, -1) + 0.5 * rho * jnp.sum(r * r, -1)
    return v, (lam, r)


def _lp_value_bwd(rho, taus, steps_per_tau, res, gv):
    # Envelope theorem at the barrier optimum (the barrier does not depend on W, b).
    lam, r = res
    gW = (gv * rho)[..., None, None] * r[..., :, None] * lam[..., None, :]
    gb = -(gv * rho)[..., None] * r
    return gW, gb


_lp_value.defvjp(_lp_value_fwd, _lp_value_bwd)


def need_to_hold(points, normals, mu, center, char_length=None, *, num_edges=8,
                    rho=1e3, taus=(1.0, 0.2, 0.04, 0.008), steps_per_tau=3):
    """Least total normal force that holds a unit push through ``center``, per direction.

    The validation protocol (DexGraspBench) pushes the object through its centre of
    mass along +-x, +-y, +-z. For each push this is the LP of theory 2.2.4 (minimum
    contact forces), ``min sum_i f_in  s.t.  G f = -(d, 0),  f_i in the friction
    pyramid``, with the torque taken about ``center``: how hard the contacts must press
    (N per N of push) to hold it. Contacts far from the centre of mass, or cones that
    barely span a direction, need much more. Measured on synthesized Menagerie Allegro
    and Shadow grasps (``experiments/ablation_hold.py``, seven hand/object rows), the
    status-ok quarter that needs the least held 64-100% in physics, the quarter that
    needs the most 18-71%: about as sharp a ranking as the force-closure metric's. As
    a polish term (``EnergyWeights.hold``) it raised held raw 64.3 -> 68.3% pooled but
    cost status-ok grasps and time, so it is opt-in.

    Smooth and batched: the equality is a quadratic penalty ``rho / 2 |G f + w|^2``, the
    positivity a log barrier followed down ``taus`` (fixed step counts, a branch-free
    line search per step), so the value is finite where no force holds the push (then
    about rho/2 x the squared wrench shortfall, at most rho/2); its gradient is the
    envelope theorem's. With the defaults (float32-safe) the value is within the barrier
    gap ``K num_edges taus[-1]`` above and ~20% below the LP's (the penalty lets a large
    need fall short); pass a larger ``rho`` and a longer ``taus`` for the LP itself.

    Args:
        points: (..., K, 3) contact points.
        normals: (..., K, 3) inward unit normals (into the object).
        mu: friction coefficient; the pyramid of ``num_edges`` edges is inscribed in the
            cone (its edges lie on it), tangents from `jaxgrasp.contact.contact_rotations`.
        center: (..., 3) centre of mass (the point the push goes through).
        char_length: torque scale (m) of the balance rows (conditioning); default the
            RMS distance of the contacts from ``center``.

    Returns:
        (..., 6) need per push (+x, -x, +y, -y, +z, -z), N per N.
    """
    from .contact import contact_rotations

    points = jnp.asarray(points)
    dtype = points.dtype if jnp.issubdtype(points.dtype, jnp.floating) else jnp.float32
    points = points.astype(dtype)
    normals = jnp.asarray(normals, dtype)
    center = jnp.asarray(center, dtype)
    if points.ndim < 2 or points.shape[-1] != 3 or normals.shape[-2:] != points.shape[-2:]:
        raise ValueError(f"points and normals must be (..., K, 3) alike, got {points.shape} "
                         f"and {normals.shape}")
    if center.ndim < 1 or center.shape[-1] != 3:
        raise ValueError(f"center must be (..., 3), got {center.shape}")
    K = points.shape[-2]
    batch = jnp.broadcast_shapes(points.shape[:-2], normals.shape[:-2], center.shape[:-1])
    points = jnp.broadcast_to(points, batch + (K, 3))
    normals = jnp.broadcast_to(normals, batch + (K, 3))
    center = jnp.broadcast_to(center, batch + (3,))
    r = points - center[..., None, :]  # (..., K, 3)
    if char_length is None:
        L = jnp.sqrt(jnp.mean(jnp.sum(r * r, -1), -1) + 1e-8)  # (...,)
    else:
        L = jnp.broadcast_to(jnp.asarray(char_length, dtype), batch)
    R = contact_rotations(normals)  # (..., K, 3, 3) columns (t1, t2, n)
    E = int(num_edges)
    a = 2 * jnp.pi * jnp.arange(E, dtype=dtype) / E
    ca = jnp.cos(a).reshape((1,) * (len(batch) + 1) + (E, 1))
    sa = jnp.sin(a).reshape((1,) * (len(batch) + 1) + (E, 1))
    mu_e = jnp.asarray(mu, dtype)
    # Edges on the cone: n + mu (cos a t1 + sin a t2), unit normal component each.
    e = R[..., None, :, 2] + mu_e * (ca * R[..., None, :, 0] + sa * R[..., None, :, 1])
    tq = jnp.cross(jnp.broadcast_to(r[..., None, :], e.shape), e) / L[..., None, None, None]
    Wc = jnp.concatenate([e, tq], axis=-1)  # (..., K, E, 6)
    W = jnp.swapaxes(Wc.reshape(batch + (K * E, 6)), -1, -2)  # (..., 6, K E)
    d = jnp.asarray(_TEST_DIRECTIONS, dtype)  # (6, 3)
    b = -jnp.concatenate([d, jnp.zeros_like(d)], axis=-1)  # (6 pushes, 6)
    Wd = jnp.broadcast_to(W[..., None, :, :], batch + (6, 6, K * E))
    bd = jnp.broadcast_to(b, batch + (6, 6))
    return _lp_value(Wd, bd, float(rho), tuple(float(t) for t in taus), int(steps_per_tau))
