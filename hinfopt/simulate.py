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
LuGre friction (no stick state, stiff bristles) is integrated with an
L-stable linearly-implicit Euler step, ``lugre_substeps`` per sample.

All returned controllers and accepted controllers are for negative feedback,
``u = K e`` with ``e = r - y`` (see :mod:`hinfopt.synthesis`).
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Mapping, Sequence

import control
import numpy as np

from .discrete import discretize
from .friction import LuGre
from .pid import PID
from .problems import FrozenMap, Problem, ProblemError
from .synthesis import NcfDesign

__all__ = ["simulate", "SimResult", "ServoLoop", "build_loop", "run_loop", "monte_carlo",
           "MonteCarloResult", "metrics_table", "METRIC_NAMES"]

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
        if not a < c < b or (side and (c - a < 1e-3 * (b - a) or b - c < 1e-3 * (b - a))):
            c = 0.5 * (a + b)
        fc = f(c)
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


# ------------------------------------------------------------------ one run
def run_loop(loop: ServoLoop, r: np.ndarray):
    """Simulate ``loop`` for the reference samples ``r`` (rad, at ``k Ts``).

    Returns a dict of sample arrays ``theta, omega, y, u, u_applied`` and the
    count ``stick_slip_events`` per sample (breakaways).
    """
    if isinstance(loop.friction, LuGre):
        return _run_lugre(loop, r)
    k, T = loop.k, loop.T
    fr = loop.friction
    Fc, Fs, b = fr.coulomb, fr.static, fr.viscous
    zone = fr.stribeck_zone
    vs = getattr(fr, "stribeck_velocity", 1.0)
    dF = Fs - Fc
    s0, s1 = loop.spring0, loop.spring1
    Ts, umax, q = loop.Ts, loop.saturation, loop.quantization
    Ad, Bd, Cd, Dd = loop.Ad, loop.Bd, loop.Cd, loop.Dd
    n = len(Bd)
    idx = range(n)
    aw, aw_gain = loop.aw, loop.aw_gain
    if aw == "hanus":
        Ah = tuple(tuple(Ad[i][j] - Bd[i] * Cd[j] / Dd for j in idx) for i in idx)
        Bh = tuple(Bd[i] / Dd for i in idx)
    be = (1.0 + k * b) / T
    ga = k * s1 / T
    kT = k / T
    zsteps = loop.stribeck_steps
    hmax_zone = T / zsteps

    def zone_acc(th, w, v, d):
        return kT * (v - d * (Fc + dF * math.exp(-(w / vs) ** 2)) - b * w - s0 - s1 * th) - w / T

    def rk4(th, w, v, d, hs):
        a1 = zone_acc(th, w, v, d)
        w2 = w + 0.5 * hs * a1
        a2 = zone_acc(th + 0.5 * hs * w, w2, v, d)
        w3 = w + 0.5 * hs * a2
        a3 = zone_acc(th + 0.5 * hs * w2, w3, v, d)
        w4 = w + hs * a3
        a4 = zone_acc(th + hs * w3, w4, v, d)
        return (th + hs / 6.0 * (w + 2.0 * w2 + 2.0 * w3 + w4),
                w + hs / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))

    N = len(r)
    th_out, w_out, y_out = np.empty(N), np.empty(N), np.empty(N)
    u_out, ua_out, ev_out = np.empty(N), np.empty(N), np.zeros(N, dtype=np.int64)
    x = [0.0] * n
    th, w, d = 0.0, 0.0, 0      # d = 0: stuck; +-1: sliding direction
    u_prev = 0.0
    for kk in range(N):
        th_out[kk], w_out[kk] = th, w
        y = q * math.floor(th / q + 0.5) if q > 0 else th
        e = r[kk] - y
        u = Dd * e
        for j in idx:
            u += Cd[j] * x[j]
        us = umax if u > umax else (-umax if u < -umax else u)
        if loop.delay:
            v, u_prev = u_prev, us
        else:
            v = us
        y_out[kk], u_out[kk], ua_out[kk] = y, u, v
        # controller update (with anti-windup)
        if aw == "hanus":
            x = [sum(Ah[i][j] * x[j] for j in idx) + Bh[i] * us for i in idx]
        else:
            xn = [sum(Ad[i][j] * x[j] for j in idx) + Bd[i] * e for i in idx]
            if aw == "clamping" and us != u and (e > 0) == (u > 0):
                xn[0] = x[0]
            elif aw == "back_calculation":
                xn[0] += aw_gain * (us - u)
            x = xn
        if kk == N - 1:
            break
        # servo over one sample interval with the held voltage v
        rem = Ts
        while rem > 0.0:
            if d == 0:  # stuck: the stick test decides the whole rest of the interval
                net = v - s0 - s1 * th
                if abs(net) <= Fs:
                    break
                d = 1 if net > 0 else -1
                ev_out[kk] += 1
            if abs(w) >= zone:
                # linear sliding (closed form) until the zone / zero crossing or the end
                al = kT * (v - d * Fc - s0)
                t_ev = _slide_event(th, w, rem, al, be, ga, d, zone)
                if t_ev is None:
                    th, w = _slide(th, w, rem, al, be, ga)
                    break
                th, w = _slide(th, w, t_ev, al, be, ga)
                rem -= t_ev
                if zone == 0.0:  # velocity reached zero: stick or reverse
                    w = 0.0
                    net = v - s0 - s1 * th
                    if abs(net) <= Fs:
                        d = 0
                        break
                    d = 1 if net > 0 else -1
                    ev_out[kk] += 1
                else:
                    w = d * zone * (1.0 - 1e-15)
                continue
            # Stribeck zone: RK4 on the nonlinear sliding law
            acc = zone_acc(th, w, v, d)
            hs = min(rem, hmax_zone, zone / (zsteps * abs(acc)) if acc != 0.0 else rem)
            th1, w1 = rk4(th, w, v, d, hs)
            if d * w1 < 0.0:  # velocity crossed zero inside the RK4 step: locate it
                ts = _root(lambda tau: d * rk4(th, w, v, d, tau)[1], 0.0, hs, max(d * w, 1e-300), d * w1)
                th, _ = rk4(th, w, v, d, ts)
                w = 0.0
                rem -= ts
                net = v - s0 - s1 * th
                if abs(net) <= Fs:
                    d = 0
                    break
                d = 1 if net > 0 else -1
                ev_out[kk] += 1
                continue
            th, w = th1, w1
            rem -= hs
    return {"theta": th_out, "omega": w_out, "y": y_out, "u": u_out, "u_applied": ua_out,
            "stick_slip_events": ev_out}


