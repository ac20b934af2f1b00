"""H∞ norm by Hamiltonian bisection (Bruinsma & Steinbuch two-step algorithm),
returned as a certified upper end of a bracket.

For a stable continuous ``G = (A, B, C, D)`` and ``γ > σ̄(D)``, ``‖G‖∞ ≥ γ``
exactly when the Hamiltonian

.. math::
    H(γ) = \\begin{bmatrix} A + B R^{-1} D^T C & B R^{-1} B^T \\\\
           -C^T (I + D R^{-1} D^T) C & -(A + B R^{-1} D^T C)^T \\end{bmatrix},
    \\quad R = γ^2 I - D^T D

has an eigenvalue on the imaginary axis (Boyd, Balakrishnan & Kabamba 1989).
The two-step algorithm (Bruinsma & Steinbuch 1990) raises a lower bound from
the frequencies between those eigenvalues and converges quadratically.

Never low. Rounding moves imaginary-axis eigenvalues of ``H(γ)`` off the axis
(by up to ``sqrt(u‖H‖)`` near a double eigenvalue, ``u`` the unit roundoff), which
would stop the bisection early and return a value below the norm. Here:

* the realization is balanced (state scaling) and the output scaled so that
  ``γ ≈ 1``;
* every eigenvalue within a *wide* band of the axis (relative ``1e-5`` of its
  modulus or ``1e-7`` of ``‖H‖``) is a candidate crossing: σ̄ is evaluated at it
  and between neighbouring candidates, so a blurred crossing still raises the
  lower bound;
* before accepting, the peak found is checked to be a local maximum of
  ``σ̄`` on the frequency axis (neighbours and a parabolic step);
* the upper end is raised by the forward-error bound of the σ̄ evaluation at the peak
  (``4·n·u·κ₂(sI − A)`` carried through ``C``, :meth:`_Sigma.error`): negligible for a
  well-conditioned realization, and what keeps the bound above the norm in coordinates of
  condition 1e6 (there σ̄ itself was computed 6e-8 low).
* when that bound exceeds ``rtol/100`` (state coordinates of condition ~1e6, where rounding
  the data alone costs ``u·κ²`` of the transfer function), the bracket is recomputed on the
  real eigenvector coordinates, the similarity applied in double-double arithmetic
  (:func:`_well_conditioned`) and its final rounding charged at the peak; the smaller bound is
  returned (measured on random-1e6 closed loops: 1.0e-10 above a 60-digit norm, against up to
  5.9e-5 before; ab13dd is off by up to 4.3e-4 there).

The lower end of the bracket is always a computed ``σ̄(G(jω))`` (for a discrete
system evaluated in z itself, ``e^{jθ} I − A`` formed as
``(e^{jθ} − 1) I − (A − I)`` so that small sample times lose no digits; the search may
use the modal form when the eigenvectors are well conditioned, the final peak is
re-evaluated by a full solve); the returned value is the upper end
``lower·(1 + rtol)``, at which the band test found no crossing that raises the gain.
Measured against 40-digit evaluations (``tests/test_norms.py``): at most ``rtol``
above the peak of a ZOH resonance (ζ = 0.0056) at every Ts from 1e-6 to 10 s; SLICOT
ab13dd is up to 4e-10 below it at Ts = 1e-5. An ill-conditioned realization (a
companion form at Ts = 1e-6) loses digits in every method: the result then stays
above the 40-digit value, by up to the realization's conditioning (2e-6 there).

Discrete systems: the bilinear map ``s = a (z−1)/(z+1)``, ``a = 2/Ts`` gives the
continuous system whose Hamiltonian is tested (the norm is invariant under it,
``ω_c = a tan(ωTs/2)``); the frequency returned is ``ω`` in rad/s.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from .linalg import eigvals, single_blas_thread, singular_values, solve
from .systems import Mats, balance, bilinear_to_continuous, to_mats

__all__ = ["hinf_norm"]

_BAND_REL = 1e-5      # candidate crossing: |Re λ| <= _BAND_REL |λ| ...
_BAND_ABS = 1e-7      # ... or |Re λ| <= _BAND_ABS ‖H‖
_MAX_ITER = 80


_U = np.finfo(float).eps / 2   # unit roundoff
_MODAL_COND = 1e4     # eigenvector condition below which σ̄ is evaluated in modal form


class _Sigma:
    """σ̄(G) on the frequency axis of the *original* system: ``G(jω)`` for a
    continuous system, ``G(e^{jωTs})`` for a discrete one (with the resolvent formed
    from ``A − I`` and ``e^{jθ} − 1``, exact to rounding at any sample time).

    ``fast`` uses the modal form ``D + C̃ (s − Λ)⁻¹ B̃`` when the eigenvectors are well
    conditioned (O(n) per frequency instead of O(n³); error ≲ cond(V)·u); ``exact``
    solves with the full matrix (LAPACK zgesv). Values are cached per frequency."""

    def __init__(self, A, B, C, D, dt: float):
        self.B, self.C, self.D, self.dt = B, C, D, dt
        n = A.shape[0]
        self.eye = np.eye(n)
        self.Am = A - self.eye if dt else A
        self.cache: dict[float, float] = {}
        self.exact_cache: dict[float, float] = {}
        self.lam, V = np.linalg.eig(self.Am)        # poles (minus 1 for a discrete system)
        self.modal = n > 8 and np.linalg.cond(V) < _MODAL_COND
        if self.modal:
            self.Bt, self.Ct = np.linalg.solve(V, B), C @ V

    def stable(self, margin: float) -> bool:
        """Poles at least ``margin·‖A‖`` (continuous) or ``margin·max(‖A‖, 1)`` (discrete)
        inside the stability boundary."""
        A = self.Am + self.eye if self.dt else self.Am
        nA = math.sqrt(float(np.vdot(A, A)))
        if self.dt:
            return bool(np.abs(self.lam + 1.0).max() < 1.0 - margin * max(nA, 1.0))
        return bool(self.lam.real.max() < -margin * nA)

    def _s(self, w: float) -> complex:
        if self.dt:
            th = w * self.dt
            return complex(-2.0 * math.sin(th / 2) ** 2, math.sin(th))     # e^{jθ} − 1
        return 1j * w

    def exact(self, w: float) -> float:
        w = float(w)
        if w == math.inf:
            return float(singular_values(self.D)[0]) if self.D.size else 0.0
        s = self.exact_cache.get(w)
        if s is None:
            _, _, x, info = lapack.zgesv(self._s(w) * self.eye - self.Am, self.B)
            s = math.inf if info != 0 else float(singular_values(self.D + self.C @ x)[0])
            self.exact_cache[w] = s
        return s

    def error(self, w: float) -> float:
        """Relative error bound of :meth:`exact` at ``w``, a posteriori: the relative change of
        ``σ̄`` that the extended-precision re-evaluation :func:`_gain_extended` makes, plus its own
        error bound, doubled. At rounding level in well-conditioned coordinates; it covers the
        digits a realization of condition 1e6 loses in the solve (a resolvent of condition 6e9)."""
        w = float(w)
        s = self.exact(w)
        if w == math.inf or not math.isfinite(s) or s == 0.0:
            return 0.0
        G, err = _gain_extended(self.Am, self.B, self.C, self.D, self._s(w))
        if not math.isfinite(err):
            return math.inf
        s_ref = float(singular_values(G)[0])
        return float(2.0 * (abs(s_ref - s) / s + err * float(np.abs(G).max(initial=0.0)) * math.sqrt(G.size) / max(s_ref, 1e-300)))

    def __call__(self, w: float) -> float:
        w = float(w)
        if not self.modal or w == math.inf:
            return self.exact(w)
        s = self.cache.get(w)
        if s is None:
            d = self._s(w) - self.lam
            s = math.inf if not np.all(d) else float(singular_values(self.D + (self.Ct / d) @ self.Bt)[0])
            self.cache[w] = s
        return s


def _gain_extended(A, B, C, D, s: complex, lo=None) -> tuple[np.ndarray, float]:
    """``(D + C (sI − A)⁻¹ B, relative error bound)`` by mixed-precision iterative refinement:
    the residual ``B − (sI − A) x`` and ``D + C x`` in extended precision (``numpy.clongdouble``),
    the corrections by the double LU (Higham 2002, ch. 12: the forward error falls to ``O(u)``
    while ``κ(sI − A)·u`` is small). The bound is twice the last correction as it reaches the
    output, ``‖C δx‖/‖G‖`` (the remaining error is below it while the refinement contracts, and
    it is the noise level when the corrections stall), plus ``(n + m + p)·u``; ``inf`` when the
    refinement does not converge. ``lo = (A_lo, B_lo, C_lo)``: the data are the unevaluated sums
    ``A + A_lo``, ... (double-double data), used in the extended-precision residuals."""
    ld = np.clongdouble
    n = A.shape[0]
    p, m = D.shape
    M = s * np.eye(n) - A
    lu, piv, x, info = lapack.zgesv(M, B)
    if info != 0:
        return np.full((p, m), np.nan, complex), math.inf
    Mx, Bx = np.asarray(M, dtype=ld), np.asarray(B, dtype=ld)
    x = np.asarray(x, dtype=ld)
    Cx = np.asarray(C, dtype=ld)
    if lo is not None:
        Mx = s * np.eye(n, dtype=ld) - (np.asarray(A, dtype=ld) + np.asarray(lo[0], dtype=ld))
        Bx = Bx + np.asarray(lo[1], dtype=ld)
        Cx = Cx + np.asarray(lo[2], dtype=ld)
    step, last = math.inf, None
    for _ in range(6):
        d, info = lapack.zgetrs(lu, piv, np.asarray(Bx - Mx @ x, dtype=complex))
        if info != 0:
            return np.full((p, m), np.nan, complex), math.inf
        x = x + np.asarray(d, dtype=ld)
        xc = np.asarray(x, dtype=complex)
        nx = math.sqrt(float(np.vdot(xc, xc).real)) or 1e-300
        new_step = math.sqrt(float(np.vdot(d, d).real)) / nx
        last = C @ d                              # the last correction as it reaches the output
        if new_step <= 1e-16 or new_step >= 0.5 * step:
            if new_step > 1e-6:                  # far from converged: κ(sI − A)·u is not small
                return np.full((p, m), np.nan, complex), math.inf
            break                                # converged, or stalled at the refinement's noise
        step = new_step
    else:
        return np.full((p, m), np.nan, complex), math.inf
    G = np.asarray(np.asarray(D, dtype=ld) + Cx @ x, dtype=complex)
    nG = math.sqrt(float(np.vdot(G, G).real)) or 1e-300
    return G, 2.0 * math.sqrt(float(np.vdot(last, last).real)) / nG + (n + m + p) * _U


def _hamiltonian(A, B, C, D, g: float) -> np.ndarray:
    n, m = A.shape[0], D.shape[1]
    CtD = C.T @ D
    Ri = solve(g * g * np.eye(m) - D.T @ D, np.hstack([B.T, CtD.T]))    # R⁻¹[Bᵀ, DᵀC]
    RiB, RiDC = Ri[:, :n], Ri[:, n:]
    H = np.empty((2 * n, 2 * n))
    H[:n, :n] = A + B @ RiDC
    H[:n, n:] = B @ RiB
    H[n:, :n] = -(C.T @ C + CtD @ RiDC)
    H[n:, n:] = -H[:n, :n].T
    return H


def _norm_bracket(A, B, C, D, poles, sigma, to_orig, *, rtol: float) -> tuple[float, float]:
    """Bisection on the continuous (A, B, C, D) with eigenvalues ``poles``; ``sigma``
    evaluates σ̄ at an original frequency, ``to_orig`` maps a continuous frequency to it.
    Returns (upper, ω_peak)."""
    sD = float(singular_values(D)[0]) if D.size else 0.0
    lb, wpk = sD, to_orig(math.inf)          # D is the gain at ω_c = ∞ (Nyquist for a discrete system)

    def try_freqs(ws_c) -> bool:
        nonlocal lb, wpk
        up = False
        for wc in ws_c:
            wo = to_orig(float(wc))
            s = sigma(wo)
            if s > lb * (1 + rtol):
                lb, wpk, up = s, wo, True
            elif s > lb:
                lb, wpk = s, wo
        return up

    cands = [0.0] + [abs(p.imag) if abs(p.real) < 1e-12 * abs(p) else abs(p) for p in poles]
    cands += [abs(p.imag) for p in poles if p.imag != 0.0]
    try_freqs(cands)
    if not math.isfinite(lb):
        return math.inf, wpk
    if lb == 0.0:
        return 0.0, 0.0
    # output scaling: the bisection runs on G/lb0 (γ near 1), states balanced for it
    s0 = lb
    Cs, Ds = C / s0, D / s0
    As, Bs, Cs, _ = balance(A, B, Cs)

    for _ in range(_MAX_ITER):
        g = (1 + rtol) * lb / s0
        H = _hamiltonian(As, Bs, Cs, Ds, g)
        lam = eigvals(H).astype(complex)
        hn = float(np.abs(H).sum(axis=0).max())
        band = np.abs(lam.real) <= np.maximum(_BAND_REL * np.abs(lam), _BAND_ABS * hn)
        w = np.unique(np.abs(lam[band].imag))
        improved = False
        if w.size:
            mids = 0.5 * (w[:-1] + w[1:]) if w.size > 1 else np.array([0.5 * w[0]])
            improved = try_freqs(np.concatenate([mids, w]))
            if not improved:
                # candidates that did not raise the level: a tangency, blurred crossings
                # or eigenvalues merely near the axis. Search between them densely.
                grid = [np.linspace(lo, hi, 12)[1:-1] for lo, hi in zip(np.r_[0.0, w[:-1]], w)]
                improved = try_freqs(np.concatenate(grid))
        if not improved:
            better = _local_max(sigma, wpk, lb, rtol)
            if better is not None:
                (lb, wpk), improved = better, True
        if not improved and sigma.modal:
            # the bracket's lower end must be an accurately computed gain: re-evaluate the peak
            # without the modal form; if the two differ, continue without it
            s = sigma.exact(wpk)
            if abs(s - lb) <= 0.1 * rtol * lb:
                return (1 + rtol) * (1 + sigma.error(wpk)) * max(lb, s), wpk
            sigma.modal, lb = False, max(s, sD)
            improved = True
        if not improved:
            return (1 + rtol) * (1 + sigma.error(wpk)) * lb, wpk
    raise RuntimeError(f"H-infinity norm bisection did not converge in {_MAX_ITER} steps "
                       f"(bracket [{lb:.16g}, {(1 + rtol) * lb:.16g}])")


def _local_max(sigma, w0: float, lb: float, rtol: float) -> tuple[float, float] | None:
    """Local check that ``w0`` is a maximum of σ̄: the neighbours ``w0 (1 ± h)`` and the
    vertex of the parabola through them, for relative windows h = 1e-3 and 1e-6;
    returns a better (value, ω) or None."""
    if not math.isfinite(w0):
        return None
    for h in (1e-3, 1e-6):
        ws = (w0 * (1 - h), w0, w0 * (1 + h)) if w0 else (0.0, 0.5 * h, h)
        f = [sigma(x) for x in ws]
        den = (f[0] - 2 * f[1] + f[2])
        cands = list(zip(f, ws))
        if den < 0:
            xv = ws[1] + 0.5 * (ws[2] - ws[1]) * (f[0] - f[2]) / den
            cands.append((sigma(xv), xv))
        best = max(cands)
        if best[0] > lb * (1 + rtol):
            return float(best[0]), float(best[1])
    return None


def hinf_norm(sys, *, rtol: float = 1e-10, return_peak: bool = False):
    r"""H∞ norm ``sup_ω σ̄(G(jω))`` (continuous) or ``sup_ω σ̄(G(e^{jωTs}))`` (discrete).

    Parameters
    ----------
    sys : StateSpace, TransferFunction, scalar or array
        The system (a state-space realization is used as it is).
    rtol : float
        Relative width of the returned bracket, ``1e-14 ≤ rtol ≤ 1e-2``.
    return_peak : bool
        Also return the frequency (rad/s) where the largest gain was found, as
        python-control's ``linfnorm`` and MATLAB's ``hinfnorm`` do.

    Returns
    -------
    float, or (float, float) with ``return_peak=True``
        The upper end ``(1 + rtol)(1 + e)·σ̄(G(jω_peak))`` of the bracket (``e`` the
        evaluation's forward-error bound, see :mod:`hinfopt.norms`), never below the
        norm (see :mod:`hinfopt.norms` for how a crossing blurred by rounding is
        still found); ``inf`` for an unstable system (peak frequency NaN).

    Examples
    --------
    >>> import control
    >>> round(hinf_norm(control.tf([1], [1, 0.2, 1])), 6)   # peak 1/(2ζ sqrt(1-ζ²)), ζ = 0.1
    5.025189
    >>> nrm, w = hinf_norm(control.tf([1], [1, 0.2, 1]), return_peak=True)
    >>> round(w, 6)                                         # sqrt(1 - 2ζ²)
    0.989949
    """
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float, np.floating)) or not (1e-14 <= rtol <= 1e-2):
        raise ValueError(f"rtol={rtol!r} must be a number in [1e-14, 1e-2], e.g. rtol=1e-10")
    if not isinstance(return_peak, bool):
        raise TypeError(f"return_peak must be True or False, got {return_peak!r}")
    G = to_mats(sys, "sys")
    with single_blas_thread(G.n):
        value, w = _hinf_mats(G, rtol=float(rtol))
    return (value, w) if return_peak else value


def _hinf_mats(G, *, rtol: float = 1e-10, stable_margin: float = 0.0) -> tuple[float, float]:
    """(upper bound of the H∞ norm, peak frequency in rad/s) of validated matrices; ``inf``
    unless the poles are ``stable_margin·max(‖A‖, 1)`` inside the stability boundary.

    When the forward-error bound of the σ̄ evaluation at the peak exceeds ``rtol/100`` (badly
    conditioned state coordinates), the bracket is recomputed on the exactly transformed
    realization of :func:`_well_conditioned` and the smaller of the two certified bounds is
    returned (see the module docstring)."""
    A, B, C, D, dt = G
    dt = dt or 0.0
    if A.shape[0] == 0:
        sD = float(singular_values(D)[0]) if D.size else 0.0
        return sD * (1 + rtol), 0.0
    unsettled = None
    try:
        upper, w, sigma = _hinf_core(A, B, C, D, dt, rtol=rtol, stable_margin=stable_margin)
    except RuntimeError as exc:     # the bisection did not settle in these coordinates (condition ≳ 1e8)
        unsettled, upper, w = exc, math.inf, 0.0
    # a finite peak with an infinite bound: stable, but σ̄ could not be certified in these
    # coordinates (the refinement of the resolvent diverged) — the case the better ones are for
    if unsettled is None and (not math.isfinite(w) or upper == 0.0
                              or (math.isfinite(upper) and sigma.error(w) <= 0.01 * rtol)):
        return upper, w
    T = _well_conditioned(A, B, C, D)
    if T is None:
        if unsettled is not None:
            raise unsettled
        return upper, w
    (At, Bt, Ct, _), (At_lo, Bt_lo, Ct_lo) = T
    try:
        u_t, w_t, sigma_t = _hinf_core(At, Bt, Ct, D, dt, rtol=rtol, stable_margin=stable_margin)
    except RuntimeError:
        u_t, w_t = math.inf, math.nan
    if not (math.isfinite(u_t) and math.isfinite(w_t)):
        if unsettled is not None:
            raise unsettled
        return upper, w
    s_t = sigma_t.exact(w_t)
    if w_t == math.inf:
        return (u_t, w_t) if u_t < upper else (upper, w)
    # the transformed data are the exact similarity rounded to double: charge the difference
    # that rounding makes at the peak, measured by an extended-precision evaluation of the exact
    # (double-double) transformed data, error bound ``err``; doubled as in :meth:`_Sigma.error`.
    # For a discrete system the resolvent is formed from A − I (:class:`_Sigma`): its diagonal's
    # rounding is recovered exactly by a two-sum and added to the low part.
    Am_lo = At_lo.copy()
    if dt:
        a, am = np.diag(At), np.diag(sigma_t.Am)          # am = fl(a − 1)
        bb = am - a
        Am_lo[np.diag_indices_from(Am_lo)] += (a - (am - bb)) + (-1.0 - bb)   # Knuth's two-sum error
    G_x, err = _gain_extended(sigma_t.Am, Bt, Ct, D, sigma_t._s(w_t), lo=(Am_lo, Bt_lo, Ct_lo))
    if not (math.isfinite(err) and math.isfinite(s_t) and s_t > 0.0):
        return upper, w
    s_x = float(singular_values(G_x)[0]) if G_x.size else 0.0
    cand = max(u_t * (1 + 2.0 * (abs(s_x - s_t) / s_t + err)), (1 + rtol) * (1 + err) * s_x)
    return (cand, w_t) if cand < upper else (upper, w)


def _hinf_core(A, B, C, D, dt: float, *, rtol: float, stable_margin: float):
    """(upper bound, peak frequency, the :class:`_Sigma` of the given coordinates)."""
    sigma = _Sigma(A, B, C, D, dt)
    if not sigma.stable(stable_margin):
        return math.inf, math.nan, sigma
    if dt:
        a = 2.0 / dt
        Ac, Bc, Cc, Dc, _ = bilinear_to_continuous(Mats(A, B, C, D, dt))
        poles = a * sigma.lam / (sigma.lam + 2.0)             # s = a (z − 1)/(z + 1)
        to_orig = lambda wc: 2.0 * math.atan(wc / a) / dt   # noqa: E731  ω_c = a tan(ωTs/2)
    else:
        Ac, Bc, Cc, Dc, poles = A, B, C, D, sigma.lam
        to_orig = float
    upper, w = _norm_bracket(Ac, Bc, Cc, Dc, poles, sigma, to_orig, rtol=rtol)
    return upper, w, sigma


_SPLIT = 134217729.0          # 2^27 + 1: Dekker's splitting constant for binary64


def _two_prod(a, b):
    """``a·b = p + e`` exactly (Dekker 1971, elementwise, no overflow assumed)."""
    p = a * b
    c = _SPLIT * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLIT * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _dd_products(*pairs, split: bool = False):
    """``Σ ± X Y`` over ``(sign, X, Y)`` in double-double accumulation (Dekker's products,
    Knuth's two-sum; error ``O(u²)·Σ|X||Y|``), rounded to double at the end (``split``: the
    pair ``(hi, lo)``)."""
    _, X, Y = pairs[0]
    hi = np.zeros((X.shape[0], Y.shape[1]))
    lo = np.zeros_like(hi)
    for sign, X, Y in pairs:
        for k in range(X.shape[1]):
            p, e = _two_prod(X[:, k:k + 1], Y[k:k + 1, :])
            if sign < 0:
                p, e = -p, -e
            s = hi + p                                   # two-sum of hi and p
            bb = s - hi
            t = (hi - (s - bb)) + (p - bb) + lo + e
            hi = s + t
            lo = t - (hi - s)
    return (hi, lo) if split else hi + lo


def _well_conditioned(A, B, C, D):
    """An exactly transformed realization ``(V⁻¹AV, V⁻¹B, CV, D)`` in better coordinates, as
    double data and the double parts they leave of the exact (double-double) ones; or None.

    ``V`` is the real eigenvector basis (real and imaginary parts of a complex pair) of the
    gebal-balanced ``A`` (a power-of-two diagonal scaling, exact), columns normalized. The
    similarity is applied in double-double arithmetic: ``CV`` directly, ``V⁻¹AV`` and ``V⁻¹B``
    by iterative refinement of the solve with ``V`` on double-double residuals (Higham 2002,
    ch. 12), so that the data are the exact similarity rounded once to double, whatever the
    condition of ``V`` (up to ``1e12``). In the given coordinates the rounding of the data
    already costs ``u·κ(T)²`` of the transfer function for coordinates of condition ``κ(T)``;
    after the transformation it costs ``u`` times the condition of the (nearly modal)
    realization."""
    n = A.shape[0]
    As, Bs, Cs, _ = balance(A, B, C)
    if not (np.isfinite(As).all() and np.isfinite(Bs).all() and np.isfinite(Cs).all()):
        return None
    top = max(np.abs(As).max(), np.abs(Bs).max(initial=0.0), np.abs(Cs).max(initial=0.0))
    if not 1e-140 < top < 1e140:               # Dekker's splitting would over- or underflow
        return None
    try:
        lam, W = np.linalg.eig(As)
    except np.linalg.LinAlgError:
        return None
    cols, i = [], 0
    while i < n:
        if lam[i].imag == 0.0:
            cols.append(W[:, i].real)
            i += 1
        elif i + 1 < n and lam[i + 1] == np.conj(lam[i]):
            cols += [W[:, i].real, W[:, i].imag]
            i += 2
        else:
            return None
    V = np.array(cols).T
    V /= np.linalg.norm(V, axis=0)
    if not np.isfinite(V).all() or np.linalg.cond(V) > 1e12:
        return None
    lu, piv, info = lapack.dgetrf(V)
    if info != 0:
        return None

    def refined(R0, residual):             # X = V⁻¹ R0, refined on the residual R0 − V X
        X = lapack.dgetrs(lu, piv, R0)[0]
        for _ in range(5):
            d = lapack.dgetrs(lu, piv, residual(X))[0]
            X = X + d
            if np.abs(d).max(initial=0.0) <= 1e-17 * np.abs(X).max(initial=0.0):
                break
        return X, lapack.dgetrs(lu, piv, residual(X))[0]     # and what rounding to double left

    At, At_lo = refined(_dd_products((1, As, V)), lambda X: _dd_products((1, As, V), (-1, V, X)))
    Bt, Bt_lo = refined(Bs, lambda X: _dd_products((1, Bs, np.eye(Bs.shape[1])), (-1, V, X)))
    Ct, Ct_lo = _dd_products((1, Cs, V), split=True)
    Ct = Ct + Ct_lo
    Ct_lo = _dd_products((1, Cs, V), (-1, Ct, np.eye(n)))
    parts = (At, Bt, Ct, At_lo, Bt_lo, Ct_lo)
    if not all(np.isfinite(M).all() for M in parts):
        return None
    return (At, Bt, Ct, np.asarray(D, float)), (At_lo, Bt_lo, Ct_lo)


def _hinf_below(G: Mats, gamma: float, *, stable_margin: float = 0.0) -> bool:
    r"""Certify ``‖G‖∞ < γ`` by one Hamiltonian eigenvalue test (no bisection).

    For a stable ``G`` with ``σ̄(D) < γ``, ``σ̄(G(jω))`` is continuous on ``[0, ∞]`` and equals
    ``σ̄(D) < γ`` at ``ω = ∞``; so ``‖G‖∞ ≥ γ`` forces ``σ̄(G(jω₀)) = γ`` at some ``ω₀``, and
    ``jω₀`` is then an eigenvalue of ``H(γ)`` (Boyd, Balakrishnan & Kabamba 1989; the
    Hamiltonian of this module's docstring). Hence: poles ``stable_margin·max(‖A‖, 1)`` inside
    the stability boundary, ``σ̄(D) < γ`` and no eigenvalue of ``H(γ)`` in the band
    ``|Re λ| ≤ max(1e-5 |λ|, 1e-7 ‖H‖)`` (the rounding blur of an imaginary eigenvalue, see
    above; the realization is balanced and scaled so that the level is 1) prove
    ``‖G‖∞ < γ``. Discrete systems are tested on their bilinear image (same norm).

    Returns
    -------
    bool
        True when certified; False when not (unstable, or an eigenvalue in the band: the
        norm may still be below γ, and :func:`hinf_norm` decides).
    """
    A, B, C, D, dt = G
    dt = dt or 0.0
    n = A.shape[0]
    if n == 0:
        return bool((float(singular_values(D)[0]) if D.size else 0.0) < gamma)
    lam = eigvals(A).astype(complex)
    nA = math.sqrt(float(np.vdot(A, A)))
    if dt:
        if not np.abs(lam).max() < 1.0 - stable_margin * max(nA, 1.0):
            return False
        A, B, C, D, _ = bilinear_to_continuous(G._replace(dt=dt))
    elif not lam.real.max() < -stable_margin * nA:
        return False
    # the gain at ω = ∞ of the continuous (image) system: for a discrete one, at z = −1
    if D.size and not float(singular_values(D)[0]) < gamma * (1 - 1e-8):
        return False
    As, Bs, Cs, _ = balance(A, B, C / gamma)
    H = _hamiltonian(As, Bs, Cs, D / gamma, 1.0)
    if not np.isfinite(H).all():
        return False
    ev = eigvals(H).astype(complex)
    hn = float(np.abs(H).sum(axis=0).max())
    return not bool((np.abs(ev.real) <= np.maximum(_BAND_REL * np.abs(ev), _BAND_ABS * hn)).any())


def hinf_norm_continuous(A, B, C, D, *, rtol: float = 1e-10) -> tuple[float, float]:
    """(upper bound of the norm, peak frequency) of a continuous system given as matrices
    (``inf`` if unstable); the workhorse of the margins and gaps."""
    return _hinf_mats(Mats(A, B, C, D, 0.0), rtol=rtol)
