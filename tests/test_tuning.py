"""hinfopt.tuning.tune on the built-in problem, validated on the exact simulator."""

import dataclasses
import math

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.evaluation import evaluate, sampled_loop
from hinfopt.problems import load_problem
from hinfopt.simulation import simulate
import json

from hinfopt.tuning import TuneResult, TuneSettings, tune, tuning_nlp
from tolerances import TOL


@pytest.fixture(scope="module")
def problem():
    return load_problem("index_table")


@pytest.fixture(scope="module")
def result(problem):
    return tune(problem)


def test_builtin_problem_tunes(problem, result):
    assert isinstance(result, TuneResult)
    assert result.success, result.message
    assert result.specs_met and result.validation.specs_met
    assert result.objective < result.baseline_objective
    assert result.eps >= problem.tuning.lower["eps"] - 1e-9          # eps >= 0.3 in the built-in file
    assert result.grad_check_error < TOL["tune_grad_check"]
    assert isinstance(result.design, hinfopt.NcfDesign)
    # regression: the README's tuned point (kp 464, wz 248, eps 0.30, 0.009763 rad), to IPOPT's tol
    assert (result.kp, result.wz, result.eps) == pytest.approx((464.35, 248.45, 0.30), rel=1e-3)
    assert result.objective == pytest.approx(0.009763, rel=1e-3)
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
    aux = nlp.aux(result.params)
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
    z = nlp.tighten(nlp.encode({"W1.kp": 300.0, "W1.wz": 200.0, "eps": 0.4}))
    J = nlp.full_fun(z)[1].full()
    h = 1e-5
    Jfd = np.column_stack([(nlp.rows(z + h * d) - nlp.rows(z - h * d)) / (2 * h) for d in np.eye(z.size)])
    for grp in nlp.groups:
        scale = np.max(np.abs(J[grp.rows]))
        assert scale > 0, grp
        assert np.max(np.abs(J[grp.rows] - Jfd[grp.rows])) < TOL["tune_grad_check"] * scale, grp


def test_screening_is_exact(problem, result):
    """Every row of the full NLP holds at the tuned point, not only IPOPT's working set; a
    working set without neighbourhoods (only the local minima of the slack) misses the
    shifted peaks, needs a second round and reaches the same optimum (to IPOPT's tol)."""
    nlp = tuning_nlp(problem)
    z = nlp.tighten(nlp.encode(result.params))
    g = nlp.rows(z)
    assert np.all(g <= nlp.ubg + 1e-6) and np.all(g >= nlp.lbg - 1e-6)
    assert result.working_set[0] < nlp.ubg.size / 10 and result.n_rows == nlp.ubg.size
    narrow = tune(problem, settings=TuneSettings(screen_window=0))
    assert narrow.success, narrow.message
    assert len(narrow.working_set) >= 2 and narrow.working_set[0] < result.working_set[0]
    assert len(narrow.history) == narrow.iterations + 1
    assert narrow.twin_objective == pytest.approx(result.twin_objective, rel=1e-5)


def test_history_and_table(problem, result):
    assert len(result.history) == result.iterations + 1          # iteration 0 is the start point
    assert result.history[0].params == {"W1.kp": 70.0, "W1.wz": 105.0, "eps": 0.53}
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
    res = tune(hard, scenarios=["nominal"], settings=TuneSettings(max_iter=25))
    assert not res.success
    assert not res.specs_met
    assert "trajectory_max_error" in res.message
    assert res.binding[0] == "trajectory_max_error"                        # the most violated


def test_progress_prints_iterations(problem, capfd):
    """progress=True: one line per iteration on stderr, nothing on stdout (IPOPT silent, checked
    at the file-descriptor level: IPOPT writes from C)."""
    res = tune(problem, scenarios=["nominal"], max_iter=2, progress=True)
    cap = capfd.readouterr()
    assert cap.out == ""
    err = cap.err.splitlines()
    assert err[0].split()[:3] == ["iter", "objective", "violation"]
    assert len(err) >= 3 and err[1].split()[0] == "0"
    assert not res.success and "Maximum_Iterations_Exceeded" in res.message


