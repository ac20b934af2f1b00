r"""Tune the loop-shaping weights and ε against time-domain specs (IPOPT via CasADi).

:func:`tune` chooses the weight parameters ``θ`` (``kp, ωz`` for the paper's
``W1 = kp (s/ωz + 1)``) and the margin ``ε`` so that the servo meets the
problem's ``[specs]`` in every scenario of ``[tuning]`` and minimizes the
``[tuning].objective`` (the largest trajectory-tracking error), with gradients
through the McFarlane–Glover synthesis (:mod:`hinfopt.casadi_synthesis`) and
through a smooth simulation twin of the nonlinear sampled-data loop
(:mod:`hinfopt.twin`). The result is re-validated on the exact simulator by
:func:`hinfopt.evaluation.evaluate`, the single definition of the objective.

The nonlinear program
---------------------
Variables (scaled to O(1)): ``z_i = ln(θ_i/θ_i⁰)``, ``z_ε = (ε − ε⁰)/0.1``,
``z_τ = τ/τ⁰`` (τ the epigraph of the max tracking error, τ⁰ the twin's
value at the start point). Minimize ``z_τ`` subject to, for every tuning
scenario ``s`` (each row divided by its limit so that "≤ 1" is the spec):

====================================  ===========================================================
group name                            constraint (twin samples ``e_k``, limits from ``specs.limits(s)``)
====================================  ===========================================================
``trajectory_max_error``              ``±e_k ≤ τ`` on every quintic reference (epigraph); ``τ ≤ spec``
``step_settling_time``                ``|e_k| ≤ settling_band`` for ``t_k ≥ step_settling_time`` (steps)
``step_overshoot``                    ``−sgn(A) e_k ≤ overshoot·|A|`` (steps)
``steady_state_error``                dead band ``(F_s + |s(A)|)/|K(0)| ≤ spec``: where the exact loop
                                      sticks, ``|K(0) e − s(θ)| ≤ F_s`` (the twin cannot stick)
``discrete_stability``                spectral radius of the sampled loop (ZOH plant, Tustin K) ≤ 0.999
``min_discrete_phase_margin_deg``     phase margin of ``K_d(z) G_zoh(z)`` ≥ the [tuning] value
``eps_max_fraction``                  ``ε ≤ ρ ε_max(θ)``
``pole_nyquist_fraction``             fastest pole of K ≤ fraction·π/Ts
====================================  ===========================================================

and the bounds ``[tuning].lower/upper`` (``ε ≥ 0.3`` in the built-in problem).
The sampled-data constraints (stability, phase margin, pole vs Nyquist)
are what limits ``kp`` (issue 5: with Tustin at 2 ms the discrete phase
margin falls from 75° at kp = 70 to 37° at 600); the continuous ε alone
would let the tuner drive kp to the sampling limit.

The phase margin uses the crossover ``ω_c`` found numerically
(``|L(e^{jω_c Ts})| = 1``, the crossing with the smallest margin), plus one
symbolic Newton step on ``ln|L|² = 0`` from the ``stop_diff``-held root:
the value is unchanged (the residual is ~1e-15) and its derivative is the
implicit-function-theorem derivative ``dω_c/dp = −g_p/g_ω``.
IPOPT runs with a limited-memory Hessian (the eigenvalue and crossover
devices are exact to first order only).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import casadi as ca
import control
import numpy as np
import scipy.optimize as sopt

from .casadi_synthesis import _NumericCallback, casadi_synthesis, expm_taylor, spectral_radius
from .evaluation import Evaluation, evaluate
from .twin import TwinSettings, twin_loop

__all__ = ["tune", "TuneResult", "TuneIteration", "TuningNlp", "tuning_nlp"]

_EPS_SCALE = 0.1
_STABILITY_RADIUS = 0.999
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


# ------------------------------------------------------------------ frequency response pieces

def _freq_resp_ca(A, B, C, D, c, s):
    """Real and imaginary part of ``C (zI − A)⁻¹ B + D`` at ``z = c + j s`` (SISO, CasADi)."""
    n = A.shape[0]
    I = ca.DM.eye(n)
    Mr = c * I - A
    big = ca.vertcat(ca.horzcat(Mr, -s * I), ca.horzcat(s * I, Mr))
    x = ca.solve(big, ca.vertcat(B, ca.DM.zeros(n, 1)))
    return (C @ x[:n] + D)[0, 0], (C @ x[n:])[0, 0]


def _freq_resp_np(A, B, C, D, z):
    n = A.shape[0]
    return (C @ np.linalg.solve(z * np.eye(n) - A, B) + D)[0, 0]


def _zoh_plant(G: control.StateSpace, Ts: float, delay: bool):
    """ZOH discretization of the plant, with one extra delay state if ``delay``."""
    Gd = control.c2d(G, Ts, "zoh")
    A, B, C, D = (np.asarray(x, float) for x in (Gd.A, Gd.B, Gd.C, Gd.D))
    if delay:    # u(k) applied at k+1: extra state holding u
        n = A.shape[0]
        A = np.block([[A, B], [np.zeros((1, n)), np.zeros((1, 1))]])
        B = np.vstack([np.zeros((n, 1)), [[1.0]]])
        C = np.hstack([C, D])
        D = np.zeros((1, 1))
    return A, B, C, D


def _crossover_guess(plant_d, Ts: float):
    """Numeric ``ln ω_c`` of the crossing ``|L| = 1`` with the smallest phase margin."""
    Ap, Bp, Cp, Dp = plant_d
    wN = math.pi / Ts

    def fun(Ad, Bd, Cd, Dd):
        def logmag(lw):
            z = np.exp(1j * np.exp(lw) * Ts)
            return math.log(abs(_freq_resp_np(Ad, Bd, Cd, Dd, z) * _freq_resp_np(Ap, Bp, Cp, Dp, z)))

        grid = np.linspace(math.log(1e-2), math.log(wN * (1 - 1e-6)), 400)
        vals = np.array([logmag(g) for g in grid])
        best, best_pm = grid[0], np.inf
        for i in np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]:
            lw = sopt.brentq(logmag, grid[i], grid[i + 1], xtol=1e-15, rtol=4 * np.finfo(float).eps)
            z = np.exp(1j * np.exp(lw) * Ts)
            L = _freq_resp_np(Ad, Bd, Cd, Dd, z) * _freq_resp_np(Ap, Bp, Cp, Dp, z)
            pm = math.atan2((-L).imag, (-L).real)
            if pm < best_pm:
                best, best_pm = lw, pm
        return np.array([best, 0.0 if np.isfinite(best_pm) else 1.0])

    return fun


# ------------------------------------------------------------------ the NLP

@dataclass(frozen=True)
class _Group:
    name: str
    scenario: str | None
    reference: str | None
    rows: slice


@dataclass(frozen=True)
class TuningNlp:
    """The tuner's nonlinear program (CasADi functions and row bookkeeping).

    ``solver`` is the IPOPT ``nlpsol``; ``g_fun(z)`` the scaled constraints
    (feasible when ``g ≤ 1``, see the module table), ``aux_fun(z)`` the
    smooth scalar functions used by the gradient check, ``decode(z)`` the
    weight values and ε.
    """

    names: tuple[str, ...]
    theta0: np.ndarray
    eps0: float
    tau0: float
    z0: np.ndarray
    lbz: np.ndarray
    ubz: np.ndarray
    ubg: np.ndarray
    groups: tuple[_Group, ...]
    g_fun: ca.Function
    aux_fun: ca.Function
    nlp: dict
    keep: tuple[Any, ...] = field(repr=False)

    def decode(self, z) -> tuple[dict[str, float], float]:
        z = np.asarray(z, float).ravel()
        k = len(self.names)
        theta = self.theta0 * np.exp(z[:k])
        return dict(zip(self.names, map(float, theta))), float(self.eps0 + _EPS_SCALE * z[k])

    def violations(self, z) -> list[tuple[float, _Group]]:
        """``(max(g/limit) − 1, group)`` per constraint group, largest first."""
        g = np.array(self.g_fun(ca.DM(np.asarray(z, float)))).ravel()
        out = []
        for grp in self.groups:
            out.append((float(np.max(g[grp.rows] - self.ubg[grp.rows])), grp))
        return sorted(out, key=lambda x: -x[0])


def _limits_or_none(problem, scenario):
    return problem.specs.limits(scenario)


def tuning_nlp(problem, *, x0: Mapping[str, float] | None = None, scenarios: Sequence[str] | None = None,
               references: Sequence[str] | None = None, settings: TwinSettings = TwinSettings()) -> TuningNlp:
    """Build the tuner's NLP for ``problem`` (see the module docstring for its rows).

    Parameters are those of :func:`tune`; ``settings`` are the twin's
    smoothing scales.
    """
    tun = problem.tuning
    if tun is None:
        raise ValueError(f"problem {problem.name!r} has no [tuning] section; add one with objective, "
                         "scenarios, references, x0, lower, upper (see problems/index_table.toml)")
    if tun.objective != "trajectory_max_error":
        raise ValueError(f"tuning.objective={tun.objective!r} is not supported by tune(); "
                         "supported: 'trajectory_max_error'")
    wcls = type(problem.weights.W1)
    names = tuple(wcls.names)
    start = dict(tun.x0) if x0 is None else dict(x0)
    if set(start) != set(names) | {"eps"}:
        raise ValueError(f"x0={start!r} must give exactly {names + ('eps',)}")
    for k in start:
        lo, hi = tun.lower[k], tun.upper[k]
        if not lo <= start[k] <= hi:
            raise ValueError(f"x0[{k!r}]={start[k]!r} is outside the tuning bounds [{lo}, {hi}]")
    scen = tuple(tun.scenarios if scenarios is None else scenarios)
    refs = tuple(tun.references if references is None else references)
    for s in scen:
        problem.scenario(s)
    for r in refs:
        problem.reference(r)
    quintics = [r for r in refs if problem.reference(r).type != "step"]
    steps = [r for r in refs if problem.reference(r).type == "step"]
    if not quintics:
        raise ValueError(f"references={refs!r} contain no trajectory (quintic) reference, which the "
                         "objective 'trajectory_max_error' needs")

    Ts = problem.Ts
    theta0 = np.array([start[n] for n in names], float)
    eps0 = float(start["eps"])
    k = len(names)
    z = ca.MX.sym("z", k + 2)
    theta = ca.DM(theta0) * ca.exp(z[:k])
    eps = eps0 + _EPS_SCALE * z[k]
    tau = z[k + 1]

    syn = casadi_synthesis(problem.plant, wcls, Ts=Ts)
    ex = syn.expressions(theta, eps)
    Ad, Bd, Cd, Dd = ex["Ad"], ex["Bd"], ex["Cd"], ex["Dd"]
    nK = Ad.shape[0]
    keep: list[Any] = [syn]

    rows: list[ca.MX] = []
    ub: list[np.ndarray] = []
    groups: list[_Group] = []
    aux: list[ca.MX] = []

    def add(name, expr, scenario=None, reference=None):
        start_row = sum(int(r.shape[0]) for r in rows)
        expr = ca.vec(expr)
        rows.append(expr)
        ub.append(np.ones(expr.shape[0]))
        groups.append(_Group(name, scenario, reference, slice(start_row, start_row + expr.shape[0])))

    # twin runs first at the start point, for the objective scaling τ⁰
    twins = {}
    for s in scen:
        for r in refs:
            twins[s, r] = twin_loop(problem, scenario=s, reference=r, n_controller=nK, settings=settings)
    f0 = syn(theta0, eps0)
    tau0 = max(float(np.max(np.abs(twins[s, r](f0["Ad"], f0["Bd"], f0["Cd"], f0["Dd"])["e"])))
               for s in scen for r in quintics)

    for s in scen:
        lim = problem.specs.limits(s)
        sc = problem.scenario(s)
        for r in refs:
            tw = twins[s, r]
            e = tw.function(Ad, Bd, Cd, Dd)[0]
            aux.append(ca.sumsqr(e) / len(tw.t))
            ref = problem.reference(r)
            if ref.type != "step":
                add("trajectory_max_error", ca.horzcat(e / tau0 - tau, -e / tau0 - tau) + 1, s, r)
                continue
            ts_spec, band = lim.get("step_settling_time"), lim.get("settling_band")
            if ts_spec is not None and band is not None:
                idx = np.nonzero(tw.t >= ts_spec - 1e-12)[0]
                if idx.size:
                    es = e[:, int(idx[0]):]
                    add("step_settling_time", ca.horzcat(es, -es) / band, s, r)
            ovs = lim.get("step_overshoot")
            if ovs is not None:
                add("step_overshoot", -math.copysign(1.0, ref.amplitude) * e / (ovs * abs(ref.amplitude)), s, r)
        sse = lim.get("steady_state_error")
        if sse is not None and steps:
            fs = max(problem.friction.coulomb, getattr(problem.friction, "static", 0.0)) * sc.friction_scale
            amp = max(abs(problem.reference(r).amplitude) for r in steps)
            spring = abs(sc.spring_torque_start + sc.spring_rate * amp)
            band_expr = (fs + spring) / ca.fabs(ex["dc_gain"])
            add("steady_state_error", band_expr / sse, s, None)
            aux.append(band_expr)
    for grp_name in ("trajectory_max_error",):
        specs = [problem.specs.limits(s).get(grp_name) for s in scen]
        specs = [v for v in specs if v is not None]
        if specs:
            add(grp_name, tau * tau0 / min(specs))

    # sampled-data loop, per scenario plant
    delay = problem.sampling.computation_delay
    pm_min = math.radians(tun.min_discrete_phase_margin_deg)
    for s in scen:
        pd = _zoh_plant(problem.plant_for(s), Ts, delay)
        Ap, Bp, Cp, Dp = (ca.DM(m) for m in pd)
        npl = pd[0].shape[0]
        # closed loop with e = −y (r = 0): u = Cd xk − Dd Cp xp (Dp = 0 for a ZOH servo)
        Acl = ca.vertcat(ca.horzcat(Ap - Bp @ Dd @ Cp, Bp @ Cd), ca.horzcat(-Bd @ Cp, Ad))
        rho = spectral_radius(Acl)
        add("discrete_stability", rho / _STABILITY_RADIUS, s)
        aux.append(rho)
        cb = _NumericCallback(f"crossover_{s}", _crossover_guess(pd, Ts), [(nK, nK), (nK, 1), (1, nK), (1, 1)], 2)
        keep.append(cb)
        lw0 = ca.stop_diff(cb(Ad, Bd, Cd, Dd), 1)[0]
        lm = _loop_logmag(pd, nK, Ts)
        g0, dg0 = lm(lw0, Ad, Bd, Cd, Dd)[:2]
        lwc = lw0 - g0 / dg0            # one Newton step: same value, IFT derivative
        _, _, Lr, Li = lm(lwc, Ad, Bd, Cd, Dd)
        pm = ca.atan2(-Li, -Lr)
        add("min_discrete_phase_margin_deg", pm_min / pm, s)
        aux.append(pm)

    add("eps_max_fraction", eps / (tun.eps_max_fraction * ex["eps_max"]))
    aux.append(ex["gamma_min"])
    wlim = tun.pole_nyquist_fraction * math.pi / Ts
    add("pole_nyquist_fraction", ex["fastest_pole"] / wlim)
    aux.append(ex["fastest_pole"])

    g = ca.vertcat(*rows)
    ubg = np.concatenate(ub)
    lbz = np.concatenate([np.log([tun.lower[n] / start[n] for n in names]),
                          [(tun.lower["eps"] - eps0) / _EPS_SCALE, 0.0]])
    ubz = np.concatenate([np.log([tun.upper[n] / start[n] for n in names]),
                          [(tun.upper["eps"] - eps0) / _EPS_SCALE, np.inf]])
    z0 = np.concatenate([np.zeros(k + 1), [1.0]])
    g_fun = ca.Function("tuning_g", [z], [g])
    aux_fun = ca.Function("tuning_aux", [z[:k + 1], z[k + 1]], [ca.vertcat(*aux)])
    nlp = {"x": z, "f": tau, "g": g}
    return TuningNlp(names=names, theta0=theta0, eps0=eps0, tau0=tau0, z0=z0, lbz=lbz, ubz=ubz, ubg=ubg,
                     groups=tuple(groups), g_fun=g_fun, aux_fun=aux_fun, nlp=nlp, keep=tuple(keep))


def _loop_logmag(plant_d, nK: int, Ts: float) -> ca.Function:
    """``(ln ω, K_d) → (ln|L|², ∂/∂ln ω, Re L, Im L)`` of ``L = K_d(z) G_zoh(z)``, ``z = e^{jωTs}``."""
    Ap, Bp, Cp, Dp = (ca.DM(m) for m in plant_d)
    lw = ca.MX.sym("lw")
    Ad, Bd = ca.MX.sym("Ad", nK, nK), ca.MX.sym("Bd", nK, 1)
    Cd, Dd = ca.MX.sym("Cd", 1, nK), ca.MX.sym("Dd", 1, 1)
    wT = ca.exp(lw) * Ts
    c, sn = ca.cos(wT), ca.sin(wT)
    kr, ki = _freq_resp_ca(Ad, Bd, Cd, Dd, c, sn)
    pr, pi = _freq_resp_ca(Ap, Bp, Cp, Dp, c, sn)
    Lr, Li = kr * pr - ki * pi, kr * pi + ki * pr
    g = ca.log(Lr ** 2 + Li ** 2)
    return ca.Function("loop_logmag", [lw, Ad, Bd, Cd, Dd], [g, ca.jacobian(g, lw), Lr, Li])
