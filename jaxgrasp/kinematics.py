"""Product-of-exponentials kinematics of hand trees (theory.md §1.5, 1.7, 1.10).

For a body b with joints j_1 ... j_k on its path from the root (`hand.body_chain[b]`),

    T_world_b(q) = T_world_root · exp(xi_j1 θ_j1) ··· exp(xi_jk θ_jk) · T_root_b(q_ref),

with the twists xi taken in the root (MJCF world) frame at the reference configuration
and θ = q - q_ref. The spatial Jacobian's column for joint j is Ad_(A_j) xi_j, A_j the
product of the exponentials before j: the twist of joint j in its current position.

Layout. Public functions take and return batch-leading arrays (`(..., n)` in,
`(..., n_bodies, 4, 4)` out). Internally every quantity is stored batch-minor, as a
structure of arrays `R: (3, 3, B)`, `p: (3, B)`: each 3x3 product becomes 27 fused
multiply-adds over contiguous length-B vectors, which XLA's CPU backend vectorizes. A
`vmap` of 4x4 matrix products instead lowers to many tiny dot ops; on 2 cores that was
about 10x slower in the benchmark (experiments/bench_kinematics.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

from .hand import HandModel

__all__ = [
    "forward_kinematics",
    "site_poses",
    "point_jacobian",
    "contact_jacobians",
    "spatial_jacobian",
    "body_jacobian",
    "joint_torques",
]

# A rigid transform in batch-minor structure-of-arrays form: (R (3, 3, B), p (3, B)).
_Frame = tuple[jax.Array, jax.Array]


# --------------------------------------------------------------------------------------
# Batch-minor primitives
# --------------------------------------------------------------------------------------


def _rotmul(Ra: jax.Array, Rb: jax.Array) -> jax.Array:
    """(3,3,B) x (3,3,B|1) -> (3,3,B) as a fused broadcast-multiply-sum."""
    return (Ra[:, :, None, :] * Rb[None, :, :, :]).sum(axis=1)


def _rotvec(R: jax.Array, v: jax.Array) -> jax.Array:
    """(3,3,B) x (3,B|1) -> (3,B)."""
    return (R * v[None, :, :]).sum(axis=1)


def _compose(A: _Frame, B: _Frame) -> _Frame:
    Ra, pa = A
    Rb, pb = B
    return _rotmul(Ra, Rb), _rotvec(Ra, pb) + pa


def _apply(A: _Frame, x: jax.Array) -> jax.Array:
    """Transform points x (3, B|1) by A."""
    return _rotvec(A[0], x) + A[1]


def _cross(a: jax.Array, b: jax.Array) -> jax.Array:
    """Cross product along axis 0 of (3, ...) arrays."""
    return jnp.stack(
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    )


def _hat_const(w: jax.Array) -> jax.Array:
    z = jnp.zeros((), w.dtype)
    return jnp.stack(
        [
            jnp.stack([z, -w[2], w[1]]),
            jnp.stack([w[2], z, -w[0]]),
            jnp.stack([-w[1], w[0], z]),
        ]
    )


def _joint_exp(hand: HandModel, j: int, theta: jax.Array) -> _Frame:
    """exp(xi_j theta) for a batch of angles theta (B,), batch-minor."""
    twist = hand.joint_twists[j]
    if hand.joint_types[j] == "hinge":
        w = twist[3:]
        a = hand.joint_anchors[j]
        K = _hat_const(w)
        K2 = K @ K
        s = jnp.sin(theta)
        one_c = 1.0 - jnp.cos(theta)
        eye = jnp.eye(3, dtype=theta.dtype)
        # Rodrigues: R = I + sin θ K + (1 - cos θ) K², unit axis w.
        R = eye[:, :, None] + K[:, :, None] * s[None, None] + K2[:, :, None] * one_c[None, None]
        # Rotation about the line through a: p = a - R a = -(sin θ K a + (1-cos θ) K² a).
        p = -(jnp.outer(K @ a, s) + jnp.outer(K2 @ a, one_c))
        return R, p
    v = twist[:3]
    B = theta.shape[0]
    R = jnp.broadcast_to(jnp.eye(3, dtype=theta.dtype)[:, :, None], (3, 3, B))
    return R, jnp.outer(v, theta)


def _const_frame(T: jax.Array) -> _Frame:
    return T[:3, :3, None], T[:3, 3, None]


class _Chain:
    """Forward pass over the tree: frames after each joint and each body's A_b."""

    def __init__(self, hand: HandModel, q: jax.Array, T_world_root: jax.Array | None):
        # q: (n, B); T_world_root: (4, 4, B) or None.
        self.hand = hand
        theta = q - hand.joint_ref[:, None]
        base: _Frame | None = None
        if T_world_root is not None:
            base = (T_world_root[:3, :3], T_world_root[:3, 3])
        self.base = base
        self.B = q.shape[1]
        self.dtype = q.dtype
        joint_A: list[_Frame | None] = [None] * hand.n_joints
        body_A: list[_Frame | None] = [None] * hand.n_bodies
        for b in range(hand.n_bodies):
            parent = hand.body_parent[b]
            A = base if parent < 0 else body_A[parent]
            for j in hand.body_joints[b]:
                E = _joint_exp(hand, j, theta[j])
                A = E if A is None else _compose(A, E)
                joint_A[j] = A
            body_A[b] = A
        self.joint_A = joint_A
        self.body_A = body_A

    def _with(self, A: _Frame | None, T0: jax.Array) -> _Frame:
        M = _const_frame(T0)
        if A is None:
            return (jnp.broadcast_to(M[0], (3, 3, self.B)),
                    jnp.broadcast_to(M[1], (3, self.B)))
        return _compose(A, M)

    def body_frame(self, b: int) -> _Frame:
        return self._with(self.body_A[b], self.hand.T_root_body0[b])

    def site_frame(self, s: int) -> _Frame:
        b = self.hand.site_body[s]
        A = self.base if b < 0 else self.body_A[b]
        return self._with(A, self.hand.T_root_site0[s])

    def joint_axis(self, j: int) -> tuple[jax.Array, jax.Array]:
        """Current world (axis w', anchor a') of a hinge, or (direction v', 0) of a slide."""
        hand = self.hand
        A = self.joint_A[j]
        twist = hand.joint_twists[j]
        if hand.joint_types[j] == "hinge":
            w, a = twist[3:, None], hand.joint_anchors[j][:, None]
        else:
            w, a = twist[:3, None], jnp.zeros((3, 1), self.dtype)
        if A is None:
            return jnp.broadcast_to(w, (3, self.B)), jnp.broadcast_to(a, (3, self.B))
        # A_after_j fixes the joint's own axis, so it moves w and a like A_before_j.
        if hand.joint_types[j] == "hinge":
            return _rotvec(A[0], w), _apply(A, a)
        return _rotvec(A[0], w), jnp.zeros((3, self.B), self.dtype)

    def point_columns(self, b: int, x: jax.Array) -> jax.Array:
        """(6, n, B) Jacobian of the world point x (3, B) attached to body b."""
        hand = self.hand
        zero = jnp.zeros((6, self.B), self.dtype)
        cols = [zero] * hand.n_joints
        for j in (hand.body_chain[b] if b >= 0 else ()):
            w, a = self.joint_axis(j)
            if hand.joint_types[j] == "hinge":
                cols[j] = jnp.concatenate([_cross(w, x - a), w])
            else:
                cols[j] = jnp.concatenate([w, jnp.zeros_like(w)])
        return jnp.stack(cols, axis=1)

    def spatial_columns(self, b: int) -> jax.Array:
        """(6, n, B) spatial Jacobian J^s: twist (v, w) of each joint in the world."""
        hand = self.hand
        zero = jnp.zeros((6, self.B), self.dtype)
        cols = [zero] * hand.n_joints
        for j in hand.body_chain[b]:
            w, a = self.joint_axis(j)
            if hand.joint_types[j] == "hinge":
                cols[j] = jnp.concatenate([-_cross(w, a), w])
            else:
                cols[j] = jnp.concatenate([w, jnp.zeros_like(w)])
        return jnp.stack(cols, axis=1)