def test_progress_callable_and_silence(problem, capfd):
    """A callable gets every TuneIteration (the history); nothing is printed, not even by IPOPT."""
    seen = []
    res = tune(problem, scenarios=["nominal"], settings=TuneSettings(max_iter=3), progress=seen.append)
    assert tuple(seen) == res.history and seen[0].iteration == 0
    cap = capfd.readouterr()
    assert cap.out == "" and cap.err == ""


def test_to_dict_is_json(problem, result):
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["params"] == pytest.approx(dict(result.params))
    assert d["validation"]["objective"] == result.objective
    assert d["design"]["K"]["A"] == np.asarray(result.design.K.A).tolist()
    assert d["settings"]["max_iter"] == 100 and len(d["history"]) == len(result.history)


def test_fixed_variable_stays(problem):
    """Tuning only W1.kp and eps: wz stays at the problem's 105 and the result is no worse
    than the start; the tuned kp is the design's (ncfsyn at the reported point)."""
    res = tune(problem, variables=["W1.kp", "eps"], scenarios=["nominal"])
    assert set(res.params) == {"W1.kp", "eps"} and res.wz == 105.0
    assert res.success, res.message
    assert res.objective < res.baseline_objective
    ref = hinfopt.ncfsyn(problem.plant, hinfopt.LeadWeight(kp=res.kp, wz=105.0).tf(), eps=res.eps)
    assert res.design.gamma_min == pytest.approx(ref.gamma_min, rel=1e-12)


def test_bad_input(problem):
    with pytest.raises(ValueError, match="max_iter=0"):
        tune(problem, max_iter=0)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="tol="):
            TuneSettings(tol=bad)
    with pytest.raises(TypeError, match="load_problem"):
        tune(42)
    with pytest.raises(TypeError, match="settings"):
        tune(problem, settings={"max_iter": 3})
    with pytest.raises(TypeError, match="ipopt_options"):
        TuneSettings(ipopt_options={1: 2})
    with pytest.raises(ValueError, match="'W1.nope'"):
        tune(problem, variables=["W1.nope"])
    with pytest.raises(ValueError, match="objective='x' is not supported"):
        tune(dataclasses.replace(problem, tuning=dataclasses.replace(problem.tuning, objective="x")))


def test_problem_by_name(problem):
    """A built-in name is loaded (hinfopt.load_problem): the same NLP as from the Problem."""
    a, b = tuning_nlp("index_table"), tuning_nlp(problem)
    assert a.names == b.names == ("W1.kp", "W1.wz", "eps")
    np.testing.assert_array_equal(a.rows(a.z0), b.rows(b.z0))
    with pytest.raises(TypeError, match="progress"):
        tune(problem, progress="yes")
    with pytest.raises(ValueError, match=r"x0\['kp'\]=5000"):
        tune(problem, x0={"kp": 5000.0, "wz": 105.0, "eps": 0.53})
    with pytest.raises(ValueError, match="no \\[tuning\\] section"):
        tune(dataclasses.replace(problem, tuning=None))
    with pytest.raises(ValueError, match="scenario='nope'"):
        tune(problem, scenarios=["nope"])


def _rows_jacobian_error(nlp, z, h=1e-5):
    """Per constraint group: max |J − J_FD| / max |J| of the one-pass Jacobian vs central differences."""
    J = nlp.full_fun(z)[1].full()
    Jfd = np.column_stack([(nlp.rows(z + h * d) - nlp.rows(z - h * d)) / (2 * h) for d in np.eye(z.size)])
    out = {}
    for grp in nlp.groups:
        scale = np.max(np.abs(J[grp.rows]))
        if scale > 0:
            key = (grp.name, grp.scenario, grp.reference)
            out[key] = max(out.get(key, 0.0), float(np.max(np.abs(J[grp.rows] - Jfd[grp.rows])) / scale))
    return out


