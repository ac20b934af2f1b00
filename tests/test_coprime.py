"""Normalized coprime factors, eps_max routes, discrete vs bilinear."""

import control
import numpy as np
import pytest

import hinfopt
from plants import random_plant
from tolerances import TOL
from witnesses import discrete_ncf_eps_max


def _resp(sys, w):
    if sys.dt:
        return np.array([np.atleast_2d(sys(np.exp(1j * x * sys.dt))) for x in w])
    return np.array([np.atleast_2d(sys(1j * x)) for x in w])


@pytest.mark.parametrize("side", ["right", "left"])
@pytest.mark.parametrize("dt", [0.0, 0.01])
def test_factors_are_inner_and_reproduce_G(side, dt):
    rng = np.random.default_rng(3)
    G = random_plant(rng, 5, 2, 3, feedthrough=True, dt=dt)
    N, M = hinfopt.ncf(G, side=side)
    assert np.all(np.abs(np.linalg.eigvals(N.A)) < 1) if dt else np.all(np.linalg.eigvals(N.A).real < 0)
    w = np.logspace(-2, 2, 40) if not dt else np.linspace(0.01, np.pi / dt * 0.99, 40)
    Nr, Mr, Gr = _resp(N, w), _resp(M, w), _resp(G, w)
    for n_, m_, g_ in zip(Nr, Mr, Gr):
        if side == "right":
            inner = n_.conj().T @ n_ + m_.conj().T @ m_          # N*N + M*M = I
            assert np.allclose(g_, n_ @ np.linalg.inv(m_), atol=1e-8 * np.abs(g_).max())
        else:
            inner = n_ @ n_.conj().T + m_ @ m_.conj().T          # N N* + M M* = I
            assert np.allclose(g_, np.linalg.inv(m_) @ n_, atol=1e-8 * np.abs(g_).max())
        assert np.allclose(inner, np.eye(inner.shape[0]), atol=TOL["ncf_inner_abs"])


def test_paper_factors_on_grid(paper_design):
    N, M = hinfopt.ncf(paper_design.Gs)
    w = np.logspace(-3, 5, 200)
    mag = np.abs(_resp(N, w)).ravel() ** 2 + np.abs(_resp(M, w)).ravel() ** 2
    assert np.max(np.abs(mag - 1)) < TOL["ncf_inner_abs"]


@pytest.mark.parametrize("seed", range(6))
def test_eps_max_riccati_vs_hankel_random(seed):
    rng = np.random.default_rng(seed)
    n, m, p = rng.integers(1, 9), rng.integers(1, 4), rng.integers(1, 4)
    G = random_plant(rng, n, m, p, feedthrough=bool(seed % 2))
    a = hinfopt.eps_max(G, method="riccati")
    b = hinfopt.eps_max(G, method="hankel")
    assert a == pytest.approx(b, rel=1e-7)


def test_discrete_synthesis_equals_bilinear_and_discrete_riccati(paper_design):
    """Discrete plant: bilinear route (hinfopt) vs discrete Riccati/Hankel route (witness)."""
    Ts = 0.002
    Gd = control.c2d(control.ss(paper_design.Gs), Ts, "tustin")
    dd = hinfopt.ncfsyn(Gd, eps=0.53)
    # gamma_min is invariant under the bilinear map (docs/design.md, "Discrete time")
    assert dd.gamma_min == pytest.approx(paper_design.gamma_min, rel=TOL["discrete_vs_bilinear_rel"])
    eps_d, _ = discrete_ncf_eps_max(Gd)
    assert dd.eps_max == pytest.approx(eps_d, rel=TOL["discrete_vs_bilinear_rel"])
    # X of the design is the discrete-time Riccati solution of its own realization
    _, Xd = discrete_ncf_eps_max(dd.Gs)
    assert np.allclose(dd.X, Xd, rtol=1e-8, atol=1e-10 * np.abs(Xd).max())
    # the achieved discrete-loop margin, by an independent discrete frequency sweep
    from witnesses import four_block, sweep_norm
    T = four_block(dd.Gs, dd.K_inf)
    w = np.linspace(1e-3, np.pi / Ts, 4000)
    assert 1 / sweep_norm(T, w) >= dd.margin * (1 - 1e-6)
    assert dd.margin >= 0.53
    assert hinfopt.ncfmargin(dd.Gs, dd.K_inf) == pytest.approx(dd.margin, rel=1e-8)


