r"""Robust-stability certificates of a design over a problem's scenarios (ν-gap).

Vinnicombe's theorem (Vinnicombe 2001, *Uncertainty and Feedback*, ch. 3;
Vinnicombe 1993, IEEE TAC 38, 1371–1383): if the controller K stabilizes the
nominal plant G with margin ``b(G, K)`` and ``δν(G, G_i) < b(G, K)``, then K
stabilizes ``G_i``, and

.. math:: \arcsin b(G_i, K) ≥ \arcsin b(G, K) − \arcsin δ_ν(G, G_i).

Two routes apply the theorem, and a scenario is ``certified`` when either holds:

* unweighted: ``δν(G, G_i) < b(G, K)``. ``b(G, K)`` depends on the units of
  the plant's input and output (volts and radians here) and is often small
  for a high-gain servo controller;
* shaped (the loop-shaping design's own robustness statement, McFarlane &
  Glover 1990): ``δν(Gs, Gs_i) < b(Gs, K_∞) = design.margin`` with
  ``Gs_i = W2 G_i W1``. The loops ``(Gs_i, K_∞)`` and ``(G_i, W1 K_∞ W2)`` have
  the same loop transfer and, for weights without unstable poles or zeros
  (hinfopt's lead weights), the same closed-loop stability.

:func:`robust_stability` evaluates this for every scenario of a problem (and
for plants sampled from the problem's plant family, on request) and checks
each verdict independently by the closed-loop poles of ``(G_i, K)`` and the
margin ``b(G_i, K)`` (:func:`hinfopt.ncfmargin`). The certificate is
sufficient, not necessary: an uncertified scenario may still be stable, which
the ``closed_loop_stable`` column then shows.

A two-degree-of-freedom design (:class:`hinfopt.twodof.TwoDofDesign`, any
object with a feedback part ``K_y``) is judged by its feedback part: the
reference path ``K_r`` does not enter the loop, so ``b(G_i, K_y)``, the ν-gap
theorem and the disk margins are those of ``K_y``; the closed-loop poles are
those of the whole controller realization ``K = [K_r, −K_y]`` with ``r = 0``
(a mode of ``K`` driven by ``r`` only is a pole of the loop too). The shaped
route uses ``design.margin`` (the certified lower bound on ``b(Gs, K_y∞)``);
``margin_shaped`` is computed when the design carries its shaped feedback
controller (``K_inf`` or ``K_y_inf``), else it is ``nan`` (``None`` in JSON).

:func:`margin_table` adds the disk margins of every scenario's loop at the
plant input (:func:`hinfopt.diskmargin.loop_diskmargin`) to the ν-gap
certificate: the table of ``docs/robustness.md``.

Each scenario's linear plant is ``problem.mechanism(scenario).plant()``: it
includes the scenario's time-constant and gain scaling and the spring's
stiffness (the spring's preload is a constant drift, not part of the linear
plant; friction is not linear either). A discrete design's plants are sampled
with a zero-order hold at the design's dt.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Mapping

import control
import numpy as np

from .checks import require_problem
from .diskmargin import DiskMargin, feedback_controller, loop_diskmargin, require_feedback_design
from .gap import nugap_detail
from .problems import FrozenMap, Scenario, builtin_problems, load_problem
from .synthesis import ncfmargin
from .systems import as_weight, ss_times_weight, to_mats, to_ss, weight_times_ss

__all__ = ["Certificate", "PlantFamily", "robust_stability", "plot_robust_stability", "closed_loop_poles",
           "MarginTable", "margin_table", "margin_tables"]


def _num(x: float):
    return float(x) if math.isfinite(x) else None


_FAMILY_FIELDS = ("time_constant_scale", "gain_scale", "load_inertia_scale", "stiffness_scale", "spring_rate")


@dataclass(frozen=True)
class PlantFamily:
    """Ranges of scenario parameters for Monte-Carlo plants (independent uniform draws).

    Each field is a ``(low, high)`` pair of a :class:`~hinfopt.problems.Scenario`
    parameter: ``time_constant_scale`` (rigid: a load's inertia),
    ``gain_scale`` (amplifier or friction-induced gain change),
    ``load_inertia_scale`` and ``stiffness_scale`` (two-mass: resonance shift)
    and ``spring_rate`` (spring stiffness; V/rad rigid, N m/rad two-mass). A
    sampled plant is ``problem.mechanism(...)`` of a scenario with these values,
    so every plant form of the problem applies them as its scenarios do.
    """

    time_constant_scale: tuple[float, float] = (1.0, 1.0)
    gain_scale: tuple[float, float] = (1.0, 1.0)
    load_inertia_scale: tuple[float, float] = (1.0, 1.0)
    stiffness_scale: tuple[float, float] = (1.0, 1.0)
    spring_rate: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        for name in _FAMILY_FIELDS:
            v = getattr(self, name)
            if (not isinstance(v, tuple) or len(v) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
                    or v[0] > v[1]):
                raise ValueError(f"PlantFamily.{name}={v!r} must be a (low, high) tuple of finite numbers, low <= high")
            if name != "spring_rate" and v[0] <= 0:
                raise ValueError(f"PlantFamily.{name}={v!r} must be > 0 (a scale factor)")

    @classmethod
    def from_scenarios(cls, problem) -> "PlantFamily":
        """The smallest box holding every scenario of ``problem`` (and the nominal plant)."""
        sc = list(problem.scenarios.values())
        box = {}
        for name in _FAMILY_FIELDS:
            vals = [0.0 if name == "spring_rate" else 1.0] + [float(getattr(s, name)) for s in sc]
            box[name] = (min(vals), max(vals))
        return cls(**box)

    def sample(self, rng: np.random.Generator, name: str) -> Scenario:
        """One scenario drawn from the box (a linear spring through zero preload)."""
        v = {f: float(rng.uniform(*getattr(self, f))) for f in _FAMILY_FIELDS}
        rate = v.pop("spring_rate")
        return Scenario(name, **v, spring_torque_start=0.0, spring_torque_end=rate,
                        spring_end_angle=1.0 if rate else None)


def closed_loop_poles(P, K) -> np.ndarray:
    """Poles of the negative-feedback loop ``u = K (r − y)``, ``y = P u`` (same timebase)."""
    Ap, Bp, Cp, Dp, _ = to_mats(P, "P")
    Ak, Bk, Ck, Dk, _ = to_mats(K, "K")
    E = np.eye(Dk.shape[0]) + Dk @ Dp
    if np.linalg.cond(E) > 1e12:
        raise ValueError("the feedback loop is ill-posed: I + D_K D_P is singular")
    Ux, Uk = -np.linalg.solve(E, Dk @ Cp), np.linalg.solve(E, Ck)      # u = Ux x + Uk xk
    A = np.block([[Ap + Bp @ Ux, Bp @ Uk], [-Bk @ (Cp + Dp @ Ux), Ak - Bk @ Dp @ Uk]])
    return np.linalg.eigvals(A) if A.size else np.zeros(0, complex)


def _stable(poles: np.ndarray, dt: float) -> bool:
    if poles.size == 0:
        return True
    return bool(np.abs(poles).max() < 1.0) if dt else bool(poles.real.max() < 0.0)


@dataclass(frozen=True)
class Certificate:
    """Result of :func:`robust_stability`.

    Attributes
    ----------
    b : float
        ``b(G, K)`` of the nominal plant and the design's controller.
    scenarios : tuple of mapping
        One read-only mapping per scenario (then per sampled plant) with
        ``name``, ``kind`` (``"scenario"`` or ``"sample"``), ``nugap``
        (δν(G, G_i)), ``nugap_frequency`` (rad/s of the continuous-time
        axis), ``margin`` (``b(G_i, K)``, 0 if the loop is unstable),
        ``margin_bound`` (``sin(arcsin b − arcsin δν)``, 0 when δν ≥ b),
        ``nugap_shaped`` (δν(Gs, Gs_i)), ``margin_shaped`` (``b(Gs_i, K_∞)``),
        ``margin_shaped_bound`` (``sin(arcsin b_shaped − arcsin δν_shaped)``),
        ``certified`` (either route), ``closed_loop_stable`` (from the poles)
        and ``worst_pole`` (the closed loop's largest ``Re λ``; for a discrete design its largest ``|λ|``).
    b_shaped : float
        ``b(Gs, K_∞)``, the design's achieved margin.
    dt : float
        0 for a continuous design.
    """

    b: float
    b_shaped: float
    scenarios: tuple[Mapping, ...]
    dt: float = 0.0

    @property
    def all_certified(self) -> bool:
        """Every scenario is certified by the ν-gap theorem."""
        return all(s["certified"] for s in self.scenarios)

    @property
    def all_stable(self) -> bool:
        """Every scenario's closed loop is stable (the pole check)."""
        return all(s["closed_loop_stable"] for s in self.scenarios)

    def table(self) -> str:
        """A text table, one line per scenario."""
        head = (f"{'plant':<14} {'nu-gap':>8} {'b(Gi,K)':>8} {'bound':>8} {'shaped':>8} "
                f"{'b(Gsi,Kinf)':>11} {'bound':>8}  certified  stable")
        lines = [f"robust stability (nu-gap < b certifies): b(G, K) = {self.b:.6f}, "
                 f"b(Gs, K_inf) = {self.b_shaped:.6f}", head, "-" * len(head)]
        for s in self.scenarios:
            lines.append(f"{s['name']:<14} {s['nugap']:>8.5f} {s['margin']:>8.5f} {s['margin_bound']:>8.5f} "
                         f"{s['nugap_shaped']:>8.5f} {s['margin_shaped']:>11.5f} {s['margin_shaped_bound']:>8.5f}  "
                         f"{'yes' if s['certified'] else 'NO':<9}  {'yes' if s['closed_loop_stable'] else 'NO'}")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats as None)."""
        rows = []
        for s in self.scenarios:
            rows.append({k: (_num(v) if isinstance(v, float) else v) for k, v in s.items()})
        return {"b": _num(self.b), "b_shaped": _num(self.b_shaped), "dt": float(self.dt), "all_certified": self.all_certified,
                "all_stable": self.all_stable, "scenarios": rows}

    def __repr__(self) -> str:
        return (f"Certificate(b={self.b:.6g}, b_shaped={self.b_shaped:.6g}, {len(self.scenarios)} plants, "
                f"certified={sum(s['certified'] for s in self.scenarios)}, "
                f"stable={sum(s['closed_loop_stable'] for s in self.scenarios)})")


def _bound(b: float, gap: float) -> float:
    """``sin(arcsin b − arcsin δν)`` when ``δν < b``, else 0."""
    return math.sin(math.asin(b) - math.asin(gap)) if gap < b else 0.0


def _shaped(design, Gi) -> control.StateSpace:
    """``W2 G_i W1`` with the design's weights (the product ncfsyn forms for G)."""
    Gs = to_mats(Gi, "G_i")
    if design.W1 is not None:
        Gs = ss_times_weight(Gs, as_weight(design.W1, "W1"), names=("G_i", "W1"))
    if design.W2 is not None:
        Gs = weight_times_ss(as_weight(design.W2, "W2"), Gs, names=("W2", "G_i·W1"))
    return to_ss(Gs)


def _loop_controller(design):
    """The realization whose loop with ``G_i`` (``r = 0``) has the closed-loop poles: ``K`` of a
    1-DOF design; for a 2-DOF design ``K = [K_r, −K_y]``'s ``y`` columns, negated (all modes of ``K``)."""
    Ky = feedback_controller(design)
    K = design.K
    if Ky is K:
        return K
    p = Ky.ninputs
    return control.ss(K.A, -np.asarray(K.B)[:, p:], K.C, -np.asarray(K.D)[:, p:], K.dt)


def _shaped_controller(design):
    """``K_∞`` (1-DOF) or ``K_y∞`` (2-DOF) when the design carries it, else None."""
    for name in ("K_y_inf", "K_inf"):
        K = getattr(design, name, None)
        if K is not None:
            return K
    return None


def _row(name: str, kind: str, Gi, design, G, b: float, dt: float) -> FrozenMap:
    det = nugap_detail(G, Gi)
    Gsi = _shaped(design, Gi)
    gap_s = nugap_detail(design.Gs, Gsi).value
    b_s = float(design.margin)
    Ky, Ks = feedback_controller(design), _shaped_controller(design)
    poles = closed_loop_poles(Gi, _loop_controller(design))
    absc = (float(np.abs(poles).max()) if dt else float(poles.real.max())) if poles.size else -math.inf
    return FrozenMap({"name": name, "kind": kind, "nugap": float(det.value),
                      "nugap_frequency": float(det.frequency),
                      "margin": float(ncfmargin(Gi, Ky)), "margin_bound": _bound(b, det.value),
                      "nugap_shaped": float(gap_s),
                      "margin_shaped": float(ncfmargin(Gsi, Ks)) if Ks is not None else math.nan,
                      "margin_shaped_bound": _bound(b_s, gap_s),
                      "certified": bool(det.value < b or gap_s < b_s),
                      "closed_loop_stable": _stable(poles, dt), "worst_pole": absc})


def _scenario_plants(problem, design, samples: int, seed: int, family):
    """``[(name, kind, G_i)]``: the scenarios' plants, then ``samples`` draws from ``family``,
    ZOH-sampled at the design's dt for a discrete design."""
    dt = float(design.dt or 0.0)

    def at_dt(P):
        return control.c2d(P, dt, "zoh") if dt else P

    out = [(name, "scenario", at_dt(problem.mechanism(name).plant())) for name in problem.scenarios]
    if samples:
        fam = PlantFamily.from_scenarios(problem) if family is None else family
        rng = np.random.default_rng(seed)
        drawn = {f"sample_{i}": fam.sample(rng, f"sample_{i}") for i in range(samples)}
        family_problem = dataclasses.replace(problem, scenarios=FrozenMap({**problem.scenarios, **drawn}))
        out += [(name, "sample", at_dt(family_problem.mechanism(name).plant())) for name in drawn]
    return out


def robust_stability(problem, design=None, *, samples: int = 0, seed: int = 0,
                     family: PlantFamily | None = None) -> Certificate:
    r"""ν-gap robust-stability certificate of ``design`` over ``problem``'s scenarios.

    For every scenario plant ``G_i``: ``certified`` when ``δν(G, G_i) < b(G, K)``
    or ``δν(Gs, Gs_i) < b(Gs, K_∞)`` (Vinnicombe's theorem, two routes, see
    :mod:`hinfopt.robustness`), checked by the poles of the closed loop
    ``(G_i, K)``; ``G`` is the design's plant ``design.G``.

    Parameters
    ----------
    problem : Problem
        Its scenarios give the plants (``problem.mechanism(name).plant()``).
    design : NcfDesign or TwoDofDesign, optional
        Default ``problem.design()``. A 2-DOF design is judged by its feedback part ``K_y``.
    samples : int
        Number of extra plants drawn from ``family`` (Monte Carlo), default 0.
    seed : int
        Seed of ``np.random.default_rng`` for the draws.
    family : PlantFamily, optional
        Parameter ranges; default :meth:`PlantFamily.from_scenarios` (the box
        spanned by the problem's scenarios).

    Returns
    -------
    Certificate
    """
    require_problem(problem)
    if design is None:
        design = problem.design()
    require_feedback_design(design)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise ValueError(f"samples={samples!r} must be an integer >= 0")
    if family is not None and not isinstance(family, PlantFamily):
        raise TypeError(f"family must be a PlantFamily, got {type(family).__name__}")
    dt = float(design.dt or 0.0)
    G = to_ss(to_mats(design.G, "design.G"))
    b = float(ncfmargin(G, feedback_controller(design)))
    rows = [_row(name, kind, Gi, design, G, b, dt)
            for name, kind, Gi in _scenario_plants(problem, design, samples, seed, family)]
    return Certificate(b=b, b_shaped=float(design.margin), scenarios=tuple(rows), dt=dt)


def plot_robust_stability(cert: Certificate, *, ax=None):
    """Bar chart: δν per plant against the margin ``b(G, K)`` (bars below the line are certified).

    Returns the matplotlib ``Axes``.
    """
    if not isinstance(cert, Certificate):
        raise TypeError(f"cert must be a Certificate from robust_stability, got {type(cert).__name__}")
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(cert.scenarios) + 2), 3.0))
    names = [s["name"] for s in cert.scenarios]
    gaps = [s["nugap"] for s in cert.scenarios]
    colors = ["tab:green" if s["certified"] else ("tab:orange" if s["closed_loop_stable"] else "tab:red")
              for s in cert.scenarios]
    ax.bar(range(len(names)), gaps, color=colors)
    ax.axhline(cert.b, color="k", ls="--", label=f"b(G, K) = {cert.b:.3f}")
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
    ax.set_ylabel("nu-gap to the nominal plant")
    ax.set_ylim(0, 1)
    ax.legend()
    return ax


