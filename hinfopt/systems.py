"""State-space plumbing shared by every module: input checks, weights that may be
improper, products, transposes, minimal realizations and the bilinear map.

Conventions
-----------
Systems enter as python-control objects (``StateSpace``, ``TransferFunction``)
or as static gains (scalars, arrays) and leave as ``StateSpace``. A state-space
plant is never converted through a transfer function: that would silently drop
uncontrollable or unobservable modes.

An improper weight ``W(s) = W_p(s) + Σ_k P_k s^k`` (a proper part plus a
matrix polynomial) is multiplied onto a system ``G = (A, B, C, D)`` with the
identity ``s^k C (sI - A)^{-1} B = C A^k (sI - A)^{-1} B + Σ_{j<k} C A^j B s^{k-1-j}``,
so the product keeps G's states and is proper exactly when every positive power
of ``s`` cancels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg as sla
import scipy.signal

__all__ = [
    "as_statespace",
    "Weight",
    "as_weight",
    "ss_times_weight",
    "weight_times_ss",
    "transpose",
    "minimal_realization",
    "bilinear_to_continuous",
    "bilinear_to_discrete",
    "is_stable",
    "check_stabilizable_detectable",
]

# Relative size below which a matrix entry, singular value or polynomial
# coefficient counts as zero (scaled by the norm of the data it belongs to).
_ZERO_REL = 1e-10


def _matrices(sys: control.StateSpace) -> tuple[np.ndarray, ...]:
    return (np.asarray(sys.A, float), np.asarray(sys.B, float),
            np.asarray(sys.C, float), np.asarray(sys.D, float))


def _dt(sys) -> float | None:
    """Sample time: 0.0 continuous, Ts > 0 discrete, None for a static gain
    (python-control's "any timebase")."""
    dt = sys.dt
    if dt is True:
        raise ValueError(
            "sample time dt=True (discrete, unspecified) is not enough; give the system "
            "its sample time, e.g. dt=0.002")
    return None if dt is None else float(dt)


def _check_finite(name: str, **mats: np.ndarray) -> None:
    for key, m in mats.items():
        if not np.all(np.isfinite(m)):
            raise ValueError(
                f"{name}: matrix {key} has NaN or inf entries; every entry of a "
                "system must be finite")


def as_statespace(sys, name: str) -> control.StateSpace:
    """Return ``sys`` as a proper ``StateSpace`` with finite data.

    Parameters
    ----------
    sys : StateSpace, TransferFunction, scalar or 2-D array
        A transfer function is realized (minimal, per entry); a state-space
        object is kept as it is (no transfer-function round trip).
    name : str
        Argument name used in error messages.
    """
    if isinstance(sys, control.StateSpace):
        A, B, C, D = _matrices(sys)
        _check_finite(name, A=A, B=B, C=C, D=D)
        _dt(sys)
        return sys
    if isinstance(sys, control.TransferFunction):
        w = as_weight(sys, name)
        if w.poly:
            raise ValueError(
                f"{name} is improper (its numerator degree exceeds its denominator "
                "degree); only a weight may be improper, and only where W2·G·W1 "
                "and W1·K_inf·W2 are proper")
        return w.proper
    if isinstance(sys, (int, float, np.ndarray, list, tuple)) and not isinstance(sys, bool):
        D = np.atleast_2d(np.asarray(sys, dtype=float))
        if D.ndim != 2:
            raise ValueError(f"{name}: a static gain must be a scalar or 2-D array, got shape {D.shape}")
        _check_finite(name, D=D)
        return control.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])),
                          np.zeros((D.shape[0], 0)), D)
    raise TypeError(
        f"{name} must be a control.StateSpace, control.TransferFunction, a scalar "
        f"or a 2-D array; got {type(sys).__name__}")


@dataclass(frozen=True)
class Weight:
    """A weight split as ``proper(s) + Σ_k poly[k-1] s^k`` (k = 1, 2, ...)."""

    proper: control.StateSpace
    poly: tuple[np.ndarray, ...] = ()

    @property
    def shape(self) -> tuple[int, int]:
        return self.proper.D.shape

    @property
    def dt(self) -> float | None:
        return _dt(self.proper)


def _siso_realization(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, ...]:
    """Realize a proper SISO ratio num/den (controllable canonical form)."""
    A, B, C, D = scipy.signal.tf2ss(num, den)
    return (np.atleast_2d(A), np.atleast_2d(B).reshape(-1, 1),
            np.atleast_2d(C).reshape(1, -1), np.atleast_2d(D))


