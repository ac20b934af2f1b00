r"""Two-degree-of-freedom NCF loop shaping (Hoyle, Hyde & Limebeer 1991; Limebeer, Kasenally
& Perkins 1993; Skogestad & Postlethwaite (2005) sec. 9.4.3).

Signals and sign
----------------
::

        r ──► K_r ──►(+)── u ──► G ──┬──► y          u = K_r r − K_y y
                      ▲ −            │               K = [K_r, −K_y]  (inputs [r; y])
                      └──── K_y ◄────┘

``K_y`` is a **negative-feedback** controller exactly like :attr:`hinfopt.NcfDesign.K`
(the 1-DOF design is ``K_r = K_y = K``); everything that needs "the feedback controller"
(margins, ν-gap, disk margins, robust stability, the sampled loop) uses ``K_y``.

Generalized plant
-----------------
Shaped plant ``Gs = W2 G W1 = (A_s, B_s, C_s, D_s)`` (p outputs, m inputs), ``R_s = I + D_sD_sᵀ``,
``Z_s`` the stabilizing solution of its NCF filter Riccati equation (:mod:`hinfopt.coprime`),
so that ``M_s⁻¹ = (A_s, (B_sD_sᵀ + Z_sC_sᵀ)R_s^{-1/2}, C_s, R_s^{1/2})`` is the left normalized
coprime factor; reference model ``T_ref = (A_r, B_r, C_r, D_r)`` (p × p, stable) and
``ρ > 0``. Skogestad & Postlethwaite eq. (9.87)–(9.88): exogenous inputs ``[r (p); φ (p)]``,
control ``u_s`` (m), performance outputs ``[u_s; y_s; e]``, measurements ``[β; y_s]``:

.. math::
    \begin{bmatrix} u_s \\ y_s \\ e \\ β \\ y_s \end{bmatrix} =
    \begin{bmatrix} 0 & 0 & I \\ 0 & M_s^{-1} & G_s \\ -ρ^2 T_{ref} & ρM_s^{-1} & ρG_s \\
                    ρI & 0 & 0 \\ 0 & M_s^{-1} & G_s \end{bmatrix}
    \begin{bmatrix} r \\ φ \\ u_s \end{bmatrix},

realized with ``A = diag(A_s, A_r)``, ``B1 = [[0, (B_sD_sᵀ + Z_sC_sᵀ)R_s^{-1/2}], [B_r, 0]]``,
``B2 = [B_s; 0]``, ``C1 = [[0, 0], [C_s, 0], [ρC_s, −ρ²C_r]]``, ``C2 = [[0, 0], [C_s, 0]]``,
``D11 = [[0, 0], [0, R_s^{1/2}], [−ρ²D_r, ρR_s^{1/2}]]``, ``D12 = [I; D_s; ρD_s]``,
``D21 = [[ρI, 0], [0, R_s^{1/2}]]``, ``D22 = [0; D_s]`` (``R_s^{1/2}`` the symmetric square root;
RobustAndOptimalControl.jl ``glover_mcfarlane_2dof`` with ``Wo = I``). ``K_inf = [K_1, K_2]``
(``u_s = K_1 β + K_2 y_s``, the positive-feedback LFT convention of :mod:`hinfopt.hinfsyn`) is
the central H∞ controller of this plant at level γ (Glover & Doyle 1988, D11 ≠ 0; formulas
in :mod:`hinfopt.hinfsyn`). ``e = ρ(y_s − T_ref β)``: the design makes ``y_s ≈ T_ref β``, and
β is the measured reference, so on the rig the prefilter acts on r itself.
The block from φ to ``[u_s; y_s]`` is the 1-DOF NCF problem, so ``b(Gs, −K_2) ≥ 1/γ``; ρ
weights model matching against robustness (ρ → 0 gives the 1-DOF problem).

Controller for G: ``K = W1 K_inf diag(W_i, W2)``, i.e. ``K_r = W1 K_1 W_i`` and
``K_y = −W1 K_2 W2``; with ``match_dc`` (default) the constant ``W_i`` makes the DC gain of
the loop with G from r to y equal ``T_ref(0)`` exactly (Skogestad & Postlethwaite eq. (9.89),
there written for the shaped output; the same when ``W2(0) = I``). W_i acts outside the loop:
it changes no margin.

γ_min of the generalized plant is bracketed by the γ-iteration of :mod:`hinfopt.hinfsyn`
(relative width 1e-9); the design is returned only when the achieved norm
``‖F_l(P, K_inf)‖∞`` (an upper bound, :func:`hinfopt.hinf_norm`) is at most γ.
Discrete plants: ``Gs`` and ``T_ref`` are mapped by the balanced bilinear transform
``s = (2/Ts)(z − 1)/(z + 1)``, the design is made there (the H∞ norm, the LFT and the
normalized coprime factors are invariant under the map) and ``K_inf`` is mapped back; the
achieved norm and the margin are then computed on the discrete systems.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import control
import numpy as np

from .checks import plain_json as _json
from .coprime import ncf_riccati
from .hinfsyn import _bracket, _central, _Level, _Normalized, closed_loop_norm, lft
from .linalg import single_blas_thread, solve
from .synthesis import ncfmargin
from .systems import (Mats, Weight, as_weight, balance, bilinear_to_continuous, bilinear_to_discrete,
                      check_stabilizable_detectable, from_picklable, is_stable, minimal_realization,
                      ss_times_weight, to_mats, to_picklable, to_ss, weight_times_ss)

__all__ = ["TwoDofDesign", "ncfsyn_2dof", "two_dof_plant"]

_GAMMA_REL_MAX = 1e6
_RHO_RANGE = (1e-6, 1e3)
_BRACKET_RTOL = 1e-9


@dataclass(frozen=True, repr=False)
class TwoDofDesign:
    """Result of :func:`ncfsyn_2dof`. Same fields for continuous and discrete designs.

    Attributes
    ----------
    K : StateSpace
        Controller for G, inputs ``[r; y]`` (2p), outputs u (m): ``u = K_r r − K_y y``,
        ``K = [K_r, −K_y]`` (weights and ``W_i`` included), minimal.
    K_r : StateSpace
        Prefilter part, ``W1 K_1 W_i`` (p inputs r → m), minimal.
    K_y : StateSpace
        Feedback part ``−W1 K_2 W2``, **negative feedback** exactly as :attr:`NcfDesign.K`.
    K_inf : StateSpace
        Central H∞ controller ``[K_1, K_2]`` of the generalized plant ``P`` (inputs
        ``[β; y_s]``, output ``u_s``, positive-feedback LFT ``u_s = K_inf [β; y_s]``),
        before ``W_i``.
    Gs : StateSpace
        Shaped plant ``W2 G W1`` (the realization ``P`` is built on).
    T_ref : StateSpace
        Reference model (p × p) as given.
    P : StateSpace
        Generalized plant, inputs ``[r (p); φ (p); u_s (m)]``, outputs
        ``[u_s (m); y_s (p); e (p); β (p); y_s (p)]`` (see :mod:`hinfopt.twodof`).
    rho : float
        Model-matching weight ρ.
    gamma_min : float
        Optimal level of ``P``: the upper end of the γ-iteration bracket (the existence
        conditions hold there); ``gamma_min_rtol`` its relative width.
    gamma, eps : float
        Design level and ``1/gamma``.
    achieved : float
        Upper bound of ``‖F_l(P, K_inf)‖∞``, ``≤ gamma``.
    margin : float
        Certified lower bound of ``b(Gs, K_y_inf)``, ``K_y_inf = −K_2`` (≥ 1/achieved).
    Wi : ndarray
        The DC-matching prefilter gain (p × p; identity with ``match_dc=False``).
    G, W1, W2 :
        As given.
    dt : float
        0 (continuous) or the sample time.
    discrete_method : str or None
        ``"bilinear"`` for a discrete design, None otherwise.
    notes : tuple of str
        What was done that the user did not ask for.
    """

    K: control.StateSpace
    K_r: control.StateSpace
    K_y: control.StateSpace
    K_inf: control.StateSpace
    Gs: control.StateSpace
    T_ref: control.StateSpace
    P: control.StateSpace = field(compare=False)
    rho: float
    gamma_min: float
    gamma_min_rtol: float
    gamma: float
    eps: float
    achieved: float
    margin: float
    Wi: np.ndarray = field(compare=False)
    G: object = field(compare=False)
    W1: object = field(compare=False)
    W2: object = field(compare=False)
    dt: float = 0.0
    discrete_method: str | None = None
    notes: tuple = ()

    two_dof = True      # the marker the simulator tests (a class attribute, not a field)

    def __reduce__(self):
        """Pickle through plain matrices, so designs travel to executor workers."""
        return (_design_from_state, ({f.name: to_picklable(getattr(self, f.name)) for f in fields(self)},))

    @property
    def eps_max(self) -> float:
        """``1/gamma_min``."""
        return 1.0 / self.gamma_min

    @property
    def gamma_rel(self) -> float:
        """``gamma / gamma_min``."""
        return self.gamma / self.gamma_min

    @property
    def K_y_inf(self) -> control.StateSpace:
        """Feedback part for the shaped plant, ``−K_2`` (negative feedback), minimal."""
        Km = to_mats(self.K_inf, "K_inf")
        p = Km.B.shape[1] // 2
        return to_ss(minimal_realization(Mats(Km.A, Km.B[:, p:], -Km.C, -Km.D[:, p:], self.dt)))

    def closed_loop(self) -> control.StateSpace:
        """``r → y`` of the loop with G, ``u = K [r; y]``."""
        return to_ss(_r_to_y(to_mats(self.G, "G")._replace(dt=self.dt), to_mats(self.K, "K")))

    def generalized_closed_loop(self) -> control.StateSpace:
        """``F_l(P, K_inf)``, inputs ``[r; φ]``, outputs ``[u_s; y_s; e]``; its H∞ norm is
        at most ``achieved``."""
        p = self.T_ref.noutputs
        return to_ss(lft(to_mats(self.P, "P"), self.K_inf.noutputs, 2 * p, to_mats(self.K_inf, "K_inf")))

    def to_dict(self) -> dict:
        """Plain JSON types only (matrices as nested lists, non-finite floats as None)."""
        return _json({
            "two_dof": True,
            "feedback": "u = K_r r - K_y y, K = [K_r, -K_y] (K_y negative feedback)",
            "dt": self.dt, "discrete_method": self.discrete_method, "rho": self.rho,
            "gamma_min": self.gamma_min, "gamma_min_rtol": self.gamma_min_rtol, "eps_max": self.eps_max,
            "gamma": self.gamma, "eps": self.eps, "gamma_rel": self.gamma_rel,
            "achieved": self.achieved, "margin": self.margin, "Wi": self.Wi,
            "K": self.K, "K_r": self.K_r, "K_y": self.K_y, "K_inf": self.K_inf, "Gs": self.Gs,
            "T_ref": self.T_ref, "notes": list(self.notes),
        })

    def summary(self) -> str:
        """A few lines: the levels, the margin and the controller's size."""
        kind = "continuous" if not self.dt else f"discrete (bilinear), Ts = {self.dt:g} s"
        lines = [
            f"2-DOF NCF loop-shaping design ({kind}), u = K_r r - K_y y (K_y negative feedback)",
            f"  rho = {self.rho:g}   gamma_min = {self.gamma_min:.6f} (2-DOF generalized plant)",
            f"  gamma = {self.gamma:.6f} (gamma_rel = {self.gamma_rel:.4f}), achieved <= {self.achieved:.6f}",
            f"  b(Gs, K_y_inf) >= {self.margin:.6f} (certified lower bound)",
            f"  K: {self.K.nstates} states, {self.K.ninputs} inputs [r; y], {self.K.noutputs} outputs",
        ]
        return "\n".join(lines + [f"  note: {n}" for n in self.notes])

    def __repr__(self) -> str:
        return (f"TwoDofDesign(rho={self.rho:.6g}, gamma={self.gamma:.6g}, gamma_min={self.gamma_min:.6g}, "
                f"achieved={self.achieved:.6g}, margin={self.margin:.6g}, K: {self.K.nstates} states, "
                f"dt={self.dt:g}, u = K_r r − K_y y)")


