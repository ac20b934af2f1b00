"""hinfopt.plotting: the McFarlane–Glover band of Fig. 5, the phase plane of Fig. 7, labelled axes."""

import math

import control
import matplotlib
import numpy as np
import pytest

import hinfopt
from hinfopt import plotting, report

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

P = hinfopt.load_problem("index_table")


def _abs(sys, w):
    return np.array([abs(complex(np.squeeze(sys(1j * x)))) for x in w])


@pytest.mark.parametrize("eps", [0.3, 0.53, 0.7])
def test_achieved_loop_lies_in_the_ncf_band(eps):
    """Skogestad & Postlethwaite eq. (9.81)-(9.82): |Gs K_inf| >= |Gs|(|Gs| - b)/(b|Gs| + 1) where
    |Gs| > b and <= |Gs|(b + |Gs|)/(1 - b|Gs|) where |Gs| < 1/b, b = sqrt(gamma^2 - 1); checked on
    python-control's own products (an independent route to the loop)."""
    d = P.design(eps)
    w = np.geomspace(1e-1, 1e5, 3000)
    gs = _abs(control.tf(d.Gs), w)
    loop = _abs(control.tf(d.Gs) * control.tf(d.K_inf), w)
    lower, upper = plotting.ncf_loop_band(gs[:, None], d.gamma)
    lo, hi = np.isfinite(lower), np.isfinite(upper)
    assert lo.sum() > 100 and hi.sum() > 100                  # both bands exist on the grid
    assert np.all(loop[lo] >= lower[lo] * (1 - 1e-9))
    assert np.all(loop[hi] <= upper[hi] * (1 + 1e-9))
    b = math.sqrt(d.gamma ** 2 - 1)
    assert np.all(gs[lo] > b) and np.all(gs[hi] < 1 / b)


def test_ncf_band_refuses_gamma_below_one():
    with pytest.raises(ValueError, match="gamma=0.9 must be > 1"):
        plotting.ncf_loop_band(np.ones((3, 1)), 0.9)


def test_phase_plane_panels_show_both_traces():
    runs = {"H-inf": hinfopt.simulate(P, P.design()), "PID": hinfopt.simulate(P, P.pid)}
    fig = plt.figure()
    axes = plotting.phase_plane_panels(runs, fig=fig)
    assert len(axes) == 3
    hinf, pid = axes[0].get_lines()[0], axes[1].get_lines()[0]
    assert np.ptp(hinf.get_xdata()) > 1e-3 and np.ptp(pid.get_xdata()) > 1e-3   # final approach visible
    near = {ln.get_label(): ln for ln in axes[2].get_lines()}
    rest = near["H-inf (at rest)"]                                # one point, drawn as a marker
    assert rest.get_marker() == "o" and np.ptp(rest.get_xdata()) == 0
    assert np.ptp(near["PID"].get_xdata()) > 3 * P.sensor.quantization           # the PID hunts (Fig. 7)
    lo, hi = axes[2].get_xlim()
    assert lo <= rest.get_xdata()[0] <= hi
    plt.close(fig)


def test_nyquist_df_takes_the_papers_describing_function():
    L = P.plant * P.design().K
    fig, (a1, a2) = plt.subplots(1, 2)
    plotting.nyquist_df(L, lambda A: hinfopt.saturation_df(A, a=5.0), ax=a1)
    plotting.nyquist_df(L, control.saturation_nonlinearity(5.0), ax=a2)
    x1, x2 = a1.get_lines()[2].get_xdata(), a2.get_lines()[2].get_xdata()
    np.testing.assert_allclose(x1, x2, rtol=1e-6)           # eq. (17) vs python-control's quadrature
    plt.close(fig)


def test_every_report_figure_has_units_on_its_axes():
    d = P.design()
    rd = report.collect(P, d, tradeoff=True)
    figs = plotting.report_figures(rd)
    assert len(figs) >= 8
    for fname, caption, fig in figs:
        assert fname.endswith(".png") and caption
        for ax in fig.axes:
            assert "(" in ax.get_ylabel() or "[" in ax.get_ylabel(), (fname, ax.get_ylabel())
        bottoms = [ax for ax in fig.axes if ax.get_xlabel()]
        assert bottoms, fname
        for ax in bottoms:
            assert "(" in ax.get_xlabel() or "[" in ax.get_xlabel() or ax.get_xlabel() == "eps", (fname, ax.get_xlabel())
        plt.close(fig)


def test_two_dof_figures_show_the_feedback_part_and_all_three_controllers():
    """A 2-DOF report: the loop shape is G K_y (checked against python-control's product of the
    transfer functions), Nyquist and sensitivities of K_y, tracking with the 2-DOF, 1-DOF and PID runs."""
    p = hinfopt.load_problem("index_table_2dof")
    d = p.design()
    rd = report.collect(p, d, tradeoff=False)
    figs = {f: (c, fig) for f, c, fig in plotting.report_figures(rd)}
    assert {"loop_shape.png", "nyquist_df.png", "sensitivity.png", "tracking.png", "two_dof_step.png"} <= set(figs)
    mag = figs["loop_shape.png"][1].axes[0]
    lines = {ln.get_label(): ln for ln in mag.get_lines()}
    assert "achieved G K_y" in lines and not any("bounds" in k for k in lines)    # no 1-DOF band for 2-DOF
    w, db = lines["achieved G K_y"].get_xdata(), lines["achieved G K_y"].get_ydata()
    L = control.tf(p.plant) * control.tf(d.K_y)
    np.testing.assert_allclose(db[::50], 20 * np.log10(_abs(L, w[::50])), atol=1e-8)
    track = figs["tracking.png"][1].axes[1]
    assert {ln.get_label().split(":")[0] for ln in track.get_lines()} == {"H-inf 2-DOF", "H-inf 1-DOF", "PID"}
    assert "G K_y" in figs["nyquist_df.png"][0] and "K_y" in figs["sensitivity.png"][0]
    for _, fig in figs.values():
        plt.close(fig)
