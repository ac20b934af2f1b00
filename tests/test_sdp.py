"""LMI certificates (issue 3): bounded real lemma and NCF synthesis LMIs.

Reference values and second routes:
- H∞ norms: slycot ab13dd through ``control.linfnorm`` and hinfopt's own
  Hamiltonian bisection ``hinfopt.hinf_norm``;
- γ_min: the Riccati formula ``1/hinfopt.eps_max`` (DESIGN.md: 1.404320 for
  the paper's plant, computed independently by scipy Riccati and SLICOT's
  γ-iteration) and, for the paper's plant, slycot's γ-iteration on the
  four-block generalized plant (tests/witnesses.py);
- the returned matrices are re-checked here with LMIs assembled independently
  of hinfopt.sdp.
"""

import math
import warnings

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.sdp import LmiCertificate, gamma_min_lmi, hinf_norm_lmi, ncf_generalized_plant
from tolerances import TOL

from plants import random_plant

GAMMA_MIN_PAPER = 1.404320  # DESIGN.md table (scipy Riccati and SLICOT γ-iteration agree)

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


@pytest.mark.parametrize("realization", ["tf", "ss", "core"])
def test_gamma_min_lmi_paper_plant(realization, paper_design):
    """The bar: within 1e-5 of the Riccati γ_min, status optimal, from above."""
    Gs = {"tf": _paper_Gs_tf(), "ss": control.ss(_paper_Gs_tf()), "core": paper_design.Gs}[realization]
    ref = paper_design.gamma_min                           # Riccati (core)
    assert abs(ref - GAMMA_MIN_PAPER) < 1e-6               # DESIGN.md
    c = gamma_min_lmi(Gs)
    assert c.verified and c.status == "optimal", c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_gamma_min_paper_rel"]), c
    assert set(c.margins) == {"P", "S-P", "control", "filter"} and min(c.margins.values()) > 0
    assert math.isnan(c.lower)                              # documented: no reliable dual bound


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


def test_gamma_min_lmi_certificate_rechecked_independently():
    """For the realization where R is unbounded (not the adjoint case), assemble the
    full-information BRL and the filter LMI here and check them at value·(1+1e-7)."""
    import scipy.linalg as sla

    Gs = control.ss(_paper_Gs_tf())
    c = gamma_min_lmi(Gs)
    assert c.verified and not c.transposed
    gp = ncf_generalized_plant(*_mats(Gs))
    A, B1, B2, C1, D11, D12, C2, D21 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12", "C2", "D21"))
    g = c.value * (1 + TOL["lmi_recheck_rel"])
    n = A.shape[0]
    P, S, F, E = c.P, c.S, c.F[:, :n], c.F[:, n:]
    AF, BE, CF, DE = A + B2 @ F, B1 + B2 @ E, C1 + D12 @ F, D11 + D12 @ E
    nz, nw = C1.shape[0], B1.shape[1]
    M1 = np.block([[AF.T @ P + P @ AF, P @ BE, CF.T], [BE.T @ P, -g * np.eye(nw), DE.T], [CF, DE, -g * np.eye(nz)]])
    NS = sla.null_space(np.hstack([C2, D21]))
    T = np.block([[A.T @ S + S @ A, S @ B1], [B1.T @ S, -g * np.eye(nw)]])
    E = np.vstack([C1.T, D11.T])
    M2 = np.block([[NS.T @ T @ NS, NS.T @ E], [E.T @ NS, -g * np.eye(nz)]])
    assert np.linalg.eigvalsh((M1 + M1.T) / 2).max() < 0
    assert np.linalg.eigvalsh((M2 + M2.T) / 2).max() < 0
    assert np.linalg.eigvalsh(P).min() > 0 and np.linalg.eigvalsh(S - P).min() > 0


def test_gamma_min_lmi_discrete_paper_plant():
    """Tustin at Ts = 2 ms: γ_min is invariant under the bilinear map (DESIGN.md),
    so the discrete LMIs must give the continuous Riccati value."""
    Gd = control.c2d(control.ss(_paper_Gs_tf()), 0.002, "tustin")
    ref = 1 / hinfopt.eps_max(Gd)
    c = gamma_min_lmi(Gd)
    assert c.verified and c.dt == 0.002, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_gamma_min_paper_rel"])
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
    (10, 6, 3, 2, True, 0.1),    # discrete, 3 inputs
]


@pytest.mark.parametrize("seed,n,m,p,ft,dt", CASES)
def test_gamma_min_lmi_random_plants(seed, n, m, p, ft, dt):
    """Within 1e-4 of Riccati and from above (measured: all these are verified, worst 2.6e-6)."""
    G = random_plant(np.random.default_rng(seed), n, m, p, feedthrough=ft, dt=dt)
    ref = 1 / hinfopt.eps_max(G)
    c = gamma_min_lmi(G)
    assert c.verified, c
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value, (c, ref)
    assert c.value <= ref * (1 + TOL["lmi_gamma_min_general_rel"]), (c, ref)


def test_gamma_min_lmi_hard_case_refused_or_right():
    """12 states, SISO, rightmost pole up to +0.5: Clarabel ends 'optimal_inaccurate'
    here (measured); the answer must be a refusal with the status, never a pass."""
    G = random_plant(np.random.default_rng(9), 12, 1, 1, feedthrough=False)
    ref = 1 / hinfopt.eps_max(G)
    c = gamma_min_lmi(G, fallback=False)
    assert not c.verified, c
    assert "optimal_inaccurate" in c.reason or "no certificate" in c.reason
    assert not c.value < ref * (1 - TOL["lmi_upper_slack_rel"])     # whatever it reports is no under-estimate


def test_gamma_min_lmi_integrators_and_light_damping():
    # double integrator and a lightly damped mode (ζ = 0.01) in one MIMO-free SISO plant
    G = control.ss(control.tf([1.0], [1, 0, 0]) * control.tf([1, 0.5, 4], [1, 0.04, 4]))
    ref = 1 / hinfopt.eps_max(G)
    c = gamma_min_lmi(G)
    assert c.verified, c                          # measured: verified at 6.7e-7
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_gamma_min_general_rel"])


def test_gamma_min_lmi_bad_input():
    with pytest.raises(ValueError, match="uncontrollable|not stabilizable"):
        # unstable mode at s = 1 that u cannot reach
        gamma_min_lmi(control.ss([[1.0, 0.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 1.0]], [[0.0]]))
    with pytest.raises(ValueError, match="no states"):
        gamma_min_lmi(control.ss([], [], [], [[1.0]]))
    with pytest.raises(ValueError, match="solver"):
        gamma_min_lmi(_paper_Gs_tf(), solver="cvxopt")
    with pytest.raises(TypeError):
        gamma_min_lmi(None)