def _design_from_state(state: dict) -> TwoDofDesign:
    return TwoDofDesign(**{k: from_picklable(v) for k, v in state.items()})


def _r_to_y(G: Mats, K: Mats) -> Mats:
    """``r → y`` of ``y = G u``, ``u = K [r; y]`` (an LFT of G with inputs r)."""
    p, m = G.D.shape
    n = G.n
    Paug = Mats(G.A, np.hstack([np.zeros((n, p)), G.B]),
                np.vstack([G.C, np.zeros((p, n)), G.C]),
                np.block([[np.zeros((p, p)), G.D], [np.eye(p), np.zeros((p, m))], [np.zeros((p, p)), G.D]]),
                G.dt)
    return lft(Paug, m, 2 * p, K)


def _dcgain(M: Mats) -> np.ndarray:
    n = M.n
    if n == 0:
        return M.D
    S = -M.A if not M.dt else np.eye(n) - M.A
    return M.D + M.C @ solve(S, M.B)


def two_dof_plant(Gs: Mats, Zs: np.ndarray, T_ref: Mats, rho: float) -> Mats:
    """The generalized plant of Skogestad & Postlethwaite eq. (9.88) (see :mod:`hinfopt.twodof`)
    from a continuous shaped plant, its NCF filter Riccati solution ``Zs`` and a continuous
    reference model; control input and measurements last (``n_u = m``, ``n_y = 2p``)."""
    As, Bs, Cs, Ds = Gs[:4]
    Ar, Br, Cr, Dr = T_ref[:4]
    p, m = Ds.shape
    ns, nr = As.shape[0], Ar.shape[0]
    w, V = np.linalg.eigh(np.eye(p) + Ds @ Ds.T)
    sR, sRi = (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T
    Zp, Zm, Zn = np.zeros((p, p)), np.zeros((m, p)), np.zeros
    A = np.block([[As, Zn((ns, nr))], [Zn((nr, ns)), Ar]])
    B1 = np.block([[Zn((ns, p)), (Bs @ Ds.T + Zs @ Cs.T) @ sRi], [Br, Zn((nr, p))]])
    B2 = np.vstack([Bs, Zn((nr, m))])
    C1 = np.block([[Zn((m, ns)), Zn((m, nr))], [Cs, Zn((p, nr))], [rho * Cs, -rho ** 2 * Cr]])
    C2 = np.block([[Zn((p, ns)), Zn((p, nr))], [Cs, Zn((p, nr))]])
    D11 = np.block([[Zm, Zm], [Zp, sR], [-rho ** 2 * Dr, rho * sR]])
    D12 = np.vstack([np.eye(m), Ds, rho * Ds])
    D21 = np.block([[rho * np.eye(p), Zp], [Zp, sR]])
    D22 = np.vstack([Zn((p, m)), Ds])
    return Mats(A, np.hstack([B1, B2]), np.vstack([C1, C2]), np.block([[D11, D12], [D21, D22]]), 0.0)


def _resolve_level(eps, gamma_rel, gamma_min: float, rho: float) -> float:
    """The absolute γ from exactly one of eps / gamma_rel (neither: gamma_rel = 1.1)."""
    eps_max = 1.0 / gamma_min
    if eps is not None and gamma_rel is not None:
        raise ValueError(
            f"give either eps (absolute level 1/gamma, e.g. eps={0.9 * eps_max:.3g}) or gamma_rel "
            f"(relative level, e.g. gamma_rel=1.1), not both; got eps={eps!r}, gamma_rel={gamma_rel!r}")
    for name, v in (("eps", eps), ("gamma_rel", gamma_rel)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float, np.floating))):
            raise TypeError(f"{name} must be a real number, got {type(v).__name__} {v!r}")
    if eps is None and gamma_rel is None:
        gamma_rel = 1.1
    if eps is not None:
        eps = float(eps)
        if not (math.isfinite(eps) and eps > 0):
            raise ValueError(f"eps={eps!r} must be a finite level > 0; choose 0 < eps < eps_max={eps_max:.6g} "
                             "(1/gamma_min of the 2-DOF generalized plant)")
        if eps < eps_max / _GAMMA_REL_MAX:
            raise ValueError(f"eps={eps:.6g} is below eps_max/{_GAMMA_REL_MAX:g} = {eps_max / _GAMMA_REL_MAX:.6g}; "
                             f"choose {eps_max / _GAMMA_REL_MAX:.3g} <= eps < {eps_max:.6g}")
        if eps >= eps_max * (1 - 1e-9):
            raise ValueError(
                f"eps={eps:.6g} is not below eps_max={eps_max:.6g} = 1/gamma_min of the 2-DOF generalized "
                f"plant at rho={rho:g}; choose eps < {eps_max:.6g} (e.g. {0.9 * eps_max:.4g}), or a smaller "
                "rho (less weight on model matching raises eps_max towards the 1-DOF value)")
        return 1.0 / eps
    gamma_rel = float(gamma_rel)
    if not (math.isfinite(gamma_rel) and 1.0 + 1e-9 < gamma_rel <= _GAMMA_REL_MAX):
        raise ValueError(
            f"gamma_rel={gamma_rel!r} must be a finite number in (1, {_GAMMA_REL_MAX:g}] (the level relative "
            f"to gamma_min={gamma_min:.6g} of the 2-DOF generalized plant); e.g. gamma_rel=1.1")
    return gamma_rel * gamma_min


