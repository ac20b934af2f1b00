"""Two-degree-of-freedom NCF synthesis (hinfopt.twodof, hinfopt.hinfsyn), witnessed twice:

* gamma_min against SLICOT's own γ-iteration (slycot.sb10ad) on the same generalized plant,
  and, discrete, inside SLICOT's discrete-time sb10dd admissibility bracket;
* gamma_min inside an LMI bracket (Gahinet & Apkarian 1994 output-feedback LMIs, cvxpy +
  Clarabel, solver status checked, the feasible point re-checked in numpy);
* the achieved closed-loop norm ≤ γ by a dense frequency sweep of python-control's own LFT;
* ρ → 0: the feedback part tends to the 1-DOF ncfsyn controller at the same γ;
* RobustAndOptimalControl.jl's published 2-DOF example (its test asserts dcgain = 1);
* discrete vs the continuous design mapped by Tustin; MIMO 2×2; bad inputs.
"""

import json
import math
import pickle
import warnings

import control
import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg as sla
import slycot

import hinfopt
from hinfopt.hinfsyn import hinf_gamma_bracket, hinfsyn
from hinfopt.systems import Mats, bilinear_to_continuous, to_mats
from hinfopt.twodof import TwoDofDesign, ncfsyn_2dof
from tolerances import TOL

# the paper's plant and lead weight (Choi & Kim (1996) eq. (19)-(20)), a 60 rad/s reference model
G_PAPER = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
W1_PAPER = hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()
W1_ROLL = hinfopt.LeadRollOffWeight(kp=70.0, wz=105.0, wp=2000.0).tf()
T_REF = control.tf([60.0 ** 2], [1.0, 120.0, 60.0 ** 2])
# RobustAndOptimalControl.jl, test/test_glover_mcfarlane.jl, "2 DOF GMcF"
G_ROC = control.tf([1, 5], [1, 2, 10])
W1_ROC = control.tf([1], [1, 0])
T_ROC = control.tf([1], [1, 1])


def mimo_case():
    """A 2x2 plant with coupled, lightly separated modes, PI-like diagonal W1, static W2."""
    A = np.array([[-1.0, 0.5, 0.0, 0.0], [0.0, -2.0, 0.0, 0.0], [0.0, 0.0, -0.5, 1.0], [0.0, 0.0, 0.0, -3.0]])
    B = np.array([[1.0, 0.2], [0.5, 1.0], [0.0, 1.0], [1.0, -0.3]])
    C = np.array([[1.0, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 1.0]])
    G = control.ss(A, B, C, np.zeros((2, 2)))
    W1 = control.tf([[[1, 2], [0]], [[0], [1, 2]]], [[[1, 1e-3], [1]], [[1], [1, 1e-3]]])
    T = control.tf([[[1], [0]], [[0], [2]]], [[[1, 1], [1]], [[1], [1, 2]]])
    return G, W1, np.diag([1.0, 2.0]), T


@pytest.fixture(scope="module")
def paper():
    return ncfsyn_2dof(G_PAPER, W1_PAPER, T_ref=T_REF, rho=1.0, gamma_rel=1.1)


@pytest.fixture(scope="module")
def roc():
    return ncfsyn_2dof(G_ROC, W1_ROC, T_ref=T_ROC, rho=1.1, gamma_rel=1.1)


@pytest.fixture(scope="module")
def mimo():
    G, W1, W2, T = mimo_case()
    return ncfsyn_2dof(G, W1, W2, T_ref=T, rho=1.5, gamma_rel=1.2)


def _sizes(d: TwoDofDesign):
    p = d.T_ref.noutputs
    return d.K_inf.noutputs, 2 * p          # nu = m, ny = 2p


def _sb10ad_gamma(P, nu, ny) -> float:
    """SLICOT SB10AD γ-iteration (bisection from γ = 1e6, above every case here) to gtol 1e-12."""
    A, B, C, D = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    out = slycot.sb10ad(A.shape[0], B.shape[1], C.shape[0], nu, ny, 1e6, A, B, C, D, job=1, gtol=1e-12)
    return float(out[0])


# ----------------------------------------------------------------------------------------
# gamma_min: slycot's γ-iteration on the same generalized plant
# ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("case", ["paper", "roc", "mimo"])
def test_gamma_min_matches_slycot_sb10ad(case, request):
    d = request.getfixturevalue(case)
    ref = _sb10ad_gamma(d.P, *_sizes(d))
    assert abs(d.gamma_min - ref) <= TOL["twodof_gamma_vs_sb10ad_rel"] * ref
    assert d.gamma_min_rtol <= 1e-8
    assert d.gamma_min < d.gamma and d.eps == pytest.approx(1 / d.gamma, rel=1e-15)


