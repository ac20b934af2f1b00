"""Benchmark: LMI certificates vs the Riccati/Hamiltonian routes they witness, before → after
the reduced search of ``hinf_norm_lmi``.

Run:  python tests/benchmarks/bench_lmi.py [--quick]

For state dimensions n = 2 (the paper's shaped plant), 4, 8, 16, 32 (seeded random shaped
plants of ``tests/plants.py``, SISO, stable; numerically non-minimal from n = 16 on: their
Hankel singular values fall below 1e-8 of the largest after about 12 states), and two
*minimal* 32-state plants (16 modes at 1..100 rad/s, ζ = 0.2 and 0.02, modal form), where
little or nothing can be split off:

- ``gamma_min_lmi(Gs)`` next to ``ncfsyn(Gs)`` (Riccati synthesis, which also yields
  γ_min): the relative position of the certified upper bound (``value``) and lower bound
  (``lower``) against the Riccati γ_min, and the bracket width ``value/lower − 1``;
- ``hinf_norm_lmi(T)`` for the four-block closed loop T (2n states), **before** (the reduced
  search switched off: the max-margin SDP on all 2n states, as in the previous release) and
  **after** (the SDP on the dominant controllable-and-observable part, its P lifted to all
  states and re-checked on the whole loop; the full SDP when that does not certify), with
  the relative accuracy vs slycot ab13dd (``control.linfnorm``) and ``hinfopt.hinf_norm``;
- ``verify(design)`` (both LMIs, the closed loop formed in balanced coordinates) before and
  after, and for the paper's design next to ``ncfsyn``;
- ``verify_sampled`` of the built-in index_table problem (the sampled loop that runs).

Median wall times (3 runs for n <= 8, one for n >= 16: the machine is shared, ratios
measured in the same run are what to read). Targets: the paper's plant verified (both LMIs)
in <= 100 ms, n = 16 in <= 5 s, n = 32 (64-state closed loop) in <= 10 s; accuracy: γ_min
bracket <= 1e-6 relative, closed-loop bound <= 1e-6 above ``hinf_norm``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import time
import warnings

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import control  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import hinfopt  # noqa: E402
import hinfopt.sdp as sdp  # noqa: E402
from plants import random_shaped_plant  # noqa: E402
from hinfopt.sdp import gamma_min_lmi, hinf_norm_lmi  # noqa: E402
from hinfopt.verification import _closed_loop, verify, verify_sampled  # noqa: E402

warnings.filterwarnings("ignore", message="Solution may be inaccurate")


def timed(fn, runs):
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


@contextlib.contextmanager
def before():
    """The previous release's route: no reduced search (every SDP on all states)."""
    saved = sdp._kalman_split
    sdp._kalman_split = lambda *a, **k: None
    try:
        yield
    finally:
        sdp._kalman_split = saved


