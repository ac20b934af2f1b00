"""The command line: ``hinfopt COMMAND [PROBLEM] [options]`` (also ``python -m hinfopt``).

Commands: ``design``, ``tune``, ``verify``, ``simulate``, ``check``, ``export``,
``problems`` (and ``sweep`` when :mod:`hinfopt.sweep` is installed). ``PROBLEM``
is a built-in name (``hinfopt problems``) or the path of a TOML problem file;
default ``index_table`` (Choi & Kim 1996). A problem with ``[two_dof]`` (e.g.
``index_table_2dof``) is designed, reported (2-DOF vs 1-DOF vs PID), verified through
its feedback part ``K_y``, simulated with its feedforward and exported with a step
function of ``r`` and ``y`` (:mod:`hinfopt.report`, :func:`hinfopt.write_c`). The reference of every command and
option is ``docs/cli.md``; the fields of ``report.json`` are in
``docs/report-schema.md``.

Output: results go to stdout (``--json``: only the JSON document, nothing
else); progress bars, library messages (IPOPT, solvers) and errors go to
stderr. Progress bars are shown only when stderr is a terminal and
``--quiet`` is not given. Files go to ``--out DIR`` (default
``./hinfopt-out/<problem>/``), each written atomically, ``report.json`` last.

Exit status: 0 done and checked; 2 bad input (one line naming the file, the
field and the fix; no traceback, no report); 3 the result failed its own check
(``design``/``verify``: the LMI verification did not pass; ``tune``: no
success or specs not met), so the commands can gate a CI job; 1 an internal
error. A closed stdout pipe (``hinfopt design | head``) ends quietly with 0.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable, Iterator

import control
import numpy as np

__all__ = ["main"]

DEFAULT_PROBLEM = "index_table"   # Choi & Kim (1996) sec. 4-5, problems/index_table.toml
PAPER_PROBLEM = "index_table"     # the only problem whose output cites the paper's equations
EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_CHECK = 0, 1, 2, 3


class InputError(ValueError):
    """Bad input found by the command line itself (exit 2)."""


# ------------------------------------------------------------------- output plumbing
@contextlib.contextmanager
def _chatter_to_stderr() -> Iterator[None]:
    """While computing, send everything written to stdout (Python prints and C-level
    writes such as IPOPT's) to stderr, so that stdout holds only the results."""
    sys.stdout.flush()
    saved = None
    try:
        saved = os.dup(1)
        os.dup2(2, 1)
    except OSError:                      # no real file descriptors (embedded use): Python level only
        saved = None
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        if saved is not None:
            os.dup2(saved, 1)
            os.close(saved)


class _Progress:
    """A tqdm bar on stderr (rate and ETA), or nothing when disabled."""

    def __init__(self, total: int | None, desc: str, *, enabled: bool, unit: str = "step"):
        self.bar = None
        if enabled and total:
            from tqdm import tqdm
            self.bar = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False, dynamic_ncols=True)

    def __call__(self, label: str = "", n: int = 1) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(str(label)[:40], refresh=False)
            self.bar.update(n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _progress_enabled(args) -> bool:
    return not args.quiet and not args.json and sys.stderr.isatty()


# ------------------------------------------------------------------- text formatting
def _fmt_matrix(M: np.ndarray, indent: str = "    ") -> str:
    M = np.atleast_2d(np.asarray(M, float))
    return "\n".join(indent + "  ".join(f"{v: .6g}" for v in row) for row in M)


def _poly_str(c: np.ndarray) -> str:
    n = len(c) - 1
    return " ".join(f"{'+' if v >= 0 else '-'} {abs(v):.6g}{'' if k == n else ' s' if k == n - 1 else f' s^{n - k}'}"
                    for k, v in enumerate(c)).lstrip("+ ")


def _plant_line(problem) -> str:
    pp = getattr(problem, "plant_params", None)
    if pp is not None and hasattr(pp, "gain") and hasattr(pp, "time_constant"):
        return f"  plant G(s) = {pp.gain:g} / (s ({pp.time_constant:g} s + 1))   [V -> rad]"
    G = problem.plant
    return f"  plant G: {G.nstates} states, {G.ninputs} input(s), {G.noutputs} output(s)"


def _design_text(problem, rd, data) -> str:
    d, K = rd.design, control.ss(rd.design.K)
    paper = problem.name == PAPER_PROBLEM
    c = data["controller"]
    lines = [
        f"hinfopt design — problem {problem.name!r}: {problem.description}",
        _plant_line(problem),
        f"  weight W1 = {problem.weights.W1}" + ("" if problem.weights.W2 is None else f", W2 = {problem.weights.W2}"),
        "",
        d.summary(),
        "",
        ("Controller K = [K_r, -K_y] on [r; y] (u = K_r r - K_y y; K_y in negative feedback)"
         if c.get("two_dof") else "Controller K = W1 K_inf W2 (negative feedback, u = K e, e = r - y)"),
        "  A =", _fmt_matrix(K.A), "  B =", _fmt_matrix(K.B), "  C =", _fmt_matrix(K.C), "  D =", _fmt_matrix(K.D),
    ]
    if "transfer_function" in c:
        tf = c["transfer_function"]
        lines.append(f"  K({tf['variable']}) = ({_poly_str(np.array(tf['num']))}) / ({_poly_str(np.array(tf['den']))})")
    if "companion_form" in c:
        cf = c["companion_form"]
        lines += ["  companion form" + (", as printed in the paper's eq. (21):" if paper else ":"),
                  "    A = " + np.array2string(np.array(cf["A"]), precision=6, separator=", ").replace(
                      "\n", "\n        "),
                  "    B = e1,  C = " + np.array2string(np.array(cf["C"][0]), precision=6, separator=", ")
                  + f",  D = {cf['D'][0][0]:.6g}"]
    if K.nstates:
        lines.append(f"  poles: {np.array2string(np.sort(np.linalg.eigvals(np.asarray(K.A, float)).real), precision=5)}"
                     " rad/s" + ("" if not d.dt else " (z-plane)"))
    for name, m in data["margins"].items():
        if name == "sensitivity":
            continue
        gm = "infinite" if m["gain_margin_infinite"] else f"{m['gain_margin_db']:.1f} dB"
        pm = "none" if m["phase_margin_deg"] is None else f"{m['phase_margin_deg']:.2f} deg"
        wc = "" if m["gain_crossover_rad_s"] is None else f" at {m['gain_crossover_rad_s']:.2f} rad/s"
        lines += ["", f"Loop G K margins ({name.replace('_', ' ')})", f"  phase margin {pm}{wc}; gain margin {gm}"]
    sp = data["margins"]["sensitivity"]
    lines += ["", "Sensitivity S = (I + G K)^-1 and T = G K (I + G K)^-1 (continuous loop)"]
    lines.append(f"  peaks: |S|inf = {sp['S_peak']:.4g} ({sp['S_peak_db']:.2f} dB), "
                 f"|T|inf = {sp['T_peak']:.4g} ({sp['T_peak_db']:.2f} dB)")
    if "transfer_function" not in c:
        lines.append(f"  ({K.nstates} states: state-space form only; transfer-function, companion and "
                     "difference-equation coefficients lose accuracy at this order)")
    if "difference_equation" in c:
        de = c["difference_equation"]
        a, b = np.array(de["a"]), np.array(de["b"])
        terms = " ".join(f"{-v:+.6g} u(k-{i})" for i, v in enumerate(a[1:], start=1))
        terms += " " + " ".join(f"{v:+.6g} e(k{'' if i == 0 else f'-{i}'})" for i, v in enumerate(b))
        lines += ["", f"{c['discrete']['method'].capitalize()} at Ts = {c['discrete']['dt'] * 1e3:g} ms"
                  + (" (paper eq. (22)):" if paper else ":"),
                  f"  u(k) = {terms.strip()}",
                  f"  a = {np.array2string(a, precision=6)},  b = {np.array2string(b, precision=6)}"]
    return "\n".join(lines)


def _two_dof_text(data) -> str:
    """The side-by-side comparison of a 2-DOF report, one row per scenario and controller."""
    t = data["two_dof"]
    refs = t["references"]
    cols = [("trajectory_max_error", f"max|e| {refs['trajectory']}", "rad"),
            ("step_settling_time", f"settle {refs['step']}", "s"), ("step_overshoot", "overshoot", "1"),
            ("dead_band", "dead band", "rad"), ("ncf_margin", "b(G,K_y)", "1")]
    cols = [c for c in cols if (refs["trajectory"] or c[0] != "trajectory_max_error")
            and (refs["step"] or not c[0].startswith("step_"))]
    o = t["one_dof"]
    lines = [f"2-DOF vs 1-DOF (same weights, ncfsyn: eps = {o['eps']:.4g}, eps_max = {o['eps_max']:.4g}) vs PID; "
             "robustness of the 2-DOF design is that of K_y"
             + ("; feedforward in the 2-DOF runs only" if t["feedforward"] else ""),
             f"{'scenario':<12} {'controller':<12}" + "".join(f" {h:>16}" for _, h, _ in cols)]
    lines.append("-" * len(lines[-1]))
    for row in t["comparison"]:
        for label, e in row["controllers"].items():
            lines.append(f"{row['scenario']:<12} {label:<12}"
                         + "".join(f" {_num(e[k]) if e.get(k) is not None else '–':>16}" for k, _, _ in cols))
    lines.append("units: " + ", ".join(f"{h} {u}" for _, h, u in cols))
    return "\n".join(lines)


def _metrics_text(data) -> str:
    """The simulated metrics, one row per reference × scenario × metric, controllers side by side,
    with units; an unexplained ``inf``/``0`` settling time is replaced by a footnote."""
    runs = data["simulation"]
    if not runs:
        return ""
    labels = list(dict.fromkeys(r["controller"] for r in runs))
    table: dict[tuple[str, str, str], dict[str, str]] = {}
    units: dict[str, str] = {}
    notes: list[str] = []
    failed = []
    for run in runs:
        if "failed" in run:
            failed.append(f"FAILED {run['controller']} {run['reference']} {run['scenario']}: {run['failed']}")
            continue
        for name, m in run["metrics"].items():
            v = m["value"]
            val = "never" if v is None and name == "settling_time" else ("–" if v is None else f"{v:.4g}")
            if m.get("note"):
                if m["note"] not in notes:
                    notes.append(m["note"])
                val += "*" * (notes.index(m["note"]) + 1)
            table.setdefault((run["reference"], run["scenario"], name), {})[run["controller"]] = val
            units[name] = m["unit"] or ""
    head = f"{'reference':<11} {'scenario':<12} {'metric':<22}" + "".join(f" {lab:>12}" for lab in labels) + "  unit"
    lines = ["Simulation of the sampled-data servo (exact friction, saturation, quantization):", head,
             "-" * (len(head) + 20)]
    for (ref, sc, name), vals in table.items():
        lines.append(f"{ref:<11} {sc:<12} {name:<22}" + "".join(f" {vals.get(lab, '–'):>12}" for lab in labels)
                     + f"  {units[name]}")
    lines += [f"{'*' * (i + 1)} settling_time {n}" for i, n in enumerate(notes)] + failed
    return "\n".join(lines)


def _num(v) -> str:
    if isinstance(v, str):
        return v
    v = float(v)
    if v == math.inf:
        return "inf"
    return "–" if not math.isfinite(v) else f"{v:.5g}"


# ------------------------------------------------------------------- helpers
def _load(args):
    from .problems import load_problem
    return load_problem(args.problem)


def _out_dir(args, problem_name: str) -> Path:
    return Path(args.out) if args.out else Path("hinfopt-out") / problem_name


def _verified(verification) -> bool:
    return all(v.verified for v in verification if v is not None)


def _summary(verification) -> str:
    return "\n".join(v.summary() for v in verification if v is not None)


def _report(problem, design, args, *, command: str, tuning=None, extra=None):
    """Collect, build and (unless --no-report) write the report; returns (ReportData, data dict, path)."""
    from .report import build_report, collect, is_two_dof, write_report
    simulate = not getattr(args, "no_simulate", False)
    figures = not getattr(args, "no_figures", False) and not getattr(args, "no_report", False)
    n_ctrl = 3 if is_two_dof(design) else 2
    n_runs = (len(problem.references) * len(problem.scenarios) * n_ctrl) if simulate else 0
    bar = _Progress(2 + n_runs + (11 if figures else 0), f"hinfopt {command}", enabled=_progress_enabled(args))
    try:
        rd = collect(problem, design, simulate=simulate, tuning=tuning, command=command, progress=bar)
        rep = build_report(rd, figures=figures, progress=bar)
        path = None
        if not getattr(args, "no_report", False):
            path = write_report(rep, _out_dir(args, problem.name), extra=extra)
    finally:
        bar.close()
    data = json.loads(path.read_text()) if path is not None else dict(rep.data)
    return rd, data, path


# ------------------------------------------------------------------- commands
def _cmd_design(args) -> tuple[int, str, Any]:
    if args.export_c is not None and not args.export_c.strip():
        raise InputError(f"--export-c={args.export_c!r} must name a .c file (its .h is written beside it), "
                         "e.g. --export-c servo.c")
    problem = _load(args)
    design = problem.design()
    rd, data, path = _report(problem, design, args, command="design")
    sections = [_design_text(problem, rd, data), _summary(rd.verification)]
    if data["simulation"]:
        sections.append(_metrics_text(data))
    if data.get("two_dof"):
        sections.append(_two_dof_text(data))
    failed = sum("failed" in r for r in data["simulation"])
    checked = _verified(rd.verification) and not failed
    if args.export_c is not None:
        if checked:
            from .export import write_c
            from .report import c_options
            sections.append("C code of the controller written to "
                            f"{write_c(rd.controller, args.export_c, **c_options(problem, design))}")
        else:
            sections.append(f"C code NOT written to {args.export_c}: the design failed its own check "
                            "(an existing file is left as it was)")
    if path is not None:
        n_fig = len(data["files"]["figures"])
        sections.append(f"report written to {path} (beside it: report.md, controller.c, controller.h"
                        + (f", {n_fig} figures)" if n_fig else ")"))
    if failed:
        sections.append(f"{failed} simulation run(s) FAILED (reasons above and in the report): exit status 3")
    return (EXIT_OK if checked else EXIT_CHECK), "\n\n".join(sections), data


def _tune_callback(bar: _Progress) -> Callable:
    """``tune(progress=...)`` callable: one bar step per IPOPT iteration (a ``TuneIteration``)."""
    def cb(it) -> None:
        bar(f"objective {it.objective:.4g}, violation {it.violation:.1e}")
    return cb


def _cmd_tune(args) -> tuple[int, str, Any]:
    from .report import tuned_problem_toml
    from .tuning import tune
    problem = _load(args)
    if problem.tuning is None:
        raise InputError(f"{problem.source}: [tuning] is missing; tune needs [tuning] (objective, scenarios, "
                         "references, x0, lower, upper, ...) and [specs], e.g. as in the built-in index_table")
    bar = _Progress(args.max_iter, "hinfopt tune (IPOPT iterations, at most)", enabled=_progress_enabled(args),
                    unit="it")
    try:
        result = tune(problem, max_iter=args.max_iter, progress=_tune_callback(bar))
    finally:
        bar.close()
    toml_text = tuned_problem_toml(problem, dict(result.params))
    tuned_name = f"{problem.name}_tuned.toml"
    # the report of the tuned design with its problem: tuned weights, and the tuned [two_dof] and
    # feedforward scales that the 2-DOF runs use (the 1-DOF comparison: its tuned weights and level)
    rd, data, path = _report(problem.with_parameters(dict(result.params)), result.design, args, command="tune",
                             tuning=result, extra={tuned_name: toml_text})
    sections = [result.table(), _summary(rd.verification)]
    if path is not None:
        sections.append(f"tuned problem written to {path.parent / tuned_name}; report of the tuned design "
                        f"and its C code written to {path.parent}")
    ok = result.success and result.specs_met and _verified(rd.verification)
    return (EXIT_OK if ok else EXIT_CHECK), "\n\n".join(sections), data


def _cmd_verify(args) -> tuple[int, str, Any]:
    from .report import atomic_write, prepare_folder, verification_dict, verify_running
    problem = _load(args)
    v = verify_running(problem, problem.design())
    data = {"schema": "hinfopt.verification/1", "problem": problem.name, "verification": verification_dict(v)}
    out = prepare_folder(_out_dir(args, problem.name))
    path = atomic_write(out / "verification.json", json.dumps(data, indent=1, allow_nan=False) + "\n")
    text = f"hinfopt verify — problem {problem.name!r}\n{_summary(v)}\n\nwritten to {path}"
    return (EXIT_OK if _verified(v) else EXIT_CHECK), text, data


def _cmd_simulate(args) -> tuple[int, str, Any]:
    from .report import METRIC_UNITS, _run_entry, atomic_write, prepare_folder
    from .simulation import simulate
    problem = _load(args)
    ref = args.reference or next(iter(problem.references))
    sc = args.scenario or ("nominal" if "nominal" in problem.scenarios else next(iter(problem.scenarios)))
    problem.reference(ref)
    problem.scenario(sc)
    if args.controller == "pid":
        if getattr(problem, "pid", None) is None:
            raise InputError(f"{problem.source}: --controller pid, but the problem has no [pid]; use --controller hinf")
        controller, label = problem.pid, "PID"
    else:
        from .report import HINF, HINF_2DOF, is_two_dof
        controller = problem.design()
        label = HINF_2DOF if is_two_dof(controller) else HINF
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration {args.duration!r} must be a time > 0 in seconds")
    res = simulate(problem, controller, reference=ref, scenario=sc, duration=args.duration)
    entry = _run_entry(problem, label, ref, sc, res)
    stem = f"simulate-{label.lower().replace('-', '').replace(' ', '')}-{ref}-{sc}"
    out = prepare_folder(_out_dir(args, problem.name))
    buf = io.StringIO()
    w = csv.writer(buf)
    cols = ("t", "r", "y", "theta", "omega", "u", "u_applied", "e")
    units = ("s", "rad", "rad", "rad", "rad/s", "V", "V", "rad")
    if getattr(res, "uff", None) is not None:                # the feedforward part of u
        cols, units = cols + ("uff",), units + ("V",)
    header, columns = [], []
    for c, u in zip(cols, units):
        x = np.asarray(getattr(res, c), float)
        if x.ndim == 1:
            header.append(f"{c} ({u})")
            columns.append(x)
        else:                                         # one column per channel (MIMO)
            header += [f"{c}[{j}] ({u})" for j in range(x.shape[1])]
            columns += [x[:, j] for j in range(x.shape[1])]
    w.writerow(header)
    for row in zip(*columns):
        w.writerow([repr(float(v)) for v in row])
    csv_path = atomic_write(out / f"{stem}.csv", buf.getvalue())
    files = [csv_path.name]
    if not args.no_figures:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from .plotting import time_response
        from .report import _png
        fig = plt.figure(figsize=(7, 6))
        time_response(res, axes=fig.subplots(2, 1, sharex=True))
        fig.tight_layout()
        files.append(atomic_write(out / f"{stem}.png", _png(fig)).name)
    data = {"schema": "hinfopt.simulation/1", "problem": problem.name, **entry,
            "files": files, "csv_columns": header}
    lines = [f"hinfopt simulate — {problem.name}: {label}, reference {ref!r}, scenario {sc!r}, "
             f"{entry['samples']} samples to t = {entry['duration_s']:g} s"]
    for name, m in entry["metrics"].items():
        v = m["value"]
        val = "never" if v is None and name == "settling_time" else ("–" if v is None else f"{v:.5g}")
        lines.append(f"  {name:<22} {val:>11}  {METRIC_UNITS.get(name) or ''}"
                     + (f"   ({m['note']})" if m.get("note") else ""))
    lines.append(f"written to {out}: {', '.join(files)}")
    return EXIT_OK, "\n".join(lines), data


def _controller_from_json(path: Path):
    """The discrete controller stored in a report.json (``controller.discrete``)."""
    from .report import SCHEMA, state_space_from_dict
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}); give a report.json "
                         "written by hinfopt design/tune, or a problem") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise InputError(f"{path}: field 'schema' is {doc.get('schema') if isinstance(doc, dict) else None!r}, "
                         f"not {SCHEMA!r}; give a report.json written by hinfopt design/tune")
    try:
        Kd = state_space_from_dict(doc["controller"]["discrete"])
        options: dict[str, Any] = {}
        if doc["controller"].get("two_dof"):
            options["two_dof"] = True
        ff = (doc.get("two_dof") or {}).get("feedforward")
        if ff is not None:
            from .export import FeedforwardRecord
            options["feedforward"] = FeedforwardRecord(np.array(ff["velocity"], float),
                                                       np.array(ff["acceleration"], float),
                                                       np.array(ff["coulomb"], float))
        return Kd, doc["problem"]["name"], options
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{path}: field controller.discrete is missing or malformed ({exc}); "
                         "write the report again with hinfopt design") from None


