"""The smooth simulation twin (hinfopt.twin) against the linear loop and the exact simulator."""

import dataclasses
from dataclasses import dataclass

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg as sla

import hinfopt

from hinfopt.casadi_synthesis import casadi_synthesis
from hinfopt.friction import CoulombViscous
from hinfopt.problems import Actuator, Sensor, load_problem
from hinfopt.simulation import simulate
from hinfopt.twin import TwinSettings, pack_controller, smooth_saturation, twin_loop
from hinfopt.weights import LeadWeight
from plants import TWO_MASS_LOAD_TOML
from tolerances import TOL



@pytest.fixture(scope="module")
def two_mass(tmp_path_factory):
    path = tmp_path_factory.mktemp("problems") / "two_mass_load.toml"
    path.write_text(TWO_MASS_LOAD_TOML)
    return load_problem(path)


@pytest.fixture(scope="module")
def problem():
    return load_problem("index_table")


@pytest.fixture(scope="module")
def paper_kd(problem):
    """Tustin matrices of the paper's design (kp 70, wz 105, eps 0.53) from the CasADi synthesis."""
    res = casadi_synthesis(problem.plant, LeadWeight, Ts=problem.Ts)([70.0, 105.0], 0.53)
    return res["Ad"], res["Bd"], res["Cd"], res["Dd"]


def test_linear_limit_equals_zoh_loop(problem, paper_kd):
    """No friction, no saturation, no quantization: the twin is the linear sampled loop
    (ZOH plant by python-control's c2d, closed with the same Tustin controller)."""
    lin = dataclasses.replace(problem, friction=CoulombViscous(coulomb=0.0),
                              actuator=Actuator(saturation=1e6), sensor=Sensor(quantization=0.0))
    tw = twin_loop(lin, scenario="nominal", reference="trajectory", n_controller=2)
    out = tw(*paper_kd)
    Kd = control.ss(*paper_kd, problem.Ts)
    T = control.feedback(control.c2d(problem.plant, problem.Ts, "zoh") * Kd, 1)
    y = control.forced_response(T, tw.t, tw.r).outputs
    assert np.max(np.abs(y - out["y"])) < TOL["twin_linear_abs"]
    np.testing.assert_allclose(out["e"], tw.r - out["y"], atol=1e-15)


@pytest.mark.parametrize("reference, tol", [("trajectory", "twin_exact_trajectory_abs"),
                                            ("step", "twin_exact_step_abs")])
@pytest.mark.parametrize("scenario", ["nominal", "load"])
def test_converges_to_exact_simulator(problem, paper_kd, reference, tol, scenario):
    """Shrinking the smoothing scales (v, δ = 10 v) the twin approaches the exact,
    event-resolved simulator (quantization off: the twin leaves it out)."""
    pq = dataclasses.replace(problem, sensor=Sensor(quantization=0.0))
    exact = simulate(pq, pq.design(), reference=reference, scenario=scenario)
    gaps = []
    for v in (1e-2, 1e-3, 1e-4, 1e-5):
        tw = twin_loop(pq, scenario=scenario, reference=reference, n_controller=2,
                       settings=TwinSettings(velocity_scale=v, saturation_scale=10 * v))
        gaps.append(np.max(np.abs(tw(*paper_kd)["y"] - exact.theta)))
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < TOL[tol], gaps


@pytest.mark.parametrize("delay", [False, True])
def test_sensitivity_equals_casadi_ad(problem, paper_kd, delay):
    """The forward sensitivities propagated with the state == CasADi's AD of the nominal
    twin (Jacobian w.r.t. the packed controller, times the seeds), and the same e."""
    pb = dataclasses.replace(problem, sampling=dataclasses.replace(problem.sampling, computation_delay=delay))
    tw = twin_loop(pb, scenario="load", reference="trajectory", n_controller=2)
    P = np.random.default_rng(1).standard_normal((9, 3))
    p0 = pack_controller(*(ca.DM(m) for m in paper_kd))
    e, E = tw.sensitivity(3)(p0, P)
    sym = [ca.MX.sym(n, *np.shape(m)) for n, m in zip("ABCD", paper_kd)]
    jac = ca.Function("twin_jacobian", sym, [ca.jacobian(tw.function(*sym)[0], pack_controller(*sym))])
    ref = np.array(jac(*paper_kd)) @ P
    np.testing.assert_array_equal(np.array(e).ravel(), tw(*paper_kd)["e"])
    assert np.max(np.abs(np.array(E).T - ref)) < TOL["twin_sensitivity_rel"] * np.max(np.abs(ref))


