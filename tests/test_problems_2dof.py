"""Problem files with ``[two_dof]`` and ``[feedforward]``: parsing, refusals, feedforward gains and
signals against independent constructions, tuned values, the 2-DOF design call and the built-in
``index_table_2dof``.

Independent routes: the rigid servo's inverse written by hand from Choi & Kim (1996) eq. (19),
``u = (ṙ + T r̈)/k``; the Taylor coefficients of ``G⁻¹`` by Cauchy's integral on a small circle,
evaluated with python-control's ``sys(s)`` at complex ``s``; polynomial derivatives by
``numpy.polynomial``; reference derivatives by finite differences.
"""

import dataclasses
import json
import math
import re
import sys
import types

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.problems import Feedforward, FeedforwardGains, ProblemError, _builtin_dir, load_problem

TWO_DOF = """
[two_dof]
rho = 1.5
reference_model = { type = "second_order", bandwidth = 60.0, damping = 0.9 }
"""
MODEL_FF = """
[feedforward]
type = "model"
friction = true
"""


def _text(name="index_table"):
    return (_builtin_dir() / f"{name}.toml").read_text()


def _load(tmp_path, text):
    path = tmp_path / "p.toml"
    path.write_text(text)
    return load_problem(path)


def _with(tmp_path, extra, name="index_table"):
    return _load(tmp_path, _text(name) + extra)


SMALL = """
[problem]
name = "small"
[plant]
{plant}
[weights]
W1 = {{ type = "lead", kp = 70.0, wz = 105.0 }}
[synthesis]
gamma_rel = 1.2
[sampling]
Ts = 0.002
[actuator]
saturation = 5.0
[sensor]
quantization = 0.0
[friction]
model = "coulomb"
coulomb = 0.004
[references.trajectory]
type = "quintic"
amplitude = 1.0
transition = 0.8
duration = 1.2
[scenarios.nominal]
[pid]
kp = 30.0
ki = 0.0
kd = 0.0
"""


def _plant(plant):
    """A small problem file around the [plant] table ``plant`` (Coulomb friction 0.004 V)."""
    return SMALL.format(plant=plant)


def _taylor_by_cauchy(G, radius, n=64):
    """``(k_v, k_a)`` of ``G⁻¹(s) = k_v s + k_a s² + …`` as the mean of ``G⁻¹(s)/s`` and ``G⁻¹(s)/s²`` over
    a circle of ``radius`` (trapezoidal rule, exact up to the term s^(n-1) of the Laurent series)."""
    s = radius * np.exp(2j * np.pi * (np.arange(n) + 0.5) / n)
    F = [np.linalg.inv(np.atleast_2d(np.asarray(G(x)))) for x in s]
    kv = np.mean([Fi / x for Fi, x in zip(F, s)], axis=0)
    ka = np.mean([Fi / x**2 for Fi, x in zip(F, s)], axis=0)
    return kv.real, ka.real, max(np.abs(kv.imag).max(), np.abs(ka.imag).max())


# ----------------------------------------------------------------- parsing
def test_two_dof_and_feedforward_parse(tmp_path):
    p = _with(tmp_path, TWO_DOF + MODEL_FF)
    assert p.two_dof.rho == 1.5
    rm = p.two_dof.reference_model
    assert (rm.type, rm.bandwidth, rm.damping) == ("second_order", 60.0, 0.9)
    assert p.feedforward == Feedforward(type="model", friction=True)
    # T_ref against the transfer function written out: 60^2/(s^2 + 2*0.9*60 s + 60^2), per axis
    s = 1j * np.array([0.0, 10.0, 60.0, 500.0])
    direct = 3600.0 / (s**2 + 108.0 * s + 3600.0)
    got = np.array([complex(np.squeeze(rm.system(1)(x))) for x in s])
    np.testing.assert_allclose(got, direct, rtol=1e-13)
    T2 = rm.system(2)
    assert T2.ninputs == T2.noutputs == 2
    np.testing.assert_allclose(np.asarray(T2(1j * 10.0)), np.eye(2) * direct[1], rtol=1e-13, atol=1e-15)
    first = dataclasses.replace(rm, type="first_order", damping=None)
    np.testing.assert_allclose(complex(np.squeeze(first.system()(1j * 60.0))), 60.0 / (60j + 60.0), rtol=1e-14)
    json.dumps(p.to_dict(), allow_nan=False)
    assert p.to_dict()["two_dof"]["reference_model"]["bandwidth"] == 60.0


