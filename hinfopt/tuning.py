r"""Tune the loop-shaping weights and ε against time-domain specs (IPOPT via CasADi).

:func:`tune` chooses the tuned variables — weight parameters by full name
(``"W1.kp"``, ``"W1.wz"``, ``"W2.wp"``), the NCF margin ``"eps"`` and the
scales of the trajectory feedforward (``"feedforward.velocity"``,
``"feedforward.acceleration"``, when the problem has ``[feedforward]``); the
problem's other parameters stay fixed — so that the loop meets the problem's
``[specs]`` in every scenario of ``[tuning]`` and minimizes the objective
(:func:`hinfopt.evaluation.objective_terms`), with gradients through the
McFarlane–Glover synthesis (:mod:`hinfopt.casadi_synthesis`, ``Gs = W2 G W1``,
SISO or MIMO) and through a smooth simulation twin of the nonlinear
sampled-data loop of the scenario's mechanism (:mod:`hinfopt.twin`). The
result is re-validated on the exact simulator by
:func:`hinfopt.evaluation.evaluate`, the single definition of the objective.

The nonlinear program
---------------------
Variables (scaled to O(1)): ``z_i = ln(θ_i/θ_i⁰)`` for the weight parameters,
``z_ε = (ε − ε⁰)/0.1``, ``z_f = (f − f⁰)/s_f`` for a feedforward scale
(:class:`TunedVariable`; the gains are affine in it and enter the twin as
``u_ff``, :mod:`hinfopt.twin`), one ``z_j = τ_j/τ_j⁰`` per objective term (the
epigraph of the term, ``τ_j⁰`` its twin value at the start) and, for the
sample-wise terms (``max_abs_error``, ``overshoot``), one ``τ_sr/τ_j⁰`` per
scenario and reference (that run's value). Minimize ``Σ_j w_j τ_j⁰ z_j / Σ_j w_j τ_j⁰``
subject to, for every tuning scenario ``s`` (rows scaled by their limits):

====================================  ===========================================================
group name                            constraint (twin samples ``e_k``, limits from ``specs.limits(s)``)
====================================  ===========================================================
``tracking_epigraph``                 ``(e_k/τ⁰)² ≤ τ_sr²`` (one row per sample and output)
``overshoot_epigraph``                ``−sgn(A) e_k/|A| ≤ τ_sr`` (overshoot objective on a step)
``objective_epigraph``                ``τ_sr ≤ τ_j`` (active for the worst scenario); integrated
                                      terms: ``J_s/τ_j⁰ ≤ τ_j``
``trajectory_max_error``              ``τ_sr τ⁰ ≤ trajectory_max_error`` (or per sample
                                      ``(e_k/limit)² ≤ 1`` when the objective has no τ_sr)
``step_overshoot``                    ``−sgn(A) e_k/|A| ≤ overshoot`` for ``t_k < step_settling_time``
``step_settling_time``                ``−min(band/|A|, overshoot) ≤ sgn(A) e_k/|A| ≤ band/|A|``
                                      for ``t_k ≥ step_settling_time`` (one two-sided row)
``steady_state_error``                dead band of the stuck equilibrium ≤ spec (below); the twin
                                      cannot stick
``discrete_stability``                spectral radius of the sampled loop (ZOH plant, Tustin K) ≤
                                      ``stability_radius``
``min_discrete_phase_margin_deg``     phase margin at the first gain crossing of each loop ``L_j``
                                      (broken at plant input ``j``, the others closed) ≥ the
                                      [tuning] value, as ``2 − pm/pm_min ≤ 1`` (a negative margin
                                      violates it)
``loop_gain_peak``                    ``max |L_j(e^{jωTs})| ≤ 1`` over the frequencies above that
                                      crossing: no other crossing (resonances gain-stabilized)
``eps_max_fraction``                  ``ε ≤ ρ ε_max(θ)``
``pole_nyquist_fraction``             fastest pole of K ≤ fraction·π/Ts
====================================  ===========================================================

and the bounds ``[tuning].lower/upper``. ``A`` is the step's final value per
output (outputs with a zero final value get no step rows). The time-domain
rows (the spec names) must hold with a relative margin ``spec_margin``
(default 2 %) on the twin, so that the exact simulation meets them too.
The sampled-data constraints (stability, phase margin, pole vs Nyquist) are
what limits the gain: with Tustin at 2 ms the discrete phase margin of the
paper's loop falls from 75° at kp = 70 to 37° at 600, so the continuous ε
alone would let the tuner drive kp to the sampling limit.

Objective terms: ``max_abs_error`` (``max_k |e_k|`` over outputs, by the
epigraph rows), ``overshoot`` (step references), ``ise = Ts Σ e_k²`` and the
smooth ``iae ≈ Ts Σ (√(e_k² + η²) − η)`` (``η`` =
:attr:`TuneSettings.iae_smoothing`); the other metrics of
:data:`hinfopt.simulation.METRIC_NAMES` (settling time, steady-state error,
limit cycles, stick-slip counts) are not smooth or not reproduced by a twin
that cannot stick: they are refused as objectives and used as specs.

Dead band: with the surfaces stuck, the continuous equilibrium of
``0 = A x + B K(0)(r − C x) + d − Σ_i b_i f_i`` gives
``e(f) = e(0) + Σ_i C M⁻¹ b_i f_i`` (``M = A − B K(0) C``); the row bounds
``|e(0)| + Σ_i |C M⁻¹ b_i| F_{s,i}`` (worst output) by the spec. For the rigid
servo without spring this is ``F_s/|K(0)|``. A controller with an integrator
(``K(0)`` infinite) gets no dead-band row; its steady state is judged on the
exact simulator only.

The phase margin uses the first (lowest) crossover ``ω_c`` found numerically (by
:func:`hinfopt.evaluation.loop_margins`' search), plus one symbolic Newton step on
``ln|L_j|² = 0`` from the held root (a callback with a zero Jacobian): the value
is unchanged (the residual is ~1e-15) and its derivative is the
implicit-function-theorem derivative ``dω_c/dp = −g_p/g_ω``. Together with the
``loop_gain_peak`` row the first crossing is the only one, so its margin is the
loop's (the smallest over the crossings, which :func:`hinfopt.evaluation.evaluate`
checks). Following the worst crossing instead makes the row jump where a
resonance peak reaches ``|L| = 1`` (two_mass: a new crossing pair at 261 and
273 rad/s with −112°), and IPOPT does not converge. The peak is ``|L_j|`` at
the held frequency of its largest local maximum above ``ω_c`` (or at the grid's
end below Nyquist, a fixed frequency): at a maximum ``∂|L|/∂ω = 0``, so holding
the frequency gives the exact first derivative (envelope theorem). The row
excludes designs that phase-stabilize a resonance above crossover (peak > 1
with every crossing's margin met), which the exact check would accept: on the
built-in two_mass problem this costs 1.3 % of the objective (0.03450 rad vs
0.03405 at kp 28, ωz 18.5, ε 0.448, whose soft-shaft peak is 1.057). IPOPT runs
with a limited-memory Hessian
(the eigenvalue and crossover devices are exact to first order only).

Evaluation: one pass for values and Jacobian
--------------------------------------------
With ``z_d`` the ``n_d`` design variables, the rows are
``g(z, e(p(z_d)), q(z_d))``: ``p`` the Tustin controller, ``q`` the scalar
design quantities (``ε_max``, dead bands, spectral radii, phase margins,
fastest pole), ``e`` the twin errors. :attr:`TuningNlp.full_fun` evaluates, in
one pass, ``p, q`` and their Jacobians (CasADi AD of the design stage, ``n_d``
columns), the twin runs with the forward sensitivities
``E = (∂e/∂p)(dp/dz_d)`` propagated alongside the state
(:meth:`hinfopt.twin.TwinLoop.sensitivity`), and the chain rule
``dg/dz = ∂g/∂z + [∂g/∂q · dq/dz_d + ∂g/∂e · E, 0]``. IPOPT asks for ``g``
and then ``jac_g`` at the same point; both come from that one evaluation.

Constraint screening (exact)
----------------------------
The per-sample rows (``tracking_epigraph``, ``step_overshoot``,
``step_settling_time``; 6306 of 6323 rows in the built-in problem) are almost
all far from their bounds. IPOPT gets a working set
(:meth:`TuningNlp.working_set`: all other rows, and the per-sample rows near
a local minimum of their slack), and at its solution every row is checked;
violated rows (beyond IPOPT's ``constr_viol_tol``) join the working set and
IPOPT restarts from that point. The loop ends only when the full problem's
rows hold, so the answer is a KKT point of the full NLP: the rows left out
are inactive, with zero multipliers.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np
import scipy.optimize as sopt

from .casadi_synthesis import _NumericCallback, casadi_synthesis, spectral_radius
from .casadi_twodof import casadi_synthesis_2dof
from .evaluation import (SPEC_METRICS, Evaluation, _loop_search, _plain, _zoh_matrices, evaluate,
                         objective_terms)
from .problems import FrozenMap, Problem, load_problem
from .twin import TwinSettings, pack_controller, twin_loop
from .twin import _feedforward_gains as _twin_feedforward_gains

__all__ = ["tune", "TuneSettings", "TuneResult", "TuneIteration", "TunedVariable", "TuningNlp", "tuning_nlp",
           "gradient_check"]

_EPS_SCALE = 0.1                  # z_eps = (eps - eps0)/0.1: eps moves by O(0.1)
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_TWIN_OBJECTIVES = ("max_abs_error", "overshoot", "iae", "ise")
_SAMPLEWISE = ("max_abs_error", "overshoot")


def _number(owner: str, name: str, value, *, low: float, high: float = math.inf, low_open: bool = True,
            integer: bool = False):
    ok_type = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, ok_type):
        raise TypeError(f"{owner}: {name}={value!r} must be {'an int' if integer else 'a real number'}")
    if not (math.isfinite(value) and (value > low if low_open else value >= low) and value < high):
        rng = f"{'(' if low_open else '['}{low}, {high})"
        raise ValueError(f"{owner}: {name}={value!r} must be finite and in {rng}")
    return value


@dataclass(frozen=True)
class TuneSettings:
    """Every option of :func:`tune` (IPOPT, twin, NLP margins, screening).

    Parameters
    ----------
    max_iter : int
        IPOPT iteration limit over all screening rounds (default 100).
    tol, acceptable_tol : float
        IPOPT's ``tol`` and ``acceptable_tol`` on the scaled NLP (> 0).
    constr_viol_tol : float
        IPOPT's ``constr_viol_tol``; a row outside the working set must meet it too.
    print_level : int
        IPOPT's own output, 0 (default: silent) … 12; IPOPT prints on stdout.
        Progress is reported through ``tune(progress=...)`` instead.
    ipopt_options : mapping
        Further IPOPT options by name without the ``ipopt.`` prefix (passed through
        last, so they override the ones above), e.g. ``{"mu_strategy": "monotone"}``.
    twin : TwinSettings
        Smoothing scales and RK4 substeps of the twin.
    spec_margin : float
        The twin must meet every time-domain spec with this relative margin
        (row ``≤ 1 − spec_margin``), so that the exact, quantized simulation,
        which differs from the twin by ~1e-4 relative, still meets it.
    exact_margin : float
        Relative margin of the rows computed exactly (sampled loop, ε, poles),
        above ``constr_viol_tol``, so that the independent checks pass strictly.
    stability_radius : float
        Bound on the spectral radius of the sampled closed loop (< 1).
    iae_smoothing : float
        ``η`` of the smooth ``|e| ≈ √(e² + η²) − η`` of an ``iae`` objective (units of e).
    screen_fraction : float
        Per-sample rows whose slack is below this fraction of their bound are candidates
        for the working set (:meth:`TuningNlp.working_set`).
    screen_window : int
        ... if they lie within this many samples of a local minimum of the slack.
    """

    max_iter: int = 100
    tol: float = 1e-6
    acceptable_tol: float = 1e-4
    constr_viol_tol: float = 1e-6
    print_level: int = 0
    ipopt_options: Mapping[str, Any] = field(default_factory=lambda: FrozenMap({}))
    twin: TwinSettings = TwinSettings()
    spec_margin: float = 0.02
    exact_margin: float = 1e-5
    stability_radius: float = 0.999
    iae_smoothing: float = 1e-6
    screen_fraction: float = 0.5
    screen_window: int = 30

    def __post_init__(self):
        own = "TuneSettings"
        _number(own, "max_iter", self.max_iter, low=1, low_open=False, integer=True)
        for name in ("tol", "acceptable_tol", "constr_viol_tol", "iae_smoothing"):
            _number(own, name, getattr(self, name), low=0.0)
        _number(own, "print_level", self.print_level, low=0, high=13, low_open=False, integer=True)
        _number(own, "spec_margin", self.spec_margin, low=0.0, high=1.0, low_open=False)
        _number(own, "exact_margin", self.exact_margin, low=0.0, high=0.1, low_open=False)
        _number(own, "stability_radius", self.stability_radius, low=0.0, high=1.0)
        _number(own, "screen_fraction", self.screen_fraction, low=0.0, high=1.0 + 1e-12)
        _number(own, "screen_window", self.screen_window, low=0, low_open=False, integer=True)
        if not isinstance(self.twin, TwinSettings):
            raise TypeError(f"{own}: twin={self.twin!r} must be a hinfopt.TwinSettings")
        if not isinstance(self.ipopt_options, Mapping) or not all(isinstance(k, str) for k in self.ipopt_options):
            raise TypeError(f"{own}: ipopt_options={self.ipopt_options!r} must be a mapping of IPOPT option "
                            "names (str, without 'ipopt.') to values")
        object.__setattr__(self, "ipopt_options", FrozenMap(dict(self.ipopt_options)))

    def nlpsol_options(self) -> dict[str, Any]:
        """The options given to ``casadi.nlpsol(..., "ipopt", ...)`` (without the iteration callback)."""
        opts = {"ipopt.hessian_approximation": "limited-memory", "ipopt.tol": self.tol,
                "ipopt.acceptable_tol": self.acceptable_tol, "ipopt.constr_viol_tol": self.constr_viol_tol,
                "ipopt.print_level": self.print_level, "ipopt.sb": "yes", "print_time": False,
                "ipopt.honor_original_bounds": "yes", "ipopt.mu_strategy": "adaptive"}
        opts.update({f"ipopt.{k}": v for k, v in self.ipopt_options.items()})
        return opts

    def to_dict(self) -> dict:
        """Plain JSON types."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in ("twin", "ipopt_options")}
        return {**_plain(d), "twin": self.twin.to_dict(), "ipopt_options": _plain(dict(self.ipopt_options))}


