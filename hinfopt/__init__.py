"""hinfopt: robust high-gain loop-shaping H∞ control of servomechanisms.

Conventions (see :mod:`hinfopt.synthesis` for the diagram): every controller
returned is for negative feedback ``u = K (r − y)``; ``gamma = 1/eps``;
``Gs = W2 G W1`` and ``K = W1 K_inf W2``.
"""

from .discrete import difference_equation, discretize
from .ncf import eps_max, ncf
from .norms import hinf_norm
from .synthesis import NcfDesign, ncfmargin, ncfsyn
from .weights import LeadWeight

__version__ = "0.1.0"

__all__ = [
    "LeadWeight",
    "NcfDesign",
    "difference_equation",
    "discretize",
    "eps_max",
    "hinf_norm",
    "ncf",
    "ncfmargin",
    "ncfsyn",
]
