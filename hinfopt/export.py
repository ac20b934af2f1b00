"""Controller code export: a self-contained C99 implementation of a discrete controller.

The generated code runs the state-space recursion of ``Kd = (A, B, C, D)``,

.. math:: u(k) = C x(k) + D e(k), \\qquad x(k+1) = A x(k) + B e(k),

with ``e = r − y`` and ``u = K e`` (negative feedback, the convention of every
controller hinfopt returns; ``docs/design.md``, "Conventions"). The state-space
form is used rather than the difference equation of
:func:`hinfopt.difference_equation` (the form of Choi & Kim (1996) eq. (22),
quoted in the generated comment) because a high-order polynomial recursion
loses accuracy as poles cluster near z = 1 (fast sampling); for the paper's
2-state controller both are equivalent.

Actuator limit: with ``saturation=umax`` every output is clamped to
``[−umax, umax]`` inside the step function, with the same anti-windup as
:func:`hinfopt.simulate` for an LTI controller:

- ``anti_windup="none"``: plain clamp after the controller; the state update
  is the unsaturated ``x⁺ = A x + B e``.
- ``anti_windup="hanus"``: the self-conditioned form (Hanus, Kinnaert &
  Henrotte, Automatica 1987), ``x⁺ = (A − B D⁻¹ C) x + B D⁻¹ sat(u)``, i.e.
  ``x⁺ = A x + B e + B D⁻¹ (sat(u) − u)``; it needs an invertible ``D`` and
  the controller's zeros (eigenvalues of ``A − B D⁻¹ C``) inside the unit
  circle, since the state runs on them while saturated; otherwise refused.

Two degrees of freedom (``two_dof=True``): the controller is ``K = [K_r, −K_y]``
on ``w = [r; y]`` (``u = K_r r − K_y y``, ``K_y`` in negative feedback, a
``TwoDofDesign``'s ``K`` discretized), and the step function takes ``r`` and
``y`` instead of ``e``; ``e`` is then ``w`` in the equations above, and the Hanus
form conditions the reference: with ``B = [B_r, B_y]``, ``D = [D_r, D_y]``,
``x⁺ = (A − B_r D_r⁻¹ C) x + (B_y − B_r D_r⁻¹ D_y) y + B_r D_r⁻¹ sat(u)``
(needs invertible ``D_r``), as :func:`hinfopt.simulate`.

Feedforward (``feedforward=`` gains, e.g. ``Problem.feedforward_gains()``): the
step function also takes the reference's analytic velocity ``dr`` and
acceleration ``ddr`` at ``t_k + Ts/2`` (``+ Ts`` with a computation delay) and
adds ``u_ff = Kv dr + Ka ddr + kc sign(dr)`` to ``u`` before the clamp; the
Hanus form then runs on the controller's own part, ``sat(u) − u_ff`` in place of
``sat(u)``. Chosen over a ``u_ff`` input so the gains travel with the
controller: the caller supplies the trajectory's derivatives, which a motion
planner has anyway.

Single precision (``precision="float"``) rounds the coefficients and runs
every operation in ``float``; the generated comment quotes the worst deviation
from the double-precision recursion measured over :func:`reference_trajectory`.
"""

from __future__ import annotations

import math
import os
import secrets
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from .discrete import difference_equation
from .systems import to_mats

__all__ = ["export_c", "write_c", "CFiles", "FloatDeviation", "FeedforwardRecord", "reference_trajectory",
           "float_deviation"]

_ANTI_WINDUP = ("none", "hanus")
_PRECISION = ("double", "float")
_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline int "
    "long register restrict return short signed sizeof static struct switch typedef union unsigned void "
    "volatile while _Bool _Complex _Imaginary".split())
# Reference trajectory: 500 samples of a unit step, 500 of release, 1000 of a linear chirp
# from 0.001 to 0.25 cycles per sample (half the Nyquist frequency).
_TRAJ_STEP, _TRAJ_RELEASE, _TRAJ_CHIRP = 500, 500, 1000
_CHIRP_F0, _CHIRP_F1 = 1e-3, 0.25
# With saturation, the trajectory is scaled so that the unsaturated |u| peaks at this multiple of umax.
_TRAJ_OVERDRIVE = 2.0
# Hanus inverts D: refused beyond this condition number.
_HANUS_MAX_COND = 1e12
_ZERO_CIRCLE_TOL = 1e-9      # |z| of a Hanus zero that counts as on the unit circle (rounding of z = -1)


def _check_name(name) -> str:
    if not isinstance(name, str):
        raise TypeError(f"name={name!r} must be a str, a C identifier such as 'servo_k'")
    ok = (name.isascii() and 0 < len(name) <= 63 and (name[0].isalpha())
          and all(c.isalnum() or c == "_" for c in name) and name not in _C_KEYWORDS)
    if not ok:
        raise ValueError(f"name={name!r} is not a C identifier; use up to 63 ASCII letters, digits and '_', "
                         "starting with a letter, not a C keyword, e.g. name='servo_k'")
    return name