def test_weighted_objective_terms(problem):
    """A weighted sum of an integrated and a sample-wise metric (ise on the trajectory, overshoot on
    the step): tuned through the twin, better than the start on the exact simulator, the twin's
    objective close to the exact one, rows' Jacobian vs finite differences."""
    from hinfopt.problems import ObjectiveTerm

    terms = (ObjectiveTerm("ise", "trajectory", 1.0), ObjectiveTerm("overshoot", "step", 1e-3))
    p = dataclasses.replace(problem, tuning=dataclasses.replace(problem.tuning, objective_terms=terms))
    res = tune(p, scenarios=["nominal"])
    assert res.success, res.message
    assert res.objective < res.baseline_objective
    m = res.validation.metrics["nominal"]
    assert res.objective == pytest.approx(m["trajectory"]["ise"] + 1e-3 * m["step"]["overshoot"], rel=1e-14)
    assert res.twin_objective == pytest.approx(res.objective, rel=0.05)
    nlp = tuning_nlp(p, scenarios=["nominal"])
    errs = _rows_jacobian_error(nlp, nlp.tighten(nlp.encode(res.params)))
    assert max(errs.values()) < TOL["tune_grad_check"], errs


def test_mimo_nlp():
    """xy_table (2×2, diagonal lead weights): the NLP's loop-at-a-time phase margins and spectral
    radius equal hinfopt.evaluation.loop_margins / numpy's closed-loop poles, and its one-pass
    Jacobian (MIMO twin sensitivities, chain rule) matches central differences."""
    p = load_problem("xy_table")
    nlp = tuning_nlp(p, scenarios=["nominal"])
    aux = nlp.aux(nlp.decode(nlp.z0))
    design = p.design()
    Kd, Gd = sampled_loop(p, design, "nominal")
    from hinfopt.evaluation import loop_margins

    lm = loop_margins(Kd, Gd)
    pms = [math.degrees(aux[f"phase_margin_rad:nominal:u{j}"]) for j in (1, 2)]
    assert abs(min(pms) - lm.phase_margin_deg) < TOL["pm_routes_abs_deg"]
    rho = np.max(np.abs(control.feedback(Gd * Kd, np.eye(2)).poles()))
    assert abs(aux["spectral_radius:nominal"] - rho) < 1e-9
    errs = _rows_jacobian_error(nlp, nlp.tighten(nlp.encode({**nlp.decode(nlp.z0), "W1.axis2.kp": 90.0})))
    assert max(errs.values()) < TOL["tune_grad_check"], errs


def _check_tuned(p, res):
    """success, specs, better than the start on the exact simulator, gradients, and the sampled loop
    of every scenario stable by numpy's closed-loop poles (second route to the spectral radius)."""
    assert res.success, res.message
    assert res.specs_met and res.validation.specs_met and not res.validation.errors
    assert res.objective < res.baseline_objective
    assert res.grad_check_error < TOL["tune_grad_check"]
    for s in p.tuning.scenarios:
        Kd, Gd = sampled_loop(p, res.design, s)
        p_out = Gd.noutputs
        assert np.max(np.abs(control.feedback(Gd * Kd, np.eye(p_out)).poles())) < 1.0


def test_xy_table_tunes():
    """MIMO (2×2 coupled axes, diagonal lead weights, a weighted objective of max error and iae)."""
    p = load_problem("xy_table")
    res = tune(p)
    _check_tuned(p, res)
    assert set(res.params) == set(p.tuning.variables)
    json.dumps(res.to_dict(), allow_nan=False)


