"""Exact grasp analysis (theory.md sections 2.2-2.6): NumPy/SciPy/Clarabel, not traced.

These are the reference checks a synthesized grasp is judged by, not the smooth metric
the optimizer follows (that is :mod:`.metrics`). Every function takes batches of grasps
``points, normals (..., K, 3)`` and loops over them in Python; results have the batch
shape ``(...)``.

Methods and tolerances (module constants, all dimensionless):

- Ranks use the SVD with singular values counted when ``s > RANK_RTOL * s_max``.
- Force closure (theory 2.2): G onto (rank 6) and a *strictly* internal force exists.
  The second part is the second-order cone program on the exact cones

      t* = max t  s.t.  G f = 0,  sum_i f_iz = 1,  margin_i(f_i) >= t for every contact,

  with ``margin = mu f_z - |f_t|`` (point_friction), additionally
  ``gamma f_z - |tau_z|`` (soft_finger), ``f_z`` (frictionless), solved by Clarabel with
  gap/feasibility tolerances ``SOLVER_TOL``. The grasp is force closure iff the rank is
  6 and ``t* > FC_TOL``; ``t*`` is in the units of a force whose normal components sum
  to 1, so ``FC_TOL = 1e-7`` sits two orders above the solver's accuracy and far below
  the margin of any grasp one would call force closure in practice.
- Wrench-space measures (Ferrari-Canny epsilon, volume, task ellipsoid) use the pyramid
  of ``num_edges`` edges inscribed in each cone (conservative) and qhull; the origin
  counts as inside only if every facet is farther than ``HULL_RTOL`` times the largest
  wrench norm; degenerate (flat) wrench sets give 0.

SciPy and Clarabel are imported inside the functions that use them, so that
``import jaxgrasp`` stays light.
"""

from __future__ import annotations

import jax
import numpy as np

from .contact import contact_dim, linearized_cone
from .grasp import grasp_matrix

__all__ = [
    "RANK_RTOL",
    "FC_TOL",
    "SOLVER_TOL",
    "HULL_RTOL",
    "MAX_HULL_POINTS",
    "internal_force",
    "internal_force_margin",
    "is_force_closure",
    "is_form_closure",
    "internal_force_basis",
    "ferrari_canny",
    "weakest_wrench_direction",
    "wrench_space_volume",
    "task_ellipsoid_quality",
    "max_force_along",
    "min_contact_forces",
    "planar_grasp_matrix",
    "is_force_closure_planar",
    "is_manipulable",
    "internal_motions",
    "structural_forces",
]

# Jitted once per (shape, model): op-by-op eager dispatch compiles every primitive for
# each new contact count, measured ~2.8 s against ~0.8 s for one jit compile.
_grasp_matrix = jax.jit(grasp_matrix, static_argnames=("model",))

RANK_RTOL = 1e-9
FC_TOL = 1e-7
SOLVER_TOL = 1e-10
HULL_RTOL = 1e-9
#: Largest point set handed to qhull (Minkowski sums are pruned to hull vertices after
#: every contact; beyond this a ValueError says to use fewer edges or contacts).
MAX_HULL_POINTS = 200_000


# --------------------------------------------------------------------------------------
# Linear algebra
# --------------------------------------------------------------------------------------


