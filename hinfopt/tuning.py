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
value at the start point) and one ``τ_sr/τ⁰`` per scenario and trajectory
(that run's max error). Minimize ``z_τ``
subject to, for every tuning scenario ``s`` (rows scaled by their limits):

====================================  ===========================================================
group name                            constraint (twin samples ``e_k``, limits from ``specs.limits(s)``)
====================================  ===========================================================
``tracking_epigraph``                 ``(e_k/τ⁰)² ≤ τ_sr²`` (one row per sample; active by construction)
``trajectory_max_error``              ``τ_sr τ⁰ ≤ trajectory_max_error``
``objective_epigraph``                ``τ_sr ≤ τ`` (active for the worst scenario)
``step_overshoot``                    ``−sgn(A) e_k/|A| ≤ overshoot`` for ``t_k < step_settling_time``
``step_settling_time``                ``−min(band/|A|, overshoot) ≤ sgn(A) e_k/|A| ≤ band/|A|``
                                      for ``t_k ≥ step_settling_time`` (one two-sided row)
``steady_state_error``                dead band ``(F_s + |s(A)|)/|K(0)| ≤ spec``: where the exact loop
                                      sticks, ``|K(0) e − s(θ)| ≤ F_s`` (the twin cannot stick)
``discrete_stability``                spectral radius of the sampled loop (ZOH plant, Tustin K) ≤ 0.999
``min_discrete_phase_margin_deg``     phase margin of ``K_d(z) G_zoh(z)`` ≥ the [tuning] value
``eps_max_fraction``                  ``ε ≤ ρ ε_max(θ)``
``pole_nyquist_fraction``             fastest pole of K ≤ fraction·π/Ts
====================================  ===========================================================

and the bounds ``[tuning].lower/upper`` (``ε ≥ 0.3`` in the built-in problem).
The time-domain rows (the spec names) must hold with a relative margin
``spec_margin`` (default 2 %) on the twin, so that the exact simulation meets
them too.
The sampled-data constraints (stability, phase margin, pole vs Nyquist)
are what limits ``kp`` (issue 5: with Tustin at 2 ms the discrete phase
margin falls from 75° at kp = 70 to 37° at 600); the continuous ε alone
would let the tuner drive kp to the sampling limit.

The phase margin uses the crossover ``ω_c`` found numerically
(``|L(e^{jω_c Ts})| = 1``, the crossing with the smallest margin), plus one
symbolic Newton step on ``ln|L|² = 0`` from the held root (a callback with
a zero Jacobian): the value is unchanged (the residual is ~1e-15) and its
derivative is the implicit-function-theorem derivative ``dω_c/dp = −g_p/g_ω``.
IPOPT runs with a limited-memory Hessian (the eigenvalue and crossover
devices are exact to first order only).

Evaluation: one pass for values and Jacobian
--------------------------------------------
With ``z_d = (z_θ, z_ε)`` the ``n_d`` design variables, the rows are
``g(z, e(p(z_d)), q(z_d))``: ``p`` the Tustin controller, ``q`` the scalar
design quantities (``ε_max``, ``K(0)``, spectral radii, phase margins, fastest
pole), ``e`` the twin errors. :attr:`TuningNlp.full_fun` evaluates, in one
pass, ``p, q`` and their Jacobians (CasADi AD of the design stage, ``n_d``
columns), the twin runs with the forward sensitivities
``E = (∂e/∂p)(dp/dz_d)`` propagated alongside the state
(:meth:`hinfopt.twin.TwinLoop.sensitivity`), and the chain rule
``dg/dz = ∂g/∂z + [∂g/∂q · dq/dz_d + ∂g/∂e · E, 0]``. IPOPT asks for ``g``
and then ``jac_g`` at the same point; both come from that one evaluation.

Constraint screening (exact)
----------------------------
The per-sample rows (``tracking_epigraph``, ``step_overshoot``,
``step_settling_time``; 6306 of 6323 rows in the built-in problem) are almost
all far from their bounds. IPOPT gets a working set
(:meth:`TuningNlp.working_set`: all other rows, and the per-sample rows near
a local minimum of their slack), and at its solution every row is checked;
violated rows (beyond IPOPT's ``constr_viol_tol``) join the working set and
IPOPT restarts from that point. The loop ends only when the full problem's
rows hold, so the answer is a KKT point of the full NLP: the rows left out
are inactive, with zero multipliers.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np
import scipy.optimize as sopt

from .casadi_synthesis import _NumericCallback, casadi_synthesis, spectral_radius
from .evaluation import SPEC_METRICS, Evaluation, evaluate, zoh_plant
from .problems import FrozenMap
from .twin import TwinSettings, pack_controller, twin_loop

__all__ = ["tune", "TuneResult", "TuneIteration", "TuningNlp", "tuning_nlp"]

_EPS_SCALE = 0.1
_STABILITY_RADIUS = 0.999
# rows computed exactly (sampled loop, eps, poles) are met with this relative margin, above
# IPOPT's constraint-violation tolerance, so that the independent checks pass strictly
_EXACT_MARGIN = 1e-5
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# constraint screening of the per-sample rows (TuningNlp.working_set)
_SCREEN_FRACTION = 0.5
_SCREEN_WINDOW = 30
_VIOL_TOL = 1e-6          # IPOPT's constr_viol_tol: a row outside the working set must meet this too


# ------------------------------------------------------------------ frequency response pieces

def _freq_resp_ca(A, B, C, D, c, s):
    """Real and imaginary part of ``C (zI − A)⁻¹ B + D`` at ``z = c + j s`` (SISO, CasADi)."""
    n = A.shape[0]
    I = ca.DM.eye(n)
    Mr = c * I - A
    big = ca.vertcat(ca.horzcat(Mr, -s * I), ca.horzcat(s * I, Mr))
    x = ca.solve(big, ca.vertcat(B, ca.DM.zeros(n, 1)))
    return (C @ x[:n] + D)[0, 0], (C @ x[n:])[0, 0]


def _freq_resp_grid(A, B, C, D, z):
    """``C (z_i I − A)⁻¹ B + D`` for a vector of ``z`` (SISO, numpy, batched solve)."""
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (z.size, n, 1)))
    return (C[None] @ x)[:, 0, 0] + D[0, 0]


