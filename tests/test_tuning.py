"""hinfopt.tuning.tune on the built-in problem, validated on the exact simulator (issue 5)."""

import dataclasses
import math

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.evaluation import evaluate, sampled_loop
from hinfopt.problems import load_problem
from hinfopt.simulation import simulate
from hinfopt.tuning import TuneResult, tune, tuning_nlp
from tolerances import TOL


@pytest.fixture(scope="module")
def problem():
    return load_problem("index_table")


@pytest.fixture(scope="module")
def result(problem):
    return tune(problem, progress=False)


def test_builtin_problem_tunes(problem, result):
    assert isinstance(result, TuneResult)
    assert result.success, result.message
    assert result.specs_met and result.validation.specs_met
    assert result.objective < result.baseline_objective
    assert result.eps >= problem.tuning.lower["eps"] - 1e-9          # eps >= 0.3 in the built-in file
    assert result.grad_check_error < TOL["tune_grad_check"]
    assert isinstance(result.design, hinfopt.NcfDesign)
    assert result.design.eps == pytest.approx(result.eps, rel=1e-12)
    # the design really is ncfsyn's at the reported weights
    assert result.design.gamma_min == pytest.approx(
        hinfopt.ncfsyn(problem.plant, hinfopt.LeadWeight(kp=result.kp, wz=result.wz).tf(),
                       eps=result.eps).gamma_min, rel=1e-12)


def test_objective_is_the_exact_simulators(problem, result):
    """Second route to both objectives: simulate() directly, max over the tuning scenarios."""
    for design, value in ((result.design, result.objective), (problem.design(), result.baseline_objective)):
        direct = max(simulate(problem, design, reference="trajectory", scenario=s).metrics["max_abs_error"]
                     for s in problem.tuning.scenarios)
        assert value == direct


def test_sampled_loop_stable_with_margins(problem, result):
    """Independent checks at the tuned point: closed-loop poles of the ZOH loop (numpy),
    phase margin (python-control), fastest controller pole vs Nyquist, eps vs eps_max."""
    tun = problem.tuning
    for s in tun.scenarios:
        Kd, Gd = sampled_loop(problem, result.design, s)
        cl = control.feedback(Gd * Kd, 1)
        assert np.max(np.abs(cl.poles())) < 1.0
        _, pm, *_ = control.stability_margins(Gd * Kd, method="frd")
        assert pm >= tun.min_discrete_phase_margin_deg - 1e-6
    fastest = np.max(np.abs(np.linalg.eigvals(np.asarray(result.design.K_inf.A, float))))
    assert fastest <= tun.pole_nyquist_fraction * math.pi / problem.Ts * (1 + 1e-6)
    assert result.eps <= tun.eps_max_fraction * result.design.eps_max * (1 + 1e-9)
    # the tuner is limited by sampling, not by eps: some sampled-data row is active
    assert {"pole_nyquist_fraction", "min_discrete_phase_margin_deg"} & set(result.binding)


def test_phase_margin_two_routes(problem, result):
    """CasADi crossover + IFT step (the NLP's row) == python-control's stability_margins."""
    nlp = tuning_nlp(problem)
    aux = nlp.aux(result.values, result.eps)
    for s in problem.tuning.scenarios:
        Kd, Gd = sampled_loop(problem, result.design, s)
        _, pm, *_ = control.stability_margins(Gd * Kd, method="frd")
        assert abs(math.degrees(aux[f"phase_margin_rad:{s}"]) - pm) < TOL["pm_routes_abs_deg"]
        rho = np.max(np.abs(control.feedback(Gd * Kd, 1).poles()))
        assert abs(aux[f"spectral_radius:{s}"] - rho) < 1e-9


def test_rows_jacobian_matches_finite_differences(problem):
    """The one-pass Jacobian of every row (design-stage AD, twin forward sensitivities, chain
    rule) vs central differences of the value-only graph, per constraint group, at a point
    away from the start (h = 1e-5 in the scaled variables: FD error ~2e-6 measured, from
    the step rows whose tiny late-time errors are at rounding level)."""
    nlp = tuning_nlp(problem)
    z = nlp.tighten(nlp.encode({"kp": 300.0, "wz": 200.0}, 0.4))
    J = nlp.full_fun(z)[1].full()
    h = 1e-5
    Jfd = np.column_stack([(nlp.rows(z + h * d) - nlp.rows(z - h * d)) / (2 * h) for d in np.eye(z.size)])
    for grp in nlp.groups:
        scale = np.max(np.abs(J[grp.rows]))
        assert scale > 0, grp
        assert np.max(np.abs(J[grp.rows] - Jfd[grp.rows])) < TOL["tune_grad_check"] * scale, grp