def _diag_weight(p: int, w2: Weight | None) -> Weight | None:
    """``diag(I_p, W2)`` as a weight (None when W2 is None)."""
    if w2 is None:
        return None
    Pm = w2.proper
    q, r = Pm.D.shape
    n = Pm.n
    D = np.block([[np.eye(p), np.zeros((p, r))], [np.zeros((q, p)), Pm.D]])
    B = np.hstack([np.zeros((n, p)), Pm.B])
    C = np.vstack([np.zeros((p, n)), Pm.C])
    poly = tuple(np.block([[np.zeros((p, p)), np.zeros((p, r))], [np.zeros((q, p)), Pk]]) for Pk in w2.poly)
    return Weight(Mats(Pm.A, B, C, D, Pm.dt), poly)


def _check_rho(rho) -> float:
    if isinstance(rho, bool) or not isinstance(rho, (int, float, np.floating)):
        raise TypeError(f"rho must be a real number (the model-matching weight, e.g. rho=1.0), "
                        f"got {type(rho).__name__} {rho!r}")
    rho = float(rho)
    lo, hi = _RHO_RANGE
    if not (math.isfinite(rho) and lo <= rho <= hi):
        raise ValueError(f"rho={rho!r} must be a finite number in [{lo:g}, {hi:g}] (typically 1 to 3; larger "
                         "weighs model matching more, smaller weighs robustness more)")
    return rho


