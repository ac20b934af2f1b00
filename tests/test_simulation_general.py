"""The exact simulator on any linear mechanism with friction: two-mass, 2x2 axes, random plants.

Second routes: an independent per-sample ``solve_ivp`` loop with terminal events
(``benchmarks.bench_simulation.solve_ivp_loop``: full friction law, no zones, no
closed forms, DOP853 at rtol 1e-12), python-control's linear sampled-data loop,
and an independent re-implementation of Hanus' recursion from its definition.
"""

import dataclasses
import json
import math
from concurrent.futures import ThreadPoolExecutor

import control
import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import hinfopt
from benchmarks.bench_simulation import ReferenceChatter, solve_ivp_loop, two_axis_mechanism, two_mass_mechanism
from hinfopt.friction import Karnopp, Stribeck
from hinfopt.mechanism import FrictionSurface, Mechanism
from hinfopt.pid import PID
from hinfopt.problems import load_problem
from hinfopt.simulation import (MAX_SAMPLES, SimulationError, build_loop, make_loop, monte_carlo, run_loop,
                                simulate, simulate_mechanism)
from plants import TWO_MASS_LOAD_TOML
from tolerances import TOL

P = load_problem("index_table")
Ts = P.Ts
Q = P.sensor.quantization
FR = Stribeck(coulomb=0.004, static=0.008, stribeck_velocity=0.02)   # N·m on the two-mass rig


def _two_mass_controller(sensing="load"):
    """A stabilizing loop-shaping controller for the two-mass rig (checked: closed-loop poles inside |z| < 1)."""
    G = two_mass_mechanism(sensing=sensing).plant()
    d = hinfopt.ncfsyn(G, hinfopt.LeadWeight(kp=20.0, wz=10.0).tf(), gamma_rel=1.2)
    Kd = hinfopt.discretize(d.K, Ts)
    cl = control.feedback(control.c2d(G, Ts, "zoh") * Kd)
    assert np.max(np.abs(np.linalg.eigvals(cl.A))) < 1
    return Kd


KD_LOAD = _two_mass_controller("load")


def _diag(pid, axes=2):
    K = pid.discrete(Ts)
    return control.ss(*(sla.block_diag(*([np.asarray(M, float)] * axes)) for M in (K.A, K.B, K.C, K.D)), Ts)


def _agree(loop, r, **kw):
    """max |θ − θ_ref| against the independent solve_ivp loop, and both runs."""
    ours = run_loop(loop, r)
    ref = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-15, full=True)
    return float(np.max(np.abs(ours["theta"] - ref["theta"]))), ours, ref


# ------------------------------------------------------------------ the rigid servo as a Mechanism
def test_problem_and_mechanism_entry_points_agree():
    mech = P.mechanism("load")
    r = np.full(1501, 0.4)
    a = simulate(P, P.design(), reference="step", scenario="load")
    b = simulate_mechanism(mech, P.design().K, r, Ts)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.u, b.u)
    assert a.metrics["steady_state_error"] == pytest.approx(3.04e-4, abs=5e-6)   # the README's 3.0e-4 rad
    json.dumps(a.to_dict(), allow_nan=False)


# ------------------------------------------------------------------ linear: python-control's loop
@pytest.mark.parametrize("case", ["two_mass_load", "two_axis"])
def test_linear_loop_equals_python_control(case):
    """No friction, no saturation, ideal sensor: the loop is linear; c2d(zoh) + feedback + forced_response."""
    if case == "two_mass_load":
        mech = two_mass_mechanism(saturation=1e9)
        Kd = KD_LOAD
        r = np.full(400, 0.3)
    else:
        mech = two_axis_mechanism(saturation=(1e9, 1e9))
        Kd = _diag(P.pid)
        r = np.column_stack([np.full(400, 0.3), np.linspace(0, -0.2, 400)])
    res = simulate_mechanism(mech, Kd, r, Ts)
    Gd = control.c2d(mech.plant(), Ts, "zoh")
    p = mech.n_outputs
    cl = control.feedback(Gd * Kd, np.eye(p))
    t = np.arange(len(r)) * Ts
    y = control.forced_response(cl, t, r.T if r.ndim == 2 else r).outputs
    assert np.max(np.abs(res.theta - (y.T if p > 1 else y))) < TOL["sim_linear_vs_control_abs"]


