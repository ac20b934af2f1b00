r"""LMI certificates: the bounded real lemma and the NCF H∞ synthesis LMIs.

This is the second witness next to the Riccati formulas of :mod:`hinfopt.coprime`
and :mod:`hinfopt.synthesis`: semidefinite programs solved with cvxpy
(Clarabel first, SCS as the documented fallback) whose *returned matrices* are
re-checked in numpy. A certificate is ``verified`` only when the solver status
is ``optimal`` **and** that re-check passes; ``optimal_inaccurate`` never is.

How a certified number is produced
----------------------------------
1. **Coordinates that do not depend on the realization** (:func:`_condition`): a
   power-of-two time scaling ``s → α s`` (continuous; α from the spectral radius), then
   the balanced realization of a stable image of the system (Gramians of ``A − σI`` —
   or of the bilinear image in discrete time — by Lyapunov equations, no Riccati
   equation), two passes, then a power-of-two diagonal balancing. The balanced
   realization is unique up to signs, so a plant passed in a badly conditioned
   realization (``ss(tf)``, a similarity of condition 1e6, …) reaches the SDP in the
   same well-conditioned coordinates as in its best one.
2. **The data in those coordinates, with a certified error bound** (:func:`_coords`):
   ``T⁻¹AT``, ``T⁻¹B``, ``CT`` are formed with residuals in twice the working precision
   (error-free products and the Sum2 summation of Ogita, Rump & Oishi 2005) and one
   step of iterative refinement; bounds ``(δA, δB, δC)`` on their distance from the
   exact transform of the *given* data are charged to every numpy check below, so a
   certificate holds for the user's plant itself, not for a rounded neighbour.
   Discrete time is written in the **Δ form** ``A = I + Δ`` (``AᵀXA − X = ΔᵀX + XΔ +
   ΔᵀXΔ``), which keeps its accuracy when the poles crowd z = 1 (short sample times).
3. Each LMI is written once as a numpy function (:func:`_sdp` turns it into one
   sparse affine map for cvxpy; every LMI matrix is symmetrized explicitly). Clarabel
   factors its KKT systems with ``faer`` (:data:`_KKT`).
4. The solver's matrices are checked in numpy: every block must pass an
   eigenvalue test with a safety margin (:data:`CHECK_ULPS` units of roundoff
   of the block, plus the data bounds of step 2), so the LMIs hold in exact arithmetic
   for the given data. With the matrices fixed, numpy bisects on γ for the smallest γ
   that passes (the LMIs are monotone in γ): that γ, ``value``, is proved by the matrices.
   Matrices are returned in the coordinates of the system that was passed.

The margins reported per block are the smallest eigenvalues of the matrices
that must be positive definite and minus the largest eigenvalues of those that
must be negative definite.

Bounded real lemma (Boyd et al. 1994, sec. 2.7.3; Gahinet & Apkarian 1994 eq. (3.1))
    ``‖G‖∞ < γ`` iff some ``P ≻ 0`` gives (continuous, ``G = (A, B, C, D)``)

    .. math::
        \begin{bmatrix} A^T P + P A & P B & C^T \\ B^T P & -γ I & D^T \\
        C & D & -γ I \end{bmatrix} \prec 0 ,

    and in discrete time ``[[AᵀPA − P, AᵀPB, Cᵀ], [BᵀPA, BᵀPB − γI, Dᵀ], [C, D, −γI]] ≺ 0``.

    :func:`hinf_norm_lmi` first solves one max-margin SDP at the level
    ``γ_t = lower·(1 + 1e-6)`` just above the frequency-grid gain ``lower`` (a true gain),
    in the balanced coordinates of step 1, with ``tr P ≤ 10 n`` as normalization (``P ≻ 0``
    follows from the Lyapunov block and the stability of A, and is re-checked).

    *Reduced search.* When the system has numerically uncontrollable or unobservable
    directions (Gramian factors below :data:`_SPLIT_TOL` of the largest; closed loops of
    high-order plants often have many), orthogonal coordinates put it in Kalman's form to
    that tolerance, ``x = [x_co; x_cō; x_u]`` (:func:`_kalman_split`), and that SDP is solved
    on ``x_co`` only; its ``P_r`` is lifted to ``blkdiag(P_r, ν Y_cō, μ Y_u)`` with Lyapunov
    blocks for the rest (a state the input does not reach, or the output does not see, only
    has to decay) and the lifted P is re-checked on the **whole** system like any other,
    with the bounds of step 2. The SDP's cost grows like the cube of its number of unknowns
    ``n(n+1)/2`` (on the 64-state closed loop of a random 32-state plant 30 states remain:
    measured 7–20× faster, ``tests/benchmarks/bench_lmi.py``); a lifted certificate looser
    than :data:`_REDUCED_TIGHT` (or ``rtol``) is kept while the SDP on all states below runs,
    and the tighter one is returned.

    When the first max-margin SDP (reduced or on all states) certifies within ``rtol`` it is
    the whole cost; otherwise it minimizes γ with the
    strict LMIs written as ``⪯ −δI`` (``delta``) and solves max-margin SDPs at levels
    ``lower·(1 + η)`` (η = 1e-6, 1e-4, 1e-3, then tighter again; above the stage-1 optimum
    if the grid missed the peak), each in coordinates where the last certified P is I.
    ``verified`` also requires ``value ≤ lower·(1 + rtol)``.

NCF robust stabilization: γ_min bracketed by one SDP
    For ``Gs = (A, B, C, D)`` the four-block problem of Choi & Kim (1996) eq.
    (8)–(9) has the generalized plant :func:`ncf_generalized_plant`
    (``w = [w1; w2]``, ``z = [y; u]``, ``y = Gs (u + w2) + w1``), and
    ``γ_min = sqrt(1 + λmax(X₊Z₊))`` (McFarlane & Glover 1990) with ``X₊, Z₊``
    the stabilizing solutions of the LQ Riccati equations of ``(A, B, C, D)``
    and ``(Aᵀ, Cᵀ, Bᵀ, Dᵀ)`` (docs/design.md, "Synthesis formulas", with ``S⁻¹ = (I + DᵀD)⁻¹``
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

    The SDP is solved in the coordinates of step 1; a bracket wider than
    :data:`_GMIN_TIGHT` is solved once more in the NCF-balanced coordinates of its own
    solution (``TᵀXsT = T⁻¹ZsT⁻ᵀ`` diagonal, the LQ analogue of balancing).

    *What is certified:* ``lower ≤ γ_min ≤ value`` for the given system,
    from matrices that pass the numpy checks, assuming ``(A, B)`` stabilizable
    and ``(C, A)`` detectable (checked, so that ``X₊, Z₊`` exist). The solver is
    only the search: its status is reported and ``verified`` needs ``optimal``
    and ``value ≤ lower·(1 + rtol)``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields
from typing import Literal, Mapping

import control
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
    "conditioned",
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
_P_BOUND = 10.0                    # stage 2: tr P ≤ 10 n in coordinates where the last P is I
_LQ_TOL = 1e-10                    # gamma_min: Clarabel gap/feasibility tolerances of its (well-posed) SDP
_MAX_MOVE = 1e-2                   # gamma_min: largest relative move of the solver's X, Z (in or out)
_GMIN_TIGHT = 1e-7                 # gamma_min: a bracket wider than this is retried in NCF-balanced coordinates
_CHUNK = 256                       # basis matrices per batched evaluation of an LMI builder
_SPLIT_TOL = 1e-6
"""Reduced search of :func:`hinf_norm_lmi`: a state direction is kept in the SDP when the
singular value of its Gramian Cholesky factor exceeds this fraction of the largest (a Gramian
eigenvalue ratio of 1e-12); the others enter the certificate through Lyapunov blocks."""
_REDUCED_TIGHT = 5e-7
"""Reduced search: its certificate ends the search only when within this relative distance of
the frequency-grid gain (and ``rtol``); a looser one is kept while the full SDP runs, and
the tighter of the two is returned."""
_LIFT_NU = np.geomspace(1e-4, 1.0, 5)
"""Reduced search: scales of the controllable-unobservable block of the lifted P, relative to
``‖P_r‖`` (a block that the output does not see needs a small weight)."""
_LIFT_MU = np.geomspace(1e-2, 1e4, 7)
"""Reduced search: scales of the uncontrollable block, relative to ``‖P_r‖``. Both ranges are
bounded so that the lifted P stays within ~1e4 of ``P_r``'s conditioning: a certificate that
needs a larger spread is left to the full SDP, as its matrix could not be re-checked in the
user's coordinates in double precision."""
_KKT = "faer"
"""Clarabel's linear solver for its KKT systems: the supernodal ``faer`` factorization
(measured 5–10× faster than the default ``qdldl`` on the 64-state bounded real lemma, same
iterates to rounding; ``tests/benchmarks/bench_lmi.py``)."""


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

    def to_dict(self) -> dict:
        """Plain-JSON form: matrices as nested lists, non-finite floats as None
        (``json.dumps(c.to_dict(), allow_nan=False)`` works)."""
        def plain(x):
            if x is None or isinstance(x, (str, bool)):
                return x
            if isinstance(x, np.ndarray):
                return [plain(v) for v in x.tolist()]
            if isinstance(x, list):
                return [plain(v) for v in x]
            if isinstance(x, (int, np.integer)):
                return int(x)
            x = float(x)
            return x if math.isfinite(x) else None

        out = {f.name: plain(getattr(self, f.name)) for f in fields(self) if f.name != "margins"}
        out["margins"] = {str(k): plain(v) for k, v in self.margins.items()}
        return out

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


