"""hinf_norm: an upper end of the bracket, never below the norm, accurate to 1e-10.

Witnesses: 40-digit mpmath evaluation of sigma_max at the peak (golden-section refined),
SLICOT ab13dd (through control.linfnorm), dense frequency grids, closed forms.
"""

import math

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hinfopt
from tolerances import TOL

mp = pytest.importorskip("mpmath")
mp.mp.dps = 40


def _exact_sigma(sys, w):
    A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (sys.A, sys.B, sys.C, sys.D))
    s = mp.exp(1j * mp.mpf(w) * mp.mpf(sys.dt)) if sys.dt else 1j * mp.mpf(w)
    G = C * mp.lu_solve(s * mp.eye(A.rows) - A, B) + D
    return abs(G[0]) if G.rows == G.cols == 1 else max(mp.svd_c(G, compute_uv=False))


def _exact_peak(sys, w0, h=1e-3):
    """Golden-section maximum of the 40-digit sigma_max near w0 (a lower bound of the norm
    to 40 digits; equal to it when w0 is near the global peak)."""
    xs = np.linspace(w0 * (1 - h), w0 * (1 + h), 41)
    i = int(np.argmax([_exact_sigma(sys, x) for x in xs]))
    lo, hi = mp.mpf(xs[max(i - 1, 0)]), mp.mpf(xs[min(i + 1, 40)])
    for _ in range(70):
        m1, m2 = lo + (hi - lo) * mp.mpf("0.381966"), lo + (hi - lo) * mp.mpf("0.618034")
        if _exact_sigma(sys, m1) > _exact_sigma(sys, m2):
            hi = m2
        else:
            lo = m1
    return float(_exact_sigma(sys, (lo + hi) / 2))


def _resonance(Ts, wn=6.09, zeta=0.0056):
    G = control.ss(control.tf([wn ** 2], [1, 2 * zeta * wn, wn ** 2]))
    return control.c2d(G, Ts, "zoh") if Ts else G


@pytest.mark.parametrize("Ts", [1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0])
def test_lightly_damped_zoh_resonance_upper_and_accurate(Ts):
    """omega_n = 6.09 rad/s, zeta = 0.0056, ZOH at Ts: the returned value is at most 1e-10 above
    the 40-digit peak and never below it (the previous bilinear/bisection code stopped early)."""
    Gd = _resonance(Ts)
    value, w = hinfopt.hinf_norm(Gd, return_peak=True)
    true = _exact_peak(Gd, w)
    assert true <= value <= true * (1 + TOL["hinf_norm_rel"])
    assert value >= control.linfnorm(Gd)[0] * (1 - TOL["hinf_vs_ab13dd_rel"])


@pytest.mark.parametrize("Ts", [1e-6, 1e-5, 1e-4])
def test_companion_form_small_ts_is_never_low(Ts):
    """The transfer-function (companion) realization at small Ts is ill-conditioned; the
    result must still not come out below the 40-digit peak (it was 1.6e-5 low)."""
    Gd = control.ss(control.c2d(control.tf([6.09 ** 2], [1, 2 * 0.0056 * 6.09, 6.09 ** 2]), Ts, "zoh"))
    value, w = hinfopt.hinf_norm(Gd, return_peak=True)
    assert value >= _exact_peak(Gd, w)


def test_peak_frequency_and_closed_form():
    zeta = 0.1
    G = control.tf([1], [1, 2 * zeta, 1])
    value, w = hinfopt.hinf_norm(G, return_peak=True)
    assert value == pytest.approx(1 / (2 * zeta * math.sqrt(1 - zeta ** 2)), rel=2e-10)   # textbook peak
    assert w == pytest.approx(math.sqrt(1 - 2 * zeta ** 2), rel=1e-6)                     # textbook frequency
    assert value >= 1 / (2 * zeta * math.sqrt(1 - zeta ** 2))


