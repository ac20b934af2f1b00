r"""Disk margins of a feedback loop (Seiler, Packard & Gahinet, "An introduction to
disk margins", IEEE Control Systems Magazine 40(5), 2020, pp. 78–95).

The loop is ``feedback(L, I)``: negative feedback around the loop transfer
``L`` (hinfopt's sign, see :mod:`hinfopt.synthesis`). The loop is perturbed by
a multiplicative factor ``F`` in the disk

.. math:: D(α, σ) = \left\{ \frac{1 + \frac{1-σ}{2} δ}{1 - \frac{1+σ}{2} δ} : |δ| < α \right\},

with skew ``σ`` (0: balanced, the disk symmetric in dB; ``σ = 1``: ``S``-based;
``σ = −1``: ``T``-based). The disk margin is the largest such α for which the
loop stays stable; for a SISO loop (and for one channel of a MIMO loop, the
others closed: the loop-at-a-time margin, ``S_ii`` for ``S``)

.. math:: α = 1 / \| S + \tfrac{σ - 1}{2} I \|_\infty, \qquad S = (I + L)^{-1}

(Seiler et al. 2020, eq. (9)–(11)). The H∞ norm is computed by Hamiltonian
bisection (:mod:`hinfopt.norms`), not on a frequency grid; it is an upper
bound, so α is a lower bound (the safe side) within relative 1e-10.

Multi-loop (independent factors ``F_i`` in every channel at once):
``α = 1/sup_ω μ_Δ(M(jω))`` with ``M = S + (σ−1)/2 I`` and ``Δ`` diagonal
complex. hinfopt reports the certified lower bound
``α ≥ 1 / min_D ‖D M D⁻¹‖∞`` over constant positive diagonal scalings ``D``
(``μ ≤ σ̄(D M D⁻¹)`` at every frequency), and an upper bound
``α ≤ 1/max_U ρ(M(jω) U)`` over diagonal unitary ``U`` at sampled
frequencies (the ``μ`` lower bound, which is exact at its maximum); both
are fields of the result, so the user sees how tight the pair is.

Disk-based gain and phase margins (Seiler et al. 2020, eq. (12)–(14)):
``[g_min, g_max] = [(2 − α(1−σ))/(2 + α(1+σ)), (2 + α(1−σ))/(2 − α(1+σ))]``
(``g_max = ∞`` when ``α(1+σ) ≥ 2``, ``g_min`` clipped at 0), and the phase
margin is the angle at which the boundary of ``D(α, σ)`` meets the unit
circle: ``cos φ = (1 + g_a g_b)/(g_a + g_b)`` with ``g_a, g_b`` the real-axis
boundary points (``φ = 180°`` if it does not meet it; ``2 arctan(α/2)`` for σ = 0).
Discrete loops are mapped by the bilinear transform (norm unchanged), and the
peak frequency is mapped back to ``rad/s`` of the sampled loop.

:func:`loop_diskmargin` takes a design instead of a loop transfer: the loop of
its feedback controller (``NcfDesign.K``, or the feedback part ``K_y`` of a
two-degree-of-freedom design, :class:`hinfopt.twodof.TwoDofDesign`: the
prefilter ``K_r`` is outside the loop) with the design's plant or a given one,
broken at the plant input (``L = K G``, where actuator gain and phase errors
enter) or output (``L = G K``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize

from .norms import hinf_norm
from .systems import Mats, bilinear_to_continuous, is_stable, to_mats, to_ss

__all__ = ["DiskMargin", "diskmargin", "disk_gain_margin", "disk_phase_margin", "loop_diskmargin",
           "feedback_controller", "require_feedback_design"]


def _finite_or_none(x: float):
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class DiskMargin:
    """Disk margin of a loop (see :mod:`hinfopt.diskmargin`).

    Attributes
    ----------
    alpha : float
        Disk margin α (multi-loop for a MIMO loop: a certified lower bound);
        0 when the nominal closed loop is unstable.
    gain_margin : (float, float)
        Disk-based gain margin ``(g_min, g_max)`` (factors, not dB).
    phase_margin : float
        Disk-based phase margin in degrees (the loop tolerates ``±phase_margin``).
    frequency : float
        Frequency in rad/s where the margin is smallest (``inf`` at ω = ∞,
        ``nan`` for an unstable loop).
    sigma : float
        The skew used.
    alpha_upper : float
        Upper bound on α: equal to ``alpha`` (to rounding) for a SISO loop and
        a single channel; for a multi-loop margin, from the μ lower bound.
    loops : tuple of DiskMargin
        Loop-at-a-time margins, one per channel (empty for a channel entry itself).
    """

    alpha: float
    gain_margin: tuple[float, float]
    phase_margin: float
    frequency: float
    sigma: float
    alpha_upper: float
    loops: tuple["DiskMargin", ...] = field(default=())

    @property
    def gain_margin_db(self) -> tuple[float, float]:
        """``gain_margin`` in dB (``-inf`` for a lower margin of 0)."""
        lo, hi = self.gain_margin
        return (20 * math.log10(lo) if lo > 0 else -math.inf, 20 * math.log10(hi) if math.isfinite(hi) else math.inf)

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats as None)."""
        return {"alpha": _finite_or_none(self.alpha),
                "gain_margin": [_finite_or_none(g) for g in self.gain_margin],
                "phase_margin_deg": _finite_or_none(self.phase_margin),
                "frequency": _finite_or_none(self.frequency),
                "sigma": float(self.sigma),
                "alpha_upper": _finite_or_none(self.alpha_upper),
                "loops": [lp.to_dict() for lp in self.loops]}

    def __repr__(self) -> str:
        lo, hi = self.gain_margin
        return (f"DiskMargin(alpha={self.alpha:.6g}, gain_margin=({lo:.6g}, {hi:.6g}), "
                f"phase_margin={self.phase_margin:.4g} deg, frequency={self.frequency:.6g} rad/s, "
                f"sigma={self.sigma:g}" + (f", {len(self.loops)} loops" if self.loops else "") + ")")


