"""Benchmark: what the hard-case suites throw at hinfopt, and how it came out.

Run: ``OPENBLAS_NUM_THREADS=1 python tests/benchmarks/bench_suites.py [--suites stress,fuzz,...]
[--figure docs/figures/suites.png]``.

Runs the suites themselves (``pytest`` in this process, each file as it is in the tree)
with a recorder around the public entry points, and prints one table per suite:

* **cases**: the suite's test cases (parametrized cases and hypothesis examples count as
  one pytest item each: ``examples`` gives the hypothesis examples drawn) and how many
  passed, failed or were skipped;
* **designs / refusals**: every outermost call of ``hinfopt.ncfsyn`` (and, for the
  problem-file fuzzers, ``hinfopt.load_problem``) that returned, and every one that raised,
  by cause (the refusal's message, classified by its key phrase);
* **worst independently checked error**, by a check the bench computes itself, not the
  suite's and not the code's own certificate:

  - designs: the closed loop ``[I; K∞](I + Gs K∞)⁻¹[I, Gs]`` on a dense frequency grid
    (2000 log-spaced points and the system's natural frequencies), eigenvalue stability,
    and ``margin · peak − 1`` (the margin claims ``b ≤ 1/‖·‖∞`` and the grid peak is
    below the norm, so this must be ≤ 0; the worst is the largest; a positive value is
    re-evaluated at 50 digits with mpmath at its grid point, so rounding of the double-
    precision frequency response is not reported as a violation) and ``peak/γ − 1``;
  - LMI certificates (``gamma_min_lmi``): the bracket against γ_min from the Riccati route
    (``hinfopt.eps_max``) of the same realization, ``max(lower/γ_min − 1, 1 − value/γ_min)``
    (≤ 0: the bracket contains it); a positive value (continuous, D = 0) is re-checked against the
    60-digit γ_min of ``tests/test_synthesis_stress.py`` (``mp_gamma_min``); ``verify``: ``1 − closed_loop_norm / ab13dd`` with
    SLICOT's ab13dd (``control.linfnorm``) on the same closed loop (≤ 0: the bound is above);
  - bad input: every refusal's type and whether its message named the argument (the
    suite's regex), as counts.

Writes ``docs/figures/suites.png``: cases per suite, designs vs refusals by cause, and the
worst checked error per suite.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import functools
import json
import math
import os
import pathlib
import sys
import time

import control
import numpy as np
import pytest

import hinfopt
import hinfopt.sdp
import hinfopt.synthesis
import hinfopt.verification

ROOT = pathlib.Path(__file__).resolve().parents[2]
SUITES = {
    "stress": "tests/test_stress.py",
    "synthesis-stress": "tests/test_synthesis_stress.py",
    "fuzz": "tests/test_fuzz.py",
    "realization": "tests/test_verification_realizations.py",
    "bad-input": "tests/test_bad_inputs.py",
}
CAUSES = (  # key phrase of a refusal's message -> cause (first match)
    ("uncontrollable", "hidden mode (uncontrollable)"), ("unobservable", "hidden mode (unobservable)"),
    ("hidden mode", "hidden mode"), ("no stabilizing solution", "no stabilizing Riccati solution"),
    ("boundary", "mode on the stability boundary"), ("badly scaled", "badly scaled"), ("rescale", "badly scaled"),
    ("ill-conditioned", "ill-conditioned"), ("not below eps_max", "eps not below eps_max"),
    ("gamma_rel", "level (eps / gamma_rel) out of range"), ("eps=", "level (eps / gamma_rel) out of range"),
    ("no states", "no states"), ("is empty", "empty file"), ("defines no tables", "no tables in the file"),
    ("=nan", "NaN or inf"), ("no built-in problem", "unknown problem name"), ("dimension mismatch", "dimension mismatch"), ("improper", "improper"), ("unknown key", "unknown key"),
    ("missing", "missing field"), ("sample time", "sample time mismatch"), ("NaN", "NaN or inf"),
    ("absurd physical value", "absurd magnitude"), ("TOML", "not TOML"), ("must be", "wrong type or value"),
)


def cause(exc: BaseException) -> str:
    msg = str(exc)
    for key, name in CAUSES:
        if key in msg:
            return name
    return f"{type(exc).__name__}: {' '.join(msg.split()[:6])}"


def _grid_peak(sys_) -> tuple[float, bool, complex]:
    """(max σ̄ on a dense grid with the natural frequencies, stable by eigenvalues, the point of the max)."""
    A, B, C, D = (np.asarray(M, complex) for M in (sys_.A, sys_.B, sys_.C, sys_.D))
    dt = sys_.dt or 0.0
    lam = np.linalg.eigvals(A.real) if A.size else np.zeros(0)
    stable = bool(np.all(np.abs(lam) < 1)) if dt else bool(np.all(lam.real < 0))
    if dt:
        nyq = math.pi / dt
        w = np.r_[np.logspace(math.log10(nyq) - 8, math.log10(nyq), 2000), np.abs(np.angle(lam[lam != 0])) / dt]
        pts = np.exp(1j * w[(w > 0) & (w <= nyq)] * dt)
    else:
        nat = np.abs(lam)
        lo = math.log10(max(nat.min(initial=1.0), 1e-6)) - 3
        hi = math.log10(max(nat.max(initial=1.0), 1.0)) + 3
        pts = 1j * np.r_[0.0, np.logspace(lo, hi, 2000), nat[nat > 0]]
    eye = np.eye(A.shape[0])
    gains = [np.linalg.svd(C @ np.linalg.solve(z * eye - A, B) + D, compute_uv=False)[0] for z in pts]
    i = int(np.argmax(gains))
    return float(gains[i]), stable, complex(pts[i])


def _gain_mp(sys_, z: complex, dps: int = 50) -> float:
    """σ̄(C (zI − A)⁻¹ B + D) at ``dps`` digits (mpmath), for a grid point whose double-precision
    gain would put a margin above its bound: rounding or a real violation."""
    import mpmath as mp
    with mp.workdps(dps):
        A, B, C, D = (mp.matrix(np.asarray(M, float).tolist()) for M in (sys_.A, sys_.B, sys_.C, sys_.D))
        n = A.rows
        M = mp.matrix(n, n)
        for r in range(n):
            for c in range(n):
                M[r, c] = (mp.mpc(z) if r == c else 0) - A[r, c]
        X = mp.matrix(n, B.cols)
        for k in range(B.cols):
            col = mp.lu_solve(M, B[:, k])
            for r in range(n):
                X[r, k] = col[r]
        return float(max(abs(v) for v in mp.svd_c(C * X + D, compute_uv=False)))


class Recorder:
    """Wraps the entry points; records outcomes of the outermost calls and checks what they return."""

    def __init__(self):
        self.depth = 0
        self.reset()

    def reset(self):
        self.designs = 0
        self.loaded = 0
        self.refusals = collections.Counter()
        self.errors = collections.defaultdict(list)      # check name -> [(value, test id)] (<= 0 is safe)
        self.test = ""                                    # the pytest item running (set by Outcomes)
        self.unstable = 0

    def wrap(self, fn, kind):
        @functools.wraps(fn)
        def inner(*args, **kwargs):
            if self.depth:
                return fn(*args, **kwargs)
            self.depth += 1
            try:
                out = fn(*args, **kwargs)
            except (TypeError, ValueError) as exc:
                self.refusals[f"{kind}: {cause(exc)}"] += 1
                raise
            finally:
                self.depth -= 1
            self.depth += 1
            try:
                self.check(kind, out, args, kwargs)
            finally:
                self.depth -= 1
            return out
        return inner

    def check(self, kind, out, args, kwargs):
        if kind == "ncfsyn":
            self.designs += 1
            cl = out.closed_loop
            peak, stable, z = _grid_peak(cl)
            if out.margin * peak > 1 and cl.nstates <= 40:
                peak = _gain_mp(cl, z)           # a positive is confirmed (or not) at 50 digits
            self.unstable += not stable
            self.errors["dense sweep (50 digits if > 0): margin·peak − 1"].append((out.margin * peak - 1, self.test))
            self.errors["dense sweep: peak/γ − 1"].append((peak / out.gamma - 1, self.test))
        elif kind == "load_problem":
            self.loaded += 1
        elif kind == "gamma_min_lmi" and out.verified:
            try:
                g = 1 / hinfopt.eps_max(args[0])
            except ValueError:
                return
            err = max(out.lower / g - 1, 1 - out.value / g)
            Gs = control.ss(args[0])
            if err > 0 and not Gs.dt and not np.any(Gs.D) and Gs.nstates <= 8:   # continuous formula
                from test_synthesis_stress import mp_gamma_min    # the 60-digit witness of that suite
                g = mp_gamma_min(Gs.A, Gs.B, Gs.C)
                err = max(out.lower / g - 1, 1 - out.value / g)
            self.errors["LMI bracket vs γ_min (Riccati; 60 digits if outside)"].append((err, self.test))
        elif kind == "verify" and out.verified:
            ref = control.linfnorm(hinfopt.verification._closed_loop(args[0]), tol=1e-12)[0]
            self.errors["verify bound vs ab13dd"].append((1 - out.closed_loop_norm / ref, self.test))


class Outcomes:
    """pytest plugin: counts the suite's items by outcome."""

    def __init__(self, rec: Recorder):
        self.counts = collections.Counter()
        self.rec = rec

    def pytest_runtest_setup(self, item):
        self.rec.test = item.nodeid.split("::", 1)[-1]

    def pytest_runtest_logreport(self, report):
        if report.when == "call" or (report.when == "setup" and report.outcome != "passed"):
            self.counts[report.outcome] += 1


