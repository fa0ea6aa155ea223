"""Lower batched small-matrix linear algebra as plain XLA on the CPU, not LAPACK calls.

Why: jaxlib 0.10 runs a batched LAPACK custom call on the CPU (``potrf`` for
``cholesky``, ``trsm`` for ``triangular_solve``, ``getrf`` for ``lu``) by splitting the
batch over XLA's intra-op thread pool and blocking the pool thread that runs the call
until the pieces are done (``jax::ParallelBatchMap``). When XLA runs two such calls at
once, every pool thread can block waiting for pieces queued behind itself, and the
program hangs for ever. Measured here (2 cores, jax/jaxlib 0.10.2): the MJX validation
program of the built-in Allegro hand on the YCB soup can (16 grasps x 6 directions, the
Newton solver's batched Cholesky factorization) hung 4 runs out of 4, both XLA threads
parked in ``lapack_spotrf_ffi`` -> ``ParallelBatchMap`` -> ``BlockingCounter::Wait``
(``python -X faulthandler`` + ``gdb``); ``--xla_cpu_multi_thread_eigen=false`` did not
help. The same program with 2 grasps (12 environments) ran to the end.

`plain_xla_linalg` lowers ``cholesky`` with a column loop written here (left-looking,
one batched matrix-vector product per column; a fully unrolled one was up to 1.9x
faster at batch 384 but took 6-14 s to compile per call site) and ``triangular_solve`` with JAX's platform-independent rule
(the StableHLO op, which XLA's CPU compiler expands into ordinary loops). No custom
call, no nested parallelism. Cost (experiments/xla_linalg.py, cho_factor + cho_solve of
96 SPD 22 x 22 float32 matrices, 2 cores, two runs): LAPACK 0.54-0.72 ms, XLA's own
``cholesky`` expansion 7.1-7.2 ms, the loop here 0.90-1.08 ms; inside MJX it is lost in
the rest of the step (one vmapped ``mjx.step`` of 96 Allegro environments: 4.64 s with
LAPACK, 4.66 s with the loop).

The swap touches JAX's lowering table (a private structure) only while a program is
being lowered, under a lock, and undoes it afterwards; with a JAX that lacks that table
it does nothing (`available` says which).
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["plain_xla_linalg", "available", "lapack_calls"]

_LOCK = threading.RLock()


def _table():
    """(mlir module, CPU rule table, {name: primitive}) of this JAX, or None."""
    try:
        import jax.extend.core.primitives as P
        from jax._src.interpreters import mlir
    except ImportError:  # pragma: no cover - depends on the JAX version
        return None
    cpu = getattr(mlir, "_platform_specific_lowerings", {}).get("cpu")
    generic = getattr(mlir, "_lowerings", None)
    if not isinstance(cpu, dict) or not isinstance(generic, dict):  # pragma: no cover
        return None
    prims = {}
    for name in ("cholesky_p", "triangular_solve_p"):
        p = getattr(P, name, None)
        if p is not None and p in cpu and p in generic:
            prims[name] = p
    return mlir, cpu, prims


def available() -> bool:
    """Whether this JAX lets `plain_xla_linalg` swap the CPU lowering rules."""
    t = _table()
    return t is not None and len(t[2]) == 2


def _cholesky_loop(a):
    """Lower Cholesky factor of SPD ``a`` (..., n, n), reading its lower triangle.

    Column j: c = a[:, j] - L[:, :j] L[j, :j]; L[j, j] = sqrt(c_j) and
    L[i, j] = c_i / L[j, j] for i > j. A matrix that is not positive definite comes out all NaN, as JAX's
    LAPACK path returns it.
    """
    import jax
    import jax.numpy as jnp

    n = a.shape[-1]
    rows = jnp.arange(n)

    def column(j, L):
        c = a[..., :, j] - jnp.einsum(
            "...ik,...k->...i", L, L[..., j, :], precision=jax.lax.Precision.HIGHEST
        )
        d = jnp.sqrt(jax.lax.dynamic_index_in_dim(c, j, -1))
        col = jnp.where(rows >= j, c / d, jnp.zeros((), a.dtype))
        return jax.lax.dynamic_update_index_in_dim(L, col[..., None], j, -1)

    L = jax.lax.fori_loop(0, n, column, jnp.zeros_like(a))
    ok = jnp.all(jnp.isfinite(jnp.diagonal(L, axis1=-2, axis2=-1)), -1)
    return jnp.where(ok[..., None, None], L, jnp.full((), jnp.nan, a.dtype))


@contextlib.contextmanager
def plain_xla_linalg():
    """Within the block, programs *lowered* on the CPU make no LAPACK calls for
    ``cholesky`` and ``triangular_solve``.

    Lower and compile inside the block (``jax.jit(f).lower(*args).compile()``); the
    compiled program keeps the plain-XLA code after the block ends. JAX's cache of
    lowerings is cleared on entry and exit, so that a function lowered before is
    lowered anew, and one lowered inside is lowered with LAPACK again outside.
    """
    t = _table()
    if t is None or not t[2]:  # pragma: no cover - depends on the JAX version
        yield
        return
    mlir, cpu, prims = t
    import jax.numpy as jnp

    generic = mlir._lowerings
    loop_rule = mlir.lower_fun(_cholesky_loop, multiple_results=False)

    def cholesky_rule(ctx, x, **params):
        if jnp.issubdtype(ctx.avals_in[0].dtype, jnp.complexfloating):
            return generic[prims["cholesky_p"]].rule(ctx, x, **params)
        return loop_rule(ctx, x, **params)

    with _LOCK:
        saved = {p: cpu[p] for p in prims.values()}
        _clear_lowering_cache()  # a function lowered before must be lowered again
        try:
            if "triangular_solve_p" in prims:
                del cpu[prims["triangular_solve_p"]]  # falls back to the generic rule
            if "cholesky_p" in prims:
                mlir.register_lowering(
                    prims["cholesky_p"], cholesky_rule, platform="cpu"
                )
            yield
        finally:
            cpu.update(saved)
            _clear_lowering_cache()


def _clear_lowering_cache():
    """Forget JAX's cached jaxpr -> HLO lowerings (they do not key on the rules)."""
    try:
        from jax._src import pjit
        from jax._src.interpreters import pxla
    except ImportError:  # pragma: no cover - depends on the JAX version
        return
    for cache in (
        getattr(pjit, "_pjit_lower", None),
        getattr(pxla, "_cached_lowering_to_hlo", None),
    ):
        if hasattr(cache, "cache_clear"):
            cache.cache_clear()


def lapack_calls(hlo_text: str) -> list[str]:
    """The LAPACK custom-call targets named in a lowered/compiled program's text."""
    import re

    return sorted(set(re.findall(r"lapack_[a-z]+_ffi", hlo_text)))
