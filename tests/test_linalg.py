"""hinfopt.linalg: the thin LAPACK calls against numpy's own routines (the witnesses)."""

import numpy as np
import pytest

from hinfopt import linalg

SIZES = [1, 2, 5, 40]


@pytest.mark.parametrize("n", SIZES)
def test_eigvals_match_numpy(n):
    A = np.random.default_rng(n).standard_normal((n, n))
    ours, ref = np.sort_complex(linalg.eigvals(A)), np.sort_complex(np.linalg.eigvals(A))
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_eigvals_real_dtype_when_all_real_like_numpy():
    A = np.array([[1.0, 2.0], [0.0, -3.0]])
    assert linalg.eigvals(A).dtype == np.linalg.eigvals(A).dtype == np.float64
    R = np.array([[0.0, 1.0], [-1.0, 0.0]])
    assert np.iscomplexobj(linalg.eigvals(R))
    assert linalg.eigvals(np.zeros((0, 0))).shape == (0,)


@pytest.mark.parametrize("n", SIZES)
def test_eigvalsh_and_singular_values_match_numpy(n):
    rng = np.random.default_rng(10 + n)
    M = rng.standard_normal((n, n))
    S = M + M.T
    np.testing.assert_allclose(linalg.eigvalsh(S), np.linalg.eigvalsh(S), rtol=1e-12, atol=1e-12 * np.abs(S).max())
    W = rng.standard_normal((n, n + 2)) + 1j * rng.standard_normal((n, n + 2))
    for X in (M, W):
        np.testing.assert_allclose(linalg.singular_values(X), np.linalg.svd(X, compute_uv=False), rtol=1e-12)


@pytest.mark.parametrize("n", SIZES)
def test_solve_matches_numpy_and_refuses_singular(n):
    rng = np.random.default_rng(20 + n)
    A, B = rng.standard_normal((n, n)) + n * np.eye(n), rng.standard_normal((n, 3))
    np.testing.assert_allclose(linalg.solve(A, B), np.linalg.solve(A, B), rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        linalg.solve(np.zeros((n, n)), B)


def test_balance_scaling_is_powers_of_two_and_balances():
    A = np.array([[1.0, 1e6], [1e-6, 1.0]])
    d = linalg.balance_scaling(A)
    assert np.all(np.log2(d) == np.round(np.log2(d)))
    Ab = A / d[:, None] * d[None, :]
    assert np.abs(Ab).max() / np.abs(Ab[Ab != 0]).min() < 1e2 < np.abs(A).max() / np.abs(A[A != 0]).min()


def test_single_blas_thread_limits_only_in_its_range():
    """One BLAS thread inside the context for orders 32..2000 (threadpoolctl reports it),
    no change outside that range."""
    from threadpoolctl import threadpool_info
    from hinfopt.linalg import SINGLE_THREAD_ORDERS, single_blas_thread
    lo, hi = SINGLE_THREAD_ORDERS
    before = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    with single_blas_thread(lo):
        assert all(p["num_threads"] == 1 for p in threadpool_info() if p["user_api"] == "blas")
    assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == before
    for n in (lo - 1, hi + 1):
        with single_blas_thread(n):
            assert [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"] == before


@pytest.mark.parametrize("n", SIZES)
def test_lyapunov_matches_scipy(n):
    """linalg.lyapunov (dgees + dtrsyl) vs scipy.linalg.solve_continuous_lyapunov, and the
    residual of A X + X Aᵀ = Q."""
    import scipy.linalg as sla
    rng = np.random.default_rng(10 + n)
    A = rng.standard_normal((n, n)) - 3.0 * np.eye(n)
    Q = rng.standard_normal((n, n))
    Q = Q + Q.T
    X = linalg.lyapunov(A, Q)
    ref = sla.solve_continuous_lyapunov(A, Q)
    np.testing.assert_allclose(X, ref, rtol=1e-10, atol=1e-12 * np.abs(ref).max())
    assert np.abs(A @ X + X @ A.T - Q).max() <= 1e-12 * (np.abs(A).max() * np.abs(X).max() * n + np.abs(Q).max())


def test_solve_c_matches_numpy():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2)) + 0j
    np.testing.assert_allclose(linalg.solve_c(A, B), np.linalg.solve(A, B), rtol=1e-12)
    with pytest.raises(np.linalg.LinAlgError):
        linalg.solve_c(np.zeros((2, 2), complex), np.ones((2, 1), complex))
