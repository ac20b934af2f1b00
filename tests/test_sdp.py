"""LMI certificates: bounded real lemma and NCF synthesis LMIs.

Reference values and second routes:
- H∞ norms: slycot ab13dd through ``control.linfnorm`` and hinfopt's own
  Hamiltonian bisection ``hinfopt.hinf_norm``;
- γ_min: the Riccati formula ``1/hinfopt.eps_max`` (docs/design.md, "The paper's example": 1.404320 for
  the paper's plant, computed independently by scipy Riccati and SLICOT's
  γ-iteration) and, for the paper's plant, slycot's γ-iteration on the
  four-block generalized plant (tests/witnesses.py); every certified bracket
  ``[lower, value]`` must contain it;
- the returned matrices are re-checked here with LMIs assembled independently
  of hinfopt.sdp.
"""

import math
import warnings

import control
import numpy as np
import scipy.linalg as sla
import pytest

import hinfopt
from hinfopt.sdp import LmiCertificate, gamma_min_lmi, hinf_norm_lmi, ncf_generalized_plant
from tolerances import TOL

from plants import random_plant

GAMMA_MIN_PAPER = 1.404320  # docs/design.md, "The paper's example" (scipy Riccati and SLICOT γ-iteration agree)

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


def _mats(sys):
    return [np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D)]


def _paper_Gs_tf():
    """Gs = 1.52·70 (s/105 + 1) / (s (0.009 s + 1)), Choi & Kim eq. (20)."""
    return control.tf([1.52 * 70 / 105, 1.52 * 70], [0.009, 1.0, 0.0])


def _stable_random(rng, n, m, p, *, dt=0.0, feedthrough=True):
    """Seeded random stable system: shifted Gaussian A (rightmost pole in [-1, -0.05])."""
    A = rng.standard_normal((n, n))
    A = A - (np.linalg.eigvals(A).real.max() + rng.uniform(0.05, 1.0)) * np.eye(n)
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    D = rng.standard_normal((p, m)) * (0.5 if feedthrough else 0.0)
    G = control.ss(A, B, C, D)
    return control.c2d(G, dt, "tustin") if dt else G


# ------------------------------------------------------------------ bounded real lemma


def test_hinf_norm_lmi_textbook_peak():
    # 1/(s² + 2ζ s + 1), ζ = 0.1: peak 1/(2ζ sqrt(1 − ζ²)) = 5.0251890762960... (closed form)
    ref = 1 / (2 * 0.1 * math.sqrt(1 - 0.01))
    c = hinf_norm_lmi(control.tf([1], [1, 0.2, 1]))
    assert c.verified and c.status == "optimal", c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_hinf_vs_ab13dd_rel"])
    assert c.lower <= ref * (1 + 1e-12) and c.lower <= c.value
    assert all(v > 0 for v in c.margins.values()) and set(c.margins) == {"P", "lyapunov", "brl"}


def _check_brl(sys, P, gamma):
    """Independent assembly of the BRL in the user's coordinates: max eigenvalue."""
    A, B, C, D = _mats(sys)
    m, p = B.shape[1], C.shape[0]
    if sys.dt:
        M = np.block([[A.T @ P @ A - P, A.T @ P @ B, C.T], [B.T @ P @ A, B.T @ P @ B - gamma * np.eye(m), D.T],
                      [C, D, -gamma * np.eye(p)]])
    else:
        M = np.block([[A.T @ P + P @ A, P @ B, C.T], [B.T @ P, -gamma * np.eye(m), D.T], [C, D, -gamma * np.eye(p)]])
    return np.linalg.eigvalsh((M + M.T) / 2).max(), np.linalg.eigvalsh((P + P.T) / 2).min()