def disk_gain_margin(alpha: float, sigma: float = 0.0) -> tuple[float, float]:
    """``(g_min, g_max)`` of the disk ``D(α, σ)`` (Seiler et al. 2020, eq. (12))."""
    lo = (2 - alpha * (1 - sigma)) / (2 + alpha * (1 + sigma))
    den = 2 - alpha * (1 + sigma)
    hi = (2 + alpha * (1 - sigma)) / den if den > 0 else math.inf
    return max(lo, 0.0), hi


def disk_phase_margin(alpha: float, sigma: float = 0.0) -> float:
    """Phase margin (degrees) of the disk ``D(α, σ)``: where its boundary meets the unit circle."""
    if alpha <= 0:
        return 0.0
    ga = (2 - alpha * (1 - sigma)) / (2 + alpha * (1 + sigma))
    den = 2 - alpha * (1 + sigma)
    if den == 0:
        c = ga                                   # the boundary is the line Re F = g_a
    else:
        gb = (2 + alpha * (1 - sigma)) / den
        c = (1 + ga * gb) / (ga + gb) if ga + gb != 0 else math.inf
    return 180.0 if abs(c) > 1 else math.degrees(math.acos(c))


def _sensitivity(L: Mats) -> Mats:
    """``S = (I + L)⁻¹`` of a continuous realization; ValueError if ill-posed."""
    A, B, C, D, _ = L
    m = D.shape[0]
    E = np.eye(m) + D
    if np.linalg.cond(E) > 1e12:
        raise ValueError("L: the feedback loop is ill-posed, I + L(∞) is singular")
    Ei = np.linalg.inv(E)
    return Mats(A - B @ Ei @ C, B @ Ei, -Ei @ C, Ei, 0.0)


def _norm(A, B, C, D) -> tuple[float, float]:
    """(H∞ norm upper bound, peak frequency) of a stable continuous realization."""
    return hinf_norm(to_ss(Mats(A, B, C, D, 0.0)), return_peak=True)


def _result(alpha, alpha_upper, w, sigma, loops=()) -> DiskMargin:
    return DiskMargin(float(alpha), disk_gain_margin(alpha, sigma), disk_phase_margin(alpha, sigma),
                      float(w), float(sigma), float(alpha_upper), tuple(loops))