_EPS = np.finfo(float).eps


def _inv_norm_bound(T) -> float:
    """Upper bound on ``‖T⁻¹‖₂``: ``1/(σ_min − 4nε σ_max)`` (the SVD is backward stable,
    Weyl's inequality bounds the error of ``σ_min``); ``inf`` if T is numerically singular."""
    s = np.linalg.svd(T, compute_uv=False)
    err = 4 * T.shape[0] * _EPS * s[0]
    return math.inf if s[-1] <= 2 * err else float(1.0 / (s[-1] - err))


_SPLIT = 134217729.0          # 2^27 + 1: Dekker's splitting constant


def _two_prod(a, b):
    """Error-free product (Dekker 1971): ``a·b = p + e`` exactly (no overflow assumed)."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    c = _SPLIT * b
    bh = c - (c - b)
    al, bl = a - ah, b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _acc(*terms):
    """``Σ ± X Y`` (and ``± M`` for ``Y = None``) in twice the working precision: the
    products are split error-free (:func:`_two_prod`) and summed by the cascaded algorithm
    Sum2 of Ogita, Rump & Oishi (2005). Returns ``(S, err)``: ``|S − exact| ≤ ε|S| +
    γ²_K Σ|terms|`` entrywise (their Prop. 4.5, ``γ_K = Kε/(1 − Kε)``, K the number of
    summands), ``err`` the Frobenius norm of that bound."""
    parts = []
    for X, Y, sign in terms:
        if Y is None:
            parts.append(sign * X[:, :, None])
        else:
            p, e = _two_prod(X[:, None, :], Y.T[None, :, :])      # (rows, cols, k)
            parts += [sign * p, sign * e]
    x = np.concatenate(parts, axis=2)
    s, c = x[:, :, 0].copy(), np.zeros(x.shape[:2])
    for i in range(1, x.shape[2]):
        t = s + x[:, :, i]                                         # TwoSum (Knuth)
        z = t - s
        c += (s - (t - z)) + (x[:, :, i] - z)
        s = t
    out = s + c
    K = x.shape[2]
    g = K * _EPS / (1 - K * _EPS)
    err = _EPS * np.abs(out) + g * g * np.abs(x).sum(axis=2)
    return out, float(np.linalg.norm(err))


def _coords(A, B, C, T, shift: bool = False, bounds: bool = True):
    r"""The system in the coordinates ``x = T x̃`` (T a float matrix, taken as exact):
    ``(Ã, B̃, C̃) ≈ (T⁻¹AT, T⁻¹B, CT)`` and bounds ``(δA, δB, δC)`` (spectral norm) on the
    distance of the computed matrices from the exact similarity transform of the data.

    The residuals ``AT − TÃ``, ``B − TB̃`` and ``CT`` are formed in twice the working
    precision (:func:`_acc`, with its error bound), so an ill-conditioned T (the user's
    coordinates) costs no accuracy: Ã, B̃ get one step of iterative refinement, and with
    ``Y = T⁻¹R`` computed, ``‖T⁻¹R_exact‖ ≤ ‖Y‖ + ‖T⁻¹‖₂(‖R − TY‖ + errors of the two
    residuals)`` (Frobenius norms, with a 1e-10 safety factor). Every certificate below adds the effect of these
    bounds to its thresholds, so it holds for the exact transform, i.e. for the system
    that was passed. ``shift=True`` returns ``Ã − I = T⁻¹(A − I)T`` (the Δ form of discrete
    time) from the exact A: the residual is then ``AT − T − TΔ̃``. ``bounds=False`` (the
    intermediate coordinates of :func:`_condition`, whose bounds nothing uses) skips the
    bounds and returns NaN for them.

    """
    lu = sla.lu_factor(T)
    nTi = _inv_norm_bound(T) if bounds else math.nan

    def solved(rhs, extra):
        X = sla.lu_solve(lu, rhs)
        X = X + sla.lu_solve(lu, _acc(*extra(X))[0])                   # refinement
        if not bounds:
            return X, math.nan
        R, eR = _acc(*extra(X))                                          # ‖R − R_exact‖ ≤ eR
        Y = sla.lu_solve(lu, R)
        R2, e2 = _acc((R, None, 1.0), (T, Y, -1.0))
        # T⁻¹R_exact = Y + T⁻¹(R − TY) + T⁻¹(R_exact − R)
        bound = np.linalg.norm(Y) + nTi * (np.linalg.norm(R2) + e2 + eR)
        return X, float(bound * (1 + 1e-10))

    sh = [(T, None, -1.0)] if shift else []
    An, dA = solved(_acc((A, T, 1.0), *sh)[0], lambda X: [(A, T, 1.0), *sh, (T, X, -1.0)])
    Bn, dB = solved(B, lambda X: [(B, None, 1.0), (T, X, -1.0)])
    Cn, eC = _acc((C, T, 1.0))
    return An, Bn, Cn, (dA, dB, float(eC * (1 + 1e-10)))


def _psd_factor(W):
    """``L`` with ``LLᵀ ≈ W`` for a symmetric PSD W (eigenvalues clipped at ``nε λmax``)."""
    w, V = np.linalg.eigh(_sym(W))
    floor = max(w[-1], 0.0) * W.shape[0] * _EPS
    if not floor > 0:
        return None
    return V * np.sqrt(np.maximum(w, floor))[None, :]


def _balancing(Lc, Lo):
    """Square-root balancing: ``T`` with ``T⁻¹ (LcLcᵀ) T⁻ᵀ = Tᵀ (LoLoᵀ) T = Σ`` (None if
    singular to working precision)."""
    if Lc is None or Lo is None:
        return None
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    if not (s[0] > 0 and s[-1] > 1e-14 * s[0]):
        return None
    return Lc @ Vt.T / np.sqrt(s)[None, :]


def _gramian_coords(A, B, C, dt, *, shift_stable: bool, shift: float | None = None):
    r"""Realization-independent coordinates: the balanced realization of a stable image of
    the system.

    Discrete systems (A in its Δ form) are first mapped by ``s = (z − 1)/(z + 1)`` (the same state
    coordinates); with ``shift_stable=False`` a stable system (``max Re λ < −1e-8 max|λ|``,
    the closed loops of :func:`hinf_norm_lmi`) is used as it is (in its
    balanced coordinates ``ΣAᵀ + AΣ = −BBᵀ``, so a lightly damped A is nearly skew and
    the bounded-real P near a multiple of I), any other as ``A − σI`` with
    ``σ = max(0, max Re λ) + max|λ|/2`` (a function of the eigenvalues only); the
    controllability and observability Gramians (Lyapunov equations, no Riccati equation;
    their Cholesky factors by :func:`_gramian_factors`) are balanced by the square-root
    method. The
    balanced realization of a stable minimal system is unique up to signs, so the result
    does not depend on the realization that was passed (condition numbers of the user's
    coordinates enter only through rounding). ``shift``: σ to use (the one the first pass
    chose; eigenvalues of a nilpotent A computed in balanced coordinates are ~ε^{1/n}, not
    0, and would move σ between passes). Returns ``(T, σ)`` (``x = T x̃``) or ``(None, σ)``."""
    n = A.shape[0]
    try:
        if dt:                           # A is Δ = A − I: z + 1 = Δ + 2I, z − 1 = Δ
            M = A + 2 * np.eye(n)
            if np.abs(2 + np.linalg.eigvals(A)).min() < 1e-8:     # a pole at z = −1: no bilinear image
                return None, shift
            Ac, Bc, Cc = np.linalg.solve(M, A), np.linalg.solve(M, B), np.linalg.solve(M.T, C.T).T
        else:
            Ac, Bc, Cc = A, B, C
        if shift is None:
            ev = np.linalg.eigvals(Ac)
            r = float(np.abs(ev).max()) or float(np.linalg.norm(Ac)) or 1.0
            mre = float(ev.real.max())
            shift = 0.0 if (mre < -1e-8 * r and not shift_stable) else max(0.0, mre) + r / 2
        As = Ac - shift * np.eye(n)
        for method in ("hammarling", "bartels-stewart"):
            Lc, Lo = _gramian_factors(As, Bc, Cc, method)
            if Lc is not None and Lo is not None and np.isfinite(Lc).all() and np.isfinite(Lo).all():
                T = _balancing(Lc, Lo)
                if T is not None:
                    return T, shift
    except (np.linalg.LinAlgError, ValueError, ArithmeticError):
        return None, shift
    return None, shift


def _gramian_factors(A, B, C, method: str):
    """Factors ``Lc, Lo`` of the Gramians of a stable continuous ``(A, B, C)``:
    ``A LcLcᵀ + LcLcᵀAᵀ = −BBᵀ``, ``Aᵀ LoLoᵀ + LoLoᵀA = −CᵀC``. ``"hammarling"``: SLICOT
    SB03OD, which computes the Cholesky factors directly and so keeps small Gramian
    directions that forming the Gramian would round away (None on its failure);
    ``"bartels-stewart"``: scipy's solver and a clipped eigendecomposition (:func:`_psd_factor`)."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    if method == "hammarling":
        try:
            from slycot import sb03od
            Bt = np.zeros((n, max(m, n)))
            Bt[:, :m] = B
            Uc, sc, _ = sb03od(n, m, A.copy(), np.zeros((n, n)), Bt, dico="C", fact="N", trans="T")
            Ct = np.zeros((max(p, n), n))
            Ct[:p] = C
            Uo, so, _ = sb03od(n, p, A.copy(), np.zeros((n, n)), Ct, dico="C", fact="N", trans="N")
        except Exception:                 # noqa: BLE001 — SLICOT's errors (e.g. not stable to its tolerance)
            return None, None
        return Uc / sc, Uo.T / so
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    return _psd_factor(Wc), _psd_factor(Wo)