@pytest.mark.parametrize("gain", [1e-6, 1.0, 1e6])
def test_gain_range_is_scale_equivariant(gain):
    G = _resonance(0.0)
    assert hinfopt.hinf_norm(G * gain) == pytest.approx(gain * hinfopt.hinf_norm(G), rel=2e-10)


def test_unstable_static_and_bad_input():
    assert hinfopt.hinf_norm(control.tf([1], [1, -1])) == math.inf
    v, w = hinfopt.hinf_norm(control.tf([1], [1, -1]), return_peak=True)
    assert v == math.inf and math.isnan(w)
    assert hinfopt.hinf_norm(np.array([[3.0, 4.0]])) == pytest.approx(5.0, rel=2e-10)
    with pytest.raises(ValueError, match="rtol"):
        hinfopt.hinf_norm(control.tf([1], [1, 1]), rtol=0.5)
    with pytest.raises(TypeError, match="return_peak"):
        hinfopt.hinf_norm(control.tf([1], [1, 1]), return_peak=1)


discrete_cases = st.tuples(st.integers(0, 2 ** 31 - 1), st.integers(1, 6), st.integers(1, 3), st.integers(1, 3),
                           st.floats(-6, 1), st.floats(-6, 6))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(discrete_cases)
def test_random_discrete_systems_vs_grid_and_ab13dd(case):
    """Random stable continuous systems, ZOH at Ts = 10^u (1e-6 ... 10 s), gain 10^g (1e-6 ... 1e6):
    hinf_norm >= a dense-grid lower bound, and agrees with SLICOT ab13dd."""
    seed, n, m, p, logts, logg = case
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.linalg.eigvals(A).real.max() + rng.uniform(0.05, 1.0)) * np.eye(n)
    sysc = control.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)) * 10 ** logg,
                      rng.standard_normal((p, m)) * 10 ** logg * rng.integers(0, 2))
    Ts = 10.0 ** logts
    sysd = control.c2d(sysc, Ts, "zoh")
    value = hinfopt.hinf_norm(sysd)
    w = np.logspace(-3, math.log10(math.pi / Ts), 400) * (1 - 1e-9)
    resp = control.frequency_response(sysd, w).frdata           # (p, m, len(w))
    grid = max(np.linalg.norm(resp[:, :, k], 2) for k in range(len(w)))
    assert value >= grid * (1 - 1e-12)
    assert value == pytest.approx(control.linfnorm(sysd)[0], rel=TOL["hinf_vs_ab13dd_rel"])


def test_gain_extended_recovers_digits_of_a_badly_conditioned_resolvent():
    """D + C (sI − A)⁻¹ B of a 6-state system in coordinates of condition 1e4, where sI − A has
    condition ~1e10: the extended-precision refinement agrees with a 40-digit
    evaluation of the same float matrices within its own error bound, and closer than the plain
    double solve."""
    from hinfopt.norms import _gain_extended
    rng = np.random.default_rng(5)
    n = 6
    A0 = np.diag(-np.geomspace(1e-1, 1e1, n))
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = U @ np.diag(np.geomspace(1.0, 1e4, n)) @ V
    b0, c0 = rng.standard_normal((n, 1)), rng.standard_normal((1, n))
    A, B, C = np.linalg.solve(T, A0 @ T), np.linalg.solve(T, b0), c0 @ T
    D = np.zeros((1, 1))
    s = 1j * 1e-2
    G, err = _gain_extended(A, B, C, D, s)
    with mp.workdps(40):
        Am, Bm, Cm = (mp.matrix(M.tolist()) for M in (A, B, C))
        ref = complex((Cm * mp.inverse(mp.mpc(s) * mp.eye(n) - Am) * Bm)[0, 0])
    plain = (C @ np.linalg.solve(s * np.eye(n) - A, B))[0, 0]
    assert abs(G[0, 0] - ref) <= err * abs(ref)
    assert err < 1e-6 and abs(G[0, 0] - ref) <= max(abs(plain - ref), 1e-15 * abs(ref))
    # twice as ill-conditioned (coordinates of condition 1e8): refused (inf) or still honest
    T2 = U @ np.diag(np.geomspace(1.0, 1e8, n)) @ V
    A2, B2, C2 = np.linalg.solve(T2, A0 @ T2), np.linalg.solve(T2, b0), c0 @ T2
    G2, err2 = _gain_extended(A2, B2, C2, D, s)
    with mp.workdps(60):
        Am, Bm, Cm = (mp.matrix(M.tolist()) for M in (A2, B2, C2))
        ref2 = complex((Cm * mp.inverse(mp.mpc(s) * mp.eye(n) - Am) * Bm)[0, 0])
    assert err2 == math.inf or abs(G2[0, 0] - ref2) <= err2 * abs(ref2)