def as_weight(W, name: str, *, size: int | None = None, dt: float = 0.0) -> Weight:
    """Convert a weight (possibly improper transfer function) to a :class:`Weight`.

    ``None`` means the identity of dimension ``size`` with sample time ``dt``.
    """
    if W is None:
        eye = np.eye(size)
        return Weight(control.ss(np.zeros((0, 0)), np.zeros((0, size)),
                                 np.zeros((size, 0)), eye, dt))
    if not isinstance(W, control.TransferFunction):
        return Weight(as_statespace(W, name))
    p, m = W.noutputs, W.ninputs
    dtw = _dt(W)
    blocks_A, blocks_B, blocks_C, Ds, polys = [], [], [], np.zeros((p, m)), []
    for i in range(p):
        for j in range(m):
            num = np.atleast_1d(np.trim_zeros(np.asarray(W.num[i][j], float), "f"))
            den = np.atleast_1d(np.trim_zeros(np.asarray(W.den[i][j], float), "f"))
            _check_finite(name, numerator=num, denominator=den)
            if den.size == 0 or not np.any(den):
                raise ValueError(f"{name}: entry ({i},{j}) has a zero denominator")
            if num.size == 0 or not np.any(num):
                continue
            q, r = np.polydiv(num, den)  # num = q·den + r
            if q.size > 1:
                if dtw > 0:
                    raise ValueError(
                        f"{name}: entry ({i},{j}) is improper in discrete time "
                        f"(dt={dtw}); a discrete weight must be causal (proper)")
                for k, coef in enumerate(q[::-1][1:], start=1):
                    while len(polys) < k:
                        polys.append(np.zeros((p, m)))
                    polys[k - 1][i, j] = coef
            Ds[i, j] += q[-1]
            r = np.atleast_1d(np.trim_zeros(r, "f"))
            if r.size and np.any(np.abs(r) > _ZERO_REL * np.abs(num).max()):
                A, B, C, _ = _siso_realization(r, den)
                blocks_A.append(A)
                Bj = np.zeros((A.shape[0], m)); Bj[:, j] = B[:, 0]
                Ci = np.zeros((p, A.shape[0])); Ci[i, :] = C[0, :]
                blocks_B.append(Bj); blocks_C.append(Ci)
    if blocks_A:
        A = sla.block_diag(*blocks_A)
        B = np.vstack(blocks_B)
        C = np.hstack(blocks_C)
    else:
        A, B, C = np.zeros((0, 0)), np.zeros((0, m)), np.zeros((p, 0))
    proper = minimal_realization(control.ss(A, B, C, Ds, dtw))
    return Weight(proper, tuple(polys))


def transpose(sys: control.StateSpace) -> control.StateSpace:
    """The dual system ``G(s)^T = (A^T, C^T, B^T, D^T)``."""
    A, B, C, D = _matrices(sys)
    return control.ss(A.T, C.T, B.T, D.T, sys.dt)


def _check_dims_dt(left_name, left_in, left_dt, right_name, right_out, right_dt):
    if left_in != right_out:
        raise ValueError(
            f"dimension mismatch: {left_name} has {left_in} input(s) but "
            f"{right_name} has {right_out} output(s)")
    if left_dt is not None and right_dt is not None and left_dt != right_dt:
        raise ValueError(
            f"sample time mismatch: {left_name} has dt={left_dt}, {right_name} has "
            f"dt={right_dt}; give both the same dt (0 for continuous)")