def _crossover_guess(plant_d, Ts: float):
    """Numeric ``ln ω_c`` of the crossing ``|L(e^{jωTs})| = 1`` with the smallest phase margin
    (grid of 400 points up to Nyquist, then Brent). Without any crossing it returns the
    lowest grid frequency; the phase-margin row is then meaningless, which the exact
    checks of :func:`hinfopt.evaluation.evaluate` would report."""
    Ap, Bp, Cp, Dp = plant_d
    wN = math.pi / Ts

    def loop(Ad, Bd, Cd, Dd, lw):
        z = np.exp(1j * np.exp(np.atleast_1d(lw)) * Ts)
        return _freq_resp_grid(Ad, Bd, Cd, Dd, z) * _freq_resp_grid(Ap, Bp, Cp, Dp, z)

    def fun(Ad, Bd, Cd, Dd):
        grid = np.linspace(math.log(1e-2), math.log(wN * (1 - 1e-6)), 400)
        vals = np.log(np.abs(loop(Ad, Bd, Cd, Dd, grid)))
        best, best_pm = grid[0], np.inf
        for i in np.nonzero(np.sign(vals[:-1]) != np.sign(vals[1:]))[0]:
            lw = sopt.brentq(lambda x: math.log(abs(loop(Ad, Bd, Cd, Dd, x)[0])), grid[i], grid[i + 1],
                             xtol=1e-15, rtol=4 * np.finfo(float).eps)
            L = loop(Ad, Bd, Cd, Dd, lw)[0]
            pm = math.atan2((-L).imag, (-L).real)
            if pm < best_pm:
                best, best_pm = lw, pm
        return np.array([best])

    return fun


# ------------------------------------------------------------------ the NLP

@dataclass(frozen=True)
class _Group:
    name: str
    scenario: str | None
    reference: str | None
    rows: slice
    per_sample: bool = False          # one row per twin sample: screened (see TuningNlp.working_set)
    tau_index: int | None = None      # tracking rows: index of their τ_sr in z


@dataclass(frozen=True)
class TuningNlp:
    """The tuner's nonlinear program (CasADi functions and row bookkeeping).

    ``full_fun(z) → (g, jac_g, aux, jac_aux)`` evaluates every scaled constraint row
    (feasible when ``lbg ≤ g ≤ ubg``, see the module table), the smooth scalar functions
    used by the gradient check, and both Jacobians in one pass (design stage with its
    Jacobian, twin runs with their forward sensitivities, rows by the chain rule);
    ``value_fun(z) → (g, aux, twin_max)`` the same values without derivatives.
    ``decode(z)`` gives the weight values and ε.
    """

    names: tuple[str, ...]
    theta0: np.ndarray
    eps0: float
    tau0: float
    z0: np.ndarray
    lbz: np.ndarray
    ubz: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    groups: tuple[_Group, ...]
    full_fun: ca.Function
    value_fun: ca.Function
    aux_names: tuple[str, ...]
    twin_names: tuple[str, ...]
    keep: tuple[Any, ...] = field(repr=False)

    def encode(self, values: Mapping[str, float], eps: float, tau: float = 1.0) -> np.ndarray:
        """The scaled variables of a point (``tau`` in units of ``tau0``; every τ_sr = τ)."""
        n_pairs = self.z0.size - len(self.names) - 2
        return np.concatenate([np.log([values[n] / t for n, t in zip(self.names, self.theta0)]),
                               [(eps - self.eps0) / _EPS_SCALE, tau], np.full(n_pairs, tau)])

    def aux(self, values: Mapping[str, float], eps: float) -> dict[str, float]:
        """The smooth scalar functions (γ_min, phase margins, ...) at a point, by name."""
        vals = np.array(self.value_fun(self.encode(values, eps))[1]).ravel()
        return dict(zip(self.aux_names, map(float, vals)))

    def twin_max_errors(self, z) -> dict[str, float]:
        """The twin's ``max |e_k|`` per ``"scenario/reference"`` at ``z``."""
        return dict(zip(self.twin_names, map(float, np.array(self.value_fun(z)[2]).ravel())))

    def decode(self, z) -> tuple[dict[str, float], float]:
        z = np.asarray(z, float).ravel()
        k = len(self.names)
        theta = self.theta0 * np.exp(z[:k])
        return dict(zip(self.names, map(float, theta))), float(self.eps0 + _EPS_SCALE * z[k])

    def tighten(self, z) -> np.ndarray:
        """``z`` with the epigraph variables at their smallest feasible values,
        ``τ_sr = max_k |e_k|/τ0`` and ``τ = max τ_sr``: the rows then judge the design itself."""
        z = np.array(z, float).ravel()
        tmax = self.twin_max_errors(z)
        for grp in self.groups:
            if grp.tau_index is not None:
                z[grp.tau_index] = tmax[f"{grp.scenario}/{grp.reference}"] / self.tau0
        z[len(self.names) + 1] = max(z[grp.tau_index] for grp in self.groups if grp.tau_index is not None)
        return z

    def rows(self, z) -> np.ndarray:
        """Every scaled constraint row at ``z``."""
        return np.array(self.value_fun(ca.DM(np.asarray(z, float)))[0]).ravel()

    def violations(self, z) -> list[tuple[float, _Group]]:
        """``(max(g − ubg, lbg − g), group)`` per constraint group (rows are scaled to
        O(1): a spec row is its value divided by its limit), largest first; ≤ 0 is feasible."""
        g = self.rows(z)
        over = np.maximum(g - self.ubg, self.lbg - g)
        return sorted(((float(np.max(over[grp.rows])), grp) for grp in self.groups), key=lambda x: -x[0])

    def working_set(self, z, g=None) -> np.ndarray:
        r"""Indices of the rows given to IPOPT at ``z``: every row that is not per-sample, and
        of each per-sample group the rows whose slack is below ``_SCREEN_FRACTION`` of their
        bound and that lie within ``_SCREEN_WINDOW`` samples of a local minimum of the slack.

        The slack is in the units of the sampled quantity: ``1 − |e_k|/(τ0 τ_sr)`` for the
        tracking rows ``(e_k/τ0)² ≤ τ_sr²``, the smaller of ``(ub − g_k)/|ub|`` and
        ``(g_k − lb)/|lb|`` for the step rows (a zero bound counts as 1, the unit of the
        rows). A violated row has a negative slack, so the most violated row of a group is
        always selected; ``g`` (all rows at ``z``) is computed when not given."""
        z = np.asarray(z, float).ravel()
        g = self.rows(z) if g is None else g
        keep = []
        for grp in self.groups:
            idx = np.arange(grp.rows.start, grp.rows.stop)
            if not grp.per_sample:
                keep.append(idx)
                continue
            gg, lb, ub = g[grp.rows], self.lbg[grp.rows], self.ubg[grp.rows]
            if grp.tau_index is not None:
                tau = z[grp.tau_index]
                slack = 1.0 - np.sqrt(np.maximum(gg + tau ** 2, 0.0)) / max(tau, 1e-300)
            else:
                slack = np.minimum((ub - gg) / _unit(ub), (gg - lb) / _unit(lb))     # inf for no bound
            pad = np.concatenate([[np.inf], slack, [np.inf]])
            minima = np.nonzero((slack <= pad[:-2]) & (slack <= pad[2:]) & (slack < _SCREEN_FRACTION))[0]
            near = np.zeros(slack.size, bool)
            for i in minima:
                near[max(0, i - _SCREEN_WINDOW):i + _SCREEN_WINDOW + 1] = True
            keep.append(idx[near & (slack < _SCREEN_FRACTION)])
        return np.concatenate(keep)


