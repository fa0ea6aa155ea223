"""SE(3) as 4x4 homogeneous matrices, twists, adjoints, velocities (theory.md 1.3, 1.6).

Conventions (theory.md): twist ``xi = (v, w)`` linear part first, ``hat6(xi) =
[[hat(w), v], [0, 0]]``, ``T_ab`` maps B-coordinates to A-coordinates, ``Ad_T =
[[R, hat(p) R], [0, R]]``. Transforms are ``(*batch, 4, 4)``, twists ``(*batch, 6)``,
points ``(*batch, 3)``; leading axes broadcast numpy-style.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _numerics as nx
from . import _so3


def make_transform(R, p):
    """``[[R, p], [0, 1]]`` from ``R (*batch, 3, 3)`` and ``p (*batch, 3)``."""
    R, p = nx.common_float(R, p)
    R, p = nx.broadcast_batch((R, 2), (p, 1))
    top = jnp.concatenate([R, p[..., None]], axis=-1)
    bottom = jnp.broadcast_to(
        jnp.asarray([0.0, 0.0, 0.0, 1.0], dtype=R.dtype), R.shape[:-2] + (1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)


def _rp(T):
    T = nx.as_float(T)
    return T[..., :3, :3], T[..., :3, 3]


def hat6(xi):
    """Twist coordinates ``(*batch, 6)`` to the se(3) matrix ``(*batch, 4, 4)``."""
    xi = nx.as_float(xi)
    top = jnp.concatenate([_so3.hat(xi[..., 3:]), xi[..., :3, None]], axis=-1)
    bottom = jnp.zeros(xi.shape[:-1] + (1, 4), dtype=xi.dtype)
    return jnp.concatenate([top, bottom], axis=-2)


def vee6(X):
    """Inverse of :func:`hat6`: ``(v, w) = (X[:3, 3], vee(X[:3, :3]))``."""
    X = nx.as_float(X)
    return jnp.concatenate([X[..., :3, 3], _so3.vee(X[..., :3, :3])], axis=-1)


def se3_exp(xi):
    """Exponential se(3) -> SE(3): ``R = exp(hat(w))``, ``p = J_l(w) v`` (MLS eq. 2.36).

    Every coefficient uses the float32-accurate Taylor branches of ``_so3`` (style.md
    7.4).

    Args:
      xi: ``(*batch, 6)`` twist ``(v, w)`` (including the motion's magnitude).

    Returns:
      ``(*batch, 4, 4)``.
    """
    xi = nx.as_float(xi)
    v, w = xi[..., :3], xi[..., 3:]
    t2 = nx.sq_norm(w)
    a, b = _so3._coeff_ab(t2)
    c = _so3._coeff_c(t2)
    W = _so3.hat(w)
    one = jnp.ones_like(t2)
    R = _so3._poly(W, one, a, b)
    V = _so3._poly(W, one, b, c)
    return make_transform(R, jnp.einsum("...ij,...j->...i", V, v))


def se3_log(T):
    """Logarithm SE(3) -> se(3), total: ``w = so3_log(R)`` (angle in [0, pi]),
    ``v = J_l(w)^-1 p``.

    ``J_l^-1`` is finite for ``|w| <= pi``, so every T has a twist, at angle pi too
    (where ``w`` is one of the two valid choices ``+-pi n``, see ``so3_log``). The
    derivative is finite everywhere, including the identity (jaxlie's ``jlog`` is NaN
    there), and one-sided at angle exactly pi.
    """
    R, p = _rp(T)
    w = _so3.so3_log(R)
    Vinv = _so3.so3_left_jacobian_inverse(w)
    return jnp.concatenate([jnp.einsum("...ij,...j->...i", Vinv, p), w], axis=-1)


def se3_compose(T1, T2):
    """``T1 @ T2`` with broadcasting of leading axes."""
    T1, T2 = nx.common_float(T1, T2)
    T1, T2 = nx.broadcast_batch((T1, 2), (T2, 2))
    return T1 @ T2


def se3_inverse(T):
    """``[[R^T, -R^T p], [0, 1]]`` (exact, no matrix inversion)."""
    R, p = _rp(T)
    Rt = jnp.swapaxes(R, -1, -2)
    return make_transform(Rt, -jnp.einsum("...ij,...j->...i", Rt, p))


def se3_apply(T, p):
    """Transform points: ``R p + t`` for ``T (*batch, 4, 4)``, ``p (*batch, 3)``."""
    T, p = nx.common_float(T, p)
    T, p = nx.broadcast_batch((T, 2), (p, 1))
    return jnp.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


def adjoint(T):
    """Adjoint ``Ad_T = [[R, hat(p) R], [0, R]]`` ``(*batch, 6, 6)``: maps twists
    (``v`` first) from the frame of T's columns to the frame of its rows,
    ``Ad_T xi = vee6(T hat6(xi) T^-1)``."""
    R, p = _rp(T)
    Z = jnp.zeros_like(R)
    top = jnp.concatenate([R, _so3.hat(p) @ R], axis=-1)
    bottom = jnp.concatenate([Z, R], axis=-1)
    return jnp.concatenate([top, bottom], axis=-2)


def adjoint_inverse(T):
    """``Ad_T^-1 = Ad_(T^-1) = [[R^T, -R^T hat(p)], [0, R^T]]``, computed directly."""
    R, p = _rp(T)
    Rt = jnp.swapaxes(R, -1, -2)
    Z = jnp.zeros_like(R)
    top = jnp.concatenate([Rt, -(Rt @ _so3.hat(p))], axis=-1)
    bottom = jnp.concatenate([Z, Rt], axis=-1)
    return jnp.concatenate([top, bottom], axis=-2)


def _adjoint_apply(T, xi):
    T, xi = nx.common_float(T, xi)
    T, xi = nx.broadcast_batch((T, 2), (xi, 1))
    return jnp.einsum("...ij,...j->...i", adjoint(T), xi)


def _adjoint_inverse_apply(T, xi):
    T, xi = nx.common_float(T, xi)
    T, xi = nx.broadcast_batch((T, 2), (xi, 1))
    return jnp.einsum("...ij,...j->...i", adjoint_inverse(T), xi)


def revolute_twist(w, q):
    """Twist of a revolute joint about unit axis ``w`` through point ``q``:
    ``(-w x q, w)`` (theory.md 1.3). ``(*batch, 3), (*batch, 3) -> (*batch, 6)``."""
    w, q = nx.common_float(w, q)
    w, q = nx.broadcast_batch((w, 1), (q, 1))
    return jnp.concatenate([-jnp.cross(w, q), w], axis=-1)


def prismatic_twist(v):
    """Twist ``(v, 0)`` of a prismatic joint along v: ``(*batch, 3) -> (*batch, 6)``."""
    v = nx.as_float(v)
    return jnp.concatenate([v, jnp.zeros_like(v)], axis=-1)


def spatial_velocity(T, dT):
    """Spatial velocity ``V^s = vee6(dT T^-1)`` of a trajectory ``T(t)`` with derivative
    ``dT``; both ``(*batch, 4, 4)``, result ``(*batch, 6)``."""
    T, dT = nx.common_float(T, dT)
    T, dT = nx.broadcast_batch((T, 2), (dT, 2))
    return vee6(dT @ se3_inverse(T))


def body_velocity(T, dT):
    """Body velocity ``V^b = vee6(T^-1 dT)``; ``V^s = Ad_T V^b``."""
    T, dT = nx.common_float(T, dT)
    T, dT = nx.broadcast_batch((T, 2), (dT, 2))
    return vee6(se3_inverse(T) @ dT)


def compose_spatial_velocity(T_ab, Vs_ab, Vs_bc):
    """``V^s_ac = V^s_ab + Ad_(T_ab) V^s_bc`` (MLS Prop. 2.15)."""
    T_ab, Vs_ab, Vs_bc = nx.common_float(T_ab, Vs_ab, Vs_bc)
    T_ab, Vs_ab, Vs_bc = nx.broadcast_batch((T_ab, 2), (Vs_ab, 1), (Vs_bc, 1))
    return Vs_ab + _adjoint_apply(T_ab, Vs_bc)


def compose_body_velocity(T_bc, Vb_ab, Vb_bc):
    """``V^b_ac = Ad_(T_bc)^-1 V^b_ab + V^b_bc`` (MLS Prop. 2.15)."""
    T_bc, Vb_ab, Vb_bc = nx.common_float(T_bc, Vb_ab, Vb_bc)
    T_bc, Vb_ab, Vb_bc = nx.broadcast_batch((T_bc, 2), (Vb_ab, 1), (Vb_bc, 1))
    return _adjoint_inverse_apply(T_bc, Vb_ab) + Vb_bc