def ss_times_weight(G: control.StateSpace, W: Weight, *, names=("G", "W")) -> control.StateSpace:
    """The proper product ``G(s) W(s)``, keeping G's states.

    With ``W = (Aw, Bw, Cw, Dw) + Σ_k P_k s^k``:
    ``G W`` has state ``[x_G; x_W]``, ``x_G' = A x_G + B Cw x_W + (B Dw + Σ A^{k-1}... )``;
    precisely, ``G(s) s^k P_k`` contributes ``A^k B P_k`` to G's input matrix,
    ``C A^{k-1} B P_k`` to the feedthrough, and the polynomial coefficients
    ``C A^{k-1-i} B P_k`` (and ``D P_k`` for ``i = k``) of ``s^i, i >= 1``, which
    must all vanish; otherwise the product is improper and ValueError is raised.
    """
    A, B, C, D = _matrices(G)
    _check_dims_dt(names[0], B.shape[1], _dt(G), names[1], W.shape[0], W.dt)
    Aw, Bw, Cw, Dw = _matrices(W.proper)
    n, nw = A.shape[0], Aw.shape[0]
    B_extra = np.zeros((n, Bw.shape[1]))
    D_extra = np.zeros((C.shape[0], Bw.shape[1]))
    nA, nB, nC, nD = (np.linalg.norm(M, 2) if M.size else 0.0 for M in (A, B, C, D))
    for k, Pk in enumerate(W.poly, start=1):
        nP = np.linalg.norm(Pk, 2)
        B_extra += np.linalg.matrix_power(A, k) @ B @ Pk
        D_extra += C @ np.linalg.matrix_power(A, k - 1) @ B @ Pk
        # coefficient of s^i (i = 1..k): C A^(k-1-i) B P_k, and D P_k for i = k;
        # each must vanish relative to the size of the terms that form it
        for i in range(1, k + 1):
            if i == k:
                coef, size = D @ Pk, nD * nP
            else:
                coef, size = C @ np.linalg.matrix_power(A, k - 1 - i) @ B @ Pk, nC * nA ** (k - 1 - i) * nB * nP
            if np.abs(coef).max(initial=0.0) > 1e-9 * size:
                raise ValueError(
                    f"the product {names[0]}·{names[1]} is improper: the s^{k} term of "
                    f"{names[1]} is not cancelled by the relative degree of {names[0]} "
                    f"(a residual s^{i} term remains); use a weight of lower degree or "
                    "add roll-off poles")
    Anew = np.block([[A, B @ Cw], [np.zeros((nw, n)), Aw]])
    Bnew = np.vstack([B @ Dw + B_extra, Bw])
    Cnew = np.hstack([C, D @ Cw])
    Dnew = D @ Dw + D_extra
    dt = _dt(G)
    return control.ss(Anew, Bnew, Cnew, Dnew, W.dt if dt is None else dt)


def weight_times_ss(W: Weight, K: control.StateSpace, *, names=("W", "K")) -> control.StateSpace:
    """The proper product ``W(s) K(s)``, by duality: ``(K^T W^T)^T``."""
    Wt = Weight(transpose(W.proper), tuple(P.T for P in W.poly))
    return transpose(ss_times_weight(transpose(K), Wt, names=(names[1], names[0])))


def _staircase(A: np.ndarray, B: np.ndarray, tol: float) -> tuple[np.ndarray, int]:
    """Orthogonal controllability staircase: returns T (orthogonal) and the
    dimension of the controllable subspace spanned by ``T[:, :nc]``."""
    n = A.shape[0]
    T = np.eye(n)
    Abar = A.copy()
    Bcur = B.copy()
    start = 0
    while start < n and Bcur.size:
        U, s, _ = np.linalg.svd(Bcur, full_matrices=True)
        r = int(np.sum(s > tol))
        if r == 0:
            break
        P = sla.block_diag(np.eye(start), U)
        Abar = P.T @ Abar @ P
        T = T @ P
        Bcur = Abar[start + r:, start:start + r]
        start += r
    return T, start


def minimal_realization(sys: control.StateSpace, *, tol: float | None = None) -> control.StateSpace:
    """Remove uncontrollable and unobservable states (orthogonal staircase).

    ``tol`` defaults to ``1e-9·max(‖A‖, ‖B‖, ‖C‖)``; states whose staircase
    coupling falls below it are removed. The transfer function is unchanged.
    """
    A, B, C, D = _matrices(sys)
    n = A.shape[0]
    if n == 0:
        return sys
    if tol is None:
        tol = 1e-9 * max(np.linalg.norm(A, 2), np.linalg.norm(B, 2), np.linalg.norm(C, 2), 1e-300)
    T, nc = _staircase(A, B, tol)
    A1 = (T.T @ A @ T)[:nc, :nc]
    B1 = (T.T @ B)[:nc]
    C1 = (C @ T)[:, :nc]
    T2, no = _staircase(A1.T, C1.T, tol)
    A2 = (T2.T @ A1 @ T2)[:no, :no]
    B2 = (T2.T @ B1)[:no]
    C2 = (C1 @ T2)[:, :no]
    if no == n:
        return sys
    return control.ss(A2, B2, C2, D, sys.dt)