def _mu_lower(M: np.ndarray, rng: np.random.Generator) -> float:
    """``max_U ρ(M U)`` over diagonal unitary ``U`` (a lower bound on complex μ), local search."""
    m = M.shape[0]
    rho = lambda th: -float(np.abs(np.linalg.eigvals(M * np.exp(1j * np.r_[0.0, th])[None, :])).max())
    best = -rho(np.zeros(m - 1))
    for _ in range(4):
        r = scipy.optimize.minimize(rho, rng.uniform(0, 2 * np.pi, m - 1), method="Nelder-Mead",
                                    options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 400 * m})
        best = max(best, -float(r.fun))
    return best


def diskmargin(L, *, sigma: float = 0.0) -> DiskMargin:
    r"""Disk margin of the negative-feedback loop ``feedback(L, I)``.

    .. math:: α = 1 / \| S + \tfrac{σ - 1}{2} I \|_\infty, \quad S = (I + L)^{-1}

    (Seiler, Packard & Gahinet 2020; see :mod:`hinfopt.diskmargin` for the
    multi-loop bounds and the gain and phase margins).

    Parameters
    ----------
    L : StateSpace, TransferFunction, scalar or square 2-D array
        Loop transfer (e.g. ``G * K`` at the plant output, ``K * G`` at the
        input), continuous or discrete, square.
    sigma : float
        Skew ``σ`` of the disk: 0 balanced, > 0 biased to gain increase.

    Returns
    -------
    DiskMargin
        For a SISO loop, the exact margin. For a MIMO loop, the multi-loop
        margin (``alpha`` a certified lower bound, ``alpha_upper`` an upper
        bound) with the loop-at-a-time margins in ``loops``.

    Examples
    --------
    >>> import control
    >>> dm = diskmargin(control.tf(25, [1, 10, 10, 10]))   # Seiler et al. 2020: 0.46, 4.05 dB, 25.8 deg
    >>> round(dm.alpha, 4), round(dm.gain_margin_db[1], 2), round(dm.phase_margin, 1)
    (0.4581, 4.05, 25.8)
    """
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float, np.integer, np.floating)):
        raise TypeError(f"sigma must be a real number (the skew; 0 = balanced), got {type(sigma).__name__} {sigma!r}")
    if not math.isfinite(sigma):
        raise ValueError(f"sigma={sigma!r} must be finite (the skew: 0 balanced, 1 S-based, -1 T-based)")
    Lm = to_mats(L, "L")
    p, m = Lm.D.shape
    if p != m:
        raise ValueError(f"L must be square (a loop transfer), got {p}x{m}")
    if p == 0:
        raise ValueError("L has no inputs or outputs; give a loop transfer with at least one channel")
    dt = Lm.dt or 0.0
    a = 2.0 / dt if dt else None
    Lc = bilinear_to_continuous(Lm) if dt else Lm._replace(dt=0.0)
    S = _sensitivity(Lc)
    if not is_stable(S.A, 0.0):
        return _result(0.0, 0.0, math.nan, sigma, ())

    def to_rad_s(w: float) -> float:
        if not dt:
            return w
        return 2.0 * math.atan(w / a) / dt if math.isfinite(w) else math.pi / dt

    shift = 0.5 * (sigma - 1.0)
    A, B, C, D0 = S.A, S.B, S.C, S.D
    loops = []
    for i in range(m):
        nrm, w = _norm(A, B[:, [i]], C[[i], :], D0[[i]][:, [i]] + shift)
        alpha = 1.0 / nrm
        loops.append(_result(alpha, alpha, to_rad_s(w), sigma))
    D = D0 + shift * np.eye(m)
    if m == 1:
        lp = loops[0]
        return _result(lp.alpha, lp.alpha_upper, lp.frequency, sigma, tuple(loops))

    # multi-loop: constant diagonal scaling (upper bound on μ, so a lower bound on α)
    def scaled(logd):
        d = np.exp(np.r_[0.0, logd])
        return _norm(A, B / d[None, :], d[:, None] * C, d[:, None] * D / d[None, :])

    r = scipy.optimize.minimize(lambda x: scaled(x)[0], np.zeros(m - 1), method="Nelder-Mead",
                                options={"xatol": 1e-8, "fatol": 1e-12, "maxiter": 400 * m})
    nrm, w = scaled(r.x)
    base, w0 = _norm(A, B, C, D)
    if base <= nrm:
        nrm, w = base, w0
    # μ lower bound at the peak and on a coarse grid around the system's poles
    rng = np.random.default_rng(0)
    poles = np.abs(np.linalg.eigvals(A)) if A.shape[0] else np.ones(1)
    grid = np.unique(np.r_[0.0, w if math.isfinite(w) else 0.0,
                           np.logspace(np.log10(max(poles.min(), 1e-6)) - 2, np.log10(max(poles.max(), 1e-6)) + 2, 60)])
    eye = np.eye(A.shape[0])
    mu_lo = 0.0
    for x in grid:
        Mx = D + C @ np.linalg.solve(1j * x * eye - A, B) if A.shape[0] else D.astype(complex)
        mu_lo = max(mu_lo, _mu_lower(Mx, rng))
    alpha_upper = 1.0 / mu_lo if mu_lo > 0 else math.inf
    return _result(1.0 / nrm, alpha_upper, to_rad_s(w), sigma, tuple(loops))