def test_index_table_is_unchanged():
    """The paper's problem has neither table and keeps its three tuned values."""
    p = load_problem("index_table")
    assert p.two_dof is None and p.feedforward is None
    assert p.parameters() == {"W1.kp": 70.0, "W1.wz": 105.0, "eps": 0.53}
    assert p.feedforward_signal("trajectory", np.arange(3) * p.Ts) is None
    with pytest.raises(ProblemError, match=r"has no \[feedforward\] table"):
        p.feedforward_gains()


@pytest.mark.parametrize("extra,message", [
    (TWO_DOF.replace("bandwidth", "bandwith"),
     "unknown key 'bandwith' in [two_dof.reference_model] (did you mean 'bandwidth'?)"),
    (TWO_DOF.replace("rho = 1.5", "rho = 1.5\nmu = 1"), "unknown key 'mu' in [two_dof]"),
    (TWO_DOF.replace("rho = 1.5", "rho = 0.0"), "two_dof.rho=0.0 is not allowed"),
    (TWO_DOF.replace("rho = 1.5\n", ""), "missing field two_dof.rho"),
    ('\n[two_dof]\nrho = 1.0\n', "missing field two_dof.reference_model"),
    (TWO_DOF.replace('"second_order"', '"third_order"'), "two_dof.reference_model.type='third_order' is not allowed"),
    (TWO_DOF.replace('"second_order"', '"first_order"'), "unknown key 'damping' in [two_dof.reference_model]"),
    (TWO_DOF.replace("bandwidth = 60.0", "bandwidth = 2000.0"),
     "two_dof.reference_model.bandwidth=2000.0 rad/s is not below the Nyquist frequency pi/Ts = 1570.8"),
    (TWO_DOF.replace("damping = 0.9", "damping = -1.0"), "two_dof.reference_model.damping=-1.0 is not allowed"),
    (MODEL_FF.replace('"model"', '"inverse"'), "feedforward.type='inverse' is not allowed"),
    (MODEL_FF.replace("friction = true", "frictoin = true"),
     "unknown key 'frictoin' in [feedforward] (did you mean 'friction'?)"),
    (MODEL_FF.replace("friction = true", "velocity = 0.6"), "unknown key 'velocity' in [feedforward]"),
    (MODEL_FF.replace("friction = true", 'friction = "yes"'), "feedforward.friction='yes' must be true or false"),
    ('\n[feedforward]\ntype = "gains"\nacceleration = 0.006\n', "missing field feedforward.velocity"),
    ('\n[feedforward]\ntype = "gains"\nvelocity = [0.6]\nacceleration = 0.006\n', "feedforward.velocity=[0.6] must be"),
    (MODEL_FF + "velocity_scale = -1.0\n", "feedforward.velocity_scale=-1.0 is not allowed"),
])
def test_bad_tables_name_the_field(tmp_path, extra, message):
    with pytest.raises(ProblemError, match=re.escape(message)):
        _with(tmp_path, extra)


def test_model_feedforward_refuses_what_it_cannot_invert(tmp_path):
    # a two-mass plant without any damping to ground is a double integrator from volts to angle
    text = _text("two_mass")
    undamped = re.sub(r"^(motor|load)_damping = .*$", "", text, flags=re.M)
    with pytest.raises(ProblemError, match=r"\[feedforward\]: feedforward.type = \"model\" .* 2 pole\(s\) at s = 0 and 1 axis.*double "
                                           r"integrator.*type = \"gains\""):
        _load(tmp_path, undamped + '\n[feedforward]\ntype = "model"\n')
    # friction on the load of a motor-driven, load-measured two-mass plant is not input-equivalent
    with pytest.raises(ProblemError, match=r"feedforward.friction = true .* surface 'load' is not one"):
        _load(tmp_path, text + '\n[feedforward]\ntype = "model"\nfriction = true\n')
    # a plant without integrator (a stable lag) has no G^-1 = k_v s + ...
    lag = _plant('type = "transfer_function"\nnum = [1.52]\nden = [0.009, 1.0, 0.5]')
    with pytest.raises(ProblemError, match=r"exactly one simple integrator .* this plant has 0 pole\(s\) at s = 0"):
        _load(tmp_path, lag + '\n[feedforward]\ntype = "model"\n')


