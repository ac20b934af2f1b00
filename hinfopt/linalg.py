"""Thin LAPACK calls for the small dense matrices of a loop.

``numpy.linalg`` spends 4–8 µs per call on a 2×2 matrix in dispatch and
checks, where the LAPACK routine itself takes 1–2 µs (measured here: ``solve``
5.8 vs ``dgesv`` 2.2 µs, ``eigvals`` 7.6 vs ``dgeev`` 1.6 µs); a synthesis makes
a few dozen such calls (``tests/benchmarks/bench_synthesis.py`` times it).
These wrappers call ``scipy.linalg.lapack`` directly, with the workspace LAPACK
reports as optimal (the minimal default is several times slower for large n),
and turn a nonzero ``info`` into an exception.

BLAS threads: :func:`single_blas_thread` runs the dense work of a synthesis or a
norm with one BLAS thread for problems of order 4 … 2000. On a shared machine the
default OpenBLAS threads spin against the other load: measured here, ``ncfsyn`` at
n = 300 took 12.4 s with the default threads under load and 0.42 s with one, and at
n = 10 38 ms against 6.9 ms (``tests/benchmarks/bench_synthesis.py --blas-threads
default`` and ``--blas-threads 1``). Below order 4 no limit is set (it costs ~8 µs).
"""

from __future__ import annotations

import contextlib

import numpy as np
from scipy.linalg import lapack

__all__ = ["solve", "eigvals", "eigvalsh", "singular_values", "balance_scaling", "optimal_lwork",
           "single_blas_thread", "lyapunov", "solve_c"]

SINGLE_THREAD_ORDERS = (4, 2000)   # problem orders run with one BLAS thread (see the module docstring)
_THREADPOOLS = []                    # the threadpoolctl controller, created on first use


def single_blas_thread(n: int):
    """Context manager: one BLAS thread while the dense work of an order-``n`` problem runs,
    for ``SINGLE_THREAD_ORDERS[0] <= n <= SINGLE_THREAD_ORDERS[1]``; otherwise nothing."""
    lo, hi = SINGLE_THREAD_ORDERS
    if not lo <= n <= hi:
        return contextlib.nullcontext()
    if not _THREADPOOLS:
        from threadpoolctl import ThreadpoolController
        _THREADPOOLS.append(ThreadpoolController())
    return _THREADPOOLS[0].limit(limits=1, user_api="blas")

_LWORK: dict[tuple[str, int], int] = {}


def optimal_lwork(name: str, n: int, query) -> int:
    """Workspace size LAPACK reports as optimal for routine ``name`` at order n (cached)."""
    key = (name, n)
    if key not in _LWORK:
        _LWORK[key] = max(int(query()), 1)
    return _LWORK[key]


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``A⁻¹ B`` by LU with partial pivoting (dgesv); LinAlgError if A is singular."""
    _, _, x, info = lapack.dgesv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (dgesv info={info})")
    return x


def solve_c(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Complex ``A⁻¹ B`` (zgesv); LinAlgError if A is singular."""
    _, _, x, info = lapack.zgesv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (zgesv info={info})")
    return x


def eigvals(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of a real square matrix (dgeev, no eigenvectors); a real array
    when all are real, as ``numpy.linalg.eigvals``."""
    n = A.shape[0]
    if n == 0:
        return np.zeros(0)
    lw = _LWORK.get(("dgeev", n)) or optimal_lwork(
        "dgeev", n, lambda: lapack.dgeev_lwork(n, compute_vl=0, compute_vr=0)[0])
    wr, wi, _, _, info = lapack.dgeev(A, compute_vl=0, compute_vr=0, lwork=lw)
    if info != 0:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dgeev info={info})")
    return wr + 1j * wi if wi.any() else wr


def eigvalsh(A: np.ndarray) -> np.ndarray:
    """Eigenvalues of a real symmetric matrix in ascending order (dsyevd, upper triangle)."""
    if A.shape[0] == 0:
        return np.zeros(0)
    w, _, info = lapack.dsyevd(A, compute_v=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"eigenvalues did not converge (dsyevd info={info})")
    return w


def singular_values(A: np.ndarray) -> np.ndarray:
    """Singular values in descending order (dgesdd / zgesdd, no vectors)."""
    if min(A.shape) == 0:
        return np.zeros(0)
    if np.iscomplexobj(A):
        _, s, _, info = lapack.zgesdd(A, compute_uv=0)
    else:
        _, s, _, info = lapack.dgesdd(A, compute_uv=0)
    if info != 0:
        raise np.linalg.LinAlgError(f"SVD did not converge (gesdd info={info})")
    return s


def balance_scaling(M: np.ndarray) -> np.ndarray:
    """Power-of-two diagonal scaling ``d`` that balances ``M`` (dgebal, no permutation):
    ``diag(d)⁻¹ M diag(d)`` has rows and columns of comparable norm."""
    _, _, _, d, info = lapack.dgebal(M, scale=1, permute=0)
    if info != 0:
        raise ValueError(f"dgebal failed (info={info})")
    return d


def _no_select(re, im):
    return False


def lyapunov(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Solution X of ``A X + X Aᵀ = Q`` (Bartels & Stewart 1972: real Schur form ``A = U T Uᵀ``
    by dgees, ``T Y + Y Tᵀ = Uᵀ Q U`` by dtrsyl, ``X = U Y Uᵀ``), as
    ``scipy.linalg.solve_continuous_lyapunov`` computes it without its per-call checks;
    LinAlgError if the Schur form fails."""
    n = A.shape[0]
    lw = _LWORK.get(("dgees-nosort", n)) or optimal_lwork(
        "dgees-nosort", n, lambda: lapack.dgees(_no_select, A, lwork=-1)[-2][0])
    T, _, _, _, U, _, info = lapack.dgees(_no_select, A, lwork=lw)
    if info != 0:
        raise np.linalg.LinAlgError(f"Schur form did not converge (dgees info={info})")
    Y, scale, info = lapack.dtrsyl(T, T, U.T @ Q @ U, tranb="T")
    if info < 0:
        raise np.linalg.LinAlgError(f"dtrsyl failed (info={info})")
    return U @ (Y * (1.0 / scale)) @ U.T
