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

plus two properties of the *linear* sampled loop ``L(z) = K_d(z) G_zoh(z)``
(Tustin controller as in ``[sampling]``, ZOH plant of the scenario):
stability (closed-loop spectral radius < 1) and
``[tuning].min_discrete_phase_margin_deg`` (python-control's
``stability_margins``: an independent route from the tuner's CasADi one),
and the two design rules of ``[tuning]``: ``ε ≤ eps_max_fraction · ε_max``
and the fastest controller pole (of ``K_∞`` and ``K``) below
``pole_nyquist_fraction · π/Ts``.

The objective (``[tuning].objective = "trajectory_max_error"``) is the largest
``max_abs_error`` over the tuning scenarios and trajectory references. Any
optimizer (the CasADi tuner, Nelder–Mead, differential evolution) uses this
function, so their results are comparable.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Mapping, Sequence

import control
import numpy as np

from .problems import FrozenMap

__all__ = ["Evaluation", "SpecCheck", "evaluate", "comparison_table", "sampled_loop", "zoh_plant"]

# spec name -> (metric name of SimResult.metrics, reference type it is judged on)
SPEC_METRICS = {
    "trajectory_max_error": ("max_abs_error", "quintic"),
    "step_settling_time": ("settling_time", "step"),
    "step_overshoot": ("overshoot", "step"),
    "steady_state_error": ("steady_state_error", "step"),
    "limit_cycle_amplitude": ("limit_cycle_amplitude", "step"),
}
_UNSTABLE_PENALTY = 10.0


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
        ``[tuning].objective`` (rad for ``trajectory_max_error``); ``inf`` if a
        run diverged.
    metrics : mapping
        ``metrics[scenario][reference][metric]`` from the exact simulation, plus
        ``metrics[scenario]["loop"]`` with ``spectral_radius`` and
        ``discrete_phase_margin_deg`` of the linear sampled loop.
    specs_met : bool
        Every check passed.
    checks : tuple of SpecCheck
    violation : float
        ``Σ max(0, value/limit − 1)`` over the checks (0 when all specs are met;
        an unstable sampled loop adds 10): a penalty for derivative-free tuners.
    """

    objective: float
    metrics: Mapping[str, Mapping[str, Mapping[str, float]]]
    specs_met: bool
    checks: tuple[SpecCheck, ...]
    violation: float

    def failed(self) -> tuple[SpecCheck, ...]:
        """The checks that failed, worst (relative) first."""
        return tuple(sorted((c for c in self.checks if not c.met), key=lambda c: -c.ratio))

    def penalized(self) -> float:
        """``objective · (1 + 10 · violation)``: one number for derivative-free tuners."""
        if not math.isfinite(self.objective):
            return 1e3
        return self.objective * (1.0 + 10.0 * self.violation)

    def __repr__(self) -> str:
        f = self.failed()
        return (f"Evaluation(objective={self.objective:.6g}, specs_met={self.specs_met}, "
                f"{len(self.checks)} checks" + (f", failed: {list(f)}" if f else "") + ")")


def zoh_plant(problem, scenario: str) -> control.StateSpace:
    """The scenario's plant sampled with ZOH at Ts, times ``z⁻¹`` with a computation delay."""
    Gd = control.c2d(problem.plant_for(scenario), problem.Ts, "zoh")
    if problem.sampling.computation_delay:
        Gd = control.series(control.ss(control.tf([1.0], [1.0, 0.0], problem.Ts)), Gd)
    return Gd


def sampled_loop(problem, design, scenario: str):
    """``(K_d, G_zoh)`` of the linear sampled loop of ``design`` in ``scenario``.

    ``K_d`` is ``hinfopt.discretize(design.K, Ts, method=[sampling].method)``;
    ``G_zoh`` is :func:`zoh_plant`.
    """
    from .discrete import discretize

    return discretize(design.K, problem.Ts, method=problem.sampling.method), zoh_plant(problem, scenario)


def _loop_metrics(problem, design, scenario: str) -> dict[str, float]:
    Kd, Gd = sampled_loop(problem, design, scenario)
    L = control.ss(Kd * Gd)
    cl = control.feedback(L, 1)
    rho = float(np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A, float))))) if cl.nstates else 0.0
    _, pm, *_ = control.stability_margins(L, method="frd")
    pm = float(pm) if pm is not None and np.isfinite(pm) else float("nan")
    return {"spectral_radius": rho, "discrete_phase_margin_deg": pm}


def _run(problem, design, scenario, reference):
    """Metrics of one exact run (``settling_time`` against the scenario's ``settling_band``)."""
    from .simulation import simulate

    return dict(simulate(problem, design, reference=reference, scenario=scenario).metrics)


