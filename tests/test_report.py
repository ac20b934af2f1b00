"""hinfopt.report: JSON conversion, companion form, TOML writer, tuned problem file, atomic writes."""

import json
import math

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.problems import builtin_problems, tomllib
from hinfopt import report
from tolerances import TOL

P = hinfopt.load_problem("index_table")
DESIGN = P.design()


def _resp(sys, w):
    return np.array([complex(np.squeeze(sys(np.exp(1j * x * sys.dt) if sys.dt else 1j * x))) for x in w])


def test_jsonable_gives_plain_json():
    obj = {"a": np.array([[1.0, math.inf], [np.nan, -2.0]]), "b": np.float64(3.5), "c": (1, np.int64(2)),
           "d": 1 + 2j, "e": None, "f": np.bool_(True), "g": control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])}
    out = report.jsonable(obj)
    text = json.dumps(out, allow_nan=False)
    assert json.loads(text) == {"a": [[1.0, None], [None, -2.0]], "b": 3.5, "c": [1, 2], "d": {"re": 1.0, "im": 2.0},
                                "e": None, "f": True,
                                "g": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "dt": 0.0}}
    with pytest.raises(TypeError, match="cannot write a object"):
        report.jsonable(object())


def test_jsonable_of_every_result_class_dumps():
    v = hinfopt.verify(DESIGN)
    run = hinfopt.simulate(P, DESIGN, reference="step")
    for obj in (DESIGN, v, run, P):
        json.dumps(report.jsonable(obj), allow_nan=False)


def test_state_space_round_trip():
    Kd = report.running_controller(P, DESIGN)
    back = report.state_space_from_dict(json.loads(json.dumps(report.state_space_dict(Kd))))
    w = np.geomspace(1, 1500, 30)
    assert back.dt == Kd.dt == P.Ts
    np.testing.assert_allclose(_resp(back, w), _resp(Kd, w), rtol=1e-14)
    with pytest.raises(ValueError, match=r"lacks \['dt'\]"):
        report.state_space_from_dict({"A": [], "B": [], "C": [], "D": [[1.0]]})


def test_companion_form_is_the_papers_eq21():
    num, den = report._siso_tf(DESIGN.K)
    cf = report.companion_form(num, den)
    # Choi & Kim (1996) eq. (21): A = [[-466, -37958], [1, 0]], C = [-40600, -4268900], D = 161 (printed figures)
    np.testing.assert_allclose(cf["A"], [[-466, -37958], [1, 0]], rtol=TOL["paper_K_freqresp_rel"])
    np.testing.assert_allclose(cf["C"], [[-40600, -4268900]], rtol=TOL["paper_K_freqresp_rel"])
    np.testing.assert_allclose(cf["D"], [[161]], rtol=TOL["paper_K_freqresp_rel"])
    # second route: the companion realization has the frequency response of K
    w = np.geomspace(1, 1e4, 40)
    comp = control.ss(cf["A"], cf["B"], cf["C"], cf["D"])
    np.testing.assert_allclose(_resp(comp, w), _resp(control.ss(DESIGN.K), w), rtol=1e-9)


def test_dumps_toml_round_trips_the_builtin_problem():
    data = tomllib.loads(report._problem_source_text(P))
    text = report.dumps_toml(data, header="a header\nof two lines")
    assert text.startswith("# a header\n# of two lines\n")
    assert tomllib.loads(text) == data
    assert "[scenarios.nominal]" in text          # an empty table keeps its header
    for bad in ({"x": 1}, {"t": {"v": math.inf}}, {"t": {"v": object()}}):
        with pytest.raises((ValueError, TypeError)):
            report.dumps_toml(bad)


def test_dumps_toml_quotes_keys_and_strings():
    data = {"a b": {"s": 'quote " and \\ and ünï', "l": [1, 2.5, True], "x": {"k": 1.0}, "y": 2}}
    assert tomllib.loads(report.dumps_toml(data)) == data


def test_tuned_problem_file_gives_the_tuned_design(tmp_path):
    params = {"W1.kp": 123.4, "W1.wz": 210.0, "eps": 0.41}
    f = tmp_path / "tuned.toml"
    f.write_text(report.tuned_problem_toml(P, params))
    back = hinfopt.load_problem(f)
    assert back.name == "index_table_tuned"
    assert back.parameters() == params
    d1, d2 = back.design(), P.with_parameters(params).design()
    w = np.geomspace(1, 1e4, 40)
    np.testing.assert_allclose(_resp(control.ss(d1.K), w), _resp(control.ss(d2.K), w), rtol=1e-12)
    assert d1.eps == pytest.approx(0.41, rel=1e-15) and d1.eps != P.design().eps
    assert back.specs == P.specs and back.tuning == P.tuning and dict(back.scenarios) == dict(P.scenarios)
    with pytest.raises(ValueError, match="ki"):
        report.tuned_problem_toml(P, {"W1.ki": 1.0})