def test_general_hinfsyn_matches_slycot_on_random_plants():
    """The γ-iteration of hinfopt.hinfsyn on random plants with D11 != 0, D22 != 0
    (seeded): gamma_min vs sb10ad, and the central controller's achieved norm <= gamma
    by python-control's LFT and a frequency sweep."""
    rng = np.random.default_rng(20260101)
    done = 0
    for _ in range(8):
        n, nw, nu, nz, ny = 4, 3, 1, 3, 2
        A = rng.standard_normal((n, n))
        B = rng.standard_normal((n, nw + nu))
        C = rng.standard_normal((nz + ny, n))
        D = 0.5 * rng.standard_normal((nz + ny, nw + nu))
        P = Mats(A, B, C, D, 0.0)
        lo, hi = hinf_gamma_bracket(P, nu, ny)
        ref = _sb10ad_gamma(control.ss(A, B, C, D), nu, ny)
        assert lo < hi <= lo * (1 + 1e-9)
        assert abs(hi - ref) <= TOL["twodof_gamma_vs_sb10ad_rel"] * ref
        r = hinfsyn(P, nu, ny, gamma_rel=1.05)
        cl = control.ss(A, B, C, D).lft(control.ss(*r.K[:4]), ny=ny, nu=nu)
        assert np.linalg.eigvals(cl.A).real.max() < 0
        assert _sweep_peak(cl) <= r.achieved * (1 + TOL["norm_sweep_rel"]) and r.achieved <= r.gamma
        done += 1
    assert done == 8


# ----------------------------------------------------------------------------------------
# gamma_min inside the Gahinet-Apkarian LMI bracket
# ----------------------------------------------------------------------------------------

def _ga_lmis(P: Mats, nu: int, ny: int, gamma: float):
    """Gahinet & Apkarian (1994) Theorem 4.3 (continuous time): a γ-suboptimal controller
    exists iff there are R = Rᵀ, S = Sᵀ with
    N_Rᵀ-projected [[AR + RAᵀ, RC1ᵀ, B1], [C1R, −γI, D11], [B1ᵀ, D11ᵀ, −γI]] ≺ 0,
    N_Sᵀ-projected [[AᵀS + SA, SB1, C1ᵀ], [B1ᵀS, −γI, D11ᵀ], [C1, D11, −γI]] ≺ 0,
    [[R, I], [I, S]] ⪰ 0, N_R, N_S bases of ker [B2ᵀ, D12ᵀ] and ker [C2, D21].
    As an SDP: maximize the margin t (≤ 1) of the two strict LMIs, ``≼ −tI``; the level is
    feasible iff t* > 0. Returns (problem, R, S, t, numpy re-check of the three blocks)."""
    A, B, C, D = P[:4]
    n = A.shape[0]
    nw, nz = B.shape[1] - nu, C.shape[0] - ny
    B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
    D11, D12, D21 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw]
    TR = sla.block_diag(sla.null_space(np.hstack([B2.T, D12.T])), np.eye(nw))
    TS = sla.block_diag(sla.null_space(np.hstack([C2, D21])), np.eye(nz))
    R = cp.Variable((n, n), symmetric=True)
    S = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()

    def blocks(Rv, Sv, bm):
        M1 = bm([[A @ Rv + Rv @ A.T, Rv @ C1.T, B1],
                 [C1 @ Rv, -gamma * np.eye(nz), D11],
                 [B1.T, D11.T, -gamma * np.eye(nw)]])
        M2 = bm([[A.T @ Sv + Sv @ A, Sv @ B1, C1.T],
                 [B1.T @ Sv, -gamma * np.eye(nw), D11.T],
                 [C1, D11, -gamma * np.eye(nz)]])
        M3 = bm([[Rv, np.eye(n)], [np.eye(n), Sv]])
        return TR.T @ M1 @ TR, TS.T @ M2 @ TS, M3

    L1, L2, L3 = blocks(R, S, cp.bmat)
    cons = [0.5 * (L1 + L1.T) << -t * np.eye(L1.shape[0]), 0.5 * (L2 + L2.T) << -t * np.eye(L2.shape[0]),
            0.5 * (L3 + L3.T) >> 0, t <= 1]
    return cp.Problem(cp.Maximize(t), cons), R, S, t, lambda Rv, Sv: blocks(Rv, Sv, np.block)


