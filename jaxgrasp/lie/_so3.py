"""so(3) and SO(3): hat/vee, exponential and logarithm, left Jacobians (theory.md 1.2).

Rotation matrices are arrays ``(*batch, 3, 3)``, rotation vectors (exponential
coordinates ``w * theta``) are ``(*batch, 3)``. All functions broadcast leading axes
numpy-style, keep the input dtype and are smooth (finite derivatives of every order)
wherever the underlying map is.

Coefficients (``t = |w|``, ``W = hat(w)``), MLS eq. (2.14) and Sola, Deray & Atchuthan,
"A micro Lie theory", eqs. (143)-(146):

    exp(W)   = I + A W + B W^2,             A = sin t / t,   B = (1 - cos t) / t^2
    J_l(w)   = I + B W + C W^2,             C = (t - sin t) / t^3
    J_l^-1   = I - W / 2 + D W^2,           D = (1 - (t/2) cot(t/2)) / t^2

Each coefficient is an even function of t, so it is evaluated as a 4-term Taylor series
in ``t2 = t^2`` below a dtype-keyed threshold (_numerics.SMALL_ANGLE_SQ) and in closed
form above it, with the double-where shim. With four terms the float32 series is exact
to rounding up to t = 0.5, so float32 results agree with float64 to ~1e-7 relative at
every small angle; jaxlie's ``SE3.exp`` uses ``V ~ R`` there and is off by ~t/2.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _numerics as nx

# Taylor series as (leading coefficient, nested ratios): see _numerics.horner.
_A_SERIES = (1.0, (-1 / 6, -1 / 20, -1 / 42))  # sin t / t
_B_SERIES = (0.5, (-1 / 12, -1 / 30, -1 / 56))  # (1 - cos t) / t^2
_C_SERIES = (1 / 6, (-1 / 20, -1 / 42, -1 / 72))  # (t - sin t) / t^3
_D_SERIES = (1 / 12, (1 / 60, 1 / 42, 1 / 40))  # (1 - (t/2) cot(t/2)) / t^2


def hat(w):
    """Skew matrix of a 3-vector: ``hat(w) @ p = w x p``.

    Args:
      w: ``(*batch, 3)``.

    Returns:
      ``(*batch, 3, 3)``.
    """
    w = nx.as_float(w)
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([o, -z, y], axis=-1),
            jnp.stack([z, o, -x], axis=-1),
            jnp.stack([-y, x, o], axis=-1),
        ],
        axis=-2,
    )


def vee(W):
    """Inverse of :func:`hat`: ``(*batch, 3, 3) -> (*batch, 3)``.

    Uses the antisymmetric part ``(W - W^T) / 2``, so it is also the orthogonal
    projection of an arbitrary 3x3 matrix onto so(3) (and its derivative is defined
    everywhere).
    """
    W = nx.as_float(W)
    return 0.5 * jnp.stack(
        [
            W[..., 2, 1] - W[..., 1, 2],
            W[..., 0, 2] - W[..., 2, 0],
            W[..., 1, 0] - W[..., 0, 1],
        ],
        axis=-1,
    )


def _split(t2):
    """Mask of the series branch and a safe angle for the closed form (double where)."""
    small = t2 < nx.small_angle_sq(t2.dtype)
    t2_safe = jnp.where(small, 1.0, t2)
    return small, t2_safe, jnp.sqrt(t2_safe)


def _coeff_ab(t2):
    """A = sin t / t and B = (1 - cos t) / t^2 as functions of t2 = t^2."""
    small, t2s, t = _split(t2)
    a = jnp.sin(t) / t
    # 1 - cos t = 2 sin^2(t/2): no cancellation in float32.
    half = jnp.sin(0.5 * t) / (0.5 * t)
    b = 0.5 * half * half
    return (
        jnp.where(small, nx.horner(t2, *_A_SERIES), a),
        jnp.where(small, nx.horner(t2, *_B_SERIES), b),
    )


def _coeff_c(t2):
    """C = (t - sin t) / t^3 as a function of t2."""
    small, t2s, t = _split(t2)
    c = (t - jnp.sin(t)) / (t * t2s)
    return jnp.where(small, nx.horner(t2, *_C_SERIES), c)


def _coeff_d(t2):
    """D = (1 - (t/2) cot(t/2)) / t^2 as a function of t2 (singular at t = 2 pi k)."""
    small, t2s, t = _split(t2)
    h = 0.5 * t
    d = (1.0 - h * jnp.cos(h) / jnp.sin(h)) / t2s
    return jnp.where(small, nx.horner(t2, *_D_SERIES), d)


def _poly(W, c0, c1, c2):
    """``c0 I + c1 W + c2 W^2`` for coefficient arrays of the batch shape."""
    eye = nx.eye_like(W, 3)
    W2 = W @ W
    return (
        c0[..., None, None] * eye + c1[..., None, None] * W + c2[..., None, None] * W2
    )


def so3_exp(w):
    """Exponential map so(3) -> SO(3) (Rodrigues), from exponential coordinates.

    Args:
      w: rotation vector ``(*batch, 3)`` (axis times angle).

    Returns:
      ``R = exp(hat(w))``, ``(*batch, 3, 3)``.
    """
    w = nx.as_float(w)
    t2 = nx.sq_norm(w)
    a, b = _coeff_ab(t2)
    return _poly(hat(w), jnp.ones_like(t2), a, b)


def rodrigues(axis, theta):
    """Rodrigues' formula ``I + sin(t) K + (1 - cos t) K^2``, ``K = hat(axis)``.

    Args:
      axis: unit rotation axis ``(*batch, 3)`` (not normalised here: the formula of
        theory.md 1.2 as written; use :func:`so3_exp` or ``axis_angle_to_matrix`` for
        non-unit axes).
      theta: angle ``(*batch)``; leading axes broadcast with ``axis``.

    Returns:
      ``(*batch, 3, 3)``.
    """
    axis, theta = nx.common_float(axis, theta)
    axis, theta = nx.broadcast_batch((axis, 1), (theta, 0))
    s = jnp.sin(theta)
    one_minus_c = 2.0 * jnp.sin(0.5 * theta) ** 2
    return _poly(hat(axis), jnp.ones_like(theta), s, one_minus_c)


def so3_log(R):
    """Logarithm SO(3) -> so(3) as a rotation vector with angle in ``[0, pi]``.

    Computed through the quaternion (Shepperd's branch-robust extraction, then
    ``2 atan2(|v|, w) v / |v|``), which is accurate at every angle including pi, where
    the ``arccos(trace)`` formula loses half the digits. Exactly at angle pi the result
    is one of the two valid rotation vectors ``+-pi n`` (chosen by the quaternion's sign
    tie-break); the map is discontinuous there, so derivatives are one-sided.

    Args:
      R: ``(*batch, 3, 3)`` rotation matrix.

    Returns:
      ``(*batch, 3)``.
    """
    from ._quaternion import quat_from_matrix, quat_log

    return quat_log(quat_from_matrix(R))


def so3_compose(R1, R2):
    """``R1 @ R2`` with numpy-style broadcasting of leading axes."""
    R1, R2 = nx.common_float(R1, R2)
    R1, R2 = nx.broadcast_batch((R1, 2), (R2, 2))
    return R1 @ R2


def so3_inverse(R):
    """``R^-1 = R^T``."""
    return jnp.swapaxes(nx.as_float(R), -1, -2)


def so3_apply(R, p):
    """Rotate points: ``R p`` for ``R (*batch, 3, 3)``, ``p (*batch, 3)``."""
    R, p = nx.common_float(R, p)
    R, p = nx.broadcast_batch((R, 2), (p, 1))
    return jnp.einsum("...ij,...j->...i", R, p)


def so3_left_jacobian(w):
    """Left Jacobian of SO(3), ``J_l(w) = I + B W + C W^2`` (MLS's ``A`` of eq. 2.36).

    ``exp(hat(w + dw)) ~ exp(hat(J_l(w) dw)) exp(hat(w))``; it is also the matrix
    ``V`` with ``p = V v`` in the SE(3) exponential.

    Args:
      w: ``(*batch, 3)``.

    Returns:
      ``(*batch, 3, 3)``.
    """
    w = nx.as_float(w)
    t2 = nx.sq_norm(w)
    _, b = _coeff_ab(t2)
    return _poly(hat(w), jnp.ones_like(t2), b, _coeff_c(t2))


def so3_left_jacobian_inverse(w):
    """``J_l(w)^-1 = I - W/2 + D W^2`` in closed form.

    Singular (infinite) at ``|w| = 2 pi k, k >= 1``, where ``J_l`` is not invertible; it
    is finite for every rotation vector returned by :func:`so3_log` (``|w| <= pi``).
    """
    w = nx.as_float(w)
    t2 = nx.sq_norm(w)
    return _poly(hat(w), jnp.ones_like(t2), jnp.full_like(t2, -0.5), _coeff_d(t2))