# ------------------------------------------------------- feedforward gains
def test_rigid_gains_are_the_inverse_of_eq_19(tmp_path):
    """u = (ṙ + T r̈)/k with the paper's k = 1.52, T = 0.009 (nominal) and T = 1.70 x 0.009 (load);
    Coulomb compensation 0.004 V (paper sec. 4) times the scenario's friction_scale."""
    p = _with(tmp_path, MODEL_FF)
    k, T = 1.52, 0.009
    for scenario, Ts, fs in (("nominal", T, 1.0), ("load", 1.70 * T, 2.0)):
        g = p.feedforward_gains(scenario)
        assert isinstance(g, FeedforwardGains)
        np.testing.assert_allclose(g.velocity, [[1.0 / k]], rtol=1e-13)
        np.testing.assert_allclose(g.acceleration, [[Ts / k]], rtol=1e-12)
        np.testing.assert_allclose(g.coulomb, [0.004 * fs], rtol=1e-15)
    assert p.feedforward_gains() == p.feedforward_gains("nominal")
    with pytest.raises(ValueError):
        p.feedforward_gains().velocity[0, 0] = 1.0               # frozen arrays
    json.dumps(p.feedforward_gains().to_dict(), allow_nan=False)
    with pytest.raises(ProblemError, match="known scenarios"):
        p.feedforward_gains("moon")


@pytest.mark.parametrize("name", ["two_mass", "xy_table"])
def test_model_gains_match_cauchy_integral(tmp_path, name):
    """Schur/Sylvester route vs the contour integral of G⁻¹(s)/s and G⁻¹(s)/s² (a 2-DOF flexible plant
    with a 300 rad/s resonance; a coupled MIMO plant)."""
    p = _with(tmp_path, '\n[feedforward]\ntype = "model"\n', name)
    G = p.plant
    slow = min(abs(x) for x in np.concatenate([G.poles(), G.zeros()]) if abs(x) > 1e-9)
    kv, ka, imag = _taylor_by_cauchy(G, 0.2 * slow)
    g = p.feedforward_gains()
    assert imag < 1e-9 * np.abs(kv).max()
    np.testing.assert_allclose(g.velocity, kv, rtol=1e-9, atol=1e-12 * np.abs(kv).max())
    np.testing.assert_allclose(g.acceleration, ka, rtol=1e-8, atol=1e-10 * np.abs(ka).max())
    assert g.coulomb.shape == (G.ninputs,) and not g.coulomb.any()


def test_transfer_function_gains_match_polynomial_division(tmp_path):
    """G = num/(s d(s)): G⁻¹ = s d(s)/num(s), so k_v = d(0)/num(0), k_a = (d/num)'(0) (series division)."""
    text = _plant('type = "transfer_function"\nnum = [0.5, 1.52]\nden = [1.0e-3, 0.05, 1.0, 0.0]')
    p = _load(tmp_path, text + MODEL_FF)
    num, d = np.array([1.52, 0.5]), np.array([1.0, 0.05, 1.0e-3])       # ascending powers
    c0 = d[0] / num[0]
    c1 = (d[1] - c0 * num[1]) / num[0]
    g = p.feedforward_gains()
    np.testing.assert_allclose(g.velocity, [[c0]], rtol=1e-12)
    np.testing.assert_allclose(g.acceleration, [[c1]], rtol=1e-10)
    np.testing.assert_allclose(g.coulomb, [0.004], rtol=1e-15)        # input-equivalent by construction