@pytest.mark.parametrize("name", [n for n in builtin_problems() if hinfopt.load_problem(n).tuning is not None])
def test_tuned_problem_file_of_every_builtin_reads_back(name, tmp_path):
    """Product (``W1.notch.wn``) and diagonal (``W1.axis2.kp``) weights are written back too."""
    p = hinfopt.load_problem(name)
    params = {k: 1.1 * v for k, v in p.tuning.x0.items()}
    f = tmp_path / "tuned.toml"
    f.write_text(report.tuned_problem_toml(p, params))
    back = hinfopt.load_problem(f)
    assert back.parameters() == pytest.approx(p.with_parameters(params).parameters(), rel=1e-15)
    assert back.weights == p.with_parameters(params).weights


def test_atomic_write_leaves_nothing_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "x.json"
    report.atomic_write(target, "old")
    assert target.read_text() == "old" and (target.stat().st_mode & 0o777) != 0o600

    def boom(src, dst):
        raise OSError("disk full")
    monkeypatch.setattr(report.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        report.atomic_write(target, "new")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]


def test_prepare_folder_refuses_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(ValueError, match="is a file; give a folder"):
        report.prepare_folder(f)


def test_sensitivity_peaks_against_a_grid():
    peaks = report.sensitivity_peaks(P.plant, DESIGN.K)
    S, T = report.loop_sensitivities(P.plant, DESIGN.K)
    w = np.geomspace(1e-2, 1e6, 20001)
    for name, sys in (("S", S), ("T", T)):
        grid = np.max(np.abs(_resp(sys, w)))
        # hinf_norm is an upper bound within rtol 1e-10 of the true peak; the grid is a lower bound
        assert grid <= peaks[f"{name}_peak"] * (1 + 1e-9)
        assert peaks[f"{name}_peak"] <= grid * (1 + TOL["nugap_grid_rel"])
    # second route for S: feedback built by python-control from the transfer functions
    S2 = control.feedback(1, control.tf(P.plant) * control.tf(DESIGN.K))
    assert np.max(np.abs(_resp(S2, w))) == pytest.approx(peaks["S_peak"], rel=TOL["nugap_grid_rel"])


# ------------------------------------------------------------------- two degrees of freedom
@pytest.fixture(scope="module")
def two_dof_report(tmp_path_factory):
    p = hinfopt.load_problem("index_table_2dof")
    d = p.design()
    rd = report.collect(p, d, tradeoff=False)
    return p, d, rd, report.report_dict(rd)


def _ncf_margin_grid(G, K, w):
    """b(G, K) = 1 / sup ||[I; K](I + G K)^-1 [I, G]|| on a grid (an upper bound of the margin), SISO."""
    g, k = _resp(control.ss(G), w), _resp(control.ss(K), w)
    s = 1.0 / (1.0 + g * k)
    # the 2x2 matrix [[1, g], [k, k g]] s has rank one: its norm is |s| sqrt(1 + |k|^2) sqrt(1 + |g|^2)
    return 1.0 / np.max(np.abs(s) * np.sqrt(1 + np.abs(k) ** 2) * np.sqrt(1 + np.abs(g) ** 2))