def _unit(bound: np.ndarray) -> np.ndarray:
    """``|bound|``, or 1 where it is zero or infinite (rows are scaled to O(1))."""
    b = np.abs(bound)
    return np.where((b > 0) & np.isfinite(b), b, 1.0)


def tuning_nlp(problem, *, x0: Mapping[str, float] | None = None, scenarios: Sequence[str] | None = None,
               references: Sequence[str] | None = None, settings: TwinSettings = TwinSettings(),
               spec_margin: float = 0.02) -> TuningNlp:
    """Build the tuner's NLP for ``problem`` (see the module docstring for its rows).

    Parameters are those of :func:`tune`.
    """
    if isinstance(spec_margin, bool) or not isinstance(spec_margin, (int, float)) or not 0 <= spec_margin < 1:
        raise ValueError(f"spec_margin={spec_margin!r} must be a fraction in [0, 1)")
    tun = problem.tuning
    if tun is None:
        raise ValueError(f"problem {problem.name!r} has no [tuning] section; add one with objective, "
                         "scenarios, references, x0, lower, upper (see problems/index_table.toml)")
    if tun.objective != "trajectory_max_error":
        raise ValueError(f"tuning.objective={tun.objective!r} is not supported by tune(); "
                         "supported: 'trajectory_max_error'")
    wcls = type(problem.weights.W1)
    if problem.weights.W2 is not None:
        raise ValueError(f"problem {problem.name!r} has an output weight W2={problem.weights.W2!r}; "
                         "tune() shapes with W1 only (W2 = None)")
    if not (hasattr(wcls, "shape_ca") and hasattr(wcls, "controller_ca")):
        raise TypeError(f"weight class {wcls.__name__} has no CasADi form (shape_ca, controller_ca); "
                        "see hinfopt.weights.LeadWeight for the three members a tunable weight needs")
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
    nd = k + 1                                                 # design variables: θ and ε
    pairs = [(s, r) for s in scen for r in quintics]          # one epigraph variable τ_sr each
    nz = k + 2 + len(pairs)

    # design stage (MX in the design variables zd): controller and the scalar quantities q
    zd = ca.MX.sym("zd", nd)
    theta = ca.DM(theta0) * ca.exp(zd[:k])
    eps_mx = eps0 + _EPS_SCALE * zd[k]
    syn = casadi_synthesis(problem.plant, wcls, Ts=Ts)
    ex = syn.expressions(theta, eps_mx)
    Ad, Bd, Cd, Dd = ex["Ad"], ex["Bd"], ex["Cd"], ex["Dd"]
    nK = Ad.shape[0]
    keep: list[Any] = [syn]
    q_mx: list[ca.MX] = []
    q_sym: list[ca.SX] = []

    def quantity(expr: ca.MX) -> ca.SX:
        """A scalar of the design stage, seen by the rows as a placeholder symbol."""
        q_mx.append(expr)
        q_sym.append(ca.SX.sym(f"q{len(q_sym)}"))
        return q_sym[-1]

    # rows and smooth scalar functions (SX in z, the twin errors e and the quantities q)
    z = ca.SX.sym("z", nz)
    tau = z[k + 1]
    rows: list[ca.SX] = []
    lbs: list[np.ndarray] = []
    ubs: list[np.ndarray] = []
    groups: list[_Group] = []
    aux: list[ca.SX] = []
    aux_names: list[str] = []

    def add(name, expr, scenario=None, reference=None, lb=-np.inf, ub=1.0, tau_index=None, per_sample=False):
        """Rows ``lb ≤ expr ≤ ub``; spec rows are tightened by ``spec_margin``."""
        start_row = sum(int(r.shape[0]) for r in rows)
        expr = ca.vec(expr)
        shrink = 1.0 - (spec_margin if name in SPEC_METRICS else _EXACT_MARGIN)
        rows.append(expr)
        lbs.append(np.broadcast_to(np.asarray(lb, float) * shrink, expr.shape[:1]).copy())
        ubs.append(np.broadcast_to(np.asarray(ub, float) * shrink, expr.shape[:1]).copy())
        groups.append(_Group(name, scenario, reference, slice(start_row, start_row + expr.shape[0]),
                             per_sample or tau_index is not None, tau_index))

    twins = {(s, r): twin_loop(problem, scenario=s, reference=r, n_controller=nK, settings=settings)
             for s in scen for r in refs}
    f0 = syn(theta0, eps0)
    if not eps0 < float(f0["eps_max"][0, 0]):
        raise ValueError(f"x0['eps']={eps0!r} is not below eps_max={float(f0['eps_max'][0, 0]):.6g} of the shaped "
                         f"plant at x0 {dict(zip(names, theta0))}; start with a smaller eps")
    err0 = {p: float(np.max(np.abs(twins[p](f0["Ad"], f0["Bd"], f0["Cd"], f0["Dd"])["e"]))) for p in pairs}
    tau0 = max(err0.values())          # objective scale: the twin's value at the start point
    e_sym = {key: ca.SX.sym(f"e_{key[0]}_{key[1]}", 1, tw.t.size) for key, tw in twins.items()}

    for s in scen:
        lim = problem.specs.limits(s)
        sc = problem.scenario(s)
        for r in refs:
            tw = twins[s, r]
            e = e_sym[s, r]
            aux.append(ca.sumsqr(e) / len(tw.t))
            aux_names.append(f"mean_square_error:{s}/{r}")
            ref = problem.reference(r)
            if ref.type != "step":
                # epigraph of max|e| in one row per sample: (e/τ0)² ≤ τ_sr², and τ_sr ≤ τ
                it = k + 2 + pairs.index((s, r))
                tsr = z[it]
                add("tracking_epigraph", (e / tau0) ** 2 - tsr ** 2, s, r, ub=0.0, tau_index=it)
                add("objective_epigraph", tsr - tau, s, r, ub=0.0)
                if lim.get("trajectory_max_error") is not None:
                    add("trajectory_max_error", tsr * tau0 / lim["trajectory_max_error"], s, r)
                continue
            # one row per sample, e in units of the step: overshoot before t_s, band (and overshoot) after
            amp = abs(ref.amplitude)
            es = math.copysign(1.0, ref.amplitude) * e / amp
            ovs = lim.get("step_overshoot")
            ts_spec, band = lim.get("step_settling_time"), lim.get("settling_band")
            late = (tw.t >= ts_spec - 1e-12) if ts_spec is not None and band is not None else tw.t < -1.0
            i1 = int(np.argmax(late)) if late.any() else tw.t.size
            if ovs is not None and i1 > 0:
                add("step_overshoot", es[:, :i1], s, r, lb=-ovs, ub=np.inf, per_sample=True)
            if late.any():
                low = -min(band / amp, np.inf if ovs is None else ovs)
                add("step_settling_time", es[:, i1:], s, r, lb=low, ub=band / amp, per_sample=True)
        sse = lim.get("steady_state_error")
        if sse is not None and steps:
            fs = max(problem.friction.coulomb, getattr(problem.friction, "static", 0.0)) * sc.friction_scale
            amp = max(abs(problem.reference(r).amplitude) for r in steps)
            spring = abs(sc.spring_torque_start + sc.spring_rate * amp)
            band_expr = quantity((fs + spring) / ca.fabs(ex["dc_gain"]))
            add("steady_state_error", band_expr / sse, s, None)
            aux.append(band_expr)
            aux_names.append(f"dead_band:{s}")

    # sampled-data loop, per scenario plant
    pm_min = math.radians(tun.min_discrete_phase_margin_deg)
    for s in scen:
        Gd = zoh_plant(problem, s)
        pd = tuple(np.asarray(m, float) for m in (Gd.A, Gd.B, Gd.C, Gd.D))
        Ap, Bp, Cp, Dp = (ca.DM(m) for m in pd)
        # closed loop with e = −y (r = 0): u = Cd xk − Dd Cp xp (Dp = 0 for a ZOH servo)
        Acl = ca.vertcat(ca.horzcat(Ap - Bp @ Dd @ Cp, Bp @ Cd), ca.horzcat(-Bd @ Cp, Ad))
        rho = quantity(spectral_radius(Acl))
        add("discrete_stability", rho / _STABILITY_RADIUS, s)
        aux.append(rho)
        aux_names.append(f"spectral_radius:{s}")
        cb = _NumericCallback(f"crossover_{s}", _crossover_guess(pd, Ts), [(nK, nK), (nK, 1), (1, nK), (1, 1)], 1)
        keep.append(cb)
        lw0 = cb(Ad, Bd, Cd, Dd)[0]        # held: the callback's Jacobian is zero
        lm = _loop_logmag(pd, nK, Ts)
        g0, dg0 = lm(lw0, Ad, Bd, Cd, Dd)[:2]
        lwc = lw0 - g0 / dg0            # one Newton step: same value, IFT derivative
        _, _, Lr, Li = lm(lwc, Ad, Bd, Cd, Dd)
        pm = quantity(ca.atan2(-Li, -Lr))
        add("min_discrete_phase_margin_deg", pm_min / pm, s)
        aux.append(pm)
        aux_names.append(f"phase_margin_rad:{s}")

    eps = z[k] * _EPS_SCALE + eps0
    add("eps_max_fraction", eps / (tun.eps_max_fraction * quantity(ex["eps_max"])))
    aux.append(quantity(ex["gamma_min"]))
    aux_names.append("gamma_min")
    wlim = tun.pole_nyquist_fraction * math.pi / Ts
    fastest = quantity(ex["fastest_pole"])
    add("pole_nyquist_fraction", fastest / wlim)
    aux.append(fastest)
    aux_names.append("fastest_pole")

    # chain rule: d/dz = ∂/∂z + (∂/∂q · dq/dzd + ∂/∂e · de/dzd) on the design columns
    q = ca.vertcat(*q_sym)
    g_sx, aux_sx = ca.vertcat(*rows), ca.vertcat(*aux)
    e_all = ca.vertcat(*[ca.vec(e_sym[key]) for key in twins])
    E = ca.SX.sym("E", e_all.shape[0], nd)
    Jq = ca.SX.sym("Jq", q.shape[0], nd)

    def chain(expr):
        d = ca.jacobian(expr, q) @ Jq + ca.jacobian(expr, e_all) @ E
        return ca.jacobian(expr, z) + ca.horzcat(d, ca.SX(expr.shape[0], nz - nd))

    rows_fun = ca.Function("tuning_rows", [z, e_all, q, E, Jq], [g_sx, chain(g_sx), aux_sx, chain(aux_sx)[:, :nd]])
    rows_val = ca.Function("tuning_rows_value", [z, e_all, q], [g_sx, aux_sx])

    p_mx = pack_controller(Ad, Bd, Cd, Dd)
    qv = ca.vertcat(*q_mx)
    Jpq = ca.jacobian(ca.vertcat(p_mx, qv), zd)           # one Jacobian: one extra nominal pass
    design = ca.Function("tuning_design", [zd], [p_mx, qv, Jpq[:p_mx.shape[0], :], Jpq[p_mx.shape[0]:, :]])
    e_nom = [tw.function(Ad, Bd, Cd, Dd)[0] for tw in twins.values()]
    design_val = ca.Function("tuning_design_value", [zd], [qv, ca.horzcat(*e_nom)])

    zm = ca.MX.sym("z", nz)
    pv, qn, Jp, Jqn = design(zm[:nd])
    sens = [tw.sensitivity(nd)(pv, Jp) for tw in twins.values()]
    gj = rows_fun(zm, ca.vertcat(*[ca.vec(e) for e, _ in sens]), qn, ca.vertcat(*[E_.T for _, E_ in sens]), Jqn)
    full_fun = ca.Function("tuning_nlp", [zm], gj, ["z"], ["g", "jac_g", "aux", "jac_aux"])
    qn, ev = design_val(zm[:nd])
    g_v, aux_v = rows_val(zm, ev.T, qn)
    sizes = np.cumsum([0] + [tw.t.size for tw in twins.values()])
    tmax = ca.vertcat(*[ca.mmax(ca.fabs(ev[i0:i1])) for i0, i1 in zip(sizes[:-1], sizes[1:])])
    value_fun = ca.Function("tuning_nlp_value", [zm], [g_v, aux_v, tmax], ["z"], ["g", "aux", "twin_max"])

    lbg, ubg = np.concatenate(lbs), np.concatenate(ubs)
    lbz = np.concatenate([np.log([tun.lower[n] / start[n] for n in names]),
                          [(tun.lower["eps"] - eps0) / _EPS_SCALE, 0.0], np.zeros(len(pairs))])
    ubz = np.concatenate([np.log([tun.upper[n] / start[n] for n in names]),
                          [(tun.upper["eps"] - eps0) / _EPS_SCALE, np.inf], np.full(len(pairs), np.inf)])
    z0 = np.concatenate([np.zeros(k + 1), [1.0], [err0[p] / tau0 for p in pairs]])
    return TuningNlp(names=names, theta0=theta0, eps0=eps0, tau0=tau0, z0=z0, lbz=lbz, ubz=ubz, lbg=lbg,
                     ubg=ubg, groups=tuple(groups), full_fun=full_fun, value_fun=value_fun,
                     aux_names=tuple(aux_names), twin_names=tuple(f"{s}/{r}" for s, r in twins),
                     keep=tuple(keep))


