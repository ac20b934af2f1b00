"""McFarlane–Glover normalized-coprime-factor loop-shaping synthesis.

Feedback sign (the one convention of hinfopt)
---------------------------------------------
Every controller hinfopt returns is for **negative feedback**::

        r ──►(+)── e ──► K ── u ──► G ──┬──► y
              ▲ −                       │
              └─────────────────────────┘

    u = K e = −K y + K r,   closed loop  control.feedback(G * K)

as in Choi & Kim (1996) eq. (21)–(22). The McFarlane–Glover formulas are
written for positive feedback; the sign is flipped in :func:`_central_controller`
(and in its CasADi mirror, :mod:`hinfopt.casadi_synthesis`, tested equal to it).

Loop shaping: ``Gs = W2 G W1``, ``K_inf`` robustly stabilizes ``Gs`` with
``b(Gs, K_inf) = 1/‖[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]‖∞ ≥ ε``, and the
controller for G is ``K = W1 K_inf W2``. ``gamma = 1/eps``,
``gamma_min = 1/eps_max``, ``gamma_rel = gamma/gamma_min``.

Certified, or refused
---------------------
:func:`ncfsyn` returns a design only when the Riccati solutions are certified (residuals,
Newton convergence, stability margins of ``A + BF`` and ``A + LC``) and ``b(Gs, K_inf) ≥ eps``
is certified: the closed loop is stable with a margin and ``‖closed loop‖∞ < γ`` by one
Hamiltonian eigenvalue test at the level γ (no imaginary-axis eigenvalue of the closed loop's
Hamiltonian ``H(γ)``, Boyd, Balakrishnan & Kabamba 1989), or, when that test cannot decide,
by the H∞-norm bracket of :mod:`hinfopt.norms`. The achieved margin itself (the reciprocal
of the upper end of the bracket, a guaranteed lower bound) and the python-control objects
``K``, ``K_inf``, ``Gs`` are computed when first read. Otherwise it raises
ValueError naming the cause: a mode on the stability boundary that no controller can reach,
a plant whose gain is many decades from its dynamics (scaling), or an ill-conditioned
problem, with what to change.

Discrete time
-------------
``γ_min`` is computed on the balanced bilinear image (it is invariant under the map); the
controller is by default the discrete-time central controller from the DAREs, as SLICOT
SB10KD (D = 0) and SB10ZD (D ≠ 0) compute it (``discrete_method="dare"``); the Tustin image
of the continuous central controller is kept as ``discrete_method="bilinear"``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import control
import numpy as np

from .checks import plain_json as _json
from .coprime import _newton_correction, ncf_balancing, ncf_riccati
from .linalg import single_blas_thread, singular_values, solve, solve_c
from .norms import _gain_extended, _hinf_below, _hinf_mats
from .systems import (Mats, as_weight, balance, bilinear_to_continuous, bilinear_to_discrete,
                      check_stabilizable_detectable, fro, from_picklable, minimal_realization,
                      ss_times_weight, to_mats, to_picklable, to_ss, weight_times_ss)

__all__ = ["NcfDesign", "ncfsyn", "ncfmargin", "four_block"]


class _Deferred:
    """A field value that :class:`_Lazy` computes on first read."""

    __slots__ = ("build",)

    def __init__(self, build):
        self.build = build


class _Lazy:
    """Data descriptor of an :class:`NcfDesign` field that may be given as a :class:`_Deferred`
    (or as :class:`~hinfopt.systems.Mats`, read as a ``StateSpace``): built on first read and
    cached. On the paper's plant, building the three ``StateSpace`` objects was 41 % of
    ``ncfsyn``, and the achieved margin's H∞-norm bracket most of the rest
    (``tests/benchmarks/bench_synthesis.py``); neither is needed to certify the design."""

    def __set_name__(self, owner, name):
        self.name, self.slot = name, "_lazy_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:                       # no class-level default: a required field
            raise AttributeError(self.name)
        value = obj.__dict__[self.slot]
        if isinstance(value, _Deferred):
            value = value.build()
        elif isinstance(value, Mats):
            value = to_ss(value)
        else:
            return value
        obj.__dict__[self.slot] = value
        return value

    def __set__(self, obj, value):
        obj.__dict__[self.slot] = value


@dataclass(frozen=True, repr=False)
class NcfDesign:
    """Result of :func:`ncfsyn`. Same fields for continuous and discrete designs.

    Attributes
    ----------
    K : StateSpace
        Controller for the plant G, ``W1 K_inf W2``, **negative feedback**
        ``u = K (r − y)`` (see :mod:`hinfopt.synthesis`), minimal.
    K_inf : StateSpace
        Central H∞ controller for the shaped plant ``Gs``, negative feedback.
    Gs : StateSpace
        Shaped plant ``W2 G W1`` (the balanced realization that X and Z belong to).
    gamma_min, eps_max : float
        Optimal NCF robustness of ``Gs``: ``gamma_min = 1/eps_max = sqrt(1 + λmax(XZ))``,
        from Newton-certified Riccati solutions (see :func:`hinfopt.coprime.ncf_riccati`).
    gamma_min_rtol : float
        Relative accuracy to which ``gamma_min`` is certified: the sum of the last relative
        Newton corrections of X and Z (at least 1e-12; up to 1e-8 for an ill-conditioned plant).
    gamma, eps : float
        The design level, ``gamma = 1/eps``, ``gamma > gamma_min``.
    margin : float
        Achieved ``b(Gs, K_inf) = 1/‖[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]‖∞``, a guaranteed
        lower bound (the reciprocal of the upper end of the H∞-norm bracket, relative
        width 1e-10, see :mod:`hinfopt.norms`), computed on first read; ``ncfsyn`` returns a
        design only when ``b ≥ eps`` is certified, and ``margin`` is never below ``eps``
        (should the bracket's end fall below eps by rounding, eps, which the certificate
        proved, is the better lower bound).
    X, Z : ndarray
        Stabilizing control and filter Riccati solutions for ``Gs``'s realization
        (for a discrete design the discrete-time ones).
    G, W1, W2 :
        The plant and weights as given (``None`` for an identity weight).
    dt : float
        0 for continuous time, the sample time otherwise.
    discrete_method : str or None
        ``"dare"`` or ``"bilinear"`` for a discrete design, None for a continuous one.
    notes : tuple of str
        What was done that the user did not ask for (refinements, fallbacks).
    """

    K: control.StateSpace = _Lazy()
    K_inf: control.StateSpace = _Lazy()
    Gs: control.StateSpace = _Lazy()
    gamma_min: float
    eps_max: float
    gamma: float
    eps: float
    margin: float = _Lazy()
    gamma_min_rtol: float
    X: np.ndarray = field(compare=False)
    Z: np.ndarray = field(compare=False)
    G: object = field(compare=False)
    W1: object = field(compare=False)
    W2: object = field(compare=False)
    dt: float = 0.0
    discrete_method: str | None = None
    notes: tuple = ()

    def __reduce__(self):
        """Pickle through plain matrices, so designs travel to executor workers."""
        return (_design_from_state, ({f.name: to_picklable(getattr(self, f.name)) for f in fields(self)},))

    @cached_property
    def closed_loop(self) -> control.StateSpace:
        """The four-block closed loop ``[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]`` (negative
        feedback; inputs ``[v1 (p), v2 (m)]`` at the plant output and input, outputs
        ``[y (p), u (m)]``), as MATLAB's ``CL`` and RobustAndOptimalControl.jl's ``Gcl``;
        its H∞ norm is ``1/margin``."""
        Gs, Ki = to_mats(self.Gs, "Gs"), to_mats(self.K_inf, "K_inf")
        return to_ss(Mats(*four_block(*Gs[:4], *Ki[:4]), self.dt))

    @property
    def gamma_rel(self) -> float:
        """``gamma / gamma_min`` (MATLAB's and Julia's way of stating the level)."""
        return self.gamma / self.gamma_min

    def to_dict(self) -> dict:
        """Plain JSON types only (matrices as nested lists, non-finite floats as None)."""
        return _json({
            "feedback": "negative: u = K (r - y)",
            "dt": self.dt, "discrete_method": self.discrete_method,
            "gamma_min": self.gamma_min, "gamma_min_rtol": self.gamma_min_rtol,
            "eps_max": self.eps_max, "gamma": self.gamma,
            "eps": self.eps, "gamma_rel": self.gamma_rel, "margin": self.margin,
            "K": self.K, "K_inf": self.K_inf, "Gs": self.Gs, "X": self.X, "Z": self.Z,
            "notes": list(self.notes),
        })

    def summary(self) -> str:
        """A few lines: the margins and the controller's poles."""
        poles = np.linalg.eigvals(np.asarray(self.K.A, float)) if self.K.nstates else np.array([])
        kind = "continuous" if not self.dt else f"discrete ({self.discrete_method}), Ts = {self.dt:g} s"
        lines = [
            f"NCF loop-shaping design ({kind}), negative feedback u = K (r - y)",
            f"  eps_max = {self.eps_max:.6f}   (gamma_min = {self.gamma_min:.6f})",
            f"  eps     = {self.eps:.6f}   (gamma = {self.gamma:.6f}, gamma_rel = {self.gamma_rel:.4f})",
            f"  achieved b(Gs, K_inf) >= {self.margin:.6f} >= eps (certified lower bound)",
            f"  K: {self.K.nstates} states, poles {np.array2string(np.sort_complex(poles), precision=5)}",
        ]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])

    def __repr__(self) -> str:
        return (f"NcfDesign(eps={self.eps:.6g}, eps_max={self.eps_max:.6g}, gamma={self.gamma:.6g}, "
                f"gamma_min={self.gamma_min:.6g}, margin={self.margin:.6g}, "
                f"K: {self.K.nstates} states, {self.K.ninputs}x{self.K.noutputs}, dt={self.dt:g}, "
                "u = K(r − y), negative feedback)")

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{k}</td><td>{v:.6g}</td></tr>" for k, v in
                       [("eps_max", self.eps_max), ("gamma_min", self.gamma_min), ("eps", self.eps),
                        ("gamma", self.gamma), ("margin b(Gs,K_inf) ≥", self.margin)])
        return (f"<table><caption>NcfDesign (dt={self.dt:g}; u = K(r − y), negative feedback)"
                f"</caption>{rows}</table>")