def test_gains_type_and_scales(tmp_path):
    p = _with(tmp_path, '\n[feedforward]\ntype = "gains"\nvelocity = 0.5\nacceleration = 0.01\n'
                        'velocity_scale = 2.0\nacceleration_scale = 0.5\n')
    g = p.feedforward_gains("load")                      # given gains: the same in every scenario
    np.testing.assert_array_equal(g.velocity, [[1.0]])
    np.testing.assert_array_equal(g.acceleration, [[0.005]])
    np.testing.assert_array_equal(g.coulomb, [0.0])
    xy = _with(tmp_path, '\n[feedforward]\ntype = "gains"\nvelocity = [0.5, 0.6]\nacceleration = [0.01, 0.02]\n',
               "xy_table")
    np.testing.assert_array_equal(xy.feedforward_gains().velocity, np.diag([0.5, 0.6]))
    with pytest.raises(ProblemError, match=r"feedforward.velocity=0.5 must be .*2 gains \(V s/rad\), one per axis"):
        _with(tmp_path, '\n[feedforward]\ntype = "gains"\nvelocity = 0.5\nacceleration = [0.01, 0.02]\n', "xy_table")


# ------------------------------------------------------ reference signals
def test_quintic_derivatives_are_the_polynomials():
    """Quintic r = A(10τ³ − 15τ⁴ + 6τ⁵): derivatives 1..3 against numpy's polynomial derivative, and zero
    outside the move."""
    ref = load_problem("index_table").reference("trajectory")
    A, tf_ = ref.amplitude, ref.transition
    poly = np.polynomial.Polynomial([0, 0, 0, 10 * A, -15 * A, 6 * A])
    t = np.linspace(1e-3, tf_ - 1e-3, 101)
    for order in (0, 1, 2, 3):
        exact = poly.deriv(order)(t / tf_) / tf_**order if order else poly(t / tf_)
        np.testing.assert_allclose(ref.derivative(t, order), exact, rtol=1e-12, atol=1e-12 * A / tf_**order)
    outside = np.array([-0.1, 0.0, tf_, tf_ + 0.1, ref.duration])
    for order in (1, 2, 3):
        assert not ref.derivative(outside, order).any()
    np.testing.assert_array_equal(ref.derivative(outside, 0), ref(outside))
    with pytest.raises(ValueError, match="order=4"):
        ref.derivative(t, 4)


def test_derivatives_match_finite_differences():
    p = load_problem("xy_table")                 # a MIMO quintic: r(t) of shape (N, p)
    ref = p.reference("trajectory")
    t = np.linspace(0.05, ref.transition - 0.05, 37)
    h = 1e-5
    for order in (1, 2):
        fd = (ref.derivative(t + h, order - 1) - ref.derivative(t - h, order - 1)) / (2 * h)
        np.testing.assert_allclose(ref.derivative(t, order), fd, rtol=1e-6, atol=1e-7)
    step = load_problem("index_table").reference("step")
    assert not step.derivative(np.linspace(-1, 1, 11), 1).any()


def test_feedforward_signal_midpoint_and_delay(tmp_path):
    """u_ff[k] = (ṙ(τ_k) + T r̈(τ_k))/k + 0.004 sgn ṙ(τ_k), τ_k = t_k + Ts/2 (+ Ts with a computation delay),
    written by hand from the quintic; zero for the step."""
    p = _with(tmp_path, MODEL_FF)
    ref = p.reference("trajectory")
    Ts, k, T = p.Ts, 1.52, 0.009
    t = np.arange(int(round(ref.duration / Ts))) * Ts
    for delay, shift in ((False, 0.5 * Ts), (True, 1.5 * Ts)):
        q = dataclasses.replace(p, sampling=dataclasses.replace(p.sampling, computation_delay=delay))
        tau = np.clip((t + shift) / ref.transition, 0.0, 1.0)
        v = 30 * tau**2 * (1 - tau) ** 2 / ref.transition
        a = 60 * tau * (1 - 3 * tau + 2 * tau**2) / ref.transition**2
        hand = (v + T * a) / k + 0.004 * np.sign(v)
        u = q.feedforward_signal("trajectory", t)
        assert u.shape == (t.size, 1)
        np.testing.assert_allclose(u[:, 0], hand, rtol=1e-12, atol=1e-15)
    assert not p.feedforward_signal("step", t).any()
    # the held value is the interval mean of the continuous feedforward f within the midpoint rule's
    # error bound Ts^2/24 max|f''|, and far closer than the value at the sample instant
    fine = np.linspace(0, Ts, 2001)
    for tk in (0.1, 0.4, 0.7):
        cont = (ref.derivative(tk + fine, 1) + T * ref.derivative(tk + fine, 2)) / k
        mean = np.trapezoid(cont, fine) / Ts
        f2 = np.abs(np.gradient(np.gradient(cont, fine), fine))[5:-5].max()
        held = p.feedforward_signal("trajectory", np.array([tk]))[0, 0] - 0.004
        assert abs(held - mean) <= 1.01 * Ts**2 / 24 * f2 + 1e-12
        assert abs(held - mean) < 0.02 * abs(cont[0] - mean)
    with pytest.raises(ValueError, match="1-D array"):
        p.feedforward_signal("trajectory", np.zeros((2, 2)))
    with pytest.raises(ProblemError, match="known references"):
        p.feedforward_signal("ramp", t)


