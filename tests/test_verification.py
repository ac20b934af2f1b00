"""verify(), verify_sampled() and the ε trade-off.

Reference values: docs/design.md, "The paper's example": γ_min
1.404320, phase margin 79.0° at 73 rad/s, gain margin infinite, fastest K_inf
pole 0.3 → 250, 0.53 → 361, 0.65 → 771, 0.71 → 18 800 rad/s. Second routes:
the core's Hamiltonian norm (design.margin = 1/‖·‖∞), slycot ab13dd on the
four-block built by python-control's own interconnection (tests/witnesses.py).
"""

import dataclasses
import math
import pickle
import warnings
from concurrent.futures import ThreadPoolExecutor

import control
import numpy as np
import pytest

import hinfopt
import witnesses
from hinfopt.systems import to_picklable
from hinfopt.verification import (Verification, _closed_loop, _tradeoff_row, eps_tradeoff, plot_eps_tradeoff,
                                  verify)
from tolerances import TOL

from plants import random_plant

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


def test_verify_paper_design(paper_design):
    v = verify(paper_design)
    assert isinstance(v, Verification)
    assert v.verified and v.stable and v.reason == "", v
    assert abs(v.gamma_riccati - 1.404320) < 1e-6                       # docs/design.md, "The paper's example"
    assert abs(v.gamma_gap_rel) <= TOL["lmi_gamma_min_paper_rel"]
    # the certified bracket contains the Riccati value (measured: [−1.7e-11, +1.1e-10])
    assert v.gamma_lmi_lower <= v.gamma_riccati * (1 + TOL["lmi_bracket_slack_rel"])
    assert v.gamma_lmi >= v.gamma_riccati * (1 - TOL["lmi_bracket_slack_rel"])
    assert v.gamma_lmi_lower >= v.gamma_riccati * (1 - TOL["lmi_gamma_min_paper_rel"])
    # closed-loop bound vs two other norm routes: the core's Hamiltonian norm and ab13dd
    own = 1 / paper_design.margin
    ab13dd = control.linfnorm(_closed_loop(paper_design), tol=1e-12)[0]
    for ref in (own, ab13dd):
        assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= v.closed_loop_norm <= ref * (1 + TOL["lmi_hinf_vs_ab13dd_rel"])
    # and python-control's own interconnection, swept: a lower bound on the same norm
    sweep = witnesses.sweep_norm(witnesses.four_block(paper_design.Gs, paper_design.K_inf), np.geomspace(1, 1e4, 400))
    assert sweep <= v.closed_loop_norm and sweep >= v.closed_loop_norm * (1 - 1e-3)
    assert v.closed_loop_lower <= v.closed_loop_norm <= paper_design.gamma
    lines = v.summary().splitlines()
    assert any("verified: yes" in ln for ln in lines)
    assert any("1.40432" in ln and "[" in ln for ln in lines)          # the bracket is printed
    assert "verified=True" in repr(v)


def test_verify_refuses_a_gamma_below_gamma_min(paper_design):
    v = verify(paper_design, gamma=1.3)
    assert not v.verified
    assert "gamma_min" in v.reason and "exceeds" in v.reason


def test_verify_refuses_a_gamma_the_controller_misses_narrowly(paper_design):
    achieved = 1 / paper_design.margin          # 1.746633 (core, Hamiltonian bisection)
    v = verify(paper_design, gamma=achieved * (1 - 1e-4))
    assert not v.verified and "exceeds" in v.reason
    assert verify(paper_design, gamma=achieved * (1 + 1e-4)).verified


def test_verify_refuses_wrong_controllers(paper_design):
    # gain error: still stabilizing but worse than gamma = 1/0.53
    K = paper_design.K_inf
    weak = dataclasses.replace(paper_design, K_inf=control.ss(K.A, K.B, 0.05 * K.C, 0.05 * K.D))
    v = verify(weak)
    assert not v.verified and "exceeds" in v.reason
    # sign error (positive feedback): the closed loop is unstable
    flipped = dataclasses.replace(paper_design, K_inf=control.ss(K.A, K.B, -K.C, -K.D))
    v = verify(flipped)
    assert not v.verified and not v.stable and "unstable" in v.reason
    assert math.isinf(v.closed_loop_norm)