# ------------------------------------------------------------------ tuned variables

@dataclass(frozen=True)
class TunedVariable:
    """One tuned parameter: its full name, start value and bounds.

    ``name`` is ``"W1.<field>"``, ``"W2.<field>"`` (weight parameters, scaled
    ``z = ln(x/x0)``), ``"eps"`` (``z = (ε − ε0)/0.1``) or ``"feedforward.velocity"`` /
    ``"feedforward.acceleration"`` (linear, ``z = (x − x0)/s`` with
    ``s = max(|x0|, (upper − lower)/10)``: a gain may start at 0).
    """

    name: str
    x0: float
    lower: float
    upper: float

    @property
    def slot(self) -> str:
        """``"W1"``, ``"W2"``, ``"eps"`` or ``"feedforward"``."""
        return self.name.split(".", 1)[0]

    @property
    def linear(self) -> bool:
        """Scaled linearly (ε, feedforward gains) rather than on a log scale (weight parameters)."""
        return self.slot in ("eps", "feedforward")

    @property
    def scale(self) -> float:
        """``s`` of a linear variable (0.1 for ε), 1 for the log-scaled ones."""
        if self.slot == "eps":
            return _EPS_SCALE
        if self.slot == "feedforward":
            return max(abs(self.x0), (self.upper - self.lower) / 10.0)
        return 1.0

    def value(self, z):
        """The parameter at the scaled variable ``z`` (numbers or CasADi expressions)."""
        if self.linear:
            return self.x0 + self.scale * z
        return self.x0 * (ca.exp(z) if isinstance(z, (ca.MX, ca.SX)) else np.exp(z))

    def encode(self, value: float) -> float:
        return (value - self.x0) / self.scale if self.linear else math.log(value / self.x0)


def _full_name(key: str, problem) -> str:
    """The full parameter name of ``key`` (``Problem.resolve_name`` when the problem has it:
    a bare or partial name matching exactly one full name); ``"eps"`` and ``"W1.kp"`` stay."""
    if hasattr(problem, "resolve_name"):
        try:
            return problem.resolve_name(key)
        except ValueError as exc:
            raise ValueError(f"tuned variable {key!r}: {exc}") from exc
    if key == "eps" or key.startswith(("W1.", "W2.")):
        return key
    if key in tuple(problem.weights.W1.names):
        return f"W1.{key}"
    raise ValueError(f"tuned variable {key!r} is not a parameter of problem {problem.name!r}; "
                     f"known: {sorted(_parameters(problem))}")


def _parameters(problem) -> dict[str, float]:
    """Every tunable parameter of ``problem`` by full name (``Problem.parameters()`` when it exists)."""
    if hasattr(problem, "parameters"):
        return {k: float(v) for k, v in problem.parameters().items()}
    out = {}
    for slot in ("W1", "W2"):
        w = getattr(problem.weights, slot)
        if w is not None:
            out.update({f"{slot}.{n}": float(getattr(w, n)) for n in w.names})
    if problem.synthesis.eps is not None:
        out["eps"] = float(problem.synthesis.eps)
    return out


def _design(problem, values: Mapping[str, float]):
    """The ``NcfDesign`` with every parameter at ``values`` (full names): ``Problem.design_with``
    when the problem has it, else ``ncfsyn(G, W1, W2, eps=...)`` with the weights' ``from_values``."""
    if hasattr(problem, "design_with"):
        return problem.design_with(dict(values))
    from .synthesis import ncfsyn

    ws = []
    for slot in ("W1", "W2"):
        w = getattr(problem.weights, slot)
        ws.append(None if w is None else
                  w.from_values({n: values[f"{slot}.{n}"] for n in w.names}).tf())
    return ncfsyn(problem.plant, ws[0], ws[1], eps=values["eps"])


def _resolve_variables(problem, x0, variables) -> tuple[tuple[TunedVariable, ...], dict[str, float]]:
    """The tuned variables (``variables``, else ``[tuning].variables``, else the keys of
    ``[tuning].x0``) with their start values and bounds, and every parameter's start value."""
    tun = problem.tuning
    known = _parameters(problem)
    x0t = {_full_name(k, problem): float(v) for k, v in tun.x0.items()}
    lower = {_full_name(k, problem): float(v) for k, v in tun.lower.items()}
    upper = {_full_name(k, problem): float(v) for k, v in tun.upper.items()}
    if variables is None:
        variables = getattr(tun, "variables", None) or tuple(x0t)
    if isinstance(variables, str) or not all(isinstance(v, str) for v in variables):
        raise TypeError(f"variables={variables!r} must be a sequence of parameter names such as "
                        "('W1.kp', 'W1.wz', 'eps')")
    names = tuple(dict.fromkeys(_full_name(v, problem) for v in variables))
    start = {**known, **x0t}
    if x0 is not None:
        if not isinstance(x0, Mapping):
            raise TypeError(f"x0={x0!r} must be a mapping of parameter names to start values")
        given = {_full_name(k, problem): float(v) for k, v in x0.items()}
        if set(given) != set(names):
            raise ValueError(f"x0={dict(x0)!r} must give exactly the tuned variables {names}")
        start.update(given)
    out = []
    for n in names:
        if n not in start or (n != "eps" and n not in known):
            raise ValueError(f"tuned variable {n!r} is not a parameter of problem {problem.name!r}; "
                             f"known: {sorted(known)}")
        if n not in lower or n not in upper:
            raise ValueError(f"tuned variable {n!r} needs bounds in [tuning].lower and [tuning].upper")
        lo, hi, v = lower[n], upper[n], start[n]
        if not lo <= v <= hi:
            short = n.split(".", 1)[-1] if n.startswith("W1.") else n
            raise ValueError(f"x0[{short!r}]={v!r} is outside the tuning bounds [{lo}, {hi}]")
        if not (n == "eps" or n.startswith("feedforward.")) and not lo > 0:
            raise ValueError(f"[tuning].lower[{n!r}]={lo!r} must be > 0 (weight parameters are tuned on a log scale)")
        out.append(TunedVariable(n, v, lo, hi))
    if "eps" not in start:
        raise ValueError(f"problem {problem.name!r} fixes no eps ([synthesis] gives gamma_rel); tune 'eps' "
                         "or set [synthesis].eps")
    return tuple(out), start


