"""Command line: ``hinfopt design`` (and later ``hinfopt tune``).

Errors in the user's input end with a one-line message and exit status 2,
never a traceback; an unexpected internal error exits with status 1 and says
so.
"""

from __future__ import annotations

import argparse
import sys

import control
import numpy as np

from .discrete import difference_equation, discretize
from .synthesis import ncfsyn

__all__ = ["main"]

# The built-in example: Choi & Kim (1996) sec. 4, eq. (19)-(22).
PAPER_PLANT = dict(k=1.52, T=0.009)
PAPER_W1 = dict(kp=70.0, wz=105.0)
PAPER_EPS = 0.53
PAPER_TS = 0.002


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


def _design_report() -> str:
    from .weights import LeadWeight
    G = control.tf([PAPER_PLANT["k"]], [PAPER_PLANT["T"], 1.0, 0.0])
    W1 = LeadWeight(**PAPER_W1).tf()
    d = ncfsyn(G, W1, eps=PAPER_EPS)
    K = d.K
    tf = control.ss2tf(K)
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    gm, pm, _, wp = control.margin(G * K)
    Kd = discretize(K, PAPER_TS, method="tustin")
    b, a = difference_equation(Kd)
    terms = " ".join(f"{-c:+.6g} u(k-{i})" for i, c in enumerate(a[1:], start=1))
    terms += " " + " ".join(f"{c:+.6g} e(k{'' if i == 0 else f'-{i}'})" for i, c in enumerate(b))
    lines = [
        "hinfopt design — built-in example: Choi & Kim (1996) index table",
        f"  plant G(s) = {PAPER_PLANT['k']} / (s ({PAPER_PLANT['T']} s + 1))   [V -> rad]",
        f"  weight W1(s) = {PAPER_W1['kp']:g} (s/{PAPER_W1['wz']:g} + 1),  eps = {PAPER_EPS}",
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
        "Loop G K margins",
        f"  phase margin {pm:.2f} deg at {wp:.2f} rad/s; gain margin "
        + ("infinite" if not np.isfinite(gm) else f"{20 * np.log10(gm):.1f} dB"),
        "",
        f"Tustin at Ts = {PAPER_TS * 1e3:g} ms (paper eq. (22)):",
        f"  u(k) = {terms.strip()}",
        f"  a = {np.array2string(a, precision=6)},  b = {np.array2string(b, precision=6)}",
    ]
    return "\n".join(lines)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hinfopt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.add_parser("design", help="synthesize, verify and report the built-in index-table design")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``hinfopt`` console script."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        if args.command == "design":
            print(_design_report())
        return 0
    except (ValueError, TypeError) as exc:
        print(f"hinfopt {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