def test_graph_size_does_not_grow_with_horizon(problem):
    short = twin_loop(problem, scenario="nominal", reference="step", n_controller=2, duration=0.1)
    long = twin_loop(problem, scenario="nominal", reference="step", n_controller=2, duration=3.0)
    assert long.t.size > 20 * short.t.size
    assert long.function.n_instructions() == short.function.n_instructions()


def test_smooth_saturation_tends_to_clip():
    u = np.linspace(-12.0, 12.0, 241)
    x = ca.SX.sym("x")
    for delta, tol in ((1e-1, 6e-2), (1e-2, 6e-3), (1e-3, 6e-4)):
        f = ca.Function("s", [x], [smooth_saturation(x, 5.0, delta)])
        err = np.max(np.abs(np.array([float(f(ui)) for ui in u]) - np.clip(u, -5, 5)))
        assert err < tol      # worst at the corner |u| = U: δ/2
        assert err > tol / 12  # and really of that order: the smoothing is not a no-op


def test_bad_input(problem):
    with pytest.raises(ValueError, match="velocity_scale"):
        TwinSettings(velocity_scale=0.0)
    with pytest.raises(ValueError, match="substeps"):
        TwinSettings(substeps=0)
    with pytest.raises(ValueError, match="scenario='nope'"):
        twin_loop(problem, scenario="nope", reference="step", n_controller=2)
    with pytest.raises(TypeError, match="settings"):
        twin_loop(problem, scenario="nominal", reference="step", n_controller=2, settings=1e-3)


@pytest.mark.parametrize("reference, tol", [("trajectory", "twin_two_mass_trajectory_abs"),
                                            ("step", "twin_two_mass_step_abs")])
def test_two_mass_converges_to_exact_simulator(two_mass, reference, tol):
    """Any Mechanism: the 4-state two-mass twin (friction through b = e_ωl/J_l, saturation,
    RK4 substeps from the stiffest slope) approaches the exact simulator as v, δ = 10 v shrink."""
    pq = dataclasses.replace(two_mass, sensor=Sensor(quantization=0.0))
    design = pq.design()
    Kd = hinfopt.discretize(design.K, pq.Ts)
    kd = [np.asarray(getattr(Kd, m), float) for m in "ABCD"]
    exact = simulate(pq, design, reference=reference, scenario="nominal")
    gaps = []
    for v in (1e-3, 1e-4, 1e-5):
        tw = twin_loop(pq, scenario="nominal", reference=reference, n_controller=kd[0].shape[0],
                       settings=TwinSettings(velocity_scale=v, saturation_scale=10 * v))
        assert tw.n_inputs == tw.n_outputs == 1 and pq.mechanism("nominal").n_states == 4
        gaps.append(np.max(np.abs(tw(*kd)["y"] - exact.theta)))
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < TOL[tol], gaps


def test_substeps_from_the_stiffest_slope(problem, two_mass):
    """h λ ≤ 2 with λ = ρ(A) + Σ |c·b| (F_s/v + b_v), and h ρ(A) ≤ 1/10 (second route: by hand)."""
    for p, scen in ((problem, "nominal"), (problem, "load"), (two_mass, "nominal")):
        mech = p.mechanism(scen)
        rho = np.max(np.abs(np.linalg.eigvals(mech.A)))
        lam = rho + sum(abs(s.velocity @ s.input) * max(s.law.static, s.law.coulomb) / 1e-3 for s in mech.surfaces)
        expect = max(2, int(np.ceil(p.Ts * lam / 2)), int(np.ceil(10 * p.Ts * rho)))
        assert twin_loop(p, scenario=scen, reference="step", n_controller=2).substeps == expect