_FEEDBACK_FIELDS = ("K", "K_y", "G", "Gs", "W1", "W2", "margin", "dt")


def require_feedback_design(design) -> None:
    """``TypeError`` unless ``design`` is an :class:`hinfopt.NcfDesign` or a two-degree-of-freedom
    design (an object with the contract fields of :class:`hinfopt.twodof.TwoDofDesign`: ``K``,
    ``K_y``, ``G``, ``Gs``, ``W1``, ``W2``, ``margin``, ``dt``)."""
    from .synthesis import NcfDesign
    if isinstance(design, NcfDesign) or all(hasattr(design, f) for f in _FEEDBACK_FIELDS):
        return
    raise TypeError(f"design must be an NcfDesign (hinfopt.ncfsyn, problem.design()) or a TwoDofDesign "
                    f"(hinfopt.twodof.ncfsyn_2dof), got {type(design).__name__}")


def feedback_controller(design):
    """The feedback controller of a design, negative feedback ``u = −K y`` around the plant:
    ``NcfDesign.K``, or the feedback part ``K_y`` of a 2-DOF design (``u = K_r r − K_y y``)."""
    require_feedback_design(design)
    return design.K_y if hasattr(design, "K_y") else design.K


def loop_diskmargin(design, plant=None, *, at: str = "input", sigma: float = 0.0) -> DiskMargin:
    """Disk margin of a design's feedback loop (see :func:`diskmargin`).

    ``L = K G`` (``at="input"``) or ``L = G K`` (``at="output"``) with ``K`` the feedback
    controller (:func:`feedback_controller`: ``K`` of an :class:`~hinfopt.NcfDesign`,
    ``K_y`` of a 2-DOF design) and ``G`` the design's plant ``design.G`` or ``plant``.

    Parameters
    ----------
    design : NcfDesign or TwoDofDesign
    plant : StateSpace or TransferFunction, optional
        A perturbed plant (e.g. a scenario's), with the design's inputs, outputs and dt.
    at : {"input", "output"}
        Where the loop is broken; the same for a SISO loop.
    sigma : float
        Skew of the disk (0 balanced).

    Returns
    -------
    DiskMargin
    """
    K = feedback_controller(design)
    if at not in ("input", "output"):
        raise ValueError(f"at={at!r} must be 'input' (L = K G, at the plant input) or 'output' (L = G K)")
    G = design.G if plant is None else plant
    Gm, Km = to_mats(G, "plant"), to_mats(K, "design's feedback controller")
    if Gm.D.shape != Km.D.shape[::-1]:
        raise ValueError(f"plant is {Gm.D.shape[0]}x{Gm.D.shape[1]} but the design's feedback controller is "
                         f"{Km.D.shape[0]}x{Km.D.shape[1]}; give a plant with the design's inputs and outputs")
    if Gm.dt is not None and Km.dt is not None and Gm.dt != Km.dt:
        raise ValueError(f"plant: sample time mismatch, plant dt={Gm.dt} but the controller's dt={Km.dt}; "
                         f"sample the plant at the controller's dt (control.c2d(G, dt, 'zoh'))")
    Gs, Ks = to_ss(Gm), to_ss(Km)
    return diskmargin(Ks * Gs if at == "input" else Gs * Ks, sigma=sigma)
