r"""Smooth simulation twin of the sampled-data loop of any :class:`~hinfopt.mechanism.Mechanism`, in CasADi.

The twin is the differentiable stand-in for the exact simulator
(:func:`hinfopt.simulation.simulate`) inside the tuner. It simulates the same
loop (``docs/design.md``, "Friction and the servo model"): the mechanism of
the scenario (``problem.mechanism(scenario)``)

.. math::

    \dot x = A x + B\,\mathrm{sat}_δ(u) + d − \sum_i b_i\,\tilde f_i(c_i^\mathsf{T} x),
    \qquad y = C x,

sampled every ``Ts`` (ZOH of the controller output, optional one-sample
computation delay), with the discrete controller ``x_K⁺ = A_d x_K + B_d w``,
``u = C_d x_K + D_d w + u_ff``, where the controller input is ``w = e = r − y``
for a 1-DOF design (negative feedback) and ``w = [r; y]`` for a 2-DOF design
(``K = [K_r, −K_y]``; ``docs/design.md``, "Conventions"), and ``u_ff`` is the
problem's trajectory feedforward (``[feedforward]``, below; matrices: any
number of inputs and outputs), and two smoothings:

* friction, per surface: the sign of the sliding velocity ``v_i = c_iᵀ x``
  becomes ``tanh(v_i/v)`` with the velocity scale ``v``
  (:attr:`TwinSettings.velocity_scale`); the level is the model's sliding curve
  (Coulomb, Karnopp's Coulomb level, Stribeck's curve
  ``F_c + (F_s − F_c) e^{−(v_i/v_s)²}``, LuGre's steady-state curve), plus its
  viscous term. The twin cannot stick: it creeps at speeds ~ ``v`` where the
  exact loop sticks; that is why steady-state error is constrained through
  the dead band ``f_static/|K(0)|`` instead (see :mod:`hinfopt.tuning`);
* saturation, per input: ``sat_δ(u) = (√((u+U)² + δ²) − √((u−U)² + δ²))/2``,
  which tends to ``clip(u, −U, U)`` as ``δ → 0`` (error ≤ ``δ²/(4(U−|u|))`` inside).

Feedforward: ``u_ff,k = K_v ṙ(τ_k) + K_a r̈(τ_k) + k_c ∘ sgn ṙ(τ_k)`` with the
reference's analytic derivatives (``Reference.derivative``; a step's are zero) at ``τ_k = t_k + Ts/2``
(``+ Ts`` with a computation delay), the middle of the interval over which the
hold applies the sample's input — the definition of
``Problem.feedforward_signal`` (``docs/problem-files.md``, ``[feedforward]``).
The signals ``ṙ, r̈, sgn ṙ`` are fixed by the reference; the gains
``(K_v, K_a, k_c)`` are an input of the twin (:func:`pack_feedforward`), so that
they can be CasADi symbols (tuned).

Quantization is left out of the twin (kept in validation on the exact
simulator); the mechanism must have ``D = 0`` (a sampled measurement does not
see the input of its own sample). Between samples the plant is integrated by
fixed-step RK4 with ``substeps`` steps, chosen (unless given) so that
``h λ ≤ 2`` for the stiffest slope ``λ = ρ(A) + Σ_i |c_iᵀ b_i| (F_{s,i}/v + b_{v,i})``
(``ρ`` the spectral radius; RK4 is stable up to 2.78 on the real axis) and
``h ρ(A) ≤ 1/10`` (accuracy on the mechanical time constants and resonances). The loop over samples is one CasADi
``mapaccum``, so the graph size does not grow with the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .friction import CoulombViscous, Karnopp, LuGre, Stribeck

__all__ = ["TwinSettings", "TwinLoop", "twin_loop", "pack_controller", "pack_feedforward", "smooth_saturation",
           "smooth_friction"]


@dataclass(frozen=True)
class TwinSettings:
    """Smoothing scales of the twin.

    Parameters
    ----------
    velocity_scale : float
        ``v`` in ``tanh(v_i/v)``, in the units of the sliding velocities (rad/s
        or m/s; > 0). Default 1e-3: a fifth of the built-in problem's Stribeck
        velocity (5e-3) and a sixth of the Coulomb creep speed ``k F_c`` = 6e-3 rad/s.
    saturation_scale : float
        ``δ`` of the smooth saturation, V (> 0). Default 0.02 (gain error
        ``δ²/2U²`` = 8e-6 at small signals for U = 5 V).
    substeps : int or None
        RK4 steps per sample; None chooses them from the stiffest slope (module docstring).
    """

    velocity_scale: float = 1e-3
    saturation_scale: float = 0.02
    substeps: int | None = None

    def __post_init__(self):
        for name in ("velocity_scale", "saturation_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"TwinSettings: {name}={v!r} must be a finite number > 0")
        if self.substeps is not None and (not isinstance(self.substeps, int) or isinstance(self.substeps, bool)
                                          or self.substeps < 1):
            raise ValueError(f"TwinSettings: substeps={self.substeps!r} must be a positive int or None")

    def to_dict(self) -> dict:
        """Plain JSON types."""
        return {"velocity_scale": float(self.velocity_scale), "saturation_scale": float(self.saturation_scale),
                "substeps": self.substeps}


def smooth_saturation(u, U: float, delta: float):
    """``(√((u+U)²+δ²) − √((u−U)²+δ²))/2``: odd, smooth, → ``clip(u, −U, U)`` as δ → 0."""
    return 0.5 * (ca.sqrt((u + U) ** 2 + delta ** 2) - ca.sqrt((u - U) ** 2 + delta ** 2))


@dataclass(frozen=True)
class _SlidingCurve:
    """``(F_c + (F_s−F_c) e^{−(v/v_s)²}) sgn v + b v``: the sliding curve of a friction model."""

    coulomb: float
    static: float
    stribeck_velocity: float
    viscous: float


def _sliding_curve(law) -> _SlidingCurve:
    """The sliding curve of a :mod:`hinfopt.friction` model (LuGre: its steady-state curve)."""
    if isinstance(law, (Stribeck, LuGre)):
        return _SlidingCurve(law.coulomb, law.static, law.stribeck_velocity, law.viscous)
    if isinstance(law, (Karnopp, CoulombViscous)):      # sliding at the Coulomb level
        return _SlidingCurve(law.coulomb, law.coulomb, 1.0, law.viscous)
    raise TypeError(f"friction law must be a hinfopt.friction model, got {law!r}")


def smooth_friction(velocity, curve: _SlidingCurve, v: float):
    """Smooth sliding friction ``(F_c + (F_s−F_c) e^{−(v_i/v_s)²}) tanh(v_i/v) + b v_i``."""
    c = curve
    return ((c.coulomb + (c.static - c.coulomb) * ca.exp(-(velocity / c.stribeck_velocity) ** 2))
            * ca.tanh(velocity / v) + c.viscous * velocity)


@dataclass(frozen=True)
class TwinLoop:
    """The twin of one problem, scenario and reference.

    ``function`` maps ``(Ad, Bd, Cd, Dd)`` of a discrete controller (``n_controller``
    states, ``n_w`` inputs: the ``n_outputs`` errors ``e`` of a 1-DOF, negative-feedback
    controller ``u = K e``, or ``w = [r; y]`` of a 2-DOF one; ``n_inputs`` voltages out)
    — and, when the twin has feedforward, the packed gains ``ff``
    (:func:`pack_feedforward`) — to ``(e, y, u)``, ``n_outputs × N``, ``n_outputs × N``,
    ``n_inputs × N`` on the sample grid ``t = k Ts``, ``k = 0 … N−1`` (values *at* the
    sampling instants, before the sample's control is applied; ``u`` includes
    ``u_ff``). ``step`` is the SX map of one sample, ``(x_k, s_k, p) → (x_{k+1},
    [e_k; y_k; u_k])`` with ``s_k = [r_k; ṙ(τ_k); r̈(τ_k); sgn ṙ(τ_k)]`` (only ``r_k``
    without feedforward) and ``p`` the packed controller (:func:`pack_controller`)
    followed by the packed feedforward gains; :meth:`sensitivity` builds on it.
    ``r`` is ``N × n_outputs`` for a MIMO loop, ``(N,)`` for a SISO one.
    ``feedforward_gains`` are the problem's own (``problem.feedforward_gains()``,
    packed; empty without feedforward): the default ``ff`` of :meth:`__call__`.
    """

    scenario: str
    reference: str
    t: np.ndarray
    r: np.ndarray
    n_controller: int
    n_inputs: int
    n_outputs: int
    substeps: int
    settings: TwinSettings
    function: ca.Function
    step: ca.Function
    two_dof: bool = False
    signals: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    feedforward_gains: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def n_w(self) -> int:
        """Inputs of the controller: ``n_outputs`` (1-DOF, ``w = e``) or ``2 n_outputs`` (2-DOF, ``w = [r; y]``)."""
        return 2 * self.n_outputs if self.two_dof else self.n_outputs

    @property
    def has_feedforward(self) -> bool:
        """The twin adds ``u_ff`` (the problem has ``[feedforward]`` and it was not turned off)."""
        return self.feedforward_gains.size > 0

    def __call__(self, Ad, Bd, Cd, Dd, ff=None) -> dict[str, np.ndarray]:
        """Numeric run: arrays ``t, r, e, y, u`` (``e, y, u`` as ``(N,)`` for one channel,
        else ``(N, channels)``, like ``r``); ``ff`` the packed feedforward gains
        (default: the problem's own)."""
        args = [Ad, Bd, Cd, Dd]
        if self.has_feedforward:
            args.append(self.feedforward_gains if ff is None else ff)
        elif ff is not None:
            raise ValueError("ff: this twin has no feedforward (the problem has no [feedforward], or "
                             "twin_loop(..., feedforward=False))")
        e, y, u = (np.array(v).T for v in self.function(*args))
        one = lambda a: a[:, 0] if a.shape[1] == 1 else a
        return {"t": self.t, "r": self.r, "e": one(e), "y": one(y), "u": one(u)}

    def sensitivity(self, n_dir: int) -> ca.Function:
        r"""``(p, P) → (e, E)``: the errors ``e`` (``n_outputs × N``) of the controller ``p``
        (packed by :func:`pack_controller`, then the feedforward gains by
        :func:`pack_feedforward` when the twin has feedforward) and their forward sensitivities
        ``E = ((∂ vec e/∂p) P)ᵀ`` (``n_dir × n_outputs N``, column ``i + n_outputs k`` for
        output ``i`` at sample ``k``, as ``vec e``) for the seeds ``P`` (``n_p × n_dir``).

        One ``mapaccum`` of the step augmented with the state sensitivities
        ``S_{k+1} = (∂f/∂x) S_k + (∂f/∂p) P``, ``S_0 = 0`` (CasADi ``jtimes`` on the SX step):
        nominal run and directional derivatives in one pass, without re-running the nominal
        loop as CasADi's own forward mode of the ``mapaccum`` does."""
        x, rk, p = (ca.SX.sym(self.step.name_in(i), self.step.sparsity_in(i)) for i in range(3))
        q = self.n_outputs
        S = ca.SX.sym("S", x.shape[0], n_dir)
        P = ca.SX.sym("P", p.shape[0], n_dir)
        nxt, y = self.step(x, rk, p)
        seeds = ca.vertcat(S, P)
        dnxt = ca.jtimes(nxt, ca.vertcat(x, p), seeds)
        de = ca.jtimes(y[:q], ca.vertcat(x, p), seeds)          # q × n_dir
        aug = ca.Function("twin_step_sens", [ca.vertcat(x, ca.vec(S)), rk, p, P],
                          [ca.vertcat(nxt, ca.vec(dnxt)), ca.vertcat(y[:q], ca.vec(de.T))])
        pm, Pm = ca.MX.sym("p", p.shape[0]), ca.MX.sym("P", p.shape[0], n_dir)
        _, ys = aug.mapaccum("twin_sens_loop", self.t.size)(
            ca.DM.zeros(x.shape[0] * (1 + n_dir), 1), ca.DM(self.signals), pm, Pm)
        E = ca.reshape(ys[q:, :], n_dir, q * self.t.size)
        return ca.Function(f"{self.function.name()}_sens", [pm, Pm], [ys[:q, :], E], ["p", "P"], ["e", "E"])


def pack_controller(Ad, Bd, Cd, Dd):
    """``p = [vec A_d; vec B_d; vec C_dᵀ; vec D_d]`` (column-major ``vec``), the twin's controller
    vector (for SISO: ``[vec A_d; B_d; C_dᵀ; D_d]``)."""
    return ca.vertcat(ca.vec(Ad), ca.vec(Bd), ca.vec(Cd.T), ca.vec(Dd))


def pack_feedforward(velocity, acceleration, coulomb):
    """``[vec K_v; vec K_a; k_c]`` (column-major ``vec``; ``K_v, K_a`` are ``m × p``, ``k_c`` has
    ``m`` entries): the twin's feedforward-gain vector (numbers or CasADi expressions)."""
    if isinstance(velocity, (ca.MX, ca.SX)) or isinstance(acceleration, (ca.MX, ca.SX)) \
            or isinstance(coulomb, (ca.MX, ca.SX)):
        return ca.vertcat(ca.vec(velocity), ca.vec(acceleration), ca.vec(coulomb))
    return np.concatenate([np.asarray(velocity, float).reshape(-1, order="F"),
                           np.asarray(acceleration, float).reshape(-1, order="F"),
                           np.asarray(coulomb, float).reshape(-1)])


def _unpack(p, n: int, m: int, nw: int):
    """Inverse of :func:`pack_controller` for ``n`` states, ``nw`` inputs, ``m`` voltages out."""
    i = [0, n * n, n * n + n * nw, n * n + n * nw + m * n, n * n + n * nw + m * n + m * nw]
    return (ca.reshape(p[i[0]:i[1]], n, n), ca.reshape(p[i[1]:i[2]], n, nw),
            ca.reshape(p[i[2]:i[3]], n, m).T, ca.reshape(p[i[3]:i[4]], m, nw))


def _substeps(mech, curves, settings: TwinSettings, Ts: float) -> int:
    """RK4 steps per sample (module docstring): ``h λ ≤ 2`` and ``h ρ(A) ≤ 1/10``."""
    if settings.substeps is not None:
        return settings.substeps
    normA = float(np.max(np.abs(np.linalg.eigvals(mech.A))))
    lam = normA + sum(abs(float(s.velocity @ s.input))
                      * (max(c.static, c.coulomb) / settings.velocity_scale + c.viscous)
                      for s, c in zip(mech.surfaces, curves))
    return max(2, int(math.ceil(Ts * lam / 2.0)), int(math.ceil(10.0 * Ts * normA)))


def _feedforward_gains(problem, m: int, q: int) -> np.ndarray | None:
    """The problem's packed feedforward gains (:func:`pack_feedforward`), None without ``[feedforward]``."""
    if getattr(problem, "feedforward", None) is None:
        return None
    g = problem.feedforward_gains()
    kv = np.asarray(g.velocity, float).reshape(m, q)
    ka = np.asarray(g.acceleration, float).reshape(m, q)
    kc = np.asarray(g.coulomb, float).reshape(m)
    if np.any(kc != 0) and m != q:
        raise ValueError(f"feedforward coulomb={kc.tolist()}: k_c sgn(ṙ) is per axis and needs as many "
                         f"inputs as outputs ({m} inputs, {q} outputs)")
    return pack_feedforward(kv, ka, kc)


def twin_loop(problem, *, scenario: str, reference: str, n_controller: int,
              settings: TwinSettings = TwinSettings(), duration: float | None = None,
              two_dof: bool = False, feedforward: bool = True) -> TwinLoop:
    """Build the smooth twin for ``problem`` in ``scenario`` following ``reference``.

    Parameters
    ----------
    problem : hinfopt.problems.Problem
        Its ``mechanism(scenario)`` (plant, friction surfaces, saturation), sampling,
        references and ``[feedforward]``.
    scenario, reference : str
        Names in ``problem.scenarios`` / ``problem.references``.
    n_controller : int
        State dimension of the discrete controller that will be passed in.
    settings : TwinSettings
        Smoothing scales and RK4 substeps.
    duration : float, optional
        Horizon in s; default the reference's ``duration``.
    two_dof : bool
        The controller takes ``w = [r; y]`` (a 2-DOF design's ``K = [K_r, −K_y]``) instead
        of ``e = r − y``.
    feedforward : bool
        Add the problem's ``[feedforward]`` (when it has one) as ``u_ff`` (module docstring);
        False leaves it out, as ``simulate(..., feedforward=False)``.

    Returns
    -------
    TwinLoop

    Examples
    --------
    >>> from hinfopt.problems import load_problem
    >>> tw = twin_loop(load_problem("index_table"), scenario="nominal", reference="step", n_controller=2)
    >>> tw.substeps, tw.t.size
    (3, 1501)
    """
    ref = problem.reference(reference)
    problem.scenario(scenario)
    if not isinstance(settings, TwinSettings):
        raise TypeError(f"settings must be a TwinSettings, got {settings!r}")
    if isinstance(n_controller, bool) or not isinstance(n_controller, int) or n_controller < 0:
        raise ValueError(f"n_controller={n_controller!r} must be an int >= 0")
    for name, flag in (("two_dof", two_dof), ("feedforward", feedforward)):
        if not isinstance(flag, bool):
            raise TypeError(f"{name}={flag!r} must be True or False")
    mech = problem.mechanism(scenario)
    if np.any(mech.D != 0):
        raise ValueError(f"the mechanism of scenario {scenario!r} has a direct feedthrough D="
                         f"{mech.D.tolist()}; the twin needs y = C x (D = 0)")
    Ts = problem.Ts
    dur = ref.duration if duration is None else float(duration)
    if not (math.isfinite(dur) and dur >= Ts):
        raise ValueError(f"duration={duration!r} must be at least one sample (Ts={Ts})")
    N = int(round(dur / Ts)) + 1          # the exact simulator's grid
    t = Ts * np.arange(N)
    nx, m, q = mech.n_states, mech.n_inputs, mech.n_outputs
    r = np.asarray(ref(t), float)
    if r.size != N * q:
        raise ValueError(f"reference {reference!r} gives {r.shape} values; the mechanism has {q} outputs "
                         f"({N} samples)")
    delay = problem.sampling.computation_delay
    ff0 = _feedforward_gains(problem, m, q) if feedforward else None
    signals = r.reshape(N, q).T
    if ff0 is not None:
        tau = t + Ts / 2 + (Ts if delay else 0.0)
        V = np.asarray(ref.derivative(tau, 1), float).reshape(N, q)
        Acc = np.asarray(ref.derivative(tau, 2), float).reshape(N, q)
        signals = np.vstack([signals, V.T, Acc.T, np.sign(V).T])
    curves = [_sliding_curve(s.law) for s in mech.surfaces]
    v, delta = settings.velocity_scale, settings.saturation_scale
    M = _substeps(mech, curves, settings, Ts)
    h = Ts / M

    n = n_controller
    nw = 2 * q if two_dof else q
    npk = n * n + n * nw + m * n + m * nw
    nff = 0 if ff0 is None else ff0.size
    xp = ca.SX.sym("x", nx)
    xk = ca.SX.sym("xk", n)
    up = ca.SX.sym("u_prev", m if delay else 0)
    sk = ca.SX.sym("s", signals.shape[0])
    p = ca.SX.sym("p", npk + nff)
    Ad, Bd, Cd, Dd = _unpack(p, n, m, nw)
    A, B, C, dvec = ca.DM(mech.A), ca.DM(mech.B), ca.DM(mech.C), ca.DM(mech.d)

    rk = sk[:q]
    yk = C @ xp
    ek = rk - yk
    wk = ca.vertcat(rk, yk) if two_dof else ek
    uk = Cd @ xk + Dd @ wk
    if ff0 is not None:
        kv = ca.reshape(p[npk:npk + m * q], m, q)
        ka = ca.reshape(p[npk + m * q:npk + 2 * m * q], m, q)
        kc = p[npk + 2 * m * q:]
        Vk, Ak_, Sk = sk[q:2 * q], sk[2 * q:3 * q], sk[3 * q:]
        uk = uk + kv @ Vk + ka @ Ak_ + (kc * Sk if m == q else ca.SX.zeros(m, 1))
    u_hold = up if delay else uk
    ua = ca.vertcat(*[smooth_saturation(u_hold[j], float(mech.saturation[j]), delta) for j in range(m)])
    drive = B @ ua + dvec

    def rhs(x):
        dx = A @ x + drive
        for s, c in zip(mech.surfaces, curves):
            dx = dx - ca.DM(s.input) * smooth_friction(ca.dot(ca.DM(s.velocity), x), c, v)
        return dx

    x = xp
    for _ in range(M):
        k1 = rhs(x)
        k2 = rhs(x + h / 2 * k1)
        k3 = rhs(x + h / 2 * k2)
        k4 = rhs(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    state = ca.vertcat(xp, xk, up)
    nxt = ca.vertcat(x, Ad @ xk + Bd @ wk, uk if delay else ca.SX(0, 1))
    step = ca.Function("twin_step", [state, sk, p], [nxt, ca.vertcat(ek, yk, uk)])

    Adm, Bdm = ca.MX.sym("Ad", n, n), ca.MX.sym("Bd", n, nw)
    Cdm, Ddm = ca.MX.sym("Cd", m, n), ca.MX.sym("Dd", m, nw)
    ins, names = [Adm, Bdm, Cdm, Ddm], ["Ad", "Bd", "Cd", "Dd"]
    pk = pack_controller(Adm, Bdm, Cdm, Ddm)
    if ff0 is not None:
        ffm = ca.MX.sym("ff", nff)
        ins, names, pk = ins + [ffm], names + ["ff"], ca.vertcat(pk, ffm)
    _, ys = step.mapaccum("twin_loop", N)(ca.DM.zeros(state.shape[0], 1), ca.DM(signals), pk)
    fun = ca.Function(f"twin_{scenario}_{reference}", ins,
                      [ys[:q, :], ys[q:2 * q, :], ys[2 * q:, :]], names, ["e", "y", "u"])
    return TwinLoop(scenario=scenario, reference=reference, t=t, r=r, n_controller=n, n_inputs=m,
                    n_outputs=q, substeps=M, settings=settings, function=fun, step=step, two_dof=two_dof,
                    signals=signals, feedforward_gains=np.zeros(0) if ff0 is None else ff0)