_PASSES = 2                        # balancing passes of _condition


def _condition(A, B, C, dt, *, shift_stable: bool):
    r"""Well-conditioned coordinates for the SDPs, independent of the given realization.

    ``A/α, B/α`` (continuous, α the power of two nearest the spectral radius: a time
    scaling, exact and independent of the realization), then :func:`_gramian_coords`
    :data:`_PASSES` times (the second pass, on the first result computed from the exact
    data, removes the rounding an ill-conditioned start leaves in the first), then a
    power-of-two diagonal balancing (exact).
    Returns ``(Ã, B̃, C̃, α, T, pert)`` with ``x = T x̃`` and ``pert`` the bounds of
    :func:`_coords`, scaled likewise. Discrete time: ``Ã`` is the **Δ form**
    ``T⁻¹AT − I`` (computed from the exact A, :func:`_coords`); every discrete LMI of this
    module is written in it (``AᵀXA − X = ΔᵀX + XΔ + ΔᵀXΔ``), which keeps its accuracy
    when the poles crowd z = 1 (sample times far below the plant's time constants)."""
    n = A.shape[0]
    alpha = 1.0
    if not dt:
        rho = float(np.abs(np.linalg.eigvals(A)).max())
        alpha = _pow2(rho if rho > 0 else np.linalg.norm(A, 2))
    A, B = A / alpha, B / alpha
    sh = bool(dt)
    T, (An, Bn, Cn) = np.eye(n), (A - np.eye(n) if sh else A, B, C)
    shift = None
    for _ in range(_PASSES):
        T2, shift = _gramian_coords(An, Bn, Cn, dt, shift_stable=shift_stable, shift=shift)
        if T2 is None:
            break
        T = T @ T2
        An, Bn, Cn, _ = _coords(A, B, C, T, sh, bounds=False)
    _, _, _, t = balance(An, Bn, Cn)
    T = T * t[None, :]                       # exact: columns scaled by powers of two
    An, Bn, Cn, pert = _coords(A, B, C, T, sh)
    return An, Bn, Cn, alpha, T, pert


def conditioned(sys) -> control.StateSpace:
    """The same system in the realization-independent coordinates of :func:`_condition`
    (balanced, ``x = T x̃``), formed from the exact data with residuals in twice the working
    precision: use it to build interconnections (closed loops) whose products would
    otherwise round at the scale of an ill-conditioned realization (``ε·cond(T)²``).
    Systems without states are returned as they are."""
    G = as_statespace(sys, "sys")
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    dt = float(G.dt)
    if A.shape[0] == 0:
        return G
    An, Bn, Cn, alpha, _, _ = _condition(A, B, C, dt, shift_stable=True)
    An = An + np.eye(A.shape[0]) if dt else An * alpha
    return control.ss(An, Bn * alpha, Cn, D, dt)


def _to_user(M, alpha, T):
    """A quadratic form ``x̃ᵀ M x̃`` of the conditioned problem in the user's coordinates,
    ``x = T x̃``, with the time scaling folded in: ``T⁻ᵀ M T⁻¹ / α``."""
    Ti = np.linalg.inv(T)
    return _sym(Ti.T @ M @ Ti) / alpha


def _to_user_dual(M, alpha, T):
    """A quadratic form of the adjoint state (it transforms with ``T⁻ᵀ``): ``T M Tᵀ α``."""
    return _sym(T @ M @ T.T) * alpha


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
    """Solve and return the cvxpy status; ``tol`` sets Clarabel's gap and feasibility
    tolerances (default 1e-8)."""
    try:
        if solver == "SCS":
            prob.solve(solver="SCS", eps_abs=1e-7, eps_rel=1e-7, max_iters=5_000)
        else:
            opts = {} if tol is None else {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol}
            prob.solve(solver="CLARABEL", direct_solve_method=_KKT, **opts)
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
    """Bounded real lemma matrix (``≺ 0`` certifies ``‖G‖∞ < g``); P may be batched.
    Discrete time: ``A`` is ``Δ = A − I`` (see :func:`_condition`), and
    ``AᵀPA − P = ΔᵀP + PΔ + ΔᵀPΔ``, ``AᵀPB = PB + ΔᵀPB`` are formed without the
    cancellation of ``AᵀPA − P`` when the poles are near z = 1 (short sample times)."""
    m, p = B.shape[1], C.shape[0]
    PB = P @ B
    if dt:
        DtP = A.T @ P
        top = [DtP + _t(DtP) + DtP @ A, PB + DtP @ B]
        mid = [_t(PB + DtP @ B), B.T @ PB - g * np.eye(m)]
    else:
        AtP = A.T @ P
        top = [AtP + _t(AtP), PB]
        mid = [_t(PB), -g * np.eye(m)]
    return _blk([top + [C.T], mid + [D.T], [C, D, -g * np.eye(p)]])


