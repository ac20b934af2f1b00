"""Normalized coprime factors and the maximum stability margin ε_max.

For ``G = (A, B, C, D)`` with ``S = I + DᵀD``, ``R = I + DDᵀ`` and
``Ā = A − B S⁻¹ Dᵀ C`` the control and filter Riccati equations are
(Choi & Kim (1996) eq. (3) is the case D = 0)

.. math::
    Ā^T X + X Ā − X B S^{-1} B^T X + C^T R^{-1} C = 0, \\qquad
    Ā Z + Z Ā^T − Z C^T R^{-1} C Z + B S^{-1} B^T = 0 ,

both stabilizing. The two Hamiltonians are transposes of each other, so one
ordered real Schur form of ``H_X`` gives both solutions: ``X`` from its stable
invariant subspace, ``Z`` from the stable invariant subspace of ``H_Xᵀ``, which
one Sylvester equation on the Schur blocks yields.

Then ``γ_min = 1/ε_max = sqrt(1 + λmax(XZ))`` (McFarlane & Glover 1990), and
equivalently (eq. (10)) ``ε_max = sqrt(1 − ‖[N; M]‖_H²)``.
Discrete plants are mapped by the balanced bilinear transform, which preserves
the state coordinates, the Gramians and therefore X, Z and ε_max.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import control
import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from .linalg import eigvals, eigvalsh, lyapunov, optimal_lwork, solve
from .systems import (Mats, balance, fro, bilinear_to_continuous, bilinear_to_discrete,
                      check_stabilizable_detectable, is_stable, to_mats, to_ss, transpose)

__all__ = ["ncf", "eps_max", "NcfRiccati", "ncf_riccati", "ncf_balancing"]


@dataclass(frozen=True)
class NcfRiccati:
    """Solutions of the NCF Riccati pair for one continuous realization."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    X: np.ndarray
    Z: np.ndarray
    F: np.ndarray          # −S⁻¹(DᵀC + BᵀX), the normalizing state feedback
    gamma_min: float
    newton_steps: int = 0          # Newton steps that certified X and Z (the larger count)
    schur_correction: float = 0.0  # relative size of the first Newton correction of the Schur solution
    gamma_min_rtol: float = 1e-12  # certified relative accuracy of gamma_min: the last corrections of X and Z


def _select_lhp(re, im):
    return re < 0.0


def _ordered_schur(H: np.ndarray):
    """Real Schur form with the open-left-half-plane eigenvalues first (LAPACK
    dgees with its optimal workspace: the minimal default is several times slower)."""
    lw = optimal_lwork("dgees", H.shape[0], lambda: lapack.dgees(_select_lhp, H, lwork=-1)[-2][0])
    T, sdim, wr, _, U, _, info = lapack.dgees(_select_lhp, H, sort_t=1, lwork=lw)
    return T, U, sdim, info, wr


def _check_solution(name, P, residual, scale_terms) -> None:
    """The solution must satisfy its equation to a small relative residual and
    be positive semidefinite; otherwise the data are too ill-conditioned.
    ``scale_terms = (‖Ā‖, ‖quadratic term‖, ‖constant term‖)`` (Frobenius)."""
    nP = fro(P)
    nA, nquad, nconst = scale_terms
    rel = fro(residual) / max(2 * nA * nP + nP ** 2 * nquad + nconst, 1e-300)
    ev = eigvalsh(P)
    if rel > 1e-8 or ev[0] < -1e-8 * max(abs(ev[-1]), 1e-300):
        raise ValueError(
            f"the NCF Riccati solution {name} is inaccurate (relative residual {rel:.2e}, "
            f"smallest eigenvalue {ev[0]:.3e}): the shaped plant is too ill-conditioned; "
            "rescale its inputs, outputs and states (e.g. other units) and try again")


_GAP_TOL = 1e3 * np.finfo(float).eps   # an eigenvalue within this·‖·‖ of the axis is on it
_NEWTON_TOL = 1e-13                    # relative Newton correction that certifies X, Z
_NEWTON_ACCEPT = 1e-8                  # ... or the rounding level where Newton stalls, if below this
_NEWTON_MAX = 60
_GAMMA_RTOL_FLOOR = 1e-12              # gamma_min is never claimed more accurate than this


