r"""Verification of NCF designs by LMI certificates, and the ε trade-off map.

:func:`verify` is the second witness for an :class:`~hinfopt.NcfDesign`: it
certifies, with the LMIs of :mod:`hinfopt.sdp` (never trusting an inaccurate
solve), that

- the closed loop of ``Gs`` and ``K_inf`` (negative feedback, see
  :mod:`hinfopt.synthesis`) is stable — the bounded-real-lemma matrix ``P ≻ 0``
  with ``AᵀP + PA ≺ 0`` is a Lyapunov certificate;
- ``‖[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]‖∞ ≤ gamma`` (Choi & Kim (1996) eq.
  (8)–(9), negative-feedback form) by the bounded real lemma on that closed loop;
- the LMI bracket ``[lower, value]`` of ``γ_min`` (:func:`hinfopt.gamma_min_lmi`)
  agrees with the Riccati formula ``sqrt(1 + λmax(XZ))`` used by :func:`hinfopt.ncfsyn`.

A 2-DOF design (:class:`hinfopt.twodof.TwoDofDesign`: any object with ``two_dof = True`` and
a feedback part ``K_y``) is certified through its feedback part: ``K_y_inf`` with ``Gs`` above,
``K_y`` in the sampled loop; the prefilter ``K_r`` acts outside the loop.

Both certificates hold for the systems passed, whatever their realization: the LMIs are
solved in balanced coordinates computed from the exact data (:mod:`hinfopt.sdp`), and the
closed loop is formed from ``Gs`` and ``K_inf`` in those coordinates.

:func:`verify_sampled` certifies the loop that runs on the target: the ZOH plant with the
discretized controller at the problem's sample time (stability by a Lyapunov certificate,
and a certified lower bound on the discrete NCF margin ``b(G_d, K_d)``); it refuses a
design whose sampled loop is unstable or has lost more than half of the continuous
loop's margin (:data:`SAMPLED_MARGIN_FRACTION`).

:func:`eps_tradeoff` turns the paper's sec. 4 remark ("ε near ε_max gives
good loop recovery, but has a disadvantage to introduce fast poles") into a
table, one row per ε; :func:`plot_eps_tradeoff` draws it.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass

import control
import numpy as np

from .checks import plain_json as _plain
from .checks import require_design, require_problem
from .sdp import LmiCertificate, conditioned, gamma_min_lmi, hinf_norm_lmi
from .discrete import discretize
from .synthesis import NcfDesign, four_block, ncfmargin, ncfsyn
from .systems import freqresp, from_picklable, is_stable, to_picklable

__all__ = ["Verification", "verify", "SampledVerification", "verify_sampled", "SAMPLED_MARGIN_FRACTION",
           "eps_tradeoff", "plot_eps_tradeoff"]

GAP_RTOL = 1e-4
"""Default largest relative width of the certified γ_min bracket (1e-4; the paper's plant
and the realization tests reach 1e-8 or better)."""

SAMPLED_MARGIN_FRACTION = 0.5
""":func:`verify_sampled` refuses a sampled loop whose certified margin ``b(G_d, K_d)`` is
below this fraction of the margin ``b(G, K)`` of the continuous loop it implements. A
well-sampled loop loses little: the zero-order hold adds a phase lag of ``ω Ts/2`` (1° at
ω = 1/(30 Ts)), and the margin degrades smoothly with it; losing half the margin means the
sample time is no longer small against the loop's dynamics (for the paper's design:
b = 0.57 at Ts = 2 ms, unstable at 0.2 s), and the robustness the design promised
(perturbations of the coprime factors up to ``b``) no longer holds by a factor of two."""

RICCATI_RTOL = 1e-8
"""The Riccati γ_min must lie in the certified bracket ``[lower, value]`` up to this
relative slack: the accuracy the Riccati route itself guarantees (its solutions are
accepted at relative residuals up to 1e-8, :mod:`hinfopt.coprime`)."""




@dataclass(frozen=True, repr=False, eq=False)
class Verification:
    """Result of :func:`verify`.

    Attributes
    ----------
    verified : bool
        All of: closed loop certified stable, certified ``closed_loop_norm <= gamma``,
        γ_min certificate verified (its bracket narrower than ``rtol``), and the
        Riccati γ_min inside that bracket (up to :data:`RICCATI_RTOL`).
    reason : str
        Why not (empty when verified); several reasons are joined by "; ".
    gamma : float
        The level that was asked for (``design.gamma`` by default).
    gamma_riccati : float
        ``design.gamma_min`` (Riccati); for a 2-DOF design the NCF ``γ_min = 1/eps_max(Gs)``
        of its shaped plant (the 2-DOF problem's own ``gamma_min`` is a different quantity).
    gamma_lmi : float
        Certified upper bound on γ_min from :func:`hinfopt.gamma_min_lmi`.
    gamma_lmi_lower : float
        Certified lower bound on γ_min from the same certificate.
    gamma_gap_rel : float
        ``(gamma_lmi − gamma_riccati) / gamma_riccati``.
    closed_loop_norm : float
        Certified upper bound on ``‖[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]‖∞`` (2-DOF: ``K_y_inf``)
        (``inf`` when the closed loop is unstable).
    closed_loop_lower : float
        Largest gain of that closed loop found on a frequency grid (lower bound).
    stable : bool
        The closed-loop Lyapunov certificate passed (optimal solve, ``P ≻ 0`` and
        ``AᵀP + PA ≺ 0`` re-checked in numpy).
    rtol : float
        Largest relative width accepted for the γ_min bracket (and for the norm bound's
        gap to the frequency-grid gain).
    norm_certificate, gamma_min_certificate : LmiCertificate
        The two certificates, with their margins and solve times.
    """

    verified: bool
    reason: str
    gamma: float
    gamma_riccati: float
    gamma_lmi: float
    gamma_lmi_lower: float
    gamma_gap_rel: float
    closed_loop_norm: float
    closed_loop_lower: float
    stable: bool
    rtol: float
    norm_certificate: LmiCertificate
    gamma_min_certificate: LmiCertificate

    def summary(self) -> str:
        """A few lines for the ``hinfopt design`` report."""
        nc, gc = self.norm_certificate, self.gamma_min_certificate
        return "\n".join([
            "LMI verification (cvxpy + " + nc.solver.capitalize() + ", re-checked in numpy)",
            f"  gamma_min  Riccati       = {self.gamma_riccati:.8f}",
            f"  gamma_min  LMI (cert.)   = [{self.gamma_lmi_lower:.10f}, {self.gamma_lmi:.10f}]   "
            f"(upper rel. gap {self.gamma_gap_rel:+.1e}, {1e3 * gc.solve_time:.0f} ms, status {gc.status})",
            f"  closed-loop norm bound   = {self.closed_loop_norm:.8f}   "
            f"{'<=' if self.closed_loop_norm <= self.gamma else '>'} gamma = {self.gamma:.8f}"
            f"   ({1e3 * nc.solve_time:.0f} ms, status {nc.status})",
            f"  closed loop stable (Lyapunov certificate): {'yes' if self.stable else 'no'}",
            f"  verified: {'yes' if self.verified else 'NO — ' + self.reason}",
        ])

    def to_dict(self) -> dict:
        """Plain-JSON form (``json.dumps(v.to_dict(), allow_nan=False)`` works)."""
        return {"verified": self.verified, "reason": self.reason, "gamma": _plain(self.gamma),
                "gamma_riccati": _plain(self.gamma_riccati), "gamma_lmi": _plain(self.gamma_lmi),
                "gamma_lmi_lower": _plain(self.gamma_lmi_lower), "gamma_gap_rel": _plain(self.gamma_gap_rel),
                "closed_loop_norm": _plain(self.closed_loop_norm),
                "closed_loop_lower": _plain(self.closed_loop_lower), "stable": self.stable,
                "rtol": _plain(self.rtol), "norm_certificate": self.norm_certificate.to_dict(),
                "gamma_min_certificate": self.gamma_min_certificate.to_dict()}

    def __repr__(self) -> str:
        return (f"Verification(verified={self.verified}, gamma={self.gamma:.8g}, "
                f"closed_loop_norm={self.closed_loop_norm:.8g}, gamma_riccati={self.gamma_riccati:.8g}, "
                f"gamma_lmi={self.gamma_lmi:.8g}, gap={self.gamma_gap_rel:.2e}"
                + ("" if self.verified else f", reason={self.reason!r}") + ")")


def _mats(sys):
    return [np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D)]


def _is_two_dof(design) -> bool:
    """A 2-DOF design (:class:`hinfopt.twodof.TwoDofDesign`, or any object with the contract's
    ``two_dof = True`` marker and a feedback part ``K_y``)."""
    return not isinstance(design, NcfDesign) and getattr(design, "two_dof", False) is True \
        and hasattr(design, "K_y")


def _require_design(design) -> None:
    """An :class:`~hinfopt.NcfDesign` or a 2-DOF design (TypeError otherwise)."""
    if _is_two_dof(design):
        for name in ("Gs", "K_y_inf", "G", "margin", "dt"):
            if not hasattr(design, name):
                raise TypeError(f"design looks like a 2-DOF design (two_dof = True, K_y) but has no "
                                f"attribute {name!r}; pass a TwoDofDesign from hinfopt.twodof.ncfsyn_2dof")
        return
    require_design(design)


def _feedback_part(design):
    """``(K_inf, K, gamma_min Riccati, default gamma)`` of the feedback loop to certify: for an
    :class:`~hinfopt.NcfDesign` its ``K_inf`` (for Gs), ``K`` (for G), ``gamma_min`` and ``gamma``;
    for a 2-DOF design the feedback part ``K_y_inf`` (for Gs, negative feedback) and ``K_y``
    (for G), the NCF ``γ_min = 1/ε_max(Gs)`` of the shaped plant by the Riccati route
    (:func:`hinfopt.eps_max`) and its ``gamma``: the φ → ``[u_s; y_s]`` channel of the 2-DOF
    closed loop is that four-block loop, so its norm is at most ``achieved ≤ gamma``."""
    if _is_two_dof(design):
        from .coprime import eps_max
        return design.K_y_inf, design.K_y, 1.0 / eps_max(design.Gs), float(design.gamma)
    return design.K_inf, design.K, design.gamma_min, design.gamma


def _closed_loop(design: NcfDesign) -> control.StateSpace:
    """``[I; K_inf](I + Gs K_inf)⁻¹[I, Gs]`` (up to the sign of the u rows), formed from
    ``Gs`` and ``K_inf`` in their balanced coordinates (:func:`hinfopt.sdp.conditioned`):
    in an ill-conditioned realization the products of the interconnection would round at
    ``ε·cond(T)²`` and the certificate would be for a neighbouring loop."""
    return _loop(design.Gs, design.K_y_inf if _is_two_dof(design) else design.K_inf)


def _loop(G, K) -> control.StateSpace:
    """The four-block closed loop of (G, K), negative feedback, in balanced coordinates."""
    Acl, Bcl, Ccl, Dcl = four_block(*_mats(conditioned(G)), *_mats(conditioned(K)))
    return control.ss(Acl, Bcl, Ccl, Dcl, G.dt)


def verify(design: NcfDesign, *, gamma: float | None = None, rtol: float = GAP_RTOL) -> Verification:
    r"""Certify an NCF design by LMIs (second witness to the Riccati synthesis).

    .. math:: \left\| \begin{bmatrix} I \\ K_∞ \end{bmatrix} (I + G_s K_∞)^{-1}
              \begin{bmatrix} I & G_s \end{bmatrix} \right\|_∞ \le γ

    (Choi & Kim (1996) eq. (8)–(9), negative feedback), certified by the
    bounded real lemma on the closed loop, plus γ_min by the synthesis LMIs.

    Parameters
    ----------
    design : NcfDesign or TwoDofDesign
        From :func:`hinfopt.ncfsyn` (continuous or discrete), or a 2-DOF design from
        :func:`hinfopt.twodof.ncfsyn_2dof`: then its feedback part is certified like a 1-DOF
        design, the four-block loop of ``Gs`` and ``K_y_inf`` (the feedback part for the
        shaped plant, negative feedback), with the NCF ``γ_min`` of ``Gs`` (Riccati:
        ``1/eps_max(Gs)``) as the second witness of the γ_min bracket.
    gamma : float, optional
        Level to certify; default ``design.gamma`` (2-DOF: the level of the 2-DOF problem,
        which bounds the four-block loop of its feedback part; ``closed_loop_norm`` then
        certifies ``b(Gs, K_y_inf) ≥ 1/closed_loop_norm``, to compare with ``design.margin``).
        A level the controller does not achieve gives ``verified=False`` with the reason.
    rtol : float
        Largest accepted relative width of the certified γ_min bracket; the Riccati
        γ_min must lie inside the bracket (slack :data:`RICCATI_RTOL`).

    Returns
    -------
    Verification
        ``norm_certificate.P`` is in the coordinates of the closed loop formed from
        ``Gs`` and ``K_inf`` in their balanced realizations (:func:`hinfopt.sdp.conditioned`).

    Examples
    --------
    >>> import control, hinfopt
    >>> d = hinfopt.ncfsyn(control.tf([1.52], [0.009, 1, 0]), hinfopt.LeadWeight(70, 105).tf(), eps=0.53)
    >>> v = verify(d)
    >>> v.verified, round(v.gamma_lmi, 5)              # Riccati: 1.404320 (docs/design.md, "The paper's example")
    (True, 1.40432)
    >>> verify(d, gamma=1.3).verified                  # below gamma_min: refused
    False
    """
    _require_design(design)
    K_inf, _, gamma_min, gamma_default = _feedback_part(design)
    if gamma is None:
        gamma = gamma_default
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.floating)):
        raise TypeError(f"gamma must be a real number, got {type(gamma).__name__} {gamma!r}")
    gamma = float(gamma)
    if not (math.isfinite(gamma) and gamma > 0):
        raise ValueError(f"gamma={gamma!r} must be finite and > 0, e.g. {gamma_default:.6g} (the design's level)")
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not (0 < rtol < 1):
        raise ValueError(f"rtol={rtol!r} must be a number in (0, 1), e.g. {GAP_RTOL}")

    cl = _loop(design.Gs, K_inf)
    reasons = []
    gc = gamma_min_lmi(design.Gs, rtol=rtol)
    Acl = np.asarray(cl.A, float)
    if not is_stable(Acl, design.dt):
        ev = np.linalg.eigvals(Acl)
        worst = ev[np.argmax(np.abs(ev))] if design.dt else ev[np.argmax(ev.real)]
        nc = LmiCertificate("hinf_norm", math.inf, math.inf, False, "not solved", "-",
                            f"closed loop unstable (pole {worst:.6g})", np.full(Acl.shape, np.nan),
                            None, None, {}, math.nan, 0.0, 0.0, design.dt, 0)
    else:
        nc = hinf_norm_lmi(cl, rtol=rtol)
    # a valid certificate (optimal solve, numpy re-check passed, bound not below the gain
    # seen on a frequency grid) proves stability and the bound even when it is looser than
    # rtol; only the bound's tightness is then unknown. A bound below the grid gain is a
    # numerical failure and never a pass.
    stable = (nc.status == "optimal" and math.isfinite(nc.value) and nc.margins.get("lyapunov", 0.0) > 0
              and not nc.value < nc.lower)
    if not stable:
        reasons.append(f"closed-loop norm certificate failed: {nc.reason}")
    elif nc.value > gamma:
        reasons.append(f"certified closed-loop bound {nc.value:.8g} exceeds the requested gamma={gamma:.8g} "
                       f"(the frequency-grid gain {nc.lower:.8g} is a lower bound on the true norm"
                       + (f"; gamma is below gamma_min={gamma_min:.8g}, which no controller beats"
                          if gamma < gamma_min else "") + ")")
    gap = (gc.value - gamma_min) / gamma_min
    gap_lower = (gamma_min - gc.lower) / gamma_min
    if not gc.verified:
        reasons.append(f"gamma_min certificate failed: {gc.reason}")
    elif not gc.lower * (1 - RICCATI_RTOL) <= gamma_min <= gc.value * (1 + RICCATI_RTOL):
        reasons.append(f"the two witnesses disagree: gamma_min by Riccati {gamma_min:.12g} is outside the "
                       f"LMI-certified bracket [{gc.lower:.12g}, {gc.value:.12g}] (relative gaps {-gap_lower:.2e}, "
                       f"{gap:.2e}; slack {RICCATI_RTOL:g})")
    return Verification(verified=not reasons, reason="; ".join(reasons), gamma=gamma,
                        gamma_riccati=gamma_min, gamma_lmi=gc.value, gamma_lmi_lower=gc.lower,
                        gamma_gap_rel=gap,
                        closed_loop_norm=nc.value, closed_loop_lower=nc.lower, stable=stable, rtol=rtol,
                        norm_certificate=nc, gamma_min_certificate=gc)


@dataclass(frozen=True, repr=False, eq=False)
class SampledVerification:
    """Result of :func:`verify_sampled`: the certificate of the sampled-data loop that runs.

    Attributes
    ----------
    verified : bool
        The discrete closed loop is certified stable (Lyapunov/bounded-real certificate,
        re-checked in numpy) and its certified margin ``margin_lower`` is at least
        ``fraction · margin_continuous``.
    reason : str
        Why not (empty when verified), with what the user can do.
    Ts : float
        Sample time (s).
    method : str
        How the controller was discretized (``"tustin"``, ``"zoh"``, ``"foh"``, or
        ``"discrete design"`` when the design is already discrete at Ts).
    computation_delay : bool
        Whether a one-sample delay was put in front of the plant.
    stable : bool
        Closed-loop stability certified.
    spectral_radius : float
        Largest closed-loop ``|z|`` (numpy eigenvalues; for the report).
    margin_lower : float
        Certified lower bound on ``b(G_d, K_d) = 1/‖[I; K_d](I + G_d K_d)⁻¹[I, G_d]‖∞``
        (``1/value`` of the bounded-real certificate; 0 when unstable or not certified).
    margin_estimate : float
        ``1/`` the largest gain found on a frequency grid (an upper estimate of the margin).
    margin_continuous : float
        ``b(G, K)`` of the continuous loop (:func:`hinfopt.ncfmargin`), or of the discrete
        design's own loop.
    fraction : float
        Required ``margin_lower / margin_continuous`` (:data:`SAMPLED_MARGIN_FRACTION`).
    certificate : LmiCertificate or None
        The bounded-real certificate of the sampled four-block closed loop (None when unstable).
    """

    verified: bool
    reason: str
    Ts: float
    method: str
    computation_delay: bool
    stable: bool
    spectral_radius: float
    margin_lower: float
    margin_estimate: float
    margin_continuous: float
    fraction: float
    certificate: LmiCertificate | None

    def summary(self) -> str:
        """A few lines for the ``hinfopt design`` report."""
        return "\n".join([
            f"Sampled loop (Ts = {self.Ts:g} s, controller by {self.method}, ZOH plant"
            + (", one-sample computation delay" if self.computation_delay else "") + ")",
            f"  closed loop stable (Lyapunov certificate): {'yes' if self.stable else 'no'}"
            f"   (largest |z| = {self.spectral_radius:.6g})",
            f"  NCF margin b(G_d, K_d) >= {self.margin_lower:.6g} (certified; grid estimate "
            f"{self.margin_estimate:.6g}); continuous b(G, K) = {self.margin_continuous:.6g}",
            f"  verified: {'yes' if self.verified else 'NO — ' + self.reason}"])

    def __repr__(self) -> str:
        return (f"SampledVerification(verified={self.verified}, Ts={self.Ts:g}, stable={self.stable}, "
                f"margin_lower={self.margin_lower:.6g}, margin_continuous={self.margin_continuous:.6g}"
                + ("" if self.verified else f", reason={self.reason!r}") + ")")

    def to_dict(self) -> dict:
        """Plain-JSON form (``json.dumps(v.to_dict(), allow_nan=False)`` works)."""
        return {"verified": self.verified, "reason": self.reason, "Ts": _plain(self.Ts), "method": self.method,
                "computation_delay": self.computation_delay, "stable": self.stable,
                "spectral_radius": _plain(self.spectral_radius), "margin_lower": _plain(self.margin_lower),
                "margin_estimate": _plain(self.margin_estimate),
                "margin_continuous": _plain(self.margin_continuous), "fraction": _plain(self.fraction),
                "certificate": None if self.certificate is None else self.certificate.to_dict()}


def _with_delay(G: control.StateSpace) -> control.StateSpace:
    """``G(z) z⁻¹``: the input is applied one sample later (state ``[x; u(k−1)]``)."""
    A, B, C, D = _mats(G)
    n, m = B.shape
    Aa = np.block([[A, B], [np.zeros((m, n)), np.zeros((m, m))]])
    Ba = np.vstack([np.zeros((n, m)), np.eye(m)])
    return control.ss(Aa, Ba, np.hstack([C, D]), np.zeros_like(D), G.dt)


def verify_sampled(problem, design: NcfDesign | None = None, *, rtol: float = GAP_RTOL) -> SampledVerification:
    r"""Certify the sampled-data loop that runs: ZOH plant with the discretized controller.

    The loop is ``G_d = c2d(problem.plant, Ts, "zoh")`` (times ``z⁻¹`` when
    ``problem.sampling.computation_delay``) with ``K_d = discretize(design.K, Ts,
    method=problem.sampling.method)`` (or ``design.K`` when the design is already discrete
    at Ts), negative feedback; for a 2-DOF design the feedback part ``design.K_y`` (the
    prefilter ``K_r`` is outside the loop and cannot destabilize it). It certifies, by the
    discrete bounded real lemma
    (:func:`hinfopt.hinf_norm_lmi`, whose ``P ≻ 0`` with ``AᵀPA − P ≺ 0`` is the Lyapunov
    certificate of stability, re-checked in numpy), a lower bound on the discrete NCF margin

    .. math:: b(G_d, K_d) = \left\| \begin{bmatrix} I \\ K_d \end{bmatrix} (I + G_d K_d)^{-1}
              \begin{bmatrix} I & G_d \end{bmatrix} \right\|_∞^{-1}

    (Choi & Kim (1996) eq. (8)–(9) for the discrete loop), and refuses the design when the
    loop is unstable or ``b(G_d, K_d) < SAMPLED_MARGIN_FRACTION · b(G, K)``.

    The reference is the margin ``b(G, K)`` of the continuous loop of the same plant and
    controller, not ``eps``: ``eps`` bounds ``b(Gs, K_inf)`` of the *shaped* pair, which
    differs from that of the unshaped loop by the weights (the paper's design: ``eps =
    0.53``, ``b(G, K) = 0.0062``), so comparing like with like is what measures the loss
    caused by sampling. Stability is decided first from the eigenvalues (an unstable loop
    is refused with its largest ``|z|``); a stable one must also be *certified* stable.

    Parameters
    ----------
    problem : Problem
        From :func:`hinfopt.load_problem` (plant, ``[sampling]`` Ts, method, delay).
    design : NcfDesign or TwoDofDesign, optional
        Default ``problem.design()``.
    rtol : float
        Passed to :func:`hinfopt.hinf_norm_lmi` (largest accepted gap of the norm bound
        to the frequency-grid gain).

    Returns
    -------
    SampledVerification
    """
    require_problem(problem)
    if design is None:
        design = problem.design()
    _require_design(design)
    K = _feedback_part(design)[1]
    if isinstance(rtol, bool) or not isinstance(rtol, (int, float)) or not (0 < rtol < 1):
        raise ValueError(f"rtol={rtol!r} must be a number in (0, 1), e.g. {GAP_RTOL}")
    Ts, method, delay = float(problem.Ts), problem.sampling.method, bool(problem.sampling.computation_delay)
    if design.dt:
        if not math.isclose(design.dt, Ts, rel_tol=1e-12):
            raise ValueError(f"design is discrete with dt={design.dt:g} s but problem.Ts={Ts:g} s; design at the "
                             "problem's sample time or pass a continuous design")
        Kd, how = K, "discrete design"
    else:
        Kd, how = discretize(K, Ts, method=method), method
    b_ref = ncfmargin(design.G, K)
    Gd = control.c2d(problem.plant, Ts, "zoh")
    if delay:
        Gd = _with_delay(Gd)
    cl = _loop(Gd, Kd)
    Acl = np.asarray(cl.A, float)
    ev = np.linalg.eigvals(Acl)
    rho = float(np.abs(ev).max()) if ev.size else 0.0
    need = SAMPLED_MARGIN_FRACTION * b_ref
    common = dict(Ts=Ts, method=how, computation_delay=delay, spectral_radius=rho, margin_continuous=b_ref,
                  fraction=SAMPLED_MARGIN_FRACTION)
    if not is_stable(Acl, Ts):
        return SampledVerification(
            verified=False, reason=(f"the sampled loop at Ts = {Ts:g} s is unstable (largest closed-loop |z| = "
                                    f"{rho:.6g} >= 1): the continuous design does not survive sampling; "
                                    "reduce Ts, lower the crossover (smaller kp or eps), or design in "
                                    "discrete time at this Ts"),
            stable=False, margin_lower=0.0, margin_estimate=0.0, certificate=None, **common)
    cert = hinf_norm_lmi(cl, rtol=rtol)
    stable = (cert.status == "optimal" and math.isfinite(cert.value) and cert.margins.get("lyapunov", 0.0) > 0
              and not cert.value < cert.lower)
    b_low = 1.0 / cert.value if stable else 0.0
    b_est = 1.0 / cert.lower if cert.lower > 0 else math.inf
    if not stable:
        reason = (f"the sampled loop could not be certified stable: {cert.reason}; the numpy eigenvalues give "
                  f"largest |z| = {rho:.6g}")
    elif b_low < need:
        reason = (f"certified sampled margin b(G_d, K_d) >= {b_low:.6g} (grid estimate {b_est:.6g}) is below "
                  f"{SAMPLED_MARGIN_FRACTION:g} x the continuous margin b(G, K) = {b_ref:.6g}: at Ts = {Ts:g} s "
                  "the loop that runs has lost the promised robustness; reduce Ts or design in discrete time")
    else:
        reason = ""
    return SampledVerification(verified=reason == "", reason=reason, stable=stable, margin_lower=b_low,
                               margin_estimate=b_est, certificate=cert, **common)


# ----------------------------------------------------------------------------------------
# ε trade-off


def _freqresp(sys, w):
    """Complex frequency response, shape (len(w), p, m)."""
    return freqresp(*_mats(sys), np.exp(1j * w * sys.dt) if sys.dt else 1j * w)


def _sv_db(H):
    return 20 * np.log10(np.maximum(np.linalg.svd(H, compute_uv=False), 1e-300))


def _tradeoff_row(G, W1, W2, eps: float) -> dict:
    """One row of :func:`eps_tradeoff` (a plain module-level function; the systems
    arrive as :func:`hinfopt.systems.to_picklable` items)."""
    G, W1, W2 = from_picklable(G), from_picklable(W1), from_picklable(W2)
    d = ncfsyn(G, W1, W2, eps=eps)
    cert = hinf_norm_lmi(_closed_loop(d))
    Ak = np.asarray(d.K_inf.A, float)
    poles = np.linalg.eigvals(Ak) if Ak.size else np.array([])
    if d.dt:
        fast = float(np.max(np.abs(np.log(poles.astype(complex))))) / d.dt if poles.size else 0.0
        one = 1.0
    else:
        fast = float(np.max(np.abs(poles))) if poles.size else 0.0
        one = 0.0
    near_dc = poles.size and np.min(np.abs(poles - one)) < 1e-12 * max(1.0, np.abs(poles).max())
    dc = math.inf if near_dc else float(np.linalg.norm(_freqresp(d.K_inf, np.array([0.0]))[0], 2))
    # loop-shape deterioration: singular values of Gs K_inf vs Gs, one decade below/above crossover
    Lss = d.Gs * d.K_inf
    wmax = math.pi / d.dt if d.dt else math.inf
    w = np.geomspace(1e-4, 1e7, 1101)
    w = w[w < wmax]
    sg = _sv_db(_freqresp(d.Gs, w))
    below = np.nonzero(sg[:, 0] < 0.0)[0]
    wc = float(w[below[0]]) if below.size else math.nan
    low = (w >= wc / 10) & (w < wc)
    high = (w >= wc) & (w <= wc * 10)
    sl = _sv_db(_freqresp(Lss, w))
    k = min(sg.shape[1], sl.shape[1])
    dev = np.abs(sl[:, :k] - sg[:, :k]).max(axis=1)
    gm_db = pm = wgc = math.nan
    if Lss.ninputs == 1 and Lss.noutputs == 1:
        gms, pms, _, wpcs, wgcs, _ = (np.atleast_1d(np.asarray(x, float))
                                       for x in control.stability_margins(Lss, returnall=True))
        keep = (wpcs > 0) & np.isfinite(gms)     # a phase crossing at ω = 0 is the integrator, not a margin
        gm_db = 20 * math.log10(gms[keep].min()) if keep.any() else math.inf
        keep = (wgcs > 0) & np.isfinite(pms)
        if keep.any():
            i = int(np.argmin(pms[keep]))
            pm, wgc = float(pms[keep][i]), float(wgcs[keep][i])
    return {
        "eps": float(eps), "gamma": d.gamma, "eps_max": d.eps_max,
        "gamma_lmi": cert.value, "verified": cert.verified,
        "ncfmargin": ncfmargin(d.Gs, d.K_inf),
        "fastest_pole": fast, "dc_gain_Kinf": dc,
        "gain_margin_db": gm_db, "phase_margin_deg": pm, "crossover": wgc,
        "shape_crossover": wc,
        "deterioration_low_db": float(dev[low].max()) if low.any() else math.nan,
        "deterioration_high_db": float(dev[high].max()) if high.any() else math.nan,
    }


def eps_tradeoff(G, W1=None, W2=None, *, eps=None, executor: Executor | None = None) -> list[dict]:
    r"""The ε trade-off of Choi & Kim (1996) sec. 4 as data, one row per ε.

    For each ε: :func:`hinfopt.ncfsyn` at that ε, the certified closed-loop
    bound (≤ γ = 1/ε by the bounded real lemma), the fastest ``K_inf`` pole,
    the DC gain of ``K_inf``, margins of the loop and the loop-shape deterioration

    .. math:: \max_{ω ∈ [ω_c/10, ω_c)\ \text{or}\ [ω_c, 10 ω_c]} \max_i
              \left| 20\log_{10} σ_i(G_s K_∞(jω)) - 20\log_{10} σ_i(G_s(jω)) \right| ,

    ``ω_c`` the first frequency where ``σ̄(G_s) < 1`` (the target loop's
    crossover); one decade each side, because further out the deviation only
    measures K_inf's roll-off (the paper: deterioration "is limited at
    frequencies where the specified loop shape is sufficiently large or small").

    Parameters
    ----------
    G, W1, W2 :
        Plant and weights, as for :func:`hinfopt.ncfsyn`.
    eps : sequence of float, optional
        Margins to try, each in (0, ε_max). Default: 12 points from
        0.3 ε_max to 0.99 ε_max.
    executor : concurrent.futures.Executor, optional
        Runs the rows (``None``: serially). A Dask ``Client.get_executor()``
        works unchanged; rows are computed by a picklable module-level function.

    Returns
    -------
    list of dict
        Keys ``eps, gamma, eps_max, gamma_lmi, verified, ncfmargin,
        fastest_pole`` (rad/s; discrete: ``|log z|/Ts``), ``dc_gain_Kinf``
        (σ̄ at DC, inf with a pole there), ``gain_margin_db, phase_margin_deg,
        crossover`` (SISO; NaN for MIMO), ``shape_crossover,
        deterioration_low_db, deterioration_high_db``.

    Examples
    --------
    >>> import control, hinfopt
    >>> rows = eps_tradeoff(control.tf([1.52], [0.009, 1, 0]), hinfopt.LeadWeight(70, 105).tf(),
    ...                     eps=[0.3, 0.65])
    >>> [round(r["fastest_pole"]) for r in rows]     # docs/design.md, "The paper's example": 0.3 -> 250, 0.65 -> 771 rad/s
    [250, 771]
    """
    if eps is None:
        em = ncfsyn(G, W1, W2).eps_max
        grid = list(np.linspace(0.3, 0.99, 12) * em)
    else:
        try:
            grid = [float(e) for e in np.atleast_1d(np.asarray(eps, dtype=float))]
        except (TypeError, ValueError) as exc:
            raise TypeError(f"eps must be a sequence of real numbers, got {eps!r}") from exc
        if not grid:
            raise ValueError("eps is empty; give at least one margin 0 < eps < eps_max")
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor or None, got {type(executor).__name__}")
    args = (to_picklable(G), to_picklable(W1), to_picklable(W2))
    if executor is None:
        return [_tradeoff_row(*args, e) for e in grid]
    futures = [executor.submit(_tradeoff_row, *args, e) for e in grid]
    return [f.result() for f in futures]


def plot_eps_tradeoff(rows: list[dict], *, fig=None):
    """Plot :func:`eps_tradeoff` rows (2×2 panels); returns the matplotlib Figure
    (the caller saves it, e.g. ``fig.savefig("tradeoff.png")``)."""
    import matplotlib.pyplot as plt

    if not rows:
        raise ValueError("rows is empty; pass the list returned by eps_tradeoff")
    if fig is None:
        fig = plt.figure(figsize=(9, 6.5))
    ax = fig.subplots(2, 2, sharex=True)
    e = np.array([r["eps"] for r in rows])
    ax[0, 0].semilogy(e, [r["fastest_pole"] for r in rows], "o-")
    ax[0, 0].set_ylabel("fastest K_inf pole [rad/s]")
    ax[0, 1].plot(e, [r["gamma_lmi"] for r in rows], "o-", label="certified closed-loop norm")
    ax[0, 1].plot(e, 1 / e, "--", label="gamma = 1/eps")
    ax[0, 1].legend(fontsize=8)
    ax[1, 0].plot(e, [r["deterioration_low_db"] for r in rows], "o-", label="below crossover")
    ax[1, 0].plot(e, [r["deterioration_high_db"] for r in rows], "s-", label="above crossover")
    ax[1, 0].set_ylabel("loop-shape deterioration [dB]")
    ax[1, 0].legend(fontsize=8)
    ax[1, 1].plot(e, [r["phase_margin_deg"] for r in rows], "o-")
    ax[1, 1].set_ylabel("phase margin [deg]")
    for a in ax[1]:
        a.set_xlabel("eps")
    em = rows[0]["eps_max"]
    for a in ax.flat:
        a.axvline(em, color="k", lw=0.8, ls=":")
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"eps trade-off (eps_max = {em:.4f})")
    fig.tight_layout()
    return fig