@pytest.mark.parametrize("dt", [0.0, 0.05])
def test_returned_P_proves_the_bound_in_user_coordinates(paper_design, dt):
    Gs = paper_design.Gs
    K = paper_design.K_inf
    if dt:
        Gs, K = hinfopt.discretize(Gs, dt), hinfopt.discretize(K, dt)
    cl = control.feedback(Gs, K)   # (I + Gs K)^-1 Gs, a different closed loop than verify's
    c = hinf_norm_lmi(cl)
    assert c.verified, c
    lmax, pmin = _check_brl(cl, c.P, c.value * (1 + TOL["lmi_recheck_rel"]))
    assert lmax < 0 and pmin > 0
    ref = control.linfnorm(cl)[0]
    assert abs(c.value / ref - 1) <= TOL["lmi_hinf_vs_ab13dd_rel"]


def test_hinf_norm_lmi_random_vs_ab13dd_and_own_norm():
    """Seeded random systems, 1..20 states, MIMO, D != 0, continuous and discrete.
    Every verified certificate is within the bar of ab13dd and never below it;
    unverified ones say why (reported, counted)."""
    rng = np.random.default_rng(20261212)
    worst, refused = 0.0, []
    sizes = [1, 2, 3, 4, 6, 8, 10, 12, 16, 20]
    for k, n in enumerate(sizes):
        dt = 0.1 if k % 2 else 0.0
        G = _stable_random(rng, n, int(rng.integers(1, 4)), int(rng.integers(1, 4)), dt=dt)
        ref = control.linfnorm(G, tol=1e-12)[0]
        own = hinfopt.hinf_norm(G)
        assert abs(own / ref - 1) < 1e-8          # the two references agree with each other
        c = hinf_norm_lmi(G)
        assert c.lower <= ref * (1 + 1e-9)        # a grid gain is never above the norm
        if not c.verified:
            assert c.reason
            refused.append((n, dt, c.reason))
            continue
        assert c.value >= ref * (1 - TOL["lmi_upper_slack_rel"]), (n, dt, c.value, ref)
        worst = max(worst, c.value / ref - 1)
    assert worst <= TOL["lmi_hinf_vs_ab13dd_rel"], worst
    assert refused == [], refused                 # measured: none of these 10 is refused


def test_lightly_damped_and_near_unstable_never_wrong():
    # ζ = 1e-4: peak 1/(2ζ sqrt(1-ζ²)) ≈ 5000.000025 (textbook resonance peak).
    # Measured: verified, 5.8e-7 above the peak.
    zeta = 1e-4
    ref = 1 / (2 * zeta * math.sqrt(1 - zeta ** 2))
    c = hinf_norm_lmi(control.tf([1], [1, 2 * zeta, 1]))
    assert c.verified, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_hinf_vs_ab13dd_rel"])
    assert c.lower <= ref * (1 + 1e-9)


def test_hinf_norm_lmi_bad_input():
    with pytest.raises(ValueError, match="not stable"):
        hinf_norm_lmi(control.tf([1], [1, -1]))
    with pytest.raises(ValueError, match="not stable"):
        hinf_norm_lmi(control.tf([1], [1, 0]))             # integrator: norm infinite
    with pytest.raises(ValueError, match="no states"):
        hinf_norm_lmi(control.ss([], [], [], [[2.0]]))
    with pytest.raises(ValueError, match="delta"):
        hinf_norm_lmi(control.tf([1], [1, 1]), delta=-1.0)
    with pytest.raises(TypeError, match="delta"):
        hinf_norm_lmi(control.tf([1], [1, 1]), delta="small")
    with pytest.raises(ValueError, match="solver"):
        hinf_norm_lmi(control.tf([1], [1, 1]), solver="MOSEK")
    with pytest.raises(TypeError):
        hinf_norm_lmi("1/(s+1)")
    with pytest.raises(ValueError, match="improper"):
        hinf_norm_lmi(control.tf([1, 0, 0], [1, 1]))


def test_certificate_repr_and_frozen():
    c = hinf_norm_lmi(control.tf([2], [1, 1]))
    text = repr(c)
    assert "value=" in text and "verified=True" in text and "status='optimal'" in text
    with pytest.raises(AttributeError):
        c.value = 0.0
    assert isinstance(c, LmiCertificate)


