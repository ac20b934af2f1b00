"""robust_stability: the ν-gap certificate over the problem's scenarios, checked by the
closed-loop poles (python-control's feedback, an independent interconnection) and by
Vinnicombe's margin bound against ncfmargin."""

import json
import math
import pathlib
from dataclasses import dataclass, field

import control
import matplotlib
import numpy as np
import pytest

import hinfopt
from hinfopt.diskmargin import loop_diskmargin
from hinfopt.gap import nugap
from hinfopt.problems import builtin_problems
from hinfopt.robustness import (Certificate, PlantFamily, _loop_controller, closed_loop_poles, margin_table,
                                margin_tables, plot_robust_stability, robust_stability)
from tolerances import TOL

matplotlib.use("Agg")


@pytest.fixture(scope="module")
def problem():
    return hinfopt.load_problem("index_table")


@pytest.fixture(scope="module")
def cert(problem):
    return robust_stability(problem, problem.design(), samples=6, seed=1)


def test_rows_and_verdicts(problem, cert):
    assert [s["name"] for s in cert.scenarios[:len(problem.scenarios)]] == list(problem.scenarios)
    assert len(cert.scenarios) == len(problem.scenarios) + 6
    d = problem.design()
    assert cert.b == pytest.approx(hinfopt.ncfmargin(d.G, d.K), rel=1e-12)
    assert cert.b_shaped == pytest.approx(d.margin, rel=1e-12)
    for s in cert.scenarios:
        # Vinnicombe: certified ⇒ stable, and the achieved margin respects the arcsin bound
        if s["certified"]:
            assert s["closed_loop_stable"]
        assert s["margin"] >= s["margin_bound"] * (1 - 1e-9)
        assert s["margin_shaped"] >= s["margin_shaped_bound"] * (1 - 1e-9)
        assert s["certified"] == (s["nugap"] < cert.b or s["nugap_shaped"] < cert.b_shaped)
        assert s["closed_loop_stable"] == (s["worst_pole"] < 0)
    nominal = cert.scenarios[0]
    assert nominal["nugap"] < 1e-12 and nominal["certified"]
    # the paper's design is certified for every scenario by the shaped route (measured: δν ≤ 0.21 < 0.57)
    assert cert.all_certified and cert.all_stable


def test_spring_stiffness_enters_the_plant(problem, cert):
    row = {s["name"]: s for s in cert.scenarios}
    k, T = problem.plant_params.gain, problem.plant_params.time_constant
    rate = problem.scenario("spring_high").spring_rate
    # T θ'' + θ' = k (u − rate·θ): the spring turns the integrator into a stiff pole pair
    Gi = control.tf([k], [T, 1, k * rate])
    assert row["spring_high"]["nugap"] == pytest.approx(nugap(problem.plant, Gi), rel=1e-9)
    assert row["spring_high"]["nugap"] > 0.1                 # far from the free integrator, unweighted


def test_closed_loop_poles_against_python_control(problem):
    d = problem.design()
    for name in problem.scenarios:
        Gi = problem.mechanism(name).plant()
        ours = np.sort_complex(closed_loop_poles(Gi, d.K))
        ref = np.sort_complex(control.feedback(Gi * d.K).poles())
        assert np.allclose(ours, ref, rtol=1e-7)


def test_discrete_design(problem):
    Gd = control.c2d(problem.plant, problem.Ts, "zoh")
    W1 = control.c2d(control.tf([1, 105.0], [1, 1000.0]) * 70 * 1000 / 105, problem.Ts, "tustin")
    d = hinfopt.ncfsyn(Gd, W1, gamma_rel=1.2)
    c = robust_stability(problem, d)
    assert c.dt == problem.Ts
    for s in c.scenarios:
        if s["certified"]:
            assert s["closed_loop_stable"]
        Gi = control.c2d(problem.mechanism(s["name"]).plant(), problem.Ts, "zoh")
        assert s["closed_loop_stable"] == bool(np.all(np.abs(control.feedback(Gi * d.K).poles()) < 1))


def test_uncertified_but_stable_is_reported(problem):
    # a family far outside the design's reach: some draws are not certified; the pole
    # check still says which are stable (the certificate is sufficient only)
    fam = PlantFamily(time_constant_scale=(0.2, 8.0), gain_scale=(0.2, 8.0), spring_rate=(0.0, 40.0))
    c = robust_stability(problem, samples=12, seed=3, family=fam)
    assert not c.all_certified
    for s in c.scenarios:
        assert (not s["certified"]) or s["closed_loop_stable"]