def test_mimo_signal_shape(tmp_path):
    p = _with(tmp_path, '\n[feedforward]\ntype = "model"\n', "xy_table")
    t = np.arange(100) * p.Ts
    u = p.feedforward_signal("trajectory", t)
    g = p.feedforward_gains()
    ref = p.reference("trajectory")
    tau = t + p.Ts / 2
    np.testing.assert_allclose(u, ref.derivative(tau, 1) @ g.velocity.T + ref.derivative(tau, 2) @ g.acceleration.T,
                               rtol=1e-14)
    assert u.shape == (100, 2)


# ------------------------------------------------------------ tuned values
def test_tuned_values_round_trip(tmp_path):
    p = _with(tmp_path, TWO_DOF + MODEL_FF)
    assert p.parameters() == {"W1.kp": 70.0, "W1.wz": 105.0, "eps": 0.53, "two_dof.rho": 1.5,
                              "two_dof.bandwidth": 60.0, "feedforward.velocity": 1.0,
                              "feedforward.acceleration": 1.0}
    values = {"two_dof.rho": 0.7, "bandwidth": 90.0, "feedforward.velocity": 0.9, "acceleration": 1.4, "kp": 80.0}
    q = p.with_parameters(values)
    assert q.parameters() == {"W1.kp": 80.0, "W1.wz": 105.0, "eps": 0.53, "two_dof.rho": 0.7,
                              "two_dof.bandwidth": 90.0, "feedforward.velocity": 0.9,
                              "feedforward.acceleration": 1.4}
    assert q.two_dof.reference_model.damping == 0.9 and p.two_dof.rho == 1.5          # p unchanged
    g0, g = p.feedforward_gains(), q.feedforward_gains()
    np.testing.assert_allclose(g.velocity, 0.9 * g0.velocity, rtol=1e-15)
    np.testing.assert_allclose(g.acceleration, 1.4 * g0.acceleration, rtol=1e-15)
    np.testing.assert_array_equal(g.coulomb, g0.coulomb)
    assert q.with_parameters(p.parameters()) == p
    for bad, message in (({"rho": 0.0}, "'two_dof.rho'=0.0 must be > 0"),
                         ({"bandwidth": 5000.0}, "'two_dof.bandwidth'=5000.0 rad/s is not below the Nyquist"),
                         ({"feedforward.velocity": -0.5}, "'feedforward.velocity'=-0.5 must be >= 0"),
                         ({"feedforward.acceleration": float("nan")}, "must be a finite real number")):
        with pytest.raises(ProblemError, match=re.escape(message)):
            p.with_parameters(bad)
    with pytest.raises(ProblemError, match=r"unknown parameter 'two_dof.rh' \(did you mean 'two_dof.rho'\?\)"):
        p.with_parameters({"two_dof.rh": 1.0})
    # without the tables the names do not exist
    with pytest.raises(ProblemError, match="unknown parameter 'two_dof.rho'"):
        load_problem("index_table").with_parameters({"two_dof.rho": 1.0})