def _design_from_state(state: dict) -> NcfDesign:
    return NcfDesign(**{k: from_picklable(v) for k, v in state.items()})


def four_block(Ap, Bp, Cp, Dp, Ak, Bk, Ck, Dk):
    """Realization of ``[I; K](I + P K)⁻¹[I, P]`` (negative feedback u = K e,
    e = v1 + P(v2 − u)); raises ValueError for an ill-posed loop."""
    p, m = Dp.shape
    np_, nk = Ap.shape[0], Ak.shape[0]
    E = np.eye(p) + Dp @ Dk
    s = singular_values(E)
    if not s[-1] > 1e-12 * s[0]:
        raise ValueError("the feedback loop is ill-posed: I + D_P D_K is singular")
    Ce = np.empty((p, np_ + nk))
    Ce[:, :np_], Ce[:, np_:] = Cp, -Dp @ Ck
    De = np.empty((p, p + m))
    De[:, :p], De[:, p:] = np.eye(p), Dp
    Ce, De = solve(E, Ce), solve(E, De)                # e = E⁻¹(v1 + Dp v2 + Cp xp − Dp Ck xk)
    Cu = Dk @ Ce
    Cu[:, np_:] += Ck
    Du = Dk @ De
    Acl = np.zeros((np_ + nk, np_ + nk))
    Acl[:np_, :np_], Acl[np_:, np_:] = Ap, Ak
    Acl[:np_] -= Bp @ Cu
    Acl[np_:] += Bk @ Ce
    Bcl = np.empty((np_ + nk, p + m))
    Bcl[:np_] = -Bp @ Du
    Bcl[:np_, p:] += Bp
    Bcl[np_:] = Bk @ De
    return Acl, Bcl, np.vstack([Ce, Cu]), np.vstack([De, Du])


