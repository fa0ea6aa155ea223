"""Closed-form distances shared by the geometry extraction (numpy) and the JAX SDFs.

Written against an array namespace ``xp`` (``jax.numpy`` or ``numpy``) so that the
static pair checks at load time use exactly the formula the energy differentiates.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np


def _safe_norm(v: jax.Array, axis: int = -1) -> jax.Array:
    """|v| along axis with a finite (zero) gradient at v = 0 (double where)."""
    if v.shape[axis] <= 4:
        # Explicit adds: XLA's CPU backend lowers a reduction over a length-3 axis to a
        # separate kernel that fusions cannot absorb (the hand SDF's backward pass was
        # 8x its forward pass with jnp.sum here).
        comps = [jnp.take(v, i, axis=axis) for i in range(v.shape[axis])]
        n2 = comps[0] * comps[0]
        for c in comps[1:]:
            n2 = n2 + c * c
    else:
        n2 = jnp.sum(v * v, axis=axis)
    ok = n2 > jnp.finfo(v.dtype).tiny
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def _dot(u: Any, v: Any, xp: Any = jnp) -> Any:
    """Dot product over the last axis; for JAX as explicit adds of the components (the
    fusible form, as in `_safe_norm`)."""
    if xp is np or u.shape[-1] > 4:
        return (u * v).sum(-1)
    out = u[..., 0] * v[..., 0]
    for i in range(1, u.shape[-1]):
        out = out + u[..., i] * v[..., i]
    return out


def _safe_div(a: Any, b: Any, xp: Any = jnp) -> Any:
    tiny = xp.finfo(xp.result_type(b)).tiny
    ok = xp.abs(b) > tiny
    return xp.where(ok, a / xp.where(ok, b, 1.0), 0.0)


def _segment_distance(p1: Any, q1: Any, p2: Any, q2: Any, xp: Any = jnp) -> Any:
    """Distance between segments [p1, q1] and [p2, q2], (..., 3) -> (...).

    Closed form with clamped parameters (Ericson, Real-Time Collision Detection, 5.1.9):
    s on the first segment from the unconstrained minimiser, clamped to [0, 1]; t from s,
    and where t leaves [0, 1], t clamped and s recomputed. Zero-length segments (spheres)
    and parallel segments are handled by guarded divisions (the parallel case takes s = 0,
    which is a minimiser when the segments are parallel).
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = _dot(d1, d1, xp)
    e = _dot(d2, d2, xp)
    f = _dot(d2, r, xp)
    c = _dot(d1, r, xp)
    b = _dot(d1, d2, xp)
    denom = a * e - b * b
    # Relative threshold: denom is ~ a e sin^2(angle); below this, treat as parallel.
    eps = 64 * xp.finfo(xp.result_type(denom)).eps
    par = denom <= eps * a * e
    s = xp.where(par, 0.0, xp.clip(_safe_div(b * f - c * e, xp.where(par, 1.0, denom), xp),
                                   0.0, 1.0))
    t = _safe_div(b * s + f, e, xp)
    s_lo = xp.clip(_safe_div(-c, a, xp), 0.0, 1.0)
    s_hi = xp.clip(_safe_div(b - c, a, xp), 0.0, 1.0)
    s = xp.where(t < 0.0, s_lo, xp.where(t > 1.0, s_hi, s))
    t = xp.clip(t, 0.0, 1.0)
    if xp is np:
        diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
        return np.linalg.norm(diff, axis=-1)
    # The distance is the minimum over (s, t) in the fixed square [0, 1]^2, so by
    # Danskin's theorem its derivative in the endpoints is the partial derivative at the
    # minimiser: s and t enter as constants, and the backward pass skips the clamps and
    # branches above. Exact to first order wherever the distance is differentiable
    # (unique closest points); second derivatives hold s and t fixed.
    s, t = jax.lax.stop_gradient(s), jax.lax.stop_gradient(t)
    diff = (p1 + d1 * s[..., None]) - (p2 + d2 * t[..., None])
    return _safe_norm(diff)