def _cmd_export(args) -> tuple[int, str, Any]:
    from .report import c_options, prepare_folder, running_controller, write_c_files
    src = Path(args.problem)
    if src.suffix == ".json":
        if not src.is_file():
            raise InputError(f"{src}: file not found; give a report.json written by hinfopt design/tune")
        Kd, name, options = _controller_from_json(src)
    else:
        problem = _load(args)
        design = problem.design()
        Kd, name, options = running_controller(problem, design), problem.name, c_options(problem, design)
    out = prepare_folder(_out_dir(args, name))
    options |= {k: v for k, v in (("saturation", args.saturation), ("precision", args.precision)) if v is not None}
    paths = write_c_files(Kd, out, name=args.name, **options)
    data = {"schema": "hinfopt.export/1", "source": str(args.problem), "files": [str(p) for p in paths],
            "Ts_s": float(Kd.dt), "states": int(Kd.nstates), "two_dof": bool(options.get("two_dof")),
            "feedforward": "feedforward" in options}
    kind = ("2-DOF controller, step(r, y" if data["two_dof"] else "controller, step(e") + (
        ", dr, ddr) with feedforward" if data["feedforward"] else ")")
    return EXIT_OK, f"C code of the {kind} (Ts = {Kd.dt:g} s) written to " + ", ".join(map(str, paths)), data