_STRICT = 1e3 * np.finfo(float).eps     # stability needs this relative margin from the boundary


def _loop_certified(P: Mats, K: Mats, dt: float, gamma: float) -> bool:
    """True when ``b(P, K) > 1/γ`` is certified by one Hamiltonian test at the level γ: the
    four-block closed loop stable with a margin of ``1e3·u·max(‖A_cl‖, 1)`` and its norm
    below γ (:func:`hinfopt.norms._hinf_below`)."""
    Acl, Bcl, Ccl, Dcl = four_block(*P[:4], *K[:4])
    return _hinf_below(Mats(Acl, Bcl, Ccl, Dcl, dt), gamma, stable_margin=_STRICT)


def _four_block_gain(P: Mats, K: Mats, w: float, dt: float) -> float:
    """σ̄ of ``[I; K](I + PK)⁻¹[I, P]`` at ω from ``P(s)`` and ``K(s)`` evaluated in extended
    precision (:func:`hinfopt.norms._gain_extended`); NaN where that is not possible (a pole)."""
    s = complex(-2.0 * math.sin(w * dt / 2) ** 2, math.sin(w * dt)) if dt else 1j * w   # e^{jωTs} − 1 or jω
    vals = []
    for M in (P, K):
        if not M.n:
            vals.append(M.D.astype(complex))
            continue
        G, err = _gain_extended(M.A - np.eye(M.n) if dt else M.A, M.B, M.C, M.D, s)
        if not err < 1e-8:
            return math.nan
        vals.append(G)
    Gp, Gk = vals
    p, m = Gp.shape
    try:
        S = solve_c(np.eye(p) + Gp @ Gk, np.hstack([np.eye(p), Gp]))
    except np.linalg.LinAlgError:
        return math.nan
    return float(singular_values(np.vstack([S, Gk @ S]))[0])