def _solve_lmi(prob) -> str:
    """Clarabel; if it ends ``optimal_inaccurate``, once more without its equilibration (the
    scaling step that stalls on a few of the random plants). Returns the final status (cvxpy's
    "may be inaccurate" warning is replaced by this status check)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver="CLARABEL")
    if prob.status == cp.OPTIMAL_INACCURATE:
        prob.solve(solver="CLARABEL", equilibrate_enable=False)
    return prob.status


@pytest.mark.parametrize("case", ["paper", "roc"])
def test_gamma_min_inside_lmi_bracket(case, request):
    """Above gamma_min (by δ) the LMIs hold with a margin t* > 0 that the numpy re-check of the
    solver's R, S confirms; below (by δ) the largest margin is negative, far beyond Clarabel's
    1e-8 gap tolerance: no γ-suboptimal controller of any order exists there."""
    d = request.getfixturevalue(case)
    nu, ny = _sizes(d)
    P = to_mats(d.P, "P")
    delta = TOL["twodof_lmi_bracket_rel"]
    prob, R, S, t, check = _ga_lmis(P, nu, ny, d.gamma_min * (1 + delta))
    assert _solve_lmi(prob) == cp.OPTIMAL, prob.status
    assert t.value > 1e-5
    M1, M2, M3 = check(R.value, S.value)
    assert np.linalg.eigvalsh(0.5 * (M1 + M1.T)).max() < 0
    assert np.linalg.eigvalsh(0.5 * (M2 + M2.T)).max() < 0
    assert np.linalg.eigvalsh(0.5 * (M3 + M3.T)).min() > -1e-9 * np.abs(M3).max()
    prob, R, S, t, _ = _ga_lmis(P, nu, ny, d.gamma_min * (1 - delta))
    assert _solve_lmi(prob) == cp.OPTIMAL, prob.status
    assert prob.value < -1e-5


def test_slycot_underestimates_where_the_lmis_side_with_hinfopt():
    """A stable first-order plant with feedthrough (found by a seeded random search, rounded):
    SB10AD's γ-iteration stops at 2.89996, but its own controller achieves 2.93913 (so its
    estimate is not a level it attains; SB10AD decreases γ while its closed loop stays stable,
    which on a stable plant can go below the optimum). hinfopt's gamma_min 2.93899 lies in the
    LMI bracket, and SB10AD's controller achieves no less than it."""
    G = control.ss([[-0.7]], [[1.9]], [[-0.14]], [[-0.38]])
    d = ncfsyn_2dof(G, T_ref=control.tf([2], [1, 2]), rho=2.0, gamma_rel=1.05)
    nu, ny = _sizes(d)
    A, B, C, D = (np.asarray(M, float) for M in (d.P.A, d.P.B, d.P.C, d.P.D))
    est, Ak, Bk, Ck, Dk = slycot.sb10ad(A.shape[0], B.shape[1], C.shape[0], nu, ny, 1e6, A, B, C, D,
                                        job=1, gtol=1e-12)[:5]
    attained = hinfopt.hinf_norm(d.P.lft(control.ss(Ak, Bk, Ck, Dk), ny=ny, nu=nu))
    assert est < 0.99 * d.gamma_min and attained >= d.gamma_min
    P = to_mats(d.P, "P")
    delta = TOL["twodof_lmi_bracket_rel"]
    for factor, sign in ((1 + delta, 1), (1 - delta, -1)):
        prob, *_ = _ga_lmis(P, nu, ny, d.gamma_min * factor)
        assert _solve_lmi(prob) == cp.OPTIMAL, prob.status
        assert sign * prob.value > 1e-5