# ------------------------------------------------------------------ frequency response pieces

def _freq_resp_ca(A, B, C, D, c, s):
    """Real and imaginary part of ``C (zI − A)⁻¹ B + D`` at ``z = c + j s`` (SISO, CasADi)."""
    n = A.shape[0]
    I = ca.DM.eye(n)
    Mr = c * I - A
    big = ca.vertcat(ca.horzcat(Mr, -s * I), ca.horzcat(s * I, Mr))
    x = ca.solve(big, ca.vertcat(B, ca.DM.zeros(n, 1)))
    return (C @ x[:n] + D)[0, 0], (C @ x[n:])[0, 0]


def _crossover_guess(Ts: float):
    """Numeric ``[ln ω_c, ln ω_p]`` of a SISO discrete loop ``(A, B, C, D)``: ``ω_c`` its first
    (lowest) gain crossing ``|L(e^{jωTs})| = 1`` (:func:`hinfopt.evaluation.loop_margins`' search),
    ``ω_p`` where ``|L|`` is largest above it — the largest interior local maximum of ``ln|L|``
    on the grid above ``ω_c``, refined by a bounded scalar search (``xatol`` 1e-12 in ``ln ω``),
    or the grid's last point (just below Nyquist) when that is larger. Without a crossing ``ω_c``
    is the lowest grid frequency; the phase-margin row is then meaningless, which the exact
    checks of :func:`hinfopt.evaluation.evaluate` report."""
    def fun(A, B, C, D):
        crossings, lw, g, logmag = _loop_search(A, B, C, D, Ts)
        lwc = math.log(crossings[0][0]) if crossings else float(lw[0])
        above = np.nonzero(lw > lwc)[0]
        i = int(above[0]) if above.size else lw.size - 1
        peaks = [k for k in range(max(i, 1), lw.size - 1) if g[k] >= g[k - 1] and g[k] >= g[k + 1]]
        lwp = float(lw[-1])
        if peaks:
            k = max(peaks, key=lambda k: g[k])
            if g[k] > g[-1]:
                r = sopt.minimize_scalar(lambda x: -logmag(x), bounds=(lw[k - 1], lw[k + 1]), method="bounded",
                                         options={"xatol": 1e-12})
                lwp = float(r.x)
        return np.array([lwc, lwp])

    return fun


def _loop_logmag(nL: int, Ts: float) -> ca.Function:
    """``(ln ω, A, B, C, D) → (ln|L|², ∂/∂ln ω, Re L, Im L)`` of a SISO discrete loop at ``z = e^{jωTs}``."""
    lw = ca.MX.sym("lw")
    A, B = ca.MX.sym("A", nL, nL), ca.MX.sym("B", nL, 1)
    C, D = ca.MX.sym("C", 1, nL), ca.MX.sym("D", 1, 1)
    wT = ca.exp(lw) * Ts
    Lr, Li = _freq_resp_ca(A, B, C, D, ca.cos(wT), ca.sin(wT))
    g = ca.log(Lr ** 2 + Li ** 2)
    return ca.Function("loop_logmag", [lw, A, B, C, D], [g, ca.jacobian(g, lw), Lr, Li])


# ------------------------------------------------------------------ the NLP

@dataclass(frozen=True)
class _Group:
    name: str
    scenario: str | None
    reference: str | None
    rows: slice
    per_sample: bool = False          # one row per twin sample: screened (see TuningNlp.working_set)
    tau_index: int | None = None      # epigraph rows: index of their τ_sr in z
    epigraph: str | None = None       # "square": (v/τ0)² − τ² ≤ 0; "linear": v − τ ≤ 0


@dataclass(frozen=True)
class _TermSlot:
    """One objective term in the NLP: its epigraph variable, scale and the (scenario, reference) runs."""

    metric: str
    weight: float
    z_index: int
    scale: float                                   # τ_j⁰: the twin's value at the start (> 0)
    runs: tuple[tuple[str, str], ...]
    pair_index: Mapping[tuple[str, str], int]      # sample-wise terms: z index of τ_sr


@dataclass(frozen=True)
class TuningNlp:
    """The tuner's nonlinear program (CasADi functions and row bookkeeping).

    ``full_fun(z) → (g, jac_g, aux, jac_aux)`` evaluates every scaled constraint row
    (feasible when ``lbg ≤ g ≤ ubg``, see the module table), the smooth scalar functions
    used by the gradient check, and both Jacobians in one pass (design stage with its
    Jacobian, twin runs with their forward sensitivities, rows by the chain rule);
    ``value_fun(z) → (g, aux, twin_max, term_values)`` the same values without derivatives.
    ``decode(z)`` gives the tuned variables by full name.
    """

    variables: tuple[TunedVariable, ...]
    fixed: Mapping[str, float]
    terms: tuple[_TermSlot, ...]
    objective_scale: float
    z0: np.ndarray
    lbz: np.ndarray
    ubz: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    groups: tuple[_Group, ...]
    full_fun: ca.Function
    value_fun: ca.Function
    objective: ca.Function
    aux_names: tuple[str, ...]
    twin_names: tuple[str, ...]
    settings: TuneSettings
    keep: tuple[Any, ...] = field(repr=False)
    _last: dict = field(default_factory=dict, repr=False, compare=False)

    def values(self, z) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``value_fun(z)`` as arrays ``(g, aux, twin_max, term_values)``; the last point's are kept,
        so that the rows, the twin's errors and the tightening at one point cost one evaluation."""
        z = np.asarray(z, float).ravel()
        key = z.tobytes()
        if self._last.get("key") != key:
            out = tuple(np.array(v).ravel() for v in self.value_fun(ca.DM(z)))
            self._last.clear()
            self._last.update(key=key, out=out)
        return self._last["out"]

    @property
    def names(self) -> tuple[str, ...]:
        """Full names of the tuned variables, in z order."""
        return tuple(v.name for v in self.variables)

    def encode(self, values: Mapping[str, float], tau: float = 1.0) -> np.ndarray:
        """The scaled variables of a point (tuned variables by full or W1-short name; every
        epigraph variable at ``tau`` in units of its scale)."""
        byname = {(k if k == "eps" or "." in k else f"W1.{k}"): float(v) for k, v in values.items()}
        zd = [v.encode(byname[v.name]) for v in self.variables]
        return np.concatenate([zd, np.full(self.z0.size - len(zd), tau)])

    def decode(self, z) -> dict[str, float]:
        """The tuned variables at ``z`` by full name."""
        z = np.asarray(z, float).ravel()
        return {v.name: float(v.value(z[i])) for i, v in enumerate(self.variables)}

    def aux(self, values: Mapping[str, float]) -> dict[str, float]:
        """The smooth scalar functions (γ_min, phase margins, ...) at a point, by name."""
        vals = self.values(self.encode(values))[1]
        return dict(zip(self.aux_names, map(float, vals)))

    def twin_max_errors(self, z) -> dict[str, float]:
        """The twin's ``max |e_k|`` per ``"scenario/reference"`` at ``z``."""
        return dict(zip(self.twin_names, map(float, self.values(z)[2])))

    def twin_objective(self, z) -> float:
        """The objective on the twin at ``z`` (objective units), from the tightened epigraph."""
        return float(self.objective(self.tighten(z))) * self.objective_scale

    def tighten(self, z) -> np.ndarray:
        """``z`` with the epigraph variables at their smallest feasible values (each ``τ_sr`` at
        its run's value, each ``τ_j`` at the worst of its runs): the rows then judge the design."""
        z = np.array(z, float).ravel()
        vals = iter(self.values(z)[3])
        for t in self.terms:
            v = np.array([next(vals) for _ in t.runs]) / t.scale
            for (s, r), vi in zip(t.runs, v):
                if (s, r) in t.pair_index:
                    z[t.pair_index[s, r]] = vi
            z[t.z_index] = float(np.max(v))
        return z

    def rows(self, z) -> np.ndarray:
        """Every scaled constraint row at ``z``."""
        return self.values(z)[0].copy()

    def violations(self, z) -> list[tuple[float, _Group]]:
        """``(max(g − ubg, lbg − g), group)`` per constraint group (rows are scaled to
        O(1): a spec row is its value divided by its limit), largest first; ≤ 0 is feasible."""
        g = self.rows(z)
        over = np.maximum(g - self.ubg, self.lbg - g)
        return sorted(((float(np.max(over[grp.rows])), grp) for grp in self.groups), key=lambda x: -x[0])

    def working_set(self, z, g=None) -> np.ndarray:
        r"""Indices of the rows given to IPOPT at ``z``: every row that is not per-sample, and
        of each per-sample group (one sampled signal: one output of one run) the rows whose
        slack is below ``settings.screen_fraction`` of their bound and that lie within
        ``settings.screen_window`` samples of a local minimum of the slack, and the rows
        within that window of the group's smallest slack (so that every output's peak is
        watched, however far from its bound).

        The slack is in the units of the sampled quantity: ``1 − |e_k|/(τ0 τ_sr)`` for the
        square epigraph rows ``(e_k/τ0)² ≤ τ_sr²``, ``−g_k/τ_sr`` for the linear ones
        ``v_k − τ_sr ≤ 0``, the smaller of ``(ub − g_k)/|ub|`` and ``(g_k − lb)/|lb|`` for the
        other rows (a zero bound counts as 1, the unit of the rows). A violated row has a
        negative slack, so the most violated row of a group is always selected; ``g`` (all
        rows at ``z``) is computed when not given."""
        z = np.asarray(z, float).ravel()
        g = self.rows(z) if g is None else g
        frac, window = self.settings.screen_fraction, self.settings.screen_window
        keep = []
        for grp in self.groups:
            idx = np.arange(grp.rows.start, grp.rows.stop)
            if not grp.per_sample:
                keep.append(idx)
                continue
            gg, lb, ub = g[grp.rows], self.lbg[grp.rows], self.ubg[grp.rows]
            if grp.epigraph == "square":
                tau = z[grp.tau_index]
                slack = 1.0 - np.sqrt(np.maximum(gg + tau ** 2, 0.0)) / max(tau, 1e-300)
            elif grp.epigraph == "linear":
                slack = -gg / max(z[grp.tau_index], 1e-300)
            else:
                slack = np.minimum((ub - gg) / _unit(ub), (gg - lb) / _unit(lb))     # inf for no bound
            pad = np.concatenate([[np.inf], slack, [np.inf]])
            minima = np.nonzero((slack <= pad[:-2]) & (slack <= pad[2:]) & (slack < frac))[0]
            near = np.zeros(slack.size, bool)
            for i in minima:
                near[max(0, i - window):i + window + 1] = True
            g0 = int(np.argmin(slack))                  # the group's peak, whatever its slack
            near[max(0, g0 - window):g0 + window + 1] = True
            keep.append(idx[near & ((slack < frac) | (np.abs(idx - idx[g0]) <= window))])
        return np.concatenate(keep)


