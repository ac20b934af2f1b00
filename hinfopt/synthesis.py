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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import control
import numpy as np

from .coprime import ncf_riccati
from .linalg import solve
from .norms import hinf_norm_continuous
from .systems import (Mats, as_weight, balance, bilinear_to_continuous, bilinear_to_discrete,
                      check_stabilizable_detectable, from_picklable, is_stable, minimal_realization,
                      ss_times_weight, to_mats, to_picklable, to_ss, weight_times_ss)

__all__ = ["NcfDesign", "ncfsyn", "ncfmargin", "four_block"]


@dataclass(frozen=True, repr=False)
class NcfDesign:
    """Result of :func:`ncfsyn`. Same fields for continuous and discrete designs.

    Attributes
    ----------
    K : StateSpace
        Controller for the plant G, ``W1 K_inf W2``, negative feedback, minimal.
    K_inf : StateSpace
        Central H∞ controller for the shaped plant ``Gs``, negative feedback.
    Gs : StateSpace
        Shaped plant ``W2 G W1`` (the balanced realization that X and Z belong to).
    gamma_min, eps_max : float
        Optimal NCF robustness of ``Gs``: ``gamma_min = 1/eps_max = sqrt(1 + λmax(XZ))``.
    gamma, eps : float
        The design level, ``gamma = 1/eps``, ``gamma > gamma_min``.
    margin : float
        Achieved ``b(Gs, K_inf)``, ``≥ eps``: the H∞ norm of the closed loop
        recomputed by Hamiltonian bisection on first access (cached).
    X, Z : ndarray
        Stabilizing control and filter Riccati solutions for ``Gs``'s realization
        (for a discrete design, the discrete-time ones, equal through the bilinear map).
    G, W1, W2 :
        The plant and weights as given (``None`` for an identity weight).
    dt : float
        0 for continuous time, the sample time otherwise.
    """

    K: control.StateSpace
    K_inf: control.StateSpace
    Gs: control.StateSpace
    gamma_min: float
    eps_max: float
    gamma: float
    eps: float
    X: np.ndarray = field(compare=False)
    Z: np.ndarray = field(compare=False)
    G: object = field(compare=False)
    W1: object = field(compare=False)
    W2: object = field(compare=False)
    dt: float = 0.0

    def __reduce__(self):
        """Pickle through plain matrices, so designs travel to executor workers."""
        return (_design_from_state, ({f.name: to_picklable(getattr(self, f.name)) for f in fields(self)},))

    @cached_property
    def margin(self) -> float:
        """Achieved ``b(Gs, K_inf) = 1/‖[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]‖∞`` (≥ eps)."""
        return ncfmargin(self.Gs, self.K_inf)

    @property
    def gamma_rel(self) -> float:
        """``gamma / gamma_min`` (MATLAB's and Julia's way of stating the level)."""
        return self.gamma / self.gamma_min

    def summary(self) -> str:
        """A few lines: the margins and the controller's poles."""
        poles = np.linalg.eigvals(np.asarray(self.K.A, float)) if self.K.nstates else np.array([])
        kind = "continuous" if not self.dt else f"discrete, Ts = {self.dt:g} s"
        return "\n".join([
            f"NCF loop-shaping design ({kind}), negative feedback u = K (r - y)",
            f"  eps_max = {self.eps_max:.6f}   (gamma_min = {self.gamma_min:.6f})",
            f"  eps     = {self.eps:.6f}   (gamma = {self.gamma:.6f}, gamma_rel = {self.gamma_rel:.4f})",
            f"  achieved b(Gs, K_inf) = {self.margin:.6f} >= eps",
            f"  K: {self.K.nstates} states, poles {np.array2string(np.sort_complex(poles), precision=5)}",
        ])

    def __repr__(self) -> str:
        return (f"NcfDesign(eps={self.eps:.6g}, eps_max={self.eps_max:.6g}, gamma={self.gamma:.6g}, "
                f"gamma_min={self.gamma_min:.6g}, margin={self.margin:.6g}, "
                f"K: {self.K.nstates} states, {self.K.ninputs}x{self.K.noutputs}, dt={self.dt:g})")

    def _repr_html_(self) -> str:
        rows = "".join(f"<tr><td>{k}</td><td>{v:.6g}</td></tr>" for k, v in
                       [("eps_max", self.eps_max), ("gamma_min", self.gamma_min), ("eps", self.eps),
                        ("gamma", self.gamma), ("margin b(Gs,K_inf)", self.margin)])
        return f"<table><caption>NcfDesign (dt={self.dt:g})</caption>{rows}</table>"


def _design_from_state(state: dict) -> NcfDesign:
    return NcfDesign(**{k: from_picklable(v) for k, v in state.items()})


def four_block(Ap, Bp, Cp, Dp, Ak, Bk, Ck, Dk):
    """Realization of ``[I; K](I + P K)⁻¹[I, P]`` (negative feedback u = K e,
    e = v1 + P(v2 − u)); raises ValueError for an ill-posed loop."""
    p, m = Dp.shape
    np_, nk = Ap.shape[0], Ak.shape[0]
    E = np.eye(p) + Dp @ Dk
    if np.linalg.cond(E) > 1e12:
        raise ValueError("the feedback loop is ill-posed: I + D_P D_K is singular")
    Ei = np.linalg.inv(E)
    Ce = Ei @ np.hstack([Cp, -Dp @ Ck])
    De = Ei @ np.hstack([np.eye(p), Dp])
    Cu = np.hstack([np.zeros((m, np_)), Ck]) + Dk @ Ce
    Du = Dk @ De
    Acl = np.block([[Ap, np.zeros((np_, nk))], [np.zeros((nk, np_)), Ak]])
    Acl = Acl + np.vstack([-Bp @ Cu, Bk @ Ce])
    Bcl = np.vstack([Bp @ np.hstack([np.zeros((m, p)), np.eye(m)]) - Bp @ Du, Bk @ De])
    return Acl, Bcl, np.vstack([Ce, Cu]), np.vstack([De, Du])


