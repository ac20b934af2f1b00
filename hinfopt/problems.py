r"""Problem files: a servo, its weights, the rig's nonlinearities, references, scenarios, specs.

A problem file is TOML (never code: nothing in it is evaluated). Every field is
validated at load time; an unknown key (``unknown key 'saturaton' in
[actuator] (did you mean 'saturation'?)``), a wrong type or an invalid
physical value raises :class:`ProblemError` (a ``ValueError``) whose message
names the field path (``scenarios.load.time_constant_scale``), the value
received and what is allowed. The complete file format is
``docs/problem-files.md``; the conventions (units, signs) are
``docs/design.md``, "Conventions".

Plant forms (``[plant] type``)
------------------------------
Every form resolves, per scenario, to a :class:`~hinfopt.mechanism.Mechanism`
``ẋ = A x + B sat(u) + d − Σ_i b_i f_i(c_iᵀ x)``, ``y = C x + D sat(u)``
(:meth:`Problem.mechanism`), and to its linear part (:attr:`Problem.plant`,
:meth:`Problem.plant_for`), always built in state space.

``rigid`` (the default) — Choi & Kim (1996) eq. (19), every force-like
quantity in amplifier volts (``docs/design.md``, "Friction and the servo model"):

.. math::

    T\,\dot\omega + \omega = k\,(\mathrm{sat}(u) - f - s(\theta)),\qquad \dot\theta = \omega,

fields ``gain`` ``k`` (rad/s per V), ``time_constant`` ``T`` (s); states
``(θ, ω)``; friction ``[friction]`` (V) on the surface ``"table"``.

``two_mass`` — motor and load inertia coupled by a shaft or belt of stiffness
``k_s`` and damping ``d_s``; SI units, forces in N m, angles in rad:

.. math::

    J_m \dot\omega_m &= k_t\,\mathrm{sat}(u) - k_s(\theta_m - \theta_l) - d_s(\omega_m - \omega_l)
                       - b_m \omega_m - f_m(\omega_m),\\
    J_l \dot\omega_l &= k_s(\theta_m - \theta_l) + d_s(\omega_m - \omega_l) - b_l \omega_l
                       - f_l(\omega_l) - s(\theta_l),

states ``(θm, ωm, θl, ωl)``, output ``θm`` (``measured = "motor"``) or ``θl``
(``"load"``). Fields: ``motor_inertia`` ``J_m`` and ``load_inertia`` ``J_l``
(kg m²), ``stiffness`` ``k_s`` (N m/rad), ``shaft_damping`` ``d_s``,
``motor_damping`` ``b_m``, ``load_damping`` ``b_l`` (N m s/rad, default 0),
``torque_constant`` ``k_t`` (amplifier + motor, N m per V), ``measured``.
Friction ``[friction.motor]`` and/or ``[friction.load]`` (N m); the spring
``s(θl)`` of a scenario acts on the load (N m). Undamped resonance
``ω_r = sqrt(k_s (J_m + J_l)/(J_m J_l))``, anti-resonance ``ω_a = sqrt(k_s/J_l)``.

``state_space`` — ``A, B, C, D`` as lists of rows (inputs in V, outputs in
rad), SISO or MIMO (``D`` defaults to zeros). One friction surface:
``friction_input`` (``b``, n numbers: ``ẋ`` gets ``− b f``) and
``friction_velocity`` (``c``, n numbers: ``v = c x``) in ``[plant]``, its law
in ``[friction]``; several: ``[[plant.friction_surfaces]]`` tables with
``name``, ``input``, ``velocity``, each law in ``[friction.NAME]``.
``velocity·input > 0`` is required (the force decelerates its own surface).

``transfer_function`` — ``num``, ``den`` (SISO, V → rad, descending powers,
proper), realized in controllable canonical form: with
``den = a_n (s^n + α_{n-1} s^{n-1} + … + α_0)``, ``num/a_n = β_n s^n + … + β_0``,

.. math::

    A = \begin{bmatrix} 0 & 1 & & \\ & & \ddots & \\ & & & 1 \\
        -\alpha_0 & -\alpha_1 & \cdots & -\alpha_{n-1}\end{bmatrix},\quad
    B = e_n,\quad C = (\beta_0 - \alpha_0\beta_n, …, \beta_{n-1} - \alpha_{n-1}\beta_n),\quad D = \beta_n.

Friction ``[friction]``, if any, is input-equivalent as in the paper (in V,
entering through ``B``); its sliding velocity is ``θ̇ = C A x``, which needs a
strictly proper plant of relative degree ≥ 2 (``C B = 0``) and ``C A B > 0``.

Friction surfaces are named ``"table"`` (rigid), ``"motor"`` and ``"load"``
(two_mass), ``"plant"`` (state_space with ``friction_input``), the
``name`` of each ``[[plant.friction_surfaces]]`` entry, and ``"input"``
(transfer_function); :meth:`Problem.mechanism` keeps that name on each
:class:`~hinfopt.mechanism.FrictionSurface`.

Refused in every form: wrong shapes, non-finite entries, absurd magnitudes
(nonzero values outside 1e-12..1e12), unstable hidden modes (uncontrollable
or unobservable modes that are not asymptotically stable: a controller
cannot stabilize them and a transfer function would hide them), friction on a
surface the plant does not have.

Scenario fields per form: rigid ``time_constant_scale``, ``gain_scale``,
``friction_scale`` and the spring ``spring_torque_start/end``,
``spring_end_angle`` (V); two_mass ``load_inertia_scale``, ``stiffness_scale``,
``gain_scale`` (``k_t``), ``friction_scale`` and the load spring (N m);
state_space ``gain_scale`` (``B`` and ``D`` times it), ``friction_scale`` and
replacement matrices ``A``, ``B``, ``C``, ``D``; transfer_function
``gain_scale``, ``friction_scale``.

Two degrees of freedom and feedforward
--------------------------------------
``[two_dof]`` (``rho``, ``reference_model``) makes :meth:`Problem.design`
return ``hinfopt.twodof.ncfsyn_2dof(G, W1, W2, T_ref=..., rho=..., eps=...)``,
a controller ``u = K_r r − K_y y``. ``[feedforward]`` adds
``u_ff = k_v ṙ + k_a r̈ + k_c sgn(ṙ)`` (:meth:`Problem.feedforward_signal`)
with the gains of :meth:`Problem.feedforward_gains`: for ``type = "model"``
the Taylor coefficients of the nominal plant's inverse (rigid servo:
``u_ff = (ṙ + T r̈)/k``), evaluated at the middle of each hold interval.

Tunable parameters
------------------
:meth:`Problem.parameters` names every tunable value: ``"W1.kp"``,
``"W1.notch.wn"`` (product weight, factor label), ``"W1.axis2.kp"`` (diagonal
weight), ``"W2.wp"``, ``"eps"``; with ``[two_dof]`` ``"two_dof.rho"`` and
``"two_dof.bandwidth"``; with ``[feedforward]`` ``"feedforward.velocity"`` and
``"feedforward.acceleration"`` (scale factors on ``k_v``, ``k_a``). A bare or
partial name (``"kp"``, ``"notch.wn"``, ``"rho"``) is accepted wherever it
matches exactly one full name.

Built-in names (``"index_table"``) resolve to the TOML files shipped in the
package ``hinfopt.builtin_problems`` (the top-level ``problems/`` folder), so
they work after a non-editable install.

Examples
--------
>>> p = load_problem("index_table")
>>> p.Ts, p.plant_params.gain, p.weights.W1.kp, p.plant_form
(0.002, 1.52, 70.0, 'rigid')
>>> p.parameters()
{'W1.kp': 70.0, 'W1.wz': 105.0, 'eps': 0.53}
>>> q = load_problem("index_table_2dof")
>>> q.two_dof.rho, q.feedforward_gains().acceleration.round(6).tolist()
(2.0, [[0.005921]])
"""

from __future__ import annotations

import dataclasses
import math
import stat
import sys
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import control
import numpy as np
import scipy.linalg

from .checks import FrozenMap, ProblemError, Table
from .friction import FRICTION_MODELS, FrictionModel, friction_from_table
from .mechanism import FrictionSurface, Mechanism, rigid_mechanism
from .pid import ANTI_WINDUP, PID
from .weights import SIMPLE_WEIGHTS, DiagonalWeight, ProductWeight

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

__all__ = [
    "ProblemError",
    "load_problem",
    "builtin_problems",
    "Problem",
    "PlantParams",
    "TwoMassParams",
    "StateSpaceParams",
    "TransferFunctionParams",
    "SurfaceSpec",
    "Weights",
    "Synthesis",
    "Sampling",
    "Actuator",
    "Sensor",
    "Reference",
    "Scenario",
    "Specs",
    "Tuning",
    "ObjectiveTerm",
    "ReferenceModel",
    "TwoDof",
    "Feedforward",
    "FeedforwardGains",
    "SPEC_NAMES",
    "PLANT_FORMS",
    "WEIGHT_TYPES",
    "FrozenMap",
]

PLANT_FORMS = ("rigid", "two_mass", "state_space", "transfer_function")
# Weight parametrizations a problem file may name, by their ``type`` string.
WEIGHT_TYPES: Mapping[str, type] = FrozenMap({**SIMPLE_WEIGHTS, "diagonal": DiagonalWeight})
SAMPLING_METHODS = ("tustin", "zoh", "foh")  # what hinfopt.discretize accepts
REFERENCE_TYPES = ("step", "quintic")
REFERENCE_MODEL_TYPES = ("first_order", "second_order")
FEEDFORWARD_TYPES = ("model", "gains")
SPEC_NAMES = ("trajectory_max_error", "step_settling_time", "settling_band",
              "step_overshoot", "steady_state_error", "limit_cycle_amplitude")
# objective metrics computed from a run's error signal by hinfopt.evaluation, besides the simulator's
INTEGRAL_METRICS = ("iae", "ise")
# the old single-string objectives (spec names) -> (metric, reference type they are judged on)
_SPEC_OBJECTIVES = {"trajectory_max_error": ("max_abs_error", "quintic"),
                    "step_settling_time": ("settling_time", "step"),
                    "steady_state_error": ("steady_state_error", "step"),
                    "step_overshoot": ("overshoot", "step")}
# relative rank tolerance of the hidden-mode (PBH) test
_PBH_RTOL = 1e-9


def _rows(M) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in r) for r in np.atleast_2d(np.asarray(M, float)))


def _arr(rows) -> np.ndarray:
    return np.array(rows, dtype=float)