# ------------------------------------------------------------------ NCF synthesis LMIs


def _assert_brackets(c, ref, width):
    """lower ≤ ref ≤ value (up to the Riccati reference's own rounding) and both ends within width."""
    slack = TOL["lmi_bracket_slack_rel"]
    assert c.lower <= ref * (1 + slack) and c.value >= ref * (1 - slack), (c, ref)
    assert c.value <= ref * (1 + width) and c.lower >= ref * (1 - width), (c, ref)


@pytest.mark.parametrize("realization", ["tf", "ss", "core"])
def test_gamma_min_lmi_paper_plant(realization, paper_design):
    """The bar: within 1e-5 of the Riccati γ_min with status optimal, now from both sides.
    Measured: brackets [−1.7e-11, +1.1e-10] (ss) to [−1.1e-11, +4.6e-10] (tf) around the
    Riccati value, one SDP."""
    Gs = {"tf": _paper_Gs_tf(), "ss": control.ss(_paper_Gs_tf()), "core": paper_design.Gs}[realization]
    ref = paper_design.gamma_min                           # Riccati (core)
    assert abs(ref - GAMMA_MIN_PAPER) < 1e-6               # docs/design.md, "The paper's example"
    c = gamma_min_lmi(Gs)
    assert c.verified and c.status == "optimal" and c.iterations == 1, c
    _assert_brackets(c, ref, TOL["lmi_gamma_min_paper_rel"])
    assert set(c.margins) == {"P", "Q", "control", "filter", "coupling", "X-LQ", "Z-LQ", "X+aI", "Z+bI"}
    assert min(c.margins.values()) > 0


def test_gamma_min_lmi_paper_vs_slycot_gamma_iteration():
    """Third route for the paper's plant: slycot's γ-iteration (hinfsyn) on the
    four-block generalized plant of tests/witnesses.py."""
    import witnesses

    Gs = control.ss(_paper_Gs_tf())
    P = witnesses.ncf_generalized_plant(Gs)
    _, _, gam, _ = control.hinfsyn(P, 1, 1)
    c = gamma_min_lmi(Gs)
    assert c.verified
    assert abs(c.value / gam - 1) <= TOL["gamma_vs_slycot_rel"]   # slycot's own tolerance dominates


def _fi_brl(A, B1, B2, C1, D11, D12, P, K, g, dt):
    """Full-information BRL of u = K [x; w]: its largest eigenvalue (must be < 0)."""
    n, nz, nw = A.shape[0], C1.shape[0], B1.shape[1]
    F, E = K[:, :n], K[:, n:]
    AF, BE, CF, DE = A + B2 @ F, B1 + B2 @ E, C1 + D12 @ F, D11 + D12 @ E
    if dt:   # Schur form of the 4x4 block: [AF BE; CF DE]' diag(P, I/g) [AF BE; CF DE] - diag(P, g I)
        T = np.block([[AF, BE], [CF, DE]])
        M = T.T @ np.block([[P, np.zeros((n, nz))], [np.zeros((nz, n)), np.eye(nz) / g]]) @ T \
            - np.block([[P, np.zeros((n, nw))], [np.zeros((nw, n)), g * np.eye(nw)]])
    else:
        M = np.block([[AF.T @ P + P @ AF, P @ BE, CF.T], [BE.T @ P, -g * np.eye(nw), DE.T],
                      [CF, DE, -g * np.eye(nz)]])
    return np.linalg.eigvalsh((M + M.T) / 2).max()


def _lq_lmi(A, B, C, D, X, dt):
    m = B.shape[1]
    if dt:
        M = np.block([[A.T @ X @ A - X + C.T @ C, A.T @ X @ B + C.T @ D],
                      [B.T @ X @ A + D.T @ C, np.eye(m) + D.T @ D + B.T @ X @ B]])
    else:
        M = np.block([[A.T @ X + X @ A + C.T @ C, X @ B + C.T @ D], [B.T @ X + D.T @ C, np.eye(m) + D.T @ D]])
    return (M + M.T) / 2


