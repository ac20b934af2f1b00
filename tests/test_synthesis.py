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
    the PBH test must not report a false uncontrollable integrator."""
    W1 = hinfopt.weights.LeadRollOffWeight(kp=70.0, wz=105.0, wp=3000.0).tf()
    d = hinfopt.ncfsyn(paper_plant, W1, eps=0.3)
    assert hinfopt.eps_max(control.series(control.ss(W1), paper_plant),
                           method="hankel") == pytest.approx(d.eps_max, rel=1e-8)
    assert np.all(np.linalg.eigvals(control.feedback(paper_plant * d.K).A).real < 0)


def test_near_cancellation_is_kept_in_K(paper_plant):
    """Regression: a K_inf pole at -60.297 next to the W1 zero at -60.2 is not a cancellation;
    K must equal W1 K_inf to rounding (it differed by 5.4e-5 before the fix)."""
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


# --- discrete-time central controller from the DAREs (SLICOT SB10KD) -------------------------

_SB10KD_A = np.array([[0.2, 0.0, 0.3, 0.0, -0.3, -0.1], [-0.3, 0.2, -0.4, -0.3, 0.0, 0.0],
                      [-0.1, 0.1, -0.1, 0.0, 0.0, -0.3], [0.1, 0.0, 0.0, -0.1, -0.1, 0.0],
                      [0.0, 0.3, 0.6, 0.2, 0.1, -0.4], [0.2, -0.4, 0.0, 0.0, 0.2, -0.2]])
_SB10KD_B = np.array([[-1.0, -2.0], [1.0, 3.0], [-3.0, -4.0], [1.0, -2.0], [0.0, 1.0], [1.0, 5.0]])
_SB10KD_C = np.array([[1.0, -1.0, 2.0, -2.0, 0.0, -3.0], [-3.0, 0.0, 1.0, -1.0, 1.0, -1.0]])
# SLICOT documentation, SB10KD "Program Results" (FACTOR = 1.1), positive feedback, 4 decimals
_SB10KD_AK = np.array([[0.0337, 0.0222, 0.0858, 0.1264, -0.1872, 0.1547],
                       [0.4457, 0.0668, -0.2255, -0.3204, -0.4548, -0.0691],
                       [-0.2419, -0.2506, -0.0982, -0.1321, -0.0130, -0.0838],
                       [-0.4402, 0.3654, -0.0335, -0.2444, 0.6366, -0.6469],
                       [-0.3623, 0.3854, 0.4162, 0.4502, 0.0065, 0.1261],
                       [-0.0121, -0.4377, 0.0604, 0.2265, -0.3389, 0.4542]])
_SB10KD_BK = np.array([[0.0931, -0.0269], [-0.0872, 0.1599], [0.0956, -0.1469], [-0.1728, 0.0129],
                       [0.2022, -0.1154], [0.2419, -0.1737]])
_SB10KD_CK = np.array([[-0.3677, 0.2188, 0.0403, -0.0854, 0.3564, -0.3535],
                       [0.1624, -0.0708, 0.0058, 0.0606, -0.2163, 0.1802]])
_SB10KD_DK = np.array([[-0.0857, -0.0246], [0.0460, 0.0074]])


def _in_plant_coordinates(d, B):
    """K_inf in the state coordinates of the plant as given (ncfsyn balances the states by a
    diagonal T: Gs.B = T^-1 B; the controller formulas are covariant, K_inf lives in Gs's)."""
    t = B[:, 1] / np.asarray(d.Gs.B)[:, 1]
    Ak, Bk, Ck, Dk = (np.asarray(M, float) for M in (d.K_inf.A, d.K_inf.B, d.K_inf.C, d.K_inf.D))
    return t[:, None] * Ak / t[None, :], t[:, None] * Bk, Ck / t[None, :], Dk


def test_dare_controller_equals_slicot_sb10kd_example():
    """SLICOT SB10KD documentation example (n = 6, m = p = 2, FACTOR = 1.1): hinfopt's
    K_inf equals the printed controller (positive feedback there, so K_inf = -K_slicot) to the
    printed 4 decimals, matrix by matrix in the plant's coordinates."""
    G = control.ss(_SB10KD_A, _SB10KD_B, _SB10KD_C, np.zeros((2, 2)), 1.0)
    d = hinfopt.ncfsyn(G, gamma_rel=1.1)
    assert d.discrete_method == "dare" and d.notes == ()
    K_slicot = control.ss(_SB10KD_AK, _SB10KD_BK, -_SB10KD_CK, -_SB10KD_DK, 1.0)
    for ours, printed in zip(_in_plant_coordinates(d, _SB10KD_B), (_SB10KD_AK, _SB10KD_BK, -_SB10KD_CK, -_SB10KD_DK)):
        assert np.abs(ours - printed).max() <= TOL["slicot_printed_entry_abs"]
    for th in np.linspace(0.0, np.pi, 13):                    # and realization-free
        z = np.exp(1j * th)
        assert np.abs(np.asarray(d.K_inf(z)) - np.asarray(K_slicot(z))).max() < TOL["slicot_printed_abs"]
    # the DARE controller meets 1/gamma with a better margin than the bilinear image
    db = hinfopt.ncfsyn(G, gamma_rel=1.1, discrete_method="bilinear")
    assert db.gamma_min == pytest.approx(d.gamma_min, rel=1e-12) and d.margin >= d.eps
    assert d.margin > db.margin >= db.eps
    assert hinfopt.ncfmargin(G, K_slicot) == pytest.approx(d.margin, rel=TOL["slicot_printed_margin_rel"])


def test_skogestad_postlethwaite_9_3_zoh_dare_and_bilinear():
    """S&P Ex. 9.3 with W1 = (s+2)/(s+1e-6), plant and weight ZOH at Ts = 0.01: gamma_min 2.40858
    by the DAREs and by the bilinear image (docs/design.md, "Discrete time"); both controllers
    certified, the DARE one with the better margin."""
    Ts = 0.01
    G = control.tf([200], [10, 1]) * control.tf([1], [0.05, 1]) ** 2
    W1 = control.tf([1, 2], [1, 1e-6])
    Gd = control.c2d(control.ss(G), Ts, "zoh")
    W1d = control.c2d(control.ss(W1), Ts, "zoh")
    dd = hinfopt.ncfsyn(Gd, W1d)
    db = hinfopt.ncfsyn(Gd, W1d, discrete_method="bilinear")
    assert dd.gamma_min == pytest.approx(2.40858, abs=5e-6)
    assert db.gamma_min == pytest.approx(dd.gamma_min, rel=1e-10)
    from witnesses import discrete_ncf_eps_max
    assert 1 / discrete_ncf_eps_max(dd.Gs)[0] == pytest.approx(dd.gamma_min, rel=TOL["discrete_vs_bilinear_rel"])
    assert dd.margin >= dd.eps and db.margin >= db.eps
    assert dd.margin >= db.margin


def test_discrete_method_validated():
    G = control.ss(_SB10KD_A, _SB10KD_B, _SB10KD_C, np.zeros((2, 2)), 1.0)
    with pytest.raises(ValueError, match="discrete_method"):
        hinfopt.ncfsyn(G, discrete_method="tustin")


_SB10ZD_A = np.array([[0.2, 0.0, 3.0, 0.0, -0.3, -0.1], [-3.0, 0.2, -0.4, -0.3, 0.0, 0.0],
                      [-0.1, 0.1, -1.0, 0.0, 0.0, -3.0], [1.0, 0.0, 0.0, -1.0, -1.0, 0.0],
                      [0.0, 0.3, 0.6, 2.0, 0.1, -0.4], [0.2, -4.0, 0.0, 0.0, 0.2, -2.0]])
_SB10ZD_C = np.array([[1.0, -1.0, 2.0, -2.0, 0.0, -3.0], [-3.0, 0.0, 1.0, -1.0, 1.0, -1.0],
                      [2.0, 4.0, -3.0, 0.0, 5.0, 1.0]])
_SB10ZD_D = np.array([[10.0, -6.0], [-7.0, 8.0], [2.0, -4.0]])
# SLICOT documentation, SB10ZD "Program Results" (FACTOR = 1.1), positive feedback, 4 decimals
_SB10ZD_AK = np.array([[1.0128, 0.5101, -0.1546, 1.1300, 3.3759, 0.4911],
                       [-2.1257, -1.4517, -0.4486, 0.3493, -1.5506, -1.4296],
                       [-1.0930, -0.6026, -0.1344, 0.2253, -1.5625, -0.6762],
                       [0.3207, 0.1698, 0.2376, -1.1781, -0.8705, 0.2896],
                       [0.5017, 0.9006, 0.0668, 2.3613, 0.2049, 0.3703],
                       [1.0787, 0.6703, 0.2783, -0.7213, 0.4918, 0.7435]])
_SB10ZD_BK = np.array([[0.4132, 0.3112, -0.8077], [0.2140, 0.4253, 0.1811], [-0.0710, 0.0807, 0.3558],
                       [-0.0121, -0.2019, 0.0249], [0.1047, 0.1399, -0.0457], [-0.2542, -0.3472, 0.0523]])
_SB10ZD_CK = np.array([[-0.0372, -0.0456, -0.0040, 0.0962, -0.2059, -0.0571],
                       [0.1999, 0.2994, 0.1335, -0.0251, -0.3108, 0.2048]])
_SB10ZD_DK = np.array([[0.0629, -0.0022, 0.0363], [-0.0228, 0.0195, 0.0600]])


def test_dare_controller_with_feedthrough_equals_slicot_sb10zd_example():
    """SLICOT SB10ZD documentation example (n = 6, m = 2, p = 3, D != 0, FACTOR = 1.1)."""
    G = control.ss(_SB10ZD_A, _SB10KD_B, _SB10ZD_C, _SB10ZD_D, 1.0)
    d = hinfopt.ncfsyn(G, gamma_rel=1.1)
    assert d.discrete_method == "dare"
    for ours, printed in zip(_in_plant_coordinates(d, _SB10KD_B), (_SB10ZD_AK, _SB10ZD_BK, -_SB10ZD_CK, -_SB10ZD_DK)):
        assert np.abs(ours - printed).max() <= TOL["slicot_printed_entry_abs"]
    db = hinfopt.ncfsyn(G, gamma_rel=1.1, discrete_method="bilinear")
    assert db.gamma_min == pytest.approx(d.gamma_min, rel=1e-10)
    assert d.margin >= d.eps and db.margin >= db.eps
    # (the margin of the printed controller, 0.0013769, is 1.7 % below ours, 0.0014004: at this small
    # margin the 4-decimal rounding of the printed matrices matters; the entries above are the witness)
    assert d.margin > db.margin


def test_closed_loop_repr_and_to_dict(paper_design):
    import json
    cl = paper_design.closed_loop
    assert (cl.noutputs, cl.ninputs) == (2, 2)
    ref = four_block(paper_design.Gs, paper_design.K_inf)
    for w in (1.0, 73.0, 1e3):
        assert np.allclose(cl(1j * w), ref(1j * w), rtol=1e-9)
    assert 1 / hinfopt.hinf_norm(cl) == pytest.approx(paper_design.margin, rel=1e-12)
    assert "u = K(r − y), negative feedback" in repr(paper_design)
    d = paper_design.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["margin"] == pytest.approx(paper_design.margin)
    assert d["feedback"].startswith("negative") and len(d["K"]["A"]) == paper_design.K.nstates


# ------------------------------------------------------------------ the one-level certificate


def _level_cases():
    """(name, design) on the existing plant sets: random continuous and discrete plants
    (D = 0 and not), the paper's plant, and the published cases of the realization suite."""
    from test_verification_realizations import CASES
    out = []
    for seed in range(12):
        rng = np.random.default_rng(300 + seed)
        dt = [0.0, 0.01, 1e-4][seed % 3]
        G = random_plant(rng, int(rng.integers(1, 7)), 1 + seed % 2, 1 + (seed // 2) % 2,
                         feedthrough=bool(seed % 2), dt=dt)
        out.append((f"random {seed} dt={dt}", hinfopt.ncfsyn(G, gamma_rel=[1.01, 1.1, 2.0][seed % 3])))
    for name in ("MATLAB ncfsyn", "S&P 9.3", "S&P 9.3 ZOH 0.01", "two-mass roll-off", "z = 1 - 1e-6"):
        G, W1 = CASES[name]()
        out.append((name, hinfopt.ncfsyn(G, W1, gamma_rel=1.1)))
        if G.dt:
            out.append((name + " bilinear", hinfopt.ncfsyn(G, W1, gamma_rel=1.1, discrete_method="bilinear")))
    return out


@pytest.fixture(scope="module")
def level_cases():
    return _level_cases()


def _loop(d, scale=1.0):
    from hinfopt.synthesis import four_block as fb
    from hinfopt.systems import Mats, to_mats
    P, K = to_mats(d.Gs, "Gs"), to_mats(d.K_inf, "K_inf")
    return Mats(*fb(*P[:4], K.A, K.B, scale * K.C, scale * K.D), d.dt)


def test_level_certificate_agrees_with_the_norm_bracket(level_cases):
    """ncfsyn's certificate (one Hamiltonian test at gamma) passes for every design, and the
    H-infinity norm bracket (Bruinsma-Steinbuch bisection) and SLICOT ab13dd both put the
    closed-loop norm below gamma; at levels bracketing the norm the test says what the
    bracket says: certified 1e-3 above it, refused 1e-6 below it."""
    from hinfopt.norms import _hinf_below, _hinf_mats
    for name, d in level_cases:
        cl = _loop(d)
        norm = _hinf_mats(cl)[0]
        assert _hinf_below(cl, d.gamma, stable_margin=1e3 * np.finfo(float).eps), name
        assert norm < d.gamma and 1 / d.margin == pytest.approx(norm, rel=TOL["hinf_norm_rel"]), name
        assert control.linfnorm(d.closed_loop, tol=1e-12)[0] < d.gamma * (1 + TOL["hinf_vs_ab13dd_rel"]), name
        assert _hinf_below(cl, norm * (1 + 1e-3)), name
        assert not _hinf_below(cl, norm * (1 - 1e-6)), name


@pytest.mark.parametrize("scale", [1.05, 1.5, 0.5, -1.0])
def test_level_certificate_refuses_a_perturbed_controller(level_cases, scale):
    """K_inf's output scaled: whenever the perturbed loop is unstable or its norm (bracket and
    ab13dd) is at least gamma, the certificate at gamma refuses; it never passes a loop whose
    norm exceeds the level."""
    from hinfopt.norms import _hinf_below, _hinf_mats
    refused = 0
    for name, d in level_cases:
        cl = _loop(d, scale)
        norm = _hinf_mats(cl)[0]
        ok = _hinf_below(cl, d.gamma)
        if norm >= d.gamma:
            refused += 1
            assert not ok, (name, norm, d.gamma)
        if ok:
            assert norm < d.gamma and control.linfnorm(control.ss(*cl[:4], d.dt))[0] < d.gamma * (1 + 1e-9)
    assert refused > 0 if scale in (1.5, -1.0) else True


def test_ncfsyn_refuses_when_the_level_cannot_be_met(paper_plant, paper_W1, monkeypatch):
    """A controller whose loop misses the level is refused by ncfsyn, not returned: the
    central controller's gain replaced by 4 times itself fails the certificate and the
    norm-bracket fallback (the loop's margin is 0.29 < 0.53), and the refusal names the margin."""
    import hinfopt.synthesis as syn
    central = syn._central_controller

    def detuned(sol, gamma):
        Ak, Bk, Ck, Dk = central(sol, gamma)
        return Ak, Bk, 4.0 * Ck, 4.0 * Dk

    monkeypatch.setattr(syn, "_central_controller", detuned)
    with pytest.raises(ValueError, match="could not be certified: its achieved margin"):
        hinfopt.ncfsyn(paper_plant, paper_W1, eps=0.53)


def test_margin_and_statespace_objects_are_built_on_first_read(paper_plant, paper_W1):
    """K, K_inf, Gs and the achieved margin are computed when first read; then they are the
    same values as always (margin: the H-infinity norm bracket of the closed loop, checked by
    SLICOT ab13dd), and replace / pickle / equality see the built values."""
    import dataclasses
    import pickle
    from hinfopt.synthesis import _Deferred, _loop_margin
    from hinfopt.systems import Mats, to_mats
    d = hinfopt.ncfsyn(paper_plant, paper_W1, eps=0.53)
    assert isinstance(d.__dict__["_lazy_K"], Mats) and isinstance(d.__dict__["_lazy_margin"], _Deferred)
    assert isinstance(d.K, control.StateSpace) and isinstance(d.__dict__["_lazy_K"], control.StateSpace)
    b = _loop_margin(to_mats(d.Gs, "Gs"), to_mats(d.K_inf, "K"), 0.0)
    assert d.margin == b and isinstance(d.__dict__["_lazy_margin"], float)
    assert 1 / control.linfnorm(d.closed_loop, tol=1e-12)[0] == pytest.approx(b, rel=TOL["hinf_vs_ab13dd_rel"])
    assert dataclasses.replace(d, eps=d.eps).margin == d.margin
    assert pickle.loads(pickle.dumps(d)).margin == d.margin and d == dataclasses.replace(d)


# ------------------------------------------------------------------ badly conditioned realizations


@pytest.mark.parametrize("name", ["MATLAB ncfsyn", "S&P 9.3", "S&P 9.3 near-integrator", "S&P 9.3 ZOH 0.01",
                                  "two-mass roll-off", "two-mass lead", "two-mass ZOH 1", "z = 1 - 1e-6"])
def test_exact_condition_1e6_realization_is_designed(name):
    """The plant in exactly equal coordinates of condition 1e4..1e6 (dyadic grid, T = D·U with U
    unimodular, checked exact with rational arithmetic: the realization suite's construction)
    was refused (Newton stalled); now designed on the NCF-balanced realization: same gamma_min
    and margin as the given realization, the margin certified on the loop with the user's
    coordinates (SLICOT ab13dd as the second route) and K stabilizing the user's G."""
    from test_synthesis_stress import _mp_four_block_gain
    from test_verification_realizations import CASES, _exact_realizations, _gridded
    G, W1 = CASES[name]()
    Gg = _gridded(control.ss(G))
    ref = hinfopt.ncfsyn(Gg, W1, gamma_rel=1.1)
    R = _exact_realizations(Gg, seed=len(name))["DU-1e6"]
    d = hinfopt.ncfsyn(R, W1, gamma_rel=1.1)
    slack = d.gamma_min_rtol + ref.gamma_min_rtol + TOL["badly_conditioned_realization_rel"]
    assert abs(d.gamma_min / ref.gamma_min - 1) <= slack, (d.gamma_min, ref.gamma_min, d.notes)
    assert d.margin >= d.eps
    # second routes in these coordinates: SLICOT ab13dd on the loop's realization (python-control's
    # own interconnection rounds to nonsense here: 1175 for the ZOH Ts = 1 s case, whose 40-digit
    # peak is 9.5723) and the 40-digit gain of the transfer functions at its peak frequency
    nrm, w = control.linfnorm(d.closed_loop, tol=1e-12)
    assert nrm <= d.gamma * (1 + TOL["hinf_vs_ab13dd_rel"])
    assert 1 / d.margin >= _mp_four_block_gain(d.Gs, d.K_inf, max(float(w), 1e-9)) * (1 - 1e-13)
    assert abs(d.margin / ref.margin - 1) <= slack + TOL["badly_conditioned_realization_rel"]
    cl = control.feedback(R * d.K, np.eye(R.noutputs))
    ev = np.linalg.eigvals(cl.A)
    assert (np.abs(ev).max() < 1) if R.dt else (ev.real.max() < 0)


def test_balanced_fallback_is_noted_and_maps_X_Z_back():
    """S&P 9.3 in exact coordinates of condition 1e6: the note names the NCF-balanced
    realization, and X, Z returned belong to d.Gs (the given coordinates): their Riccati
    residuals there are at the level of the claimed accuracy."""
    from test_verification_realizations import CASES, _exact_realizations, _gridded
    G, W1 = CASES["S&P 9.3"]()
    R = _exact_realizations(_gridded(control.ss(G)), seed=len("S&P 9.3"))["DU-1e6"]
    d = hinfopt.ncfsyn(R, W1, gamma_rel=1.1)
    assert any("NCF-balanced" in n for n in d.notes), d.notes
    rX, rZ = _riccati_residuals(d)
    assert max(rX, rZ) <= max(d.gamma_min_rtol, 1e-9)