@dataclass(frozen=True)
class _Law:
    """The control law as executed, on the step function's inputs ``w`` (``e``, or ``[r; y]`` for a
    2-DOF controller) and, with feedforward, ``ṙ`` (``dr``) and ``r̈`` (``ddr``):

    ``u = C x + D w + u_ff`` with ``u_ff = Kv dr + Ka ddr + kc sign(dr)`` (0 without feedforward),
    ``us = sat(u)``, then ``x⁺ = Ax x + Bx v`` with ``v = w`` (no anti-windup) or, Hanus,
    ``v = us − u_ff`` (plus ``By y`` for a 2-DOF controller)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Ax: np.ndarray
    Bx: np.ndarray
    saturation: float | None
    hanus: bool
    Ts: float
    two_dof: bool = False
    By: np.ndarray | None = None          # 2-DOF Hanus: the y-part of B - L D (n x p)
    Kv: np.ndarray | None = None          # feedforward gains (m x p), (m x p), (m,)
    Ka: np.ndarray | None = None
    kc: np.ndarray | None = None

    @property
    def n_ref(self) -> int:
        """Number of reference (= measured) channels p."""
        return self.D.shape[1] // 2 if self.two_dof else self.D.shape[1]

    @property
    def feedforward(self) -> bool:
        return self.Kv is not None

    @property
    def n_inputs(self) -> int:
        """Columns of the step function's inputs: ``w`` then, with feedforward, ``dr`` and ``ddr``."""
        return self.D.shape[1] + (2 * self.n_ref if self.feedforward else 0)


def _gain(value, shape: tuple[int, ...], label: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float) if not isinstance(value, bool) else None
    if arr is None or arr.dtype == object:
        raise TypeError(f"feedforward.{label}={value!r} must be numbers of shape {shape}")
    if arr.size == 1 and int(np.prod(shape)) == 1:
        arr = arr.reshape(shape)
    if arr.shape != shape:
        raise ValueError(f"feedforward.{label} has shape {arr.shape}; this controller needs {shape} "
                         f"(one row per actuator, one column per reference channel)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"feedforward.{label}={arr.tolist()} has non-finite entries; give finite gains")
    return arr


def _feedforward(ff, m: int, p: int):
    """``(Kv, Ka, kc)`` of a feedforward record (attributes ``velocity``, ``acceleration``, ``coulomb``)."""
    if ff is None:
        return None, None, None
    missing = [a for a in ("velocity", "acceleration") if not hasattr(ff, a)]
    if missing:
        raise TypeError(f"feedforward={ff!r} lacks {missing}; give Problem.feedforward_gains() (a record with "
                        "velocity (m x p), acceleration (m x p) and coulomb (m,)), or None for no feedforward")
    Kv = _gain(ff.velocity, (m, p), "velocity")
    Ka = _gain(ff.acceleration, (m, p), "acceleration")
    coulomb = getattr(ff, "coulomb", None)
    kc = np.zeros(m) if coulomb is None else _gain(coulomb, (m,), "coulomb")
    if np.any(kc != 0) and m != p:
        raise ValueError(f"feedforward.coulomb is nonzero but the controller has {m} outputs and {p} reference "
                         "channels; Coulomb compensation kc_i sign(dr_i) needs one actuator per axis")
    return Kv, Ka, kc


def _law(Kd, saturation, anti_windup, two_dof: bool = False, feedforward=None) -> _Law:
    if hasattr(Kd, "K") and hasattr(Kd, "gamma"):
        two = hasattr(Kd, "K_y")
        raise TypeError(f"Kd is a {type(Kd).__name__}, not a discrete controller; export its discretized K, "
                        f"e.g. export_c(hinfopt.discretize(design.K, Ts){', two_dof=True' if two else ''})")
    A, B, C, D, dt = to_mats(Kd, "Kd")
    if not dt:
        raise ValueError("Kd is continuous (dt=0); export the discretized controller, "
                         "e.g. export_c(hinfopt.discretize(K, Ts))")
    if dt is True:
        raise ValueError("Kd has an unspecified sample time (dt=True); give it dt=Ts in seconds")
    for label, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"Kd.{label} has non-finite entries; only a finite controller can be exported")
    if not isinstance(two_dof, bool):
        raise TypeError(f"two_dof={two_dof!r} must be True (inputs [r; y]) or False (input e = r - y)")
    m, nw = D.shape
    if two_dof and nw % 2:
        raise ValueError(f"two_dof=True needs a controller with inputs [r; y] (2p of them); Kd has {nw} inputs. "
                         "Export discretize(design.K, Ts) of a TwoDofDesign, or two_dof=False for u = K e")
    p = nw // 2 if two_dof else nw
    Kv, Ka, kc = _feedforward(feedforward, m, p)
    if saturation is not None:
        if isinstance(saturation, bool) or not isinstance(saturation, (int, float, np.floating)) or not (
                math.isfinite(saturation) and saturation > 0):
            raise ValueError(f"saturation={saturation!r} must be the actuator limit umax > 0 (outputs are "
                             "clamped to [-umax, umax]), or None for no limit")
        saturation = float(saturation)
    if anti_windup not in _ANTI_WINDUP:
        raise ValueError(f"anti_windup={anti_windup!r} is not one of {_ANTI_WINDUP}")
    hanus = anti_windup == "hanus"
    if hanus and saturation is None:
        raise ValueError("anti_windup='hanus' acts on the saturated output; give saturation=umax as well")
    Ax, Bx, By = A, B, None
    if hanus:
        # conditioned on the reference input (Hanus, Kinnaert & Henrotte 1987): D_c is D (1-DOF, w = e)
        # or the r-part D_r of a 2-DOF controller
        Dc, Bc = (D[:, :p], B[:, :p]) if two_dof else (D, B)
        part = "r-part D_r of D" if two_dof else "D"
        if Dc.shape[0] != Dc.shape[1] or np.linalg.cond(Dc) > _HANUS_MAX_COND:
            raise ValueError(f"anti_windup='hanus' needs a square invertible {part} (it inverts it); this "
                             f"controller's is {Dc.shape[0]}x{Dc.shape[1]} with condition number "
                             f"{np.linalg.cond(Dc):.3g}; use anti_windup='none'")
        if Dc.shape == (1, 1):        # the simulator's arithmetic exactly: (A - B C / D, B / D)
            Ax, Bx = A - np.outer(Bc[:, 0], C[0]) / Dc[0, 0], Bc / Dc[0, 0]
        else:
            Bx = np.linalg.solve(Dc.T, Bc.T).T
            Ax = A - Bx @ C
        if two_dof:
            By = B[:, p:] - Bx @ D[:, p:]
        # a zero on the unit circle (Tustin puts those of a strictly proper part at z = -1) keeps
        # the conditioned state bounded; only zeros outside it, beyond rounding, make it diverge
        zeros = np.linalg.eigvals(Ax) if Ax.size else np.zeros(0)
        outside = np.abs(zeros) > 1.0 + _ZERO_CIRCLE_TOL
        if outside.any():
            what = "A - B_r D_r^-1 C" if two_dof else "A - B D^-1 C"
            raise ValueError(f"anti_windup='hanus' runs the controller's zeros (eigenvalues of {what}) while "
                             "saturated; this controller has zeros outside the unit circle "
                             f"({', '.join(f'{z:.4g}' for z in zeros[outside])}), so its state "
                             "would diverge; use anti_windup='none'")
    return _Law(A, B, C, D, Ax, Bx, saturation, hanus, float(dt), two_dof, By, Kv, Ka, kc)


