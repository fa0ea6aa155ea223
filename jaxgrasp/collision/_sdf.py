"""Signed distances to the hand's collision primitives, and self-penetration.

`hand_sdf` is the exact signed distance to the union of the primitives: the minimum over
primitives of each primitive's exact SDF (negative inside). A hard minimum is kept on
purpose: a smooth minimum (log-sum-exp with temperature tau) underestimates the distance
by up to tau log N everywhere, i.e. it would report phantom penetration near every joint
where primitives meet, while the hard minimum's gradient is the (finite) gradient of the
nearest primitive, which is what a penetration term needs.

Gradients are finite everywhere: every norm goes through a double-where safe norm
(zero gradient at exactly zero, e.g. a point on a capsule's axis or at a sphere's
centre), the segment-segment closed form guards its divisions the same way (parallel
segments, zero-length segments), and the box SDF uses only abs/max/min.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._distance import _safe_norm, _segment_distance
from ._geometry import HandGeometry

__all__ = ["hand_sdf", "primitive_sdf", "self_distances", "self_penetration"]


# --------------------------------------------------------------------------------------
# Primitive SDFs in primitive-local coordinates, (..., 3) -> (...)
# --------------------------------------------------------------------------------------


def _bcast(a: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    """Explicit broadcast of a trailing-aligned array (rank promotion is an error)."""
    a = jnp.asarray(a)
    return jnp.broadcast_to(a.reshape((1,) * (len(shape) - a.ndim) + a.shape), shape)


def _sdf_capsule_local(x: jax.Array, radius: jax.Array, half: jax.Array) -> jax.Array:
    radius, half = _bcast(radius, x.shape[:-1]), _bcast(half, x.shape[:-1])
    z = jnp.clip(x[..., 2], -half, half)
    d = jnp.stack([x[..., 0], x[..., 1], x[..., 2] - z], axis=-1)
    return _safe_norm(d) - radius


def _sdf_box_local(x: jax.Array, half: jax.Array) -> jax.Array:
    q = jnp.abs(x) - _bcast(half, x.shape)
    outside = _safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.maximum(jnp.maximum(q[..., 0], q[..., 1]), q[..., 2]), 0.0)
    return outside + inside


def _sdf_sphere_local(x: jax.Array, radius: jax.Array) -> jax.Array:
    return _safe_norm(x) - _bcast(radius, x.shape[:-1])


def primitive_sdf(kind: str, size: Any, x_local: Any) -> jax.Array:
    """Exact SDF of one primitive in its own frame: ``"capsule"`` (radius, half-length
    along z), ``"box"`` (half-sizes), ``"sphere"`` (radius,). x_local: (..., 3)."""
    x = jnp.asarray(x_local)
    size = jnp.asarray(size, x.dtype)
    if kind == "capsule":
        return _sdf_capsule_local(x, size[0], size[1])
    if kind == "box":
        return _sdf_box_local(x, size)
    if kind == "sphere":
        return _sdf_sphere_local(x, size.reshape(-1)[0])
    raise ValueError(f"unknown primitive {kind!r}; one of capsule, box, sphere")


# --------------------------------------------------------------------------------------
# Batched evaluation
# --------------------------------------------------------------------------------------


def _take_static(x: jax.Array, idx: Any, axis: int) -> jax.Array:
    """x[..., idx, ...] for static indices as stacked slices: a gather's gradient is a
    scatter-add, several times slower than the slices' on the CPU."""
    idx = [int(i) for i in np.asarray(idx).reshape(-1)]
    return jnp.stack([jnp.take(x, i, axis=axis) for i in idx], axis=axis)


def _check_geometry(geom: HandGeometry, T: jax.Array) -> None:
    if not isinstance(geom, HandGeometry):
        raise TypeError(f"expected a HandGeometry, got {type(geom).__name__}")
    if T.ndim < 3 or T.shape[-3:] != (geom.n_bodies, 4, 4):
        raise ValueError(
            f"T_world_bodies must have shape (..., {geom.n_bodies}, 4, 4) (the output of "
            f"forward_kinematics for this hand), got {T.shape}"
        )


def _local_points(T_world_prim: jax.Array, x: jax.Array) -> jax.Array:
    """Points x (..., P, 3) in each primitive's frame: (..., P, G, 3).

    Written as explicit multiply-adds over (..., P, G) so XLA fuses it with the SDF that
    consumes it; an einsum here lowered to batched 3x3 dots over (batch, G), which cost
    ~0.5 s per energy call at batch 256 on the CPU.
    """
    R = T_world_prim[..., None, :, :3, :3]  # (..., 1, G, 3, 3)
    t = T_world_prim[..., None, :, :3, 3]  # (..., 1, G, 3)
    rel = x[..., :, None, :] - t  # (..., P, G, 3)
    cols = [
        rel[..., 0] * R[..., 0, i] + rel[..., 1] * R[..., 1, i] + rel[..., 2] * R[..., 2, i]
        for i in range(3)
    ]
    return jnp.stack(cols, axis=-1)


