"""Discretization of controllers and the difference equation that runs on the target.

``discretize`` maps a continuous controller to ``dt = Ts``; Tustin
(``s = a (z−1)/(z+1)``, ``a = 2/Ts``, or ``a = ω₀/tan(ω₀Ts/2)`` when prewarped
at ω₀) is the paper's choice (Choi & Kim (1996) sec. 5). ``difference_equation``
returns the coefficients of

.. math:: u(k) = -\\sum_{i=1}^{n} a_i\\,u(k-i) + \\sum_{i=0}^{n} b_i\\,e(k-i),

the form of the paper's eq. (22), computed from the state space without a
transfer-function round trip: ``a = det(zI − A)`` and, per channel,
``b = D·a + det(zI − A + B_j C_i) − a`` (the rank-one determinant identity).
"""

from __future__ import annotations

import math
from typing import Literal

import control
import numpy as np
import scipy.signal

from .systems import bilinear_to_discrete, to_mats, to_ss

__all__ = ["discretize", "difference_equation"]

_METHODS = ("tustin", "zoh", "foh")


def discretize(K, Ts: float, *, method: Literal["tustin", "zoh", "foh"] = "tustin",
               prewarp: float | None = None) -> control.StateSpace:
    """Discretize a continuous system at sample time ``Ts``.

    Parameters
    ----------
    K : StateSpace or TransferFunction
        Continuous (dt = 0) system.
    Ts : float
        Sample time in seconds, > 0.
    method : {"tustin", "zoh", "foh"}
        Tustin (bilinear, the paper's choice), zero- or first-order hold.
    prewarp : float, optional
        Tustin only: frequency ω₀ in rad/s matched exactly, ``0 < ω₀ < π/Ts``.

    Examples
    --------
    >>> import control
    >>> Kd = discretize(control.tf([1], [1, 1]), 0.1)
    >>> round(float(Kd.dcgain()), 12)
    1.0
    """
    if method not in _METHODS:
        raise ValueError(f"method={method!r} is not one of {_METHODS}")
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float, np.floating)) or not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts={Ts!r} must be a finite sample time > 0 in seconds, e.g. Ts=0.002")
    Ks = to_mats(K, "K")
    if Ks.dt:
        raise ValueError(f"K is already discrete (dt={Ks.dt}); discretize takes a continuous system (dt=0)")
    if prewarp is not None and method != "tustin":
        raise ValueError(f"prewarp={prewarp!r} applies only to method='tustin', not {method!r}")
    if method == "tustin":
        a = 2.0 / Ts
        if prewarp is not None:
            if not (0 < prewarp < math.pi / Ts):
                raise ValueError(f"prewarp={prewarp!r} must lie in (0, pi/Ts) = (0, {math.pi / Ts:.6g}) rad/s")
            a = prewarp / math.tan(prewarp * Ts / 2)
        return to_ss(bilinear_to_discrete(Ks, float(Ts), a=a))
    A, B, C, D, _ = Ks
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), Ts, method=method)
    return control.ss(Ad, Bd, Cd, Dd, float(Ts))


def difference_equation(Kd) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients ``(b, a)`` of the difference equation of a discrete system.

    ``a`` has ``a[0] = 1`` (length n+1); ``b`` has length n+1 for a SISO
    system and shape ``(p, m, n+1)`` otherwise (common denominator ``a``).
    With the paper's sign, ``u(k) = −a[1] u(k−1) − … + b[0] e(k) + b[1] e(k−1) + …``.

    Examples
    --------
    >>> import control
    >>> b, a = difference_equation(control.ss([[0.5]], [[1.0]], [[2.0]], [[0.0]], 0.1))
    >>> a.tolist(), b.tolist()
    ([1.0, -0.5], [0.0, 2.0])
    """
    A, B, C, D, dt = to_mats(Kd, "Kd")
    if not dt:
        raise ValueError("Kd is continuous (dt=0); call discretize(K, Ts) first")
    a = np.poly(A) if A.size else np.ones(1)
    p, m = D.shape
    b = np.empty((p, m, a.size))
    for i in range(p):
        for j in range(m):
            rank_one = np.poly(A - np.outer(B[:, j], C[i, :])) if A.size else np.ones(1)
            b[i, j] = D[i, j] * a + rank_one - a
    return (b[0, 0], a) if (p, m) == (1, 1) else (b, a)