def test_two_dof_report_compares_three_controllers(two_dof_report):
    p, d, rd, data = two_dof_report
    json.dumps(data, allow_nan=False)
    assert data["controller"]["two_dof"] is True and "u = K_r r - K_y y" in data["controller"]["sign"]
    t = data["two_dof"]
    labels = {r["controller"] for r in data["simulation"]}
    assert labels == {report.HINF_2DOF, report.HINF_1DOF, report.PID_LABEL}
    # the 1-DOF design: the problem's weights and level with ncfsyn (a second route: ncfsyn called here)
    W1 = p.weights.W1.tf()
    level = {"eps": p.synthesis.eps} if p.synthesis.eps is not None else {"gamma_rel": p.synthesis.gamma_rel}
    W2 = None if p.weights.W2 is None else p.weights.W2.tf()
    d1 = hinfopt.ncfsyn(p.plant, W1, W2, **level)
    assert t["one_dof"]["eps"] == pytest.approx(d1.eps, rel=1e-12)
    w = np.geomspace(1, 1e4, 30)
    np.testing.assert_allclose(_resp(rd.one_dof.K, w), _resp(control.ss(d1.K), w), rtol=1e-9)
    assert t["margin"] == d.margin and t["gamma"] == d.gamma and t["rho"] == d.rho
    wg = np.geomspace(1e-2, 1e6, 20001)
    Ks = {report.HINF_2DOF: d.K_y, report.HINF_1DOF: d1.K, report.PID_LABEL: p.pid.tf()}
    for row in t["comparison"]:
        sc = row["scenario"]
        G = p.plant_for(sc)
        for label, e in row["controllers"].items():
            # b(G, K_y): certified lower bound vs the frequency grid (an upper bound of the margin)
            grid = _ncf_margin_grid(G, Ks[label], wg)
            assert e["ncf_margin"] <= grid * (1 + 1e-9)
            assert grid <= e["ncf_margin"] * (1 + TOL["nugap_grid_rel"])
            # metrics recomputed from the runs' own signals
            traj = rd.runs[(label, t["references"]["trajectory"], sc)]
            assert e["trajectory_max_error"] == pytest.approx(np.max(np.abs(traj.r - traj.theta)), rel=1e-15)
            step = rd.runs[(label, t["references"]["step"], sc)]
            assert e["step_overshoot"] == pytest.approx(max(0.0, np.max(step.theta - step.r[-1]) / step.r[-1]),
                                                        rel=1e-12, abs=1e-15)
            # dead band F_s / |K_y(0)| (python-control's dcgain), 0 for the PID's integrator
            if label == report.PID_LABEL:
                assert e["dead_band"] == 0.0 and "integral action" in e["dead_band_note"]
            else:
                Fs = p.friction.static * p.scenarios[sc].friction_scale
                assert e["dead_band"] == pytest.approx(Fs / abs(float(control.dcgain(Ks[label]))), rel=1e-9)
    # robustness figures of the 2-DOF design are those of K_y: python-control's margin of G K_y
    gm, pm, _, _ = control.margin(control.tf(p.plant) * control.tf(d.K_y))
    assert data["margins"]["continuous_loop"]["phase_margin_deg"] == pytest.approx(pm, abs=1e-6)
    # the sampled loop that runs: python-control's ZOH plant closed with the discretized K_y
    Kyd = hinfopt.discretize(d.K_y, p.Ts, method=p.sampling.method)
    cl = control.feedback(control.c2d(control.ss(p.plant), p.Ts, "zoh") * Kyd, 1)
    rho = np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A, float))))
    sampled = data["verification"]["sampled"]
    assert sampled["spectral_radius"] == pytest.approx(rho, rel=1e-9) and rho < 1
    # the continuous certificate: Gs with the feedback part K_y_inf, bounded by the design's own level
    cont = data["verification"]["continuous"]
    # (LMI route) vs the design's certified margin b(Gs, K_y_inf) (Riccati/bisection route), within the LMI rtol
    assert cont["closed_loop_norm"] <= d.gamma
    assert 1 / cont["closed_loop_norm"] == pytest.approx(d.margin, rel=cont["rtol"])
    assert data["verification"]["verified"] is (cont["verified"] and sampled["verified"])
    ff = t["feedforward"]
    g = p.feedforward_gains()
    np.testing.assert_array_equal(ff["velocity"], g.velocity)
    pp = p.plant_params                         # rigid servo, eq. (19): kv = 1/k, ka = T/k
    assert ff["velocity"][0][0] == pytest.approx(1 / pp.gain, rel=1e-12)
    assert ff["acceleration"][0][0] == pytest.approx(pp.time_constant / pp.gain, rel=1e-9)


def test_two_dof_markdown_and_c_options(two_dof_report):
    p, d, rd, data = two_dof_report
    rep = report.build_report(rd, figures=False)
    md = rep.markdown
    assert "## Two degrees of freedom vs one" in md and "| nominal | H-inf 2-DOF |" in md
    assert "| nominal | H-inf 1-DOF |" in md and "| nominal | PID |" in md
    assert rep.c_options["two_dof"] is True and rep.c_options["feedforward"] is not None
    assert report.one_dof_problem(p).two_dof is None and report.one_dof_problem(p).feedforward is None
    assert report.c_options(P, DESIGN) == {}


def test_tuned_problem_file_of_a_two_dof_problem(tmp_path):
    """[two_dof] rho / bandwidth and the feedforward scales are written back; the file gives the design
    of problem.with_parameters(params)."""
    p = hinfopt.load_problem("index_table_2dof")
    params = {"two_dof.rho": 1.5, "two_dof.bandwidth": 900.0, "feedforward.velocity": 0.9}
    f = tmp_path / "tuned.toml"
    f.write_text(report.tuned_problem_toml(p, params))
    back, ref = hinfopt.load_problem(f), p.with_parameters(params)
    assert back.two_dof == ref.two_dof and back.feedforward == ref.feedforward
    assert back.two_dof.rho == 1.5 and back.two_dof.reference_model.bandwidth == 900.0
    assert back.feedforward.velocity_scale == 0.9 and back.feedforward.acceleration_scale == 1.0
    np.testing.assert_allclose(back.feedforward_gains().velocity, 0.9 * p.feedforward_gains().velocity, rtol=1e-15)
    w = np.geomspace(1, 1e4, 30)
    np.testing.assert_allclose(_resp(control.ss(back.design().K_y), w), _resp(control.ss(ref.design().K_y), w),
                               rtol=1e-12)
    assert "[two_dof], [feedforward]" in f.read_text()
