"""Plots of the paper's figures: phase plane (Fig. 7), Nyquist with -1/N (Fig. 2), time responses.

Every function draws on a given matplotlib ``Axes`` (or a new figure) and
returns the ``Axes``; nothing is shown or saved here.
"""

from __future__ import annotations

from typing import Mapping

import control
import numpy as np

__all__ = ["phase_plane", "nyquist_df", "time_response"]


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt
        _, ax = plt.subplots()
    return ax


def phase_plane(results: Mapping[str, object], *, ax=None, start: float = 0.0):
    """Error ``e = r - θ`` against its rate ``ė = ṙ - ω`` for several runs (paper Fig. 7).

    Parameters
    ----------
    results : mapping label -> SimResult
        E.g. ``{"H-inf": simulate(p), "PID": simulate(p, p.pid)}``.
    ax : matplotlib Axes, optional
    start : float
        Plot only samples with ``t >= start`` (s), to zoom on the final approach.
    """
    ax = _axes(ax)
    for label, res in results.items():
        keep = res.t >= start
        rate = np.gradient(res.r, res.t[1] - res.t[0]) - res.omega  # uniform samples
        ax.plot(res.e[keep], rate[keep], label=label, lw=0.8)
    ax.set_xlabel("error e = r - θ (rad)")
    ax.set_ylabel("error rate (rad/s)")
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.legend()
    ax.set_title("phase plane (Choi & Kim 1996, Fig. 7)")
    return ax


def nyquist_df(L, nonlinearity, *, amplitudes=None, omega=None, ax=None, window: float = 3.0):
    """``L(jω)`` and the locus ``-1/N(A)`` of a describing function (paper Fig. 2).

    ``N(A)`` comes from ``control.describing_function``; the view is clipped
    to ``|Re|, |Im| <= window``.
    """
    ax = _axes(ax)
    w = np.logspace(-2, 5, 5000) if omega is None else np.asarray(omega, float)
    A = np.logspace(-2, 4, 400) if amplitudes is None else np.asarray(amplitudes, float)
    Lw = np.asarray(L(1j * w), complex).reshape(-1)
    inv = -1.0 / np.asarray(control.describing_function(nonlinearity, A), complex)
    ax.plot(Lw.real, Lw.imag, label="L(jω)")
    ax.plot(Lw.real, -Lw.imag, ls=":", color="C0", lw=0.6)
    ax.plot(inv.real, inv.imag, "r-", lw=2, label="-1/N(A)")
    ax.plot([-1], [0], "k+")
    ax.set_xlim(-window, window)
    ax.set_ylim(-window, window)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.legend()
    ax.set_title("Nyquist and -1/N (Choi & Kim 1996, Fig. 2)")
    return ax


def time_response(res, *, axes=None):
    """Angle and reference (top) and controller / applied voltage (bottom) of a SimResult."""
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(2, 1, sharex=True)
    top, bottom = axes
    top.plot(res.t, res.r, "k--", lw=0.8, label="r")
    top.plot(res.t, res.theta, label="θ")
    top.set_ylabel("rad")
    top.legend()
    bottom.step(res.t, res.u, where="post", label="u (controller)", lw=0.8)
    bottom.step(res.t, res.u_applied, where="post", label="u applied", lw=0.8)
    bottom.set_xlabel("t (s)")
    bottom.set_ylabel("V")
    bottom.legend()
    top.set_title(f"{res.controller} | {res.reference} | {res.scenario}")
    return axes