def _cmd_check(args) -> tuple[int, str, Any]:
    from .report import jsonable
    problem = _load(args)
    resolved = jsonable(problem)                     # Problem.to_dict(): every section, defaults filled in
    lines = [f"{problem.source}: valid problem {problem.name!r} — {problem.description}"]
    for section, value in resolved.items():
        if section in ("name", "description", "source"):
            continue
        if isinstance(value, dict) and value and all(isinstance(v, dict) for v in value.values()) \
                and section in ("references", "scenarios"):
            for n, sub in value.items():
                lines.append(f"[{section}.{n}]")
                lines += [f"  {k} = {json.dumps(v, ensure_ascii=False)}" for k, v in sub.items() if k != "name"]
        elif isinstance(value, dict):
            lines.append(f"[{section}]")
            lines += [f"  {k} = {json.dumps(v, ensure_ascii=False)}" for k, v in value.items()]
        else:
            lines.append(f"{section} = {json.dumps(value, ensure_ascii=False)}")
    G = problem.plant
    lines.append(f"plant: {G.nstates} states, {G.ninputs} input(s), {G.noutputs} output(s); "
                 f"poles {np.array2string(np.linalg.eigvals(np.asarray(G.A, float)), precision=5)}")
    return EXIT_OK, "\n".join(lines), {"schema": "hinfopt.problem/1", "source": problem.source, "problem": resolved}