def test_random_plants_certified_or_refused():
    """Seeded random plants (SISO and 2x2, D = 0 and D != 0, continuous and discrete, some
    unstable): every design is either refused with a ValueError that says what to change, or
    certified (achieved <= gamma, margin >= eps, stable loop, DC matched) with gamma_min inside
    the LMI bracket (continuous ones)."""
    from plants import random_plant
    rng = np.random.default_rng(7)
    certified = 0
    for k in range(16):
        m = p = int(rng.integers(1, 3))
        n = int(rng.integers(1, 5))
        dt = 0.05 if k % 4 == 0 else 0.0
        G = random_plant(rng, n, m, p, feedthrough=k % 3 == 0, dt=dt)
        T = control.ss(-2 * np.eye(p), 2 * np.eye(p), np.eye(p), np.zeros((p, p)))
        T = control.c2d(T, dt, "tustin") if dt else T
        rho = float(rng.choice([0.5, 1.0, 2.0, 3.0]))
        try:
            d = ncfsyn_2dof(G, T_ref=T, rho=rho, gamma_rel=1.05)
        except ValueError as exc:
            assert "match_dc=False" in str(exc)        # rank-deficient at DC (n < p here)
            assert n < p
            continue
        cl = d.closed_loop()
        lam = np.linalg.eigvals(cl.A)
        assert (np.abs(lam).max() < 1) if dt else (lam.real.max() < 0)
        np.testing.assert_allclose(np.atleast_2d(cl.dcgain()), np.eye(p), atol=1e-8)
        assert d.achieved <= d.gamma and d.margin >= d.eps
        if not dt:
            P = to_mats(d.P, "P")
            for factor, sign in ((1 + TOL["twodof_lmi_bracket_rel"], 1), (1 - TOL["twodof_lmi_bracket_rel"], -1)):
                prob, *_ = _ga_lmis(P, *_sizes(d), d.gamma_min * factor)
                assert _solve_lmi(prob) == cp.OPTIMAL and sign * prob.value > 1e-5, (k, prob.status, prob.value)
        certified += 1
    assert certified >= 12


# ----------------------------------------------------------------------------------------
# achieved norm by an independent frequency sweep
# ----------------------------------------------------------------------------------------

def _sweep_peak(sys, n=4000) -> float:
    """max σ̄ over a dense log grid (continuous) or the unit circle (discrete), by python-control."""
    if sys.dt:
        w = np.linspace(0.0, math.pi / sys.dt, n)
    else:
        w = np.concatenate([[0.0], np.logspace(-4, 6, n)])
    resp = sys.frequency_response(w[1:] if not sys.dt else w[:-1] + 1e-9)
    mags = np.asarray(resp.frdata)
    return max(np.linalg.svd(mags[:, :, k], compute_uv=False)[0] for k in range(mags.shape[2]))


@pytest.mark.parametrize("case", ["paper", "roc", "mimo"])
def test_achieved_norm_below_gamma_by_sweep(case, request):
    d = request.getfixturevalue(case)
    nu, ny = _sizes(d)
    cl = d.P.lft(d.K_inf, ny=ny, nu=nu)           # python-control's own interconnection
    assert np.linalg.eigvals(cl.A).real.max() < 0
    peak = _sweep_peak(cl)
    assert peak <= d.achieved * (1 + TOL["norm_sweep_rel"])
    assert d.achieved <= d.gamma
    assert peak >= 0.98 * d.achieved              # the sweep does find (nearly) the peak
    # the φ -> [u_s; y_s] block is the 1-DOF NCF loop: margin >= 1/achieved >= eps
    assert d.margin == pytest.approx(hinfopt.ncfmargin(d.Gs, d.K_y_inf), rel=1e-12)
    assert d.margin >= 1 / d.achieved >= d.eps


def test_closed_loop_is_r_to_y_with_the_stated_signs(paper):
    """closed_loop() against python-control: y = (I + G K_y)^-1 G K_r r (negative feedback)."""
    ref = control.feedback(control.ss(G_PAPER), paper.K_y) * paper.K_r
    cl = paper.closed_loop()
    w = np.logspace(-1, 5, 200)
    a = np.squeeze(cl.frequency_response(w).frdata)
    b = np.squeeze(ref.frequency_response(w).frdata)
    assert np.max(np.abs(a - b) / np.abs(b)) < 1e-9
    assert np.linalg.eigvals(cl.A).real.max() < 0
    # K = [K_r, -K_y] with inputs [r; y]
    Kw = np.asarray(paper.K.frequency_response(w).frdata)
    assert np.allclose(Kw[0, 0], np.squeeze(paper.K_r.frequency_response(w).frdata), rtol=1e-9)
    assert np.allclose(Kw[0, 1], -np.squeeze(paper.K_y.frequency_response(w).frdata), rtol=1e-9)
    # the DC prefilter makes y track T_ref exactly at DC
    assert float(cl.dcgain()) == pytest.approx(1.0, rel=1e-9)