# --------------------------------------------------------------------------------------
# Batch handling
# --------------------------------------------------------------------------------------


def _prepare(
    hand: HandModel, q: Any, T_world_root: Any, extra: Sequence[tuple[Any, int]] = ()
) -> tuple[tuple[int, ...], jax.Array, jax.Array | None, list[jax.Array], HandModel]:
    """Broadcast batch axes.

    Returns batch shape, q (n, B), T (4, 4, B) or None, extras (core..., B), and the hand
    cast to q's dtype.
    """
    if not isinstance(hand, HandModel):
        raise TypeError(f"expected a HandModel, got {type(hand).__name__}")
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(hand.joint_twists.dtype)
    n = hand.n_joints
    if q.ndim < 1 or q.shape[-1] != n:
        raise ValueError(
            f"q must have shape (..., {n}) for hand {hand.name!r} "
            f"({n} joints: {', '.join(hand.joint_names)}), got {q.shape}"
        )
    shapes = [q.shape[:-1]]
    if T_world_root is not None:
        T_world_root = jnp.asarray(T_world_root, q.dtype)
        if T_world_root.shape[-2:] != (4, 4):
            raise ValueError(f"T_world_root must have shape (..., 4, 4), got {T_world_root.shape}")
        shapes.append(T_world_root.shape[:-2])
    extras = []
    for x, core in extra:
        x = jnp.asarray(x, q.dtype)
        extras.append(x)
        shapes.append(x.shape[: x.ndim - core])
    try:
        batch = jnp.broadcast_shapes(*shapes)
    except ValueError:
        raise ValueError(f"batch shapes do not broadcast: {shapes}") from None
    B = 1
    for s in batch:
        B *= s
    q2 = jnp.broadcast_to(q, (*batch, n)).reshape(B, n).T
    T2 = None
    if T_world_root is not None:
        T2 = jnp.moveaxis(jnp.broadcast_to(T_world_root, (*batch, 4, 4)).reshape(B, 4, 4), 0, -1)
    ex2 = []
    for x, (_, core) in zip(extras, extra):
        core_shape = x.shape[x.ndim - core:]
        xb = jnp.broadcast_to(x, (*batch, *core_shape)).reshape(B, *core_shape)
        ex2.append(jnp.moveaxis(xb, 0, -1))
    hand = hand if hand.joint_twists.dtype == q.dtype else hand.astype(q.dtype)
    return batch, q2, T2, ex2, hand