def test_tuning_section_takes_the_new_names(tmp_path):
    text = _text() + TWO_DOF + MODEL_FF
    text = text.replace("x0 = { W1.kp = 70.0, W1.wz = 105.0, eps = 0.53 }",
                        "x0 = { W1.kp = 70.0, W1.wz = 105.0, eps = 0.53, two_dof.rho = 1.5, "
                        "feedforward.acceleration = 1.0, bandwidth = 60.0 }")
    text = text.replace("lower = { W1.kp = 10.0, W1.wz = 20.0, eps = 0.3 }",
                        "lower = { W1.kp = 10.0, W1.wz = 20.0, eps = 0.3, two_dof.rho = 0.1, "
                        "feedforward.acceleration = 0.0, bandwidth = 10.0 }")
    text = text.replace("upper = { W1.kp = 1000.0, W1.wz = 400.0, eps = 0.75 }",
                        "upper = { W1.kp = 1000.0, W1.wz = 400.0, eps = 0.75, two_dof.rho = 5.0, "
                        "feedforward.acceleration = 2.0, bandwidth = 300.0 }")
    t = _load(tmp_path, text).tuning
    assert t.variables == ("W1.kp", "W1.wz", "eps", "two_dof.rho", "feedforward.acceleration", "two_dof.bandwidth")
    assert t.x0["two_dof.bandwidth"] == 60.0
    with pytest.raises(ProblemError, match=r"tuning.x0: parameter 'two_dof.bandwidth'=3000.0 rad/s is not below"):
        _load(tmp_path, text.replace("bandwidth = 300.0 }", "bandwidth = 4000.0 }")
              .replace("bandwidth = 60.0 }", "bandwidth = 3000.0 }"))


# ------------------------------------------------------------ 2-DOF design
@pytest.fixture
def standin_twodof(monkeypatch):
    """A stand-in ``hinfopt.twodof`` that records the call (until the real module is in the tree)."""
    calls = []

    def ncfsyn_2dof(G, W1=None, W2=None, *, T_ref, rho, eps=None, gamma_rel=None, discrete_method="bilinear"):
        calls.append(dict(G=G, W1=W1, W2=W2, T_ref=T_ref, rho=rho, eps=eps, gamma_rel=gamma_rel))
        return "design"

    mod = types.ModuleType("hinfopt.twodof")
    mod.ncfsyn_2dof = ncfsyn_2dof
    monkeypatch.setitem(sys.modules, "hinfopt.twodof", mod)
    monkeypatch.setattr(hinfopt, "twodof", mod, raising=False)
    return calls


def test_design_calls_ncfsyn_2dof(tmp_path, standin_twodof):
    p = _with(tmp_path, TWO_DOF)
    assert p.design() == "design"
    c = standin_twodof[-1]
    w = 1j * np.array([1.0, 30.0, 300.0])
    np.testing.assert_allclose([complex(np.squeeze(c["G"](x))) for x in w], 1.52 / (w * (0.009 * w + 1)), rtol=1e-12)
    np.testing.assert_allclose([complex(np.squeeze(c["W1"](x))) for x in w], 70 * (w / 105 + 1), rtol=1e-12)
    np.testing.assert_allclose([complex(np.squeeze(c["T_ref"](x))) for x in w],
                               3600 / (w**2 + 108 * w + 3600), rtol=1e-12)
    assert (c["W2"], c["rho"], c["eps"], c["gamma_rel"]) == (None, 1.5, 0.53, None)
    p.design_with({"rho": 2.5, "bandwidth": 80.0, "eps": 0.4})
    c = standin_twodof[-1]
    assert (c["rho"], c["eps"]) == (2.5, 0.4)
    assert complex(np.squeeze(c["T_ref"](80j))) == pytest.approx(6400 / (-6400 + 144j * 80 + 6400), rel=1e-12)
    p.design(eps=0.3, kp=90.0)
    c = standin_twodof[-1]
    assert c["eps"] == 0.3 and complex(np.squeeze(c["W1"](0j))) == pytest.approx(90.0)
    g = _load(tmp_path, (_text() + TWO_DOF).replace("\neps = 0.53", "\ngamma_rel = 1.2", 1))
    g.design()
    assert (standin_twodof[-1]["eps"], standin_twodof[-1]["gamma_rel"]) == (None, 1.2)
    # without [two_dof] the 1-DOF synthesis, untouched
    assert isinstance(load_problem("index_table").design(), hinfopt.NcfDesign) and len(standin_twodof) == 4