def _loop_margin(P: Mats, K: Mats, dt: float) -> float:
    """Guaranteed lower bound of b(P, K) (negative feedback): 0 unless the loop is
    stable with a margin of ``1e3·u·max(‖A_cl‖, 1)``, else 1/(upper end of the four-block
    H∞-norm bracket), the upper end widened by twice the difference between the closed-loop
    realization's gain and the gain of ``P(s)``, ``K(s)`` themselves at the peak (both in
    extended precision): the closed-loop matrices are rounded products of P's and K's, which
    in coordinates of condition 1e6 moved the norm by 4e-8; at rounding level otherwise."""
    Acl, Bcl, Ccl, Dcl = four_block(*P[:4], *K[:4])
    upper, w = _hinf_mats(Mats(Acl, Bcl, Ccl, Dcl, dt), stable_margin=_STRICT)
    if not (math.isfinite(upper) and upper > 0.0 and math.isfinite(w)):
        return float(1.0 / upper)
    scale = max(float(np.abs(Acl).max(initial=1.0)), 1.0)
    for wt in (w, w * (1 + 1e-6) + 1e-9 * scale, w * (1 + 1e-3) + 1e-6 * scale):
        if dt and wt * dt >= math.pi:
            wt = w * (1 - 1e-6)
        ref = _four_block_gain(P, K, wt, dt)
        if math.isfinite(ref):
            sc = dt and complex(-2.0 * math.sin(wt * dt / 2) ** 2, math.sin(wt * dt))
            Gc, err = _gain_extended(Acl - np.eye(Acl.shape[0]) if dt else Acl, Bcl, Ccl, Dcl,
                                     sc if dt else 1j * wt)
            if err < 1e-8:
                cl = float(singular_values(Gc)[0])
                return float(1.0 / (max(upper, ref) + 2.0 * abs(ref - cl)))
    return float(1.0 / upper)


def _deferred_margin(P: Mats, K: Mats, dt: float, gamma: float) -> float:
    """The achieved margin of a design whose ``b ≥ 1/γ`` is certified: the bracket's lower bound,
    or ``1/γ`` should rounding put that below it (both are lower bounds)."""
    with single_blas_thread(P.n + K.n):
        return max(_loop_margin(P, K, dt), 1.0 / gamma)


def ncfmargin(P, K, *, sign: int = -1) -> float:
    r"""Normalized-coprime stability margin of the loop (P, K).

    .. math:: b(P, K) = \left\|\begin{bmatrix} I \\ K \end{bmatrix}
              (I + PK)^{-1} \begin{bmatrix} I & P \end{bmatrix}\right\|_\infty^{-1}

    for negative feedback (``sign=-1``, hinfopt's convention, see
    :mod:`hinfopt.synthesis`); ``sign=+1`` reads K as a positive-feedback
    controller. Returns 0 when the closed loop is not stable with a margin of
    ``1e3·u·‖A_cl‖``. The value is a guaranteed lower bound: the reciprocal of the
    upper end of the H∞-norm bracket (relative width 1e-10, :func:`hinfopt.hinf_norm`),
    widened by the rounding of the closed-loop realization (its gain at the peak compared
    with that of P(s), K(s) in extended precision; at rounding level unless P or K is in
    coordinates of condition 1e6 or so).
    Works for continuous and discrete loops (same dt).

    Examples
    --------
    >>> import control
    >>> round(ncfmargin(control.tf([1], [1, 0]), 1.0), 6)   # P = 1/s, K = 1
    0.707107
    """
    if isinstance(sign, bool) or sign not in (-1, 1):
        raise ValueError(f"sign={sign!r} must be -1 (negative feedback) or +1 (positive feedback)")
    Pm = to_mats(P, "P")
    Km = to_mats(K, "K")
    if Km.B.shape[1] != Pm.C.shape[0] or Km.C.shape[0] != Pm.B.shape[1]:
        raise ValueError(
            f"dimension mismatch: P is {Pm.D.shape[0]}x{Pm.D.shape[1]}, so K must be "
            f"{Pm.D.shape[1]}x{Pm.D.shape[0]}; got {Km.D.shape[0]}x{Km.D.shape[1]}")
    if None not in (Pm.dt, Km.dt) and Pm.dt != Km.dt:
        raise ValueError(f"sample time mismatch: P has dt={Pm.dt}, K has dt={Km.dt}")
    dt = Pm.dt or Km.dt or 0.0
    Ak, Bk, Ck, Dk = Km[:4]
    if sign == 1:
        Ck, Dk = -Ck, -Dk
    return _loop_margin(Pm, Mats(Ak, Bk, Ck, Dk, dt), dt)


_GAMMA_REL_MAX = 1e6


