r"""Exact simulation of the sampled-data loop of any linear mechanism with friction.

The loop (Choi & Kim (1996) Fig. 1 and sec. 5; ``docs/design.md``, "Friction and
the servo model")::

                                 u_ff[k]
                                    │
    r_k ──► w_k = E_r r_k + E_y y_k ──► K_d ──►(+)── u_k ──► sat ──► [delay] ──► ZOH ──► mechanism ──► x(t)
                        ▲                                                                 │
                        └────────────────── y_k = q·round((C x(kTs) + D v)/q) ◄── sensor ◄─┘

The mechanism is a :class:`~hinfopt.mechanism.Mechanism` (every plant form of a
problem file resolves to one, ``problem.mechanism(scenario)``):

.. math::

    \dot x = A x + B v + d - \sum_i b_i f_i(v_i),\qquad v_i = c_i^\mathsf{T} x ,

with ``v`` the held, saturated (and optionally one-sample delayed) controller
output. The sensor reads ``y_k = C x(kTs) + D v_{k-1}`` (the input held just
before the sample; ``D = 0`` for every mechanism whose output is a position)
quantized per output.

**How it is integrated (exactly).** For the static friction laws
(:mod:`hinfopt.friction`) each surface is *stuck* (``v_i ≡ 0``) or *sliding*
in a direction ``d_i = ±1``; outside the Stribeck zone ``|v_i| ≥ 6.3 v_s`` the
sliding friction is ``d_i F_c + b v_i`` to double precision. The stuck
surfaces ``S`` are held by the forces that keep ``c_jᵀ ẋ = 0``,

.. math::

    f_S = (C_S B_S)^{-1} C_S\,(A x + B v + d - \textstyle\sum_{i \notin S} b_i f_i),\qquad
    \dot x = P_S (A x + B v + d - \textstyle\sum_{i\notin S} b_i f_i),\quad
    P_S = I - B_S (C_S B_S)^{-1} C_S ,

so in every configuration the mechanism is a linear affine ODE ``ż = M_S z``
in ``z = (x, v, 1, d_1 F_{c,1}, …)``. Its matrix exponential is precomputed
per configuration (augmented ``expm`` at ``Ts`` and at a sub-step ``h_S`` with
``‖M_S‖ h_S ≤ 1/2``; cached per mechanism). The events — a sliding velocity
reaching zero (or its Stribeck zone), a holding force reaching the static
level (breakaway; e.g. the load stuck while the motor winds up the shaft) —
are excluded on each sub-step by a curvature bound (``g ≥ min(g(0), g(h)) −
h²/8 · max|g''|``, ``max|g''| ≤ max(|g''(0)|, |g''(h)|) + h/2 · max|g⁽³⁾|`` with
``|g⁽³⁾| ≤ ‖w M_S³‖₁ sup‖e^{M_S t}‖ ‖z‖``),
else located on the sub-steps by a safeguarded root find on the Taylor
polynomial of ``e^{M_S t} z``. At a stop, Karnopp's stick test decides: the
new stuck set's holding forces within the static levels stick, else the
surface with the largest excess slides on in the direction of its force.
Ties are decided by the trend, never by the sign of a rounding error: an
excess, an event function or its rate within rounding of zero (below
:data:`hinfopt.simkernel.TIE_RTOL` times the sum of its terms' magnitudes) is
zero, and the first derivative that is not decides. So with ``F_s = F_c`` a
breakaway stands although the slip acceleration ``c·b (|f| − F_c)`` is zero
there (the slip velocity grows with the holding force's rate), and a surface
whose holding force sits at ``F_s`` breaks away only if that force is rising.
Inside a Stribeck zone the law is nonlinear and is integrated by
Dormand–Prince 5(4) steps under error control (``|err_i| ≤ 1e-12 + 1e-8 |x_i|``
per step, :data:`hinfopt.simkernel.ZONE_RTOL`), each step also limited to
``1/stribeck_steps`` of the zone so that a fast pass is resolved; events there
are located by a root find on the step length. (A fixed RK4 step limited
only by the zone fraction and the time constant ``T`` ignores the Stribeck
curve's negative slope ``max|g'| = (F_s − F_c)√(2/e)/v_s``, which sets the
local time scale of a slow breakaway; the previous release, so built, was
off by up to 6.9e-7 rad in 38 of 1000 Monte-Carlo runs with friction scaled
1.2–1.9×.) LuGre friction (no stick state, stiff bristles) is integrated
with the L-stable Rosenbrock method ROS2, ``lugre_substeps`` per sample. The inner loops are compiled with numba (:mod:`hinfopt.simkernel`).

**Controllers.** Discrete state space ``x⁺ = A_K x + B_K w``,
``u = C_K x + D_K w + u_ff`` on the controller input ``w = E_r r + E_y y``:
1-DOF (negative feedback, ``w = e = r − y``, ``E_r = I``, ``E_y = −I``, see
:mod:`hinfopt.synthesis`) or 2-DOF (``w = [r; y]``, ``E_r = [I; 0]``,
``E_y = [0; I]``, ``K = [K_r, −K_y]`` of :mod:`hinfopt.twodof`; Skogestad &
Postlethwaite 2005, sec. 9.4.3). A 2-DOF ``K`` whose two parts share one
realization exactly (``[K, −K]``) is run as the 1-DOF ``K`` it is (bit for
bit the same run). ``u_ff`` is an additive trajectory feedforward (volts per
sample, before the saturation; ``problem.feedforward_signal``, evaluated at the
middle of the interval the hold applies it over). A
:class:`~hinfopt.pid.PID` runs per axis (the same PID on every output/input
pair of a square MIMO plant: a diagonal controller) with its own anti-windup.

*Anti-windup ``"hanus"``* (Hanus, Kinnaert & Henrotte, Automatica 23 (1987)):
the controller state is updated with the *realizable reference* ``r^r``, the
reference for which the controller's own output would have been the applied
one. The controller's own part of the applied input is ``sat(u) − u_ff``: the
feedforward is not the controller's, so it is not conditioned on (a
feedforward that drives the actuator into saturation reduces what the
controller may use, and the state learns that). With ``D_r = D_K E_r``
(square, invertible; 1-DOF: ``D_K``; 2-DOF: the reference part),
``r^r = D_r⁻¹ (sat(u) − u_ff − C_K x − D_K E_y y)`` and

.. math::

    x^+ = (A_K - B_K E_r D_r^{-1} C_K)\,x + B_K E_r D_r^{-1} (\mathrm{sat}(u) - u_{ff})
          + B_K (I - E_r D_r^{-1} D_K) E_y\, y ,

which for a 1-DOF controller is the self-conditioned form
``x⁺ = (A_K − B_K D_K⁻¹ C_K) x + B_K D_K⁻¹ (sat(u) − u_ff)`` (last term zero).
Unsaturated, ``r^r = r`` and the controller is the plain one.

*Hanus on a lead controller.* The self-conditioned controller's state is the
state the controller would have had if its output had been ``sat(u)``. For a
controller with a large ``D_K`` (the lead of ``W1 = kp(s/ωz + 1)``:
``D_K ≈ 131`` V/rad at ε = 0.53, ≈ 740 V/rad for the tuned
``problem.design(eps=0.30, kp=464, wz=248)``) the "equivalent error"
``D_K⁻¹ sat(u)`` is tiny (5/740 rad against a 0.4 rad error), so during a
saturation the conditioned state forgets the real error and the loop
leaves saturation slightly late: on that tuned design with the 0.4 rad
step the overshoot goes from 0 % to 3.2 % (nominal) and from 2.3 % to 6.8 %
(load). That is the recursion itself, not a defect: an independent
re-implementation of the definition reproduces the controller outputs
sample by sample, and an independent ``solve_ivp`` loop the response
(``tests/test_simulation_general.py``); the previous release gives the same
figures (the 44 % / 52 % once reported are reproduced by neither). Hanus'
conditioning removes the windup of controllers that integrate; a lead
controller without integrator has no windup to remove, so ``"none"`` is
the better choice for it.
"""

