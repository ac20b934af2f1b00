"""Benchmark: ncfsyn against what a competent scipy user writes, and against slycot's
gamma-iteration (control.hinfsyn), on the same NCF problem.

Run:  python tests/benchmarks/bench_synthesis.py [--quick] [--blas-threads 1|default]

Prints median wall times and ratios measured in the same run (the machine is shared:
absolute times drift, ratios hold). Baselines (D = 0, central controller, no checks):

* ``schur``  - the strong route: one ordered real Schur form of each Hamiltonian
  (``scipy.linalg.schur(H, sort="lhp")``), X and Z from the stable subspaces;
* ``care``   - ``control.care`` twice (SLICOT sb02md through slycot);
* ``naive``  - ``scipy.linalg.solve_continuous_are`` twice (generalized Schur, QZ);
* ``hinfsyn``- slycot's gamma-iteration on the generalized plant (n <= 50 only).

ncfsyn does more than any baseline: Newton-certified Riccati solutions, the stability
margins of A + BF and A + LC, and b(Gs, K_inf) >= eps certified (one Hamiltonian
eigenvalue test of the 2n-state closed loop at gamma). The achieved margin itself (the
H-infinity norm bracket of the closed loop) and the python-control objects K, K_inf, Gs are
built when first read: column ``+margin ms`` times ncfsyn followed by reading d.margin and
d.K. ``strong/ncfsyn`` is the better of schur and care divided by ncfsyn (> 1: ncfsyn
faster); ``strong/+margin`` the same for ncfsyn with the margin and K read.

``--blas-threads 1`` (default) sets OPENBLAS_NUM_THREADS=1 before numpy loads;
``--blas-threads default`` leaves the BLAS threads as they are (ncfsyn limits itself to one
thread for orders 32..2000, the baselines do not).
"""

from __future__ import annotations

import argparse
import os
import sys

_ap = argparse.ArgumentParser()
_ap.add_argument("--quick", action="store_true", help="smaller budget per case")
_ap.add_argument("--blas-threads", choices=("1", "default"), default="1")
_ap.add_argument("--sizes", default="10,50,100,200,400", help="orders of the random plants, e.g. 10,50")
_ap.add_argument("--no-hinfsyn", action="store_true", help="skip the slow slycot gamma-iteration")
_ARGS = _ap.parse_args()
if _ARGS.blas_threads == "1":
    os.environ["OPENBLAS_NUM_THREADS"] = "1"

import statistics  # noqa: E402
import time  # noqa: E402

import control  # noqa: E402
import numpy as np  # noqa: E402
import scipy.linalg as sla  # noqa: E402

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


def _controller(A, B, C, X, Z, gamma_rel):
    gmin = np.sqrt(1 + np.linalg.eigvals(X @ Z).real.max())
    g = gamma_rel * gmin
    L = (1 - g * g) * np.eye(A.shape[0]) + X @ Z
    Bk = g * g * np.linalg.solve(L.T, Z @ C.T)
    Ak = A - B @ B.T @ X + Bk @ C
    return control.ss(Ak, Bk, -B.T @ X, np.zeros((B.shape[1], C.shape[0]))), gmin


def _stable_subspace_solution(H):
    n = H.shape[0] // 2
    T, U, sdim = sla.schur(H, sort="lhp")
    return np.linalg.solve(U[:n, :n].T, U[n:, :n].T).T


def schur_route(Gs, gamma_rel=1.1):
    A, B, C = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C))
    X = _stable_subspace_solution(np.block([[A, -B @ B.T], [-C.T @ C, -A.T]]))
    Z = _stable_subspace_solution(np.block([[A.T, -C.T @ C], [-B @ B.T, -A]]))
    return _controller(A, B, C, X, Z, gamma_rel)


def care_route(Gs, gamma_rel=1.1):
    A, B, C = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C))
    X = control.care(A, B, C.T @ C, np.eye(B.shape[1]))[0]
    Z = control.care(A.T, C.T, B @ B.T, np.eye(C.shape[0]))[0]
    return _controller(A, B, C, X, Z, gamma_rel)


def naive_route(Gs, gamma_rel=1.1):
    A, B, C = (np.asarray(M, float) for M in (Gs.A, Gs.B, Gs.C))
    X = sla.solve_continuous_are(A, B, C.T @ C, np.eye(B.shape[1]))
    Z = sla.solve_continuous_are(A.T, C.T, B @ B.T, np.eye(C.shape[0]))
    return _controller(A, B, C, X, Z, gamma_rel)


def main():
    budget = 0.5 if _ARGS.quick else 2.0
    G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
    W1 = hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()
    paper = hinfopt.ncfsyn(G, W1, eps=0.53)
    cases = [("paper (n=2)", paper.Gs, lambda: hinfopt.ncfsyn(G, W1, eps=0.53))]
    for n in (int(x) for x in _ARGS.sizes.split(",") if x):
        Gs = random_shaped_plant(n, n)
        cases.append((f"random n={n}", Gs, (lambda Gs=Gs: hinfopt.ncfsyn(Gs, gamma_rel=1.1))))
    print(f"BLAS threads: {_ARGS.blas_threads}")
    print(f"{'case':<14}{'ncfsyn ms':>11}{'+margin ms':>11}{'schur ms':>10}{'care ms':>10}{'naive ms':>10}"
          f"{'hinfsyn ms':>12}{'strong/ncfsyn':>15}{'strong/+margin':>16}{'naive/ncfsyn':>14}{'hinfsyn/ncfsyn':>16}")

    def with_margin(run):
        d = run()
        return d.margin, d.K

    for name, Gs, run in cases:
        n = Gs.nstates
        if n == 400 and _ARGS.quick:
            continue
        t_ours = median_time(run, budget=budget)
        t_full = median_time(lambda: with_margin(run), budget=budget)
        t_schur = median_time(lambda: schur_route(Gs), budget=budget)
        t_care = median_time(lambda: care_route(Gs), budget=budget)
        t_naive = median_time(lambda: naive_route(Gs), budget=budget)
        if n <= 50 and not _ARGS.no_hinfsyn:
            P = ncf_generalized_plant(Gs)
            t_slycot = median_time(lambda: control.hinfsyn(P, 1, 1), budget=budget, min_runs=3)
            ts, ratio = f"{t_slycot * 1e3:12.3f}", f"{t_slycot / t_ours:16.1f}"
        else:
            ts, ratio = f"{'-':>12}", f"{'(skipped)':>16}"
        strong = min(t_schur, t_care)
        print(f"{name:<14}{t_ours * 1e3:11.3f}{t_full * 1e3:11.3f}{t_schur * 1e3:10.3f}{t_care * 1e3:10.3f}"
              f"{t_naive * 1e3:10.3f}{ts}{strong / t_ours:15.2f}{strong / t_full:16.2f}{t_naive / t_ours:14.2f}{ratio}",
              flush=True)


if __name__ == "__main__":
    main()