# ----------------------------------------------------------------- 2-DOF controllers and feedforward

def _with_feedforward(tmp_path, extra='[feedforward]\ntype = "model"\nfriction = true\n'):
    """index_table with a [feedforward] table (model gains 1/k, T/k and the Coulomb level)."""
    from pathlib import Path

    src = Path(hinfopt.__file__).resolve().parent.parent / "problems" / "index_table.toml"
    path = tmp_path / "index_table_ff.toml"
    path.write_text(src.read_text() + "\n" + extra)
    return load_problem(path)


@pytest.fixture(scope="module")
def ff_problem(tmp_path_factory):
    return _with_feedforward(tmp_path_factory.mktemp("ff"))


def _linear(p):
    return dataclasses.replace(p, friction=CoulombViscous(coulomb=0.0), actuator=Actuator(saturation=1e6),
                               sensor=Sensor(quantization=0.0))


@pytest.mark.parametrize("delay", [False, True])
def test_feedforward_is_the_problems_signal(ff_problem, paper_kd, delay):
    """With friction and saturation: the twin's u minus the controller's own output (python-control's
    forced response of K_d to the twin's e) is Problem.feedforward_signal (k_v ṙ + k_a r̈ + k_c sgn ṙ at
    the mid-interval times), for the default gains and for gains passed in."""
    pb = dataclasses.replace(ff_problem, sampling=dataclasses.replace(ff_problem.sampling, computation_delay=delay))
    tw = twin_loop(pb, scenario="load", reference="trajectory", n_controller=2)
    assert tw.has_feedforward and tw.n_w == 1
    out = tw(*paper_kd)
    Kd = control.ss(*paper_kd, pb.Ts)
    uK = control.forced_response(Kd, tw.t, out["e"]).outputs
    uff = pb.feedforward_signal("trajectory", tw.t)[:, 0]
    assert np.max(np.abs(uff)) > 0.1 and ff_problem.feedforward_gains().coulomb[0] > 0
    np.testing.assert_allclose(out["u"] - uK, uff, rtol=0, atol=1e-12 * np.max(np.abs(out["u"])))
    g = pb.feedforward_gains()
    half = hinfopt.twin.pack_feedforward(0.5 * g.velocity, 0.0 * g.acceleration, g.coulomb)
    out2 = tw(*paper_kd, ff=half)
    uK2 = control.forced_response(Kd, tw.t, out2["e"]).outputs
    v = pb.reference("trajectory").derivative(tw.t + pb.Ts * (0.5 + delay), 1)
    np.testing.assert_allclose(out2["u"] - uK2, 0.5 * g.velocity[0, 0] * v + g.coulomb[0] * np.sign(v),
                               rtol=0, atol=1e-12 * np.max(np.abs(out2["u"])))


def test_feedforward_linear_limit(ff_problem, paper_kd):
    """No friction, saturation or quantization: y = T r + S G u_ff of the linear ZOH loop
    (python-control c2d, feedback), u_ff from Problem.feedforward_signal."""
    lin = _linear(ff_problem)
    tw = twin_loop(lin, scenario="nominal", reference="trajectory", n_controller=2)
    out = tw(*paper_kd)
    Kd = control.ss(*paper_kd, lin.Ts)
    Gz = control.c2d(lin.plant, lin.Ts, "zoh")
    uff = lin.feedforward_signal("trajectory", tw.t)[:, 0]
    y = (control.forced_response(control.feedback(Gz * Kd, 1), tw.t, tw.r).outputs
         + control.forced_response(control.feedback(Gz, Kd), tw.t, uff).outputs)
    assert np.max(np.abs(y - out["y"])) < TOL["twin_linear_abs"]
    off = twin_loop(lin, scenario="nominal", reference="trajectory", n_controller=2, feedforward=False)
    assert not off.has_feedforward
    # the feedforward cuts the tracking error of the linear loop (here by far)
    assert np.max(np.abs(out["e"])) < 0.2 * np.max(np.abs(off(*paper_kd)["e"]))


