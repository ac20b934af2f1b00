"""Exact simulation of the sampled-data servo loop under friction, saturation and quantization.

The loop (Choi & Kim (1996) Fig. 1 and sec. 5; DESIGN.md "Friction and the servo model")::

    r_k ──►(+)── e_k ──► K_d ── u_k ──► sat ──► [delay] ──► ZOH ──► servo ──► θ(t)
            ▲ −                                                       │
            └──────────── y_k = q·round(θ(kTs)/q) ◄── encoder ◄───────┘

Servo between samples, with the held, saturated voltage ``v`` (V):

.. math::

    T\\,\\dot\\omega + \\omega = k\\,(v - f - s(\\theta)),\\qquad \\dot\\theta = \\omega,
    \\qquad s(\\theta) = s_0 + s_1 \\theta \\ \\text{(opposing spring)} .

**How it is integrated (exactly).** For the static friction models
(:mod:`hinfopt.friction`) the servo is *linear* between friction events
while it slides at ``|ω| ≥ v_zone`` (friction ``d F_c + b ω``, direction
``d = sgn ω``), so the state is advanced by the closed-form matrix
exponential of the 2×2 system (no time step at all). Events are located by
a safeguarded root find on the closed-form velocity inside the interval:
the velocity reaching zero (then the stick test ``|v - s(θ)| ≤ F_s``
decides between sticking and reversing) and, for the Stribeck model, the
velocity entering the Stribeck zone ``|ω| < 6.3 v_s``, inside which the
(nonlinear) sliding law is integrated by RK4 with steps limited to a
fraction ``1/stribeck_steps`` of the zone per step and the zero crossing
located on the RK4 step. Sticking is exact: while stuck, ``θ`` and ``v``
are constant over the interval, so the stick test at its start decides it.
LuGre friction (no stick state, stiff bristles) is integrated with the
L-stable, second-order Rosenbrock method ROS2, ``lugre_substeps`` per sample.

**How it is made fast.** While the table is stuck, θ and the measurement are
constant, so the controller is a known linear recursion: blocks of up to 32
samples are advanced at once (precomputed powers of the controller matrix)
up to the first sample that breaks away or saturates. Between events the
per-sample work is a few scalar closed-form expressions. :func:`run_batch`
(used by :func:`monte_carlo`) advances many runs together with numpy and
sends only the runs with an event in the current interval through the same
per-run event code.

All returned controllers and accepted controllers are for negative feedback,
``u = K e`` with ``e = r - y`` (see :mod:`hinfopt.synthesis`).
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Mapping, Sequence

import control
import numpy as np

from .discrete import discretize
from .friction import LuGre
from .pid import PID
from .problems import FrozenMap, Problem
from .synthesis import NcfDesign

__all__ = ["simulate", "SimResult", "ServoLoop", "build_loop", "run_loop", "run_batch", "monte_carlo",
           "MonteCarloResult", "metrics_table", "compute_metrics", "replace_friction", "METRIC_NAMES"]

METRIC_NAMES = ("steady_state_error", "max_abs_error", "settling_time", "overshoot",
                "limit_cycle_amplitude", "saturated_fraction", "stick_slip_events")
ANTI_WINDUP_LTI = ("none", "hanus")

# The "final part" of a run for the steady-state metrics: its last quarter.
FINAL_FRACTION = 0.25
# Settling band when the problem has no [specs].settling_band (rad).
DEFAULT_SETTLING_BAND = 1e-3


# ---------------------------------------------------------------- the loop data
@dataclass(frozen=True)
class ServoLoop:
    """Everything one run needs, as plain numbers (picklable, no python-control objects).

    ``Ad, Bd, Cd, Dd`` is the discrete controller (tuples); ``aw`` its anti-windup
    (``"none"``, ``"hanus"``, ``"clamping"``, ``"back_calculation"``; the last two
    act on state 0, the PID integrator, with gain ``aw_gain = Ts/(ki T_t)``).
    """

    k: float
    T: float
    friction: object
    spring0: float
    spring1: float
    Ts: float
    saturation: float
    quantization: float
    delay: bool
    Ad: tuple
    Bd: tuple
    Cd: tuple
    Dd: float
    aw: str = "none"
    aw_gain: float = 0.0
    stribeck_steps: int = 16
    lugre_substeps: int = 64


def _lti_matrices(K: control.StateSpace):
    A, B, C, D = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    if B.shape[1] != 1 or C.shape[0] != 1:
        raise ValueError(f"controller must be SISO (1 input, 1 output), got {C.shape[0]}x{B.shape[1]}")
    return (tuple(map(tuple, A)), tuple(B[:, 0]), tuple(C[0]), float(D[0, 0]))


def build_loop(problem: Problem, controller=None, *, scenario: str = "nominal",
               anti_windup: str = "none", friction_scale: float = 1.0,
               stribeck_steps: int = 16, lugre_substeps: int = 64) -> ServoLoop:
    """The :class:`ServoLoop` of a problem, scenario and controller (see :func:`simulate`)."""
    sc = problem.scenario(scenario)
    Ts = problem.Ts
    aw, aw_gain = "none", 0.0
    if controller is None:
        controller = problem.design()
    if isinstance(controller, PID):
        if anti_windup != "none":
            raise ValueError(f"anti_windup={anti_windup!r} applies to LTI controllers; a PID carries its own "
                             f"(PID.anti_windup={controller.anti_windup!r})")
        Kd = controller.discrete(Ts)
        aw = controller.anti_windup
        if aw == "back_calculation":
            aw_gain = Ts / (controller.ki * controller.effective_tracking_time)
    else:
        if anti_windup not in ANTI_WINDUP_LTI:
            raise ValueError(f"anti_windup={anti_windup!r} is not allowed; use one of {ANTI_WINDUP_LTI}")
        K = controller.K if isinstance(controller, NcfDesign) else controller
        if not isinstance(K, (control.StateSpace, control.TransferFunction)):
            raise TypeError(f"controller={controller!r} must be an NcfDesign, a PID, or a python-control "
                            "StateSpace/TransferFunction (continuous, or discrete with dt = Ts)")
        if K.dt in (0, None):
            Kd = discretize(K, Ts, method=problem.sampling.method)
        elif K.dt is True or not math.isclose(float(K.dt), Ts, rel_tol=1e-9):
            raise ValueError(f"controller dt={K.dt!r} does not match the problem's Ts={Ts}; "
                             "give a continuous controller or one discretized at Ts")
        else:
            Kd = control.ss(K)
        aw = anti_windup
        if aw == "hanus" and abs(float(np.asarray(Kd.D)[0, 0])) == 0.0:
            raise ValueError("anti_windup='hanus' needs a controller with D != 0 (it inverts D)")
    Ad, Bd, Cd, Dd = _lti_matrices(control.ss(Kd))
    if isinstance(friction_scale, bool) or not (isinstance(friction_scale, (int, float))
                                                and math.isfinite(friction_scale) and friction_scale >= 0):
        raise ValueError(f"friction_scale={friction_scale!r} must be a real number >= 0")
    for name, val in (("stribeck_steps", stribeck_steps), ("lugre_substeps", lugre_substeps)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise ValueError(f"{name}={val!r} must be an integer >= 1")
    fr = problem.friction.scaled(sc.friction_scale * friction_scale)
    return ServoLoop(k=problem.plant_params.gain * sc.gain_scale,
                     T=problem.plant_params.time_constant * sc.time_constant_scale,
                     friction=fr, spring0=sc.spring_torque_start, spring1=sc.spring_rate, Ts=Ts,
                     saturation=problem.actuator.saturation, quantization=problem.sensor.quantization,
                     delay=problem.sampling.computation_delay, Ad=Ad, Bd=Bd, Cd=Cd, Dd=Dd,
                     aw=aw, aw_gain=aw_gain, stribeck_steps=stribeck_steps, lugre_substeps=lugre_substeps)


# ------------------------------------------------------- closed-form servo pieces
def _slide(th0, w0, t, al, be, ga):
    """State after ``t`` s of linear sliding: ``ω' = al - be ω - ga θ``, ``θ' = ω``."""
    if ga == 0.0:
        wss = al / be
        ex = math.exp(-be * t)
        return th0 + wss * t + (w0 - wss) * (1.0 - ex) / be, wss + (w0 - wss) * ex
    x = th0 - al / ga
    h = 0.5 * be
    eta2 = h * h - ga
    if eta2 > 0.0:  # two real eigenvalues l1 = -h + eta (small, computed stably), l2 = -h - eta
        eta = math.sqrt(eta2)
        e1, e2 = math.exp(-ga / (h + eta) * t), math.exp((-h - eta) * t)
        c, s = 0.5 * (e1 + e2), (0.5 * (e1 - e2) / eta if eta * t > 1e-7 else t * math.exp(-h * t))
    else:
        eta = math.sqrt(-eta2)
        em = math.exp(-h * t)
        c, s = em * math.cos(eta * t), (em * math.sin(eta * t) / eta if eta > 0 else em * t)
    return al / ga + c * x + s * (w0 + h * x), c * w0 + s * (-ga * x - h * w0)


def _root(f, a, b, fa, fb):
    """Root of ``f`` in ``[a, b]`` with ``fa > 0 >= fb`` (Illinois regula falsi, bisection-safe)."""
    side = 0
    for _ in range(100):
        if b - a <= 4e-16 * max(1.0, abs(b)):
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not a < c < b:
            c = 0.5 * (a + b)
        fc = f(c)
        if fc == 0.0:
            return c
        if fc > 0.0:
            a, fa = c, fc
            fb = fb * 0.5 if side == 1 else fb
            side = 1
        else:
            b, fb = c, fc
            fa = fa * 0.5 if side == -1 else fa
            side = -1
    return b


def _slide_event(th0, w0, h, al, be, ga, d, level):
    """First time in (0, h] at which ``d ω`` falls below ``level`` while sliding, or None."""
    def g(t):
        return d * _slide(th0, w0, t, al, be, ga)[1] - level

    def dg(t):
        th, w = _slide(th0, w0, t, al, be, ga)
        return d * (al - be * w - ga * th)

    eta2 = 0.25 * be * be - ga
    # pieces on which ω' has at most one zero: the whole interval, unless oscillatory
    n = 1 if eta2 >= 0 else max(1, math.ceil(h * math.sqrt(-eta2) / (0.5 * math.pi)))
    a = 0.0
    for i in range(1, n + 1):
        b = h * i / n
        pts = [a, b]
        da, db = dg(a), dg(b)
        if (da > 0) != (db > 0):  # an extremum inside: split there (then g is monotone per piece)
            pts.insert(1, _root(lambda t: dg(t) if da > 0 else -dg(t), a, b, abs(da), -abs(db)))
        for lo, hi in zip(pts[:-1], pts[1:]):
            glo, ghi = g(lo), g(hi)
            if ghi < 0.0:
                if glo <= 0.0:
                    return lo
                return _root(g, lo, hi, glo, ghi)
        a = b
    return None


def _servo_constants(loop: ServoLoop) -> tuple:
    """Per-run constants of the static-friction servo, in the order :func:`_advance` unpacks."""
    fr = loop.friction
    k, T = loop.k, loop.T
    return (k / T, 1.0 / T, (1.0 + k * fr.viscous) / T, k * loop.spring1 / T, fr.coulomb, fr.static,
            fr.static - fr.coulomb, fr.viscous, fr.stribeck_zone, getattr(fr, "stribeck_velocity", 1.0),
            loop.spring0, loop.spring1, loop.stribeck_steps, T / loop.stribeck_steps,
            (k / T, 1.0 / T, fr.coulomb, fr.static - fr.coulomb, fr.viscous,
             getattr(fr, "stribeck_velocity", 1.0), loop.spring0, loop.spring1))


def _hanus(loop: ServoLoop):
    """Self-conditioned (Hanus) controller ``(A - B C / D, B / D)``."""
    idx = range(len(loop.Bd))
    Ad, Bd, Cd, Dd = loop.Ad, loop.Bd, loop.Cd, loop.Dd
    return (tuple(tuple(Ad[i][j] - Bd[i] * Cd[j] / Dd for j in idx) for i in idx),
            tuple(Bd[i] / Dd for i in idx))


def _zone_acc(th, w, v, d, sv):
    """ω' with the full Stribeck law while sliding in direction ``d``."""
    kT, iT, Fc, dF, b, vs, s0, s1 = sv[14]
    return kT * (v - d * (Fc + dF * math.exp(-(w / vs) ** 2)) - b * w - s0 - s1 * th) - w * iT


