"""hinfopt.evaluation: the exact-simulator evaluation, the sampled-loop margins, to_dict."""

import dataclasses
import json
import math
import warnings

import control
import numpy as np
import pytest

from hinfopt.evaluation import (loop_margins, objective_terms, sampled_loop,
                                zoh_plant)
from hinfopt.problems import load_problem
from hinfopt.simulation import simulate
from tolerances import TOL


@pytest.fixture(scope="module")
def problem():
    return load_problem("index_table")


@pytest.fixture(scope="module")
def evaluation(problem):
    return problem.evaluate(problem.design())


@pytest.mark.parametrize("delay", [False, True])
def test_zoh_plant_is_c2d(problem, delay):
    """Second route: python-control's c2d (and a z⁻¹ in series for the computation delay)."""
    pb = dataclasses.replace(problem, sampling=dataclasses.replace(problem.sampling, computation_delay=delay))
    for s in ("nominal", "load"):
        ref = control.c2d(pb.plant_for(s), pb.Ts, "zoh")
        if delay:
            ref = control.series(control.ss(control.tf([1.0], [1.0, 0.0], pb.Ts)), ref)
        z = np.exp(1j * np.array([1.0, 30.0, 300.0, 1500.0]) * pb.Ts)
        ours = zoh_plant(pb, s)
        np.testing.assert_allclose([complex(ours(zi)) for zi in z], [complex(ref(zi)) for zi in z], rtol=1e-12)


@pytest.mark.parametrize("point", [(70.0, 105.0, 0.53), (464.35, 248.45, 0.3), (300.0, 200.0, 0.4)])
def test_margins_equal_python_control(problem, point):
    """Phase margin by root finding == python-control's stability_margins (frd route, and the
    default polynomial route); spectral radius == closed-loop poles of control.feedback."""
    kp, wz, eps = point
    design = problem.design(eps, kp=kp, wz=wz)
    for s in problem.tuning.scenarios:
        Kd, Gd = sampled_loop(problem, design, s)
        m = loop_margins(Kd, Gd)
        _, pm_frd, _, _, wc_frd, _ = control.stability_margins(Gd * Kd, method="frd")
        with warnings.catch_warnings():       # python-control may fall back to frd itself
            warnings.simplefilter("ignore", UserWarning)
            _, pm_best, *_ = control.stability_margins(Gd * Kd)
        assert abs(m.phase_margin_deg - pm_frd) < TOL["pm_routes_abs_deg"]
        assert abs(m.phase_margin_deg - pm_best) < TOL["pm_routes_abs_deg"]
        assert m.crossover == pytest.approx(wc_frd, rel=1e-6)
        rho = np.max(np.abs(control.feedback(Gd * Kd, 1).poles()))
        assert abs(m.spectral_radius - rho) < 1e-12


def test_mimo_loop_at_a_time_on_a_decoupled_plant(problem):
    """A diagonal 2×2 loop: broken at input j with the other loop closed, L_j is the SISO loop
    of axis j (second route: the SISO margins of each axis); the worst axis is reported."""
    d1, d2 = problem.design(0.53), problem.design(0.4, kp=300.0, wz=200.0)
    (K1, G1), (K2, G2) = sampled_loop(problem, d1, "nominal"), sampled_loop(problem, d2, "load")
    Kd = control.append(K1, K2)
    Gd = control.append(G1, G2)
    m = loop_margins(Kd, Gd)
    siso = [loop_margins(K1, G1), loop_margins(K2, G2)]
    worst = min(range(2), key=lambda j: siso[j].phase_margin_deg)
    assert m.channel == worst
    assert abs(m.phase_margin_deg - siso[worst].phase_margin_deg) < 1e-9
    assert m.spectral_radius == pytest.approx(max(x.spectral_radius for x in siso), rel=1e-12)


