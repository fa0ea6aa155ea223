"""Grasp matrix and hand Jacobian (theory.md sections 2.1.2 and 2.3).

``G = [G_1 ... G_K]`` maps the stacked contact force coordinates
``f_c = (f_1, ..., f_K)`` (each of the contact model's size m, see :mod:`.contact`) to the
object wrench ``F_o = G f_c = (f, tau)``, force first, torques about ``center``:

    G_i = Ad_(T_oci^-1)^T B_ci = [[R_i, 0], [hat(p_i - c) R_i, R_i]] B_ci.

The hand Jacobian maps joint rates to the contact-frame velocities of the finger contact
points along the directions in which the contacts transmit force,
``J_H = blockdiag(B_ci^T Ad_(T_w,ci)^-1 J^s_i)``; the grasp condition (rolling/sticking)
is ``J_H theta_dot = G^T V^b_o`` (theory.md 2.3).

JAX, batched over leading axes, differentiable.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp

from .contact import (
    _float_dtype,
    contact_dim,
    contact_rotations,
    wrench_basis,
)
from .kinematics import contact_jacobians  # point_jacobian for K points, one FK pass

__all__ = [
    "grasp_matrix",
    "grasp_matrix_from_frames",
    "contact_forces_to_wrench",
    "hand_jacobian",
    "hand_jacobian_from_point_jacobians",
]


def _hat(w: jnp.ndarray) -> jnp.ndarray:
    """Skew matrices (..., 3, 3) of vectors (..., 3): ``hat(w) v = w x v``."""
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    z = jnp.zeros_like(wx)
    return jnp.stack(
        [
            jnp.stack([z, -wz, wy], axis=-1),
            jnp.stack([wz, z, -wx], axis=-1),
            jnp.stack([-wy, wx, z], axis=-1),
        ],
        axis=-2,
    )


def grasp_matrix_from_frames(
    T_obj_contact, model: str = "point_friction", center=None, char_length=None
) -> jnp.ndarray:
    """Grasp matrix (..., 6, K*m) from given contact frames ``T_obj_contact`` (..., K, 4, 4).

    Same as :func:`grasp_matrix` but with the tangent directions chosen by the caller
    (e.g. to reproduce a textbook example).
    """
    T = jnp.asarray(T_obj_contact)
    T = T.astype(_float_dtype(T))
    if T.ndim < 3 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T_obj_contact must be (..., K, 4, 4), got {T.shape}")
    R = T[..., :3, :3]
    p = T[..., :3, 3]
    return _grasp_matrix(R, p, model, center, char_length)


def _grasp_matrix(R, p, model, center, char_length) -> jnp.ndarray:
    dtype = R.dtype
    batch, K = R.shape[:-3], R.shape[-3]
    m = contact_dim(model)
    if center is not None:
        c = jnp.broadcast_to(jnp.asarray(center, dtype), batch + (3,))
        p = p - c[..., None, :]
    B = wrench_basis(model, dtype)
    Bf, Bt = B[:3], B[3:]  # (3, m) each
    RBf = jnp.einsum("...ij,jm->...im", R, Bf)  # (..., K, 3, m)
    RBt = jnp.einsum("...ij,jm->...im", R, Bt)
    force = RBf
    torque = jnp.einsum("...ij,...jm->...im", _hat(p), RBf) + RBt
    if char_length is not None:
        L = jnp.broadcast_to(jnp.asarray(char_length, dtype), batch)
        torque = torque / L[..., None, None, None]
    Gi = jnp.concatenate([force, torque], axis=-2)  # (..., K, 6, m)
    G = jnp.moveaxis(Gi, -3, -2).reshape(batch + (6, K * m))
    return G


def grasp_matrix(
    points, normals, model: str = "point_friction", center=None, char_length=None
) -> jnp.ndarray:
    """Grasp matrix ``G`` (..., 6, K*m) of K contacts (theory.md 2.1.2).

    ``G = [G_1 ... G_K]``, ``G_i = Ad_(T_oci^-1)^T B_ci``; for point_friction
    ``G_i = [[R_i], [hat(p_i - center) R_i]]`` with ``R_i`` the contact frame of
    :func:`jaxgrasp.contact_frames` (z along the inward normal). Columns are grouped
    per contact: columns ``i*m : (i+1)*m`` belong to contact i, in the model's force
    coordinates (``(f_x, f_y, f_z[, tau_z])`` or ``(f_z,)``).

    Torque scaling: with ``char_length = L`` the torque rows are divided by L, i.e. the
    wrench is ``(f, tau / L)``, so that forces and torques have the same unit and
    wrench-space distances (epsilon quality, rank tolerances) do not depend on the
    object's scale. ``L`` is typically the object's radius or the largest distance of a
    contact from ``center``.

    Args:
      points: (..., K, 3) contact points in the object frame.
      normals: (..., K, 3) inward normals (into the object), any positive length.
      model: "frictionless" | "point_friction" | "soft_finger" (static).
      center: (..., 3) point torques are taken about (e.g. the object's centre of mass);
        default the origin of the object frame.
      char_length: scalar or (...) characteristic length for the torque scaling; default
        none (torques in N m).

    Returns:
      (..., 6, K*m), wrench rows (f_x, f_y, f_z, tau_x, tau_y, tau_z).
    """
    points = jnp.asarray(points)
    normals = jnp.asarray(normals)
    dtype = _float_dtype(points, normals)
    shape = jnp.broadcast_shapes(points.shape, normals.shape)
    if len(shape) < 2 or shape[-1] != 3:
        raise ValueError(f"points/normals must be (..., K, 3), got {shape}")
    points = jnp.broadcast_to(points.astype(dtype), shape)
    R = contact_rotations(jnp.broadcast_to(normals.astype(dtype), shape))
    return _grasp_matrix(R, points, model, center, char_length)


def contact_forces_to_wrench(G, f) -> jnp.ndarray:
    """Object wrench ``F_o = G f_c`` (..., 6) from ``G`` (..., 6, n) and ``f`` (..., n)."""
    G = jnp.asarray(G)
    f = jnp.asarray(f)
    return jnp.einsum("...ij,...j->...i", G, f)


def hand_jacobian_from_point_jacobians(
    point_jacobians, normals_world, model: str = "point_friction"
) -> jnp.ndarray:
    """Hand Jacobian from per-contact point Jacobians (..., K*m, n).

    Args:
      point_jacobians: (..., K, 6, n): for contact i, rows 0-2 the world linear velocity
        of the finger point at the contact per joint rate, rows 3-5 the world angular
        velocity of the finger body (as :func:`jaxgrasp.point_jacobian`).
      normals_world: (..., K, 3) inward object normals in the world frame.
      model: contact model (static).

    Returns:
      (..., K*m, n): rows ``B_ci^T Ad_(T_w,ci)^-1 J^s`` stacked per contact, i.e.
      ``R_ci^T v_point`` (and ``z_ci . w`` for soft_finger; only ``z_ci . v_point`` for
      frictionless).
    """
    J = jnp.asarray(point_jacobians)
    normals = jnp.asarray(normals_world)
    dtype = _float_dtype(J, normals)
    J = J.astype(dtype)
    if J.ndim < 3 or J.shape[-2] != 6:
        raise ValueError(f"point_jacobians must be (..., K, 6, n), got {J.shape}")
    K, n = J.shape[-3], J.shape[-1]
    R = contact_rotations(normals.astype(dtype))  # (..., K, 3, 3)
    batch = jnp.broadcast_shapes(J.shape[:-3], R.shape[:-3])
    J = jnp.broadcast_to(J, batch + J.shape[-3:])
    R = jnp.broadcast_to(R, batch + R.shape[-3:])
    lin = jnp.einsum("...ji,...jn->...in", R, J[..., :3, :])  # R^T v
    ang = jnp.einsum("...ji,...jn->...in", R, J[..., 3:, :])  # R^T w
    twist_c = jnp.concatenate([lin, ang], axis=-2)  # (..., K, 6, n) in contact frames
    B = wrench_basis(model, dtype)
    rows = jnp.einsum("jm,...jn->...mn", B, twist_c)  # (..., K, m, n)
    m = contact_dim(model)
    return rows.reshape(batch + (K * m, n))


def hand_jacobian(
    hand,
    q,
    bodies: Sequence,
    points_world,
    normals_world,
    model: str = "point_friction",
    T_world_root=None,
) -> jnp.ndarray:
    """Hand Jacobian ``J_H`` (..., K*m, n_joints) of K contacts (theory.md 2.3).

    ``J_H = blockdiag-stacked B_ci^T Ad_(T_w,ci)^-1 J^s`` (built on
    :func:`jaxgrasp.point_jacobian`, via one shared FK pass): for point contacts the rows
    of contact i are ``R_ci^T`` times the world linear velocity of the finger point at
    ``points_world[..., i, :]`` (rigidly attached to ``bodies[i]``) per joint rate; the
    soft finger adds the angular velocity about the normal. Contact frames are
    :func:`jaxgrasp.contact_frames` of the world normals, so they match
    :func:`grasp_matrix` when object and world frame coincide. With the object moving
    with body twist ``V^b`` the grasp condition reads ``J_H theta_dot = G^T V^b``.

    Args:
      hand: a HandModel (see :func:`jaxgrasp.load_hand`).
      q: (..., n_joints) joint positions.
      bodies: static tuple of K body indices or names, the finger body of each contact.
      points_world: (..., K, 3) contact points in the world frame.
      normals_world: (..., K, 3) inward object normals in the world frame.
      model: contact model (static).
      T_world_root: optional (..., 4, 4) pose of the hand, passed to point_jacobian.

    Returns:
      (..., K*m, n_joints).
    """
    points_world = jnp.asarray(points_world)
    bodies = tuple(bodies)
    if points_world.ndim < 2 or points_world.shape[-2] != len(bodies):
        raise ValueError(
            f"{len(bodies)} bodies for points of shape {points_world.shape}"
        )
    _, J = contact_jacobians(hand, q, bodies, points_world, T_world_root=T_world_root)
    return hand_jacobian_from_point_jacobians(J, normals_world, model)