def _split(law: _Law, inputs: np.ndarray):
    """The step function's input columns as ``(w, dr, ddr)`` (``dr``, ``ddr`` None without feedforward)."""
    inputs = np.asarray(inputs)
    nw, p = law.D.shape[1], law.n_ref
    if inputs.ndim != 2 or inputs.shape[1] != law.n_inputs:
        raise ValueError(f"inputs have shape {inputs.shape}; this controller's step function takes "
                         f"{law.n_inputs} per sample ({_input_names(law)})")
    if not law.feedforward:
        return inputs, None, None
    return inputs[:, :nw], inputs[:, nw:nw + p], inputs[:, nw + p:]


def _input_names(law: _Law) -> str:
    p = law.n_ref
    names = [f"r[{p}]", f"y[{p}]"] if law.two_dof else [f"e[{p}]"]
    if law.feedforward:
        names += [f"dr[{p}]", f"ddr[{p}]"]
    return ", ".join(names)


def _run(law: _Law, inputs: np.ndarray, dtype) -> np.ndarray:
    """The generated C loop, operation by operation, in ``dtype`` (rows accumulated left to right)."""
    C, D, Ax, Bx = (np.asarray(M, dtype) for M in (law.C, law.D, law.Ax, law.Bx))
    By = None if law.By is None else np.asarray(law.By, dtype)
    ff = law.feedforward
    if ff:
        Kv, Ka, kc = (np.asarray(M, dtype) for M in (law.Kv, law.Ka, law.kc))
        coulomb = bool(np.any(law.kc != 0))
    W, DR, DDR = _split(law, np.asarray(inputs, dtype))
    m, nw, n, p = D.shape[0], D.shape[1], Ax.shape[0], law.n_ref
    umax = None if law.saturation is None else dtype(law.saturation)
    x = np.zeros(n, dtype)
    out = np.empty((W.shape[0], m), dtype)
    for k in range(W.shape[0]):
        wk = W[k]
        u = np.zeros(m, dtype)
        for j in range(n):
            u = u + C[:, j] * x[j]
        for j in range(nw):
            u = u + D[:, j] * wk[j]
        if ff:
            uff = np.zeros(m, dtype)
            for j in range(p):
                uff = uff + Kv[:, j] * DR[k, j]
            for j in range(p):
                uff = uff + Ka[:, j] * DDR[k, j]
            if coulomb:
                uff = uff + kc * np.sign(DR[k])
            u = u + uff
        us = u if umax is None else np.minimum(np.maximum(u, -umax), umax)
        if law.hanus:
            v = us - uff if ff else us
        else:
            v = wk
        xn = np.zeros(n, dtype)
        for j in range(n):
            xn = xn + Ax[:, j] * x[j]
        if By is not None:
            for j in range(p):
                xn = xn + By[:, j] * wk[p + j]
        for j in range(v.size):
            xn = xn + Bx[:, j] * v[j]
        x = xn
        out[k] = us
    return out.astype(float)