def _rk4(th, w, v, d, hs, sv):
    """One classical RK4 step of the Stribeck sliding law (stages written out for speed)."""
    kT, iT, Fc, dF, b, vs, s0, s1 = sv[14]
    exp = math.exp
    base = v - d * Fc - s0
    ddF, ivs = d * dF, 1.0 / vs
    a1 = kT * (base - ddF * exp(-(w * ivs) ** 2) - b * w - s1 * th) - w * iT
    w2 = w + 0.5 * hs * a1
    a2 = kT * (base - ddF * exp(-(w2 * ivs) ** 2) - b * w2 - s1 * (th + 0.5 * hs * w)) - w2 * iT
    w3 = w + 0.5 * hs * a2
    a3 = kT * (base - ddF * exp(-(w3 * ivs) ** 2) - b * w3 - s1 * (th + 0.5 * hs * w2)) - w3 * iT
    w4 = w + hs * a3
    a4 = kT * (base - ddF * exp(-(w4 * ivs) ** 2) - b * w4 - s1 * (th + hs * w3)) - w4 * iT
    return (th + hs / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4),
            w + hs / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


def _after_stop(net: float, Fs: float) -> int:
    """Direction of motion once the velocity is zero: 0 (stuck) while the net drive
    ``|net| <= F_s`` (Karnopp), else its sign."""
    return 0 if abs(net) <= Fs else (1 if net > 0 else -1)