from __future__ import annotations

import math
import weakref
from collections import OrderedDict
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import control
import numpy as np
import scipy.linalg as sla

from . import simkernel as _k
from .checks import require_problem
from .checks import plain_json as _plain
from .discrete import discretize
from .friction import LuGre, Stribeck
from .mechanism import Mechanism
from .pid import PID
from .problems import FrozenMap, Problem
from .synthesis import NcfDesign

__all__ = ["simulate", "simulate_mechanism", "SimResult", "ServoLoop", "SimulationError", "build_loop",
           "make_loop", "run_loop", "run_batch", "monte_carlo", "MonteCarloResult", "metrics_table",
           "compute_metrics", "replace_friction", "METRIC_NAMES", "MAX_SAMPLES"]

METRIC_NAMES = ("steady_state_error", "max_abs_error", "settling_time", "overshoot",
                "limit_cycle_amplitude", "saturated_fraction", "stick_slip_events")
ANTI_WINDUP_LTI = ("none", "hanus")
_AW_CODE = {"none": _k.AW_NONE, "hanus": _k.AW_HANUS, "clamping": _k.AW_CLAMPING,
            "back_calculation": _k.AW_BACK}

# The "final part" of a run for the steady-state metrics: its last quarter.
FINAL_FRACTION = 0.25
# Settling band when the problem has no [specs].settling_band (rad).
DEFAULT_SETTLING_BAND = 1e-3
# Largest run accepted (samples): 2e6 samples of a few states are ~100 MB of results.
MAX_SAMPLES = 2_000_000
# Largest number of exact sub-steps per sample interval (‖M‖ Ts / (1/2) rounded up to a power of 2).
MAX_SUBSTEPS = 2**16
# At least 2**_MIN_LEVELS exact sub-steps per sample: the event-free certificate's bound shrinks as h².
_MIN_LEVELS = 2
# Runs simulated together per task in monte_carlo (bounded memory; large enough to amortize a pool).
DEFAULT_CHUNK = 250


class SimulationError(RuntimeError):
    """A run that cannot be simulated exactly (the message says why and what to change)."""


# ---------------------------------------------------------------- the loop data
@dataclass(frozen=True, eq=False)
class ServoLoop:
    """Everything one run needs (picklable; no python-control objects).

    Attributes
    ----------
    mechanism : Mechanism
        The plant with its friction surfaces, saturation and quantization.
    Ts : float
        Sample time (s).
    delay : bool
        One-sample computation delay.
    Ak, Bk, Ck, Dk : ndarray
        The discrete controller ``x⁺ = A_k x + B_k w``, ``u = C_k x + D_k w + u_ff``.
    Er, Ey : ndarray
        Its input ``w = E_r r + E_y y``: 1-DOF (negative feedback, ``u = K (r − y)``)
        ``E_r = I, E_y = −I``; 2-DOF (``u = K [r; y]``, ``K = [K_r, −K_y]``)
        ``E_r = [I; 0], E_y = [0; I]``. ``None`` (default) is the 1-DOF pair.
    aw : str
        ``"none"``, ``"hanus"``, ``"clamping"`` or ``"back_calculation"`` (the last two act on the
        PID integrator states ``integrators`` with gains ``aw_gain = Ts/(k_i T_t)``).
    integrators, aw_gain : tuple
        One entry per input.
    stribeck_steps, lugre_substeps : int
        Numerical resolution of the two non-closed-form parts (see the module docstring).
    """

    mechanism: Mechanism
    Ts: float
    delay: bool
    Ak: np.ndarray
    Bk: np.ndarray
    Ck: np.ndarray
    Dk: np.ndarray
    Er: np.ndarray | None = None
    Ey: np.ndarray | None = None
    aw: str = "none"
    integrators: tuple = ()
    aw_gain: tuple = ()
    stribeck_steps: int = 16
    lugre_substeps: int = 64

    def __post_init__(self):
        p = self.mechanism.n_outputs
        if self.Er is None:
            object.__setattr__(self, "Er", _readonly(np.eye(p)))
        if self.Ey is None:
            object.__setattr__(self, "Ey", _readonly(-np.eye(p)))
        nw = self.Bk.shape[1]
        if self.Er.shape != (nw, p) or self.Ey.shape != (nw, p) or self.Dk.shape[1] != nw:
            raise ValueError(f"ServoLoop: controller input w = Er r + Ey y has {nw} entries (columns of Bk), but "
                             f"Er is {self.Er.shape}, Ey is {self.Ey.shape} and Dk is {self.Dk.shape}; "
                             f"Er and Ey must be ({nw}, {p}) for {p} output(s)")

    @property
    def two_dof(self) -> bool:
        """Whether the controller reads ``r`` and ``y`` separately (``w = [r; y]``)."""
        return self.Er.shape[0] != self.Er.shape[1]


def _readonly(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _pid_matrices(pid: PID, Ts: float, axes: int):
    """Block-diagonal discrete PID, one per axis (states ``(I_i, w_i)``), and its anti-windup data."""
    Kd = pid.discrete(Ts)
    blocks = [np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D)]
    A, B, C, D = (sla.block_diag(*([M] * axes)) for M in blocks)
    gain = Ts / (pid.ki * pid.effective_tracking_time) if pid.anti_windup == "back_calculation" else 0.0
    return A, B, C, D, pid.anti_windup, tuple(2 * i for i in range(axes)), (gain,) * axes


def _is_two_dof_design(controller) -> bool:
    """A 2-DOF design: a ``hinfopt.twodof.TwoDofDesign``, or any object with ``two_dof = True``
    or with a controller ``K`` (inputs ``[r; y]``) and its feedback part ``K_y``."""
    if isinstance(controller, NcfDesign):
        return False
    try:
        from .twodof import TwoDofDesign
    except ImportError:
        TwoDofDesign = ()
    if TwoDofDesign and isinstance(controller, TwoDofDesign):
        return True
    return getattr(controller, "two_dof", False) is True or (hasattr(controller, "K") and hasattr(controller, "K_y"))


def _one_dof_if_shared(K: control.StateSpace, p: int) -> control.StateSpace | None:
    """``K = [K_r, −K_y]`` whose two parts share one realization exactly (``B_r = −B_y``,
    ``D_r = −D_y``) is the 1-DOF controller ``u = K_r (r − y)``: that one (p inputs), else None."""
    B, D = np.asarray(K.B, float), np.asarray(K.D, float)
    if np.array_equal(B[:, :p], -B[:, p:]) and np.array_equal(D[:, :p], -D[:, p:]):
        return control.ss(K.A, B[:, :p], K.C, D[:, :p], K.dt)
    return None


