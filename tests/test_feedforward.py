"""Two-degree-of-freedom controllers and trajectory feedforward in the exact simulator.

Second routes: the independent per-sample ``solve_ivp`` loop
(``benchmarks.bench_simulation.solve_ivp_loop``, which reads ``w = E_r r + E_y y`` and the
feedforward itself), python-control's linear sampled-data loop (``c2d`` zoh, ``feedback``,
``forced_response``), an independent re-implementation of Hanus' realizable-reference
recursion, and the closed-form sampling error of a model feedforward derived below.

**The sampling floor of a model feedforward.** The rigid servo ``G = k/(s(Ts+1))``
(Choi & Kim 1996 eq. (19); here ``T`` is the time constant, ``h`` the sample time) is
inverted exactly by ``u*(t) = (ṙ + T r̈)/k``. The zero-order hold applies
``u*(t_k + h/2)`` over ``[t_k, t_k + h)``. On one interval with midpoint ``m``,
``δu = u*(m) − u*(s) = −u*'(m)(s − m) − u*''(m)(s − m)²/2 − …``, so
``∫δu = −u*'' h³/24`` and ``∫(s − m) δu = −u*' h³/12``. With ``g`` the impulse response
of ``G`` (``g(0) = 0``) and summing the intervals (midpoint sums of smooth functions),

    θ(t) − r(t) = −(h²/24) (g ∗ u*'')(t) + (h²/12) (g' ∗ u*')(t) + O(h⁴)
                = (h²/24) [ r̈(t) + g(t) u*'(0⁺) − g(t − t_f) u*'(t_f⁻) ] + O(h⁴)

(integration by parts; ``g' ∗ u*' = r̈`` because ``s² G U* = s² R``). For the quintic
``u*'(0⁺) = u*'(t_f⁻) = T r⃛(0)/k`` with ``r⃛(0) = 60 A/t_f³`` and ``g(t) = k(1 − e^{−t/T})``:

    θ(t_k) − r(t_k) = (h²/24) [ r̈(t_k) + T r⃛(0) ((1 − e^{−t_k/T}) − [t_k > t_f](1 − e^{−(t_k − t_f)/T})) ] + O(h⁴),
    |θ(t_k) − r(t_k)| ≤ (h²/24) (max|r̈| + T |r⃛(0)|) + O(h⁴)  (= 1.679e-6 rad at h = 2 ms, A = 1 rad, t_f = 0.8 s).

With a feedback controller the sampled loop is linear: ``e = S_d e_ff`` at the samples, so
``max|e| ≤ ‖s_d‖₁ max|e_ff|`` (ℓ1 norm of the sensitivity's impulse response).
"""

import dataclasses
import json
import math
from concurrent.futures import ThreadPoolExecutor

import control
import numpy as np
import pytest

import hinfopt
from benchmarks.bench_simulation import solve_ivp_loop
from hinfopt.problems import Feedforward, load_problem
from hinfopt.simulation import (SimResult, build_loop, make_loop, metrics_table, monte_carlo, run_batch, run_loop,
                                simulate, simulate_mechanism)
from tolerances import TOL

P = load_problem("index_table")
DESIGN = P.design()
Ts = P.Ts
K_GAIN, T_CONST = P.plant_params.gain, P.plant_params.time_constant
TRAJ = P.reference("trajectory")


@dataclasses.dataclass(frozen=True)
class StandIn2Dof:
    """Stand-in for ``hinfopt.twodof.TwoDofDesign`` (the contract's fields the simulator reads)."""

    K: control.StateSpace
    K_r: control.StateSpace
    K_y: control.StateSpace


def _shared(K):
    """``[K, −K]`` in one realization: the 1-DOF controller as a 2-DOF one."""
    K = control.ss(K)
    return control.ss(K.A, np.hstack([K.B, -K.B]), K.C, np.hstack([K.D, -K.D]))


def _prefiltered(K, wf=60.0, a=0.0):
    """A genuine 2-DOF controller: ``K_r = K F``, ``K_y = K``, ``F = a + (1 − a) wf/(s + wf)`` on the
    reference (``a``: its high-frequency gain)."""
    pre = control.ss([[-wf]], [[(1.0 - a) * wf, 0.0]], [[1.0]], [[a, -1.0]])       # [r; y] -> F r - y
    K2 = control.ss(K) * pre
    return StandIn2Dof(K=K2, K_r=K2[:, 0], K_y=-K2[:, 1])