def _check_T_ref(T_ref, p: int, dt: float) -> Mats:
    if T_ref is None:
        raise TypeError("T_ref is required: the reference model, a stable proper p x p StateSpace or "
                        "TransferFunction, e.g. T_ref=control.tf([60**2], [1, 120, 60**2])")
    Tm = to_mats(T_ref, "T_ref")
    if Tm.D.shape != (p, p):
        raise ValueError(f"T_ref must be {p}x{p} (one reference per plant output); got "
                         f"{Tm.D.shape[0]}x{Tm.D.shape[1]}")
    if Tm.dt is not None and Tm.dt != dt:
        raise ValueError(
            f"sample time mismatch: T_ref has dt={Tm.dt}, the plant has dt={dt}; give the reference model in "
            "the plant's time base" + (f" (e.g. control.c2d(T_ref, {dt}, 'tustin'))" if dt else ""))
    if Tm.n == 0:
        raise ValueError(
            "T_ref has no states (a static gain): the reference then reaches the generalized plant only "
            "through feedthrough terms and the central controller has no prefilter; give a reference "
            "model with dynamics near the desired closed-loop bandwidth, e.g. "
            "T_ref=control.tf([wb**2], [1, 2*wb, wb**2])")
    if not is_stable(Tm.A, dt):
        lam = np.linalg.eigvals(Tm.A)
        worst = lam[np.argmax(np.abs(lam))] if dt else lam[np.argmax(lam.real)]
        raise ValueError(f"T_ref is not stable (pole at {worst:.6g}): the reference model must be a stable "
                         "transfer function (its poles in the open left half-plane, or inside the unit disc "
                         "when discrete), e.g. T_ref=control.tf([wb**2], [1, 2*wb, wb**2])")
    return Tm._replace(dt=dt)


