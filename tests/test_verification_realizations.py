"""Realization independence of the LMI certificates (gamma_min_lmi, hinf_norm_lmi, verify).

The same plant, passed in different state coordinates, must get the same verdict and
brackets of the same width (γ_min bracket ≤ 1e-6 relative, closed-loop norm bound ≤ 1e-6
above the Hamiltonian norm), and nothing false may be certified.

Exact changes of coordinates: the plant data are first rounded to a coarse dyadic grid
(:func:`_grid`; a plant of its own, whose references are recomputed), then transformed by
``T = D U`` with D a diagonal of powers of two and U a unimodular integer matrix (det 1,
integer inverse). The transformed matrices are then exactly representable; the tests
check that with rational arithmetic, so each realization is *the same plant* to the last
bit and the well-conditioned references hold for all of them. Condition numbers of T:
1e2 … 1e6. Inexact realizations (python-control's ``ss(tf)``, modal form, a random dense
T of condition 1e6) are a slightly different plant each (rounding of order ε·cond(T)²
in the data): for them the verdict and the bracket width are compared.

Cases and their sources:

- two-mass servo ``20/(s(0.05s+1)) · 300²/(s² + 30s + 300²)`` (ζ = 0.05) and the same with
  ζ = 1e-3, realized by ``control.ss(tf)``, lead weight ``LeadWeight(kp=1, wz=10)``
  (crossover ≈ 20 rad/s, below the 300 rad/s resonance) and a roll-off weight
  ``LeadRollOffWeight(kp=1, wz=10, wp=1000)``;
- Skogestad & Postlethwaite, *Multivariable Feedback Control* (2nd ed.), Example 9.3:
  ``G = 200/((10s+1)(0.05s+1)²)``, ``W1 = (s+2)/s`` — γ_min 2.34 in the book, 2.338767 by
  scipy Riccati (docs/design.md, "Discrete time") — and with ``W1 = (s+2)/(s+1e-6)`` (a
  near-integrator at −1e-6); its ZOH discretization at Ts = 0.01 (plant and weight both ZOH:
  γ_min 2.40858 by the DAREs and by the bilinear image, docs/design.md, "Discrete time");
- the MATLAB Robust Control Toolbox ``ncfsyn`` reference-page example,
  ``G = (s−1)/(s+1)²``, ``W1 = 0.5/s`` (γ_min is the same for ±G: the NCF of −G is −N, M);
- sample times 1e-5 s and 1 s (the two-mass servo ZOH-discretized), and a pole at
  ``z = 1 − 1e-6`` (S&P Ex. 9.3 with ``(s+2)/(s+1e-6)`` ZOH-discretized at Ts = 1 s).

Second routes: ``hinfopt.eps_max`` (Riccati, and the Hankel-norm route for the continuous
cases) on the well-conditioned given realization; ``hinfopt.ncfmargin`` (Hamiltonian
bisection) and slycot's ab13dd (``control.linfnorm``) for the closed-loop norm.
"""

import dataclasses
import math
import warnings
from fractions import Fraction

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

import hinfopt
from hinfopt.sdp import gamma_min_lmi, hinf_norm_lmi
from hinfopt.verification import _closed_loop, verify
from tolerances import TOL

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

s = control.tf("s")


# ------------------------------------------------------------------ exact realizations


def _grid(M, bits: int = 26):
    """Round to ``bits`` significant bits relative to the largest entry (fixed point):
    small integers times one power of two, so exact transforms stay representable."""
    M = np.asarray(M, float)
    top = np.abs(M).max()
    if top == 0:
        return M.copy()
    q = 2.0 ** (math.frexp(top)[1] - bits)
    return np.round(M / q) * q


def _gridded(sys):
    A, B, C, D = (_grid(np.asarray(M, float)) for M in (sys.A, sys.B, sys.C, sys.D))
    return control.ss(A, B, C, D, sys.dt)


