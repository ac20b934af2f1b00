"""Benchmark: hinfopt.simulation against the loop a user would write with solve_ivp.

Run: ``python tests/benchmarks/bench_simulation.py``. Prints a table of wall times
and ratios against the baseline measured in the same run.

The baseline (:func:`solve_ivp_loop`) is the same sampled-data loop written
without hinfopt: one ``scipy.integrate.solve_ivp`` call per sample interval
(RK45, rtol 1e-9) with a terminal velocity-zero event for stick/slip. The test
suite also uses it, at a tighter tolerance, as the independent reference that
the closed-form simulator must converge to.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp


def solve_ivp_loop(loop, r, *, rtol: float = 1e-9, atol: float = 1e-13):
    """The servo loop of a ``hinfopt.simulation.ServoLoop`` by per-sample ``solve_ivp`` calls.

    Static friction models only (Coulomb, Karnopp, Stribeck); no anti-windup
    other than ``"none"``/``"clamping"``. Returns the sampled angle θ.
    """
    fr = loop.friction
    Fc, Fs, b = fr.coulomb, fr.static, fr.viscous
    vs = getattr(fr, "stribeck_velocity", None)
    k, T, s0, s1 = loop.k, loop.T, loop.spring0, loop.spring1
    Ad, Bd, Cd, Dd = (np.asarray(M, float) for M in (loop.Ad, loop.Bd, loop.Cd, loop.Dd))
    q = loop.quantization

    def level(w):
        return Fc if vs is None else Fc + (Fs - Fc) * math.exp(-(w / vs) ** 2)

    def rhs(t, x, v, d):
        return [x[1], (k * (v - d * level(x[1]) - b * x[1] - s0 - s1 * x[0]) - x[1]) / T]

    def zero_velocity(t, x, v, d):
        return x[1]
    zero_velocity.terminal = True
    zero_velocity.direction = 0

    N = len(r)
    th_out = np.empty(N)
    x = np.zeros(len(Bd))
    th, w, d = 0.0, 0.0, 0
    for kk in range(N):
        th_out[kk] = th
        y = q * math.floor(th / q + 0.5) if q > 0 else th
        e = r[kk] - y
        u = float(Cd @ x) + float(Dd) * e
        v = min(max(u, -loop.saturation), loop.saturation)
        xn = Ad @ x + Bd * e
        if loop.aw == "clamping" and v != u and (e > 0) == (u > 0):
            xn[0] = x[0]
        x = xn
        t0, t1 = 0.0, loop.Ts
        while t0 < t1:
            if d == 0:
                net = v - s0 - s1 * th
                if abs(net) <= Fs:
                    break
                d = 1 if net > 0 else -1
            if w == 0.0:  # leaving rest: a first short step, so the zero event does not fire at t0
                first = solve_ivp(rhs, (t0, min(t1, t0 + 1e-9)), [th, w], args=(v, d), rtol=rtol, atol=atol)
                t0 = first.t[-1]
                th, w = first.y[:, -1]
            sol = solve_ivp(rhs, (t0, t1), [th, w], args=(v, d), rtol=rtol, atol=atol, events=zero_velocity)
            if sol.status == 1:
                th, w = sol.y_events[0][0]
                t0 = sol.t_events[0][0]
                w = 0.0
                net = v - s0 - s1 * th
                if abs(net) <= Fs:
                    d = 0
                    break
                d = 1 if net > 0 else -1
            else:
                th, w = sol.y[:, -1]
                t0 = t1
    return th_out


def _time(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from hinfopt.problems import load_problem
    from hinfopt.simulation import build_loop, monte_carlo, run_loop

    p = load_problem("index_table")
    design = p.design()
    rows = []
    for ref_name in ("trajectory", "step"):
        ref = p.reference(ref_name)
        t = np.arange(int(round(ref.duration / p.Ts)) + 1) * p.Ts
        r = ref(t)
        # the third row: a finer Stribeck zone, whose error is below the baseline's
        for label, ctrl, steps in (("H-inf", design, 16), ("PID", p.pid, 16), ("H-inf stribeck_steps=64", design, 64)):
            loop = build_loop(p, ctrl, stribeck_steps=steps)
            tight = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16)
            base = _time(lambda: solve_ivp_loop(loop, r), 3)
            ours = _time(lambda: run_loop(loop, r), 7)
            err_base = np.max(np.abs(solve_ivp_loop(loop, r) - tight))
            err_ours = np.max(np.abs(run_loop(loop, r)["theta"] - tight))
            rows.append((f"{label}, {ref_name} {ref.duration} s ({len(t)} samples)", base, ours,
                         err_base, err_ours))
    print(f"{'single run':44s} {'baseline':>10s} {'hinfopt':>10s} {'ratio':>8s} "
          f"{'err baseline':>13s} {'err hinfopt':>12s}   (max |θ - θ_ref|, ref = solve_ivp rtol 1e-12)")
    for name, base, ours, eb, eo in rows:
        print(f"{name:44s} {base * 1e3:8.1f}ms {ours * 1e3:8.2f}ms {base / ours:7.1f}x {eb:13.1e} {eo:12.1e}")
    base_traj = rows[0][1]
    n_runs = 1000
    print(f"\nMonte Carlo, {n_runs} trajectory runs (4 scenarios x friction 0.5..2), baseline = the H-inf "
          f"trajectory run above ({base_traj * 1e3:.1f} ms)")
    for label, workers in (("serial (one numpy batch)", None), ("ProcessPoolExecutor(2), 8 batches", 2)):
        t0 = time.perf_counter()
        if workers is None:
            monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1)
        else:
            with ProcessPoolExecutor(workers) as ex:
                monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1, executor=ex)
        total = time.perf_counter() - t0
        per_run = total / n_runs
        print(f"{label:44s} total {total:6.2f} s   per run {per_run * 1e3:6.3f} ms   ratio {base_traj / per_run:6.1f}x")


if __name__ == "__main__":
    main()
