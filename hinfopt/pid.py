"""A discrete PID controller with optional anti-windup, the paper's comparison baseline.

Continuous law (negative feedback, ``u = C(s) e`` with ``e = r - y``, as every
controller in hinfopt):

.. math:: C(s) = k_p + \\frac{k_i}{s} + \\frac{k_d s}{T_f s + 1}

Discretized at ``Ts`` (Åström & Hägglund, *Advanced PID Control*, 2006,
sec. 3.5): forward-Euler integrator and backward-difference filtered
derivative,

.. math::

    I_{k+1} = I_k + T_s e_k, \\qquad
    d_k = a\\,d_{k-1} + b\\,(e_k - e_{k-1}),\\; a = \\frac{T_f}{T_f + T_s},\\; b = \\frac{k_d}{T_f + T_s},

    u_k = k_p e_k + k_i I_k + d_k .

Anti-windup (same reference, sec. 3.5): ``"clamping"`` (conditional
integration: the integrator is frozen while the output is saturated and the
error would drive it further into saturation) or ``"back_calculation"``
(``I_{k+1} = I_k + T_s e_k + T_s (u^{sat}_k - u_k) / (k_i T_t)``, tracking
time ``T_t``, default ``sqrt(T_i T_d)`` or ``T_i`` without derivative).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

__all__ = ["PID", "ANTI_WINDUP"]

ANTI_WINDUP = ("none", "clamping", "back_calculation")


def _nonneg(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"PID: {name} must be a real number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"PID: {name}={value!r} must be finite and >= 0")
    return value


@dataclass(frozen=True, kw_only=True)
class PID:
    """PID with derivative filter and anti-windup (negative feedback, ``u = C e``).

    Parameters
    ----------
    kp : float
        Proportional gain (V/rad).
    ki : float
        Integral gain (V/(rad s)); 0 = no integral action.
    kd : float
        Derivative gain (V s/rad).
    derivative_filter : float
        Derivative filter time constant ``T_f`` (s), 0 = unfiltered difference.
    anti_windup : {"none", "clamping", "back_calculation"}
    tracking_time : float, optional
        Back-calculation tracking time ``T_t`` (s).

    Examples
    --------
    >>> C = PID(kp=30.0, ki=300.0, kd=0.4, derivative_filter=0.002)
    >>> Kd = C.discrete(0.002)
    >>> float(Kd.D[0, 0])  # kp + kd / (Tf + Ts) = 30 + 0.4 / 0.004
    130.0
    """

    kp: float
    ki: float
    kd: float
    derivative_filter: float = 0.0
    anti_windup: str = "none"
    tracking_time: float | None = None

    def __post_init__(self):
        for name in ("kp", "ki", "kd", "derivative_filter"):
            object.__setattr__(self, name, _nonneg(name, getattr(self, name)))
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(f"PID: anti_windup={self.anti_windup!r} is not allowed; use one of {ANTI_WINDUP}")
        if self.tracking_time is not None:
            tt = _nonneg("tracking_time", self.tracking_time)
            if tt == 0:
                raise ValueError("PID: tracking_time=0.0 must be > 0 (s)")
            object.__setattr__(self, "tracking_time", tt)
        if self.anti_windup != "none" and self.ki == 0:
            raise ValueError(f"PID: anti_windup={self.anti_windup!r} needs integral action; ki=0.0")

    @property
    def effective_tracking_time(self) -> float:
        """``T_t``: as given, else ``sqrt(T_i T_d)`` (or ``T_i`` when kd = 0); inf without ki."""
        if self.tracking_time is not None:
            return self.tracking_time
        if self.ki == 0:
            return math.inf
        Ti = self.kp / self.ki if self.kp > 0 else 1.0 / self.ki
        return math.sqrt(Ti * self.kd / self.kp) if (self.kd > 0 and self.kp > 0) else Ti

    def tf(self) -> control.TransferFunction:
        """The continuous law ``C(s)`` (for loop analysis)."""
        s = control.tf("s")
        return self.kp + self.ki / s + self.kd * s / (self.derivative_filter * s + 1)

    def discrete(self, Ts: float) -> control.StateSpace:
        """The discrete law as a ``StateSpace`` with states ``(I, w)`` (integrator first).

        ``w_k = a d_{k-1} - b e_{k-1}`` so that ``d_k = w_k + b e_k`` (see module docstring).
        """
        if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (math.isfinite(Ts) and Ts > 0):
            raise ValueError(f"PID.discrete: Ts={Ts!r} must be a sample time > 0 (s)")
        a = self.derivative_filter / (self.derivative_filter + Ts)
        b = self.kd / (self.derivative_filter + Ts)
        A = np.array([[1.0, 0.0], [0.0, a]])
        B = np.array([[Ts], [b * (a - 1.0)]])
        C = np.array([[self.ki, 1.0]])
        D = np.array([[self.kp + b]])
        return control.ss(A, B, C, D, Ts)