def _samples(ref, dt=Ts):
    t = np.arange(int(round(ref.duration / dt)) + 1) * dt
    return t, ref(t)


def _quintic_derivatives(t, A=TRAJ.amplitude, tf=TRAJ.transition):
    """ṙ, r̈ of the quintic (written out here, independently of ``Reference.derivative``)."""
    tau = np.clip(t / tf, 0.0, 1.0)
    inside = (t > 0) & (t < tf)
    rd = np.where(inside, A / tf * (30 * tau**2 - 60 * tau**3 + 30 * tau**4), 0.0)
    rdd = np.where(inside, A / tf**2 * (60 * tau - 180 * tau**2 + 120 * tau**3), 0.0)
    return rd, rdd


def _model_feedforward(t, dt=Ts):
    """u_ff[k] = (ṙ + T r̈)/k at the interval midpoints t_k + h/2 (the rigid plant's exact inverse)."""
    rd, rdd = _quintic_derivatives(t + dt / 2)
    return (rd + T_CONST * rdd) / K_GAIN


def _linear_problem(dt=Ts):
    """The index table without friction and saturation, ideal sensor, sample time ``dt``."""
    return dataclasses.replace(P, friction=None, actuator=dataclasses.replace(P.actuator, saturation=1e6),
                               sensor=dataclasses.replace(P.sensor, quantization=0.0),
                               sampling=dataclasses.replace(P.sampling, Ts=dt))


def _zero_controller(dt=Ts):
    return control.ss([[0.0]], [[0.0]], [[0.0]], [[0.0]], dt)


def _floor(t, dt):
    """The leading sampling error θ − r of the model feedforward (module docstring) and its bound."""
    A, tf = TRAJ.amplitude, TRAJ.transition
    jerk0 = 60.0 * A / tf**3
    _, rdd = _quintic_derivatives(t)
    after = np.where(t > tf, 1.0 - np.exp(-np.maximum(t - tf, 0.0) / T_CONST), 0.0)
    lead = dt**2 / 24 * (rdd + T_CONST * jerk0 * ((1.0 - np.exp(-t / T_CONST)) - after))
    tau_peak = 0.5 - math.sqrt(3.0) / 6.0                     # max of 60τ − 180τ² + 120τ³ on [0, 1]
    rdd_max = A / tf**2 * (60 * tau_peak - 180 * tau_peak**2 + 120 * tau_peak**3)
    return lead, dt**2 / 24 * (rdd_max + T_CONST * jerk0)


# ------------------------------------------------------------------ 2-DOF controllers
def test_shared_two_dof_reproduces_the_one_dof_run_bit_for_bit():
    """[K, −K] (one realization) is the 1-DOF controller: identical runs with stiction, encoder, saturation."""
    standin = StandIn2Dof(K=_shared(DESIGN.K), K_r=DESIGN.K, K_y=DESIGN.K)
    for ref in ("step", "trajectory"):
        for sc in ("nominal", "spring_high"):
            a = simulate(P, DESIGN, reference=ref, scenario=sc)
            b = simulate(P, standin, reference=ref, scenario=sc)
            c = simulate(P, _shared(DESIGN.K), reference=ref, scenario=sc)    # a plain 1x2 StateSpace
            for run in (b, c):
                assert np.array_equal(a.theta, run.theta) and np.array_equal(a.u, run.u)
                assert np.array_equal(a.y, run.y)
    assert b.controller == "H-inf 2-DOF" and a.controller == "H-inf"


def test_general_two_dof_path_equals_one_dof_to_rounding():
    """The same [K, −K] through the general w = [r; y] kernel path (not collapsed): rounding only."""
    ideal = dataclasses.replace(P, sensor=dataclasses.replace(P.sensor, quantization=0.0))
    one = build_loop(ideal, DESIGN)
    two = dataclasses.replace(one, Bk=np.hstack([one.Bk, -one.Bk]), Dk=np.hstack([one.Dk, -one.Dk]),
                              Er=np.array([[1.0], [0.0]]), Ey=np.array([[0.0], [1.0]]))
    assert two.two_dof and not one.two_dof
    t, r = _samples(TRAJ)
    a, b = run_loop(one, r)["theta"], run_loop(two, r)["theta"]
    assert np.max(np.abs(a - b)) < TOL["two_dof_rounding_abs"]


