"""Unit quaternions, scalar first ``(w, x, y, z)`` (theory.md 1.2, conventions).

Arrays are ``(*batch, 4)``. ``q`` and ``-q`` are the same rotation; functions that
return a rotation's quaternion return the *canonical* one (``w >= 0``, ties broken by
the first nonzero of ``x, y, z`` being positive), so outputs are deterministic.

SciPy's ``Rotation`` uses ``(x, y, z, w)`` unless ``scalar_first=True``.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import _numerics as nx

_IDENTITY = (1.0, 0.0, 0.0, 0.0)

# atan(x) / x = 1 - x^2/3 + x^4/5 - x^6/7 (+ x^8/9), Horner ratios.
_ATAN_SERIES = (1.0, (-1 / 3, -3 / 5, -5 / 7))
# cos(t/2) and sin(t/2)/t as series in t2 = t^2.
_COS_HALF_SERIES = (1.0, (-1 / 8, -1 / 48, -1 / 120))
_SINC_HALF_SERIES = (0.5, (-1 / 24, -1 / 80, -1 / 168))


def quat_mul(q, p):
    """Hamilton product ``q p = (q0 p0 - q.p, q0 p + p0 q + q x p)``.

    ``Q_ab Q_bc = Q_ac`` (same order as matrix composition).
    """
    q, p = nx.common_float(q, p)
    q, p = nx.broadcast_batch((q, 1), (p, 1))
    w1, x1, y1, z1 = (q[..., i] for i in range(4))
    w2, x2, y2, z2 = (p[..., i] for i in range(4))
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_conjugate(q):
    """``(w, -x, -y, -z)``."""
    q = nx.as_float(q)
    return jnp.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_inverse(q):
    """``q* / |q|^2`` (the conjugate for unit q; the zero quaternion maps to 0)."""
    q = nx.as_float(q)
    n2 = nx.sq_norm(q)[..., None]
    zero = n2 <= 0
    return jnp.where(zero, 0.0, quat_conjugate(q) / jnp.where(zero, 1.0, n2))


def quat_normalize(q):
    """``q / |q|``; the zero quaternion maps to the identity ``(1, 0, 0, 0)``."""
    q = nx.as_float(q)
    return nx.safe_normalize(q, _IDENTITY)


def quat_canonical(q):
    """Sign-canonical representative: ``w > 0``, or if ``w == 0`` the first nonzero of
    ``(x, y, z)`` positive. The zero quaternion is returned unchanged."""
    q = nx.as_float(q)
    sign = jnp.ones_like(q[..., 0])
    for i in (3, 2, 1, 0):  # innermost fallback last: w decides first
        c = q[..., i]
        sign = jnp.where(c != 0, jnp.where(c > 0, 1.0, -1.0), sign)
    return q * sign[..., None]


def quat_to_matrix(q):
    """Rotation matrix of a quaternion ``(*batch, 4) -> (*batch, 3, 3)``.

    Uses ``s = 2 / |q|^2``, so a non-unit quaternion gives the rotation of ``q / |q|``
    (the zero quaternion gives the identity).
    """
    q = nx.as_float(q)
    n2 = nx.sq_norm(q)
    s = jnp.where(n2 > 0, 2.0 / jnp.where(n2 > 0, n2, 1.0), 0.0)
    w, x, y, z = (q[..., i] for i in range(4))
    xx, yy, zz = s * x * x, s * y * y, s * z * z
    xy, xz, yz = s * x * y, s * x * z, s * y * z
    wx, wy, wz = s * w * x, s * w * y, s * w * z
    return jnp.stack(
        [
            jnp.stack([1.0 - yy - zz, xy - wz, xz + wy], axis=-1),
            jnp.stack([xy + wz, 1.0 - xx - zz, yz - wx], axis=-1),
            jnp.stack([xz - wy, yz + wx, 1.0 - xx - yy], axis=-1),
        ],
        axis=-2,
    )


def quat_from_matrix(R):
    """Quaternion of a rotation matrix, Shepperd's method, canonical sign (``w >= 0``).

    Shepperd (1978): of ``4w^2 = 1 + tr R`` and ``4x^2 = 1 + 2 R_00 - tr R`` (and y, z)
    the largest is at least 1 (they sum to 4), and the row of the symmetric 4x4 matrix
    ``4 q q^T`` that belongs to it is ``4 |q_k| q``; it is computed from sums and
    differences of entries of R only, and normalised. No square root of a possibly
    negative number is taken, and the divisor is at least 1, so value and derivatives
    are finite for *any* 3x3 input (a non-orthogonal R gives a nearby unit quaternion).

    Args:
      R: ``(*batch, 3, 3)``.

    Returns:
      ``(*batch, 4)`` unit quaternion, canonical sign.
    """
    R = nx.as_float(R)
    m = [[R[..., i, j] for j in range(3)] for i in range(3)]
    tr = m[0][0] + m[1][1] + m[2][2]
    cw = jnp.stack(
        [1.0 + tr, m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]], -1
    )
    cx = jnp.stack(
        [m[2][1] - m[1][2], 1.0 + m[0][0] - m[1][1] - m[2][2], m[0][1] + m[1][0],
         m[0][2] + m[2][0]], -1)  # fmt: skip
    cy = jnp.stack(
        [m[0][2] - m[2][0], m[0][1] + m[1][0], 1.0 - m[0][0] + m[1][1] - m[2][2],
         m[1][2] + m[2][1]], -1)  # fmt: skip
    cz = jnp.stack(
        [m[1][0] - m[0][1], m[0][2] + m[2][0], m[1][2] + m[2][1],
         1.0 - m[0][0] - m[1][1] + m[2][2]], -1)  # fmt: skip
    # Largest of 4w^2, 4x^2, 4y^2, 4z^2  <=>  largest of tr, R00, R11, R22.
    # Ties resolve to the earlier candidate (w, then x, y, z): deterministic.
    d = jnp.stack([tr, m[0][0], m[1][1], m[2][2]], axis=-1)
    k = jnp.argmax(d, axis=-1)[..., None]
    c = jnp.where(k == 0, cw, jnp.where(k == 1, cx, jnp.where(k == 2, cy, cz)))
    q = c / jnp.sqrt(nx.sq_norm(c))[..., None]
    return quat_canonical(q)


def quat_exp(r):
    """Quaternion ``(cos(theta/2), sin(theta/2) n)`` of a rotation vector ``theta n``.

    Args:
      r: ``(*batch, 3)``.

    Returns:
      ``(*batch, 4)`` unit quaternion (``w < 0`` for ``theta > pi``: not canonicalised,
      so that ``quat_exp(t r)`` is a continuous one-parameter group in t).
    """
    r = nx.as_float(r)
    t2 = nx.sq_norm(r)
    small = t2 < nx.small_angle_sq(t2.dtype)
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    c = jnp.where(small, nx.horner(t2, *_COS_HALF_SERIES), jnp.cos(0.5 * t))
    s = jnp.where(small, nx.horner(t2, *_SINC_HALF_SERIES), jnp.sin(0.5 * t) / t)
    return jnp.concatenate([c[..., None], s[..., None] * r], axis=-1)


def quat_log(q):
    """Rotation vector, angle in [0, pi], of q: ``2 atan2(|v|, |w|) v / |v|``
    (of the canonical sign, so ``quat_log(q) == quat_log(-q)``).

    Scale-invariant (a non-unit q gives the rotation vector of ``q / |q|``); the zero
    quaternion maps to 0. At exactly ``w = 0`` (angle pi) the sign tie-break of
    :func:`quat_canonical` picks one of the two valid vectors.

    Args:
      q: ``(*batch, 4)``.

    Returns:
      ``(*batch, 3)``.
    """
    q = quat_canonical(nx.as_float(q))
    w, v = q[..., 0], q[..., 1:]
    n2 = nx.sq_norm(v)
    # Series of atan(x)/x in x^2 = n^2 / w^2 where that is small (w > 0 then).
    small = n2 < nx.small_half_tan_sq(q.dtype) * w * w
    w_s = jnp.where(small, w, 1.0)
    series = 2.0 * nx.horner(n2 / (w_s * w_s), *_ATAN_SERIES) / w_s
    # Closed form where |v| > 0 (n2 = 0 with w = 0 only for the zero quaternion).
    safe = small | (n2 <= 0)
    n = jnp.sqrt(jnp.where(safe, 1.0, n2))
    closed = 2.0 * jnp.arctan2(jnp.where(safe, 0.0, n), jnp.where(safe, 1.0, w)) / n
    return jnp.where(small, series, closed)[..., None] * v


def quat_slerp(q0, q1, t):
    """Spherical linear interpolation ``q0 (q0^-1 q1)^t``, the short way.

    The relative rotation ``q0^-1 q1`` is sign-canonicalised before its power is taken,
    so the path is the shorter of the two great arcs (SciPy's ``Slerp`` behaves alike).
    ``t = 0`` gives ``q0``, ``t = 1`` gives ``+-q1``. When ``q0`` and ``q1`` are exactly
    opposite rotations (180 degrees apart) the short way is not unique (one of the two
    is picked by the sign tie-break) and the derivative is one-sided.

    Args:
      q0, q1: ``(*batch, 4)`` unit quaternions.
      t: ``(*batch)`` interpolation parameter (any real; extrapolates outside [0, 1]).

    Returns:
      ``(*batch, 4)``; leading axes of the three arguments broadcast.
    """
    q0, q1, t = nx.common_float(q0, q1, t)
    q0, q1, t = nx.broadcast_batch((q0, 1), (q1, 1), (t, 0))
    dq = quat_mul(quat_inverse(q0), q1)
    return quat_mul(q0, quat_exp(t[..., None] * quat_log(dq)))