def _advance(th, w, d, v, rem, sv):
    """Advance the servo by ``rem`` s with held voltage ``v``, resolving every stick/slip event.

    ``d`` is 0 when stuck, else the sliding direction. Returns ``(θ, ω, d, breakaways)``.
    """
    kT, _, be, ga, Fc, Fs, _, _, zone, _, s0, s1, zsteps, hmax_zone, _ = sv
    nb = 0
    while rem > 0.0:
        if d == 0:  # stuck: the stick test decides the whole rest of the interval
            d = _after_stop(v - s0 - s1 * th, Fs)
            if d == 0:
                break
            nb += 1
        if abs(w) >= zone:
            # linear sliding (closed form) until the zone / zero crossing or the end
            al = kT * (v - d * Fc - s0)
            th1, w1 = _slide(th, w, rem, al, be, ga)
            # no event if ω ends outside the zone and is monotone: always without a spring (ga = 0);
            # with one, when real eigenvalues and ω' of one sign at both ends (ω' has <= 1 zero)
            if d * w1 >= zone and (ga == 0.0 or (0.25 * be * be > ga and
                                                 (al - be * w - ga * th) * (al - be * w1 - ga * th1) > 0.0)):
                th, w = th1, w1
                break
            if ga == 0.0:  # monotone ω: the crossing time is closed form
                wss = al / be
                t_ev = max(0.0, min(rem, -math.log((d * zone - wss) / (w - wss)) / be))
            else:
                t_ev = _slide_event(th, w, rem, al, be, ga, d, zone)
                if t_ev is None:
                    th, w = th1, w1
                    break
            th, w = _slide(th, w, t_ev, al, be, ga)
            rem -= t_ev
            if zone == 0.0:  # velocity reached zero: stick or reverse
                w = 0.0
                d = _after_stop(v - s0 - s1 * th, Fs)
                if d == 0:
                    break
                nb += 1
            else:
                w = d * zone * (1.0 - 1e-15)
            continue
        # Stribeck zone: RK4 on the nonlinear sliding law
        acc = _zone_acc(th, w, v, d, sv)
        hs = min(rem, hmax_zone, zone / (zsteps * abs(acc)) if acc != 0.0 else rem)
        th1, w1 = _rk4(th, w, v, d, hs, sv)
        if d * w1 < 0.0:  # velocity crossed zero inside the RK4 step: locate it
            # crossing time from the cubic Hermite interpolant of ω on the step (O(hs^4), as RK4)
            a0, a1 = acc, _zone_acc(th1, w1, v, d, sv)
            p0, p1, m0, m1 = d * w, d * w1, d * a0 * hs, d * a1 * hs

            def herm(tau):
                x = tau / hs
                return ((2 * x**3 - 3 * x**2 + 1) * p0 + (x**3 - 2 * x**2 + x) * m0
                        + (-2 * x**3 + 3 * x**2) * p1 + (x**3 - x**2) * m1)
            ts = _root(herm, 0.0, hs, max(p0, 1e-300), p1)
            th, _ = _rk4(th, w, v, d, ts, sv)
            w = 0.0
            rem -= ts
            d = _after_stop(v - s0 - s1 * th, Fs)
            if d == 0:
                break
            nb += 1
            continue
        th, w = th1, w1
        rem -= hs
    return th, w, d, nb