@pytest.mark.parametrize("rel", [-1.7e-2, -2e-4, -1e-6, 1e-6, 2e-4])
def test_verify_refuses_a_wrong_riccati_gamma_min(paper_design, rel):
    """Riccati values outside the certified bracket, below or above, even when closer than
    rtol = 1e-4: the bracket is ~1e-11 wide and the Riccati value must lie in it."""
    wrong = paper_design.gamma_min * (1 + rel)
    v = verify(dataclasses.replace(paper_design, gamma_min=wrong))
    assert not v.verified and "disagree" in v.reason


def test_verify_discrete_design():
    """Tustin plant at Ts = 2 ms (the paper's sampling), discrete synthesis."""
    Gs = control.ss(control.tf([1.52 * 70 / 105, 1.52 * 70], [0.009, 1.0, 0.0]))
    d = hinfopt.ncfsyn(control.c2d(Gs, 0.002, "tustin"), eps=0.53)
    v = verify(d)
    assert v.verified, v
    assert abs(v.gamma_gap_rel) <= TOL["lmi_gamma_min_paper_rel"]
    assert v.closed_loop_norm <= d.gamma
    assert abs(v.closed_loop_norm * d.margin - 1) <= TOL["lmi_hinf_vs_ab13dd_rel"]


@pytest.mark.parametrize("seed,n,m,p", [(11, 4, 2, 2), (12, 5, 1, 2)])
def test_verify_mimo_feedthrough(seed, n, m, p):
    G = random_plant(np.random.default_rng(seed), n, m, p, feedthrough=True)
    d = hinfopt.ncfsyn(G, gamma_rel=1.2)
    v = verify(d)
    assert v.verified, v
    assert abs(v.gamma_gap_rel) <= TOL["lmi_gamma_min_general_rel"]
    assert abs(v.closed_loop_norm * d.margin - 1) <= TOL["lmi_hinf_vs_ab13dd_rel"]


def test_verify_bad_input(paper_design):
    with pytest.raises(TypeError, match="NcfDesign"):
        verify(paper_design.K)
    with pytest.raises(ValueError, match="gamma"):
        verify(paper_design, gamma=-1.0)
    with pytest.raises(TypeError, match="gamma"):
        verify(paper_design, gamma="1.9")
    with pytest.raises(ValueError, match="rtol"):
        verify(paper_design, rtol=2.0)


# ------------------------------------------------------------------ ε trade-off

PAPER_POLES = {0.3: 250.0, 0.53: 361.0, 0.65: 771.0, 0.71: 18800.0}   # docs/design.md, "The paper's example", 3 s.f.


@pytest.fixture(scope="module")
def paper_rows(paper_plant, paper_W1):
    return eps_tradeoff(paper_plant, paper_W1, eps=sorted(PAPER_POLES))


def test_tradeoff_fast_poles_match_design_table(paper_rows):
    for r in paper_rows:
        assert abs(r["fastest_pole"] / PAPER_POLES[r["eps"]] - 1) <= TOL["tradeoff_pole_rel"], r
    poles = [r["fastest_pole"] for r in paper_rows]
    assert poles == sorted(poles)                       # faster as eps -> eps_max (sec. 4)


def test_tradeoff_certified_norms_and_margins(paper_rows):
    for r in paper_rows:
        assert r["verified"]
        assert r["gamma_lmi"] <= r["gamma"]             # the central controller achieves gamma
        assert r["ncfmargin"] >= r["eps"]
        # two routes for the achieved norm: LMI certificate vs the core's Hamiltonian ncfmargin
        assert abs(r["gamma_lmi"] * r["ncfmargin"] - 1) <= TOL["lmi_hinf_vs_ab13dd_rel"]
        assert math.isinf(r["gain_margin_db"])          # docs/design.md, "The paper's example": gain margin infinite
    r53 = next(r for r in paper_rows if r["eps"] == 0.53)
    assert abs(r53["phase_margin_deg"] - 79.0) <= TOL["tradeoff_pm_abs_deg"]   # docs/design.md, "The paper's example": 79.0 deg
    assert abs(r53["crossover"] - 73.0) < 0.5                                  # "at 73 rad/s"