@dataclass(frozen=True)
class MarginTable:
    """Result of :func:`margin_table`: the ν-gap certificate and the disk margins per scenario.

    Attributes
    ----------
    problem : str
        The problem's name.
    certificate : Certificate
        :func:`robust_stability` of the design over the problem's scenarios.
    disk : tuple of DiskMargin
        The disk margin of each scenario's loop, in the order of ``certificate.scenarios``:
        at the plant input ``L = K_y G_i`` (balanced disk, σ = 0). For a MIMO loop
        ``alpha`` is the certified multi-loop lower bound (``alpha_upper`` the upper
        bound); its gain and phase margins follow from that lower bound (the safe side).
    design : str
        ``"1-DOF"`` or ``"2-DOF"`` (a 2-DOF design is judged by its feedback part ``K_y``).
    """

    problem: str
    certificate: Certificate
    disk: tuple[DiskMargin, ...]
    design: str = "1-DOF"

    def markdown(self) -> str:
        """A Markdown table, one row per scenario (the table of ``docs/robustness.md``)."""
        c = self.certificate
        k, kinf = ("K_y", "K_y∞") if self.design == "2-DOF" else ("K", "K∞")
        head = (f"**{self.problem}** ({self.design}): b(G, {k}) = {c.b:.3g}, b(Gs, {kinf}) ≥ {c.b_shaped:.4f}\n\n"
                f"| scenario | δν(G, Gi) | δν(Gs, Gsi) | certified | stable | b(Gi, {k}) | disk α | "
                "gain margin (dB) | phase margin (°) | at (rad/s) |\n"
                "|---|---|---|---|---|---|---|---|---|---|")
        lines = [head]
        for s, dm in zip(c.scenarios, self.disk):
            route = ("δν < b" if s["nugap"] < c.b else "shaped") if s["certified"] else "no"
            lo, hi = dm.gain_margin_db
            alpha = f"{dm.alpha:.4f}" if len(dm.loops) <= 1 else f"≥ {dm.alpha:.4f} (≤ {dm.alpha_upper:.4f})"
            lines.append(f"| {s['name']} | {s['nugap']:.4f} | {s['nugap_shaped']:.4f} | {route} | "
                         f"{'yes' if s['closed_loop_stable'] else 'NO'} | {s['margin']:.3g} | {alpha} | "
                         f"{lo:.2f} / {hi:.2f} | {dm.phase_margin:.2f} | {dm.frequency:.4g} |")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Plain JSON types (non-finite floats as None)."""
        return {"problem": self.problem, "design": self.design, "certificate": self.certificate.to_dict(),
                "disk": [dm.to_dict() for dm in self.disk]}


def margin_table(problem, design=None) -> MarginTable:
    """The ν-gap certificate and the disk margins of ``design`` on every scenario of ``problem``.

    Per scenario plant ``G_i`` (as :func:`robust_stability`): δν to the nominal plant
    (unweighted and shaped), whether the ν-gap theorem certifies the scenario and by which
    route, closed-loop stability by the poles, ``b(G_i, K)``, and the disk margin of the loop
    ``L = K G_i`` at the plant input (:func:`hinfopt.diskmargin.loop_diskmargin`; Seiler,
    Packard & Gahinet 2020) with its disk-based gain and phase margins and frequency.

    Parameters
    ----------
    problem : Problem
    design : NcfDesign or TwoDofDesign, optional
        Default ``problem.design()``.

    Returns
    -------
    MarginTable
    """
    require_problem(problem)
    if design is None:
        design = problem.design()
    cert = robust_stability(problem, design)
    disk = tuple(loop_diskmargin(design, Gi, at="input")
                 for _, _, Gi in _scenario_plants(problem, design, 0, 0, None))
    two = hasattr(design, "K_y")
    return MarginTable(problem=problem.name, certificate=cert, disk=disk, design="2-DOF" if two else "1-DOF")


def margin_tables(names=None) -> str:
    """The Markdown of :meth:`MarginTable.markdown` for each named problem, blank-line separated.

    ``names`` default: every built-in problem (:func:`hinfopt.problems.builtin_problems`),
    each with its own ``problem.design()``: the generated tables of ``docs/robustness.md``.
    """
    names = builtin_problems() if names is None else names
    if isinstance(names, (str, bytes)) or not all(isinstance(n, str) for n in names):
        raise TypeError(f"names={names!r} must be a list of problem names or paths, e.g. ['index_table']")
    return "\n\n".join(margin_table(load_problem(n)).markdown() for n in names)
