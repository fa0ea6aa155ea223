"""Plain-XLA lowering of cholesky / triangular_solve (the MJX backend's deadlock fix).

Oracle: NumPy in float64, and JAX's own LAPACK path on the same inputs.
"""

import jax
import jax.numpy as jnp
import jax.scipy.linalg as sl
import numpy as np
import pytest

from jaxgrasp._xla_linalg import available, lapack_calls, plain_xla_linalg

pytestmark = pytest.mark.skipif(
    not available(), reason="this JAX has no swappable lowering rules"
)


def _spd(rng, batch, n, dtype):
    M = rng.normal(size=(*batch, n, n))
    A = M @ np.swapaxes(M, -1, -2) + n * np.eye(n)
    return A.astype(dtype)


def _solve(A, b):
    return sl.cho_solve(sl.cho_factor(A, lower=True), b)


def _compile(f, *args):
    return jax.jit(f).lower(*args).compile()


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("n", [1, 5, 22])
def test_factor_and_solve_match_numpy_and_lapack(dtype, n):
    if dtype == np.float64 and not jax.config.jax_enable_x64:
        pytest.skip("float64 needs jax_enable_x64")
    rng = np.random.default_rng(n)
    A, b = _spd(rng, (7,), n, dtype), rng.normal(size=(7, n)).astype(dtype)
    f = jax.vmap(lambda A, b: (jnp.linalg.cholesky(A), _solve(A, b)))
    lapack = _compile(f, A, b)
    with plain_xla_linalg():
        plain = _compile(f, A, b)
    L, x = (np.asarray(v) for v in plain(A, b))
    A64, b64 = A.astype(np.float64), b.astype(np.float64)
    L_ref = np.linalg.cholesky(A64)
    x_ref = np.linalg.solve(A64, b64[..., None])[..., 0]
    tol = 2e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(L, L_ref, atol=tol * np.abs(L_ref).max())
    np.testing.assert_allclose(x, x_ref, atol=tol * 10 * np.abs(x_ref).max())
    assert np.all(np.triu(L, 1) == 0)
    L2, x2 = (np.asarray(v) for v in lapack(A, b))
    np.testing.assert_allclose(L, L2, atol=tol * np.abs(L_ref).max())
    np.testing.assert_allclose(x, x2, atol=tol * 10 * np.abs(x_ref).max())


def test_programs_lowered_inside_make_no_lapack_calls_and_the_swap_is_undone():
    rng = np.random.default_rng(0)
    A, b = _spd(rng, (4,), 6, np.float32), rng.normal(size=(4, 6)).astype(np.float32)
    f = jax.vmap(_solve)
    before = lapack_calls(_compile(f, A, b).as_text())
    assert before, "the default CPU lowering was expected to call LAPACK"
    with plain_xla_linalg():
        assert lapack_calls(_compile(f, A, b).as_text()) == []
    assert lapack_calls(_compile(f, A, b).as_text()) == before


def test_batched_equals_a_loop_of_single_calls():
    rng = np.random.default_rng(1)
    A = _spd(rng, (3, 4), 9, np.float32)
    with plain_xla_linalg():
        batched = _compile(jnp.linalg.cholesky, A)
        single = _compile(jnp.linalg.cholesky, A[0, 0])
    L = np.asarray(batched(A))
    for i in range(3):
        for j in range(4):
            L1 = np.asarray(single(A[i, j]))
            np.testing.assert_allclose(L[i, j], L1, rtol=1e-6, atol=1e-6)


def test_a_matrix_that_is_not_positive_definite_comes_out_nan_like_lapack():
    A = np.stack([np.eye(3), np.diag([1.0, -1.0, 1.0])]).astype(np.float32)
    with plain_xla_linalg():
        L = np.asarray(_compile(jnp.linalg.cholesky, A)(A))
    L_lapack = np.asarray(_compile(jnp.linalg.cholesky, A)(A))
    np.testing.assert_array_equal(L[0], np.eye(3))
    assert np.isnan(L[1][np.tril_indices(3)]).all()  # the upper part is zeroed by tril
    np.testing.assert_array_equal(np.isnan(L), np.isnan(L_lapack))


def test_gradients_through_the_factorization_match_the_lapack_path():
    rng = np.random.default_rng(2)
    A, b = _spd(rng, (5,), 4, np.float32), rng.normal(size=(5, 4)).astype(np.float32)
    loss = jax.grad(lambda A, b: jnp.sum(jax.vmap(_solve)(A, b) ** 2), argnums=(0, 1))
    g_lapack = _compile(loss, A, b)(A, b)
    with plain_xla_linalg():
        g_plain = _compile(loss, A, b)(A, b)
    for u, v in zip(g_plain, g_lapack):
        np.testing.assert_allclose(np.asarray(u), np.asarray(v), rtol=1e-4, atol=1e-6)