def reference_trajectory(Kd, *, saturation: float | None = None, anti_windup: str = "none",
                         two_dof: bool = False, feedforward=None) -> np.ndarray:
    """The built-in input trajectory over which :func:`export_c` measures single precision.

    2000 samples of ``e0 s(k)``: ``s = 1`` for 500 samples (a step), ``s = 0``
    for 500 (release), then a linear chirp
    ``s = sin 2π (f0 k' + (f1 − f0) k'² / 2000)``, ``k' = 0 … 999``, from
    ``f0 = 0.001`` to ``f1 = 0.25`` cycles per sample. The columns are the
    step function's inputs in order: every error ``e`` gets ``s``; for a 2-DOF
    controller every ``r`` gets ``s(k)`` and every ``y`` gets ``s(k − 1)`` (a
    measurement one sample behind, 0 at ``k = 0``); with feedforward every
    ``dr`` and ``ddr`` gets ``s(k)``. ``e0 = 1`` without saturation; with
    ``saturation=umax``, ``e0`` makes the unsaturated ``|u|`` of the
    double-precision recursion (without the Coulomb term, which does not scale)
    peak at ``2 umax``, so the clamp (and the anti-windup) is exercised.

    Parameters
    ----------
    Kd : StateSpace
        Discrete controller.
    saturation : float, optional
        Actuator limit umax > 0.
    anti_windup : {"none", "hanus"}
    two_dof : bool
        ``Kd`` has inputs ``[r; y]`` (see :func:`export_c`).
    feedforward : FeedforwardGains, optional
        See :func:`export_c`.

    Returns
    -------
    ndarray, shape (2000, number of step-function inputs)

    Examples
    --------
    >>> import control
    >>> reference_trajectory(control.ss([[0.5]], [[1.0]], [[2.0]], [[1.0]], 0.002)).shape
    (2000, 1)
    """
    law = _law(Kd, saturation, anti_windup, two_dof, feedforward)
    k = np.arange(_TRAJ_CHIRP)
    chirp = np.sin(2 * np.pi * (_CHIRP_F0 * k + (_CHIRP_F1 - _CHIRP_F0) * k ** 2 / (2 * _TRAJ_CHIRP)))
    s = np.concatenate((np.ones(_TRAJ_STEP), np.zeros(_TRAJ_RELEASE), chirp))
    p = law.n_ref
    cols = [np.repeat(s[:, None], p, axis=1)]
    if two_dof:
        cols.append(np.repeat(np.concatenate(([0.0], s[:-1]))[:, None], p, axis=1))
    if law.feedforward:
        cols += [cols[0], cols[0]]
    e = np.hstack(cols)
    if law.saturation is None:
        return e
    free = replace(law, Ax=law.A, Bx=law.B, By=None, saturation=None, hanus=False,
                   kc=None if law.kc is None else np.zeros_like(law.kc))
    with np.errstate(over="ignore", invalid="ignore"):
        peak = float(np.abs(_run(free, e, np.float64)).max())
    if not (math.isfinite(peak) and peak > 0.0):
        raise ValueError(f"the unsaturated |u| of Kd on the unit trajectory peaks at {peak}; it must be finite "
                         "and > 0 to scale the trajectory to the actuator limit")
    return e * (_TRAJ_OVERDRIVE * law.saturation / peak)


@dataclass(frozen=True)
class FloatDeviation:
    """Single- vs double-precision outputs over :func:`reference_trajectory`.

    Attributes
    ----------
    worst : float
        ``max_k max_i |u_float,i(k) − u_double,i(k)|``, in the units of ``u``.
    peak : float
        ``max |u_double|`` over the trajectory (the scale of ``worst``).
    samples : int
        Trajectory length.
    """

    worst: float
    peak: float
    samples: int

    @property
    def relative(self) -> float:
        """``worst / peak``."""
        return self.worst / self.peak if self.peak else 0.0

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {"worst": self.worst, "peak": self.peak, "samples": self.samples, "relative": self.relative}


def float_deviation(Kd, *, saturation: float | None = None, anti_windup: str = "none",
                    two_dof: bool = False, feedforward=None) -> FloatDeviation:
    """Worst deviation of the single-precision C loop from double over the reference trajectory.

    Runs the generated loop's operations in the same order in ``numpy.float32``
    (coefficients rounded to float, every product and sum rounded to float) and
    in ``numpy.float64``, over :func:`reference_trajectory` (same arguments).

    Examples
    --------
    >>> import control
    >>> dev = float_deviation(control.ss([[0.5]], [[1.0]], [[2.0]], [[1.0]], 0.002))
    >>> bool(dev.relative < 1e-6)
    True
    """
    law = _law(Kd, saturation, anti_windup, two_dof, feedforward)
    e = reference_trajectory(Kd, saturation=saturation, anti_windup=anti_windup, two_dof=two_dof,
                             feedforward=feedforward)
    with np.errstate(over="ignore", invalid="ignore"):
        ud, uf = _run(law, e, np.float64), _run(law, e, np.float32)
    if not (np.all(np.isfinite(ud)) and np.all(np.isfinite(uf))):
        raise ValueError("the single-precision deviation cannot be measured: the controller's state overflows on "
                         "the reference trajectory (an unstable controller); export it in precision='double'")
    return FloatDeviation(worst=float(np.abs(uf - ud).max()), peak=float(np.abs(ud).max()), samples=e.shape[0])


# ------------------------------------------------------------------ C text
def _num(v: float, single: bool) -> str:
    if single:
        s = f"{float(np.float32(v)):.9g}"
    else:
        s = f"{float(v):.17g}"
    if not any(c in s for c in ".en"):
        s += ".0"
    return s + ("f" if single else "")


def _array(values: np.ndarray, single: bool) -> str:
    flat = np.asarray(values, float).ravel()
    return "{" + ", ".join(_num(v, single) for v in flat) + "}"


def _signal_names(law: _Law) -> list[str]:
    """Names of the controller inputs ``w`` in order: ``e0 ...`` or ``r0 ... y0 ...``."""
    p = law.n_ref
    if law.two_dof:
        return [f"r{j}" for j in range(p)] + [f"y{j}" for j in range(p)]
    return [f"e{j}" for j in range(p)]