@pytest.mark.parametrize("reference", ["trajectory", "step"])
@pytest.mark.parametrize("with_ff", [False, True])
def test_two_dof_against_solve_ivp(reference, with_ff):
    """A prefiltered 2-DOF controller (K_r = K F ≠ K_y), Stribeck stiction, encoder, saturation."""
    d2 = _prefiltered(DESIGN.K)
    loop = build_loop(P, d2)
    assert loop.two_dof and loop.Bk.shape[1] == 2
    t, r = _samples(P.reference(reference))
    r = r[:401]
    t = t[:401]
    uff = _model_feedforward(t) if with_ff else None
    ref = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16, uff=uff)
    ours = run_loop(loop, r, uff)
    assert np.max(np.abs(ours["theta"] - ref)) < TOL["sim_vs_solve_ivp_abs"]
    if reference == "step":
        assert np.max(np.abs(ours["u"])) > P.actuator.saturation


def test_two_dof_linear_loop_equals_python_control():
    """No friction or saturation, ideal sensor: θ = feedback(G_d, K_y,d) (K_r,d r + u_ff)."""
    Q = _linear_problem()
    d2 = _prefiltered(DESIGN.K)
    t, r = _samples(TRAJ)
    uff = 0.3 * _model_feedforward(t)
    res = simulate(Q, d2, reference="trajectory", feedforward=uff)
    Gd = control.c2d(Q.plant, Ts, "zoh")
    Kd = hinfopt.discretize(d2.K, Ts)
    Kr, Ky = Kd[:, 0], -Kd[:, 1]
    loop = control.feedback(Gd, Ky)                                 # u_total -> y with u = K_r r - K_y y + u_ff
    y = control.forced_response(loop * Kr, t, r).outputs + control.forced_response(loop, t, uff).outputs
    assert np.max(np.abs(res.theta - y)) < TOL["sim_linear_vs_control_abs"]