def _rank(A: np.ndarray) -> int:
    s = np.linalg.svd(A, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 0
    return int(np.sum(s > RANK_RTOL * s[0]))


def _null_space(A: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n, n - r) of N(A) for A (p, n), by SVD."""
    A = np.asarray(A, dtype=float)
    if A.ndim != 2:
        raise ValueError(f"expected a matrix, got shape {A.shape}")
    _, s, Vt = np.linalg.svd(A)
    r = 0 if s.size == 0 or s[0] == 0.0 else int(np.sum(s > RANK_RTOL * s[0]))
    return Vt[r:].T.copy()


def _row_basis(A: np.ndarray) -> np.ndarray:
    """Independent combinations of the rows of A: U_r^T A (r, n); same null space."""
    U, s, _ = np.linalg.svd(A, full_matrices=False)
    r = 0 if s.size == 0 or s[0] == 0.0 else int(np.sum(s > RANK_RTOL * s[0]))
    return U[:, :r].T @ A


def internal_force_basis(G) -> np.ndarray:
    """Internal forces ``N(G)``: orthonormal basis (n, n - rank G) of G (6, n), by SVD."""
    return _null_space(G)


def internal_motions(J_H) -> np.ndarray:
    """Internal motions ``N(J_H)`` (n_joints, n_joints - rank): joint rates that move
    no contact along a transmitted direction (theory 2.4)."""
    return _null_space(J_H)


def structural_forces(J_H) -> np.ndarray:
    """Structural forces ``N(J_H^T)`` (K*m, K*m - rank): contact forces that need no
    joint torque, borne by the hand's structure (theory 2.5)."""
    return _null_space(np.asarray(J_H, dtype=float).T)


def is_manipulable(J_H, G) -> np.ndarray:
    """Whether ``R(G^T) subset R(J_H)`` (theory 2.4): every object motion is produced by
    some joint motion. Rank test ``rank [J_H, G^T] == rank J_H``.

    Args:
      J_H: (..., K*m, n_joints); G: (..., 6, K*m). Returns bool (...).
    """
    J_H = np.asarray(J_H, dtype=float)
    G = np.asarray(G, dtype=float)
    batch = np.broadcast_shapes(J_H.shape[:-2], G.shape[:-2])
    J = np.broadcast_to(J_H, batch + J_H.shape[-2:]).reshape((-1,) + J_H.shape[-2:])
    Gb = np.broadcast_to(G, batch + G.shape[-2:]).reshape((-1,) + G.shape[-2:])
    out = [_rank(np.hstack([j, g.T])) == _rank(j) for j, g in zip(J, Gb)]
    return np.array(out, dtype=bool).reshape(batch)


# --------------------------------------------------------------------------------------
# Batching helpers
# --------------------------------------------------------------------------------------


class _Batch:
    """Flattened batch of grasps with their grasp matrices and coefficients."""

    def __init__(self, points, normals, mu, model, gamma, char_length, center):
        p = np.asarray(points, dtype=float)
        n = np.asarray(normals, dtype=float)
        shape = np.broadcast_shapes(p.shape, n.shape)
        if len(shape) < 2 or shape[-1] != 3:
            raise ValueError(f"points/normals must be (..., K, 3), got {shape}")
        self.batch, self.K = shape[:-2], shape[-2]
        self.model, self.m = model, contact_dim(model)
        N = int(np.prod(self.batch, dtype=int))
        self.N = N
        p = np.broadcast_to(p, shape).reshape(N, self.K, 3)
        n = np.broadcast_to(n, shape).reshape(N, self.K, 3)
        self.center = None
        if center is not None:
            self.center = np.broadcast_to(np.asarray(center, float), self.batch + (3,))
            self.center = self.center.reshape(N, 3)
        self.L = None
        if char_length is not None:
            self.L = np.broadcast_to(np.asarray(char_length, float), self.batch)
            self.L = self.L.reshape(N)
        # float64 even where the caller has not enabled x64: rank tests and the
        # solvers' tolerances assume it (float32 noise would make rank 5 look like 6).
        with jax.enable_x64(True):
            self.G = np.asarray(_grasp_matrix(p, n, model, self.center, self.L))
        self.mu = self._per_contact(mu if model != "frictionless" else 0.0, "mu")
        self.gamma = None
        if model == "soft_finger":
            if gamma is None:
                raise ValueError("gamma is required for soft_finger")
            self.gamma = self._per_contact(gamma, "gamma")

    def _per_contact(self, c, name):
        if c is None:
            raise ValueError(f"{name} is required for model {self.model!r}")
        c = np.asarray(c, dtype=float)
        return np.broadcast_to(c, self.batch + (self.K,)).reshape(self.N, self.K)

    def scale_wrench(self, F, i):
        """Physical wrench(es) (6,) -> the torque-scaled coordinates of G."""
        F = np.array(F, dtype=float)
        if self.L is not None:
            F[..., 3:] = F[..., 3:] / self.L[i]
        return F

    def per_grasp(self, F, name):
        F = np.asarray(F, dtype=float)
        if F.shape[-1:] != (6,):
            raise ValueError(f"{name} must be (..., 6), got {F.shape}")
        return np.broadcast_to(F, self.batch + (6,)).reshape(self.N, 6)

    def reshape(self, values, dtype=float):
        return np.asarray(values, dtype=dtype).reshape(self.batch)


# --------------------------------------------------------------------------------------
# Conic programs (Clarabel)
# --------------------------------------------------------------------------------------


def _cone_rows(b: _Batch, i: int, ncols: int, t_col: int | None):
    """Friction-cone constraints of grasp i as (A_nonneg, A_soc) with ``s = -A x >= 0``
    resp. in the SOC; ``t_col`` (if given) subtracts t from every margin."""
    K, m, model = b.K, b.m, b.model
    nonneg, soc = [], []
    for k in range(K):
        o = k * m
        if model == "frictionless":
            row = np.zeros(ncols)
            row[o] = -1.0  # f_z - t >= 0
            if t_col is not None:
                row[t_col] = 1.0
            nonneg.append(row)
            continue
        r0, r1, r2 = np.zeros(ncols), np.zeros(ncols), np.zeros(ncols)
        r0[o + 2] = -b.mu[i, k]  # (mu f_z - t, f_x, f_y) in SOC(3)
        if t_col is not None:
            r0[t_col] = 1.0
        r1[o], r2[o + 1] = -1.0, -1.0
        soc += [r0, r1, r2]
        if model == "soft_finger":
            for sgn in (1.0, -1.0):  # gamma f_z - t -+ tau_z >= 0
                row = np.zeros(ncols)
                row[o + 2] = -b.gamma[i, k]
                row[o + 3] = sgn
                if t_col is not None:
                    row[t_col] = 1.0
                nonneg.append(row)
    A_nn = np.array(nonneg).reshape(-1, ncols)
    A_soc = np.array(soc).reshape(-1, ncols)
    return A_nn, A_soc


def _solve_conic(c, A_eq, b_eq, A_nn, b_nn, A_soc):
    """min c^T x s.t. A_eq x = b_eq, b_nn - A_nn x >= 0, -A_soc x in SOC(3)^k.

    Returns (status name, x, objective)."""
    import clarabel
    import scipy.sparse as sp

    A = np.vstack([A_eq, A_nn, A_soc])
    bvec = np.concatenate([b_eq, b_nn, np.zeros(len(A_soc))])
    cones = [clarabel.ZeroConeT(len(A_eq))]
    if len(A_nn):
        cones.append(clarabel.NonnegativeConeT(len(A_nn)))
    cones += [clarabel.SecondOrderConeT(3)] * (len(A_soc) // 3)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = SOLVER_TOL
    settings.tol_feas = SOLVER_TOL
    n = len(c)
    solver = clarabel.DefaultSolver(
        sp.csc_matrix((n, n)),
        np.asarray(c, float),
        sp.csc_matrix(A),
        bvec,
        cones,
        settings,
    )
    sol = solver.solve()
    return str(sol.status), np.asarray(sol.x), float(sol.obj_val)


_SOLVED = ("Solved", "AlmostSolved")
_INFEASIBLE = ("PrimalInfeasible", "AlmostPrimalInfeasible")


def _normal_selector(b: _Batch) -> np.ndarray:
    sel = np.zeros(b.K * b.m)
    sel[(0 if b.model == "frictionless" else 2) :: b.m] = 1.0
    return sel


def _margin(b: _Batch, i: int) -> float:
    return _margin_solution(b, i)[0]


def _margin_solution(b: _Batch, i: int) -> tuple[float, np.ndarray]:
    """(t*, the internal force attaining it (K*m,), nan where t* is not finite)."""
    n = b.K * b.m
    ncols = n + 1
    Geq = _row_basis(b.G[i])
    A_eq = np.vstack(
        [np.hstack([Geq, np.zeros((len(Geq), 1))]), np.append(_normal_selector(b), 0.0)]
    )
    b_eq = np.append(np.zeros(len(Geq)), 1.0)
    A_nn, A_soc = _cone_rows(b, i, ncols, t_col=n)
    c = np.zeros(ncols)
    c[n] = -1.0
    status, x, _ = _solve_conic(c, A_eq, b_eq, A_nn, np.zeros(len(A_nn)), A_soc)
    if status in _SOLVED:
        return float(x[n]), np.asarray(x[:n], float)
    return (-np.inf if status in _INFEASIBLE else np.nan), np.full(n, np.nan)


def internal_force_margin(
    points,
    normals,
    mu,
    model="point_friction",
    gamma=None,
    char_length=None,
    center=None,
) -> np.ndarray:
    """Largest cone margin ``t*`` of an internal force (see the module docstring).

    ``t* = max t`` over internal forces ``G f = 0`` with normal forces summing to 1 and
    every contact's margin (``mu f_z - |f_t|``, and ``gamma f_z - |tau_z|`` for the soft
    finger, ``f_z`` frictionless) at least t. ``t* > 0`` iff a strictly internal force
    exists; ``-inf`` where no internal force with positive total normal force exists,
    ``nan`` where the solver fails. Exact cones, Clarabel SOCP.

    Args:
      points, normals: (..., K, 3) contacts (inward normals) in the object frame.
      mu: friction coefficient, scalar or (..., K); gamma likewise (soft_finger).
      model, char_length, center: as in :func:`jaxgrasp.grasp_matrix`.

    Returns:
      float (...).
    """
    return internal_force(points, normals, mu, model, gamma, char_length, center)[1]


def internal_force(
    points,
    normals,
    mu,
    model="point_friction",
    gamma=None,
    char_length=None,
    center=None,
) -> tuple[np.ndarray, np.ndarray]:
    """The most robust internal force (theory 2.2.5): the maximizer of
    `internal_force_margin`.

    ``f`` satisfies ``G f = 0`` (zero net wrench on the object), its normal components
    sum to 1, and it lies as deep inside every friction cone as possible: the squeeze a
    hand should apply, scaled to the grip force wanted.

    Returns:
      (f (..., K, m) in contact-frame coordinates (see `jaxgrasp.contact`), t* (...)).
      Where no internal force with positive normal forces exists, f is nan and t* is
      ``-inf``.
    """
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    sols = [_margin_solution(b, i) for i in range(b.N)]
    f = np.array([x for _, x in sols]).reshape(b.batch + (b.K, b.m))
    return f, b.reshape([t for t, _ in sols])


def is_force_closure(
    points,
    normals,
    mu,
    model="point_friction",
    gamma=None,
    char_length=None,
    center=None,
) -> np.ndarray:
    """Exact force-closure test (theory 2.2): bool (...).

    Force closure iff ``rank G = 6`` (``RANK_RTOL``) and a strictly internal force exists
    (``internal_force_margin > FC_TOL``), on the true (not linearized) cones. With
    ``model="frictionless"`` this is form closure. Arguments as in
    :func:`internal_force_margin`.
    """
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    out = [_rank(b.G[i]) == 6 and _margin(b, i) > FC_TOL for i in range(b.N)]
    return b.reshape(out, bool)


def is_form_closure(points, normals, char_length=None, center=None) -> np.ndarray:
    """Form closure (theory 2.2.2): the frictionless contact wrenches positively span R^6.

    Fast fail below 7 contacts (Caratheodory: positive spanning of R^6 needs 7 vectors).
    Otherwise rank 6 and the LP ``max t s.t. G f = 0, sum f = 1, f_i >= t`` (HiGHS) has
    ``t* > FC_TOL``. bool (...).
    """
    from scipy.optimize import linprog

    b = _Batch(points, normals, None, "frictionless", None, char_length, center)
    if b.K < 7:
        return np.zeros(b.batch, dtype=bool)
    out = []
    for i in range(b.N):
        G = b.G[i]
        if _rank(G) < 6:
            out.append(False)
            continue
        Geq = _row_basis(G)
        K = b.K
        A_eq = np.vstack(
            [np.hstack([Geq, np.zeros((6, 1))]), np.append(np.ones(K), 0.0)]
        )
        b_eq = np.append(np.zeros(6), 1.0)
        A_ub = np.hstack([-np.eye(K), np.ones((K, 1))])  # t - f_i <= 0
        c = np.zeros(K + 1)
        c[-1] = -1.0
        bounds = [(None, None)] * K + [(None, 1.0)]
        res = linprog(
            c, A_ub=A_ub, b_ub=np.zeros(K), A_eq=A_eq, b_eq=b_eq, bounds=bounds
        )
        out.append(bool(res.status == 0 and -res.fun > FC_TOL))
    return b.reshape(out, bool)


# --------------------------------------------------------------------------------------
# Wrench spaces and quality measures (theory 2.2.3)
# --------------------------------------------------------------------------------------


def _affine_basis(X: np.ndarray):
    """(mean, basis (d, 6)) of the affine hull of the rows of X."""
    mean = X.mean(axis=0)
    Y = X - mean
    _, s, Vt = np.linalg.svd(Y, full_matrices=False)
    scale = max(np.abs(X).max(), 1e-300)
    d = int(np.sum(s > RANK_RTOL * scale * np.sqrt(len(X))))
    return mean, Vt[:d]


def _qhull(Y: np.ndarray):
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(Y)
    except QhullError:  # precision trouble on nearly degenerate input: joggle
        return ConvexHull(Y, qhull_options="QJ")


def _hull_vertices(X: np.ndarray) -> np.ndarray:
    """The vertices of conv(X), found in X's own affine hull (any dimension)."""
    mean, basis = _affine_basis(X)
    d = len(basis)
    if d == 0:
        return X[:1]
    Y = (X - mean) @ basis.T
    if d == 1:
        return X[[np.argmin(Y[:, 0]), np.argmax(Y[:, 0])]]
    return X[_qhull(Y).vertices]


def _edge_wrenches(b: _Batch, num_edges: int) -> np.ndarray:
    """(N, K, k, 6) wrenches of every pyramid edge (unit normal force) of every contact."""
    if b.model == "frictionless":
        E = np.ones((b.N, b.K, 1, 1))
    else:
        gamma = None if b.gamma is None else b.gamma
        E = np.asarray(linearized_cone(b.mu, num_edges, b.model, gamma=gamma))
    Gi = b.G.reshape(b.N, 6, b.K, b.m)
    return np.einsum("nckm,nkme->nkec", Gi, E)


def _wrench_hull(W: np.ndarray, norm: str):
    """qhull of the L1 or Linf wrench space of edge wrenches W (K, k, 6), or None when
    the set is flat (affine dimension < 6)."""
    K = W.shape[0]
    if norm == "L1":
        X = W.reshape(-1, 6)
    elif norm == "Linf":
        X = np.zeros((1, 6))
        for k in range(K):
            P = np.vstack([np.zeros((1, 6)), W[k]])
            X = (X[:, None, :] + P[None, :, :]).reshape(-1, 6)
            if len(X) > MAX_HULL_POINTS:
                raise ValueError(
                    f"Minkowski sum with {len(X)} points exceeds MAX_HULL_POINTS; "
                    "use fewer edges or contacts"
                )
            X = _hull_vertices(X)
    else:
        raise ValueError(f"norm must be 'L1' or 'Linf', got {norm!r}")
    _, basis = _affine_basis(X)
    if len(basis) < 6:
        return None, X
    return _qhull(X), X


def _facets(b, num_edges, norm):
    """Per grasp: (facet normals a (F, 6), offsets (F,) with a.x + off <= 0 inside,
    scale) or None when degenerate."""
    W = _edge_wrenches(b, num_edges)
    out = []
    for i in range(b.N):
        hull, X = _wrench_hull(W[i], norm)
        if hull is None:
            out.append(None)
            continue
        eq = hull.equations
        out.append((eq[:, :6], eq[:, 6], np.linalg.norm(X, axis=1).max(), hull.volume))
    return out


def ferrari_canny(
    points,
    normals,
    mu,
    norm="L1",
    num_edges=8,
    char_length=None,
    center=None,
    model="point_friction",
    gamma=None,
) -> np.ndarray:
    """Ferrari-Canny epsilon (theory 2.2.3): distance from the origin to the boundary of
    the wrench space W, 0 when the origin is not strictly inside or W is flat.

    ``norm="L1"``: W is the convex hull of the union of all contacts' edge wrenches
    (normal forces summing to at most 1). ``norm="Linf"``: the Minkowski sum of each
    contact's ``conv(0, edge wrenches)`` (every normal force at most 1); it is built
    contact by contact, pruned to hull vertices after each (the sum of 4 contacts with
    8 edges has ~3.5k vertices, not 9^4 points), but the final 6D hull's facet count
    explodes: measured on 2 cores, 4 contacts take ~1 s with 4 edges, ~8 s with 6 and
    ~30 s with 8; use few edges for Linf with K >= 4. A ValueError is raised above
    ``MAX_HULL_POINTS`` points before pruning. Pyramids of ``num_edges`` edges inscribed in the cones,
    so epsilon is conservative. Torque rows are divided by ``char_length`` if given
    (epsilon depends on that choice; pass the object's size for scale-free values).

    Returns:
      float (...).
    """
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    out = []
    for f in _facets(b, num_edges, norm):
        if f is None:
            out.append(0.0)
            continue
        _, off, scale, _ = f
        eps = float(-off.max())
        out.append(eps if eps > HULL_RTOL * scale else 0.0)
    return b.reshape(out)


def weakest_wrench_direction(
    points,
    normals,
    mu,
    norm="L1",
    num_edges=8,
    char_length=None,
    center=None,
    model="point_friction",
    gamma=None,
) -> np.ndarray:
    """Unit wrench direction (..., 6) of the facet nearest the origin (theory 2.2.3: the
    direction the grasp resists worst); the wrench ``ferrari_canny * u`` lies on the
    boundary of W. nan where epsilon is 0. Arguments as :func:`ferrari_canny`; the
    direction is in the torque-scaled coordinates of W."""
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    out = []
    for f in _facets(b, num_edges, norm):
        if f is None or -f[1].max() <= HULL_RTOL * f[2]:
            out.append(np.full(6, np.nan))
            continue
        out.append(f[0][np.argmax(f[1])])
    return np.array(out).reshape(b.batch + (6,))


def wrench_space_volume(
    points,
    normals,
    mu,
    norm="L1",
    num_edges=8,
    char_length=None,
    center=None,
    model="point_friction",
    gamma=None,
) -> np.ndarray:
    """6-volume of the wrench space W (arguments as :func:`ferrari_canny`); 0 if flat."""
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    return b.reshape([0.0 if f is None else f[3] for f in _facets(b, num_edges, norm)])


def task_ellipsoid_quality(
    points,
    normals,
    mu,
    Sigma,
    norm="L1",
    num_edges=8,
    char_length=None,
    center=None,
    mean=None,
    model="point_friction",
    gamma=None,
) -> np.ndarray:
    """Largest ``eps`` such that the task ellipsoid ``(x - m)^T Sigma^-1 (x - m) <= eps``
    fits in W (theory 2.2.3), from the hull facets ``a.x + off <= 0``:
    ``eps = min_facets (-off - a.m)^2 / (a^T Sigma a)``; 0 when ``m`` (default the
    origin) is not strictly inside or W is flat. ``Sigma = I`` gives ``ferrari_canny^2``.
    Sigma (6, 6) SPD, in the same (torque-scaled) wrench coordinates as W.
    """
    Sigma = np.asarray(Sigma, dtype=float)
    if Sigma.shape != (6, 6):
        raise ValueError(f"Sigma must be (6, 6), got {Sigma.shape}")
    m0 = np.zeros(6) if mean is None else np.asarray(mean, dtype=float)
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    out = []
    for f in _facets(b, num_edges, norm):
        if f is None:
            out.append(0.0)
            continue
        a, off, scale, _ = f
        dist = -off - a @ m0
        if dist.min() <= HULL_RTOL * scale:
            out.append(0.0)
            continue
        out.append(float(np.min(dist**2 / np.einsum("fi,ij,fj->f", a, Sigma, a))))
    return b.reshape(out)


def max_force_along(
    points,
    normals,
    mu,
    direction_wrench,
    model="point_friction",
    gamma=None,
    char_length=None,
    center=None,
    num_edges=None,
) -> np.ndarray:
    """Virtual contact (theory 2.2.3): the largest alpha with ``G f = alpha F`` for
    contact forces in the cones with normal forces summing to at most 1 (>= 0 always,
    f = 0 gives alpha = 0).

    ``num_edges=None`` solves the exact SOCP (Clarabel); an integer uses the inscribed
    pyramids and an LP (HiGHS), a lower bound converging as edges grow. ``F`` is a
    physical wrench (..., 6), force first; ``char_length`` only conditions the problem.
    Returns float (...).
    """
    from scipy.optimize import linprog

    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    F = b.per_grasp(direction_wrench, "direction_wrench")
    n = b.K * b.m
    out = []
    for i in range(b.N):
        Fi = b.scale_wrench(F[i], i)
        if num_edges is None:
            A_eq = _row_basis(np.hstack([b.G[i], -Fi[:, None]]))
            A_nn0, A_soc = _cone_rows(b, i, n + 1, t_col=None)
            A_nn = np.vstack([A_nn0, np.append(_normal_selector(b), 0.0)])
            b_nn = np.append(np.zeros(len(A_nn0)), 1.0)
            c = np.zeros(n + 1)
            c[n] = -1.0
            status, x, _ = _solve_conic(c, A_eq, np.zeros(len(A_eq)), A_nn, b_nn, A_soc)
            out.append(float(x[n]) if status in _SOLVED else np.nan)
        else:
            W = _edge_wrenches(b, num_edges)[i].reshape(-1, 6).T  # (6, K k)
            nl = W.shape[1]
            A_eq = np.hstack([W, -Fi[:, None]])
            c = np.zeros(nl + 1)
            c[-1] = -1.0
            A_ub = np.append(np.ones(nl), 0.0)[None, :]
            res = linprog(
                c,
                A_ub=A_ub,
                b_ub=[1.0],
                A_eq=A_eq,
                b_eq=np.zeros(6),
                bounds=[(0, None)] * (nl + 1),
            )
            out.append(float(-res.fun) if res.status == 0 else np.nan)
    return b.reshape(out)


def min_contact_forces(
    points,
    normals,
    mu,
    external_wrench,
    weights=None,
    model="point_friction",
    gamma=None,
    char_length=None,
    center=None,
):
    """Minimum contact forces (theory 2.2.4): ``min w^T f s.t. G f = -F_e, f in FC``.

    Exact cones (Clarabel SOCP). ``weights`` (..., K*m) default: 1 on every normal force
    component (minimize the total normal force). ``F_e`` is a physical wrench (..., 6).

    Returns:
      (f (..., K*m), cost (...)); where no forces balance F_e: f = nan, cost = +inf; an
      unbounded weighting gives cost = -inf.
    """
    b = _Batch(points, normals, mu, model, gamma, char_length, center)
    Fe = b.per_grasp(external_wrench, "external_wrench")
    n = b.K * b.m
    w_all = None
    if weights is not None:
        w_all = np.broadcast_to(np.asarray(weights, float), b.batch + (n,)).reshape(
            b.N, n
        )
    fs, costs = [], []
    for i in range(b.N):
        w = _normal_selector(b) if w_all is None else w_all[i]
        M = _row_basis(np.hstack([b.G[i], b.scale_wrench(Fe[i], i)[:, None]]))
        A_eq, b_eq = M[:, :n], -M[:, n]
        A_nn, A_soc = _cone_rows(b, i, n, t_col=None)
        status, x, obj = _solve_conic(w, A_eq, b_eq, A_nn, np.zeros(len(A_nn)), A_soc)
        if status in _SOLVED:
            fs.append(x)
            costs.append(obj)
        else:
            fs.append(np.full(n, np.nan))
            costs.append(-np.inf if "DualInfeasible" in status else np.inf)
    return np.array(fs).reshape(b.batch + (n,)), b.reshape(costs)


# --------------------------------------------------------------------------------------
# Planar grasps (theory 2.2, antipodal theorem)
# --------------------------------------------------------------------------------------


def planar_grasp_matrix(points, normals, center=None, char_length=None) -> np.ndarray:
    """Planar grasp matrix (..., 3, 2K) for point contacts with friction in the plane.

    Wrench rows ``(f_x, f_y, tau)``, ``tau = p x f = p_x f_y - p_y f_x`` about
    ``center``. Contact i's columns are its force coordinates ``(f_t, f_n)``, with
    ``n`` the unit inward normal and ``t = (-n_y, n_x)`` (n rotated by +90 degrees).
    """
    p = np.asarray(points, dtype=float)
    n = np.asarray(normals, dtype=float)
    shape = np.broadcast_shapes(p.shape, n.shape)
    if len(shape) < 2 or shape[-1] != 2:
        raise ValueError(f"planar points/normals must be (..., K, 2), got {shape}")
    p = np.broadcast_to(p, shape)
    n = np.broadcast_to(n, shape)
    if center is not None:
        p = p - np.asarray(center, float)[..., None, :]
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), np.finfo(float).tiny)
    t = np.stack([-n[..., 1], n[..., 0]], axis=-1)
    cols = []
    for d in (t, n):
        tau = p[..., 0] * d[..., 1] - p[..., 1] * d[..., 0]
        if char_length is not None:
            tau = tau / np.asarray(char_length, float)[..., None]
        cols.append(np.concatenate([d, tau[..., None]], axis=-1))  # (..., K, 3)
    G = np.stack(cols, axis=-1)  # (..., K, 3, 2)
    return np.moveaxis(G, -3, -2).reshape(shape[:-2] + (3, 2 * shape[-2]))


