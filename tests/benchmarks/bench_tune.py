"""Benchmark: the CasADi/IPOPT tuner vs Nelder–Mead on the same exact evaluation.

Run:  python tests/benchmarks/bench_tune.py  [--quick] [problem or problem file ...]

For each problem (default: the built-ins ``index_table``, ``two_mass``,
``xy_table``), both tuners start from ``[tuning].x0`` in the same scaled
variables (``ln x`` for weight parameters, ``ε`` and feedforward scales linear;
:class:`hinfopt.tuning.TunedVariable`) inside the ``[tuning]`` bounds (a problem with
``[feedforward]`` is evaluated at the candidate's feedforward scales):

* ``tune(problem)`` (IPOPT on the smooth twin, validated on the exact simulator);
* the baseline, measured in the same run: scipy's bounded Nelder–Mead on
  ``Evaluation.penalized()`` of ``problem.evaluate`` (the single objective: exact
  simulator, every tuning scenario, specs and design rules as a penalty), at most
  300 evaluations or 120 s (``--quick``: 60 evaluations).

Prints the objective reached (exact simulator), whether all specs hold, the wall
time, the ratios tune/Nelder–Mead (objective ≤ 1 and time ≤ 0.25 are the targets),
and a table of the cost of one evaluation (and of its simulations alone), of one
NLP pass and of ``tune`` as the plant order grows.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import scipy.optimize as sopt

from hinfopt.problems import load_problem
from hinfopt.simulation import simulate
from hinfopt.tuning import _design, _problem_at, tune, tuning_nlp

BUDGET_S = 120.0


class _OutOfTime(Exception):
    pass


def _best(fun, repeat: int = 10) -> float:
    """Smallest wall time of ``repeat`` calls (s): the machine's noise only adds."""
    out = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fun()
        out = min(out, time.perf_counter() - t0)
    return out


def nelder_mead(problem, nlp, max_evals: int):
    """Bounded Nelder–Mead on ``evaluate(...).penalized()`` in the NLP's scaled design variables."""
    lo, hi = nlp.lbz[:len(nlp.variables)], nlp.ubz[:len(nlp.variables)]
    best = {"f": math.inf, "z": np.zeros(lo.size)}
    count = [0]
    t0 = time.perf_counter()

    def f(zd):
        count[0] += 1
        if time.perf_counter() - t0 > BUDGET_S:
            raise _OutOfTime
        values = {**nlp.fixed, **nlp.decode(np.concatenate([zd, nlp.z0[lo.size:]]))}
        try:
            val = _problem_at(problem, values).evaluate(_design(problem, values)).penalized()
        except ValueError:                      # eps above eps_max: no design
            val = 1e3
        if val < best["f"]:
            best.update(f=val, z=np.array(zd))
        return val

    try:
        sopt.minimize(f, np.zeros(lo.size), method="Nelder-Mead", bounds=list(zip(lo, hi)),
                      options={"maxfev": max_evals, "xatol": 1e-4, "fatol": 1e-7})
    except _OutOfTime:
        pass
    wall = time.perf_counter() - t0
    values = {**nlp.fixed, **nlp.decode(np.concatenate([best["z"], nlp.z0[lo.size:]]))}
    ev = _problem_at(problem, values).evaluate(_design(problem, values))
    return {"objective": ev.objective, "specs_met": ev.specs_met, "wall": wall, "evals": count[0],
            "errors": len(ev.errors)}


def main(names, quick: bool) -> None:
    rows, costs = [], []
    for name in names:
        problem = load_problem(name)
        nlp = tuning_nlp(problem)
        design = problem.design()
        base = problem.evaluate(design)          # warm-up (compiled simulator, caches)
        t_eval = _best(lambda: problem.evaluate(design))
        t_sims = _best(lambda: [simulate(problem, design, reference=r, scenario=s)
                                for s in problem.tuning.scenarios for r in problem.tuning.references])
        nlp.full_fun(nlp.z0)
        t_pass = _best(lambda: nlp.full_fun(nlp.z0), repeat=3)
        t0 = time.perf_counter()
        res = tune(problem)
        t_tune = time.perf_counter() - t0
        nm = nelder_mead(problem, nlp, 60 if quick else 300)
        rows.append((name, base.objective, res, t_tune, nm))
        mech = problem.mechanism(problem.tuning.scenarios[0])
        costs.append((name, mech.n_states, f"{mech.n_outputs}x{mech.n_inputs}", res.design.K.nstates,
                      len(nlp.variables), nlp.ubg.size, t_eval, t_pass, t_tune, res.iterations, t_sims))
        print(f"{name}: {res!r}", flush=True)

    print()
    print(f"{'problem':<12} {'start obj':>10} {'tune obj':>10} {'specs':>6} {'tune s':>8} {'NM obj':>10} "
          f"{'specs':>6} {'NM s':>8} {'NM evals':>9} {'obj tune/NM':>12} {'time tune/NM':>13}")
    for name, b, res, t_tune, nm in rows:
        print(f"{name:<12} {b:>10.4g} {res.objective:>10.4g} {str(res.specs_met):>6} {t_tune:>8.1f} "
              f"{nm['objective']:>10.4g} {str(nm['specs_met']):>6} {nm['wall']:>8.1f} {nm['evals']:>9} "
              f"{res.objective / nm['objective']:>12.3f} {t_tune / nm['wall']:>13.3f}")
    print()
    t_ref = costs[0][6], costs[0][7], costs[0][8]
    print(f"{'problem':<12} {'states':>6} {'p x m':>6} {'K states':>8} {'vars':>5} {'rows':>6} "
          f"{'evaluate s':>11} {'ratio':>6} {'of it sims':>10} {'NLP pass s':>11} {'ratio':>6} {'tune s':>8} "
          f"{'ratio':>6} {'iters':>6}")
    for name, n, pm, nk, nv, nr, te, tp, tt, it, ts in costs:
        print(f"{name:<12} {n:>6} {pm:>6} {nk:>8} {nv:>5} {nr:>6} {te:>11.4f} {te / t_ref[0]:>6.1f} {ts:>10.4f} "
              f"{tp:>11.4f} {tp / t_ref[1]:>6.1f} {tt:>8.1f} {tt / t_ref[2]:>6.1f} {it:>6}")
    print("evaluate s, NLP pass s: best of 10 (3) calls; 'of it sims': the exact simulations alone "
          "(simulate per tuning scenario and reference), the rest is the evaluation's own work")


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    main(args or ["index_table", "two_mass", "xy_table"], quick="--quick" in sys.argv)