# ----------------------------------------------------------------------------------------
# rho -> 0: the 1-DOF design
# ----------------------------------------------------------------------------------------

def test_rho_to_zero_gives_the_one_dof_controller():
    """At a fixed γ (eps = 0.6 for the paper's shaped plant, eps_max = 0.7121), the 2-DOF
    feedback part K_y(ρ) tends to the 1-DOF central controller ncfsyn(...).K like ρ²:
    max over 400 frequencies of |K_y − K| / |K| shrinks by 100 per decade of ρ and is below
    1e-7 at ρ = 1e-4; gamma_min(ρ) tends to the 1-DOF gamma_min."""
    one = hinfopt.ncfsyn(G_PAPER, W1_PAPER, eps=0.6)
    w = np.logspace(-1, 5, 400)
    k1 = np.squeeze(one.K.frequency_response(w).frdata)
    errs = {}
    for rho in (1e-2, 1e-3, 1e-4):
        d = ncfsyn_2dof(G_PAPER, W1_PAPER, T_ref=T_REF, rho=rho, eps=0.6)
        k2 = np.squeeze(d.K_y.frequency_response(w).frdata)
        errs[rho] = np.max(np.abs(k2 - k1) / np.abs(k1))
        assert d.gamma_min >= one.gamma_min * (1 - 1e-9)
    assert errs[1e-3] < errs[1e-2] / 50 and errs[1e-4] < errs[1e-3] / 50
    assert errs[1e-4] < 1e-7
    assert d.gamma_min == pytest.approx(one.gamma_min, rel=1e-7)


# ----------------------------------------------------------------------------------------
# RobustAndOptimalControl.jl's published example
# ----------------------------------------------------------------------------------------

def test_roc_published_example(roc):
    """RobustAndOptimalControl.jl test/test_glover_mcfarlane.jl ("2 DOF GMcF"):
    P = (s+5)/(s²+2s+10), W1 = 1/s, Tref = 1/(s+1), γ_rel = 1.1, ρ = 1.1, match_dc:
    the published assertion is dcgain(Gcl) ≈ 1 (rtol 1e-4)."""
    cl = roc.closed_loop()
    assert float(cl.dcgain()) == pytest.approx(1.0, rel=1e-4)
    assert np.linalg.eigvals(cl.A).real.max() < 0
    assert roc.gamma == pytest.approx(1.1 * roc.gamma_min, rel=1e-14)
    one = hinfopt.ncfsyn(G_ROC, W1_ROC, gamma_rel=1.1)
    assert roc.gamma_min > one.gamma_min          # the 2-DOF problem contains the 1-DOF one
    off = ncfsyn_2dof(G_ROC, W1_ROC, T_ref=T_ROC, rho=1.1, gamma_rel=1.1, match_dc=False)
    np.testing.assert_array_equal(off.Wi, np.eye(1))
    assert float(off.closed_loop().dcgain()) == pytest.approx(1.0 / float(roc.Wi[0, 0]), rel=1e-9)


# ----------------------------------------------------------------------------------------
# discrete time
# ----------------------------------------------------------------------------------------

def test_discrete_equals_continuous_mapped():
    """The discrete design of the Tustin image of a plant equals the Tustin image of the
    continuous design: same gamma_min (the H∞ problem is invariant under the map), and the
    controllers agree on the unit circle (both computed at gamma_rel = 1.1)."""
    Ts = 0.002
    dc = ncfsyn_2dof(G_PAPER, W1_ROLL, T_ref=T_REF, rho=1.0, gamma_rel=1.1)
    tust = lambda s: control.c2d(control.ss(s), Ts, "tustin")    # noqa: E731
    dd = ncfsyn_2dof(tust(G_PAPER), tust(W1_ROLL), T_ref=tust(T_REF), rho=1.0, gamma_rel=1.1)
    assert dd.dt == Ts and dd.discrete_method == "bilinear"
    assert dd.gamma_min == pytest.approx(dc.gamma_min, rel=TOL["discrete_vs_bilinear_rel"])
    Kd = hinfopt.discretize(dc.K, Ts)
    w = np.linspace(1.0, 0.99 * math.pi / Ts, 300)
    a = np.asarray(Kd.frequency_response(w).frdata)
    b = np.asarray(dd.K.frequency_response(w).frdata)
    assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(a))
    # and in its own right: certified, stable, DC-matched, slycot's discrete H∞ agrees
    assert dd.achieved <= dd.gamma and dd.margin >= dd.eps
    cl = dd.closed_loop()
    assert np.abs(np.linalg.eigvals(cl.A)).max() < 1
    assert float(cl.dcgain()) == pytest.approx(1.0, rel=1e-9)
    nu, ny = _sizes(dd)
    assert _sweep_peak(dd.P.lft(dd.K_inf, ny=ny, nu=nu)) <= dd.achieved * (1 + TOL["norm_sweep_rel"])