def _resolve_level(eps, gamma_rel, gamma_min: float) -> float:
    """Return the absolute γ from exactly one of eps / gamma_rel."""
    eps_max = 1.0 / gamma_min
    if eps is not None and gamma_rel is not None:
        raise ValueError(
            f"give either eps (absolute margin, e.g. eps=0.53) or gamma_rel (relative level, "
            f"e.g. gamma_rel=1.1), not both; got eps={eps!r}, gamma_rel={gamma_rel!r}")
    for name, v in (("eps", eps), ("gamma_rel", gamma_rel)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.floating))):
            raise TypeError(f"{name} must be a real number, got {type(v).__name__} {v!r}")
    if eps is None and gamma_rel is None:
        gamma_rel = 1.1
    if eps is not None:
        eps = float(eps)
        if not (math.isfinite(eps) and eps > 0):
            raise ValueError(f"eps={eps!r} must be a finite margin > 0; choose 0 < eps < eps_max={eps_max:.6g}")
        if eps < eps_max / _GAMMA_REL_MAX:
            raise ValueError(
                f"eps={eps:.6g} is below eps_max/{_GAMMA_REL_MAX:g} = {eps_max / _GAMMA_REL_MAX:.6g}: so "
                "small a margin is no robustness requirement, and gamma = 1/eps (with gamma² in the "
                f"formulas) leaves the floating-point range; choose {eps_max / _GAMMA_REL_MAX:.3g} <= eps "
                f"< {eps_max:.6g}")
        if eps >= eps_max * (1 - 1e-9):
            raise ValueError(
                f"eps={eps:.6g} is not below eps_max={eps_max:.6g} of this shaped plant; "
                f"choose eps < {eps_max:.6g} (e.g. {0.9 * eps_max:.4g}), or change the weights "
                "(a lower zero frequency raises eps_max)")
        return 1.0 / eps
    gamma_rel = float(gamma_rel)
    if not (math.isfinite(gamma_rel) and 1.0 + 1e-9 < gamma_rel <= _GAMMA_REL_MAX):
        raise ValueError(
            f"gamma_rel={gamma_rel!r} must be a finite number in (1, {_GAMMA_REL_MAX:g}] (the level "
            f"relative to gamma_min={gamma_min:.6g}; beyond {_GAMMA_REL_MAX:g} gamma² leaves the "
            "floating-point range); e.g. gamma_rel=1.1")
    return gamma_rel * gamma_min


def _central_controller(sol, gamma: float):
    """Central controller (McFarlane & Glover 1990; Skogestad & Postlethwaite 2005,
    eq. (9.66)–(9.70) for D ≠ 0; Choi & Kim eq. (11) corrected: "A + Φ" must read
    A − B Bᵀ X), turned to **negative feedback** here:

    ``L = (1−γ²)I + XZ``, ``B_K = γ² L⁻ᵀ Z Cᵀ``, ``A_K = A + BF + B_K (C + DF)``,
    positive-feedback ``C_K = BᵀX``, ``D_K = −Dᵀ``; returned with ``C_K, D_K`` negated.
    """
    A, B, C, D, X, Z, F = sol.A, sol.B, sol.C, sol.D, sol.X, sol.Z, sol.F
    n = A.shape[0]
    L = X @ Z
    L.flat[::n + 1] += 1.0 - gamma ** 2
    # eig(L) = 1 − γ² + eig(XZ) with max eig(XZ) = γ_min² − 1: L is singular at γ = γ_min
    if gamma ** 2 - sol.gamma_min ** 2 < 1e-9 * gamma ** 2:
        raise ValueError(
            f"gamma={gamma:.10g} is too close to gamma_min={sol.gamma_min:.10g}: "
            "the central controller is numerically singular; choose eps a little further below eps_max")
    Bk = gamma ** 2 * solve(L.T, Z @ C.T)
    Ak = A + B @ F + Bk @ (C + D @ F)
    return Ak, Bk, -(B.T @ X), D.T.copy()


def _sym_power(M: np.ndarray, power: float) -> np.ndarray:
    """``M^power`` of a symmetric positive definite matrix (eigendecomposition)."""
    w, V = np.linalg.eigh(M)
    return (V * w ** power) @ V.T


