"""Loop-shaping weight parametrizations.

A weight parametrization is a small frozen class whose fields are the tunable
parameters (``names``) and whose :meth:`tf` returns the weight as a
``control.TransferFunction``. Improper weights (such as the paper's
``kp (s/ωz + 1)``) are returned as improper transfer functions; ``ncfsyn``
accepts them whenever the shaped plant and the controller are proper.

New parametrizations (a roll-off pole, a PI-type weight) are a new class here
with the same three members: ``names``, ``from_values`` and ``tf``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import control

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
