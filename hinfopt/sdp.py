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
2. The SDP is solved with the strict inequalities written as ``⪯ −δI``
   (``δ`` is the ``delta`` argument, absolute, on the rescaled data, whose
   matrices have norm of order one); every LMI matrix is symmetrized
   explicitly before it is constrained.
3. With the solver's matrices fixed, numpy bisects on γ alone for the smallest
   γ at which every LMI block passes an eigenvalue check with a safety margin
   (:data:`CHECK_ULPS` units of roundoff of the block). The LMIs are monotone
   in γ, so that γ — the certificate's ``value`` — is a rigorous upper bound:
   the matrices themselves prove it.

:func:`hinf_norm_lmi` minimizes γ first (that solve often ends
``optimal_inaccurate``: at the optimum the LMI is singular) and then solves
max-margin SDPs at fixed levels ``γ_t = lower·(1 + η)`` (η = 1e-6 first; on
failure 1e-4, 1e-3, then tighter again), each
in coordinates ``x̃ = Lᵀx`` where the last certified ``P = LLᵀ`` becomes ``I``
(so the margin is not dwarfed by the spread of P's eigenvalues). The re-check
runs in those coordinates; the rounding of the similarity transform is bounded
from its residuals and added to the threshold, so the certificate holds for the
exact system. Its ``lower`` is the largest ``σ̄(G(jω))`` found on a refined
frequency grid (a true gain, so a lower bound on the norm), and ``verified``
also requires ``value ≤ lower·(1 + rtol)``: a valid but loose bound is not a pass.

The margins reported per block are the smallest eigenvalues of the matrices
that must be positive definite (``P``, ``S − P``) and minus the largest
eigenvalues of those that must be negative definite, at γ = ``value``.

Bounded real lemma (Boyd et al. 1994, sec. 2.7.3; Gahinet & Apkarian 1994 eq. (3.1))
    ``‖G‖∞ < γ`` iff some ``P ≻ 0`` gives (continuous, ``G = (A, B, C, D)``)

    .. math::
        \begin{bmatrix} A^T P + P A & P B & C^T \\ B^T P & -γ I & D^T \\
        C & D & -γ I \end{bmatrix} \prec 0 ,

    and in discrete time ``[[AᵀPA − P, AᵀPB, Cᵀ], [BᵀPA, BᵀPB − γI, Dᵀ], [C, D, −γI]] ≺ 0``.

NCF robust stabilization as an H∞ synthesis problem
    For the shaped plant ``Gs = (A, B, C, D)`` the four-block problem of Choi &
    Kim (1996) eq. (8)–(9) has the generalized plant (:func:`ncf_generalized_plant`)
    ``w = [w1; w2]`` (output and input disturbance), ``z = [y; u]``,
    ``y = Gs (u + w2) + w1`` measured; ``γ_min = inf_K ‖T_zw‖∞``.
    Gahinet & Apkarian (1994) Thm. 4.3 (continuous) / 5.3 (discrete): a
    controller with ``‖T_zw‖∞ < γ`` exists iff symmetric ``R, S`` satisfy

    .. math::
        \begin{bmatrix} N_R & 0 \\ 0 & I \end{bmatrix}^T
        \begin{bmatrix} A R + R A^T & R C_1^T & B_1 \\ C_1 R & -γ I & D_{11} \\
        B_1^T & D_{11}^T & -γ I \end{bmatrix}
        \begin{bmatrix} N_R & 0 \\ 0 & I \end{bmatrix} \prec 0, \quad
        \begin{bmatrix} N_S & 0 \\ 0 & I \end{bmatrix}^T
        \begin{bmatrix} A^T S + S A & S B_1 & C_1^T \\ B_1^T S & -γ I & D_{11}^T \\
        C_1 & D_{11} & -γ I \end{bmatrix}
        \begin{bmatrix} N_S & 0 \\ 0 & I \end{bmatrix} \prec 0, \quad
        \begin{bmatrix} R & I \\ I & S \end{bmatrix} \succeq 0,

    ``N_R`` a basis of ``ker [B_2ᵀ, D_12ᵀ]``, ``N_S`` of ``ker [C_2, D_21]``.

    The infimum is *not attained*: for plants with an integrator (the paper's)
    ``R`` grows without bound as γ → γ_min, which makes minimizing γ over
    (R, S) end ``optimal_inaccurate`` or 1e-4 off. :func:`gamma_min_lmi`
    therefore (a) solves the projection LMIs with ``R, S ⪯ ρI`` (Gahinet–Apkarian
    witness, ρ adaptive) and then (b) refines in the change of variables
    ``P = R⁻¹`` (bounded, it tends to a singular matrix instead), where the
    first LMI is replaced by the equivalent full-information form (elimination
    lemma, Gahinet & Apkarian 1994 sec. 3): for a gain ``u = F x + E w``,

    .. math::
        \begin{bmatrix} A_F^T P + P A_F & P B_E & C_F^T \\ B_E^T P & -γ I & D_E^T \\
        C_F & D_E & -γ I \end{bmatrix} \prec 0,\quad A_F = A + B_2 F,\;
        B_E = B_1 + B_2 E,\; C_F = C_1 + D_{12} F,\; D_E = D_{11} + D_{12} E,
        \qquad P \succ 0,\; S - P \succ 0,

    alternating an SDP in ``(P, S, γ)`` for fixed ``(F, E)`` with one in
    ``(F, E, γ)`` for fixed ``P``. When the unbounded variable is S instead
    (this depends on the realization), the same refinement runs on the adjoint
    generalized plant, where S plays the role of R. Each (P, S) step is a
    complete certificate: by the elimination lemma it implies the projection
    LMIs with ``R = P⁻¹``, and ``S − P ≻ 0, P ≻ 0`` is ``[[R, I], [I, S]] ≻ 0``.
    If only ``optimal_inaccurate`` steps certified, one max-margin SDP at a
    fixed level just above that value is tried (still not a pass unless
    ``optimal``). The discrete case uses the same steps with the discrete forms
    (the full-information one written as the 4×4 block
    ``[[P, P A_F, P B_E, 0], [·, P, 0, C_Fᵀ], [·, ·, γI, D_Eᵀ], [·, ·, ·, γI]] ≻ 0``,
    linear in P and in (F, E) separately).

    Lower bound: γ_min has no reliable floating-point dual certificate here
    (the dual SDP has no strictly feasible point because the primal optimum is
    at infinity; a repaired Clarabel dual for the paper's plant came out
    *above* the Riccati γ_min, off by roundoff × ‖R‖), so the certificate's
    ``lower`` is NaN. ``verified`` therefore certifies ``value ≥ γ_min`` (an
    upper bound, from matrices re-checked in numpy); its tightness is checked
    by :func:`hinfopt.verify` against the Riccati witness.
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

_STAGE1_RHO = (1e4, 1e2, 1e6)      # bounds tried for R, S in the projection LMIs
_STAGE2_ETA = (1e-6, 1e-4, 1e-3, 1e-5, 1e-6)   # stage-2 levels (relative): tight first, back off, retighten
_P_BOUND = 10.0                    # stage 2: P ⪯ 10·I in coordinates where the last P is I
_COUPLING_STRICT = 100.0          # P ⪰ 100δ, S − P ⪰ 100δ: above the solver's feasibility tolerance,
                                   # since these blocks cannot be repaired by raising γ in the re-check
_MAX_REFINE = 8                    # alternations (F | P, S) in gamma_min_lmi
_REFINE_RTOL = 1e-7                # stop when a (P, S) step improves γ by less


@dataclass(frozen=True, repr=False, eq=False)
class LmiCertificate:
    """An LMI certificate of an upper bound on a γ, re-checked in numpy.

    Attributes
    ----------
    quantity : str
        ``"hinf_norm"`` (bounded real lemma) or ``"gamma_min"`` (NCF synthesis LMIs).
    value : float
        Certified upper bound: the smallest γ at which the returned matrices
        pass the numpy re-check (``inf`` when they do not pass at any γ).
    lower : float
        A lower bound on the true quantity (NaN when unavailable; see module notes).
    verified : bool
        ``status == "optimal"`` and the numpy re-check passed; for ``hinf_norm``
        also ``lower <= value <= lower·(1 + rtol)``. For ``gamma_min`` it certifies
        ``value ≥ γ_min`` (an upper bound); its tightness is checked by
        :func:`hinfopt.verify` against the Riccati witness.
    status : str
        cvxpy status of the solve whose matrices form the certificate.
    solver : str
        Solver that produced them.
    reason : str
        Why ``verified`` is False (empty when True).
    P : ndarray
        Lyapunov matrix, in the coordinates of the realization that was passed.
        For ``gamma_min`` it is ``R⁻¹`` of the Gahinet–Apkarian LMIs.
    S : ndarray or None
        Filter-side matrix of ``gamma_min`` (None for ``hinf_norm``).
    F : ndarray or None
        ``gamma_min``: full-information gain ``[F, E]`` (``u = F x + E w``) of the
        control-side certificate (of the adjoint plant when ``transposed``).
    margins : Mapping[str, float]
        Smallest eigenvalue margin of each block at ``value`` (positive = pass).
    gamma_solver : float
        The optimal γ the solver reported for that solve.
    solve_time : float
        Wall time of the whole certification in seconds.
    delta : float
        The strictness δ used (``⪯ −δI``), on the rescaled data.
    dt : float
        0 (continuous) or the sample time.
    iterations : int
        Number of SDPs solved.
    transposed : bool
        ``gamma_min`` only: the certificate is for the transposed plant ``Gsᵀ``
        (same γ_min; chosen when the projection LMIs' unbounded variable is S).
    """

    quantity: str
    value: float
    lower: float
    verified: bool
    status: str
    solver: str
    reason: str
    P: np.ndarray
    S: np.ndarray | None
    F: np.ndarray | None
    margins: Mapping[str, float] = field(default_factory=dict)
    gamma_solver: float = math.nan
    solve_time: float = 0.0
    delta: float = 0.0
    dt: float = 0.0
    iterations: int = 0
    transposed: bool = False

    def __repr__(self) -> str:
        marg = ", ".join(f"{k}={v:.3g}" for k, v in self.margins.items())
        tail = "" if self.verified else f", reason={self.reason!r}"
        return (f"LmiCertificate({self.quantity}: value={self.value:.10g}, lower={self.lower:.10g}, "
                f"verified={self.verified}, status={self.status!r}, solver={self.solver}, "
                f"time={1e3 * self.solve_time:.1f} ms, margins[{marg}]{tail})")


# ----------------------------------------------------------------------------------------
# small helpers


def _sym(M):
    return (M + M.T) / 2


def _check_options(delta, solver) -> tuple[float, str]:
    if isinstance(delta, bool) or not isinstance(delta, (int, float, np.floating)):
        raise TypeError(f"delta must be a real number, got {type(delta).__name__} {delta!r}")
    delta = float(delta)
    if not (math.isfinite(delta) and 0 < delta < 1e-2):
        raise ValueError(f"delta={delta!r} must be a small positive strictness margin, 0 < delta < 1e-2 "
                         "(default 1e-8)")
    if not isinstance(solver, str) or solver.upper() not in SOLVERS:
        raise ValueError(f"solver={solver!r} is not supported; choose one of {SOLVERS}")
    return delta, solver.upper()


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


def _solve(prob: cp.Problem, solver: str) -> str:
    try:
        if solver == "SCS":
            prob.solve(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=5_000)
        else:
            prob.solve(solver="CLARABEL")
    except cp.error.SolverError as exc:  # reported as a status, never hidden
        return f"solver_error: {exc}"
    return str(prob.status)


# ----------------------------------------------------------------------------------------
# bounded real lemma


def _brl_numpy(A, B, C, D, P, g, dt):
    """The BRL matrix and the size of the products it is formed from (for the
    rounding threshold of :func:`_margin`)."""
    m, p = B.shape[1], C.shape[0]
    aA, aB, aP = np.abs(A), np.abs(B), np.abs(P)
    if dt:
        top = np.hstack([A.T @ P @ A - P, A.T @ P @ B])
        mid = np.hstack([B.T @ P @ A, B.T @ P @ B - g * np.eye(m)])
        M = np.block([[np.vstack([top, mid]), np.vstack([C.T, D.T])],
                      [np.hstack([C, D]), -g * np.eye(p)]])
        scale = _fro(aA.T @ aP @ aA, aP, 2 * aA.T @ aP @ aB, aB.T @ aP @ aB)
    else:
        M = np.block([[A.T @ P + P @ A, P @ B, C.T],
                      [B.T @ P, -g * np.eye(m), D.T],
                      [C, D, -g * np.eye(p)]])
        scale = _fro(2 * aA.T @ aP, 2 * aP @ aB)
    return M, scale


def _brl_cvx(A, B, C, D, P, g, dt):
    m, p = B.shape[1], C.shape[0]
    if dt:
        M = cp.bmat([[A.T @ P @ A - P, A.T @ P @ B, C.T],
                     [B.T @ P @ A, B.T @ P @ B - g * np.eye(m), D.T],
                     [C, D, -g * np.eye(p)]])
    else:
        M = cp.bmat([[A.T @ P + P @ A, P @ B, C.T],
                     [B.T @ P, -g * np.eye(m), D.T],
                     [C, D, -g * np.eye(p)]])
    return _sym(M)


def _brl_blocks(A, B, C, D, P, gam, dt, n, pert=(0.0, 0.0, 0.0)):
    """Margins and thresholds of the BRL blocks; ``pert = (δA, δB, δC)`` bounds the
    difference between ``(A, B, C)`` and the exact system they were computed from,
    and its effect on the LMI is added to the threshold."""
    Mn, sc = _brl_numpy(A, B, C, D, P, gam, dt)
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


def _brl_checker(A, B, C, D, P, dt, n, pert):
    def ok(gam):
        return all(mg > thr for mg, thr in _brl_blocks(A, B, C, D, P, gam, dt, n, pert).values())
    return ok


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


def _sigma(A, B, C, D, s):
    return float(np.linalg.norm(freqresp(A, B, C, D, s)[0], 2))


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
    vals = [_sigma(A, B, C, D, point(w)) if not (w == 0.0 and not dt and np.any(ev == 0)) else 0.0
            for w in grid]
    k = int(np.argmax(vals))
    best, w0 = vals[k], grid[k]
    if w0 > 0:
        res = sopt.minimize_scalar(lambda lw: -_sigma(A, B, C, D, point(math.exp(lw))),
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
    delta, solver = _check_options(delta, solver)
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not 0 < rtol < 1:
        raise ValueError(f"rtol={rtol!r} must be a number in (0, 1), e.g. 1e-5")
    G = as_statespace(sys, "sys")
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    if n == 0:
        raise ValueError("sys has no states: its H∞ norm is the largest singular value of D, "
                         "np.linalg.norm(D, 2); the bounded real lemma needs at least one state")
    dt = float(G.dt)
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

    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    iterations = 0
    best = None
    for slv in order:
        # stage 1: minimize γ (its status is only advisory: near the optimum the LMI is
        # singular, so interior-point solvers often end 'optimal_inaccurate')
        P = cp.Variable((n, n), symmetric=True)
        g = cp.Variable()
        M = _brl_cvx(As, Bs, Cs, Ds, P, g, dt)
        prob = cp.Problem(cp.Minimize(g), [M << -delta * np.eye(M.shape[0]), P >> delta * np.eye(n)])
        status1 = _solve(prob, slv)
        iterations += 1
        g1 = float(g.value) if g.value is not None else math.nan
        # stage 2: at a fixed level just above max(stage-1 γ, grid gain), find the P with
        # the largest eigenvalue margin (a well-posed, strictly feasible SDP)
        # levels just above the grid gain (a rigorous lower bound); if the grid missed the
        # peak these are infeasible, and the levels above the stage-1 optimum are tried next
        bases = [lower / c] + ([g1] if math.isfinite(g1) and g1 > lower / c * (1 + 1e-3) else [])
        L = _chol_or_eye(P.value, n)
        for base, eta in ((b, e) for b in bases for e in _STAGE2_ETA):
            if best is not None and best[2] == "optimal" and (base > bases[0] or best[1] <= base * (1 + eta)):
                continue       # a tighter certificate is already in hand
            An, Bn, Cn, pert = _similarity(As, Bs, Cs, L)
            gt = base * (1 + eta)
            P2 = cp.Variable((n, n), symmetric=True)
            sm = cp.Variable()
            M2 = _brl_cvx(An, Bn, Cn, Ds, P2, gt, dt)
            prob2 = cp.Problem(cp.Maximize(sm), [M2 << -sm * np.eye(M2.shape[0]), P2 >> sm * np.eye(n),
                                                 P2 << _P_BOUND * np.eye(n), sm <= 1.0])
            st2 = _solve(prob2, slv)
            iterations += 1
            if P2.value is None or sm.value is None or sm.value <= 0:
                continue
            Pv = _sym(np.asarray(P2.value, float))
            gcert = _bisect_gamma(_brl_checker(An, Bn, Cn, Ds, Pv, dt, n, pert), gt)
            if math.isfinite(gcert) and (best is None or (st2 == "optimal" and gcert < best[1])
                                         or best[2] != "optimal"):
                best = (Pv, gcert, st2, slv, g1, status1, An, Bn, Cn, pert, L)
                # recondition on the certified P for the next, tighter level
                L = _chol_or_eye(L @ Pv @ L.T, n)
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
    reason = ""
    if status != "optimal":
        reason = f"solver status {status!r} is not 'optimal'"
    elif value < lower * (1 - 1e-12):
        reason = (f"inconsistent: certified bound {value:.12g} is below the gain {lower:.12g} found on a "
                  "frequency grid (numerical failure)")
    elif value > lower * (1 + rtol):
        reason = (f"certificate valid but loose: bound {value:.10g} vs gain {lower:.10g} found on a frequency "
                  f"grid, bracket {(value - lower) / lower:.1e} > rtol={rtol:g}")
    return LmiCertificate("hinf_norm", value, lower, reason == "", status, slv, reason,
                          _to_user(c * _sym(L @ Pv @ L.T), alpha, t),
                          None, None, margins, c * g1, time.perf_counter() - t0, delta, dt, iterations)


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


def _ga_blocks(gp, dt, R, S, g, bmat):
    """Gahinet–Apkarian projection LMIs (1994, Thm. 4.3 / 5.3), both ``≺ 0``."""
    A, B1, B2, C1, D11, D12, C2, D21 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12", "C2", "D21"))
    nz, nw = C1.shape[0], B1.shape[1]
    NR = sla.null_space(np.hstack([B2.T, D12.T]))
    NS = sla.null_space(np.hstack([C2, D21]))
    Iz, Iw = np.eye(nz), np.eye(nw)
    if dt:
        TR = bmat([[A @ R @ A.T - R, A @ R @ C1.T], [C1 @ R @ A.T, C1 @ R @ C1.T - g * Iz]])
        TS = bmat([[A.T @ S @ A - S, A.T @ S @ B1], [B1.T @ S @ A, B1.T @ S @ B1 - g * Iw]])
    else:
        TR = bmat([[A @ R + R @ A.T, R @ C1.T], [C1 @ R, -g * Iz]])
        TS = bmat([[A.T @ S + S @ A, S @ B1], [B1.T @ S, -g * Iw]])
    ER = np.vstack([B1, D11])
    ES = np.vstack([C1.T, D11.T])
    M1 = bmat([[NR.T @ TR @ NR, NR.T @ ER], [ER.T @ NR, -g * Iw]])
    M2 = bmat([[NS.T @ TS @ NS, NS.T @ ES], [ES.T @ NS, -g * Iz]])
    return M1, M2


def _sf_block(gp, dt, P, K, g, bmat):
    """Full-information bounded real lemma, ``u = K [x; w] = F x + E w``:
    ``A_F = A + B2 F``, ``B_E = B1 + B2 E``, ``C_F = C1 + D12 F``, ``D_E = D11 + D12 E``.
    Continuous: the ``≺ 0`` BRL; discrete: the 4×4 ``≻ 0`` form, returned negated
    (so both are ``≺ 0``). Affine in P for fixed K and in K for fixed P. By the
    elimination lemma it is feasible for some K iff the projection LMI in
    ``R = P⁻¹`` is (the ``E`` term matters when ``D11 ≠ 0``: a state feedback
    alone could not reduce the feedthrough ``D11``)."""
    A, B1, B2, C1, D11, D12 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12"))
    n, nz, nw = A.shape[0], C1.shape[0], B1.shape[1]
    F, E = K[:, :n], K[:, n:]
    PA = P @ A + P @ B2 @ F          # P A_F, written so that it is affine in K or in P
    PB = P @ B1 + P @ B2 @ E         # P B_E
    CF = C1 + D12 @ F
    DE = D11 + D12 @ E
    if dt:
        M = bmat([[P, PA, PB, np.zeros((n, nz))],
                  [PA.T, P, np.zeros((n, nw)), CF.T],
                  [PB.T, np.zeros((nw, n)), g * np.eye(nw), DE.T],
                  [np.zeros((nz, n)), CF, DE, g * np.eye(nz)]])
        return -M
    return bmat([[PA + PA.T, PB, CF.T],
                 [PB.T, -g * np.eye(nw), DE.T],
                 [CF, DE, -g * np.eye(nz)]])


def _np_bmat(rows):
    return np.block([[np.asarray(b, float) for b in row] for row in rows])


def _ncf_checks(gp, dt, P, S, F, g):
    """Numpy margins and thresholds of the four blocks of the (F, P, S) certificate."""
    A, B1, B2 = gp["A"], gp["B1"], gp["B2"]
    n = A.shape[0]
    aA, aP, aS = np.abs(A), np.abs(P), np.abs(S)
    aAF = aA + np.abs(B2) @ np.abs(F[:, :n])
    aB1 = np.abs(B1) + np.abs(B2) @ np.abs(F[:, n:])
    Msf = _sf_block(gp, dt, P, F, g, _np_bmat)
    M2 = _ga_blocks(gp, dt, np.zeros_like(S), S, g, _np_bmat)[1]
    if dt:
        sc_sf = _fro(2 * aP @ aAF, aP, aP @ aB1)
        sc_f = _fro(aA.T @ aS @ aA, aS, 2 * aA.T @ aS @ np.abs(B1), np.abs(B1).T @ aS @ np.abs(B1))
    else:
        sc_sf = _fro(2 * aP @ aAF, aP @ aB1)
        sc_f = _fro(2 * aA.T @ aS, 2 * aS @ np.abs(B1))
    return {"P": _margin(P, +1, 0.0), "S-P": _margin(S - P, +1, _fro(S, P)),
            "control": _margin(Msf, -1, sc_sf), "filter": _margin(M2, -1, sc_f)}


def gamma_min_lmi(Gs, *, delta: float = 1e-9, solver: Literal["CLARABEL", "SCS"] = "CLARABEL",
                  fallback: bool = True) -> LmiCertificate:
    r"""Certified upper bound on γ_min of the NCF robust stabilization of ``Gs``.

    .. math:: γ_{min} = \inf_K \left\| \begin{bmatrix} I \\ K \end{bmatrix}
              (I + G_s K)^{-1} \begin{bmatrix} I & G_s \end{bmatrix} \right\|_∞
              = 1/ε_{max}

    (Choi & Kim (1996) eq. (8)–(9)) computed by H∞ *synthesis* LMIs on the
    generalized plant :func:`ncf_generalized_plant` — no Riccati equation:
    the Gahinet–Apkarian projection LMIs with ``R, S ⪯ ρI`` first, then the
    alternating refinement in ``P = R⁻¹`` described in :mod:`hinfopt.sdp`.
    ``value`` is the smallest γ at which the final ``(F, P, S)`` pass the
    numpy re-check; ``lower`` is NaN (no reliable dual bound, see module notes).

    Parameters
    ----------
    Gs : StateSpace or TransferFunction
        Shaped plant, stabilizable and detectable, at least one state,
        continuous or discrete; MIMO and ``D ≠ 0`` allowed.
    delta : float
        Strictness ``⪯ −δI`` on the rescaled data. Default 1e-9.
    solver : {"CLARABEL", "SCS"}
        First solver; ``fallback`` tries the other when the first does not end ``optimal``.

    Returns
    -------
    LmiCertificate
        ``P`` (= R⁻¹), ``S``, ``F`` in the coordinates of the given realization;
        margins of blocks ``"P"``, ``"S-P"``, ``"control"`` (state-feedback BRL),
        ``"filter"`` (projected filter LMI).

    Examples
    --------
    >>> import control
    >>> Gs = control.tf([1.52 * 70 / 105, 1.52 * 70], [0.009, 1, 0])   # Choi & Kim eq. (20)
    >>> c = gamma_min_lmi(Gs)                  # Riccati: 1.404320 (DESIGN.md)
    >>> c.verified, abs(c.value / 1.4043201538 - 1) < 1e-5
    (True, True)
    """
    t0 = time.perf_counter()
    delta, solver = _check_options(delta, solver)
    G = as_statespace(Gs, "Gs")
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    if n == 0:
        raise ValueError("Gs has no states: a static shaped plant needs no LMI (its controllers are "
                         "static gains); pass a dynamic shaped plant with at least one state")
    dt = float(G.dt)
    check_stabilizable_detectable(G, "Gs")
    As, Bs, Cs, alpha, t = _rescale(A, B, C, dt)
    gp = ncf_generalized_plant(As, Bs, Cs, D)
    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    best, iterations, last_status, slv, dual, best_dual = None, 0, "not run", order[0], False, False
    for slv in order:
        R0, S0, last_status, its = _stage1(gp, dt, delta, slv)
        iterations += its
        if R0 is None:
            continue
        # refine on the side whose variable is unbounded: R (P = R⁻¹ with a state feedback)
        # or S (the dual generalized plant, where S plays the role of R)
        dual = bool(np.linalg.norm(S0, 2) > np.linalg.norm(R0, 2))
        g_ref = _dual_plant(gp) if dual else gp
        try:
            P0 = np.linalg.inv(S0 if dual else R0)
        except np.linalg.LinAlgError:
            continue
        cand, last_status, its = _refine(g_ref, dt, delta, slv, _sym(P0))
        iterations += its
        # keep an optimal certificate over an inaccurate one, else the smaller value
        if cand is not None and (best is None or (cand[1] == "optimal") > (best[1] == "optimal")
                                 or ((cand[1] == "optimal") == (best[1] == "optimal") and cand[0] < best[0])):
            best, best_dual = cand, dual
        if best is not None and best[1] == "optimal":
            break
    dual = best_dual if best is not None else dual
    elapsed = time.perf_counter() - t0
    if best is None:
        nanm = np.full((n, n), np.nan)
        return LmiCertificate("gamma_min", math.inf, math.nan, False, last_status, slv,
                              f"no certificate: last solver status {last_status!r}; no (F, P, S) passed "
                              "the numpy re-check", nanm, nanm, None, {}, math.nan, elapsed,
                              delta, dt, iterations, dual)
    gc, st, slv, P_new, S_new, F_cur, g_new = best
    g_ref = _dual_plant(gp) if dual else gp
    margins = {k: mg for k, (mg, _) in _ncf_checks(g_ref, dt, P_new, S_new, F_cur, gc).items()}
    reason = "" if st == "optimal" else f"solver status {st!r} is not 'optimal'"
    if dual:   # P, S are quadratic forms of the dual (adjoint) state: back with t, not 1/t
        Pu, Su = P_new * np.outer(t, t) * alpha, S_new * np.outer(t, t) * alpha
        Fu = np.hstack([F_cur[:, :n] * t[None, :], F_cur[:, n:]])
    else:
        Pu, Su = _to_user(P_new, alpha, t), _to_user(S_new, alpha, t)
        Fu = np.hstack([F_cur[:, :n] / t[None, :], F_cur[:, n:]])
    return LmiCertificate("gamma_min", gc, math.nan, reason == "", st, slv, reason, Pu, Su, Fu,
                          margins, g_new, elapsed, delta, dt, iterations, dual)


def _dual_plant(gp: dict) -> dict:
    """Adjoint generalized plant ``(Aᵀ, C1ᵀ, C2ᵀ; B1ᵀ, D11ᵀ, D21ᵀ; B2ᵀ, D12ᵀ)``: the same
    optimal γ (transposing every closed loop keeps its H∞ norm); its control-side LMI is
    the original's filter-side one, so the refinement in ``P = R⁻¹`` handles an unbounded S."""
    return {"A": gp["A"].T, "B1": gp["C1"].T, "B2": gp["C2"].T, "C1": gp["B1"].T,
            "D11": gp["D11"].T, "D12": gp["D21"].T, "C2": gp["B2"].T, "D21": gp["D12"].T,
            "D22": gp["D22"].T}


def _stage1(gp, dt, delta, slv):
    """Gahinet–Apkarian projection LMIs with ``R, S ⪯ ρI`` (ρ tried in ``_STAGE1_RHO``)."""
    n = gp["A"].shape[0]
    its, status = 0, "not run"
    fallback = (None, None, status)
    for rho in _STAGE1_RHO:
        R = cp.Variable((n, n), symmetric=True)
        S = cp.Variable((n, n), symmetric=True)
        g = cp.Variable()
        M1, M2 = _ga_blocks(gp, dt, R, S, g, cp.bmat)
        cons = [_sym(M1) << -delta * np.eye(M1.shape[0]), _sym(M2) << -delta * np.eye(M2.shape[0]),
                cp.bmat([[R, np.eye(n)], [np.eye(n), S]]) >> delta * np.eye(2 * n),
                R << rho * np.eye(n), S << rho * np.eye(n)]
        status = _solve(cp.Problem(cp.Minimize(g), cons), slv)
        its += 1
        if R.value is not None and status in ("optimal", "optimal_inaccurate"):
            out = (_sym(np.asarray(R.value, float)), _sym(np.asarray(S.value, float)), status)
            if status == "optimal":
                return (*out, its)
            fallback = out
    return (*fallback, its)


def _refine(gp, dt, delta, slv, P_cur):
    """Alternate (F | P fixed) and (P, S | F fixed); each (P, S) step is a certificate."""
    n, m, nw = gp["A"].shape[0], gp["B2"].shape[1], gp["B1"].shape[1]
    best, last_status, iterations, prev = None, "not run", 0, math.inf
    for _ in range(_MAX_REFINE):
        Fv = cp.Variable((m, n + nw))
        gF = cp.Variable()
        Msf = _sf_block(gp, dt, P_cur, Fv, gF, cp.bmat)
        stF = _solve(cp.Problem(cp.Minimize(gF), [_sym(Msf) << -delta * np.eye(Msf.shape[0])]), slv)
        iterations += 1
        if Fv.value is None:
            last_status = stF
            break
        F_cur = np.asarray(Fv.value, float)
        Pv = cp.Variable((n, n), symmetric=True)
        Sv = cp.Variable((n, n), symmetric=True)
        g = cp.Variable()
        Msf = _sf_block(gp, dt, Pv, F_cur, g, cp.bmat)
        _, M2 = _ga_blocks(gp, dt, np.zeros((n, n)), Sv, g, cp.bmat)
        cons = [_sym(Msf) << -delta * np.eye(Msf.shape[0]), _sym(M2) << -delta * np.eye(M2.shape[0]),
                Pv >> _COUPLING_STRICT * delta * np.eye(n), Sv - Pv >> _COUPLING_STRICT * delta * np.eye(n)]
        st = _solve(cp.Problem(cp.Minimize(g), cons), slv)
        iterations += 1
        last_status = st
        if Pv.value is None or g.value is None:
            break
        P_new, S_new, g_new = _sym(np.asarray(Pv.value, float)), _sym(np.asarray(Sv.value, float)), float(g.value)

        def ok(gam, P_new=P_new, S_new=S_new, F_cur=F_cur):
            return all(mg > thr for mg, thr in _ncf_checks(gp, dt, P_new, S_new, F_cur, gam).values())

        gc = _bisect_gamma(ok, g_new)
        if math.isfinite(gc) and (best is None or (st == "optimal" and (best[1] != "optimal" or gc < best[0]))):
            best = (gc, st, slv, P_new, S_new, F_cur, g_new)
        P_cur = P_new
        if g_new > prev * (1 - _REFINE_RTOL):
            break
        prev = g_new
    if best is not None and best[1] != "optimal":
        # only 'optimal_inaccurate' solves certified: polish at fixed levels just above that
        # value with a max-margin SDP (strictly feasible, well posed), K fixed
        gc0, _, _, P_b, S_b, K_b, _ = best
        rho = 10 * max(np.linalg.norm(P_b, 2), np.linalg.norm(S_b, 2))
        for eta in (1e-7, 1e-6, 1e-5):
            gt = gc0 * (1 + eta)
            Pv = cp.Variable((n, n), symmetric=True)
            Sv = cp.Variable((n, n), symmetric=True)
            sm = cp.Variable()
            Msf = _sf_block(gp, dt, Pv, K_b, gt, cp.bmat)
            _, M2 = _ga_blocks(gp, dt, np.zeros((n, n)), Sv, gt, cp.bmat)
            cons = [_sym(Msf) << -sm * np.eye(Msf.shape[0]), _sym(M2) << -sm * np.eye(M2.shape[0]),
                    Pv >> sm * np.eye(n), Sv - Pv >> sm * np.eye(n), Sv << rho * np.eye(n), sm <= 1.0]
            st = _solve(cp.Problem(cp.Maximize(sm), cons), slv)
            iterations += 1
            if st != "optimal" or Pv.value is None or sm.value is None or sm.value <= 0:
                continue
            P_new, S_new = _sym(np.asarray(Pv.value, float)), _sym(np.asarray(Sv.value, float))
            gc = _bisect_gamma(lambda gam: all(mg > thr for mg, thr in
                                               _ncf_checks(gp, dt, P_new, S_new, K_b, gam).values()), gt)
            if math.isfinite(gc):
                best = (gc, st, slv, P_new, S_new, K_b, gt)
                last_status = st
                break
    return best, last_status, iterations
