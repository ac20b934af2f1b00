"""ncfsyn on random plants (property tests) and against independent witnesses."""

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hinfopt
from plants import random_plant
from tolerances import TOL
from witnesses import four_block, ncf_generalized_plant, sweep_norm


def _riccati_residuals(d):
    """Relative residuals of the two NCF Riccati equations for a continuous design."""
    A, B, C, D = (np.asarray(M, float) for M in (d.Gs.A, d.Gs.B, d.Gs.C, d.Gs.D))
    m, p = B.shape[1], C.shape[0]
    Si, Ri = np.linalg.inv(np.eye(m) + D.T @ D), np.linalg.inv(np.eye(p) + D @ D.T)
    Ab = A - B @ Si @ D.T @ C
    X, Z = d.X, d.Z
    rX = Ab.T @ X + X @ Ab - X @ B @ Si @ B.T @ X + C.T @ Ri @ C
    rZ = Ab @ Z + Z @ Ab.T - Z @ C.T @ Ri @ C @ Z + B @ Si @ B.T
    sX = 2 * np.linalg.norm(Ab) * np.linalg.norm(X) + np.linalg.norm(X @ B) ** 2 + np.linalg.norm(C) ** 2
    sZ = 2 * np.linalg.norm(Ab) * np.linalg.norm(Z) + np.linalg.norm(C @ Z) ** 2 + np.linalg.norm(B) ** 2
    return np.linalg.norm(rX) / sX, np.linalg.norm(rZ) / sZ


plants = st.tuples(st.integers(0, 2**31 - 1), st.integers(1, 20), st.integers(1, 3), st.integers(1, 3),
                   st.booleans(), st.sampled_from([1.05, 1.3, 2.0]))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(plants)
def test_random_plants_stable_margin_residuals(case):
    seed, n, m, p, feedthrough, gamma_rel = case
    G = random_plant(np.random.default_rng(seed), n, m, p, feedthrough=feedthrough)
    d = hinfopt.ncfsyn(G, gamma_rel=gamma_rel)
    # the loop (Gs, K_inf) is internally stable and achieves the margin
    assert np.all(np.linalg.eigvals(control.feedback(d.Gs, d.K_inf).A).real < 0)
    assert d.margin >= d.eps * (1 - 1e-9)
    # X, Z: residuals small relative to the data, both positive semidefinite
    rX, rZ = _riccati_residuals(d)
    assert rX < TOL["riccati_residual_rel"] and rZ < TOL["riccati_residual_rel"]
    assert np.linalg.eigvalsh(d.X).min() > -1e-9 * np.abs(d.X).max()
    assert np.linalg.eigvalsh(d.Z).min() > -1e-9 * np.abs(d.Z).max()
    # K = W1 K_inf W2 with identity weights is K_inf, and G K is stable in negative feedback
    cl = control.feedback(G * d.K, np.eye(p))
    assert np.all(np.linalg.eigvals(cl.A).real < 0)


@pytest.mark.parametrize("seed", range(5))
def test_achieved_norm_by_sweep_and_slycot(seed):
    """achieved ||[I; K](I+GK)^-1[I, G]|| <= gamma: frequency sweep and SLICOT ab13dd."""
    rng = np.random.default_rng(100 + seed)
    G = random_plant(rng, 6, 2, 2, feedthrough=seed % 2 == 1)
    d = hinfopt.ncfsyn(G, gamma_rel=1.2)
    T = four_block(d.Gs, d.K_inf)
    w = np.logspace(-3, 3, 3000)
    assert sweep_norm(T, w) <= d.gamma * (1 + TOL["norm_sweep_rel"])
    slycot_norm = control.linfnorm(T)[0]                       # python-control -> slycot ab13dd
    assert slycot_norm <= d.gamma * (1 + 1e-6)
    assert 1 / slycot_norm == pytest.approx(d.margin, rel=1e-6)
    assert hinfopt.hinf_norm(T) == pytest.approx(slycot_norm, rel=1e-7)


@pytest.mark.parametrize("seed", range(4))
def test_gamma_min_vs_slycot_random(seed):
    """gamma_min (Riccati) vs SLICOT's gamma-iteration on the NCF generalized plant."""
    rng = np.random.default_rng(200 + seed)
    G = random_plant(rng, 4, 1 + seed % 2, 2, feedthrough=False)
    d = hinfopt.ncfsyn(G)
    _, _, gam, _ = control.hinfsyn(ncf_generalized_plant(d.Gs), d.Gs.noutputs, d.Gs.ninputs)
    assert gam == pytest.approx(d.gamma_min, rel=TOL["gamma_vs_slycot_rel"])