def test_discrete_gamma_min_vs_slycot_on_bilinear_image():
    """Discrete gamma_min vs sb10ad on the continuous (inverse Tustin) image of the discrete
    generalized plant: the norm is invariant under the map."""
    Ts = 0.002
    dd = ncfsyn_2dof(control.c2d(G_PAPER, Ts), control.c2d(control.ss(W1_ROLL), Ts, "tustin"),
                     T_ref=control.c2d(control.ss(T_REF), Ts, "tustin"), rho=2.0, gamma_rel=1.2)
    Pc = bilinear_to_continuous(to_mats(dd.P, "P"))
    ref = _sb10ad_gamma(control.ss(*Pc[:4]), *_sizes(dd))
    assert dd.gamma_min == pytest.approx(ref, rel=TOL["twodof_gamma_vs_sb10ad_rel"])


def test_discrete_gamma_min_inside_slycot_sb10dd_bracket():
    """Discrete gamma_min against SLICOT SB10DD, the discrete-time H∞ formulas (discrete
    Riccati equations, no bilinear map): SB10DD finds an admissible controller 1 % above
    gamma_min, which attains its level, and refuses 1 % below (closer, its own admissibility
    test is decided by its condition estimates)."""
    Ts = 0.002
    tust = lambda s: control.c2d(control.ss(s), Ts, "tustin")    # noqa: E731
    dd = ncfsyn_2dof(control.c2d(G_PAPER, Ts), tust(W1_ROLL), T_ref=tust(T_REF), rho=2.0, gamma_rel=1.2)
    nu, ny = _sizes(dd)
    A, B, C, D = (np.asarray(M, float) for M in (dd.P.A, dd.P.B, dd.P.C, dd.P.D))
    delta = TOL["twodof_sb10dd_bracket_rel"]
    above = dd.gamma_min * (1 + delta)
    Ak, Bk, Ck, Dk = slycot.sb10dd(A.shape[0], B.shape[1], C.shape[0], nu, ny, above, A, B, C, D)[1:5]
    assert hinfopt.hinf_norm(dd.P.lft(control.ss(Ak, Bk, Ck, Dk, Ts), ny=ny, nu=nu)) <= above
    with pytest.raises(slycot.exceptions.SlycotArithmeticError, match="not admissible"):
        slycot.sb10dd(A.shape[0], B.shape[1], C.shape[0], nu, ny, dd.gamma_min * (1 - delta), A, B, C, D)


# ----------------------------------------------------------------------------------------
# MIMO, weights, results
# ----------------------------------------------------------------------------------------

def test_mimo_two_by_two(mimo):
    G, W1, W2, T = mimo_case()
    assert mimo.K.ninputs == 4 and mimo.K.noutputs == 2
    assert mimo.K_r.ninputs == 2 and mimo.K_y.ninputs == 2
    cl = mimo.closed_loop()
    assert np.linalg.eigvals(cl.A).real.max() < 0
    np.testing.assert_allclose(cl.dcgain(), np.asarray(T.dcgain()), atol=1e-9)
    # the feedback part stabilizes G in negative feedback; its margin on the shaped plant
    Gs = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), W2) * G * control.ss(W1)
    assert hinfopt.ncfmargin(Gs, mimo.K_y_inf) == pytest.approx(mimo.margin, rel=1e-6)
    loop = control.feedback(control.ss(G) * mimo.K_y, np.eye(2))
    assert np.linalg.eigvals(loop.A).real.max() < 0


def test_pickle_and_json(paper):
    back = pickle.loads(pickle.dumps(paper))
    assert isinstance(back, TwoDofDesign) and back.gamma == paper.gamma
    np.testing.assert_array_equal(np.asarray(back.K.A), np.asarray(paper.K.A))
    data = json.loads(json.dumps(paper.to_dict(), allow_nan=False))
    assert data["two_dof"] is True and data["gamma_min"] == paper.gamma_min
    assert paper.two_dof is True
    assert "TwoDofDesign(" in repr(paper) and "negative feedback" in paper.summary()
    assert any("W_i" in n for n in paper.notes)


