"""The design report: ``report.json`` (schema ``hinfopt.report/1``), ``report.md``, figures, C code.

:func:`collect` computes everything a report holds from a problem and its
design (verification, margins, the simulated metrics of every controller,
reference and scenario, the ε trade-off); :func:`build_report` turns that into
the file contents (JSON, markdown, PNG figures); :func:`write_report` writes
them into a folder **atomically**: every file goes to a temporary name in the
same folder and is renamed into place with ``os.replace``, a ``report.json``
left by an earlier run is removed first, and ``report.json`` is written last,
so a run that fails or is killed midway never leaves a report that looks whole.

Every field of ``report.json`` and its unit is listed in ``docs/report-schema.md``;
:func:`jsonable` is the one conversion of results to plain JSON types
(``to_dict()`` of a result class when it has one, matrices as nested lists,
non-finite floats as ``None``).

:func:`dumps_toml` writes a problem file back (used by ``hinfopt tune --out``
for the tuned problem; no TOML-writer dependency): :func:`tuned_problem_toml`.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import io
import json
import math
import os
import platform
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import control
import numpy as np

from .evaluation import METRIC_UNITS

__all__ = ["SCHEMA", "METRIC_UNITS", "Report", "ReportData", "RunFailure", "jsonable", "running_controller",
           "loop_plant", "loop_sensitivities", "sensitivity_peaks", "companion_form", "collect", "report_dict",
           "verification_dict", "prepare_folder", "write_c_files",
           "build_report", "write_report", "atomic_write", "dumps_toml", "tuned_problem_toml",
           "state_space_dict", "state_space_from_dict", "HINF", "HINF_2DOF", "HINF_1DOF", "PID_LABEL",
           "is_two_dof", "feedback_part", "one_dof_problem", "verify_running", "c_options", "two_dof_dict",
           "dead_band_of"]

SCHEMA = "hinfopt.report/1"
"""Schema name and version of ``report.json`` (``docs/report-schema.md``)."""

POLYNOMIAL_FORM_MAX_ORDER = 4
"""Controllers of higher order are reported in state space only: their transfer-function,
companion and difference-equation coefficients lose accuracy (roots of a high-order polynomial
are ill conditioned; at fast sampling the poles cluster near z = 1)."""

PAPER_PROBLEM = "index_table"
"""The problem of Choi & Kim (1996) sec. 4-5: only its report cites the paper's equations and figures."""