def _cmd_problems(args) -> tuple[int, str, Any]:
    from .problems import builtin_problems, load_problem
    rows = []
    for name in builtin_problems():
        try:
            p = load_problem(name)
            rows.append({"name": name, "description": p.description})
        except ValueError as exc:            # a broken built-in file is reported, not hidden
            rows.append({"name": name, "description": None, "error": str(exc)})
    width = max((len(r["name"]) for r in rows), default=4)
    text = "\n".join(f"{r['name']:<{width}}  {r['description'] if r['description'] is not None else 'INVALID: ' + r['error']}"
                     for r in rows)
    code = EXIT_OK if all("error" not in r for r in rows) else EXIT_INTERNAL
    return code, text, {"schema": "hinfopt.problems/1", "problems": rows}


def _parse_grid(items: list[str]) -> dict[str, list[float]]:
    """``--grid NAME=v1,v2,...`` or ``--grid NAME=start:stop:count`` (count points, linear)."""
    grid: dict[str, list[float]] = {}
    for item in items:
        name, sep, vals = item.partition("=")
        name = name.strip()
        try:
            if not sep or not name or not vals.strip():
                raise ValueError
            if ":" in vals:
                a, b, n = vals.split(":")
                if int(n) < 1:
                    raise ValueError
                values = [float(v) for v in np.linspace(float(a), float(b), int(n))]
            else:
                values = [float(v) for v in vals.split(",")]
        except ValueError:
            raise InputError(f"--grid {item!r} is not NAME=v1,v2,... or NAME=start:stop:count; "
                             "e.g. --grid 'W1.kp=50,70,90' --grid 'eps=0.3:0.6:4'") from None
        if name in grid:
            raise InputError(f"--grid names {name!r} twice; give each parameter once")
        grid[name] = values
    return grid