def _unit(bound: np.ndarray) -> np.ndarray:
    """``|bound|``, or 1 where it is zero or infinite (rows are scaled to O(1))."""
    b = np.abs(bound)
    return np.where((b > 0) & np.isfinite(b), b, 1.0)


class _Rows:
    """The rows, bounds, groups and smooth scalar functions of the NLP as they are added
    (SX in ``z``, the twin errors and the design quantities ``q``)."""

    def __init__(self, settings: TuneSettings):
        self.settings = settings
        self.rows: list[ca.SX] = []
        self.lbs: list[np.ndarray] = []
        self.ubs: list[np.ndarray] = []
        self.groups: list[_Group] = []
        self.aux: list[ca.SX] = []
        self.aux_names: list[str] = []
        self.q_mx: list[ca.MX] = []
        self.q_sym: list[ca.SX] = []
        self.n = 0

    def quantity(self, expr: ca.MX, name: str | None = None) -> ca.SX:
        """A scalar of the design stage, seen by the rows as a placeholder symbol (and, named,
        one of the smooth functions of the gradient check)."""
        self.q_mx.append(expr)
        self.q_sym.append(ca.SX.sym(f"q{len(self.q_sym)}"))
        if name is not None:
            self.smooth(name, self.q_sym[-1])
        return self.q_sym[-1]

    def smooth(self, name: str, expr: ca.SX) -> None:
        self.aux.append(expr)
        self.aux_names.append(name)

    def add(self, name, expr, scenario=None, reference=None, lb=-np.inf, ub=1.0, *, tau_index=None,
            per_sample=False, epigraph=None):
        """Rows ``lb ≤ expr ≤ ub``; spec rows are tightened by ``spec_margin``, the exact ones
        by ``exact_margin``, the epigraph rows not at all."""
        expr = ca.vec(expr)
        if epigraph is not None or name.endswith("_epigraph"):
            shrink = 1.0
        else:
            shrink = 1.0 - (self.settings.spec_margin if name in SPEC_METRICS else self.settings.exact_margin)
        k = int(expr.shape[0])
        self.rows.append(expr)
        self.lbs.append(np.broadcast_to(np.asarray(lb, float) * shrink, (k,)).copy())
        self.ubs.append(np.broadcast_to(np.asarray(ub, float) * shrink, (k,)).copy())
        self.groups.append(_Group(name, scenario, reference, slice(self.n, self.n + k),
                                  per_sample or epigraph is not None, tau_index, epigraph))
        self.n += k


def _final_values(tw) -> np.ndarray:
    """The reference's final value per output."""
    return np.asarray(tw.r, float).reshape(tw.t.size, -1)[-1]


def _step_rows(b: _Rows, tw, e, lim, s, r):
    """Overshoot before the settling time and the band after it, per output with a nonzero final value."""
    ovs = lim.get("step_overshoot")
    ts_spec, band = lim.get("step_settling_time"), lim.get("settling_band")
    # settling time = the sample after the last one outside the band (hinfopt.simulation), so
    # "settled by ts" holds the band from the last sample at or before ts on
    if ts_spec is not None and band is not None:
        late = np.arange(tw.t.size) >= np.searchsorted(tw.t, ts_spec, side="right") - 1
    else:
        late = tw.t < -1.0
    i1 = int(np.argmax(late)) if late.any() else tw.t.size
    for i, a in enumerate(_final_values(tw)):
        if a == 0:
            continue
        amp = abs(a)
        es = math.copysign(1.0, a) * e[i, :] / amp
        if ovs is not None and i1 > 0:
            b.add("step_overshoot", es[:, :i1], s, r, lb=-ovs, ub=np.inf, per_sample=True)
        if late.any():
            low = -min(band / amp, np.inf if ovs is None else ovs)
            b.add("step_settling_time", es[:, i1:], s, r, lb=low, ub=band / amp, per_sample=True)


def _term_value_expr(metric: str, tw, e, Ts: float, eta: float):
    """The twin's smooth value of one objective metric on one run (SX of the errors ``e``)."""
    if metric == "max_abs_error":
        return ca.mmax(ca.fabs(e))
    if metric == "overshoot":
        a = _final_values(tw)
        rows = [-math.copysign(1.0, ai) * e[i, :] / abs(ai) for i, ai in enumerate(a) if ai != 0]
        return ca.fmax(0.0, ca.mmax(ca.horzcat(*rows))) if rows else ca.SX(0.0)
    if metric == "ise":
        return Ts * ca.sumsqr(e)
    return Ts * ca.sum2(ca.sum1(ca.sqrt(e ** 2 + eta ** 2) - eta))       # iae, smooth


def _dead_band(problem, scenario: str, K0: ca.MX, K0_start: np.ndarray, r_end: np.ndarray,
               Kr0: ca.MX | None = None, Kr0_start: np.ndarray | None = None) -> ca.MX:
    """``|e(0)| + Σ_i |C M⁻¹ b_i| F_{s,i}`` (worst output) of the stuck equilibrium (module docstring),
    ``M = A − B K0 C``; a 2-DOF controller ``u = K_r r − K_y y`` drives it with ``K_r(0) = Kr0``
    (default ``K0``: ``u = K0 (r − y)``).

    ``e(0)`` vanishes for an integrating plant without drift; when it is zero to 1e-9 of the
    reference at the start controller ``K0_start`` it is left out (its rounding-level value
    has no derivative)."""
    if Kr0 is None:
        Kr0, Kr0_start = K0, K0_start
    mech = problem.mechanism(scenario)
    A, B, C, d = (np.asarray(x, float) for x in (mech.A, mech.B, mech.C, mech.d))
    rv = np.asarray(r_end, float)
    e0_start = rv + C @ np.linalg.solve(A - B @ K0_start @ C, B @ Kr0_start @ rv + d)
    A, B, C, d = (ca.DM(x) for x in (A, B, C, d))
    M = A - B @ K0 @ C
    if np.max(np.abs(e0_start)) > 1e-9 * max(float(np.max(np.abs(rv))), 1.0):
        band = ca.fabs(ca.DM(rv) + C @ ca.solve(M, B @ Kr0 @ ca.DM(rv) + d))
    else:
        band = ca.DM.zeros(C.shape[0], 1)
    for srf in mech.surfaces:
        fs = max(getattr(srf.law, "static", 0.0), srf.law.coulomb)
        band = band + ca.fabs(C @ ca.solve(M, ca.DM(srf.input))) * fs
    return ca.mmax(band)


def _objective_rows(b: _Rows, slots, twins, e_sym, z, Ts: float, eta: float) -> list:
    """The epigraph rows of the objective terms; returns each run's smooth term value (SX)."""
    term_values = []
    for t in slots:
        for (s, r) in t.runs:
            e, tw = e_sym[s, r], twins[s, r]
            term_values.append(_term_value_expr(t.metric, tw, e, Ts, eta))
            if t.metric == "max_abs_error":
                it = t.pair_index[s, r]
                for i in range(tw.n_outputs):
                    b.add("tracking_epigraph", (e[i, :] / t.scale) ** 2 - z[it] ** 2, s, r, ub=0.0, tau_index=it,
                          epigraph="square")
                b.add("objective_epigraph", z[it] - z[t.z_index], s, r, ub=0.0)
            elif t.metric == "overshoot":
                it = t.pair_index[s, r]
                for i, ai in enumerate(_final_values(tw)):
                    if ai != 0:
                        v = -math.copysign(1.0, ai) * e[i, :] / abs(ai) / t.scale
                        b.add("overshoot_epigraph", v - z[it], s, r, ub=0.0, tau_index=it, epigraph="linear")
                b.add("objective_epigraph", z[it] - z[t.z_index], s, r, ub=0.0)
            else:
                b.add("objective_epigraph", term_values[-1] / t.scale - z[t.z_index], s, r, ub=0.0)
    return term_values


def _spec_rows(b: _Rows, problem, scen, refs, twins, e_sym, z, slots) -> None:
    """Step overshoot and settling rows, and the trajectory error limit (through a tracking
    epigraph variable when the objective has one for that run, else per sample)."""
    tracking = {k: (t, t.pair_index[k]) for t in slots if t.metric == "max_abs_error" for k in t.runs}
    for s in scen:
        lim = problem.specs.limits(s)
        for r in refs:
            e, tw = e_sym[s, r], twins[s, r]
            if problem.reference(r).type == "step":
                _step_rows(b, tw, e, lim, s, r)
            elif lim.get("trajectory_max_error") is not None:
                if (s, r) in tracking:
                    t, it = tracking[s, r]
                    b.add("trajectory_max_error", z[it] * t.scale / lim["trajectory_max_error"], s, r)
                else:
                    for i in range(tw.n_outputs):
                        b.add("trajectory_max_error", e[i, :] / lim["trajectory_max_error"], s, r, lb=-1.0,
                              per_sample=True)


def _dead_band_rows(b: _Rows, problem, scen, refs, twins, ex, f0) -> None:
    """The steady-state-error rows through the dead band of the stuck equilibrium (module
    docstring); none for a controller with an integrator (``K(0)`` infinite)."""
    steps = [r for r in refs if problem.reference(r).type == "step"]
    AK0 = np.array(f0["AK"])
    if not steps or (AK0.size and np.linalg.cond(AK0) > 1e12):
        return
    K0 = ex["DK"] - ex["CK"] @ ca.solve(ex["AK"], ex["BK"])
    K0_start = np.array(f0["DK"]) - np.array(f0["CK"]) @ np.linalg.solve(AK0, np.array(f0["BK"]))
    Kr = (ex["K_r0"], np.array(f0["K_r0"])) if "K_r0" in ex else (None, None)
    for s in scen:
        sse = problem.specs.limits(s).get("steady_state_error")
        if sse is None:
            continue
        r_end = max((_final_values(twins[s, r]) for r in steps), key=lambda a: float(np.max(np.abs(a))))
        band = b.quantity(_dead_band(problem, s, K0, K0_start, r_end, *Kr), f"dead_band:{s}")
        b.add("steady_state_error", band / sse, s)


