"""H∞ norm by Hamiltonian bisection (Bruinsma & Steinbuch two-step algorithm).

For a stable continuous ``G = (A, B, C, D)`` and ``γ > σ̄(D)``, ``‖G‖∞ ≥ γ``
exactly when the Hamiltonian

.. math::
    H(γ) = \\begin{bmatrix} A + B R^{-1} D^T C & B R^{-1} B^T \\\\
           -C^T (I + D R^{-1} D^T) C & -(A + B R^{-1} D^T C)^T \\end{bmatrix},
    \\quad R = γ^2 I - D^T D

has an eigenvalue on the imaginary axis (Boyd, Balakrishnan & Kabamba 1989).
The two-step algorithm (Bruinsma & Steinbuch 1990) raises a lower bound from
the frequencies between those eigenvalues and converges quadratically.
Discrete systems are mapped to continuous time by the bilinear transform,
which leaves the H∞ norm unchanged.
"""

from __future__ import annotations

import numpy as np

from .systems import as_statespace, bilinear_to_continuous, is_stable

__all__ = ["hinf_norm"]


def _sigma_max(A, B, C, D, w: float) -> float:
    n = A.shape[0]
    G = D + C @ np.linalg.solve(1j * w * np.eye(n) - A, B) if n else D
    return float(np.linalg.norm(G, 2))


def hinf_norm_continuous(A, B, C, D, *, rtol: float = 1e-10) -> tuple[float, float]:
    """(norm, peak frequency) of a stable continuous system given as matrices."""
    n = A.shape[0]
    sD = float(np.linalg.norm(D, 2)) if D.size else 0.0
    if n == 0:
        return sD, np.inf
    ev = np.linalg.eigvals(A)
    # candidate frequencies: 0 and the pole frequencies (Bruinsma & Steinbuch)
    cands = [0.0] + [abs(p.imag) if abs(p.real) < 1e-12 * abs(p) else abs(p) for p in ev]
    lb, wpk = sD, np.inf
    for w in cands:
        s = _sigma_max(A, B, C, D, w)
        if s > lb:
            lb, wpk = s, w
    if lb == 0.0:
        return 0.0, 0.0
    for _ in range(60):
        g = (1 + 2 * rtol) * lb
        R = g * g * np.eye(D.shape[1]) - D.T @ D
        Ri = np.linalg.inv(R)
        Ah = A + B @ Ri @ D.T @ C
        H = np.block([[Ah, B @ Ri @ B.T],
                      [-C.T @ (np.eye(D.shape[0]) + D @ Ri @ D.T) @ C, -Ah.T]])
        lam = np.linalg.eigvals(H)
        scale = max(1.0, np.abs(lam).max())
        w = np.sort(lam[np.abs(lam.real) < 1e-8 * scale].imag)
        w = w[w >= 0]
        if w.size == 0:
            return g, wpk
        if w.size == 1:
            w = np.array([0.0, w[0]]) if w[0] > 0 else np.array([0.0, 0.0])
        mids = 0.5 * (w[:-1] + w[1:])
        improved = False
        for m in np.concatenate([mids, w]):
            s = _sigma_max(A, B, C, D, float(m))
            if s > lb * (1 + rtol):
                lb, wpk, improved = s, float(m), True
        if not improved:
            return g, wpk
    return (1 + 2 * rtol) * lb, wpk


def hinf_norm(sys, *, rtol: float = 1e-10) -> float:
    """H∞ norm ``sup_ω σ̄(G(jω))`` (continuous) or ``sup_θ σ̄(G(e^{jθ}))`` (discrete).

    Returns ``inf`` for an unstable system. The result is an upper bound within
    relative ``rtol`` of the true norm.

    Examples
    --------
    >>> import control
    >>> round(hinf_norm(control.tf([1], [1, 0.2, 1])), 6)   # peak 1/(2ζ sqrt(1-ζ²)), ζ = 0.1
    5.025189
    """
    G = as_statespace(sys, "sys")
    if G.dt and G.dt > 0:
        if not is_stable(np.asarray(G.A, float), G.dt):
            return float("inf")
        G = bilinear_to_continuous(G)
    A, B, C, D = (np.asarray(M, float) for M in (G.A, G.B, G.C, G.D))
    if not is_stable(A, 0.0):
        return float("inf")
    return hinf_norm_continuous(A, B, C, D, rtol=rtol)[0]
