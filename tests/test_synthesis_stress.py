"""ncfsyn on degenerate and badly scaled plants: a certified design or a refusal naming the
cause, never a wrong number.

Independent witness: gamma_min from the stable invariant subspace of the two Hamiltonians
computed by mpmath at 60 digits (no Schur form, no Newton step), and the achieved margin
by SLICOT ab13dd (control.linfnorm) on python-control's own interconnection.
"""

import math

import control
import numpy as np
import pytest
from scipy.stats import special_ortho_group

import hinfopt
from plants import random_plant
from tolerances import TOL
from witnesses import four_block

mp = pytest.importorskip("mpmath")


def _mp_stabilizing(A, G, Q):
    """Stabilizing solution of A^T X + X A - X G X + Q = 0 from the 60-digit eigenvectors."""
    n = A.shape[0]
    H = mp.matrix(2 * n, 2 * n)
    for i in range(n):
        for j in range(n):
            H[i, j], H[i, n + j] = mp.mpf(A[i, j]), -mp.mpf(G[i, j])
            H[n + i, j], H[n + i, n + j] = -mp.mpf(Q[i, j]), -mp.mpf(A[j, i])
    E, V = mp.eig(H)
    idx = [i for i in range(2 * n) if mp.re(E[i]) < 0]
    assert len(idx) == n
    U = mp.matrix(2 * n, n)
    for c, i in enumerate(idx):
        for r in range(2 * n):
            U[r, c] = V[r, i]
    return U[n:, :] * mp.inverse(U[:n, :])


def mp_gamma_min(A, B, C):
    """gamma_min = sqrt(1 + lambda_max(XZ)) of (A, B, C, 0) at 60 digits."""
    with mp.workdps(60):
        Bm, Cm = mp.matrix(np.asarray(B, float).tolist()), mp.matrix(np.asarray(C, float).tolist())
        G, Q = Bm * Bm.T, Cm.T * Cm
        to = lambda M: np.array([[M[i, j] for j in range(M.cols)] for i in range(M.rows)], dtype=object)  # noqa: E731
        A = np.asarray(A, float)
        X = _mp_stabilizing(A, to(G), to(Q))
        Z = _mp_stabilizing(A.T, to(Q), to(G))
        ev = mp.eig(X * Z)[0]
        return float(mp.sqrt(1 + max(mp.re(e) for e in ev)))


def _assert_certified(d, io_spread=1.0):
    """The returned design is what it claims: the loop is stable and margin >= eps, with the
    norm of d.closed_loop by SLICOT ab13dd; d.closed_loop is python-control's own
    interconnection (frequency responses agree; its DC value is too ill-conditioned to
    take its norm directly when gamma_min is 1e5 and more). ``io_spread``: the ratio of the
    largest to the smallest input/output scale of the plant; evaluating a response whose
    entries span it loses about log10(io_spread) digits, so the responses are compared to
    ``1e3 u io_spread`` relative (at least 1e-6) of the largest entry."""
    assert d.margin >= d.eps
    cl = control.feedback(d.Gs, d.K_inf)
    ev = np.linalg.eigvals(cl.A)
    assert (np.abs(ev).max() < 1) if d.dt else (ev.real.max() < 0)
    assert 1 / control.linfnorm(d.closed_loop)[0] >= d.eps * (1 - TOL["hinf_vs_ab13dd_rel"])
    for w in (0.1, 1.0, 10.0) if d.gamma < 1e3 else ():   # [I; K](I + G K)^-1 [I, G] from G(s), K(s)
        # alone (at gamma 1e3 and above, 1 + G K cancels too many digits to serve as a witness)
        z = np.exp(1j * w * d.dt) if d.dt else 1j * w
        Gz, Kz = np.atleast_2d(d.Gs(z)), np.atleast_2d(d.K_inf(z))
        p = Gz.shape[0]
        S = np.linalg.inv(np.eye(p) + Gz @ Kz)
        ref = np.vstack([np.eye(p), Kz]) @ S @ np.hstack([np.eye(p), Gz])
        rt = max(1e-6, 1e3 * np.finfo(float).eps * io_spread)
        assert np.allclose(np.atleast_2d(d.closed_loop(z)), ref, rtol=rt,
                           atol=max(1e-9 * d.gamma, rt) * np.abs(ref).max())


@pytest.mark.parametrize("seed", range(200))
def test_hidden_integrator_is_refused(seed):
    """A = Q^T diag(0, 0, -1) Q, one integrator reached by B: the other one is an
    uncontrollable mode at s = 0 (it was accepted in 52 of 200 rotations with margin
    0.630 < eps 0.643 and a closed-loop pole at -4e-16)."""
    Q = special_ortho_group.rvs(3, random_state=seed)
    A = Q.T @ np.diag([0.0, 0.0, -1.0]) @ Q
    B = Q.T @ np.array([[1.0], [0.0], [1.0]])
    C = np.random.default_rng(seed).standard_normal((1, 3))
    with pytest.raises(ValueError, match="uncontrollable mode|no stabilizing solution|boundary"):
        hinfopt.ncfsyn(control.ss(A, B, C, 0), gamma_rel=1.1)