def bilinear_to_discrete(sys: control.StateSpace, Ts: float, *, a: float | None = None) -> control.StateSpace:
    r"""Tustin map ``s = a (z-1)/(z+1)`` (``a = 2/Ts`` unless prewarped), balanced form.

    .. math:: A_d = (aI-A)^{-1}(aI+A),\; B_d = \sqrt{2a}(aI-A)^{-1}B,\;
              C_d = \sqrt{2a}\,C(aI-A)^{-1},\; D_d = D + C(aI-A)^{-1}B

    The balanced scaling keeps the state coordinates, so controllability and
    observability Gramians (and the NCF Riccati solutions) are preserved.
    """
    A, B, C, D = _matrices(sys)
    a = 2.0 / Ts if a is None else a
    n = A.shape[0]
    M = a * np.eye(n) - A
    if n and np.linalg.cond(M) > 1e14:
        raise ValueError(f"the bilinear map is singular: the system has a pole at s={a:g} = 2/Ts")
    Minv = np.linalg.inv(M) if n else M
    Ad = Minv @ (a * np.eye(n) + A)
    r = math.sqrt(2 * a)
    return control.ss(Ad, r * Minv @ B, r * C @ Minv, D + C @ Minv @ B, Ts)


def bilinear_to_continuous(sys: control.StateSpace, *, a: float | None = None) -> control.StateSpace:
    r"""Inverse Tustin map, ``z = (a + s)/(a - s)``, balanced form.

    .. math:: A = a(A_d - I)(A_d + I)^{-1},\; B = \sqrt{2a}(A_d+I)^{-1}B_d,\;
              C = \sqrt{2a}\,C_d(A_d+I)^{-1},\; D = D_d - C_d(A_d+I)^{-1}B_d
    """
    Ad, Bd, Cd, Dd = _matrices(sys)
    Ts = _dt(sys)
    a = 2.0 / Ts if a is None else a
    n = Ad.shape[0]
    M = Ad + np.eye(n)
    if n and np.linalg.cond(M) > 1e14:
        raise ValueError("the inverse bilinear map is singular: the system has a pole at z = -1")
    Minv = np.linalg.inv(M) if n else M
    r = math.sqrt(2 * a)
    return control.ss(a * (Ad - np.eye(n)) @ Minv, r * Minv @ Bd, r * Cd @ Minv,
                      Dd - Cd @ Minv @ Bd, 0)


def is_stable(A: np.ndarray, dt: float, *, margin: float = 0.0) -> bool:
    """All eigenvalues strictly in the open left half-plane (dt = 0) or the
    open unit disc (dt > 0), by at least ``margin``."""
    if A.shape[0] == 0:
        return True
    ev = np.linalg.eigvals(A)
    if dt > 0:
        return bool(np.all(np.abs(ev) < 1.0 - margin))
    return bool(np.all(ev.real < -margin))


def check_stabilizable_detectable(sys: control.StateSpace, name: str) -> None:
    """PBH test on every closed-unstable mode; ValueError naming the mode."""
    A, B, C, _ = _matrices(sys)
    n = A.shape[0]
    if n == 0:
        return
    dt = _dt(sys) or 0.0
    ev = np.linalg.eigvals(A)
    unstable = ev[np.abs(ev) >= 1 - 1e-9] if dt > 0 else ev[ev.real >= -1e-9 * max(1.0, np.abs(ev).max())]
    scale = max(np.linalg.norm(A, 2), 1.0)
    for lam in unstable:
        M = A - lam * np.eye(n)
        sb = np.linalg.svd(np.hstack([M, B]), compute_uv=False)[-1]
        if sb <= 1e-9 * max(scale, np.linalg.norm(B, 2) if B.size else 0.0):
            raise ValueError(
                f"{name} has an uncontrollable mode at {lam:.6g} that is not stable: the plant "
                "is not stabilizable, so no controller can stabilize it; remove the mode "
                "or give the actuator access to it")
        sc = np.linalg.svd(np.vstack([M, C]), compute_uv=False)[-1]
        if sc <= 1e-9 * max(scale, np.linalg.norm(C, 2) if C.size else 0.0):
            raise ValueError(
                f"{name} has an unobservable mode at {lam:.6g} that is not stable: the plant "
                "is not detectable, so no output feedback can stabilize it; remove the mode "
                "or measure it")