def is_force_closure_planar(
    points, normals, mu, center=None, char_length=None
) -> np.ndarray:
    """Exact planar force closure with point contacts with friction: bool (...).

    Planar cones are wedges with the two edges ``n +- mu t``, so the test is exact as an
    LP: G onto R^3 and ``max t s.t. W l = 0, sum l = 1, l >= t`` over the edge wrenches
    W (3, 2K) has ``t* > FC_TOL``.
    """
    from scipy.optimize import linprog

    G = planar_grasp_matrix(points, normals, center, char_length)
    batch, n2 = G.shape[:-2], G.shape[-1]
    K = n2 // 2
    mu = np.broadcast_to(np.asarray(mu, float), batch + (K,)).reshape(-1, K)
    out = []
    for Gi, mui in zip(G.reshape(-1, 3, n2), mu):
        if _rank(Gi) < 3:
            out.append(False)
            continue
        Gt, Gn = Gi[:, 0::2], Gi[:, 1::2]
        W = np.hstack([Gn + mui * Gt, Gn - mui * Gt])  # (3, 2K)
        A_eq = np.vstack(
            [np.hstack([W, np.zeros((3, 1))]), np.append(np.ones(2 * K), 0.0)]
        )
        b_eq = np.append(np.zeros(3), 1.0)
        A_ub = np.hstack([-np.eye(2 * K), np.ones((2 * K, 1))])
        c = np.zeros(2 * K + 1)
        c[-1] = -1.0
        res = linprog(
            c,
            A_ub=A_ub,
            b_ub=np.zeros(2 * K),
            A_eq=A_eq,
            b_eq=b_eq,
            bounds=[(None, None)] * (2 * K) + [(None, 1.0)],
        )
        out.append(bool(res.status == 0 and -res.fun > FC_TOL))
    return np.array(out, dtype=bool).reshape(batch)