# ------------------------------------------------------------------- JSON conversion
def _float(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def state_space_dict(sys) -> dict:
    """``{"A", "B", "C", "D", "dt"}`` of a system as nested lists (``dt = 0`` continuous)."""
    ss = control.ss(sys)
    return {k: jsonable(np.asarray(getattr(ss, k), float)) for k in ("A", "B", "C", "D")} | {
        "dt": float(ss.dt or 0.0)}


def state_space_from_dict(d: Mapping) -> control.StateSpace:
    """Inverse of :func:`state_space_dict` (``ValueError`` naming the missing key)."""
    missing = [k for k in ("A", "B", "C", "D", "dt") if k not in d]
    if missing:
        raise ValueError(f"state-space entry lacks {missing}; expected keys A, B, C, D, dt")
    A, B, C, D = (np.array(d[k], float).reshape(np.shape(d[k])) for k in ("A", "B", "C", "D"))
    n = A.shape[0] if A.size else 0
    A = A.reshape(n, n)
    B = B.reshape(n, -1) if n else np.zeros((0, np.atleast_2d(D).shape[1]))
    C = C.reshape(-1, n) if n else np.zeros((np.atleast_2d(D).shape[0], 0))
    return control.ss(A, B, C, np.atleast_2d(D), float(d["dt"]))


def jsonable(obj: Any) -> Any:
    """``obj`` as plain JSON types: ``json.dumps(jsonable(x), allow_nan=False)`` works.

    Conversion order: ``None``/``bool``/``str``/``int`` as they are; floats with
    ``inf``/``nan`` as ``None``; complex as ``{"re", "im"}``; arrays as nested
    lists; an object with ``to_dict()`` (every hinfopt result class) through it;
    python-control systems by :func:`state_space_dict`; mappings and sequences item by item.

    Raises
    ------
    TypeError
        For anything else, naming its type.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, np.bool_):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        return _float(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": _float(obj.real), "im": _float(obj.imag)}
    if isinstance(obj, np.ndarray):
        return [jsonable(v) for v in obj.tolist()] if obj.ndim else jsonable(obj.item())
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict) and not isinstance(obj, type):
        return jsonable(to_dict())
    if isinstance(obj, (control.StateSpace, control.TransferFunction)):
        return state_space_dict(obj)
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    raise TypeError(f"cannot write a {type(obj).__name__} into report.json; "
                    "give it a to_dict() returning plain JSON types")


# ------------------------------------------------------------------- computation
HINF, HINF_2DOF, HINF_1DOF, PID_LABEL = "H-inf", "H-inf 2-DOF", "H-inf 1-DOF", "PID"
"""Controller labels of the runs: a 1-DOF problem's design is ``"H-inf"``; a problem with
``[two_dof]`` reports its design as ``"H-inf 2-DOF"`` beside ``"H-inf 1-DOF"`` (the same problem
without ``[two_dof]``/``[feedforward]``, :func:`one_dof_problem`) and ``"PID"``."""


def is_two_dof(design) -> bool:
    """Whether ``design`` is a two-degree-of-freedom design (controller inputs ``[r; y]``)."""
    from .evaluation import is_two_dof as _is
    return _is(design)


def feedback_part(design) -> control.StateSpace:
    """The feedback controller whose robustness is reported: ``K_y`` of a 2-DOF design (negative
    feedback, as a 1-DOF ``K``), else ``design.K``."""
    from .evaluation import feedback_controller
    return control.ss(feedback_controller(design))


def one_dof_problem(problem):
    """The problem without ``[two_dof]`` and ``[feedforward]``: its weights and ε with ``ncfsyn``."""
    changes = {k: None for k in ("two_dof", "feedforward") if getattr(problem, k, None) is not None}
    return dataclasses.replace(problem, **changes) if changes else problem


def c_options(problem, design) -> dict:
    """The :func:`hinfopt.write_c` options of the controller that runs: ``two_dof=True`` for a 2-DOF
    design (step function of ``r`` and ``y``), ``feedforward=problem.feedforward_gains()`` when the
    problem has ``[feedforward]`` (step function also of the reference's velocity and acceleration)."""
    out: dict[str, Any] = {}
    if is_two_dof(design):
        out["two_dof"] = True
    if getattr(problem, "feedforward", None) is not None:
        out["feedforward"] = problem.feedforward_gains()
    return out


def running_controller(problem, design) -> control.StateSpace:
    """The discrete controller that runs on the target: ``design.K`` if it is discrete,
    else ``hinfopt.discretize(design.K, Ts, method=[sampling].method)`` (for a 2-DOF design
    ``K = [K_r, −K_y]`` with inputs ``[r; y]``)."""
    from .discrete import discretize
    if design.dt:
        return control.ss(design.K)
    return discretize(design.K, problem.Ts, method=problem.sampling.method)


def loop_plant(problem, design) -> control.StateSpace:
    """The plant the design's ``K`` closes the loop with: the continuous plant, or for a
    discrete design its ZOH sampling at the design's ``dt``."""
    G = control.ss(problem.plant)
    return control.c2d(G, design.dt, "zoh") if design.dt else G


def _is_siso(sys) -> bool:
    return sys.ninputs == 1 and sys.noutputs == 1


def _margins(L) -> dict:
    """Classical margins of a SISO loop (python-control ``stability_margins``)."""
    import warnings
    with warnings.catch_warnings():        # python-control's notice that it uses its 'frd' method
        warnings.filterwarnings("ignore", message="stability_margins: Falling back", category=UserWarning)
        gm, pm, _, wpc, wgc, _ = control.stability_margins(L)
    return {"gain_margin_db": _float(20 * math.log10(gm)) if gm and np.isfinite(gm) else None,
            "gain_margin_infinite": not (gm and np.isfinite(gm)),
            "phase_margin_deg": _float(pm), "phase_crossover_rad_s": _float(wpc),
            "gain_crossover_rad_s": _float(wgc)}


def sensitivity_peaks(G, K) -> dict:
    """``‖S‖∞`` and ``‖T‖∞`` of the negative-feedback loop ``L = G K`` (output side),
    ``S = (I + L)⁻¹``, ``T = L (I + L)⁻¹``, by :func:`hinfopt.hinf_norm` (largest singular
    value for MIMO), with the peak frequencies found on a grid."""
    from .norms import hinf_norm
    S, T = loop_sensitivities(G, K)
    w = np.geomspace(1e-2, (math.pi / S.dt) if S.dt else 1e6, 2000)
    out = {}
    for name, sys in (("S", S), ("T", T)):
        sv = _sigma_max(sys, w)
        out[f"{name}_peak"] = _float(hinf_norm(sys))
        out[f"{name}_peak_db"] = _float(20 * math.log10(out[f"{name}_peak"])) if out[f"{name}_peak"] else None
        out[f"{name}_peak_frequency_rad_s"] = float(w[int(np.argmax(sv))])
    return out


def loop_sensitivities(G, K):
    """``(S, T)`` of the negative-feedback loop ``L = G K`` as ``StateSpace``."""
    L = control.ss(control.series(control.ss(K), control.ss(G)))
    eye = control.ss(np.zeros((0, 0)), np.zeros((0, L.noutputs)), np.zeros((L.noutputs, 0)),
                     np.eye(L.noutputs), L.dt)
    return control.feedback(eye, L), control.feedback(L, eye)


def _freq(sys, w) -> np.ndarray:
    """Complex response, shape (len(w), p, m)."""
    from .systems import freqresp
    A, B, C, D = (np.asarray(getattr(sys, k), float) for k in ("A", "B", "C", "D"))
    z = np.exp(1j * w * sys.dt) if sys.dt else 1j * w
    return freqresp(A, B, C, D, z)


def _sigma_max(sys, w) -> np.ndarray:
    return np.linalg.svd(_freq(sys, w), compute_uv=False)[:, 0]


@dataclass(frozen=True)
class RunFailure:
    """A run the exact simulator refused (:class:`hinfopt.simulation.SimulationError`): its reason.

    The report lists it with the reason instead of metrics, and ``hinfopt design`` exits
    with 3 (the result could not be checked in full)."""

    reason: str

    def to_dict(self) -> dict:
        return {"failed": self.reason}


@dataclass(frozen=True)
class ReportData:
    """Everything a report shows, computed by :func:`collect`.

    Attributes
    ----------
    problem : Problem
    design : NcfDesign
        The design reported (the tuned one after ``hinfopt tune``).
    controller : StateSpace
        The discrete controller that runs (:func:`running_controller`).
    verification : (Verification, SampledVerification or None)
        The exit-3 gate of ``hinfopt design``: the LMI certificates of the continuous
        design (:func:`hinfopt.verify`) and of the sampled-data loop that runs
        (``hinfopt.verification.verify_sampled``).
    runs : mapping
        ``(controller label, reference, scenario) -> SimResult`` (label ``"H-inf"``
        or ``"PID"``), or a :class:`RunFailure` with the simulator's reason.
    tradeoff : list of dict or None
        :func:`hinfopt.eps_tradeoff` rows, or None when not computed.
    tuning : TuneResult or None
    command : str
        The command that made the report.
    one_dof : NcfDesign or None
        For a 2-DOF design: the 1-DOF design of the same problem without ``[two_dof]`` and
        ``[feedforward]`` (:func:`one_dof_problem`), compared side by side; else None.
    """

    problem: Any
    design: Any
    controller: control.StateSpace
    verification: Any
    runs: Mapping[tuple[str, str, str], Any]
    tradeoff: list | None
    tuning: Any
    command: str
    one_dof: Any = None

    @property
    def main_label(self) -> str:
        """Label of the reported design's runs: ``"H-inf 2-DOF"`` or ``"H-inf"``."""
        return HINF_2DOF if self.one_dof is not None else HINF


def verify_running(problem, design):
    """The exit-3 certificates ``(continuous, sampled)`` of the design and the loop that runs.

    ``continuous``: :func:`hinfopt.verify` (γ_min bracket of ``Gs``, closed-loop bound ≤ γ of
    ``Gs`` with ``K_inf``, or with the feedback part ``K_y,∞`` of a 2-DOF design);
    ``sampled``: ``hinfopt.verification.verify_sampled`` of the sampled-data loop that runs
    (ZOH plant, discretized feedback controller ``K`` or ``K_y``, computation delay).
    """
    from . import verification as ver
    return ver.verify(design), ver.verify_sampled(problem, design)


def collect(problem, design, *, verification=None, simulate: bool = True, tradeoff: bool = True,
            tuning=None, command: str = "design", one_dof=None,
            progress: Callable[[str], None] | None = None) -> ReportData:
    """Compute the contents of a report (verification, runs, ε trade-off).

    Parameters
    ----------
    problem : Problem
    design : NcfDesign or TwoDofDesign
    verification : (Verification, SampledVerification), optional
        Default :func:`verify_running`.
    simulate : bool
        Run every reference × scenario for the H∞ design and (SISO) the problem's PID;
        for a 2-DOF design also the 1-DOF design (labels :data:`HINF_2DOF`,
        :data:`HINF_1DOF`, :data:`PID_LABEL`). The 2-DOF runs use the problem's
        feedforward; the 1-DOF and PID runs none (:func:`one_dof_problem`).
    tradeoff : bool
        Compute :func:`hinfopt.eps_tradeoff` (12 points up to 0.99 ε_max) of the 1-DOF NCF
        problem (of a 2-DOF problem too: the same weights).
    tuning : TuneResult, optional
    command : str
    one_dof : NcfDesign, optional
        2-DOF only: the 1-DOF design to compare with; default ``one_dof_problem(problem).design()``.
    progress : callable(str), optional
        Called with a short label after each step (a progress bar's ``update``).
    """
    tick = progress or (lambda label: None)
    plain = one_dof_problem(problem)
    if is_two_dof(design) and one_dof is None:
        one_dof = plain.design()
    if verification is None:
        verification = verify_running(problem, design)
    tick("verification")
    if is_two_dof(design):
        controllers = {HINF_2DOF: (problem, design), HINF_1DOF: (plain, one_dof)}
    else:
        one_dof = None
        controllers = {HINF: (problem, design)}
    if getattr(problem, "pid", None) is not None and _is_siso(problem.plant):
        controllers[PID_LABEL] = (plain, problem.pid)
    runs: dict[tuple[str, str, str], Any] = {}
    if simulate:
        from .simulation import SimulationError, simulate as sim
        for label, (prob, c) in controllers.items():
            for ref in problem.references:
                for sc in problem.scenarios:
                    try:
                        runs[(label, ref, sc)] = sim(prob, c, reference=ref, scenario=sc)
                    except SimulationError as exc:
                        runs[(label, ref, sc)] = RunFailure(" ".join(str(exc).split()))
                    tick(f"{label} {ref} {sc}")
    rows = None
    if tradeoff:
        from .verification import eps_tradeoff
        base = one_dof if one_dof is not None else design
        rows = eps_tradeoff(base.G, base.W1, base.W2)
        tick("eps trade-off")
    return ReportData(problem=problem, design=design, controller=running_controller(problem, design),
                      verification=verification, runs=runs, tradeoff=rows, tuning=tuning, command=command,
                      one_dof=one_dof)


# ------------------------------------------------------------------- JSON content
def _versions() -> dict:
    from importlib import metadata
    out = {"python": platform.python_version()}
    for pkg in ("hinfopt", "numpy", "scipy", "control", "cvxpy", "clarabel", "casadi", "slycot", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _siso_tf(K) -> tuple[np.ndarray, np.ndarray]:
    tf = control.ss2tf(K)
    return np.asarray(tf.num[0][0], float), np.asarray(tf.den[0][0], float)


def companion_form(num: np.ndarray, den: np.ndarray) -> dict:
    """Controllable companion realization of ``num/den`` (the form of Choi & Kim (1996) eq. (21)):
    ``A = [[-a1, ..., -an], [I, 0]]``, ``B = e1``, ``C = b[1:] - b0 a[1:]``, ``D = b0``
    (coefficients normalized by ``a0``)."""
    num, den = np.asarray(num, float) / den[0], np.asarray(den, float) / den[0]
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    n = len(den) - 1
    A = np.zeros((n, n))
    A[0] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    if n:
        B[0, 0] = 1.0
    return {"A": A, "B": B, "C": (num[1:] - num[0] * den[1:]).reshape(1, n), "D": np.array([[num[0]]])}


def _settling_note(value: float, band: float | None) -> str | None:
    b = f" ±{band:g} rad" if band is not None else ""
    if value == math.inf:
        return f"never settles: still outside the band{b} at the end of the run"
    if value == 0.0:
        return f"never leaves the band{b}"
    return None


def _run_entry(problem, label, ref, sc, res) -> dict:
    entry = {"controller": label, "reference": ref, "scenario": sc}
    if isinstance(res, RunFailure):
        return entry | res.to_dict()
    from .simulation import DEFAULT_SETTLING_BAND
    band = problem.specs.limits(sc).get("settling_band", DEFAULT_SETTLING_BAND)
    metrics = {}
    for name, v in res.metrics.items():
        m = {"value": _float(v), "unit": METRIC_UNITS.get(name)}
        if name == "settling_time":
            m["band_rad"] = band
            note = _settling_note(float(v), band)
            if note:
                m["note"] = note
        metrics[name] = m
    return entry | {"samples": int(len(res.t)), "duration_s": float(res.t[-1]), "metrics": metrics}


def report_dict(rd: ReportData) -> dict:
    """The ``report.json`` content of :func:`collect`'s result (plain JSON types)."""
    from .discrete import difference_equation
    from .evaluation import sampled_loop
    p, d = rd.problem, rd.design
    two = is_two_dof(d)
    K, Kd = control.ss(d.K), rd.controller
    Ky = feedback_part(d)                  # the feedback controller: robustness figures are those of K_y
    siso = _is_siso(Ky)
    controller: dict[str, Any] = {
        "sign": ("two degrees of freedom, u = K_r r - K_y y, K = [K_r, -K_y] on [r; y]" if two
                 else "negative feedback, u = K (r - y)"),
        "continuous" if not d.dt else "design": state_space_dict(K)
        | {"poles": jsonable(np.linalg.eigvals(np.asarray(K.A, float)) if K.nstates else [])},
        "discrete": state_space_dict(Kd) | {"method": p.sampling.method if not d.dt else "designed discrete"},
        "states": int(K.nstates),
        "two_dof": two,
    }
    if two:
        controller["K_r"] = state_space_dict(d.K_r)
        controller["K_y"] = state_space_dict(Ky)
    if _is_siso(K) and K.nstates <= POLYNOMIAL_FORM_MAX_ORDER:
        num, den = _siso_tf(K)
        controller["transfer_function"] = {"num": jsonable(num), "den": jsonable(den),
                                           "variable": "z" if d.dt else "s"}
        if not d.dt:
            controller["companion_form"] = jsonable(companion_form(num, den))
        b, a = difference_equation(Kd)
        controller["difference_equation"] = {
            "b": jsonable(b), "a": jsonable(a),
            "equation": "sum_i a[i] u(k-i) = sum_i b[i] e(k-i), e = r - y"}
    margins: dict[str, Any] = {}
    if siso:
        margins["continuous_loop" if not d.dt else "loop"] = _margins(loop_plant(p, d) * Ky)
        if not d.dt:
            Kd2, Gd = sampled_loop(p, d, "nominal" if "nominal" in p.scenarios else next(iter(p.scenarios)))
            margins["sampled_loop"] = _margins(control.ss(Kd2) * control.ss(Gd))
    margins["sensitivity"] = sensitivity_peaks(loop_plant(p, d), Ky)
    weights = {}
    for nm in ("W1", "W2"):
        w = getattr(p.weights, nm, None)
        weights[nm] = None if w is None else {"definition": jsonable(w), "values": jsonable(w.values()),
                                              "text": str(w)}
    problem = jsonable(p)
    problem["plant_state_space"] = state_space_dict(p.plant)
    synthesis = {"eps_max": _float(1.0 / d.gamma_min), "gamma_min": _float(d.gamma_min), "eps": _float(d.eps),
                 "gamma": _float(d.gamma), "gamma_rel": _float(d.gamma / d.gamma_min),
                 "achieved_margin": _float(d.margin), "dt_s": float(d.dt)}
    if two:
        synthesis["achieved_norm"] = _float(d.achieved)
    out = {
        "schema": SCHEMA,
        "command": rd.command,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "problem": problem,
        "weights": weights,
        "synthesis": synthesis,
        "controller": controller,
        "margins": margins,
        "verification": verification_dict(rd.verification),
        "simulation": [_run_entry(p, lab, ref, sc, res) for (lab, ref, sc), res in rd.runs.items()],
        "two_dof": two_dof_dict(rd) if two else None,
        "tradeoff": jsonable(rd.tradeoff),
        "tuning": jsonable(rd.tuning),
        "versions": _versions(),
    }
    return out


def dead_band_of(problem, K, scenario: str) -> tuple[float | None, str | None]:
    """``(F_s / |K(0)|, note)``: the friction dead band (rad) of the feedback controller ``K`` in
    ``scenario`` (Choi & Kim (1996) eq. (16) at ω = 0, :func:`hinfopt.dead_band`), with
    ``F_s`` the static level of the problem's input-equivalent friction times the scenario's
    ``friction_scale``. 0 with a note for integral action (``|K(0)|`` infinite); None with the
    reason when the problem has no single input-equivalent friction law or is not SISO."""
    from .describing import dead_band
    law = getattr(problem, "friction", None)
    if law is None or not _is_siso(control.ss(K)):
        return None, "defined for a SISO servo with one input-equivalent friction law"
    level = float(getattr(law, "static", getattr(law, "coulomb", 0.0))) * problem.scenario(scenario).friction_scale
    Kss = control.ss(K)
    A = np.asarray(Kss.A, float)
    ev = np.linalg.eigvals(A) if A.size else np.zeros(0)
    if np.any(np.abs(ev if not Kss.dt else ev - 1.0) < 1e-9 * max(1.0, np.abs(ev).max(initial=0.0))):
        return 0.0, "integral action: no dead band (the integrator breaks the friction away)"
    return dead_band(Kss, level), None


def two_dof_dict(rd: ReportData) -> dict:
    """The ``two_dof`` section: the 2-DOF design's figures, the 1-DOF design it is compared with,
    the feedforward gains, and per scenario the side-by-side comparison (``docs/report-schema.md``)."""
    from .synthesis import ncfmargin
    p, d, d1 = rd.problem, rd.design, rd.one_dof
    steps = [n for n, r in p.references.items() if r.type == "step"]
    trajs = [n for n, r in p.references.items() if r.type != "step"]
    ctrl = {HINF_2DOF: feedback_part(d), HINF_1DOF: control.ss(d1.K)}
    if getattr(p, "pid", None) is not None and _is_siso(p.plant):
        ctrl[PID_LABEL] = control.ss(p.pid.tf())
    comparison = []
    for sc in p.scenarios:
        G = p.plant_for(sc)
        if d.dt:
            G = control.c2d(G, d.dt, "zoh")
        row: dict[str, Any] = {"scenario": sc, "controllers": {}}
        for label, Kfb in ctrl.items():
            entry: dict[str, Any] = {}
            if trajs:
                res = rd.runs.get((label, trajs[0], sc))
                entry["trajectory_max_error"] = _metric_or_none(res, "max_abs_error")
            if steps:
                res = rd.runs.get((label, steps[0], sc))
                entry["step_settling_time"] = _metric_or_none(res, "settling_time")
                entry["step_overshoot"] = _metric_or_none(res, "overshoot")
            band, note = dead_band_of(p, Kfb, sc)
            entry["dead_band"] = _float(band) if band is not None else None
            if note:
                entry["dead_band_note"] = note
            Kc = Kfb if not (d.dt and not Kfb.dt) else control.c2d(Kfb, d.dt, "tustin")
            entry["ncf_margin"] = _float(ncfmargin(G, Kc))
            row["controllers"][label] = entry
        comparison.append(row)
    ff = None
    if getattr(p, "feedforward", None) is not None:
        g = p.feedforward_gains()
        ff = {"type": p.feedforward.type, "friction": bool(p.feedforward.friction),
              "velocity": jsonable(np.asarray(g.velocity)), "acceleration": jsonable(np.asarray(g.acceleration)),
              "coulomb": jsonable(np.asarray(g.coulomb))}
    return {
        "rho": _float(d.rho),
        "reference_model": jsonable(p.two_dof.reference_model) if getattr(p, "two_dof", None) else None,
        "T_ref": state_space_dict(d.T_ref),
        "gamma_min": _float(d.gamma_min), "gamma": _float(d.gamma), "eps": _float(d.eps),
        "achieved_norm": _float(d.achieved), "margin": _float(d.margin),
        "one_dof": {"eps_max": _float(d1.eps_max), "gamma_min": _float(d1.gamma_min), "eps": _float(d1.eps),
                    "gamma": _float(d1.gamma), "margin": _float(d1.margin), "K": state_space_dict(d1.K)},
        "feedforward": ff,
        "references": {"trajectory": trajs[0] if trajs else None, "step": steps[0] if steps else None},
        "comparison": comparison,
    }


def _metric_or_none(res, name: str) -> float | None:
    """A run's metric as JSON (None for a missing or failed run, or a non-finite value)."""
    if res is None or isinstance(res, RunFailure):
        return None
    return _float(res.metrics[name])


def verification_dict(verification) -> dict:
    """``{"verified", "continuous", "sampled"}``: ``verified`` is true when every certificate given
    (not None) passed."""
    cont, sampled = verification
    parts = [v for v in (cont, sampled) if v is not None]
    return {"verified": bool(parts) and all(bool(v.verified) for v in parts),
            "continuous": jsonable(cont), "sampled": jsonable(sampled)}


# ------------------------------------------------------------------- markdown
def _fmt(v, unit: str | None = None) -> str:
    if v is None:
        return "–"
    s = f"{v:.4g}" if isinstance(v, float) else str(v)
    return s + (f" {unit}" if unit and unit not in ("count",) and not unit.startswith("fraction") else "")


def _markdown(data: dict, figures: Sequence[tuple[str, str]], paper: bool) -> str:
    p, s, c = data["problem"], data["synthesis"], data["controller"]
    lines = [f"# hinfopt report — {p['name']}", "", p.get("description", ""), "",
             f"Schema `{data['schema']}`, command `hinfopt {data['command']}`, {data['created_utc']}.", "",
             "## Synthesis", "",
             "| quantity | value |", "|---|---|",
             f"| ε_max (γ_min) | {s['eps_max']:.6f} ({s['gamma_min']:.6f}) |",
             f"| ε (γ, γ/γ_min) | {s['eps']:.6f} ({s['gamma']:.6f}, {s['gamma_rel']:.4f}) |",
             f"| achieved b(Gs, K_inf) | {s['achieved_margin']:.6f} |", ""]
    w1 = data["weights"]["W1"]
    lines += [f"Weight W1: `{w1['text']}`." if w1 else "", ""]
    lines += ["## Controller (" + c["sign"].replace("-", "−") + ")", ""]
    if "transfer_function" in c:
        tf = c["transfer_function"]
        lines += [f"K({tf['variable']}) numerator {_coeffs(tf['num'])}, denominator {_coeffs(tf['den'])}.", ""]
    if "companion_form" in c:
        cf = c["companion_form"]
        lines += ["Companion form" + (" (as printed in the paper's eq. (21))" if paper else "")
                  + f": A = {_mat(cf['A'])}, C = {_mat(cf['C'])}, D = {_mat(cf['D'])}.", ""]
    if "difference_equation" in c:
        de = c["difference_equation"]
        lines += [f"Difference equation at Ts = {c['discrete']['dt'] * 1e3:g} ms ({c['discrete']['method']})"
                  + (", the form of the paper's eq. (22)" if paper else "")
                  + f": a = {_coeffs(de['a'])}, b = {_coeffs(de['b'])} (Σ a[i] u(k−i) = Σ b[i] e(k−i)).", ""]
    lines += ["C code: `controller.c`, `controller.h`.", "", "## Margins", "",
              "| loop | gain margin | phase margin | at |", "|---|---|---|---|"]
    for name, m in data["margins"].items():
        if name == "sensitivity":
            continue
        gm = "infinite" if m["gain_margin_infinite"] else _fmt(m["gain_margin_db"], "dB")
        lines.append(f"| {name.replace('_', ' ')} | {gm} | {_fmt(m['phase_margin_deg'], 'deg')} | "
                     f"{_fmt(m['gain_crossover_rad_s'], 'rad/s')} |")
    sp = data["margins"]["sensitivity"]
    lines += ["", f"Peaks: ‖S‖∞ = {_fmt(sp['S_peak'])} ({_fmt(sp['S_peak_db'], 'dB')}), "
              f"‖T‖∞ = {_fmt(sp['T_peak'])} ({_fmt(sp['T_peak_db'], 'dB')}).", "", "## Verification", ""]
    ver = data["verification"]
    lines += [f"Verified: **{'yes' if ver['verified'] else 'NO'}**.", ""]
    for part in ("continuous", "sampled"):
        v = ver[part]
        if v is None:
            continue
        lines.append(f"- {part}: {'verified' if v.get('verified') else 'NOT verified — ' + str(v.get('reason'))}"
                     + "".join(f"; {k} = {v[k]:.10g}" if isinstance(v[k], float) else f"; {k} = {v[k]}" for k in ("gamma_riccati", "gamma_lmi_lower", "gamma_lmi",
                                                                "closed_loop_norm", "gamma", "margin_lower",
                                                                "margin_continuous", "spectral_radius") if k in v))
    lines.append("")
    if data["simulation"]:
        labels = list(dict.fromkeys(r["controller"] for r in data["simulation"]))
        rows: dict[tuple[str, str, str], dict[str, str]] = {}
        units, notes, failed = {}, {}, []
        for run in data["simulation"]:
            if "failed" in run:
                failed.append(f"- {run['controller']}, {run['reference']}, {run['scenario']}: simulation failed: "
                              f"{run['failed']}")
                continue
            for name, m in run["metrics"].items():
                key = (run["reference"], run["scenario"], name)
                rows.setdefault(key, {})[run["controller"]] = _fmt(m["value"]) if m["value"] is not None else "never"
                units[name] = m["unit"] or ""
                if m.get("note"):
                    notes.setdefault(key, []).append(f"{run['controller']}: {m['note']}")
        lines += ["## Simulated metrics", "",
                  "| reference | scenario | metric | " + " | ".join(labels) + " | unit | note |",
                  "|---" * (len(labels) + 5) + "|"]
        for (ref, sc, name), vals in rows.items():
            lines.append(f"| {ref} | {sc} | {name} | " + " | ".join(vals.get(lab, "–") for lab in labels)
                         + f" | {units[name]} | {'; '.join(notes.get((ref, sc, name), []))} |")
        lines += [""] + failed + ([""] if failed else [])
    if data.get("two_dof"):
        lines += _two_dof_markdown(data["two_dof"])
    if data["tuning"]:
        t = data["tuning"]
        lines += ["## Tuning", "", f"{'SUCCESS' if t['success'] else 'NOT SUCCESSFUL'}: {t['message']}", "",
                  f"Tuned: {', '.join(f'{k} = {v:.6g}' for k, v in t['params'].items())}; "
                  f"objective {_fmt(t['objective'], 'rad')} (start {_fmt(t['baseline_objective'], 'rad')}).", ""]
    if figures:
        lines += ["## Figures", ""]
        for fname, caption in figures:
            lines += [f"![{caption}]({fname})", "", f"*{caption}*", ""]
    return "\n".join(lines)


def _two_dof_markdown(t: dict) -> list[str]:
    """The side-by-side section of a 2-DOF report: per scenario, 2-DOF vs 1-DOF vs PID."""
    o = t["one_dof"]
    lines = ["## Two degrees of freedom vs one", "",
             f"2-DOF design (u = K_r r − K_y y): ρ = {_fmt(t['rho'])}, γ_min = {_fmt(t['gamma_min'])}, "
             f"γ = {_fmt(t['gamma'])}, certified b(Gs, K_y,∞) ≥ {_fmt(t['margin'])}. "
             f"1-DOF design (same weights, `ncfsyn`): ε_max = {_fmt(o['eps_max'])}, ε = {_fmt(o['eps'])}, "
             f"b(Gs, K_inf) = {_fmt(o['margin'])}. Robustness figures of the 2-DOF design are those of K_y.", ""]
    ff = t["feedforward"]
    if ff:
        lines += [f"Feedforward (`{ff['type']}`, 2-DOF runs only): velocity gain {_mat(ff['velocity'])} V s/rad, "
                  f"acceleration gain {_mat(ff['acceleration'])} V s²/rad, Coulomb {_coeffs(ff['coulomb'])} V.", ""]
    refs = t["references"]
    cols = [("trajectory_max_error", f"max error, {refs['trajectory']} (rad)"),
            ("step_settling_time", f"settling, {refs['step']} (s)"),
            ("step_overshoot", f"overshoot, {refs['step']} (1)"),
            ("dead_band", "dead band (rad)"), ("ncf_margin", "b(G, K_y) (1)")]
    cols = [c for c in cols if c[0] not in ("trajectory_max_error",) or refs["trajectory"]]
    cols = [c for c in cols if not c[0].startswith("step_") or refs["step"]]
    lines += ["| scenario | controller | " + " | ".join(h for _, h in cols) + " |",
              "|---|---|" + "---|" * len(cols)]
    for row in t["comparison"]:
        for label, e in row["controllers"].items():
            lines.append(f"| {row['scenario']} | {label} | "
                         + " | ".join(_fmt(e.get(k)) for k, _ in cols) + " |")
    lines += ["", "Dead band: F_s / K_y(0), the static friction over the feedback part's DC gain "
              "(Choi & Kim (1996) eq. (16) at ω = 0); 0 is integral action. b(G, K_y): certified lower bound "
              "of the NCF margin of the scenario's plant with the feedback controller (K for 1-DOF and PID). "
              "–: not available (a run that never settles or failed, or no dead band defined).", ""]
    return lines


def _coeffs(c) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in c) + "]"


def _mat(M) -> str:
    return "[" + "; ".join(", ".join(f"{v:.6g}" for v in row) for row in M) + "]"


# ------------------------------------------------------------------- assembling files
@dataclass(frozen=True)
class Report:
    """A report ready to write: the JSON content, the markdown and the figures as PNG bytes.

    Attributes
    ----------
    data : dict
        The ``report.json`` content (plain JSON types, schema :data:`SCHEMA`).
    markdown : str
        ``report.md``.
    figures : tuple of (file name, caption, PNG bytes)
    controller : StateSpace
        The discrete controller written as C code.
    c_options : mapping
        Its :func:`hinfopt.write_c` options (:func:`c_options`: 2-DOF inputs, feedforward).
    """

    data: Mapping[str, Any]
    markdown: str
    figures: tuple[tuple[str, str, bytes], ...]
    controller: control.StateSpace
    c_options: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        """The ``report.json`` content."""
        return dict(self.data)


def build_report(rd: ReportData, *, figures: bool = True,
                 progress: Callable[[str], None] | None = None) -> Report:
    """Turn :func:`collect`'s result into a :class:`Report` (figures rendered with Agg)."""
    from .plotting import report_figures
    data = report_dict(rd)
    figs: list[tuple[str, str, bytes]] = []
    if figures:
        for fname, caption, fig in report_figures(rd):
            figs.append((fname, caption, _png(fig)))
            if progress:
                progress(fname)
    data["files"] = {"report": "report.json", "markdown": "report.md", "c_source": "controller.c",
                     "figures": [{"file": f, "caption": c} for f, c, _ in figs]}
    paper = rd.problem.name == PAPER_PROBLEM
    md = _markdown(data, [(f, c) for f, c, _ in figs], paper)
    json.dumps(data, allow_nan=False)       # fail here, before anything is written
    return Report(data=data, markdown=md, figures=tuple(figs), controller=rd.controller,
                  c_options=c_options(rd.problem, rd.design))


def _png(fig) -> bytes:
    import matplotlib.pyplot as plt
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=110)
    finally:
        plt.close(fig)
    return buf.getvalue()


_UMASK = os.umask(0o022)
os.umask(_UMASK)


def atomic_write(path: str | os.PathLike, content: str | bytes) -> Path:
    """Write ``content`` to ``path`` through a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    data = content.encode("utf-8") if isinstance(content, str) else content
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix="." + path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)          # mkstemp creates 0600; a report is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def prepare_folder(out: str | os.PathLike) -> Path:
    """Create ``out`` (and parents) and remove a ``report.json`` of an earlier run.

    Raises ``ValueError`` naming the folder when it is a file or cannot be created."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file; give a folder (it is created if missing)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").unlink(missing_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {str(out)!r}: cannot use this folder ({exc.strerror}); give a writable folder") \
            from exc
    return out


def write_c_files(Kd, out: Path, *, name: str = "hinfopt_controller", **options) -> list[Path]:
    """The controller as C code in ``out``: ``controller.c`` and ``controller.h``, through
    :func:`hinfopt.write_c` (``options``: its ``saturation``, ``precision``, ... when given)."""
    from .export import write_c
    written = write_c(Kd, out / "controller.c", name=name, **options)
    return [Path(written.source), Path(written.header)]


def write_report(report: Report, out: str | os.PathLike, *, extra: Mapping[str, str] | None = None) -> Path:
    """Write a :class:`Report` into the folder ``out``; returns the path of ``report.json``.

    Order: the old ``report.json`` is removed, then figures, C code, ``extra``
    files (name -> text, e.g. the tuned problem file), ``report.md`` and, last,
    ``report.json`` — every file by :func:`atomic_write`.
    """
    out = prepare_folder(out)
    for fname, _, png in report.figures:
        atomic_write(out / fname, png)
    c_files = write_c_files(report.controller, out, **report.c_options)
    for fname, text in (extra or {}).items():
        atomic_write(out / fname, text)
    data = dict(report.data)
    data["files"] = dict(data["files"]) | {"c_source": c_files[0].name, "c_header": c_files[1].name,
                                           "extra": sorted(extra or {})}
    atomic_write(out / "report.md", report.markdown)
    return atomic_write(out / "report.json", json.dumps(data, indent=1, allow_nan=False) + "\n")


# ------------------------------------------------------------------- TOML writer
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"a problem file cannot hold the non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)     # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write a {type(v).__name__} ({v!r}) into TOML")


