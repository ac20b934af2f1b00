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

from .systems import bilinear_to_continuous, is_stable, to_mats

__all__ = ["hinf_norm"]


class _FreqResp:
    """σ̄(G(jω)) evaluated through an eigendecomposition of A when it is well
    conditioned (``G(jω) = C̃ (jωI − Λ)⁻¹ B̃ + D``), by a linear solve otherwise."""

    def __init__(self, A, B, C, D):
        self.A, self.B, self.C, self.D = A, B, C, D
        lam, V = np.linalg.eig(A)
        self.poles = lam
        self.modal = np.linalg.cond(V) < 1e8
        if self.modal:
            self.lam, self.Bt, self.Ct = lam, np.linalg.solve(V, B), C @ V
        self.eye = np.eye(A.shape[0])

    def __call__(self, w: float) -> float:
        if self.modal:
            G = self.D + (self.Ct / (1j * w - self.lam)) @ self.Bt
        else:
            G = self.D + self.C @ np.linalg.solve(1j * w * self.eye - self.A, self.B)
        return float(np.linalg.svd(G, compute_uv=False)[0])


def hinf_norm_continuous(A, B, C, D, *, rtol: float = 1e-10) -> tuple[float, float]:
    """(norm, peak frequency) of a stable continuous system given as matrices."""
    n = A.shape[0]
    sD = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
    if n == 0:
        return sD, np.inf
    sigma = _FreqResp(A, B, C, D)
    # candidate frequencies: 0 and the pole frequencies (Bruinsma & Steinbuch)
    cands = [0.0] + [abs(p.imag) if abs(p.real) < 1e-12 * abs(p) else abs(p) for p in sigma.poles]
    lb, wpk = sD, np.inf
    for w in cands:
        s = sigma(w)
        if s > lb:
            lb, wpk = s, w
    if lb == 0.0:
        return 0.0, 0.0
    p, m = D.shape
    CtC, CtD = C.T @ C, C.T @ D
    for _ in range(60):
        g = (1 + 2 * rtol) * lb
        Ri = np.linalg.inv(g * g * np.eye(m) - D.T @ D)
        Ah = A + B @ Ri @ CtD.T
        H = np.block([[Ah, B @ Ri @ B.T], [-(CtC + CtD @ Ri @ CtD.T), -Ah.T]])
        lam = np.linalg.eigvals(H)
        scale = max(1.0, np.abs(lam).max())
        w = np.sort(lam[np.abs(lam.real) < 1e-8 * scale].imag)
        w = w[w >= 0]
        if w.size == 0:
            return g, wpk
        if w.size == 1:
            w = np.array([0.0, w[0]])
        improved = False
        for x in np.concatenate([0.5 * (w[:-1] + w[1:]), w]):
            s = sigma(float(x))
            if s > lb * (1 + rtol):
                lb, wpk, improved = s, float(x), True
        if not improved:
            # crossings were found but no midpoint rose above the level: a tangency, or
            # crossings blurred by rounding. Search the intervals densely before accepting.
            for lo, hi in zip(w[:-1], w[1:]):
                for x in np.linspace(lo, hi, 34)[1:-1]:
                    s = sigma(float(x))
                    if s > lb * (1 + rtol):
                        lb, wpk, improved = s, float(x), True
        if not improved:
            return g, wpk
    return (1 + 2 * rtol) * lb, wpk


def hinf_norm(sys, *, rtol: float = 1e-10) -> float:
    """H∞ norm ``sup_ω σ̄(G(jω))`` (continuous) or ``sup_θ σ̄(G(e^{jθ}))`` (discrete).

    Returns ``inf`` for an unstable system. The result is within relative
    ``rtol`` above the largest gain found; it is a true upper bound whenever the
    Hamiltonian's imaginary-axis eigenvalues are resolved (a tangency within the
    eigenvalue tolerance is accepted after a dense search between the crossings).

    Examples
    --------
    >>> import control
    >>> round(hinf_norm(control.tf([1], [1, 0.2, 1])), 6)   # peak 1/(2ζ sqrt(1-ζ²)), ζ = 0.1
    5.025189
    """
    G = to_mats(sys, "sys")
    if G.dt:
        if not is_stable(G.A, G.dt):
            return float("inf")
        G = bilinear_to_continuous(G)
    A, B, C, D, _ = G
    if not is_stable(A, 0.0):
        return float("inf")
    return hinf_norm_continuous(A, B, C, D, rtol=rtol)[0]