def _dare_central(A, B, C, D, P, Q, gamma: float):
    """Discrete central controller from the DAREs (SLICOT SB10KD for D = 0, SB10ZD for
    D ≠ 0; Gu, Petkov & Konstantinov (2000)), turned to **negative feedback** here.

    With ``R₁ = I + DDᵀ``, ``R₂ = I + DᵀD``, ``Ā = A − BR₂⁻¹DᵀC``, ``P`` and ``Q`` solve
    ``ĀᵀP(I + BR₂⁻¹BᵀP)⁻¹Ā − P + CᵀR₁⁻¹C = 0`` and ``ĀQ(I + CᵀR₁⁻¹CQ)⁻¹Āᵀ − Q + BR₂⁻¹Bᵀ = 0``
    (equal to the continuous X, Z of the balanced bilinear image). Then, with
    ``W = R₁ + CQCᵀ``, ``Z₂⁻¹ = W^{1/2}``, ``H = −(AQCᵀ + BDᵀ)W⁻¹``,
    ``R_x = [[W − γ²I, Z₂⁻¹R₁^{-1/2}D], [·ᵀ, I]]``, ``B_x = [−HZ₂⁻¹, BR₂^{-1/2}]``,
    ``S_x = [CᵀZ₂⁻¹, CᵀR₁^{-1/2}D]``, ``X = γ²((γ² − 1)I − PQ)⁻¹P`` and
    ``[F₁; F₂] = −(R_x + B_xᵀXB_x)⁻¹(S_xᵀ + B_xᵀXA)``:
    ``D̂ = −(R₂ + BᵀXB)⁻¹(Dᵀ − BᵀXH)``, ``B̂ = −H + BD̂``,
    ``Ĉ = R₂^{-1/2}F₂ − D̂(C + Z₂⁻¹F₁)``, ``Â = A + HC + BĈ``; the positive-feedback
    controller is ``D_K = (I + D̂D)⁻¹D̂``, ``C_K = (I + D̂D)⁻¹Ĉ``, ``A_K = Â − B̂DC_K``,
    ``B_K = B̂(I + DD̂)⁻¹``. Returned with ``C_K, D_K`` negated.
    """
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    R1 = np.eye(p) + D @ D.T
    R2 = np.eye(m) + D.T @ D
    W = R1 + C @ Q @ C.T
    Z2i = _sym_power(W, 0.5)
    R1h, R2h = _sym_power(R1, -0.5), _sym_power(R2, -0.5)
    H = -solve(W, (A @ Q @ C.T + B @ D.T).T).T
    Rx = np.eye(p + m)
    Rx[:p, :p] = W - gamma ** 2 * np.eye(p)
    Rx[:p, p:] = Z2i @ R1h @ D
    Rx[p:, :p] = Rx[:p, p:].T
    Bx = np.hstack([-H @ Z2i, B @ R2h])
    Sx = np.hstack([C.T @ Z2i, C.T @ R1h @ D])
    L = (gamma ** 2 - 1.0) * np.eye(n) - P @ Q
    X = gamma ** 2 * solve(L, P)
    XBx = X @ Bx
    F = -solve(Rx + Bx.T @ XBx, Sx.T + XBx.T @ A)
    F1, F2 = F[:p], F[p:]
    Dh = -solve(R2 + B.T @ X @ B, D.T - B.T @ X @ H)
    Bh = -H + B @ Dh
    Ch = R2h @ F2 - Dh @ (C + Z2i @ F1)
    Ah = A + H @ C + B @ Ch
    Mi = np.eye(m) + Dh @ D
    Ck, Dk = solve(Mi, Ch), solve(Mi, Dh)
    Ak = Ah - Bh @ D @ Ck
    Bk = solve((np.eye(p) + D @ Dh).T, Bh.T).T
    return Ak, Bk, -Ck, -Dk


def _diagnose(Gs: Mats, name: str, err: ValueError):
    """Turn a failed Riccati solve into the cause the user can act on: a gain far
    outside the floating-point comfort zone (scaling), or a mode no controller can
    reach (PBH test); otherwise the original error."""
    A, B, C = Gs.A, Gs.B, Gs.C
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        Ab, Bb, Cb, _ = balance(A, B, C)
        nA, nB, nC = fro(Ab), fro(Bb), fro(Cb)
        ratio = nB * nC / max(nA, 1e-300) if nA else nB * nC
        bad = not (math.isfinite(ratio) and np.isfinite(Bb @ Bb.T).all() and np.isfinite(Cb.T @ Cb).all())
    if bad or not (1e-12 <= ratio <= 1e12):
        raise ValueError(
            f"{name} is badly scaled: its gain ‖B‖‖C‖/‖A‖ ≈ {ratio:.3g} (balanced realization) is "
            "many decades from its dynamics, and NCF loop shaping depends on the units (it is not "
            "scale invariant); rescale the plant or the weights (e.g. kp) so that the loop gain "
            "crosses 1 near the plant's dynamics") from err
    check_stabilizable_detectable(Gs, name)   # names the mode that no controller can reach
    raise err


def _riccati_conditioned(A, B, C, D):
    """``(sol, None)`` from :func:`hinfopt.coprime.ncf_riccati` on the given realization, or,
    when its solutions cannot be certified there (a badly conditioned realization: Newton
    stalls far above rounding), ``(sol, (T, T⁻¹))`` with ``sol`` certified on the NCF-balanced
    realization ``(T⁻¹AT, T⁻¹B, CT, D)`` (:func:`hinfopt.coprime.ncf_balancing`); the first
    error if that fails too."""
    try:
        return ncf_riccati(A, B, C, D), None
    except ValueError as err:
        if "could not be certified" not in str(err) and "inaccurate" not in str(err):
            raise
        try:
            T, Ti = ncf_balancing(A, B, C, D)
            return ncf_riccati(Ti @ A @ T, Ti @ B, C @ T, D), (T, Ti)
        except (ValueError, np.linalg.LinAlgError):
            raise err from None


_DISCRETE_METHODS = ("dare", "bilinear")