def test_skogestad_postlethwaite_example_9_3():
    """S&P (2005) Example 9.3: G = 200/((10s+1)(0.05s+1)^2), W1 = (s+2)/s,
    gamma_min = 2.34 (printed). Discrete at Ts = 0.01 by Tustin: the same gamma_min."""
    G = control.tf([200], [10, 1]) * control.tf([1], [0.05, 1]) ** 2
    W1 = control.tf([1, 2], [1, 0])
    d = hinfopt.ncfsyn(G, W1)
    assert d.gamma_min == pytest.approx(2.34, abs=5e-3)
    Gsd = control.c2d(control.ss(G * W1), 0.01, "tustin")
    dd = hinfopt.ncfsyn(Gsd)
    assert dd.gamma_min == pytest.approx(d.gamma_min, rel=TOL["discrete_vs_bilinear_rel"])
    assert discrete_ncf_eps_max(Gsd)[0] == pytest.approx(dd.eps_max, rel=TOL["discrete_vs_bilinear_rel"])


@pytest.mark.parametrize("seed", range(4))
def test_ncf_balancing_equalizes_and_diagonalizes_X_Z(seed):
    """T from hinfopt.coprime.ncf_balancing: in (T⁻¹AT, T⁻¹B, CT) the certified Riccati
    solutions are equal and diagonal, Σ with Σ² = eig(XZ) of the given realization (the
    Hankel-type singular values of the NCF), and γ_min is unchanged."""
    from hinfopt.coprime import ncf_balancing, ncf_riccati
    G = random_plant(np.random.default_rng(40 + seed), 4, 1 + seed % 2, 1, feedthrough=bool(seed % 2))
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    ref = ncf_riccati(A, B, C, D)
    T, Ti = ncf_balancing(A, B, C, D)
    np.testing.assert_allclose(Ti @ T, np.eye(4), atol=1e-10)
    bal = ncf_riccati(Ti @ A @ T, Ti @ B, C @ T, D)
    sig = np.sqrt(np.sort(np.linalg.eigvals(ref.X @ ref.Z).real)[::-1])
    np.testing.assert_allclose(bal.X, np.diag(sig), atol=1e-9 * sig[0])
    np.testing.assert_allclose(bal.Z, np.diag(sig), atol=1e-9 * sig[0])
    assert bal.gamma_min == pytest.approx(ref.gamma_min, rel=1e-10)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("feedthrough", [False, True])
def test_lambda_max_xz_congruence_matches_scipy_riccati(seed, feedthrough):
    """λmax(XZ) from the Cholesky congruence R X Rᵀ (Z = RᵀR) used for γ_min equals the
    nonsymmetric eigenvalues of X Z, with X and Z from scipy's generalized-Schur CARE solver
    (an independent route, D = 0 and D ≠ 0)."""
    import scipy.linalg as sla

    from hinfopt.coprime import _lambda_max_xz

    rng = np.random.default_rng(100 + seed)
    G = random_plant(rng, 6, 2, 2, feedthrough=feedthrough)
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    S, R = np.eye(2) + D.T @ D, np.eye(2) + D @ D.T
    # the D ≠ 0 pair of hinfopt.coprime: Ā = A − B S⁻¹ Dᵀ C, then the D = 0 form in Ā
    Abar = A - B @ np.linalg.solve(S, D.T @ C)
    X = sla.solve_continuous_are(Abar, B, C.T @ np.linalg.solve(R, C), S)
    Z = sla.solve_continuous_are(Abar.T, C.T, B @ np.linalg.solve(S, B.T), R)
    ref = np.linalg.eigvals(X @ Z).real.max()
    assert _lambda_max_xz(X, Z) == pytest.approx(ref, rel=1e-9)
    sol = hinfopt.coprime.ncf_riccati(A, B, C, D)
    assert sol.gamma_min == pytest.approx(np.sqrt(1 + ref), rel=1e-8)
    # Z singular (Cholesky fails): the nonsymmetric fallback
    Zs = np.zeros_like(Z)
    Zs[0, 0] = 1.0
    assert _lambda_max_xz(X, Zs) == pytest.approx(X[0, 0], rel=1e-12)