def _unimodular(n: int, rng, shears: int):
    """U = product of integer shears (I + c e_i e_jᵀ), and its exact integer inverse."""
    U, Ui = np.eye(n), np.eye(n)
    for _ in range(shears):
        i, j = rng.choice(n, 2, replace=False)
        c = float(rng.integers(-3, 4)) or 1.0
        E = np.eye(n)
        E[i, j] = c
        Einv = np.eye(n)
        Einv[i, j] = -c
        U, Ui = U @ E, Einv @ Ui
    return U, Ui


def _exact(M):
    return [[Fraction(float(x)) for x in row] for row in np.atleast_2d(M)]


def _fmul(X, Y):
    return [[sum((X[i][k] * Y[k][j] for k in range(len(Y))), Fraction(0)) for j in range(len(Y[0]))]
            for i in range(len(X))]


def _transform_exact(sys, T, Ti):
    """``(Ti A T, Ti B, C T, D)`` computed in floating point, checked equal to the exact
    rational products (so the result is the same system, not a rounded neighbour)."""
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    out = (Ti @ A @ T, Ti @ B, C @ T)
    exact = (_fmul(_fmul(_exact(Ti), _exact(A)), _exact(T)), _fmul(_exact(Ti), _exact(B)),
             _fmul(_exact(C), _exact(T)))
    assert np.array_equal(Ti @ T, np.eye(T.shape[0]))
    for M, E in zip(out, exact):
        if not all(Fraction(float(M[i, j])) == E[i][j] for i in range(M.shape[0]) for j in range(M.shape[1])):
            return None                 # rounded: not the same system; the caller draws another U
    return control.ss(*out, D, sys.dt)


def _exact_realizations(sys, seed: int):
    """Exactly equal realizations: the given one, a diagonal power-of-two scaling, and
    two D·U transforms (condition numbers in [1e2, 1e4] and [1e4, 1e6])."""
    n = sys.nstates
    rng = np.random.default_rng(seed)
    out = {"given": sys}
    k = rng.integers(-6, 7, n).astype(float)
    Dg = np.diag(2.0 ** k)
    out["diag"] = _transform_exact(sys, Dg, np.diag(2.0 ** -k))
    for name, target in (("DU-1e4", 1e4), ("DU-1e6", 1e6)):
        for _ in range(2000):
            U, Ui = _unimodular(n, rng, int(rng.integers(n, 5 * n + 1)))
            T, Ti = Dg @ U, Ui @ np.diag(2.0 ** -k)
            if target / 100 <= np.linalg.cond(T) <= target:
                R = _transform_exact(sys, T, Ti)
                if R is not None:
                    out[name] = R
                    break
        assert name in out, f"no exact change of coordinates with condition ~{target:g} found"
    return out


def _inexact_realizations(sys, seed: int):
    """python-control's tf realization, modal form, and a random dense T with cond 1e6."""
    n = sys.nstates
    rng = np.random.default_rng(seed)
    out = {}
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = U @ np.diag(np.geomspace(1.0, 1e6, n)) @ V
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    Ti = np.linalg.inv(T)
    out["random-1e6"] = control.ss(Ti @ A @ T, Ti @ B, C @ T, D, sys.dt)
    if sys.ninputs == sys.noutputs == 1:
        out["tf"] = control.ss(control.tf(sys))
    try:
        out["modal"] = control.canonical_form(sys, "modal")[0]
    except (ValueError, np.linalg.LinAlgError):
        pass
    return out


# ------------------------------------------------------------------ the cases


def _two_mass(zeta=0.05):
    return control.ss(control.tf([20.0], [0.05, 1.0, 0.0]) * control.tf([300.0 ** 2], [1.0, 2 * zeta * 300.0, 300.0 ** 2]))


def _sp93(w1_pole=0.0):
    return control.ss(200 / ((10 * s + 1) * (0.05 * s + 1) ** 2)), (s + 2) / (s + w1_pole)


def _zoh(G, W1, Ts):
    return control.c2d(G, Ts, "zoh"), control.c2d(control.ss(W1), Ts, "zoh")