def _run_lugre(loop: ServoLoop, r: np.ndarray):
    """LuGre loop: linearly-implicit Euler on (θ, ω, z), ``lugre_substeps`` per sample."""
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
            th, w, z = X
            g = Fc + dF * math.exp(-(w / vs) ** 2)
            aw_ = abs(w)
            zd = w - s0_ * aw_ * z / g
            f = s0_ * z + s1_ * zd + b * w
            F = np.array([w, (k * (v - f - sp0 - sp1 * th) - w) / T, zd])
            dg = -2.0 * w / vs**2 * dF * math.exp(-(w / vs) ** 2)
            dzd_dw = 1.0 - s0_ * z * (math.copysign(1.0, w) * g - aw_ * dg) / g**2
            dzd_dz = -s0_ * aw_ / g
            df_dw = s1_ * dzd_dw + b
            df_dz = s0_ + s1_ * dzd_dz
            J = np.array([[0.0, 1.0, 0.0],
                          [-k * sp1 / T, (-k * df_dw - 1.0) / T, -k * df_dz / T],
                          [0.0, dzd_dw, dzd_dz]])
            X = X + np.linalg.solve(I3 - hs * J, hs * F)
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
        ``settling_time`` (last entry into ``|e| <= band``, inf if never),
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
    >>> bool(res.metrics["steady_state_error"] < 1.3e-4)   # inside the dead band f_s/|K(0)|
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
    band = problem.specs.settling_band or DEFAULT_SETTLING_BAND
    metrics = compute_metrics(t, r, out["theta"], out["u"], loop.saturation, out["stick_slip_events"], band=band)
    return SimResult(t=t, r=r, y=out["y"], theta=out["theta"], omega=out["omega"], u=out["u"],
                     u_applied=out["u_applied"], e=r - out["theta"], metrics=FrozenMap(metrics),
                     scenario=scenario, reference=reference, controller=_label(controller))