def ncfsyn_2dof(G, W1=None, W2=None, *, T_ref, rho, eps: float | None = None,
                gamma_rel: float | None = None, discrete_method: str = "bilinear",
                match_dc: bool = True) -> TwoDofDesign:
    r"""Two-degree-of-freedom NCF loop-shaping synthesis (see :mod:`hinfopt.twodof`).

    Builds the generalized plant of Skogestad & Postlethwaite (2005) eq. (9.87) on
    ``Gs = W2 G W1`` and ``T_ref``, computes its ``γ_min`` by the γ-iteration of
    :mod:`hinfopt.hinfsyn` and the central controller ``K_inf = [K_1, K_2]`` at γ, and returns
    ``K = W1 K_inf diag(W_i, W2)``: ``u = K_r r − K_y y`` with ``K_y`` negative feedback
    (as :attr:`hinfopt.NcfDesign.K`).

    Parameters
    ----------
    G : StateSpace or TransferFunction
        Plant, p outputs × m inputs, continuous or discrete.
    W1, W2 : TransferFunction, StateSpace, array or None
        Input and output weights as in :func:`hinfopt.ncfsyn` (a weight object by its
        ``.tf()``; W1 may be improper where the products are proper).
    T_ref : StateSpace or TransferFunction
        Reference model, stable, proper, p × p, with states, same ``dt`` as G.
    rho : float
        Model-matching weight ρ in [1e-6, 1e3] (Skogestad: typically 1 to 3).
    eps : float, optional
        Absolute level ``1/γ`` (below ``eps_max = 1/γ_min`` of the 2-DOF plant).
    gamma_rel : float, optional
        ``γ = gamma_rel·γ_min`` in (1, 1e6]; neither given: 1.1. Give at most one.
    discrete_method : {"bilinear"}
        Discrete plants: synthesis on the balanced bilinear image, controller mapped back.
    match_dc : bool
        Scale the prefilter by a constant ``W_i`` so that the DC gain from r to y of the loop
        with G equals ``T_ref(0)`` (Skogestad & Postlethwaite eq. (9.89)).

    Returns
    -------
    TwoDofDesign
        Returned only when the achieved ``‖F_l(P, K_inf)‖∞`` (an upper bound) is at most γ
        and the certified ``b(Gs, K_y_inf)`` is at least ``1/γ``; otherwise ValueError naming
        the cause.

    Examples
    --------
    >>> import control
    >>> P = control.tf([1, 5], [1, 2, 10])          # RobustAndOptimalControl.jl's example
    >>> d = ncfsyn_2dof(P, control.tf([1], [1, 0]), T_ref=control.tf([1], [1, 1]), rho=1.1, gamma_rel=1.1)
    >>> d.achieved <= d.gamma, round(float(d.closed_loop().dcgain()), 9)
    (True, 1.0)
    """
    if discrete_method != "bilinear":
        raise ValueError(f"discrete_method={discrete_method!r}: the 2-DOF design has one discrete route, "
                         "discrete_method='bilinear' (synthesis on the bilinear image)")
    if not isinstance(match_dc, bool):
        raise TypeError(f"match_dc must be True or False, got {match_dc!r}")
    rho = _check_rho(rho)
    for wname, W in (("W1", W1), ("W2", W2)):
        if callable(getattr(W, "tf", None)) and not isinstance(W, (control.StateSpace, control.TransferFunction)):
            raise TypeError(f"{wname} is a {type(W).__name__} object; pass its transfer function, "
                            f"{wname}={wname}.tf(), as for hinfopt.ncfsyn")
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
    Tm = _check_T_ref(T_ref, Gs.D.shape[0], dt)
    with single_blas_thread(Gs.n + Tm.n):
        return _synthesize(G, W1, W2, Gm, Gs, Tm, w1, w2, rho, eps, gamma_rel, match_dc, name)