@contextlib.contextmanager
def _executor(args) -> Iterator[Any]:
    """``None`` (serial), a process pool of ``--workers``, or a Dask cluster's executor (``--scheduler``)."""
    if args.scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise InputError("--scheduler needs dask.distributed (pip install 'dask[distributed]')") from None
        with Client(args.scheduler, timeout="10s") as client:
            yield client.get_executor()
        return
    if args.workers < 1:
        raise InputError(f"--workers {args.workers} must be >= 1 (1 = serial)")
    if args.workers == 1:
        yield None
        return
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(args.workers) as pool:
        yield pool


def _cmd_sweep(args) -> tuple[int, str, Any]:
    from .report import atomic_write, prepare_folder
    from .sweep import grid_points, sweep
    problem = _load(args)
    if not args.grid:
        raise InputError("sweep needs at least one --grid NAME=v1,v2,...; parameters: "
                         + ", ".join(problem.parameters()))
    grid = _parse_grid(args.grid)
    n = len(grid_points(problem, grid))
    bar = _Progress(n, "hinfopt sweep", enabled=_progress_enabled(args), unit="point")
    state = {"done": 0}

    def progress(done: int, total: int) -> None:
        bar(f"{done}/{total}", n=done - state["done"])
        state["done"] = done
    try:
        with _executor(args) as ex:
            rows = sweep(problem, grid, executor=ex, robustness=args.robustness, progress=progress)
    finally:
        bar.close()
    names = [problem.resolve_name(k) for k in grid]
    out = prepare_folder(_out_dir(args, problem.name))
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["index", *names, "objective (rad)", "specs_met", "violation", "eps_max", "gamma", "margin", "error"])
    for r in rows:
        d = r["design"] or {}
        w.writerow([r["index"], *[r["inputs"][k] for k in names], r["objective"], r["specs_met"], r["violation"],
                    d.get("eps_max"), d.get("gamma"), d.get("margin"), r["error"] or ""])
    files = [atomic_write(out / "sweep.csv", buf.getvalue()).name]
    if not args.no_figures:
        from .plotting import sweep_plot
        from .report import _png
        files.append(atomic_write(out / "sweep.png", _png(sweep_plot(rows, names))).name)
    data = {"schema": "hinfopt.sweep/1", "problem": problem.name, "grid": {k: grid[g] for k, g in zip(names, grid)},
            "rows": rows, "files": files + ["sweep.json"]}
    atomic_write(out / "sweep.json", json.dumps(data, indent=1, allow_nan=False) + "\n")
    ok = [r for r in rows if r["error"] is None]
    best = min((r for r in ok if r["specs_met"]), key=lambda r: r["objective"], default=None)
    lines = [f"hinfopt sweep — {problem.name}: {len(rows)} points of {', '.join(names)}; "
             f"{len(ok)} with a design, {sum(r['specs_met'] for r in ok)} meet the specs"]
    if best is not None:
        lines.append("best meeting the specs: " + ", ".join(f"{k} = {v:.6g}" for k, v in best["inputs"].items())
                     + f": objective {best['objective']:.6g} rad")
    lines.append(f"written to {out}: {', '.join(data['files'])}")
    return EXIT_OK, "\n".join(lines), data


