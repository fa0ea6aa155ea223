"""Denavit-Hartenberg chains and their conversion to twists (theory.md §1.5, approach 1).

Standard (distal) DH convention: link i's frame follows from link i-1's by

    T_(i-1),i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i),

joint i acting about (revolute: theta_i) or along (prismatic: d_i) the z axis of frame
i-1. `hand_from_dh` turns such a chain into a `HandModel`: joint i's twist is read off
frame i-1 at the zero configuration (axis z_(i-1) through origin o_(i-1)), so that the
product of exponentials reproduces the DH product exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .hand import HandModel, make_hand

__all__ = ["dh_transform", "dh_forward", "hand_from_dh"]


def dh_transform(a: jax.Array, alpha: jax.Array, d: jax.Array, theta: jax.Array) -> jax.Array:
    """Rz(theta) Tz(d) Tx(a) Rx(alpha), batched over broadcast leading axes -> (..., 4, 4)."""
    a, alpha, d, theta = jnp.broadcast_arrays(*map(jnp.asarray, (a, alpha, d, theta)))
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    z, o = jnp.zeros_like(ct), jnp.ones_like(ct)
    rows = [
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [z, sa, ca, d],
        [z, z, z, o],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def dh_forward(
    dh: jax.Array, q: jax.Array, joint_types: Sequence[str] | None = None
) -> jax.Array:
    """Poses of all link frames by the DH product.

    Args:
        dh: (n, 4) rows (a, alpha, d, theta_offset).
        q: (..., n) joint values (added to theta for revolute, to d for prismatic joints).
        joint_types: "revolute"/"prismatic" per joint (default all revolute).

    Returns:
        (..., n, 4, 4) poses T_0i of link frames 1..n in the base frame 0.
    """
    dh = jnp.asarray(dh)
    n = dh.shape[0]
    types = tuple(joint_types or ("revolute",) * n)
    q = jnp.asarray(q, dh.dtype)
    T = jnp.broadcast_to(jnp.eye(4, dtype=dh.dtype), (*q.shape[:-1], 4, 4))
    out = []
    for i in range(n):
        a, alpha, d, th = dh[i]
        if types[i] == "revolute":
            Ti = dh_transform(a, alpha, d, th + q[..., i])
        else:
            Ti = dh_transform(a, alpha, d + q[..., i], th)
        T = T @ Ti
        out.append(T)
    return jnp.stack(out, axis=-3)


def hand_from_dh(
    dh: np.ndarray,
    joint_types: Sequence[str] | None = None,
    *,
    joint_lower: np.ndarray | None = None,
    joint_upper: np.ndarray | None = None,
    name: str = "dh_chain",
) -> HandModel:
    """A serial chain from DH parameters as a `HandModel` (one body per link frame).

    Args:
        dh: (n, 4) rows (a, alpha, d, theta_offset).
        joint_types: "revolute"/"prismatic" per joint (default all revolute).

    Returns:
        A `HandModel` whose body i is DH link frame i+1; its `forward_kinematics` equals
        `dh_forward` (tested).
    """
    dh = np.asarray(dh, dtype=np.float64)
    if dh.ndim != 2 or dh.shape[1] != 4:
        raise ValueError(f"dh must have shape (n, 4) rows (a, alpha, d, theta), got {dh.shape}")
    n = dh.shape[0]
    types = tuple(joint_types or ("revolute",) * n)
    if any(t not in ("revolute", "prismatic") for t in types):
        raise ValueError(f"joint types must be 'revolute' or 'prismatic', got {types}")
    T0 = np.asarray(dh_forward(dh, np.zeros(n), types))
    frames = np.concatenate([np.eye(4)[None], T0], axis=0)  # frames 0..n
    twists, anchors = [], []
    for i in range(n):
        z, o = frames[i, :3, 2], frames[i, :3, 3]
        if types[i] == "revolute":
            twists.append(np.concatenate([-np.cross(z, o), z]))
            anchors.append(o)
        else:
            twists.append(np.concatenate([z, np.zeros(3)]))
            anchors.append(np.zeros(3))
    return make_hand(
        joint_twists=np.array(twists),
        joint_anchors=np.array(anchors),
        joint_types=tuple("hinge" if t == "revolute" else "slide" for t in types),
        joint_body=tuple(range(n)),
        body_parent=tuple(range(-1, n - 1)),
        T_root_body0=T0,
        joint_lower=joint_lower,
        joint_upper=joint_upper,
        body_names=tuple(f"link{i + 1}" for i in range(n)),
        name=name,
        source="dh",
    )