def _synthesize(G, W1, W2, Gm: Mats, Gs: Mats, Tm: Mats, w1, w2, rho, eps, gamma_rel, match_dc, name):
    """The body of :func:`ncfsyn_2dof` after the inputs are validated."""
    dt = Gs.dt
    p, m = Gs.D.shape
    try:
        with np.errstate(over="raise", invalid="raise"):
            Ac, Bc, Cc, D, _ = bilinear_to_continuous(Gs) if dt else Gs
            A, B, C, _ = balance(Ac, Bc, Cc)
            sol = ncf_riccati(A, B, C, D)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as err:
        check_stabilizable_detectable(Gs, name)     # names the mode that no controller can reach
        raise ValueError(f"{name}: {err}") from err
    Tc = bilinear_to_continuous(Tm) if dt else Tm
    Ar, Br, Cr, _ = balance(Tc.A, Tc.B, Tc.C)
    Gs_c = Mats(A, B, C, D, 0.0)
    Pc = two_dof_plant(Gs_c, sol.Z, Mats(Ar, Br, Cr, Tc.D, 0.0), rho)
    N = _Normalized(Pc, m, 2 * p)
    lo, hi, _ = _bracket(N, _BRACKET_RTOL)
    gamma = _resolve_level(eps, gamma_rel, hi, rho)
    lev = _Level(N, gamma)
    if not lev.ok:
        raise ValueError(f"the H∞ existence conditions fail at gamma={gamma:.10g} although they hold at "
                         f"gamma_min={hi:.10g} ({lev.reason}); choose a level further from gamma_min "
                         "(e.g. gamma_rel=1.2) or rescale the plant")
    Kc = _central(N, lev)
    if dt:
        P_out, K_inf, Gs_out = (bilinear_to_discrete(M, dt) for M in (Pc, Kc, Gs_c))
    else:
        P_out, K_inf, Gs_out = Pc, Kc, Gs_c
    achieved = closed_loop_norm(lft(P_out, m, 2 * p, K_inf))
    Ky_inf = Mats(K_inf.A, K_inf.B[:, p:], -K_inf.C, -K_inf.D[:, p:], dt)
    margin = ncfmargin(to_ss(Gs_out), to_ss(Ky_inf))
    if not (achieved <= gamma and margin >= 1.0 / gamma):
        raise ValueError(
            f"the central 2-DOF controller at gamma={gamma:.10g} could not be certified: the closed loop's "
            f"H∞ norm is <= {achieved:.10g} (upper bound) and b(Gs, K_y_inf) >= {margin:.10g} (lower bound), "
            f"needed <= gamma and >= 1/gamma = {1 / gamma:.10g}; gamma_min={hi:.10g}. Choose a level further "
            "from gamma_min (e.g. gamma_rel=1.2), or rescale the plant's inputs, outputs and states")
    # the controller for G: W1 K_inf diag(I, W2), then the DC prefilter W_i
    K = K_inf if w1 is None else weight_times_ss(w1, K_inf, names=("W1", "K_inf"))
    dw = _diag_weight(p, w2)
    K = K if dw is None else ss_times_weight(K, dw, names=("W1·K_inf", "diag(I, W2)"))
    K = K._replace(dt=dt)
    Wi = np.eye(p)
    notes = []
    if match_dc:
        dc = _dcgain(_r_to_y(Gm._replace(dt=dt), K))
        t0 = _dcgain(Tm)
        if np.linalg.cond(t0) > 1e10:
            raise ValueError(
                f"match_dc: T_ref(0) = {np.array2string(t0, precision=4)} is singular, so matching it would "
                "remove the prefilter; a reference model should pass constant references (T_ref(0) = I), "
                "or pass match_dc=False to keep the H∞ prefilter as it is")
        if np.linalg.cond(dc) > 1e10:
            raise ValueError(
                f"match_dc: the DC gain from r to y of the loop is singular (condition number "
                f"{np.linalg.cond(dc):.3g}): the plant cannot follow every constant reference (fewer "
                "independent outputs at DC than references), so no constant prefilter can match T_ref(0); "
                "pass match_dc=False, or a plant and weights with full rank at DC")
        Wi = solve(dc, t0)
        K = K._replace(B=np.hstack([K.B[:, :p] @ Wi, K.B[:, p:]]), D=np.hstack([K.D[:, :p] @ Wi, K.D[:, p:]]))
        notes.append(f"prefilter scaled by the constant W_i = {np.array2string(Wi, precision=6)} so that the "
                     "DC gain from r to y equals T_ref(0) (match_dc=True)")
    K = minimal_realization(K)
    K_r = minimal_realization(Mats(K.A, K.B[:, :p], K.C, K.D[:, :p], dt))
    K_y = minimal_realization(Mats(K.A, K.B[:, p:], -K.C, -K.D[:, p:], dt))
    return TwoDofDesign(
        K=to_ss(K), K_r=to_ss(K_r), K_y=to_ss(K_y), K_inf=to_ss(K_inf), Gs=to_ss(Gs_out),
        T_ref=to_ss(Tm), P=to_ss(P_out), rho=rho,
        gamma_min=float(hi), gamma_min_rtol=float(hi / lo - 1.0), gamma=float(gamma), eps=1.0 / gamma,
        achieved=float(achieved), margin=float(margin), Wi=Wi, G=G, W1=W1, W2=W2, dt=dt,
        discrete_method="bilinear" if dt else None, notes=tuple(notes))