def test_screening_is_exact(problem, result, monkeypatch):
    """Every row of the full NLP holds at the tuned point, not only IPOPT's working set; a
    working set without neighbourhoods (only the local minima of the slack) misses the
    shifted peaks, needs a second round and reaches the same optimum (to IPOPT's tol)."""
    nlp = tuning_nlp(problem)
    z = nlp.tighten(nlp.encode(result.values, result.eps))
    g = nlp.rows(z)
    assert np.all(g <= nlp.ubg + 1e-6) and np.all(g >= nlp.lbg - 1e-6)
    assert result.working_set[0] < nlp.ubg.size / 10 and result.n_rows == nlp.ubg.size
    monkeypatch.setattr("hinfopt.tuning._SCREEN_WINDOW", 0)
    narrow = tune(problem, progress=False)
    assert narrow.success, narrow.message
    assert len(narrow.working_set) >= 2 and narrow.working_set[0] < result.working_set[0]
    assert len(narrow.history) == narrow.iterations + 1
    assert narrow.twin_objective == pytest.approx(result.twin_objective, rel=1e-5)


def test_history_and_table(problem, result):
    assert len(result.history) == result.iterations + 1          # iteration 0 is the start point
    assert result.history[0].values == {"kp": 70.0, "wz": 105.0} and result.history[0].eps == 0.53
    assert result.history[-1].violation < 1e-6
    text = result.table()
    for s in problem.tuning.scenarios:
        assert s in text
    for metric in ("max_abs_error", "settling_time", "overshoot", "steady_state_error",
                   "limit_cycle_amplitude", "discrete_phase_margin_deg"):
        assert metric in text
    assert "TuneResult(success=True" in repr(result)
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.kp = 1.0


def test_evaluate_checks_are_the_simulated_metrics(problem):
    ev = problem.evaluate(problem.design())
    for c in ev.checks:
        if c.reference is not None:
            assert c.value == ev.metrics[c.scenario][c.reference][
                {"trajectory_max_error": "max_abs_error", "step_settling_time": "settling_time",
                 "step_overshoot": "overshoot", "steady_state_error": "steady_state_error",
                 "limit_cycle_amplitude": "limit_cycle_amplitude"}[c.name]]
        assert c.met == (c.value <= c.limit if c.upper else c.value >= c.limit)
    assert ev.specs_met == all(c.met for c in ev.checks)
    assert (ev.violation == 0.0) if ev.specs_met else (ev.violation > 0.0)


def test_settling_uses_the_scenarios_band(problem):
    """[specs.overrides.spring_high].settling_band = 0.02 rad: settling is the last entry into
    that band, recomputed here by hand from the exact run's error."""
    band = problem.specs.limits("spring_high")["settling_band"]
    ev = evaluate(problem, problem.design(), scenarios=["spring_high"], references=["step"])
    run = simulate(problem, problem.design(), reference="step", scenario="spring_high")
    outside = np.nonzero(np.abs(run.e) > band)[0]
    assert ev.metrics["spring_high"]["step"]["settling_time"] == run.t[outside[-1] + 1]


def test_infeasible_spec_names_the_binding_spec(problem):
    """A 0.1 mrad tracking error on the quintic is out of reach (the paper's loop: 31.6 mrad)."""
    hard = dataclasses.replace(problem, specs=dataclasses.replace(problem.specs, trajectory_max_error=1e-4))
    res = tune(hard, scenarios=["nominal"], max_iter=25, progress=False)
    assert not res.success
    assert not res.specs_met
    assert "trajectory_max_error" in res.message
    assert res.binding[0] == "trajectory_max_error"                        # the most violated


def test_progress_prints_iterations(problem, capsys):
    res = tune(problem, scenarios=["nominal"], max_iter=2, progress=True)
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:3] == ["iter", "objective", "violation"]
    assert len(out) >= 3 and out[1].split()[0] == "0"
    assert not res.success and "Maximum_Iterations_Exceeded" in res.message


def test_bad_input(problem):
    with pytest.raises(ValueError, match="max_iter=0"):
        tune(problem, max_iter=0)
    with pytest.raises(TypeError, match="progress"):
        tune(problem, progress="yes")
    with pytest.raises(ValueError, match=r"x0\['kp'\]=5000"):
        tune(problem, x0={"kp": 5000.0, "wz": 105.0, "eps": 0.53})
    with pytest.raises(ValueError, match="no \\[tuning\\] section"):
        tune(dataclasses.replace(problem, tuning=None))
    with pytest.raises(ValueError, match="scenario='nope'"):
        tune(problem, scenarios=["nope"])