COMMANDS = {"design": _cmd_design, "tune": _cmd_tune, "verify": _cmd_verify, "simulate": _cmd_simulate,
            "check": _cmd_check, "export": _cmd_export, "problems": _cmd_problems, "sweep": _cmd_sweep}


# ------------------------------------------------------------------- parser
def _version() -> str:
    try:
        from importlib.metadata import version
        return version("hinfopt")
    except Exception:  # noqa: BLE001 - not installed as a distribution: the package's own number
        from . import __version__
        return __version__


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hinfopt", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Robust loop-shaping H-infinity control of servomechanisms (Choi & Kim 1996).",
        epilog="exit status: 0 done and checked; 2 bad input; 3 the result failed its own check; "
               "1 internal error.\nReference: docs/cli.md")
    parser.add_argument("--version", action="version", version=f"hinfopt {_version()}")
    parser.add_argument("--traceback", action="store_true", help="show the full traceback of an internal error")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print only the result as JSON on stdout")
    common.add_argument("--quiet", action="store_true", help="no progress bar; only the result on stdout")
    common.add_argument("--traceback", action="store_true", default=argparse.SUPPRESS,
                        help="show the full traceback of an internal error")
    out = argparse.ArgumentParser(add_help=False)
    out.add_argument("--out", metavar="DIR", help="output folder (default ./hinfopt-out/<problem>/)")
    prob = argparse.ArgumentParser(add_help=False)
    prob.add_argument("problem", nargs="?", default=DEFAULT_PROBLEM, metavar="PROBLEM",
                      help=f"built-in problem name (see 'hinfopt problems') or path of a TOML file "
                           f"(default: {DEFAULT_PROBLEM})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, parents):
        return sub.add_parser(name, help=help_, description=help_, parents=parents)

    design = add("design", "synthesize, verify, simulate a problem's design and write its report",
                 [prob, out, common])
    design.add_argument("--no-simulate", action="store_true", help="skip the simulations (and their figures)")
    design.add_argument("--no-figures", action="store_true", help="write the report without PNG figures")
    design.add_argument("--no-report", action="store_true", help="print only; write no files")
    design.add_argument("--export-c", metavar="FILE", help="also write the discretized controller as C99 code to FILE")
    tune = add("tune", "tune the weights and eps with CasADi/IPOPT against [specs]; write the tuned problem, "
                       "its report and C code", [prob, out, common])
    tune.add_argument("--max-iter", type=int, default=100, help="IPOPT iteration limit (default 100)")
    tune.add_argument("--no-figures", action="store_true", help="write the report without PNG figures")
    add("verify", "certify the design by LMIs (exit 3 if not verified); write verification.json",
        [prob, out, common])
    simulate = add("simulate", "simulate one run of the sampled-data servo; write a CSV and a plot",
                   [prob, out, common])
    simulate.add_argument("--reference", help="reference name (default: the problem's first)")
    simulate.add_argument("--scenario", help="scenario name (default: nominal)")
    simulate.add_argument("--controller", choices=("hinf", "pid"), default="hinf",
                          help="the problem's H-inf design (default) or its [pid]")
    simulate.add_argument("--duration", type=float, help="seconds (default: the reference's duration)")
    simulate.add_argument("--no-figures", action="store_true", help="write only the CSV")
    add("check", "validate a problem file and print the resolved problem", [prob, common])
    export = sub.add_parser("export", help="write the discretized controller as C code (controller.c/.h)",
                            description="write the discretized controller as C code (controller.c/.h)",
                            parents=[out, common])
    export.add_argument("problem", nargs="?", default=DEFAULT_PROBLEM, metavar="SOURCE",
                        help="built-in problem, TOML problem file, or a report.json of hinfopt design/tune "
                             f"(default: {DEFAULT_PROBLEM})")
    export.add_argument("--name", default="hinfopt_controller", help="C identifier prefix (default hinfopt_controller)")
    export.add_argument("--saturation", type=float, metavar="VOLTS",
                        help="clamp the output to +-VOLTS in the C code (default: no clamp, as the exporter)")
    export.add_argument("--precision", choices=("double", "float"), help="C floating type (default double)")
    sub.add_parser("problems", help="list the built-in problems", description="list the built-in problems",
                   parents=[common])
    sw = add("sweep", "evaluate the problem over a grid of parameters; write sweep.csv, sweep.png, sweep.json",
             [prob, out, common])
    sw.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                    help="a parameter and its values, NAME=v1,v2,... or NAME=start:stop:count "
                         "(repeat for a Cartesian grid), e.g. --grid 'W1.kp=50,70,90'")
    sw.add_argument("--workers", type=int, default=1, help="processes (default 1: serial)")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://host:8786")
    sw.add_argument("--robustness", action="store_true", help="add the robust-stability certificate per point")
    sw.add_argument("--no-figures", action="store_true", help="write no sweep.png")
    return parser


