"""Fuzz (hypothesis): random plants through ncfsyn, verify, nugap, diskmargin and reduce;
random problem files, valid and corrupted, through load_problem, design and simulate.
Nothing may fail other than with the documented errors (TypeError/ValueError, of which
ProblemError is one), and what is computed must satisfy its defining properties."""

import re
import tempfile
from pathlib import Path

import control
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import hinfopt
from hinfopt.diskmargin import diskmargin
from hinfopt.gap import nugap
from hinfopt.reduction import reduce
from tolerances import TOL

DOCUMENTED = (TypeError, ValueError)
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def plants(draw, max_n=4, max_io=2, dt=False):
    n = draw(st.integers(1, max_n))
    m = draw(st.integers(1, max_io))
    p = draw(st.integers(1, max_io))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) * draw(st.sampled_from([0.1, 1.0, 10.0]))
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m)) * draw(st.sampled_from([0.0, 0.0, 0.3]))
    G = control.ss(A, B, C, D)
    if dt:
        G = control.c2d(G, 0.01, "zoh")
    return G


@FAST
@given(plants(), st.floats(1.01, 3.0))
def test_ncfsyn_random(G, gamma_rel):
    try:
        d = hinfopt.ncfsyn(G, gamma_rel=gamma_rel)
    except DOCUMENTED:
        return
    assert d.margin >= d.eps * (1 - 1e-7)
    assert 0 < d.eps < d.eps_max <= 1


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(plants(max_n=3, max_io=1))
def test_verify_random(G):
    try:
        d = hinfopt.ncfsyn(G, gamma_rel=1.5)
        v = hinfopt.verify(d)
    except DOCUMENTED:
        return
    assert isinstance(v.verified, bool)


@FAST
@given(plants(max_io=1), plants(max_io=1), plants(max_io=1))
def test_nugap_is_a_metric(P1, P2, P3):
    try:
        d12, d21, d13, d23 = nugap(P1, P2), nugap(P2, P1), nugap(P1, P3), nugap(P2, P3)
    except DOCUMENTED:
        return
    for d in (d12, d13, d23):
        assert 0.0 <= d <= 1.0
    assert d12 == pytest.approx(d21, rel=1e-6, abs=1e-9)
    assert d13 <= d12 + d23 + 1e-8                          # triangle inequality (Vinnicombe 1993)


@FAST
@given(plants(max_io=2), st.floats(-0.9, 0.9), st.booleans())
def test_diskmargin_random(G, sigma, discrete):
    if G.ninputs != G.noutputs:
        G = G[:1, :1]
    if discrete:
        G = control.c2d(G, 0.01, "zoh")
    try:
        dm = diskmargin(G, sigma=sigma)
    except DOCUMENTED:
        return
    assert dm.alpha >= 0
    assert dm.alpha <= dm.alpha_upper * (1 + 1e-7) or dm.alpha == 0
    lo, hi = dm.gain_margin
    assert 0 <= lo <= 1 <= hi or dm.alpha == 0
    assert 0 <= dm.phase_margin <= 180


@FAST
@given(plants(max_n=5), st.integers(0, 5))
def test_reduce_random(G, order):
    try:
        d = hinfopt.ncfsyn(G, gamma_rel=1.3)
        red = reduce(d, min(order, d.K_inf.nstates))
    except DOCUMENTED:
        return
    assert red.error <= red.error_bound * (1 + 1e-8) + TOL["reduction_balancing_abs"]
    assert red.margin_reduced >= red.margin_bound_computed * (1 - 1e-7)
    assert red.margin_bound <= red.margin_bound_computed


# --------------------------------------------------------------------- problem files
BASE = (Path(hinfopt.__file__).parent.parent / "problems" / "index_table.toml").read_text()
NUMBER = re.compile(r"^(\s*[A-Za-z_]+\s*=\s*)(-?[0-9.eE+-]+)(.*)$", re.M)


def _load(text: str):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text)
        return hinfopt.load_problem(path)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_corrupted_problem_files(data):
    lines = BASE.splitlines()
    kind = data.draw(st.sampled_from(["drop", "value", "truncate", "garbage"]))
    i = data.draw(st.integers(0, len(lines) - 1))
    if kind == "drop":
        lines.pop(i)
    elif kind == "truncate":
        lines = lines[:i]
    elif kind == "garbage":
        lines.insert(i, data.draw(st.text(max_size=30)))
    else:
        m = NUMBER.match(lines[i])
        assume(m is not None)
        bad = data.draw(st.sampled_from(["-1.0", "0.0", "nan", "inf", '"x"', "1e308", "[]", "true"]))
        lines[i] = m.group(1) + bad
    try:
        problem = _load("\n".join(lines))
    except DOCUMENTED:
        return
    try:
        d = problem.design()
        hinfopt.simulate(problem, d, reference="step", scenario=next(iter(problem.scenarios)), duration=0.05)
    except DOCUMENTED:
        return


def test_base_file_round_trip():
    # the fuzzers start from this file: it must load, design and simulate (so they are not vacuous)
    problem = _load(BASE)
    run = hinfopt.simulate(problem, problem.design(), reference="step", duration=0.1)
    assert run.metrics["max_abs_error"] > 0
    assert NUMBER.search(BASE) is not None


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(gain=st.floats(0.1, 10.0), T=st.floats(0.001, 0.1), kp=st.floats(5.0, 500.0),
       wz=st.floats(10.0, 500.0), eps_frac=st.floats(0.3, 0.9))
def test_valid_problem_files(gain, T, kp, wz, eps_frac):
    text = BASE.replace("gain = 1.52 ", f"gain = {gain!r} ").replace("time_constant = 0.009 ", f"time_constant = {T!r} ")
    text = text.replace("kp = 70.0, wz = 105.0", f"kp = {kp!r}, wz = {wz!r}")
    try:
        problem = _load(text)
        emax = hinfopt.eps_max(problem.plant * problem.weights.W1.tf())
        problem = problem.with_parameters({"eps": eps_frac * emax})
        d = problem.design()
    except DOCUMENTED:
        return
    run = hinfopt.simulate(problem, d, reference="step", duration=0.1)
    assert all(np.isfinite(v) or v is None for v in run.metrics.values() if isinstance(v, float))