def _mp_sigma_of(A, B, C, D, dt, w):
    """40-digit σ̄ of the float matrices at ω (any number of inputs and outputs)."""
    A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (A, B, C, D))
    s = mp.exp(1j * mp.mpf(w) * mp.mpf(dt)) if dt else 1j * mp.mpf(w)
    G = C * (mp.inverse(s * mp.eye(A.rows) - A) * B) + D
    return float(max(mp.svd_c(G, compute_uv=False)))


@pytest.mark.parametrize("name", ["MATLAB ncfsyn", "S&P 9.3 ZOH 0.01", "two-mass roll-off", "z = 1 - 1e-6"])
def test_closed_loop_in_random_coordinates_of_condition_1e6(name):
    """The closed loop of a design in a random dense change of coordinates of condition 1e6
    (tests/test_verification_realizations.py, "random-1e6"): the double data are a plant of
    their own, and hinf_norm of them is at least and at most ``hinf_norm_rel`` above the
    40-digit σ̄ at the returned peak (it was up to 5.9e-5 above the 60-digit norm before the
    exact transformation to modal coordinates; SLICOT ab13dd is off by up to 4.3e-4 there)."""
    import dataclasses
    import test_verification_realizations as tvr
    from hinfopt.verification import _closed_loop
    G, W1 = tvr.CASES[name]()
    d = hinfopt.ncfsyn(G, W1, gamma_rel=1.1)
    d = dataclasses.replace(d, Gs=tvr._gridded(d.Gs), K_inf=tvr._gridded(d.K_inf))
    cl = tvr._inexact_realizations(_closed_loop(d), seed=len(name) + 4)["random-1e6"]
    value, w = hinfopt.hinf_norm(cl, return_peak=True)
    ref = _mp_sigma_of(cl.A, cl.B, cl.C, cl.D, cl.dt, w)
    assert ref <= value <= ref * (1 + TOL["hinf_norm_rel"]), (value / ref - 1)


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2 ** 31 - 1), st.integers(2, 5), st.sampled_from([0.0, 0.05]))
def test_random_plants_exact_coordinates_of_condition_up_to_1e6(seed, n, dt):
    """Random stable plants (tests/plants.py, shifted stable), rounded to a dyadic grid, in exact
    D·U changes of coordinates of condition 1e2 ... 1e6 (the same plant to the last bit,
    tests/test_verification_realizations.py): hinf_norm is never below SLICOT ab13dd of the
    well-conditioned given realization (beyond ab13dd's own error) and at most ``hinf_norm_rel``
    above it, plus ab13dd's error; and above a dense grid of the given realization."""
    import test_verification_realizations as tvr
    from plants import random_plant
    rng = np.random.default_rng(seed)
    G = random_plant(rng, n, 1, 2, feedthrough=bool(seed % 2))
    A = np.asarray(G.A) - (np.linalg.eigvals(G.A).real.max() + rng.uniform(0.05, 1.0)) * np.eye(n)
    G = control.ss(A, G.B, G.C, G.D)
    G = tvr._gridded(control.c2d(G, dt, "zoh") if dt else G)
    ref = control.linfnorm(G, tol=1e-12)[0]
    base = hinfopt.hinf_norm(G)
    wmax = math.pi / dt if dt else 1e4
    w = np.concatenate([[0.0], np.geomspace(1e-4, wmax * (1 - 1e-9), 2000)])
    resp = control.frequency_response(G, w).frdata
    grid = max(np.linalg.norm(resp[:, :, k], 2) for k in range(len(w)))
    for rn, R in tvr._exact_realizations(G, seed).items():
        value = hinfopt.hinf_norm(R)
        assert value >= grid * (1 - 1e-12), (rn, value / grid - 1)
        assert ref * (1 - 1e-10) <= value <= ref * (1 + TOL["hinf_norm_rel"] + 1e-10), (rn, value / ref - 1)
        assert value <= base * (1 + 1e-11), (rn, value / base - 1)