def _newton_refine(name, Abar, Gm, Qm, X):
    """Newton (Kleinman) steps ``(Ā − G X)ᵀ X⁺ + X⁺ (Ā − G X) = −(Q + X G X)`` from the
    Schur solution. Newton converges quadratically near the stabilizing solution, so a
    small last correction certifies the accuracy of X: accepted when the correction is
    below ``_NEWTON_TOL`` relative, or when it has stopped decreasing (the rounding level
    of this problem) below ``_NEWTON_ACCEPT``; returns ``(X, steps, first, last)``, the
    relative sizes of the first and the last correction."""
    first = prev = None
    for k in range(1, _NEWTON_MAX + 1):
        Ak = Abar - Gm @ X
        Xn = lyapunov(Ak.T, -(Qm + X @ Gm @ X))
        Xn = 0.5 * (Xn + Xn.T)
        if not np.isfinite(Xn).all():
            break
        dx = fro(Xn - X) / max(fro(Xn), 1e-300)
        first = dx if first is None else first
        stalled = prev is not None and dx > 0.25 * prev
        if dx <= _NEWTON_TOL or (stalled and dx <= _NEWTON_ACCEPT):
            return Xn, k, first, dx
        X, prev = Xn, dx
    raise ValueError(
        f"the NCF Riccati solution {name} could not be certified: Newton refinement of the Schur "
        f"solution did not converge to {_NEWTON_ACCEPT:g} relative in {_NEWTON_MAX} steps (first "
        f"correction {first!r}, last {prev!r}); the shaped plant is too ill-conditioned in double "
        "precision (modes or gains many decades apart): rescale its inputs, outputs and states "
        "(other units), or move weight corner frequencies closer to the plant's dynamics")


def _riccati_data(A, B, C, D):
    """``(S⁻¹ or None for D = 0, Ā, G = B S⁻¹ Bᵀ, Q = Cᵀ R⁻¹ C)`` of the module docstring."""
    m, p = B.shape[1], C.shape[0]
    if D.any():
        Si = solve(np.eye(m) + D.T @ D, np.eye(m))
        return Si, A - B @ Si @ D.T @ C, B @ Si @ B.T, C.T @ solve(np.eye(p) + D @ D.T, C)
    return None, A, B @ B.T, C.T @ C            # S = R = I


def _newton_correction(A, B, C, D, X, Z) -> float:
    """Sum of the relative sizes of one Newton (Kleinman) correction of X and of Z in the
    realization ``(A, B, C, D)`` (see :func:`_newton_refine`): the accuracy to which X, Z,
    and ``γ_min`` from them, hold in these coordinates."""
    _, Abar, Gm, Qm = _riccati_data(A, B, C, D)
    total = 0.0
    for Ab, Gq, Qq, P in ((Abar, Gm, Qm, X), (Abar.T, Qm, Gm, Z)):
        Pn = sla.solve_continuous_lyapunov((Ab - Gq @ P).T, -(Qq + P @ Gq @ P))
        total += fro(Pn - P) / max(fro(Pn), 1e-300)
    return total


