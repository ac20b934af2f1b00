"""Seeded random plants and test problems shared by the tests and the benchmark scripts."""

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


# A two-mass servo (4 states), load-side encoder, Coulomb friction on the load (N m).
TWO_MASS_LOAD_TOML = """
[problem]
name = "two_mass_load"
description = "two-mass servo, load-side encoder, friction on motor and load (test problem of tests/test_twin.py and tests/test_simulation_general.py)"

[plant]
type = "two_mass"
motor_inertia = 2.0e-4
load_inertia = 6.0e-4
stiffness = 50.0
shaft_damping = 0.01
torque_constant = 0.05
measured = "load"

[weights]
W1 = { type = "lead", kp = 10.0, wz = 30.0 }
W2 = { type = "lowpass", wp = 400.0 }

[synthesis]
eps = 0.35

[sampling]
Ts = 0.001
method = "tustin"

[actuator]
saturation = 5.0

[sensor]
quantization = 1.0e-5


[friction.load]
model = "coulomb"
coulomb = 0.002

[references.step]
type = "step"
amplitude = 0.2
duration = 1.0

[references.trajectory]
type = "quintic"
amplitude = 1.0
transition = 0.4
duration = 0.6

[scenarios.nominal]

[scenarios.heavy]
load_inertia_scale = 1.5

[pid]
kp = 5.0
ki = 20.0
kd = 0.05
derivative_filter = 0.001
anti_windup = "clamping"

[specs]
trajectory_max_error = 0.5
step_settling_time = 0.6
settling_band = 2.0e-3
step_overshoot = 0.2
steady_state_error = 2.0e-3

[tuning]
objective = "trajectory_max_error"
scenarios = ["nominal", "heavy"]
references = ["step", "trajectory"]
x0 = { "W1.kp" = 10.0, "W1.wz" = 30.0, "W2.wp" = 400.0, eps = 0.35 }
lower = { "W1.kp" = 1.0, "W1.wz" = 5.0, "W2.wp" = 100.0, eps = 0.2 }
upper = { "W1.kp" = 60.0, "W1.wz" = 300.0, "W2.wp" = 2000.0, eps = 0.6 }
eps_max_fraction = 0.95
pole_nyquist_fraction = 0.5
min_discrete_phase_margin_deg = 35.0
"""