def test_eps_gives_the_absolute_level():
    d = ncfsyn_2dof(G_PAPER, W1_PAPER, T_ref=T_REF, rho=1.0, eps=0.4)
    assert d.gamma == pytest.approx(2.5, rel=1e-15) and d.achieved <= 2.5 and d.margin >= 0.4


# ----------------------------------------------------------------------------------------
# bad inputs
# ----------------------------------------------------------------------------------------

GD = control.c2d(G_PAPER, 0.01)
BAD = [
    ("T_ref-none", (G_PAPER, W1_PAPER), {"T_ref": None, "rho": 1.0}, TypeError, "T_ref is required"),
    ("T_ref-type", (G_PAPER, W1_PAPER), {"T_ref": "fast", "rho": 1.0}, TypeError, "T_ref must be"),
    ("T_ref-shape", (G_PAPER, W1_PAPER), {"T_ref": np.eye(2), "rho": 1.0}, ValueError, "T_ref must be 1x1"),
    ("T_ref-unstable", (G_PAPER, W1_PAPER), {"T_ref": control.tf([1], [1, -1]), "rho": 1.0}, ValueError,
     r"T_ref is not stable \(pole at 1\)"),
    ("T_ref-dt", (GD,), {"T_ref": T_REF, "rho": 1.0}, ValueError, "sample time mismatch: T_ref"),
    ("T_ref-static", (G_PAPER, W1_PAPER), {"T_ref": 1.0, "rho": 1.0}, ValueError, "T_ref has no states"),
    ("T_ref-nan", (G_PAPER, W1_PAPER), {"T_ref": control.ss([[math.nan]], [[1]], [[1]], [[0]]), "rho": 1.0},
     ValueError, "T_ref: matrix A has NaN"),
    ("T_ref-dc-zero", (G_PAPER, W1_PAPER), {"T_ref": control.tf([1, 0], [1, 2, 1]), "rho": 1.0}, ValueError,
     "T_ref.0. = .* is singular"),
    ("rho-type", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": "1"}, TypeError, "rho must be a real number"),
    ("rho-zero", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 0.0}, ValueError, "rho=0.0 must be"),
    ("rho-nan", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": math.nan}, ValueError, "rho=nan must be"),
    ("rho-huge", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1e9}, ValueError, "rho=1000000000.0 must be"),
    ("eps-above", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1.0, "eps": 0.9}, ValueError,
     "eps=0.9 is not below eps_max"),
    ("eps-and-gamma", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1.0, "eps": 0.3, "gamma_rel": 1.1},
     ValueError, "eps.*gamma_rel"),
    ("gamma-rel-low", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1.0, "gamma_rel": 0.5}, ValueError,
     "gamma_rel=0.5"),
    ("eps-type", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1.0, "eps": "0.3"}, TypeError, "eps must be"),
    ("method", (GD,), {"T_ref": control.c2d(T_REF, 0.01), "rho": 1.0, "discrete_method": "dare"},
     ValueError, "discrete_method='dare'"),
    ("match-dc", (G_PAPER, W1_PAPER), {"T_ref": T_REF, "rho": 1.0, "match_dc": "yes"}, TypeError, "match_dc"),
    ("G-type", ("G",), {"T_ref": T_REF, "rho": 1.0}, TypeError, "G must be"),
    ("G-static", (2.0,), {"T_ref": T_REF, "rho": 1.0}, ValueError, "has no states"),
    ("W1-object", (G_PAPER, hinfopt.LeadWeight(kp=70.0, wz=105.0)), {"T_ref": T_REF, "rho": 1.0}, TypeError,
     r"W1 is a LeadWeight object; pass its transfer function, W1=W1.tf\(\)"),
    ("W1-shape", (G_PAPER, np.eye(2)), {"T_ref": T_REF, "rho": 1.0}, ValueError, "W1"),
]


@pytest.mark.parametrize("args,kwargs,exc,match", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_inputs(args, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        ncfsyn_2dof(*args, **kwargs)


def test_missing_keyword_arguments_are_named():
    with pytest.raises(TypeError, match="T_ref"):
        ncfsyn_2dof(G_PAPER, W1_PAPER, rho=1.0)
    with pytest.raises(TypeError, match="rho"):
        ncfsyn_2dof(G_PAPER, W1_PAPER, T_ref=T_REF)