def _check_problem(problem):
    """``problem`` as a Problem: a built-in name or a path is loaded (:func:`hinfopt.load_problem`)."""
    if isinstance(problem, (str, Path)):
        return load_problem(problem)
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a hinfopt Problem, a built-in problem name or a path to a problem "
                        f"file (hinfopt.load_problem), got {type(problem).__name__}: {problem!r}")
    if problem.tuning is None:
        raise ValueError(f"problem {problem.name!r} has no [tuning] section; add one with objective, "
                         "scenarios, references, x0, lower, upper (see problems/index_table.toml)")
    if getattr(problem, "two_dof", None) is not None and problem.weights.W2 is not None:
        raise ValueError(f"problem {problem.name!r} has [two_dof] and an output weight W2: the differentiable "
                         "2-DOF synthesis (hinfopt.casadi_twodof) takes W1 only; drop W2 (shape with W1) or "
                         "compare 2-DOF settings with hinfopt.sweep")
    return problem


_TWIN_KEYS = ("Ad", "Bd", "Cd", "Dd")          # the controller the twin runs: K (1-DOF) ...
_TWIN_KEYS_2DOF = ("Ad2", "Bd2", "Cd2", "Dd2")  # ... or K = [K_r, −K_y] on [r; y] (2-DOF)


def _twin_keys(problem) -> tuple[str, ...]:
    return _TWIN_KEYS if getattr(problem, "two_dof", None) is None else _TWIN_KEYS_2DOF


def _synthesis_stage(problem, variables: tuple[TunedVariable, ...], start: Mapping[str, float], zd: ca.MX):
    """The differentiable synthesis at the design variables ``zd``: expressions of ``K``, ``K_∞``,
    ``γ_min`` ..., the ε expression, and the numeric synthesis at the start point.

    With ``[two_dof]`` the synthesis is :func:`hinfopt.casadi_twodof.casadi_synthesis_2dof`:
    ``AK … Dd`` are then the feedback part ``K_y`` (for the loop rows and the dead band) and
    ``Ad2 … Dd2`` the whole controller that the twin runs."""
    W1, W2 = problem.weights.W1, problem.weights.W2
    for slot, w in (("W1", W1), ("W2", W2)):
        need = ("shape_ca", "controller_ca") if slot == "W1" else ("shape_out_ca", "controller_out_ca")
        if w is not None and not all(hasattr(w, a) for a in need):
            raise TypeError(f"weight {slot}={w!r} has no CasADi form ({', '.join(need)}); see "
                            "hinfopt.weights.LeadWeight for the members a tunable weight needs")
    tuned = {v.name: v.value(zd[i]) for i, v in enumerate(variables)}
    par = lambda n: tuned[n] if n in tuned else ca.MX(float(start[n]))
    if getattr(problem, "two_dof", None) is not None:
        rm = problem.two_dof.reference_model
        syn = casadi_synthesis_2dof(problem.plant, W1, Ts=problem.Ts, reference_type=rm.type, damping=rm.damping)
        names = ("two_dof.rho", "two_dof.bandwidth")
        ex = syn.expressions(ca.vertcat(*[par(f"W1.{n}") for n in W1.names]), par("eps"), *map(par, names))
        f0 = syn([start[f"W1.{n}"] for n in W1.names], start["eps"], *(start[n] for n in names))
        if not all(np.isfinite(f0[k]).all() for k in ("gamma_min",) + _TWIN_KEYS_2DOF):
            _design(problem, start)          # raises the synthesis' own reason when there is no design
            raise ValueError(f"the start point {dict(start)} has a 2-DOF design, but its gamma_min is not set by "
                             "the X-Riccati solution growing without bound (the case the differentiable "
                             "2-DOF synthesis follows, hinfopt.casadi_twodof); start elsewhere, e.g. a "
                             "different two_dof.rho")
        return syn, ex, par("eps"), f0
    th = [par(f"W1.{n}") for n in W1.names] + ([par(f"W2.{n}") for n in W2.names] if W2 is not None else [])
    syn = casadi_synthesis(problem.plant, W1, Ts=problem.Ts, output_weight=W2)
    ex = syn.expressions(ca.vertcat(*th), par("eps"))
    th0 = [start[f"W1.{n}"] for n in W1.names] + ([start[f"W2.{n}"] for n in W2.names] if W2 is not None else [])
    return syn, ex, par("eps"), syn(th0, start["eps"])


def _loop_rows(b: _Rows, problem, scen, ex, keep: list):
    """Per scenario: spectral radius of the sampled closed loop, and the phase margin of each loop
    broken at a plant input (the others closed), with the crossover by a held numeric root and
    one symbolic Newton step (module docstring)."""
    Ad, Bd, Cd, Dd = ex["Ad"], ex["Bd"], ex["Cd"], ex["Dd"]
    Ts = problem.Ts
    pm_min = math.radians(problem.tuning.min_discrete_phase_margin_deg)
    for s in scen:
        Ap, Bp, Cp, Dp = (ca.DM(x) for x in _zoh_matrices(problem, s))
        n, m = Ap.shape[0], Bp.shape[1]
        nk = Ad.shape[0]
        AL = ca.vertcat(ca.horzcat(Ap, ca.DM.zeros(n, nk)), ca.horzcat(Bd @ Cp, Ad))
        BL = ca.vertcat(Bp, Bd @ Dp)
        CL = ca.horzcat(Dd @ Cp, Cd)
        DL = Dd @ Dp
        Acl = AL - BL @ ca.solve(ca.DM.eye(m) + DL, CL)
        rho = b.quantity(spectral_radius(Acl), f"spectral_radius:{s}")
        b.add("discrete_stability", rho / b.settings.stability_radius, s)
        nL = n + nk
        lm = _loop_logmag(nL, Ts)
        cb = _NumericCallback(f"crossover_{s}", _crossover_guess(Ts), [(nL, nL), (nL, 1), (1, nL), (1, 1)], 2)
        keep.append(cb)
        for j in range(m):
            P = np.eye(m)
            P[j, j] = 0.0
            S = ca.inv(ca.DM.eye(m) + ca.DM(P) @ DL)                 # u = S (e_j w − P C_L x)
            Aj = AL - BL @ S @ ca.DM(P) @ CL
            Bj = BL @ S[:, j]
            Cj = CL[j, :] - DL[j, :] @ S @ ca.DM(P) @ CL
            Dj = DL[j, :] @ S[:, j]
            held = cb(Aj, Bj, Cj, Dj)            # held: the callback's Jacobian is zero
            lw0, lwp = held[0], held[1]
            g0, dg0 = lm(lw0, Aj, Bj, Cj, Dj)[:2]
            lwc = lw0 - g0 / dg0                 # one Newton step: same value, IFT derivative
            _, _, Lr, Li = lm(lwc, Aj, Bj, Cj, Dj)
            tag = f"{s}" + (f":u{j + 1}" if m > 1 else "")
            pm = b.quantity(ca.atan2(-Li, -Lr), f"phase_margin_rad:{tag}")
            b.add("min_discrete_phase_margin_deg", 2.0 - pm / pm_min, s)     # pm ≥ pm_min, any sign of pm
            # |L| above the crossover at its held maximum (envelope theorem: exact first derivative)
            peak = b.quantity(ca.exp(lm(lwp, Aj, Bj, Cj, Dj)[0] / 2), f"loop_gain_peak:{tag}")
            b.add("loop_gain_peak", peak, s)


def _twin_stage(problem, scen, run_refs, n_controller: int, settings: TuneSettings, f0, ff0):
    """The twins of every (scenario, reference), and their errors at the start design (and the
    start feedforward gains ``ff0``, None without feedforward)."""
    two = getattr(problem, "two_dof", None) is not None
    twins = {(s, r): twin_loop(problem, scenario=s, reference=r, n_controller=n_controller, settings=settings.twin,
                               two_dof=two)
             for s in scen for r in run_refs}
    extra = [] if ff0 is None else [ff0]
    k0 = [f0[k] for k in _twin_keys(problem)]
    e0 = {key: np.array(tw.function(*k0, *extra)[0]) for key, tw in twins.items()}
    return twins, e0


def _feedforward_values(values: Mapping[str, float]) -> dict[str, float]:
    """The feedforward parameters among ``values`` (full names ``"feedforward.*"``)."""
    return {k: float(v) for k, v in values.items() if k.startswith("feedforward.")}


def _problem_at(problem, values: Mapping[str, float]):
    """``problem`` with its feedforward parameters at ``values`` (the weights and ε enter the
    design instead, :func:`_design`)."""
    ff = _feedforward_values(values)
    return problem.with_parameters(ff) if ff else problem


def _packed_gains(problem) -> np.ndarray | None:
    """The problem's feedforward gains packed as the twin's ``ff`` (:func:`hinfopt.twin.pack_feedforward`)."""
    return _twin_feedforward_gains(problem, problem.plant.ninputs, problem.plant.noutputs)


def _feedforward_stage(problem, variables: tuple[TunedVariable, ...], start: Mapping[str, float], zd: ca.MX):
    r"""The packed feedforward gains as an expression of the design variables ``zd`` and at the
    start, ``(ff(zd), ff0)``; ``(None, None)`` without ``[feedforward]``.

    The gains are affine in each feedforward parameter (a gain, or a factor on the model's
    gains): ``ff = ff0 + Σ_i (x_i − x_i0) d_i`` with ``d_i`` the difference quotient of
    ``problem.with_parameters(...).feedforward_gains()`` over one scale step; a second step
    checks the affinity (to 1e-9 relative), else the variable is refused."""
    tuned = [(i, v) for i, v in enumerate(variables) if v.slot == "feedforward"]
    if getattr(problem, "feedforward", None) is None:
        if tuned:
            raise ValueError(f"tuned variable {tuned[0][1].name!r}: problem {problem.name!r} has no "
                             "[feedforward] section")
        return None, None
    ffv = _feedforward_values(start)
    base = problem.with_parameters(ffv) if ffv else problem
    ff0 = _packed_gains(base)
    expr = ca.MX(ca.DM(ff0))
    for i, v in tuned:
        g1 = _packed_gains(base.with_parameters({v.name: v.x0 + v.scale}))
        g2 = _packed_gains(base.with_parameters({v.name: v.x0 + 2.0 * v.scale}))
        d = g1 - ff0
        if np.max(np.abs(g2 - ff0 - 2.0 * d), initial=0.0) > 1e-9 * max(np.max(np.abs(g2), initial=0.0), 1e-300):
            raise ValueError(f"tuned variable {v.name!r}: the feedforward gains are not affine in it "
                             f"(at {v.x0}, {v.x0 + v.scale}, {v.x0 + 2 * v.scale}: {ff0.tolist()}, {g1.tolist()}, "
                             f"{g2.tolist()}); tune a gain or a factor on the gains")
        expr = expr + zd[i] * ca.DM(d)
    return expr, ff0


