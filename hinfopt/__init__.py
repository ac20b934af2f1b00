"""hinfopt: robust high-gain loop-shaping H∞ control of servomechanisms.

Conventions (see :mod:`hinfopt.synthesis` for the diagram): every controller
returned is for negative feedback ``u = K (r − y)``; ``gamma = 1/eps``;
``Gs = W2 G W1`` and ``K = W1 K_inf W2``.
"""

from .casadi_synthesis import casadi_synthesis
from .describing import dead_band, friction_error_gain, limit_cycles, saturation_df
from .discrete import difference_equation, discretize
from .evaluation import Evaluation, evaluate
from .export import export_c, write_c
from .friction import CoulombViscous, Karnopp, LuGre, Stribeck
from .coprime import eps_max, ncf
from .norms import hinf_norm
from .pid import PID
from .problems import Problem, ProblemError, load_problem
from .sdp import LmiCertificate, gamma_min_lmi, hinf_norm_lmi
from .simulation import MonteCarloResult, SimResult, metrics_table, monte_carlo, simulate
from .synthesis import NcfDesign, ncfmargin, ncfsyn
from .tuning import TuneResult, tune
from .twin import TwinSettings
from .verification import Verification, eps_tradeoff, plot_eps_tradeoff, verify
from .weights import LeadRollOffWeight, LeadWeight

__version__ = "0.1.0"

__all__ = [
    "CoulombViscous",
    "Evaluation",
    "Karnopp",
    "LmiCertificate",
    "LeadRollOffWeight",
    "LeadWeight",
    "LuGre",
    "MonteCarloResult",
    "NcfDesign",
    "PID",
    "Problem",
    "ProblemError",
    "SimResult",
    "Stribeck",
    "TuneResult",
    "TwinSettings",
    "Verification",
    "casadi_synthesis",
    "dead_band",
    "difference_equation",
    "discretize",
    "eps_max",
    "eps_tradeoff",
    "evaluate",
    "export_c",
    "friction_error_gain",
    "gamma_min_lmi",
    "hinf_norm",
    "hinf_norm_lmi",
    "limit_cycles",
    "load_problem",
    "metrics_table",
    "monte_carlo",
    "ncf",
    "ncfmargin",
    "ncfsyn",
    "plot_eps_tradeoff",
    "saturation_df",
    "simulate",
    "tune",
    "verify",
    "write_c",
]