def test_tradeoff_loop_recovery_improves_with_eps(paper_rows):
    """Paper sec. 3: "as ε becomes smaller, the deterioration in the target shape
    is enlarged"; and K_inf's DC gain approaches 1 (0 dB) as ε → ε_max."""
    low = [r["deterioration_low_db"] for r in paper_rows]
    high = [r["deterioration_high_db"] for r in paper_rows]
    assert low == sorted(low, reverse=True) and high == sorted(high, reverse=True)
    dc = [r["dc_gain_Kinf"] for r in paper_rows]
    assert dc == sorted(dc) and abs(dc[-1] - 1) < 0.02 and dc[0] < 1


def test_tradeoff_default_grid_and_executor(paper_plant, paper_W1):
    rows = eps_tradeoff(paper_plant, paper_W1)
    em = rows[0]["eps_max"]
    assert len(rows) == 12
    assert abs(rows[0]["eps"] / em - 0.3) < 1e-12 and abs(rows[-1]["eps"] / em - 0.99) < 1e-12
    with ThreadPoolExecutor(max_workers=2) as ex:
        par = eps_tradeoff(paper_plant, paper_W1, eps=[rows[1]["eps"], rows[5]["eps"]], executor=ex)
    for a, b in zip(par, [rows[1], rows[5]]):
        assert a["fastest_pole"] == b["fastest_pole"] and a["ncfmargin"] == b["ncfmargin"]
    # what a process pool / Dask worker receives pickles (StateSpace itself does not in control 0.10)
    payload = pickle.loads(pickle.dumps((_tradeoff_row, to_picklable(paper_plant), to_picklable(paper_W1),
                                         to_picklable(None), rows[1]["eps"])))
    again = payload[0](*payload[1:])
    assert again["fastest_pole"] == rows[1]["fastest_pole"]


def test_tradeoff_discrete_pole_frequency():
    """Discrete design: the fastest pole is reported as |log z|/Ts of K_inf's poles
    (python-control's ``poles()`` of the same design as the second route); for the paper's
    Tustin-mapped plant it is of the order of the continuous design's 250 rad/s."""
    Gs = control.ss(control.tf([1.52 * 70 / 105, 1.52 * 70], [0.009, 1.0, 0.0]))
    Gd = control.c2d(Gs, 0.002, "tustin")
    (r,) = eps_tradeoff(Gd, eps=[0.3])
    d = hinfopt.ncfsyn(Gd, eps=0.3)
    ref = max(abs(np.log(complex(z))) for z in control.poles(d.K_inf)) / 0.002
    assert abs(r["fastest_pole"] / ref - 1) < 1e-9
    assert 100 < r["fastest_pole"] < 1000
    assert r["verified"]


def test_plot_eps_tradeoff(paper_rows, tmp_path):
    fig = plot_eps_tradeoff(paper_rows)
    assert len(fig.axes) == 4
    out = tmp_path / "tradeoff.png"
    fig.savefig(out)
    assert out.stat().st_size > 1000


def test_tradeoff_bad_input(paper_plant, paper_W1):
    with pytest.raises(ValueError, match="empty"):
        eps_tradeoff(paper_plant, paper_W1, eps=[])
    with pytest.raises(TypeError, match="executor"):
        eps_tradeoff(paper_plant, paper_W1, eps=[0.5], executor="threads")
    with pytest.raises(ValueError, match="eps_max"):
        eps_tradeoff(paper_plant, paper_W1, eps=[0.8])
    with pytest.raises(ValueError, match="empty"):
        plot_eps_tradeoff([])


def test_inconsistent_norm_certificate_is_never_a_pass(paper_design, monkeypatch):
    """A certificate whose bound lies below the gain seen on a frequency grid (a numerical
    failure that hinf_norm_lmi flags as 'inconsistent') must not verify, even with an
    'optimal' status and a bound below gamma (reviewer finding)."""
    import dataclasses
    import hinfopt.verification as ver
    real = ver.hinf_norm_lmi

    def broken(sys, **kw):
        c = real(sys, **kw)
        return dataclasses.replace(c, value=0.9 * c.lower, verified=False, reason="inconsistent: forced")

    monkeypatch.setattr(ver, "hinf_norm_lmi", broken)
    v = ver.verify(paper_design)
    assert not v.verified and "closed-loop norm certificate failed" in v.reason


