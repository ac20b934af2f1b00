"""hinfopt: robust high-gain loop-shaping H∞ control of servomechanisms.

Conventions (see :mod:`hinfopt.synthesis` for the diagram): every controller
returned is for negative feedback ``u = K (r − y)``; ``gamma = 1/eps``;
``Gs = W2 G W1`` and ``K = W1 K_inf W2``.
"""

from .casadi_synthesis import casadi_synthesis
from .coprime import eps_max, ncf
from .describing import dead_band, friction_error_gain, limit_cycles, saturation_df
from .discrete import difference_equation, discretize
from .diskmargin import DiskMargin, diskmargin, loop_diskmargin
from .evaluation import Evaluation, LoopMargins, SpecCheck, evaluate, loop_margins
from .export import CFiles, export_c, write_c
from .friction import CoulombViscous, Karnopp, LuGre, Stribeck
from .gap import nugap
from .mechanism import FrictionSurface, Mechanism
from .norms import hinf_norm
from .pid import PID
from .problems import ObjectiveTerm, Problem, ProblemError, builtin_problems, load_problem
from .reduction import Reduction, reduce
from .robustness import (Certificate, MarginTable, PlantFamily, margin_table, margin_tables, plot_robust_stability,
                         robust_stability)
from .sdp import LmiCertificate, gamma_min_lmi, hinf_norm_lmi
from .simulation import (MonteCarloResult, SimResult, SimulationError, metrics_table, monte_carlo, simulate,
                         simulate_mechanism)
from .sweep import sample_points, sweep
from .synthesis import NcfDesign, ncfmargin, ncfsyn
from .tuning import TuneIteration, TuneResult, TuneSettings, tune
from .twin import TwinSettings
from .twodof import TwoDofDesign, ncfsyn_2dof
from .verification import (SampledVerification, Verification, eps_tradeoff, plot_eps_tradeoff, verify,
                           verify_sampled)
from .weights import (DiagonalWeight, LeadRollOffWeight, LeadWeight, LowpassWeight, NotchWeight, PILeadWeight,
                      ProductWeight)

__version__ = "0.1.0"

__all__ = [
    "builtin_problems",
    "casadi_synthesis",
    "Certificate",
    "CFiles",
    "CoulombViscous",
    "dead_band",
    "DiagonalWeight",
    "difference_equation",
    "discretize",
    "DiskMargin",
    "diskmargin",
    "eps_max",
    "eps_tradeoff",
    "evaluate",
    "Evaluation",
    "export_c",
    "friction_error_gain",
    "FrictionSurface",
    "gamma_min_lmi",
    "hinf_norm",
    "hinf_norm_lmi",
    "Karnopp",
    "LeadRollOffWeight",
    "LeadWeight",
    "limit_cycles",
    "LmiCertificate",
    "load_problem",
    "loop_diskmargin",
    "loop_margins",
    "LoopMargins",
    "LowpassWeight",
    "margin_table",
    "margin_tables",
    "MarginTable",
    "LuGre",
    "Mechanism",
    "metrics_table",
    "monte_carlo",
    "MonteCarloResult",
    "ncf",
    "NcfDesign",
    "ncfmargin",
    "ncfsyn",
    "ncfsyn_2dof",
    "NotchWeight",
    "nugap",
    "ObjectiveTerm",
    "PID",
    "PILeadWeight",
    "PlantFamily",
    "plot_eps_tradeoff",
    "plot_robust_stability",
    "Problem",
    "ProblemError",
    "ProductWeight",
    "reduce",
    "Reduction",
    "robust_stability",
    "sample_points",
    "SampledVerification",
    "saturation_df",
    "SimResult",
    "simulate",
    "simulate_mechanism",
    "SimulationError",
    "SpecCheck",
    "Stribeck",
    "sweep",
    "tune",
    "TuneIteration",
    "TuneResult",
    "TuneSettings",
    "TwinSettings",
    "TwoDofDesign",
    "Verification",
    "verify",
    "verify_sampled",
    "write_c",
]
