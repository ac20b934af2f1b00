"""Command line: ``hinfopt design`` and ``hinfopt tune``.

Exit status: 0 done and checked; 2 bad input (a one-line message naming what
is wrong, never a traceback; unreadable or unwritable files too); 3 the result
failed its own check (``design``: the LMI verification did not pass; ``tune``:
no success or specs not met), so the command can gate a CI job; 1 an internal
error, reported as such.
"""

from __future__ import annotations

import argparse
import os
import sys

import control
import numpy as np

from .discrete import difference_equation, discretize

__all__ = ["main"]

DEFAULT_PROBLEM = "index_table"   # Choi & Kim (1996) sec. 4-5, problems/index_table.toml


def _fmt_matrix(M: np.ndarray, indent: str = "    ") -> str:
    M = np.atleast_2d(np.asarray(M, float))
    return "\n".join(indent + "  ".join(f"{v: .6g}" for v in row) for row in M)


def _poly_str(c: np.ndarray) -> str:
    n = len(c) - 1
    return " ".join(f"{'+' if v >= 0 else '-'} {abs(v):.6g}{'' if k == n else ' s' if k == n - 1 else f' s^{n - k}'}"
                    for k, v in enumerate(c)).lstrip("+ ")


def _companion_lines(num: np.ndarray, den: np.ndarray) -> list[str]:
    """``A = [[-a1, ..., -an], [I, 0]]``, ``B = e1``, ``C = b[1:] - D a[1:]``, ``D = b0``."""
    num, den = num / den[0], den / den[0]
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    n = len(den) - 1
    A = np.zeros((n, n))
    A[0] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    C = num[1:] - num[0] * den[1:]
    return ["    A = " + np.array2string(A, precision=6, separator=", ").replace("\n", "\n        "),
            "    B = e1,  C = " + np.array2string(C, precision=6, separator=", ") + f",  D = {num[0]:.6g}"]


def _design_report(problem, d) -> str:
    K = d.K
    tf = control.ss2tf(K)
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    gm, pm, _, wp = control.margin(problem.plant * K)
    Ts = problem.Ts
    Kd = discretize(K, Ts, method=problem.sampling.method)
    b, a = difference_equation(Kd)
    terms = " ".join(f"{-c:+.6g} u(k-{i})" for i, c in enumerate(a[1:], start=1))
    terms += " " + " ".join(f"{c:+.6g} e(k{'' if i == 0 else f'-{i}'})" for i, c in enumerate(b))
    pp = problem.plant_params
    lines = [
        f"hinfopt design — problem {problem.name!r}: {problem.description}",
        f"  plant G(s) = {pp.gain:g} / (s ({pp.time_constant:g} s + 1))   [V -> rad]",
        f"  weight W1 = {problem.weights.W1}",
        "",
        d.summary(),
        "",
        "Controller K = W1 K_inf (negative feedback, u = K e, e = r - y)",
        "  A =", _fmt_matrix(K.A), "  B =", _fmt_matrix(K.B), "  C =", _fmt_matrix(K.C), "  D =", _fmt_matrix(K.D),
        f"  K(s) = ({_poly_str(num)}) / ({_poly_str(den)})",
        "  companion form, as printed in the paper's eq. (21):",
        *_companion_lines(num, den),
        f"  poles: {np.array2string(np.sort(np.linalg.eigvals(np.asarray(K.A, float)).real), precision=5)} rad/s",
        "",
        "Loop G K margins (continuous)",
        f"  phase margin {pm:.2f} deg at {wp:.2f} rad/s; gain margin "
        + ("infinite" if not np.isfinite(gm) else f"{20 * np.log10(gm):.1f} dB"),
        "",
        f"{problem.sampling.method.capitalize()} at Ts = {Ts * 1e3:g} ms (paper eq. (22)):",
        f"  u(k) = {terms.strip()}",
        f"  a = {np.array2string(a, precision=6)},  b = {np.array2string(b, precision=6)}",
    ]
    return "\n".join(lines)


def _simulation_report(problem, d) -> str:
    from .simulation import metrics_table
    return "\n".join([
        "Simulation of the sampled-data servo (exact friction, saturation, quantization):",
        metrics_table(problem, {"H-inf": d, "PID": problem.pid}),
    ])


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hinfopt", description=__doc__.splitlines()[0])
    parser.add_argument("--traceback", action="store_true", help="show the full traceback of an internal error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    design = sub.add_parser("design", help="synthesize, verify, simulate and report a problem's design")
    design.add_argument("problem", nargs="?", default=DEFAULT_PROBLEM,
                        help=f"built-in problem name or path to a TOML file (default: {DEFAULT_PROBLEM})")
    design.add_argument("--no-simulate", action="store_true", help="skip the simulation table")
    design.add_argument("--export-c", metavar="FILE", help="also write the discretized controller as C99 code")
    tune = sub.add_parser("tune", help="tune kp, wz, eps with CasADi/IPOPT against the problem's [specs]")
    tune.add_argument("problem", nargs="?", default=DEFAULT_PROBLEM,
                      help=f"built-in problem name or path to a TOML file (default: {DEFAULT_PROBLEM})")
    tune.add_argument("--max-iter", type=int, default=100, help="IPOPT iteration limit (default 100)")
    tune.add_argument("--quiet", action="store_true", help="no per-iteration progress lines")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hinfopt`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        from .problems import load_problem
        if args.command == "design":
            from .verification import verify
            problem = load_problem(args.problem)
            d = problem.design()
            verification = verify(d)
            sections = [_design_report(problem, d), verification.summary()]
            if not args.no_simulate:
                sections.append(_simulation_report(problem, d))
            if args.export_c:
                from .export import write_c
                Kd = discretize(d.K, problem.Ts, method=problem.sampling.method)
                sections.append(f"C code of the controller written to {write_c(Kd, args.export_c)}")
            print("\n\n".join(sections))
            return 0 if verification.verified else 3
        from .tuning import tune                          # args.command == "tune"
        result = tune(load_problem(args.problem), max_iter=args.max_iter, progress=not args.quiet)
        print(result.table())
        return 0 if result.success and result.specs_met else 3
    except (ValueError, TypeError, OSError) as exc:
        print(f"hinfopt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:                       # e.g. piped into `head`
        sys.stdout = open(os.devnull, "w")
        return 0
    except Exception as exc:  # noqa: BLE001 - the command line never shows a raw traceback
        if args.traceback:
            raise
        print(f"hinfopt {args.command}: internal error: {type(exc).__name__}: {exc}\n"
              "  (this is a bug in hinfopt; rerun with --traceback and report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