def test_two_mass_tunes():
    """two_mass (4 states, load-side encoder, lead × notch weight, friction on motor and load): IPOPT
    converges (the phase-margin row follows the first crossing and the loop-gain peak above it is
    held below 1, so no crossing appears at the resonance); at the tuned point every scenario's
    sampled loop has exactly one gain crossing (second route: python-control's frequency response
    on a dense grid) and the resonance peak row is active."""
    p = load_problem("two_mass")
    start = p.evaluate(p.design())
    assert not start.errors, start.errors
    res = tune(p)
    assert res.specs_met and res.objective < res.baseline_objective, res.message
    _check_tuned(p, res)
    assert "loop_gain_peak" in res.binding
    w = np.geomspace(1e-2, 0.999 * math.pi / p.Ts, 200001)
    for s in p.tuning.scenarios:
        Kd, Gd = sampled_loop(p, res.design, s)
        mag = np.abs((Gd * Kd)(np.exp(1j * w * p.Ts)))
        assert np.count_nonzero(np.diff(np.sign(np.log(mag)))) == 1, s


def test_loop_gain_peak_two_routes():
    """The NLP's loop-gain peak above the crossover (held maximum of |L|) == the maximum of
    python-control's |L| on a dense grid above the crossover, at a point where the soft-shaft
    resonance peak is above 1 (the worst-crossing margin is then -75 deg)."""
    p = load_problem("two_mass")
    nlp = tuning_nlp(p, scenarios=["soft_shaft"])
    point = {"W1.lead.kp": 28.0, "W1.lead.wz": 18.03, "eps": 0.4478}
    aux = nlp.aux(point)
    Kd, Gd = sampled_loop(p, p.design_with(point), "soft_shaft")
    from hinfopt.evaluation import loop_margins

    assert loop_margins(Kd, Gd).phase_margin_deg < -70.0
    w = np.geomspace(1.0, 0.999 * math.pi / p.Ts, 400001)
    mag = np.abs((Gd * Kd)(np.exp(1j * w * p.Ts)))
    first = int(np.argmax(mag < 1.0))
    peak = np.max(mag[first:])
    assert peak > 1.0
    assert aux["loop_gain_peak:soft_shaft"] == pytest.approx(peak, rel=1e-6)
    # the row's margin is that of the first crossing: python-control's |L| = 1 solved by brentq there
    import scipy.optimize as sopt

    L = lambda x: complex((Gd * Kd)(np.exp(1j * x * p.Ts)))
    wc = sopt.brentq(lambda x: abs(L(x)) - 1.0, w[first - 1], w[first], xtol=1e-13)
    pm = math.degrees(math.atan2(-L(wc).imag, -L(wc).real))
    assert abs(math.degrees(aux["phase_margin_rad:soft_shaft"]) - pm) < TOL["pm_routes_abs_deg"]


def test_two_mass_nlp_with_output_weight(tmp_path):
    """A two-mass problem with W1 = lead and an output weight W2 = lowpass, all four tuned
    ("W1.kp", "W1.wz", "W2.wp", "eps"): the differentiable synthesis at the start equals
    ncfsyn's (Problem.design_with), and the rows' one-pass Jacobian matches central differences."""
    from plants import TWO_MASS_LOAD_TOML as TWO_MASS

    path = tmp_path / "two_mass_load.toml"
    path.write_text(TWO_MASS)
    p = load_problem(path)
    nlp = tuning_nlp(p, scenarios=["nominal"])
    assert nlp.names == ("W1.kp", "W1.wz", "W2.wp", "eps")
    aux = nlp.aux(nlp.decode(nlp.z0))
    assert aux["gamma_min"] == pytest.approx(p.design_with(nlp.decode(nlp.z0)).gamma_min, rel=1e-9)
    z = nlp.tighten(nlp.encode({"W1.kp": 20.0, "W1.wz": 40.0, "W2.wp": 600.0, "eps": 0.35}))
    errs = _rows_jacobian_error(nlp, z)
    assert max(errs.values()) < TOL["tune_grad_check"], errs