def ncfsyn(G, W1=None, W2=None, *, eps: float | None = None,
           gamma_rel: float | None = None, discrete_method: str = "dare") -> NcfDesign:
    r"""McFarlane–Glover loop-shaping synthesis (Choi & Kim (1996) sec. 2–4).

    Shapes ``Gs = W2 G W1``, computes ``γ_min = sqrt(1 + λmax(XZ))`` from the
    NCF Riccati pair (see :mod:`hinfopt.coprime`), the central controller
    ``K_inf`` at ``γ`` and returns ``K = W1 K_inf W2``, **negative feedback**
    ``u = K (r − y)`` (see :mod:`hinfopt.synthesis` for the sign diagram).

    Parameters
    ----------
    G : StateSpace or TransferFunction
        Plant, p outputs × m inputs, continuous (dt=0) or discrete (dt=Ts);
        ``D ≠ 0`` allowed. A state-space plant is used as it is.
    W1, W2 : TransferFunction, StateSpace, array or None
        Input and output weights (None = identity). ``W1`` may be improper,
        like the paper's ``kp (s/ωz + 1)``, when ``Gs`` and ``K`` are proper
        (continuous time only).
    eps : float, optional
        Absolute robustness margin, ``eps_max/1e6 ≤ eps < eps_max`` (the paper's 0.53).
    gamma_rel : float, optional
        Level relative to optimum, ``gamma = gamma_rel·gamma_min``, in (1, 1e6].
        Neither given: ``gamma_rel = 1.1``.
    discrete_method : {"dare", "bilinear"}
        Discrete plants only. ``"dare"`` (default): the discrete-time central controller
        from the discrete Riccati equations, as SLICOT SB10KD, Octave and
        RobustAndOptimalControl.jl compute it (SB10KD for D = 0, SB10ZD for D ≠ 0; a better
        achieved margin than the bilinear image on the published examples).
        ``"bilinear"``: the Tustin image of the continuous central controller of the
        bilinear image of Gs (same ``γ_min``, also meets ``b ≥ eps``).

    Returns
    -------
    NcfDesign
        Returned only when certified: the Riccati solutions pass residual, ``X, Z ⪰ 0``
        and Newton-convergence checks, ``A + BF`` and ``A + LC`` are stable with a margin,
        and ``b(Gs, K_inf) ≥ eps`` is proved: the closed loop stable with a margin and no
        eigenvalue of its Hamiltonian at γ near the imaginary axis (one eigenvalue test, see
        :mod:`hinfopt.synthesis`), or, when that test cannot decide, the H∞-norm bracket.
        ``margin`` (the achieved value, a guaranteed lower bound) and ``K``, ``K_inf``,
        ``Gs`` are computed on first read. A realization too badly conditioned for the
        Riccati equations (Newton stalls: e.g. a dense change of coordinates of condition
        1e6) is solved on its NCF-balanced realization and X, Z are mapped back (a note
        says so, ``gamma_min_rtol`` is the accuracy in the given coordinates). Otherwise
        ValueError naming the cause (an unreachable mode, the scaling, the conditioning)
        and what to change.

    Examples
    --------
    >>> import control
    >>> G = control.tf([1.52], [0.009, 1, 0])
    >>> d = ncfsyn(G, control.tf([70 / 105, 70], [1]), eps=0.53)
    >>> round(d.eps_max, 6), d.margin >= 0.53
    (0.712088, True)
    """
    if discrete_method not in _DISCRETE_METHODS:
        raise ValueError(f"discrete_method={discrete_method!r} is not one of {_DISCRETE_METHODS}")
    Gm = to_mats(G, "G")
    w1 = None if W1 is None else as_weight(W1, "W1")
    w2 = None if W2 is None else as_weight(W2, "W2")
    Gs = Gm if w1 is None else ss_times_weight(Gm, w1, names=("G", "W1"))
    Gs = Gs if w2 is None else weight_times_ss(w2, Gs, names=("W2", "G·W1"))
    dt = Gs.dt or 0.0
    Gs = Gs._replace(dt=dt)
    name = "the shaped plant Gs = W2·G·W1"
    if Gs.n == 0:
        raise ValueError(f"{name} has no states (a static gain); NCF loop shaping needs dynamics "
                         "in G or in the weights, e.g. W1 = kp (s/wz + 1)/s")
    with single_blas_thread(Gs.n):
        return _synthesize(G, W1, W2, Gs, w1, w2, eps, gamma_rel, discrete_method, name)