def _two_dof_parts(problem):
    """``(K_r, K_y, K)``: K_y the problem's design, K_r = K_y · 300/(s + 300), K = [K_r, −K_y] the
    joint continuous realization (inputs [r; y])."""
    Ky = problem.design().K
    Kr = Ky * control.ss(control.tf([300.0], [1.0, 300.0]))
    K = control.ss(sla.block_diag(np.asarray(Kr.A), np.asarray(Ky.A)),
                   sla.block_diag(np.asarray(Kr.B), np.asarray(Ky.B)),
                   np.hstack([np.asarray(Kr.C), -np.asarray(Ky.C)]), np.hstack([np.asarray(Kr.D), -np.asarray(Ky.D)]))
    return Kr, Ky, K


def _two_dof_kd(problem):
    """``(K_r, K_y, K_d)``: :func:`_two_dof_parts` with K discretized (Tustin at Ts)."""
    Kr, Ky, K = _two_dof_parts(problem)
    return Kr, Ky, hinfopt.discretize(K, problem.Ts)


def test_two_dof_linear_limit(problem):
    """w = [r; y]: y = (1 + G_z K_y)⁻¹ G_z K_r r of the linear ZOH loop (python-control), with K_r and
    K_y discretized on their own; and K_r = K_y gives the 1-DOF twin's run."""
    lin = _linear(problem)
    Kr, Ky, Kd = _two_dof_kd(lin)
    kd = [np.asarray(getattr(Kd, m), float) for m in "ABCD"]
    tw = twin_loop(lin, scenario="nominal", reference="trajectory", n_controller=kd[0].shape[0], two_dof=True)
    assert tw.n_w == 2 and not tw.has_feedforward
    out = tw(*kd)
    Gz = control.c2d(lin.plant, lin.Ts, "zoh")
    T = control.feedback(Gz, hinfopt.discretize(Ky, lin.Ts)) * hinfopt.discretize(Kr, lin.Ts)
    y = control.forced_response(T, tw.t, tw.r).outputs
    assert np.max(np.abs(y - out["y"])) < TOL["twin_linear_abs"]
    # K_r = K_y: [K_y, −K_y] [r; y] = K_y e, the 1-DOF loop (friction and saturation on)
    K1 = hinfopt.discretize(problem.design().K, problem.Ts)
    a, b, c, d = (np.asarray(getattr(K1, m), float) for m in "ABCD")
    one = twin_loop(problem, scenario="load", reference="trajectory", n_controller=2)(a, b, c, d)
    two = twin_loop(problem, scenario="load", reference="trajectory", n_controller=2,
                    two_dof=True)(a, np.hstack([b, -b]), c, np.hstack([d, -d]))
    np.testing.assert_allclose(two["y"], one["y"], rtol=0, atol=1e-12)


def test_sensitivity_with_feedforward_and_two_dof(ff_problem):
    """Forward sensitivities w.r.t. the packed 2-DOF controller and the feedforward gains == CasADi AD."""
    _, _, Kd = _two_dof_kd(ff_problem)
    kd = [np.asarray(getattr(Kd, m), float) for m in "ABCD"]
    tw = twin_loop(ff_problem, scenario="load", reference="trajectory", n_controller=kd[0].shape[0], two_dof=True)
    p0 = ca.vertcat(pack_controller(*(ca.DM(m) for m in kd)), ca.DM(tw.feedforward_gains))
    P = np.random.default_rng(2).standard_normal((p0.shape[0], 2))
    e, E = tw.sensitivity(2)(p0, P)
    pm = ca.MX.sym("p", p0.shape[0])
    k = kd[0].shape[0]
    ends = np.cumsum([0, k * k, 2 * k, k, 2])
    Ad, Bd = ca.reshape(pm[:ends[1]], k, k), ca.reshape(pm[ends[1]:ends[2]], k, 2)
    Cd, Dd = ca.reshape(pm[ends[2]:ends[3]], k, 1).T, ca.reshape(pm[ends[3]:ends[4]], 1, 2)
    e_sym = tw.function(Ad, Bd, Cd, Dd, pm[ends[4]:])[0]
    ref = np.array(ca.Function("j", [pm], [ca.jacobian(e_sym, pm)])(p0)) @ P
    np.testing.assert_array_equal(np.array(e).ravel(), tw(*kd)["e"])
    assert np.max(np.abs(np.array(E).T - ref)) < TOL["twin_sensitivity_rel"] * np.max(np.abs(ref))
    assert np.max(np.abs(ref[:, :])) > 0