@contextlib.contextmanager
def patched(rec: Recorder):
    targets = [(hinfopt, "ncfsyn", "ncfsyn"), (hinfopt.synthesis, "ncfsyn", "ncfsyn"),
               (hinfopt, "load_problem", "load_problem"),
               (hinfopt.sdp, "gamma_min_lmi", "gamma_min_lmi"), (hinfopt, "gamma_min_lmi", "gamma_min_lmi"),
               (hinfopt.verification, "verify", "verify"), (hinfopt, "verify", "verify")]
    saved = [(mod, name, getattr(mod, name)) for mod, name, _ in targets]
    try:
        for (mod, name, kind), (_, _, orig) in zip(targets, saved):
            setattr(mod, name, rec.wrap(orig, kind))
        yield
    finally:
        for mod, name, orig in saved:
            setattr(mod, name, orig)


def run_suite(name: str, path: str) -> dict:
    rec = Recorder()
    out = Outcomes(rec)
    for mod in [m for m in sys.modules if m.startswith("test_") or m in ("plants", "witnesses", "tolerances")]:
        del sys.modules[mod]                       # collect the suite fresh, with the wrappers in place
    t = time.perf_counter()
    with patched(rec):
        pytest.main([str(ROOT / path), "-q", "-p", "no:cacheprovider", "--hypothesis-seed=0",
                     "-W", "ignore", "--no-header", "-rN"], plugins=[out])
    res = {"suite": name, "file": path, "seconds": time.perf_counter() - t, "outcomes": dict(out.counts),
           "designs": rec.designs, "problems_loaded": rec.loaded, "refusals": dict(rec.refusals), "unstable": rec.unstable,
           "errors": {k: (*max(v), len(v)) for k, v in rec.errors.items()}}
    if name == "bad-input":
        import test_bad_inputs as tb
        res["bad_input_types"] = dict(collections.Counter(tb._values(c)[4].__name__ for c in tb.CASES))
    return res