def test_table_dict_plot(cert):
    t = cert.table()
    assert "spring_high" in t and "b(G, K)" in t
    d = cert.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["scenarios"][1]["name"] == "load"
    ax = plot_robust_stability(cert)
    assert len(ax.patches) == len(cert.scenarios)
    assert isinstance(cert, Certificate) and "Certificate(" in repr(cert)


def test_bad_inputs(problem):
    with pytest.raises(TypeError, match="design"):
        robust_stability(problem, "design")
    with pytest.raises(ValueError, match="samples"):
        robust_stability(problem, samples=-1)
    with pytest.raises(ValueError, match="gain_scale"):
        PlantFamily(gain_scale=(2.0, 1.0))
    with pytest.raises(TypeError, match="family"):
        robust_stability(problem, family=(1, 2))
    with pytest.raises(TypeError, match="cert"):
        plot_robust_stability({})


# ----------------------------------------------------------------- 2-DOF designs and the margin table
@dataclass(frozen=True)
class StandInTwoDof:
    """The contract fields of hinfopt.twodof.TwoDofDesign (docs/two-dof.md): u = K_r r − K_y y,
    K = [K_r, −K_y]; built from a 1-DOF design with a prefilter F of its own states, K_r = K F."""

    K: control.StateSpace
    K_r: control.StateSpace
    K_y: control.StateSpace
    Gs: control.StateSpace
    G: object
    W1: object
    W2: object
    margin: float
    dt: float = 0.0
    notes: tuple = field(default=())


def _stand_in(d, prefilter_pole=-50.0):
    """K = [K F, −K] with F = a/(s + a): the state of F is driven by r only."""
    F = control.ss(control.tf([-prefilter_pole], [1.0, -prefilter_pole]))
    K = control.ss(d.K)
    nk = K.nstates
    A = np.block([[K.A, K.B @ F.C], [np.zeros((1, nk)), F.A]])
    B = np.block([[K.B @ F.D, -K.B], [F.B, np.zeros((1, 1))]])
    C = np.hstack([K.C, K.D @ F.C])
    D = np.hstack([K.D @ F.D, -K.D])
    full = control.ss(A, B, C, D)
    return StandInTwoDof(K=full, K_r=full[:, 0], K_y=K, Gs=d.Gs, G=d.G, W1=d.W1, W2=d.W2, margin=d.margin)


def _two_dof_design(problem):
    """The real 2-DOF design when hinfopt.twodof is there, else the stand-in."""
    try:
        from hinfopt.twodof import ncfsyn_2dof
    except ImportError:
        return None
    d = problem.design()
    T = control.tf([60.0 ** 2], [1.0, 120.0, 60.0 ** 2])
    return ncfsyn_2dof(d.G, d.W1, d.W2, T_ref=T, rho=1.0, gamma_rel=1.2)


def test_two_dof_is_judged_by_its_feedback_part(problem):
    d = problem.design()
    two = _stand_in(d)
    c1, c2 = robust_stability(problem, d), robust_stability(problem, two)
    assert c2.b == c1.b and c2.b_shaped == c1.b_shaped
    for r1, r2 in zip(c1.scenarios, c2.scenarios):
        for k in ("nugap", "nugap_shaped", "margin", "margin_bound", "margin_shaped_bound", "certified",
                  "closed_loop_stable"):
            assert r2[k] == r1[k], k
        assert math.isnan(r2["margin_shaped"])          # the stand-in carries no K_y_inf: not invented
    json.dumps(c2.to_dict(), allow_nan=False)
    # the loop's poles are those of (G_i, K) and the prefilter's own pole (independent: python-control)
    Gi = problem.mechanism("load").plant()
    ours = np.sort_complex(closed_loop_poles(Gi, _loop_controller(two)))
    ref = np.sort_complex(np.r_[control.feedback(Gi * d.K).poles(), -50.0])
    assert np.allclose(ours, ref, rtol=1e-7)


def test_two_dof_unstable_prefilter_mode_is_not_stable(problem):
    # a mode of K driven by r only is a pole of the loop: unstable there => not closed-loop stable,
    # although b(G_i, K_y) and the ν-gap verdicts are those of the stable feedback part
    two = _stand_in(problem.design(), prefilter_pole=+5.0)
    c = robust_stability(problem, two)
    assert not any(s["closed_loop_stable"] for s in c.scenarios)
    assert all(s["worst_pole"] == pytest.approx(5.0, rel=1e-9) for s in c.scenarios)


