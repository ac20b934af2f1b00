"""The exact sampled-data servo simulator and the paper's experiments in simulation."""

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import control
import numpy as np
import pytest

import hinfopt
from benchmarks.bench_simulation import solve_ivp_loop
from hinfopt.describing import dead_band
from hinfopt.friction import Karnopp, LuGre
from hinfopt.pid import PID
from hinfopt.problems import ProblemError, load_problem
from hinfopt.simulation import (build_loop, metrics_table, monte_carlo, replace_friction, run_batch, run_loop,
                                simulate)
from tolerances import TOL

P = load_problem("index_table")
DESIGN = P.design()
K0 = abs(float(np.real(control.dcgain(DESIGN.K))))   # |K(0)| = 48.9 V/rad (K of eq. (21))
Q = P.sensor.quantization


def _samples(ref):
    t = np.arange(int(round(ref.duration / P.Ts)) + 1) * P.Ts
    return ref(t)


# ------------------------------------------------------------------ exactness
@pytest.mark.parametrize("controller", ["hinf", "pid"])
@pytest.mark.parametrize("reference", ["trajectory", "step"])
def test_converges_to_tight_solve_ivp_reference(controller, reference):
    """Stribeck stick-slip, events inside intervals: vs solve_ivp at rtol 1e-12 with events."""
    ctrl = DESIGN if controller == "hinf" else P.pid
    r = _samples(P.reference(reference))
    if reference == "step":
        r = r[:751]  # 1.5 s: transient, sticking and (PID) the first breakaways
    ref = solve_ivp_loop(build_loop(P, ctrl), r, rtol=1e-12, atol=1e-16)
    fine = run_loop(build_loop(P, ctrl, stribeck_steps=256), r)["theta"]
    coarse = run_loop(build_loop(P, ctrl), r)["theta"]
    assert np.max(np.abs(fine - ref)) < TOL["sim_vs_solve_ivp_abs"]
    assert np.max(np.abs(coarse - ref)) < TOL["sim_vs_solve_ivp_abs"]
    assert np.max(np.abs(coarse - fine)) < TOL["sim_refine_abs"]


def test_spring_and_karnopp_against_solve_ivp():
    """The coupled (spring) closed form with its root-found events, Karnopp friction."""
    p = dataclasses.replace(P, friction=Karnopp(coulomb=0.004, static=0.008))
    for sc in ("spring_high", "load"):
        for ctrl in (DESIGN, p.pid):
            loop = build_loop(p, ctrl, scenario=sc)
            r = _samples(p.reference("trajectory"))
            ref = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16)
            assert np.max(np.abs(run_loop(loop, r)["theta"] - ref)) < TOL["sim_vs_solve_ivp_abs"]


def test_lugre_converges_and_settles():
    p = dataclasses.replace(P, friction=LuGre(coulomb=0.004, static=0.008, stribeck_velocity=0.002,
                                               sigma0=4000.0, sigma1=5.0))
    a = simulate(p, reference="step", duration=0.4, lugre_substeps=64)
    b = simulate(p, reference="step", duration=0.4, lugre_substeps=256)
    assert np.max(np.abs(a.theta - b.theta)) < TOL["lugre_refine_abs"]
    # LuGre's steady friction is the Stribeck level: the H-inf error stays in the same dead band
    assert b.metrics["steady_state_error"] < 0.008 / K0 + Q


# -------------------------------------------------------- the paper's experiments
def test_hinf_step_saturates_settles_in_dead_band_no_limit_cycle():
    res = simulate(P, DESIGN, reference="step")
    assert np.max(np.abs(res.u)) > P.actuator.saturation            # paper Fig. 9: saturates at first
    assert res.metrics["saturated_fraction"] > 0
    assert np.all(np.abs(res.u_applied) <= P.actuator.saturation)
    band = dead_band(DESIGN.K, P.friction.static)                    # eq. (16) at w = 0: F_s/|K(0)|
    assert 0 < res.metrics["steady_state_error"] <= band + Q / 2
    assert res.metrics["limit_cycle_amplitude"] == 0.0 and res.metrics["stick_slip_events"] == 0
    assert res.metrics["overshoot"] < 1e-3
    # second route for the final state: at rest, the controller output balances less than F_s
    assert abs(res.u[-1]) <= P.friction.static and res.omega[-1] == 0.0