def test_mimo_weights_and_improper_W1():
    """MIMO plant with a diagonal improper W1 and a dynamic W2: K = W1 K_inf W2
    has the frequency response of the product, and the loop is stable."""
    rng = np.random.default_rng(7)
    G = random_plant(rng, 4, 2, 2, feedthrough=False)
    G = control.ss(G.A, G.B, G.C, 0 * G.D)
    # relative degree: G strictly proper, so W1 may have one zero per channel without a pole
    W1 = control.tf([[[0.5, 2.0], [0.0]], [[0.0], [1.0, 3.0]]], [[[1.0], [1.0]], [[1.0], [1.0]]])
    W2 = control.tf([[[10.0], [0.0]], [[0.0], [10.0]]], [[[1.0, 10.0], [1.0]], [[1.0], [1.0, 10.0]]])
    d = hinfopt.ncfsyn(G, W1, W2, gamma_rel=1.3)
    w = np.logspace(-2, 2, 25)
    for x in w:
        s = 1j * x
        expected = np.asarray(W1(s)) @ np.asarray(d.K_inf(s)) @ np.asarray(W2(s))
        assert np.allclose(np.asarray(d.K(s)), expected, rtol=1e-8, atol=1e-10)
        gs = np.asarray(W2(s)) @ np.asarray(G(s)) @ np.asarray(W1(s))
        assert np.allclose(np.asarray(d.Gs(s)), gs, rtol=1e-8, atol=1e-10)
    cl = control.feedback(G * d.K, np.eye(2))
    assert np.all(np.linalg.eigvals(cl.A).real < 0)


def test_gamma_rel_and_eps_are_consistent(paper_plant, paper_W1):
    d1 = hinfopt.ncfsyn(paper_plant, paper_W1, eps=0.53)
    d2 = hinfopt.ncfsyn(paper_plant, paper_W1, gamma_rel=d1.gamma_rel)
    assert d2.eps == pytest.approx(0.53, rel=1e-12)
    assert d2.margin == pytest.approx(d1.margin, rel=1e-9)
    d3 = hinfopt.ncfsyn(paper_plant, paper_W1)
    assert d3.gamma_rel == pytest.approx(1.1)


def test_repr_and_summary(paper_design):
    text = repr(paper_design)
    assert "eps=0.53" in text and "eps_max=0.712088" in text
    assert "0.712088" in paper_design.summary()
    assert "<table>" in paper_design._repr_html_()


def test_proper_rolloff_weight_badly_scaled_realization(paper_plant):
    """Regression: W1 = kp (s/wz+1)/(s/wp+1) gives a shaped plant with entries from 1 to 1e9;
    the PBH test must not report a false uncontrollable integrator (issue 5 report)."""
    W1 = hinfopt.weights.LeadRollOffWeight(kp=70.0, wz=105.0, wp=3000.0).tf()
    d = hinfopt.ncfsyn(paper_plant, W1, eps=0.3)
    assert hinfopt.eps_max(control.series(control.ss(W1), paper_plant),
                           method="hankel") == pytest.approx(d.eps_max, rel=1e-8)
    assert np.all(np.linalg.eigvals(control.feedback(paper_plant * d.K).A).real < 0)


def test_near_cancellation_is_kept_in_K(paper_plant):
    """Regression: a K_inf pole at -60.297 next to the W1 zero at -60.2 is not a cancellation;
    K must equal W1 K_inf to rounding (issue 5 report: 5.4e-5 before the fix)."""
    W1 = hinfopt.LeadWeight(kp=489.6, wz=60.2).tf()
    d = hinfopt.ncfsyn(paper_plant, W1, eps=0.664)
    w = np.logspace(-1, 4, 200)
    rel = max(abs(d.K(1j * x) - W1(1j * x) * d.K_inf(1j * x)) / abs(W1(1j * x) * d.K_inf(1j * x)) for x in w)
    assert rel < 1e-10
    assert d.K.nstates == 2


def test_design_pickles_for_executors(paper_design):
    """NcfDesign survives pickling (what a process pool or Dask does), although
    python-control 0.10's StateSpace alone does not pickle."""
    import pickle
    from concurrent.futures import ProcessPoolExecutor
    back = pickle.loads(pickle.dumps(paper_design))
    assert back.eps == paper_design.eps and back.margin == pytest.approx(paper_design.margin, rel=1e-12)
    w = 1j * 73.0
    assert back.K(w) == pytest.approx(paper_design.K(w), rel=1e-14)
    with ProcessPoolExecutor(max_workers=1) as ex:
        G = control.tf([1.52], [0.009, 1, 0])                 # transfer functions do pickle
        remote = ex.submit(hinfopt.ncfsyn, G, control.tf([70 / 105, 70], [1]), eps=0.5).result()
    assert remote.eps == 0.5 and remote.gamma_min == pytest.approx(paper_design.gamma_min, rel=1e-9)
