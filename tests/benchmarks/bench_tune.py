"""Benchmark: the CasADi/IPOPT tuner vs derivative-free tuners of the same objective (issue 5).

Run:  python tests/benchmarks/bench_tune.py  [--quick]

Baselines, measured in the same run, both minimizing ``Evaluation.penalized()``
of ``problem.evaluate`` (the single objective definition: exact simulator,
all tuning scenarios, specs and [tuning] design rules as a penalty), in the
variables (ln kp, ln wz, eps) inside the [tuning] bounds, started from the
paper's point (kp 70, wz 105, eps 0.53):

* scipy Nelder–Mead (bounded), at most 300 evaluations;
* scipy differential evolution, popsize 8, 15 generations, seed 0, no polish.

Prints the objective reached (exact simulator), whether all specs hold, wall
time, and the ratios against each baseline; then how the tuner's cost grows
with the horizon and with the number of scenarios.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import scipy.optimize as sopt

from hinfopt.problems import FrozenMap, load_problem
from hinfopt.tuning import tune, tuning_nlp


def penalized(problem, x) -> float:
    kp, wz, eps = math.exp(x[0]), math.exp(x[1]), float(x[2])
    try:
        design = problem.design(eps, kp=kp, wz=wz)
    except ValueError:                      # eps above eps_max: no design
        return 1e3
    return problem.evaluate(design).penalized()


def run_derivative_free(problem, method: str):
    tun = problem.tuning
    lo = [math.log(tun.lower["kp"]), math.log(tun.lower["wz"]), tun.lower["eps"]]
    hi = [math.log(tun.upper["kp"]), math.log(tun.upper["wz"]), tun.upper["eps"]]
    x0 = [math.log(tun.x0["kp"]), math.log(tun.x0["wz"]), tun.x0["eps"]]
    count = [0]

    def f(x):
        count[0] += 1
        return penalized(problem, x)

    t0 = time.perf_counter()
    if method == "nelder-mead":
        res = sopt.minimize(f, x0, method="Nelder-Mead", bounds=list(zip(lo, hi)),
                            options={"maxfev": 300, "xatol": 1e-4, "fatol": 1e-7})
    else:
        res = sopt.differential_evolution(f, list(zip(lo, hi)), x0=x0, popsize=8, maxiter=15, seed=0,
                                          polish=False, tol=0.0)
    wall = time.perf_counter() - t0
    x = res.x
    ev = problem.evaluate(problem.design(float(x[2]), kp=math.exp(x[0]), wz=math.exp(x[1])))
    return {"objective": ev.objective, "specs_met": ev.specs_met, "wall": wall, "evals": count[0],
            "point": (math.exp(x[0]), math.exp(x[1]), float(x[2]))}


def nlp_cost(problem, *, scenarios=None, horizon_scale=1.0, repeats=5):
    """Seconds per one-pass (constraints + Jacobian) evaluation of the tuner's NLP, its rows,
    and the rows of IPOPT's working set at the start point."""
    if horizon_scale != 1.0:
        refs = {n: dataclasses.replace(r, duration=r.duration * horizon_scale) for n, r in problem.references.items()}
        problem = dataclasses.replace(problem, references=FrozenMap(refs))
    nlp = tuning_nlp(problem, scenarios=scenarios)
    nlp.full_fun(nlp.z0)
    t0 = time.perf_counter()
    for _ in range(repeats):
        nlp.full_fun(nlp.z0)
    return (time.perf_counter() - t0) / repeats, nlp.ubg.size, nlp.working_set(nlp.z0).size


def main(quick: bool = False) -> None:
    problem = load_problem("index_table")
    t0 = time.perf_counter()
    res = tune(problem, progress=False)
    t_tune = time.perf_counter() - t0
    print(f"tuner: success={res.success}, kp={res.kp:.4g}, wz={res.wz:.4g}, eps={res.eps:.4g}, "
          f"{res.iterations} IPOPT iterations on {'/'.join(map(str, res.working_set))} of {res.n_rows} rows "
          f"(screening rounds), grad check {res.grad_check_error:.1e}")
    print(f"paper's design objective (exact): {res.baseline_objective:.5g} rad\n")

    rows = [("casadi/ipopt tune", res.objective, res.specs_met, t_tune, res.iterations, "")]
    base = {}
    for method in (("nelder-mead",) if quick else ("nelder-mead", "differential-evolution")):
        r = run_derivative_free(problem, method)
        base[method] = r
        rows.append((method, r["objective"], r["specs_met"], r["wall"], r["evals"],
                     "kp={:.4g} wz={:.4g} eps={:.4g}".format(*r["point"])))

    print(f"{'method':<24} {'objective (rad)':>16} {'specs':>6} {'wall (s)':>9} {'evals/iters':>12}  point")
    for name, obj, ok, wall, n, pt in rows:
        print(f"{name:<24} {obj:>16.5g} {str(ok):>6} {wall:>9.2f} {n:>12}  {pt}")
    print()
    print(f"{'ratio vs baseline':<40} {'objective tune/base':>20} {'time tune/base':>16}")
    for method, r in base.items():
        print(f"{method:<40} {res.objective / r['objective']:>20.3f} {t_tune / r['wall']:>16.3f}")
    print(f"{'tuner wall time vs the 60 s target':<40} {'':>20} {t_tune / 60.0:>16.3f}")
    print()

    print("cost of one NLP evaluation (constraints + Jacobian in one pass), ratios vs the built-in problem")
    t_ref, m_ref, w_ref = nlp_cost(problem)
    print(f"{'case':<34} {'rows':>7} {'working set':>12} {'s/eval':>9} {'ratio':>7}")
    print(f"{'built-in (3 scenarios, 1x horizon)':<34} {m_ref:>7} {w_ref:>12} {t_ref:>9.4f} {1.0:>7.2f}")
    for scale in (0.5, 2.0):
        t, m, w = nlp_cost(problem, horizon_scale=scale)
        print(f"{f'horizon x{scale:g}':<34} {m:>7} {w:>12} {t:>9.4f} {t / t_ref:>7.2f}")
    for scen in (["nominal"], ["nominal", "load"]):
        t, m, w = nlp_cost(problem, scenarios=scen)
        print(f"{f'{len(scen)} scenario(s)':<34} {m:>7} {w:>12} {t:>9.4f} {t / t_ref:>7.2f}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