def test_pid_hunts_hinf_does_not():
    """Paper Fig. 7: integral action + stiction = sustained limit cycle near the target."""
    pid = simulate(P, P.pid, reference="step", duration=6.0)
    hinf = simulate(P, DESIGN, reference="step", duration=6.0)
    assert pid.metrics["stick_slip_events"] >= 3                      # breakaways in the last 1.5 s
    assert pid.metrics["limit_cycle_amplitude"] > 3 * Q                # several encoder counts
    assert pid.metrics["limit_cycle_amplitude"] < 1e-3                 # "near the reference position"
    assert hinf.metrics["stick_slip_events"] == 0 and hinf.metrics["limit_cycle_amplitude"] == 0.0
    # sustained: breakaways keep coming in every second after the transient
    t_break = pid.t[1:][np.diff((pid.omega != 0).astype(int)) == 1]
    assert all(np.any((t_break >= a) & (t_break < a + 1.0)) for a in (2.0, 3.0, 4.0, 5.0))


def test_load_raises_sse_stays_stable():
    nom = simulate(P, DESIGN, reference="step", scenario="nominal").metrics
    load = simulate(P, DESIGN, reference="step", scenario="load").metrics
    assert load["steady_state_error"] > nom["steady_state_error"]       # paper sec. 5: 1e-5 -> 1.7e-4
    band = dead_band(DESIGN.K, P.friction.static * P.scenarios["load"].friction_scale)
    assert load["steady_state_error"] <= band + Q / 2
    assert load["limit_cycle_amplitude"] == 0.0 and math.isfinite(load["settling_time"])


@pytest.mark.parametrize("scenario", ["spring_low", "spring_high"])
def test_springs_rejected_to_the_high_gain_bound(scenario):
    """A constant opposing torque s leaves e = s/|K(0)| (eq. (16), w = 0), within the dead band."""
    res = simulate(P, DESIGN, reference="step", scenario=scenario)
    sc = P.scenarios[scenario]
    theta_end = res.theta[-1]
    torque = sc.spring_torque_start + sc.spring_rate * theta_end
    e_end = res.r[-1] - theta_end
    assert abs(e_end - torque / K0) <= P.friction.static / K0 + Q     # attenuated by |K(0)| = 48.9
    assert res.metrics["limit_cycle_amplitude"] == 0.0 and res.omega[-1] == 0.0
    assert res.metrics["settling_time"] < 0.2                         # into the scenario's settling band


def test_hanus_removes_windup_of_an_integrating_weight():
    """W1 = kp (s/wz + 1)(s + wi)/s: K integrates; the self-conditioned form stops the windup."""
    s = control.tf("s")
    W1 = 70.0 * (s / 105.0 + 1) * (s + 10.0) / s
    d = hinfopt.ncfsyn(P.plant, W1, gamma_rel=1.3)
    plain = simulate(P, d, reference="step", anti_windup="none")
    hanus = simulate(P, d, reference="step", anti_windup="hanus")
    unsat = dataclasses.replace(P, actuator=dataclasses.replace(P.actuator, saturation=1e6))
    linear = simulate(unsat, d, reference="step")          # the overshoot the linear loop has anyway
    assert plain.metrics["saturated_fraction"] > 0 and hanus.metrics["saturated_fraction"] > 0
    assert linear.metrics["saturated_fraction"] == 0
    assert plain.metrics["overshoot"] > 2 * linear.metrics["overshoot"]        # windup
    assert hanus.metrics["overshoot"] <= linear.metrics["overshoot"]           # windup removed
    assert hanus.metrics["settling_time"] < plain.metrics["settling_time"]
    # unsaturated, the two forms are the same controller: small step, identical runs
    p_small = dataclasses.replace(P, references={"small": dataclasses.replace(P.references["step"],
                                                                               amplitude=1e-3)})
    a = simulate(p_small, d, reference="small", anti_windup="none")
    b = simulate(p_small, d, reference="small", anti_windup="hanus")
    assert np.max(np.abs(a.u)) < P.actuator.saturation
    assert np.allclose(a.theta, b.theta, rtol=0, atol=1e-12)