def test_bad_feedforward_input(problem):
    with pytest.raises(TypeError, match="two_dof=1"):
        twin_loop(problem, scenario="nominal", reference="step", n_controller=2, two_dof=1)
    tw = twin_loop(problem, scenario="nominal", reference="step", n_controller=2)
    with pytest.raises(ValueError, match="no feedforward"):
        tw(*[np.zeros(s) for s in ((2, 2), (2, 1), (1, 2), (1, 1))], ff=np.zeros(3))


@dataclass(frozen=True)
class TwoDofStandIn:
    """The contract's 2-DOF design as the simulator and evaluate see it: ``K = [K_r, −K_y]`` (inputs
    ``[r; y]``), its parts, ``two_dof = True`` (and the numbers of the design rules)."""

    K: control.StateSpace
    K_r: control.StateSpace
    K_y: control.StateSpace
    eps: float = 0.53
    gamma_min: float = 1.4
    two_dof: bool = True


def two_dof_stand_in(problem) -> TwoDofStandIn:
    """The stand-in of :func:`_two_dof_parts`."""
    Kr, Ky, K = _two_dof_parts(problem)
    return TwoDofStandIn(K, Kr, Ky)


@pytest.mark.parametrize("two_dof", [False, True])
@pytest.mark.parametrize("scenario, reference", [("nominal", "trajectory"), ("load", "trajectory"), ("load", "step")])
def test_feedforward_and_two_dof_converge_to_exact_simulator(ff_problem, two_dof, scenario, reference):
    """With the problem's feedforward (model gains and Coulomb compensation), 1-DOF and 2-DOF: the twin
    approaches the exact simulator (which applies Problem.feedforward_signal itself) as v, δ = 10 v shrink."""
    pq = dataclasses.replace(ff_problem, sensor=Sensor(quantization=0.0))
    design = two_dof_stand_in(pq) if two_dof else pq.design()
    Kd = hinfopt.discretize(design.K, pq.Ts)
    kd = [np.asarray(getattr(Kd, m), float) for m in "ABCD"]
    exact = simulate(pq, design, reference=reference, scenario=scenario)
    assert exact.uff is not None
    gaps = []
    for v in (1e-2, 1e-3, 1e-4, 1e-5):
        tw = twin_loop(pq, scenario=scenario, reference=reference, n_controller=kd[0].shape[0], two_dof=two_dof,
                       settings=TwinSettings(velocity_scale=v, saturation_scale=10 * v))
        gaps.append(np.max(np.abs(tw(*kd)["y"] - exact.theta)))
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < TOL["twin_exact_" + ("step" if reference == "step" else "trajectory") + "_abs"], gaps


def test_builtin_two_dof_design_converges_to_exact_simulator():
    """index_table_2dof: hinfopt.twodof's design (K = [K_r, −K_y], 4 states) with the model
    feedforward, twin (w = [r; y]) vs exact simulator as v, δ = 10 v shrink, quantization off."""
    p = load_problem("index_table_2dof")
    pq = dataclasses.replace(p, sensor=Sensor(quantization=0.0))
    design = pq.design()
    Kd = hinfopt.discretize(design.K, pq.Ts)
    kd = [np.asarray(getattr(Kd, m), float) for m in "ABCD"]
    exact = simulate(pq, design, reference="trajectory", scenario="load")
    gaps = []
    for v in (1e-3, 1e-4, 1e-5):
        tw = twin_loop(pq, scenario="load", reference="trajectory", n_controller=kd[0].shape[0], two_dof=True,
                       settings=TwinSettings(velocity_scale=v, saturation_scale=10 * v))
        assert tw.has_feedforward
        gaps.append(np.max(np.abs(tw(*kd)["y"] - exact.theta)))
    assert all(b < a for a, b in zip(gaps, gaps[1:])), gaps
    assert gaps[-1] < TOL["twin_exact_trajectory_abs"], gaps