def _brl_scale(A, B, P, dt) -> float:
    """Frobenius norm of the absolute products the BRL matrix is formed from."""
    aA, aB, aP = np.abs(A), np.abs(B), np.abs(P)
    if dt:                                   # A is Δ = A − I
        return _fro(2 * aA.T @ aP, aA.T @ aP @ aA, 2 * aP @ aB, 2 * aA.T @ aP @ aB, aB.T @ aP @ aB)
    return _fro(2 * aA.T @ aP, 2 * aP @ aB)


def _brl_pert(nA, nB, nP, dA, dB, dC, dt) -> float:
    """Bound on the change of :func:`_brl` (spectral norm) when ``A, B, C`` (norms ``nA, nB``)
    move by at most ``δA, δB, δC``, P of norm ``nP`` fixed. Discrete (A is Δ):
    ``ΔᵀP + PΔ + ΔᵀPΔ``, ``PB + ΔᵀPB``, ``BᵀPB`` change by at most ``nP(2 + 2nA + δA)δA``,
    ``nP((1 + nA)δB + δA nB + δA δB)`` (twice, symmetric), ``nP(2nB + δB)δB``; C by 2δC."""
    if dt:
        return (nP * ((2 + 2 * nA + dA) * dA + 2 * ((1 + nA) * dB + dA * nB + dA * dB) + (2 * nB + dB) * dB)
                + 2 * dC)
    return 2 * nP * dA + 2 * nP * dB + 2 * dC


def _brl_blocks(A, B, C, D, P, gam, dt, n, pert=(0.0, 0.0, 0.0)):
    """Margins and thresholds of the BRL blocks; ``pert = (δA, δB, δC)`` bounds the
    difference between ``(A, B, C)`` and the exact system they were computed from,
    and its effect on the LMI is added to the threshold."""
    Mn, sc = _brl(A, B, C, D, P, gam, dt), _brl_scale(A, B, P, dt)
    extra = _brl_pert(np.linalg.norm(A, 2), np.linalg.norm(B, 2), np.linalg.norm(P, 2), *pert, dt)
    out = {"P": _margin(P, +1, 0.0),
           "lyapunov": _margin(Mn[:n, :n], -1, sc),
           "brl": _margin(Mn, -1, sc)}
    return {k: (mg, thr + (extra if k != "P" else 0.0)) for k, (mg, thr) in out.items()}


def _sigmas(A, B, C, D, s) -> np.ndarray:
    """σ̄(G(s)) at the points ``s`` (for a discrete Δ-form system, ``s`` are ``z − 1``)."""
    return np.linalg.norm(freqresp(A, B, C, D, s), 2, axis=(1, 2))


def _peak_gain(A, B, C, D, dt) -> float:
    """Largest σ̄ found on a frequency grid refined around its three best local maxima: a
    lower bound on the H∞ norm (the norm is the supremum of these values). Discrete: A is
    ``Δ = A − I`` and the points are ``z − 1 = expm1(jωTs)``, accurate near z = 1."""
    ev = np.linalg.eigvals(A)
    if dt:
        wmax = math.pi / dt
        pts = np.abs(np.angle(1 + ev)) / dt
        grid = np.concatenate([[0.0, wmax], pts, np.linspace(0.0, wmax, 400),
                               np.geomspace(wmax * 1e-7, wmax, 400)])
        point = lambda w: np.expm1(1j * np.asarray(w) * dt)  # noqa: E731
    else:
        mags = np.abs(ev[np.abs(ev) > 0])
        lo = mags.min() / 100 if mags.size else 1e-3
        hi = mags.max() * 100 if mags.size else 1e3
        grid = np.concatenate([[0.0], np.abs(ev.imag), mags, np.geomspace(lo, hi, 400)])
        point = lambda w: 1j * np.asarray(w)  # noqa: E731
    grid = np.unique(grid)
    vals = _sigmas(A, B, C, D, point(grid))
    best = float(vals.max())
    peaks = [k for k in range(len(grid)) if vals[k] >= vals[max(k - 1, 0)] and vals[k] >= vals[min(k + 1, len(grid) - 1)]]
    for k in sorted(peaks, key=lambda k: -vals[k])[:3]:
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        if hi <= 0:
            continue
        lo = max(lo, hi * 1e-3)
        res = sopt.minimize_scalar(lambda lw: -_sigmas(A, B, C, D, point([math.exp(lw)]))[0],
                                   bounds=(math.log(lo), math.log(hi)), method="bounded", options={"xatol": 1e-13})
        best = max(best, -float(res.fun))
    return max(best, float(np.linalg.norm(D, 2)))


def _dominant_basis(A, B, tol: float):
    """``(U, k)``: an orthogonal U whose first k columns span the dominant range of the
    controllability Gramian of the stable continuous ``(A, B)`` (Cholesky factor by SLICOT
    SB03OD, singular values above ``tol`` times the largest); None on failure."""
    Lc, _ = _gramian_factors(A, B, B.T, "hammarling")
    if Lc is None or not np.isfinite(Lc).all():
        return None
    U, s, _ = np.linalg.svd(Lc)
    if not s[0] > 0:
        return None
    return U, int((s > tol * s[0]).sum())


def _kalman_split(A, B, C, dt: float = 0.0, tol: float = _SPLIT_TOL):
    r"""Orthogonal coordinates ``x = Q x̂`` that order a stable system as
    ``x̂ = [x_co; x_cō; x_u]``: the dominant controllable-and-observable part (r states), the
    controllable part that is numerically unobservable, and the numerically uncontrollable
    part (Gramian factors, :func:`_dominant_basis`): in these coordinates
    ``A = [[A_co, ≈0, *], [*, A_cō, *], [≈0, ≈0, A_u]]``, ``B = [B_co; B_cō; ≈0]``,
    ``C = [C_co, ≈0, C_u]`` (Kalman's decomposition to the tolerance). Returns
    ``(Q, r, k_c)`` or None when nothing is split off (or the Gramians fail). Discrete time
    (A in its Δ form): the Gramians of the bilinear image ``s = (z − 1)/(z + 1)``, whose
    controllable and unobservable subspaces are those of the discrete system (its matrices are
    rational functions of A)."""
    n = A.shape[0]
    if dt:
        M = A + 2 * np.eye(n)
        if np.abs(2 + np.linalg.eigvals(A)).min() < 1e-8:     # a pole at z = −1: no bilinear image
            return None
        A, B, C = np.linalg.solve(M, A), np.linalg.solve(M, B), np.linalg.solve(M.T, C.T).T
    out = _dominant_basis(A, B, tol)
    if out is None:
        return None
    U, kc = out
    A1, C1 = U.T @ A @ U, C @ U
    out = _dominant_basis(A1[:kc, :kc].T, C1[:, :kc].T, tol)
    if out is None:
        return None
    V, r = out
    if r == n or r == 0:
        return None
    Q = U.copy()
    Q[:, :kc] = U[:, :kc] @ V
    return Q, r, kc