def _frames_to_matrices(frames: list[_Frame], batch: tuple[int, ...]) -> jax.Array:
    R = jnp.stack([f[0] for f in frames])  # (k, 3, 3, B)
    p = jnp.stack([f[1] for f in frames])  # (k, 3, B)
    k, B = R.shape[0], R.shape[-1]
    top = jnp.concatenate([R, p[:, :, None, :]], axis=2)  # (k, 3, 4, B)
    bottom = jnp.broadcast_to(
        jnp.array([0.0, 0.0, 0.0, 1.0], R.dtype)[None, None, :, None], (k, 1, 4, B)
    )
    T = jnp.concatenate([top, bottom], axis=1)  # (k, 4, 4, B)
    return jnp.moveaxis(T, -1, 0).reshape(*batch, k, 4, 4)


def _static_index(hand: HandModel, item: Any, what: str) -> int:
    if isinstance(item, jax.Array):
        raise TypeError(
            f"{what} must be a static name or Python int (it selects the kinematic "
            "chain at trace time), not a JAX array"
        )
    return hand.body_index(item) if what == "body" else hand.site_index(item)


# --------------------------------------------------------------------------------------
# Public API
# --------------------------------------------------------------------------------------


def forward_kinematics(
    hand: HandModel, q: jax.Array, T_world_root: jax.Array | None = None
) -> jax.Array:
    """World poses of all bodies.

    Args:
        hand: the hand model.
        q: (..., n_joints) joint values in `hand.joint_names` order.
        T_world_root: optional (..., 4, 4) pose of the hand MJCF's world frame in the
            scene (the wrist pose); None places the hand where its MJCF puts it.

    Returns:
        (..., n_bodies, 4, 4) poses in `hand.body_names` (MuJoCo body) order.
    """
    batch, q2, T2, _, hand = _prepare(hand, q, T_world_root)
    chain = _Chain(hand, q2, T2)
    return _frames_to_matrices([chain.body_frame(b) for b in range(hand.n_bodies)], batch)


def site_poses(
    hand: HandModel, q: jax.Array, T_world_root: jax.Array | None = None
) -> jax.Array:
    """World poses of all sites, (..., n_sites, 4, 4), in `hand.site_names` order."""
    batch, q2, T2, _, hand = _prepare(hand, q, T_world_root)
    chain = _Chain(hand, q2, T2)
    return _frames_to_matrices([chain.site_frame(s) for s in range(len(hand.site_names))], batch)


def point_jacobian(
    hand: HandModel,
    q: jax.Array,
    body: int | str,
    point: jax.Array,
    T_world_root: jax.Array | None = None,
) -> jax.Array:
    """Jacobian of a world point rigidly attached to a body.

    Args:
        hand: the hand model.
        q: (..., n_joints).
        body: body name or index (static).
        point: (..., 3) world coordinates of the point (at configuration q).
        T_world_root: optional (..., 4, 4) wrist pose.

    Returns:
        (..., 6, n_joints): rows 0-2 the world linear velocity of the point, rows 3-5 the
        body's world angular velocity, per unit joint rate (MuJoCo's jacp over jacr).
    """
    b = _static_index(hand, body, "body")
    batch, q2, T2, (x,), hand = _prepare(hand, q, T_world_root, [(point, 1)])
    chain = _Chain(hand, q2, T2)
    J = chain.point_columns(b, x)
    return jnp.moveaxis(J, -1, 0).reshape(*batch, 6, hand.n_joints)