class _WorkingSetRows(ca.Callback):
    """IPOPT's ``g(z)``: the working-set rows of the NLP. Values and Jacobian come from one
    evaluation of ``TuningNlp.full_fun`` (IPOPT asks for ``g`` and then ``jac_g`` at the same
    point), cached by ``z``."""

    def __init__(self, nlp: TuningNlp, rows: np.ndarray):
        ca.Callback.__init__(self)
        self._fun, self._rows = nlp.full_fun, [int(i) for i in rows]
        self._nz = nlp.z0.size
        self._jac_sp = ca.DM(nlp.full_fun.sparsity_out(1), 1)[self._rows, :].sparsity()
        self._z = None
        self._val = None
        self._jac = None
        self.construct("tuning_working_set", {})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self._nz)

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(len(self._rows))

    def at(self, z: ca.DM) -> tuple[ca.DM, ca.DM]:
        zz = np.array(z).ravel()
        if self._z is None or not np.array_equal(zz, self._z):
            g, J = self._fun(z)[:2]
            self._z, self._val = zz, (g[self._rows], J[self._rows, :])
        return self._val

    def eval(self, arg):
        return [self.at(arg[0])[0]]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        self._jac = _WorkingSetJacobian(self, name, self._jac_sp, opts)
        return self._jac