def print_table(r: dict) -> None:
    o = r["outcomes"]
    total = sum(o.values())
    print(f"\n## {r['suite']} ({r['file']}, {r['seconds']:.0f} s)\n")
    print(f"cases: {total} ({o.get('passed', 0)} passed, {o.get('failed', 0)} failed, {o.get('skipped', 0)} skipped); "
          f"at the recorded entry points (ncfsyn, load_problem, gamma_min_lmi, verify): designs returned: {r['designs']} (unstable by eigenvalues: {r['unstable']}); "
          f"refusals: {sum(r['refusals'].values())}"
          + (f"; problem files loaded: {r['problems_loaded']}" if r["problems_loaded"] else "") + "\n")
    if r["refusals"]:
        print("| refusal cause | count |\n|---|---|")
        for k, v in sorted(r["refusals"].items(), key=lambda kv: -kv[1]):
            print(f"| {k} | {v} |")
        print()
    if r["errors"]:
        print("| independent check (≤ 0 is on the safe side) | checked | worst | worst case |\n|---|---|---|---|")
        for k, (worst, where, n) in r["errors"].items():
            print(f"| {k} | {n} | {worst:+.2e} | {where} |")
    if "bad_input_types" in r:
        print("| refusal type (bad-input table) | cases |\n|---|---|")
        for k, v in r["bad_input_types"].items():
            print(f"| {k} | {v} |")
        print(f"\nmessage names the argument (the suite's regex): {o.get('passed', 0)} of {total}")


