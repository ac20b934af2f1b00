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

__all__ = ["LeadWeight", "LeadRollOffWeight"]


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


def _series_shape(A, B, C, D, Aw, Bw, Cw, Dw):
    """``Gs = G W`` for a proper weight ``W`` (W acts first): states ``(x_G, x_W)``."""
    n, nw = A.shape[0], Aw.shape[0]
    As = ca.vertcat(ca.horzcat(A, B @ Cw), ca.horzcat(ca.DM.zeros(nw, n), Aw))
    return As, ca.vertcat(B @ Dw, Bw), ca.horzcat(C, D @ Cw), D @ Dw


def _series_controller(AK, BK, CK, DK, Aw, Bw, Cw, Dw):
    """``K = W K_∞`` for a proper weight ``W`` (K_∞ acts first): states ``(x_K, x_W)``."""
    n, nw = AK.shape[0], Aw.shape[0]
    A = ca.vertcat(ca.horzcat(AK, ca.MX.zeros(n, nw)), ca.horzcat(Bw @ CK, Aw))
    return A, ca.vertcat(BK, Bw @ DK), ca.horzcat(Dw @ CK, Cw), Dw @ DK


@dataclass(frozen=True)
class LeadRollOffWeight:
    r"""Lead weight with a roll-off pole (proper), a second parametrization.

    .. math:: W_1(s) = k_p \frac{s/\omega_z + 1}{s/\omega_p + 1}
              = k_p \frac{\omega_p}{\omega_z}\left(1 + \frac{\omega_z - \omega_p}{s + \omega_p}\right)

    The roll-off pole ``ωp`` (> ωz) limits the high-frequency gain of the
    paper's ``kp (s/ωz + 1)``; for ``ωp → ∞`` it tends to :class:`LeadWeight`.

    Parameters
    ----------
    kp : float
        Low-frequency gain (> 0).
    wz : float
        Zero frequency, rad/s (> 0).
    wp : float
        Pole frequency, rad/s (> 0).

    Examples
    --------
    >>> W1 = LeadRollOffWeight(kp=70.0, wz=105.0, wp=1000.0).tf()
    >>> round(float(abs(W1(0.0))), 6)
    70.0
    """

    kp: float
    wz: float
    wp: float
    names: ClassVar[tuple[str, ...]] = ("kp", "wz", "wp")

    def __post_init__(self) -> None:
        for n in self.names:
            object.__setattr__(self, n, _positive_finite(n, getattr(self, n), "LeadRollOffWeight"))

    @classmethod
    def from_values(cls, values: dict[str, float]) -> "LeadRollOffWeight":
        """Build from a mapping with exactly the keys in :attr:`names`."""
        if set(values) != set(cls.names):
            raise ValueError(f"LeadRollOffWeight takes keys {cls.names}; got {sorted(values)}")
        return cls(**values)

    def tf(self) -> control.TransferFunction:
        """The weight as a proper continuous transfer function."""
        return control.tf([self.kp / self.wz, self.kp], [1.0 / self.wp, 1.0])

    @staticmethod
    def _ss_ca(theta):
        kp, wz, wp = theta[0], theta[1], theta[2]
        return -wp, ca.MX(1.0), kp * wp / wz * (wz - wp), kp * wp / wz

    @classmethod
    def shape_ca(cls, A, B, C, D, theta):
        """Shaped plant ``Gs = G W1`` (series with the weight's realization)."""
        return _series_shape(A, B, C, D, *cls._ss_ca(theta))

    @classmethod
    def controller_ca(cls, AK, BK, CK, DK, theta):
        """Final controller ``K = W1 K_∞`` (series)."""
        return _series_controller(AK, BK, CK, DK, *cls._ss_ca(theta))