def modal_plant(modes: int, zeta: float, seed: int = 7) -> control.StateSpace:
    """Minimal stable SISO plant: ``modes`` damped modes (ratio ``zeta``) at 1..100 rad/s,
    modal form, seeded random residues (2·modes states)."""
    rng = np.random.default_rng(seed)
    w = np.geomspace(1.0, 100.0, modes)
    A = np.zeros((2 * modes, 2 * modes))
    for i, wi in enumerate(w):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0.0, 1.0], [-wi * wi, -2 * zeta * wi]]
    B = np.zeros((2 * modes, 1))
    B[1::2, 0] = w * rng.uniform(0.5, 1.5, modes)
    C = np.zeros((1, 2 * modes))
    C[0, ::2] = w * rng.uniform(0.5, 1.5, modes) / np.sqrt(modes)
    return control.ss(A, B, C, [[0.0]])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="stop at n = 16, no minimal n = 32 plant")
    args = ap.parse_args()
    G = control.ss([[0.0, 1.0], [0.0, -1 / 0.009]], [[0.0], [1.52 / 0.009]], [[1.0, 0.0]], [[0.0]])
    W1 = hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()
    paper = hinfopt.ncfsyn(G, W1, eps=0.53)
    sizes = (4, 8, 16) if args.quick else (4, 8, 16, 32)
    cases = [("paper n=2", lambda: hinfopt.ncfsyn(G, W1, eps=0.53))]
    for n in sizes:
        Gs = random_shaped_plant(n, 100 + n)
        cases.append((f"random n={n}", (lambda Gs=Gs: hinfopt.ncfsyn(Gs, gamma_rel=1.1))))
    if not args.quick:
        for zeta in (0.2, 0.02):
            Gm = modal_plant(16, zeta)
            cases.append((f"modal ζ={zeta:g}", (lambda Gm=Gm: hinfopt.ncfsyn(Gm, gamma_rel=1.1))))

    head = (f"{'case':<13}{'ncfsyn ms':>10}{'gmin LMI s':>11}{'bracket':>9}{'ric in':>7}"
            f"{'ab13dd ms':>10}{'hinf LMI s before':>18}{'after':>7}{'ratio':>7}{'rel.err before':>15}"
            f"{'after':>9}{'SDPs':>7}{'verify s before':>16}{'after':>7}{'ratio':>7}{'ok':>6}")
    print(head)
    print("-" * len(head))
    for name, synth in cases:
        t_ric, d = timed(synth, 3)
        n = d.Gs.nstates
        runs = 3 if n <= 8 else 1
        t_gl, cg = timed(lambda: gamma_min_lmi(d.Gs), runs)
        cl = _closed_loop(d)
        t_ab, ref = timed(lambda: control.linfnorm(cl, tol=1e-12)[0], runs)
        own = hinfopt.hinf_norm(cl)
        with before():
            t_h0, c0 = timed(lambda: hinf_norm_lmi(cl), runs)
            t_v0, v0 = timed(lambda: verify(d), 1)
        t_h1, c1 = timed(lambda: hinf_norm_lmi(cl), runs)
        t_v1, v1 = timed(lambda: verify(d), 1)
        g = d.gamma_min
        inside = cg.lower <= g * (1 + 1e-11) and g <= cg.value * (1 + 1e-11)
        print(f"{name:<13}{1e3 * t_ric:>10.2f}{t_gl:>11.3f}{cg.value / cg.lower - 1:>9.1e}{'y' if inside else 'n':>7}"
              f"{1e3 * t_ab:>10.1f}{t_h0:>18.3f}{t_h1:>7.3f}{t_h0 / t_h1:>7.1f}"
              f"{c0.value / ref - 1:>15.1e}{c1.value / ref - 1:>9.1e}"
              f"{f'{c0.iterations}→{c1.iterations}':>7}{t_v0:>16.2f}{t_v1:>7.2f}{t_v0 / t_v1:>7.1f}"
              f"{('y' if v0.verified else 'n') + '→' + ('y' if v1.verified else 'n'):>6}")
        if abs(own / ref - 1) > 1e-8:
            print(f"   note: hinf_norm {own:.12g} vs ab13dd {ref:.12g}")
    t_s, _ = timed(lambda: hinfopt.ncfsyn(G, W1, eps=0.53), 5)
    t_v, v = timed(lambda: verify(paper), 5)
    print(f"\nverify(paper design), both LMIs: {1e3 * t_v:.0f} ms (target <= 100 ms) vs ncfsyn {1e3 * t_s:.2f} ms "
          f"(ratio {t_v / t_s:.0f}); verified={v.verified}, gamma_min bracket "
          f"[{v.gamma_lmi_lower:.10f}, {v.gamma_lmi:.10f}] around Riccati {v.gamma_riccati:.10f}")
    prob = hinfopt.load_problem("index_table")
    t_vs, vs = timed(lambda: verify_sampled(prob), 3)
    print(f"verify_sampled(index_table, Ts = 2 ms): {1e3 * t_vs:.0f} ms; verified={vs.verified}, "
          f"b(G_d, K_d) >= {vs.margin_lower:.6g} vs continuous {vs.margin_continuous:.6g}")
    print(f"load average (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
