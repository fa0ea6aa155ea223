"""Numerical helpers shared by the lie modules: dtypes, thresholds, safe operations.

Every formula of this package that divides by an angle (``sin(t)/t``, ``(1 - cos
t)/t^2``, ...) is written the same way (style.md 7.2):

1. a *dtype-keyed threshold* decides between a Taylor series and the closed form;
2. the *double where* swaps a harmless value into the closed form's input **before** the
   singular operation, so that neither its value nor its derivative (at any order) can
   be NaN/inf where the series is selected (``where(c, a, b)`` has gradient
   ``where(c, da, db)``, and ``0 * nan`` is ``nan``);
3. the series are written in the squared angle ``t2 = |w|^2``, which is smooth at 0, so
   no ``sqrt`` is ever differentiated at 0.

The thresholds cover float16, bfloat16, float32 and float64 (jaxlie's two-entry table
raises ``KeyError`` on bfloat16); any other inexact dtype falls back to a rule derived
from its machine epsilon.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

_F16 = np.dtype(jnp.float16)
_BF16 = np.dtype(jnp.bfloat16)
_F32 = np.dtype(jnp.float32)
_F64 = np.dtype(jnp.float64)

# Squared-angle bound below which the rotation coefficients A, B, C, D (see _so3.py) use
# their 4-term Taylor series. The truncation error of the worst series (sin t / t, next
# term t^8/9!) at the bound is ~1e-8 for float32 (t2 < 0.25) and ~3e-18 for float64
# (t2 < 1e-3), i.e. below each dtype's epsilon; above the bound the closed forms lose at
# most a few ulps of the *result* (their cancellation is multiplied by t^2 when used).
SMALL_ANGLE_SQ = {
    _F16: 1.0,
    _BF16: 1.0,
    _F32: 0.25,
    _F64: 1e-3,
}

# Bound on x^2 = tan^2(theta/2) below which atan(x)/x uses its series in quaternion logs
# (next term x^8/9 below eps at the bound).
SMALL_HALF_TAN_SQ = {
    _F16: 0.1,
    _BF16: 0.1,
    _F32: 1e-2,
    _F64: 1e-4,
}

# sin(beta) (Euler ZYZ) / cos(pitch) (RPY) below which the Euler angles are treated as
# singular (gimbal lock). Treating a nonsingular R as singular costs an error of the
# order of this bound in the reconstructed R, so it is a few ulps.
EULER_SINGULAR = {
    _F16: 4e-3,
    _BF16: 3e-2,
    _F32: 5e-7,
    _F64: 1e-15,
}


def _lookup(table: dict, dtype, fallback) -> float:
    dt = np.dtype(dtype)
    if dt in table:
        return table[dt]
    return fallback(float(jnp.finfo(dt).eps))


def small_angle_sq(dtype) -> float:
    """Squared-angle threshold for the rotation Taylor branches of ``dtype``."""
    return _lookup(SMALL_ANGLE_SQ, dtype, lambda eps: min(1.0, (eps * 3e5) ** 0.25))


def small_half_tan_sq(dtype) -> float:
    """Threshold on ``tan^2(theta/2)`` for the quaternion-log series of ``dtype``."""
    return _lookup(SMALL_HALF_TAN_SQ, dtype, lambda eps: min(0.1, (eps * 9) ** 0.25))


def euler_singular(dtype) -> float:
    """Gimbal-lock threshold for the Euler-angle extractions of ``dtype``."""
    return _lookup(EULER_SINGULAR, dtype, lambda eps: 4 * eps)


def as_float(x) -> jnp.ndarray:
    """``jnp.asarray(x)``, with integer/bool inputs promoted to the default float."""
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        x = x.astype(jnp.result_type(float))
    return x


def common_float(*xs) -> list[jnp.ndarray]:
    """Convert all arguments to one float dtype (their promoted dtype)."""
    xs = [as_float(x) for x in xs]
    dt = jnp.result_type(*xs)
    return [x.astype(dt) for x in xs]


def broadcast_batch(*pairs) -> list[jnp.ndarray]:
    """Broadcast the leading (batch) axes of several arrays numpy-style.

    Args:
      *pairs: ``(array, core_ndim)`` tuples; the last ``core_ndim`` axes of each array
      are
        its core shape (e.g. 2 for a matrix, 1 for a vector, 0 for a scalar).

    Returns:
      The arrays, explicitly broadcast to a common batch shape (so that later arithmetic
      never relies on rank promotion, which the test configuration turns into an error).
    """
    arrays = [jnp.asarray(a) for a, _ in pairs]
    batches = [a.shape[: a.ndim - k] for a, (_, k) in zip(arrays, pairs)]
    batch = np.broadcast_shapes(*batches)
    out = []
    for a, (_, k) in zip(arrays, pairs):
        core = a.shape[a.ndim - k :]
        out.append(jnp.broadcast_to(a, batch + core))
    return out


def eye_like(x: jnp.ndarray, n: int) -> jnp.ndarray:
    """Identity ``(*batch, n, n)``, batch shape of the matrix ``x`` and its dtype."""
    return jnp.broadcast_to(jnp.eye(n, dtype=x.dtype), x.shape[:-2] + (n, n))


def sq_norm(x: jnp.ndarray, axis: int = -1) -> jnp.ndarray:
    """Squared Euclidean norm along ``axis`` (smooth everywhere)."""
    return jnp.sum(x * x, axis=axis)


def safe_norm(x: jnp.ndarray, axis: int = -1, keepdims: bool = False) -> jnp.ndarray:
    """Euclidean norm with a zero (not NaN) gradient at 0, masked per element.

    optax's ``safe_norm`` pattern: the squared norm is replaced by 1 where it is 0
    before the square root, then the result is put back to 0 (a double where).
    """
    n2 = jnp.sum(x * x, axis=axis, keepdims=keepdims)
    is_zero = n2 <= 0
    n = jnp.sqrt(jnp.where(is_zero, 1.0, n2))
    return jnp.where(is_zero, 0.0, n)


def safe_normalize(x: jnp.ndarray, fallback, axis: int = -1) -> jnp.ndarray:
    """``x / |x|`` along ``axis``; ``fallback`` (broadcastable to x) where x = 0."""
    n2 = jnp.sum(x * x, axis=axis, keepdims=True)
    is_zero = n2 <= 0
    n = jnp.sqrt(jnp.where(is_zero, 1.0, n2))
    fb = jnp.broadcast_to(jnp.asarray(fallback, dtype=x.dtype), x.shape)
    return jnp.where(is_zero, fb, x / n)


def safe_atan2(y: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
    """``atan2(y, x)``, returning 0 with zero gradient at ``(0, 0)`` instead of NaN."""
    both_zero = (y == 0) & (x == 0)
    return jnp.where(
        both_zero,
        0.0,
        jnp.arctan2(jnp.where(both_zero, 0.0, y), jnp.where(both_zero, 1.0, x)),
    )


def horner(t2: jnp.ndarray, c0, ratios) -> jnp.ndarray:
    """Series ``c0 * (1 + r0 t2 (1 + r1 t2 (1 + ...)))`` in nested (Horner) form."""
    acc = jnp.ones_like(t2)
    for r in reversed(ratios):
        acc = 1.0 + r * t2 * acc
    return c0 * acc


# --------------------------------------------------------------------------------------
# sin(x) and 1 - cos(x) as plain polynomials
# --------------------------------------------------------------------------------------

# XLA's CPU sin/cos do not vectorize here: sin + cos of 16 x 4096 float32 joint angles
# took ~1 ms, as long as the rest of the hand's FK + Jacobians (experiments/
# bench_kinematics.py). A Taylor polynomial on [-pi/4, pi/4] after Cody-Waite reduction
# by 2 pi, followed by two double-angle steps, is a handful of fused multiply-adds.
# Terms: float32 to x^9 / x^10 (next term < 2e-9 at pi/4), float64 to x^17 / x^18 (next
# < 1e-19). The 1 - cos form has no cancellation at small angles (2 sin^2(x/2) exactly
# in series), which is what the exponential of a twist needs.
_TWO_PI_HI = 6.28125  # 8 significant bits: k * hi is exact for |k| < 2^16
_TWO_PI_LO = 0.0019353071795864769253  # 2 pi - hi, to double precision
_SIN_TERMS = {_F32: 4, _F64: 8}  # number of terms after the leading x


def _sin_1mcos_poly(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    m = _SIN_TERMS.get(np.dtype(x.dtype), 4 if jnp.finfo(x.dtype).bits <= 32 else 8)
    k = jnp.round(x * (1.0 / (2.0 * np.pi)))
    r = (x - k * _TWO_PI_HI) - k * _TWO_PI_LO  # in [-pi, pi]
    t = 0.25 * r  # in [-pi/4, pi/4]
    t2 = t * t
    # sin t = t (1 - t2/(2*3) (1 - t2/(4*5) (...))), 1 - cos t = t2/2 (1 - t2/(3*4) (...)).
    s = t * horner(t2, 1.0, [-1.0 / ((2 * i) * (2 * i + 1)) for i in range(1, m + 1)])
    v = t2 * horner(t2, 0.5, [-1.0 / ((2 * i + 1) * (2 * i + 2)) for i in range(1, m + 1)])
    for _ in range(2):  # sin 2t = 2 s (1 - v), 1 - cos 2t = 2 s^2
        s, v = 2.0 * s * (1.0 - v), 2.0 * s * s
    return s, v


@jax.custom_jvp
def sin_1mcos(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """``(sin x, 1 - cos x)`` elementwise, vectorizable, accurate to a few ulps.

    Exact derivatives by a custom JVP (d sin = cos dx, d(1 - cos) = sin dx), so
    gradients of any order are those of the true functions. Non-finite x gives NaN.
    """
    return _sin_1mcos_poly(x)


@sin_1mcos.defjvp
def _sin_1mcos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, v = sin_1mcos(x)
    return (s, v), ((1.0 - v) * dx, s * dx)
