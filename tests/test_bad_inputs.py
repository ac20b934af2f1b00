"""Bad input, table-driven: every public function and constructor of hinfopt (and the
robustness layer) refuses wrong types, NaN/inf, empty systems, continuous/discrete
mix-ups, mismatched sample times and absurd values with a TypeError/ValueError whose
message names the argument."""

import math
import os
import tempfile

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.diskmargin import diskmargin
from hinfopt.gap import nugap
from hinfopt.reduction import reduce
from hinfopt.robustness import PlantFamily, plot_robust_stability, robust_stability
from hinfopt.sweep import sample_points, sweep

G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
W1 = hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()
GD = control.c2d(G, 0.01)
NAN_G = control.ss([[math.nan]], [[1.0]], [[1.0]], [[0.0]])
INF_G = control.ss([[-1.0]], [[math.inf]], [[1.0]], [[0.0]])
TREF = control.tf([3600.0], [1.0, 120.0, 3600.0])   # critically damped, 60 rad/s
EMPTY = control.ss(np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0)))


class Lazy:
    """Objects built once on first use (a design, a problem), so collection stays cheap."""

    _cache: dict = {}

    @classmethod
    def get(cls, name):
        if name not in cls._cache:
            if name == "design":
                cls._cache[name] = hinfopt.ncfsyn(G, W1, eps=0.53)
            elif name == "Kd":
                cls._cache[name] = hinfopt.discretize(cls.get("design").K, 0.002)
            elif name == "problem":
                cls._cache[name] = hinfopt.load_problem("index_table")
        return cls._cache[name]


D, KD, P = (lambda: Lazy.get("design")), (lambda: Lazy.get("Kd")), (lambda: Lazy.get("problem"))