def _schur_pair(A, B, C, D):
    """``(Ā, G, Q, S⁻¹ or None, X, Z)``: the NCF Riccati data and the (not yet certified)
    stabilizing solutions from one ordered real Schur form of the Hamiltonian (see the
    module docstring); ValueError when no stabilizing solution exists."""
    n = A.shape[0]
    Si, Abar, Gm, Qm = _riccati_data(A, B, C, D)
    H = np.empty((2 * n, 2 * n))
    H[:n, :n], H[:n, n:], H[n:, :n], H[n:, n:] = Abar, -Gm, -Qm, -Abar.T
    if not np.isfinite(H).all():
        raise ValueError("the NCF Hamiltonian overflows (B Bᵀ or Cᵀ C exceed the floating-point "
                         "range): the shaped plant's gain is far from 1; rescale its units")
    T, U, sdim, info, wr = _ordered_schur(H)
    gap = np.abs(wr).min(initial=np.inf)
    hn = fro(H)
    if info != 0 or sdim != n or gap <= _GAP_TOL * hn:
        raise ValueError(
            "the NCF Riccati equations have no stabilizing solution: the shaped plant "
            "has Hamiltonian eigenvalue(s) on the imaginary axis to rounding (smallest "
            f"|Re λ| = {gap:.3g} vs ‖H‖ = {hn:.3g}): an uncontrollable or unobservable "
            "mode on the stability boundary")
    # stable invariant subspace of Hᵀ: [I; Y] with T22ᵀ Y − Y T11ᵀ = −T12ᵀ
    T11, T12, T22 = T[:n, :n], T[:n, n:], T[n:, n:]
    Y, scale, info = lapack.dtrsyl(T22, T11, -T12.T, trana="T", tranb="T", isgn=-1)
    if info < 0:
        raise RuntimeError(f"LAPACK dtrsyl failed (info={info})")
    W = U[:, :n] + U[:, n:] @ (Y / scale)
    try:
        X = solve(U[:n, :n].T, U[n:, :n].T).T   # X = U2 U1⁻¹
        Z = solve(W[:n].T, W[n:].T).T            # Z = W2 W1⁻¹
    except np.linalg.LinAlgError:
        raise ValueError("the NCF Riccati equations have no stabilizing solution: the stable "
                         "invariant subspace of the Hamiltonian is not a graph (an unstable mode "
                         "that is uncontrollable or unobservable)") from None
    X = 0.5 * (X + X.T)
    Z = 0.5 * (Z + Z.T)
    if not (is_stable(Abar - Gm @ X, 0.0) and is_stable(Abar - Z @ Qm, 0.0)):
        raise ValueError("the NCF Riccati solutions are not stabilizing: the shaped plant has an "
                         "unstable mode that is uncontrollable or unobservable (to rounding)")
    return Abar, Gm, Qm, Si, X, Z


def ncf_balancing(A, B, C, D) -> tuple[np.ndarray, np.ndarray]:
    r"""State transform ``(T, T⁻¹)`` to the NCF-balanced realization ``(T⁻¹AT, T⁻¹B, CT, D)``,
    in which the Riccati solutions are equal and diagonal: ``TᵀXT = T⁻¹ZT⁻ᵀ = Σ``,
    ``Σ² = eig(XZ)`` (square-root balancing, Laub, Heath, Paige & Ward 1987, applied to the NCF
    pair as in McFarlane & Glover 1990, sec. 5). With ``X = L_x L_xᵀ``, ``Z = L_z L_zᵀ`` and
    ``L_xᵀ L_z = U Σ Vᵀ``: ``T = L_z V Σ^{-1/2}``, ``T⁻¹ = Σ^{-1/2} Uᵀ L_xᵀ``.

    The transform is computed from the Schur-form solutions, which need not be accurate: a
    badly conditioned realization (a dense change of coordinates of condition 1e6) defeats
    the Newton refinement in its own coordinates, and the balanced one is well conditioned.
    Eigenvalues of X or Z below 1e-15 of the largest (a non-minimal realization, or modes
    many decades apart) are raised to that floor: the result is a change of coordinates all
    the same, and the caller certifies what is computed in it.
    """
    *_, X, Z = _schur_pair(A, B, C, D)
    factors = []
    for name, P in (("X", X), ("Z", Z)):
        w, V = np.linalg.eigh(P)
        if not w[-1] > 0.0:
            raise ValueError(f"the NCF Riccati solution {name} is zero: nothing to balance")
        # eigenvalues below 1e-15 of the largest are rounding: raised to that floor (any
        # invertible T is a valid change of coordinates; the caller certifies the result)
        factors.append(V * np.sqrt(np.maximum(w, 1e-15 * w[-1])))
    Lx, Lz = factors
    U, sig, Vt = np.linalg.svd(Lx.T @ Lz)
    r = 1.0 / np.sqrt(sig)
    return (Lz @ Vt.T) * r[None, :], r[:, None] * (U.T @ Lx.T)