# ------------------------------------------------------------------ two-mass rig vs solve_ivp
@pytest.mark.parametrize("where", ["motor", "load", "both"])
def test_two_mass_stick_slip_vs_solve_ivp(where):
    mech = two_mass_mechanism(FR if where in ("motor", "both") else None,
                              FR.scaled(2.0) if where in ("load", "both") else None, quantization=Q, saturation=2.0)
    r = np.full(250, 0.3)
    err, ours, ref = _agree(make_loop(mech, KD_LOAD, Ts), r)
    assert err < TOL["sim_vs_solve_ivp_abs"]
    assert np.any(np.abs(ours["u"]) > 2.0)                       # saturated
    assert ours["stick_slip_events"].sum() >= 1 and ref["stuck"][1:].any()   # it sticks and breaks away


def test_two_mass_load_sticks_while_motor_winds_up_the_shaft():
    """Load held by a large static friction while the motor turns: the shaft twists until its torque
    exceeds the load's static level, then the load breaks away (a breakaway inside an interval)."""
    load = Karnopp(coulomb=0.01, static=0.04)
    mech = two_mass_mechanism(None, load, sensing="motor", quantization=Q, saturation=5.0)
    pid = PID(kp=20.0, ki=50.0, kd=0.5, derivative_filter=0.002)
    r = np.full(300, 0.3)
    err, ours, ref = _agree(make_loop(mech, pid, Ts), r)
    assert err < TOL["sim_vs_solve_ivp_abs"]
    load_stuck = ref["stuck"][:, 0]
    motor_moving = np.abs(ref["x"][:, 1]) > 1e-2
    assert np.sum(load_stuck & motor_moving) >= 5                # one side sticks while the other moves
    assert np.all(ours["x"][load_stuck, 3] == 0.0)               # the simulator holds it exactly
    assert np.any(~load_stuck[1:])                                # and the load breaks away later
    twist = ours["x"][:, 0] - ours["x"][:, 2]
    first_free = int(np.argmax(~load_stuck[1:])) + 1
    assert abs(twist[first_free]) > 0.9 * load.static / 1.0      # k = 1 N·m/rad: twist ~ F_s / k at breakaway




@pytest.mark.parametrize("quantization", [0.0, 1e-5])
def test_coulomb_breakaway_tie_vs_solve_ivp(tmp_path, quantization):
    """F_s = F_c on the load: at the breakaway (t = 3.5e-4 s, shaft torque = F_s) the slip velocity
    starts at 0 with the rate c·b (|f| − F_c) = 0, which rounds to −1 ulp (−4.4e-16 rad/s² against
    terms of 3.3). The tie rule (hinfopt.simkernel.TIE_RTOL) keeps the breakaway: one breakaway in
    the first interval, not stop, stick, break away, ... at one instant until the event limit."""
    path = tmp_path / "two_mass_load.toml"
    path.write_text(TWO_MASS_LOAD_TOML.replace("quantization = 1.0e-5", f"quantization = {quantization!r}"))
    prob = load_problem(path)
    res = simulate(prob, prob.design(), reference="step", scenario="nominal")
    assert len(res.t) == 1001 and np.all(np.isfinite(res.x))      # it completes (it raised "chattered" at t=0)
    err, ours, ref = _agree(build_loop(prob, prob.design(), scenario="nominal"), res.r)
    assert np.array_equal(ours["theta"], res.theta)
    assert err < TOL["sim_coulomb_tie_vs_solve_ivp_abs"]
    assert ours["stick_slip_events"][0] == 1                        # the breakaway at t = 3.5e-4 s, once
    assert np.array_equal(ours["x"][:, 3] == 0.0, ref["stuck"][:, 0])   # stuck exactly where the reference is


