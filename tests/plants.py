"""Seeded random plants shared by the tests and the benchmark scripts."""

import control
import numpy as np


def random_plant(rng: np.random.Generator, n: int, m: int, p: int, *, feedthrough: bool, dt: float = 0.0):
    """A random realization with spread poles (some unstable), generic B, C.

    Generic random B and C make (A, B) controllable and (C, A) observable with
    probability one; the tests check stabilizability anyway by the PBH test in ncfsyn.
    """
    A = rng.standard_normal((n, n))
    ev = np.linalg.eigvals(A)
    A = A - (ev.real.max() - rng.uniform(-1.0, 0.5)) * np.eye(n)  # rightmost pole in [-1, 0.5]
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    D = rng.standard_normal((p, m)) * (0.5 if feedthrough else 0.0)
    G = control.ss(A, B, C, D)
    return control.c2d(G, dt, "tustin") if dt else G


def random_shaped_plant(n: int, seed: int):
    """A stable SISO plant with n states (rightmost pole at -0.1), for scaling benchmarks."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n)
    A -= (np.linalg.eigvals(A).real.max() + 0.1) * np.eye(n)
    return control.ss(A, rng.standard_normal((n, 1)), rng.standard_normal((1, n)), [[0.0]])