class _WorkingSetJacobian(ca.Callback):
    """``jac_g`` of :class:`_WorkingSetRows` (from its cache)."""

    def __init__(self, rows: _WorkingSetRows, name: str, sp: ca.Sparsity, opts):
        ca.Callback.__init__(self)
        self._owner, self._sp = rows, sp
        self.construct(name, opts)

    def get_n_in(self):
        return 2

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return self._owner.get_sparsity_in(0) if i == 0 else self._owner.get_sparsity_out(0)

    def get_sparsity_out(self, i):
        return self._sp

    def eval(self, arg):
        return [self._owner.at(arg[0])[1]]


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


# ------------------------------------------------------------------ progress and result

@dataclass(frozen=True)
class TuneIteration:
    """One IPOPT iteration: objective (rad, twin), max constraint violation (scaled), the point."""

    iteration: int
    objective: float
    violation: float
    values: Mapping[str, float]
    eps: float


class _Progress(ca.Callback):
    """IPOPT iteration callback: appends to the history and prints one line per iteration
    (the violation is over the working-set rows IPOPT sees). A later screening round starts
    at the previous round's solution, which is not recorded twice."""

    def __init__(self, nlp: TuningNlp, rows: np.ndarray, stream, history: list, points: list):
        ca.Callback.__init__(self)
        self._nlp, self._stream = nlp, stream
        self._lbg, self._ubg = nlp.lbg[rows], nlp.ubg[rows]
        self.history, self.points = history, points     # the raw NLP variables of each iteration
        self._skip = bool(history)
        self.construct(f"tune_progress_{len(history)}", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name == "f":
            return ca.Sparsity.scalar()
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self._nlp.z0.size)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self._ubg.size)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self._skip:
            self._skip = False
            return [0]
        d = dict(zip(ca.nlpsol_out(), arg))
        x = np.array(d["x"]).ravel()
        g = np.array(d["g"]).ravel()
        viol = float(max(0.0, np.max(np.maximum(g - self._ubg, self._lbg - g)))) if g.size else 0.0
        values, eps = self._nlp.decode(x)
        it = TuneIteration(len(self.history), float(d["f"]) * self._nlp.tau0, viol,
                           FrozenMap(values), eps)
        self.history.append(it)
        self.points.append(x)
        if self._stream is not None:
            if it.iteration == 0:
                head = "  ".join(f"{n:>9}" for n in values)
                print(f"{'iter':>4}  {'objective':>11}  {'violation':>9}  {head}  {'eps':>7}", file=self._stream)
            vals = "  ".join(f"{v:9.3f}" for v in values.values())
            print(f"{it.iteration:4d}  {it.objective:11.4e}  {viol:9.2e}  {vals}  {eps:7.4f}",
                  file=self._stream, flush=True)
        return [0]


