"""Wrenches ``F = (f, tau)`` (force first), power pairing, reciprocity (theory.md 1.9).

With twists ``(v, w)`` and wrenches ``(f, tau)`` both linear part first, the power
pairing ``F . V = f.v + tau.w`` is the plain Euclidean dot product of the 6-vectors.
Twists change frame with ``V_b = Ad_(T_ba) V_a``, so power invariance ``F_a . V_a = F_b
. V_b`` forces ``F_a = Ad_(T_ba)^T F_b`` (MLS eq. 2.66).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from . import _numerics as nx
from ._se3 import adjoint


def wrench_transform(T_ba, F_b):
    """Express a wrench given in frame B in frame A: ``F_a = Ad_(T_ba)^T F_b``.

    ``T_ba`` maps A-coordinates to B-coordinates (the pose of A in B). Explicitly
    ``f_a = R^T f_b``, ``tau_a = R^T (tau_b - p x f_b)``: the moment is taken about A's
    origin.

    Args:
      T_ba: ``(*batch, 4, 4)``.
      F_b: ``(*batch, 6)``.

    Returns:
      ``(*batch, 6)``.
    """
    T_ba, F_b = nx.common_float(T_ba, F_b)
    T_ba, F_b = nx.broadcast_batch((T_ba, 2), (F_b, 1))
    return jnp.einsum("...ji,...j->...i", adjoint(T_ba), F_b)


def power(F, V):
    """Power ``F . V = f.v + tau.w`` ``(*batch)``; leading axes broadcast."""
    F, V = nx.common_float(F, V)
    F, V = nx.broadcast_batch((F, 1), (V, 1))
    return jnp.sum(F * V, axis=-1)


def reciprocal_complement(S, rtol=None, rank=None):
    """Basis of the span reciprocal to the columns of ``S`` under the pairing ``F . V``.

    For a span of ``m`` twists (columns) this is the span of wrenches doing no work on
    any of them, and vice versa; since the pairing is the Euclidean dot product it is
    the orthogonal complement of the column span, read off the full SVD ``S = U s V^T``
    as the left singular vectors beyond the rank.

    The rank is decided with the tolerance ``rtol * max(s)`` (default
    ``max(6, m) * eps``, NumPy's ``matrix_rank`` rule). The number of output columns
    must be static, so:

    - concrete ``S`` (outside ``jit``) and ``rank=None``: the numerical rank ``r`` is
      computed (NumPy side), and ``6 - r`` columns are returned (all batch entries must
      share it, else ``ValueError``);
    - under ``jit`` (traced ``S``) pass ``rank`` explicitly; without it the columns of S
      are assumed independent (``r = m``).

    The basis of a subspace is not a differentiable function of it (it is unique only up
    to rotations within the subspace), so gradients are stopped: this is a construction,
    not a metric. Use the projector ``I - S S^+`` to differentiate.

    Args:
      S: ``(*batch, 6, m)``.
      rtol: relative singular-value tolerance.
      rank: static rank of S, if known.

    Returns:
      ``(*batch, 6, 6 - r)`` with orthonormal columns.
    """
    S = jax.lax.stop_gradient(nx.as_float(S))
    n, m = S.shape[-2], S.shape[-1]
    if n != 6:
        raise ValueError(f"reciprocal_complement expects (*batch, 6, m), got {S.shape}")
    if m == 0:
        return jnp.broadcast_to(jnp.eye(6, dtype=S.dtype), S.shape[:-1] + (6,))
    if rtol is None:
        rtol = max(n, m) * float(jnp.finfo(S.dtype).eps)
    # LAPACK has no half-precision SVD: factor float16/bfloat16 inputs in float32.
    work = S.astype(jnp.float32) if jnp.finfo(S.dtype).bits < 32 else S
    U, s, _ = jnp.linalg.svd(work, full_matrices=True)
    U = U.astype(S.dtype)
    if rank is None:
        try:
            s_np = np.asarray(s)
        except jax.errors.TracerArrayConversionError:
            s_np = None
        if s_np is None:
            rank = min(m, n)
        else:
            ranks = np.sum(s_np > rtol * s_np.max(axis=-1, keepdims=True), axis=-1)
            ranks = np.atleast_1d(ranks)
            if ranks.size and not np.all(ranks == ranks.flat[0]):
                raise ValueError(
                    f"batch entries of S have different ranks {np.unique(ranks)}"
                )
            rank = int(ranks.flat[0]) if ranks.size else min(m, n)
    return U[..., :, int(rank) :]
