"""The single definition of a design's objective and spec checks, on the exact simulator.

:func:`evaluate` (also ``problem.evaluate(design)``) runs the exact non-smooth,
quantized sampled-data simulation (:func:`hinfopt.simulation.simulate`) of a
design in every ``[tuning]`` scenario and reference, reads the metrics, and
judges them against ``[specs]`` (``specs.limits(scenario)``):

==========================  ===========================  =========================
spec                        metric of the simulation     reference type
==========================  ===========================  =========================
``trajectory_max_error``    ``max_abs_error``            quintic (trajectory)
``step_settling_time``      ``settling_time``            step
``step_overshoot``          ``overshoot``                step
``steady_state_error``      ``steady_state_error``       step
``limit_cycle_amplitude``   ``limit_cycle_amplitude``    step
==========================  ===========================  =========================

Besides the simulator's metrics every run gets the integrated errors
``iae = Ts Σ_k ‖e_k‖₁`` and ``ise = Ts Σ_k ‖e_k‖₂²`` (rectangle rule on the
sample grid ``t_k = k Ts``, summed over the outputs of a MIMO loop).

A 2-DOF design (``hinfopt.twodof.TwoDofDesign``, controller inputs ``[r; y]``,
``K = [K_r, −K_y]``) is simulated with its whole ``K``; every property of the
feedback loop below uses its feedback part ``K_y`` (:func:`feedback_controller`),
as an ``NcfDesign``'s ``K``. The simulations include the problem's
``[feedforward]`` (``simulate``'s default).

Then two properties of the *linear* sampled loop ``L(z) = K_d(z) G_zoh(z)``
(feedback controller discretized as in ``[sampling]``, ZOH plant of the scenario,
:func:`loop_margins`): stability (closed-loop spectral radius < 1) and
``[tuning].min_discrete_phase_margin_deg``; and the two design rules of
``[tuning]``: ``ε ≤ eps_max_fraction · ε_max`` and the fastest controller pole
(of ``K_∞`` and ``K``; of the whole ``K`` of a 2-DOF design, whose ``ε_max`` is
``1/γ_min`` of its generalized plant) below ``pole_nyquist_fraction · π/Ts``.

The objective
-------------
``[tuning].objective_terms`` (when the problem has them) is a weighted sum
``Σ_j w_j · max_s m_j(s, r_j)``: each term the worst, over the tuning
scenarios ``s``, of one metric ``m_j`` (a name of
:data:`hinfopt.simulation.METRIC_NAMES`, ``"iae"`` or ``"ise"``) on its
reference ``r_j``. Without terms, ``objective = "trajectory_max_error"`` is the
largest ``max_abs_error`` over the tuning scenarios and trajectory references.
Any optimizer (the CasADi tuner, Nelder–Mead, differential evolution) uses this
function, so their results are comparable.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Mapping, Sequence

import control
import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt

from .checks import plain_json as _plain
from .problems import FrozenMap

__all__ = ["Evaluation", "SpecCheck", "LoopMargins", "ResolvedTerm", "evaluate", "comparison_table",
           "METRIC_UNITS", "RULE_LABELS",
           "sampled_loop", "zoh_plant", "loop_margins", "objective_terms", "INTEGRAL_METRICS",
           "feedback_controller", "is_two_dof"]

# spec name -> (metric name of SimResult.metrics, reference type it is judged on)
SPEC_METRICS = {
    "trajectory_max_error": ("max_abs_error", "quintic"),
    "step_settling_time": ("settling_time", "step"),
    "step_overshoot": ("overshoot", "step"),
    "steady_state_error": ("steady_state_error", "step"),
    "limit_cycle_amplitude": ("limit_cycle_amplitude", "step"),
}
INTEGRAL_METRICS = ("iae", "ise")
_UNSTABLE_PENALTY = 10.0
# frequency grid of the crossover search: log-spaced from 1e-6 to 1 times Nyquist, then Brent
_GRID_DECADES = 6.0
_GRID_POINTS = 1200


@dataclass(frozen=True)
class SpecCheck:
    """One spec judged in one scenario (and reference).

    ``met = value <= limit`` for an upper bound (``upper=True``, the time-domain
    specs), ``value >= limit`` for a lower bound (the phase margin).
    """

    name: str
    scenario: str
    reference: str | None
    value: float
    limit: float
    met: bool
    upper: bool = True

    @property
    def ratio(self) -> float:
        """``value/limit`` (upper) or ``limit/value`` (lower): > 1 means violated."""
        num, den = (self.value, self.limit) if self.upper else (self.limit, self.value)
        if not (math.isfinite(num) and math.isfinite(den)) or den <= 0:
            return math.inf
        return num / den

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats as None)."""
        return _plain(dataclasses.asdict(self))

    def __repr__(self) -> str:
        where = self.scenario + (f"/{self.reference}" if self.reference else "")
        op = ("<=" if self.met else ">") if self.upper else (">=" if self.met else "<")
        return f"SpecCheck({self.name} @ {where}: {self.value:.4g} {op} {self.limit:.4g})"


