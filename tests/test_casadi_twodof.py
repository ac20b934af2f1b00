"""The differentiable 2-DOF synthesis (hinfopt.casadi_twodof) against the numeric one
(hinfopt.ncfsyn_2dof, itself witnessed by slycot sb10ad in tests/test_twodof.py): the same
controller, gamma_min and DC prefilter, and first derivatives equal to central differences."""

import casadi as ca
import control
import numpy as np
import pytest

import hinfopt
from hinfopt.casadi_twodof import casadi_synthesis_2dof
from hinfopt.weights import LeadRollOffWeight, LeadWeight
from tolerances import TOL

G_PAPER = control.ss(control.tf([1.52], [0.009, 1.0, 0.0]))     # Choi & Kim (1996) eq. (19)
TS = 0.002
# (W1 class, theta, eps, rho, omega_b, reference type, damping)
CASES = [(LeadRollOffWeight, [350.0, 140.0, 350.0], 0.2, 1.0, 780.0, "second_order", 0.8),
         (LeadRollOffWeight, [300.0, 120.0, 500.0], 0.15, 2.0, 300.0, "second_order", 1.0),
         (LeadWeight, [70.0, 105.0], 0.3, 0.5, 60.0, "first_order", None),
         # the tuning bounds of problems/index_table_2dof.toml on rho, and below them
         (LeadRollOffWeight, [350.0, 140.0, 350.0], 0.2, 0.1, 780.0, "second_order", 0.8),
         (LeadRollOffWeight, [350.0, 140.0, 350.0], 0.05, 5.0, 785.0, "second_order", 0.8)]


def _numeric(W, theta, eps, rho, wb, kind, zeta):
    w1 = W(**dict(zip(W.names, theta))).tf()
    T_ref = hinfopt.problems.ReferenceModel(type=kind, bandwidth=wb, damping=zeta).system(1)
    return hinfopt.ncfsyn_2dof(G_PAPER, w1, T_ref=T_ref, rho=rho, eps=eps)


def _response(K, z):
    A, B, C, D = (np.asarray(M, float) for M in K)
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


@pytest.mark.parametrize("case", CASES, ids=["index_table_2dof_start", "rho2", "lead_first_order", "rho0.1",
                                             "rho5"])
def test_same_design_as_ncfsyn_2dof(case):
    W, theta, eps, rho, wb, kind, zeta = case
    syn = casadi_synthesis_2dof(G_PAPER, W, Ts=TS, reference_type=kind, damping=zeta)
    out = syn(theta, eps, rho, wb)
    d = _numeric(*case)
    # gamma_min: the Newton root of lambda_min(W) = 0 and the upper end of the numeric bracket (whose
    # lower end counts levels undecidable to rounding as infeasible, so the root may lie just below it)
    g = float(out["gamma_min"][0, 0])
    assert g == pytest.approx(d.gamma_min, rel=TOL["casadi_2dof_vs_numeric_rel"])
    np.testing.assert_allclose(out["Wi"], d.Wi, rtol=TOL["casadi_2dof_vs_numeric_rel"])
    Kd = hinfopt.discretize(d.K, TS, method="tustin")
    Kyd = hinfopt.discretize(d.K_y, TS, method="tustin")
    K2 = [out[k] for k in ("Ad2", "Bd2", "Cd2", "Dd2")]
    Ky = [out[k] for k in ("Ad", "Bd", "Cd", "Dd")]
    for w in (1.0, 30.0, 300.0, 1000.0):
        z = np.exp(1j * w * TS)
        ref, refy = np.atleast_2d(Kd(z)), np.atleast_2d(Kyd(z))
        np.testing.assert_allclose(_response(K2, z), ref, rtol=TOL["casadi_2dof_vs_numeric_rel"])
        np.testing.assert_allclose(_response(Ky, z), refy, rtol=TOL["casadi_2dof_vs_numeric_rel"])
    np.testing.assert_allclose(out["K_r0"], control.dcgain(d.K_r), rtol=TOL["casadi_2dof_vs_numeric_rel"])
    # the fastest pole of the (non-minimal) graph controller is that of the minimal one
    assert float(out["fastest_pole"][0, 0]) == pytest.approx(np.abs(control.poles(d.K)).max(), rel=1e-9)