def test_hidden_integrator_discrete_is_refused():
    Q = special_ortho_group.rvs(3, random_state=13)
    A = Q.T @ np.diag([0.0, 0.0, -1.0]) @ Q
    G = control.c2d(control.ss(A, Q.T @ np.array([[1.0], [0.0], [1.0]]), [[1.0, 0.3, -0.5]], 0), 0.01, "zoh")
    with pytest.raises(ValueError, match="uncontrollable mode|no stabilizing solution|boundary"):
        hinfopt.ncfsyn(G, gamma_rel=1.1)


def test_barely_controllable_unstable_mode_gamma_min():
    """ss([[-1,0],[0,1]], [[1],[1e-8]], [[1,1]], 0): gamma_min 2.914e8 (60-digit witness;
    the Schur solution alone gave 2.568e8, with margin below eps)."""
    A, B, C = np.array([[-1.0, 0.0], [0.0, 1.0]]), np.array([[1.0], [1e-8]]), np.array([[1.0, 1.0]])
    d = hinfopt.ncfsyn(control.ss(A, B, C, 0), gamma_rel=1.1)
    assert d.gamma_min == pytest.approx(mp_gamma_min(A, B, C), rel=1e-9)
    assert d.gamma_min == pytest.approx(2.914213556e8, rel=1e-9)
    assert any("Newton" in n for n in d.notes)
    _assert_certified(d)


@pytest.mark.parametrize("scale_in,scale_out", [((1, 1e8), (1, 1e-8)), ((1, 1e8), (1, 1)), ((1, 1), (1, 1e-8))])
def test_mimo_io_scaling_certified_or_refused(scale_in, scale_out):
    """B diag(1, 1e8), diag(1, 1e-8) C: either gamma_min agrees with the 60-digit witness
    and the margin is certified, or a refusal names the conditioning."""
    P = random_plant(np.random.default_rng(1), 4, 2, 2, feedthrough=False)
    A, B, C = np.asarray(P.A), np.asarray(P.B) @ np.diag(scale_in), np.diag(scale_out) @ np.asarray(P.C)
    try:
        d = hinfopt.ncfsyn(control.ss(A, B, C, 0), gamma_rel=1.1)
    except ValueError as err:
        assert "ill-conditioned" in str(err) or "badly scaled" in str(err) or "rescale" in str(err)
        return
    assert d.gamma_min == pytest.approx(mp_gamma_min(A, B, C), rel=max(d.gamma_min_rtol, 1e-9))
    _assert_certified(d, io_spread=max(scale_in) / min(scale_in) * max(scale_out) / min(scale_out))


@pytest.mark.parametrize("seed", range(6))
def test_ill_conditioned_near_optimal_level(seed):
    """gamma_min 1e3..1e6 (a lightly coupled unstable mode) at gamma_rel = 1.001: the eps asked
    for is met (certified margin) or refused; gamma_min matches the 60-digit witness."""
    rng = np.random.default_rng(seed)
    b = 10.0 ** -rng.uniform(2.5, 5.5)
    A = np.array([[-1.0, 0.3], [0.0, rng.uniform(0.2, 2.0)]])
    B, C = np.array([[1.0], [b]]), np.array([[1.0, rng.uniform(0.5, 2.0)]])
    try:
        d = hinfopt.ncfsyn(control.ss(A, B, C, 0), gamma_rel=1.001)
    except ValueError as err:
        assert "eps" in str(err) or "ill-conditioned" in str(err)
        return
    assert d.gamma_min == pytest.approx(mp_gamma_min(A, B, C), rel=max(d.gamma_min_rtol, 1e-9))
    _assert_certified(d)


def test_lead_weight_zero_at_1e_minus_9():
    """G = 1.52/(s(0.009 s + 1)) as a state space, W1 = (s/1e-9 + 1): the shaped plant is
    1.52e9 (s + 1e-9)/(s (0.009 s + 1)); the truth (60-digit witness) is eps_max 0.7071 to 4
    digits; the earlier code gave 0.568. A certified answer or a refusal, never 0.568."""
    G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
    W1 = hinfopt.LeadWeight(kp=1.0, wz=1e-9).tf()
    try:
        d = hinfopt.ncfsyn(G, W1, gamma_rel=1.1)
    except ValueError as err:
        assert "scaled" in str(err) or "ill-conditioned" in str(err) or "rescale" in str(err)
        return
    Gs = d.Gs
    assert d.gamma_min == pytest.approx(mp_gamma_min(Gs.A, Gs.B, Gs.C), rel=max(d.gamma_min_rtol, 1e-9))
    _assert_certified(d)


@pytest.mark.parametrize("kwargs,match", [({"eps": 1e-160}, "eps=1e-160"), ({"gamma_rel": 1e300}, "gamma_rel"),
                                          ({"eps": float("nan")}, "eps"), ({"gamma_rel": 1.0}, "gamma_rel")])
