"""Shared fixtures: the paper's example (Choi & Kim 1996, sec. 4)."""

import control
import matplotlib
import pytest

import hinfopt

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def paper_plant():
    """G(s) = 1.52 / (s (0.009 s + 1)), eq. (19), as a state space (volts -> rad)."""
    k, T = 1.52, 0.009
    return control.ss([[0.0, 1.0], [0.0, -1.0 / T]], [[0.0], [k / T]], [[1.0, 0.0]], [[0.0]])


@pytest.fixture(scope="session")
def paper_W1():
    """W1 = kp (s/wz + 1), kp = 70, wz = 105 (sec. 4)."""
    return hinfopt.LeadWeight(kp=70.0, wz=105.0).tf()


@pytest.fixture(scope="session")
def paper_design(paper_plant, paper_W1):
    return hinfopt.ncfsyn(paper_plant, paper_W1, eps=0.53)


@pytest.fixture(autouse=True)
def _no_global_defaults_changed():
    """No test may change python-control's global defaults."""
    before = dict(control.config.defaults)
    yield
    assert dict(control.config.defaults) == before