# ------------------------------------------------------------------ 2x2 axes vs solve_ivp
def test_two_axis_mimo_vs_solve_ivp():
    mech = two_axis_mechanism(P.friction, P.friction.scaled(1.5), quantization=(Q, Q), saturation=(5.0, 3.0))
    t = np.arange(300) * Ts
    r = np.column_stack([np.where(t > 0, 0.4, 0.0), -0.2 * np.minimum(t / 0.3, 1.0)])
    err, ours, ref = _agree(make_loop(mech, P.pid, Ts), r)
    assert err < TOL["sim_vs_solve_ivp_abs"]
    assert ours["theta"].shape == (300, 2) and np.any(np.abs(ours["u"][:, 0]) > 5.0)
    assert ours["stick_slip_events"].sum() >= 2
    # an LTI MIMO controller with Hanus' conditioning (D of the diagonal PID is invertible)
    loop = make_loop(mech, _diag(P.pid), Ts, anti_windup="hanus")
    err_h, _, _ = _agree(loop, r[:150])
    assert err_h < TOL["sim_vs_solve_ivp_abs"]


# ------------------------------------------------------------------ random mechanisms (property)
@st.composite
def _mechanisms(draw):
    mimo = draw(st.booleans())
    masses = 2 if (mimo or draw(st.booleans())) else 1
    n = 2 * masses
    A = np.zeros((n, n))
    J = [draw(st.floats(0.5e-3, 5e-3)) for _ in range(masses)]
    for i in range(masses):
        A[2 * i, 2 * i + 1] = 1.0
        A[2 * i + 1, 2 * i + 1] = -draw(st.floats(0.0, 0.02)) / J[i]
    if masses == 2:
        k = draw(st.floats(0.2, 3.0))
        A[1, 0] += -k / J[0]
        A[1, 2] += k / J[0]
        A[3, 0] += k / J[1]
        A[3, 2] += -k / J[1]
    m = 2 if mimo else 1
    B = np.zeros((n, m))
    B[1, 0] = 0.05 / J[0]
    if mimo:
        B[3, 1] = 0.05 / J[1]
        B[3, 0] = draw(st.floats(-0.3, 0.3)) * 0.05 / J[1]
    C = np.zeros((m, n))
    C[0, 0] = 1.0
    if mimo:
        C[1, 2] = 1.0
    surfaces = []
    for i in draw(st.sampled_from([(0,), (masses - 1,), (0, 1)] if masses == 2 else [(0,)])):
        fc = draw(st.floats(1e-3, 8e-3))
        law = (Stribeck(coulomb=fc, static=fc * draw(st.floats(1.0, 2.5)), stribeck_velocity=draw(st.floats(5e-3, 0.1)))
               if draw(st.booleans()) else Karnopp(coulomb=fc, static=fc * draw(st.floats(1.0, 2.5))))
        e = np.zeros(n)
        e[2 * i + 1] = 1.0
        surfaces.append(FrictionSurface(f"s{i}", e / J[i], e, law))
    mech = Mechanism.make(A, B, C, surfaces=surfaces, saturation=draw(st.floats(0.5, 5.0)),
                          quantization=draw(st.sampled_from([0.0, Q])))
    pid = PID(kp=draw(st.floats(2.0, 20.0)), ki=draw(st.floats(0.0, 40.0)), kd=draw(st.floats(0.05, 0.4)),
              derivative_filter=0.002)
    return mech, pid