# ------------------------------------------------------------------ one run
def run_loop(loop: ServoLoop, r: np.ndarray):
    """Simulate ``loop`` for the reference samples ``r`` (rad, at ``k Ts``).

    Returns a dict of sample arrays ``theta, omega, y, u, u_applied`` and the
    count ``stick_slip_events`` per sample (breakaways).
    """
    if isinstance(loop.friction, LuGre):
        return _run_lugre(loop, r)
    sv = _servo_constants(loop)
    Fs, s0, s1 = loop.friction.static, loop.spring0, loop.spring1
    Ts, umax, q = loop.Ts, loop.saturation, loop.quantization
    Ad, Bd, Cd, Dd = loop.Ad, loop.Bd, loop.Cd, loop.Dd
    n = len(Bd)
    aw, aw_gain = loop.aw, loop.aw_gain
    if aw == "hanus":
        Ah, Bh = _hanus(loop)

    N = len(r)
    th_out, w_out, y_out = np.empty(N), np.empty(N), np.empty(N)
    u_out, ua_out, ev_out = np.empty(N), np.empty(N), np.zeros(N, dtype=np.int64)
    x = [0.0] * n
    th, w, d = 0.0, 0.0, 0      # d = 0: stuck; +-1: sliding direction
    u_prev = 0.0
    Sx, Se = _stuck_blocks(loop.Ad, loop.Bd)
    Cv = np.asarray(Cd)
    kk = 0
    while kk < N:
        y = q * math.floor(th / q + 0.5) if q > 0 else th
        if d == 0 and kk + 2 < N:
            # Stuck: theta and y are constant, so the controller is linear in the known
            # errors; advance a block of samples at once up to the first breakaway or
            # saturation (after which the per-sample path takes over).
            h = min(_FF_BLOCK, N - 1 - kk)
            ev = r[kk:kk + h] - y
            X = Sx[:h + 1] @ np.asarray(x) + Se[:h + 1, :, :h] @ ev
            U = X[:h] @ Cv + Dd * ev
            V = np.concatenate(([u_prev], U[:-1])) if loop.delay else U
            ok = (np.abs(U) <= umax) & (np.abs(V - s0 - s1 * th) <= Fs)
            j = h if ok.all() else int(np.argmin(ok))
            if j > 0:
                th_out[kk:kk + j] = th
                w_out[kk:kk + j] = 0.0
                y_out[kk:kk + j] = y
                u_out[kk:kk + j] = U[:j]
                ua_out[kk:kk + j] = V[:j]
                x = X[j].tolist()
                if loop.delay:
                    u_prev = float(U[j - 1])
                kk += j
                continue
        th_out[kk], w_out[kk] = th, w
        e = r[kk] - y
        u = Dd * e + (Cd[0] * x[0] + Cd[1] * x[1] if n == 2 else sum(c * xj for c, xj in zip(Cd, x)))
        us = umax if u > umax else (-umax if u < -umax else u)
        if loop.delay:
            v, u_prev = u_prev, us
        else:
            v = us
        y_out[kk], u_out[kk], ua_out[kk] = y, u, v
        # controller update (with anti-windup)
        if aw == "hanus":
            x = _affine(Ah, x, Bh, us, n)
        else:
            xn = _affine(Ad, x, Bd, e, n)
            if aw == "clamping" and us != u and (e > 0) == (u > 0):
                xn[0] = x[0]
            elif aw == "back_calculation":
                xn[0] += aw_gain * (us - u)
            x = xn
        if kk == N - 1:
            break
        # servo over one sample interval with the held voltage v
        th, w, d, nb = _advance(th, w, d, v, Ts, sv)
        ev_out[kk] = nb
        kk += 1
    return {"theta": th_out, "omega": w_out, "y": y_out, "u": u_out, "u_applied": ua_out,
            "stick_slip_events": ev_out}