def _rounding_level(M):
    """Size of an eigenvalue error from forming M in floating point (a re-check can't resolve less)."""
    return M.shape[0] * np.finfo(float).eps * np.linalg.norm(M) * 10


@pytest.mark.parametrize("case", ["paper", "paper-discrete", "mimo-feedthrough", "mimo-discrete"])
def test_gamma_min_lmi_certificate_rechecked_independently(case):
    """Both bounds re-checked from the returned matrices in the user's coordinates:
    upper: full-information BRLs of the plant (P, F) and of its adjoint (Q, F_dual) at
    value·(1+1e-7), P, Q ≻ 0 and λmax(PQ) < 1 (Gahinet–Apkarian's coupling); lower: X, Z
    in the LQ dissipation LMIs (so X ⪯ X₊, Z ⪯ Z₊, Willems), Z ⪰ 0 and
    sqrt(1 + λmax(XZ)) ≥ lower."""
    Gs = {"paper": control.ss(_paper_Gs_tf()),
          "paper-discrete": control.c2d(control.ss(_paper_Gs_tf()), 0.002, "tustin"),
          "mimo-feedthrough": random_plant(np.random.default_rng(2), 4, 2, 2, feedthrough=True),
          "mimo-discrete": random_plant(np.random.default_rng(5), 4, 2, 2, feedthrough=True, dt=0.05)}[case]
    c = gamma_min_lmi(Gs)
    assert c.verified, c
    A, B, C, D = _mats(Gs)
    dt = Gs.dt
    gp = ncf_generalized_plant(A, B, C, D)
    g = c.value * (1 + TOL["lmi_recheck_rel"])
    assert _fi_brl(gp["A"], gp["B1"], gp["B2"], gp["C1"], gp["D11"], gp["D12"], c.P, c.F, g, dt) < 0
    assert _fi_brl(gp["A"].T, gp["C1"].T, gp["C2"].T, gp["B1"].T, gp["D11"].T, gp["D21"].T,
                   c.Q, c.F_dual, g, dt) < 0
    assert np.linalg.eigvalsh(c.P).min() > 0 and np.linalg.eigvalsh(c.Q).min() > 0
    L = np.linalg.cholesky(c.Q)
    assert np.linalg.eigvalsh(L.T @ c.P @ L).max() < 1
    MX, MZ = _lq_lmi(A, B, C, D, c.X, dt), _lq_lmi(A.T, C.T, B.T, D.T, c.Z, dt)
    assert np.linalg.eigvalsh(MX).min() > -_rounding_level(MX)
    assert np.linalg.eigvalsh(MZ).min() > -_rounding_level(MZ)
    assert np.linalg.eigvalsh(c.Z).min() > 0
    lam = np.linalg.eigvals(c.X @ c.Z).real.max()
    assert c.lower <= math.sqrt(1 + lam) <= c.lower * (1 + 1e-12)


def test_gamma_min_lmi_scs_fallback_solver():
    """SCS (the documented fallback, first order) alone: its matrices are certified the same
    way (measured: bracket [−4.5e-10, +2.5e-10] on the paper's plant)."""
    ref = 1 / hinfopt.eps_max(_paper_Gs_tf())
    c = gamma_min_lmi(_paper_Gs_tf(), solver="SCS", fallback=False)
    assert c.verified and c.solver == "SCS", c
    _assert_brackets(c, ref, TOL["lmi_gamma_min_paper_rel"])