def hinf_norm_lmi(sys, *, delta: float = 1e-8, solver: Literal["CLARABEL", "SCS"] = "CLARABEL",
                  fallback: bool = True, rtol: float = 1e-5) -> LmiCertificate:
    r"""Certified upper bound on the H∞ norm by the bounded real lemma.

    Minimizes γ subject to the bounded real lemma LMI (continuous or discrete,
    see :mod:`hinfopt.sdp`; on the dominant controllable-and-observable part first when the
    system has numerically uncontrollable or unobservable states, "Reduced search" there),
    then re-checks the returned ``P`` on the whole system in numpy and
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
        Strictness of the stage-1 SDP (run only when the first max-margin SDP does not
        certify within rtol): the LMI is imposed as ``⪯ −δI`` and ``P ⪰ δI`` on the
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
    As, Bs, Cs, alpha, T, _ = _condition(A, B, C, dt, shift_stable=False)
    Aa, Ba = A / alpha, B / alpha               # exact (α is a power of two)
    lower = _peak_gain(As, Bs, Cs, D, dt)       # the time scaling does not change the peak
    c = _pow2(lower) if lower > 0 else 1.0
    Ds = D / c
    k = n + B.shape[1] + C.shape[0]
    sym_n, scalar = ((n, n), True), ((1, 1), False)

    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])
    iterations = 0

    def data(Tc):
        """The gain-scaled system in the coordinates ``x = Tc x̃`` with its rounding bounds."""
        An, Bn, Cn, (dA, dB, dC) = _coords(Aa, Ba, C, Tc, bool(dt))
        return An, Bn, Cn / c, (dA, dB, dC / c)

    def recondition(Tc, P):
        """Coordinates in which ``P = LLᵀ`` becomes I: ``Tc L⁻ᵀ`` (Tc if P is not PD)."""
        try:
            return Tc @ np.linalg.inv(np.linalg.cholesky(_sym(np.asarray(P, float))).T)
        except np.linalg.LinAlgError:
            return Tc

    def level(base, eta, Tc, slv):
        """Max-margin SDP at the fixed level ``base·(1 + eta)`` in the coordinates ``Tc``,
        then the smallest γ its P passes: ``(P, γ, status, An, Bn, Cn, pert, Tc)`` or None."""
        An, Bn, Cn, pert = data(Tc)
        gt = base * (1 + eta)
        # P ≻ 0 needs no constraint of its own: the Lyapunov block AᵀP + PA ≺ 0 (discrete
        # AᵀPA − P ≺ 0) with A stable implies it (and the numpy re-check tests it); the
        # trace bound only normalizes P (a matrix bound or P ⪰ sI would tie the margin s to
        # P's conditioning and add two cones of P's size)
        st, sol = _sdp(lambda P, s: [-_brl(An, Bn, Cn, Ds, P, gt, dt) - s * np.eye(k),
                                     (_P_BOUND * n - np.trace(P, axis1=-2, axis2=-1))[..., None, None], 1.0 - s],
                       [sym_n, scalar], [None, -np.ones((1, 1))], slv)
        if sol is None or sol[1][0, 0] <= 0:
            return None
        Pv = _sym(sol[0])
        gcert = _bisect_gamma(lambda gam: _passes(_brl_blocks(An, Bn, Cn, Ds, Pv, gam, dt, n, pert)), gt)
        return (Pv, gcert, st, An, Bn, Cn, pert, Tc) if math.isfinite(gcert) else None

    def reduced(base, eta, slv):
        """The max-margin SDP at ``base·(1 + eta)`` on the dominant part ``x_co`` of
        :func:`_kalman_split` only (r states), its P lifted to all states as
        ``blkdiag(P_r, ν Y_cō, μ Y_u)`` with ``A_iᵀY_i + Y_iA_i = −I`` (discrete
        ``A_iᵀY_iA_i − Y_i = −I``) on the split-off diagonal blocks, scaled to
        ``‖Y_i‖ = ‖P_r‖`` (a state that the input does not reach, or that the output does not
        see, needs only a Lyapunov term: in Kalman's form its cross terms shrink with μ large
        or ν small), ν and μ from the grids :data:`_LIFT_NU`, :data:`_LIFT_MU` by the whole
        system's margin, then the smallest γ this P proves on the whole system: as
        :func:`level`, or None."""
        Q, r, kc = split
        Tc = T @ Q
        An, Bn, Cn, pert = data(Tc)
        gt = base * (1 + eta)
        Ar, Br, Cr = An[:r, :r], Bn[:r], Cn[:, :r]
        kr = r + Bn.shape[1] + Cn.shape[0]
        st, sol = _sdp(lambda P, s: [-_brl(Ar, Br, Cr, Ds, P, gt, dt) - s * np.eye(kr),
                                     (_P_BOUND * r - np.trace(P, axis1=-2, axis2=-1))[..., None, None], 1.0 - s],
                       [((r, r), True), scalar], [None, -np.ones((1, 1))], slv)
        if sol is None or sol[1][0, 0] <= 0:
            return None
        Ys = []
        for lo, hi in ((r, kc), (kc, n)):
            Ai = An[lo:hi, lo:hi]
            if hi > lo and not _stable(Ai, dt):
                return None
            try:
                Y = _lyap(Ai, np.eye(hi - lo), dt) if hi > lo else np.zeros((0, 0))
            except (np.linalg.LinAlgError, ValueError):
                return None
            if not np.isfinite(Y).all():
                return None
            Ys.append(Y * (np.linalg.norm(sol[0], 2) / np.linalg.norm(Y, 2)) if hi > lo else Y)
        lift = lambda nu, mu: _sym(sla.block_diag(_sym(sol[0]), nu * Ys[0], mu * Ys[1]))  # noqa: E731

        def score(nu, mu):
            chk = _brl_blocks(An, Bn, Cn, Ds, lift(nu, mu), gt, dt, n, pert)
            return min(mg - thr for mg, thr in chk.values())

        _, nu, mu = max((score(nu, mu), nu, mu) for nu in _LIFT_NU for mu in _LIFT_MU)
        Pv = lift(nu, mu)
        gcert = _bisect_gamma(lambda gam: _passes(_brl_blocks(An, Bn, Cn, Ds, Pv, gam, dt, n, pert)), gt)
        return (Pv, gcert, st, An, Bn, Cn, pert, Tc) if math.isfinite(gcert) else None

    best, g1, status1 = None, math.nan, "not needed"

    def keep(out, slv):
        nonlocal best
        if out is not None and (best is None or (out[2] == "optimal" and out[1] < best[1])
                                or best[2] != "optimal"):
            best = (*out, slv)
            return True
        return False

    try:
        split = _kalman_split(As, Bs, Cs, dt)
    except (np.linalg.LinAlgError, ValueError):       # no split: the SDP on all states below
        split = None
    for slv in order:
        # first, when the system has numerically uncontrollable or unobservable directions,
        # the max-margin SDP on its dominant part only, lifted to all states
        # (``reduced``) and re-checked on the whole system
        if split is not None:
            iterations += 1
            if keep(reduced(lower / c, _STAGE2_ETA[0], slv), slv) and best[2] == "optimal" \
                    and best[1] <= lower / c * (1 + min(rtol, _REDUCED_TIGHT)):
                break
        # then one max-margin SDP just above the grid gain in the balanced coordinates of
        # :func:`_condition`: when it certifies within rtol, that is the whole cost
        iterations += 1
        if keep(level(lower / c, _STAGE2_ETA[0], T, slv), slv) and best[2] == "optimal" \
                and best[1] <= lower / c * (1 + rtol):
            break
        # stage 1: minimize γ (its status is only advisory: near the optimum the LMI is
        # singular, so interior-point solvers often end 'optimal_inaccurate')
        An, Bn, Cn, _ = data(T)
        status1, sol = _sdp(lambda P, g: [-_brl(An, Bn, Cn, Ds, P, g, dt) - delta * np.eye(k),
                                          P - delta * np.eye(n)],
                            [sym_n, scalar], [None, np.ones((1, 1))], slv)
        iterations += 1
        g1 = float(sol[1][0, 0]) if sol is not None else math.nan
        # stage 2: max-margin SDPs at fixed levels just above the grid gain, reconditioned on
        # the last P; if the grid missed the peak these are infeasible, and the levels above
        # the stage-1 optimum are tried next
        bases = [lower / c] + ([g1] if math.isfinite(g1) and g1 > lower / c * (1 + 1e-3) else [])
        Tc = T if sol is None else recondition(T, sol[0])
        for base, eta in ((b, e) for b in bases for e in _STAGE2_ETA):
            if best is not None and best[2] == "optimal" and (base > bases[0] or best[1] <= base * (1 + eta)):
                continue       # a tighter certificate is already in hand
            iterations += 1
            if keep(level(base, eta, Tc, slv), slv):
                Tc = recondition(Tc, best[0])     # recondition on the certified P for the next level
        if best is not None and best[2] == "optimal":
            break
    if best is None:
        return LmiCertificate("hinf_norm", math.inf, lower, False, status1, slv,
                              f"no certificate: no max-margin SDP at a level just above the frequency-grid "
                              f"gain {lower:.10g} gave a P that passes the numpy re-check (stage-1 status "
                              f"{status1!r}); the system may be too badly conditioned for the LMI route — "
                              "try solver='SCS', or a minimal realization", np.full((n, n), np.nan), None, None,
                              {}, c * g1, time.perf_counter() - t0, delta, dt, iterations)
    Pv, gcert, status, An, Bn, Cn, pert, Tc, slv = best
    value = c * gcert
    margins = {k: mg for k, (mg, _) in _brl_blocks(An, Bn, Cn, Ds, Pv, gcert, dt, n, pert).items()}
    reason = _bracket_reason(status, value, lower, rtol, "the gain found on a frequency grid")
    return LmiCertificate("hinf_norm", value, lower, reason == "", status, slv, reason,
                          _to_user(c * Pv, alpha, Tc),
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
    """Full-information bounded real lemma, ``u = K [x; w] = F x + E w``: :func:`_brl` of
    ``(A_F, B_E, C_F, D_E)``, ``A_F = A + B2 F``, ``B_E = B1 + B2 E``, ``C_F = C1 + D12 F``,
    ``D_E = D11 + D12 E`` (discrete: A and A_F in their Δ form). ``≺ 0`` with ``P ≻ 0``
    is, by a Schur complement, the discrete 4×4 form ``[[P, P A_F, P B_E, 0], [·, P, 0,
    C_Fᵀ], [·, ·, γI, D_Eᵀ], [·, ·, ·, γI]] ≻ 0``. By the elimination lemma it is feasible
    for some K iff the projection LMI in ``R = P⁻¹`` is (the ``E`` term matters when
    ``D11 ≠ 0``: a state feedback alone could not reduce the feedthrough ``D11``)."""
    A, B1, B2, C1, D11, D12 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12"))
    n = A.shape[0]
    F, E = K[:, :n], K[:, n:]
    return _brl(A + B2 @ F, B1 + B2 @ E, C1 + D12 @ F, D11 + D12 @ E, P, g, dt)


def _fi_gain(gp, dt, P, g):
    """The full-information gain that minimizes :func:`_sf_block` for fixed ``(P, g)``.

    Continuous: the Schur complement on the ``−gI`` output block is
    ``N0 + sym(Gᵀ K) + (C_w + D12 K)ᵀ(C_w + D12 K)/g`` with ``G = [B2ᵀP, 0]``,
    ``C_w = [C1, D11]``, a quadratic in K with Hessian ``D12ᵀD12/g ≻ 0``;
    discrete: ``diag(P, gI) − (A_w + B2 K)ᵀP(A_w + B2 K) − (C_w + D12 K)ᵀ(C_w + D12 K)/g``,
    ``A_w = [A, B1]`` (A in its Δ form here). Completing the square gives the minimizer in the matrix order,
    so no other K has a larger margin."""
    A, B1, B2, C1, D11, D12 = (gp[k] for k in ("A", "B1", "B2", "C1", "D11", "D12"))
    Cw = np.hstack([C1, D11])
    if dt:                               # A is Δ: B2ᵀP[A, B1] = B2ᵀP[Δ, B1] + [B2ᵀP, 0]
        H = B2.T @ P @ B2 + D12.T @ D12 / g
        J = (B2.T @ P @ np.hstack([A, B1]) + np.hstack([B2.T @ P, np.zeros((B2.shape[1], B1.shape[1]))])
             + D12.T @ Cw / g)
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


def _ncf_checks(gp, gd, dt, P, Q, K, Kd, g, pert=(0.0, 0.0, 0.0)):
    """Numpy margins and thresholds of the γ-dependent blocks of the upper certificate:
    ``P ≻ 0``, ``Q ≻ 0`` and the full-information BRLs of the plant (P, K) and of its
    adjoint (Q, Kd). ``pert = (δA, δB, δC)`` bounds the distance of ``Gs``'s data from the
    exact system (:func:`_coords`); ``A_F, B_E, C_F`` then move by at most ``δA + δB‖F‖``,
    ``δB(1 + ‖E‖)``, ``δC`` and :func:`_brl_pert` bounds the effect, added to the threshold
    (the adjoint: δB and δC swapped). Frobenius norms (≥ spectral)."""
    dA, dB, dC = pert

    def fi(gp_, P_, K_, dB_, dC_):
        n = gp_["A"].shape[0]
        F, E = K_[:, :n], K_[:, n:]
        extra = _brl_pert(np.linalg.norm(gp_["A"] + gp_["B2"] @ F), np.linalg.norm(gp_["B1"] + gp_["B2"] @ E),
                          np.linalg.norm(P_), dA + dB_ * np.linalg.norm(F), dB_ * (1 + np.linalg.norm(E)), dC_, dt)
        aP = np.abs(P_)
        aAF = np.abs(gp_["A"]) + np.abs(gp_["B2"]) @ np.abs(K_[:, :n])
        aB1 = np.abs(gp_["B1"]) + np.abs(gp_["B2"]) @ np.abs(K_[:, n:])
        aCD = np.abs(np.hstack([gp_["C1"], gp_["D11"]])) + np.abs(gp_["D12"]) @ np.abs(K_)   # C_F, D_E
        sc = _brl_scale(aAF, aB1, aP, dt) + _fro(aCD)
        mg, thr = _margin(_sf_block(gp_, dt, P_, K_, g), -1, sc)
        return mg, thr + extra

    return {"P": _margin(P, +1, 0.0), "Q": _margin(Q, +1, 0.0),
            "control": fi(gp, P, K, dB, dC), "filter": fi(gd, Q, Kd, dC, dB)}


def _dual_plant(gp: dict) -> dict:
    """Adjoint generalized plant ``(Aᵀ, C1ᵀ, C2ᵀ; B1ᵀ, D11ᵀ, D21ᵀ; B2ᵀ, D12ᵀ)``: its
    control-side projection LMI in ``R_d`` is the plant's filter-side one in ``S = R_d``."""
    return {"A": gp["A"].T, "B1": gp["C1"].T, "B2": gp["C2"].T, "C1": gp["B1"].T,
            "D11": gp["D11"].T, "D12": gp["D21"].T, "C2": gp["B2"].T, "D21": gp["D12"].T,
            "D22": gp["D22"].T}