# (id, function, args, kwargs, exception, regex the message must match: the argument's name)
# args/kwargs entries that are callables (D, KD, P) are built lazily.
CASES = [
    ("ncfsyn-type", hinfopt.ncfsyn, ("G",), {"eps": 0.5}, TypeError, "G must be"),
    ("ncfsyn-nan", hinfopt.ncfsyn, (NAN_G,), {}, ValueError, "G: matrix A has NaN"),
    ("ncfsyn-inf", hinfopt.ncfsyn, (INF_G,), {}, ValueError, "G: matrix B has NaN or inf"),
    ("ncfsyn-eps-type", hinfopt.ncfsyn, (G, W1), {"eps": "0.5"}, TypeError, "eps must be"),
    ("ncfsyn-eps-nan", hinfopt.ncfsyn, (G, W1), {"eps": math.nan}, ValueError, "eps=nan"),
    ("ncfsyn-eps-above-max", hinfopt.ncfsyn, (G, W1), {"eps": 0.9}, ValueError, "eps=0.9 is not below eps_max"),
    ("ncfsyn-eps-and-gamma", hinfopt.ncfsyn, (G, W1), {"eps": 0.5, "gamma_rel": 1.1}, ValueError, "eps.*gamma_rel"),
    ("ncfsyn-gamma-rel-low", hinfopt.ncfsyn, (G, W1), {"gamma_rel": 0.5}, ValueError, "gamma_rel=0.5"),
    ("ncfsyn-W1-shape", hinfopt.ncfsyn, (G, np.eye(2)), {}, ValueError, "W1"),
    ("ncfsyn-dt-mix", hinfopt.ncfsyn, (GD, control.tf([1, 2], [1, 3])), {}, ValueError, "sample time mismatch.*W1"),
    ("ncfsyn-empty", hinfopt.ncfsyn, (EMPTY,), {}, ValueError, "no states"),
    ("ncfsyn-static", hinfopt.ncfsyn, (2.0,), {}, ValueError, "no states"),
    ("ncfsyn-dt-true", hinfopt.ncfsyn, (control.tf([1], [1, 0.5], True),), {}, ValueError, "dt=True"),
    ("ncf-side", hinfopt.ncf, (G,), {"side": "up"}, ValueError, "side='up'"),
    ("ncf-strings", hinfopt.ncf, ([["a"]],), {}, TypeError, "G must be"),
    ("ncf-nan", hinfopt.ncf, (NAN_G,), {}, ValueError, "G: matrix A"),
    ("eps_max-method", hinfopt.eps_max, (G,), {"method": "x"}, ValueError, "method='x'"),
    ("eps_max-nan", hinfopt.eps_max, (NAN_G,), {}, ValueError, "G: matrix A"),
    ("ncfmargin-sign", hinfopt.ncfmargin, (G, 1.0), {"sign": 0}, ValueError, "sign=0"),
    ("ncfmargin-dims", hinfopt.ncfmargin, (G, np.ones((2, 1))), {}, ValueError, "dimension mismatch"),
    ("ncfmargin-dt", hinfopt.ncfmargin, (G, KD), {}, ValueError, "sample time mismatch"),
    ("ncfmargin-type", hinfopt.ncfmargin, (G, "K"), {}, TypeError, "K must be"),
    ("hinf_norm-type", hinfopt.hinf_norm, ("x",), {}, TypeError, "sys must be"),
    ("hinf_norm-rtol", hinfopt.hinf_norm, (G,), {"rtol": -1}, ValueError, "rtol=-1"),
    ("hinf_norm-nan", hinfopt.hinf_norm, (NAN_G,), {}, ValueError, "sys: matrix A"),
    ("hinf_norm-peak", hinfopt.hinf_norm, (G,), {"return_peak": 1}, TypeError, "return_peak"),
    ("discretize-Ts", hinfopt.discretize, (G, -1.0), {}, ValueError, "Ts=-1.0"),
    ("discretize-Ts-nan", hinfopt.discretize, (G, math.nan), {}, ValueError, "Ts=nan"),
    ("discretize-method", hinfopt.discretize, (G, 0.002), {"method": "euler"}, ValueError, "method='euler'"),
    ("discretize-discrete", hinfopt.discretize, (GD, 0.002), {}, ValueError, "already discrete"),
    ("difference_equation-continuous", hinfopt.difference_equation, (G,), {}, ValueError, "Kd is continuous"),
    ("difference_equation-type", hinfopt.difference_equation, ("K",), {}, TypeError, "Kd must be"),
    ("export_c-continuous", hinfopt.export_c, (G,), {}, ValueError, "Kd is continuous"),
    ("export_c-name", hinfopt.export_c, (KD,), {"name": "1bad name"}, ValueError, "name='1bad name'"),
    ("export_c-precision", hinfopt.export_c, (KD,), {"precision": "half"}, ValueError, "precision='half'"),
    ("write_c-continuous", hinfopt.write_c, (G, os.path.join(tempfile.gettempdir(), "hinfopt_bad_input.c")), {}, ValueError, "Kd is continuous"),
    ("verify-type", hinfopt.verify, (G,), {}, TypeError, "design must be"),
    ("verify-gamma", hinfopt.verify, (D,), {"gamma": -1.0}, ValueError, "gamma=-1.0"),
    ("hinf_norm_lmi-type", hinfopt.hinf_norm_lmi, ("x",), {}, TypeError, "sys must be"),
    ("hinf_norm_lmi-solver", hinfopt.hinf_norm_lmi, (G,), {"solver": "MOSEK"}, ValueError, "solver='MOSEK'"),
    ("gamma_min_lmi-nan", hinfopt.gamma_min_lmi, (NAN_G,), {}, ValueError, "Gs: matrix A"),
    ("eps_tradeoff-eps", hinfopt.eps_tradeoff, (G, W1), {"eps": [2.0]}, ValueError, "eps=2"),
    ("eps_tradeoff-executor", hinfopt.eps_tradeoff, (G, W1), {"executor": "pool"}, TypeError, "executor"),
    ("plot_eps_tradeoff-empty", hinfopt.plot_eps_tradeoff, ([],), {}, ValueError, "rows"),
    ("load_problem-missing", hinfopt.load_problem, ("no_such_problem",), {}, ValueError, "no_such_problem"),
    ("load_problem-type", hinfopt.load_problem, (3,), {}, TypeError, "name_or_path"),
    ("simulate-scenario", hinfopt.simulate, (P,), {"scenario": "moon"}, ValueError, "scenario='moon'"),
    ("simulate-reference", hinfopt.simulate, (P,), {"reference": "moon"}, ValueError, "reference='moon'"),
    ("simulate-controller-type", hinfopt.simulate, (P, "K"), {}, TypeError, "controller='K'"),
    ("simulate-controller-dt", hinfopt.simulate, (P, GD), {}, ValueError, "controller dt=0.01"),
    ("simulate-duration", hinfopt.simulate, (P,), {"duration": -1.0}, ValueError, "duration=-1.0"),
    ("simulate-problem-type", hinfopt.simulate, ("index_table",), {}, TypeError, "problem must be"),
    ("monte_carlo-n_runs", hinfopt.monte_carlo, (P,), {"n_runs": 0}, ValueError, "n_runs=0"),
    ("monte_carlo-range", hinfopt.monte_carlo, (P,), {"friction_scale_range": (2.0, 1.0)}, ValueError,
     "friction_scale_range"),
    ("monte_carlo-executor", hinfopt.monte_carlo, (P,), {"executor": "x", "n_runs": 2}, TypeError, "executor"),
    ("metrics_table-metric", hinfopt.metrics_table, (P,), {"metrics": ("bogus",)}, ValueError, "bogus"),
    ("evaluate-design", hinfopt.evaluate, (P, "design"), {}, TypeError, "design"),
    ("evaluate-scenario", hinfopt.evaluate, (P, D), {"scenarios": ["moon"]}, ValueError, "scenario='moon'"),
    ("tune-variables", hinfopt.tune, (P,), {"variables": ["bogus"]}, ValueError, "bogus"),
    ("limit_cycles-type", hinfopt.limit_cycles, ("L", None), {}, TypeError, "L must be"),
    ("saturation_df-a", hinfopt.saturation_df, (1.0,), {"a": -1.0}, ValueError, "a=-1.0"),
    ("saturation_df-nan", hinfopt.saturation_df, (math.nan,), {"a": 1.0}, ValueError, "M="),
    ("dead_band-negative", hinfopt.dead_band, (G, -1.0), {}, ValueError, "friction_level=-1.0"),
    ("dead_band-nan", hinfopt.dead_band, (G, math.nan), {}, ValueError, "friction_level=nan"),
    ("friction_error_gain-omega", hinfopt.friction_error_gain, (G, 1.0, -1.0), {}, ValueError, "omega"),
    ("casadi_synthesis-Ts", hinfopt.casadi_synthesis, (G, hinfopt.LeadWeight), {"Ts": -1.0}, ValueError, "Ts=-1.0"),
    ("LeadWeight-kp", hinfopt.LeadWeight, (), {"kp": -1.0, "wz": 100.0}, ValueError, "kp=-1.0"),
    ("LeadWeight-nan", hinfopt.LeadWeight, (), {"kp": math.nan, "wz": 100.0}, ValueError, "kp=nan"),
    ("LeadRollOffWeight-wz", hinfopt.LeadRollOffWeight, (), {"kp": 1.0, "wz": -1.0, "wp": 50.0}, ValueError, "wz"),
    ("Stribeck-negative", hinfopt.Stribeck, (), {"coulomb": -1.0, "static": 1.0, "stribeck_velocity": 1.0},
     ValueError, "coulomb=-1.0"),
    ("Karnopp-static", hinfopt.Karnopp, (), {"coulomb": 1.0, "static": 0.5}, ValueError, "static=0.5"),
    ("PID-nan", hinfopt.PID, (), {"kp": math.nan, "ki": 0.0, "kd": 0.0}, ValueError, "kp=nan"),
    # the robustness layer (hinfopt.gap, .diskmargin, .robustness, .reduction, .sweep)
    ("nugap-type", nugap, ("x", G), {}, TypeError, "P1 must be"),
    ("nugap-dims", nugap, (G, np.eye(2)), {}, ValueError, "P1 is 1x1 but P2 is 2x2"),
    ("nugap-dt", nugap, (G, GD), {}, ValueError, "sample time mismatch"),
    ("nugap-nan", nugap, (NAN_G, G), {}, ValueError, "P1: matrix A"),
    ("nugap-inf", nugap, (G, INF_G), {}, ValueError, "P2: matrix B"),
    ("nugap-hidden-mode", nugap, (1.0, control.ss([[1.0]], [[0.0]], [[1.0]], [[0.0]])), {}, ValueError,
     "P2.*uncontrollable"),
    ("diskmargin-nonsquare", diskmargin, (np.ones((2, 1)),), {}, ValueError, "L must be square"),
    ("diskmargin-sigma-type", diskmargin, (G,), {"sigma": "a"}, TypeError, "sigma"),
    ("diskmargin-sigma-nan", diskmargin, (G,), {"sigma": math.nan}, ValueError, "sigma=nan"),
    ("diskmargin-nan", diskmargin, (NAN_G,), {}, ValueError, "L: matrix A"),
    ("diskmargin-empty", diskmargin, (EMPTY,), {}, ValueError, "L has no inputs"),
    ("diskmargin-ill-posed", diskmargin, (-1.0,), {}, ValueError, "ill-posed"),
    ("robust_stability-problem", robust_stability, ("index_table",), {}, TypeError, "problem must be"),
    ("robust_stability-design", robust_stability, (P, G), {}, TypeError, "design must be"),
    ("robust_stability-samples", robust_stability, (P, D), {"samples": 1.5}, ValueError, "samples=1.5"),
    ("robust_stability-family", robust_stability, (P, D), {"family": {}}, TypeError, "family"),
    ("PlantFamily-range", PlantFamily, (), {"gain_scale": (0.0, 1.0)}, ValueError, "gain_scale"),
    ("PlantFamily-nan", PlantFamily, (), {"spring_rate": (0.0, math.nan)}, ValueError, "spring_rate"),
    ("plot_robust_stability-type", plot_robust_stability, ([],), {}, TypeError, "cert"),
    ("reduce-order-high", reduce, (D, 5), {}, ValueError, "order=5"),
    ("reduce-order-type", reduce, (D, "1"), {}, ValueError, "order='1'"),
    ("reduce-type", reduce, (G, 1), {}, TypeError, "design must be"),
    ("sweep-problem", sweep, ("index_table", {"kp": [70.0]}), {}, TypeError, "problem must be"),
    ("sweep-values", sweep, (P, {"kp": "abc"}), {}, ValueError, r"grid_or_samples\['kp'\]"),
    ("sweep-inf", sweep, (P, {"kp": [math.inf]}), {}, ValueError, r"grid_or_samples\['kp'\]"),
    ("sweep-name", sweep, (P, {"bogus": [1.0]}), {}, ValueError, "bogus"),
    ("sweep-point-value", sweep, (P, [{"kp": "70"}]), {}, ValueError, r"grid_or_samples\[0\]\['kp'\]"),
    ("sweep-chunksize", sweep, (P, {"kp": [70.0]}), {"chunksize": -2}, ValueError, "chunksize=-2"),
    ("sample_points-n", sample_points, (P, 0), {}, ValueError, "n=0"),
    ("sample_points-bounds", sample_points, (P, 3), {"bounds": {"kp": (1.0, math.nan)}}, ValueError,
     r"bounds\['kp'\]"),
    ("sweep-robustness", sweep, (P, {"kp": [70.0]}), {"robustness": 1}, TypeError, "robustness"),
    ("PILeadWeight-negative", hinfopt.PILeadWeight, (), {"kp": 1.0, "wz": -1.0, "wi": 1.0}, ValueError, "wz=-1.0"),
    ("NotchWeight-nan", hinfopt.NotchWeight, (), {"wn": math.nan, "zeta_z": 0.1, "zeta_p": 0.5}, ValueError,
     "wn=nan"),
    ("LowpassWeight-zero", hinfopt.LowpassWeight, (), {"wp": 0.0}, ValueError, "wp=0.0"),
    ("ProductWeight-type", hinfopt.ProductWeight, ([1, 2],), {}, TypeError, "factors="),
    ("DiagonalWeight-empty", hinfopt.DiagonalWeight, ([],), {}, TypeError, "axes="),
    ("Mechanism.make-saturation", hinfopt.Mechanism.make, ([[0, 1], [0, -1]], [[0], [1]], [[1, 0]]),
     {"saturation": -1.0}, ValueError, "saturation="),
    ("Mechanism.make-surface-sign", hinfopt.Mechanism.make, ([[0, 1], [0, -1]], [[0], [1]], [[1, 0]]),
     {"saturation": 5.0, "surfaces": [hinfopt.FrictionSurface("a", [0, -1], [0, 1], None)]}, ValueError,
     "surface 'a'"),
    ("Mechanism.make-shape", hinfopt.Mechanism.make, ([[0, 1], [0, -1]], [[0], [1], [2]], [[1, 0]]),
     {"saturation": 5.0}, ValueError, "B"),
    ("loop_margins-type", hinfopt.loop_margins, ("K", GD), {}, TypeError, "Kd must be"),
    ("loop_margins-dt", hinfopt.loop_margins, (control.c2d(G, 0.02), GD), {}, ValueError, "sample time mismatch"),
    ("simulate_mechanism-Ts", hinfopt.simulate_mechanism, (lambda: Lazy.get("problem").mechanism(), KD,
                                                           np.ones(10), -1.0), {}, ValueError, "Ts=-1.0"),
    ("TuneSettings-tol", hinfopt.TuneSettings, (), {"tol": -1.0}, ValueError, "tol=-1"),
    ("verify_sampled-type", hinfopt.verify_sampled, ("index_table",), {}, TypeError, "problem must be"),
    ("loop_diskmargin-at", hinfopt.loop_diskmargin, (D,), {"at": "middle"}, ValueError, "at='middle'"),
    ("loop_diskmargin-design", hinfopt.loop_diskmargin, (G,), {}, TypeError, "design must be"),
    ("loop_diskmargin-plant-shape", hinfopt.loop_diskmargin, (D, np.eye(2)), {}, ValueError, "plant is 2x2"),
    ("loop_diskmargin-plant-dt", hinfopt.loop_diskmargin, (D, GD), {}, ValueError, "sample time mismatch"),
    ("loop_diskmargin-sigma", hinfopt.loop_diskmargin, (D,), {"sigma": math.nan}, ValueError, "sigma=nan"),
    ("margin_table-problem", hinfopt.margin_table, ("index_table",), {}, TypeError, "problem must be"),
    ("margin_table-design", hinfopt.margin_table, (P, G), {}, TypeError, "design must be"),
    ("margin_tables-name", hinfopt.margin_tables, (["no_such_problem"],), {}, ValueError, "no_such_problem"),
    ("ncfsyn_2dof-T_ref-none", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": None, "rho": 1.0}, TypeError, "T_ref is required"),
    ("ncfsyn_2dof-T_ref-type", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": "fast", "rho": 1.0}, TypeError, "T_ref must be"),
    ("ncfsyn_2dof-T_ref-shape", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": np.eye(2), "rho": 1.0}, ValueError, "T_ref must be 1x1"),
    ("ncfsyn_2dof-T_ref-static", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": 1.0, "rho": 1.0}, ValueError, "T_ref has no states"),
    ("ncfsyn_2dof-T_ref-unstable", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": control.tf([1], [1, -1]), "rho": 1.0}, ValueError, "T_ref is not stable"),
    ("ncfsyn_2dof-T_ref-dt", hinfopt.ncfsyn_2dof, (GD,), {"T_ref": TREF, "rho": 1.0}, ValueError, "sample time mismatch: T_ref"),
    ("ncfsyn_2dof-rho-type", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": "1"}, TypeError, "rho must be a real number"),
    ("ncfsyn_2dof-rho-nan", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": math.nan}, ValueError, "rho=nan must be"),
    ("ncfsyn_2dof-rho-zero", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": 0.0}, ValueError, "rho=0.0 must be"),
    ("ncfsyn_2dof-eps-above-max", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": 1.0, "eps": 0.9}, ValueError, "eps=0.9 is not below eps_max"),
    ("ncfsyn_2dof-eps-and-gamma", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": 1.0, "eps": 0.3, "gamma_rel": 1.1}, ValueError, "eps.*gamma_rel"),
    ("ncfsyn_2dof-gamma-rel-low", hinfopt.ncfsyn_2dof, (G, W1), {"T_ref": TREF, "rho": 1.0, "gamma_rel": 0.5}, ValueError, "gamma_rel=0.5"),
    ("ncfsyn_2dof-method", hinfopt.ncfsyn_2dof, (GD,), {"T_ref": control.c2d(TREF, 0.01), "rho": 1.0, "discrete_method": "dare"}, ValueError, "discrete_method='dare'"),
    ("ncfsyn_2dof-type", hinfopt.ncfsyn_2dof, ("G",), {"T_ref": TREF, "rho": 1.0}, TypeError, "G must be"),
]


def _values(case):
    """The tuple of a case, plain or wrapped in ``pytest.param`` (a ParameterSet)."""
    return case.values if hasattr(case, "marks") else case


def _build(x):
    return x() if any(x is f for f in (D, KD, P)) or getattr(x, "__name__", "") == "<lambda>" else x


@pytest.mark.parametrize("case_id, fn, args, kwargs, exc, match", CASES,
                         ids=[_values(c)[0] for c in CASES])
def test_bad_input(case_id, fn, args, kwargs, exc, match):
    args = tuple(_build(a) for a in args)
    kwargs = {k: _build(v) for k, v in kwargs.items()}
    with pytest.raises(exc, match=match):
        fn(*args, **kwargs)


def test_every_public_callable_has_a_case():
    covered = {_values(c)[1] for c in CASES}
    exempt = {
        # records returned by functions (not built from user input), and the error class
        "Evaluation", "LmiCertificate", "MonteCarloResult", "NcfDesign", "SimResult", "TuneResult",
        "Verification", "Problem", "ProblemError", "DiskMargin", "Certificate", "Reduction", "TwoDofDesign",
        "MarginTable",
        # settings object without numeric checks to refuse (all fields optional)
        "TwinSettings", "CoulombViscous", "LuGre",
        # records returned by functions, or built by a checked constructor (Mechanism.make, cases above)
        "LoopMargins", "SpecCheck", "TuneIteration", "SampledVerification", "SimulationError", "CFiles",
        "Mechanism", "FrictionSurface", "ObjectiveTerm",
    }
    missing = [n for n in hinfopt.__all__
               if callable(getattr(hinfopt, n)) and n not in exempt and getattr(hinfopt, n) not in covered]
    assert not missing, f"public callables without a bad-input case: {missing}"