def test_gamma_min_lmi_discrete_paper_plant():
    """Tustin at Ts = 2 ms: γ_min is invariant under the bilinear map (docs/design.md, "Discrete time"),
    so the discrete LQ/synthesis LMIs must bracket the continuous Riccati value.
    Measured: bracket [−7.0e-11, +2.1e-9]."""
    Gd = control.c2d(control.ss(_paper_Gs_tf()), 0.002, "tustin")
    ref = 1 / hinfopt.eps_max(Gd)
    c = gamma_min_lmi(Gd)
    assert c.verified and c.dt == 0.002, c
    _assert_brackets(c, ref, TOL["lmi_gamma_min_paper_rel"])
    assert abs(ref / GAMMA_MIN_PAPER - 1) < 1e-6


CASES = [
    # (seed, n, m, p, feedthrough, dt)
    (1, 3, 1, 1, False, 0.0),
    (2, 4, 2, 2, True, 0.0),     # MIMO, D != 0
    (3, 5, 1, 2, True, 0.0),
    (4, 6, 2, 1, False, 0.0),
    (5, 4, 2, 2, True, 0.05),    # discrete MIMO
    (6, 8, 2, 2, True, 0.0),
    (7, 3, 1, 1, True, 0.0),     # D != 0 with gamma_min < sigma(D11): needs the full-information E term
    (9, 12, 1, 1, False, 0.0),   # rightmost pole up to +0.5: the old projection-LMI route ended inaccurate
    (10, 6, 3, 2, True, 0.1),    # discrete, 3 inputs
    (12, 5, 1, 2, True, 0.0),    # gamma_min = 11.8, Z₊ ill-conditioned
]


@pytest.mark.parametrize("seed,n,m,p,ft,dt", CASES)
def test_gamma_min_lmi_random_plants(seed, n, m, p, ft, dt):
    """The bracket contains the Riccati γ_min and is within 1e-4 of it (measured: all
    verified; widest [−9.5e-8, +6.3e-6] for seed 12 (γ_min 11.8), then [−3.9e-10, +6.2e-8]
    for seed 9; all others within 7e-9)."""
    G = random_plant(np.random.default_rng(seed), n, m, p, feedthrough=ft, dt=dt)
    ref = 1 / hinfopt.eps_max(G)
    c = gamma_min_lmi(G)
    assert c.verified, c
    _assert_brackets(c, ref, TOL["lmi_gamma_min_general_rel"])


@pytest.mark.parametrize("num,den", [
    ([1.0, 0.5, 4.0], [1.0, 0.04, 4.0, 0.0, 0.0]),   # double integrator and a mode with ζ = 0.01
    ([1.0], [1.0, 2e-4, 1.0, 0.0]),                  # integrator and ζ = 1e-4
    ([1.0], [1.0, 0.0, 0.0, 0.0]),                   # triple integrator
])
def test_gamma_min_lmi_integrators_and_light_damping(num, den):
    """Measured: brackets within 2e-8 (ζ = 0.01 case: [−3.7e-9, +1.7e-8])."""
    G = control.ss(control.tf(num, den))
    ref = 1 / hinfopt.eps_max(G)
    c = gamma_min_lmi(G)
    assert c.verified, c
    _assert_brackets(c, ref, TOL["lmi_gamma_min_general_rel"])


def test_gamma_min_lmi_non_minimal_realization():
    """Near-singular case: the paper's plant plus a stable mode that is neither controllable nor
    observable and one that is not observable, so X₊ and Z₊ are singular. The certified X, Z
    then have negative eigenvalues at rounding level and the lower bound needs the shifted
    X + aI, Z + bI ⪰ 0 with certified bounds on ‖X₊‖, ‖Z₊‖ (measured bracket [−1.3e-11, +6.4e-11])."""
    A, B, C, D = _mats(control.ss(_paper_Gs_tf()))
    G = control.ss(np.block([[A, np.zeros((2, 2))], [np.zeros((2, 2)), np.diag([-3.0, -5.0])]]),
                   np.vstack([B, [[0.0], [1.0]]]), np.hstack([C, [[0.0, 0.0]]]), D)
    ref = 1 / hinfopt.eps_max(G)
    assert abs(ref / GAMMA_MIN_PAPER - 1) < 1e-6            # the extra modes do not change γ_min
    c = gamma_min_lmi(G)
    assert c.verified, c
    assert np.linalg.eigvalsh(c.X).min() < 0 and np.linalg.eigvalsh(c.Z).min() < 0   # the shifts were needed
    _assert_brackets(c, ref, TOL["lmi_gamma_min_paper_rel"])