# ------------------------------------------------------------------ the sampled loop that runs

import json
import pathlib
import re

from hinfopt.verification import SAMPLED_MARGIN_FRACTION, SampledVerification, _loop, verify_sampled

INDEX_TABLE = pathlib.Path(__file__).resolve().parents[1] / "problems" / "index_table.toml"


def _index_table_at(tmp_path, Ts, delay=None):
    """problems/index_table.toml with [sampling].Ts (and computation_delay) changed."""
    text = re.sub(r"(?m)^Ts = [0-9.eE+-]+", f"Ts = {Ts!r}", INDEX_TABLE.read_text())
    if delay is not None:
        text = re.sub(r"(?m)^computation_delay = \w+", f"computation_delay = {str(delay).lower()}", text)
    path = tmp_path / f"index_table_{Ts:g}_{delay}.toml"
    path.write_text(text)
    return hinfopt.load_problem(str(path))


def test_verify_sampled_paper_rate_passes(tmp_path):
    """The paper's 2 ms Tustin loop: certified stable, margin within 1e-3 of the continuous
    loop's (second routes: numpy eigenvalues of python-control's feedback loop, and the
    Hamiltonian ncfmargin of the same discrete pair)."""
    prob = _index_table_at(tmp_path, 0.002)
    d = prob.design()
    v = verify_sampled(prob, d)
    assert isinstance(v, SampledVerification)
    assert v.verified and v.stable and v.reason == "", v
    Gd = control.c2d(prob.plant, 0.002, "zoh")
    Kd = hinfopt.discretize(d.K, 0.002, method="tustin")
    poles = control.poles(control.feedback(Gd * Kd))
    assert abs(np.abs(poles).max() - v.spectral_radius) < 1e-9 and v.spectral_radius < 1
    b = hinfopt.ncfmargin(Gd, Kd)          # a certified lower bound on the margin, like margin_lower
    b_ab = 1 / control.linfnorm(_loop(Gd, Kd), tol=1e-12)[0]     # the margin itself (slycot ab13dd)
    assert b * (1 - TOL["lmi_hinf_vs_ab13dd_rel"]) <= v.margin_lower <= b_ab * (1 + TOL["lmi_upper_slack_rel"])
    assert abs(v.margin_continuous / hinfopt.ncfmargin(d.G, d.K) - 1) < 1e-12
    assert v.margin_lower >= SAMPLED_MARGIN_FRACTION * v.margin_continuous
    assert abs(v.margin_lower / v.margin_continuous - 1) < 2e-3      # measured 1.0e-3
    assert json.loads(json.dumps(v.to_dict(), allow_nan=False))["verified"] is True
    assert "verified: yes" in v.summary()


@pytest.mark.parametrize("Ts,rho", [(0.2, 14.15), (1.0, 73.58), (1e6, 7.43e7)])
def test_verify_sampled_refuses_an_unstable_sampled_loop(tmp_path, Ts, rho):
    """The continuous design checked at the CLI's old gate passes, but the loop that runs at
    these sample times is unstable (largest |z| from python-control's feedback loop)."""
    prob = _index_table_at(tmp_path, Ts)
    d = prob.design()
    assert verify(d).verified                      # the continuous design itself is fine
    v = verify_sampled(prob, d)
    assert not v.verified and not v.stable and "unstable" in v.reason and "reduce Ts" in v.reason
    Gd = control.c2d(prob.plant, Ts, "zoh")
    Kd = hinfopt.discretize(d.K, Ts, method="tustin")
    ref = np.abs(control.poles(control.feedback(Gd * Kd))).max()
    assert abs(v.spectral_radius / ref - 1) < 1e-6 and abs(ref / rho - 1) < 1e-3
    assert v.margin_lower == 0.0 and v.certificate is None
    json.dumps(v.to_dict(), allow_nan=False)


def test_verify_sampled_margin_below_the_fraction_is_refused(tmp_path):
    """A sample time at which the loop is still stable but has lost more than half of its
    margin (Ts = 20 ms: measured b_d/b = 0.37 of the continuous 0.0062) is refused."""
    prob = _index_table_at(tmp_path, 0.02)
    v = verify_sampled(prob)
    Gd = control.c2d(prob.plant, 0.02, "zoh")
    Kd = hinfopt.discretize(prob.design().K, 0.02, method="tustin")
    b = hinfopt.ncfmargin(Gd, Kd)
    assert v.stable and b > 0
    assert (b < SAMPLED_MARGIN_FRACTION * v.margin_continuous) == (not v.verified), (b, v)
    if not v.verified:
        assert "below" in v.reason and "robustness" in v.reason