def test_extreme_levels_are_refused_clearly(paper_plant, paper_W1, kwargs, match):
    with pytest.raises(ValueError, match=match):
        hinfopt.ncfsyn(paper_plant, paper_W1, **kwargs)


@pytest.mark.parametrize("form", ["ss", "tf"])
@pytest.mark.parametrize("gain", [1e300, 1e-300])
def test_extreme_plant_gains_diagnosed_as_scaling(paper_plant, paper_W1, gain, form):
    """Gain 1e300 / 1e-300, as a state space or a transfer function: the diagnosis is the
    scaling, not an uncontrollable mode at 0 nor "no states" (the realization of the
    transfer function used to drop its states)."""
    G = paper_plant * gain if form == "ss" else control.tf([1.52 * gain], [0.009, 1, 0])
    with pytest.raises(ValueError, match="badly scaled") as info:
        hinfopt.ncfsyn(G, paper_W1, gamma_rel=1.1)
    assert "uncontrollable" not in str(info.value) and "no states" not in str(info.value)


def test_tiny_kp_diagnosed_as_scaling(paper_plant):
    """kp = 1e-12: the loop crosses over near 1e-10 rad/s, twelve decades below the pole at
    -111 rad/s; the diagnosis is the scaling, not an uncontrollable mode at 0."""
    with pytest.raises(ValueError, match="badly scaled|rescale") as info:
        hinfopt.ncfsyn(paper_plant, hinfopt.LeadWeight(kp=1e-12, wz=105.0).tf(), gamma_rel=1.1)
    assert "uncontrollable" not in str(info.value)


def test_small_kp_is_solved_and_certified(paper_plant):
    """kp = 1e-6 is well posed: gamma_min -> sqrt(2) (an integrator far below the pole),
    checked against the 60-digit witness."""
    d = hinfopt.ncfsyn(paper_plant, hinfopt.LeadWeight(kp=1e-6, wz=105.0).tf(), gamma_rel=1.1)
    Gs = d.Gs
    assert d.gamma_min == pytest.approx(mp_gamma_min(Gs.A, Gs.B, Gs.C), rel=d.gamma_min_rtol)
    assert d.gamma_min_rtol <= 1e-7
    _assert_certified(d)


def _mp_four_block_gain(Gs, K, w):
    """σ̄ of ``[I; K](I + Gs K)⁻¹[I, Gs]`` at ω from the two transfer functions alone, at 40
    digits (no closed-loop realization, whose rounding in floating point is what is tested)."""
    with mp.workdps(40):
        z = mp.exp(1j * mp.mpf(w) * mp.mpf(Gs.dt)) if Gs.dt else 1j * mp.mpf(w)

        def value(sys):
            A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (sys.A, sys.B, sys.C, sys.D))
            return D + C * mp.inverse(z * mp.eye(A.rows) - A) * B

        Gz, Kz = value(Gs), value(K)
        p, m = Gz.rows, Gz.cols
        S = mp.inverse(mp.eye(p) + Gz * Kz)
        left, right = mp.matrix(p + m, p), mp.matrix(p, p + m)
        KS = Kz * S
        for i in range(p):
            right[i, i] = 1
            for j in range(p):
                left[i, j] = S[i, j]
            for j in range(m):
                right[i, p + j] = Gz[i, j]
        for i in range(m):
            for j in range(p):
                left[p + i, j] = KS[i, j]
        return float(max(mp.svd_c(left * right, compute_uv=False)))


@pytest.mark.parametrize("seed", range(40))
def test_fuzzed_margin_is_a_lower_bound(seed):
    """Random plants (continuous and discrete, D = 0 or not): the reported margin is never
    above the true b(Gs, K_inf) (it overstated it by up to 2e-4). b ≤ 1/σ̄(ω) at every ω:
    σ̄ at SLICOT ab13dd's peak frequency (control.linfnorm), from Gs(z) and K_inf(z) at 40
    digits (ab13dd's own value carries the rounding of python-control's interconnection:
    3e-9 above the 40-digit peak at Ts = 1e-4 for seed 20)."""
    rng = np.random.default_rng(1000 + seed)
    n, m, p = int(rng.integers(1, 8)), int(rng.integers(1, 3)), int(rng.integers(1, 3))
    dt = [0.0, 0.01, 1e-4][seed % 3]
    G = random_plant(rng, n, m, p, feedthrough=bool(seed % 2), dt=dt)
    d = hinfopt.ncfsyn(G, gamma_rel=float(rng.choice([1.01, 1.1, 2.0])))
    peak, w = control.linfnorm(four_block(d.Gs, d.K_inf))
    assert d.margin <= 1 / peak * (1 + 1e-6)                # the floating-point witness, loosely
    if math.isfinite(w):
        assert d.margin <= 1 / _mp_four_block_gain(d.Gs, d.K_inf, w) * (1 + 1e-13)
    _assert_certified(d)