def _lambda_max_xz(X: np.ndarray, Z: np.ndarray) -> float:
    """``λmax(XZ)`` (0 if negative) for symmetric ``X ⪰ 0``, ``Z ⪰ 0``: with the Cholesky factor
    ``Z = RᵀR`` the product is similar to ``XRᵀR ~ RXRᵀ``, symmetric, so a symmetric eigensolver
    (dsyevd) gives its spectrum, cheaper and with a backward error in the symmetric class
    (Golub & Van Loan, 4th ed., sec. 8.7: the symmetric-definite product); ``Z`` singular to
    rounding (Cholesky fails): the nonsymmetric eigenvalues of ``XZ`` (dgeev), as before."""
    R, info = lapack.dpotrf(Z, lower=0, clean=1)
    if info == 0:
        M = R @ X @ R.T
        lam = float(eigvalsh(0.5 * (M + M.T))[-1]) if M.size else 0.0
    else:
        lam = float(eigvals(X @ Z).real.max(initial=0.0))
    return max(lam, 0.0)


def ncf_riccati(A, B, C, D) -> NcfRiccati:
    """Solve the NCF control/filter Riccati pair of a continuous realization.

    One ordered real Schur form of the Hamiltonian gives both solutions; each is then
    refined by Newton steps until the correction is below 1e-13 relative, which
    certifies it (and the ``γ_min`` from it). Raises ValueError, naming the cause, if no
    stabilizing solution exists or none can be certified: a Hamiltonian eigenvalue within
    ``1e3·u·‖H‖`` of the imaginary axis (a mode on the stability boundary that the input
    cannot reach or the output cannot see), residuals, ``X, Z ⪰ 0``, and ``A + BF``,
    ``A + LC`` stable with the same margin.
    """
    Abar, Gm, Qm, Si, X, Z = _schur_pair(A, B, C, D)
    X, kx, cx, ex = _newton_refine("X", Abar, Gm, Qm, X)
    Z, kz, cz, ez = _newton_refine("Z", Abar.T, Qm, Gm, Z)
    nA, nG, nQ = fro(Abar), fro(Gm), fro(Qm)
    AX, AZ, GX, ZQ = Abar.T @ X, Abar @ Z, Gm @ X, Z @ Qm   # X Ā = (Āᵀ X)ᵀ for symmetric X
    _check_solution("X", X, AX + AX.T - X @ GX + Qm, (nA, nG, nQ))
    _check_solution("Z", Z, AZ + AZ.T - ZQ @ Z + Gm, (nA, nQ, nG))
    # Ā − G X = A + BF and Ā − Z Q = A + LC stable with a margin: this certifies that X, Z
    # are the stabilizing solutions, hence (A, B) stabilizable and (C, A) detectable (a mode
    # that is uncontrollable or unobservable is an eigenvalue of A + BF, A + LC for every F, L)
    for name, Acl in (("A + BF", Abar - GX), ("A + LC", Abar - ZQ)):
        lam = eigvals(Acl)
        top = float(np.real(lam).max())
        if not top < -_GAP_TOL * max(fro(Acl), 1e-300):
            raise ValueError(
                f"the NCF Riccati solutions are not stabilizing with a margin: {name} has an "
                f"eigenvalue with real part {top:.3g} (‖{name}‖ = {fro(Acl):.3g}): the shaped "
                "plant has a mode on the stability boundary that is uncontrollable or "
                "unobservable (to rounding)")
    F = -(B.T @ X) if Si is None else -Si @ (D.T @ C + B.T @ X)
    lam = _lambda_max_xz(X, Z)
    return NcfRiccati(A, B, C, D, X, Z, F, float(np.sqrt(1.0 + lam)),
                      max(kx, kz), max(cx, cz), max(ex + ez, _GAMMA_RTOL_FLOOR))


def _continuous(M: Mats) -> Mats:
    return bilinear_to_continuous(M) if M.dt else M


def _checked(G, name: str = "G") -> Mats:
    M = to_mats(G, name)
    if M.n == 0:
        raise ValueError(f"{name} has no states (a static gain); its coprime factors and eps_max "
                         "are those of a constant, which NCF loop shaping does not use: give a dynamic system")
    check_stabilizable_detectable(M, name)
    return M