@pytest.mark.parametrize("factor", [1.001, 1.1, 0.999])
def test_gamma_min_lmi_wrong_solver_output_never_a_wrong_bracket(factor, monkeypatch):
    """A solver that returns wrong LQ matrices (scaled by `factor`: 1.001, 1.1 are
    infeasible, too large; 0.999 feasible, too small) must never give a lower bound above
    γ_min nor an upper bound below it: the numpy re-check decides, not the solver."""
    from hinfopt import sdp

    real = sdp._sdp

    def lying(build, variables, cost, solver, tol=None):
        status, sol = real(build, variables, cost, solver, tol)
        return status, None if sol is None else [factor * M for M in sol]

    monkeypatch.setattr(sdp, "_sdp", lying)
    Gs = control.ss(_paper_Gs_tf())
    c = gamma_min_lmi(Gs, fallback=False)
    ref = hinfopt.ncfsyn(Gs, gamma_rel=1.1).gamma_min
    assert not c.lower > ref * (1 + TOL["lmi_bracket_slack_rel"]), c      # NaN (refused) or below
    assert not c.value < ref * (1 - TOL["lmi_bracket_slack_rel"]), c      # inf (refused) or above
    if factor == 1.1:                                                      # a 10 % error cannot be repaired
        assert not c.verified and math.isnan(c.lower) and "lower bound" in c.reason


def _lq_data(block, n, m):
    """``(A, B, Q, S, R)`` of a continuous LQ block ``M(X) = [[AᵀX + XA + Q, XB + S], [·, R]]``
    read back from the affine map itself (``M(e_i e_iᵀ) − M(0)`` holds row i of A)."""
    M0 = block(np.zeros((n, n)))
    A = np.zeros((n, n))
    for i in range(n):
        E = np.zeros((n, n))
        E[i, i] = 1.0
        dM = block(E) - M0
        A[i] = dM[i, :n]
        A[i, i] = dM[i, i] / 2
    B = (block(np.eye(n)) - M0)[:n, n:]
    return A, B, M0[:n, :n], M0[:n, n:], M0[n:, n:]


def test_gamma_min_lmi_exact_riccati_matrices_still_bracket(monkeypatch):
    """The hardest input for the lower bound: a solver returning the exact stabilizing
    X₊, Z₊ (scipy's CARE on the very data of the SDP), on the boundary of the LMIs. The
    move inside and the rounding charges must keep lower ≤ γ_min (measured ~1e-13 below)."""
    from hinfopt import sdp

    def exact(build, variables, cost, solver, tol=None):
        (nx, _), _ = variables[0]
        (nz, _), _ = variables[1]
        blocks = [lambda X: build(X, np.zeros((nz, nz)))[0], lambda Z: build(np.zeros((nx, nx)), Z)[1]]
        sol = []
        for blk, k in zip(blocks, (nx, nz)):
            m = blk(np.zeros((k, k))).shape[0] - k
            A, B, Q, S, R = _lq_data(blk, k, m)
            sol.append(sla.solve_continuous_are(A, B, Q, R, s=S))
        return "optimal", sol

    monkeypatch.setattr(sdp, "_sdp", exact)
    Gs = control.ss(_paper_Gs_tf())
    ref = hinfopt.ncfsyn(Gs, gamma_rel=1.1).gamma_min
    c = gamma_min_lmi(Gs, fallback=False)
    assert c.verified, c
    assert c.lower <= ref * (1 + 1e-13) and c.value >= ref * (1 - TOL["lmi_bracket_slack_rel"]), c
    assert c.value / c.lower - 1 < 1e-9


