"""Independent computations used only by the tests (second routes)."""

import control
import numpy as np
import scipy.linalg as sla


def ncf_generalized_plant(Gs):
    """Generalized plant of the four-block NCF problem for slycot's hinfsyn.

    Inputs [w1 (p), w2 (m), u (m)], outputs [z1 = v (p), z2 = -u (m), y = v (p)],
    v = w1 + Gs (w2 + u). With u = K_h y this closed loop is
    [I; -K_h](I - Gs K_h)^-1 [I, Gs], whose norm is the NCF gamma.
    """
    A, B, C, D = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C, Gs.D))
    p, m = D.shape
    Bp = np.hstack([np.zeros((A.shape[0], p)), B, B])
    Dz1 = np.hstack([np.eye(p), D, D])
    Dz2 = np.hstack([np.zeros((m, p)), np.zeros((m, m)), -np.eye(m)])
    Cp = np.vstack([C, np.zeros((m, A.shape[0])), C])
    Dp = np.vstack([Dz1, Dz2, Dz1])
    return control.ss(A, Bp, Cp, Dp)


def four_block(P, K):
    """[I; K](I + P K)^-1 [I, P] built with python-control's own feedback/append
    (negative feedback): an interconnection independent of hinfopt's.
    Use for frequency responses and norms; judge stability on control.feedback(P, K)."""
    p = P.noutputs
    dt = P.dt

    def static(M):
        M = np.atleast_2d(M)
        return control.ss(np.zeros((0, 0)), np.zeros((0, M.shape[1])), np.zeros((M.shape[0], 0)), M, dt)

    S = control.feedback(static(np.eye(p)), P * K)                      # (I + P K)^-1
    left = control.append(static(np.eye(p)), K) * static(np.vstack([np.eye(p), np.eye(p)]))
    right = static(np.hstack([np.eye(p), np.eye(p)])) * control.append(static(np.eye(p)), P)
    # P appears twice, so the interconnection carries hidden copies of P's modes:
    # remove them with SLICOT's minimal realization (tb01pd), not hinfopt's
    return control.minreal(left * S * right, verbose=False)


def sweep_norm(sys, w):
    """max over the grid w of the largest singular value (a lower bound of the H-inf norm)."""
    if sys.dt:
        z = np.exp(1j * w * sys.dt)
        resp = [sys(x) for x in z]
    else:
        resp = [sys(1j * x) for x in w]
    return max(np.linalg.norm(np.atleast_2d(r), 2) for r in resp)


def discrete_ncf_eps_max(Gd):
    """eps_max of a discrete plant by the discrete Riccati route (no bilinear map):
    DARE for the normalized right factor, then the discrete Hankel norm of [N; M]
    from the discrete Lyapunov Gramians: eps_max = sqrt(1 - ||[N; M]||_H^2)."""
    A, B, C, D = (np.asarray(M, float) for M in (Gd.A, Gd.B, Gd.C, Gd.D))
    m = B.shape[1]
    S = np.eye(m) + D.T @ D
    X = sla.solve_discrete_are(A, B, C.T @ C, S, s=C.T @ D)
    H = S + B.T @ X @ B
    F = -np.linalg.solve(H, B.T @ X @ A + D.T @ C)
    Wh = np.real(sla.sqrtm(np.linalg.inv(H)))       # input normalization of the inner factor
    Acl = A + B @ F
    Bn = B @ Wh
    Cn = np.vstack([C + D @ F, F])
    P = sla.solve_discrete_lyapunov(Acl, Bn @ Bn.T)
    Q = sla.solve_discrete_lyapunov(Acl.T, Cn.T @ Cn)
    return float(np.sqrt(1.0 - np.linalg.eigvals(P @ Q).real.max())), X