def _lq_block(A, B, C, D, X, dt):
    """LQ dissipation LMI of ``(A, B, C, D)`` (``⪰ 0``; X may be batched): continuous
    ``[[AᵀX + XA + CᵀC, XB + CᵀD], [·, I + DᵀD]]``, discrete
    ``[[AᵀXA − X + CᵀC, AᵀXB + CᵀD], [·, I + DᵀD + BᵀXB]]`` with A in its Δ form
    (``AᵀXA − X = ΔᵀX + XΔ + ΔᵀXΔ``, ``AᵀXB = XB + ΔᵀXB``, see :func:`_brl`)."""
    m = B.shape[1]
    AtX = A.T @ X
    if dt:
        off = X @ B + AtX @ B + C.T @ D
        return _blk([[AtX + _t(AtX) + AtX @ A + C.T @ C, off], [_t(off), np.eye(m) + D.T @ D + B.T @ X @ B]])
    off = X @ B + C.T @ D
    return _blk([[AtX + _t(AtX) + C.T @ C, off], [_t(off), np.eye(m) + D.T @ D]])


def _lq_closed_loop(A, B, C, D, X, dt):
    """``A_K = A + BK`` and ``Q_K = (C + DK)ᵀ(C + DK) + KᵀK`` for the LQ gain ``u = Kx`` of X
    (discrete: A and A_K in their Δ form, ``BᵀXA = BᵀX + BᵀXΔ``)."""
    m = B.shape[1]
    if dt:
        K = -np.linalg.solve(np.eye(m) + D.T @ D + B.T @ X @ B, B.T @ X + B.T @ X @ A + D.T @ C)
    else:
        K = -np.linalg.solve(np.eye(m) + D.T @ D, B.T @ X + D.T @ C)
    CK = C + D @ K
    return A + B @ K, CK.T @ CK + K.T @ K, K, CK