def _plain(v):
    """A value as plain JSON types (tuples -> lists, non-finite floats -> None)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if hasattr(v, "to_dict"):
        return v.to_dict()
    if dataclasses.is_dataclass(v):          # friction laws, PID: their fields (a law with its model name)
        out = {"model": v.kind} if isinstance(getattr(v, "kind", None), str) else {}
        return {**out, **{f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}}
    return v


class _Record:
    """``to_dict`` for the frozen section records (plain JSON types)."""

    def to_dict(self) -> dict:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


# ------------------------------------------------------------------- plant records
@dataclass(frozen=True)
class PlantParams(_Record):
    """[plant] type = "rigid": ``G(s) = gain / (s (time_constant s + 1))``, volts -> rad (paper eq. (19))."""

    gain: float
    time_constant: float


@dataclass(frozen=True)
class TwoMassParams(_Record):
    """[plant] type = "two_mass" (equations, names and units in the module docstring)."""

    motor_inertia: float
    load_inertia: float
    stiffness: float
    shaft_damping: float
    torque_constant: float
    motor_damping: float = 0.0
    load_damping: float = 0.0
    measured: str = "load"

    @property
    def resonance(self) -> float:
        """Undamped resonance ``sqrt(k_s (J_m + J_l)/(J_m J_l))``, rad/s."""
        Jm, Jl = self.motor_inertia, self.load_inertia
        return math.sqrt(self.stiffness * (Jm + Jl) / (Jm * Jl))

    @property
    def antiresonance(self) -> float:
        """Undamped anti-resonance ``sqrt(k_s/J_l)``, rad/s (a zero of ``θm/u``)."""
        return math.sqrt(self.stiffness / self.load_inertia)


@dataclass(frozen=True)
class SurfaceSpec(_Record):
    """A declared friction surface of a state-space plant: ``ẋ`` gets ``− input f(velocity · x)``."""

    name: str
    input: tuple[float, ...]
    velocity: tuple[float, ...]


@dataclass(frozen=True)
class StateSpaceParams(_Record):
    """[plant] type = "state_space": matrices as tuples of rows, and the declared friction surfaces."""

    A: tuple
    B: tuple
    C: tuple
    D: tuple
    surfaces: tuple[SurfaceSpec, ...] = ()


@dataclass(frozen=True)
class TransferFunctionParams(_Record):
    """[plant] type = "transfer_function": ``num``, ``den`` in descending powers of s (V -> rad)."""

    num: tuple[float, ...]
    den: tuple[float, ...]

    def realization(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Controllable canonical form (module docstring): ``(A, B, C, D)``."""
        den = np.asarray(self.den, float)
        num = np.asarray(self.num, float)
        n = den.size - 1
        alpha = den[1:] / den[0]                       # α_{n-1}, ..., α_0
        beta = np.concatenate([np.zeros(n + 1 - num.size), num]) / den[0]   # β_n, ..., β_0
        A = np.zeros((n, n))
        A[:-1, 1:] = np.eye(n - 1)
        A[-1, :] = -alpha[::-1]
        B = np.zeros((n, 1))
        B[-1, 0] = 1.0
        C = (beta[1:] - alpha * beta[0])[::-1][None, :]
        return A, B, C, np.array([[beta[0]]])


# ---------------------------------------------------------------------- sections
@dataclass(frozen=True)
class Weights(_Record):
    """[weights]: the loop-shaping weights ``W1`` (input) and optional ``W2`` (output), ``Gs = W2 G W1``."""

    W1: Any
    W2: Any = None

    def values(self) -> dict[str, float]:
        """The parameters of W1 by their names in W1 (e.g. ``{'kp': 70.0, 'wz': 105.0}``)."""
        return self.W1.values()


@dataclass(frozen=True)
class Synthesis(_Record):
    """[synthesis]: exactly one of ``eps`` (absolute margin) or ``gamma_rel``."""

    eps: float | None = None
    gamma_rel: float | None = None


@dataclass(frozen=True)
class Sampling(_Record):
    """[sampling]: sample time, discretization method of continuous controllers, delay."""

    Ts: float
    method: str = "tustin"
    computation_delay: bool = False


@dataclass(frozen=True)
class Actuator(_Record):
    """[actuator]: symmetric saturation ``±saturation`` V (a float, or one per input of a MIMO plant)."""

    saturation: float | tuple[float, ...]


@dataclass(frozen=True)
class Sensor(_Record):
    """[sensor]: encoder resolution in rad (0 = ideal; a float, or one per output)."""

    quantization: float | tuple[float, ...]


@dataclass(frozen=True)
class Reference(_Record):
    """[references.NAME]: ``step`` (``r = amplitude`` for t >= 0) or ``quintic``.

    The quintic is the minimum-jerk rest-to-rest move (paper Fig. 8)

    .. math:: r(t) = A\\,(10\\tau^3 - 15\\tau^4 + 6\\tau^5),\\quad \\tau = \\min(t/t_f, 1).

    ``amplitude`` is a float (SISO: ``r(t)`` has shape ``(N,)``) or one value
    per output of a MIMO plant (``r(t)`` has shape ``(N, p)``).
    """

    name: str
    type: str
    amplitude: float | tuple[float, ...]
    duration: float
    transition: float | None = None

    def __call__(self, t) -> np.ndarray:
        """The reference at times ``t`` (array), rad."""
        return self.derivative(t, 0)

    def derivative(self, t, order: int = 1) -> np.ndarray:
        """The ``order``-th time derivative of the reference at times ``t``, analytic (rad/s^order).

        Step: zero for ``order >= 1`` (the jump at t = 0 is not a function; a
        feedforward of a step is zero). Quintic, for ``0 < t < t_f`` and zero
        outside (the polynomial's derivatives up to the second vanish at both
        ends, so ``r``, ``ṙ``, ``r̈`` are continuous):

        .. math::

            \\dot r = \\frac{A}{t_f}(30\\tau^2 - 60\\tau^3 + 30\\tau^4),\\quad
            \\ddot r = \\frac{A}{t_f^2}(60\\tau - 180\\tau^2 + 120\\tau^3),\\quad
            \\dddot r = \\frac{A}{t_f^3}(60 - 360\\tau + 360\\tau^2).

        Parameters
        ----------
        t : array_like
            Times, s.
        order : int
            0 (the reference itself), 1, 2 or 3.
        """
        if isinstance(order, bool) or not isinstance(order, int) or not 0 <= order <= 3:
            raise ValueError(f"order={order!r} must be 0, 1, 2 or 3")
        t = np.asarray(t, float)
        if self.type == "step":
            shape = np.where(t >= 0.0, 1.0, 0.0) if order == 0 else np.zeros_like(t)
        else:
            tf_ = self.transition
            tau = np.clip(t / tf_, 0.0, 1.0)
            inside = (t > 0.0) & (t < tf_)
            if order == 0:
                shape = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
            elif order == 1:
                shape = np.where(inside, 30.0 * tau**2 * (1.0 - tau) ** 2, 0.0) / tf_
            elif order == 2:
                shape = np.where(inside, 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau**2), 0.0) / tf_**2
            else:
                shape = np.where(inside, 60.0 - 360.0 * tau + 360.0 * tau**2, 0.0) / tf_**3
        if isinstance(self.amplitude, tuple):
            return shape[..., None] * np.asarray(self.amplitude)
        return self.amplitude * shape


@dataclass(frozen=True)
class Scenario(_Record):
    """[scenarios.NAME]: a perturbation of the nominal rig (fields per plant form, module docstring).

    Rigid: ``T = time_constant_scale · T0``, ``k = gain_scale · k0``; two_mass:
    ``J_l = load_inertia_scale · J_l0``, ``k_s = stiffness_scale · k_s0``,
    ``k_t = gain_scale · k_t0``; state_space: ``B, D`` times ``gain_scale``, or
    replaced by ``A``, ``B``, ``C``, ``D`` (then scaled); every form: friction
    levels times ``friction_scale``. Opposing spring (rigid: V on the table;
    two_mass: N m on the load)
    ``s(θ) = spring_torque_start + (spring_torque_end - spring_torque_start) θ / spring_end_angle``.
    """

    name: str
    time_constant_scale: float = 1.0
    gain_scale: float = 1.0
    friction_scale: float = 1.0
    spring_torque_start: float = 0.0
    spring_torque_end: float = 0.0
    spring_end_angle: float | None = None
    load_inertia_scale: float = 1.0
    stiffness_scale: float = 1.0
    A: tuple | None = None
    B: tuple | None = None
    C: tuple | None = None
    D: tuple | None = None

    @property
    def spring_rate(self) -> float:
        """d s / d θ (V/rad rigid, N m/rad two_mass; 0 without a spring)."""
        if self.spring_end_angle is None:
            return 0.0
        return (self.spring_torque_end - self.spring_torque_start) / self.spring_end_angle


@dataclass(frozen=True)
class ReferenceModel(_Record):
    r"""[two_dof] ``reference_model``: the desired closed loop ``r -> y`` of every axis, ``T_ref``.

    .. math::

        T_{ref}(s) = \frac{\omega_b}{s + \omega_b}\ (\text{first\_order}),\qquad
        T_{ref}(s) = \frac{\omega_b^2}{s^2 + 2\zeta\omega_b s + \omega_b^2}\ (\text{second\_order}),

    ``bandwidth`` ``ω_b`` (rad/s), ``damping`` ``ζ`` (second order only). Unit DC
    gain, stable and strictly proper: the model the 2-DOF prefilter makes the
    loop follow (Limebeer, Kasenally & Perkins 1993; Skogestad & Postlethwaite
    2005, sec. 9.4.3).
    """

    type: str
    bandwidth: float
    damping: float | None = None

    def system(self, p: int = 1) -> control.StateSpace:
        """``T_ref`` of ``p`` axes, ``diag(T, …, T)``, continuous, in state space (states per axis: the
        output and, second order, its derivative)."""
        w = self.bandwidth
        if self.type == "first_order":
            a, b, c = np.array([[-w]]), np.array([[w]]), np.array([[1.0]])
        else:
            a = np.array([[0.0, 1.0], [-w * w, -2.0 * self.damping * w]])
            b, c = np.array([[0.0], [w * w]]), np.array([[1.0, 0.0]])
        eye = np.eye(p)
        return control.ss(np.kron(eye, a), np.kron(eye, b), np.kron(eye, c), np.zeros((p, p)))


@dataclass(frozen=True)
class TwoDof(_Record):
    """[two_dof]: a two-degree-of-freedom design ``u = K_r r − K_y y`` (``hinfopt.twodof.ncfsyn_2dof``).

    ``rho`` (ρ > 0) weighs the model matching ``y ≈ T_ref r`` against the
    robust stabilization of the NCF loop shaping; ``reference_model`` is
    ``T_ref`` (:class:`ReferenceModel`).
    """

    rho: float
    reference_model: ReferenceModel


