r"""LMI certificates: the bounded real lemma and the NCF H∞ synthesis LMIs.

This is the second witness next to the Riccati formulas of :mod:`hinfopt.coprime`
and :mod:`hinfopt.synthesis`: semidefinite programs solved with cvxpy
(Clarabel first, SCS as the documented fallback) whose *returned matrices* are
re-checked in numpy. A certificate is ``verified`` only when the solver status
is ``optimal`` **and** that re-check passes; ``optimal_inaccurate`` never is.

How a certified number is produced
----------------------------------
1. The realization is rescaled exactly: a power-of-two frequency scaling
   ``s → α s`` (continuous time; H∞ norms and γ_min do not change) and a
   power-of-two diagonal state balancing (:func:`hinfopt.systems.balance`), so the
   rescaled system is the user's system with no rounding.
2. Each LMI is written once as a numpy function (:func:`_sdp` turns it into one
   sparse affine map for cvxpy; every LMI matrix is symmetrized explicitly).
3. The solver's matrices are checked in numpy: every block must pass an
   eigenvalue test with a safety margin (:data:`CHECK_ULPS` units of roundoff
   of the block), so the LMIs hold in exact arithmetic for the given data. With
   the matrices fixed, numpy bisects on γ for the smallest γ that passes (the
   LMIs are monotone in γ): that γ, ``value``, is proved by the matrices.

The margins reported per block are the smallest eigenvalues of the matrices
that must be positive definite and minus the largest eigenvalues of those that
must be negative definite.

Bounded real lemma (Boyd et al. 1994, sec. 2.7.3; Gahinet & Apkarian 1994 eq. (3.1))
    ``‖G‖∞ < γ`` iff some ``P ≻ 0`` gives (continuous, ``G = (A, B, C, D)``)

    .. math::
        \begin{bmatrix} A^T P + P A & P B & C^T \\ B^T P & -γ I & D^T \\
        C & D & -γ I \end{bmatrix} \prec 0 ,

    and in discrete time ``[[AᵀPA − P, AᵀPB, Cᵀ], [BᵀPA, BᵀPB − γI, Dᵀ], [C, D, −γI]] ≺ 0``.

    :func:`hinf_norm_lmi` minimizes γ with the strict LMIs written as ``⪯ −δI``
    (``delta``), then solves max-margin SDPs at fixed levels
    ``γ_t = lower·(1 + η)`` (η = 1e-6 first; on failure 1e-4, 1e-3, then
    tighter again) in coordinates ``x̃ = Lᵀx`` where the last ``P = LLᵀ`` is
    ``I``; the rounding of that similarity is bounded and added to the
    threshold. ``lower`` is the largest ``σ̄(G(jω))`` on a refined frequency
    grid (a true gain), and ``verified`` also requires ``value ≤ lower·(1 + rtol)``.

NCF robust stabilization: γ_min bracketed by one SDP
    For ``Gs = (A, B, C, D)`` the four-block problem of Choi & Kim (1996) eq.
    (8)–(9) has the generalized plant :func:`ncf_generalized_plant`
    (``w = [w1; w2]``, ``z = [y; u]``, ``y = Gs (u + w2) + w1``), and
    ``γ_min = sqrt(1 + λmax(X₊Z₊))`` (McFarlane & Glover 1990) with ``X₊, Z₊``
    the stabilizing solutions of the LQ Riccati equations of ``(A, B, C, D)``
    and ``(Aᵀ, Cᵀ, Bᵀ, Dᵀ)`` (DESIGN.md's equations with ``S⁻¹ = (I + DᵀD)⁻¹``
    expanded; discrete: the DARE solutions, which equal the continuous ones of
    the balanced bilinear image, :mod:`hinfopt.coprime`).

    *Willems (1971):* with ``(A, B)`` stabilizable, ``X₊`` is the largest
    symmetric X with

    .. math::
        M(X) = \begin{bmatrix} A^TX + XA + C^TC & XB + C^TD \\ B^TX + D^TC & I + D^TD
        \end{bmatrix} \succeq 0

    (discrete ``[[AᵀXA − X + CᵀC, AᵀXB + CᵀD], [·, I + DᵀD + BᵀXB]]``): ``M(X) ⪰ 0``
    says ``d/dt xᵀXx + |Cx + Du|² + |u|² ≥ 0``, so ``x₀ᵀXx₀`` is below the cost of
    every stabilizing input, whose infimum is ``x₀ᵀX₊x₀``. Likewise ``Z₊`` for
    the dual data. :func:`gamma_min_lmi` solves ``max tr X + tr Z`` subject to
    both LMIs (non-strict: primal and dual are strictly feasible, so it is well
    posed; Clarabel tolerances 1e-10) and gets ``Xs ≈ X₊``, ``Zs ≈ Z₊``. No
    Riccati equation is solved; ``E`` below solves a Lyapunov equation.

    *Lower bound.* ``X = Xs − cE``, ``A_KᵀE + EA_K = −I`` (``A_K`` of the LQ
    gain ``K`` of ``Xs``), adds ``c|x|²`` on the null vectors ``[x; Kx]`` of
    the singular ``M(Xs)``; the smallest ``c`` found with ``M(X)`` passing the
    re-check gives ``X ⪯ X₊``, likewise ``Z ⪯ Z₊``. With ``X + aI ⪰ 0``,
    ``Z + bI ⪰ 0`` re-checked (``a = b = 0`` unless ``X₊`` or ``Z₊`` is singular
    to the solver's accuracy; then ``‖Z₊‖ ≤ ‖Y_Z‖``, ``‖X₊‖ ≤ ‖Y_X‖`` from
    re-checked ``Y ≻ 0``, ``A_KᵀY + YA_K + Q_K ≺ 0``, which bound the cost of
    ``u = Kx``):

    .. math:: γ_{min}^2 - 1 = λ_{max}(X_+Z_+) \ge λ_{max}\big((X + aI)(Z + bI)\big) - a‖Z_+‖ - b‖X_+‖ - ab,

    minus the rounding bound of that eigenvalue (Cholesky of ``Z + bI``).

    *Upper bound.* Gahinet & Apkarian (1994) Thm. 4.3 / 5.3: a controller with
    ``‖T_zw‖∞ < γ`` exists iff symmetric R, S satisfy the control- and
    filter-side projection LMIs and ``[[R, I], [I, S]] ⪰ 0``. For this plant
    they hold at the boundary with ``R = (γ² − 1)X₊⁻¹/γ``, ``S = γZ₊⁻¹`` (the
    coupling is then ``λmax(X₊Z₊) ≤ γ² − 1``). ``value`` uses
    ``X⁺ = Xs + sE_X``, ``Z⁺ = Zs + sE_Z`` (outside), ``γ_t² = 1 + λmax(X⁺Z⁺)``,
    ``P = R⁻¹ = γ_t X⁺/(γ_t² − 1)``, ``Q = S⁻¹ = Z⁺/γ_t`` and re-checks

    .. math::
        \begin{bmatrix} A_F^T P + P A_F & P B_E & C_F^T \\ B_E^T P & -γ I & D_E^T \\
        C_F & D_E & -γ I \end{bmatrix} \prec 0,\quad A_F = A + B_2 F,\;
        B_E = B_1 + B_2 E,\; C_F = C_1 + D_{12} F,\; D_E = D_{11} + D_{12} E,

    the same for the adjoint plant (:func:`_dual_plant`) in Q with its gain,
    ``P, Q ≻ 0`` and ``λmax(PQ) < 1``: by the elimination lemma the first
    implies the control-side projection LMI in ``R = P⁻¹``, the second the
    filter-side one in ``S = Q⁻¹``, the last is ``[[R, I], [I, S]] ≻ 0``. The
    full-information gains are explicit (:func:`_fi_gain`, completing the
    square); discrete: the 4×4 form
    ``[[P, P A_F, P B_E, 0], [·, P, 0, C_Fᵀ], [·, ·, γI, D_Eᵀ], [·, ·, ·, γI]] ≻ 0``.
    The smallest move ``s`` found that passes is kept, then γ is bisected.

    *What is certified:* ``lower ≤ γ_min ≤ value`` for the given realization,
    from matrices that pass the numpy checks, assuming ``(A, B)`` stabilizable
    and ``(C, A)`` detectable (checked, so that ``X₊, Z₊`` exist). The solver is
    only the search: its status is reported and ``verified`` needs ``optimal``
    and ``value ≤ lower·(1 + rtol)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal, Mapping

import cvxpy as cp
import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt
import scipy.sparse as sps

from .systems import as_statespace, balance, check_stabilizable_detectable, freqresp, is_stable

__all__ = [
    "LmiCertificate",
    "hinf_norm_lmi",
    "gamma_min_lmi",
    "ncf_generalized_plant",
    "SOLVERS",
    "CHECK_ULPS",
]

SOLVERS = ("CLARABEL", "SCS")
"""Supported solvers, in the order tried: Clarabel (interior point, the default)
and SCS (first-order, lower accuracy) as fallback when Clarabel does not end
``optimal``."""

CHECK_ULPS = 10.0
"""A block ``M`` passes the numpy re-check when its eigenvalue margin exceeds
``CHECK_ULPS · 2k · ε_mach · (‖M‖_F + scale)``, ``k`` the block size and
``scale`` the Frobenius norm of the entrywise absolute products it is formed
from (e.g. ``2|A|ᵀ|P|``): the rounding error of forming ``M`` is below
``k ε_mach · scale`` entrywise-normwise, ``eigvalsh`` is backward stable with
error below a small multiple of ``k ε_mach ‖M‖``, and Weyl's inequality turns
both into eigenvalue errors; the factor 10 is the safety margin on top."""

_STAGE2_ETA = (1e-6, 1e-4, 1e-3, 1e-5, 1e-6)   # hinf stage-2 levels (relative): tight first, back off, retighten
_P_BOUND = 10.0                    # stage 2: P ⪯ 10·I in coordinates where the last P is I
_LQ_TOL = 1e-10                    # gamma_min: Clarabel gap/feasibility tolerances of its (well-posed) SDP
_MAX_MOVE = 1e-2                   # gamma_min: largest relative move of the solver's X, Z (in or out)
_CHUNK = 256                       # basis matrices per batched evaluation of an LMI builder


@dataclass(frozen=True, repr=False, eq=False)
class LmiCertificate:
    """An LMI certificate of a bracket ``lower ≤ γ ≤ value``, re-checked in numpy.

    Attributes
    ----------
    quantity : str
        ``"hinf_norm"`` (bounded real lemma) or ``"gamma_min"`` (NCF synthesis LMIs).
    value : float
        Certified upper bound: the smallest γ at which the returned matrices
        pass the numpy re-check (``inf`` when they do not pass at any γ).
    lower : float
        Lower bound: ``hinf_norm``, the largest gain found on a frequency grid;
        ``gamma_min``, ``sqrt(1 + λmax(XZ))`` of the LQ certificates moved inside
        their LMIs (and, where X₊ or Z₊ is singular to solver accuracy, shifted to
        be PSD), less the certified rounding and shift charges (NaN when none passed
        the re-check; see module notes). The returned ``X, Z`` are the unshifted ones.
    verified : bool
        ``status == "optimal"``, the numpy re-checks passed and
        ``lower·(1 − 1e-12) ≤ value ≤ lower·(1 + rtol)`` (two certified bounds may
        cross by rounding only).
    status : str
        cvxpy status of the solve whose matrices form the certificate.
    solver : str
        Solver that produced them.
    reason : str
        Why ``verified`` is False (empty when True).
    P : ndarray
        Lyapunov matrix, in the coordinates of the realization that was passed.
        For ``gamma_min`` it is ``R⁻¹`` of the Gahinet–Apkarian LMIs (control side).
    Q : ndarray or None
        ``gamma_min``: ``S⁻¹`` of the Gahinet–Apkarian LMIs (filter side, a
        quadratic form of the adjoint state); None for ``hinf_norm``.
    F : ndarray or None
        ``gamma_min``: full-information gain ``[F, E]`` (``u = F x + E w``) of the
        control-side certificate.
    margins : Mapping[str, float]
        Smallest eigenvalue margin of each block (positive = pass), at ``value``
        for the upper certificate.
    gamma_solver : float
        ``hinf_norm``: the optimal γ the stage-1 SDP reported (NaN for
        ``gamma_min``, whose SDP has no γ).
    solve_time : float
        Wall time of the whole certification in seconds.
    delta : float
        ``hinf_norm``: the strictness δ used (``⪯ −δI``), on the rescaled data
        (0 for ``gamma_min``, whose SDP is non-strict, see module notes).
    dt : float
        0 (continuous) or the sample time.
    iterations : int
        Number of SDPs solved.
    F_dual : ndarray or None
        ``gamma_min``: full-information gain of the adjoint plant's certificate (filter side).
    X, Z : ndarray or None
        ``gamma_min``: the LQ dissipation certificates of ``lower`` in the given
        coordinates, ``X ⪯ X₊``, ``Z ⪯ Z₊`` (None when there is none).
    """

    quantity: str
    value: float
    lower: float
    verified: bool
    status: str
    solver: str
    reason: str
    P: np.ndarray
    Q: np.ndarray | None
    F: np.ndarray | None
    margins: Mapping[str, float] = field(default_factory=dict)
    gamma_solver: float = math.nan
    solve_time: float = 0.0
    delta: float = 0.0
    dt: float = 0.0
    iterations: int = 0
    F_dual: np.ndarray | None = None
    X: np.ndarray | None = None
    Z: np.ndarray | None = None

    def __repr__(self) -> str:
        marg = ", ".join(f"{k}={v:.3g}" for k, v in self.margins.items())
        tail = "" if self.verified else f", reason={self.reason!r}"
        return (f"LmiCertificate({self.quantity}: value={self.value:.10g}, lower={self.lower:.10g}, "
                f"verified={self.verified}, status={self.status!r}, solver={self.solver}, "
                f"time={1e3 * self.solve_time:.1f} ms, margins[{marg}]{tail})")


# ----------------------------------------------------------------------------------------
# small helpers


def _t(M):
    """Transpose of the last two axes (matrices with an optional batch axis)."""
    return np.swapaxes(M, -1, -2)


def _sym(M):
    return (M + _t(M)) / 2


def _dynamic(sys, name: str, static_hint: str):
    """``(G, A, B, C, D, n, dt)`` of a system with at least one state (ValueError naming
    ``name`` and ``static_hint`` otherwise)."""
    G = as_statespace(sys, name)
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    if A.shape[0] == 0:
        raise ValueError(f"{name} has no states: {static_hint}")
    return G, A, B, C, D, A.shape[0], float(G.dt)


def _check_solver(solver, rtol) -> tuple[str, float]:
    if not isinstance(solver, str) or solver.upper() not in SOLVERS:
        raise ValueError(f"solver={solver!r} is not supported; choose one of {SOLVERS}")
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not 0 < rtol < 1:
        raise ValueError(f"rtol={rtol!r} must be a number in (0, 1), e.g. 1e-5")
    return solver.upper(), float(rtol)


def _check_delta(delta) -> float:
    if isinstance(delta, bool) or not isinstance(delta, (int, float, np.floating)):
        raise TypeError(f"delta must be a real number, got {type(delta).__name__} {delta!r}")
    delta = float(delta)
    if not (math.isfinite(delta) and 0 < delta < 1e-2):
        raise ValueError(f"delta={delta!r} must be a small positive strictness margin, 0 < delta < 1e-2 "
                         "(default 1e-8)")
    return delta


def _pow2(x: float) -> float:
    return 2.0 ** round(math.log2(x)) if x > 0 and math.isfinite(x) else 1.0


def _rescale(A, B, C, dt, *, guard_A: bool = False):
    """Exact power-of-two rescaling: frequency (continuous only) and state balancing.

    Returns ``(A', B', C', alpha, t)`` with ``A' = T⁻¹ A T / α``, ``B' = T⁻¹ B / α``,
    ``C' = C T``, ``T = diag(t)`` (``α = 1`` in discrete time)."""
    alpha = 1.0
    if not dt and A.size:
        alpha = _pow2(np.linalg.norm(A, 2))
    A, B = A / alpha, B / alpha
    Ab, Bb, Cb, t = balance(A, B, C)
    if guard_A and np.linalg.norm(Ab) > np.linalg.norm(A):   # balancing made A worse: keep A
        return A, B, C, alpha, np.ones(A.shape[0])
    return Ab, Bb, Cb, alpha, t


def _to_user(M, alpha, t):
    """A quadratic-form matrix of the rescaled problem in the user's coordinates:
    ``x' M x`` with ``x' = T⁻¹ x`` and the time scaling folded in (``M/α``)."""
    return M / alpha / np.outer(t, t)


def _margin(M, sign: int, scale: float) -> tuple[float, float]:
    """(margin, threshold) for ``sign·M ≻ 0`` (sign=+1) or ``M ≺ 0`` (sign=−1)."""
    M = _sym(np.asarray(M, float))
    ev = np.linalg.eigvalsh(M)
    marg = float(ev[0]) if sign > 0 else float(-ev[-1])
    thr = CHECK_ULPS * 2 * M.shape[0] * np.finfo(float).eps * (scale + np.linalg.norm(M))
    return marg, thr


def _passes(checks) -> bool:
    return all(mg > thr for mg, thr in checks.values())


def _fro(*mats) -> float:
    return float(sum(np.linalg.norm(m) for m in mats))


def _bisect_gamma(blocks_ok, g0: float) -> float:
    """Smallest γ (relative resolution 1e-12) with ``blocks_ok(γ)``, searching
    around the solver's ``g0``; ``inf`` if none up to ``g0·(1 + 1e-2)``."""
    hi = g0 if g0 > 0 else 1e-12
    step = 1e-12
    while not blocks_ok(hi):
        hi = g0 * (1 + step) if g0 > 0 else 2 * hi
        step *= 10
        if step > 1e-1:
            return math.inf
    lo = hi * (1 - 1e-4)
    if blocks_ok(lo):
        lo = 0.0
    for _ in range(200):
        if hi - lo <= 1e-12 * hi:
            break
        mid = 0.5 * (lo + hi)
        if blocks_ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


def _solve(prob: cp.Problem, solver: str, tol: float | None = None) -> str:
    """Solve and return the cvxpy status; ``tol`` tightens Clarabel's gap and feasibility
    tolerances (default 1e-8)."""
    try:
        if solver == "SCS":
            prob.solve(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=5_000)
        elif tol is None:
            prob.solve(solver="CLARABEL")
        else:
            prob.solve(solver="CLARABEL", tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    except cp.error.SolverError as exc:  # reported as a status, never hidden
        return f"solver_error: {exc}"
    return str(prob.status)


# ----------------------------------------------------------------------------------------
# SDPs from numpy LMI builders
#
# Each LMI is written once, as a numpy function of its matrix variables that also accepts
# a leading batch axis (``@`` broadcasts, :func:`_blk` concatenates). The numpy re-check
# calls it on the solver's matrices; the SDP data are its values at zero and on a basis of
# each variable (exact for an affine map), so cvxpy gets one sparse matrix per LMI instead
# of an expression tree of small products.


def _blk(rows):
    """``np.block`` for blocks with an optional common leading batch axis."""
    batch = np.broadcast_shapes(*(np.shape(b)[:-2] for row in rows for b in row))
    return np.concatenate([np.concatenate([np.broadcast_to(b, batch + np.shape(b)[-2:]) for b in row], axis=-1)
                           for row in rows], axis=-2)


def _basis(shape, symmetric: bool) -> np.ndarray:
    """Unit basis of the (symmetric) matrices of ``shape``, stacked on axis 0."""
    r, c = shape
    if not symmetric:
        return np.eye(r * c).reshape(r * c, r, c)
    i, j = np.triu_indices(r)
    E = np.zeros((i.size, r, r))
    k = np.arange(i.size)
    E[k, i, j] = 1.0
    E[k, j, i] = 1.0
    return E


def _sdp(build, variables, cost, solver, tol=None):
    """Minimize ``Σ ⟨cost_i, V_i⟩`` subject to ``build(V_1, ...)`` (a list of matrices,
    affine in the variables) all ``⪰ 0``. ``variables`` lists ``(shape, symmetric)``;
    a scalar is ``((1, 1), False)``; ``tol`` as in :func:`_solve`. Returns
    ``(status, [V_1, ...] or None)``."""
    bases = [_basis(*v) for v in variables]
    zeros = [np.zeros(v[0]) for v in variables]
    const = [_sym(M) for M in build(*zeros)]
    cols = [[] for _ in const]
    for i, E in enumerate(bases):
        for lo in range(0, len(E), _CHUNK):
            chunk = E[lo:lo + _CHUNK]
            for j, M in enumerate(build(*zeros[:i], chunk, *zeros[i + 1:])):
                lin = np.broadcast_to(_sym(M - const[j]), (len(chunk),) + const[j].shape)
                cols[j].append(sps.csr_matrix(lin.reshape(len(chunk), -1).T))
    x = cp.Variable(sum(len(E) for E in bases))
    c = np.concatenate([np.zeros(len(E)) if w is None else np.tensordot(E, w, axes=2)
                        for E, w in zip(bases, cost)])
    cons = [cp.reshape(sps.hstack(cl, format="csr") @ x, M0.shape, order="C") + M0 >> 0
            for cl, M0 in zip(cols, const)]
    status = _solve(cp.Problem(cp.Minimize(c @ x), cons), solver, tol)
    if x.value is None:
        return status, None
    out, k = [], 0
    for E in bases:
        out.append(np.tensordot(np.asarray(x.value[k:k + len(E)], float), E, axes=1))
        k += len(E)
    return status, out


# ----------------------------------------------------------------------------------------
# bounded real lemma


def _brl(A, B, C, D, P, g, dt):
    """Bounded real lemma matrix (``≺ 0`` certifies ``‖G‖∞ < g``); P may be batched."""
    m, p = B.shape[1], C.shape[0]
    PB = P @ B
    if dt:
        AtP = A.T @ P
        top = [AtP @ A - P, AtP @ B]
        mid = [_t(AtP @ B), B.T @ PB - g * np.eye(m)]
    else:
        AtP = A.T @ P
        top = [AtP + _t(AtP), PB]
        mid = [_t(PB), -g * np.eye(m)]
    return _blk([top + [C.T], mid + [D.T], [C, D, -g * np.eye(p)]])


def _brl_scale(A, B, P, dt) -> float:
    """Frobenius norm of the absolute products the BRL matrix is formed from."""
    aA, aB, aP = np.abs(A), np.abs(B), np.abs(P)
    if dt:
        return _fro(aA.T @ aP @ aA, aP, 2 * aA.T @ aP @ aB, aB.T @ aP @ aB)
    return _fro(2 * aA.T @ aP, 2 * aP @ aB)


def _brl_blocks(A, B, C, D, P, gam, dt, n, pert=(0.0, 0.0, 0.0)):
    """Margins and thresholds of the BRL blocks; ``pert = (δA, δB, δC)`` bounds the
    difference between ``(A, B, C)`` and the exact system they were computed from,
    and its effect on the LMI is added to the threshold."""
    Mn, sc = _brl(A, B, C, D, P, gam, dt), _brl_scale(A, B, P, dt)
    dA, dB, dC = pert
    nP = np.linalg.norm(P, 2)
    if dt:
        nA, nB = np.linalg.norm(A, 2), np.linalg.norm(B, 2)
        extra = nP * ((2 * nA + dA) * dA + 2 * (nA * dB + dA * nB + dA * dB) + (2 * nB + dB) * dB) + 2 * dC
    else:
        extra = 2 * nP * dA + 2 * nP * dB + 2 * dC
    out = {"P": _margin(P, +1, 0.0),
           "lyapunov": _margin(Mn[:n, :n], -1, sc),
           "brl": _margin(Mn, -1, sc)}
    return {k: (mg, thr + (extra if k != "P" else 0.0)) for k, (mg, thr) in out.items()}


def _similarity(A, B, C, L):
    """``(LᵀAL⁻ᵀ, LᵀB, CL⁻ᵀ)`` and residual bounds ``(δA, δB, δC)`` on their distance
    (spectral norm) from the exact similarity transform of ``(A, B, C)``."""
    Lt = L.T
    Li = np.linalg.inv(Lt)
    An, Bn, Cn = Lt @ A @ Li, Lt @ B, C @ Li
    nLi = np.linalg.norm(Li, 2)
    eps = np.finfo(float).eps
    k = A.shape[0] + 1
    # exact: Ae Lᵀ = Lᵀ A, Be = Lᵀ B, Ce Lᵀ = C; residuals of the computed ones, plus rounding
    dA = (np.linalg.norm(Lt @ A - An @ Lt) + k * eps * (np.linalg.norm(np.abs(Lt) @ np.abs(A))
                                                       + np.linalg.norm(np.abs(An) @ np.abs(Lt)))) * nLi
    dB = k * eps * np.linalg.norm(np.abs(Lt) @ np.abs(B))
    dC = (np.linalg.norm(C - Cn @ Lt) + k * eps * np.linalg.norm(np.abs(Cn) @ np.abs(Lt))) * nLi
    return An, Bn, Cn, (float(dA), float(dB), float(dC))


def _chol_or_eye(P, n):
    """Cholesky factor of a (stage-1) Lyapunov matrix, or I."""
    if P is None:
        return np.eye(n)
    P = _sym(np.asarray(P, float))
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return np.eye(n)


def _sigmas(A, B, C, D, s) -> np.ndarray:
    """σ̄(G(s)) at the points ``s``."""
    return np.linalg.norm(freqresp(A, B, C, D, s), 2, axis=(1, 2))


def _peak_gain(A, B, C, D, dt) -> float:
    """Largest σ̄ found on a frequency grid refined around its best point: a lower
    bound on the H∞ norm (the norm is the supremum of these values)."""
    ev = np.linalg.eigvals(A)
    if dt:
        wmax = math.pi / dt
        pts = np.abs(np.angle(ev)) / dt
        grid = np.concatenate([[0.0, wmax], pts, np.linspace(0.0, wmax, 400)])
        point = lambda w: np.exp(1j * w * dt)  # noqa: E731
    else:
        mags = np.abs(ev[np.abs(ev) > 0])
        lo = mags.min() / 100 if mags.size else 1e-3
        hi = mags.max() * 100 if mags.size else 1e3
        grid = np.concatenate([[0.0], np.abs(ev.imag), mags, np.geomspace(lo, hi, 400)])
        point = lambda w: 1j * w  # noqa: E731
    vals = _sigmas(A, B, C, D, point(grid))
    k = int(np.argmax(vals))
    best, w0 = float(vals[k]), grid[k]
    if w0 > 0:
        res = sopt.minimize_scalar(lambda lw: -_sigmas(A, B, C, D, [point(math.exp(lw))])[0],
                                   bounds=(math.log(w0) - 0.2, math.log(w0) + 0.2), method="bounded",
                                   options={"xatol": 1e-12})
        best = max(best, -float(res.fun))
    return max(best, float(np.linalg.norm(D, 2)))


def hinf_norm_lmi(sys, *, delta: float = 1e-8, solver: Literal["CLARABEL", "SCS"] = "CLARABEL",
                  fallback: bool = True, rtol: float = 1e-5) -> LmiCertificate:
    r"""Certified upper bound on the H∞ norm by the bounded real lemma.

    Minimizes γ subject to the bounded real lemma LMI (continuous or discrete,
    see :mod:`hinfopt.sdp`), then re-checks the returned ``P`` in numpy and
    returns the smallest γ that ``P`` proves:

    .. math:: ‖G‖_∞ = \sup_ω \bar σ(G(jω)) < γ \iff \exists P \succ 0:\;
              \begin{bmatrix} A^TP + PA & PB & C^T \\ B^TP & -γI & D^T \\
              C & D & -γI \end{bmatrix} \prec 0

    (Boyd, El Ghaoui, Feron & Balakrishnan 1994, sec. 2.7.3).

    Parameters
    ----------
    sys : StateSpace or TransferFunction
        Stable, proper, at least one state; continuous (dt=0) or discrete (dt>0).
    delta : float
        Strictness: the LMI is imposed as ``⪯ −δI`` and ``P ⪰ δI`` on the
        rescaled data (power-of-two frequency and state scaling, gain scaled to
        about 1). Default 1e-8.
    solver : {"CLARABEL", "SCS"}
        First solver tried.
    fallback : bool
        If the first solver does not end ``optimal``, try the other one.
    rtol : float
        Largest accepted bracket ``(value − lower)/lower``: a certificate that
        is valid but looser than this is returned with ``verified=False`` (so a
        verified number is never far from the true norm). Default 1e-5.

    Returns
    -------
    LmiCertificate
        ``value`` (certified upper bound), ``lower`` (largest gain found on a
        frequency grid), ``P`` (in the user's coordinates), margins of the
        blocks ``"P"`` (λmin P), ``"lyapunov"`` (−λmax of AᵀP + PA, or AᵀPA − P),
        ``"brl"`` (−λmax of the whole LMI).

    Raises
    ------
    ValueError
        Unstable or state-less system. TypeError for a non-system.

    Examples
    --------
    >>> import control
    >>> c = hinf_norm_lmi(control.tf([1], [1, 0.2, 1]))   # 1/(2ζ sqrt(1-ζ²)) = 5.025189, ζ = 0.1
    >>> c.verified, abs(c.value / 5.025189076 - 1) < 1e-6
    (True, True)
    """
    t0 = time.perf_counter()
    delta = _check_delta(delta)
    solver, rtol = _check_solver(solver, rtol)
    G, A, B, C, D, n, dt = _dynamic(sys, "sys", "its H∞ norm is the largest singular value of D, "
                                    "np.linalg.norm(D, 2); the bounded real lemma needs at least one state")
    if not is_stable(A, dt):
        ev = np.linalg.eigvals(A)
        bad = ev[np.abs(ev) >= 1] if dt else ev[ev.real >= 0]
        raise ValueError(f"sys is not stable (pole(s) {np.array2string(bad, precision=4)}): its H∞ norm "
                         "is infinite and the bounded real lemma has no solution; pass a stable system "
                         "(e.g. a closed loop)")
    lower = _peak_gain(A, B, C, D, dt)
    As, Bs, Cs, alpha, t = _rescale(A, B, C, dt, guard_A=True)
    c = _pow2(lower) if lower > 0 else 1.0
    Cs, Ds = Cs / c, D / c
    k = n + B.shape[1] + C.shape[0]
    sym_n, scalar = ((n, n), True), ((1, 1), False)

    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    iterations = 0

    def level(base, eta, L, slv):
        """Max-margin SDP at the fixed level ``base·(1 + eta)`` in coordinates ``x̃ = Lᵀx``,
        then the smallest γ its P passes: ``(P, γ, status, An, Bn, Cn, pert)`` or None."""
        An, Bn, Cn, pert = _similarity(As, Bs, Cs, L)
        gt = base * (1 + eta)
        st, sol = _sdp(lambda P, s: [-_brl(An, Bn, Cn, Ds, P, gt, dt) - s * np.eye(k), P - s * np.eye(n),
                                     _P_BOUND * np.eye(n) - P, 1.0 - s],
                       [sym_n, scalar], [None, -np.ones((1, 1))], slv)
        if sol is None or sol[1][0, 0] <= 0:
            return None
        Pv = _sym(sol[0])
        gcert = _bisect_gamma(lambda gam: _passes(_brl_blocks(An, Bn, Cn, Ds, Pv, gam, dt, n, pert)), gt)
        return (Pv, gcert, st, An, Bn, Cn, pert) if math.isfinite(gcert) else None

    best = None
    for slv in order:
        # stage 1: minimize γ (its status is only advisory: near the optimum the LMI is
        # singular, so interior-point solvers often end 'optimal_inaccurate')
        status1, sol = _sdp(lambda P, g: [-_brl(As, Bs, Cs, Ds, P, g, dt) - delta * np.eye(k),
                                          P - delta * np.eye(n)],
                            [sym_n, scalar], [None, np.ones((1, 1))], slv)
        iterations += 1
        g1 = float(sol[1][0, 0]) if sol is not None else math.nan
        # stage 2: max-margin SDPs at fixed levels just above the grid gain, reconditioned on
        # the last P; if the grid missed the peak these are infeasible, and the levels above
        # the stage-1 optimum are tried next
        bases = [lower / c] + ([g1] if math.isfinite(g1) and g1 > lower / c * (1 + 1e-3) else [])
        L = _chol_or_eye(None if sol is None else sol[0], n)
        for base, eta in ((b, e) for b in bases for e in _STAGE2_ETA):
            if best is not None and best[2] == "optimal" and (base > bases[0] or best[1] <= base * (1 + eta)):
                continue       # a tighter certificate is already in hand
            out = level(base, eta, L, slv)
            iterations += 1
            if out is not None and (best is None or (out[2] == "optimal" and out[1] < best[1])
                                    or best[2] != "optimal"):
                best = (*out[:3], slv, g1, status1, *out[3:], L)
                # recondition on the certified P for the next, tighter level
                L = _chol_or_eye(L @ out[0] @ L.T, n)
        status = best[2] if best is not None else status1
        if best is not None and best[2] == "optimal":
            break
    if best is None:
        return LmiCertificate("hinf_norm", math.inf, lower, False, status, slv,
                              f"no certificate: stage-1 status {status1!r}, no stage-2 solution passed "
                              "the numpy re-check", np.full((n, n), np.nan), None, None,
                              {}, g1, time.perf_counter() - t0, delta, dt, iterations)
    Pv, gcert, status, slv, g1, status1, An, Bn, Cn, pert, L = best
    value = c * gcert
    margins = {k: mg for k, (mg, _) in _brl_blocks(An, Bn, Cn, Ds, Pv, gcert, dt, n, pert).items()}
    reason = _bracket_reason(status, value, lower, rtol, "the gain found on a frequency grid")
    return LmiCertificate("hinf_norm", value, lower, reason == "", status, slv, reason,
                          _to_user(c * _sym(L @ Pv @ L.T), alpha, t),
                          None, None, margins, c * g1, time.perf_counter() - t0, delta, dt, iterations)


def _bracket_reason(status, value, lower, rtol, what) -> str:
    """Why a certificate with bracket ``[lower, value]`` is not a pass ('' if it is)."""
    if status != "optimal":
        return f"solver status {status!r} is not 'optimal'"
    if not math.isfinite(lower):
        return f"upper bound {value:.10g} certified, but no lower bound ({what}) passed the numpy re-check"
    if value < lower * (1 - 1e-12):
        return (f"inconsistent: certified bound {value:.12g} is below {what} {lower:.12g} "
                "(numerical failure)")
    if value > lower * (1 + rtol):
        return (f"certificate valid but loose: bound {value:.10g} vs {what} {lower:.10g}, "
                f"bracket {(value - lower) / lower:.1e} > rtol={rtol:g}")
    return ""


# ----------------------------------------------------------------------------------------
# NCF robust stabilization: H∞ synthesis LMIs


def ncf_generalized_plant(A, B, C, D):
    r"""Generalized plant of the NCF four-block problem for ``Gs = (A, B, C, D)``.

    ``w = [w1; w2]`` (output disturbance, input disturbance), ``z = [y; u]``,
    measured ``y = Gs (u + w2) + w1``, so that with ``u = −K_inf y``
    ``T_zw = [I; −K_inf](I + Gs K_inf)⁻¹[I, Gs]``, whose norm is that of Choi &
    Kim (1996) eq. (8)–(9) (negative-feedback form):

    .. math::
        \dot x = A x + [0,\; B] w + B u,\quad
        z = \begin{bmatrix} C \\ 0 \end{bmatrix} x +
            \begin{bmatrix} I & D \\ 0 & 0 \end{bmatrix} w +
            \begin{bmatrix} D \\ I \end{bmatrix} u,\quad
        y = C x + [I,\; D] w + D u .

    Returns
    -------
    dict
        ``A, B1, B2, C1, D11, D12, C2, D21, D22`` as arrays.
    """
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    return {
        "A": A, "B1": np.hstack([np.zeros((n, p)), B]), "B2": B,
        "C1": np.vstack([C, np.zeros((m, n))]),
        "D11": np.block([[np.eye(p), D], [np.zeros((m, p)), np.zeros((m, m))]]),
        "D12": np.vstack([D, np.eye(m)]),
        "C2": C, "D21": np.hstack([np.eye(p), D]), "D22": D,
    }


def _sf_block(gp, dt, P, K, g):
    """Full-information bounded real lemma, ``u = K [x; w] = F x + E w``:
    ``A_F = A + B2 F``, ``B_E = B1 + B2 E``, ``C_F = C1 + D12 F``, ``D_E = D11 + D12 E``.
    Continuous: the ``≺ 0`` BRL; discrete: the 4×4 ``≻ 0`` form, returned negated
    (so both are ``≺ 0``). Affine in P for fixed K and in K for fixed P (either may be
    batched). By the elimination lemma it is feasible for some K iff the projection LMI
    in ``R = P⁻¹`` is (the ``E`` term matters when ``D11 ≠ 0``: a state feedback
    alone could not reduce the feedthrough ``D11``)."""
    A, B1, B2, C1, D11, D12 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12"))
    n, nz, nw = A.shape[0], C1.shape[0], B1.shape[1]
    F, E = K[..., :n], K[..., n:]
    PA = P @ A + P @ B2 @ F          # P A_F, written so that it is affine in K or in P
    PB = P @ B1 + P @ B2 @ E         # P B_E
    CF = C1 + D12 @ F
    DE = D11 + D12 @ E
    if dt:
        M = _blk([[P, PA, PB, np.zeros((n, nz))],
                  [_t(PA), P, np.zeros((n, nw)), _t(CF)],
                  [_t(PB), np.zeros((nw, n)), g * np.eye(nw), _t(DE)],
                  [np.zeros((nz, n)), CF, DE, g * np.eye(nz)]])
        return -M
    return _blk([[PA + _t(PA), PB, _t(CF)],
                 [_t(PB), -g * np.eye(nw), _t(DE)],
                 [CF, DE, -g * np.eye(nz)]])


def _fi_gain(gp, dt, P, g):
    """The full-information gain that minimizes :func:`_sf_block` for fixed ``(P, g)``.

    Continuous: the Schur complement on the ``−gI`` output block is
    ``N0 + sym(Gᵀ K) + (C_w + D12 K)ᵀ(C_w + D12 K)/g`` with ``G = [B2ᵀP, 0]``,
    ``C_w = [C1, D11]``, a quadratic in K with Hessian ``D12ᵀD12/g ≻ 0``;
    discrete: ``diag(P, gI) − (A_w + B2 K)ᵀP(A_w + B2 K) − (C_w + D12 K)ᵀ(C_w + D12 K)/g``,
    ``A_w = [A, B1]``. Completing the square gives the minimizer in the matrix order,
    so no other K has a larger margin."""
    A, B1, B2, C1, D11, D12 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12"))
    Cw = np.hstack([C1, D11])
    if dt:
        H = B2.T @ P @ B2 + D12.T @ D12 / g
        J = B2.T @ P @ np.hstack([A, B1]) + D12.T @ Cw / g
    else:
        H = D12.T @ D12 / g
        J = D12.T @ Cw / g + np.hstack([B2.T @ P, np.zeros((B2.shape[1], B1.shape[1]))])
    return -np.linalg.solve(H, J)


def _eig_product(X, Z):
    """``λmax(LᵀXL)`` for the Cholesky factor ``LLᵀ = Z + ΔZ`` of ``Z ≻ 0`` (LinAlgError if it
    fails; ``LᵀXL`` has the eigenvalues of ``(LLᵀ)^½ X (LLᵀ)^½``), the rounding bound of
    forming ``LᵀXL`` and of eigvalsh, and the bound on ``‖ΔZ‖`` (Higham 2002, Thm. 10.3),
    each ``(n+1) ε_mach`` times the norms below, with the :data:`CHECK_ULPS` safety factor."""
    n = X.shape[0]
    L = np.linalg.cholesky(Z)
    W = _sym(L.T @ X @ L)
    aL = np.abs(L)
    u = CHECK_ULPS * 2 * (n + 1) * np.finfo(float).eps
    err = u * (2 * np.linalg.norm(aL.T @ np.abs(X) @ aL) + np.linalg.norm(W))
    return float(np.linalg.eigvalsh(W)[-1]), float(err), float(u * np.linalg.norm(aL @ aL.T))


def _ncf_checks(gp, gd, dt, P, Q, K, Kd, g):
    """Numpy margins and thresholds of the γ-dependent blocks of the upper certificate:
    ``P ≻ 0``, ``Q ≻ 0`` and the full-information BRLs of the plant (P, K) and of its
    adjoint (Q, Kd)."""
    def fi(gp_, P_, K_):
        n = gp_["A"].shape[0]
        aP = np.abs(P_)
        aAF = np.abs(gp_["A"]) + np.abs(gp_["B2"]) @ np.abs(K_[:, :n])
        aB1 = np.abs(gp_["B1"]) + np.abs(gp_["B2"]) @ np.abs(K_[:, n:])
        aCD = np.abs(np.hstack([gp_["C1"], gp_["D11"]])) + np.abs(gp_["D12"]) @ np.abs(K_)   # C_F, D_E
        sc = _fro(2 * aP @ aAF, aP, aP @ aB1, aCD) if dt else _fro(2 * aP @ aAF, aP @ aB1, aCD)
        return _margin(_sf_block(gp_, dt, P_, K_, g), -1, sc)

    return {"P": _margin(P, +1, 0.0), "Q": _margin(Q, +1, 0.0),
            "control": fi(gp, P, K), "filter": fi(gd, Q, Kd)}


def _dual_plant(gp: dict) -> dict:
    """Adjoint generalized plant ``(Aᵀ, C1ᵀ, C2ᵀ; B1ᵀ, D11ᵀ, D21ᵀ; B2ᵀ, D12ᵀ)``: its
    control-side projection LMI in ``R_d`` is the plant's filter-side one in ``S = R_d``."""
    return {"A": gp["A"].T, "B1": gp["C1"].T, "B2": gp["C2"].T, "C1": gp["B1"].T,
            "D11": gp["D11"].T, "D12": gp["D21"].T, "C2": gp["B2"].T, "D21": gp["D12"].T,
            "D22": gp["D22"].T}


def _lq_block(A, B, C, D, X, dt):
    """LQ dissipation LMI of ``(A, B, C, D)`` (``⪰ 0``; X may be batched): continuous
    ``[[AᵀX + XA + CᵀC, XB + CᵀD], [·, I + DᵀD]]``, discrete
    ``[[AᵀXA − X + CᵀC, AᵀXB + CᵀD], [·, I + DᵀD + BᵀXB]]``."""
    m = B.shape[1]
    AtX = A.T @ X
    if dt:
        off = AtX @ B + C.T @ D
        return _blk([[AtX @ A - X + C.T @ C, off], [_t(off), np.eye(m) + D.T @ D + B.T @ X @ B]])
    off = X @ B + C.T @ D
    return _blk([[AtX + _t(AtX) + C.T @ C, off], [_t(off), np.eye(m) + D.T @ D]])


def _lq_closed_loop(A, B, C, D, X, dt):
    """``A_K = A + BK`` and ``Q_K = (C + DK)ᵀ(C + DK) + KᵀK`` for the LQ gain ``u = Kx`` of X."""
    m = B.shape[1]
    if dt:
        K = -np.linalg.solve(np.eye(m) + D.T @ D + B.T @ X @ B, B.T @ X @ A + D.T @ C)
    else:
        K = -np.linalg.solve(np.eye(m) + D.T @ D, B.T @ X + D.T @ C)
    CK = C + D @ K
    return A + B @ K, CK.T @ CK + K.T @ K


def _lyap(AK, Q, dt):
    """Y with ``A_KᵀY + YA_K + Q = 0`` (continuous) or ``A_KᵀYA_K − Y + Q = 0`` (discrete)."""
    return _sym(sla.solve_discrete_lyapunov(AK.T, Q) if dt else sla.solve_continuous_lyapunov(AK.T, -Q))


def _smallest_passing(ok, lo: float, hi: float) -> float | None:
    """Smallest ``c`` in ``[lo, hi]`` found with ``ok(c)`` (0, then decades from ``lo``, then six
    geometric bisection steps), or None."""
    if ok(0.0):
        return 0.0
    c = lo
    while not ok(c):
        c *= 10
        if c > hi:
            return None
    a = c / 10
    for _ in range(6):
        mid = math.sqrt(a * c)
        a, c = (a, mid) if ok(mid) else (mid, c)
    return c


def _lq_direction(A, B, C, D, dt, Xs):
    """``(A_K, Q_K, E)`` for the LQ gain of the solver's ``Xs``: ``A_KᵀE + EA_K = −I``
    (discrete ``A_KᵀEA_K − E = −I``), scaled to ``‖E‖_F = ‖Xs‖_F``. Moving ``Xs`` by ``∓cE``
    adds ``±c|x|²`` on the null vectors ``[x; Kx]`` of the singular LQ LMI. None if
    ``A_K`` is not stable."""
    AK, QK = _lq_closed_loop(A, B, C, D, Xs, dt)
    if not is_stable(AK, dt):
        return None
    E = _lyap(AK, np.eye(A.shape[0]), dt)
    return AK, QK, E * (np.linalg.norm(Xs) / np.linalg.norm(E))


def _lq_inside(A, B, C, D, dt, Xs, E):
    """``X = Xs − cE`` for the smallest ``c`` found at which X passes the LQ re-check:
    ``(X, margin)`` or None."""
    aA, aB, aC, aD = (np.abs(M) for M in (A, B, C, D))
    data = _fro(aC.T @ aC, aC.T @ aD, aD.T @ aD)

    def check(X):
        aX = np.abs(X)
        if dt:
            scale = _fro(aA.T @ aX @ aA, aX, 2 * aA.T @ aX @ aB, aB.T @ aX @ aB) + data
        else:
            scale = _fro(2 * aA.T @ aX, aX @ aB) + data
        return _margin(_lq_block(A, B, C, D, X, dt), +1, scale)

    c = _smallest_passing(lambda c: _passes({"lq": check(Xs - c * E)}), 1e-14, _MAX_MOVE)
    return None if c is None else (Xs - c * E, check(Xs - c * E)[0])


def _upper_bound(AK, QK, E, dt):
    """``λmax(Y)`` bound for some ``Y ⪰ X₊``: ``Y = X_K + μE`` with ``A_KᵀY + YA_K + Q_K ≺ 0``
    (discrete ``A_KᵀYA_K − Y + Q_K ≺ 0``) and ``Y ≻ 0`` re-checked (then ``A_K`` is stable
    and ``x₀ᵀYx₀`` bounds the cost of ``u = Kx``, which is at least ``x₀ᵀX₊x₀``); NaN if none."""
    XK = _lyap(AK, QK, dt)
    aK = np.abs(AK)

    def checks(mu):
        Y = XK + mu * E
        aY = np.abs(Y)
        if dt:
            res, sc = AK.T @ Y @ AK - Y + QK, _fro(aK.T @ aY @ aK, aY, np.abs(QK))
        else:
            res, sc = AK.T @ Y + Y @ AK + QK, _fro(2 * aK.T @ aY, np.abs(QK))
        return {"Y": _margin(Y, +1, 0.0), "res": _margin(res, -1, sc)}

    mu = _smallest_passing(lambda mu: _passes(checks(mu)), 1e-14, 1.0)
    return math.nan if mu is None else float(np.linalg.norm(XK + mu * E)) * (1 + 1e-10)   # ‖·‖_F ≥ λmax


def _ncf_lower(As, Bs, Cs, D, dt, Xs, Zs, dirs):
    r"""Certified lower bound on γ_min from the solver's maximal LQ solutions.

    ``X = Xs − cE_X``, ``Z = Zs − cE_Z`` inside the LQ LMIs (so ``X ⪯ X₊``, ``Z ⪯ Z₊``);
    ``X + aI ⪰ 0``, ``Z + bI ⪰ 0`` (``a = b = 0`` unless ``X₊`` or ``Z₊`` is singular to the
    solver's accuracy; then ``‖Z₊‖ ≤ ‖Y_Z‖``, ``‖X₊‖ ≤ ‖Y_X‖`` are certified too), and
    ``λmax(X₊Z₊) ≥ λmax((X + aI)(Z + bI)) − a‖Z₊‖ − b‖X₊‖ − ab``, evaluated through the
    Cholesky factor of ``Z + bI`` with its rounding bounds. Returns ``(lower, X, Z, margins)``."""
    n, eps = As.shape[0], np.finfo(float).eps
    sides = [(As, Bs, Cs, D, Xs, dirs[0]), (As.T, Cs.T, Bs.T, D.T, Zs, dirs[1])]
    out = []
    for A, B, C, D_, M, (AK, QK, E) in sides:
        inside = _lq_inside(A, B, C, D_, dt, M, E)
        if inside is None:
            return math.nan, None, None, {}
        shift = _smallest_passing(lambda nu, M=inside[0]: _passes({"psd": _margin(M + nu * np.eye(n), +1, 0.0)}),
                                  1e-14 * np.linalg.norm(inside[0]), np.linalg.norm(inside[0]))
        if shift is None:
            return math.nan, None, None, {}
        Mn = inside[0] + shift * np.eye(n)
        shift_eff = shift + 2 * eps * np.linalg.norm(Mn) if shift else 0.0     # + rounding of M + νI
        out.append((inside[0], inside[1], Mn, shift_eff, lambda AK=AK, QK=QK, E=E: _upper_bound(AK, QK, E, dt)))
    (X, mx, Xn, a, yx), (Z, mz, Zn, b, yz) = out
    norm_z = yz() if a else 0.0          # ‖Z₊‖ is needed only when X was shifted, and ‖X₊‖ when Z was
    norm_x = yx() if b else 0.0
    if not (math.isfinite(norm_x) and math.isfinite(norm_z)):
        return math.nan, None, None, {}
    try:
        lam, err, dz = _eig_product(Xn, Zn)
    except np.linalg.LinAlgError:
        return math.nan, None, None, {}
    lam -= err + np.linalg.norm(Xn) * dz          # Weyl, as X + aI ⪰ 0: λmax(Xn^½ ΔZ Xn^½) ≤ ‖Xn‖‖ΔZ‖
    margins = {"X-LQ": mx, "Z-LQ": mz, "X+aI": _margin(Xn, +1, 0.0)[0], "Z+bI": _margin(Zn, +1, 0.0)[0]}
    return math.sqrt(1 + max(lam - a * norm_z - b * norm_x - a * b, 0.0)), X, Z, margins


def _ncf_upper(gp, dt, Xs, Zs, dirs):
    r"""Certified upper bound on γ_min: the synthesis certificate built from the solver's
    maximal LQ solutions moved outward, ``X⁺ = Xs + sE_X``, ``Z⁺ = Zs + sE_Z``, at
    ``γ_t² = 1 + λmax(X⁺Z⁺)`` (plus 100 times its rounding bound): ``P = γ_t X⁺/(γ_t² − 1)``,
    ``Q = Z⁺/γ_t`` with the gains of :func:`_fi_gain`, for the smallest ``s`` found that
    passes; then the smallest γ at which these fixed matrices pass. Returns
    ``(value, P, Q, K, Kd, margins)`` or None."""
    gd = _dual_plant(gp)
    EX, EZ = dirs[0][2], dirs[1][2]

    def build(s):
        Xp, Zp = Xs + s * EX, Zs + s * EZ
        try:
            lam0, err0, dz0 = _eig_product(Xp, Zp)
            gt = math.sqrt(1 + lam0 + 100 * (err0 + np.linalg.norm(Xp) * dz0))
            P, Q = _sym(gt / (gt * gt - 1) * Xp), _sym(Zp / gt)
            lam, err, dz = _eig_product(P, Q)
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
            return None
        K, Kd = _fi_gain(gp, dt, P, gt), _fi_gain(gd, dt, Q, gt)
        # λmax(PQ) < 1, i.e. [[P⁻¹, I], [I, Q⁻¹]] ≻ 0: with P ≻ 0 (checked below),
        # λmax(P^½ Q P^½) ≤ λmax(LᵀPL) + ‖P‖‖ΔQ‖
        coupling = (1 - lam, err + np.linalg.norm(P) * dz)
        if coupling[0] > coupling[1] and _passes(_ncf_checks(gp, gd, dt, P, Q, K, Kd, gt)):
            return gt, P, Q, K, Kd, coupling[0]
        return None

    s = _smallest_passing(lambda s: build(s) is not None, 1e-13, _MAX_MOVE)
    if s is None:
        return None
    gt, P, Q, K, Kd, coupling = build(s)
    gc = _bisect_gamma(lambda g: _passes(_ncf_checks(gp, gd, dt, P, Q, K, Kd, g)), gt)
    margins = {k: mg for k, (mg, _) in _ncf_checks(gp, gd, dt, P, Q, K, Kd, gc).items()}
    margins["coupling"] = coupling
    return gc, P, Q, K, Kd, margins


def gamma_min_lmi(Gs, *, solver: Literal["CLARABEL", "SCS"] = "CLARABEL", fallback: bool = True,
                  rtol: float = 1e-5) -> LmiCertificate:
    r"""Certified bracket ``lower ≤ γ_min ≤ value`` of the NCF robust stabilization of ``Gs``.

    .. math:: γ_{min} = \inf_K \left\| \begin{bmatrix} I \\ K \end{bmatrix}
              (I + G_s K)^{-1} \begin{bmatrix} I & G_s \end{bmatrix} \right\|_∞
              = 1/ε_{max}

    (Choi & Kim (1996) eq. (8)–(9)), with no Riccati equation inside: one SDP for
    the maximal solutions of the two LQ dissipation LMIs of ``Gs``; ``lower`` from
    matrices below them (Willems), ``value`` from H∞ synthesis-LMI certificates of
    the generalized plant :func:`ncf_generalized_plant` built from matrices above
    them (see :mod:`hinfopt.sdp`). Both are re-checked in numpy.

    Parameters
    ----------
    Gs : StateSpace or TransferFunction
        Shaped plant, stabilizable and detectable, at least one state,
        continuous or discrete; MIMO and ``D ≠ 0`` allowed.
    solver : {"CLARABEL", "SCS"}
        First solver; ``fallback`` tries the other when the first does not end ``optimal``.
    rtol : float
        Largest accepted bracket ``(value − lower)/lower`` for ``verified``. Default 1e-5.

    Returns
    -------
    LmiCertificate
        ``P``, ``Q``, ``F``, ``F_dual`` (upper bound) and ``X``, ``Z`` (lower bound)
        in the coordinates of the given realization; margins of the blocks ``"P"``,
        ``"Q"``, ``"control"``, ``"filter"``, ``"coupling"`` at ``value`` and
        ``"X-LQ"``, ``"Z-LQ"``, ``"X+aI"``, ``"Z+bI"`` of the lower bound.

    Examples
    --------
    >>> import control
    >>> Gs = control.tf([1.52 * 70 / 105, 1.52 * 70], [0.009, 1, 0])   # Choi & Kim eq. (20)
    >>> c = gamma_min_lmi(Gs)                  # Riccati: 1.40432015384 (DESIGN.md: 1.404320)
    >>> c.verified, c.lower <= 1.40432015384 <= c.value, c.value / c.lower - 1 < 1e-9
    (True, True, True)
    """
    t0 = time.perf_counter()
    solver, rtol = _check_solver(solver, rtol)
    G, A, B, C, D, n, dt = _dynamic(Gs, "Gs", "a static shaped plant needs no LMI (its controllers are "
                                    "static gains); pass a dynamic shaped plant with at least one state")
    check_stabilizable_detectable(G, "Gs")
    As, Bs, Cs, alpha, t = _rescale(A, B, C, dt)
    gp = ncf_generalized_plant(As, Bs, Cs, D)
    sym_n = ((n, n), True)
    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])

    def score(cand):          # an upper certificate, from an 'optimal' solve, with a lower bound
        return cand[3] is not None, cand[0] == "optimal", math.isfinite(cand[4][0])

    best = None
    for k, slv in enumerate(order):
        status, sol = _sdp(lambda X, Z: [_lq_block(As, Bs, Cs, D, X, dt), _lq_block(As.T, Cs.T, Bs.T, D.T, Z, dt)],
                           [sym_n, sym_n], [-np.eye(n), -np.eye(n)], slv, _LQ_TOL)
        cand = (status, slv, k + 1, None, (math.nan, None, None, {}))
        if sol is not None:
            Xs, Zs = (_sym(M) for M in sol)
            dirs = (_lq_direction(As, Bs, Cs, D, dt, Xs), _lq_direction(As.T, Cs.T, Bs.T, D.T, dt, Zs))
            if None not in dirs:
                cand = (status, slv, k + 1, _ncf_upper(gp, dt, Xs, Zs, dirs),
                        _ncf_lower(As, Bs, Cs, D, dt, Xs, Zs, dirs))
        if best is None or score(cand) > score(best):
            best = cand
        if all(score(cand)):
            break
    status, slv, iterations, up, (lower, X, Z, lmarg) = best
    Xu = None if X is None else _to_user(X, alpha, t)
    Zu = None if Z is None else Z * np.outer(t, t) * alpha
    elapsed = time.perf_counter() - t0
    if up is None:
        nanm = np.full((n, n), np.nan)
        return LmiCertificate("gamma_min", math.inf, lower, False, status, slv,
                              f"no certificate: solver status {status!r}; no synthesis certificate built from "
                              "its LQ solutions passed the numpy re-check", nanm, nanm, None, lmarg,
                              solve_time=elapsed, dt=dt, iterations=iterations, X=Xu, Z=Zu)
    value, P, Q, K, Kd, margins = up
    margins.update(lmarg)
    reason = _bracket_reason(status, value, lower, rtol, "the LQ lower bound")
    # P is a quadratic form of the state; Q one of the adjoint state, which scales with t (not
    # 1/t) and, as the adjoint's input matrices C1ᵀ, C2ᵀ carry no 1/α, with α (F_dual too)
    Fu = np.hstack([K[:, :n] / t[None, :], K[:, n:]])
    Fd = np.hstack([alpha * Kd[:, :n] * t[None, :], Kd[:, n:]])
    return LmiCertificate("gamma_min", value, lower, reason == "", status, slv, reason,
                          _to_user(P, alpha, t), Q * np.outer(t, t) * alpha, Fu, margins,
                          solve_time=elapsed, dt=dt, iterations=iterations, X=Xu, Z=Zu, F_dual=Fd)
