"""Batched differential inverse kinematics for points on a hand (theory.md §1.8).

Targets are world positions of K points fixed on K links (fingertips, contact points).
Every method iterates `q <- clip(q + dq, limits)` a fixed number of times inside one
compiled loop (so a batch of problems shares one compile) and reports per-problem status
instead of raising:

- ``"pinv"``: dq = J^# e with J^# from an SVD, singular values below
  ``rcond * sigma_max`` treated as zero (the minimum-norm least-squares step);
- ``"dls"``: damped least squares dq = J^T (J J^T + lambda^2 I)^-1 e, which minimises
  |J dq - e|^2 + lambda^2 |dq|^2 and stays bounded at singularities;
- ``"transpose"``: dq = alpha J^T e with the optimal step
  alpha = <e, J J^T e> / |J J^T e|^2 (no matrix inverse; converges linearly).

For "pinv" and "dls" a secondary objective is projected into the null space,
dq += (I - J^# J) (-gain * grad H), H = |q - q_center|^2 / 2 (joint centring), and joints
are weighted by their distance to the nearest limit (a joint at a limit gets weight
``min_weight``), so that redundancy moves joints away from their limits rather than into
them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
import jax
import jax.numpy as jnp

from .hand import HandModel
from .kinematics import contact_jacobians

__all__ = ["IKResult", "solve_ik", "pinv", "dls_inverse", "transpose_step"]


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class IKResult:
    """Result of `solve_ik` (leading batch axes as the targets).

    Attributes:
        q: (..., n_joints) final joint values (within limits).
        error: (...,) largest point position error, metres.
        converged: (...,) error <= tol.
        iterations: (...,) iterations until convergence (max_iters if not converged).
    """

    q: jax.Array
    error: jax.Array
    converged: jax.Array
    iterations: jax.Array


def pinv(J: jax.Array, rcond: float = 1e-6) -> jax.Array:
    """Pseudo-inverse of (..., m, n) by SVD; singular values < rcond*sigma_max dropped."""
    U, s, Vt = jnp.linalg.svd(J, full_matrices=False)
    cutoff = rcond * jnp.max(s, axis=-1, keepdims=True)
    keep = s > cutoff
    s_inv = jnp.where(keep, 1.0 / jnp.where(keep, s, 1.0), 0.0)
    return jnp.einsum("...ji,...j,...kj->...ik", Vt, s_inv, U)


def dls_inverse(J: jax.Array, damping: float | jax.Array) -> jax.Array:
    """Damped least-squares inverse J^T (J J^T + damping^2 I)^-1, (..., n, m).

    `damping` is a scalar or broadcasts against (..., 1, 1).
    """
    m = J.shape[-2]
    JJt = J @ jnp.swapaxes(J, -1, -2)
    JJt = JJt + jnp.asarray(damping, J.dtype) ** 2 * jnp.broadcast_to(jnp.eye(m, dtype=J.dtype), JJt.shape)
    return jnp.swapaxes(jnp.linalg.solve(JJt, J), -1, -2)


def transpose_step(J: jax.Array, e: jax.Array) -> jax.Array:
    """Jacobian-transpose step alpha J^T e with the optimal alpha of theory §1.8."""
    Jte = jnp.einsum("...mi,...m->...i", J, e)
    JJte = jnp.einsum("...mi,...i->...m", J, Jte)
    denom = jnp.sum(JJte**2, axis=-1, keepdims=True)
    safe = denom > 0
    alpha = jnp.where(safe, jnp.sum(e * JJte, -1, keepdims=True) / jnp.where(safe, denom, 1.0), 0.0)
    return alpha * Jte


def _limit_weights(q, lower, upper, min_weight):
    """1 in the middle of the range, min_weight at a limit (unlimited joints: 1)."""
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)
    lo = jnp.where(finite, lower, -1.0)
    hi = jnp.where(finite, upper, 1.0)
    half = jnp.maximum((hi - lo) / 2, 1e-12)
    # Only the outer quarter of the range on each side is weighted down.
    dist = jnp.minimum(q - lo, hi - q) / half
    w = jnp.clip(4.0 * dist, min_weight, 1.0)
    return jnp.where(finite, w, 1.0)


@partial(
    jax.jit,
    static_argnames=("bodies", "method", "max_iters", "nullspace_gain", "tol", "rcond",
                     "min_weight"),
)
def _solve_ik_jit(hand, targets, bodies, points_local, q0, T_world_root, method,
                  max_iters, tol, damping, rcond, max_step, nullspace_gain, q_center,
                  min_weight):
    return _solve_ik(hand, targets, bodies, points_local, q0, T_world_root, method,
                     max_iters, tol, damping, rcond, max_step, nullspace_gain, q_center,
                     min_weight)


def solve_ik(
    hand: HandModel,
    targets: jax.Array,
    bodies: Sequence[int | str],
    points_local: jax.Array,
    q0: jax.Array | None = None,
    *,
    T_world_root: jax.Array | None = None,
    method: str = "dls",
    max_iters: int = 100,
    tol: float = 1e-7,
    damping: float = 1e-2,
    rcond: float = 1e-6,
    max_step: float = 0.3,
    nullspace_gain: float = 0.1,
    q_center: jax.Array | None = None,
    min_weight: float = 0.05,
) -> IKResult:
    """Drive K link points to K world targets, batched.

    Args:
        hand: the hand.
        targets: (..., K, 3) world target positions.
        bodies: K static body names/indices the points belong to.
        points_local: (K, 3) or (..., K, 3) points in their bodies' frames.
        q0: (..., n_joints) initial guess; default the middle of the joint range
            (the reference configuration for unlimited joints).
        method: ``"dls"``, ``"pinv"`` or ``"transpose"``.
        max_iters: fixed iteration count of the compiled loop.
        tol: convergence threshold on the largest point error (metres).
        damping: lambda of damped least squares.
        rcond: relative singular-value cutoff of the pseudo-inverse.
        max_step: largest joint step per iteration (inf-norm, rad or m).
        nullspace_gain: gain of the joint-centring objective (0 disables it).
        q_center: (n_joints,) centre of the secondary objective (default mid-range).
        min_weight: joint weight at a limit for the joint-limit weighting.

    Returns:
        `IKResult`; unreachable targets come back with ``converged = False`` and the
        residual error of the best reachable configuration found, never an exception.
    """
    if method not in ("dls", "pinv", "transpose"):
        raise ValueError(f"method must be 'dls', 'pinv' or 'transpose', got {method!r}")
    bodies = tuple(hand.body_index(b) for b in bodies)
    return _solve_ik_jit(hand, targets, bodies, points_local, q0, T_world_root, method,
                         int(max_iters), float(tol), damping, float(rcond), max_step,
                         float(nullspace_gain), q_center, float(min_weight))


def _solve_ik(hand, targets, bodies, points_local, q0, T_world_root, method, max_iters,
              tol, damping, rcond, max_step, nullspace_gain, q_center, min_weight):
    """The traced body of `solve_ik` (arguments as documented there, all given)."""
    if method not in ("dls", "pinv", "transpose"):
        raise ValueError(f"method must be 'dls', 'pinv' or 'transpose', got {method!r}")
    K = len(bodies)
    targets = jnp.asarray(targets)
    if targets.ndim < 2 or targets.shape[-2:] != (K, 3):
        raise ValueError(f"targets must have shape (..., {K}, 3), got {targets.shape}")
    dtype = targets.dtype if jnp.issubdtype(targets.dtype, jnp.floating) else hand.joint_twists.dtype
    targets = targets.astype(dtype)
    hand = hand.astype(dtype)
    batch = targets.shape[:-2]
    lower, upper = hand.joint_lower, hand.joint_upper
    finite = jnp.isfinite(lower) & jnp.isfinite(upper)
    mid = jnp.where(finite, (jnp.where(finite, lower, 0) + jnp.where(finite, upper, 0)) / 2,
                    hand.joint_ref)
    center = mid if q_center is None else jnp.asarray(q_center, dtype)
    shape_q = (*batch, hand.n_joints)
    q = jnp.broadcast_to(mid if q0 is None else jnp.asarray(q0, dtype), shape_q)
    # Explicit broadcasting throughout (the test suite forbids implicit rank promotion).
    lower, upper = jnp.broadcast_to(lower, shape_q), jnp.broadcast_to(upper, shape_q)
    center = jnp.broadcast_to(center, shape_q)
    pts = jnp.broadcast_to(jnp.asarray(points_local, dtype), (*batch, K, 3))
    eye_n = jnp.broadcast_to(jnp.eye(hand.n_joints, dtype=dtype), (*batch, hand.n_joints, hand.n_joints))

    def residual(q):
        x, J = contact_jacobians(hand, q, bodies, pts, T_world_root, local=True)
        e = (targets - x).reshape(*batch, 3 * K)
        Jp = J[..., :3, :].reshape(*batch, 3 * K, hand.n_joints)
        err = jnp.max(jnp.linalg.norm(targets - x, axis=-1), axis=-1)
        return e, Jp, err

    def weighted_step(q, e, J, w, lam):
        Jw = J * w[..., None, :]
        Jinv = pinv(Jw, rcond) if method == "pinv" else dls_inverse(Jw, lam)
        dq = w * jnp.einsum("...nm,...m->...n", Jinv, e)
        if nullspace_gain:
            # In the weighted coordinates y (q = W y) the centring gradient is W grad H;
            # project it onto the null space of J W (an exact projector, so the
            # secondary objective never disturbs the task) and map back with W.
            N = eye_n - (Jinv if method == "pinv" else pinv(Jw, rcond)) @ Jw
            grad_y = w * (q - center)
            dq = dq + w * jnp.einsum("...nk,...k->...n", N, -nullspace_gain * grad_y)
        return dq

    def step(q, e, J, err):
        if method == "transpose":
            return transpose_step(J, e)
        # Damping fades as the error shrinks below 1 cm, so that the final iterations
        # converge like Gauss-Newton instead of linearly (lambda acts far from the goal).
        lam = damping * jnp.clip(err / 1e-2, 1e-3, 1.0)[..., None, None]
        w = _limit_weights(q, lower, upper, min_weight)
        dq = weighted_step(q, e, J, w, lam)
        # Active set: a joint sitting on a limit that the step pushes further out is
        # frozen and the step recomputed with the remaining joints (projected
        # Gauss-Newton), instead of being clipped into a stall.
        tol_lim = 1e-9
        blocked = ((q <= lower + tol_lim) & (dq < 0)) | ((q >= upper - tol_lim) & (dq > 0))
        return weighted_step(q, e, J, jnp.where(blocked, 0.0, jnp.maximum(w, min_weight)), lam)

    def body(i, carry):
        q, best_q, best_err, iters = carry
        e, J, err = residual(q)
        improved = err < best_err
        best_q = jnp.where(improved[..., None], q, best_q)
        best_err = jnp.where(improved, err, best_err)
        iters = jnp.where((err > tol) & (iters == i), i + 1, iters)
        dq = step(q, e, J, err)
        scale = jnp.minimum(1.0, max_step / jnp.maximum(jnp.max(jnp.abs(dq), -1), 1e-30))
        q_new = jnp.clip(q + scale[..., None] * dq, lower, upper)
        q = jnp.where((err > tol)[..., None], q_new, q)
        return q, best_q, best_err, iters

    inf = jnp.full(batch, jnp.inf, dtype)
    zeros = jnp.zeros(batch, jnp.int32)
    q, best_q, best_err, iters = jax.lax.fori_loop(0, max_iters, body, (q, q, inf, zeros))
    _, _, err = residual(q)
    use_last = err <= best_err
    q = jnp.where(use_last[..., None], q, best_q)
    err = jnp.minimum(err, best_err)
    return IKResult(q=q, error=err, converged=err <= tol, iterations=iters)