def test_two_dof_hanus_is_the_realizable_reference_recursion():
    """Hanus on a 2-DOF integrating controller with feedforward: an independent recursion
    ``r^r = D_r⁻¹ (sat(u) − u_ff − C x − D_y y)``, ``x⁺ = A x + B_r r^r + B_y y`` fed with the run's
    measurements reproduces the controller outputs; the plant agrees with solve_ivp; unsaturated
    it is the plain controller; it removes the integrator's windup."""
    s = control.tf("s")
    d = hinfopt.ncfsyn(P.plant, 70.0 * (s / 105.0 + 1) * (s + 10.0) / s, gamma_rel=1.3)
    d2 = _prefiltered(d.K, wf=200.0, a=0.5)
    t, _ = _samples(P.reference("step"))
    uff = np.where(t < 0.05, 0.5, 0.0)            # a feedforward pulse while the loop saturates
    hanus = simulate(P, d2, reference="step", anti_windup="hanus", feedforward=uff)
    plain = simulate(P, d2, reference="step", feedforward=uff)
    assert hanus.metrics["saturated_fraction"] > 0
    Kd = hinfopt.discretize(d2.K, Ts)
    A, B, C, D = (np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    x = np.zeros(A.shape[0])
    u_ref = np.empty(len(t))
    for k in range(len(t)):
        rk, yk = hanus.r[k], hanus.y[k]
        u = float(C[0] @ x + D[0, 0] * rk + D[0, 1] * yk + uff[k])
        u_ref[k] = u
        rr = (min(max(u, -5.0), 5.0) - uff[k] - C[0] @ x - D[0, 1] * yk) / D[0, 0]
        x = A @ x + B[:, 0] * rr + B[:, 1] * yk
    assert np.max(np.abs(u_ref - hanus.u)) < 1e-9 * np.max(np.abs(hanus.u))
    loop = build_loop(P, d2, anti_windup="hanus")
    ref = solve_ivp_loop(loop, hanus.r[:200], rtol=1e-12, atol=1e-15, uff=uff[:200])
    assert np.max(np.abs(ref - hanus.theta[:200])) < TOL["sim_vs_solve_ivp_abs"]
    assert hanus.metrics["overshoot"] < plain.metrics["overshoot"]
    small = dataclasses.replace(P, references={"small": dataclasses.replace(P.references["step"], amplitude=1e-3)})
    a = simulate(small, d2, reference="small", anti_windup="none", feedforward=False)
    b = simulate(small, d2, reference="small", anti_windup="hanus", feedforward=False)
    assert np.max(np.abs(a.u)) < P.actuator.saturation
    assert np.max(np.abs(a.theta - b.theta)) < TOL["two_dof_rounding_abs"]


def test_two_dof_refusals():
    mech = P.mechanism("nominal")
    bad = StandIn2Dof(K=DESIGN.K, K_r=DESIGN.K, K_y=DESIGN.K)                 # K with p, not 2p, inputs
    with pytest.raises(ValueError, match="needs 2 inputs"):
        make_loop(mech, bad, Ts)
    three = control.ss([[-1.0]], [[1.0, 1.0, 1.0]], [[1.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"controller is 1x3"):
        make_loop(mech, three, Ts)
    strictly = control.ss([[0.5]], [[1.0, -2.0]], [[1.0]], [[0.0, 0.3]], Ts)   # D_r = 0: Hanus cannot invert it
    with pytest.raises(ValueError, match="square invertible D"):
        make_loop(mech, strictly, Ts, anti_windup="hanus")


# ------------------------------------------------------------------ feedforward
def test_model_feedforward_error_is_the_sampling_floor():
    """Perfect model, no friction/saturation, ideal sensor, no feedback: θ − r is the closed-form
    O(h²) floor of the module docstring (residual O(h⁴)), below its bound; exact vs python-control."""
    resid = {}
    for dt in (0.002, 0.001):
        Q = _linear_problem(dt)
        t, r = _samples(TRAJ, dt)
        uff = _model_feedforward(t, dt)
        res = simulate(Q, _zero_controller(dt), reference="trajectory", feedforward=uff)
        err = res.theta - r
        lead, bound = _floor(t, dt)
        # second route for the run: the exact ZOH model driven by u_ff
        y = control.forced_response(control.c2d(Q.plant, dt, "zoh"), t, uff).outputs
        assert np.max(np.abs(res.theta - y)) < TOL["sim_linear_vs_control_abs"]
        resid[dt] = np.max(np.abs(err - lead))
        assert resid[dt] <= TOL["ff_floor_residual_rel"] * np.max(np.abs(lead))   # measured 1.5e-3 at 2 ms
        assert np.max(np.abs(err)) <= bound * (1 + TOL["ff_floor_residual_rel"])
        if dt == 0.002:
            assert bound == pytest.approx(1.679e-6, rel=1e-3)
            assert np.max(np.abs(err)) > 0.99 * bound                           # the floor is reached
    assert 14.0 < resid[0.002] / resid[0.001] < 18.0                            # O(h⁴): measured 16.0


def test_model_feedforward_with_feedback_is_the_sensitivity_times_the_floor():
    Q = _linear_problem()
    t, r = _samples(TRAJ)
    uff = _model_feedforward(t)
    fb = simulate(Q, DESIGN, reference="trajectory", feedforward=uff)
    ol = simulate(Q, _zero_controller(), reference="trajectory", feedforward=uff)
    Gd = control.c2d(Q.plant, Ts, "zoh")
    Kd = hinfopt.discretize(DESIGN.K, Ts)
    S = control.feedback(control.ss([], [], [], [[1.0]], Ts), Gd * Kd)
    e = control.forced_response(S, t, r - ol.theta).outputs                   # e = S_d e_ff at the samples
    assert np.max(np.abs(fb.e - e)) < TOL["sim_linear_vs_control_abs"]
    imp = control.impulse_response(S, np.arange(20000) * Ts).outputs
    assert np.max(np.abs(imp[-100:])) < 1e-17
    assert np.max(np.abs(fb.e)) <= np.sum(np.abs(imp)) * np.max(np.abs(ol.e)) * (1 + 1e-12)
    nof = simulate(Q, DESIGN, reference="trajectory", feedforward=False)
    assert np.max(np.abs(fb.e)) < 1e-4 * np.max(np.abs(nof.e))               # measured 2.8e-7 vs 3.2e-2


def _problem_with_feedforward(**kw):
    return dataclasses.replace(P, feedforward=Feedforward(type="model", **kw))


def test_problem_feedforward_is_the_default_and_recorded():
    Pf = _problem_with_feedforward()
    t, r = _samples(TRAJ)
    own = simulate(Pf, DESIGN, reference="trajectory")
    assert own.uff is not None and own.uff.shape == own.u.shape
    mine = _model_feedforward(t)                                                 # k_v = 1/k, k_a = T/k
    assert np.max(np.abs(own.uff - mine)) <= 1e-12 * np.max(np.abs(mine))          # rounding only
    given = simulate(Pf, DESIGN, reference="trajectory", feedforward=own.uff)
    assert np.array_equal(own.theta, given.theta)
    off = simulate(Pf, DESIGN, reference="trajectory", feedforward=False)
    assert off.uff is None and np.array_equal(off.theta, simulate(P, DESIGN, reference="trajectory").theta)
    assert own.metrics["max_abs_error"] < 0.1 * off.metrics["max_abs_error"]     # with stiction too
    assert simulate(P, DESIGN, reference="trajectory").uff is None              # no [feedforward]: none
    d = own.to_dict()
    assert d["uff"] is not None and len(d["uff"]) == len(t)
    json.dumps(d, allow_nan=False)
    assert "uff" in SimResult.__dataclass_fields__


def test_feedforward_through_monte_carlo_metrics_table_and_batch():
    Pf = _problem_with_feedforward()
    kw = dict(n_runs=6, reference="trajectory", seed=4, chunk_size=4)
    mc = monte_carlo(Pf, DESIGN, **kw)
    with ThreadPoolExecutor(2) as ex:
        par = monte_carlo(Pf, DESIGN, executor=ex, **kw)
    off = monte_carlo(Pf, DESIGN, feedforward=False, **kw)
    for i in (0, 5):
        one = simulate(Pf, DESIGN, reference="trajectory", scenario=mc.scenario[i],
                       friction_scale=float(mc.friction_scale[i]))
        assert mc.metrics["max_abs_error"][i] == pytest.approx(one.metrics["max_abs_error"], abs=1e-15)
    for k in mc.metrics:
        assert np.array_equal(mc.metrics[k], par.metrics[k])
    assert np.all(mc.metrics["max_abs_error"] < off.metrics["max_abs_error"])
    with_ff = metrics_table(Pf, {"H-inf": DESIGN}, references=["trajectory"], scenarios=["nominal"])
    without = metrics_table(Pf, {"H-inf": DESIGN}, references=["trajectory"], scenarios=["nominal"],
                            feedforward=False)
    assert with_ff != without
    t, r = _samples(TRAJ)
    uff = _model_feedforward(t)
    batch = run_batch([build_loop(P, DESIGN), build_loop(P, P.pid)], r, uff)
    assert np.array_equal(batch["theta"][1], run_loop(build_loop(P, P.pid), r, uff)["theta"])
    mech = simulate_mechanism(P.mechanism("nominal"), DESIGN.K, r, Ts, feedforward=uff)
    assert np.array_equal(mech.theta, simulate(P, DESIGN, reference="trajectory", feedforward=uff).theta)


def test_feedforward_against_solve_ivp_with_stiction_and_pid():
    t, r = _samples(TRAJ)
    uff = _model_feedforward(t)
    for ctrl in (DESIGN, P.pid):
        loop = build_loop(P, ctrl, scenario="load")
        ref = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16, uff=uff)
        assert np.max(np.abs(run_loop(loop, r, uff)["theta"] - ref)) < TOL["sim_vs_solve_ivp_abs"]


def test_feedforward_bad_input():
    t, _ = _samples(TRAJ)
    with pytest.raises(ValueError, match=r"feedforward has shape \(10,\); the run has 601 samples"):
        simulate(P, reference="trajectory", feedforward=np.zeros(10))
    bad = np.zeros(len(t))
    bad[7] = math.nan
    with pytest.raises(ValueError, match="non-finite entry at sample 7"):
        simulate(P, reference="trajectory", feedforward=bad)
    with pytest.raises(TypeError, match="feedforward='fast'"):
        simulate(P, reference="trajectory", feedforward="fast")
    with pytest.raises(ValueError, match="feedforward=True asks for the problem's feedforward"):
        simulate(P, reference="trajectory", feedforward=True)
    with pytest.raises(ValueError, match=r"uff has shape \(3, 2\)"):
        run_loop(build_loop(P), np.zeros(3), np.zeros((3, 2)))


def test_the_two_dof_design_of_the_built_in_problem():
    """hinfopt.twodof.TwoDofDesign from problems/index_table_2dof.toml, with its model feedforward."""
    from hinfopt.twodof import TwoDofDesign
    P2 = load_problem("index_table_2dof")
    d = P2.design()
    assert isinstance(d, TwoDofDesign)
    loop = build_loop(P2, d)
    assert loop.two_dof
    t, r = _samples(P2.reference("trajectory"))
    t, r = t[:301], r[:301]
    uff = P2.feedforward_signal("trajectory", t)
    ref = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16, uff=uff)
    assert np.max(np.abs(run_loop(loop, r, uff)["theta"] - ref)) < TOL["sim_vs_solve_ivp_abs"]
    res = simulate(P2, reference="trajectory")
    assert res.controller == "H-inf 2-DOF" and res.uff is not None