@dataclass(frozen=True)
class TuneResult:
    """Result of :func:`tune`.

    Attributes
    ----------
    success : bool
        IPOPT converged *and* the tuned design meets every spec on the exact
        simulator.
    message : str
        IPOPT's status, and the binding / violated specs when not successful.
    kp, wz, eps : float
        Tuned weight parameters (``kp``, ``wz`` of the lead weight; see
        ``values`` for other parametrizations) and NCF margin.
    values : mapping
        All tuned weight parameters by name.
    design : NcfDesign
        ``problem.design(eps, **values)`` (``hinfopt.ncfsyn``) at the tuned point.
    objective, baseline_objective : float
        ``problem.evaluate`` objective of the tuned and of the starting design.
    specs_met : bool
    validation, baseline_validation : Evaluation
        Exact-simulator metrics of the tuned and starting designs.
    twin_objective : float
        The twin's objective at the tuned point (the smooth-vs-exact gap is
        ``objective − twin_objective``).
    grad_check_error : float
        Max relative error of the CasADi gradients of the constraint functions
        vs central finite differences at the solution.
    iterations : int
    history : tuple of TuneIteration
    wall_time : float
        s, including the exact validation.
    binding : tuple of str
        NLP constraint groups (spec names, ``pole_nyquist_fraction``, ...) that
        are active at the solution, or — when IPOPT failed — violated at the
        reported point, most violated first.
    twin_gap : mapping
        Smooth-vs-exact gap per ``"scenario/reference"``: exact ``max_abs_error``
        minus the twin's ``max |e|`` at the tuned point (rad).
    working_set : tuple of int
        Rows given to IPOPT in each constraint-screening round, of ``n_rows``
        rows of the NLP (see :mod:`hinfopt.tuning`).
    n_rows : int
    """

    success: bool
    message: str
    kp: float | None
    wz: float | None
    eps: float
    values: Mapping[str, float]
    design: Any
    objective: float
    baseline_objective: float
    specs_met: bool
    validation: Evaluation
    baseline_validation: Evaluation
    twin_objective: float
    grad_check_error: float
    iterations: int
    history: tuple[TuneIteration, ...]
    wall_time: float
    binding: tuple[str, ...] = ()
    twin_gap: Mapping[str, float] = field(default_factory=lambda: FrozenMap({}))
    working_set: tuple[int, ...] = ()
    n_rows: int = 0

    def table(self) -> str:
        """Before/after table: starting (paper's) weights vs tuned, every metric, every scenario."""
        from .evaluation import comparison_table

        b = self.history[0] if self.history else None
        head = [f"tune: {'SUCCESS' if self.success else 'NOT SUCCESSFUL'} - {self.message}"]
        if b is not None:
            start = ", ".join(f"{k}={v:.4g}" for k, v in b.values.items())
            head.append(f"start: {start}, eps={b.eps:.4g}")
        tuned = ", ".join(f"{k}={v:.4g}" for k, v in self.values.items())
        head.append(f"tuned: {tuned}, eps={self.eps:.4g}   ({self.iterations} iterations on "
                    f"{'/'.join(map(str, self.working_set))} of {self.n_rows} rows, "
                    f"{self.wall_time:.1f} s, gradient check {self.grad_check_error:.1e})")
        head.append(f"twin objective {self.twin_objective:.5g} vs exact {self.objective:.5g} "
                    f"(smooth-vs-exact gap {self.objective - self.twin_objective:+.2e} rad); max|e| gaps: "
                    + ", ".join(f"{k} {v:+.1e}" for k, v in self.twin_gap.items()))
        return "\n".join(head + [comparison_table(self.baseline_validation, self.validation,
                                                  labels=("start", "tuned"))])

    def __repr__(self) -> str:
        vals = ", ".join(f"{k}={v:.5g}" for k, v in self.values.items())
        return (f"TuneResult(success={self.success}, {vals}, eps={self.eps:.5g}, objective={self.objective:.5g} "
                f"(baseline {self.baseline_objective:.5g}), specs_met={self.specs_met}, "
                f"iterations={self.iterations}, wall_time={self.wall_time:.1f} s, message={self.message!r})")