def _header_comment(law: _Law, Kd, name: str, single: bool, dev: FloatDeviation | None) -> str:
    nu, nw = law.D.shape
    p = law.n_ref
    b, a = difference_equation(Kd)
    w = "[r; y]" if law.two_dof else "e"
    lines = [f"{name}: discrete controller generated by hinfopt (C99, no allocation, no libm).",
             f"Sample time Ts = {law.Ts:.17g} s; call {name}_step once per sample."]
    if law.two_dof:
        lines += ["Two degrees of freedom: inputs r (references) and y (measurements), not their difference.",
                  "Sign: u = K_r r - K_y y (K_y in negative feedback, as a one-degree-of-freedom K); the",
                  "matrices below are those of K = [K_r, -K_y] acting on w = [r; y].",
                  f"{p} reference(s) r, {p} measurement(s) y, {nu} output(s) u, {law.A.shape[0]} state(s)."]
    else:
        lines += ["Sign: u = K e with e = r - y (negative feedback: the error in, the actuator command out).",
                  f"{nw} input(s) e, {nu} output(s) u, {law.A.shape[0]} state(s)."]
    lines += [f"State space: u(k) = C x(k) + D w(k){' + u_ff(k)' if law.feedforward else ''};  "
              f"x(k+1) = A x(k) + B w(k), w = {w}.",
              "Difference equation of the controller (the form of Choi & Kim (1996) eq. (22)):",
              "  u(k) = - a1 u(k-1) - ... - an u(k-n) + b0 w(k) + b1 w(k-1) + ... + bn w(k-n)",
              f"  a = [{', '.join(f'{c:.10g}' for c in a)}]"]
    if b.ndim == 1:
        lines.append(f"  b = [{', '.join(f'{c:.10g}' for c in b)}]")
    else:
        names = _signal_names(law)
        lines += [f"  b[u{i}][{names[j]}] = [{', '.join(f'{c:.10g}' for c in b[i, j])}]"
                  for i in range(nu) for j in range(nw)]
    if law.feedforward:
        lines += ["Feedforward: u_ff = Kv dr + Ka ddr" + (" + kc sign(dr)" if np.any(law.kc != 0) else "")
                  + ", added to the controller output before the clamp;",
                  "  dr, ddr: the reference's velocity (rad/s) and acceleration (rad/s^2), its analytic",
                  "  derivatives at the middle of the interval over which the hold keeps this sample's u:",
                  "  t_k + Ts/2 (t_k + 3 Ts/2 with a one-sample computation delay), as hinfopt.simulate.",
                  f"  Kv = {_mat_text(law.Kv)} (V s/rad), Ka = {_mat_text(law.Ka)} (V s^2/rad)"
                  + (f", kc = [{', '.join(f'{c:.10g}' for c in law.kc)}] (V)" if np.any(law.kc != 0) else "") + "."]
    if law.saturation is None:
        lines.append("Actuator limit: none (clamp u outside if the actuator saturates).")
    else:
        lines.append(f"Actuator limit: every u is clamped to [-{law.saturation:.17g}, {law.saturation:.17g}];")
        uc = "sat(u(k)) - u_ff(k)" if law.feedforward else "sat(u(k))"
        if law.hanus and law.two_dof:
            lines += ["anti-windup 'hanus' (the reference conditioned so that the controller's own part",
                      "gives the clamped u; as hinfopt.simulate), with B = [B_r, B_y], D = [D_r, D_y]:",
                      f"  x(k+1) = (A - B_r D_r^-1 C) x(k) + (B_y - B_r D_r^-1 D_y) y(k) + B_r D_r^-1 ({uc})."]
        elif law.hanus:
            lines += ["anti-windup 'hanus' (self-conditioned, as hinfopt.simulate):",
                      f"  x(k+1) = (A - B D^-1 C) x(k) + B D^-1 ({uc})."]
        else:
            lines += ["anti-windup 'none' (plain clamp after the controller, as hinfopt.simulate):",
                      f"  the state update uses w = {w}, not the clamped u."]
    if single:
        lines += ["Precision: float (coefficients rounded to single precision). Measured worst deviation",
                  f"from the double-precision loop over hinfopt.export.reference_trajectory ({dev.samples} samples,",
                  f"step + release + chirp): {dev.worst:.3e} (peak |u| {dev.peak:.6g}, relative {dev.relative:.3e})."]
    else:
        lines.append("Precision: double.")
    return "/*\n" + "".join(f" * {ln}\n" for ln in lines) + " */\n"


def _mat_text(M: np.ndarray) -> str:
    return "[" + "; ".join(", ".join(f"{v:.10g}" for v in row) for row in np.atleast_2d(M)) + "]"


def _prototype(law: _Law, name: str, real: str) -> str:
    nu, p = law.D.shape[0], law.n_ref
    siso = nu == 1 and p == 1
    ins = ["r", "y"] if law.two_dof else ["e"]
    if law.feedforward:
        ins += ["dr", "ddr"]
    if siso:
        return f"{real} {name}_step({name}_state *s, " + ", ".join(f"{real} {v}" for v in ins) + ")"
    return (f"void {name}_step({name}_state *s, " + ", ".join(f"const {real} {v}[{p}]" for v in ins)
            + f", {real} u[{nu}])")


