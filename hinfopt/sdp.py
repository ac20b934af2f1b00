r"""LMI certificates: the bounded real lemma and the NCF H∞ synthesis LMIs.

This is the second witness next to the Riccati formulas of :mod:`hinfopt.ncf`
and :mod:`hinfopt.synthesis`: semidefinite programs solved with cvxpy
(Clarabel first, SCS as the documented fallback) whose *returned matrices* are
re-checked in numpy. A certificate is ``verified`` only when the solver status
is ``optimal`` **and** that re-check passes; ``optimal_inaccurate`` never is.

How a certified number is produced
----------------------------------
1. The realization is rescaled exactly: a power-of-two frequency scaling
   ``s → α s`` (continuous time; H∞ norms and γ_min do not change) and a
   power-of-two diagonal state balancing (:func:`hinfopt.ncf.balance`), so the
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
    first LMI is replaced by the equivalent state-feedback form (elimination
    lemma, Gahinet & Apkarian 1994 sec. 3): for a gain ``F``,

    .. math::
        \begin{bmatrix} A_F^T P + P A_F & P B_1 & C_F^T \\ B_1^T P & -γ I & D_{11}^T \\
        C_F & D_{11} & -γ I \end{bmatrix} \prec 0,\quad A_F = A + B_2 F,\;
        C_F = C_1 + D_{12} F, \qquad P \succ 0,\; S - P \succ 0,

    alternating an SDP in ``(P, S, γ)`` for fixed ``F`` with one in ``(F, γ)``
    for fixed ``P``. Each (P, S) step is a complete certificate: by the
    elimination lemma it implies the projection LMIs with ``R = P⁻¹``, and
    ``S − P ≻ 0, P ≻ 0`` is ``[[R, I], [I, S]] ≻ 0``. The discrete case uses the
    same steps with the discrete forms (the state-feedback one written as the
    4×4 block ``[[P, P A_F, P B_1, 0], [·, P, 0, C_Fᵀ], [·, ·, γI, D_11ᵀ], [·, ·, ·, γI]] ≻ 0``,
    linear in P and in F separately).

    Lower bound: γ_min has no reliable floating-point dual certificate here
    (the dual SDP has no strictly feasible point because the primal optimum is
    at infinity, so a repaired solver dual is off by roundoff × ‖R‖ = ∞); the
    certificate's ``lower`` is therefore NaN and documented as unavailable.
    For :func:`hinf_norm_lmi` the lower bound is the largest gain
    ``σ̄(G(jω))`` found on a refined frequency grid, which no norm can be below.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal, Mapping

import control
import cvxpy as cp
import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt

from .ncf import balance
from .systems import as_statespace, check_stabilizable_detectable, is_stable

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

CHECK_ULPS = 1000.0
"""A block passes the numpy re-check when its eigenvalue margin exceeds
``CHECK_ULPS · k · ε_mach · scale`` (``k`` the block size, ``scale`` the sum of
the Frobenius norms of the products it is formed from): Weyl's inequality and
the backward stability of ``eigvalsh`` bound the eigenvalue error by a small
multiple of ``k · ε_mach · scale``, so a pass is not an artefact of rounding."""

_STAGE1_RHO = (1e4, 1e2, 1e6)      # bounds tried for R, S in the projection LMIs
_MAX_REFINE = 8                    # alternations (F | P, S) in gamma_min_lmi
_REFINE_RTOL = 1e-9                # stop when a (P, S) step improves γ by less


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
        ``status == "optimal"`` and the numpy re-check passed (and ``lower <= value``).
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
        State feedback of the control-side certificate of ``gamma_min``.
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


def _rescale(A, B, C, dt):
    """Exact power-of-two rescaling: frequency (continuous only) and state balancing.

    Returns ``(A', B', C', alpha, t)`` with ``A' = T⁻¹ A T / α``, ``B' = T⁻¹ B / α``,
    ``C' = C T``, ``T = diag(t)`` (``α = 1`` in discrete time)."""
    alpha = 1.0
    if not dt and A.size:
        alpha = _pow2(np.linalg.norm(A, 2))
    A, B = A / alpha, B / alpha
    A, B, C, t = balance(A, B, C)
    return A, B, C, alpha, t


def _to_user(M, alpha, t):
    """A quadratic-form matrix of the rescaled problem in the user's coordinates:
    ``x' M x`` with ``x' = T⁻¹ x`` and the time scaling folded in (``M/α``)."""
    return M / alpha / np.outer(t, t)


def _margin(M, sign: int, scale: float) -> tuple[float, float]:
    """(margin, threshold) for ``sign·M ≻ 0`` (sign=+1) or ``M ≺ 0`` (sign=−1)."""
    M = _sym(np.asarray(M, float))
    ev = np.linalg.eigvalsh(M)
    marg = float(ev[0]) if sign > 0 else float(-ev[-1])
    thr = CHECK_ULPS * M.shape[0] * np.finfo(float).eps * (scale + np.linalg.norm(M))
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
            prob.solve(solver="SCS", eps_abs=1e-9, eps_rel=1e-9, max_iters=200_000)
        else:
            prob.solve(solver="CLARABEL")
    except cp.error.SolverError as exc:  # reported as a status, never hidden
        return f"solver_error: {exc}"
    return str(prob.status)


# ----------------------------------------------------------------------------------------
# bounded real lemma


def _brl_numpy(A, B, C, D, P, g, dt):
    m, p = B.shape[1], C.shape[0]
    if dt:
        top = np.hstack([A.T @ P @ A - P, A.T @ P @ B])
        mid = np.hstack([B.T @ P @ A, B.T @ P @ B - g * np.eye(m)])
        M = np.block([[np.vstack([top, mid]), np.vstack([C.T, D.T])],
                      [np.hstack([C, D]), -g * np.eye(p)]])
        scale = _fro(A.T @ P @ A, P, A.T @ P @ B, B.T @ P @ B, C, D) + 2 * g
    else:
        M = np.block([[A.T @ P + P @ A, P @ B, C.T],
                      [B.T @ P, -g * np.eye(m), D.T],
                      [C, D, -g * np.eye(p)]])
        scale = 2 * np.linalg.norm(A) * np.linalg.norm(P) + _fro(P @ B, C, D) + 2 * g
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


def _sigma(A, B, C, D, s):
    n = A.shape[0]
    return float(np.linalg.norm(D + C @ np.linalg.solve(s * np.eye(n) - A, B), 2))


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
                  fallback: bool = True) -> LmiCertificate:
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
    G = as_statespace(sys, "sys")
    dt = float(G.dt)
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    n = A.shape[0]
    if n == 0:
        raise ValueError("sys has no states: its H∞ norm is the largest singular value of D, "
                         "np.linalg.norm(D, 2); the bounded real lemma needs at least one state")
    if not is_stable(A, dt):
        ev = np.linalg.eigvals(A)
        bad = ev[np.abs(ev) >= 1] if dt else ev[ev.real >= 0]
        raise ValueError(f"sys is not stable (pole(s) {np.array2string(bad, precision=4)}): its H∞ norm "
                         "is infinite and the bounded real lemma has no solution; pass a stable system "
                         "(e.g. a closed loop)")
    lower = _peak_gain(A, B, C, D, dt)
    As, Bs, Cs, alpha, t = _rescale(A, B, C, dt)
    c = _pow2(lower) if lower > 0 else 1.0
    Cs, Ds = Cs / c, D / c

    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    iterations = 0
    for slv in order:
        P = cp.Variable((n, n), symmetric=True)
        g = cp.Variable()
        M = _brl_cvx(As, Bs, Cs, Ds, P, g, dt)
        prob = cp.Problem(cp.Minimize(g), [M << -delta * np.eye(M.shape[0]), P >> delta * np.eye(n)])
        status = _solve(prob, slv)
        iterations += 1
        if status == "optimal":
            break
    if P.value is None or g.value is None:
        return LmiCertificate("hinf_norm", math.inf, lower, False, status, slv,
                              f"no solution returned (status {status})", np.full((n, n), np.nan), None, None,
                              {}, math.nan, time.perf_counter() - t0, delta, dt, iterations)
    Pv = _sym(np.asarray(P.value, float))
    gs = float(g.value)

    def blocks(gam):
        Mn, sc = _brl_numpy(As, Bs, Cs, Ds, Pv, gam, dt)
        out = {"P": _margin(Pv, +1, 0.0),
               "lyapunov": _margin(Mn[:n, :n], -1, sc),
               "brl": _margin(Mn, -1, sc)}
        return out

    def ok(gam):
        return all(mg > thr for mg, thr in blocks(gam).values())

    gcert = _bisect_gamma(ok, gs)
    value = c * gcert
    margins = {k: mg for k, (mg, _) in blocks(gcert).items()} if math.isfinite(gcert) else {}
    reason = ""
    if status != "optimal":
        reason = f"solver status {status!r} is not 'optimal'"
    elif not math.isfinite(gcert):
        reason = "the returned P does not pass the numpy eigenvalue re-check at any gamma near the optimum"
    elif value < lower * (1 - 1e-12):
        reason = (f"inconsistent: certified bound {value:.12g} is below the gain {lower:.12g} found on a "
                  "frequency grid (numerical failure)")
    return LmiCertificate("hinf_norm", value, lower, reason == "", status, slv, reason,
                          _to_user(c * Pv, alpha, t),
                          None, None, margins, c * gs, time.perf_counter() - t0, delta, dt, iterations)