def test_pid_anti_windup_reduces_overshoot():
    base = dict(kp=30.0, ki=1000.0, kd=0.4, derivative_filter=0.002)
    ov = {aw: simulate(P, PID(**base, anti_windup=aw), reference="step", duration=1.0).metrics["overshoot"]
          for aw in ("none", "clamping", "back_calculation")}
    assert ov["clamping"] < ov["none"] and ov["back_calculation"] < ov["none"]


def test_computation_delay_shifts_the_applied_voltage():
    p = dataclasses.replace(P, sampling=dataclasses.replace(P.sampling, computation_delay=True))
    res = simulate(p, reference="trajectory")
    assert res.u_applied[0] == 0.0
    assert np.allclose(res.u_applied[1:], np.clip(res.u[:-1], -5, 5))
    assert res.metrics["max_abs_error"] > simulate(P, reference="trajectory").metrics["max_abs_error"]


def test_controller_forms_agree():
    """NcfDesign, its continuous K and K discretized by hand give the same run."""
    a = simulate(P, DESIGN, reference="trajectory")
    b = simulate(P, DESIGN.K, reference="trajectory")
    c = simulate(P, hinfopt.discretize(DESIGN.K, P.Ts, method="tustin"), reference="trajectory")
    assert np.array_equal(a.theta, b.theta) and np.allclose(a.theta, c.theta, atol=1e-12)
    # another realization (a transfer function) rounds differently; with the encoder that can flip a
    # count (a discontinuity of the loop), so compare on an ideal sensor
    ideal = dataclasses.replace(P, sensor=dataclasses.replace(P.sensor, quantization=0.0))
    e = simulate(ideal, DESIGN, reference="trajectory")
    f = simulate(ideal, control.ss2tf(DESIGN.K), reference="trajectory")
    assert np.allclose(e.theta, f.theta, atol=TOL["realization_abs"])


def test_quantization_and_ideal_sensor():
    res = simulate(P, reference="step")
    assert np.allclose(res.y / Q, np.round(res.y / Q), atol=1e-6)
    assert np.max(np.abs(res.y - res.theta)) <= Q / 2 * (1 + 1e-9)


# ------------------------------------------------------------- many runs
@pytest.mark.parametrize("ctrl", ["hinf", "pid"])
def test_run_batch_equals_run_loop(ctrl):
    c = DESIGN if ctrl == "hinf" else P.pid
    loops = [replace_friction(build_loop(P, c, scenario=s), P.friction.scaled(f))
             for s in P.scenarios for f in (0.5, 2.0)]
    r = _samples(P.reference("step"))[:1001]
    batch = run_batch(loops, r)
    for i, lp in enumerate(loops):
        one = run_loop(lp, r)
        assert np.max(np.abs(batch["theta"][i] - one["theta"])) < TOL["batch_vs_single_abs"]
        assert np.array_equal(batch["stick_slip_events"][i], one["stick_slip_events"])
    mixed = run_batch([build_loop(P, DESIGN), build_loop(P, P.pid)], r)   # any loops may share a batch
    assert np.array_equal(mixed["theta"][1], run_loop(build_loop(P, P.pid), r)["theta"])