@dataclass(frozen=True)
class Feedforward(_Record):
    r"""[feedforward]: trajectory feedforward ``u_ff = k_v ṙ + k_a r̈ + k_c sgn(ṙ)`` added to the controller's output.

    ``type = "model"``: ``k_v``, ``k_a`` are the Taylor coefficients of the
    nominal plant's inverse, ``G^{-1}(s) = k_v s + k_a s^2 + O(s^3)``
    (:meth:`Problem.feedforward_gains`); for the rigid servo of Choi & Kim (1996)
    eq. (19), ``G = k/(s(Ts+1))``, they are ``k_v = 1/k``, ``k_a = T/k``, i.e.
    ``u_ff = (ṙ + T r̈)/k``. ``type = "gains"``: ``velocity`` and
    ``acceleration`` give ``k_v``, ``k_a`` per axis (diagonal). ``friction``
    adds the nominal Coulomb level of each input-equivalent friction surface,
    ``k_c``. ``velocity_scale`` and ``acceleration_scale`` multiply ``k_v`` and
    ``k_a`` (the tuned variables ``"feedforward.velocity"``,
    ``"feedforward.acceleration"``).
    """

    type: str
    velocity: tuple[float, ...] | None = None
    acceleration: tuple[float, ...] | None = None
    friction: bool = False
    velocity_scale: float = 1.0
    acceleration_scale: float = 1.0