def test_gamma_min_lmi_matrices_of_another_plant_refused():
    """The LQ matrices of a neighbouring plant (lead zero at 110 instead of 105 rad/s, same
    realization structure, γ_min 1.4124 > 1.4043) offered as the paper's plant's: the lower
    bound must not exceed the paper's γ_min (measured: refused, NaN)."""
    from hinfopt import sdp

    def shaped(wz):      # 1.52·70 (s/wz + 1) / (s (0.009 s + 1)), states (θ, θ')
        k = 1.52 * 70 / 0.009
        return control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.0]], [[k, k / wz]], [[0.0]])

    assert abs(1 / hinfopt.eps_max(shaped(105.0)) / GAMMA_MIN_PAPER - 1) < 1e-6
    other = gamma_min_lmi(shaped(110.0))
    assert other.verified and other.lower > GAMMA_MIN_PAPER * 1.005
    A, B, C, D = _mats(shaped(105.0))
    exact = (0.0, 0.0, 0.0)          # the data are the plant's own: no rounding bounds
    dirs = (sdp._lq_direction(A, B, C, D, 0.0, other.X, exact),
            sdp._lq_direction(A.T, C.T, B.T, D.T, 0.0, other.Z, exact))
    lower = sdp._ncf_lower(A, B, C, D, 0.0, other.X, other.Z, dirs, exact)[0] if None not in dirs else math.nan
    assert not lower > GAMMA_MIN_PAPER * (1 + 1e-6)


def test_gamma_min_lmi_bad_input():
    with pytest.raises(ValueError, match="uncontrollable|not stabilizable"):
        # unstable mode at s = 1 that u cannot reach
        gamma_min_lmi(control.ss([[1.0, 0.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]]))
    with pytest.raises(ValueError, match="no states"):
        gamma_min_lmi(control.ss([], [], [], [[1.0]]))
    with pytest.raises(ValueError, match="solver"):
        gamma_min_lmi(_paper_Gs_tf(), solver="cvxopt")
    with pytest.raises(ValueError, match="rtol"):
        gamma_min_lmi(_paper_Gs_tf(), rtol=0.0)
    with pytest.raises(TypeError):
        gamma_min_lmi(None)


def test_certificate_to_dict_is_plain_json():
    import json
    c = hinf_norm_lmi(control.tf([1], [1, 0.2, 1]))
    out = json.loads(json.dumps(c.to_dict(), allow_nan=False))
    assert out["quantity"] == "hinf_norm" and out["verified"] is True and isinstance(out["iterations"], int)
    assert np.allclose(out["P"], c.P) and out["Q"] is None and out["gamma_solver"] is None   # NaN -> None
    g = gamma_min_lmi(_paper_Gs_tf())
    out = json.loads(json.dumps(g.to_dict(), allow_nan=False))
    assert abs(out["value"] - g.value) == 0 and set(out["margins"]) == set(g.margins)


# ------------------------------------------------------------------ reduced search


