"""Benchmark: step settling time against the time-optimal (bang-bang) move.

Run: ``python tests/benchmarks/bench_bangbang.py``. For every scenario of the
problems below, the minimum time ``t*`` to move the linear model of that scenario
(``problem.plant_for(scenario)``, no friction) from rest to rest at the step's
amplitude with ``|u| <= saturation`` is computed by a CasADi optimal control
problem (direct multiple shooting, free final time, piecewise-constant input,
IPOPT), checked for the rigid servo ``k/(s(T s + 1))`` against the closed form
below; then each design's simulated step (exact simulator, friction, saturation,
quantization) is timed into ``±band`` and the ratio ``t_settle / t*`` printed.

Closed form (rigid servo, one switch at ``t1``; ``ω̇ = (k u − ω)/T``): with
``u = +U`` on ``[0, t1]`` and ``u = −U`` until ``ω = 0``, the second arc lasts
``τ2 = T ln(2 − e^{−t1/T})`` and the angle covered is ``k U (t1 − τ2)``; ``t1``
solves ``k U (t1 − τ2(t1)) = A`` and ``t* = t1 + τ2``. For the paper's model
(k = 1.52, T = 0.009 s, U = 5 V, A = 0.4 rad): t* = 65.1 ms.
"""

from __future__ import annotations

import math
import sys

import casadi as ca
import numpy as np
from scipy.optimize import brentq

import hinfopt

BAND = 2.0e-4          # rad: the 2-DOF settling target's band
PROBLEMS = ("index_table", "index_table_2dof")
SCENARIOS = ("nominal", "load")


def rigid_bang_bang_time(k: float, T: float, U: float, amplitude: float) -> float:
    """Closed-form minimum rest-to-rest time of ``k/(s(T s + 1))`` at ``|u| <= U`` (module docstring)."""
    def tau2(t1):
        return T * math.log(2.0 - math.exp(-t1 / T))
    t1 = brentq(lambda t1: k * U * (t1 - tau2(t1)) - amplitude, 0.0, 10.0 * (amplitude / (k * U) + T))
    return t1 + tau2(t1)


def ocp_bang_bang_time(A, B, C, U: float, amplitude: float, *, intervals: int = 200, substeps: int = 4) -> float:
    """Minimum time from ``x = 0`` to a rest state ``A x_f = 0`` with ``C x_f = amplitude``, ``|u| <= U``.

    ``ẋ = A x + B u`` (SISO), ``u`` constant on each of ``intervals`` equal intervals of a free
    final time ``t_f``, RK4 with ``substeps`` per interval; IPOPT; raises if IPOPT does not
    report success.
    """
    A, B, C = (np.asarray(M, float) for M in (A, B, C))
    n = A.shape[0]
    opti = ca.Opti()
    tf = opti.variable()
    X = opti.variable(n, intervals + 1)
    u = opti.variable(1, intervals)
    h = tf / (intervals * substeps)
    Aca, Bca = ca.DM(A), ca.DM(B)

    def f(x, uk):
        return ca.mtimes(Aca, x) + Bca * uk

    opti.subject_to(X[:, 0] == 0)
    for i in range(intervals):
        x = X[:, i]
        for _ in range(substeps):
            k1 = f(x, u[i])
            k2 = f(x + h / 2 * k1, u[i])
            k3 = f(x + h / 2 * k2, u[i])
            k4 = f(x + h * k3, u[i])
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(X[:, i + 1] == x)
    opti.subject_to(ca.mtimes(ca.DM(C), X[:, -1]) == amplitude)
    opti.subject_to(ca.mtimes(Aca, X[:, -1]) == 0)
    opti.subject_to(opti.bounded(-U, u, U))
    opti.subject_to(opti.bounded(1e-4, tf, 10.0))
    opti.minimize(tf)
    accel = float(np.abs(C @ A @ B).max()) * U      # initial acceleration at full input
    opti.set_initial(tf, 2.0 * math.sqrt(abs(amplitude) / accel) if accel > 0 else 0.1)
    opti.set_initial(u, np.where(np.arange(intervals) < intervals // 2, U, -U)[None, :])
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-10, "max_iter": 3000})
    sol = opti.solve()
    status = sol.stats()["return_status"]
    if not sol.stats()["success"]:
        raise RuntimeError(f"IPOPT did not solve the time-optimal problem: {status}")
    return float(sol.value(tf))


def main() -> int:
    rows = []
    for name in PROBLEMS:
        try:
            problem = hinfopt.load_problem(name)
        except hinfopt.ProblemError as exc:
            print(f"# {name}: not available ({exc})")
            continue
        designs = {"H-inf": problem.design(), "PID": problem.pid}
        amplitude = problem.reference("step").amplitude
        for scen in SCENARIOS:
            G = problem.plant_for(scen)
            U = float(problem.mechanism(scen).saturation[0])
            t_ocp = ocp_bang_bang_time(G.A, G.B, G.C, U, amplitude)
            pp = problem.scenario(scen)
            t_exact = rigid_bang_bang_time(problem.plant_params.gain * pp.gain_scale,
                                           problem.plant_params.time_constant * pp.time_constant_scale,
                                           U, amplitude) if problem.plant_form == "rigid" else math.nan
            for label, K in designs.items():
                if K is None:
                    continue
                res = hinfopt.simulate(problem, K, reference="step", scenario=scen)
                out = np.abs(res.e) > BAND
                t_settle = math.inf if out[-1] else (float(res.t[np.nonzero(out)[0][-1] + 1]) if out.any() else 0.0)
                rows.append((name, scen, label, t_exact, t_ocp, t_settle, t_settle / t_ocp))
    print(f"Step settling into ±{BAND:g} rad against the time-optimal move of each scenario's model")
    print(f"{'problem':18s} {'scenario':9s} {'design':6s} {'t* closed form':>15s} {'t* OCP':>9s} "
          f"{'t_settle':>9s} {'ratio':>7s}")
    for name, scen, label, te, to, ts, ratio in rows:
        print(f"{name:18s} {scen:9s} {label:6s} {te * 1e3:12.2f} ms {to * 1e3:6.2f} ms {ts * 1e3:6.1f} ms "
              f"{ratio:7.2f}")
    bad = [r for r in rows if math.isfinite(r[3]) and abs(r[4] - r[3]) > 1e-3 * r[3]]
    if bad:
        print("OCP and closed form disagree by more than 1e-3 relative:", bad)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