# ------------------------------------------------------------------- entry point
def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _end_quietly_on_closed_pipe() -> int:
    """stdout's reader went away (``| head``): silence further writes and end with 0."""
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hinfopt`` console script; returns the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_INPUT
    args.out = getattr(args, "out", None)
    try:
        with _chatter_to_stderr():
            code, text, data = COMMANDS[args.command](args)
        if args.json:
            sys.stdout.write(json.dumps(data, indent=1, allow_nan=False) + "\n")
        elif args.quiet:
            last = text.strip().splitlines()[-1] if text.strip() else ""
            sys.stdout.write(last + "\n")
        else:
            sys.stdout.write(text + "\n")
        sys.stdout.flush()
        return code
    except BrokenPipeError:                       # e.g. piped into `head`: not an error
        return _end_quietly_on_closed_pipe()
    except _simulation_error() as exc:           # the exact simulator refused a run, with its reason
        print(f"hinfopt {args.command}: simulation FAILED: {_one_line(exc)}", file=sys.stderr)
        return EXIT_CHECK
    except KeyboardInterrupt:
        print(f"hinfopt {args.command}: interrupted; this run wrote no report.json", file=sys.stderr)
        return 130
    except (ValueError, TypeError, OSError) as exc:
        if not isinstance(exc, OSError) and not _raised_by_hinfopt(exc):
            return _internal(args, exc)
        src = getattr(args, "problem", None)
        where = f"{src}: " if src and src not in str(exc) else ""
        print(f"hinfopt {args.command}: error: {where}{_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # noqa: BLE001 - the command line never shows a raw traceback
        return _internal(args, exc)


def _simulation_error() -> type:
    from .simulation import SimulationError
    return SimulationError


def _raised_by_hinfopt(exc: BaseException) -> bool:
    """True when the innermost frame of ``exc`` is hinfopt's own code: a deliberate refusal of
    bad input (exit 2). A ValueError/TypeError from inside numpy, scipy, ... is a bug (exit 1)."""
    tb = exc.__traceback__
    if tb is None:
        return True
    while tb.tb_next is not None:
        tb = tb.tb_next
    return Path(tb.tb_frame.f_code.co_filename).resolve().is_relative_to(_PACKAGE_DIR)


_PACKAGE_DIR = Path(__file__).resolve().parent


def _internal(args, exc: BaseException) -> int:
    if args.traceback:
        raise exc
    print(f"hinfopt {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
          "(this is a bug in hinfopt; rerun with --traceback and report it)", file=sys.stderr)
    return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