@dataclass(frozen=True)
class Evaluation:
    """A design judged on the exact simulator.

    Attributes
    ----------
    objective : float
        The problem's objective (see the module docstring; rad for
        ``trajectory_max_error``); ``inf`` if a run diverged.
    metrics : mapping
        ``metrics[scenario][reference][metric]`` from the exact simulation
        (plus ``iae``, ``ise``), and ``metrics[scenario]["loop"]`` with
        ``spectral_radius``, ``discrete_phase_margin_deg`` and
        ``crossover_rad_s`` of the linear sampled loop (:func:`loop_margins`).
    specs_met : bool
        Every check passed.
    checks : tuple of SpecCheck
    violation : float
        ``Σ max(0, value/limit − 1)`` over the checks (0 when all specs are met;
        an unstable sampled loop or a run that cannot be simulated adds 10): a
        penalty for derivative-free tuners.
    errors : tuple of str
        Runs the exact simulator refused (``"scenario/reference: reason"``); their
        metrics are ``inf``, their checks fail and the objective is ``inf``.
    """

    objective: float
    metrics: Mapping[str, Mapping[str, Mapping[str, float]]]
    specs_met: bool
    checks: tuple[SpecCheck, ...]
    violation: float
    errors: tuple[str, ...] = ()

    def failed(self) -> tuple[SpecCheck, ...]:
        """The checks that failed, worst (relative) first."""
        return tuple(sorted((c for c in self.checks if not c.met), key=lambda c: -c.ratio))

    def penalized(self) -> float:
        """``objective · (1 + 10 · violation)``: one number for derivative-free tuners."""
        if not math.isfinite(self.objective):
            return 1e3
        return self.objective * (1.0 + 10.0 * self.violation)

    def to_dict(self) -> dict:
        """Plain JSON types: ``json.dumps(ev.to_dict(), allow_nan=False)`` works."""
        return {"objective": _plain(self.objective), "specs_met": bool(self.specs_met),
                "violation": _plain(self.violation), "metrics": _plain(self.metrics),
                "checks": [c.to_dict() for c in self.checks], "errors": list(self.errors)}

    def __repr__(self) -> str:
        f = self.failed()
        return (f"Evaluation(objective={self.objective:.6g}, specs_met={self.specs_met}, "
                f"{len(self.checks)} checks" + (f", failed: {list(f)}" if f else "")
                + (f", errors: {list(self.errors)}" if self.errors else "") + ")")


# ------------------------------------------------------------------ the linear sampled loop