def contact_jacobians(
    hand: HandModel,
    q: jax.Array,
    bodies: Sequence[int | str],
    points: jax.Array,
    T_world_root: jax.Array | None = None,
    *,
    local: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """World points and their Jacobians for K points on K bodies, sharing one FK pass.

    Args:
        bodies: K static body names/indices, one per point.
        points: (..., K, 3) points, in world coordinates, or with ``local=True`` in the
            frame of their body (as contact candidates on links are given).

    Returns:
        (x_world (..., K, 3), J (..., K, 6, n_joints)).
    """
    idx = [_static_index(hand, b, "body") for b in bodies]
    K = len(idx)
    pts = jnp.asarray(points)
    if pts.ndim < 2 or pts.shape[-2:] != (K, 3):
        raise ValueError(f"points must have shape (..., {K}, 3) for {K} bodies, got {pts.shape}")
    batch, q2, T2, (x,), hand = _prepare(hand, q, T_world_root, [(pts, 2)])
    chain = _Chain(hand, q2, T2)
    xs, Js = [], []
    for k, b in enumerate(idx):
        xk = x[k]  # (3, B)
        if local:
            xk = _apply(chain.body_frame(b), xk)
        xs.append(xk)
        Js.append(chain.point_columns(b, xk))
    X = jnp.moveaxis(jnp.stack(xs), -1, 0).reshape(*batch, K, 3)
    J = jnp.moveaxis(jnp.stack(Js), -1, 0).reshape(*batch, K, 6, hand.n_joints)
    return X, J


def spatial_jacobian(
    hand: HandModel, q: jax.Array, body: int | str, T_world_root: jax.Array | None = None
) -> jax.Array:
    """Spatial manipulator Jacobian J^s of a body, (..., 6, n_joints) (theory §1.7).

    Column j is the world twist (v, w) of joint j in its current position (zero for
    joints that do not move the body): V^s_world_body = J^s q_dot.
    """
    b = _static_index(hand, body, "body")
    batch, q2, T2, _, hand = _prepare(hand, q, T_world_root)
    chain = _Chain(hand, q2, T2)
    J = chain.spatial_columns(b)
    return jnp.moveaxis(J, -1, 0).reshape(*batch, 6, hand.n_joints)


def body_jacobian(
    hand: HandModel, q: jax.Array, body: int | str, T_world_root: jax.Array | None = None
) -> jax.Array:
    """Body Jacobian J^b = Ad_(T_world_body)^-1 J^s, (..., 6, n_joints)."""
    b = _static_index(hand, body, "body")
    batch, q2, T2, _, hand = _prepare(hand, q, T_world_root)
    chain = _Chain(hand, q2, T2)
    Js = chain.spatial_columns(b)  # (6, n, B)
    R, p = chain.body_frame(b)
    v, w = Js[:3], Js[3:]
    # Ad_T^-1 (v, w) = (R^T v - R^T hat(p) w, R^T w) = (R^T (v - p x w), R^T w).
    Rt = jnp.swapaxes(R, 0, 1)[:, :, None, :]  # (3, 3, 1, B)
    lin = v - _cross(p[:, None, :], w)
    Jb = jnp.concatenate([(Rt * lin[None]).sum(1), (Rt * w[None]).sum(1)])
    return jnp.moveaxis(Jb, -1, 0).reshape(*batch, 6, hand.n_joints)


def joint_torques(
    hand: HandModel,
    q: jax.Array,
    body: int | str,
    point: jax.Array,
    wrench: jax.Array,
    T_world_root: jax.Array | None = None,
) -> jax.Array:
    """Joint torques balancing a wrench at a point, tau = J^T F (theory §1.10).

    Args:
        point: (..., 3) world point where the wrench acts (attached to `body`).
        wrench: (..., 6) F = (f, tau) in world coordinates, torque about `point`.

    Returns:
        (..., n_joints) joint torques/forces whose power equals F·V for every joint rate.
    """
    J = point_jacobian(hand, q, body, point, T_world_root)
    F = jnp.asarray(wrench, J.dtype)
    return jnp.einsum("...ij,...i->...j", J, F)