def test_design_is_the_real_ncfsyn_2dof(tmp_path):
    twodof = pytest.importorskip("hinfopt.twodof")
    p = _with(tmp_path, TWO_DOF)
    d = p.design(eps=0.15)          # 2-DOF eps_max at rho = 1.5 is 0.18 (1-DOF: 0.71)
    ref = twodof.ncfsyn_2dof(control.ss(control.tf([1.52], [0.009, 1, 0])), hinfopt.LeadWeight(70.0, 105.0).tf(),
                             T_ref=control.ss(control.tf([3600.0], [1.0, 108.0, 3600.0])), rho=1.5, eps=0.15)
    assert isinstance(d, twodof.TwoDofDesign)
    assert d.rho == 1.5 and d.gamma_min == pytest.approx(ref.gamma_min, rel=1e-9)
    for x in 1j * np.array([1.0, 30.0, 300.0]):
        np.testing.assert_allclose(np.asarray(d.K(x)), np.asarray(ref.K(x)), rtol=1e-8)


# ------------------------------------------------------- built-in index_table_2dof
def _bang_bang_time(A, k, T, U):
    """Rest-to-rest time-optimal time of k/(s(Ts+1)) with |u| <= U: one switch (Pontryagin), switching
    time t1 from the closed-form phase trajectories (root found by brentq)."""
    from scipy.optimize import brentq
    v = k * U

    def after(t1):
        w1 = v * (1 - math.exp(-t1 / T))
        t2 = T * math.log((w1 + v) / v)                 # braking until ω = 0
        th = v * (t1 - T * (1 - math.exp(-t1 / T))) - v * t2 + T * (w1 + v) * (1 - math.exp(-t2 / T))
        return th, t2

    t1 = brentq(lambda t: after(t)[0] - A, 1e-9, 10.0, xtol=1e-15)
    return t1, after(t1)[1]


def test_bang_bang_times():
    """65.1 ms nominal (the figure the 2-DOF problem is judged against), and the switched input applied to
    the model as matrix exponentials lands at rest at 0.4 rad (second route)."""
    import scipy.linalg
    k, T, U = 1.52, 0.009, 5.0
    for Tc, total in ((T, 0.0651), (1.70 * T, 0.0736)):
        t1, t2 = _bang_bang_time(0.4, k, Tc, U)
        assert t1 + t2 == pytest.approx(total, abs=5e-5)
        A = np.array([[0.0, 1.0, 0.0], [0.0, -1.0 / Tc, k / Tc], [0.0, 0.0, 0.0]])   # state (θ, ω, u)
        x = scipy.linalg.expm(A * t1) @ np.array([0.0, 0.0, U])
        x = scipy.linalg.expm(A * t2) @ np.array([x[0], x[1], -U])
        assert abs(x[0] - 0.4) < 1e-9 and abs(x[1]) < 1e-9


def test_index_table_2dof_is_the_paper_rig():
    """Same plant, friction, scenarios, references, PID and specs as index_table; only the trajectory and
    step specs (tightened to the targets: the step's settling times 1.5x each scenario's time-optimal move,
    the spring scenarios keeping index_table's), the weight, the level and the two new tables differ."""
    a, b = load_problem("index_table"), load_problem("index_table_2dof")
    assert (b.plant_params, b.sampling, b.actuator, b.sensor, b.friction) == \
        (a.plant_params, a.sampling, a.actuator, a.sensor, a.friction)
    assert dict(b.scenarios) == dict(a.scenarios) and dict(b.references) == dict(a.references) and b.pid == a.pid
    assert b.specs.limits("nominal") == {**a.specs.limits("nominal"), "trajectory_max_error": 1.0e-3,
                                         "step_settling_time": 0.0976, "settling_band": 2.0e-4}
    assert b.specs.limits("load") == {**b.specs.limits("nominal"), "step_settling_time": 0.1103}
    for s in ("spring_low", "spring_high"):
        assert b.specs.limits(s) == a.specs.limits(s)
    for s, limit in (("nominal", b.specs.limits("nominal")), ("load", b.specs.limits("load"))):
        sc = b.scenario(s)
        t_opt = sum(_bang_bang_time(0.4, 1.52 * sc.gain_scale, 0.009 * sc.time_constant_scale, 5.0))
        assert limit["step_settling_time"] <= 1.5 * t_opt
    assert b.two_dof.reference_model.type == "second_order" and b.feedforward.type == "model"
    g = b.feedforward_gains()
    np.testing.assert_allclose(g.velocity, [[1 / 1.52]], rtol=1e-13)
    np.testing.assert_allclose(g.acceleration, [[0.009 / 1.52]], rtol=1e-12)
    np.testing.assert_allclose(g.coulomb, [0.004], rtol=1e-15)
    # the file's reasoning: the dead band under load f_s/|K_y(0)| = 0.016/|K_y(0)| is below half the ±2e-4 band,
    # and every pole of K (prefilter and feedback) is inside the pole rule 0.5 pi/Ts
    d = b.design()
    assert 0.016 / abs(float(control.dcgain(d.K_y))) < 1e-4
    assert np.abs(control.poles(d.K)).max() <= b.tuning.pole_nyquist_fraction * math.pi / b.Ts