def test_settings_reach_ipopt():
    """Every IPOPT option of TuneSettings reaches nlpsol, the pass-through last; frozen, JSON-able."""
    st = TuneSettings(tol=1e-7, acceptable_tol=1e-3, print_level=0, ipopt_options={"mu_strategy": "monotone"})
    opts = st.nlpsol_options()
    assert opts["ipopt.tol"] == 1e-7 and opts["ipopt.acceptable_tol"] == 1e-3
    assert opts["ipopt.print_level"] == 0 and opts["ipopt.mu_strategy"] == "monotone"
    assert json.loads(json.dumps(st.to_dict(), allow_nan=False))["ipopt_options"] == {"mu_strategy": "monotone"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.tol = 1.0


# ----------------------------------------------------------------- feedforward gains and 2-DOF problems

_FF_TUNING = ("\n[feedforward]\ntype = \"model\"\nfriction = true\n",
              {"x0 = { W1.kp = 70.0, W1.wz = 105.0, eps = 0.53 }":
               "x0 = { W1.kp = 70.0, W1.wz = 105.0, eps = 0.53, feedforward.velocity = 0.0, "
               "feedforward.acceleration = 0.0 }",
               "lower = { W1.kp = 10.0, W1.wz = 20.0, eps = 0.3 }":
               "lower = { W1.kp = 10.0, W1.wz = 20.0, eps = 0.3, feedforward.velocity = 0.0, "
               "feedforward.acceleration = 0.0 }",
               "upper = { W1.kp = 1000.0, W1.wz = 400.0, eps = 0.75 }":
               "upper = { W1.kp = 1000.0, W1.wz = 400.0, eps = 0.75, feedforward.velocity = 2.0, "
               "feedforward.acceleration = 2.0 }"})


@pytest.fixture(scope="module")
def ff_problem(tmp_path_factory):
    """index_table with [feedforward] (model gains and Coulomb compensation), its two scales tuned from 0."""
    from pathlib import Path

    text = (Path(hinfopt.__file__).resolve().parent.parent / "problems" / "index_table.toml").read_text()
    extra, repl = _FF_TUNING
    for a, b in repl.items():
        assert a in text
        text = text.replace(a, b)
    path = tmp_path_factory.mktemp("ff_tune") / "index_table_ff.toml"
    path.write_text(text + extra)
    return load_problem(path)


@pytest.fixture(scope="module")
def ff_result(ff_problem):
    return tune(ff_problem)


def test_feedforward_gains_tune(ff_problem, ff_result):
    """The feedforward scales are tuned next to the weights and ε: success on the exact simulator, every
    spec met, gradients checked, and better than the README's tuned 1-DOF point without feedforward
    (0.009763 rad), which the same weights and ε reach."""
    res = ff_result
    assert res.success, res.message
    assert set(res.params) == {"W1.kp", "W1.wz", "eps", "feedforward.velocity", "feedforward.acceleration"}
    assert res.specs_met and res.objective < res.baseline_objective
    assert res.grad_check_error < TOL["tune_grad_check"]
    assert res.objective < 0.009763
    assert res.params["feedforward.velocity"] > 0.1            # really used (started at 0)
    # second route: simulate() on the problem at the tuned feedforward scales, max over the scenarios
    tuned = ff_problem.with_parameters({k: v for k, v in res.params.items() if k.startswith("feedforward.")})
    direct = max(simulate(tuned, res.design, reference="trajectory", scenario=s).metrics["max_abs_error"]
                 for s in ff_problem.tuning.scenarios)
    assert res.objective == direct
    g = tuned.feedforward_gains()
    assert g.velocity[0, 0] == pytest.approx(res.params["feedforward.velocity"] / 1.52, rel=1e-12)   # k_v = scale/k
    json.dumps(res.to_dict(), allow_nan=False)


def test_feedforward_nlp_jacobian(ff_problem):
    """The one-pass Jacobian of every row, with the feedforward scales among the design variables, vs
    central differences; the twin's feedforward gains follow Problem.feedforward_gains at the point."""
    nlp = tuning_nlp(ff_problem, scenarios=["load"])
    point = {"W1.kp": 300.0, "W1.wz": 200.0, "eps": 0.4, "feedforward.velocity": 0.6, "feedforward.acceleration": 1.3}
    errs = _rows_jacobian_error(nlp, nlp.tighten(nlp.encode(point)))
    assert max(errs.values()) < TOL["tune_grad_check"], errs
    # the velocity column of the tracking rows is not zero: the twin sees the gains
    J = nlp.full_fun(nlp.tighten(nlp.encode(point)))[1].full()
    k = nlp.names.index("feedforward.velocity")
    rows = [g.rows for g in nlp.groups if g.name == "tracking_epigraph"]
    assert rows and all(np.max(np.abs(J[r, k])) > 0 for r in rows)
    from hinfopt.tuning import _feedforward_stage
    import casadi as ca

    zd = ca.MX.sym("zd", len(nlp.variables))
    start = {**nlp.fixed, **{v.name: v.x0 for v in nlp.variables}}
    expr, _ = _feedforward_stage(ff_problem, nlp.variables, start, zd)
    zpt = nlp.encode(point)[:len(nlp.variables)]
    got = np.array(ca.Function("ff", [zd], [expr])(zpt)).ravel()
    g = ff_problem.with_parameters({k: point[k] for k in ("feedforward.velocity", "feedforward.acceleration")}
                                   ).feedforward_gains()
    np.testing.assert_allclose(got, np.concatenate([g.velocity.ravel(), g.acceleration.ravel(), g.coulomb]),
                               rtol=1e-12)


def test_two_dof_with_an_output_weight_is_refused(problem):
    """The differentiable 2-DOF synthesis takes W1 only: a [two_dof] problem with W2 is refused by name."""
    from hinfopt.problems import ReferenceModel, TwoDof
    from hinfopt.weights import LowpassWeight

    p = dataclasses.replace(problem, two_dof=TwoDof(rho=1.0, reference_model=ReferenceModel(
        type="second_order", bandwidth=60.0, damping=1.0)),
        weights=dataclasses.replace(problem.weights, W2=LowpassWeight(wp=400.0)))
    with pytest.raises(ValueError, match=r"\[two_dof\] and an output weight W2"):
        tune(p)


@pytest.fixture(scope="module")
def tuned_2dof():
    return tune("index_table_2dof")


def test_tune_index_table_2dof_reaches_its_targets(tuned_2dof):
    """tune on the built-in 2-DOF problem from its hand design (whose load step misses its 1.5x-time-optimal
    spec): success, every spec met on the exact simulator (the step settling specs are the 1.5x targets,
    tests/test_problems_2dof.py), trajectory <= 1e-3 rad nominal and under load, gradients of the NLP
    within 1e-4 of central differences, and rho and the reference bandwidth tuned with the weights."""
    res = tuned_2dof
    assert res.success, res.message
    assert res.specs_met and res.validation.specs_met
    assert not res.baseline_validation.specs_met            # the hand design's load step is too slow
    assert res.grad_check_error <= 1e-4
    assert {"two_dof.rho", "two_dof.bandwidth", "W1.wp"} <= set(res.params)
    for s in ("nominal", "load"):
        assert res.validation.metrics[s]["trajectory"]["max_abs_error"] <= 1.0e-3
    assert res.objective < res.baseline_objective
    assert type(res.design).__name__ == "TwoDofDesign" and res.design.margin >= 0.3


def test_tuned_2dof_design_is_the_built_in_one(tuned_2dof):
    """problems/index_table_2dof.toml holds the result of this tune (its comments say so): the tuned
    parameters agree with the file's to the optimizer's tolerance."""
    p = load_problem("index_table_2dof")
    file_values = p.parameters()
    for name, value in tuned_2dof.params.items():
        assert value == pytest.approx(file_values[name], rel=1e-3), name
