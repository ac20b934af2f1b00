r"""Smooth simulation twin of the sampled-data servo loop, in CasADi.

The twin is the differentiable stand-in for the exact simulator
(:func:`hinfopt.simulation.simulate`) inside the tuner. It simulates the same
loop (DESIGN.md, "Friction and the servo model"; :mod:`hinfopt.problems`):

.. math::

    T\,\dot\omega + \omega = k\,(\mathrm{sat}_δ(u) − f_v(\omega) − s(\theta)),
    \qquad \dot\theta = \omega,

sampled every ``Ts`` (ZOH of the controller output, optional one-sample
computation delay), with the discrete controller ``x⁺ = A_d x + B_d e``,
``u = C_d x + D_d e``, ``e = r − θ``, and two smoothings:

* friction: the sign of the velocity becomes ``tanh(ω/v)`` with the documented
  velocity scale ``v`` (:attr:`TwinSettings.velocity_scale`); the level is the
  model's sliding curve (Coulomb, Karnopp's Coulomb level, Stribeck's curve
  ``F_c + (F_s − F_c) e^{−(ω/v_s)²}``, LuGre's steady-state curve). The twin
  cannot stick: it creeps at speeds ~ ``v`` where the exact loop sticks;
  that is why steady-state error is constrained through the dead band
  ``f_static/|K(0)|`` instead (see :mod:`hinfopt.tuning`);
* saturation: ``sat_δ(u) = (√((u+U)² + δ²) − √((u−U)² + δ²))/2``, which tends
  to ``clip(u, −U, U)`` as ``δ → 0`` (error ≤ ``δ²/(4(U−|u|))`` inside).

Quantization is left out of the twin (kept in validation on the exact
simulator). Between samples the plant is integrated by fixed-step RK4 with
``substeps`` steps, chosen (unless given) so that the step is inside RK4's
stability region for the stiffest friction slope ``k F_s/(T v)``. The loop
over samples is one CasADi ``mapaccum``, so the graph size does not grow
with the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .friction import CoulombViscous, Karnopp, LuGre, Stribeck

__all__ = ["TwinSettings", "TwinLoop", "twin_loop", "pack_controller", "smooth_saturation", "smooth_friction"]


@dataclass(frozen=True)
class TwinSettings:
    """Smoothing scales of the twin.

    Parameters
    ----------
    velocity_scale : float
        ``v`` in ``tanh(ω/v)``, rad/s (> 0). Default 1e-3: a fifth of the
        built-in problem's Stribeck velocity (5e-3) and a sixth of the
        Coulomb creep speed ``k F_c`` = 6e-3 rad/s.
    saturation_scale : float
        ``δ`` of the smooth saturation, V (> 0). Default 0.02 (gain error
        ``δ²/2U²`` = 8e-6 at small signals for U = 5 V).
    substeps : int or None
        RK4 steps per sample; None chooses the smallest number with
        ``h λ ≤ 2`` for ``λ = (1 + k F_s / v)/T`` (RK4 is stable up to 2.78)
        and ``h ≤ T/10`` (accuracy on the mechanical time constant).
    """

    velocity_scale: float = 1e-3
    saturation_scale: float = 0.02
    substeps: int | None = None

    def __post_init__(self):
        for name in ("velocity_scale", "saturation_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"TwinSettings: {name}={v!r} must be a finite number > 0")
        if self.substeps is not None and (not isinstance(self.substeps, int) or self.substeps < 1):
            raise ValueError(f"TwinSettings: substeps={self.substeps!r} must be a positive int or None")


def smooth_saturation(u, U: float, delta: float):
    """``(√((u+U)²+δ²) − √((u−U)²+δ²))/2``: odd, smooth, → ``clip(u, −U, U)`` as δ → 0."""
    return 0.5 * (ca.sqrt((u + U) ** 2 + delta ** 2) - ca.sqrt((u - U) ** 2 + delta ** 2))


def _levels(friction) -> tuple[float, float, float, float]:
    """``(F_c, F_s, v_s, b)`` of the sliding curve ``(F_c + (F_s−F_c)e^{−(ω/v_s)²}) sgn ω + b ω``."""
    if isinstance(friction, (Stribeck, LuGre)):      # LuGre: its steady-state (Stribeck) curve
        return friction.coulomb, friction.static, friction.stribeck_velocity, friction.viscous
    if isinstance(friction, (Karnopp, CoulombViscous)):  # sliding at the Coulomb level
        return friction.coulomb, friction.coulomb, 1.0, friction.viscous
    raise TypeError(f"friction must be a hinfopt.friction model, got {friction!r}")


def smooth_friction(omega, fc, fs, vs, b, v: float):
    """Smooth sliding friction ``(F_c + (F_s−F_c) e^{−(ω/v_s)²}) tanh(ω/v) + b ω`` (V)."""
    return (fc + (fs - fc) * ca.exp(-(omega / vs) ** 2)) * ca.tanh(omega / v) + b * omega


@dataclass(frozen=True)
class TwinLoop:
    """The twin of one problem, scenario and reference.

    ``function`` maps ``(Ad, Bd, Cd, Dd)`` of a discrete controller (negative
    feedback, ``u = K e``) to ``(e, theta, u)``, each ``1 × N`` on the sample
    grid ``t = k Ts``, ``k = 0 … N−1`` (values *at* the sampling instants,
    before the sample's control is applied). ``step`` is the SX map of one
    sample, ``(x_k, r_k, p) → (x_{k+1}, [e_k, θ_k, u_k])`` with ``p`` the packed
    controller (:func:`pack_controller`); :meth:`sensitivity` builds on it.
    """

    scenario: str
    reference: str
    t: np.ndarray
    r: np.ndarray
    n_controller: int
    substeps: int
    settings: TwinSettings
    function: ca.Function
    step: ca.Function

    def __call__(self, Ad, Bd, Cd, Dd) -> dict[str, np.ndarray]:
        """Numeric run: arrays ``t, r, e, theta, u``."""
        e, th, u = self.function(Ad, Bd, Cd, Dd)
        return {"t": self.t, "r": self.r, "e": np.array(e).ravel(), "theta": np.array(th).ravel(),
                "u": np.array(u).ravel()}

    def sensitivity(self, n_dir: int) -> ca.Function:
        r"""``(p, P) → (e, E)``: the error ``e`` (1 × N) of the controller ``p`` (packed by
        :func:`pack_controller`) and its forward sensitivities ``E = (∂e/∂p) P`` (``n_dir × N``)
        for the seeds ``P`` (``n_p × n_dir``, e.g. ``dp/dx`` of some parameters ``x``).

        One ``mapaccum`` of the step augmented with the state sensitivities
        ``S_{k+1} = (∂f/∂x) S_k + (∂f/∂p) P``, ``S_0 = 0`` (CasADi ``jtimes`` on the SX step):
        nominal run and directional derivatives in one pass, without re-running the nominal
        loop as CasADi's own forward mode of the ``mapaccum`` does."""
        x, rk, p = (ca.SX.sym(self.step.name_in(i), self.step.sparsity_in(i)) for i in range(3))
        S = ca.SX.sym("S", x.shape[0], n_dir)
        P = ca.SX.sym("P", p.shape[0], n_dir)
        nxt, y = self.step(x, rk, p)
        seeds = ca.vertcat(S, P)
        dnxt = ca.jtimes(nxt, ca.vertcat(x, p), seeds)
        de = ca.jtimes(y[0], ca.vertcat(x, p), seeds)
        aug = ca.Function("twin_step_sens", [ca.vertcat(x, ca.vec(S)), rk, p, P],
                          [ca.vertcat(nxt, ca.vec(dnxt)), ca.vertcat(y[0], de.T)])
        pm, Pm = ca.MX.sym("p", p.shape[0]), ca.MX.sym("P", p.shape[0], n_dir)
        _, ys = aug.mapaccum("twin_sens_loop", self.t.size)(
            ca.DM.zeros(x.shape[0] * (1 + n_dir), 1), ca.DM(self.r).T, pm, Pm)
        return ca.Function(f"{self.function.name()}_sens", [pm, Pm], [ys[0, :], ys[1:, :]],
                           ["p", "P"], ["e", "E"])


def pack_controller(Ad, Bd, Cd, Dd):
    """``p = [vec A_d; B_d; C_dᵀ; D_d]`` (column-major ``vec``), the twin's controller vector."""
    return ca.vertcat(ca.vec(Ad), Bd, Cd.T, Dd)


def _unpack(p, n: int):
    """Inverse of :func:`pack_controller` for an ``n``-state controller."""
    return ca.reshape(p[:n * n], n, n), p[n * n:n * n + n], p[n * n + n:n * n + 2 * n].T, p[-1]


def twin_loop(problem, *, scenario: str, reference: str, n_controller: int,
              settings: TwinSettings = TwinSettings(), duration: float | None = None) -> TwinLoop:
    """Build the smooth twin for ``problem`` in ``scenario`` following ``reference``.

    Parameters
    ----------
    problem : hinfopt.problems.Problem
        Plant, friction, actuator, sampling, scenarios and references.
    scenario, reference : str
        Names in ``problem.scenarios`` / ``problem.references``.
    n_controller : int
        State dimension of the discrete controller that will be passed in.
    settings : TwinSettings
        Smoothing scales and RK4 substeps.
    duration : float, optional
        Horizon in s; default the reference's ``duration``.

    Returns
    -------
    TwinLoop
    """
    sc = problem.scenario(scenario)
    ref = problem.reference(reference)
    if not isinstance(settings, TwinSettings):
        raise TypeError(f"settings must be a TwinSettings, got {settings!r}")
    if not isinstance(n_controller, int) or n_controller < 0:
        raise ValueError(f"n_controller={n_controller!r} must be an int >= 0")
    Ts = problem.Ts
    dur = ref.duration if duration is None else float(duration)
    if not (math.isfinite(dur) and dur >= Ts):
        raise ValueError(f"duration={duration!r} must be at least one sample (Ts={Ts})")
    N = int(round(dur / Ts)) + 1          # the exact simulator's grid
    t = Ts * np.arange(N)
    r = np.asarray(ref(t), float)

    k = problem.plant_params.gain * sc.gain_scale
    T = problem.plant_params.time_constant * sc.time_constant_scale
    fc, fs, vs, b = (x * sc.friction_scale if i != 2 else x
                     for i, x in enumerate(_levels(problem.friction)))
    U = problem.actuator.saturation
    s0, srate = sc.spring_torque_start, sc.spring_rate
    v, delta = settings.velocity_scale, settings.saturation_scale
    if settings.substeps is None:
        lam = (1.0 + k * (max(fs, fc) / v + b)) / T
        M = max(2, int(math.ceil(Ts * lam / 2.0)), int(math.ceil(10.0 * Ts / T)))
    else:
        M = settings.substeps
    h = Ts / M
    delay = problem.sampling.computation_delay

    n = n_controller
    th, om = ca.SX.sym("theta"), ca.SX.sym("omega")
    xk = ca.SX.sym("xk", n)
    up = ca.SX.sym("u_prev", 1 if delay else 0)
    rk = ca.SX.sym("r")
    p = ca.SX.sym("p", n * n + 2 * n + 1)
    Ad, Bd, Cd, Dd = _unpack(p, n)

    ek = rk - th
    uk = Cd @ xk + Dd * ek
    u_hold = up[0] if delay else uk
    ua = smooth_saturation(u_hold, U, delta)

    def rhs(thv, omv):
        f = smooth_friction(omv, fc, fs, vs, b, v)
        return omv, (k * (ua - f - (s0 + srate * thv)) - omv) / T

    x1, x2 = th, om
    for _ in range(M):
        k1 = rhs(x1, x2)
        k2 = rhs(x1 + h / 2 * k1[0], x2 + h / 2 * k1[1])
        k3 = rhs(x1 + h / 2 * k2[0], x2 + h / 2 * k2[1])
        k4 = rhs(x1 + h * k3[0], x2 + h * k3[1])
        x1 = x1 + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        x2 = x2 + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    state = ca.vertcat(th, om, xk, up)
    nxt = ca.vertcat(x1, x2, Ad @ xk + Bd * ek, uk if delay else ca.SX(0, 1))
    step = ca.Function("twin_step", [state, rk, p], [nxt, ca.vertcat(ek, th, uk)])

    Adm, Bdm = ca.MX.sym("Ad", n, n), ca.MX.sym("Bd", n, 1)
    Cdm, Ddm = ca.MX.sym("Cd", 1, n), ca.MX.sym("Dd", 1, 1)
    _, ys = step.mapaccum("twin_loop", N)(ca.DM.zeros(state.shape[0], 1), ca.DM(r).T,
                                           pack_controller(Adm, Bdm, Cdm, Ddm))
    fun = ca.Function(f"twin_{scenario}_{reference}", [Adm, Bdm, Cdm, Ddm],
                      [ys[0, :], ys[1, :], ys[2, :]], ["Ad", "Bd", "Cd", "Dd"], ["e", "theta", "u"])
    return TwinLoop(scenario=scenario, reference=reference, t=t, r=r, n_controller=n, substeps=M,
                    settings=settings, function=fun, step=step)