def test_real_two_dof_design(problem):
    d2 = _two_dof_design(problem)
    if d2 is None:
        pytest.skip("hinfopt.twodof not there yet (the stand-in tests above cover the contract)")
    c = robust_stability(problem, d2)
    assert c.b == pytest.approx(hinfopt.ncfmargin(d2.G, d2.K_y), rel=1e-12)
    p = d2.K_y.ninputs
    for s in c.scenarios:
        Gi = problem.mechanism(s["name"]).plant()
        y_part = -control.ss(d2.K)[:, p:]                 # all modes of K = [K_r, −K_y], r = 0
        assert s["closed_loop_stable"] == bool(control.feedback(Gi * y_part).poles().real.max() < 0)
        if s["certified"]:
            assert s["closed_loop_stable"]
    dm = loop_diskmargin(d2)
    assert dm.alpha == pytest.approx(hinfopt.diskmargin(d2.K_y * d2.G).alpha, rel=1e-12)


def _grid_alpha(L) -> float:
    """1/max|S(jω) − 1/2| on a dense grid (σ = 0): an upper bound on α (independent of the
    Hamiltonian route), from python-control's frequency response."""
    w = np.logspace(-2, 5, 40001)
    resp = np.atleast_1d(np.squeeze(control.frequency_response(L, w).complex))
    return 1.0 / np.abs(1.0 / (1.0 + resp) - 0.5).max()


@pytest.mark.parametrize("name", ["index_table", "two_mass"])
def test_margin_table_rows(name):
    p = hinfopt.load_problem(name)
    d = p.design()
    t = margin_table(p, d)
    assert [s["name"] for s in t.certificate.scenarios] == list(p.scenarios)
    for s, dm in zip(t.certificate.scenarios, t.disk):
        Gi = p.mechanism(s["name"]).plant()
        L = d.K * Gi
        a_grid = _grid_alpha(L)
        assert dm.alpha <= a_grid * (1 + 1e-9)                       # exact α below any gridded value
        assert dm.alpha == pytest.approx(a_grid, rel=TOL["diskmargin_grid_rel"])
        assert dm.gain_margin == pytest.approx(hinfopt.diskmargin(L).gain_margin, rel=1e-12)
        assert s["closed_loop_stable"] == bool(control.feedback(L).poles().real.max() < 0)
    json.dumps(t.to_dict(), allow_nan=False)
    assert f"**{name}** (1-DOF)" in t.markdown()


def test_loop_diskmargin_input_output_and_refusals(problem):
    d = problem.design()
    assert loop_diskmargin(d).alpha == pytest.approx(hinfopt.diskmargin(d.G * d.K).alpha, rel=1e-12)  # SISO
    xy = hinfopt.load_problem("xy_table")
    dx = xy.design()
    assert loop_diskmargin(dx, at="output").alpha == pytest.approx(hinfopt.diskmargin(dx.G * dx.K).alpha, rel=1e-9)
    assert loop_diskmargin(dx, at="input").alpha == pytest.approx(hinfopt.diskmargin(dx.K * dx.G).alpha, rel=1e-9)
    with pytest.raises(ValueError, match="at='middle'"):
        loop_diskmargin(d, at="middle")
    with pytest.raises(ValueError, match="plant is 2x2"):
        loop_diskmargin(d, xy.plant)
    with pytest.raises(ValueError, match="sample time mismatch"):
        loop_diskmargin(d, control.c2d(problem.plant, 0.002))
    with pytest.raises(TypeError, match="design must be"):
        loop_diskmargin(problem.plant)


def test_docs_table_matches_a_fresh_computation():
    """docs/robustness.md carries the generated tables of every built-in problem; regenerate with
    ``python tests/benchmarks/bench_sweep.py --write-docs``."""
    text = (pathlib.Path(__file__).parent.parent / "docs" / "robustness.md").read_text()
    begin, end = "<!-- begin generated: margin_tables -->\n", "\n<!-- end generated -->"
    assert begin in text and end in text
    doc = text.split(begin, 1)[1].split(end, 1)[0]
    assert doc == margin_tables(), "docs/robustness.md is out of date: python tests/benchmarks/bench_sweep.py --write-docs"
    for name in builtin_problems():
        assert f"**{name}**" in doc


def test_margin_table_bad_inputs(problem):
    with pytest.raises(TypeError, match="names='index_table' must be a list"):
        margin_tables("index_table")
    with pytest.raises(ValueError, match="no_such_problem"):
        margin_tables(["no_such_problem"])
    with pytest.raises(TypeError, match="design must be"):
        margin_table(problem, problem.plant)
    with pytest.raises(TypeError, match="problem must be"):
        margin_table("index_table")