def dumps_toml(data: Mapping[str, Any], *, header: str = "") -> str:
    """A TOML document of nested mappings (tables), lists and scalars.

    A table is written as a ``[a.b]`` section; a table of scalars that sits beside
    scalars of its parent (``x0`` in ``[tuning]``) is written inline. An empty table
    gets its header (it may be meaningful, e.g. ``[scenarios.nominal]``).
    ``tomllib.loads(dumps_toml(d)) == d`` for the data ``tomllib`` returns.
    """
    lines = [f"# {h}" if h else "#" for h in header.splitlines()]

    def emit(t: Mapping, path: list[str]) -> None:
        has_scalars = any(not isinstance(v, Mapping) for v in t.values())
        inline = [(k, v) for k, v in t.items() if not isinstance(v, Mapping)
                  or (has_scalars and v and not any(isinstance(x, Mapping) for x in v.values()))]
        tables = [(k, v) for k, v in t.items() if (k, v) not in inline]
        if path and (inline or not tables):
            lines.extend(["", "[" + ".".join(_toml_key(p) for p in path) + "]"])
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in inline)
        for k, v in tables:
            emit(v, path + [k])

    top = sorted(k for k, v in data.items() if not isinstance(v, Mapping))
    if top:
        raise ValueError(f"top-level keys {top} are not tables; a problem file has only tables")
    emit(data, [])
    return "\n".join(lines).lstrip("\n") + "\n"