CASES = {
    "two-mass lead": lambda: (_two_mass(), hinfopt.LeadWeight(kp=1.0, wz=10.0).tf()),
    "two-mass zeta=1e-3": lambda: (_two_mass(1e-3), hinfopt.LeadWeight(kp=1.0, wz=10.0).tf()),
    "two-mass roll-off": lambda: (_two_mass(), hinfopt.LeadRollOffWeight(kp=1.0, wz=10.0, wp=1000.0).tf()),
    "S&P 9.3": lambda: _sp93(),
    "S&P 9.3 near-integrator": lambda: _sp93(1e-6),
    "MATLAB ncfsyn": lambda: (control.ss((s - 1) / (s + 1) ** 2), 0.5 / s),
    "S&P 9.3 ZOH 0.01": lambda: _zoh(*_sp93(1e-6), 0.01),
    "two-mass ZOH 1e-5": lambda: _zoh(_two_mass(), hinfopt.LeadRollOffWeight(kp=1.0, wz=10.0, wp=1000.0).tf(), 1e-5),
    "two-mass ZOH 1": lambda: _zoh(_two_mass(), hinfopt.LeadRollOffWeight(kp=0.05, wz=0.2, wp=2.0).tf(), 1.0),
    "z = 1 - 1e-6": lambda: _zoh(*_sp93(1e-6), 1.0),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    """``(name, d, ref)``: the design on the gridded shaped plant and controller, with the
    Riccati γ_min and Hamiltonian achieved norm of exactly that pair."""
    G, W1 = CASES[request.param]()
    d = hinfopt.ncfsyn(G, W1, gamma_rel=1.1)
    Gs, K = _gridded(d.Gs), _gridded(d.K_inf)
    gmin = 1 / hinfopt.eps_max(Gs)
    if not Gs.dt:
        assert abs(gmin * hinfopt.eps_max(Gs, method="hankel") - 1) < TOL["eps_max_routes_rel"]
    margin = hinfopt.ncfmargin(Gs, K)
    d = dataclasses.replace(d, Gs=Gs, K_inf=K, gamma_min=gmin, eps_max=1 / gmin, margin=margin)
    return request.param, d


def test_book_values(case):
    """The γ_min of the published cases, on the gridded plant (rounding 2^-26 ≈ 1.5e-8)."""
    name, d = case
    book = {"S&P 9.3": 2.338767, "S&P 9.3 ZOH 0.01": 2.40858}   # docs/design.md, "Discrete time"
    if name in book:
        assert abs(d.gamma_min / book[name] - 1) < 5e-6


def test_gamma_min_bracket_every_exact_realization(case):
    name, d = case
    widths = {}
    for rn, Gs in _exact_realizations(d.Gs, seed=len(name)).items():
        c = gamma_min_lmi(Gs)
        assert c.verified, (name, rn, c)
        assert c.lower <= d.gamma_min * (1 + TOL["lmi_bracket_slack_rel"]), (name, rn, c)
        assert c.value >= d.gamma_min * (1 - TOL["lmi_bracket_slack_rel"]), (name, rn, c)
        widths[rn] = c.value / c.lower - 1
    assert max(widths.values()) <= TOL["lmi_realization_bracket_rel"], (name, widths)


def test_gamma_min_same_verdict_inexact_realizations(case):
    """A slightly different plant each (rounding of the change of coordinates): same verdict,
    bracket no wider than the target."""
    name, d = case
    for rn, Gs in _inexact_realizations(d.Gs, seed=len(name) + 1).items():
        c = gamma_min_lmi(Gs)
        assert c.verified, (name, rn, c)
        assert c.value / c.lower - 1 <= TOL["lmi_realization_bracket_rel"], (name, rn, c)


def test_verify_every_exact_realization(case):
    """verify() on the design with Gs and K_inf each in exactly equal other coordinates."""
    name, d = case
    ref = 1 / d.margin                                  # Hamiltonian bisection (hinfopt.norms)
    ab13dd = control.linfnorm(_closed_loop(d), tol=1e-12)[0]
    assert abs(ab13dd / ref - 1) < 1e-8
    gs = _exact_realizations(d.Gs, seed=len(name) + 2)
    ks = _exact_realizations(d.K_inf, seed=len(name) + 3)
    for (rn, Gs), (kn, K) in zip(gs.items(), ks.items()):
        v = verify(dataclasses.replace(d, Gs=Gs, K_inf=K))
        assert v.verified and v.stable, (name, rn, kn, v)
        assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= v.closed_loop_norm, (name, rn, v)
        assert v.closed_loop_norm <= ref * (1 + TOL["lmi_realization_norm_rel"]), (name, rn, v.closed_loop_norm / ref - 1)
        assert v.gamma_lmi / v.gamma_lmi_lower - 1 <= TOL["lmi_realization_bracket_rel"], (name, rn, v)


def test_hinf_norm_lmi_closed_loop_inexact_realizations(case):
    """The closed loop in python-control's tf and modal realizations (well conditioned) and in a
    random dense T of condition 1e6: verified, within 1e-6 above the Hamiltonian norm of that
    realization (``hinf_norm``, which in badly conditioned coordinates re-evaluates in its own
    well-conditioned ones and charges the similarity's rounding; measured: the certificate
    7e-10 … 5.9e-7 above it in the random-1e6 realizations, where SLICOT ab13dd is off by up to
    4.3e-4 and is not a reference)."""
    name, d = case
    for rn, cl in _inexact_realizations(_closed_loop(d), seed=len(name) + 4).items():
        ref = hinfopt.hinf_norm(cl)
        c = hinf_norm_lmi(cl)
        assert c.verified, (name, rn, c)
        assert c.value <= c.lower * (1 + TOL["lmi_realization_norm_rel"]), (name, rn, c)
        assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= c.value <= ref * (1 + TOL["lmi_realization_norm_rel"]), \
            (name, rn, c.value / ref - 1)


@pytest.mark.parametrize("rel", [1e-3, -1e-3, 3e-2])
def test_verify_never_passes_a_wrong_bound_for_a_perturbed_controller(case, rel):
    """K_inf's gain perturbed: the achieved norm changes; a gamma just below the perturbed
    loop's true norm (Hamiltonian and ab13dd) is refused, just above it passes."""
    name, d = case
    K = d.K_inf
    Kp = control.ss(K.A, K.B, (1 + rel) * np.asarray(K.C), (1 + rel) * np.asarray(K.D), K.dt)
    dp = dataclasses.replace(d, K_inf=Kp)
    cl = _closed_loop(dp)
    if not hinfopt.systems.is_stable(np.asarray(cl.A), cl.dt):
        v = verify(dp)
        assert not v.verified and not v.stable
        return
    true = hinfopt.hinf_norm(cl)
    assert abs(control.linfnorm(cl, tol=1e-12)[0] / true - 1) < 1e-8
    low = verify(dp, gamma=true * (1 - 1e-6))
    assert not low.verified and "exceeds" in low.reason, (name, low)
    high = verify(dp, gamma=true * (1 + 1e-5))
    assert high.verified, (name, high)
    assert high.closed_loop_norm >= true * (1 - TOL["lmi_upper_slack_rel"])


# ------------------------------------------------------------------ property test


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), n=st.integers(2, 4), dt=st.sampled_from([0.0, 0.05]))
def test_random_plants_random_exact_transforms_same_verdict(seed, n, dt):
    """Random plants (some unstable poles) × exact D·U changes of coordinates: the same
    verdict everywhere, and every verified bracket contains the Riccati γ_min."""
    from plants import random_plant
    G = random_plant(np.random.default_rng(seed), n, 1, 1, feedthrough=bool(seed % 2), dt=dt)
    Gs = _gridded(G)
    try:
        gmin = 1 / hinfopt.eps_max(Gs)
    except ValueError:                 # a near-uncontrollable unstable mode: no reference
        assume(False)
    verdicts = set()
    for rn, R in _exact_realizations(Gs, seed=seed).items():
        c = gamma_min_lmi(R)
        verdicts.add(c.verified)
        if c.verified:
            assert c.lower <= gmin * (1 + TOL["lmi_bracket_slack_rel"]) and c.value >= gmin * (1 - TOL["lmi_bracket_slack_rel"])
        else:
            assert c.reason
    assert len(verdicts) == 1, (seed, n, dt)