def _slide_batch(th0, w0, t, al, be, ga):
    """Vectorized :func:`_slide` (same closed form, branches by ``np.where``)."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        wss = al / be
        ex = np.exp(-be * t)
        th_a = th0 + wss * t + (w0 - wss) * (1.0 - ex) / be
        w_a = wss + (w0 - wss) * ex
        spring = ga != 0.0
        gs = np.where(spring, ga, 1.0)
        x = th0 - al / gs
        h = 0.5 * be
        eta2 = h * h - gs
        real = eta2 > 0.0
        eta = np.sqrt(np.abs(eta2))
        e1, e2 = np.exp(-gs / (h + eta) * t), np.exp((-h - eta) * t)
        em = np.exp(-h * t)
        small = eta * t <= 1e-7
        c = np.where(real, 0.5 * (e1 + e2), em * np.cos(eta * t))
        s = np.where(small, t * em, np.where(real, 0.5 * (e1 - e2) / eta, em * np.sin(eta * t) / eta))
        th_b = al / gs + c * x + s * (w0 + h * x)
        w_b = c * w0 + s * (-gs * x - h * w0)
    return np.where(spring, th_b, th_a), np.where(spring, w_b, w_a)


def run_batch(loops: Sequence[ServoLoop], r: np.ndarray):
    """Simulate many loops that share the controller and rig, advancing all together.

    The loops may differ in the plant (``k``, ``T``), spring and static
    friction. Per sample, the controller of every run is updated as one array
    operation; the servo of every run that stays stuck, or slides without an
    event in the interval (closed form, monotone velocity), is advanced as one
    array operation; the few runs with an event in the interval go through the
    same exact per-run event code as :func:`run_loop`. LuGre loops fall back to
    :func:`run_loop` one by one.

    Returns the dict of :func:`run_loop` with arrays of shape ``(len(loops), len(r))``.
    """
    loops = list(loops)
    first = loops[0]
    same = ("Ts", "saturation", "quantization", "delay", "Ad", "Bd", "Cd", "Dd", "aw", "aw_gain")
    for lp in loops:
        bad = [f for f in same if getattr(lp, f) != getattr(first, f)]
        if bad:
            raise ValueError(f"run_batch: loops differ in {bad}; batch only loops with one controller and rig")
    if any(isinstance(lp.friction, LuGre) for lp in loops):
        runs = [run_loop(lp, r) for lp in loops]
        return {key: np.array([run[key] for run in runs]) for key in runs[0]}
    R, N = len(loops), len(r)
    sv = [_servo_constants(lp) for lp in loops]
    cols = np.array([c[:14] for c in sv], float).T  # the scalar constants of _servo_constants
    kT, iT, be, ga, Fc, Fs, dF, b, zone, vs, s0, s1, zsteps, hmax = cols
    zc = np.array([c[14] for c in sv], float).T
    A, B, C, D = (np.asarray(first.Ad, float), np.asarray(first.Bd, float),
                  np.asarray(first.Cd, float), float(first.Dd))
    if first.aw == "hanus":
        Ah, Bh = (np.asarray(M, float) for M in _hanus(first))
    Ts, umax, q = first.Ts, first.saturation, first.quantization
    out = {key: np.empty((R, N)) for key in ("theta", "omega", "y", "u", "u_applied")}
    out["stick_slip_events"] = np.zeros((R, N), dtype=np.int64)
    X = np.zeros((R, len(B)))
    th, w, d = np.zeros(R), np.zeros(R), np.zeros(R)
    u_prev = np.zeros(R)
    for kk in range(N):
        y = q * np.floor(th / q + 0.5) if q > 0 else th.copy()
        e = r[kk] - y
        u = X @ C + D * e
        us = np.clip(u, -umax, umax)
        if first.delay:
            v, u_prev = u_prev, us
        else:
            v = us
        out["theta"][:, kk], out["omega"][:, kk], out["y"][:, kk] = th, w, y
        out["u"][:, kk], out["u_applied"][:, kk] = u, v
        if first.aw == "hanus":
            X = X @ Ah.T + np.outer(us, Bh)
        else:
            Xn = X @ A.T + np.outer(e, B)
            if first.aw == "clamping":
                hold = (us != u) & ((e > 0) == (u > 0))
                Xn[hold, 0] = X[hold, 0]
            elif first.aw == "back_calculation":
                Xn[:, 0] += first.aw_gain * (us - u)
            X = Xn
        if kk == N - 1:
            break
        stay = (d == 0) & (np.abs(v - s0 - s1 * th) <= Fs)
        al = kT * (v - d * Fc - s0)
        th1, w1 = _slide_batch(th, w, Ts, al, be, ga)
        acc0, acc1 = al - be * w - ga * th, al - be * w1 - ga * th1
        smooth = (d != 0) & (d * w >= zone) & (d * w1 >= zone) & (
            (ga == 0.0) | ((0.25 * be * be > ga) & (acc0 * acc1 > 0.0)))
        th = np.where(smooth, th1, th)
        w = np.where(smooth, w1, w)
        rest = np.nonzero(~(stay | smooth))[0]
        rem = np.full(R, Ts)
        inzone = rest[(d[rest] != 0) & (np.abs(w[rest]) < zone[rest])]
        scalar = [rest[~np.isin(rest, inzone)]]
        # Stribeck zone, vectorized: the same RK4 substeps as _advance, for every run in the zone;
        # a run whose substep would cross zero is handed to _advance from before that substep, a run
        # leaving the zone after it (the rest of its interval is closed form, cheap in _advance).
        while inzone.size:
            i = inzone
            acc = (kT[i] * (v[i] - d[i] * (Fc[i] + dF[i] * np.exp(-(w[i] / vs[i]) ** 2)) - b[i] * w[i]
                            - s0[i] - s1[i] * th[i]) - w[i] * iT[i])
            with np.errstate(divide="ignore"):
                hs = np.minimum(np.minimum(rem[i], hmax[i]),
                                np.where(acc != 0.0, zone[i] / (zsteps[i] * np.abs(acc)), rem[i]))
            t1, w1 = _rk4_batch(th[i], w[i], v[i], d[i], hs, zc[:, i])
            cross = d[i] * w1 < 0.0
            scalar.append(i[cross])
            ok = ~cross
            j = i[ok]
            th[j], w[j], rem[j] = t1[ok], w1[ok], rem[j] - hs[ok]
            leaving = np.abs(w[j]) >= zone[j]
            scalar.append(j[leaving & (rem[j] > 0.0)])
            inzone = j[~leaving & (rem[j] > 0.0)]
        for i in np.concatenate(scalar):
            th[i], w[i], di, nb = _advance(float(th[i]), float(w[i]), int(d[i]), float(v[i]), float(rem[i]), sv[i])
            d[i] = di
            out["stick_slip_events"][i, kk] = nb
    return out


def _rk4_batch(th, w, v, d, hs, zc):
    """Vectorized :func:`_rk4` (``zc`` rows: kT, 1/T, F_c, F_s - F_c, b, v_s, s0, s1)."""
    kT, iT, Fc, dF, b, vs, s0, s1 = zc
    base = v - d * Fc - s0
    ddF = d * dF

    def acc(t_, w_):
        return kT * (base - ddF * np.exp(-(w_ / vs) ** 2) - b * w_ - s1 * t_) - w_ * iT
    a1 = acc(th, w)
    w2 = w + 0.5 * hs * a1
    a2 = acc(th + 0.5 * hs * w, w2)
    w3 = w + 0.5 * hs * a2
    a3 = acc(th + 0.5 * hs * w2, w3)
    w4 = w + hs * a3
    a4 = acc(th + hs * w3, w4)
    return (th + hs / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4),
            w + hs / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))


def _affine(A, x, B, e, n):
    """``A x + B e`` on tuples/lists (unrolled for the common order 2)."""
    if n == 2:
        x0, x1 = x
        return [A[0][0] * x0 + A[0][1] * x1 + B[0] * e, A[1][0] * x0 + A[1][1] * x1 + B[1] * e]
    return [sum(a * xj for a, xj in zip(row, x)) + b * e for row, b in zip(A, B)]


_FF_BLOCK = 64  # samples advanced at once while stuck


@lru_cache(maxsize=64)
def _stuck_blocks(Ad: tuple, Bd: tuple):
    """``Sx[j] = A^j`` and ``Se[j][:, i] = A^(j-1-i) B`` (i < j), j = 0.._FF_BLOCK: the
    controller state after j samples is ``Sx[j] x + Se[j] e`` (cached per controller; read-only)."""
    A = np.asarray(Ad, float).reshape(len(Bd), len(Bd))
    B = np.asarray(Bd, float)
    n = len(B)
    Sx = np.empty((_FF_BLOCK + 1, n, n))
    Se = np.zeros((_FF_BLOCK + 1, n, _FF_BLOCK))
    Sx[0] = np.eye(n)
    for j in range(_FF_BLOCK):
        Sx[j + 1] = A @ Sx[j]
        Se[j + 1] = A @ Se[j]
        Se[j + 1, :, j] = B
    Sx.flags.writeable = Se.flags.writeable = False
    return Sx, Se


_ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)


def _run_lugre(loop: ServoLoop, r: np.ndarray):
    """LuGre loop: ROS2 Rosenbrock steps on (θ, ω, z), ``lugre_substeps`` per sample."""
    k, T = loop.k, loop.T
    fr = loop.friction
    Fc, dF, vs, b = fr.coulomb, fr.static - fr.coulomb, fr.stribeck_velocity, fr.viscous
    s0_, s1_ = fr.sigma0, fr.sigma1
    sp0, sp1 = loop.spring0, loop.spring1
    Ts, umax, q = loop.Ts, loop.saturation, loop.quantization
    Ad, Bd, Cd, Dd = (np.asarray(M, float) for M in (loop.Ad, loop.Bd, loop.Cd, loop.Dd))
    hs = Ts / loop.lugre_substeps
    N = len(r)
    out = {key: np.empty(N) for key in ("theta", "omega", "y", "u", "u_applied")}
    out["stick_slip_events"] = np.zeros(N, dtype=np.int64)
    x = np.zeros(len(Bd))
    X = np.zeros(3)  # theta, omega, z
    u_prev = 0.0
    I3 = np.eye(3)

    def lugre_rhs(X, v):
        """Right-hand side and Jacobian of (θ, ω, z), Canudas de Wit et al. (1995) eq. (2)-(5)."""
        th, w, z = X
        ex = math.exp(-(w / vs) ** 2)
        g = Fc + dF * ex
        aw_ = abs(w)
        zd = w - s0_ * aw_ * z / g
        f = s0_ * z + s1_ * zd + b * w
        F = np.array([w, (k * (v - f - sp0 - sp1 * th) - w) / T, zd])
        dg = -2.0 * w / vs**2 * dF * ex
        dzd_dw = 1.0 - s0_ * z * (math.copysign(1.0, w) * g - aw_ * dg) / g**2
        dzd_dz = -s0_ * aw_ / g
        df_dw = s1_ * dzd_dw + b
        df_dz = s0_ + s1_ * dzd_dz
        J = np.array([[0.0, 1.0, 0.0],
                      [-k * sp1 / T, (-k * df_dw - 1.0) / T, -k * df_dz / T],
                      [0.0, dzd_dw, dzd_dz]])
        return F, J

    for kk in range(N):
        th, w, z = X
        out["theta"][kk], out["omega"][kk] = th, w
        y = q * math.floor(th / q + 0.5) if q > 0 else th
        e = r[kk] - y
        u = float(Cd @ x) + float(Dd) * e
        us = min(max(u, -umax), umax)
        v = u_prev if loop.delay else us
        u_prev = us
        out["y"][kk], out["u"][kk], out["u_applied"][kk] = y, u, v
        if loop.aw == "hanus":
            x = (Ad - np.outer(Bd, Cd) / Dd) @ x + Bd / Dd * us
        else:
            x = Ad @ x + Bd * e
        if kk == N - 1:
            break
        for _ in range(loop.lugre_substeps):
            # ROS2 (Verwer et al., SIAM J. Sci. Comput. 20, 1999): 2-stage, order 2, L-stable
            F0, J = lugre_rhs(X, v)
            W = I3 - _ROS2_GAMMA * hs * J
            k1 = np.linalg.solve(W, F0)
            k2 = np.linalg.solve(W, lugre_rhs(X + hs * k1, v)[0] - 2.0 * k1)
            X = X + hs * (1.5 * k1 + 0.5 * k2)
    return out


# ------------------------------------------------------------------ metrics
def compute_metrics(t, r, theta, u, saturation, events, *, band: float) -> dict[str, float]:
    """The run metrics (see :func:`simulate`), on the true error ``e = r - θ``."""
    e = r - theta
    final = t >= t[-1] * (1.0 - FINAL_FRACTION)
    ef = e[final]
    outside = np.nonzero(np.abs(e) > band)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == len(e) - 1:
        settling = math.inf
    else:
        settling = float(t[outside[-1] + 1])
    r_end = r[-1]
    sgn = 1.0 if r_end >= 0 else -1.0
    return {
        "steady_state_error": float(abs(np.mean(ef))),
        "max_abs_error": float(np.max(np.abs(e))),
        "settling_time": settling,
        "overshoot": float(max(0.0, np.max(sgn * (theta - r_end))) / abs(r_end)) if r_end != 0 else 0.0,
        "limit_cycle_amplitude": float(0.5 * (np.max(ef) - np.min(ef))),
        "saturated_fraction": float(np.mean(np.abs(u) > saturation)),
        "stick_slip_events": float(np.sum(events[final])),
    }


@dataclass(frozen=True)
class SimResult:
    """One simulated run (samples at ``t_k = k Ts``).

    Attributes
    ----------
    t, r : ndarray
        Sample times (s) and reference (rad).
    y : ndarray
        Measured (quantized) angle, rad.
    theta, omega : ndarray
        True angle (rad) and velocity (rad/s).
    u : ndarray
        Controller output before saturation (V).
    u_applied : ndarray
        Voltage applied to the amplifier over the following interval (saturated, delayed).
    e : ndarray
        True tracking error ``r - θ`` (rad); the controller sees ``r - y``.
    metrics : Mapping[str, float]
        ``steady_state_error`` (|mean e| over the final quarter), ``max_abs_error``,
        ``settling_time`` (last entry into ``|e| <= band``, inf if never; ``band`` is the
        scenario's ``settling_band`` from ``problem.specs.limits(scenario)``, default 1e-3 rad),
        ``overshoot`` (beyond the final reference, fraction of it),
        ``limit_cycle_amplitude`` (half peak-to-peak of e over the final quarter),
        ``saturated_fraction`` (samples with ``|u| >`` saturation),
        ``stick_slip_events`` (breakaways in the final quarter: hunting).
    scenario, reference, controller : str
    """

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    u: np.ndarray
    u_applied: np.ndarray
    e: np.ndarray
    metrics: Mapping[str, float]
    scenario: str
    reference: str
    controller: str

    def __repr__(self) -> str:
        m = ", ".join(f"{k}={v:.4g}" for k, v in self.metrics.items())
        return (f"SimResult({self.controller} | {self.reference} | {self.scenario}: {len(self.t)} samples "
                f"to t={self.t[-1]:.3g} s; {m})")


def _label(controller) -> str:
    if controller is None or isinstance(controller, NcfDesign):
        return "H-inf"
    if isinstance(controller, PID):
        return "PID"
    return type(controller).__name__


def simulate(problem: Problem, controller=None, *, reference: str = "step", scenario: str = "nominal",
             duration: float | None = None, anti_windup: str = "none", friction_scale: float = 1.0,
             stribeck_steps: int = 16, lugre_substeps: int = 64) -> SimResult:
    """Simulate the sampled-data servo loop of ``problem`` exactly (see the module docstring).

    Parameters
    ----------
    problem : Problem
    controller : NcfDesign, PID, StateSpace or TransferFunction, optional
        Negative feedback, ``u = K e``. ``None`` = ``problem.design()``. A
        continuous LTI controller (and an ``NcfDesign``'s ``K``) is discretized
        by ``hinfopt.discretize(K, Ts, method=problem.sampling.method)``; a
        discrete one must have ``dt = Ts``.
    reference : str
        Name in ``problem.references``.
    scenario : str
        Name in ``problem.scenarios``.
    duration : float, optional
        Seconds; default the reference's duration.
    anti_windup : {"none", "hanus"}
        For LTI controllers: ``"hanus"`` runs the self-conditioned form
        ``x⁺ = (A - B D⁻¹ C) x + B D⁻¹ sat(u)`` (Hanus, Kinnaert & Henrotte,
        Automatica 1987; the paper's sec. 3 remark). A PID uses its own
        ``anti_windup`` field.
    friction_scale : float
        Extra factor on the scenario's friction levels (Monte Carlo).
    stribeck_steps, lugre_substeps : int
        Numerical resolution of the two non-closed-form parts (see module docstring).

    Returns
    -------
    SimResult

    Examples
    --------
    >>> from hinfopt.problems import load_problem
    >>> res = simulate(load_problem("index_table"), reference="step")
    >>> bool(res.metrics["steady_state_error"] < 0.008 / 48.9)   # inside the dead band F_s/|K(0)|
    True
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a hinfopt Problem (hinfopt.load_problem), got {type(problem).__name__}")
    ref = problem.reference(reference)
    problem.scenario(scenario)
    if duration is None:
        duration = ref.duration
    elif isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
            math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} must be a time > 0 in seconds (or None for the reference's)")
    loop = build_loop(problem, controller, scenario=scenario, anti_windup=anti_windup,
                      friction_scale=friction_scale, stribeck_steps=stribeck_steps,
                      lugre_substeps=lugre_substeps)
    N = int(round(duration / problem.Ts)) + 1
    t = np.arange(N) * problem.Ts
    r = ref(t)
    out = run_loop(loop, r)
    band = problem.specs.limits(scenario).get("settling_band", DEFAULT_SETTLING_BAND)
    metrics = compute_metrics(t, r, out["theta"], out["u"], loop.saturation, out["stick_slip_events"], band=band)
    return SimResult(t=t, r=r, y=out["y"], theta=out["theta"], omega=out["omega"], u=out["u"],
                     u_applied=out["u_applied"], e=r - out["theta"], metrics=FrozenMap(metrics),
                     scenario=scenario, reference=reference, controller=_label(controller))


# ------------------------------------------------------------- many runs
@dataclass(frozen=True)
class MonteCarloResult:
    """Metrics of a Monte-Carlo batch: one entry per run.

    Attributes
    ----------
    scenario : tuple[str, ...]
        Scenario of each run.
    friction_scale : ndarray
        Extra friction factor of each run (on top of the scenario's).
    metrics : Mapping[str, ndarray]
        Each of :data:`METRIC_NAMES`, one value per run.
    reference : str
    """

    scenario: tuple
    friction_scale: np.ndarray
    metrics: Mapping[str, np.ndarray]
    reference: str

    def __repr__(self) -> str:
        worst = ", ".join(f"max {k}={np.max(v):.3g}" for k, v in self.metrics.items())
        return f"MonteCarloResult({len(self.scenario)} runs of {self.reference!r}: {worst})"


def _run_chunk(loops: list, t: np.ndarray, r: np.ndarray, bands: list) -> list[dict]:
    """Plain picklable worker: simulate a batch of loops together, return each run's metrics."""
    res = run_batch(loops, r)
    return [compute_metrics(t, r, res["theta"][i], res["u"][i], loop.saturation, res["stick_slip_events"][i],
                            band=band) for i, (loop, band) in enumerate(zip(loops, bands))]


def monte_carlo(problem: Problem, controller=None, *, n_runs: int = 1000, scenarios: Sequence[str] | None = None,
                reference: str = "step", friction_scale_range: tuple[float, float] = (0.5, 2.0),
                seed: int = 0, executor: Executor | None = None, chunk_size: int | None = None) -> MonteCarloResult:
    """Monte Carlo over scenarios and friction levels on the exact simulator.

    Run ``i`` uses scenario ``scenarios[i % len(scenarios)]`` and an extra friction
    factor drawn log-uniformly from ``friction_scale_range`` by
    ``np.random.default_rng(seed)``.

    Parameters
    ----------
    problem : Problem
    controller : as in :func:`simulate`
    n_runs : int
    scenarios : sequence of str, optional
        Default: all of the problem's scenarios.
    reference : str
    friction_scale_range : (float, float)
        ``0 < low <= high``.
    seed : int
    executor : concurrent.futures.Executor, optional
        Chunks of ``chunk_size`` runs are submitted to it (plain picklable
        function :func:`_run_chunk`); ``None`` runs serially.
    chunk_size : int, optional
        Runs simulated together by :func:`run_batch` (larger is faster: the
        per-sample numpy overhead is shared). Default: all runs in one batch
        when serial, ``ceil(n_runs / 8)`` with an executor.

    Returns
    -------
    MonteCarloResult
    """
    if isinstance(n_runs, bool) or not isinstance(n_runs, int) or n_runs < 1:
        raise ValueError(f"n_runs={n_runs!r} must be an integer >= 1")
    if chunk_size is None:
        chunk_size = n_runs if executor is None else math.ceil(n_runs / 8)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size={chunk_size!r} must be an integer >= 1 (or None)")
    lo, hi = friction_scale_range
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"friction_scale_range={friction_scale_range!r} must be (low, high) with 0 < low <= high")
    names = tuple(problem.scenarios) if scenarios is None else tuple(scenarios)
    if not names:
        raise ValueError("scenarios=() is empty; give at least one scenario name")
    if controller is None:
        controller = problem.design()
    base = {s: build_loop(problem, controller, scenario=s) for s in names}
    rng = np.random.default_rng(seed)
    scales = np.exp(rng.uniform(math.log(lo), math.log(hi), n_runs))
    run_names = tuple(names[i % len(names)] for i in range(n_runs))
    nominal = problem.friction
    loops = [replace_friction(base[s], nominal.scaled(problem.scenario(s).friction_scale * f))
             for s, f in zip(run_names, scales)]
    ref = problem.reference(reference)
    t = np.arange(int(round(ref.duration / problem.Ts)) + 1) * problem.Ts
    r = ref(t)
    bands = {s: problem.specs.limits(s).get("settling_band", DEFAULT_SETTLING_BAND) for s in names}
    jobs = [(loops[i:i + chunk_size], [bands[s] for s in run_names[i:i + chunk_size]])
            for i in range(0, n_runs, chunk_size)]
    if executor is None:
        results = [_run_chunk(c, t, r, b) for c, b in jobs]
    else:
        futures = [executor.submit(_run_chunk, c, t, r, b) for c, b in jobs]
        results = [f.result() for f in futures]
    flat = [m for chunk in results for m in chunk]
    metrics = FrozenMap({k: np.array([m[k] for m in flat]) for k in METRIC_NAMES})
    return MonteCarloResult(scenario=run_names, friction_scale=scales, metrics=metrics, reference=reference)


def replace_friction(loop: ServoLoop, friction) -> ServoLoop:
    """``loop`` with another friction model (same controller, plant and rig)."""
    return replace(loop, friction=friction)


def metrics_table(problem: Problem, controllers: Mapping[str, object] | None = None, *,
                  references: Sequence[str] | None = None, scenarios: Sequence[str] | None = None,
                  metrics: Sequence[str] = ("max_abs_error", "steady_state_error", "settling_time",
                                            "overshoot", "limit_cycle_amplitude", "saturated_fraction")) -> str:
    """A plain-text table of simulated metrics, controllers side by side.

    Parameters
    ----------
    problem : Problem
    controllers : mapping label -> controller, optional
        Default ``{"H-inf": problem.design(), "PID": problem.pid}``.
    references, scenarios : sequences of names, optional
        Default: all of the problem's.
    metrics : sequence of metric names

    Returns
    -------
    str
        One row per (reference, scenario, metric), one column per controller.
    """
    if controllers is None:
        controllers = {"H-inf": problem.design(), "PID": problem.pid}
    refs = tuple(problem.references) if references is None else tuple(references)
    scens = tuple(problem.scenarios) if scenarios is None else tuple(scenarios)
    for m in metrics:
        if m not in METRIC_NAMES:
            raise ValueError(f"metric {m!r} is unknown; known: {METRIC_NAMES}")
    res = {(lab, ref, sc): simulate(problem, c, reference=ref, scenario=sc).metrics
           for lab, c in controllers.items() for ref in refs for sc in scens}
    labels = list(controllers)
    head = f"{'reference':<11s} {'scenario':<12s} {'metric':<22s}" + "".join(f" {lab:>12s}" for lab in labels)
    lines = [head, "-" * len(head)]
    for ref in refs:
        for sc in scens:
            for m in metrics:
                lines.append(f"{ref:<11s} {sc:<12s} {m:<22s}"
                             + "".join(f" {res[(lab, ref, sc)][m]:>12.4g}" for lab in labels))
    return "\n".join(lines)