def _c_texts(law: _Law, Kd, name: str, single: bool, include: str) -> tuple[str, str]:
    real = "float" if single else "double"
    n, (nu, nw) = law.A.shape[0], law.D.shape
    p = law.n_ref
    up = name.upper()
    siso = nu == 1 and p == 1
    ff = law.feedforward
    coulomb = ff and bool(np.any(law.kc != 0))
    dev = float_deviation(Kd, saturation=law.saturation, anti_windup="hanus" if law.hanus else "none",
                          two_dof=law.two_dof, feedforward=FeedforwardRecord(law.Kv, law.Ka, law.kc) if ff else None) \
        if single else None
    comment = _header_comment(law, Kd, name, single, dev)
    proto = _prototype(law, name, real)
    guard = f"{up}_H"
    if law.two_dof:
        sizes = (f"#define {up}_NR {p}      /* inputs r: references */\n"
                 f"#define {up}_NY {p}      /* inputs y: measurements (u = K_r r - K_y y) */\n")
    else:
        sizes = f"#define {up}_NE {p}      /* inputs: errors e = r - y */\n"
    if ff:
        sizes += (f"#define {up}_FEEDFORWARD 1      /* inputs dr, ddr: reference velocity and acceleration "
                  f"at t_k + Ts/2 */\n")
    ins = ("r(k), y(k)" if law.two_dof else "e(k)") + (", dr, ddr" if ff else "")
    header = (comment + f"#ifndef {guard}\n#define {guard}\n\n"
              f"#define {up}_NX {n}      /* states */\n" + sizes +
              f"#define {up}_NU {nu}      /* outputs: commands u */\n"
              f"#define {up}_TS {law.Ts:.17g}  /* sample time, s */\n\n"
              f"typedef struct {{ {real} x[{max(n, 1)}]; }} {name}_state;\n\n"
              f"/* Zero the controller state (call once before the first step). */\n"
              f"void {name}_init({name}_state *s);\n\n"
              f"/* One sample: {'returns u(k)' if siso else 'u(k)'} from {ins}, then advances the state. */\n"
              f"{proto};\n\n#endif /* {guard} */\n")
    z = "0.0f" if single else "0.0"
    body = [comment, f'#include "{include}"\n\n']
    if law.hanus:
        body.append("/* A and B below are the self-conditioned " + (
            "A - B_r D_r^-1 C and B_r D_r^-1; BY is B_y - B_r D_r^-1 D_y. */\n" if law.two_dof
            else "A - B D^-1 C and B D^-1. */\n"))
    if n:
        body += [f"static const {real} {name}_A[{law.Ax.size}] = {_array(law.Ax, single)};\n",
                 f"static const {real} {name}_B[{law.Bx.size}] = {_array(law.Bx, single)};\n",
                 f"static const {real} {name}_C[{law.C.size}] = {_array(law.C, single)};\n"]
        if law.By is not None:
            body.append(f"static const {real} {name}_BY[{law.By.size}] = {_array(law.By, single)};\n")
    body.append(f"static const {real} {name}_D[{nu * nw}] = {_array(law.D, single)};\n")
    if ff:
        body += [f"static const {real} {name}_KV[{nu * p}] = {_array(law.Kv, single)};\n",
                 f"static const {real} {name}_KA[{nu * p}] = {_array(law.Ka, single)};\n"]
        if coulomb:
            body.append(f"static const {real} {name}_KC[{nu}] = {_array(law.kc, single)};\n")
    body.append(f"\nvoid {name}_init({name}_state *s)\n{{\n    int i;\n"
                f"    for (i = 0; i < {max(n, 1)}; ++i) s->x[i] = {z};\n}}\n\n")
    step = [f"{proto}\n{{\n"]
    if siso:
        step.append(f"    {real} u[1];\n")
    if law.two_dof:
        step.append(f"    {real} w[{nw}];\n")
    else:
        step.append(f"    const {real} *w = {'&e' if siso else 'e'};\n")
    if ff:
        step.append(f"    const {real} *drp = {'&dr' if siso else 'dr'}, *ddrp = {'&ddr' if siso else 'ddr'};\n")
        if law.hanus:
            step.append(f"    {real} uff[{nu}];\n")
    if n:
        step.append(f"    {real} xn[{n}];\n")
    step.append("    int i, j;\n")
    if not n:
        step.append("    (void)s;\n")
    if law.two_dof:
        if siso:
            step.append("    w[0] = r;\n    w[1] = y;\n")
        else:
            step.append(f"    for (j = 0; j < {p}; ++j) {{\n        w[j] = r[j];\n        w[{p} + j] = y[j];\n    }}\n")
    step.append(f"    for (i = 0; i < {nu}; ++i) {{\n        {real} acc = {z};\n")
    if n:
        step.append(f"        for (j = 0; j < {n}; ++j) acc += {name}_C[i * {n} + j] * s->x[j];\n")
    step.append(f"        for (j = 0; j < {nw}; ++j) acc += {name}_D[i * {nw} + j] * w[j];\n")
    if ff:
        step.append(f"        {{\n            {real} f = {z};\n"
                    f"            for (j = 0; j < {p}; ++j) f += {name}_KV[i * {p} + j] * drp[j];\n"
                    f"            for (j = 0; j < {p}; ++j) f += {name}_KA[i * {p} + j] * ddrp[j];\n")
        if coulomb:
            step.append(f"            f += {name}_KC[i] * ({real})((drp[i] > {z}) - (drp[i] < {z}));\n")
        if law.hanus:
            step.append("            uff[i] = f;\n")
        step.append("            acc += f;\n        }\n")
    if law.saturation is not None:
        lim = _num(law.saturation, single)
        step.append(f"        if (acc > {lim}) acc = {lim};\n        else if (acc < -{lim}) acc = -{lim};\n")
    step.append("        u[i] = acc;\n    }\n")
    if n:
        step.append(f"    for (i = 0; i < {n}; ++i) {{\n        {real} acc = {z};\n"
                    f"        for (j = 0; j < {n}; ++j) acc += {name}_A[i * {n} + j] * s->x[j];\n")
        if law.By is not None:
            step.append(f"        for (j = 0; j < {p}; ++j) acc += {name}_BY[i * {p} + j] * w[{p} + j];\n")
        if law.hanus:
            v = "(u[j] - uff[j])" if ff else "u[j]"
            step.append(f"        for (j = 0; j < {nu}; ++j) acc += {name}_B[i * {nu} + j] * {v};\n")
        else:
            step.append(f"        for (j = 0; j < {nw}; ++j) acc += {name}_B[i * {nw} + j] * w[j];\n")
        step.append(f"        xn[i] = acc;\n    }}\n"
                    f"    for (i = 0; i < {n}; ++i) s->x[i] = xn[i];\n")
    if siso:
        step.append("    return u[0];\n")
    step.append("}\n")
    return "".join(body) + "".join(step), header