def tuning_nlp(problem, *, x0: Mapping[str, float] | None = None, variables: Sequence[str] | None = None,
               scenarios: Sequence[str] | None = None, references: Sequence[str] | None = None,
               settings: TuneSettings = TuneSettings()) -> TuningNlp:
    """Build the tuner's NLP for ``problem`` (see the module docstring for its rows).

    Parameters are those of :func:`tune`. The parts, in order: the decision variables
    (:class:`TunedVariable`), the differentiable synthesis, the twins, the objective
    terms, the time-domain spec rows, the dead bands, the sampled-loop rows, the design
    rules, and the one-pass evaluation (:attr:`TuningNlp.full_fun`).
    """
    problem = _check_problem(problem)
    if not isinstance(settings, TuneSettings):
        raise TypeError(f"settings={settings!r} must be a hinfopt.TuneSettings")
    tun = problem.tuning
    scen = tuple(tun.scenarios if scenarios is None else scenarios)
    refs = tuple(tun.references if references is None else references)
    for s in scen:
        problem.scenario(s)
    for r in refs:
        problem.reference(r)
    terms = objective_terms(problem, refs)
    for t in terms:
        if t.metric not in _TWIN_OBJECTIVES:
            raise ValueError(f"objective metric {t.metric!r} cannot be tuned through the smooth twin (not "
                             f"smooth, or not reproduced by a twin that cannot stick); tunable: "
                             f"{_TWIN_OBJECTIVES}; use {t.metric!r} as a [specs] limit instead")
        if not t.references:
            raise ValueError(f"references={refs!r} contain no trajectory (quintic) reference, which the "
                             "objective 'trajectory_max_error' needs")
    run_refs = tuple(dict.fromkeys(refs + tuple(r for t in terms for r in t.references)))

    # 1. decision variables: z = [design (nd) | term epigraphs (nt) | per-run epigraphs]
    variables_, start = _resolve_variables(problem, x0, variables)
    nd = len(variables_)
    zd = ca.MX.sym("zd", nd)

    # 2. differentiable synthesis
    syn, ex, eps_mx, f0 = _synthesis_stage(problem, variables_, start, zd)
    if not start["eps"] < float(f0["eps_max"][0, 0]):
        raise ValueError(f"x0['eps']={start['eps']!r} is not below eps_max={float(f0['eps_max'][0, 0]):.6g} of the "
                         f"shaped plant at the start {start}; start with a smaller eps")
    keep: list[Any] = [syn]

    # 3. feedforward gains and twins
    ff_mx, ff0 = _feedforward_stage(problem, variables_, start, zd)
    twins, e0 = _twin_stage(problem, scen, run_refs, int(ex[_twin_keys(problem)[0]].shape[0]), settings, f0, ff0)
    Ts = problem.Ts
    eta = settings.iae_smoothing
    slots: list[_TermSlot] = []
    nz = nd + len(terms)
    for j, t in enumerate(terms):
        runs = tuple((s, r) for r in t.references for s in scen)
        vals = [float(ca.Function("v", [], [_term_value_expr(t.metric, twins[k], ca.DM(e0[k]), Ts, eta)])()["o0"])
                for k in runs]
        pair_index = {}
        if t.metric in _SAMPLEWISE:
            pair_index = {k: nz + i for i, k in enumerate(runs)}
            nz += len(runs)
        scale = max(vals) if max(vals) > 0 else 1e-3
        slots.append(_TermSlot(t.metric, t.weight, nd + j, scale, runs, FrozenMap(pair_index)))

    z = ca.SX.sym("z", nz)
    e_sym = {key: ca.SX.sym(f"e_{key[0]}_{key[1]}", tw.n_outputs, tw.t.size) for key, tw in twins.items()}
    b = _Rows(settings)
    for key, tw in twins.items():
        b.smooth(f"mean_square_error:{key[0]}/{key[1]}", ca.sumsqr(e_sym[key]) / e_sym[key].numel())

    # 4. objective terms (epigraphs), 5. time-domain specs, 6. dead bands
    term_values = _objective_rows(b, slots, twins, e_sym, z, Ts, eta)
    _spec_rows(b, problem, scen, refs, twins, e_sym, z, slots)
    _dead_band_rows(b, problem, scen, refs, twins, ex, f0)

    # 7. sampled loop per scenario plant
    _loop_rows(b, problem, scen, ex, keep)

    # 8. design rules
    b.add("eps_max_fraction", b.quantity(eps_mx) / (tun.eps_max_fraction * b.quantity(ex["eps_max"])))
    b.quantity(ex["gamma_min"], "gamma_min")
    wlim = tun.pole_nyquist_fraction * math.pi / Ts
    b.add("pole_nyquist_fraction", b.quantity(ex["fastest_pole"], "fastest_pole") / wlim)

    # 9. one-pass evaluation: d/dz = ∂/∂z + (∂/∂q · dq/dzd + ∂/∂e · de/dzd) on the design columns
    q = ca.vertcat(*b.q_sym)
    g_sx, aux_sx, tv_sx = ca.vertcat(*b.rows), ca.vertcat(*b.aux), ca.vertcat(*term_values)
    e_all = ca.vertcat(*[ca.vec(e_sym[key]) for key in twins])
    E = ca.SX.sym("E", e_all.shape[0], nd)
    Jq = ca.SX.sym("Jq", q.shape[0], nd)

    def chain(expr):
        d = ca.jacobian(expr, q) @ Jq + ca.jacobian(expr, e_all) @ E
        return ca.jacobian(expr, z) + ca.horzcat(d, ca.SX(expr.shape[0], nz - nd))

    rows_fun = ca.Function("tuning_rows", [z, e_all, q, E, Jq], [g_sx, chain(g_sx), aux_sx, chain(aux_sx)[:, :nd]])
    rows_val = ca.Function("tuning_rows_value", [z, e_all, q], [g_sx, aux_sx, tv_sx])

    Ad, Bd, Cd, Dd = (ex[k] for k in _twin_keys(problem))
    p_mx = pack_controller(Ad, Bd, Cd, Dd)
    ff_in = [] if ff_mx is None else [ff_mx]
    if ff_mx is not None:
        p_mx = ca.vertcat(p_mx, ff_mx)
    qv = ca.vertcat(*b.q_mx)
    Jpq = ca.jacobian(ca.vertcat(p_mx, qv), zd)           # one Jacobian: one extra nominal pass
    design = ca.Function("tuning_design", [zd], [p_mx, qv, Jpq[:p_mx.shape[0], :], Jpq[p_mx.shape[0]:, :]])
    e_nom = [ca.vec(tw.function(Ad, Bd, Cd, Dd, *ff_in)[0]) for tw in twins.values()]
    design_val = ca.Function("tuning_design_value", [zd], [qv, ca.vertcat(*e_nom)])

    zm = ca.MX.sym("z", nz)
    pv, qn, Jp, Jqn = design(zm[:nd])
    sens = [tw.sensitivity(nd)(pv, Jp) for tw in twins.values()]
    gj = rows_fun(zm, ca.vertcat(*[ca.vec(e) for e, _ in sens]), qn, ca.vertcat(*[E_.T for _, E_ in sens]), Jqn)
    full_fun = ca.Function("tuning_nlp", [zm], gj, ["z"], ["g", "jac_g", "aux", "jac_aux"])
    qn, ev = design_val(zm[:nd])
    g_v, aux_v, tv_v = rows_val(zm, ev, qn)
    sizes = np.cumsum([0] + [tw.t.size * tw.n_outputs for tw in twins.values()])
    tmax = ca.vertcat(*[ca.mmax(ca.fabs(ev[i0:i1])) for i0, i1 in zip(sizes[:-1], sizes[1:])])
    value_fun = ca.Function("tuning_nlp_value", [zm], [g_v, aux_v, tmax, tv_v], ["z"],
                            ["g", "aux", "twin_max", "term_values"])
    scale = sum(t.weight * t.scale for t in slots)
    obj = sum(t.weight * t.scale * zm[t.z_index] for t in slots) / scale
    objective = ca.Function("tuning_objective", [zm], [obj])

    lbz = np.concatenate([[v.encode(v.lower) for v in variables_], np.zeros(nz - nd)])
    ubz = np.concatenate([[v.encode(v.upper) for v in variables_], np.full(nz - nd, np.inf)])
    z0 = np.concatenate([np.zeros(nd), np.ones(nz - nd)])
    fixed = {k: v for k, v in start.items() if k not in {v_.name for v_ in variables_}}
    nlp = TuningNlp(variables=variables_, fixed=FrozenMap(fixed), terms=tuple(slots), objective_scale=scale,
                    z0=z0, lbz=lbz, ubz=ubz, lbg=np.concatenate(b.lbs), ubg=np.concatenate(b.ubs),
                    groups=tuple(b.groups), full_fun=full_fun, value_fun=value_fun, objective=objective,
                    aux_names=tuple(b.aux_names), twin_names=tuple(f"{s}/{r}" for s, r in twins),
                    settings=settings, keep=tuple(keep))
    return dataclasses.replace(nlp, z0=nlp.tighten(z0))