def _problem_source_text(problem) -> str:
    from .problems import _builtin_dir
    src = problem.source
    if src.startswith("builtin:"):
        return (_builtin_dir() / f"{src[len('builtin:'):]}.toml").read_text(encoding="utf-8")
    return Path(src).read_text(encoding="utf-8")


def _weight_file_form(d: Mapping) -> Any:
    """A weight's ``to_dict()`` in problem-file form: a product is a list of named factor
    tables, a diagonal weight ``{type = "diagonal", axes = [...]}`` (``docs/problem-files.md``)."""
    if d["type"] == "product":
        return [dict(f) for f in d["factors"]]
    if d["type"] == "diagonal":
        return {"type": "diagonal", "axes": [_weight_file_form(a) for a in d["axes"]]}
    return dict(d)


def tuned_problem_toml(problem, params: Mapping[str, float]) -> str:
    """The problem file of ``problem`` with tuned parameters written in.

    ``params`` maps parameter names (:meth:`hinfopt.Problem.parameters`: ``"W1.kp"``,
    ``"W1.notch.wn"``, ``"W1.axis2.kp"``, ``"eps"``, ``"two_dof.rho"``, ``"two_dof.bandwidth"``,
    ``"feedforward.velocity"``, ...) to values, as ``TuneResult.params``.
    The weights of ``problem.with_parameters(params)`` replace ``[weights]``, its ε replaces
    ``[synthesis]`` (a ``gamma_rel`` becomes ``eps`` when ε is tuned), its ``rho`` and reference
    bandwidth those of ``[two_dof]``, its feedforward scales ``velocity_scale`` /
    ``acceleration_scale`` in ``[feedforward]``; everything else stays
    as loaded, including ``[tuning]``'s start point and bounds, so the file can be tuned
    again. The name becomes ``<name>_tuned``. Reading the file back with
    :func:`hinfopt.load_problem` gives ``problem.with_parameters(params)``.
    """
    from .problems import tomllib
    tuned = problem.with_parameters(params)          # unknown names / refused values raise here
    data = tomllib.loads(_problem_source_text(problem))
    for key in ("W1", "W2"):
        w = getattr(tuned.weights, key)
        if w is not None:
            data["weights"][key] = _weight_file_form(w.to_dict())
    if tuned.synthesis.eps is not None:
        data["synthesis"] = {"eps": float(tuned.synthesis.eps)}
    sections = ["[weights]", "[synthesis]"]
    td, td0 = getattr(tuned, "two_dof", None), getattr(problem, "two_dof", None)
    if td is not None and td != td0:
        data["two_dof"]["rho"] = float(td.rho)
        data["two_dof"]["reference_model"]["bandwidth"] = float(td.reference_model.bandwidth)
        sections.append("[two_dof]")
    ff, ff0 = getattr(tuned, "feedforward", None), getattr(problem, "feedforward", None)
    if ff is not None and ff != ff0:
        for key in ("velocity_scale", "acceleration_scale"):
            if getattr(ff, key) != getattr(ff0, key):
                data["feedforward"][key] = float(getattr(ff, key))
        sections.append("[feedforward]")
    data["problem"]["name"] = f"{problem.name}_tuned"
    text = ", ".join(f"{k} = {v:.6g}" for k, v in params.items())
    data["problem"]["description"] = f"{data['problem'].get('description', '')} — tuned: {text}".lstrip(" —")
    head = (f"Tuned by hinfopt tune from {problem.source} ({_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC): "
            f"{text}.\nOnly {', '.join(sections)} and [problem].name/description differ from the source; the "
            "source file's comments give the origin and assumptions of every value.")
    return dumps_toml(data, header=head)