@dataclass(frozen=True)
class FeedforwardRecord:
    """Feedforward gains as :func:`export_c` reads them (``Problem.feedforward_gains()`` has the
    same attributes): ``u_ff = velocity @ ṙ + acceleration @ r̈ + coulomb * sign(ṙ)``.

    Attributes
    ----------
    velocity, acceleration : ndarray, shape (m, p)
        V s/rad and V s²/rad.
    coulomb : ndarray, shape (m,)
        V.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    coulomb: np.ndarray

    def to_dict(self) -> dict:
        """Plain-JSON form."""
        return {k: np.asarray(getattr(self, k), float).tolist() for k in ("velocity", "acceleration", "coulomb")}


def export_c(Kd, *, name: str = "hinfopt_controller", header: bool = False, saturation: float | None = None,
             anti_windup: Literal["none", "hanus"] = "none",
             precision: Literal["double", "float"] = "double", include: str | None = None,
             two_dof: bool = False, feedforward=None) -> str:
    """C99 source (or header) of a discrete controller: state struct, init and step functions.

    The step function computes ``u(k) = C x(k) + D w(k) + u_ff(k)``, clamps it
    to ``±saturation`` if given, and advances ``x(k+1) = A x(k) + B w(k)`` (or
    the Hanus form ``x(k+1) = (A − B D⁻¹ C) x(k) + B D⁻¹ (sat(u(k)) − u_ff(k))``),
    exactly as :func:`hinfopt.simulate` runs an LTI controller. ``w = e = r − y``
    for a one-degree-of-freedom controller (``u = K e``, negative feedback);
    ``w = [r; y]`` for a two-degree-of-freedom one (``two_dof=True``,
    ``u = K_r r − K_y y``, ``K = [K_r, −K_y]``). The comment at the top states
    Ts, the inputs and the sign convention, and the difference equation of
    :func:`hinfopt.difference_equation` (the form of Choi & Kim (1996) eq. (22)).

    Parameters
    ----------
    Kd : StateSpace
        Discrete controller (``dt = Ts > 0``), e.g. ``discretize(design.K, Ts)``
        (of an ``NcfDesign`` or, with ``two_dof=True``, a ``TwoDofDesign``).
    name : str
        C identifier prefix: ``<name>_state``, ``<name>_init(<name>_state *)``
        and ``<name>_step``. SISO: ``double <name>_step(<name>_state *, double e)``,
        2-DOF ``double <name>_step(<name>_state *, double r, double y)``, with
        feedforward two more arguments ``double dr, double ddr``. MIMO
        (``p`` references/measurements, ``m`` commands):
        ``void <name>_step(<name>_state *, const double e[p], double u[m])``,
        2-DOF ``(..., const double r[p], const double y[p], double u[m])``,
        with feedforward ``const double dr[p], const double ddr[p]`` before ``u``.
    header : bool
        ``False``: the ``.c`` source; ``True``: the matching ``.h``.
    saturation : float, optional
        Actuator limit ``umax > 0``: each output is clamped to ``[−umax, umax]``.
    anti_windup : {"none", "hanus"}
        With ``saturation``: ``"none"`` clamps after the controller, ``"hanus"``
        conditions the reference (Hanus, Kinnaert & Henrotte 1987) so that the
        controller's own part ``sat(u) − u_ff`` is what it produced: 1-DOF
        ``x⁺ = (A − B D⁻¹ C) x + B D⁻¹ (sat(u) − u_ff)`` (needs invertible ``D``);
        2-DOF, with ``B = [B_r, B_y]``, ``D = [D_r, D_y]``,
        ``x⁺ = (A − B_r D_r⁻¹ C) x + (B_y − B_r D_r⁻¹ D_y) y + B_r D_r⁻¹ (sat(u) − u_ff)``
        (needs invertible ``D_r``). Refused when the conditioned state matrix
        has eigenvalues on or outside the unit circle.
    precision : {"double", "float"}
        ``"float"`` writes the code in single precision and quotes the measured
        worst deviation from double over :func:`reference_trajectory` (see
        :func:`float_deviation`).
    include : str, optional
        File name of the header that the source includes; default ``"<name>.h"``.
    two_dof : bool
        ``Kd`` has ``2p`` inputs ``[r; y]`` and is ``[K_r, −K_y]`` (a
        ``TwoDofDesign``'s ``K`` discretized); the step function takes ``r`` and
        ``y`` separately.
    feedforward : FeedforwardGains, optional
        Trajectory feedforward ``u_ff = Kv ṙ + Ka r̈ + kc sign(ṙ)``: a record with
        ``velocity`` (m × p), ``acceleration`` (m × p) and ``coulomb`` (m,)
        (``Problem.feedforward_gains()``). The step function then takes the
        reference's analytic velocity ``dr`` and acceleration ``ddr`` at the
        middle of the hold interval, ``t_k + Ts/2`` (``t_k + 3 Ts/2`` with a
        one-sample computation delay), as ``Problem.feedforward_signal`` does for
        :func:`hinfopt.simulate`.

    Returns
    -------
    str

    Examples
    --------
    >>> import control
    >>> src = export_c(control.ss([[0.5]], [[1.0]], [[2.0]], [[0.0]], 0.002), name="k", header=True)
    >>> "double k_step(k_state *s, double e);" in src
    True
    >>> K2 = control.ss([[0.5]], [[1.0, -1.0]], [[2.0]], [[3.0, -3.0]], 0.002)     # [K_r, -K_y]
    >>> "double k_step(k_state *s, double r, double y);" in export_c(K2, name="k", header=True, two_dof=True)
    True
    """
    name = _check_name(name)
    if not isinstance(header, bool):
        raise TypeError(f"header={header!r} must be True (the .h) or False (the .c)")
    if precision not in _PRECISION:
        raise ValueError(f"precision={precision!r} is not one of {_PRECISION}")
    if include is None:
        include = f"{name}.h"
    elif not isinstance(include, str) or not include or any(c in include for c in '"\n\\<>'):
        raise ValueError(f"include={include!r} must be a header file name such as 'servo.h'")
    law = _law(Kd, saturation, anti_windup, two_dof, feedforward)
    source, head = _c_texts(law, Kd, name, precision == "float", include)
    return head if header else source


@dataclass(frozen=True)
class CFiles:
    """The two files written by :func:`write_c`.

    Attributes
    ----------
    source, header : Path
        The ``.c`` file and the ``.h`` next to it (same stem).
    """

    source: Path
    header: Path

    def __str__(self) -> str:
        return f"{self.source} and {self.header}"

    def to_dict(self) -> dict:
        """Plain-JSON form (paths as strings)."""
        return {"source": str(self.source), "header": str(self.header)}


def _check_target(path: Path) -> None:
    if path.is_symlink():
        raise ValueError(f"path={str(path)!r} is a symbolic link (to {os.readlink(path)!r}); refusing to replace "
                         "it: write to the target itself or remove the link")
    if path.is_dir():
        raise ValueError(f"path={str(path)!r} is a folder; give a file name, e.g. {str(path / 'controller.c')!r}")
    if path.exists() and (not path.stat().st_mode & 0o222 or not os.access(path, os.W_OK)):
        raise PermissionError(f"{str(path)!r} exists and is read-only; refusing to replace it: make it writable "
                              "(chmod u+w) or choose another path")


def _stage(path: Path, text: str) -> str:
    """Write ``text`` to a new temporary file beside ``path`` with ``path``'s mode (or the umask default)."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return str(tmp)


def write_c(Kd, path: str | os.PathLike, *, name: str = "hinfopt_controller", saturation: float | None = None,
            anti_windup: Literal["none", "hanus"] = "none",
            precision: Literal["double", "float"] = "double", two_dof: bool = False,
            feedforward=None) -> CFiles:
    """Write :func:`export_c`'s source to ``path`` (``.c``) and its header beside it (``.h``).

    Both files are written atomically (a temporary file in the same folder,
    renamed into place with ``os.replace``), so a failure never leaves a
    half-written file; an existing file keeps its permission bits. A symbolic
    link, a folder or a read-only file at either path is refused with an error
    rather than replaced. The source includes the header by its file name.

    Parameters
    ----------
    Kd : StateSpace
        Discrete controller.
    path : str or PathLike
        The ``.c`` file, e.g. ``"servo.c"``; the header is ``"servo.h"``.
    name, saturation, anti_windup, precision, two_dof, feedforward
        As in :func:`export_c`.

    Returns
    -------
    CFiles
        The two paths.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path={path!r} must be a file name (str or os.PathLike), e.g. 'servo.c'")
    if str(path) == "" or os.fspath(path) == "":
        raise ValueError("path='' is empty; give the .c file to write, e.g. 'servo.c'")
    path = Path(path)
    _check_target(path)
    if path.suffix != ".c":
        raise ValueError(f"path={str(path)!r} must end in '.c' (the header is written beside it with '.h'), "
                         f"e.g. {str(path.with_name(path.stem + '.c'))!r}")
    if not path.parent.is_dir():
        raise ValueError(f"path={str(path)!r}: the folder {str(path.parent)!r} does not exist")
    hpath = path.with_suffix(".h")
    _check_target(hpath)
    kw = dict(name=name, saturation=saturation, anti_windup=anti_windup, precision=precision, two_dof=two_dof,
              feedforward=feedforward)
    source = export_c(Kd, include=hpath.name, **kw)
    head = export_c(Kd, header=True, **kw)
    staged = []
    try:
        for target, text in ((hpath, head), (path, source)):
            staged.append((_stage(target, text), target))
        for tmp, target in staged:
            os.replace(tmp, target)
    except BaseException:
        for tmp, _ in staged:
            Path(tmp).unlink(missing_ok=True)
        raise
    return CFiles(source=path, header=hpath)