def gradient_check(nlp: TuningNlp, z, *, step: float = 1e-6) -> float:
    """Max relative error of CasADi's Jacobian of the NLP's smooth scalar functions
    (γ_min, fastest pole, spectral radii, phase margins, dead bands, mean squared
    twin errors) vs central finite differences in the scaled variables.
    Relative per function: ``‖J_i − J_i^FD‖∞ / ‖J_i‖∞``."""
    z = np.asarray(z, float).ravel()
    k = len(nlp.names) + 1                      # design variables; τ does not enter these functions
    J = np.array(nlp.full_fun(z)[3])
    Jfd = np.zeros_like(J)
    for i in range(k):
        dz = np.zeros(z.size)
        dz[i] = step
        Jfd[:, i] = (np.array(nlp.value_fun(z + dz)[1]).ravel()
                     - np.array(nlp.value_fun(z - dz)[1]).ravel()) / (2 * step)
    scale = np.max(np.abs(J), axis=1)
    ok = scale > 0
    return float(np.max(np.max(np.abs(J - Jfd), axis=1)[ok] / scale[ok])) if ok.any() else 0.0


def tune(problem, *, x0: Mapping[str, float] | None = None, scenarios: Sequence[str] | None = None,
         references: Sequence[str] | None = None, max_iter: int = 100, progress: bool = True,
         settings: TwinSettings = TwinSettings(), spec_margin: float = 0.02, tol: float = 1e-6) -> TuneResult:
    r"""Tune the weights and ε of ``problem`` with IPOPT (CasADi), validate on the exact simulator.

    Minimizes the largest trajectory-tracking error over the scenarios subject
    to the problem's ``[specs]`` and the sampled-data constraints of
    ``[tuning]`` (the NLP is listed in :mod:`hinfopt.tuning`).

    Parameters
    ----------
    problem : hinfopt.problems.Problem
        With ``[specs]`` and ``[tuning]`` sections (``load_problem("index_table")``).
    x0 : mapping, optional
        Start point ``{kp, wz, eps}`` (default ``[tuning].x0``, the paper's design).
    scenarios, references : sequence of str, optional
        Default ``[tuning].scenarios`` / ``[tuning].references``.
    max_iter : int
        IPOPT iteration limit (default 100).
    progress : bool
        Print one line per IPOPT iteration (objective, constraint violation, point).
    settings : TwinSettings
        Smoothing scales of the twin.
    spec_margin : float
        The twin must meet every time-domain spec with this relative margin
        (row ``≤ 1 − spec_margin``), so that the exact, quantized simulation,
        which differs from the twin by ~1e-4 relative, still meets it.
    tol : float
        IPOPT's ``tol`` on the scaled NLP.

    Returns
    -------
    TuneResult
        ``success=False`` with the reason (and the best point found) when IPOPT
        fails, the specs are infeasible (the message names the binding spec) or
        the exact validation misses a spec; never a silent success.

    Examples
    --------
    >>> from hinfopt.problems import load_problem
    >>> res = tune(load_problem("index_table"), progress=False)   # doctest: +SKIP
    >>> res.success, res.objective < res.baseline_objective        # doctest: +SKIP
    (True, True)
    """
    if not isinstance(max_iter, int) or isinstance(max_iter, bool) or max_iter < 1:
        raise ValueError(f"max_iter={max_iter!r} must be a positive int")
    if not isinstance(progress, bool):
        raise TypeError(f"progress={progress!r} must be True or False")
    t0 = time.perf_counter()
    nlp = tuning_nlp(problem, x0=x0, scenarios=scenarios, references=references, settings=settings,
                     spec_margin=spec_margin)
    history: list[TuneIteration] = []
    points: list[np.ndarray] = []
    stream = sys.stdout if progress else None
    opts = {"ipopt.hessian_approximation": "limited-memory",
            "ipopt.tol": tol, "ipopt.acceptable_tol": 1e-4, "ipopt.constr_viol_tol": _VIOL_TOL, "ipopt.print_level": 0,
            "ipopt.sb": "yes", "print_time": False, "ipopt.honor_original_bounds": "yes",
            "ipopt.mu_strategy": "adaptive"}
    # exact constraint screening: solve on the working set, check every row at the solution,
    # add the violated ones (and their neighbourhood) and solve again from there
    z, iters, status = nlp.z0, 0, "not started"
    rows = nlp.working_set(z)
    sizes: list[int] = []
    zs = ca.MX.sym("z", nlp.z0.size)
    while True:
        sizes.append(int(rows.size))
        g_rows = _WorkingSetRows(nlp, rows)
        cb = _Progress(nlp, rows, stream, history, points)
        solver = ca.nlpsol("tune", "ipopt", {"x": zs, "f": zs[len(nlp.names) + 1], "g": g_rows(zs)},
                           {**opts, "ipopt.max_iter": max_iter - iters, "iteration_callback": cb})
        try:
            sol = solver(x0=z, lbx=nlp.lbz, ubx=nlp.ubz, lbg=nlp.lbg[rows], ubg=nlp.ubg[rows])
            stats = solver.stats()
            status = stats.get("return_status", "unknown")
            iters += int(stats.get("iter_count", 0))
        except RuntimeError as exc:     # an evaluation failed inside IPOPT (e.g. no stabilizing Riccati solution)
            status = f"evaluation error: {str(exc).splitlines()[-1][:200]}"
            iters = max(len(history) - 1, 0)
            break
        if status not in _OK_STATUS:
            break
        z = np.array(sol["x"]).ravel()
        g = nlp.rows(z)
        outside = np.setdiff1d(np.arange(g.size), rows)
        if not np.any(np.maximum(g - nlp.ubg, nlp.lbg - g)[outside] > _VIOL_TOL):
            break
        if iters >= max_iter:
            status = "Maximum_Iterations_Exceeded"
            break
        rows = np.union1d(rows, nlp.working_set(z, g))
    # the point reported: IPOPT's solution; if it failed, the best feasible iterate, else the
    # least infeasible one (whose violated rows name the binding specs)
    if status not in _OK_STATUS and history:
        finite = [i for i, h in enumerate(history) if np.isfinite(h.violation) and np.isfinite(h.objective)]
        feas = [i for i in finite if history[i].violation <= _VIOL_TOL]
        if feas:
            z = points[min(feas, key=lambda i: history[i].objective)]
        elif finite:
            z = points[min(finite, key=lambda i: history[i].violation)]
    z = nlp.tighten(z)
    values, eps = nlp.decode(z)
    viols = nlp.violations(z)
    violated = tuple(dict.fromkeys(g.name for v, g in viols if v > _VIOL_TOL))
    twin_obj = float(z[len(nlp.names) + 1]) * nlp.tau0

    baseline_vals = {n: float(t) for n, t in zip(nlp.names, nlp.theta0)}
    baseline = problem.design(nlp.eps0, **baseline_vals)
    base_ev = evaluate(problem, baseline, scenarios=scenarios, references=references)
    try:
        design = problem.design(eps, **values)
    except ValueError as exc:     # e.g. eps above eps_max at a failed IPOPT point
        design = baseline
        worst = ", ".join(violated)
        msg = (f"IPOPT {status}; binding specs: {worst or 'none'}; its point {values}, eps={eps:.4g} "
               f"has no design ({exc}); returning the start")
        values, eps = baseline_vals, nlp.eps0
        return TuneResult(False, msg, values.get("kp"), values.get("wz"), eps, FrozenMap(values), design,
                          base_ev.objective, base_ev.objective, base_ev.specs_met, base_ev, base_ev,
                          twin_obj, math.nan, iters, tuple(history),
                          time.perf_counter() - t0,
                          violated,
                          working_set=tuple(sizes), n_rows=nlp.ubg.size)
    ev = evaluate(problem, design, scenarios=scenarios, references=references)
    reasons = []
    try:
        gerr = gradient_check(nlp, z)
    except RuntimeError as exc:     # a finite-difference point has no evaluation
        gerr = math.nan
        reasons.append(f"gradient check failed: {str(exc).splitlines()[-1][:200]}")
    gap = {}
    for key, v in nlp.twin_max_errors(z).items():
        s_, r_ = key.split("/")
        gap[key] = float(ev.metrics[s_][r_]["max_abs_error"]) - v

    if status not in _OK_STATUS:
        worst = [f"{g.name} ({g.scenario or 'all'}{'/' + g.reference if g.reference else ''}: "
                 f"{v:+.3g} above its scaled limit)" for v, g in viols if v > 1e-6][:3]
        reasons.append(f"IPOPT did not converge ({status})"
                       + (f"; binding specs (most violated at the best point found): {', '.join(worst)}"
                          if worst else ""))
    if not ev.specs_met:
        reasons.append("exact-simulator validation misses: " + ", ".join(repr(c) for c in ev.failed()[:4]))
    if ev.objective >= base_ev.objective:
        reasons.append(f"objective {ev.objective:.4g} is not better than the start's {base_ev.objective:.4g}")
    success = status in _OK_STATUS and ev.specs_met
    if status in _OK_STATUS:
        binding = tuple(dict.fromkeys(g.name for v, g in viols if v > -1e-3 and not g.name.endswith("_epigraph")))
    else:
        binding = violated
    if success:
        active = [g.name + (f" ({g.scenario})" if g.scenario else "") for v, g in viols
                  if v > -1e-3 and not g.name.endswith("_epigraph")]
        worst = max(((m["max_abs_error"], s) for s, refs in ev.metrics.items() for r, m in refs.items()
                     if r != "loop" and problem.reference(r).type != "step"), default=(math.nan, "-"))[1]
        at_bound = [f"{n} at its {'lower' if abs(z[i] - nlp.lbz[i]) < 1e-6 else 'upper'} bound"
                    for i, n in enumerate(nlp.names + ("eps",))
                    if min(abs(z[i] - nlp.lbz[i]), abs(z[i] - nlp.ubz[i])) < 1e-6]
        message = (f"IPOPT {status}; active constraints: {', '.join(dict.fromkeys(active)) or 'none'}"
                   + (f"; {', '.join(at_bound)}" if at_bound else "")
                   + f"; worst trajectory error in scenario {worst}")
        if reasons:
            message += "; " + "; ".join(reasons)
    else:
        message = "; ".join(reasons)
    return TuneResult(success=success, message=message, kp=values.get("kp"), wz=values.get("wz"), eps=eps,
                      values=FrozenMap(values), design=design, objective=ev.objective,
                      baseline_objective=base_ev.objective, specs_met=ev.specs_met, validation=ev,
                      baseline_validation=base_ev, twin_objective=twin_obj, grad_check_error=gerr,
                      iterations=iters, history=tuple(history),
                      wall_time=time.perf_counter() - t0, binding=binding, twin_gap=FrozenMap(gap),
                      working_set=tuple(sizes), n_rows=nlp.ubg.size)