def ncf(G, *, side: Literal["right", "left"] = "right") -> tuple[control.StateSpace, control.StateSpace]:
    r"""Normalized coprime factors of ``G``.

    Right: ``G = N M⁻¹`` with ``[N; M]`` inner,

    .. math:: [N; M] = \left[\begin{array}{c|c} A + BF & B S^{-1/2} \\ \hline
              C + DF & D S^{-1/2} \\ F & S^{-1/2}\end{array}\right],
              \quad F = −S^{-1}(D^TC + B^TX).

    Left: ``G = M̃⁻¹ Ñ`` with ``[Ñ, M̃]`` co-inner, the dual construction.
    Discrete ``G`` gives discrete factors (through the bilinear map, exact).

    Examples
    --------
    >>> import control, numpy as np
    >>> N, M = ncf(control.tf([1.52], [0.009, 1, 0]))
    >>> w = 1j * 50.0
    >>> float(round(abs(N(w))**2 + abs(M(w))**2, 12))
    1.0
    """
    if side not in ("right", "left"):
        raise ValueError(f"side={side!r} is not one of ('right', 'left')")
    G = _checked(G)
    if side == "left":
        Nt, Mt = ncf(to_ss(transpose(G)), side="right")
        return (to_ss(transpose(to_mats(Nt, "N"))), to_ss(transpose(to_mats(Mt, "M"))))
    A, B, C, D, _ = _continuous(G)
    A, B, C, _ = balance(A, B, C)
    sol = ncf_riccati(A, B, C, D)
    m = B.shape[1]
    Sih = np.real(sla.sqrtm(np.linalg.inv(np.eye(m) + D.T @ D)))
    Acl = A + B @ sol.F
    N = Mats(Acl, B @ Sih, C + D @ sol.F, D @ Sih, 0.0)
    M = Mats(Acl, B @ Sih, sol.F, Sih, 0.0)
    if G.dt:
        N, M = bilinear_to_discrete(N, G.dt), bilinear_to_discrete(M, G.dt)
    return to_ss(N), to_ss(M)


def eps_max(G, *, method: Literal["riccati", "hankel"] = "riccati") -> float:
    r"""Maximum NCF stability margin ``ε_max = 1/γ_min`` of ``G``.

    ``method="riccati"``: ``γ_min = sqrt(1 + λmax(XZ))``.
    ``method="hankel"``: eq. (10), ``ε_max = sqrt(1 − ‖[N; M]‖_H²)`` with the
    Hankel norm from the Gramians of the right factors (scipy's own Riccati and
    Lyapunov solvers: an independent route).

    Examples
    --------
    >>> import control
    >>> Gs = control.tf([1.52], [0.009, 1, 0]) * control.tf([70 / 105, 70], [1])
    >>> round(eps_max(Gs), 6)          # Choi & Kim (1996) sec. 4 print 0.72
    0.712088
    """
    if method not in ("riccati", "hankel"):
        raise ValueError(f"method={method!r} is not one of ('riccati', 'hankel')")
    A, B, C, D, _ = _continuous(_checked(G))
    if method == "riccati":
        A, B, C, _ = balance(A, B, C)
        return 1.0 / ncf_riccati(A, B, C, D).gamma_min
    # Hankel route: X from scipy's generalized-Schur CARE, Gramians by Lyapunov
    m = B.shape[1]
    S = np.eye(m) + D.T @ D
    X = sla.solve_continuous_are(A, B, C.T @ C, S, s=C.T @ D)
    F = -np.linalg.solve(S, D.T @ C + B.T @ X)
    Sih = np.real(sla.sqrtm(np.linalg.inv(S)))
    Acl = A + B @ F
    Bn = B @ Sih
    Cn = np.vstack([C + D @ F, F])
    P = sla.solve_continuous_lyapunov(Acl, -Bn @ Bn.T)
    Q = sla.solve_continuous_lyapunov(Acl.T, -Cn.T @ Cn)
    h2 = np.linalg.eigvals(P @ Q).real.max(initial=0.0)
    if not h2 < 1.0:
        raise ValueError(f"Hankel norm² of the coprime factors is {h2:.6g} ≥ 1: the factorization is not normalized")
    return float(np.sqrt(1.0 - h2))