def test_first_derivatives_equal_central_differences():
    """Realization-invariant outputs (gamma_min, W_i, K_r(0), the controller's frequency response): the
    graph's Jacobian (held balancing, implicit Riccati solutions, the Newton step on lambda_min(W))
    against central differences of the whole numeric chain, including the re-balancing."""
    W, theta, eps, rho, wb, kind, zeta = CASES[0]
    syn = casadi_synthesis_2dof(G_PAPER, W, Ts=TS, reference_type=kind, damping=zeta)
    x = ca.MX.sym("x", 6)
    ex = syn.expressions(x[:3], x[3], x[4], x[5])
    Ad, Bd, Cd, Dd = ex["Ad2"], ex["Bd2"], ex["Cd2"], ex["Dd2"]
    n = Ad.shape[0]
    outs = [ex["gamma_min"], ex["Wi"], ex["K_r0"]]
    for w in (3.0, 100.0, 700.0):
        c, s = np.cos(w * TS), np.sin(w * TS)
        M = ca.vertcat(ca.horzcat(c * ca.DM.eye(n) - Ad, -s * ca.DM.eye(n)),
                       ca.horzcat(s * ca.DM.eye(n), c * ca.DM.eye(n) - Ad))
        XY = ca.solve(M, ca.vertcat(Bd, ca.DM.zeros(n, 2)))
        outs += [ca.vec(Cd @ XY[:n, :] + Dd), ca.vec(Cd @ XY[n:, :])]
    out = ca.vertcat(*outs)
    f = ca.Function("f", [x], [out, ca.jacobian(out, x)])
    x0 = np.array(theta + [eps, rho, 700.0])
    J = np.array(f(x0)[1])
    for i in range(x0.size):
        dx = np.zeros(x0.size)
        dx[i] = 1e-6 * abs(x0[i])
        fd = (np.array(f(x0 + dx)[0]).ravel() - np.array(f(x0 - dx)[0]).ravel()) / (2 * dx[i])
        err = np.abs(J[:, i] - fd) / np.maximum(np.abs(fd), 1e-6 * np.abs(fd).max())
        assert err.max() <= TOL["casadi_2dof_gradient_rel"], (i, err.max())


def test_small_rho():
    """rho = 0.01, ten times below the tuning bound: the prefilter's DC gain W_i = 1.1e4 divides by
    the loop's DC gain through K_r (of order rho), so both routes lose digits like 1/rho²;
    gamma_min still agrees to 1e-8, W_i and the controller to TOL["casadi_2dof_small_rho_rel"]."""
    W, theta = LeadRollOffWeight, [350.0, 140.0, 350.0]
    syn = casadi_synthesis_2dof(G_PAPER, W, Ts=TS, reference_type="second_order", damping=0.8)
    out = syn(theta, 0.2, 0.01, 100.0)
    d = _numeric(W, theta, 0.2, 0.01, 100.0, "second_order", 0.8)
    assert float(out["gamma_min"][0, 0]) == pytest.approx(d.gamma_min, rel=TOL["casadi_2dof_vs_numeric_rel"])
    np.testing.assert_allclose(out["Wi"], d.Wi, rtol=TOL["casadi_2dof_small_rho_rel"])
    Kd = hinfopt.discretize(d.K, TS, method="tustin")
    for w in (1.0, 30.0, 300.0):
        z = np.exp(1j * w * TS)
        np.testing.assert_allclose(_response([out[k] for k in ("Ad2", "Bd2", "Cd2", "Dd2")], z),
                                   np.atleast_2d(Kd(z)), rtol=TOL["casadi_2dof_small_rho_rel"])


def test_no_design_is_nan_not_an_error():
    """eps above eps_max (rho = 5: gamma_min = 11.3, eps = 0.2): no controller exists at that level;
    the graph returns NaN (IPOPT steps back from such an iterate) instead of raising."""
    W, theta = LeadRollOffWeight, [350.0, 140.0, 350.0]
    syn = casadi_synthesis_2dof(G_PAPER, W, Ts=TS, reference_type="second_order", damping=0.8)
    out = syn(theta, 0.2, 5.0, 785.0)
    assert float(out["gamma_min"][0, 0]) > 1 / 0.2
    assert np.isnan(out["Ad2"]).all() and np.isnan(out["fastest_pole"]).all()


def test_refusals():
    lead = LeadWeight
    with pytest.raises(ValueError, match="strictly proper shaped plant"):
        casadi_synthesis_2dof(control.ss(control.tf([1.0, 2.0], [1.0, 3.0])), LeadRollOffWeight, Ts=TS,
                              reference_type="first_order")
    with pytest.raises(ValueError, match="reference model type"):
        casadi_synthesis_2dof(G_PAPER, lead, Ts=TS, reference_type="third_order")
    with pytest.raises(ValueError, match="Ts"):
        casadi_synthesis_2dof(G_PAPER, lead, Ts=0.0, reference_type="first_order")