def test_monte_carlo_executor_matches_serial():
    kw = dict(n_runs=12, reference="trajectory", seed=3, chunk_size=5)
    serial = monte_carlo(P, DESIGN, **kw)
    with ThreadPoolExecutor(2) as ex:
        par = monte_carlo(P, DESIGN, executor=ex, **kw)
    for k in serial.metrics:
        assert np.array_equal(serial.metrics[k], par.metrics[k])
    one = simulate(P, DESIGN, reference="trajectory", scenario=serial.scenario[4],
                   friction_scale=float(serial.friction_scale[4]))
    assert abs(serial.metrics["max_abs_error"][4] - one.metrics["max_abs_error"]) < TOL["batch_vs_single_abs"]
    assert np.all((serial.friction_scale >= 0.5) & (serial.friction_scale <= 2.0))


def test_metrics_table_lists_both_controllers():
    table = metrics_table(P, references=["step"], scenarios=["nominal"])
    assert "H-inf" in table.splitlines()[0] and "PID" in table.splitlines()[0]
    assert len(table.splitlines()) == 2 + 6


# ------------------------------------------------------------- bad input
def test_bad_input():
    with pytest.raises(ProblemError, match=r"known scenarios: \['load', 'nominal', 'spring_high', 'spring_low'\]"):
        simulate(P, scenario="heavy")
    with pytest.raises(ProblemError, match=r"known references: \['step', 'trajectory'\]"):
        simulate(P, reference="ramp")
    with pytest.raises(ValueError, match="duration=-1"):
        simulate(P, duration=-1.0)
    with pytest.raises(ValueError, match="anti_windup='clamp'"):
        simulate(P, anti_windup="clamp")
    with pytest.raises(ValueError, match="dt=0.001 does not match"):
        simulate(P, control.ss(hinfopt.discretize(DESIGN.K, 0.001)))
    with pytest.raises(TypeError, match="controller="):
        simulate(P, controller="pid")
    with pytest.raises(TypeError, match="problem must be"):
        simulate("index_table")


def test_phase_plane_plot_fig7():
    import matplotlib
    matplotlib.use("Agg")
    from hinfopt.plotting import phase_plane, time_response
    runs = {"H-inf": simulate(P, DESIGN, duration=6.0), "PID": simulate(P, P.pid, duration=6.0)}
    ax = phase_plane(runs, start=2.0)
    hinf_line, pid_line = ax.get_lines()[:2]
    # H-inf rests at one point of the plane; the PID circles (hunting, Fig. 7)
    assert np.ptp(hinf_line.get_xdata()) == 0.0 and np.ptp(hinf_line.get_ydata()) == 0.0
    assert np.ptp(pid_line.get_xdata()) > 3 * Q and np.ptp(pid_line.get_ydata()) > 0
    top, bottom = time_response(runs["H-inf"])
    assert np.max(np.abs(bottom.get_lines()[1].get_ydata())) == P.actuator.saturation


def test_multi_run_kernel_equals_one_run_at_a_time():
    """The compiled multi-run kernel (Monte Carlo) against run_loop on replace_friction loops: its
    per-run friction arrays are exactly the scaled laws' (bit for bit), and so are the runs."""
    from hinfopt.simulation import _run_scaled, _scaled_levels, _surface_levels
    factors = np.array([0.5, 0.73, 1.0, 1.9])
    r = _samples(P.reference("step"))[:801]
    for sc in ("nominal", "spring_high"):
        for ctrl in (DESIGN, P.pid):
            base = build_loop(P, ctrl, scenario=sc)
            FcR, FsR, dFR, zoneR = _scaled_levels(base, factors)
            theta, u, ev = _run_scaled(base, factors, r[:, None], np.zeros((len(r), 1)))
            for i, f in enumerate(factors):
                one = replace_friction(base, P.friction.scaled(float(f)))
                _, _, Fc, Fs, dF, _, _, zone = _surface_levels(one.mechanism)
                assert np.array_equal(FcR[i], Fc) and np.array_equal(FsR[i], Fs)
                assert np.array_equal(dFR[i], dF) and np.array_equal(zoneR[i], zone)
                out = run_loop(one, r)
                assert np.max(np.abs(theta[i, :, 0] - out["theta"])) < TOL["batch_vs_single_abs"]
                assert np.array_equal(u[i, :, 0], out["u"]) and np.array_equal(ev[i], out["stick_slip_events"])
