"""Loop-shaping weight parametrizations.

A weight parametrization is a small frozen class whose fields are the tunable
parameters (``names``) and whose :meth:`tf` returns the weight as a
``control.TransferFunction``. Improper weights (such as the paper's
``kp (s/ωz + 1)``) are returned as improper transfer functions; ``ncfsyn``
accepts them whenever the shaped plant and the controller are proper.

New parametrizations (a roll-off pole, a PI-type weight) are a new class here
with the same members: ``names``, ``from_values`` and ``tf`` (numeric), and,
for the differentiable synthesis of :mod:`hinfopt.casadi_synthesis`, the two
CasADi forms ``shape_ca`` (the shaped plant ``Gs = G W1``) and
``controller_ca`` (the final controller ``K = W1 K_∞``), both taking the
parameter vector ``theta`` in ``names`` order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import casadi as ca
import control
import numpy as np

__all__ = ["LeadWeight"]


def _positive_finite(name: str, value: float, owner: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{owner}: {name} must be a real number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{owner}: {name}={value!r} must be finite and > 0")
    return value


@dataclass(frozen=True)
class LeadWeight:
    r"""Proportional gain with one zero, Choi & Kim (1996) eq. (20).

    .. math:: W_1(s) = k_p \left(\frac{s}{\omega_z} + 1\right)

    Parameters
    ----------
    kp : float
        Low-frequency gain (> 0). The paper uses 70.
    wz : float
        Zero frequency in rad/s (> 0). The paper uses 105.

    Examples
    --------
    >>> W1 = LeadWeight(kp=70.0, wz=105.0).tf()
    >>> round(float(W1(1j * 105.0).real), 6)
    70.0
    """

    kp: float
    wz: float
    names: ClassVar[tuple[str, ...]] = ("kp", "wz")

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp", _positive_finite("kp", self.kp, "LeadWeight"))
        object.__setattr__(self, "wz", _positive_finite("wz", self.wz, "LeadWeight"))

    @classmethod
    def from_values(cls, values: dict[str, float]) -> "LeadWeight":
        """Build from a mapping with exactly the keys in :attr:`names`."""
        unknown = set(values) - set(cls.names)
        missing = set(cls.names) - set(values)
        if unknown or missing:
            raise ValueError(
                f"LeadWeight takes keys {cls.names}; got {sorted(values)}"
                + (f" (unknown {sorted(unknown)})" if unknown else "")
                + (f" (missing {sorted(missing)})" if missing else "")
            )
        return cls(**values)

    def tf(self) -> control.TransferFunction:
        """The weight as an (improper) continuous transfer function."""
        return control.tf([self.kp / self.wz, self.kp], [1.0])

    @staticmethod
    def shape_ca(A, B, C, D, theta):
        r"""Shaped plant ``Gs = G W1`` as CasADi matrices (SISO ``G``).

        With ``W1 = kp (s/ωz + 1)`` and ``s G(s) = CA(sI − A)⁻¹B + CB`` (``D = 0``):
        ``Gs = (A, B, kp (C + CA/ωz), kp CB/ωz)``; proper only for a strictly
        proper ``G``, and ``D_s = 0`` (structurally) when ``CB = 0``.
        """
        if np.any(np.asarray(D) != 0):
            raise ValueError(f"LeadWeight: the plant must be strictly proper (D = 0) for an improper W1; got D={np.asarray(D).tolist()}")
        kp, wz = theta[0], theta[1]
        Cs = kp * (C + C @ A / wz)
        CB = np.asarray(C @ B, float)
        Ds = ca.DM.zeros(1, 1) if np.all(CB == 0) else kp * ca.DM(CB) / wz
        return A, B, Cs, Ds

    @staticmethod
    def controller_ca(AK, BK, CK, DK, theta):
        r"""Final controller ``K = W1 K_∞`` as CasADi matrices.

        ``K = kp (K_∞ + s K_∞/ωz) = (A_K, B_K, kp (C_K + C_K A_K/ωz), kp C_K B_K/ωz)``,
        proper because ``K_∞`` is strictly proper (``D_K = 0``).
        """
        if not DK.is_zero():
            raise ValueError("LeadWeight: K_inf must be strictly proper (D_K = 0) for an improper W1; "
                             "the shaped plant has a direct feedthrough")
        kp, wz = theta[0], theta[1]
        return AK, BK, kp * (CK + CK @ AK / wz), kp * (CK @ BK) / wz