def _zoh_matrices(problem, scenario: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    r"""ZOH sampling ``[A_d B_d; 0 I] = exp([A B; 0 0] Ts)`` of the scenario's plant, then the
    computation delay (one state per input, ``u_applied(k) = u(k−1)``) when ``[sampling]`` has it.
    Read-only arrays, cached by the plant's matrices (scenarios with the same linear plant, e.g. a
    spring scenario and the nominal one, share them)."""
    G = problem.plant_for(scenario)
    mats = tuple(np.ascontiguousarray(np.asarray(m, float)) for m in (G.A, G.B, G.C, G.D))
    return _zoh(tuple((m.tobytes(), m.shape) for m in mats), float(problem.Ts),
                bool(problem.sampling.computation_delay))


@functools.lru_cache(maxsize=256)
def _zoh(key, Ts: float, delay: bool):
    """:func:`_zoh_matrices` of the plant whose ``(A, B, C, D)`` are ``key`` (bytes and shapes)."""
    A, B, C, D = (np.frombuffer(b, float).reshape(shape) for b, shape in key)
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * Ts, B * Ts
    E = sla.expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    if delay:
        p = C.shape[0]
        Ad = np.block([[Ad, Bd], [np.zeros((m, n)), np.zeros((m, m))]])
        Bd = np.vstack([np.zeros((n, m)), np.eye(m)])
        C, D = np.hstack([C, D]), np.zeros((p, m))
    out = tuple(np.array(x, float) for x in (Ad, Bd, C, D))
    for x in out:
        x.setflags(write=False)
    return out


def zoh_plant(problem, scenario: str) -> control.StateSpace:
    """The scenario's plant sampled with ZOH at Ts (times ``z⁻¹`` per input with a computation delay)."""
    return control.ss(*_zoh_matrices(problem, scenario), problem.Ts)


def is_two_dof(design) -> bool:
    """``design`` is a 2-DOF design (controller inputs ``[r; y]``): a
    ``hinfopt.twodof.TwoDofDesign``, or any object with ``two_dof = True``."""
    if getattr(design, "two_dof", False) is True:
        return True
    try:
        from .twodof import TwoDofDesign
    except ImportError:          # the 2-DOF module is optional here
        return False
    return isinstance(design, TwoDofDesign)


def feedback_controller(design):
    """The feedback controller of a design, negative feedback ``u = −K y`` (+ reference terms):
    ``design.K_y`` of a 2-DOF design, ``design.K`` of an ``NcfDesign``, else ``design`` itself
    (a python-control system)."""
    if is_two_dof(design):
        return design.K_y
    return getattr(design, "K", design)


def sampled_loop(problem, design, scenario: str):
    """``(K_d, G_zoh)`` of the linear sampled loop of ``design`` in ``scenario``.

    ``K_d`` is ``hinfopt.discretize(K, Ts, method=[sampling].method)`` of the feedback
    controller ``K`` (:func:`feedback_controller`: ``K_y`` of a 2-DOF design);
    ``G_zoh`` is :func:`zoh_plant`.
    """
    from .discrete import discretize

    K = feedback_controller(design)
    return discretize(K, problem.Ts, method=problem.sampling.method), zoh_plant(problem, scenario)


@dataclass(frozen=True)
class LoopMargins:
    r"""Stability and phase margin of a sampled loop ``u = K_d(z) (r − y)``, ``y = G_d(z) u``.

    Attributes
    ----------
    spectral_radius : float
        Largest ``|λ|`` of the closed loop (stable iff < 1).
    phase_margin_deg : float
        ``min_j min_{ω_c} (180° + ∠L_j(e^{jω_c Ts}))`` wrapped to ``[−180°, 180°)``, over the
        gain crossings ``|L_j| = 1`` in ``(0, π/Ts)`` of each loop ``L_j``: the loop broken at
        plant input ``j`` with the other loops closed (loop-at-a-time; ``L = K_d G_d`` for
        SISO). NaN when no loop crosses ``|L_j| = 1`` (the check then fails, on the safe side).
    crossover : float
        ``ω_c`` of that crossing, rad/s (NaN without one).
    channel : int
        The plant input ``j`` of that loop.
    """

    spectral_radius: float
    phase_margin_deg: float
    crossover: float
    channel: int

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats as None)."""
        return _plain(dataclasses.asdict(self))


def _freq_resp(A, B, C, D, z):
    """``C (z_i I − A)⁻¹ B + D`` (SISO) for a vector ``z`` (batched solve)."""
    n = A.shape[0]
    if n == 0:
        return np.full(z.shape, D[0, 0], complex)
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size, n, 1)))
    return (C[None] @ x)[:, 0, 0] + D[0, 0]


def _modal(A, B, C, D):
    """``((r, λ, d), κ)``: the modal form ``L(z) = Σ_i r_i/(z − λ_i) + d`` (SISO) and the condition
    number ``κ`` of its eigenvector matrix (the form's relative rounding is ~``κ u``)."""
    lam, V = np.linalg.eig(A)
    return ((C @ V)[0] * np.linalg.solve(V, B.astype(complex))[:, 0], lam, complex(D[0, 0])), np.linalg.cond(V)


def _grid_resp(A, B, C, D, z, modal=None):
    """:func:`_freq_resp` on a grid through the modal form ``Σ_i r_i/(z − λ_i) + D`` (O(n) per
    point) when the eigenvectors are well conditioned (``modal``, from :func:`_modal`), else by
    the batched solve. Used only to bracket the crossings."""
    if A.shape[0] == 0 or modal is None:
        return _freq_resp(A, B, C, D, z)
    res, lam, d = modal
    return (res[None, :] / (z[:, None] - lam[None, :])).sum(axis=1) + d


@functools.lru_cache(maxsize=64)
def _grid(Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(ln ω, e^{jωTs})`` of the crossover search grid (read-only): log-spaced from 1e-6 to
    1 − 1e-9 times Nyquist."""
    lw = math.log(math.pi / Ts) + np.linspace(-_GRID_DECADES * math.log(10.0), math.log1p(-1e-9), _GRID_POINTS)
    z = np.exp(1j * np.exp(lw) * Ts)
    lw.setflags(write=False)
    z.setflags(write=False)
    return lw, z


def _loop_search(A, B, C, D, Ts: float):
    """The crossover search of the SISO discrete loop ``(A, B, C, D)``: ``(crossings, lw, g,
    logmag)`` with ``crossings`` the ``(ω_c, L(e^{jω_c Ts}))`` of every sign change of ``ln|L|``
    on the log grid ``lw`` (values ``g``), each refined by Brent's method (``xtol`` 1e-14 in
    ``ln ω``) with ``L`` read at the root by the batched solve, in increasing frequency, and
    ``logmag(ln ω) = ln|L|``. ``L`` comes from the modal form on the grid (eigenvector
    condition ≤ 1e8) and in the root search (≤ 1e4: relative error of ``L`` ~1e-12, so the
    root moves by ~1e-12 relative, far below the margins' use), else from the solve."""
    lw, zg = _grid(float(Ts))
    form, kappa = _modal(A, B, C, D) if A.shape[0] else (None, math.inf)
    grid = form if kappa <= 1e8 else None
    root = form if kappa <= 1e4 else None
    if root is not None:
        res, lam, d = root
        logmag = lambda x: math.log(abs(np.sum(res / (np.exp(1j * math.exp(x) * Ts) - lam)) + d))
    else:
        logmag = lambda x: float(np.log(np.abs(_freq_resp(A, B, C, D, np.exp(1j * np.exp(np.atleast_1d(x)) * Ts))))[0])
    g = np.log(np.abs(_grid_resp(A, B, C, D, zg, grid)))
    out = []
    for i in np.nonzero(np.sign(g[:-1]) != np.sign(g[1:]))[0]:
        x = lw[i] if g[i] == 0 else sopt.brentq(logmag, lw[i], lw[i + 1], xtol=1e-14, rtol=4 * np.finfo(float).eps)
        w = math.exp(x)
        out.append((w, _freq_resp(A, B, C, D, np.array([np.exp(1j * w * Ts)]))[0]))
    return out, lw, g, logmag


def _phase_margin(A, B, C, D, Ts: float) -> tuple[float, float]:
    """``(pm_deg, ω_c)`` of the SISO discrete loop ``(A, B, C, D)``: the smallest margin
    ``180° + ∠L`` over every gain crossing (:func:`_loop_search`). ``(nan, nan)`` without one."""
    best = (math.nan, math.nan)
    for w, L in _loop_search(A, B, C, D, Ts)[0]:
        pm = math.degrees(math.atan2(-L.imag, -L.real))
        if not pm >= best[0]:          # also replaces the initial nan
            best = (pm, w)
    return best


def loop_margins(Kd, Gd) -> LoopMargins:
    r"""Spectral radius and loop-at-a-time phase margin of the sampled loop (negative feedback).

    Parameters
    ----------
    Kd, Gd : control.StateSpace
        Discrete controller (``m × p``) and plant (``p × m``) with the same ``dt``.

    Returns
    -------
    LoopMargins

    Notes
    -----
    With ``L = K_d G_d`` (``x = (x_G, x_K)``, ``A_L = [[A_G, 0], [B_K C_G, A_K]]``,
    ``B_L = [B_G; B_K D_G]``, ``C_L = [D_K C_G, C_K]``, ``D_L = D_K D_G``), loop ``j`` is
    ``L_j(z) = e_jᵀ L u`` with ``u = e_j w − P L u``, ``P = I − e_j e_jᵀ``; the closed loop
    is ``A_L − B_L (I + D_L)⁻¹ C_L``. The crossings are found on a log grid and refined
    by root finding (no interpolation), an independent route from python-control's
    ``stability_margins(method="frd")``.

    Examples
    --------
    >>> import control
    >>> G = control.c2d(control.tf([1.52], [0.009, 1, 0]), 0.002)
    >>> m = loop_margins(control.ss(control.tf([100.0], [1.0], 0.002)), control.ss(G))
    >>> round(m.phase_margin_deg, 1) > 0 and m.spectral_radius < 1
    True
    """
    for name, S in (("Kd", Kd), ("Gd", Gd)):
        if not isinstance(S, control.StateSpace) or S.dt in (0, None, True):
            raise TypeError(f"{name} must be a discrete control.StateSpace with a numeric dt, got {S!r}")
    if not math.isclose(float(Kd.dt), float(Gd.dt), rel_tol=1e-9):
        raise ValueError(f"sample time mismatch: Kd.dt={Kd.dt} but Gd.dt={Gd.dt}; discretize both at the same Ts")
    if Kd.ninputs != Gd.noutputs or Kd.noutputs != Gd.ninputs:
        raise ValueError(f"dimension mismatch: Kd is {Kd.noutputs}x{Kd.ninputs}, Gd is {Gd.noutputs}x{Gd.ninputs}; "
                         "Kd must map the plant's outputs to its inputs")
    mats = lambda S: tuple(np.asarray(x, float) for x in (S.A, S.B, S.C, S.D))
    return _margins(mats(Kd), mats(Gd), float(Gd.dt))


def _margins(Kd, Gd, Ts: float) -> LoopMargins:
    """:func:`loop_margins` on matrices ``(A, B, C, D)`` of the controller and the plant."""
    Ap, Bp, Cp, Dp = Gd
    Ak, Bk, Ck, Dk = Kd
    n, nk, m = Ap.shape[0], Ak.shape[0], Bp.shape[1]
    AL = np.block([[Ap, np.zeros((n, nk))], [Bk @ Cp, Ak]])
    BL = np.vstack([Bp, Bk @ Dp])
    CL = np.hstack([Dk @ Cp, Ck])
    DL = Dk @ Dp
    Acl = AL - BL @ np.linalg.solve(np.eye(m) + DL, CL)
    rho = float(np.max(np.abs(np.linalg.eigvals(Acl)))) if Acl.size else 0.0
    best = LoopMargins(rho, math.nan, math.nan, 0)
    for j in range(m):
        P = np.eye(m)
        P[j, j] = 0.0
        S = np.linalg.inv(np.eye(m) + P @ DL)            # u = S (e_j w − P C_L x)
        Aj = AL - BL @ S @ P @ CL
        Bj = BL @ S[:, j:j + 1]
        Cj = CL[j:j + 1] - DL[j:j + 1] @ S @ P @ CL
        Dj = DL[j:j + 1] @ S[:, j:j + 1]
        pm, wc = _phase_margin(Aj, Bj, Cj, Dj, Ts)
        if not pm >= best.phase_margin_deg:
            best = LoopMargins(rho, pm, wc, j)
    return best


def _loop_metrics(problem, Kd, scenario: str, memo: dict | None = None) -> dict[str, float]:
    """The ``loop`` metrics of the discrete controller ``Kd`` (matrices) in ``scenario``; ``memo``
    (one dict per controller) reuses them for a scenario with the same ZOH plant."""
    Gd = _zoh_matrices(problem, scenario)
    memo = {} if memo is None else memo
    if id(Gd) not in memo:
        lm = _margins(Kd, Gd, problem.Ts)
        memo[id(Gd)] = (Gd, {"spectral_radius": lm.spectral_radius, "discrete_phase_margin_deg": lm.phase_margin_deg,
                             "crossover_rad_s": lm.crossover})
    return dict(memo[id(Gd)][1])


# ------------------------------------------------------------------ objective

@dataclass(frozen=True)
class ResolvedTerm:
    """One term ``weight · max over scenarios and references of metric`` of the objective."""

    metric: str
    references: tuple[str, ...]
    weight: float


def objective_terms(problem, references: Sequence[str] | None = None) -> tuple[ResolvedTerm, ...]:
    """The objective of ``problem`` as terms (see the module docstring).

    ``[tuning].objective_terms`` when present (each ``(metric, reference, weight)``), else
    ``trajectory_max_error``: one term, ``max_abs_error`` over the trajectory references
    among ``references`` (default ``[tuning].references``, or all of the problem's).
    """
    from .simulation import METRIC_NAMES

    tun = problem.tuning
    terms = tuple(getattr(tun, "objective_terms", None) or ())
    if terms:
        out = []
        for t in terms:
            if t.metric not in METRIC_NAMES + INTEGRAL_METRICS:
                raise ValueError(f"objective term metric={t.metric!r} is not one of "
                                 f"{METRIC_NAMES + INTEGRAL_METRICS}")
            problem.reference(t.reference)
            w = float(t.weight)
            if not (math.isfinite(w) and w > 0):
                raise ValueError(f"objective term {t.metric!r} on {t.reference!r}: weight={t.weight!r} must be > 0")
            out.append(ResolvedTerm(t.metric, (t.reference,), w))
        return tuple(out)
    objective = tun.objective if tun is not None else "trajectory_max_error"
    if objective != "trajectory_max_error":
        raise ValueError(f"tuning.objective={objective!r} is not supported; use 'trajectory_max_error' "
                         "or [tuning].objective_terms (metric, reference, weight)")
    refs = tuple(references if references is not None else (tun.references if tun else problem.references))
    return (ResolvedTerm("max_abs_error", tuple(r for r in refs if problem.reference(r).type != "step"), 1.0),)


def _run(problem, design, scenario, reference):
    """Metrics of one exact run (``settling_time`` against the scenario's ``settling_band``),
    plus ``iae`` and ``ise``; a run the simulator refuses gives ``(None, reason)``.
    ``design`` is what :func:`hinfopt.simulation.simulate` accepts (here: the design, or its
    controller discretized once for all runs, which is what ``simulate`` would do per run)."""
    from .simulation import SimulationError, simulate

    try:
        run = simulate(problem, design, reference=reference, scenario=scenario)
    except SimulationError as exc:
        return None, str(exc)
    e = np.asarray(run.e, float)
    out = dict(run.metrics)
    out["iae"] = float(problem.Ts * np.sum(np.abs(e)))
    out["ise"] = float(problem.Ts * np.sum(e * e))
    return out, None


def evaluate(problem, design, *, scenarios: Sequence[str] | None = None,
             references: Sequence[str] | None = None, executor: Executor | None = None) -> Evaluation:
    """Judge ``design`` on the exact simulator against the problem's specs.

    Parameters
    ----------
    problem : hinfopt.problems.Problem
    design : NcfDesign, TwoDofDesign or controller accepted by :func:`hinfopt.simulation.simulate`
        Needs ``.K`` for the sampled-loop checks (an ``NcfDesign``; a 2-DOF design's
        feedback part ``K_y``, :func:`feedback_controller`). The runs apply the problem's
        ``[feedforward]``.
    scenarios, references : sequence of str, optional
        Default: ``[tuning].scenarios`` / ``[tuning].references`` (all of the
        problem's when it has no [tuning]). The references of the objective terms
        are always run.
    executor : concurrent.futures.Executor, optional
        Runs the simulations (one task per scenario and reference); None = serial.

    Returns
    -------
    Evaluation

    Examples
    --------
    >>> from hinfopt.problems import load_problem
    >>> p = load_problem("index_table")
    >>> ev = p.evaluate(p.design())                        # doctest: +SKIP
    >>> ev.objective < p.specs.trajectory_max_error        # doctest: +SKIP
    True
    """
    tun = problem.tuning
    scen = tuple(scenarios if scenarios is not None else (tun.scenarios if tun else problem.scenarios))
    refs = tuple(references if references is not None else (tun.references if tun else problem.references))
    for s in scen:
        problem.scenario(s)
    for r in refs:
        problem.reference(r)
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor must be a concurrent.futures.Executor or None, got {executor!r}")
    terms = objective_terms(problem, refs)
    run_refs = tuple(dict.fromkeys(refs + tuple(r for t in terms for r in t.references)))
    jobs = [(s, r) for s in scen for r in run_refs]
    runner = _sampled_controller(problem, design)
    if executor is None:
        results = [_run(problem, runner, s, r) for s, r in jobs]
    else:
        futures = [executor.submit(_run, problem, runner, s, r) for s, r in jobs]
        results = [f.result() for f in futures]
    from .simulation import METRIC_NAMES

    metrics: dict[str, dict[str, Mapping[str, float]]] = {s: {} for s in scen}
    errors = []
    for (s, r), (m, err) in zip(jobs, results):
        if err is not None:
            errors.append(f"{s}/{r}: {err}")
            m = dict.fromkeys(METRIC_NAMES + INTEGRAL_METRICS, math.inf)
        metrics[s][r] = FrozenMap(m)

    checks: list[SpecCheck] = []
    violation = 0.0
    pm_min = tun.min_discrete_phase_margin_deg if tun else None
    memo: dict = {}
    if hasattr(design, "K"):
        Kd = runner if runner is not design else _discrete(problem, feedback_controller(design))
        Kd = tuple(np.asarray(x, float) for x in (Kd.A, Kd.B, Kd.C, Kd.D))
    for s in scen:
        lim = problem.specs.limits(s)
        for r in refs:
            kind = "step" if problem.reference(r).type == "step" else "quintic"
            for spec, (metric, rkind) in SPEC_METRICS.items():
                if rkind != kind or spec not in lim:
                    continue
                v = float(metrics[s][r][metric])
                if not math.isfinite(v):
                    v = math.inf
                ok = v <= lim[spec]
                checks.append(SpecCheck(spec, s, r, v, float(lim[spec]), ok))
                violation += max(0.0, v / lim[spec] - 1.0) if math.isfinite(v) else _UNSTABLE_PENALTY
        if hasattr(design, "K"):
            loop = _loop_metrics(problem, Kd, s, memo)
            metrics[s]["loop"] = FrozenMap(loop)
            stable = loop["spectral_radius"] < 1.0
            checks.append(SpecCheck("discrete_stability", s, None, loop["spectral_radius"], 1.0, stable))
            if not stable:
                violation += _UNSTABLE_PENALTY
            if pm_min is not None:
                pm = loop["discrete_phase_margin_deg"]
                c = SpecCheck("min_discrete_phase_margin_deg", s, None, pm, float(pm_min),
                              bool(np.isfinite(pm) and pm >= pm_min), upper=False)
                checks.append(c)
                if not c.met:
                    violation += c.ratio - 1.0 if math.isfinite(c.ratio) else _UNSTABLE_PENALTY
    rules = _rule_quantities(design)
    if tun is not None and rules is not None:
        # the [tuning] design rules, so that every optimizer is held to the same feasible set
        eps, eps_max, fastest = rules
        c = SpecCheck("eps_max_fraction", "all", None, eps, float(tun.eps_max_fraction * eps_max), False)
        checks.append(dataclasses.replace(c, met=c.value <= c.limit))
        c = SpecCheck("pole_nyquist_fraction", "all", None, fastest,
                      float(tun.pole_nyquist_fraction * math.pi / problem.Ts), False)
        checks.append(dataclasses.replace(c, met=c.value <= c.limit))
        violation += sum(max(0.0, c.ratio - 1.0) for c in checks[-2:])
    objective = 0.0
    for t in terms:
        vals = [float(metrics[s][r][t.metric]) for s in scen for r in t.references]
        worst = max((v if math.isfinite(v) else math.inf for v in vals), default=math.nan)
        objective += t.weight * worst
    violation += _UNSTABLE_PENALTY * len(errors)
    return Evaluation(objective=float(objective),
                      metrics=FrozenMap({s: FrozenMap(v) for s, v in metrics.items()}),
                      specs_met=not errors and all(c.met for c in checks), checks=tuple(checks),
                      violation=float(violation), errors=tuple(errors))


def _discrete(problem, K):
    """``hinfopt.discretize(K, Ts, method=[sampling].method)``, as ``simulate`` does."""
    from .discrete import discretize

    return discretize(K, problem.Ts, method=problem.sampling.method)


def _sampled_controller(problem, design):
    """What the runs of :func:`evaluate` simulate: the discrete ``K`` of an ``NcfDesign`` (one
    discretization for every run, the one ``simulate`` would do per run); anything else
    (a 2-DOF design, a PID, a system) as given."""
    from .synthesis import NcfDesign

    if isinstance(design, NcfDesign) and not is_two_dof(design):
        return _discrete(problem, design.K)
    return design


def _rule_quantities(design) -> tuple[float, float, float] | None:
    """``(ε, ε_max, fastest controller pole)`` for the design rules: of ``K_∞`` and ``K`` of an
    ``NcfDesign``; of the whole ``K`` of a 2-DOF design, ``ε_max = 1/γ_min``; None otherwise."""
    rho = lambda M: float(np.max(np.abs(np.linalg.eigvals(np.asarray(M.A, float))), initial=0.0))
    if is_two_dof(design):
        return float(design.eps), 1.0 / float(design.gamma_min), max(rho(design.K), rho(design.K_y))
    if hasattr(design, "K_inf"):
        return float(design.eps), float(design.eps_max), max(rho(design.K_inf), rho(design.K))
    return None


METRIC_UNITS: Mapping[str, str] = {
    "steady_state_error": "rad",
    "max_abs_error": "rad",
    "settling_time": "s",
    "overshoot": "fraction of the final reference",
    "limit_cycle_amplitude": "rad",
    "saturated_fraction": "fraction of samples",
    "stick_slip_events": "count",
    "iae": "rad s",
    "ise": "rad^2 s",
    "spectral_radius": "1",
    "discrete_phase_margin_deg": "deg",
    "crossover_rad_s": "rad/s",
}
"""Units of the metrics of :class:`hinfopt.SimResult` (angles in rad, times in s), of the
integral errors (``iae = Ts Σ|e|``, ``ise = Ts Σ e²``) and of the sampled-loop entries."""

RULE_LABELS: Mapping[str, tuple[str, str]] = {
    "eps_max_fraction": ("eps (design rule: <= eps_max_fraction * eps_max)", "1"),
    "pole_nyquist_fraction": ("fastest controller pole (<= pole_nyquist_fraction * pi/Ts)", "rad/s"),
    "discrete_stability": ("sampled closed-loop spectral radius", "1"),
}
"""What the value of a ``[tuning]`` design-rule check is (its name is the rule's), and its unit."""

_LOOP_SPEC = {"discrete_phase_margin_deg": "min_discrete_phase_margin_deg", "spectral_radius": "discrete_stability"}


def _cell(name: str, v) -> str:
    v = float(v)
    if name == "settling_time" and v == math.inf:
        return "never"
    if name == "settling_time" and v == 0.0:
        return "0 (in band)"
    return "inf" if v == math.inf else "–" if not math.isfinite(v) else f"{v:.5g}"


def comparison_table(before: Evaluation, after: Evaluation, *,
                     labels: tuple[str, str] = ("before", "after")) -> str:
    """Side-by-side text table of every metric in every scenario of two evaluations, with
    units and the spec that applies, then the design rules named by their quantity."""
    spec = {}
    for c in after.checks:
        metric = SPEC_METRICS[c.name][0] if c.name in SPEC_METRICS else c.name
        spec[c.scenario, c.reference or "loop", metric] = ("<=" if c.upper else ">=") + f"{c.limit:.4g}"
    head = (f"{'scenario':<12} {'reference':<11} {'metric':<27} {labels[0]:>12} {labels[1]:>12} "
            f"{'spec':>10}  unit")
    lines = [head, "-" * (len(head) + 6)]
    for s, refs in after.metrics.items():
        for r, m in refs.items():
            for name, v in m.items():
                b = before.metrics.get(s, {}).get(r, {}).get(name, math.nan)
                sp = spec.get((s, r, name)) or spec.get((s, r, _LOOP_SPEC.get(name, "")), "")
                lines.append(f"{s:<12} {r:<11} {name:<27} {_cell(name, b):>12} {_cell(name, v):>12} "
                             f"{sp:>10}  {METRIC_UNITS.get(name, '')}")
    lines.append("settling_time: 'never' = still outside the settling band at the end; "
                 "'0 (in band)' = never left the band")
    prev = {(c.name, c.scenario): c for c in before.checks}
    for c in after.checks:
        if c.scenario == "all":
            label, unit = RULE_LABELS.get(c.name, (c.name, ""))
            b = prev.get((c.name, c.scenario))
            lines.append(f"design rule: {label}: {labels[0]} {_cell(c.name, b.value if b else math.nan)}, "
                         f"{labels[1]} {_cell(c.name, c.value)}, limit {'<=' if c.upper else '>='}{c.limit:.4g} "
                         f"{unit}".rstrip())
    lines.append(f"objective: {labels[0]} {_cell('objective', before.objective)}, "
                 f"{labels[1]} {_cell('objective', after.objective)}; "
                 f"specs met: {labels[0]} {before.specs_met}, {labels[1]} {after.specs_met}")
    return "\n".join(lines)