def test_verify_sampled_with_computation_delay(tmp_path):
    """One sample of computation delay: the plant seen by the controller is z⁻¹ G_d (one
    more state; second routes: ncfmargin and ab13dd of z⁻¹ G_d built by python-control). At 2 ms the
    delay hardly changes b (measured 0.006204 with it, 0.006192 without)."""
    prob = _index_table_at(tmp_path, 0.002, delay=True)
    v = verify_sampled(prob)
    Gd = control.c2d(prob.plant, 0.002, "zoh") * control.tf([1], [1, 0], 0.002)
    Kd = hinfopt.discretize(prob.design().K, 0.002, method="tustin")
    b = hinfopt.ncfmargin(Gd, Kd)          # a certified lower bound on the margin, like margin_lower
    b_ab = 1 / control.linfnorm(_loop(Gd, Kd), tol=1e-12)[0]     # the margin itself (slycot ab13dd)
    assert v.computation_delay and v.stable
    assert b * (1 - TOL["lmi_hinf_vs_ab13dd_rel"]) <= v.margin_lower <= b_ab * (1 + TOL["lmi_upper_slack_rel"])
    no_delay = verify_sampled(_index_table_at(tmp_path, 0.002, delay=False))
    assert not no_delay.computation_delay and abs(v.margin_lower / no_delay.margin_lower - 1) < 1e-2


def test_verify_sampled_discrete_design_and_bad_input(tmp_path, paper_design):
    prob = _index_table_at(tmp_path, 0.002)
    # a discrete design at the problem's Ts: ZOH plant, lead weight with a roll-off pole at 5000 rad/s
    W1d = control.c2d(control.ss(control.tf([70 / 105, 70], [1 / 5000, 1])), 0.002, "zoh")
    d = hinfopt.ncfsyn(control.c2d(prob.plant, 0.002, "zoh"), W1d, eps=0.4)
    v = verify_sampled(prob, d)
    assert v.method == "discrete design" and v.stable
    with pytest.raises(TypeError, match="Problem"):
        verify_sampled(paper_design)
    with pytest.raises(TypeError, match="NcfDesign"):
        verify_sampled(prob, paper_design.K)
    with pytest.raises(ValueError, match="rtol"):
        verify_sampled(prob, paper_design, rtol=0.0)
    other = _index_table_at(tmp_path, 0.004)
    with pytest.raises(ValueError, match="dt=0.002"):
        verify_sampled(other, d)


def test_verification_to_dict_is_plain_json(paper_design):
    v = verify(paper_design)
    out = json.loads(json.dumps(v.to_dict(), allow_nan=False))
    assert out["verified"] is True and out["gamma_min_certificate"]["quantity"] == "gamma_min"
    assert len(out["norm_certificate"]["P"]) == paper_design.Gs.nstates + paper_design.K_inf.nstates
    flipped = dataclasses.replace(paper_design, K_inf=control.ss(paper_design.K_inf.A, paper_design.K_inf.B,
                                                                -paper_design.K_inf.C, -paper_design.K_inf.D))
    bad = json.loads(json.dumps(verify(flipped).to_dict(), allow_nan=False))
    assert bad["closed_loop_norm"] is None and bad["verified"] is False


# ------------------------------------------------------------------ 2-DOF designs


def _two_dof_paper():
    from hinfopt.twodof import ncfsyn_2dof
    G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
    T_ref = control.tf([60.0 ** 2], [1.0, 120.0, 60.0 ** 2])       # 60 rad/s reference model
    return ncfsyn_2dof(G, hinfopt.LeadWeight(kp=70.0, wz=105.0).tf(), T_ref=T_ref, rho=1.0, gamma_rel=1.1)