def test_mimo_coupled_loop_closed_when_others_closed():
    """Coupled 2×2 loop: L_1 with loop 2 closed equals the scalar formula
    L_1 = L11 − L12 L21/(1 + L22) evaluated from python-control's frequency responses."""
    Ts = 0.01
    G = control.c2d(control.ss([[-1.0, 0.2], [0.3, -2.0]], np.eye(2), [[1.0, 0.5], [0.0, 1.0]], 0), Ts)
    K = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), [[8.0, 0.0], [0.0, 5.0]], Ts)
    m = loop_margins(K, G)
    L = K * G
    z = np.exp(1j * m.crossover * Ts)
    Lz = L(z)
    Lj = {0: Lz[0, 0] - Lz[0, 1] * Lz[1, 0] / (1 + Lz[1, 1]), 1: Lz[1, 1] - Lz[1, 0] * Lz[0, 1] / (1 + Lz[0, 0])}
    lj = Lj[m.channel]
    assert abs(abs(lj) - 1.0) < 1e-9
    assert abs(math.degrees(math.atan2(-lj.imag, -lj.real)) - m.phase_margin_deg) < 1e-7


def test_integrated_errors_second_route(problem, evaluation):
    """iae, ise == the rectangle rule on simulate()'s error, by hand."""
    run = simulate(problem, problem.design(), reference="trajectory", scenario="load")
    m = evaluation.metrics["load"]["trajectory"]
    assert m["iae"] == pytest.approx(problem.Ts * np.sum(np.abs(run.e)), rel=1e-14)
    assert m["ise"] == pytest.approx(problem.Ts * np.sum(run.e ** 2), rel=1e-14)


def test_objective_terms_weighted_sum(problem, evaluation):
    """A weighted sum of terms, each the worst over the scenarios (second route: the metrics)."""
    from hinfopt.problems import ObjectiveTerm

    terms = (ObjectiveTerm("iae", "trajectory", 2.0), ObjectiveTerm("overshoot", "step", 0.5))
    p = dataclasses.replace(problem, tuning=dataclasses.replace(problem.tuning, objective_terms=terms))
    assert [t.metric for t in objective_terms(p)] == ["iae", "overshoot"]
    ev = p.evaluate(p.design())
    scen = p.tuning.scenarios
    expect = (2.0 * max(evaluation.metrics[s]["trajectory"]["iae"] for s in scen)
              + 0.5 * max(evaluation.metrics[s]["step"]["overshoot"] for s in scen))
    assert ev.objective == pytest.approx(expect, rel=1e-14)
    bad = dataclasses.replace(problem.tuning, objective_terms=(ObjectiveTerm("nope", "step", 1.0),))
    with pytest.raises(ValueError, match="metric='nope'"):
        objective_terms(dataclasses.replace(problem, tuning=bad))


def test_to_dict_is_json(evaluation):
    d = json.loads(json.dumps(evaluation.to_dict(), allow_nan=False))
    assert d["objective"] == evaluation.objective and d["specs_met"] is evaluation.specs_met
    assert d["metrics"]["load"]["loop"]["spectral_radius"] == evaluation.metrics["load"]["loop"]["spectral_radius"]
    assert len(d["checks"]) == len(evaluation.checks) and d["errors"] == []
    inf = dataclasses.replace(evaluation, objective=math.inf)
    assert json.loads(json.dumps(inf.to_dict(), allow_nan=False))["objective"] is None


# ----------------------------------------------------------------- 2-DOF designs and feedforward

@pytest.fixture(scope="module")
def ff_problem(tmp_path_factory):
    from test_twin import _with_feedforward

    return _with_feedforward(tmp_path_factory.mktemp("ff_eval"))