def make_loop(mechanism: Mechanism, controller, Ts: float, *, method: str = "tustin", delay: bool = False,
              anti_windup: str = "none", stribeck_steps: int = 16, lugre_substeps: int = 64) -> ServoLoop:
    """The :class:`ServoLoop` of a mechanism and a controller, without a problem file.

    Parameters
    ----------
    mechanism : Mechanism
    controller : NcfDesign, TwoDofDesign, PID, StateSpace or TransferFunction
        1-DOF (``NcfDesign``, a PID, an LTI system with ``n_outputs`` inputs): negative
        feedback, ``u = K (r − y)``, ``n_inputs × n_outputs``. 2-DOF (a
        ``hinfopt.twodof.TwoDofDesign``, any object with ``K`` and ``K_y``, or an LTI
        system with ``2 n_outputs`` inputs): ``u = K [r; y]`` with ``K = [K_r, −K_y]``
        (Skogestad & Postlethwaite 2005, sec. 9.4.3). A 2-DOF ``K`` whose two parts share
        one realization exactly (``B_r = −B_y``, ``D_r = −D_y``, e.g. ``[K, −K]``) is run
        as the 1-DOF controller ``K_r`` it is. Continuous LTI controllers are discretized
        by ``hinfopt.discretize(K, Ts, method=method)``; a discrete one must have
        ``dt = Ts``. A PID is applied per axis (diagonal) and needs as many inputs as outputs.
    Ts : float
        Sample time (s), > 0.
    method : str
        Discretization of a continuous controller.
    delay : bool
        One-sample computation delay.
    anti_windup : {"none", "hanus"}
        For LTI controllers (a PID carries its own ``anti_windup``). ``"hanus"``
        conditions the controller on its *realizable reference* (Hanus, Kinnaert &
        Henrotte 1987): the ``r^r`` for which the controller's own output would have
        been the applied one, ``sat(u) − u_ff = C_k x + D_k (E_r r^r + E_y y)``; it
        needs ``D_k E_r`` square and invertible (1-DOF: ``D_k``; 2-DOF: ``D_r``).
    stribeck_steps, lugre_substeps : int

    Returns
    -------
    ServoLoop
    """
    if not isinstance(mechanism, Mechanism):
        raise TypeError(f"mechanism must be a hinfopt.mechanism.Mechanism, got {type(mechanism).__name__}")
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (math.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts={Ts!r} must be a sample time > 0 (s)")
    Ts = float(Ts)
    m, p = mechanism.n_inputs, mechanism.n_outputs
    for name, val in (("stribeck_steps", stribeck_steps), ("lugre_substeps", lugre_substeps)):
        if isinstance(val, bool) or not isinstance(val, int) or val < 1:
            raise ValueError(f"{name}={val!r} must be an integer >= 1")
    if isinstance(controller, PID):
        if anti_windup != "none":
            raise ValueError(f"anti_windup={anti_windup!r} applies to LTI controllers; a PID carries its own "
                             f"(PID.anti_windup={controller.anti_windup!r})")
        if m != p:
            raise ValueError(f"a PID runs per axis and needs as many inputs as outputs; the mechanism has "
                             f"{m} inputs and {p} outputs: give an LTI controller")
        A, B, C, D, aw, integ, gain = _pid_matrices(controller, Ts, m)
    else:
        if anti_windup not in ANTI_WINDUP_LTI:
            raise ValueError(f"anti_windup={anti_windup!r} is not allowed; use one of {ANTI_WINDUP_LTI}")
        design_2dof = _is_two_dof_design(controller)
        K = controller.K if (design_2dof or isinstance(controller, NcfDesign)) else controller
        if not isinstance(K, (control.StateSpace, control.TransferFunction)):
            raise TypeError(f"controller={controller!r} must be an NcfDesign, a TwoDofDesign, a PID, or a "
                            "python-control StateSpace/TransferFunction (continuous, or discrete with dt = Ts)")
        if design_2dof and K.ninputs != 2 * p:
            raise ValueError(f"the 2-DOF controller K has {K.ninputs} inputs; the mechanism has {p} output(s), "
                             f"so K = [K_r, -K_y] needs {2 * p} inputs [r; y]")
        two = K.ninputs == 2 * p
        if two:
            K = control.ss(K)
            shared = _one_dof_if_shared(K, p)
            if shared is not None:
                K, two = shared, False
        if K.dt in (0, None):
            Kd = discretize(K, Ts, method=method)
        elif K.dt is True or not math.isclose(float(K.dt), Ts, rel_tol=1e-9):
            raise ValueError(f"controller dt={K.dt!r} does not match the problem's Ts={Ts}; "
                             "give a continuous controller or one discretized at Ts")
        else:
            Kd = control.ss(K)
        Kd = control.ss(Kd)
        A, B, C, D = (np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
        if C.shape[0] != m or B.shape[1] != p * (2 if two else 1):
            raise ValueError(f"controller is {C.shape[0]}x{B.shape[1]} (outputs x inputs); the mechanism needs "
                             f"{m}x{p} (one output per actuator, one input per sensor), or {m}x{2 * p} for a "
                             "2-DOF controller with inputs [r; y]")
        aw, integ, gain = anti_windup, (), ()
        if two:
            Er, Ey = np.vstack([np.eye(p), np.zeros((p, p))]), np.vstack([np.zeros((p, p)), np.eye(p)])
        else:
            Er, Ey = np.eye(p), -np.eye(p)
        if aw == "hanus":
            Dr = D @ Er
            if m != p or abs(np.linalg.det(Dr)) <= 1e-12 * max(1.0, np.max(np.abs(Dr))) ** m:
                raise ValueError(f"anti_windup='hanus' needs a square invertible D of the discrete controller "
                                 f"(its reference part D_r for a 2-DOF controller: Hanus inverts it); "
                                 f"D = {D.tolist()}: use anti_windup='none'")
        return ServoLoop(mechanism=mechanism, Ts=Ts, delay=bool(delay), Ak=_readonly(A), Bk=_readonly(B),
                         Ck=_readonly(C), Dk=_readonly(D), Er=_readonly(Er), Ey=_readonly(Ey), aw=aw,
                         integrators=tuple(integ), aw_gain=tuple(gain), stribeck_steps=stribeck_steps,
                         lugre_substeps=lugre_substeps)
    return ServoLoop(mechanism=mechanism, Ts=Ts, delay=bool(delay), Ak=_readonly(A), Bk=_readonly(B),
                     Ck=_readonly(C), Dk=_readonly(D), aw=aw, integrators=tuple(integ), aw_gain=tuple(gain),
                     stribeck_steps=stribeck_steps, lugre_substeps=lugre_substeps)


def build_loop(problem: Problem, controller=None, *, scenario: str = "nominal",
               anti_windup: str = "none", friction_scale: float = 1.0,
               stribeck_steps: int = 16, lugre_substeps: int = 64) -> ServoLoop:
    """The :class:`ServoLoop` of a problem, scenario and controller (see :func:`simulate`).

    Everything physical comes from ``problem.mechanism(scenario, friction_scale=...)``.
    """
    problem.scenario(scenario)
    if isinstance(friction_scale, bool) or not (isinstance(friction_scale, (int, float))
                                                and math.isfinite(friction_scale) and friction_scale >= 0):
        raise ValueError(f"friction_scale={friction_scale!r} must be a real number >= 0")
    if controller is None:
        controller = problem.design()
    mech = problem.mechanism(scenario, friction_scale=friction_scale)
    return make_loop(mech, controller, problem.Ts, method=problem.sampling.method,
                     delay=problem.sampling.computation_delay, anti_windup=anti_windup,
                     stribeck_steps=stribeck_steps, lugre_substeps=lugre_substeps)


def replace_friction(loop: ServoLoop, friction) -> ServoLoop:
    """``loop`` with another friction law on every surface (same controller, plant and rig).

    ``friction`` is one model (for all surfaces) or a sequence with one model per surface.
    """
    mech = loop.mechanism
    laws = list(friction) if isinstance(friction, (list, tuple)) else [friction] * len(mech.surfaces)
    if len(laws) != len(mech.surfaces):
        raise ValueError(f"friction: {len(laws)} laws given for {len(mech.surfaces)} surfaces")
    surfaces = tuple(replace(s, law=f) for s, f in zip(mech.surfaces, laws))
    return replace(loop, mechanism=replace(mech, surfaces=surfaces))


# ------------------------------------------------------ per-configuration tables
@dataclass(frozen=True, eq=False)
class _Tables:
    """Per-configuration exact propagators of a mechanism at ``Ts`` (see the module docstring).

    Index ``cfg`` is the bit mask of the stuck surfaces.
    """

    Mz: np.ndarray      # (nc, nz, nz) augmented matrices M_S
    PhiT: np.ndarray    # (nc, n, nz)  first n rows of expm(M_S Ts)
    Phih: np.ndarray    # (nc, n, nz)  first n rows of expm(M_S h_S)
    hsub: np.ndarray    # (nc,)        h_S = Ts / 2^L, ‖M_S‖ h_S <= 1/2, L >= _MIN_LEVELS
    Pp: np.ndarray      # (nc, n, n)   P_S
    Hp: np.ndarray      # (nc, s, n)   rows of (C_S B_S)^-1 C_S for the stuck surfaces
    Hz: np.ndarray      # (nc, s, nz)  holding forces as rows on z
    VR2: np.ndarray     # (nc, s, nz+1) row [c_i, 0] M_S² (g'' of a velocity), then ‖[c_i, 0] M_S³‖₁ sup‖e^{M_S t}‖
    HR2: np.ndarray     # (nc, s, nz+1) the same for the holding-force rows Hz_i
    frozen: np.ndarray  # (nc,)        nothing moves in this configuration


_TABLES: OrderedDict = OrderedDict()
_TABLES_MAX = 256


def _sup_norm(Mz: np.ndarray, Ts: float, norm: float) -> float:
    """``sup_{0<=t<=Ts} ‖e^{M t}‖∞``: max over a grid of spacing δ (‖M‖δ <= 0.05) times e^{‖M‖δ}."""
    K = max(8, math.ceil(norm * Ts / 0.05))
    delta = Ts / K
    E = sla.expm(Mz * delta)
    P = np.eye(len(Mz))
    sup = 1.0
    for _ in range(K):
        P = E @ P
        sup = max(sup, float(np.max(np.sum(np.abs(P), axis=1))))
    return sup * math.exp(norm * delta)


def _tables(mech: Mechanism, Ts: float) -> _Tables:
    visc = tuple(float(s.law.viscous) for s in mech.surfaces)
    key = (mech.A.tobytes(), mech.B.tobytes(), mech.d.tobytes(), mech.A.shape, mech.B.shape,
           tuple((s.input.tobytes(), s.velocity.tobytes()) for s in mech.surfaces), visc, Ts)
    hit = _TABLES.get(key)
    if hit is not None:
        _TABLES.move_to_end(key)
        return hit
    n, m, s = mech.n_states, mech.n_inputs, len(mech.surfaces)
    nz = n + m + 1 + s
    nc = 2 ** s
    bv = np.array([sf.input for sf in mech.surfaces]).reshape(s, n)
    cv = np.array([sf.velocity for sf in mech.surfaces]).reshape(s, n)
    out = {k: [] for k in _Tables.__dataclass_fields__}
    for cfg in range(nc):
        stuck = [i for i in range(s) if cfg >> i & 1]
        As = mech.A.copy()
        for i in range(s):
            if i not in stuck:
                As = As - visc[i] * np.outer(bv[i], cv[i])
        full = np.hstack([As, mech.B, mech.d[:, None], -bv.T])
        Hp = np.zeros((s, n))
        Pp = np.eye(n)
        if stuck:
            Bs, Cs = bv[stuck].T, cv[stuck]
            CB = Cs @ Bs
            if np.linalg.cond(CB) > 1e12:
                raise SimulationError(f"surfaces {[mech.surfaces[i].name for i in stuck]} cannot stick together: "
                                      f"the matrix c_i·b_j of their velocities and forces is singular ({CB.tolist()})")
            Hsel = np.linalg.solve(CB, Cs)
            Pp = np.eye(n) - Bs @ Hsel
            Hp[stuck] = Hsel
        Mx = Pp @ full
        Mz = np.zeros((nz, nz))
        Mz[:n] = Mx
        norm = float(np.max(np.sum(np.abs(Mz), axis=1)))
        L = max(_MIN_LEVELS, math.ceil(math.log2(max(norm * Ts / 0.5, 1.0))))
        if 2 ** L > MAX_SUBSTEPS:
            raise SimulationError(f"the mechanism is too stiff for Ts={Ts}: ‖M‖·Ts = {norm * Ts:.3g} needs "
                                  f"{2 ** L} exact sub-steps per sample (limit {MAX_SUBSTEPS}); check the "
                                  "scenario's time-constant scaling or use a smaller Ts")
        hsub = Ts / 2 ** L
        sup = _sup_norm(Mz, Ts, norm)
        M2 = Mz @ Mz
        Hz = Hp @ full
        cz = np.hstack([cv, np.zeros((s, nz - n))])
        # frozen: nothing moves on the constraint set {c_j x = 0, j stuck} (the velocity-free part is zero)
        if stuck:
            N = sla.null_space(cv[stuck]) if len(stuck) < n else np.zeros((n, 0))
        else:
            N = np.eye(n)
        sliding_cols = [n + m + 1 + i for i in range(s) if i not in stuck]
        moving = np.hstack([Mx[:, :n] @ N, Mx[:, n:n + m + 1], Mx[:, sliding_cols]])
        scale = max(1.0, float(np.max(np.abs(full))))
        out["Mz"].append(Mz)
        out["PhiT"].append(sla.expm(Mz * Ts)[:n])
        out["Phih"].append(sla.expm(Mz * hsub)[:n])
        out["hsub"].append(hsub)
        out["Pp"].append(Pp)
        out["Hp"].append(Hp)
        out["Hz"].append(Hz)
        M3 = M2 @ Mz
        out["VR2"].append(np.hstack([cz @ M2, np.sum(np.abs(cz @ M3), axis=1, keepdims=True) * sup]))
        out["HR2"].append(np.hstack([Hz @ M2, np.sum(np.abs(Hz @ M3), axis=1, keepdims=True) * sup]))
        out["frozen"].append(bool(np.max(np.abs(moving), initial=0.0) <= 1e-13 * scale))
    tab = _Tables(**{k: (np.array(v, dtype=bool) if k == "frozen" else np.ascontiguousarray(np.array(v, float)))
                     for k, v in out.items()})
    _TABLES[key] = tab
    if len(_TABLES) > _TABLES_MAX:
        _TABLES.popitem(last=False)
    return tab


def _surface_levels(mech: Mechanism):
    """Per-surface arrays ``b, c, F_c, F_s, F_s − F_c (Stribeck only), v_s, viscous, zone``."""
    s, n = len(mech.surfaces), mech.n_states
    bv = np.array([sf.input for sf in mech.surfaces], float).reshape(s, n)
    cv = np.array([sf.velocity for sf in mech.surfaces], float).reshape(s, n)
    Fc, Fs, dF, vs, visc, zone = (np.zeros(s) for _ in range(6))
    for i, sf in enumerate(mech.surfaces):
        law = sf.law
        Fc[i], Fs[i], visc[i] = law.coulomb, law.static, law.viscous
        stribeck = isinstance(law, Stribeck)
        vs[i] = law.stribeck_velocity if stribeck else 1.0
        dF[i] = (law.static - law.coulomb) if stribeck else 0.0
        zone[i] = law.stribeck_zone
    return bv, cv, Fc, Fs, dF, vs, visc, zone


# ------------------------------------------------------------------ one run
def _reference_matrix(r, p: int) -> np.ndarray:
    r = np.asarray(r, float)
    if r.ndim == 1 and p == 1:
        r = r[:, None]
    if r.ndim != 2 or r.shape[1] != p:
        raise ValueError(f"reference samples have shape {np.shape(r)}; the mechanism has {p} output(s): "
                         f"give shape (N,) for one output or (N, {p})")
    if r.shape[0] < 1 or r.shape[0] > MAX_SAMPLES:
        raise ValueError(f"a run of {r.shape[0]} samples is outside 1..{MAX_SAMPLES}; shorten the duration "
                         "or increase Ts (or split the run)")
    if not np.all(np.isfinite(r)):
        raise ValueError("reference samples contain a non-finite value")
    return np.ascontiguousarray(r)


def _feedforward_matrix(uff, N: int, m: int, name: str = "uff") -> np.ndarray:
    """``uff`` as a finite (N, m) array (``(N,)`` accepted for one input), or a ValueError naming it."""
    try:
        a = np.array(uff, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name}={uff!r} must be an array of feedforward inputs (V), shape ({N}, {m})") from None
    if a.ndim == 1 and m == 1:
        a = a[:, None]
    if a.shape != (N, m):
        raise ValueError(f"{name} has shape {np.shape(uff)}; the run has {N} samples and {m} input(s): give "
                         f"shape ({N}, {m})" + (f" or ({N},)" if m == 1 else ""))
    if not np.all(np.isfinite(a)):
        k = int(np.argmin(np.all(np.isfinite(a), axis=1)))
        raise ValueError(f"{name} has a non-finite entry at sample {k}: {a[k].tolist()}; feedforward inputs "
                         "must be finite volts")
    return np.ascontiguousarray(a)


def _hanus_matrices(loop: ServoLoop):
    """``A_h, B_h, H_y`` of Hanus' realizable-reference form (see :func:`make_loop`):
    ``r^r = D_r⁻¹ (u_a − C x − D E_y y)``, ``D_r = D E_r``, so ``x⁺ = A x + B (E_r r^r + E_y y)
    = (A − B E_r D_r⁻¹ C) x + B E_r D_r⁻¹ u_a + B (I − E_r D_r⁻¹ D) E_y y``; the last term is
    zero for a 1-DOF controller (``E_r = I``) and is set to exactly zero there."""
    A, B, C, D, Er, Ey = loop.Ak, loop.Bk, loop.Ck, loop.Dk, loop.Er, loop.Ey
    G = B @ Er @ np.linalg.inv(D @ Er)          # B E_r D_r⁻¹
    if not loop.two_dof:
        return A - G @ C, G, np.zeros((A.shape[0], Er.shape[1]))
    return A - G @ C, G, B @ Ey - G @ (D @ Ey)


@dataclass(frozen=True, eq=False)
class _Prepared:
    """The kernel arguments of a loop that do not depend on the run (cached per loop)."""

    common: tuple       # C, D, quantization, saturation, A, B, d, b, c (of the surfaces)
    levels: tuple       # F_c, F_s, F_s − F_c (Stribeck), v_s, viscous, zone (per surface)
    ctrl: tuple         # E_r, E_y, A_k, B_k, C_k, D_k, B_s, H_y, aw code, integrators, aw gains
    lugre: tuple | None  # (sigma0, sigma1) with LuGre friction on every surface, else None
    tables: _Tables | None


_PREPARED: "weakref.WeakKeyDictionary[ServoLoop, _Prepared]" = weakref.WeakKeyDictionary()


def _prepare(loop: ServoLoop) -> _Prepared:
    hit = _PREPARED.get(loop)
    if hit is not None:
        return hit
    mech = loop.mechanism
    m, p = mech.n_inputs, mech.n_outputs
    if not np.all(np.isfinite(mech.saturation)):
        raise ValueError(f"saturation={mech.saturation.tolist()} must be finite (V)")
    bv, cv, Fc, Fs, dF, vs, visc, zone = _surface_levels(mech)
    Ak, Bk = loop.Ak, loop.Bk
    Bs, Hy = np.zeros((Ak.shape[0], m)), np.zeros((Ak.shape[0], p))
    if loop.aw == "hanus":
        Ak, Bs, Hy = _hanus_matrices(loop)
        Bk = np.zeros_like(loop.Bk)
    integ = np.array(loop.integrators if loop.integrators else (0,) * m, dtype=np.int64)
    awg = np.array(loop.aw_gain if loop.aw_gain else (0.0,) * m, float)
    ctrl = (np.ascontiguousarray(loop.Er), np.ascontiguousarray(loop.Ey), np.ascontiguousarray(Ak),
            np.ascontiguousarray(Bk), loop.Ck, loop.Dk, np.ascontiguousarray(Bs), np.ascontiguousarray(Hy),
            _AW_CODE[loop.aw], integ, awg)
    lugre = [isinstance(sf.law, LuGre) for sf in mech.surfaces]
    if any(lugre) and not all(lugre):
        raise ValueError("a mechanism mixing LuGre and static friction laws is not supported; "
                         "use LuGre on every surface or on none")
    sig = None
    if any(lugre):
        sig = (np.array([sf.law.sigma0 for sf in mech.surfaces]), np.array([sf.law.sigma1 for sf in mech.surfaces]))
    prep = _Prepared(common=(mech.C, mech.D, mech.quantization, mech.saturation, mech.A, mech.B, mech.d, bv, cv),
                     levels=(Fc, Fs, dF, vs, visc, zone), ctrl=ctrl, lugre=sig,
                     tables=None if sig is not None else _tables(mech, loop.Ts))
    _PREPARED[loop] = prep
    return prep


def _refuse_status(status: int, at: int, Ts: float) -> None:
    if status != 0:
        raise SimulationError(f"friction events chattered: more than {_k.MAX_EVENTS} events or zone steps in "
                              f"the sample interval at t={at * Ts:.6g} s; the friction configuration is "
                              "degenerate for this mechanism (e.g. a time constant scaled towards 0) — check "
                              "the scenario's scaling and the friction levels")


def _nonfinite(t: float) -> SimulationError:
    return SimulationError(f"the state became non-finite at t={t:.6g} s (the loop is unstable "
                           "or the input overflowed); check the controller and the saturation")


def _refuse_nonfinite(X: np.ndarray, Ts: float) -> None:
    """Refuse a run whose state (N, n) became non-finite."""
    if not np.all(np.isfinite(X)):
        raise _nonfinite(int(np.argmin(np.all(np.isfinite(X), axis=1))) * Ts)


def run_loop(loop: ServoLoop, r: np.ndarray, uff=None) -> dict:
    """Simulate ``loop`` for the reference samples ``r`` (at ``k Ts``; shape ``(N,)`` or ``(N, p)``).

    ``uff`` : optional (N, m) (or (N,) for one input) feedforward added to the controller
    output before the saturation, ``u_k = C_k x_k + D_k w_k + u_ff[k]`` (``None``: zero).

    Returns a dict of sample arrays: ``x`` (N, n) the state, ``theta`` the true outputs
    ``C x + D v``, ``omega`` the output rate ``C A x`` (rad/s; the velocity of the measured
    coordinate), ``y`` the measurement, ``u`` the controller output, ``u_applied`` the held
    input, ``stick_slip_events`` the breakaways per interval. Single-output (single-input)
    arrays are 1-D.
    """
    mech = loop.mechanism
    n, m, p = mech.n_states, mech.n_inputs, mech.n_outputs
    R = _reference_matrix(r, p)
    N = R.shape[0]
    prep = _prepare(loop)
    X, Y = np.empty((N, n)), np.empty((N, p))
    U, UA = np.empty((N, m)), np.empty((N, m))
    ev = np.zeros(N, dtype=np.int64)
    U_ff = np.zeros((N, m)) if uff is None else _feedforward_matrix(uff, N, m)
    Fc, Fs, dF, vs, visc, zone = prep.levels
    if prep.lugre is not None:
        status, at = _k.run_lugre(R, U_ff, loop.Ts, loop.delay, loop.lugre_substeps, *prep.common, Fc, Fs, vs,
                                  visc, *prep.lugre, *prep.ctrl, X, Y, U, UA, ev)
    else:
        tb = prep.tables
        status, at = _k.run_static(R, U_ff, loop.Ts, loop.delay, *prep.common, Fc, Fs, dF, vs, visc, zone,
                                   float(loop.stribeck_steps), tb.Mz, tb.PhiT, tb.Phih, tb.hsub, tb.Pp, tb.Hp,
                                   tb.Hz, tb.VR2, tb.HR2, tb.frozen, *prep.ctrl, X, Y, U, UA, ev)
    _refuse_status(status, at, loop.Ts)
    _refuse_nonfinite(X, loop.Ts)
    v_before = np.vstack([np.zeros((1, m)), UA[:-1]])
    theta = X @ mech.C.T + v_before @ mech.D.T
    omega = X @ (mech.C @ mech.A).T

    def sq(a, k):
        return a[:, 0] if k == 1 else a
    return {"x": X, "theta": sq(theta, p), "omega": sq(omega, p), "y": sq(Y, p), "u": sq(U, m),
            "u_applied": sq(UA, m), "stick_slip_events": ev}


def _scaled_levels(loop: ServoLoop, factors: np.ndarray):
    """Per-run friction arrays ``(F_c, F_s, F_s − F_c, zone)``, each (R, s), of ``loop`` with every
    surface's law scaled by ``factors[i]`` — exactly what ``law.scaled(f)`` gives the kernel (force
    levels times f; the Stribeck zone vanishes where the scaled levels are equal); None when the
    per-run tables would differ (a viscous term, scaled with the levels) or the friction is LuGre."""
    prep = _prepare(loop)
    Fc, Fs, dF, vs, visc, zone = prep.levels
    if prep.lugre is not None or np.any(visc != 0.0):
        return None
    laws = [sf.law for sf in loop.mechanism.surfaces]
    stribeck = np.array([isinstance(law, Stribeck) for law in laws], bool)
    FcR = Fc[None, :] * factors[:, None]
    FsR = Fs[None, :] * factors[:, None]
    dFR = np.where(stribeck[None, :], FsR - FcR, 0.0)
    zoneR = np.where(stribeck[None, :] & (FsR != FcR), zone[None, :], 0.0)
    return np.ascontiguousarray(FcR), np.ascontiguousarray(FsR), np.ascontiguousarray(dFR), np.ascontiguousarray(zoneR)


def _run_scaled(loop: ServoLoop, factors: np.ndarray, R: np.ndarray, U_ff: np.ndarray):
    """The runs of ``loop`` with friction scaled by each of ``factors``, in one compiled call:
    ``theta`` (R, N, p), ``u`` (R, N, m), ``events`` (R, N); or None (see :func:`_scaled_levels`)."""
    lv = _scaled_levels(loop, factors)
    if lv is None:
        return None
    FcR, FsR, dFR, zoneR = lv
    prep = _prepare(loop)
    mech = loop.mechanism
    nr, (N, p), m = len(factors), R.shape, mech.n_inputs
    theta, U = np.empty((nr, N, p)), np.empty((nr, N, m))
    ev, status = np.zeros((nr, N), dtype=np.int64), np.zeros((nr, 2), dtype=np.int64)
    _, _, _, vs, visc, _ = prep.levels
    tb = prep.tables
    _k.run_static_many(R, U_ff, loop.Ts, loop.delay, *prep.common, FcR, FsR, dFR, vs, visc, zoneR,
                       float(loop.stribeck_steps), tb.Mz, tb.PhiT, tb.Phih, tb.hsub, tb.Pp, tb.Hp, tb.Hz, tb.VR2,
                       tb.HR2, tb.frozen, *prep.ctrl, theta, U, ev, status)
    for st, at in status:
        if st == 2:
            raise _nonfinite(int(at) * loop.Ts)
        _refuse_status(int(st), int(at), loop.Ts)
    return theta, U, ev


def run_batch(loops: Sequence[ServoLoop], r: np.ndarray, uff=None) -> dict:
    """Simulate many loops on the same reference (and feedforward ``uff``, as in :func:`run_loop`);
    the dict of :func:`run_loop` with a leading run axis."""
    loops = list(loops)
    if not loops:
        raise ValueError("run_batch: loops is empty")
    runs = [run_loop(lp, r, uff) for lp in loops]
    return {key: np.array([run[key] for run in runs]) for key in runs[0]}


# ------------------------------------------------------------------ metrics
def _metric_rows(t, r, theta, u, saturation, events, band) -> dict[str, np.ndarray]:
    """Metrics of R runs at once: ``r`` (N,) or (R, N), ``theta`` (R, N), ``u`` (R, N) or (R, N, m),
    ``events`` (R, N), ``band`` scalar or (R,). One value per run (see :func:`compute_metrics`)."""
    theta = np.atleast_2d(theta)
    r = np.broadcast_to(r, theta.shape)
    band = np.broadcast_to(np.asarray(band, float), theta.shape[:1])
    e = r - theta
    final = t >= t[-1] * (1.0 - FINAL_FRACTION)
    ef = e[:, final]
    abs_e = np.abs(e)
    out_band = abs_e > band[:, None]
    N = e.shape[1]
    any_out = out_band.any(axis=1)
    last = N - 1 - np.argmax(out_band[:, ::-1], axis=1)
    settling = np.where(~any_out, 0.0, np.where(last == N - 1, math.inf, t[np.minimum(last + 1, N - 1)]))
    r_end = r[:, -1]
    sgn = np.where(r_end >= 0, 1.0, -1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        over = np.where(r_end != 0, np.maximum(0.0, np.max(sgn[:, None] * (theta - r_end[:, None]), axis=1))
                        / np.abs(r_end), 0.0)
    u = np.asarray(u)
    sat = np.asarray(saturation, float)
    saturated = np.abs(u) > (sat if u.ndim == 3 else sat.reshape(-1)[0])
    if u.ndim == 3:
        saturated = saturated.any(axis=2)
    return {
        "steady_state_error": np.abs(np.mean(ef, axis=1)),
        "max_abs_error": np.max(abs_e, axis=1),
        "settling_time": settling,
        "overshoot": over,
        "limit_cycle_amplitude": 0.5 * (np.max(ef, axis=1) - np.min(ef, axis=1)),
        "saturated_fraction": np.mean(saturated, axis=1),
        "stick_slip_events": np.sum(np.atleast_2d(events)[:, final], axis=1).astype(float),
    }


def compute_metrics(t, r, theta, u, saturation, events, *, band: float) -> dict[str, float]:
    """The run metrics (see :func:`simulate`), on the true error ``e = r - θ``.

    For several outputs (``theta`` of shape (N, p)) each metric is the worst over the
    outputs (largest error, latest settling, largest overshoot); ``saturated_fraction``
    counts the samples where any input saturates.
    """
    theta = np.asarray(theta, float)
    r = np.asarray(r, float)
    if theta.ndim == 1:
        rows = _metric_rows(t, r, theta[None], np.asarray(u)[None], saturation, np.asarray(events)[None], band)
        return {k: float(v[0]) for k, v in rows.items()}
    p = theta.shape[1]
    u = np.asarray(u)
    U = u[None, :, :] if u.ndim == 2 else u[None, :, None]
    per = [_metric_rows(t, r[:, j] if r.ndim == 2 else r, theta[None, :, j], U, saturation,
                        np.asarray(events)[None], band) for j in range(p)]
    return {k: float(max(pp[k][0] for pp in per)) for k in METRIC_NAMES}


@dataclass(frozen=True)
class SimResult:
    """One simulated run (samples at ``t_k = k Ts``).

    Attributes
    ----------
    t, r : ndarray
        Sample times (s) and reference (rad); ``r`` is (N, p) for several outputs.
    y : ndarray
        Measured (quantized) outputs.
    theta, omega : ndarray
        True outputs ``C x`` (rad) and output rates ``C A x`` (rad/s).
    u : ndarray
        Controller output before saturation (V), (N, m) for several inputs.
    u_applied : ndarray
        Input applied over the following interval (saturated, delayed).
    e : ndarray
        True tracking error ``r - θ`` (rad); the controller sees ``r - y``.
    metrics : Mapping[str, float]
        ``steady_state_error`` (|mean e| over the final quarter), ``max_abs_error``,
        ``settling_time`` (last entry into ``|e| <= band``, inf if never; ``band`` is the
        scenario's ``settling_band`` from ``problem.specs.limits(scenario)``, default 1e-3 rad),
        ``overshoot`` (beyond the final reference, fraction of it),
        ``limit_cycle_amplitude`` (half peak-to-peak of e over the final quarter),
        ``saturated_fraction`` (samples with ``|u| >`` saturation),
        ``stick_slip_events`` (breakaways in the final quarter: hunting). Several outputs:
        the worst output (:func:`compute_metrics`).
    scenario, reference, controller : str
    x : ndarray or None
        The mechanism's state at the samples, (N, n).
    uff : ndarray or None
        The feedforward added to the controller output (V), shaped like ``u``; None without.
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
    x: np.ndarray | None = None
    uff: np.ndarray | None = None

    def __repr__(self) -> str:
        m = ", ".join(f"{k}={v:.4g}" for k, v in self.metrics.items())
        return (f"SimResult({self.controller} | {self.reference} | {self.scenario}: {len(self.t)} samples "
                f"to t={self.t[-1]:.3g} s; {m})")

    def to_dict(self) -> dict:
        """Plain JSON types (arrays as nested lists, non-finite numbers as None)."""
        return {name: _plain(getattr(self, name)) for name in self.__dataclass_fields__}


def _label(controller) -> str:
    if controller is None or isinstance(controller, NcfDesign):
        return "H-inf"
    if _is_two_dof_design(controller):
        return "H-inf 2-DOF"
    if isinstance(controller, PID):
        return "PID"
    return type(controller).__name__


def _check_duration(duration, Ts: float) -> int:
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
            math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} must be a time > 0 in seconds (or None for the reference's)")
    N = int(round(duration / Ts)) + 1
    if N > MAX_SAMPLES:
        raise ValueError(f"duration={duration!r} s at Ts={Ts!r} s is {N} samples, above the limit of "
                         f"{MAX_SAMPLES}; shorten the duration, increase Ts, or split the run")
    return N


def _problem_feedforward(problem: Problem, feedforward, reference: str, t: np.ndarray, m: int):
    """The (N, m) feedforward of a run, or None (see :func:`simulate`, ``feedforward``)."""
    if feedforward is False:
        return None
    if feedforward is None or feedforward is True:
        signal = getattr(problem, "feedforward_signal", None)
        uff = None if signal is None else signal(reference, t)
        if uff is None:
            if feedforward is True:
                raise ValueError(f"feedforward=True asks for the problem's feedforward, but problem "
                                 f"{problem.name!r} has none: add a [feedforward] table to its file, or give an "
                                 "(N, m) array, or feedforward=False")
            return None
        return _feedforward_matrix(uff, len(t), m, "problem.feedforward_signal(...)")
    return _feedforward_matrix(feedforward, len(t), m, "feedforward")


def simulate(problem: Problem, controller=None, *, reference: str = "step", scenario: str = "nominal",
             duration: float | None = None, anti_windup: str = "none", friction_scale: float = 1.0,
             stribeck_steps: int = 16, lugre_substeps: int = 64, feedforward=None) -> SimResult:
    """Simulate the sampled-data loop of ``problem`` exactly (see the module docstring).

    Parameters
    ----------
    problem : Problem
        Everything physical from ``problem.mechanism(scenario, friction_scale=...)``.
    controller : NcfDesign, TwoDofDesign, PID, StateSpace or TransferFunction, optional
        1-DOF: negative feedback, ``u = K (r − y)``; 2-DOF: ``u = K [r; y]`` with
        ``K = [K_r, −K_y]`` (see :func:`make_loop`). ``None`` = ``problem.design()``. A
        continuous LTI controller (and a design's ``K``) is discretized
        by ``hinfopt.discretize(K, Ts, method=problem.sampling.method)``; a
        discrete one must have ``dt = Ts``. A PID runs per axis (diagonal).
    reference : str
        Name in ``problem.references``.
    scenario : str
        Name in ``problem.scenarios``.
    duration : float, optional
        Seconds; default the reference's duration; at most :data:`MAX_SAMPLES` samples.
    anti_windup : {"none", "hanus"}
        For LTI controllers: ``"hanus"`` runs the self-conditioned form
        ``x⁺ = (A - B D⁻¹ C) x + B D⁻¹ sat(u)`` (Hanus, Kinnaert & Henrotte,
        Automatica 1987; the paper's sec. 3 remark; see the module docstring for
        what it does to a lead controller). A PID uses its own ``anti_windup`` field.
    friction_scale : float
        Extra factor on the scenario's friction levels (Monte Carlo).
    stribeck_steps, lugre_substeps : int
        Numerical resolution of the two non-closed-form parts (see module docstring).
    feedforward : None, bool or array
        Added to the controller output before the saturation,
        ``u_k = C_k x_k + D_k w_k + u_ff[k]``, for any controller. ``None`` (default): the
        problem's own, ``problem.feedforward_signal(reference, t)`` (none if the problem
        has no ``[feedforward]``); ``True``: the problem's, refused if it has none;
        ``False``: off; an array: ``(N, m)`` volts per sample (``(N,)`` for one input).

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationError
        A run that cannot be simulated exactly (chattering events, too stiff for ``Ts``).

    Examples
    --------
    >>> from hinfopt.problems import load_problem
    >>> res = simulate(load_problem("index_table"), reference="step")
    >>> bool(res.metrics["steady_state_error"] < 0.008 / 48.9)   # inside the dead band F_s/|K(0)|
    True
    """
    require_problem(problem)
    ref = problem.reference(reference)
    problem.scenario(scenario)
    N = _check_duration(ref.duration if duration is None else duration, problem.Ts)
    if controller is None:
        controller = problem.design()
    loop = build_loop(problem, controller, scenario=scenario, anti_windup=anti_windup,
                      friction_scale=friction_scale, stribeck_steps=stribeck_steps,
                      lugre_substeps=lugre_substeps)
    t = np.arange(N) * problem.Ts
    r = ref(t)
    uff = _problem_feedforward(problem, feedforward, reference, t, loop.mechanism.n_inputs)
    out = run_loop(loop, r, uff)
    band = problem.specs.limits(scenario).get("settling_band", DEFAULT_SETTLING_BAND)
    metrics = compute_metrics(t, r, out["theta"], out["u"], loop.mechanism.saturation,
                              out["stick_slip_events"], band=band)
    return SimResult(t=t, r=r, y=out["y"], theta=out["theta"], omega=out["omega"], u=out["u"],
                     u_applied=out["u_applied"], e=r - out["theta"], metrics=FrozenMap(metrics),
                     scenario=scenario, reference=reference, controller=_label(controller), x=out["x"],
                     uff=_like_u(uff))


def _like_u(uff):
    """The recorded feedforward: None, or shaped like ``SimResult.u`` (1-D for one input)."""
    return None if uff is None else (uff[:, 0] if uff.shape[1] == 1 else uff)


def simulate_mechanism(mechanism: Mechanism, controller, r, Ts: float, *, method: str = "tustin",
                       delay: bool = False, anti_windup: str = "none", band: float = DEFAULT_SETTLING_BAND,
                       stribeck_steps: int = 16, lugre_substeps: int = 64, feedforward=None) -> SimResult:
    """Simulate a :class:`~hinfopt.mechanism.Mechanism` directly (no problem file).

    Parameters
    ----------
    mechanism : Mechanism
    controller : PID, StateSpace or TransferFunction
        As in :func:`make_loop` (negative feedback, continuous or discrete at ``Ts``).
    r : array
        Reference samples at ``k Ts``: shape (N,) for one output, (N, p) for p outputs.
    Ts : float
    method, delay, anti_windup, stribeck_steps, lugre_substeps
        As in :func:`make_loop`.
    band : float
        Settling band of the metrics (rad).
    feedforward : array, optional
        ``(N, m)`` (``(N,)`` for one input) volts added to the controller output (as in :func:`run_loop`).

    Returns
    -------
    SimResult
        ``scenario`` "", ``reference`` "samples".
    """
    loop = make_loop(mechanism, controller, Ts, method=method, delay=delay, anti_windup=anti_windup,
                     stribeck_steps=stribeck_steps, lugre_substeps=lugre_substeps)
    R = _reference_matrix(r, mechanism.n_outputs)
    r = R[:, 0] if mechanism.n_outputs == 1 else R
    t = np.arange(len(R)) * loop.Ts
    uff = None if feedforward is None else _feedforward_matrix(feedforward, len(R), mechanism.n_inputs,
                                                                 "feedforward")
    out = run_loop(loop, r, uff)
    metrics = compute_metrics(t, r, out["theta"], out["u"], mechanism.saturation, out["stick_slip_events"],
                              band=band)
    return SimResult(t=t, r=r, y=out["y"], theta=out["theta"], omega=out["omega"], u=out["u"],
                     u_applied=out["u_applied"], e=r - out["theta"], metrics=FrozenMap(metrics),
                     scenario="", reference="samples", controller=_label(controller), x=out["x"],
                     uff=_like_u(uff))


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

    def to_dict(self) -> dict:
        """Plain JSON types (arrays as lists, non-finite numbers as None)."""
        return {name: _plain(getattr(self, name)) for name in self.__dataclass_fields__}


def _run_chunk(loops: Mapping[str, ServoLoop], runs: list, t: np.ndarray, r: np.ndarray,
               bands: Mapping[str, float], uff: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Plain picklable worker: the runs ``(scenario, friction factor)`` on the scenarios' loops
    (each surface's law scaled by the factor, as ``problem.mechanism(scenario, friction_scale=f)``
    does); returns the metrics as arrays (one entry per run), computed for the chunk at once.

    The runs of one scenario go to the compiled multi-run kernel in one call
    (:func:`hinfopt.simkernel.run_static_many`); LuGre friction and viscous terms (whose scaled
    tables differ per run) run one by one through :func:`run_loop`."""
    first = loops[runs[0][0]].mechanism
    p, m = first.n_outputs, first.n_inputs
    R = _reference_matrix(r, p)
    N = R.shape[0]
    U_ff = np.zeros((N, m)) if uff is None else _feedforward_matrix(uff, N, m)
    theta, u = np.empty((len(runs), N, p)), np.empty((len(runs), N, m))
    events = np.empty((len(runs), N), dtype=np.int64)
    for sc in dict.fromkeys(sc for sc, _ in runs):
        idx = np.array([i for i, (s_, _) in enumerate(runs) if s_ == sc])
        factors = np.array([runs[i][1] for i in idx], float)
        base = loops[sc]
        out = _run_scaled(base, factors, R, U_ff)
        if out is None:
            one = [run_loop(replace_friction(base, [sf.law.scaled(f) for sf in base.mechanism.surfaces]), R, U_ff)
                   for f in factors]
            out = (np.array([o["theta"].reshape(N, p) for o in one]), np.array([o["u"].reshape(N, m) for o in one]),
                   np.array([o["stick_slip_events"] for o in one]))
        theta[idx], u[idx], events[idx] = out
    band = np.array([bands[sc] for sc, _ in runs])
    theta = theta[:, :, 0] if p == 1 else theta
    u = u[:, :, 0] if m == 1 else u
    if theta.ndim == 2:
        return _metric_rows(t, r, theta, u, first.saturation, events, band)
    per = [_metric_rows(t, r[:, j] if np.ndim(r) == 2 else r, theta[:, :, j],
                        u if u.ndim == 3 else u[:, :, None], first.saturation, events, band)
           for j in range(theta.shape[2])]
    return {k: np.max([pp[k] for pp in per], axis=0) for k in METRIC_NAMES}


def monte_carlo(problem: Problem, controller=None, *, n_runs: int = 1000, scenarios: Sequence[str] | None = None,
                reference: str = "step", friction_scale_range: tuple[float, float] = (0.5, 2.0),
                seed: int = 0, executor: Executor | None = None, chunk_size: int | None = None,
                feedforward=None) -> MonteCarloResult:
    """Monte Carlo over scenarios and friction levels on the exact simulator.

    Run ``i`` uses scenario ``scenarios[i % len(scenarios)]`` and an extra friction
    factor drawn log-uniformly from ``friction_scale_range`` by
    ``np.random.default_rng(seed)``. A run that cannot be simulated raises (as
    :func:`simulate` does); no metric is ever NaN.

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
        function :func:`_run_chunk`); ``None`` runs serially, chunk by chunk. The
        runs of a chunk that share a scenario are one compiled call
        (:func:`hinfopt.simkernel.run_static_many`), so a task costs no Python per run.
    chunk_size : int, optional
        Runs per task (memory is bounded by one chunk's trajectories). Default
        :data:`DEFAULT_CHUNK` (serial), ``ceil(n_runs / 8)`` capped at it with an executor.
    feedforward : None, bool or array
        As in :func:`simulate` (the same for every run).

    Returns
    -------
    MonteCarloResult
    """
    require_problem(problem)
    if isinstance(n_runs, bool) or not isinstance(n_runs, int) or n_runs < 1:
        raise ValueError(f"n_runs={n_runs!r} must be an integer >= 1")
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor={executor!r} must be a concurrent.futures.Executor (or None for serial)")
    if chunk_size is None:
        chunk_size = DEFAULT_CHUNK if executor is None else max(1, min(DEFAULT_CHUNK, math.ceil(n_runs / 8)))
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size={chunk_size!r} must be an integer >= 1 (or None)")
    try:
        lo, hi = (float(v) for v in friction_scale_range)
    except (TypeError, ValueError):
        raise ValueError(f"friction_scale_range={friction_scale_range!r} must be (low, high) numbers") from None
    if not (0 < lo <= hi and math.isfinite(hi)):
        raise ValueError(f"friction_scale_range={friction_scale_range!r} must be (low, high) with 0 < low <= high")
    names = tuple(problem.scenarios) if scenarios is None else tuple(scenarios)
    if not names:
        raise ValueError("scenarios=() is empty; give at least one scenario name")
    for s in names:
        problem.scenario(s)
    if controller is None:
        controller = problem.design()
    loops = {s: build_loop(problem, controller, scenario=s) for s in names}
    rng = np.random.default_rng(seed)
    scales = np.exp(rng.uniform(math.log(lo), math.log(hi), n_runs))
    run_names = tuple(names[i % len(names)] for i in range(n_runs))
    ref = problem.reference(reference)
    N = _check_duration(ref.duration, problem.Ts)
    t = np.arange(N) * problem.Ts
    r = ref(t)
    uff = _problem_feedforward(problem, feedforward, reference, t, loops[names[0]].mechanism.n_inputs)
    bands = {s: problem.specs.limits(s).get("settling_band", DEFAULT_SETTLING_BAND) for s in names}
    runs = list(zip(run_names, scales.tolist()))
    jobs = [runs[i:i + chunk_size] for i in range(0, n_runs, chunk_size)]
    if executor is None:
        results = [_run_chunk(loops, c, t, r, bands, uff) for c in jobs]
    else:
        futures = [executor.submit(_run_chunk, loops, c, t, r, bands, uff) for c in jobs]
        results = [f.result() for f in futures]
    metrics = FrozenMap({k: np.concatenate([res[k] for res in results]) for k in METRIC_NAMES})
    return MonteCarloResult(scenario=run_names, friction_scale=scales, metrics=metrics, reference=reference)


def metrics_table(problem: Problem, controllers: Mapping[str, object] | None = None, *,
                  references: Sequence[str] | None = None, scenarios: Sequence[str] | None = None,
                  metrics: Sequence[str] = ("max_abs_error", "steady_state_error", "settling_time",
                                            "overshoot", "limit_cycle_amplitude", "saturated_fraction"),
                  feedforward=None) -> str:
    """A plain-text table of simulated metrics, controllers side by side.

    Parameters
    ----------
    problem : Problem
    controllers : mapping label -> controller, optional
        Default ``{"H-inf": problem.design(), "PID": problem.pid}``.
    references, scenarios : sequences of names, optional
        Default: all of the problem's.
    metrics : sequence of metric names
    feedforward : None, bool or array
        As in :func:`simulate`, for every controller.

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
    res = {(lab, ref, sc): simulate(problem, c, reference=ref, scenario=sc, feedforward=feedforward).metrics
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