def test_index_table_2dof_meets_its_targets():
    """The exact simulator, the file's design with its own feedforward: trajectory max error <= 1e-3 rad and
    every spec in each scenario; the step settles into ±2e-4 rad within 1.5x the time-optimal time nominal
    and under load; no hunting; certified margin >= 0.3; every check of ``evaluate`` (specs and the
    sampled-loop rules of ``tune``) passes."""
    p = load_problem("index_table_2dof")
    d = p.design()
    assert d.margin >= 0.3
    ev = hinfopt.evaluate(p, d, scenarios=list(p.scenarios))
    assert ev.specs_met, ev
    for s in p.scenarios:
        lim = p.specs.limits(s)
        traj = hinfopt.simulate(p, d, reference="trajectory", scenario=s)
        step = hinfopt.simulate(p, d, reference="step", scenario=s)
        assert traj.uff is not None and np.abs(traj.uff).max() > 1.0          # the feedforward ran
        assert traj.metrics["max_abs_error"] <= lim["trajectory_max_error"], s
        assert step.metrics["settling_time"] <= lim["step_settling_time"], s
        assert step.metrics["overshoot"] <= lim["step_overshoot"], s
        assert step.metrics["steady_state_error"] <= lim["steady_state_error"], s
        assert step.metrics["limit_cycle_amplitude"] <= lim["limit_cycle_amplitude"], s
        if s in ("nominal", "load"):
            assert traj.metrics["max_abs_error"] <= 1.0e-3
        if s in ("nominal", "load"):
            assert _settle_ratio(p, d, s) <= 1.5


def _settle_ratio(p, d, s):
    """Time into ±2e-4 rad of the 0.4 rad step over the time-optimal move of the scenario's model."""
    sc = p.scenario(s)
    step = hinfopt.simulate(p, d, reference="step", scenario=s)
    t_opt = sum(_bang_bang_time(0.4, 1.52 * sc.gain_scale, 0.009 * sc.time_constant_scale, 5.0))
    late = np.nonzero(np.abs(np.ravel(step.e)) > 2e-4)[0]
    assert late.size
    return step.t[late[-1] + 1] / t_opt


def test_coulomb_compensation_of_state_space_surfaces(tmp_path):
    """A state-space rigid servo whose friction enters through b = beta B (beta = 1, 2): k_c = beta F_c, the
    input-equivalent volts; the gains equal the rigid form's. A coupled surface (xy_table: b is not one
    column of B) is refused by name."""
    k, T = 1.52, 0.009
    for beta in (1.0, 2.0):
        plant = (f'type = "state_space"\nA = [[0.0, 1.0], [0.0, {-1 / T!r}]]\nB = [[0.0], [{k / T!r}]]\n'
                 f'C = [[1.0, 0.0]]\nfriction_input = [0.0, {beta * k / T!r}]\nfriction_velocity = [0.0, 1.0]')
        p = _load(tmp_path, _plant(plant) + MODEL_FF)
        g = p.feedforward_gains()
        np.testing.assert_allclose(g.coulomb, [beta * 0.004], rtol=1e-12)
        np.testing.assert_allclose(g.velocity, [[1 / k]], rtol=1e-12)
        np.testing.assert_allclose(g.acceleration, [[T / k]], rtol=1e-12)
    with pytest.raises(ProblemError, match=r"friction surface 'x' is not one"):
        _with(tmp_path, MODEL_FF, "xy_table")