def _non_minimal(seed):
    """A seeded stable 2×2 system with 6 dominant states, 3 states that the input does not
    reach (they drive the dominant part and the output) and 3 that the output does not see
    (driven by the dominant part), mixed by a random similarity of condition 10: 12 states,
    the transfer function of the 6-state part."""
    rng = np.random.default_rng(seed)
    G = _stable_random(rng, 6, 2, 2)
    A0, B0, C0, D0 = _mats(G)
    A = np.block([[A0, np.zeros((6, 3)), rng.standard_normal((6, 3))],
                  [rng.standard_normal((3, 6)), -np.diag(rng.uniform(0.3, 2.0, 3)), rng.standard_normal((3, 3))],
                  [np.zeros((3, 9)), -np.diag(rng.uniform(0.3, 2.0, 3))]])
    B = np.vstack([B0, rng.standard_normal((3, 2)), np.zeros((3, 2))])
    C = np.hstack([C0, np.zeros((2, 3)), rng.standard_normal((2, 3))])
    Q, _ = np.linalg.qr(rng.standard_normal((12, 12)))
    S = Q @ np.diag(np.geomspace(1.0, 10.0, 12)) @ Q.T
    Si = np.linalg.inv(S)
    return G, control.ss(Si @ A @ S, Si @ B, C @ S, D0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_hinf_norm_lmi_reduced_search_non_minimal(seed):
    """Uncontrollable and unobservable states: the SDP on the dominant part alone, lifted to
    all states, certifies in one SDP (iterations == 1, measured); the value agrees with ab13dd
    on the 6-state minimal part (second route). (Its P is not re-checked here in the user's
    coordinates: the realization-independent coordinates of an exactly non-minimal system are
    ill-conditioned, cond(T) ~ 4e10, with the full SDP as well, so the double-precision P in
    the user's coordinates is no certificate by itself; the certificate is checked in the
    balanced coordinates with the bounds of the transform, hinfopt.sdp step 2. The test below
    re-checks the P of a closed loop whose coordinates are well conditioned.)"""
    G, Gn = _non_minimal(seed)
    ref = control.linfnorm(G, tol=1e-12)[0]
    assert abs(control.linfnorm(Gn, tol=1e-12)[0] / ref - 1) < 1e-9     # same transfer function
    c = hinf_norm_lmi(Gn)
    assert c.verified and c.iterations == 1, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_realization_norm_rel"])


def _bench_closed_loop(n):
    from plants import random_shaped_plant
    from hinfopt.verification import _closed_loop
    return _closed_loop(hinfopt.ncfsyn(random_shaped_plant(n, 100 + n), gamma_rel=1.1))


@pytest.mark.parametrize("n,dt", [(8, 0.0), (16, 0.0), (16, 0.05)])
def test_hinf_norm_lmi_benchmark_closed_loops(n, dt):
    """The four-block closed loops of the benchmark's random shaped plants (2n states,
    numerically non-minimal; dt > 0: their Tustin images): certified within 1e-6 of ab13dd and
    hinfopt.hinf_norm by the full SDP (n = 8: nothing to split off) and the reduced search
    (n = 16: measured 1 SDP, 1.2e-9 above, continuous and discrete), the returned P re-checked
    independently in the user's coordinates."""
    cl = _bench_closed_loop(n)
    if dt:
        cl = control.c2d(cl, dt, "tustin")
    ref = control.linfnorm(cl, tol=1e-12)[0]
    assert abs(hinfopt.hinf_norm(cl) / ref - 1) < 1e-8
    c = hinf_norm_lmi(cl)
    assert c.verified and c.iterations == 1, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_realization_norm_rel"])
    lmax, pmin = _check_brl(cl, c.P, c.value * (1 + TOL["lmi_recheck_rel"]))
    assert lmax < 0 and pmin > 0


def test_hinf_norm_lmi_failed_lift_falls_back_to_the_full_sdp(monkeypatch):
    """A lift that cannot pass (unobservable block weighted 1e30, uncontrollable 1e-30) is
    never a certificate: the full SDP certifies instead (more SDPs), with the same accuracy
    and a P that passes the independent re-check."""
    import hinfopt.sdp as sdp
    cl = _bench_closed_loop(16)        # n = 8: nothing is split off, the full SDP runs anyway
    monkeypatch.setattr(sdp, "_LIFT_NU", np.array([1e30]))
    monkeypatch.setattr(sdp, "_LIFT_MU", np.array([1e-30]))
    c = hinf_norm_lmi(cl)
    ref = control.linfnorm(cl, tol=1e-12)[0]
    assert c.verified and c.iterations >= 2, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_realization_norm_rel"])
    lmax, pmin = _check_brl(cl, c.P, c.value * (1 + TOL["lmi_recheck_rel"]))
    assert lmax < 0 and pmin > 0
