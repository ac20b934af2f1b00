"""Benchmark: hinfopt.simulation against the loops a competent engineer would write.

Run: ``python tests/benchmarks/bench_simulation.py``. Prints tables of wall times
and ratios against baselines measured in the same run (the machine is shared:
absolute times drift, ratios hold).

Baselines, all for the same sampled-data loop:

* :func:`solve_ivp_loop` — per-sample ``scipy.integrate.solve_ivp`` calls with
  terminal stick/slip/breakaway events, for any :class:`~hinfopt.mechanism.Mechanism`
  (the test suite also uses it, at rtol 1e-12, as the independent reference);
* :func:`expm_rk4_loop` — the rigid servo written the way a competent engineer
  would: the exact ZOH step ``expm`` precomputed between samples, and RK4 with a
  zero crossing only in the intervals where an event may fall; plain Python and
  the same code compiled with numba (:data:`expm_rk4_numba`);
* the simulator of the previous release (read by ``git show`` at :data:`OLD_REV`
  into a temporary module; skipped outside a git checkout);
* "before": this simulator as last committed (``git show HEAD:hinfopt/simulation.py``
  and ``…/simkernel.py``), so that a change's speed-up is printed as a ratio measured in
  the same run (equal to 1 on a clean checkout).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.integrate import solve_ivp


# --------------------------------------------------------------- the solve_ivp reference
class ReferenceChatter(RuntimeError):
    """The solve_ivp reference cannot resolve interval ``sample`` (a stop and a breakaway at the same
    instant, repeated: a holding force within rounding of the static level); the samples up to and
    including ``sample`` are resolved."""

    def __init__(self, sample: int):
        super().__init__(f"solve_ivp reference: too many events in the interval after sample {sample}")
        self.sample = sample


def solve_ivp_loop(loop, r, *, rtol: float = 1e-9, atol: float = 1e-13, full: bool = False, uff=None):
    """The loop of a ``hinfopt.simulation.ServoLoop`` by per-sample ``solve_ivp`` calls.

    Independent of hinfopt's event code: the friction law is evaluated in full
    (Stribeck curve everywhere, no zones, no closed forms); the stuck surfaces'
    forces come from ``numpy.linalg.solve`` of ``c_j · ẋ = 0``; every stop and
    breakaway is a terminal ``solve_ivp`` event. Static friction laws only.

    The controller reads ``w = E_r r + E_y y`` (``loop.Er``, ``loop.Ey``: 1-DOF or
    2-DOF) and adds the feedforward ``uff`` ((N, m) or (N,), default zero) to its
    output before the saturation. Hanus' anti-windup from its definition: solve
    ``sat(u) − u_ff = C x + D (E_r r^r + E_y y)`` for the realizable reference
    ``r^r`` (least squares, exact for an invertible ``D E_r``) and update the state
    with it.

    Returns the sampled true outputs ``C x`` (N,) or (N, p), or with ``full``
    a dict with ``x`` (N, n) and ``stuck`` (N, s) flags as well.
    """
    mech = loop.mechanism
    A, B, Cy, dv = mech.A, mech.B, mech.C, mech.d
    n, m, p = mech.n_states, mech.n_inputs, mech.n_outputs
    S = mech.surfaces
    ns = len(S)
    bs = [sf.input for sf in S]
    cs = [sf.velocity for sf in S]
    Fc = [sf.law.coulomb for sf in S]
    Fs = [sf.law.static for sf in S]
    visc = [sf.law.viscous for sf in S]
    vs = [getattr(sf.law, "stribeck_velocity", None) for sf in S]
    Ak, Bk, Ck, Dk = loop.Ak, loop.Bk, loop.Ck, loop.Dk
    Er, Ey = loop.Er, loop.Ey
    q, umax = mech.quantization, mech.saturation
    R = np.asarray(r, float).reshape(len(r), -1)
    UFF = np.zeros((len(R), m)) if uff is None else np.asarray(uff, float).reshape(len(R), m)

    def sliding_force(i, vel, d):
        g = Fc[i] if vs[i] is None else Fc[i] + (Fs[i] - Fc[i]) * math.exp(-(vel / vs[i]) ** 2)
        return d * g + visc[i] * vel

    def forces(x, v, mode):
        """Friction forces of all surfaces (stuck ones: the holding force)."""
        f = np.zeros(ns)
        free = A @ x + B @ v + dv
        for i in range(ns):
            if mode[i] != 0:
                f[i] = sliding_force(i, cs[i] @ x, mode[i])
                free = free - bs[i] * f[i]
        st = [i for i in range(ns) if mode[i] == 0]
        if st:
            M = np.array([[cs[i] @ bs[j] for j in st] for i in st])
            f[st] = np.linalg.solve(M, np.array([cs[i] @ free for i in st]))
        return f

    def rhs(t, x, v, mode):
        f = forces(x, v, mode)
        return A @ x + B @ v + dv - sum(bs[i] * f[i] for i in range(ns)) if ns else A @ x + B @ v + dv

    def make_events(v, mode):
        evs = []
        for i in range(ns):
            if mode[i] != 0:
                def ev(t, x, v_, mode_, i=i):
                    return mode[i] * (cs[i] @ x)
            else:
                def ev(t, x, v_, mode_, i=i):
                    return Fs[i] - abs(forces(x, v, mode)[i])
            ev.terminal = True
            ev.direction = -1
            evs.append(ev)
        return evs

    def stick_test(x, v, mode, forced=None):
        """Karnopp: stuck surfaces needing more than F_s break away (largest excess first)."""
        for _ in range(ns + 1):
            st = [i for i in range(ns) if mode[i] == 0]
            if not st:
                return
            f = forces(x, v, mode)
            exc = {i: abs(f[i]) - Fs[i] for i in st}
            if forced is not None:
                exc[forced] = math.inf
                forced = None
            j = max(exc, key=exc.get)
            if exc[j] <= 0 or f[j] == 0:
                return
            mode[j] = 1 if f[j] > 0 else -1

    N = len(R)
    out = np.empty((N, p))
    X = np.empty((N, n))
    stuck = np.zeros((N, ns), bool)
    x = np.zeros(n)
    mode = [0] * ns
    xk = np.zeros(Ak.shape[0])
    uprev = np.zeros(m)
    vprev = np.zeros(m)
    for kk in range(N):
        X[kk] = x
        stuck[kk] = [md == 0 for md in mode]
        yt = Cy @ x + mech.D @ vprev
        out[kk] = yt
        y = np.where(q > 0, q * np.floor(yt / np.where(q > 0, q, 1) + 0.5), yt)
        e = Er @ R[kk] + Ey @ y
        u = Ck @ xk + Dk @ e + UFF[kk]
        us = np.clip(u, -umax, umax)
        v = uprev.copy() if loop.delay else us
        uprev = us
        vprev = v
        if loop.aw == "hanus":
            rr = np.linalg.lstsq(Dk @ Er, us - UFF[kk] - Ck @ xk - Dk @ (Ey @ y), rcond=None)[0]
            xn = Ak @ xk + Bk @ (Er @ rr + Ey @ y)
        else:
            xn = Ak @ xk + Bk @ e
            for i, j in enumerate(loop.integrators):
                if loop.aw == "clamping" and us[i] != u[i] and (e[i] > 0) == (u[i] > 0):
                    xn[j] = xk[j]
                elif loop.aw == "back_calculation":
                    xn[j] += loop.aw_gain[i] * (us[i] - u[i])
        xk = xn
        if kk == N - 1:
            break
        t0, t1 = 0.0, loop.Ts
        stick_test(x, v, mode)
        for _ in range(10000):
            if t0 >= t1:
                break
            sol = solve_ivp(rhs, (t0, t1), x, args=(v, tuple(mode)), rtol=rtol, atol=atol,
                            events=make_events(v, mode), method="DOP853")
            if sol.status != 1:
                x = sol.y[:, -1]
                break
            which = next(i for i, te in enumerate(sol.t_events) if len(te))
            t0, x = _refine_event(rhs, make_events(v, mode)[which], t0, x, sol.t_events[which][0], t1,
                                  (v, tuple(mode)), rtol, atol)
            if mode[which] != 0:
                x = x - bs[which] * (cs[which] @ x) / (cs[which] @ bs[which])
                mode[which] = 0
                stick_test(x, v, mode)
            else:
                stick_test(x, v, mode, forced=which)
        else:
            raise ReferenceChatter(kk)
    y_out = out[:, 0] if p == 1 else out
    if full:
        return {"theta": y_out, "x": X, "stuck": stuck}
    return y_out


def _refine_event(rhs, event, ts, xs, te, t1, args, rtol, atol):
    """Event time and state located on direct integrations, not on solve_ivp's dense output
    (whose interpolation error puts a fast stop ~1e-9 s off): ``brentq`` on the event function
    of the state integrated from a point just before the candidate time."""
    from scipy.optimize import brentq

    def state(a, xa, b):
        if b <= a:
            return xa
        return solve_ivp(rhs, (a, b), xa, args=args, rtol=rtol, atol=atol, method="DOP853").y[:, -1]

    span = t1 - ts
    for width in (1e-6, 1e-4, 1e-2, 1.0):
        lo = max(ts, te - width * span)
        hi = min(t1, te + width * span)
        xl = state(ts, xs, lo)
        gl = event(lo, xl, *args)
        gh = event(hi, state(lo, xl, hi), *args)
        if gl > 0 >= gh or lo == ts and gh <= 0:
            break
    else:
        return te, state(ts, xs, te)
    if gl <= 0:
        return lo, xl
    tr = brentq(lambda t: event(t, state(lo, xl, t), *args), lo, hi, xtol=1e-18, rtol=8.9e-16, maxiter=200)
    return tr, state(lo, xl, tr)


# --------------------------------------------------------------- test and benchmark mechanisms
def two_mass_mechanism(motor=None, load=None, *, sensing: str = "load", saturation: float = 5.0,
                       quantization: float = 0.0, Jm: float = 1e-3, Jl: float = 3e-3, k: float = 1.0,
                       c: float = 0.002, Km: float = 0.05):
    """Motor and load inertias coupled by a shaft (stiffness ``k``, damping ``c``), torque ``Km u``.

    States ``(θm, ωm, θl, ωl)``; friction laws (torques, N·m) on the motor and/or the load;
    the sensor reads the load (``sensing="load"``) or the motor angle.
    """
    from hinfopt.mechanism import FrictionSurface, Mechanism
    A = np.array([[0, 1, 0, 0],
                  [-k / Jm, -c / Jm, k / Jm, c / Jm],
                  [0, 0, 0, 1],
                  [k / Jl, c / Jl, -k / Jl, -c / Jl]], float)
    B = np.array([[0], [Km / Jm], [0], [0]], float)
    C = [[0, 0, 1, 0]] if sensing == "load" else [[1, 0, 0, 0]]
    surfaces = []
    if motor is not None:
        surfaces.append(FrictionSurface("motor", np.array([0, 1 / Jm, 0, 0]), np.array([0, 1.0, 0, 0]), motor))
    if load is not None:
        surfaces.append(FrictionSurface("load", np.array([0, 0, 0, 1 / Jl]), np.array([0, 0, 0, 1.0]), load))
    return Mechanism.make(A, B, C, surfaces=surfaces, saturation=saturation, quantization=quantization,
                          state_names=("theta_m", "omega_m", "theta_l", "omega_l"))


def two_axis_mechanism(f1=None, f2=None, *, saturation=(5.0, 5.0), quantization=(0.0, 0.0),
                       k=(1.52, 1.2), T=(0.009, 0.015), coupling: float = 0.15):
    """Two rigid axes ``T_i ω̇_i + ω_i = k_i (u_i + κ u_j − f_i) + κ' ω_j`` (a 2×2 table with
    cross-coupled amplifiers and a velocity coupling), states ``(θ1, ω1, θ2, ω2)``."""
    from hinfopt.mechanism import FrictionSurface, Mechanism
    (k1, k2), (T1, T2) = k, T
    A = np.array([[0, 1, 0, 0],
                  [0, -1 / T1, 0, 2.0 * coupling / T1],
                  [0, 0, 0, 1],
                  [0, 1.0 * coupling / T2, 0, -1 / T2]], float)
    B = np.array([[0, 0], [k1 / T1, coupling * k1 / T1], [0, 0], [-coupling * k2 / T2, k2 / T2]], float)
    C = [[1, 0, 0, 0], [0, 0, 1, 0]]
    surfaces = []
    if f1 is not None:
        surfaces.append(FrictionSurface("x", np.array([0, k1 / T1, 0, 0]), np.array([0, 1.0, 0, 0]), f1))
    if f2 is not None:
        surfaces.append(FrictionSurface("y", np.array([0, 0, 0, k2 / T2]), np.array([0, 0, 0, 1.0]), f2))
    return Mechanism.make(A, B, C, surfaces=surfaces, saturation=saturation, quantization=quantization,
                          state_names=("theta1", "omega1", "theta2", "omega2"))


def order_cases():
    """(mechanism, controller, reference samples) for the cost-vs-order table: rigid 2, two-mass 4, 2×2."""
    from hinfopt.friction import Stribeck
    from hinfopt.mechanism import rigid_mechanism
    from hinfopt.pid import PID
    from hinfopt.problems import load_problem
    p = load_problem("index_table")
    t = np.arange(1501) * p.Ts
    step = np.full(len(t), 0.4)
    rigid = rigid_mechanism(1.52, 0.009, p.friction, saturation=5.0, quantization=p.sensor.quantization)
    fr = Stribeck(coulomb=0.004, static=0.008, stribeck_velocity=0.02)
    tm = two_mass_mechanism(fr, fr.scaled(2.0), sensing="motor", quantization=p.sensor.quantization)
    ax = two_axis_mechanism(p.friction, p.friction.scaled(1.5), quantization=(p.sensor.quantization,) * 2)
    return {"rigid servo (n = 2), H-inf": (rigid, p.design().K, step),
            "two-mass (n = 4), PID on the motor": (tm, PID(kp=2.0, ki=10.0, kd=0.05, derivative_filter=0.002),
                                                   step),
            "2x2 axes (n = 4), diagonal PID": (ax, p.pid, np.column_stack([step, -0.5 * step]))}


# --------------------------------------------------------------- the competent engineer's loop
def _rigid_constants(loop):
    """(k/T, 1/T, F_c, F_s, v_s, Phi, Gam): the rigid servo sliding at |ω| outside the zone,
    ``x⁺ = Phi x + Gam (v − d F_c)`` (one expm), no spring."""
    import scipy.linalg as sla
    mech = loop.mechanism
    A, b = mech.A, mech.B[:, 0]
    law = mech.surfaces[0].law
    M = np.zeros((3, 3))
    M[:2, :2] = A
    M[:2, 2] = b
    E = sla.expm(M * loop.Ts)
    return (b[1], -A[1, 1], law.coulomb, law.static, law.stribeck_velocity, E[:2, :2].copy(), E[:2, 2].copy())


def expm_rk4_loop(r, Ts, kT, iT, Fc, Fs, vs, Phi, Gam, Ak, Bk, Ck, Dk, umax, q, substeps):
    """Rigid servo, Stribeck friction: precomputed expm outside the zone, RK4 (``substeps`` per
    sample, zero crossing by bisection on the step) where the velocity may stop or is in the zone."""
    N = r.shape[0]
    nk = Ak.shape[0]
    th_out = np.empty(N)
    th, w, d = 0.0, 0.0, 0
    xk = np.zeros(nk)
    zone = 6.3 * vs
    for kk in range(N):
        th_out[kk] = th
        y = q * math.floor(th / q + 0.5)
        e = r[kk] - y
        u = Dk * e
        for j in range(nk):
            u += Ck[j] * xk[j]
        v = min(max(u, -umax), umax)
        xn = np.empty(nk)
        for i in range(nk):
            acc = Bk[i] * e
            for j in range(nk):
                acc += Ak[i, j] * xk[j]
            xn[i] = acc
        xk = xn
        if kk == N - 1:
            break
        if d == 0:
            if abs(v) <= Fs:
                continue
            d = 1 if v > 0 else -1
        # exact step if it stays outside the zone (ω is monotone in one interval: first order)
        if d * w >= zone:
            g = v - d * Fc
            th1 = Phi[0, 0] * th + Phi[0, 1] * w + Gam[0] * g
            w1 = Phi[1, 0] * th + Phi[1, 1] * w + Gam[1] * g
            if d * w1 >= zone:
                th, w = th1, w1
                continue
        h = Ts / substeps
        t = 0.0
        while t < Ts - 1e-15 * Ts and d != 0:
            hh = min(h, Ts - t)
            th1, w1 = _rk4_rigid(th, w, v, d, hh, kT, iT, Fc, Fs, vs)
            if d * w1 < 0.0:
                a, b = 0.0, hh
                for _ in range(60):
                    c = 0.5 * (a + b)
                    if d * _rk4_rigid(th, w, v, d, c, kT, iT, Fc, Fs, vs)[1] < 0.0:
                        b = c
                    else:
                        a = c
                th, _ = _rk4_rigid(th, w, v, d, b, kT, iT, Fc, Fs, vs)
                w = 0.0
                t += b
                d = 0 if abs(v) <= Fs else (1 if v > 0 else -1)
            else:
                th, w = th1, w1
                t += hh
    return th_out


def _rk4_rigid(th, w, v, d, h, kT, iT, Fc, Fs, vs):
    def acc(w_):
        return kT * (v - d * (Fc + (Fs - Fc) * math.exp(-(w_ / vs) ** 2))) - iT * w_
    a1 = acc(w)
    a2 = acc(w + 0.5 * h * a1)
    a3 = acc(w + 0.5 * h * a2)
    a4 = acc(w + h * a3)
    w1 = w + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
    th1 = th + h / 6.0 * (w + 2 * (w + 0.5 * h * a1) + 2 * (w + 0.5 * h * a2) + (w + h * a3))
    return th1, w1


def _numba_reference():
    import numba
    rk = numba.njit(cache=True)(_rk4_rigid)
    g = dict(expm_rk4_loop.__globals__)
    g["_rk4_rigid"] = rk
    import types
    fn = types.FunctionType(expm_rk4_loop.__code__, g, "expm_rk4_numba")
    return numba.njit(fn)


def _time(fn, repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


OLD_REV = "9091202"   # the last commit with the rigid-only numpy simulator


def _old_module(rev: str = OLD_REV, tag: str = "old"):
    """The simulator at git revision ``rev`` (``git show rev:hinfopt/simulation.py``, with that
    revision's ``simkernel.py`` when it has one) as temporary modules, or None outside a checkout."""
    import importlib.util
    import pathlib
    import subprocess
    import sys
    import tempfile
    root = pathlib.Path(__file__).resolve().parents[2]

    def show(name):
        try:
            return subprocess.run(["git", "show", f"{rev}:hinfopt/{name}.py"], cwd=root, check=True,
                                  capture_output=True, text=True).stdout
        except (OSError, subprocess.CalledProcessError):
            return None

    def load(name, src):
        path = pathlib.Path(tempfile.mkdtemp()) / f"_{tag}_{name}.py"
        path.write_text(src)
        spec = importlib.util.spec_from_file_location(f"hinfopt._{tag}_{name}", path,
                                                      submodule_search_locations=None)
        mod = importlib.util.module_from_spec(spec)
        mod.__package__ = "hinfopt"
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
        return mod

    src = show("simulation")
    if src is None:
        return None
    kernel = show("simkernel")
    if kernel is not None:
        load("simkernel", kernel)
        src = src.replace("from . import simkernel as _k", f"from . import _{tag}_simkernel as _k")
    return load("simulation", src)


def main() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from hinfopt.problems import load_problem
    from hinfopt.simulation import build_loop, monte_carlo, run_loop

    p = load_problem("index_table")
    design = p.design()
    nb_ref = _numba_reference()
    old = _old_module()
    before = _old_module("HEAD", "head")
    rows = []
    for ref_name in ("trajectory", "step"):
        ref = p.reference(ref_name)
        t = np.arange(int(round(ref.duration / p.Ts)) + 1) * p.Ts
        r = ref(t)
        loop = build_loop(p, design)
        kT, iT, Fc, Fs, vs, Phi, Gam = _rigid_constants(loop)
        args = (r, p.Ts, kT, iT, Fc, Fs, vs, Phi, Gam, loop.Ak, loop.Bk[:, 0], loop.Ck[0], loop.Dk[0, 0],
                float(loop.mechanism.saturation[0]), float(loop.mechanism.quantization[0]), 64)
        nb_ref(*args)
        tight = solve_ivp_loop(loop, r, rtol=1e-12, atol=1e-16)
        t_ivp = _time(lambda: solve_ivp_loop(loop, r), 1)
        t_py = _time(lambda: expm_rk4_loop(*args), 1)
        if old is not None:
            old_loop = old.build_loop(p, design)
            t_old = _time(lambda: old.run_loop(old_loop, r), 5)
        else:
            t_old = math.nan
        if before is not None:
            b_loop = before.build_loop(p, design)
            before.run_loop(b_loop, r)
            t_before = _time(lambda: before.run_loop(b_loop, r), 15)
        else:
            t_before = math.nan
        t_ours = _time(lambda: run_loop(loop, r), 15)
        t_nb = _time(lambda: nb_ref(*args), 15)
        err_nb = np.max(np.abs(nb_ref(*args) - tight))
        err_ours = np.max(np.abs(run_loop(loop, r)["theta"] - tight))
        rows.append((f"H-inf {ref_name} ({len(t)} samples)", t_ivp, t_py, t_nb, t_old, t_before, t_ours, err_nb,
                     err_ours))
    print("single run, index_table (best of repeats; errors: max |θ − θ_ref|, θ_ref = solve_ivp DOP853 rtol 1e-12)")
    print(f"{'run':30s} {'solve_ivp':>10s} {'expm+RK4 py':>12s} {'numba ref':>10s} {'previous':>10s} "
          f"{'before':>10s} {'hinfopt':>10s} {'before/numba':>13s} {'hinfopt/numba':>14s} {'before/hinfopt':>15s} "
          f"{'err numba':>10s} {'err hinfopt':>11s}")
    for name, a, b, c, d, bf, e, en, eo in rows:
        print(f"{name:30s} {a * 1e3:8.1f}ms {b * 1e3:10.2f}ms {c * 1e3:8.3f}ms {d * 1e3:8.3f}ms {bf * 1e3:8.3f}ms "
              f"{e * 1e3:8.3f}ms {bf / c:12.2f}x {e / c:13.2f}x {bf / e:14.2f}x {en:10.1e} {eo:11.1e}")

    # cost as the plant order grows
    from hinfopt.simulation import simulate_mechanism
    print("\ncost of one run vs plant order (1501 samples, step, stick-slip; ratio to the rigid servo)")
    base = None
    for label, (mech, ctrl, r) in order_cases().items():
        tt = _time(lambda: simulate_mechanism(mech, ctrl, r, 0.002), 5)
        base = tt if base is None else base
        print(f"{label:34s} {tt * 1e3:8.3f} ms  {tt / base:6.2f}x")

    n_runs = 1000
    print(f"\nMonte Carlo, {n_runs} trajectory runs (4 scenarios x friction 0.5..2); baseline: previous release")
    t_old_mc = math.nan
    if old is not None:
        t0 = time.perf_counter()
        old.monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1)
        t_old_mc = time.perf_counter() - t0
    t_before_mc = math.nan
    if before is not None:
        before.monte_carlo(p, design, n_runs=8, reference="trajectory", seed=1)
        t_before_mc = _time(lambda: before.monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1), 3)
    monte_carlo(p, design, n_runs=8, reference="trajectory", seed=1)
    t_ser = _time(lambda: monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1), 3)
    print(f"{'previous, one numpy batch':40s} {t_old_mc:7.3f} s")
    print(f"{'before (HEAD), serial':40s} {t_before_mc:7.3f} s")
    print(f"{'hinfopt serial':40s} {t_ser:7.3f} s   previous/hinfopt {t_old_mc / t_ser:6.1f}x   "
          f"before/hinfopt {t_before_mc / t_ser:6.2f}x")
    with ProcessPoolExecutor(2) as ex:
        monte_carlo(p, design, n_runs=8, reference="trajectory", seed=1, executor=ex)   # warm the workers
        for chunk in (None, 50, 250, 500):
            t_par = _time(lambda: monte_carlo(p, design, n_runs=n_runs, reference="trajectory", seed=1,
                                              executor=ex, chunk_size=chunk), 3)
            label = f"hinfopt ProcessPoolExecutor(2), chunk {chunk or 'default'}"
            print(f"{label:40s} {t_par:7.3f} s   serial/pool {t_ser / t_par:6.2f}x")

    # one evaluation: the exact runs of [tuning] (scenarios x references) and the sampled-loop checks
    from hinfopt.evaluation import evaluate
    evaluate(p, design)
    t_eval = _time(lambda: evaluate(p, design), 20)
    print(f"\n{'evaluate(index_table, design), serial':40s} {t_eval * 1e3:7.2f} ms (best of 20)")

    # memory of a long serial Monte Carlo: chunks of DEFAULT_CHUNK runs, metrics only are kept
    import tracemalloc
    print("\nserial Monte Carlo peak memory (tracemalloc), trajectory runs")
    for n in (1000, 4000):
        tracemalloc.start()
        monte_carlo(p, design, n_runs=n, reference="trajectory", seed=2)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(f"{n:6d} runs: peak {peak / 1e6:7.2f} MB")


if __name__ == "__main__":
    main()