class _WorkingSetRows(ca.Callback):
    """IPOPT's ``g(z)``: the working-set rows of the NLP. Values and Jacobian come from one
    evaluation of ``TuningNlp.full_fun`` (IPOPT asks for ``g`` and then ``jac_g`` at the same
    point), cached by ``z``."""

    def __init__(self, nlp: TuningNlp, rows: np.ndarray):
        ca.Callback.__init__(self)
        self._fun, self._rows = nlp.full_fun, [int(i) for i in rows]
        self._nz = nlp.z0.size
        self._jac_sp = ca.DM(nlp.full_fun.sparsity_out(1), 1)[self._rows, :].sparsity()
        self._z = None
        self._val = None
        self._jac = None
        self.construct("tuning_working_set", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._nz)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(len(self._rows))

    def at(self, z: ca.DM) -> tuple[ca.DM, ca.DM]:
        zz = np.array(z).ravel()
        if self._z is None or not np.array_equal(zz, self._z):
            g, J = self._fun(z)[:2]
            self._z, self._val = zz, (g[self._rows], J[self._rows, :])
        return self._val

    def eval(self, arg):
        return [self.at(arg[0])[0]]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _WorkingSetJacobian(self, name, self._jac_sp, opts)
        return self._jac


class _WorkingSetJacobian(ca.Callback):
    """``jac_g`` of :class:`_WorkingSetRows` (from its cache)."""

    def __init__(self, rows: _WorkingSetRows, name: str, sp: ca.Sparsity, opts):
        ca.Callback.__init__(self)
        self._owner, self._sp = rows, sp
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return self._owner.get_sparsity_in(0) if i == 0 else self._owner.get_sparsity_out(0)

    def get_sparsity_out(self, i):
        return self._sp

    def eval(self, arg):
        return [self._owner.at(arg[0])[1]]


# ------------------------------------------------------------------ progress and result

@dataclass(frozen=True)
class TuneIteration:
    """One IPOPT iteration: objective (twin, objective units), max constraint violation (scaled,
    over the working set), the tuned variables by full name."""

    iteration: int
    objective: float
    violation: float
    params: Mapping[str, float]

    @property
    def eps(self) -> float | None:
        return self.params.get("eps")

    def to_dict(self) -> dict:
        return {"iteration": self.iteration, "objective": _plain(self.objective),
                "violation": _plain(self.violation), "params": _plain(dict(self.params))}


def _print_progress(stream):
    """A progress callable printing one line per iteration on ``stream``."""
    def show(it: TuneIteration):
        if it.iteration == 0:
            head = "  ".join(f"{n:>9}" for n in it.params)
            print(f"{'iter':>4}  {'objective':>11}  {'violation':>9}  {head}", file=stream)
        vals = "  ".join(f"{v:9.4g}" for v in it.params.values())
        print(f"{it.iteration:4d}  {it.objective:11.4e}  {it.violation:9.2e}  {vals}", file=stream, flush=True)

    return show


class _Progress(ca.Callback):
    """IPOPT iteration callback: appends to the history and reports each iteration to
    ``report`` (the violation is over the working-set rows IPOPT sees). A later screening
    round starts at the previous round's solution, which is not recorded twice."""

    def __init__(self, nlp: TuningNlp, rows: np.ndarray, report, history: list, points: list):
        ca.Callback.__init__(self)
        self._nlp, self._report = nlp, report
        self._lbg, self._ubg = nlp.lbg[rows], nlp.ubg[rows]
        self.history, self.points = history, points     # the raw NLP variables of each iteration
        self._skip = bool(history)
        self.construct(f"tune_progress_{len(history)}", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nlp.z0.size)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ubg.size)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self._skip:
            self._skip = False
            return [0]
        d = dict(zip(ca.nlpsol_out(), arg))
        x = np.array(d["x"]).ravel()
        g = np.array(d["g"]).ravel()
        viol = float(max(0.0, np.max(np.maximum(g - self._ubg, self._lbg - g)))) if g.size else 0.0
        it = TuneIteration(len(self.history), float(d["f"]) * self._nlp.objective_scale, viol,
                           FrozenMap(self._nlp.decode(x)))
        self.history.append(it)
        self.points.append(x)
        if self._report is not None:
            self._report(it)
        return [0]


def _design_dict(design) -> dict:
    """The controller ``K`` (negative feedback, continuous) and the NCF numbers of a design."""
    K = design.K
    mats = {k: np.asarray(getattr(K, k), float).tolist() for k in "ABCD"}
    return _plain({"K": mats, "eps": float(design.eps), "eps_max": float(1.0 / design.gamma_min),
                   "gamma_min": float(design.gamma_min)})


@dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune`.

    Attributes
    ----------
    success : bool
        IPOPT converged *and* the tuned design meets every spec on the exact
        simulator.
    message : str
        IPOPT's status, and the binding / violated specs when not successful.
    params : mapping
        Every tuned variable by full name (``"W1.kp"``, ``"W1.wz"``, ``"eps"``, ...).
    kp, wz, eps : float or None
        ``W1.kp``, ``W1.wz`` (None when W1 has no such field) and ε of the
        tuned design (tuned or fixed).
    design : NcfDesign
        The synthesis (``hinfopt.ncfsyn``) at the tuned point, the other
        parameters at their problem values.
    objective, baseline_objective : float
        ``problem.evaluate`` objective of the tuned and of the starting design.
    specs_met : bool
    validation, baseline_validation : Evaluation
        Exact-simulator metrics of the tuned and starting designs.
    twin_objective : float
        The twin's objective at the tuned point (the smooth-vs-exact gap is
        ``objective − twin_objective``).
    grad_check_error : float
        Max relative error of the CasADi gradients of the NLP's smooth functions
        vs central finite differences at the solution (:func:`gradient_check`).
    iterations : int
    history : tuple of TuneIteration
    wall_time : float
        s, including the exact validation.
    binding : tuple of str
        NLP constraint groups (spec names, ``pole_nyquist_fraction``, ...) that
        are active at the solution, or — when IPOPT failed — violated at the
        reported point, most violated first.
    twin_gap : mapping
        Smooth-vs-exact gap per ``"scenario/reference"``: exact ``max_abs_error``
        minus the twin's ``max |e|`` at the tuned point.
    working_set : tuple of int
        Rows given to IPOPT in each constraint-screening round, of ``n_rows``
        rows of the NLP (see :mod:`hinfopt.tuning`).
    n_rows : int
    settings : TuneSettings
    """

    success: bool
    message: str
    params: Mapping[str, float]
    kp: float | None
    wz: float | None
    eps: float
    design: Any
    objective: float
    baseline_objective: float
    specs_met: bool
    validation: Evaluation
    baseline_validation: Evaluation
    twin_objective: float
    grad_check_error: float
    iterations: int
    history: tuple[TuneIteration, ...]
    wall_time: float
    binding: tuple[str, ...] = ()
    twin_gap: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))
    working_set: tuple[int, ...] = ()
    n_rows: int = 0
    settings: TuneSettings = TuneSettings()

    def to_dict(self) -> dict:
        """Plain JSON types: ``json.dumps(res.to_dict(), allow_nan=False)`` works."""
        return {"success": bool(self.success), "message": self.message, "params": _plain(dict(self.params)),
                "kp": _plain(self.kp), "wz": _plain(self.wz), "eps": _plain(self.eps),
                "design": _design_dict(self.design), "objective": _plain(self.objective),
                "baseline_objective": _plain(self.baseline_objective), "specs_met": bool(self.specs_met),
                "validation": self.validation.to_dict(), "baseline_validation": self.baseline_validation.to_dict(),
                "twin_objective": _plain(self.twin_objective), "grad_check_error": _plain(self.grad_check_error),
                "iterations": int(self.iterations), "history": [h.to_dict() for h in self.history],
                "wall_time": _plain(self.wall_time), "binding": list(self.binding),
                "twin_gap": _plain(dict(self.twin_gap)), "working_set": [int(n) for n in self.working_set],
                "n_rows": int(self.n_rows), "settings": self.settings.to_dict()}

    def table(self) -> str:
        """Before/after table: starting weights vs tuned, every metric, every scenario."""
        from .evaluation import comparison_table

        b = self.history[0] if self.history else None
        head = [f"tune: {'SUCCESS' if self.success else 'NOT SUCCESSFUL'} - {self.message}"]
        if b is not None:
            head.append("start: " + ", ".join(f"{k}={v:.4g}" for k, v in b.params.items()))
        tuned = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        head.append(f"tuned: {tuned}   ({self.iterations} iterations on "
                    f"{'/'.join(map(str, self.working_set))} of {self.n_rows} rows, "
                    f"{self.wall_time:.1f} s, gradient check {self.grad_check_error:.1e})")
        head.append(f"twin objective {self.twin_objective:.5g} vs exact {self.objective:.5g} "
                    f"(smooth-vs-exact gap {self.objective - self.twin_objective:+.2e}); max|e| gaps: "
                    + ", ".join(f"{k} {v:+.1e}" for k, v in self.twin_gap.items()))
        return "\n".join(head + [comparison_table(self.baseline_validation, self.validation,
                                                  labels=("start", "tuned"))])

    def __repr__(self) -> str:
        vals = ", ".join(f"{k}={v:.5g}" for k, v in self.params.items())
        return (f"TuneResult(success={self.success}, {vals}, objective={self.objective:.5g} "
                f"(baseline {self.baseline_objective:.5g}), specs_met={self.specs_met}, "
                f"iterations={self.iterations}, wall_time={self.wall_time:.1f} s, message={self.message!r})")


def gradient_check(nlp: TuningNlp, z, *, step: float = 1e-6) -> float:
    """Max relative error of CasADi's Jacobian of the NLP's smooth scalar functions
    (γ_min, fastest pole, spectral radii, phase margins, dead bands, mean squared
    twin errors) vs central finite differences in the scaled design variables.
    Relative per function: ``‖J_i − J_i^FD‖∞ / ‖J_i‖∞``."""
    z = np.asarray(z, float).ravel()
    k = len(nlp.variables)                      # design variables; the epigraphs do not enter these functions
    J = np.array(nlp.full_fun(z)[3])
    Jfd = np.zeros_like(J)
    for i in range(k):
        dz = np.zeros(z.size)
        dz[i] = step
        Jfd[:, i] = (np.array(nlp.value_fun(z + dz)[1]).ravel()
                     - np.array(nlp.value_fun(z - dz)[1]).ravel()) / (2 * step)
    scale = np.max(np.abs(J), axis=1)
    ok = scale > 0
    return float(np.max(np.max(np.abs(J - Jfd), axis=1)[ok] / scale[ok])) if ok.any() else 0.0


def _progress_report(progress):
    if progress is True:
        return _print_progress(sys.stderr)
    if progress is False or progress is None:
        return None
    if callable(progress):
        return progress
    raise TypeError(f"progress={progress!r} must be True (lines on stderr), False, or a callable "
                    "taking a hinfopt.tuning.TuneIteration")


def _solve(nlp: TuningNlp, report) -> tuple[np.ndarray, int, str, list, list, list]:
    """IPOPT with exact constraint screening: solve on the working set, check every row at the
    solution, add the violated ones (and their neighbourhood) and solve again from there.
    Returns ``(z, iterations, status, history, points, working-set sizes)``."""
    st = nlp.settings
    opts = st.nlpsol_options()
    history: list[TuneIteration] = []
    points: list[np.ndarray] = []
    z, iters, status = nlp.z0, 0, "not started"
    rows = nlp.working_set(z)
    sizes: list[int] = []
    zs = ca.MX.sym("z", nlp.z0.size)
    f = nlp.objective(zs)
    while True:
        sizes.append(int(rows.size))
        g_rows = _WorkingSetRows(nlp, rows)
        cb = _Progress(nlp, rows, report, history, points)
        solver = ca.nlpsol("tune", "ipopt", {"x": zs, "f": f, "g": g_rows(zs)},
                           {**opts, "ipopt.max_iter": st.max_iter - iters, "iteration_callback": cb})
        try:
            sol = solver(x0=z, lbx=nlp.lbz, ubx=nlp.ubz, lbg=nlp.lbg[rows], ubg=nlp.ubg[rows])
            stats = solver.stats()
            status = stats.get("return_status", "unknown")
            iters += int(stats.get("iter_count", 0))
        except RuntimeError as exc:     # an evaluation failed inside IPOPT (e.g. no stabilizing Riccati solution)
            status = f"evaluation error: {str(exc).splitlines()[-1][:200]}"
            iters = max(len(history) - 1, 0)
            break
        if status not in _OK_STATUS:
            break
        z = np.array(sol["x"]).ravel()
        g = nlp.rows(z)
        outside = np.setdiff1d(np.arange(g.size), rows)
        if not np.any(np.maximum(g - nlp.ubg, nlp.lbg - g)[outside] > st.constr_viol_tol):
            break
        if iters >= st.max_iter:
            status = "Maximum_Iterations_Exceeded"
            break
        rows = np.union1d(rows, nlp.working_set(z, g))
    # the point reported: IPOPT's solution; if it failed, the best iterate feasible on every row
    # (not only the working set), else the least infeasible one (whose violated rows name the
    # binding specs)
    if status not in _OK_STATUS and history:
        finite = [i for i, h in enumerate(history) if np.isfinite(h.violation) and np.isfinite(h.objective)]
        viol = {}
        for i in sorted(finite, key=lambda i: history[i].objective):
            zi = nlp.tighten(points[i])
            g = nlp.rows(zi)
            viol[i] = float(np.max(np.maximum(g - nlp.ubg, nlp.lbg - g), initial=0.0))
            if viol[i] <= st.constr_viol_tol:
                z = points[i]
                break
        else:
            if viol:
                z = points[min(viol, key=viol.get)]
    return z, iters, status, history, points, sizes


def tune(problem, *, settings: TuneSettings | None = None, progress=False,
         x0: Mapping[str, float] | None = None, variables: Sequence[str] | None = None,
         scenarios: Sequence[str] | None = None, references: Sequence[str] | None = None,
         max_iter: int | None = None) -> TuneResult:
    r"""Tune the weights and ε of ``problem`` with IPOPT (CasADi), validate on the exact simulator.

    Minimizes the objective (:func:`hinfopt.evaluation.objective_terms`: by default
    the largest trajectory-tracking error over the scenarios) subject to the
    problem's ``[specs]`` and the sampled-data constraints of ``[tuning]`` (the NLP
    is listed in :mod:`hinfopt.tuning`).

    Parameters
    ----------
    problem : Problem, str or path
        With ``[specs]`` and ``[tuning]`` sections; a built-in name
        (``"index_table"``) or a problem-file path is loaded with
        :func:`hinfopt.load_problem`.
    settings : TuneSettings, optional
        IPOPT options, twin smoothing, margins, screening (default ``TuneSettings()``).
    progress : bool or callable
        ``True``: one line per IPOPT iteration on stderr; a callable gets each
        :class:`TuneIteration` (e.g. to advance a progress bar); ``False`` (default): silent.
    x0 : mapping, optional
        Start values of the tuned variables by full name (``{"W1.kp": ..., "eps": ...}``;
        bare W1 field names are accepted); default ``[tuning].x0``.
    variables : sequence of str, optional
        The tuned variables by full name; default ``[tuning].variables`` (or the keys
        of ``[tuning].x0``). The others stay at their problem values.
    scenarios, references : sequence of str, optional
        Default ``[tuning].scenarios`` / ``[tuning].references``.
    max_iter : int, optional
        Shortcut for ``settings.max_iter``.

    Returns
    -------
    TuneResult
        ``success=False`` with the reason (and the best point found) when IPOPT
        fails, the specs are infeasible (the message names the binding spec) or
        the exact validation misses a spec; never a silent success.

    Examples
    --------
    >>> res = tune("index_table")                                  # doctest: +SKIP
    >>> res.success, round(res.params["W1.kp"]), round(res.eps, 2)  # doctest: +SKIP
    (True, 464, 0.3)
    """
    t0 = time.perf_counter()
    problem = _check_problem(problem)
    settings = TuneSettings() if settings is None else settings
    if not isinstance(settings, TuneSettings):
        raise TypeError(f"settings={settings!r} must be a hinfopt.TuneSettings")
    if max_iter is not None:
        settings = dataclasses.replace(settings, max_iter=max_iter)
    report = _progress_report(progress)
    nlp = tuning_nlp(problem, x0=x0, variables=variables, scenarios=scenarios, references=references,
                     settings=settings)
    z, iters, status, history, points, sizes = _solve(nlp, report)
    z = nlp.tighten(z)
    params = nlp.decode(z)
    viols = nlp.violations(z)
    tol = settings.constr_viol_tol
    violated = tuple(dict.fromkeys(g.name for v, g in viols if v > tol))
    twin_obj = float(nlp.objective(z)) * nlp.objective_scale

    start = {**nlp.fixed, **{v.name: v.x0 for v in nlp.variables}}
    base_ev = evaluate(_problem_at(problem, start), _design(problem, start), scenarios=scenarios,
                       references=references)
    w1 = lambda vals, n: vals.get(f"W1.{n}")
    try:
        design = _design(problem, {**nlp.fixed, **params})
    except ValueError as exc:     # e.g. eps above eps_max at a failed IPOPT point
        msg = (f"IPOPT {status}; binding specs: {', '.join(violated) or 'none'}; its point {params} "
               f"has no design ({exc}); returning the start")
        params = {v.name: v.x0 for v in nlp.variables}
        return TuneResult(False, msg, FrozenMap(params), w1(start, "kp"), w1(start, "wz"), start["eps"],
                          _design(problem, start), base_ev.objective, base_ev.objective, base_ev.specs_met,
                          base_ev, base_ev, twin_obj, math.nan, iters, tuple(history),
                          time.perf_counter() - t0, violated, working_set=tuple(sizes), n_rows=nlp.ubg.size,
                          settings=settings)
    ev = evaluate(_problem_at(problem, {**nlp.fixed, **params}), design, scenarios=scenarios, references=references)
    reasons = []
    try:
        gerr = gradient_check(nlp, z)
    except RuntimeError as exc:     # a finite-difference point has no evaluation
        gerr = math.nan
        reasons.append(f"gradient check failed: {str(exc).splitlines()[-1][:200]}")
    gap = {}
    for key, v in nlp.twin_max_errors(z).items():
        s_, r_ = key.split("/")
        gap[key] = float(ev.metrics[s_][r_]["max_abs_error"]) - v

    if status not in _OK_STATUS:
        worst = [f"{g.name} ({g.scenario or 'all'}{'/' + g.reference if g.reference else ''}: "
                 f"{v:+.3g} above its scaled limit)" for v, g in viols if v > tol][:3]
        reasons.append(f"IPOPT did not converge ({status})"
                       + (f"; binding specs (most violated at the best point found): {', '.join(worst)}"
                          if worst else ""))
    if ev.errors:
        reasons.append(f"the exact simulator refused {len(ev.errors)} run(s), so the tuned design is not "
                       f"validated: {ev.errors[0][:300]}")
    elif not ev.specs_met:
        reasons.append("exact-simulator validation misses: " + ", ".join(repr(c) for c in ev.failed()[:4]))
    if ev.objective >= base_ev.objective:
        reasons.append(f"objective {ev.objective:.4g} is not better than the start's {base_ev.objective:.4g}")
    success = status in _OK_STATUS and ev.specs_met
    active = [(g.name, g.scenario) for v, g in viols if v > -1e-3 and not g.name.endswith("_epigraph")]
    binding = tuple(dict.fromkeys(n for n, _ in active)) if status in _OK_STATUS else violated
    if success:
        at_bound = [f"{v.name} at its {'lower' if abs(z[i] - nlp.lbz[i]) < 1e-6 else 'upper'} bound"
                    for i, v in enumerate(nlp.variables)
                    if min(abs(z[i] - nlp.lbz[i]), abs(z[i] - nlp.ubz[i])) < 1e-6]
        worst = max(((m["max_abs_error"], s) for s, refs in ev.metrics.items() for r, m in refs.items()
                     if r != "loop" and problem.reference(r).type != "step"), default=(math.nan, "-"))[1]
        names = dict.fromkeys(n + (f" ({s})" if s else "") for n, s in active)
        message = (f"IPOPT {status}; active constraints: {', '.join(names) or 'none'}"
                   + (f"; {', '.join(at_bound)}" if at_bound else "")
                   + f"; worst trajectory error in scenario {worst}")
        if reasons:
            message += "; " + "; ".join(reasons)
    else:
        message = "; ".join(reasons)
    every = {**nlp.fixed, **params}
    return TuneResult(success=success, message=message, params=FrozenMap(params), kp=w1(every, "kp"),
                      wz=w1(every, "wz"), eps=float(every["eps"]), design=design, objective=ev.objective,
                      baseline_objective=base_ev.objective, specs_met=ev.specs_met, validation=ev,
                      baseline_validation=base_ev, twin_objective=twin_obj, grad_check_error=gerr,
                      iterations=iters, history=tuple(history), wall_time=time.perf_counter() - t0,
                      binding=binding, twin_gap=FrozenMap(gap), working_set=tuple(sizes), n_rows=nlp.ubg.size,
                      settings=settings)