def _margin_continuous(Ap, Bp, Cp, Dp, Ak, Bk, Ck, Dk) -> float:
    Acl, Bcl, Ccl, Dcl = four_block(Ap, Bp, Cp, Dp, Ak, Bk, Ck, Dk)
    if not is_stable(Acl, 0.0):
        return 0.0
    return 1.0 / hinf_norm_continuous(Acl, Bcl, Ccl, Dcl)[0]


def ncfmargin(P, K, *, sign: int = -1) -> float:
    r"""Normalized-coprime stability margin of the loop (P, K).

    .. math:: b(P, K) = \left\|\begin{bmatrix} I \\ K \end{bmatrix}
              (I + PK)^{-1} \begin{bmatrix} I & P \end{bmatrix}\right\|_\infty^{-1}

    for negative feedback (``sign=-1``, hinfopt's convention, see
    :mod:`hinfopt.synthesis`); ``sign=+1`` reads K as a positive-feedback
    controller. Returns 0 when the closed loop is unstable. Works for
    continuous and discrete loops (same dt).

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
    dt = Pm.dt or Km.dt
    if dt:
        Pm = bilinear_to_continuous(Pm._replace(dt=dt))
        Km = bilinear_to_continuous(Km._replace(dt=dt))
    Ak, Bk, Ck, Dk = Km[:4]
    if sign == 1:
        Ck, Dk = -Ck, -Dk
    return _margin_continuous(*Pm[:4], Ak, Bk, Ck, Dk)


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
        if eps >= eps_max * (1 - 1e-9):
            raise ValueError(
                f"eps={eps:.6g} is not below eps_max={eps_max:.6g} of this shaped plant; "
                f"choose eps < {eps_max:.6g} (e.g. {0.9 * eps_max:.4g}), or change the weights "
                "(a lower zero frequency raises eps_max)")
        return 1.0 / eps
    gamma_rel = float(gamma_rel)
    if not (math.isfinite(gamma_rel) and gamma_rel > 1.0 + 1e-9):
        raise ValueError(
            f"gamma_rel={gamma_rel!r} must be a finite number > 1 (the level relative to "
            f"gamma_min={gamma_min:.6g}); e.g. gamma_rel=1.1")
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


def ncfsyn(G, W1=None, W2=None, *, eps: float | None = None,
           gamma_rel: float | None = None) -> NcfDesign:
    r"""McFarlane–Glover loop-shaping synthesis (Choi & Kim (1996) sec. 2–4).

    Shapes ``Gs = W2 G W1``, computes ``γ_min = sqrt(1 + λmax(XZ))`` from the
    NCF Riccati pair (see :mod:`hinfopt.coprime`), the central controller
    ``K_inf`` at ``γ`` and returns ``K = W1 K_inf W2``, **negative feedback**
    (see :mod:`hinfopt.synthesis` for the sign diagram).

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
        Absolute robustness margin, ``0 < eps < eps_max`` (the paper's 0.53).
    gamma_rel : float, optional
        Level relative to optimum, ``gamma = gamma_rel·gamma_min``, > 1.
        Neither given: ``gamma_rel = 1.1``.

    Returns
    -------
    NcfDesign
        The Riccati solutions are re-checked here (relative residuals, X, Z ⪰ 0,
        ``A + BF`` and ``A + LC`` Hurwitz, which also certifies that Gs is
        stabilizable and detectable; on failure a PBH test names the mode);
        with them the theory guarantees ``b(Gs, K_inf) ≥ eps``, and
        ``NcfDesign.margin`` recomputes it by the H∞ norm (tests assert both).

    Examples
    --------
    >>> import control
    >>> G = control.tf([1.52], [0.009, 1, 0])
    >>> d = ncfsyn(G, control.tf([70 / 105, 70], [1]), eps=0.53)
    >>> round(d.eps_max, 6), d.margin >= 0.53
    (0.712088, True)
    """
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
    try:
        A, B, C, D, _ = bilinear_to_continuous(Gs) if dt else Gs
        A, B, C, _ = balance(A, B, C)
        sol = ncf_riccati(A, B, C, D)   # certifies stabilizability and detectability
    except ValueError:
        check_stabilizable_detectable(Gs, name)   # names the mode that no controller can reach
        raise
    gamma = _resolve_level(eps, gamma_rel, sol.gamma_min)
    Ak, Bk, Ck, Dk = _central_controller(sol, gamma)

    Gs_out = Mats(A, B, C, D, 0.0)
    K_inf = Mats(Ak, Bk, Ck, Dk, 0.0)
    if dt:
        Gs_out = bilinear_to_discrete(Gs_out, dt)
        K_inf = bilinear_to_discrete(K_inf, dt)
    K = K_inf if w1 is None else weight_times_ss(w1, K_inf, names=("W1", "K_inf"))
    K = K if w2 is None else ss_times_weight(K, w2, names=("W1·K_inf", "W2"))
    K = minimal_realization(K)
    K, K_inf, Gs_out = to_ss(K._replace(dt=dt)), to_ss(K_inf), to_ss(Gs_out)
    return NcfDesign(K=K, K_inf=K_inf, Gs=Gs_out, gamma_min=sol.gamma_min, eps_max=1.0 / sol.gamma_min,
                     gamma=gamma, eps=1.0 / gamma, X=sol.X, Z=sol.Z,
                     G=G, W1=W1, W2=W2, dt=dt)