def _lyap(AK, Q, dt):
    """Y with ``A_KᵀY + YA_K + Q = 0`` (continuous) or ``A_KᵀYA_K − Y + Q = 0`` (discrete,
    A_K in its Δ form)."""
    n = AK.shape[0]
    return _sym(sla.solve_discrete_lyapunov(AK.T + np.eye(n), Q) if dt else sla.solve_continuous_lyapunov(AK.T, -Q))


def _stable(A, dt) -> bool:
    """:func:`hinfopt.systems.is_stable` for A in the Δ form of discrete time (``|1 + λ(Δ)| < 1``)."""
    if not dt:
        return is_stable(A, 0.0)
    return bool(np.abs(1 + np.linalg.eigvals(A)).max() < 1) if A.size else True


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


def _lq_direction(A, B, C, D, dt, Xs, pert):
    """``(A_K, Q_K, E, (δA_K, δQ_K))`` for the LQ gain of the solver's ``Xs``:
    ``A_KᵀE + EA_K = −I`` (discrete ``A_KᵀEA_K − E = −I``), scaled to ``‖E‖_F = ‖Xs‖_F``.
    Moving ``Xs`` by ``∓cE`` adds ``±c|x|²`` on the null vectors ``[x; Kx]`` of the singular
    LQ LMI. ``δA_K = δA + δB‖K‖``, ``δQ_K = (2‖C + DK‖ + δC)δC`` bound the effect of the data
    bounds ``pert = (δA, δB, δC)``. None if ``A_K`` is not stable."""
    AK, QK, K, CK = _lq_closed_loop(A, B, C, D, Xs, dt)
    if not _stable(AK, dt):
        return None
    E = _lyap(AK, np.eye(A.shape[0]), dt)
    dA, dB, dC = pert
    pk = (dA + dB * np.linalg.norm(K), (2 * np.linalg.norm(CK) + dC) * dC)
    return AK, QK, E * (np.linalg.norm(Xs) / np.linalg.norm(E)), pk


def _lq_pert(A, B, C, D, X, dt, pert) -> float:
    """Bound on the change of the LQ block :func:`_lq_block` (spectral norm, sum of its
    block norms) when ``(A, B, C)`` move by at most ``pert = (δA, δB, δC)``."""
    dA, dB, dC = pert
    nA, nB, nC, nD, nX = (np.linalg.norm(M) for M in (A, B, C, D, X))      # Frobenius ≥ spectral
    out = (2 * nC + dC) * dC + nD * dC
    if dt:          # A is Δ: ΔᵀX + XΔ + ΔᵀXΔ, XB + ΔᵀXB, BᵀXB
        return out + nX * ((2 + 2 * nA + dA) * dA + (1 + nA + dA) * dB + dA * nB + (2 * nB + dB) * dB)
    return out + nX * (2 * dA + dB)


def _lq_inside(A, B, C, D, dt, Xs, E, pert):
    """``X = Xs − cE`` for the smallest ``c`` found at which X passes the LQ re-check
    (threshold including :func:`_lq_pert`): ``(X, margin)`` or None."""
    aA, aB, aC, aD = (np.abs(M) for M in (A, B, C, D))
    data = _fro(aC.T @ aC, aC.T @ aD, aD.T @ aD)

    def check(X):
        aX = np.abs(X)
        if dt:      # A is Δ
            scale = _fro(2 * aA.T @ aX, aA.T @ aX @ aA, aX @ aB, aA.T @ aX @ aB, aB.T @ aX @ aB) + data
        else:
            scale = _fro(2 * aA.T @ aX, aX @ aB) + data
        mg, thr = _margin(_lq_block(A, B, C, D, X, dt), +1, scale)
        return mg, thr + _lq_pert(A, B, C, D, X, dt, pert)

    c = _smallest_passing(lambda c: _passes({"lq": check(Xs - c * E)}), 1e-14, _MAX_MOVE)
    return None if c is None else (Xs - c * E, check(Xs - c * E)[0])


def _upper_bound(AK, QK, E, pk, dt):
    """``λmax(Y)`` bound for some ``Y ⪰ X₊``: ``Y = X_K + μE`` with ``A_KᵀY + YA_K + Q_K ≺ 0``
    (discrete ``A_KᵀYA_K − Y + Q_K ≺ 0``) and ``Y ≻ 0`` re-checked (then ``A_K`` is stable
    and ``x₀ᵀYx₀`` bounds the cost of ``u = Kx``, which is at least ``x₀ᵀX₊x₀``); NaN if none.
    ``pk = (δA_K, δQ_K)`` (:func:`_lq_direction`) is charged to the residual's threshold."""
    XK = _lyap(AK, QK, dt)
    aK = np.abs(AK)
    dAK, dQK = pk
    nAK = np.linalg.norm(AK)

    def checks(mu):
        Y = XK + mu * E
        aY = np.abs(Y)
        KtY = AK.T @ Y
        if dt:      # A_K is Δ_K: A_KᵀYA_K − Y = Δ_KᵀY + YΔ_K + Δ_KᵀYΔ_K
            res, sc = KtY + _t(KtY) + KtY @ AK + QK, _fro(2 * aK.T @ aY, aK.T @ aY @ aK, np.abs(QK))
        else:
            res, sc = KtY + _t(KtY) + QK, _fro(2 * aK.T @ aY, np.abs(QK))
        nY = np.linalg.norm(Y)
        extra = (nY * (2 + 2 * nAK + dAK) * dAK if dt else 2 * nY * dAK) + dQK
        mg, thr = _margin(res, -1, sc)
        return {"Y": _margin(Y, +1, 0.0), "res": (mg, thr + extra)}

    mu = _smallest_passing(lambda mu: _passes(checks(mu)), 1e-14, 1.0)
    return math.nan if mu is None else float(np.linalg.norm(XK + mu * E)) * (1 + 1e-10)   # ‖·‖_F ≥ λmax