def evaluate(problem, design, *, scenarios: Sequence[str] | None = None,
             references: Sequence[str] | None = None, executor: Executor | None = None) -> Evaluation:
    """Judge ``design`` on the exact simulator against the problem's specs.

    Parameters
    ----------
    problem : hinfopt.problems.Problem
    design : NcfDesign or controller accepted by :func:`hinfopt.simulation.simulate`
        Needs ``.K`` for the sampled-loop checks (an ``NcfDesign``).
    scenarios, references : sequence of str, optional
        Default: ``[tuning].scenarios`` / ``[tuning].references`` (all of the
        problem's when it has no [tuning]).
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
    jobs = [(s, r) for s in scen for r in refs]
    if executor is None:
        results = [_run(problem, design, s, r) for s, r in jobs]
    else:
        futures = [executor.submit(_run, problem, design, s, r) for s, r in jobs]
        results = [f.result() for f in futures]
    metrics: dict[str, dict[str, Mapping[str, float]]] = {s: {} for s in scen}
    for (s, r), m in zip(jobs, results):
        metrics[s][r] = FrozenMap(m)

    checks: list[SpecCheck] = []
    violation = 0.0
    objective = -np.inf
    pm_min = tun.min_discrete_phase_margin_deg if tun else None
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
            if kind == "quintic":
                v = float(metrics[s][r]["max_abs_error"])
                objective = max(objective, v if math.isfinite(v) else math.inf)
        if hasattr(design, "K"):
            loop = _loop_metrics(problem, design, s)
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
    if tun is not None and hasattr(design, "K_inf"):
        # the [tuning] design rules, so that every optimizer is held to the same feasible set
        c = SpecCheck("eps_max_fraction", "all", None, float(design.eps),
                      float(tun.eps_max_fraction * design.eps_max), False)
        checks.append(dataclasses.replace(c, met=c.value <= c.limit))
        fastest = max(float(np.max(np.abs(np.linalg.eigvals(np.asarray(M.A, float))), initial=0.0))
                      for M in (design.K_inf, design.K))
        c = SpecCheck("pole_nyquist_fraction", "all", None, fastest,
                      float(tun.pole_nyquist_fraction * math.pi / problem.Ts), False)
        checks.append(dataclasses.replace(c, met=c.value <= c.limit))
        violation += sum(max(0.0, c.ratio - 1.0) for c in checks[-2:])
    if objective == -np.inf:
        objective = math.nan
    return Evaluation(objective=float(objective),
                      metrics=FrozenMap({s: FrozenMap(v) for s, v in metrics.items()}),
                      specs_met=all(c.met for c in checks), checks=tuple(checks), violation=float(violation))


def comparison_table(before: Evaluation, after: Evaluation, *,
                     labels: tuple[str, str] = ("before", "after")) -> str:
    """Side-by-side text table of every metric in every scenario of two evaluations,
    then the design rules (ε vs ε_max, fastest controller pole vs Nyquist)."""
    loop_metric = {"discrete_stability": "spectral_radius",
                   "min_discrete_phase_margin_deg": "discrete_phase_margin_deg"}
    spec = {}
    for c in after.checks:
        metric = SPEC_METRICS[c.name][0] if c.name in SPEC_METRICS else loop_metric.get(c.name, c.name)
        spec[c.scenario, c.reference or "loop", metric] = ("<=" if c.upper else ">=") + f"{c.limit:.4g}"
    lines = [f"{'scenario':<12} {'reference':<11} {'metric':<27} {labels[0]:>12} {labels[1]:>12} {'spec':>10}"]
    for s, refs in after.metrics.items():
        for r, m in refs.items():
            for name, v in m.items():
                b = before.metrics.get(s, {}).get(r, {}).get(name, math.nan)
                lines.append(f"{s:<12} {r:<11} {name:<27} {float(b):>12.5g} {float(v):>12.5g} "
                             f"{spec.get((s, r, name), ''):>10}")
    prev = {(c.name, c.scenario): c for c in before.checks}
    for c in after.checks:
        if c.scenario == "all":
            b = prev.get((c.name, c.scenario))
            bv = b.value if b is not None else math.nan
            lines.append(f"{'design':<12} {'':<11} {c.name:<27} {bv:>12.5g} {c.value:>12.5g} "
                         f"{'<=' if c.upper else '>='}{c.limit:<8.4g}")
    lines.append(f"{'objective':<52} {before.objective:>12.5g} {after.objective:>12.5g}")
    lines.append(f"{'specs met':<52} {str(before.specs_met):>12} {str(after.specs_met):>12}")
    return "\n".join(lines)
