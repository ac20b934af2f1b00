"""Benchmark: ncfsyn vs slycot's gamma-iteration (control.hinfsyn) and vs the
naive two-solve_continuous_are route, on the same NCF problem.

Run:  python tests/benchmarks/bench_synthesis.py [--quick]

Prints median wall times and ratios measured in the same run (the machine is
shared: absolute times drift, ratios hold). The naive route is what a user
writes with scipy alone: two generalized-Schur CAREs, gamma_min from eig(XZ),
and the central controller (D = 0), without hinfopt's residual and PSD checks.
hinfsyn is skipped above n = 50 (minutes per call).
Targets (issue 2): paper plant <= 0.3 ms and >= 50x faster than hinfsyn;
n = 200 at least 3x faster than the naive route.
"""

from __future__ import annotations

import os

# One BLAS thread: on this shared 2-core machine OpenBLAS threads spin against the
# other load and make a 400x400 Schur form 3-30x slower at random; both routes run
# under the same setting (override by exporting OPENBLAS_NUM_THREADS).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics
import sys
import time

import control
import numpy as np
import scipy.linalg as sla

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import hinfopt  # noqa: E402
from plants import random_shaped_plant  # noqa: E402
from witnesses import ncf_generalized_plant  # noqa: E402


def median_time(fn, *, min_runs=5, budget=2.0):
    times = []
    t_end = time.perf_counter() + budget
    while len(times) < min_runs or (time.perf_counter() < t_end and len(times) < 2000):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def naive_route(Gs, gamma_rel=1.1):
    """Two scipy CAREs (generalized Schur), the central controller (D = 0)."""
    A, B, C = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C))
    X = sla.solve_continuous_are(A, B, C.T @ C, np.eye(B.shape[1]))
    Z = sla.solve_continuous_are(A.T, C.T, B @ B.T, np.eye(C.shape[0]))
    gmin = np.sqrt(1 + np.linalg.eigvals(X @ Z).real.max())
    g = gamma_rel * gmin
    L = (1 - g * g) * np.eye(A.shape[0]) + X @ Z
    Bk = g * g * np.linalg.solve(L.T, Z @ C.T)
    Ak = A - B @ B.T @ X + Bk @ C
    return control.ss(Ak, Bk, -B.T @ X, np.zeros((B.shape[1], C.shape[0]))), gmin


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller budget per case")
    args = ap.parse_args()
    budget = 0.5 if args.quick else 2.0
    G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
    W1 = hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()
    paper = hinfopt.ncfsyn(G, W1, eps=0.53)
    cases = [("paper (n=2)", paper.Gs, lambda: hinfopt.ncfsyn(G, W1, eps=0.53))]
    for n in (10, 50, 100, 200):
        Gs = random_shaped_plant(n, n)
        cases.append((f"random n={n}", Gs, (lambda Gs=Gs: hinfopt.ncfsyn(Gs, gamma_rel=1.1))))
    print(f"{'case':<14}{'ncfsyn ms':>11}{'naive ms':>10}{'hinfsyn ms':>12}{'naive/ncfsyn':>14}{'hinfsyn/ncfsyn':>16}")
    for name, Gs, run in cases:
        t_ours = median_time(run, budget=budget)
        t_naive = median_time(lambda: naive_route(Gs), budget=budget)
        P = ncf_generalized_plant(Gs)
        n = Gs.nstates
        if n <= 50:
            t_slycot = median_time(lambda: control.hinfsyn(P, 1, 1), budget=budget, min_runs=3)
            ratio = f"{t_slycot / t_ours:16.1f}"
            ts = f"{t_slycot * 1e3:12.3f}"
        else:
            ratio, ts = f"{'(skipped)':>16}", f"{'-':>12}"
        print(f"{name:<14}{t_ours * 1e3:11.3f}{t_naive * 1e3:10.3f}{ts}{t_naive / t_ours:14.2f}{ratio}")


if __name__ == "__main__":
    main()
