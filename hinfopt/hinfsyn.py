r"""General H∞ output-feedback synthesis: γ-iteration and the central controller
(Glover & Doyle 1988, with ``D11 ≠ 0``).

The generalized plant (inputs ``[w (n_w); u (n_u)]``, outputs ``[z (n_z); y (n_y)]``)

.. math::
    P = \left[\begin{array}{c|cc} A & B_1 & B_2 \\ \hline C_1 & D_{11} & D_{12} \\
        C_2 & D_{21} & D_{22} \end{array}\right],
    \qquad u = K y \ \text{(the LFT convention of the H∞ literature)},

closed loop ``F_l(P, K)``. The problem is solvable at level γ (a stabilizing K with
``‖F_l(P, K)‖∞ < γ``) under the assumptions ``(A, B2)`` stabilizable, ``(C2, A)`` detectable,
``D12`` full column rank, ``D21`` full row rank and no invariant zeros of the two
off-diagonal blocks on the imaginary axis, exactly when (Glover & Doyle (1988) Theorem 3;
Zhou, Doyle & Glover, *Robust and Optimal Control* (1996), sec. 17.2):

1. ``γ > max(σ̄[D1111, D1112], σ̄[D1111ᵀ, D1121ᵀ])``,
2. ``H_X`` has no eigenvalue on the imaginary axis and ``X = Ric(H_X) ⪰ 0``,
3. ``H_Y`` has no eigenvalue on the imaginary axis and ``Y = Ric(H_Y) ⪰ 0``,
4. ``ρ(XY) < γ²``,

in the coordinates where ``D12 = [0; I]``, ``D21 = [0, I]`` and ``D22 = 0`` (orthogonal maps
of ``z`` and ``w``, which keep the norm, and invertible maps of ``u`` and ``y``, undone on the
controller; ``D22 ≠ 0`` is removed by ``K = (I + K₀D22)⁻¹K₀``). With ``D1• = [D11, D12]``,
``D•1 = [D11; D21]``, ``B = [B1, B2]``, ``C = [C1; C2]`` (Glover & Doyle eq. (7)–(12)):

.. math::
    R = D_{1\bullet}^T D_{1\bullet} - \begin{bmatrix}γ^2 I & 0\\ 0 & 0\end{bmatrix},\quad
    \tilde R = D_{\bullet 1} D_{\bullet 1}^T - \begin{bmatrix}γ^2 I & 0\\ 0 & 0\end{bmatrix},

    H_X = \begin{bmatrix} A & 0 \\ -C_1^TC_1 & -A^T\end{bmatrix}
          - \begin{bmatrix} B \\ -C_1^TD_{1\bullet}\end{bmatrix} R^{-1}
            \begin{bmatrix} D_{1\bullet}^TC_1 & B^T\end{bmatrix},\quad
    H_Y = \begin{bmatrix} A^T & 0 \\ -B_1B_1^T & -A\end{bmatrix}
          - \begin{bmatrix} C^T \\ -B_1D_{\bullet 1}^T\end{bmatrix} \tilde R^{-1}
            \begin{bmatrix} D_{\bullet 1}B_1^T & C\end{bmatrix},

    F = -R^{-1}(D_{1\bullet}^TC_1 + B^TX) = \begin{bmatrix}F_{11}\\F_{12}\\F_2\end{bmatrix},\quad
    L = -(B_1D_{\bullet 1}^T + YC^T)\tilde R^{-1} = [L_{11}\ L_{12}\ L_2].

The central controller (``Q = 0`` in the parametrization of all controllers, eq. (19)–(27)):
``D̂11 = −D1121 D1111ᵀ(γ²I − D1111 D1111ᵀ)⁻¹D1112 − D1122``,
``D̂12 D̂12ᵀ = I − D1121(γ²I − D1111ᵀD1111)⁻¹D1121ᵀ``,
``D̂21ᵀD̂21 = I − D1112ᵀ(γ²I − D1111 D1111ᵀ)⁻¹D1112`` (Cholesky factors),
``Z = (I − γ⁻²YX)⁻¹``, ``B̂2 = Z(B2 + L12)D̂12``, ``Ĉ2 = −D̂21(C2 + F12)``,
``B̂1 = −Z L2 + B̂2 D̂12⁻¹ D̂11``, ``Ĉ1 = F2 + D̂11 D̂21⁻¹ Ĉ2``,
``Â = A + BF + B̂1 D̂21⁻¹ Ĉ2``; ``K = (Â, B̂1, Ĉ1, D̂11)``.

γ_min is bracketed by bisection on conditions 1–4 (each Riccati solution checked for its
residual, symmetry and definiteness; a test that cannot be decided to rounding counts as
infeasible, so the upper end of the bracket is a level at which every condition holds).
A controller is returned only with its achieved closed-loop norm, an upper bound from
:func:`hinfopt.hinf_norm`, at most γ. Discrete plants: the balanced bilinear image (the H∞
norm and the LFT are invariant under ``s = (2/Ts)(z − 1)/(z + 1)``), the controller mapped back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import scipy.linalg as sla

from .linalg import eigvals, eigvalsh, singular_values, solve
from .norms import hinf_norm
from .systems import Mats, bilinear_to_continuous, bilinear_to_discrete, fro, to_ss

__all__ = ["HinfSynthesis", "hinfsyn", "hinf_gamma_bracket", "lft", "closed_loop_norm"]


@dataclass(frozen=True)
class HinfSynthesis:
    """Result of :func:`hinfsyn` (matrices in the plant's own time base).

    Attributes
    ----------
    K : Mats
        Central controller, ``u = K y`` (positive-feedback LFT convention, ``F_l(P, K)``).
    gamma : float
        The level the controller was designed for.
    gamma_min, gamma_min_lower : float
        Bracket of the optimal level: conditions 1–4 hold at ``gamma_min`` and fail at
        ``gamma_min_lower``.
    achieved : float
        Upper bound of ``‖F_l(P, K)‖∞`` (≤ gamma).
    """

    K: Mats
    gamma: float
    gamma_min: float
    gamma_min_lower: float
    achieved: float


def lft(P: Mats, nu: int, ny: int, K: Mats) -> Mats:
    """Lower LFT ``F_l(P, K)`` with ``u = K y`` (the last ``nu`` inputs and ``ny`` outputs
    of P are the control input and the measurement); ValueError if ill-posed."""
    A, B, C, D = P[:4]
    nw, nz = B.shape[1] - nu, C.shape[0] - ny
    B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
    D11, D12, D21, D22 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]
    Ak, Bk, Ck, Dk = K[:4]
    E = np.eye(nu) - Dk @ D22
    if np.linalg.cond(E) > 1e12:
        raise ValueError("the closed loop F_l(P, K) is ill-posed: I - D_K D22 is singular")
    Ei = np.linalg.inv(E)
    # u = Ei (Dk C2 x + Ck xk + Dk D21 w)
    Ux, Uk, Uw = Ei @ Dk @ C2, Ei @ Ck, Ei @ Dk @ D21
    Yx, Yk, Yw = C2 + D22 @ Ux, D22 @ Uk, D21 + D22 @ Uw
    Acl = np.block([[A + B2 @ Ux, B2 @ Uk], [Bk @ Yx, Ak + Bk @ Yk]])
    Bcl = np.vstack([B1 + B2 @ Uw, Bk @ Yw])
    Ccl = np.hstack([C1 + D12 @ Ux, D12 @ Uk])
    Dcl = D11 + D12 @ Uw
    return Mats(Acl, Bcl, Ccl, Dcl, P.dt)


class _Normalized:
    """The plant in Glover & Doyle's coordinates: ``D12 = [0; I]``, ``D21 = [0, I]``,
    ``D22 = 0`` (``z̄ = Θ12ᵀ z``, ``u = R12 ū``, ``w = Θ21 w̄``, ``ȳ = L21 y``)."""

    def __init__(self, P: Mats, nu: int, ny: int):
        A, B, C, D = P[:4]
        n = A.shape[0]
        nw, nz = B.shape[1] - nu, C.shape[0] - ny
        if nu < 1 or ny < 1 or nw < ny or nz < nu:
            raise ValueError(
                f"the generalized plant must have n_w >= n_y >= 1 and n_z >= n_u >= 1; got "
                f"n_w={nw}, n_y={ny}, n_z={nz}, n_u={nu}")
        B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
        D11, D12, D21 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw]
        self.D22 = D[nz:, nw:]
        U, s, Vt = np.linalg.svd(D12)
        if s[-1] <= 1e-10 * max(s[0], 1e-300):
            raise ValueError(f"D12 does not have full column rank (singular values {s}): every control "
                             "input must reach the performance output directly (e.g. a weight on u)")
        theta12 = np.hstack([U[:, nu:], U[:, :nu]])
        self.R12 = Vt.T / s
        U2, s2, Vt2 = np.linalg.svd(D21)
        if s2[-1] <= 1e-10 * max(s2[0], 1e-300):
            raise ValueError(f"D21 does not have full row rank (singular values {s2}): every measurement "
                             "must carry noise from an exogenous input")
        V = Vt2.T
        theta21 = np.hstack([V[:, ny:], V[:, :ny]])
        self.L21 = (U2 / s2).T
        self.A = A
        self.B1, self.B2 = B1 @ theta21, B2 @ self.R12
        self.C1, self.C2 = theta12.T @ C1, self.L21 @ C2
        self.D11 = theta12.T @ D11 @ theta21
        self.n, self.nw, self.nz, self.nu, self.ny = n, nw, nz, nu, ny
        p1, m1 = nz - nu, nw - ny
        self.D1111, self.D1112 = self.D11[:p1, :m1], self.D11[:p1, m1:]
        self.D1121, self.D1122 = self.D11[p1:, :m1], self.D11[p1:, m1:]
        self.D12 = np.vstack([np.zeros((p1, nu)), np.eye(nu)])
        self.D21 = np.hstack([np.zeros((ny, m1)), np.eye(ny)])

    def gamma_d(self) -> float:
        """Condition 1: the level must exceed this."""
        top = np.hstack([self.D1111, self.D1112])
        left = np.vstack([self.D1111, self.D1121]).T
        vals = [float(singular_values(M)[0]) for M in (top, left) if M.size]
        return max(vals, default=0.0)


_GAP_TOL = 1e-10          # a Hamiltonian eigenvalue within this·‖H‖ of the axis is on it
_RES_TOL = 1e-8           # relative Riccati residual that counts as a solution
_PSD_TOL = 1e-9           # X ⪰ 0: smallest eigenvalue >= -this·max(λmax, 1)
_COND_MAX = 1e12          # the stable subspace must be a well-conditioned graph


def _ric(H: np.ndarray, Abar, Q, G, q_scale: float):
    """Stabilizing solution of ``Āᵀ X + X Ā + Q − X G X = 0`` from the Hamiltonian ``H``
    (ordered Schur), or ``(None, reason)``. ``q_scale``: the size of the terms that form Q
    (Q may cancel to rounding, and then so does X)."""
    n = H.shape[0] // 2
    if not np.isfinite(H).all():
        return None, "the Hamiltonian overflows"
    try:
        _, U, sdim = sla.schur(H, output="real", sort="lhp")
    except np.linalg.LinAlgError:       # the reordering failed: eigenvalues at the axis to rounding
        return None, "the Hamiltonian has eigenvalues on the imaginary axis (to rounding)"
    hn = fro(H)
    if sdim != n or np.abs(eigvals(H).real).min(initial=np.inf) <= _GAP_TOL * hn:
        return None, "the Hamiltonian has eigenvalues on the imaginary axis"
    U1, U2 = U[:n, :n], U[n:, :n]
    if np.linalg.cond(U1) > _COND_MAX:
        return None, "the stable invariant subspace is not a graph (the solution is unbounded)"
    lag = fro(U1.T @ U2 - U2.T @ U1)     # the subspace of a Hamiltonian is Lagrangian: 0 to rounding
    X = solve(U1.T, U2.T).T
    X = 0.5 * (X + X.T)
    nX = fro(X)
    res = Abar.T @ X
    res = res + res.T + Q - X @ G @ X
    rel = fro(res) / max(2 * fro(Abar) * nX + nX ** 2 * fro(G) + max(fro(Q), q_scale), 1e-300)
    if lag > 1e-8 or rel > _RES_TOL:
        return None, f"the Riccati solution is inaccurate (residual {rel:.1e}, subspace not Lagrangian by {lag:.1e})"
    return X, ""


class _Level:
    """Conditions 1–4 at one γ, and what the central controller needs."""

    def __init__(self, N: _Normalized, gamma: float):
        self.gamma = gamma
        self.ok, self.reason = False, ""
        g2 = gamma ** 2
        if not gamma > N.gamma_d() * (1 + 1e-12):
            self.reason = f"gamma <= {N.gamma_d():.6g}, the norm bound of D11 that no controller can change"
            return
        A, B1, B2, C1, C2 = N.A, N.B1, N.B2, N.C1, N.C2
        n, nw, nz = N.n, N.nw, N.nz
        B, C = np.hstack([B1, B2]), np.vstack([C1, C2])
        D1d = np.hstack([N.D11, N.D12])
        Dd1 = np.vstack([N.D11, N.D21])
        R = D1d.T @ D1d
        R[:nw, :nw] -= g2 * np.eye(nw)
        Rt = Dd1 @ Dd1.T
        Rt[:nz, :nz] -= g2 * np.eye(nz)
        try:
            RiS = solve(R, np.hstack([D1d.T @ C1, B.T]))      # R⁻¹ [D1•ᵀC1, Bᵀ]
            RtiS = solve(Rt, np.hstack([Dd1 @ B1.T, C]))       # R̃⁻¹ [D•1B1ᵀ, C]
        except np.linalg.LinAlgError:
            self.reason = "R or R~ is singular"
            return
        # X: Āᵀ X + X Ā + Q − X G X = 0 with Ā = A − B R⁻¹D1•ᵀC1, G = B R⁻¹Bᵀ,
        #    Q = C1ᵀC1 − C1ᵀD1• R⁻¹ D1•ᵀC1 (the Hamiltonian H_X above)
        Ax = A - B @ RiS[:, :n]
        Gx = B @ RiS[:, n:]
        Qx = C1.T @ C1 - C1.T @ D1d @ RiS[:, :n]
        Gx, Qx = 0.5 * (Gx + Gx.T), 0.5 * (Qx + Qx.T)
        Ay = A.T - C.T @ RtiS[:, :n]
        Gy = C.T @ RtiS[:, n:]
        Qy = B1 @ B1.T - B1 @ Dd1.T @ RtiS[:, :n]
        Gy, Qy = 0.5 * (Gy + Gy.T), 0.5 * (Qy + Qy.T)
        HX = np.block([[Ax, -Gx], [-Qx, -Ax.T]])
        HY = np.block([[Ay, -Gy], [-Qy, -Ay.T]])
        X, why = _ric(HX, Ax, Qx, Gx, fro(C1) ** 2)
        if X is None:
            self.reason = "X: " + why
            return
        Y, why = _ric(HY, Ay, Qy, Gy, fro(B1) ** 2)
        if Y is None:
            self.reason = "Y: " + why
            return
        for name, M in (("X", X), ("Y", Y)):
            ev = eigvalsh(M)
            if ev.size and ev[0] < -_PSD_TOL * max(ev[-1], 1.0):
                self.reason = f"{name} is not positive semidefinite (smallest eigenvalue {ev[0]:.3g})"
                return
        rho = float(np.abs(eigvals(X @ Y)).max(initial=0.0))
        if not rho < g2 * (1 - 1e-10):
            self.reason = f"rho(XY) = {rho:.10g} is not below gamma^2 = {g2:.10g}"
            return
        self.X, self.Y = X, Y
        self.F = -solve(R, D1d.T @ C1 + B.T @ X)
        self.L = -solve(Rt.T, (B1 @ Dd1.T + Y @ C.T).T).T
        self.ok = True


def _central(N: _Normalized, lev: _Level) -> Mats:
    """Glover & Doyle (1988) eq. (19)–(27), Q = 0, mapped back to the plant's u and y."""
    g2 = lev.gamma ** 2
    p1, m1, nu, ny, n = N.nz - N.nu, N.nw - N.ny, N.nu, N.ny, N.n
    D1111, D1112, D1121, D1122 = N.D1111, N.D1112, N.D1121, N.D1122
    F, L, X, Y = lev.F, lev.L, lev.X, lev.Y
    F12, F2 = F[m1:N.nw], F[N.nw:]
    L12, L2 = L[:, p1:N.nz], L[:, N.nz:]
    Mo = g2 * np.eye(p1) - D1111 @ D1111.T
    Mi = g2 * np.eye(m1) - D1111.T @ D1111
    Dh11 = -D1121 @ D1111.T @ solve(Mo, D1112) - D1122 if p1 else -D1122
    S12 = np.eye(nu) - (D1121 @ solve(Mi, D1121.T) if m1 else 0.0)
    S21 = np.eye(ny) - (D1112.T @ solve(Mo, D1112) if p1 else 0.0)
    Dh12 = np.linalg.cholesky(0.5 * (S12 + S12.T))
    Dh21 = np.linalg.cholesky(0.5 * (S21 + S21.T)).T
    Zi = np.eye(n) - (Y @ X) / g2
    B = np.hstack([N.B1, N.B2])
    Bh2 = solve(Zi, (N.B2 + L12) @ Dh12)
    Ch2 = -Dh21 @ (N.C2 + F12)
    Bh1 = -solve(Zi, L2) + Bh2 @ solve(Dh12, Dh11)
    Ch1 = F2 + Dh11 @ solve(Dh21, Ch2)
    Ah = N.A + B @ F + Bh1 @ solve(Dh21, Ch2)
    # back to the plant's u = R12 ū and y (ȳ = L21 y)
    Ak, Bk, Ck, Dk = Ah, Bh1 @ N.L21, N.R12 @ Ch1, N.R12 @ Dh11 @ N.L21
    if N.D22.any():                      # u = (I + K₀ D22)⁻¹ K₀ y
        M = np.eye(nu) + Dk @ N.D22
        Ck, Dk = solve(M, Ck), solve(M, Dk)
        Ak = Ak - Bk @ N.D22 @ Ck
        Bk = Bk - Bk @ N.D22 @ Dk
    return Mats(Ak, Bk, Ck, Dk, 0.0)


_STRICT = 1e3 * np.finfo(float).eps     # stability needs this relative margin from the boundary


def closed_loop_norm(M: Mats) -> float:
    """Upper bound of the H∞ norm of a closed loop (:func:`hinfopt.hinf_norm`), ``inf`` unless
    its poles are ``1e3·u·max(‖A‖, 1)`` inside the stability boundary."""
    if M.n:
        lam = eigvals(M.A)
        tol = _STRICT * max(fro(M.A), 1.0)
        inside = np.abs(lam).max() < 1.0 - _STRICT if M.dt else lam.real.max() < -tol
        if not inside:
            return math.inf
    return float(hinf_norm(to_ss(M)))


def hinf_gamma_bracket(P: Mats, nu: int, ny: int, *, rtol: float = 1e-9) -> tuple[float, float]:
    """Bracket ``(lower, upper)`` of the optimal H∞ level of ``P`` (continuous ``Mats``) by
    bisection on the existence conditions (see the module docstring), ``upper/lower − 1 ≤ rtol``.

    ValueError when no level up to 1e12 passes (the assumptions fail: a mode that no
    controller stabilizes, or an invariant zero on the imaginary axis)."""
    N = _Normalized(P, nu, ny)
    return _bracket(N, rtol)[:2]


def _bracket(N: _Normalized, rtol: float):
    gd = N.gamma_d()
    hi = max(1.0, 2.0 * gd)
    lev = _Level(N, hi)
    for _ in range(45):
        if lev.ok:
            break
        hi *= 2.0
        lev = _Level(N, hi)
    else:
        raise ValueError(f"no H∞ controller exists for any level up to {hi:.3g} ({lev.reason}): the "
                         "generalized plant violates the assumptions (a mode that the control input "
                         "cannot stabilize or the measurement cannot detect, or a zero on the "
                         "imaginary axis)")
    # a lower end that fails: gd itself (condition 1 is strict), or halve from hi while it passes
    lo, probe = gd, hi / 2.0
    while probe > gd * (1 + 1e-12):
        trial = _Level(N, probe)
        if not trial.ok:
            lo = probe
            break
        hi, lev, probe = probe, trial, probe / 2.0
        if probe < 1e-12:
            raise ValueError("the H∞ level passes the existence conditions down to 1e-12: the "
                             "generalized plant has no performance output that the exogenous input reaches")
    best = lev
    while hi > lo * (1 + rtol):
        mid = math.sqrt(lo * hi)
        trial = _Level(N, mid)
        if trial.ok:
            hi, best = mid, trial
        else:
            lo = mid
    return lo, hi, best


def hinfsyn(P: Mats, nu: int, ny: int, *, gamma: float | None = None, gamma_rel: float | None = None,
            rtol: float = 1e-9) -> HinfSynthesis:
    """γ-iteration and the central controller of a generalized plant (see the module docstring).

    Parameters
    ----------
    P : Mats
        Generalized plant, inputs ``[w; u]``, outputs ``[z; y]``, continuous (dt = 0) or
        discrete (dt = Ts; synthesized on the balanced bilinear image, controller mapped back).
    nu, ny : int
        Numbers of control inputs and measurements (the last ones).
    gamma, gamma_rel : float, optional
        Absolute level, or level relative to the computed ``gamma_min`` (at most one;
        neither: ``gamma_rel = 1.1``).
    rtol : float
        Relative width of the ``gamma_min`` bracket.

    Returns
    -------
    HinfSynthesis
        Only when the achieved norm (upper bound) is at most γ; otherwise ValueError.
    """
    dt = P.dt or 0.0
    Pc = bilinear_to_continuous(P._replace(dt=dt)) if dt else P._replace(dt=0.0)
    N = _Normalized(Pc, nu, ny)
    lo, hi, _ = _bracket(N, rtol)
    if gamma is None:
        gamma = (1.1 if gamma_rel is None else gamma_rel) * hi
    if not gamma > hi * (1 + 1e-9):
        raise ValueError(f"gamma={gamma:.10g} is not above gamma_min={hi:.10g}")
    lev = _Level(N, gamma)
    if not lev.ok:
        raise ValueError(f"the existence conditions fail at gamma={gamma:.10g} although they hold at "
                         f"gamma_min={hi:.10g} ({lev.reason}): the problem is too ill-conditioned")
    K = _central(N, lev)
    if dt:
        K = bilinear_to_discrete(K, dt)
    achieved = closed_loop_norm(lft(P._replace(dt=dt), nu, ny, K))
    if not achieved <= gamma:
        raise ValueError(
            f"the central controller at gamma={gamma:.10g} could not be certified: the closed loop's "
            f"H∞ norm is {achieved:.10g} (upper bound)" + (" (not stable with a margin)" if math.isinf(achieved)
                                                            else "")
            + f"; gamma_min={hi:.10g}. Choose a level further above gamma_min or rescale the plant")
    return HinfSynthesis(K._replace(dt=dt), float(gamma), float(hi), float(lo), float(achieved))