def test_two_dof_design_with_feedforward(ff_problem):
    """A 2-DOF design (inputs [r; y], K = [K_r, −K_y]) on a problem with [feedforward]: every run's
    metrics are simulate()'s (second route: simulate directly, which applies the problem's
    feedforward); the loop rows are those of the feedback part K_y (loop_margins of its Tustin
    discretization, python-control's stability_margins); the pole rule sees the whole K."""
    from test_twin import two_dof_stand_in

    from hinfopt.discrete import discretize
    from hinfopt.evaluation import evaluate, feedback_controller, is_two_dof

    d2 = two_dof_stand_in(ff_problem)
    assert is_two_dof(d2) and feedback_controller(d2) is d2.K_y
    assert not is_two_dof(ff_problem.design())
    ev = evaluate(ff_problem, d2)
    for s in ff_problem.tuning.scenarios:
        for r in ff_problem.tuning.references:
            run = simulate(ff_problem, d2, reference=r, scenario=s)
            assert run.uff is not None
            for k, v in run.metrics.items():
                assert ev.metrics[s][r][k] == v, (s, r, k)
        Kd, Gd = sampled_loop(ff_problem, d2, s)
        ref = loop_margins(discretize(d2.K_y, ff_problem.Ts), zoh_plant(ff_problem, s))
        assert ev.metrics[s]["loop"]["discrete_phase_margin_deg"] == ref.phase_margin_deg
        _, pm, *_ = control.stability_margins(Gd * Kd, method="frd")
        assert abs(ev.metrics[s]["loop"]["discrete_phase_margin_deg"] - pm) < TOL["pm_routes_abs_deg"]
    rule = {c.name: c for c in ev.checks if c.scenario == "all"}
    assert rule["pole_nyquist_fraction"].value == pytest.approx(
        np.max(np.abs(np.linalg.eigvals(np.asarray(d2.K.A)))), rel=1e-12)
    assert rule["eps_max_fraction"].value == d2.eps
    assert rule["eps_max_fraction"].limit == pytest.approx(ff_problem.tuning.eps_max_fraction / d2.gamma_min)
    # the feedforward is in the objective: without it (simulate(..., feedforward=False)) the error is larger
    off = max(simulate(ff_problem, d2, reference="trajectory", scenario=s, feedforward=False).metrics["max_abs_error"]
              for s in ff_problem.tuning.scenarios)
    assert ev.objective < off


def test_builtin_two_dof_problem():
    """index_table_2dof (hinfopt.twodof.ncfsyn_2dof design, model feedforward): the runs are
    simulate()'s, the loop rows are K_y's (python-control's stability_margins of the Tustin K_y with
    the ZOH plant), the eps rule uses 1/gamma_min of the 2-DOF plant and the pole rule the fastest
    pole of K (a second route: numpy eigenvalues)."""
    from hinfopt.evaluation import evaluate, is_two_dof
    from hinfopt.twodof import TwoDofDesign

    p = load_problem("index_table_2dof")
    d = p.design()
    assert isinstance(d, TwoDofDesign) and is_two_dof(d) and p.feedforward is not None
    ev = evaluate(p, d)
    for s in p.tuning.scenarios:
        for r in p.tuning.references:
            assert dict(ev.metrics[s][r]) == pytest.approx(
                {**simulate(p, d, reference=r, scenario=s).metrics, "iae": ev.metrics[s][r]["iae"],
                 "ise": ev.metrics[s][r]["ise"]}, rel=0, abs=0)
        Kd, Gd = sampled_loop(p, d, s)
        _, pm, *_ = control.stability_margins(Gd * Kd, method="frd")
        assert abs(ev.metrics[s]["loop"]["discrete_phase_margin_deg"] - pm) < TOL["pm_routes_abs_deg"]
    rule = {c.name: c for c in ev.checks if c.scenario == "all"}
    assert rule["eps_max_fraction"].limit == pytest.approx(p.tuning.eps_max_fraction * d.eps_max, rel=1e-15)
    assert rule["pole_nyquist_fraction"].value == pytest.approx(
        max(np.max(np.abs(np.linalg.eigvals(np.asarray(M.A)))) for M in (d.K, d.K_y)), rel=1e-12)
    json.dumps(ev.to_dict(), allow_nan=False)