@dataclass(frozen=True)
class FeedforwardGains:
    """The feedforward gains of a problem: ``u_ff = velocity @ ṙ + acceleration @ r̈ + coulomb * sgn(ṙ)``.

    Attributes
    ----------
    velocity : ndarray, shape (m, p)
        ``k_v``, V s/rad.
    acceleration : ndarray, shape (m, p)
        ``k_a``, V s²/rad.
    coulomb : ndarray, shape (m,)
        ``k_c``, V (zeros without friction compensation); input ``j`` gets
        ``k_c[j] sgn(ṙ_j)``.
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    coulomb: np.ndarray

    def __post_init__(self):
        for f in dataclasses.fields(self):
            a = np.array(getattr(self, f.name), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, f.name, a)

    def to_dict(self) -> dict:
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class Specs(_Record):
    """[specs]: time-domain requirements (None = not required).

    ``overrides`` maps a scenario name to a dict of spec values that replace the
    defaults for that scenario (``[specs.overrides.NAME]``); :meth:`limits`
    merges them.
    """

    trajectory_max_error: float | None = None
    step_settling_time: float | None = None
    settling_band: float | None = None
    step_overshoot: float | None = None
    steady_state_error: float | None = None
    limit_cycle_amplitude: float | None = None
    overrides: Mapping[str, Mapping[str, float]] = field(default_factory=lambda: FrozenMap({}))

    def limits(self, scenario: str) -> dict[str, float]:
        """Spec values that apply in ``scenario`` (defaults merged with overrides)."""
        out = {n: getattr(self, n) for n in SPEC_NAMES if getattr(self, n) is not None}
        out.update(self.overrides.get(scenario, {}))
        return out


@dataclass(frozen=True)
class ObjectiveTerm(_Record):
    """One term of the tuning objective: ``weight ×`` the worst of ``metric`` on ``reference``
    over ``[tuning].scenarios``; the objective is the sum of the terms.

    ``metric`` is one of the simulator's ``METRIC_NAMES`` or ``"iae"`` / ``"ise"``
    (integrated absolute / squared error, rad s / rad² s).
    """

    metric: str
    reference: str
    weight: float = 1.0


@dataclass(frozen=True)
class Tuning(_Record):
    """[tuning]: objective, scenarios/references to judge, tuned variables with start point and bounds.

    Attributes
    ----------
    objective : str
        The file's string: an old spec-name objective (``"trajectory_max_error"``;
        then ``objective_terms`` is empty for that one, the evaluation's default),
        a metric name (one term per listed reference), or ``"weighted_sum"``
        for a list of terms.
    objective_terms : tuple of ObjectiveTerm
    variables : tuple of str
        Full names of the tuned values (``"W1.kp"``, ``"eps"``), file order;
        every other parameter stays at its file value.
    x0, lower, upper : mapping full name -> float
    """

    objective: str
    scenarios: tuple[str, ...]
    references: tuple[str, ...]
    variables: tuple[str, ...]
    x0: Mapping[str, float]
    lower: Mapping[str, float]
    upper: Mapping[str, float]
    eps_max_fraction: float
    pole_nyquist_fraction: float
    min_discrete_phase_margin_deg: float
    objective_terms: tuple[ObjectiveTerm, ...] = ()


@dataclass(frozen=True)
class Problem:
    """A parsed, validated problem file (all sections typed and frozen).

    Attributes
    ----------
    name, description : str
    plant_params : PlantParams, TwoMassParams, StateSpaceParams or TransferFunctionParams
        The typed ``[plant]`` record of the form :attr:`plant_form` (``PlantParams``
        is the rigid form's ``gain``, ``time_constant``).
    weights, synthesis, sampling, actuator, sensor : sections
    friction : FrictionModel or None
        The nominal law when the plant has exactly one friction surface (the
        rigid form's ``[friction]``), else None; all laws are in :attr:`friction_laws`.
    references, scenarios : mapping name -> Reference / Scenario
    pid : PID, or tuple of PID (one per axis, decentralized) for a MIMO plant
    specs : Specs
    tuning : Tuning or None
    source : str
        Where the file came from.
    plant_form : str
        One of :data:`PLANT_FORMS`.
    friction_laws : mapping surface name -> FrictionModel
        The nominal friction law of each surface (scaled per scenario by ``friction_scale``).
    two_dof : TwoDof or None
        ``[two_dof]``: with it, :meth:`design` returns a two-degree-of-freedom design.
    feedforward : Feedforward or None
        ``[feedforward]``: the trajectory feedforward (:meth:`feedforward_signal`).
    """

    name: str
    description: str
    plant_params: Any
    weights: Weights
    synthesis: Synthesis
    sampling: Sampling
    actuator: Actuator
    sensor: Sensor
    friction: FrictionModel | None
    references: Mapping[str, Reference]
    scenarios: Mapping[str, Scenario]
    pid: Any
    specs: Specs
    tuning: Tuning | None
    source: str
    plant_form: str = "rigid"
    friction_laws: Mapping[str, FrictionModel] = field(default_factory=lambda: FrozenMap({}))
    two_dof: TwoDof | None = None
    feedforward: Feedforward | None = None

    @property
    def Ts(self) -> float:
        """Sample time in s ([sampling].Ts)."""
        return self.sampling.Ts

    @property
    def plant(self) -> control.StateSpace:
        """The nominal linear plant as a continuous ``StateSpace`` (built in state space, no tf round trip)."""
        return self.plant_for("nominal" if "nominal" in self.scenarios else None)

    def plant_for(self, scenario: str | None) -> control.StateSpace:
        """The linear plant of a scenario (its parameter scalings and matrices; no spring, no friction).

        ``scenario=None`` gives the file's nominal ``[plant]``.
        """
        sc = Scenario("file") if scenario is None else self.scenario(scenario)
        lin = _linear(self.plant_form, self.plant_params, sc, spring=False)
        return control.ss(lin.A, lin.B, lin.C, lin.D)

    def mechanism(self, scenario: str = "nominal", *, friction_scale: float = 1.0) -> Mechanism:
        """The :class:`~hinfopt.mechanism.Mechanism` the simulator and the twin integrate in ``scenario``.

        Plant scaled by the scenario, friction levels times the scenario's
        ``friction_scale`` (and the extra factor ``friction_scale``), the
        scenario's spring, the actuator's saturation and the sensor's resolution.
        """
        if isinstance(friction_scale, bool) or not isinstance(friction_scale, (int, float)) \
                or not (math.isfinite(friction_scale) and friction_scale >= 0):
            raise ValueError(f"friction_scale={friction_scale!r} must be a finite real number >= 0")
        sc = self.scenario(scenario)
        scale = sc.friction_scale * friction_scale
        if self.plant_form == "rigid":
            law = self.friction
            return rigid_mechanism(self.plant_params.gain * sc.gain_scale,
                                   self.plant_params.time_constant * sc.time_constant_scale,
                                   None if law is None else law.scaled(scale),
                                   saturation=self.actuator.saturation, quantization=self.sensor.quantization,
                                   spring0=sc.spring_torque_start, spring1=sc.spring_rate)
        lin = _linear(self.plant_form, self.plant_params, sc, spring=True)
        laws = self.laws()
        surfaces = tuple(FrictionSurface(nm, b, c, laws[nm].scaled(scale)) for nm, b, c in lin.surfaces if nm in laws)
        return Mechanism.make(lin.A, lin.B, lin.C, lin.D, d=lin.d, surfaces=surfaces,
                              saturation=self.actuator.saturation, quantization=self.sensor.quantization,
                              state_names=lin.state_names)

    def laws(self) -> dict[str, FrictionModel]:
        """The nominal friction law of each surface that has one.

        With a single surface the law is :attr:`friction` (so
        ``dataclasses.replace(problem, friction=...)`` changes it); with
        several, :attr:`friction_laws`.
        """
        if len(self.friction_laws) > 1:
            return dict(self.friction_laws)
        if self.friction is None:
            return {}
        names = list(self.friction_laws) or [s[0] for s in _linear(self.plant_form, self.plant_params,
                                                                    Scenario("file"), spring=False).surfaces]
        if len(names) != 1:
            raise ProblemError(f"problem {self.name!r}: friction={self.friction!r} is one law but the plant has "
                               f"the friction surfaces {names}; set friction_laws per surface")
        return {names[0]: self.friction}

    def scenario(self, name: str) -> Scenario:
        """The scenario called ``name``; ``ProblemError`` lists the known ones."""
        if not isinstance(name, str) or name not in self.scenarios:
            raise ProblemError(f"scenario={name!r} is not in problem {self.name!r}; "
                               f"known scenarios: {sorted(self.scenarios)}")
        return self.scenarios[name]

    def reference(self, name: str) -> Reference:
        """The reference called ``name``; ``ProblemError`` lists the known ones."""
        if not isinstance(name, str) or name not in self.references:
            raise ProblemError(f"reference={name!r} is not in problem {self.name!r}; "
                               f"known references: {sorted(self.references)}")
        return self.references[name]

    # ------------------------------------------------------------ tuned variables
    def parameters(self) -> dict[str, float]:
        """Every tunable numeric value by full name: ``W1.<name>``, ``W2.<name>``, ``eps``
        when ``[synthesis]`` gives ``eps``; with ``[two_dof]`` ``two_dof.rho`` and
        ``two_dof.bandwidth`` (of the reference model); with ``[feedforward]``
        ``feedforward.velocity`` and ``feedforward.acceleration``, the scale
        factors ``velocity_scale``, ``acceleration_scale`` on the gains
        ``k_v``, ``k_a`` (dimensionless, 1 = the file's gains).

        Examples
        --------
        >>> load_problem("index_table").parameters()["W1.wz"]
        105.0
        """
        out = {f"W1.{n}": v for n, v in self.weights.W1.values().items()}
        if self.weights.W2 is not None:
            out.update({f"W2.{n}": v for n, v in self.weights.W2.values().items()})
        if self.synthesis.eps is not None:
            out["eps"] = self.synthesis.eps
        if self.two_dof is not None:
            out["two_dof.rho"] = self.two_dof.rho
            out["two_dof.bandwidth"] = self.two_dof.reference_model.bandwidth
        if self.feedforward is not None:
            out["feedforward.velocity"] = self.feedforward.velocity_scale
            out["feedforward.acceleration"] = self.feedforward.acceleration_scale
        return out

    def resolve_name(self, name: str, *, what: str = "parameter") -> str:
        """The full parameter name for ``name`` (full, or bare/partial matching exactly one full name)."""
        full = tuple(self.parameters()) + (() if self.synthesis.eps is not None else ("eps",))
        return _resolve(name, full, what)

    def with_parameters(self, values: Mapping[str, float]) -> "Problem":
        """A new frozen Problem with the values of some parameters replaced.

        Parameters
        ----------
        values : mapping name -> float
            Full names (``"W1.kp"``, ``"eps"``) or bare/partial names that match
            exactly one full name (``"kp"``). ``"eps"`` also replaces a
            ``gamma_rel`` synthesis by ``eps``.

        Raises
        ------
        ProblemError
            Unknown or ambiguous name, or a value the weight refuses.
        """
        if not isinstance(values, Mapping):
            raise TypeError(f"values must be a mapping of parameter names to numbers, got {values!r}")
        upd: dict[str, float] = {}
        for k, v in values.items():
            full = self.resolve_name(k)
            if full in upd:
                raise ProblemError(f"parameter {full!r} is given twice (as {k!r} and another name)")
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                    or not math.isfinite(float(v)):
                raise ProblemError(f"parameter {k!r}={v!r} must be a finite real number")
            upd[full] = float(v)
        weights = self.weights
        for key in ("W1", "W2"):
            part = {n[3:]: v for n, v in upd.items() if n.startswith(key + ".")}
            if part:
                W = getattr(weights, key)
                try:
                    W = W.from_values({**W.values(), **part})
                except (TypeError, ValueError) as exc:
                    raise ProblemError(f"{key}: {exc}") from exc
                weights = dataclasses.replace(weights, **{key: W})
        synthesis = self.synthesis
        if "eps" in upd:
            if not 0.0 < upd["eps"] < 1.0:
                raise ProblemError(f"parameter 'eps'={upd['eps']!r} must lie in (0, 1)")
            synthesis = Synthesis(eps=upd["eps"])
        two_dof, ff = self.two_dof, self.feedforward
        for name in ("two_dof.rho", "two_dof.bandwidth"):
            if name in upd and not upd[name] > 0.0:
                raise ProblemError(f"parameter {name!r}={upd[name]!r} must be > 0")
        if "two_dof.rho" in upd:
            two_dof = dataclasses.replace(two_dof, rho=upd["two_dof.rho"])
        if "two_dof.bandwidth" in upd:
            two_dof = dataclasses.replace(two_dof, reference_model=_reference_model_checked(
                dataclasses.replace(two_dof.reference_model, bandwidth=upd["two_dof.bandwidth"]),
                "parameter 'two_dof.bandwidth'", self.Ts))
        for name, attr in (("feedforward.velocity", "velocity_scale"), ("feedforward.acceleration",
                                                                         "acceleration_scale")):
            if name in upd:
                if not upd[name] >= 0.0:
                    raise ProblemError(f"parameter {name!r}={upd[name]!r} must be >= 0 (a scale on the gain)")
                ff = dataclasses.replace(ff, **{attr: upd[name]})
        return dataclasses.replace(self, weights=weights, synthesis=synthesis, two_dof=two_dof, feedforward=ff)

    def weight(self, **weight_values: float):
        """W1 with some of its parameters replaced, e.g. ``weight(kp=100.0)`` (names as in ``W1.names``)."""
        return self.with_parameters(self._w1_values(weight_values)).weights.W1

    def _w1_values(self, weight_values) -> dict[str, float]:
        names = self.weights.W1.names
        unknown = sorted(set(weight_values) - set(names))
        if unknown:
            raise ProblemError(f"unknown weight parameter(s) {unknown}; W1 ({type(self.weights.W1).__name__}) "
                               f"takes {names}")
        return {f"W1.{k}": v for k, v in weight_values.items()}

    def design(self, eps: float | None = None, **weight_values: float):
        """The H∞ loop-shaping design of this problem, ``hinfopt.ncfsyn(G, W1, W2, eps=...)``, or with
        ``[two_dof]`` ``hinfopt.twodof.ncfsyn_2dof(G, W1, W2, T_ref=..., rho=..., eps=...)``.

        Parameters
        ----------
        eps : float, optional
            Absolute NCF margin; default from [synthesis] (``eps`` or ``gamma_rel``).
        **weight_values : float
            Replacement values of W1's parameters by their names in W1
            (``kp=..., wz=...``); the names are checked against the weight
            (the one place a ``**`` argument is used: the weight decides the names).

        Returns
        -------
        NcfDesign, or TwoDofDesign when the problem has ``[two_dof]``
            (``T_ref = two_dof.reference_model.system(p)``, ``rho = two_dof.rho``).
        """
        p = self.with_parameters(self._w1_values(weight_values)) if weight_values else self
        return p._ncfsyn(eps)

    def design_with(self, values: Mapping[str, float]):
        """The design at parameter values by name (:meth:`with_parameters`, then :meth:`design`)."""
        return self.with_parameters(values)._ncfsyn(None)

    def _ncfsyn(self, eps):
        from .synthesis import ncfsyn  # synthesis -> ... -> problems would be circular at import

        W1 = self.weights.W1.tf()
        W2 = None if self.weights.W2 is None else self.weights.W2.tf()
        if eps is not None:
            level = {"eps": eps}
        elif self.synthesis.eps is not None:
            level = {"eps": self.synthesis.eps}
        else:
            level = {"gamma_rel": self.synthesis.gamma_rel}
        if self.two_dof is None:
            return ncfsyn(self.plant, W1, W2, **level)
        from .twodof import ncfsyn_2dof
        G = self.plant
        return ncfsyn_2dof(G, W1, W2, T_ref=self.two_dof.reference_model.system(G.noutputs),
                           rho=self.two_dof.rho, **level)

    # ------------------------------------------------------------- feedforward
    def feedforward_gains(self, scenario: str | None = "nominal") -> FeedforwardGains:
        r"""The feedforward gains ``k_v``, ``k_a``, ``k_c`` of ``[feedforward]``.

        ``type = "model"``: the Taylor coefficients of the inverse of the linear
        plant of ``scenario`` with one integrator per axis,

        .. math::

            G(s) = \frac{H_0}{s} + H_1 + O(s),\qquad
            G^{-1}(s) = s\,(H_0 + H_1 s + O(s^2))^{-1} = k_v s + k_a s^2 + O(s^3),\quad
            k_v = H_0^{-1},\ k_a = -H_0^{-1} H_1 H_0^{-1},

        with ``H_0`` the residue of the integrators and ``H_1 = D - C_2 A_2^{-1} B_2``
        the constant term of the remaining (invertible) part ``(A_2, B_2, C_2)``
        after block-diagonalizing ``A`` (ordered real Schur form and a Sylvester
        equation). For the rigid servo (Choi & Kim 1996 eq. (19)) ``k_v = 1/k``,
        ``k_a = T/k``. ``type = "gains"``: ``diag(velocity)``, ``diag(acceleration)``.
        Both times ``velocity_scale``, ``acceleration_scale``. ``friction = true``:
        ``k_c[j]`` sums the Coulomb levels (times the scenario's ``friction_scale``)
        of the surfaces whose force enters like input ``j``, as input-equivalent volts.

        Parameters
        ----------
        scenario : str or None
            Whose linear model and friction level: ``"nominal"`` (the default;
            the file's ``[plant]`` when there is no scenario of that name) is what
            the running feedforward uses; another scenario gives the gains a
            perfect identification of that scenario would give (for analysis).

        Raises
        ------
        ProblemError
            No ``[feedforward]``; ``type = "model"`` on a plant that is not square
            with exactly one integrator per axis; ``friction = true`` on a surface
            whose force is not input-equivalent.
        """
        if self.feedforward is None:
            raise ProblemError(f"problem {self.name!r} has no [feedforward] table; add one, e.g. "
                               '[feedforward] type = "model"')
        if scenario == "nominal" and "nominal" not in self.scenarios:
            scenario = None
        sc = Scenario("file") if scenario is None else self.scenario(scenario)
        ff = self.feedforward
        lin = _linear(self.plant_form, self.plant_params, sc, spring=False)
        if ff.type == "model":
            kv, ka = _inverse_taylor(lin)
        else:
            kv, ka = np.diag(ff.velocity), np.diag(ff.acceleration)
        kc = np.zeros(lin.B.shape[1])
        if ff.friction:
            laws = self.laws()
            for name, j, beta in _input_equivalent_surfaces(lin, tuple(laws)):
                kc[j] += beta * laws[name].coulomb * sc.friction_scale
        return FeedforwardGains(velocity=ff.velocity_scale * kv, acceleration=ff.acceleration_scale * ka,
                                coulomb=kc)

    def feedforward_signal(self, reference: str, t) -> np.ndarray | None:
        r"""The feedforward input sequence ``u_ff`` of ``reference`` at the sample times ``t``, or None.

        .. math:: u_{ff}[k] = k_v\,\dot r(\tau_k) + k_a\,\ddot r(\tau_k) + k_c\,\mathrm{sgn}\,\dot r(\tau_k),
                  \qquad \tau_k = t_k + T_s/2\ (+\,T_s \text{ with a computation delay}),

        with the nominal gains (:meth:`feedforward_gains`) and the reference's
        analytic derivatives (:meth:`Reference.derivative`; a step's are zero).
        ``τ_k`` is the middle of the interval over which the zero-order hold
        applies sample ``k``'s input (one sample later with
        ``[sampling] computation_delay``): the held value equals the interval's
        mean of the continuous feedforward to second order in ``T_s``.

        Parameters
        ----------
        reference : str
            Name in :attr:`references`.
        t : array_like, shape (N,)
            Sample times ``t_k`` (s).

        Returns
        -------
        ndarray, shape (N, m), or None
            None when the problem has no ``[feedforward]``.
        """
        ref = self.reference(reference)
        if self.feedforward is None:
            return None
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise ValueError(f"t must be a 1-D array of finite sample times (s), got shape {t.shape}")
        g = self.feedforward_gains()
        tau = t + self.Ts * (0.5 + (1.0 if self.sampling.computation_delay else 0.0))
        m, p = g.velocity.shape
        v = ref.derivative(tau, 1).reshape(t.size, p)
        a = ref.derivative(tau, 2).reshape(t.size, p)
        out = v @ g.velocity.T + a @ g.acceleration.T
        if np.any(g.coulomb):
            out = out + np.sign(v) * g.coulomb
        return out

    def evaluate(self, design):
        """The single objective/specs evaluation of a design (``hinfopt.evaluation``)."""
        from .evaluation import evaluate
        return evaluate(self, design)

    def to_dict(self) -> dict:
        """The resolved problem as plain JSON types (every section; matrices as nested lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = _plain(v)
        out["parameters"] = _plain(self.parameters())
        return out

    def __repr__(self) -> str:
        return (f"Problem({self.name!r}: {self.plant_form} plant {self.plant_params}, "
                f"W1={self.weights.W1}, W2={self.weights.W2}, eps={self.synthesis.eps}, Ts={self.Ts}, "
                f"sat={self.actuator.saturation} V, q={self.sensor.quantization} rad, "
                f"friction={self.laws()}, references={list(self.references)}, "
                f"scenarios={list(self.scenarios)}"
                + (f", two_dof={self.two_dof}" if self.two_dof is not None else "")
                + (f", feedforward={self.feedforward}" if self.feedforward is not None else "") + ")")


def _resolve(name: str, full: tuple[str, ...], what: str) -> str:
    if not isinstance(name, str):
        raise ProblemError(f"{what} name {name!r} must be a string, e.g. {full[0]!r}")
    if name in full:
        return name
    hits = [f for f in full if f.endswith("." + name)]
    if len(hits) == 1:
        return hits[0]
    if hits:
        raise ProblemError(f"{what} name {name!r} is ambiguous: it matches {hits}; give the full name")
    import difflib
    close = difflib.get_close_matches(name, full, n=1, cutoff=0.6)
    raise ProblemError(f"unknown {what} {name!r}" + (f" (did you mean {close[0]!r}?)" if close else "")
                       + f"; tunable: {list(full)}")


# ---------------------------------------------------------------- linear models
@dataclass(frozen=True)
class _Linear:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    d: np.ndarray
    surfaces: tuple          # (name, input b, velocity c)
    state_names: tuple[str, ...]


def _two_mass_matrices(pp: TwoMassParams, sc: Scenario, spring: bool):
    Jm, Jl = pp.motor_inertia, pp.load_inertia * sc.load_inertia_scale
    k, ds = pp.stiffness * sc.stiffness_scale, pp.shaft_damping
    kt = pp.torque_constant * sc.gain_scale
    s1 = sc.spring_rate if spring else 0.0
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [-k / Jm, -(ds + pp.motor_damping) / Jm, k / Jm, ds / Jm],
                  [0.0, 0.0, 0.0, 1.0],
                  [k / Jl, ds / Jl, -(k + s1) / Jl, -(ds + pp.load_damping) / Jl]])
    B = np.array([[0.0], [kt / Jm], [0.0], [0.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]]) if pp.measured == "motor" else np.array([[0.0, 0.0, 1.0, 0.0]])
    d = np.array([0.0, 0.0, 0.0, -(sc.spring_torque_start if spring else 0.0) / Jl])
    surfaces = (("motor", np.array([0.0, 1.0 / Jm, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])),
                ("load", np.array([0.0, 0.0, 0.0, 1.0 / Jl]), np.array([0.0, 0.0, 0.0, 1.0])))
    return _Linear(A, B, C, np.zeros((1, 1)), d, surfaces, ("theta_m", "omega_m", "theta_l", "omega_l"))


def _linear(form: str, pp, sc: Scenario, *, spring: bool) -> _Linear:
    """The linear model (and friction-surface geometry) of plant record ``pp`` in scenario ``sc``."""
    if form == "rigid":
        k, T = pp.gain * sc.gain_scale, pp.time_constant * sc.time_constant_scale
        s1 = sc.spring_rate if spring else 0.0
        b = np.array([0.0, k / T])
        return _Linear(np.array([[0.0, 1.0], [-k * s1 / T, -1.0 / T]]), b[:, None], np.array([[1.0, 0.0]]),
                       np.zeros((1, 1)), -b * (sc.spring_torque_start if spring else 0.0),
                       (("table", b, np.array([0.0, 1.0])),), ("theta", "omega"))
    if form == "two_mass":
        return _two_mass_matrices(pp, sc, spring)
    if form == "transfer_function":
        A, B, C, D = pp.realization()
        B, D = B * sc.gain_scale, D * sc.gain_scale
        return _Linear(A, B, C, D, np.zeros(A.shape[0]), (("input", B[:, 0], (C @ A)[0]),),
                       tuple(f"x{i}" for i in range(A.shape[0])))
    A, B, C, D = (_arr(getattr(pp, m) if getattr(sc, m) is None else getattr(sc, m)) for m in "ABCD")
    surfaces = tuple((s.name, np.asarray(s.input), np.asarray(s.velocity)) for s in pp.surfaces)
    return _Linear(A, B * sc.gain_scale, C, D * sc.gain_scale, np.zeros(A.shape[0]), surfaces,
                   tuple(f"x{i}" for i in range(A.shape[0])))


def _hidden_unstable_modes(A, B, C) -> list[str]:
    """Uncontrollable or unobservable modes with Re λ >= 0 (PBH rank test), as readable strings."""
    A, B, C = (np.asarray(x, float) for x in (A, B, C))
    n = A.shape[0]
    scale = max(1.0, np.abs(A).max(), np.abs(B).max(), np.abs(C).max())   # the entries' magnitude
    out = []
    for lam in np.linalg.eigvals(A):
        if lam.real < -_PBH_RTOL * max(1.0, abs(lam)):
            continue
        M = A - lam * np.eye(n)
        if np.linalg.svd(np.hstack([M, B]), compute_uv=False)[-1] < _PBH_RTOL * scale:
            out.append(f"uncontrollable mode at {lam:.6g}")
        if np.linalg.svd(np.vstack([M, C]), compute_uv=False)[-1] < _PBH_RTOL * scale:
            out.append(f"unobservable mode at {lam:.6g}")
    return out


def _check_hidden(lin: _Linear, where: str) -> None:
    bad = _hidden_unstable_modes(lin.A, lin.B, lin.C)
    if bad:
        entries = np.abs(np.concatenate([np.ravel(M) for M in (lin.A, lin.B, lin.C)]))
        entries = entries[entries > 0]
        decades = math.log10(entries.max() / entries.min()) if entries.size else 0.0
        scaling = (f"; the plant's nonzero entries span {decades:.0f} decades, so this may be a badly scaled "
                   "model (e.g. a time constant or inertia scaled far from the others) rather than a real "
                   "hidden mode: check the scale factors") if decades > 10 else ""
        raise ProblemError(f"{where}: the plant has {', '.join(sorted(set(bad)))} (not asymptotically stable): "
                           "no controller can stabilize a hidden unstable mode, and a transfer function would "
                           "hide it; remove the mode from the model or make it reachable/visible "
                           "(check B and C)" + scaling)


# -------------------------------------------------------------------- parsing
_POS = "a real number > 0"


def _plant(pl: Table):
    """[plant] -> (form, record); shapes and values checked, hidden modes refused."""
    form = pl.string("type", PLANT_FORMS, default="rigid")
    if form == "rigid":
        pl.allow("type", "gain", "time_constant")
        rec = PlantParams(gain=pl.number("gain", low=0.0, allowed="a gain > 0 (rad/s per V)"),
                          time_constant=pl.number("time_constant", low=0.0, allowed="a time constant > 0 (s)"))
    elif form == "two_mass":
        pl.allow("type", "motor_inertia", "load_inertia", "stiffness", "shaft_damping", "torque_constant",
                 "motor_damping", "load_damping", "measured")
        nonneg = dict(default=0.0, low=0.0, low_open=False, allowed="a damping >= 0 (N m s/rad)")
        rec = TwoMassParams(
            motor_inertia=pl.number("motor_inertia", low=0.0, allowed="an inertia > 0 (kg m^2)"),
            load_inertia=pl.number("load_inertia", low=0.0, allowed="an inertia > 0 (kg m^2)"),
            stiffness=pl.number("stiffness", low=0.0, allowed="a stiffness > 0 (N m/rad)"),
            shaft_damping=pl.number("shaft_damping", **nonneg),
            torque_constant=pl.number("torque_constant", low=0.0, allowed="a torque constant > 0 (N m per V)"),
            motor_damping=pl.number("motor_damping", **nonneg),
            load_damping=pl.number("load_damping", **nonneg),
            measured=pl.string("measured", ("motor", "load")))
    elif form == "transfer_function":
        pl.allow("type", "num", "den")
        num = pl.vector("num", allowed="numerator coefficients, descending powers of s")
        den = pl.vector("den", allowed="denominator coefficients, descending powers of s")
        num = np.trim_zeros(num, "f")
        den_t = np.trim_zeros(den, "f")
        if den_t.size == 0:
            raise ProblemError(f"{pl.p('den')}={den.tolist()} is zero; give the denominator coefficients")
        if num.size == 0:
            raise ProblemError(f"{pl.p('num')} is zero: the plant would have no gain")
        if den_t.size < 2:
            raise ProblemError(f"{pl.p('den')}={den.tolist()}: the plant has no dynamics (a static gain); "
                               "loop shaping needs at least one pole")
        if num.size > den_t.size:
            raise ProblemError(f"[plant] num has degree {num.size - 1} > den degree {den_t.size - 1}: the "
                               "transfer function is improper (not realizable); a physical V -> rad plant "
                               "is strictly proper")
        rec = TransferFunctionParams(num=tuple(num.tolist()), den=tuple(den_t.tolist()))
    else:
        pl.allow("type", "A", "B", "C", "D", "friction_input", "friction_velocity", "friction_surfaces")
        A = pl.matrix("A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise ProblemError(f"{pl.p('A')} has shape {A.shape[0]}x{A.shape[1]}; it must be square (n x n)")
        B = pl.matrix("B", shape=(n, None))
        C = pl.matrix("C", shape=(None, n))
        D = pl.matrix("D", shape=(C.shape[0], B.shape[1]), required=False)
        D = np.zeros((C.shape[0], B.shape[1])) if D is None else D
        surfaces = _surfaces(pl, n)
        rec = StateSpaceParams(A=_rows(A), B=_rows(B), C=_rows(C), D=_rows(D), surfaces=surfaces)
    pl.done()
    return form, rec


def _surface(path: str, name: str, b: np.ndarray, c: np.ndarray) -> SurfaceSpec:
    cb = float(c @ b)
    if not cb > 0:
        raise ProblemError(f"{path}: velocity·input = {cb!r} must be > 0 (the friction force must decelerate "
                           "the velocity it opposes; check the signs or the velocity row)")
    return SurfaceSpec(name=name, input=tuple(b.tolist()), velocity=tuple(c.tolist()))


def _surfaces(pl: Table, n: int) -> tuple[SurfaceSpec, ...]:
    single = pl.has("friction_input") or pl.has("friction_velocity")
    if single and pl.has("friction_surfaces"):
        raise ProblemError(f"[{pl.path}] has both friction_input/friction_velocity (one surface) and "
                           "[[plant.friction_surfaces]] (several); use one of the two")
    if single:
        b = pl.vector("friction_input", length=n, allowed=f"{n} numbers, the column b of the friction force")
        c = pl.vector("friction_velocity", length=n, allowed=f"{n} numbers, the row c of the sliding velocity")
        return (_surface(pl.path, "plant", b, c),)
    pl.taken.add("friction_surfaces")
    lst = pl.data.get("friction_surfaces", [])
    if not isinstance(lst, list) or not all(isinstance(x, dict) for x in lst):
        raise ProblemError(f"{pl.p('friction_surfaces')} must be an array of tables [[plant.friction_surfaces]] "
                           "with name, input, velocity")
    out = []
    for i, d in enumerate(lst):
        t = Table(d, f"{pl.p('friction_surfaces')}[{i}]").allow("name", "input", "velocity")
        nm = t.string("name")
        if not nm.isidentifier() or nm in (s.name for s in out):
            raise ProblemError(f"{t.p('name')}={nm!r} must be a distinct identifier (it names [friction.{nm}])")
        b = t.vector("input", length=n, allowed=f"{n} numbers, the column b of the friction force")
        c = t.vector("velocity", length=n, allowed=f"{n} numbers, the row c of the sliding velocity")
        t.done()
        out.append(_surface(t.path, nm, b, c))
    return tuple(out)


def _friction_law(t: Table) -> FrictionModel:
    kind = t.data.get("model")
    if isinstance(kind, str) and kind in FRICTION_MODELS:
        t.allow("model", *(f.name for f in dataclasses.fields(FRICTION_MODELS[kind])))
    return friction_from_table(t, ProblemError)


def _friction(root: Table, form: str, surfaces: tuple[str, ...], has_velocity: str | None):
    """[friction] -> {surface: law}. ``has_velocity`` is the reason a tf plant cannot take friction."""
    if form == "rigid":
        return {"table": _friction_law(root.table("friction"))}
    ft = root.table("friction", required=False)
    if not ft.data:
        return {}
    if "model" in ft.data:                       # one law for the one surface
        if form == "two_mass":
            raise ProblemError("[friction] with a model is the rigid form's single surface; a two_mass plant "
                               "takes [friction.motor] and/or [friction.load]")
        if len(surfaces) != 1:
            raise ProblemError(
                "[friction] gives one law, but the plant declares " +
                (f"the surfaces {list(surfaces)}; give [friction.NAME] per surface" if surfaces else
                 "no friction surface; add friction_input and friction_velocity to [plant]"))
        if has_velocity:
            raise ProblemError(f"[friction]: {has_velocity}")
        return {surfaces[0]: _friction_law(ft)}
    laws = {}
    for nm in list(ft.data):
        if nm not in surfaces:
            raise ProblemError(f"[friction.{nm}] is declared on a surface the plant does not have; "
                               f"surfaces of this {form} plant: {list(surfaces)}")
        if has_velocity:
            raise ProblemError(f"[friction.{nm}]: {has_velocity}")
        laws[nm] = _friction_law(ft.table(nm))
    ft.done()
    return laws


def _one_weight(t: Table, key: str):
    """A weight: an inline table, a list of tables (product), or a diagonal table."""
    v = t.data[key]
    path = t.p(key)
    if isinstance(v, list):
        return _product(v, path)
    w = Table(v, path)
    kind = w.string("type", tuple(WEIGHT_TYPES))
    if kind == "diagonal":
        w.allow("type", "axes")
        w.taken.add("axes")
        axes = w.data.get("axes")
        if not isinstance(axes, list) or len(axes) < 2:
            raise ProblemError(f"{path}.axes must be a list of at least 2 weights (one per channel), got {axes!r}")
        w.done()
        return DiagonalWeight([_product(a, f"{path}.axes[{i}]") if isinstance(a, list)
                               else _simple(Table(a, f"{path}.axes[{i}]"), named=False)
                               for i, a in enumerate(axes)])
    return _simple(w, named=False)


def _simple(w: Table, *, named: bool):
    kind = w.string("type", tuple(SIMPLE_WEIGHTS))
    cls = SIMPLE_WEIGHTS[kind]
    w.allow("type", *cls.names, *(("name",) if named else ()))
    vals = {n: w.number(n, low=0.0, low_open=n not in cls.zero_ok,
                        allowed=f"a real number {'>=' if n in cls.zero_ok else '>'} 0 ({cls.__name__})")
            for n in cls.names}
    label = w.string("name", default=kind) if named else None
    w.done()
    try:
        return (cls(**vals), label) if named else cls(**vals)
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{w.path}: {exc}") from exc


def _product(lst: list, path: str) -> ProductWeight:
    if not lst or not all(isinstance(x, dict) for x in lst):
        raise ProblemError(f"{path}={lst!r} must be a non-empty list of weight tables, e.g. "
                           '[{type = "lead", kp = 70.0, wz = 105.0}, {type = "notch", wn = 300.0, '
                           "zeta_z = 0.05, zeta_p = 0.5}]")
    pairs = [_simple(Table(x, f"{path}[{i}]"), named=True) for i, x in enumerate(lst)]
    try:
        return ProductWeight([f for f, _ in pairs], [lab for _, lab in pairs])
    except (TypeError, ValueError) as exc:
        raise ProblemError(f"{path}: {exc}") from exc


def _weights(wt: Table, m: int, p: int) -> Weights:
    wt.allow("W1", "W2")
    if not wt.has("W1"):
        raise ProblemError(f"missing field {wt.p('W1')} (e.g. {{ type = \"lead\", kp = 70.0, wz = 105.0 }})")
    W1 = _one_weight(wt, "W1")
    W2 = _one_weight(wt, "W2") if wt.has("W2") else None
    wt.taken |= {"W1", "W2"}
    wt.done()
    for key, W, n in (("W1", W1, m), ("W2", W2, p)):
        if W is not None and W.n_inputs != n:
            raise ProblemError(f"weights.{key} has {W.n_inputs} channel(s) but the plant has {n} "
                               f"{'input' if key == 'W1' else 'output'}(s); "
                               + ("use a diagonal weight with one axis per channel" if n > 1 else
                                  "use a SISO weight"))
    if W2 is not None and not W2.proper:
        raise ProblemError("weights.W2 must be proper (lowpass, lead_rolloff, notch, or a product of these); "
                           "an improper output weight makes the controller improper")
    return Weights(W1=W1, W2=W2)


def _per_channel(t: Table, key: str, k: int, kind: str, **kw):
    """A number, or (for k > 1) optionally a list of k numbers."""
    if k > 1 and isinstance(t.data.get(key), list):
        return tuple(t.vector(key, length=k, allowed=f"{k} values, one per {kind}").tolist())
    return t.number(key, **kw)


def _reference(t: Table, name: str, p: int) -> Reference:
    t.allow("type", "amplitude", "duration", "transition")
    kind = t.string("type", REFERENCE_TYPES)
    if p > 1 and isinstance(t.data.get("amplitude"), list):
        amp = tuple(t.vector("amplitude", length=p, allowed=f"{p} angles in rad, one per output").tolist())
        if not any(amp):
            raise ProblemError(f"{t.p('amplitude')}={list(amp)} is all zero; give a nonzero angle on some axis")
    else:
        amp = t.number("amplitude", low=None, allowed="a finite real number (rad)")
        if amp == 0.0:
            raise ProblemError(f"{t.p('amplitude')}=0.0 is not allowed; use a nonzero angle in rad")
        if p > 1:
            amp = (amp,) * p
    dur = t.number("duration", low=0.0, allowed="a duration > 0 (s)")
    trans = None
    if kind == "quintic":
        trans = t.number("transition", low=0.0, high=dur, allowed=f"0 < transition <= duration={dur} (s)")
    t.done()
    return Reference(name=name, type=kind, amplitude=amp, duration=dur, transition=trans)


_SCENARIO_KEYS = {
    "rigid": ("time_constant_scale", "gain_scale", "friction_scale", "spring_torque_start", "spring_torque_end",
              "spring_end_angle"),
    "two_mass": ("load_inertia_scale", "stiffness_scale", "gain_scale", "friction_scale", "spring_torque_start",
                 "spring_torque_end", "spring_end_angle"),
    "state_space": ("gain_scale", "friction_scale", "A", "B", "C", "D"),
    "transfer_function": ("gain_scale", "friction_scale"),
}


def _scenario(t: Table, name: str, form: str, rec) -> Scenario:
    keys = _SCENARIO_KEYS[form]
    t.allow(*keys)
    unit = "N m" if form == "two_mass" else "V"
    nums = {
        "time_constant_scale": dict(default=1.0, low=0.0, allowed=_POS),
        "gain_scale": dict(default=1.0, low=0.0, allowed=_POS),
        "load_inertia_scale": dict(default=1.0, low=0.0, allowed=_POS),
        "stiffness_scale": dict(default=1.0, low=0.0, allowed=_POS),
        "friction_scale": dict(default=1.0, low=0.0, low_open=False, allowed="a real number >= 0"),
        "spring_torque_start": dict(default=0.0, low=None, allowed=f"a torque in {unit}"),
        "spring_torque_end": dict(default=0.0, low=None, allowed=f"a torque in {unit}"),
        "spring_end_angle": dict(required=False, low=0.0, allowed="an angle > 0 (rad)"),
    }
    sc = {k: t.number(k, **nums[k]) for k in keys if k in nums}
    if form == "state_space":
        base = {m: _arr(getattr(rec, m)) for m in "ABCD"}
        for m in "ABCD":
            M = t.matrix(m, shape=base[m].shape, required=False)
            if M is not None:
                sc[m] = _rows(M)
    t.done()
    if sc.get("spring_torque_end", 0.0) != sc.get("spring_torque_start", 0.0) and sc.get("spring_end_angle") is None:
        raise ProblemError(f"{t.p('spring_end_angle')} is missing; a spring whose torque changes "
                           "with angle needs the angle (rad) at which spring_torque_end is reached")
    return Scenario(name=name, **sc)


def _pid(pi: Table, m: int):
    if m > 1:
        pi.allow("axes")
        pi.taken.add("axes")
        axes = pi.data.get("axes")
        if not isinstance(axes, list) or len(axes) != m or not all(isinstance(a, dict) for a in axes):
            raise ProblemError(f"{pi.p('axes')} must be a list of {m} PID tables (one per input, decentralized: "
                               "input j is driven by the error of output j), e.g. axes = [{kp = 30.0, ki = 1000.0, "
                               "kd = 0.4}, ...]")
        pi.done()
        return tuple(_pid_one(Table(a, f"{pi.p('axes')}[{j}]")) for j, a in enumerate(axes))
    return _pid_one(pi)


def _pid_one(pi: Table) -> PID:
    pi.allow("kp", "ki", "kd", "derivative_filter", "anti_windup", "tracking_time")
    kp = pi.number("kp", low=0.0, low_open=False, allowed="a gain >= 0 (V/rad)")
    ki = pi.number("ki", low=0.0, low_open=False, allowed="a gain >= 0 (V/(rad s))")
    kd = pi.number("kd", low=0.0, low_open=False, allowed="a gain >= 0 (V s/rad)")
    tf_ = pi.number("derivative_filter", default=0.0, low=0.0, low_open=False, allowed="a time constant >= 0 (s)")
    aw = pi.string("anti_windup", ANTI_WINDUP, default="none")
    tt = pi.number("tracking_time", required=False, low=0.0, allowed="a time constant > 0 (s)")
    pi.done()
    try:
        return PID(kp=kp, ki=ki, kd=kd, derivative_filter=tf_, anti_windup=aw, tracking_time=tt)
    except ValueError as exc:
        raise ProblemError(f"[{pi.path}]: {exc}") from exc


def _specs(t: Table, scenarios: Mapping[str, Scenario]) -> Specs:
    t.allow(*SPEC_NAMES, "overrides")
    vals = {n: t.number(n, required=False, low=0.0, allowed=_POS) for n in SPEC_NAMES}
    overrides = {}
    ov = t.table("overrides", required=False)
    for sname in list(ov.data):
        if sname not in scenarios:
            raise ProblemError(f"{ov.p(sname)} names unknown scenario {sname!r}; known: {sorted(scenarios)}")
        o = ov.table(sname).allow(*SPEC_NAMES)
        overrides[sname] = FrozenMap(
            {n: v for n in SPEC_NAMES if (v := o.number(n, required=False, low=0.0, allowed=_POS)) is not None})
        o.done()
    ov.done()
    t.done()
    return Specs(**vals, overrides=FrozenMap(overrides))


def _flat(d: dict, prefix: str = "") -> dict:
    """``{W1 = {kp = 1}}`` (TOML dotted keys) -> ``{"W1.kp": 1}``."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def _objective(t: Table, references, tuned_refs: tuple[str, ...]):
    from .simulation import METRIC_NAMES  # lazily: simulation imports this module

    metrics = tuple(METRIC_NAMES) + INTEGRAL_METRICS
    t.taken.add("objective")
    if "objective" not in t.data:
        raise ProblemError(f"missing field {t.p('objective')} (a metric name, e.g. \"trajectory_max_error\", "
                           "or a list of {metric, reference, weight} tables)")
    v = t.data["objective"]
    if isinstance(v, str):
        if v in _SPEC_OBJECTIVES:
            metric, rtype = _SPEC_OBJECTIVES[v]
            refs = [r for r in tuned_refs if (references[r].type == "step") == (rtype == "step")]
            if not refs:
                raise ProblemError(f"{t.p('objective')}={v!r} is judged on {rtype} references, but "
                                   f"tuning.references={list(tuned_refs)} has none")
            terms = () if v == "trajectory_max_error" else tuple(ObjectiveTerm(metric, r) for r in refs)
            return v, terms
        if v in metrics:
            return v, tuple(ObjectiveTerm(v, r) for r in tuned_refs)
        raise ProblemError(f"{t.p('objective')}={v!r} is not allowed; use one of "
                           f"{tuple(_SPEC_OBJECTIVES) + metrics} or a list of {{metric, reference, weight}}")
    if not isinstance(v, list) or not v or not all(isinstance(x, dict) for x in v):
        raise ProblemError(f"{t.p('objective')}={v!r} must be a metric name or a non-empty list of tables "
                           '{metric = "max_abs_error", reference = "trajectory", weight = 1.0}')
    terms = []
    for i, d in enumerate(v):
        o = Table(d, f"{t.p('objective')}[{i}]").allow("metric", "reference", "weight")
        metric = o.string("metric", metrics)
        ref = o.string("reference", tuple(references))
        w = o.number("weight", default=1.0, low=0.0, allowed="a weight > 0")
        o.done()
        terms.append(ObjectiveTerm(metric, ref, w))
    return "weighted_sum", tuple(terms)


def _tuning(t: Table, problem: Problem) -> Tuning:
    t.allow("objective", "scenarios", "references", "x0", "lower", "upper", "eps_max_fraction",
            "pole_nyquist_fraction", "min_discrete_phase_margin_deg")
    scen = t.names("scenarios", problem.scenarios, "scenario")
    refs = t.names("references", problem.references, "reference")
    objective, terms = _objective(t, problem.references, refs)
    points, order = {}, None
    for which in ("x0", "lower", "upper"):
        tab = t.table(which)
        raw = _flat(tab.data)
        if not raw:
            raise ProblemError(f"{tab.path} is empty; name the tuned values, e.g. {{ \"W1.kp\" = 70.0, eps = 0.53 }}")
        vals, users = {}, {}
        for k, v in raw.items():
            try:
                full = problem.resolve_name(k, what="tuned variable")
            except ProblemError as exc:
                raise ProblemError(f"{tab.path}: {exc}") from exc
            if full in vals:
                raise ProblemError(f"{tab.path} gives {full!r} twice ({users[full]!r} and {k!r})")
            vals[full] = Table.check_number(f"{tab.path}.{k}", v, low=0.0, low_open=False,
                                            allowed="a real number >= 0")
            users[full] = k
        tab.taken |= set(tab.data)
        if order is None:
            order, names0 = tuple(vals), users
        elif set(vals) != set(order):
            raise ProblemError(f"{tab.path} names {sorted(vals)} but tuning.x0 names {sorted(order)}; "
                               "x0, lower and upper must name the same variables")
        points[which] = vals
    for k in order:
        lo, x, hi = points["lower"][k], points["x0"][k], points["upper"][k]
        if not lo <= x <= hi:
            raise ProblemError(f"tuning.x0.{names0[k]}={x!r} must lie in [lower, upper] = [{lo}, {hi}]")
    try:
        problem.with_parameters(points["x0"])
    except ProblemError as exc:
        raise ProblemError(f"tuning.x0: {exc}") from exc
    out = Tuning(
        objective=objective, scenarios=scen, references=refs, variables=order,
        x0=FrozenMap({k: points["x0"][k] for k in order}), lower=FrozenMap({k: points["lower"][k] for k in order}),
        upper=FrozenMap({k: points["upper"][k] for k in order}),
        eps_max_fraction=t.number("eps_max_fraction", low=0.0, high=1.0, allowed="0 < fraction <= 1"),
        pole_nyquist_fraction=t.number("pole_nyquist_fraction", low=0.0, high=1.0, allowed="0 < fraction <= 1"),
        min_discrete_phase_margin_deg=t.number("min_discrete_phase_margin_deg", low=0.0, high=90.0,
                                               high_open=True, allowed="0 < degrees < 90"),
        objective_terms=terms,
    )
    t.done()
    return out


def _parse(data: dict, source: str) -> Problem:
    root = Table(data, "")
    root.allow("problem", "plant", "weights", "synthesis", "sampling", "actuator", "sensor", "friction",
               "references", "scenarios", "pid", "specs", "two_dof", "feedforward", "tuning")
    pr = root.table("problem").allow("name", "description")
    name = pr.string("name")
    description = pr.string("description", default="")
    pr.done()

    form, rec = _plant(root.table("plant"))
    nominal = _linear(form, rec, Scenario("nominal"), spring=False)
    m, p = nominal.B.shape[1], nominal.C.shape[0]
    _check_hidden(nominal, "[plant]")
    surface_names = tuple(s[0] for s in nominal.surfaces)
    tf_reason = None
    if form == "transfer_function":
        A, B, C, D = rec.realization()
        if np.any(D != 0) or np.any(C @ B != 0):
            tf_reason = ("friction needs the sliding velocity θ' = C A x, a linear function of the state only for "
                         "a strictly proper plant of relative degree >= 2; this num/den has relative degree "
                         f"{len(rec.den) - len(rec.num)}; give the plant as type = \"state_space\" with "
                         "friction_input and friction_velocity")
        elif not (cab := float((C @ A @ B)[0, 0])) > 0:
            tf_reason = (f"the input-equivalent friction decelerates θ' only if C A B > 0, here C A B = "
                         f"{cab!r} (relative degree >= 3, or a negative high-frequency gain); give "
                         "the plant as type = \"state_space\" with friction_input and friction_velocity")

    weights = _weights(root.table("weights"), m, p)

    sy = root.table("synthesis").allow("eps", "gamma_rel")
    eps = sy.number("eps", required=False, low=0.0, high=1.0, high_open=True, allowed="0 < eps < 1")
    grel = sy.number("gamma_rel", required=False, low=1.0, allowed="gamma_rel > 1")
    sy.done()
    if (eps is None) == (grel is None):
        raise ProblemError("[synthesis] needs exactly one of eps (absolute margin, e.g. 0.53) or "
                           f"gamma_rel (gamma/gamma_min, e.g. 1.1); got eps={eps!r}, gamma_rel={grel!r}")
    synthesis = Synthesis(eps=eps, gamma_rel=grel)

    sa = root.table("sampling").allow("Ts", "method", "computation_delay")
    sampling = Sampling(Ts=sa.number("Ts", low=0.0, allowed="a sample time > 0 (s)"),
                        method=sa.string("method", SAMPLING_METHODS, default="tustin"),
                        computation_delay=sa.boolean("computation_delay", default=False))
    sa.done()

    ac = root.table("actuator").allow("saturation")
    actuator = Actuator(saturation=_per_channel(ac, "saturation", m, "input", low=0.0,
                                                allowed="a saturation level > 0 (V)"))
    if isinstance(actuator.saturation, tuple) and min(actuator.saturation) <= 0:
        raise ProblemError(f"actuator.saturation={list(actuator.saturation)} must be > 0 for every input (V)")
    ac.done()

    se = root.table("sensor").allow("quantization")
    sensor = Sensor(quantization=_per_channel(se, "quantization", p, "output", default=0.0, low=0.0,
                                              low_open=False, allowed="a resolution >= 0 (rad; 0 = ideal)"))
    if isinstance(sensor.quantization, tuple) and min(sensor.quantization) < 0:
        raise ProblemError(f"sensor.quantization={list(sensor.quantization)} must be >= 0 for every output (rad)")
    se.done()

    laws = _friction(root, form, surface_names, tf_reason)
    if form == "state_space":
        missing = [s for s in surface_names if s not in laws]
        if missing:
            raise ProblemError(f"[plant] declares the friction surface(s) {missing} without a law; add "
                               + ", ".join(f"[friction.{s}]" for s in missing)
                               + (" (or [friction] for the one surface)" if len(surface_names) == 1 else ""))

    rf = root.table("references")
    references = {n: _reference(rf.table(n), n, p) for n in list(rf.data)}
    rf.done()
    if not references:
        raise ProblemError("[references] must define at least one reference, e.g. [references.step]")

    sc = root.table("scenarios")
    scenarios = {n: _scenario(sc.table(n), n, form, rec) for n in list(sc.data)}
    sc.done()
    if not scenarios:
        raise ProblemError("[scenarios] must define at least one scenario, e.g. [scenarios.nominal]")

    pid = _pid(root.table("pid"), m)
    specs = _specs(root.table("specs", required=False), scenarios)
    two_dof = _two_dof(root.table("two_dof"), sampling.Ts) if root.has("two_dof") else None
    root.taken |= {"two_dof", "feedforward", "tuning"}
    problem = Problem(name=name, description=description, plant_params=rec, weights=weights,
                      synthesis=synthesis, sampling=sampling, actuator=actuator, sensor=sensor,
                      friction=next(iter(laws.values())) if len(laws) == 1 else None,
                      references=FrozenMap(references), scenarios=FrozenMap(scenarios), pid=pid, specs=specs,
                      tuning=None, source=source, plant_form=form, friction_laws=FrozenMap(laws), two_dof=two_dof)
    for s in scenarios:
        _check_hidden(_linear(form, rec, problem.scenarios[s], spring=False), f"scenarios.{s}")
        try:
            problem.mechanism(s)
        except ValueError as exc:
            raise ProblemError(f"scenarios.{s}: {exc}") from exc
    if root.has("feedforward"):
        problem = dataclasses.replace(problem, feedforward=_feedforward(root.table("feedforward"), problem))
    if root.has("tuning"):
        problem = dataclasses.replace(problem, tuning=_tuning(root.table("tuning"), problem))
    root.done()
    return problem


def _inverse_taylor(lin: _Linear) -> tuple[np.ndarray, np.ndarray]:
    """``(k_v, k_a)`` of ``G^{-1}(s) = k_v s + k_a s² + O(s³)`` (:meth:`Problem.feedforward_gains`)."""
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    m, p = B.shape[1], C.shape[0]
    why = ('feedforward.type = "model" inverts the plant, G^-1(s) = k_v s + k_a s^2 + ..., which needs ')
    fix = '; give the gains instead: type = "gains", velocity = ..., acceleration = ...'
    if m != p:
        raise ProblemError(f"{why}as many inputs as outputs; this plant has {m} input(s), {p} output(s){fix}")
    scale = max(1.0, float(np.abs(A).max()))
    tol = 1e-6 * scale          # a repeated pole at 0 splits by ~sqrt(rounding); slower poles count as integrators
    T, Z, k = scipy.linalg.schur(A, output="real", sort=lambda re, im: math.hypot(re, im) <= tol)
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    if k != p or np.abs(T11).max(initial=0.0) > tol:
        raise ProblemError(f"{why}exactly one simple integrator (pole at s = 0) per axis; this plant has {k} "
                           f"pole(s) at s = 0 and {p} axis/axes"
                           + (" (a double integrator: no damping between the input and the measured angle?)"
                              if k > p or k == p and k else "") + fix)
    X = scipy.linalg.solve_sylvester(T11, -T22, -T12) if k < A.shape[0] else np.zeros((k, 0))
    Bt, Ct = Z.T @ B, C @ Z
    B1 = Bt[:k] - X @ Bt[k:]
    B2 = Bt[k:]
    C1, C2 = Ct[:, :k], Ct[:, :k] @ X + Ct[:, k:]
    H0 = C1 @ B1
    H1 = D - (C2 @ np.linalg.solve(T22, B2) if k < A.shape[0] else 0.0)
    if np.linalg.cond(H0) > 1e12:
        raise ProblemError(f"{why}every integrator to be driven by the inputs and seen at the outputs; the "
                           f"residue at s = 0 is singular (condition number {np.linalg.cond(H0):.3g}){fix}")
    kv = np.linalg.inv(H0)
    return kv, -kv @ H1 @ kv


def _input_equivalent_surfaces(lin: _Linear, with_law: tuple[str, ...]):
    """``(name, j, β)`` of every friction surface with a law whose force enters like input ``j``
    (``b = β B e_j``, β > 0) and slides with output ``j``'s velocity (``c = C_j A``, ``C_j B = 0``);
    ``ProblemError`` naming ``feedforward.friction`` for any other surface with a law."""
    out = []
    B, CA, CB = lin.B, lin.C @ lin.A, lin.C @ lin.B
    for name, b, c in lin.surfaces:
        if name not in with_law:
            continue
        beta, *_ = np.linalg.lstsq(B, b, rcond=None)
        j = int(np.argmax(np.abs(beta)))
        e = np.zeros_like(beta)
        e[j] = beta[j]
        bscale = max(float(np.abs(b).max()), 1e-300)
        ok = (np.abs(B @ e - b).max() <= 1e-9 * bscale and beta[j] > 0 and j < CA.shape[0]
              and np.abs(CB[j]).max() <= 1e-9 * float(np.abs(CA[j]).max())
              and np.abs(c - CA[j]).max() <= 1e-9 * max(float(np.abs(c).max()), 1e-300))
        if not ok:
            raise ProblemError(
                f"feedforward.friction = true compensates friction as an input-equivalent force on a measured "
                f"axis, but the friction surface {name!r} is not one: its force does not enter like one input "
                "(b = beta B e_j, beta > 0) or it does not slide with that axis's measured velocity (c = C_j A); "
                "set friction = false")
        out.append((name, j, float(beta[j])))
    return out


def _reference_model_checked(rm: ReferenceModel, where: str, Ts: float) -> ReferenceModel:
    nyquist = math.pi / Ts
    if not rm.bandwidth < nyquist:
        raise ProblemError(f"{where}={rm.bandwidth!r} rad/s is not below the Nyquist frequency pi/Ts = "
                           f"{nyquist:.6g} rad/s of the {Ts} s sampling; a sampled loop cannot follow it")
    return rm


def _two_dof(t: Table, Ts: float) -> TwoDof:
    t.allow("rho", "reference_model")
    rho = t.number("rho", low=0.0, allowed="a weight rho > 0 on the model matching")
    t.taken.add("reference_model")
    if "reference_model" not in t.data:
        raise ProblemError(f"missing field {t.p('reference_model')} (e.g. {{ type = \"second_order\", "
                           "bandwidth = 60.0, damping = 1.0 }})")
    r = Table(t.data["reference_model"], t.p("reference_model"))
    kind = r.string("type", REFERENCE_MODEL_TYPES)
    r.allow("type", "bandwidth", *(("damping",) if kind == "second_order" else ()))
    bw = r.number("bandwidth", low=0.0, allowed="a bandwidth > 0 (rad/s)")
    zeta = (r.number("damping", default=1.0, low=0.0, allowed="a damping ratio > 0")
            if kind == "second_order" else None)
    r.done()
    t.done()
    rm = _reference_model_checked(ReferenceModel(type=kind, bandwidth=bw, damping=zeta), r.p("bandwidth"), Ts)
    return TwoDof(rho=rho, reference_model=rm)


def _feedforward(t: Table, problem: Problem) -> Feedforward:
    kind = t.string("type", FEEDFORWARD_TYPES)
    gains = ("velocity", "acceleration") if kind == "gains" else ()
    t.allow("type", *gains, "friction", "velocity_scale", "acceleration_scale")
    m, p = problem.plant.ninputs, problem.plant.noutputs
    if m != p:
        raise ProblemError(f"[feedforward] needs as many inputs as outputs (one feedforward per axis); this plant "
                           f"has {m} input(s) and {p} output(s)")
    vals = {}
    for key, unit in zip(gains, ("V s/rad", "V s^2/rad")):
        allowed = f"a gain ({unit})" if m == 1 else f"{m} gains ({unit}), one per axis"
        if m > 1:
            vals[key] = tuple(t.vector(key, length=m, allowed=allowed).tolist())
        else:
            vals[key] = (t.number(key, low=None, allowed=allowed),)
    scale = dict(default=1.0, low=0.0, low_open=False, allowed="a scale factor >= 0 (1 = the gains as given)")
    ff = Feedforward(type=kind, **vals, friction=t.boolean("friction", default=False),
                     velocity_scale=t.number("velocity_scale", **scale),
                     acceleration_scale=t.number("acceleration_scale", **scale))
    t.done()
    try:
        dataclasses.replace(problem, feedforward=ff).feedforward_gains()
    except ProblemError as exc:
        raise ProblemError(f"[feedforward]: {exc}") from exc
    return ff


def _builtin_dir():
    """The installed ``hinfopt.builtin_problems`` package, or ``problems/`` of a source checkout."""
    try:
        return resources.files("hinfopt.builtin_problems")
    except ModuleNotFoundError:  # running from a source tree that was not pip-installed
        return Path(__file__).resolve().parent.parent / "problems"


def builtin_problems() -> tuple[str, ...]:
    """Names of the problem files shipped with hinfopt."""
    pkg = _builtin_dir()
    return tuple(sorted(p.name[:-5] for p in pkg.iterdir() if p.name.endswith(".toml")))


def _file_kind(path: Path) -> str | None:
    """What a path that is not a regular file is (None: a regular file)."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return "does not exist"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if stat.S_ISREG(mode):
        return None
    for test, what in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return f"is {what}, not a problem file"
    return "is not a regular file"


def _decode(raw: bytes, source: str) -> str:
    if not raw.strip():
        raise ProblemError(f"{source}: the file is empty; a problem file needs at least [problem], [plant], "
                           "[weights], [synthesis], [sampling], [actuator], [references], [scenarios], [pid]")
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")) or b"\x00" in raw:
        raise ProblemError(f"{source}: not UTF-8 text (binary data or UTF-16); save the problem file as UTF-8")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProblemError(f"{source}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start}; "
                           "latin-1 or another encoding?); save the problem file as UTF-8") from exc


def load_problem(name_or_path: str | Path) -> Problem:
    """Load and validate a problem file.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A built-in name (see :func:`builtin_problems`, e.g. ``"index_table"``)
        or the path of a ``.toml`` file (UTF-8 text).

    Returns
    -------
    Problem

    Raises
    ------
    ProblemError
        Unknown name, a path that is not a readable UTF-8 file, unreadable TOML,
        or any invalid field (the message names the field path, the value and
        what is allowed).
    TypeError
        ``name_or_path`` is neither ``str`` nor a path.
    """
    if not isinstance(name_or_path, (str, Path)):
        raise TypeError(f"name_or_path must be a built-in problem name or a path, got {name_or_path!r}")
    path = Path(name_or_path)
    if isinstance(name_or_path, str) and path.suffix != ".toml" and not path.exists():
        res = _builtin_dir() / f"{name_or_path}.toml"
        if not res.is_file():
            raise ProblemError(f"no built-in problem {name_or_path!r}; built-in: {builtin_problems()}, "
                               "or give the path of a .toml file")
        raw, source = res.read_bytes(), f"builtin:{name_or_path}"
    else:
        kind = _file_kind(path)
        if kind is not None:
            raise ProblemError(f"problem file {str(path)!r} {kind}")
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise ProblemError(f"problem file {str(path)!r} cannot be read: {exc.strerror}") from exc
        source = str(path)
    text = _decode(raw, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{source}: not valid TOML: {exc}") from exc
    if not data:
        raise ProblemError(f"{source}: the file defines no tables (only comments?); see docs/problem-files.md")
    return _parse(data, source)