def hand_sdf(geom: HandGeometry, T_world_bodies: Any, points: Any) -> jax.Array:
    """Signed distance from world points to the union of the hand's collision primitives.

    Args:
        geom: the hand's `HandGeometry`.
        T_world_bodies: (..., n_bodies, 4, 4) body poses (`forward_kinematics`).
        points: (..., P, 3) world points (e.g. object surface samples, to measure
            object-into-hand penetration).

    Returns:
        (..., P) signed distance, negative inside the hand; the batch axes of the two
        arguments broadcast. Dtype follows `points`.
    """
    x = jnp.asarray(points)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(geom.box_size.dtype)
    T = jnp.asarray(T_world_bodies, x.dtype)
    _check_geometry(geom, T)
    if x.ndim < 2 or x.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., P, 3), got {x.shape}")
    g = geom if geom.box_size.dtype == x.dtype else geom.astype(x.dtype)
    batch = jnp.broadcast_shapes(T.shape[:-3], x.shape[:-2])
    T = jnp.broadcast_to(T, (*batch, *T.shape[-3:]))
    x = jnp.broadcast_to(x, (*batch, *x.shape[-2:]))
    parts = []
    if g.capsule_body:
        Tc = jnp.einsum("...gij,gjk->...gik", _take_static(T, g.capsule_body, -3),
                        g.capsule_T)
        xl = _local_points(Tc, x)
        parts.append(_sdf_capsule_local(xl, g.capsule_size[:, 0], g.capsule_size[:, 1]))
    if g.box_body:
        Tb = jnp.einsum("...gij,gjk->...gik", _take_static(T, g.box_body, -3),
                        g.box_T)
        xl = _local_points(Tb, x)
        parts.append(_sdf_box_local(xl, g.box_size))
    if g.sphere_body:
        Ts = _take_static(T, g.sphere_body, -3)
        c = jnp.einsum("...gij,gj->...gi", Ts[..., :3, :3], g.sphere_center) + Ts[..., :3, 3]
        rel = x[..., :, None, :] - c[..., None, :, :]
        parts.append(_sdf_sphere_local(rel, g.sphere_radius))
    d = jnp.concatenate(parts, axis=-1)  # (..., P, G)
    return jnp.min(d, axis=-1)


def _self_world(geom: HandGeometry, T: jax.Array) -> tuple[jax.Array, jax.Array]:
    Tq = _take_static(T, geom.self_body, -3)  # (..., Nq, 4, 4)
    R, t = Tq[..., :3, :3], Tq[..., :3, 3]
    A = jnp.einsum("...qij,qj->...qi", R, geom.self_a) + t
    B = jnp.einsum("...qij,qj->...qi", R, geom.self_b) + t
    # (einsum outputs and t share rank: no implicit rank promotion)
    return A, B


def self_distances(geom: HandGeometry, T_world_bodies: Any) -> jax.Array:
    """Signed distance of every self-collision pair, (..., n_pairs), in `geom.self_pairs`
    order: segment distance minus both radii (negative = penetration depth)."""
    T = jnp.asarray(T_world_bodies)
    if not jnp.issubdtype(T.dtype, jnp.floating):
        T = T.astype(geom.self_a.dtype)
    _check_geometry(geom, T)
    g = geom if geom.self_a.dtype == T.dtype else geom.astype(T.dtype)
    if not g.self_pairs:
        return jnp.zeros((*T.shape[:-3], 0), T.dtype)
    A, B = _self_world(g, T)
    i = np.array([p[0] for p in g.self_pairs])
    j = np.array([p[1] for p in g.self_pairs])
    dist = _segment_distance(_take_static(A, i, -2), _take_static(B, i, -2),
                             _take_static(A, j, -2), _take_static(B, j, -2))
    return dist - _bcast(g.self_radius[i] + g.self_radius[j], dist.shape)


def self_penetration(
    geom: HandGeometry, T_world_bodies: Any, *, smoothing: float = 1e-4
) -> jax.Array:
    """Total self-penetration depth of the hand, (...,).

    Sum over the static pairs of ``huber(max(-distance, 0))``: for depth p <= 0 zero, for
    0 < p < smoothing ``p^2 / (2 smoothing)``, beyond ``p - smoothing / 2`` (C1, so the
    gradient does not jump when a pair starts touching; ``smoothing=0`` gives the plain
    depth sum). Units: metres.
    """
    d = self_distances(geom, T_world_bodies)
    p = jnp.maximum(-d, 0.0)
    if smoothing > 0:
        s = jnp.asarray(smoothing, d.dtype)
        p = jnp.where(p < s, p * p / (2 * s), p - s / 2)
    return p.sum(-1)