def figure(results: list[dict], path: pathlib.Path) -> None:
    """Three panels: cases by outcome; designs and refusals by cause; the worst checked error."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    fig, axes = plt.subplots(1, 3, figsize=(15, 0.6 * n + 3.6), gridspec_kw={"width_ratios": [2, 3, 3]})
    names = [r["suite"] for r in results]
    y = np.arange(n)[::-1]
    ax = axes[0]
    left = np.zeros(n)
    for outcome, color in (("passed", "tab:green"), ("failed", "tab:red"), ("skipped", "tab:gray")):
        v = np.array([r["outcomes"].get(outcome, 0) for r in results], float)
        ax.barh(y, v, left=left, color=color, label=outcome)
        left += v
    for yi, total in zip(y, left):
        ax.text(total, yi, f" {int(total)}", va="center", fontsize=8)
    ax.set_yticks(y, names)
    ax.set_xlabel("test cases (pytest items)")
    ax.legend(fontsize=7, loc="lower right")
    ax = axes[1]
    causes = sorted({c for r in results for c in r["refusals"]})
    palette = [c for i, c in enumerate(plt.get_cmap("tab20").colors) if i not in (4, 5)]   # no green: designs
    left = np.array([float(r["designs"]) for r in results])
    ax.barh(y, left, color="tab:green", label="design returned")
    for j, c in enumerate(causes):
        v = np.array([r["refusals"].get(c, 0) for r in results], float)
        ax.barh(y, v, left=left, color=palette[j % len(palette)], label=f"refused: {c}")
        left += v
    for yi, r, total in zip(y, results, left):
        ax.text(total, yi, f" {r['designs']} / {sum(r['refusals'].values())}", va="center", fontsize=8)
    ax.set_yticks(y, [])
    ax.set_xlabel("entry-point calls: designs (green) / refusals by cause")
    ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False)
    ax = axes[2]
    for yi, r in zip(y, results):
        for k, (worst, _, m) in r["errors"].items():
            safe = worst <= 0
            ax.plot(max(abs(worst), 1e-16), yi, "o" if safe else "X", color="tab:blue" if safe else "tab:red")
            ax.annotate(f"{k}: {worst:+.1e} ({m})", (max(abs(worst), 1e-16), yi), textcoords="offset points",
                        xytext=(4, 3 + 9 * list(r["errors"]).index(k)), fontsize=6)
    ax.set_xscale("log")
    ax.set_yticks(y, [])
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_xlabel("|worst independently checked error| (blue: ≤ 0, the safe side; red X: > 0, see the table)")
    fig.suptitle("hard-case suites: cases, designs vs refusals, worst independently checked error "
                 "(tests/benchmarks/bench_suites.py)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    print(f"\nwrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suites", default=",".join(SUITES), help=f"comma-separated, of {list(SUITES)}")
    ap.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "suites.png"))
    ap.add_argument("--json", help="also write the results to this JSON file")
    ap.add_argument("--plot", help="only redraw the figure from a JSON file written by --json")
    args = ap.parse_args()
    if args.plot:
        figure(json.loads(pathlib.Path(args.plot).read_text()), pathlib.Path(args.figure))
        return
    sys.path.insert(0, str(ROOT / "tests"))
    os.chdir(ROOT)
    results = []
    for name in args.suites.split(","):
        if name not in SUITES:
            raise SystemExit(f"--suites: unknown suite {name!r}; choose from {list(SUITES)}")
        results.append(run_suite(name, SUITES[name]))
    for r in results:
        print_table(r)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(results, indent=1))
    figure(results, pathlib.Path(args.figure))


if __name__ == "__main__":
    main()