def _ncf_lower(As, Bs, Cs, D, dt, Xs, Zs, dirs, pert):
    r"""Certified lower bound on γ_min from the solver's maximal LQ solutions.

    ``X = Xs − cE_X``, ``Z = Zs − cE_Z`` inside the LQ LMIs (so ``X ⪯ X₊``, ``Z ⪯ Z₊``);
    ``X + aI ⪰ 0``, ``Z + bI ⪰ 0`` (``a = b = 0`` unless ``X₊`` or ``Z₊`` is singular to the
    solver's accuracy; then ``‖Z₊‖ ≤ ‖Y_Z‖``, ``‖X₊‖ ≤ ‖Y_X‖`` are certified too), and
    ``λmax(X₊Z₊) ≥ λmax((X + aI)(Z + bI)) − a‖Z₊‖ − b‖X₊‖ − ab``, evaluated through the
    Cholesky factor of ``Z + bI`` with its rounding bounds. Returns ``(lower, X, Z, margins)``."""
    n, eps = As.shape[0], np.finfo(float).eps
    dA, dB, dC = pert
    sides = [(As, Bs, Cs, D, Xs, dirs[0], pert), (As.T, Cs.T, Bs.T, D.T, Zs, dirs[1], (dA, dC, dB))]
    out = []
    for A, B, C, D_, M, (AK, QK, E, pk), pside in sides:
        inside = _lq_inside(A, B, C, D_, dt, M, E, pside)
        if inside is None:
            return math.nan, None, None, {}
        shift = _smallest_passing(lambda nu, M=inside[0]: _passes({"psd": _margin(M + nu * np.eye(n), +1, 0.0)}),
                                  1e-14 * np.linalg.norm(inside[0]), np.linalg.norm(inside[0]))
        if shift is None:
            return math.nan, None, None, {}
        Mn = inside[0] + shift * np.eye(n)
        shift_eff = shift + 2 * eps * np.linalg.norm(Mn) if shift else 0.0     # + rounding of M + νI
        out.append((inside[0], inside[1], Mn, shift_eff, lambda AK=AK, QK=QK, E=E, pk=pk: _upper_bound(AK, QK, E, pk, dt)))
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


def _ncf_upper(gp, dt, Xs, Zs, dirs, pert):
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
        if coupling[0] > coupling[1] and _passes(_ncf_checks(gp, gd, dt, P, Q, K, Kd, gt, pert)):
            return gt, P, Q, K, Kd, coupling[0]
        return None

    s = _smallest_passing(lambda s: build(s) is not None, 1e-13, _MAX_MOVE)
    if s is None:
        return None
    gt, P, Q, K, Kd, coupling = build(s)
    gc = _bisect_gamma(lambda g: _passes(_ncf_checks(gp, gd, dt, P, Q, K, Kd, g, pert)), gt)
    margins = {k: mg for k, (mg, _) in _ncf_checks(gp, gd, dt, P, Q, K, Kd, gc, pert).items()}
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
    >>> c = gamma_min_lmi(Gs)                  # Riccati: 1.40432015384 (docs/design.md, "The paper's example": 1.404320)
    >>> c.verified, c.lower <= 1.40432015384 <= c.value, c.value / c.lower - 1 < 1e-9
    (True, True, True)
    """
    t0 = time.perf_counter()
    solver, rtol = _check_solver(solver, rtol)
    G, A, B, C, D, n, dt = _dynamic(Gs, "Gs", "a static shaped plant needs no LMI (its controllers are "
                                    "static gains); pass a dynamic shaped plant with at least one state")
    As, Bs, Cs, alpha, T, pert = _condition(A, B, C, dt, shift_stable=True)
    # the PBH test on the balanced realization: its tolerances are relative, which is
    # meaningful only in well-conditioned coordinates
    check_stabilizable_detectable(control.ss(As + np.eye(n) if dt else As, Bs, Cs, D, dt), "Gs")
    Aa, Ba = A / alpha, B / alpha              # exact (α is a power of two)
    sym_n = ((n, n), True)
    order = [solver] + ([s for s in SOLVERS if s != solver] if fallback else [])

    def score(cand):          # an upper certificate, from an 'optimal' solve, with a lower bound; then tightness
        up, low = cand[3], cand[4][0]
        width = up[0] / low - 1 if up is not None and math.isfinite(low) else math.inf
        return up is not None, cand[0] == "optimal", math.isfinite(low), -width

    def passes(cand, tol):
        return all(score(cand)[:3]) and -score(cand)[3] <= tol

    def attempt(slv, Tc, k):
        As, Bs, Cs, pert = _coords(Aa, Ba, C, Tc, bool(dt))
        gp = ncf_generalized_plant(As, Bs, Cs, D)
        status, sol = _sdp(lambda X, Z: [_lq_block(As, Bs, Cs, D, X, dt), _lq_block(As.T, Cs.T, Bs.T, D.T, Z, dt)],
                           [sym_n, sym_n], [-np.eye(n), -np.eye(n)], slv, _LQ_TOL)
        cand = (status, slv, k, None, (math.nan, None, None, {}), Tc, None)
        if sol is not None:
            Xs, Zs = (_sym(M) for M in sol)
            dirs = (_lq_direction(As, Bs, Cs, D, dt, Xs, pert),
                    _lq_direction(As.T, Cs.T, Bs.T, D.T, dt, Zs, (pert[0], pert[2], pert[1])))
            if None not in dirs:
                cand = (status, slv, k, _ncf_upper(gp, dt, Xs, Zs, dirs, pert),
                        _ncf_lower(As, Bs, Cs, D, dt, Xs, Zs, dirs, pert), Tc, None)
            # NCF-balanced coordinates for a retry: Tᵀ Xs T = T⁻¹ Zs T⁻ᵀ = Σ (the maximal LQ
            # solutions, like Gramians, balanced; also independent of the realization)
            T2 = _balancing(_psd_factor(Zs), _psd_factor(Xs))
            cand = cand[:6] + (None if T2 is None else Tc @ T2,)
        return cand

    best, k = None, 0
    for slv in order:
        Tc = T
        for _ in range(2):      # the balanced coordinates, then the NCF-balanced ones
            k += 1
            cand = attempt(slv, Tc, k)
            if best is None or score(cand) > score(best):
                best = cand
            if passes(cand, min(rtol, _GMIN_TIGHT)) or cand[6] is None:
                break
            Tc = cand[6]
        if passes(best, rtol):
            break
    status, slv, iterations, up, (lower, X, Z, lmarg), T, _ = best
    iterations = k
    Xu = None if X is None else _to_user(X, alpha, T)
    Zu = None if Z is None else _to_user_dual(Z, alpha, T)
    elapsed = time.perf_counter() - t0
    if up is None:
        nanm = np.full((n, n), np.nan)
        return LmiCertificate("gamma_min", math.inf, lower, False, status, slv,
                              f"no certificate: solver status {status!r}; no synthesis certificate built from "
                              f"its LQ solutions passed the numpy re-check ({k} SDP(s): balanced and NCF-balanced "
                              f"coordinates, solvers {', '.join(order)}); check that Gs is minimal (no near "
                              "pole-zero cancellation) and not scaled beyond double precision (poles spanning "
                              "more than ~1e8), or try solver='SCS'", nanm, nanm, None, lmarg,
                              solve_time=elapsed, dt=dt, iterations=iterations, X=Xu, Z=Zu)
    value, P, Q, K, Kd, margins = up
    margins.update(lmarg)
    reason = _bracket_reason(status, value, lower, rtol, "the LQ lower bound")
    # P is a quadratic form of the state; Q one of the adjoint state, which transforms with
    # T⁻ᵀ and, as the adjoint's input matrices C1ᵀ, C2ᵀ carry no 1/α, scales with α (F_dual too)
    Fu = np.hstack([np.linalg.solve(T.T, K[:, :n].T).T, K[:, n:]])
    Fd = np.hstack([alpha * Kd[:, :n] @ T.T, Kd[:, n:]])
    return LmiCertificate("gamma_min", value, lower, reason == "", status, slv, reason,
                          _to_user(P, alpha, T), _to_user_dual(Q, alpha, T), Fu, margins,
                          solve_time=elapsed, dt=dt, iterations=iterations, X=Xu, Z=Zu, F_dual=Fd)