def _sigma_mp(A, B, C, D, w):
    """σ̄(D + C (jw I − A)⁻¹ B) of the double data, the resolvent solved in 40 digits."""
    n = A.shape[0]
    M = mp.matrix(n, n)
    for i in range(n):
        for j in range(n):
            M[i, j] = (1j * w if i == j else 0) - mp.mpf(A[i, j])
    G = np.zeros((C.shape[0], B.shape[1]), complex)
    for k in range(B.shape[1]):
        x = mp.lu_solve(M, mp.matrix(B[:, k].tolist()))
        for i in range(C.shape[0]):
            G[i, k] = complex(mp.fsum(mp.mpf(C[i, j]) * x[j] for j in range(n)) + D[i, k])
    return float(np.linalg.svd(G, compute_uv=False)[0])


@pytest.mark.parametrize("seed,decades", [(70, (2, 8)), (79, (2, 8)), (59, (8, 11))])
def test_stable_system_in_badly_conditioned_coordinates_is_certified(seed, decades):
    """A stable random plant in coordinates of condition 4.4e7 / 3.5e7 / 1.6e8: in the given
    coordinates the resolvent's refinement diverges (infinite bound: hinf_norm used to return inf)
    or the bisection does not settle (it used to raise); hinf_norm now certifies the norm of
    exactly these double data in its well-conditioned coordinates: within TOL["hinf_norm_rel"]
    above a 40-digit dense grid (peak refined)."""
    from plants import random_plant
    from scipy.stats import special_ortho_group

    rng = np.random.default_rng(seed)
    n, m, p = int(rng.integers(2, 9)), int(rng.integers(1, 3)), int(rng.integers(1, 3))
    G = random_plant(rng, n, m, p, feedthrough=bool(rng.integers(0, 2)))
    A = np.asarray(G.A)
    A = A - (np.linalg.eigvals(A).real.max() + rng.uniform(0.1, 1.0)) * np.eye(n)
    cond = 10 ** rng.uniform(*decades)
    T = (special_ortho_group.rvs(n, random_state=seed) @ np.diag(np.logspace(0, np.log10(cond), n))
         @ special_ortho_group.rvs(n, random_state=seed + 1000))
    Ti = np.linalg.inv(T)
    At, Bt, Ct, Dt = Ti @ A @ T, Ti @ np.asarray(G.B), np.asarray(G.C) @ T, np.asarray(G.D)
    assert cond > 3e7 and np.linalg.eigvals(At).real.max() < -0.1
    value, w_peak = hinfopt.hinf_norm(control.ss(At, Bt, Ct, Dt), return_peak=True)
    assert math.isfinite(value)
    ws = np.concatenate([[0.0], np.logspace(-3, 3, 120), w_peak * (1 + np.linspace(-0.02, 0.02, 21))])
    grid = max(_sigma_mp(At, Bt, Ct, Dt, w) for w in ws)
    assert grid <= value <= grid * (1 + TOL["hinf_norm_rel"])