def _synthesize(G, W1, W2, Gs: Mats, w1, w2, eps, gamma_rel, discrete_method: str, name: str) -> NcfDesign:
    """The body of :func:`ncfsyn` after shaping (``Gs`` validated, ``dt`` resolved)."""
    dt = Gs.dt
    notes = []
    try:
        with np.errstate(over="raise", invalid="raise"):
            Ac, Bc, Cc, D, _ = bilinear_to_continuous(Gs) if dt else Gs
            A, B, C, t = balance(Ac, Bc, Cc)
            sol, T = _riccati_conditioned(A, B, C, D)   # certifies stabilizability and detectability
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        _diagnose(Gs, name, err if isinstance(err, ValueError) else ValueError(str(err)))
    X, Z, gamma_min_rtol = sol.X, sol.Z, sol.gamma_min_rtol
    if T is not None:
        T, Ti = T
        X, Z = Ti.T @ X @ Ti, T @ Z @ T.T      # the same solutions in the coordinates of Gs_out
        X, Z = 0.5 * (X + X.T), 0.5 * (Z + Z.T)
        # the transformed data carry rounding of order u·cond(T): gamma_min is claimed only to the
        # accuracy that one Newton step of the mapped-back X, Z in the given coordinates shows
        gamma_min_rtol = max(gamma_min_rtol, _newton_correction(A, B, C, D, X, Z))
        notes.append(f"the realization is badly conditioned for the Riccati equations (their Newton "
                     f"refinement did not converge in its coordinates): X, Z and K_inf were computed on "
                     f"the NCF-balanced realization (square-root balancing of the Schur-form X, Z; "
                     f"condition of the transform {np.linalg.cond(T):.1e}), X and Z mapped back; gamma_min "
                     f"certified to {gamma_min_rtol:.1e} relative in the given coordinates; the margin "
                     f"is certified on the loop with Gs in its own coordinates")
    if sol.schur_correction > 1e-8:
        notes.append(f"Riccati solutions refined by {sol.newton_steps} Newton steps (the Schur-form "
                     f"solution was off by {sol.schur_correction:.1e} relative); gamma_min certified "
                     f"to {sol.gamma_min_rtol:.1e} relative")
    gamma = _resolve_level(eps, gamma_rel, sol.gamma_min)
    method = discrete_method if dt else None
    if method == "dare":
        # the discrete plant in the coordinates of the balanced bilinear image: there the
        # discrete Riccati solutions equal the continuous X, Z (the balanced bilinear map
        # preserves the Gramians and the NCF Riccati solutions)
        Gs_out = Mats(Gs.A * (1 / t)[:, None] * t[None, :], Gs.B / t[:, None], Gs.C * t[None, :], Gs.D, dt)
        Ab, Bb, Cb = Gs_out[:3] if T is None else (Ti @ Gs_out.A @ T, Ti @ Gs_out.B, Gs_out.C @ T)
        K_inf = Mats(*_dare_central(Ab, Bb, Cb, Gs.D, sol.X, sol.Z, gamma), dt)
    else:
        Gs_out = Mats(A, B, C, D, 0.0)
        K_inf = Mats(*_central_controller(sol, gamma), 0.0)
        if dt:
            Gs_out = bilinear_to_discrete(Gs_out, dt)
            K_inf = bilinear_to_discrete(K_inf, dt)
    if _loop_certified(Gs_out, K_inf, dt, gamma):
        margin = _Deferred(lambda: _deferred_margin(Gs_out, K_inf, dt, gamma))
    else:
        margin = _loop_margin(Gs_out, K_inf, dt)
        if margin >= 1.0 / gamma:
            notes.append("the one-level Hamiltonian test could not certify the margin (a closed-loop "
                         "Hamiltonian eigenvalue near the imaginary axis at gamma); it was certified by "
                         "the H-infinity norm bracket")
    if not isinstance(margin, _Deferred) and not margin >= 1.0 / gamma:
        raise ValueError(
            f"the central controller at gamma={gamma:.10g} could not be certified: its achieved margin "
            f"b(Gs, K_inf) >= {margin:.10g} (guaranteed lower bound) is below eps={1 / gamma:.10g}"
            + (" (the closed loop is not stable with a margin)" if margin == 0.0 else "")
            + f"; gamma_min={sol.gamma_min:.10g}. The shaped plant is too ill-conditioned for this "
            "level: choose eps further below eps_max (e.g. gamma_rel=1.2), or rescale the plant's "
            "inputs, outputs and states" + (", or discrete_method='bilinear'" if method == "dare" else ""))
    K = K_inf if w1 is None else weight_times_ss(w1, K_inf, names=("W1", "K_inf"))
    K = K if w2 is None else ss_times_weight(K, w2, names=("W1·K_inf", "W2"))
    K = minimal_realization(K)._replace(dt=dt)
    return NcfDesign(K=K, K_inf=K_inf, Gs=Gs_out, gamma_min=sol.gamma_min, eps_max=1.0 / sol.gamma_min,
                     gamma=gamma, eps=1.0 / gamma, margin=margin, gamma_min_rtol=gamma_min_rtol,
                     X=X, Z=Z,
                     G=G, W1=W1, W2=W2, dt=dt, discrete_method=method, notes=tuple(notes))
