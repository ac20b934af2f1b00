"""discretize and difference_equation against python-control and scipy."""

import control
import numpy as np
import pytest

import hinfopt


@pytest.mark.parametrize("method", ["tustin", "zoh", "foh"])
def test_discretize_matches_python_control(paper_design, method):
    Kd = hinfopt.discretize(paper_design.K, 0.002, method=method)
    ref = control.c2d(paper_design.K, 0.002, method)
    for theta in np.linspace(0.01, np.pi * 0.99, 30):
        z = np.exp(1j * theta)
        assert Kd(z) == pytest.approx(ref(z), rel=1e-9)


def test_prewarp_matches_at_prewarp_frequency(paper_design):
    w0 = 300.0
    Kd = hinfopt.discretize(paper_design.K, 0.002, prewarp=w0)
    assert Kd(np.exp(1j * w0 * 0.002)) == pytest.approx(paper_design.K(1j * w0), rel=1e-10)


def test_difference_equation_matches_transfer_function():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((4, 4)) * 0.3
    sys = control.ss(A, rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2)), 0.1)
    b, a = hinfopt.difference_equation(sys)
    assert b.shape == (3, 2, 5) and a[0] == 1.0
    for z in np.exp(1j * np.linspace(0.1, 3.0, 7)):
        H = np.asarray(sys(z))
        zs = z ** -np.arange(5)
        assert np.allclose((b @ zs) / (a @ zs), H, rtol=1e-9)


def test_difference_equation_simulates_like_the_state_space(paper_design):
    """Run the recursion u(k) = -a1 u(k-1) - ... + b0 e(k) + ... and compare with lsim."""
    Kd = hinfopt.discretize(paper_design.K, 0.002)
    b, a = hinfopt.difference_equation(Kd)
    e = np.random.default_rng(0).standard_normal(200)
    u = np.zeros_like(e)
    for k in range(len(e)):
        u[k] = sum(b[i] * e[k - i] for i in range(len(b)) if k - i >= 0) - \
            sum(a[i] * u[k - i] for i in range(1, len(a)) if k - i >= 0)
    ref = control.forced_response(Kd, U=e).outputs
    assert np.allclose(u, ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