def test_verify_two_dof_design_certifies_its_feedback_part():
    """The feedback part K_y_inf of a 2-DOF design with Gs certified like a 1-DOF design.
    Second routes: the NCF γ_min of the paper's Gs (docs/design.md, "The paper's example":
    1.404320; Riccati 1/eps_max), slycot ab13dd on the same loop, the Hamiltonian margin
    b(Gs, K_y_inf) (hinfopt.ncfmargin) and the design's own certified margin."""
    d = _two_dof_paper()
    v = verify(d)
    assert v.verified and v.stable, v
    assert v.gamma == d.gamma
    assert abs(v.gamma_riccati / 1.404320 - 1) < 1e-6
    assert abs(v.gamma_riccati * hinfopt.eps_max(d.Gs) - 1) < 1e-12
    assert v.gamma_lmi_lower * (1 - TOL["lmi_bracket_slack_rel"]) <= v.gamma_riccati <= v.gamma_lmi * (1 + 1e-11)
    ref = control.linfnorm(_closed_loop(d), tol=1e-12)[0]          # slycot ab13dd
    assert ref * (1 - TOL["lmi_upper_slack_rel"]) <= v.closed_loop_norm <= ref * (1 + TOL["lmi_realization_norm_rel"])
    b = hinfopt.ncfmargin(d.Gs, d.K_y_inf)                           # Hamiltonian, a lower bound on b
    assert abs(v.closed_loop_norm * b - 1) < TOL["lmi_realization_norm_rel"]
    assert abs(1 / v.closed_loop_norm / d.margin - 1) < TOL["lmi_realization_norm_rel"]
    assert v.closed_loop_norm <= d.achieved * (1 + 1e-9)
    assert json.loads(json.dumps(v.to_dict(), allow_nan=False))["verified"] is True
    # a level below the certified four-block norm is refused
    low = verify(d, gamma=v.closed_loop_lower * (1 - 1e-4))
    assert not low.verified and "exceeds the requested gamma" in low.reason


def test_verify_two_dof_stand_in_equals_the_one_dof_route(paper_design):
    """The contract's duck type (two_dof = True, K_y, ...) with K_r = K_y = K of the paper's
    1-DOF design: the same closed loop, so the same certified numbers as verify(paper_design)."""
    import types
    d = paper_design
    stand_in = types.SimpleNamespace(two_dof=True, K_y=d.K, K_y_inf=d.K_inf, Gs=d.Gs, G=d.G, margin=d.margin,
                                     gamma=d.gamma, dt=d.dt)
    v1, v2 = verify(d), verify(stand_in)
    assert v1.verified and v2.verified
    assert v2.closed_loop_norm == v1.closed_loop_norm and v2.gamma == v1.gamma
    assert v2.gamma_lmi == v1.gamma_lmi and v2.gamma_lmi_lower == v1.gamma_lmi_lower
    assert abs(v2.gamma_riccati / v1.gamma_riccati - 1) < 1e-10      # 1/eps_max(Gs) vs design.gamma_min
    missing = types.SimpleNamespace(two_dof=True, K_y=d.K)
    with pytest.raises(TypeError, match="'Gs'"):
        verify(missing)


def test_verify_sampled_two_dof_uses_the_feedback_part(tmp_path):
    """The sampled loop of a 2-DOF design is that of K_y (the prefilter is outside the loop).
    Second route: the Hamiltonian margin of the same discrete pair, python-control's poles."""
    prob = _index_table_at(tmp_path, 0.002)
    d = _two_dof_paper()
    v = verify_sampled(prob, d)
    assert v.verified and v.stable, v
    Gd = control.c2d(prob.plant, 0.002, "zoh")
    Kd = hinfopt.discretize(d.K_y, 0.002, method=prob.sampling.method)
    assert abs(np.abs(control.poles(control.feedback(Gd * Kd))).max() - v.spectral_radius) < 1e-9
    b = hinfopt.ncfmargin(Gd, Kd)          # a certified lower bound on the margin, like margin_lower
    b_ab = 1 / control.linfnorm(_loop(Gd, Kd), tol=1e-12)[0]     # the margin itself (slycot ab13dd)
    assert b * (1 - TOL["lmi_hinf_vs_ab13dd_rel"]) <= v.margin_lower <= b_ab * (1 + TOL["lmi_upper_slack_rel"])
    assert abs(v.margin_continuous / hinfopt.ncfmargin(d.G, d.K_y) - 1) < 1e-12