@pytest.mark.slow
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mechanisms(), st.floats(0.05, 0.5))
def test_random_mechanisms_agree_with_solve_ivp(case, amplitude):
    mech, pid = case
    r = np.full((60, mech.n_outputs), amplitude)
    r[:, -1] *= -1
    r = r[:, 0] if mech.n_outputs == 1 else r
    try:
        err, ours, _ = _agree(make_loop(mech, pid, Ts), r)
    except ReferenceChatter as exc:
        # the reference chatters at a breakaway within rounding of the static level (measured on
        # a 2x2 two-mass case: the simulator resolves it); compare every sample it does resolve
        assume(exc.sample >= 10)
        err, ours, _ = _agree(make_loop(mech, pid, Ts), r[:exc.sample + 1])
    assert np.all(np.isfinite(ours["x"]))
    assert err < TOL["sim_vs_solve_ivp_abs"] * max(1.0, float(np.max(np.abs(ours["theta"]))))


# ------------------------------------------------------------------ Hanus on the tuned lead design
def test_hanus_overshoot_is_the_recursion_not_a_defect():
    """Tuned design (eps 0.30, kp 464, wz 248), saturated 0.4 rad step: Hanus overshoots a little, plain not.

    Measured (this simulator and the previous release alike): overshoot 0 % -> 3.2 % (nominal),
    2.3 % -> 6.8 % (load); the 44 % / 52 % once reported are reproduced by neither.

    Evidence: (1) the controller outputs of the simulated run are reproduced sample by sample by an
    independent implementation of x⁺ = (A − B D⁻¹ C) x + B D⁻¹ sat(u) fed with the run's measurements;
    (2) the plant response agrees with the independent solve_ivp loop (its own Hanus code); (3) the
    conditioned "equivalent error" D⁻¹ sat(u) is tiny against the real error during saturation, so the
    state forgets the error: windup removal cannot help a controller that has no integrator."""
    d = P.design(eps=0.30, kp=464.0, wz=248.0)
    plain = simulate(P, d, reference="step", duration=0.4)
    hanus = simulate(P, d, reference="step", duration=0.4, anti_windup="hanus")
    assert plain.metrics["saturated_fraction"] > 0 and hanus.metrics["saturated_fraction"] > 0
    assert plain.metrics["overshoot"] < 0.01 and 0.02 < hanus.metrics["overshoot"] < 0.05   # measured 0, 0.032
    Kd = hinfopt.discretize(d.K, Ts)
    A, B, C, D = (np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    x = np.zeros(A.shape[0])
    u_ref = np.empty(len(hanus.t))
    for k, (rk, yk) in enumerate(zip(hanus.r, hanus.y)):
        u = float(C[0] @ x + D[0, 0] * (rk - yk))
        u_ref[k] = u
        x = (A - B @ C / D[0, 0]) @ x + B[:, 0] / D[0, 0] * min(max(u, -5.0), 5.0)
    assert np.max(np.abs(u_ref - hanus.u)) < 1e-9 * np.max(np.abs(hanus.u))
    loop = build_loop(P, d, anti_windup="hanus")
    ref = solve_ivp_loop(loop, hanus.r[:150], rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(ref - hanus.theta[:150])) < TOL["sim_vs_solve_ivp_abs"]
    sat = np.abs(hanus.u) > 5.0
    assert np.max(5.0 / abs(D[0, 0])) < 0.05 * np.max(np.abs(hanus.r - hanus.y)[sat])


# ------------------------------------------------------------------ robustness of inputs
def test_refusals():
    with pytest.raises(ValueError, match="above the limit of 2000000"):
        simulate(P, duration=1e7)
    fast = dataclasses.replace(P, sampling=dataclasses.replace(P.sampling, Ts=1e-7))
    with pytest.raises(ValueError, match="samples, above the limit"):
        simulate(fast, P.pid)
    stiff = dataclasses.replace(P, scenarios={**P.scenarios, "stiff": dataclasses.replace(
        P.scenarios["nominal"], time_constant_scale=1e-12)})
    with pytest.raises(SimulationError, match="too stiff"):
        simulate(stiff, P.pid, scenario="stiff")
    with pytest.raises(SimulationError, match="too stiff"):   # monte_carlo raises where simulate raises
        monte_carlo(stiff, P.pid, n_runs=2, scenarios=["stiff"])
    with pytest.raises(TypeError, match="executor=42"):
        monte_carlo(P, n_runs=2, executor=42)
    with pytest.raises(ValueError, match="saturation"):
        Mechanism.make([[0.0]], [[1.0]], [[1.0]], saturation=math.nan)
    with pytest.raises(ValueError, match=r"shape \(10, 3\)"):
        simulate_mechanism(two_axis_mechanism(), P.pid, np.zeros((10, 3)), Ts)
    with pytest.raises(ValueError, match="as many inputs as outputs"):
        simulate_mechanism(Mechanism.make(np.eye(2) * -1, np.ones((2, 1)), np.eye(2), saturation=1.0),
                           P.pid, np.zeros((5, 2)), Ts)
    with pytest.raises(ValueError, match="square invertible D"):
        make_loop(two_axis_mechanism(), control.ss(np.zeros((1, 1)), np.zeros((1, 2)), np.zeros((2, 1)),
                                                   np.zeros((2, 2)), Ts), Ts, anti_windup="hanus")
    assert MAX_SAMPLES == 2_000_000


def test_monte_carlo_chunks_executor_and_json():
    kw = dict(n_runs=9, reference="trajectory", seed=2, chunk_size=4)
    serial = monte_carlo(P, P.design(), **kw)
    with ThreadPoolExecutor(2) as ex:
        par = monte_carlo(P, P.design(), executor=ex, **kw)
    for k in serial.metrics:
        assert np.array_equal(serial.metrics[k], par.metrics[k])
        assert np.all(np.isfinite(serial.metrics[k][np.isfinite(serial.metrics[k]) | (k != "settling_time")]))
    json.dumps(serial.to_dict(), allow_nan=False)


def test_monte_carlo_runs_are_the_single_runs():
    """The multi-run kernel (one compiled call per scenario, its true outputs formed after each run)
    gives each run's metrics as :func:`simulate` with that run's scenario and friction factor: the same
    samples, so the same numbers (``steady_state_error`` to the rounding of the mean over a batch)."""
    mc = monte_carlo(P, P.design(), n_runs=8, reference="trajectory", seed=3)
    for i, (sc, f) in enumerate(zip(mc.scenario, mc.friction_scale)):
        one = simulate(P, P.design(), reference="trajectory", scenario=sc, friction_scale=float(f)).metrics
        for k, v in one.items():
            if k == "steady_state_error":
                assert mc.metrics[k][i] == pytest.approx(v, rel=1e-13, abs=1e-18)
            else:
                assert mc.metrics[k][i] == v, (sc, f, k)


def test_configuration_tables_of_the_rigid_servo():
    """The per-configuration propagators against the servo written out by hand (eq. (19))."""
    from hinfopt.simulation import _tables
    k, T = 1.52, 0.009
    mech = P.mechanism("nominal")
    tb = _tables(mech, Ts)
    # sliding (cfg 0): z = (θ, ω, v, 1, d F_c), ω' = (k (v - d F_c) - ω) / T
    M = np.zeros((5, 5))
    M[0, 1] = 1.0
    M[1, 1], M[1, 2], M[1, 4] = -1 / T, k / T, -k / T
    assert np.allclose(tb.PhiT[0], sla.expm(M * Ts)[:2], rtol=1e-13, atol=1e-15)
    assert np.allclose(tb.Phih[0], sla.expm(M * tb.hsub[0])[:2], rtol=1e-13, atol=1e-15)
    # stuck (cfg 1): the table holds still, the holding force is the drive v (volts), nothing moves
    assert bool(tb.frozen[1]) and not bool(tb.frozen[0])
    # f = v - ω/k (ω = 0 when stuck); the last column multiplies d F_c, which is 0 for a stuck surface
    assert np.allclose(tb.Hz[1, 0, :4], [0, -1 / k, 1, 0], atol=1e-15)
