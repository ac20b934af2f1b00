r"""Differentiable 2-DOF NCF synthesis in CasADi: the chain of :mod:`hinfopt.twodof` as one graph.

``θ = (W1 parameters), ε, ρ, ω_b → Gs(θ) → Z_s → P(θ, ρ, ω_b) → X∞(γ) → K_inf → K = W1 K_inf
diag(W_i, I) → Tustin K_d``, so that the tuner (:mod:`hinfopt.tuning`) gets exact first
derivatives of the 2-DOF controller, of ``γ_min`` of the generalized plant and of the DC
prefilter ``W_i``.

Steps
-----
1. **Shaped plant** ``Gs = G W1`` by the weight class (as :mod:`hinfopt.casadi_synthesis`); it
   must be strictly proper (``D_s = 0``, e.g. any proper W1 on a strictly proper G). Then
   ``D12 = [I; 0; 0]`` and ``D21 = diag(ρI, I)`` in the generalized plant of
   Skogestad & Postlethwaite eq. (9.87)–(9.88) (:mod:`hinfopt.twodof`), and Glover & Doyle's
   normalization is exact for every θ: ``z̄ = [y_s; e; u_s]`` (a permutation), ``ȳ = D21⁻¹ y``,
   with no ``w1`` block (``n_w = n_y = 2p``).
2. **NCF balancing and Z_s** by the held balancing transform and the Newton rootfinder of
   :mod:`hinfopt.casadi_synthesis` (steps 2–3 there).
3. **Reference model** ``T_ref = ω_b/(s + ω_b)`` or ``ω_b²/(s² + 2ζω_b s + ω_b²)`` per axis,
   realized with entries proportional to ω_b (states ``y`` and ``ẏ/ω_b``).
4. **X∞ at the design level** ``γ = 1/ε``: ``Āᵀ X + X Ā + Q − X G X = 0`` with the matrices of
   :mod:`hinfopt.hinfsyn` (``H_X``), solved numerically (ordered Schur, held) and refined by
   Newton on the residual scaled by ``ω0·max(‖X‖, 1)``; the implicit function theorem gives its
   derivative. Likewise ``Y∞`` (zero for this plant: ``A − B1 D21⁻¹ C2 = diag(A_s − Z_sC_sᵀC_s, A_r)``
   is stable and its ``Q`` vanishes, so ``ρ(XY) < γ²`` never binds).
5. **γ_min** is where ``X∞`` ceases to exist: its stable Hamiltonian subspace ``[U1; U2]`` loses
   the graph property, ``det U1 = 0``. ``W = U1 U2⁻¹ = X∞⁻¹`` stays finite there and solves
   ``Ā W + W Āᵀ + W Q W − G = 0``, so ``γ_min`` is the root of ``f(γ) = λ_min(W(γ))``. At the
   γ-iteration's ``γ0`` (:func:`hinfopt.hinfsyn.hinf_gamma_bracket`, held) one Newton step
   ``γ_min = γ0 − f(γ0)/f'(γ0)`` with ``f'`` held gives the value and, by the implicit function
   theorem, the exact first derivative ``−∂f/∂θ / f'`` (where ``λ_min`` is simple; for identical
   decoupled axes it is repeated and the derivative is one element of the subgradient). Where ``γ_min`` is set by another
   condition (a Hamiltonian eigenvalue on the axis) the outputs are NaN: the tuner refuses such a
   start point and IPOPT steps back from such an iterate.
6. **Central controller** (Glover & Doyle (1988) eq. (19)–(27), ``Q = 0``); with no ``w1`` block
   and ``D1122 = 0``: ``D̂11 = 0``, ``D̂12 = I``, ``D̂21`` cancels, and
   ``K̄ = (A + BF + Ẑ L2 (C̄2 + F12), −Ẑ L2, F2, 0)``, ``Ẑ = (I − γ⁻²YX)⁻¹``; ``K_inf`` takes
   ``[β; y_s]`` through ``D21⁻¹`` (positive-feedback LFT ``u_s = K_inf [β; y_s]``).
7. ``K = W1 K_inf`` (the weight class), ``W_i = T(0)⁻¹`` with ``T(0)`` the DC gain from r to y of
   the loop with G (``T_ref(0) = I``), ``K = [K_r W_i, K_2]`` and Tustin.

Sign: ``u = K [r; y] = K_r r − K_y y`` with ``K_y = −K[:, p:]``, **negative feedback** (as
:attr:`hinfopt.TwoDofDesign.K_y`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import control
import numpy as np
import scipy.linalg as sla

from .casadi_synthesis import (CasadiSynthesis, _NumericCallback, _ncf_balancing, _riccati_rootfinder,
                               _unvech, _vech, spectral_radius, tustin)
from .hinfsyn import _bracket, _Normalized, _ric
from .systems import Mats

__all__ = ["casadi_synthesis_2dof"]

_NEWTON_OPTS = {"abstol": 1e-13, "abstolStep": 1e-16, "max_iter": 50, "error_on_fail": False}
_GAP_TOL = 1e-8           # a Hamiltonian eigenvalue this close to the axis (relative) at γ_min: refuse
_U2_COND_MAX = 1e10       # W = U1 U2⁻¹ must be well defined at γ_min


def _reference_ca(kind: str, zeta: float | None, wb, p: int):
    """``T_ref`` of p axes, entries proportional to ω_b (``x = [y, ẏ/ω_b]`` per axis)."""
    if kind == "first_order":
        a, b, c = ca.DM([[-1.0]]), ca.DM([[1.0]]), ca.DM([[1.0]])
    elif kind == "second_order":
        a, b, c = ca.DM([[0.0, 1.0], [-1.0, -2.0 * zeta]]), ca.DM([[0.0], [1.0]]), ca.DM([[1.0, 0.0]])
    else:
        raise ValueError(f"reference model type {kind!r}: 'first_order' or 'second_order'")
    eye = ca.DM.eye(p)
    return wb * ca.kron(eye, a), wb * ca.kron(eye, b), ca.kron(eye, c)


def _x_riccati_data(A, B1, B2, C1, D11, D12, gamma):
    """``Ā, G, Q`` of the X-Riccati equation (:mod:`hinfopt.hinfsyn`, ``H_X``), with ``R`` and
    ``D1• = [D11, D12]``. The Y-Riccati data (``H_Y``: ``Ā, G, Q``, ``R̃`` and ``D•1ᵀ``) are those
    of the dual plant, ``_x_riccati_data(Aᵀ, C1ᵀ, C2ᵀ, B1ᵀ, D11ᵀ, D21ᵀ, γ)``."""
    nw, nu = B1.shape[1], B2.shape[1]
    B = ca.horzcat(B1, B2)
    D1d = ca.horzcat(D11, D12)
    R = D1d.T @ D1d - ca.diagcat(gamma ** 2 * ca.DM.eye(nw), ca.DM.zeros(nu, nu))
    RiS = ca.solve(R, ca.horzcat(D1d.T @ C1, B.T))
    n = A.shape[0]
    Ax = A - B @ RiS[:, :n]
    Gx = B @ RiS[:, n:]
    Qx = C1.T @ C1 - C1.T @ D1d @ RiS[:, :n]
    return Ax, 0.5 * (Gx + Gx.T), 0.5 * (Qx + Qx.T), R, D1d


def _ric_numeric(Abar, G, Q, q_scale):
    """Packed ``[vech X, scale]``: the stabilizing solution (``_ric`` of :mod:`hinfopt.hinfsyn`;
    ``q_scale`` the size of the terms that form Q), NaN when there is none (the evaluation point
    has no design), and the residual scale."""
    n = Abar.shape[0]
    H = np.block([[Abar, -G], [-Q, -Abar.T]])
    X, _ = _ric(H, Abar, Q, G, float(q_scale[0, 0]))
    nv = n * (n + 1) // 2
    if X is None:
        return np.full(nv + 1, np.nan)
    scale = max(np.linalg.norm(Abar), 1e-300) * max(np.linalg.norm(X), 1.0)
    return np.concatenate([_vech_np(X), [scale]])


def _vech_np(M: np.ndarray) -> np.ndarray:
    n = M.shape[0]
    return np.array([M[i, j] for j in range(n) for i in range(j, n)])


def _inverse_subspace(Abar, G, Q):
    """Packed ``[vech W, v, scale]`` at γ0 ≈ γ_min: ``W = U1 U2⁻¹`` from the stable subspace of
    ``H_X``, ``v`` the unit eigenvector of its smallest eigenvalue (see the module docstring);
    NaN where γ_min is not of that kind (an eigenvalue of ``H_X`` at the axis, or ``U2`` singular)."""
    n = Abar.shape[0]
    nv = n * (n + 1) // 2
    H = np.block([[Abar, -G], [-Q, -Abar.T]])
    if not np.isfinite(H).all():
        return np.full(nv + n + 1, np.nan)
    try:
        _, U, sdim = sla.schur(H, output="real", sort="lhp")
    except np.linalg.LinAlgError:
        return np.full(nv + n + 1, np.nan)
    lam = np.linalg.eigvals(H)
    U1, U2 = U[:n, :n], U[n:, :n]
    if (sdim != n or np.abs(lam.real).min() <= _GAP_TOL * np.linalg.norm(H)
            or np.linalg.cond(U2) > _U2_COND_MAX):
        return np.full(nv + n + 1, np.nan)
    W = np.linalg.solve(U2.T, U1.T).T
    W = 0.5 * (W + W.T)
    ev, V = np.linalg.eigh(W)
    scale = max(np.linalg.norm(Abar), 1e-300) * max(np.linalg.norm(W), 1e-300)
    return np.concatenate([_vech_np(W), V[:, 0], [scale]])


def _are_rootfinder(name: str, n: int, inverse: bool = False) -> ca.Function:
    """Newton on ``Āᵀ X + X Ā + Q − X G X`` (or, ``inverse``, ``Ā W + W Āᵀ + W Q W − G``), scaled."""
    nv = n * (n + 1) // 2
    w = ca.SX.sym("w", nv)
    A, G, Q = ca.SX.sym("A", n, n), ca.SX.sym("G", n, n), ca.SX.sym("Q", n, n)
    s = ca.SX.sym("s")
    X = _unvech(w, n)
    res = A @ X + X @ A.T + X @ Q @ X - G if inverse else A.T @ X + X @ A + Q - X @ G @ X
    g = ca.Function(name + "_res", [w, ca.vertcat(ca.vec(A), ca.vec(G), ca.vec(Q), s)], [_vech(res) / s])
    return ca.rootfinder(name, "newton", g, _NEWTON_OPTS)


def casadi_synthesis_2dof(plant, weight_class, *, Ts: float, reference_type: str,
                          damping: float | None = None) -> CasadiSynthesis:
    r"""Build the differentiable 2-DOF synthesis ``(θ, ε, ρ, ω_b) → K`` for ``plant``.

    Parameters
    ----------
    plant : control.StateSpace
        Continuous plant ``G`` (p × m, strictly proper after shaping).
    weight_class : weight class or object with ``names``, ``shape_ca``, ``controller_ca``
        The input weight W1 (:mod:`hinfopt.weights`).
    Ts : float
        Sample time of the Tustin discretization (s).
    reference_type, damping :
        ``"first_order"`` or ``"second_order"`` (with ζ) as in ``[two_dof].reference_model``.

    Returns
    -------
    CasadiSynthesis
        Its ``function`` takes ``(theta, eps, rho, wb)``. Outputs: ``gamma_min``, ``eps_max`` (``1/γ_min``), ``AK, BK, CK, DK`` (the feedback part
        ``K_y``, negative feedback, continuous), ``Ad, Bd, Cd, Dd`` (its Tustin image),
        ``Ad2, Bd2, Cd2, Dd2`` (the whole ``K = [K_r, −K_y]`` on ``[r; y]``, Tustin),
        ``K_r0`` (``K_r(0)``), ``Wi`` and ``fastest_pole`` (largest ``|λ|`` of K's A, rad/s).
    """
    if not isinstance(plant, control.StateSpace) or plant.dt not in (0, None):
        raise TypeError(f"plant must be a continuous control.StateSpace, got {plant!r}")
    if not (isinstance(Ts, (int, float)) and np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts={Ts!r} must be a finite sample time > 0 (s)")
    A0, B0, C0, D0 = (ca.DM(np.asarray(x, float)) for x in (plant.A, plant.B, plant.C, plant.D))
    p, m = plant.noutputs, plant.ninputs
    n1 = len(weight_class.names)
    theta, eps, rho, wb = ca.MX.sym("theta", n1), ca.MX.sym("eps"), ca.MX.sym("rho"), ca.MX.sym("wb")
    As, Bs, Cs, Ds = weight_class.shape_ca(A0, B0, C0, D0, theta)
    d_of = ca.Function("shaped_feedthrough", [theta], [Ds])
    if any(np.any(np.asarray(d_of(np.full(n1, c)))) for c in (1.0, 2.0)):
        raise ValueError("the differentiable 2-DOF synthesis needs a strictly proper shaped plant "
                         "Gs = G W1 (D_s = 0): use a proper W1 on a strictly proper plant")
    ns = As.shape[0]
    keep: list[Any] = []

    # 2. NCF balancing of Gs, Z_s (the first Riccati pair of casadi_synthesis)
    bal = _NumericCallback("ncf_balancing_2dof", _ncf_balancing, [(ns, ns), (ns, m), (p, ns), (p, m)],
                           2 * ns * ns + ns + 1)
    keep.append(bal)
    pk = bal(As, Bs, Cs, Ds)
    T = ca.reshape(pk[:ns * ns], ns, ns)
    Ti = ca.reshape(pk[ns * ns:2 * ns * ns], ns, ns)
    sig, om = pk[2 * ns * ns:2 * ns * ns + ns], pk[-1]
    Ab, Bb, Cb = Ti @ As @ T, Ti @ Bs, Cs @ T
    rf = _riccati_rootfinder(ns, m, p)
    keep.append(rf)
    w0 = ca.vertcat(_vech(ca.diag(sig)), _vech(ca.diag(sig)))
    wz = rf(w0, ca.vertcat(ca.vec(Ab), ca.vec(Bb), ca.vec(Cb), ca.vec(ca.DM.zeros(p, m)), om))
    nvs = ns * (ns + 1) // 2
    Zs = _unvech(wz[nvs:], ns)

    # 3.–4. reference model and the normalized generalized plant
    Ar, Br, Cr = _reference_ca(reference_type, damping, wb, p)
    nr = Ar.shape[0]
    n = ns + nr
    Zp = ca.DM.zeros
    A = ca.diagcat(Ab, Ar)
    # reference states scaled by ρ² (x_r = x_r'/ρ²): the X-Riccati block of x_r grows like ρ⁴, so
    # in these coordinates X and W = X⁻¹ stay balanced for small ρ (the outputs do not depend on it)
    B1 = ca.vertcat(ca.horzcat(Zp(ns, p), Zs @ Cb.T), ca.horzcat(rho ** 2 * Br, Zp(nr, p)))
    B2 = ca.vertcat(Bb, Zp(nr, m))
    C1 = ca.vertcat(ca.horzcat(Cb, Zp(p, nr)), ca.horzcat(rho * Cb, -Cr), Zp(m, n))   # z̄ = [y_s; e; u_s]
    D11 = ca.vertcat(ca.horzcat(Zp(p, p), ca.DM.eye(p)), ca.horzcat(Zp(p, p), rho * ca.DM.eye(p)), Zp(m, 2 * p))
    D12 = ca.vertcat(Zp(2 * p, m), ca.DM.eye(m))
    L21 = ca.diagcat(ca.DM.eye(p) / rho, ca.DM.eye(p))                     # ȳ = D21⁻¹ y
    C2u = ca.vertcat(Zp(p, n), ca.horzcat(Cb, Zp(p, nr)))                 # measurements [β; y_s]
    C2 = L21 @ C2u
    D21 = ca.DM.eye(2 * p)

    # the same plant, un-normalized, for the γ-iteration (hinfsyn's own normalization)
    Pfun = ca.Function("P2dof", [theta, rho, wb], [A, ca.horzcat(B1, B2), ca.vertcat(C1, C2u),
                                                     ca.vertcat(ca.horzcat(D11, D12),
                                                                ca.horzcat(ca.diagcat(rho * ca.DM.eye(p), ca.DM.eye(p)),
                                                                           Zp(2 * p, m)))])

    def gamma_iteration(A_, B_, C_, D_):
        try:
            N = _Normalized(Mats(A_, B_, C_, D_, 0.0), m, 2 * p)
            return np.array([_bracket(N, 1e-10)[1]])
        except (ValueError, np.linalg.LinAlgError):      # no level exists here: no design at this point
            return np.array([np.nan])

    nB, nC = 2 * p + m, 2 * p + m + 2 * p
    git = _NumericCallback("gamma_iteration_2dof", gamma_iteration, [(n, n), (n, nB), (nC, n), (nC, nB)], 1)
    keep.append(git)
    Pa, Pb, Pc, Pd = Pfun(theta, rho, wb)
    gamma0 = git(Pa, Pb, Pc, Pd)

    nv = n * (n + 1) // 2
    rx = _are_rootfinder("x_riccati_2dof", n)
    rw = _are_rootfinder("w_riccati_2dof", n, inverse=True)
    keep += [rx, rw]
    ric_cb = _NumericCallback("ric_2dof", _ric_numeric, [(n, n)] * 3 + [(1, 1)], nv + 1)
    inv_cb = _NumericCallback("inverse_subspace_2dof", _inverse_subspace, [(n, n)] * 3, nv + n + 1)
    keep += [ric_cb, inv_cb]

    # 5. γ_min: one Newton step on f(γ) = λ_min(W(γ)) from the held γ0, with f' held
    g = ca.MX.sym("g")
    Axg, Gxg, Qxg = _x_riccati_data(A, B1, B2, C1, D11, D12, g)[:3]
    pw = inv_cb(Axg, Gxg, Qxg)
    v = pw[nv:nv + n]
    Wg = _unvech(rw(pw[:nv], ca.vertcat(ca.vec(Axg), ca.vec(Gxg), ca.vec(Qxg), pw[-1])), n)
    fg = v.T @ Wg @ v
    f_fun = ca.Function("lambda_min_w", [g, theta, rho, wb], [fg, ca.jacobian(fg, g)])

    def f_slope(g_, th_, rho_, wb_):
        return np.array([float(f_fun(float(g_[0, 0]), th_, float(rho_[0, 0]), float(wb_[0, 0]))[1])])

    slope_cb = _NumericCallback("lambda_min_slope", f_slope, [(1, 1), (n1, 1), (1, 1), (1, 1)], 1)
    keep.append(slope_cb)
    f0 = f_fun(gamma0, theta, rho, wb)[0]
    gamma_min = gamma0 - f0 / slope_cb(gamma0, theta, rho, wb)

    # 4. X∞ and Y∞ at γ = 1/ε
    gam = 1 / eps
    Ax, Gx, Qx, R, D1d = _x_riccati_data(A, B1, B2, C1, D11, D12, gam)
    px = ric_cb(Ax, Gx, Qx, ca.sumsqr(C1))
    X = _unvech(rx(px[:nv], ca.vertcat(ca.vec(Ax), ca.vec(Gx), ca.vec(Qx), px[-1])), n)
    Ay, Gy, Qy, Rt, Dd1T = _x_riccati_data(A.T, C1.T, C2.T, B1.T, D11.T, D21.T, gam)     # the dual plant
    py = ric_cb(Ay, Gy, Qy, ca.sumsqr(B1))
    Y = _unvech(rx(py[:nv], ca.vertcat(ca.vec(Ay), ca.vec(Gy), ca.vec(Qy), py[-1])), n)

    # 6. central controller (module docstring)
    nw, nz = 2 * p, 2 * p + m
    Bfull, Cfull = ca.horzcat(B1, B2), ca.vertcat(C1, C2)
    F = -ca.solve(R, D1d.T @ C1 + Bfull.T @ X)
    L = -ca.solve(Rt.T, (B1 @ Dd1T + Y @ Cfull.T).T).T
    F12, F2, L2 = F[:nw, :], F[nw:, :], L[:, nz:]
    Zh = ca.inv(ca.DM.eye(n) - (Y @ X) * (eps ** 2))
    AKi = A + Bfull @ F + Zh @ L2 @ (C2 + F12)
    BKi = -Zh @ L2 @ L21
    CKi = F2
    DKi = ca.DM.zeros(m, 2 * p)

    # 7. K = W1 K_inf, the DC prefilter W_i, Tustin
    AK, BK, CK, DK = weight_class.controller_ca(AKi, BKi, CKi, DKi, theta)
    nk = AK.shape[0]
    BKr, BKy, DKr, DKy = BK[:, :p], BK[:, p:], DK[:, :p], DK[:, p:]
    E = ca.inv(ca.DM.eye(m) - DKy @ D0)
    Acl = ca.vertcat(ca.horzcat(A0 + B0 @ E @ DKy @ C0, B0 @ E @ CK),
                     ca.horzcat(BKy @ (C0 + D0 @ E @ DKy @ C0), AK + BKy @ D0 @ E @ CK))
    Bcl = ca.vertcat(B0 @ E @ DKr, BKr + BKy @ D0 @ E @ DKr)
    Ccl = ca.horzcat(C0 + D0 @ E @ DKy @ C0, D0 @ E @ CK)
    T0 = D0 @ E @ DKr - Ccl @ ca.solve(Acl, Bcl)
    Wi = ca.inv(T0)
    BKf, DKf = ca.horzcat(BKr @ Wi, BKy), ca.horzcat(DKr @ Wi, DKy)
    Ad2, Bd2, Cd2, Dd2 = tustin(AK, BKf, CK, DKf, Ts)
    AKy, BKy_, CKy, DKy_ = AK, -BKy, CK, -DKy                      # K_y = −K[:, p:]
    Ad, Bd, Cd, Dd = Ad2, -Bd2[:, p:], Cd2, -Dd2[:, p:]
    K_r0 = DKr @ Wi - CK @ ca.solve(AK, BKr @ Wi) if nk else DKr @ Wi
    names = ["gamma_min", "eps_max", "AK", "BK", "CK", "DK", "Ad", "Bd", "Cd", "Dd",
             "Ad2", "Bd2", "Cd2", "Dd2", "K_r0", "Wi", "fastest_pole"]
    outs = [gamma_min, 1 / gamma_min, AKy, BKy_, CKy, DKy_, Ad, Bd, Cd, Dd,
            Ad2, Bd2, Cd2, Dd2, K_r0, Wi, spectral_radius(AK)]
    fun = ca.Function("ncf_synthesis_2dof", [theta, eps, rho, wb], outs, ["theta", "eps", "rho", "wb"], names)
    keep.append(f_fun)
    return CasadiSynthesis(plant, weight_class, float(Ts), fun, tuple(names), tuple(keep))
