"""Plots of the paper's figures and of every report figure.

Choi & Kim (1996): open-loop Bode of G (Fig. 4, :func:`bode`), target loop vs
achieved loop with the McFarlane–Glover band (Fig. 5, :func:`loop_shape`),
Nyquist with −1/N (Fig. 2, :func:`nyquist_df`), step responses and error
differences (Fig. 6 and 11, :func:`error_differences`), phase plane (Fig. 7,
:func:`phase_plane`, :func:`phase_plane_panels`), tracking (Fig. 8,
:func:`tracking`), controller output before/after saturation (Fig. 9,
:func:`saturation_plot`), and the sensitivities (:func:`sensitivities`).
:func:`report_figures` selects the subset that applies to a problem (SISO-only
figures are skipped for MIMO plants, the PID figures without a PID, ...).

Every function draws on given matplotlib axes (or a new figure) and returns
them; nothing is shown or saved here. Every axis carries its unit.
"""

from __future__ import annotations

import math
from typing import Mapping

import control
import numpy as np

__all__ = ["phase_plane", "phase_plane_panels", "nyquist_df", "time_response", "bode", "loop_shape",
           "ncf_loop_band", "error_differences", "tracking", "saturation_plot", "sensitivities",
           "sweep_plot", "report_figures"]


def _channels(x, label: str):
    """``(column, label)`` pairs of a signal with one column per channel (MIMO) or a 1-D one."""
    x = np.asarray(x)
    if x.ndim == 1:
        return [(x, label)]
    return [(x[:, j], f"{label} [{j}]") for j in range(x.shape[1])]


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

    Parameters
    ----------
    L : LTI
        SISO continuous loop, e.g. ``G K``.
    nonlinearity : python-control nonlinearity or callable
        ``N(A)`` from ``control.describing_function(nonlinearity, A)``, or a callable
        ``A -> N(A)`` such as ``lambda A: hinfopt.saturation_df(A, a=5.0)`` (eq. (17)).
    amplitudes, omega : array, optional
        Amplitudes ``A`` (units of the nonlinearity's input) and frequencies (rad/s).
    window : float
        The view is clipped to ``|Re|, |Im| <= window``.
    """
    ax = _axes(ax)
    w = np.logspace(-2, 5, 5000) if omega is None else np.asarray(omega, float)
    A = np.logspace(-2, 4, 400) if amplitudes is None else np.asarray(amplitudes, float)
    Lw = np.asarray(L(1j * w), complex).reshape(-1)
    if isinstance(nonlinearity, control.DescribingFunctionNonlinearity) or not callable(nonlinearity):
        N = control.describing_function(nonlinearity, A)
    else:
        N = nonlinearity(A)
    inv = -1.0 / np.asarray(N, complex)
    ax.plot(Lw.real, Lw.imag, label="L(jω)")
    ax.plot(Lw.real, -Lw.imag, ls=":", color="C0", lw=0.6)
    ax.plot(inv.real, inv.imag, "r-", lw=2, label="-1/N(A)")
    ax.plot([-1], [0], "k+")
    ax.set_xlim(-window, window)
    ax.set_ylim(-window, window)
    ax.set_xlabel("Re L(jω) (1)")
    ax.set_ylabel("Im L(jω) (1)")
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
    top.set_ylabel("angle (rad)")
    top.legend()
    bottom.step(res.t, res.u, where="post", label="u (controller)", lw=0.8)
    bottom.step(res.t, res.u_applied, where="post", label="u applied", lw=0.8)
    bottom.set_xlabel("t (s)")
    bottom.set_ylabel("voltage (V)")
    bottom.legend()
    top.set_title(f"{res.controller} | {res.reference} | {res.scenario}")
    return axes


# ------------------------------------------------------------------ frequency domain
def _freq(sys, w) -> np.ndarray:
    """Complex response, shape (len(w), p, m) (continuous: s = jω; discrete: z = e^{jωTs})."""
    from .systems import freqresp
    ss = control.ss(sys)
    A, B, C, D = (np.asarray(getattr(ss, k), float) for k in ("A", "B", "C", "D"))
    return freqresp(A, B, C, D, np.exp(1j * w * ss.dt) if ss.dt else 1j * w)


def _sv(sys, w) -> np.ndarray:
    """Singular values, shape (len(w), min(p, m)), descending."""
    return np.linalg.svd(_freq(sys, w), compute_uv=False)


def _phase_deg(sys, w) -> np.ndarray:
    return np.degrees(np.unwrap(np.angle(_freq(sys, w)[:, 0, 0])))


def _db(x):
    return 20 * np.log10(np.maximum(np.asarray(x, float), 1e-300))


def _omega(systems, omega) -> np.ndarray:
    if omega is not None:
        return np.asarray(omega, float)
    dts = [control.ss(s).dt for s in systems if control.ss(s).dt]
    top = min(math.pi / min(dts), 1e5) * 0.999 if dts else 1e5
    return np.geomspace(1e-1, top, 1500)


def bode(systems: Mapping[str, object], *, omega=None, axes=None, title: str = ""):
    """Bode plot (magnitude in dB and phase in degrees vs rad/s) of SISO systems, or the
    singular values of MIMO ones (phase panel left empty). Paper Fig. 4 for ``{"G": G}``.

    Returns the two axes ``(magnitude, phase)``.
    """
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    mag, ph = axes
    w = _omega(systems.values(), omega)
    for label, sys in systems.items():
        sv = _sv(sys, w)
        for i in range(sv.shape[1]):
            mag.semilogx(w, _db(sv[:, i]), color=f"C{list(systems).index(label)}",
                         label=label if i == 0 else None, lw=1.2 if i == 0 else 0.7)
        if control.ss(sys).ninputs == 1 and control.ss(sys).noutputs == 1:
            ph.semilogx(w, _phase_deg(sys, w), label=label)
    mag.set_ylabel("magnitude (dB)")
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("frequency ω (rad/s)")
    mag.legend()
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    mag.set_title(title)
    if not ph.lines:
        _magnitude_only(mag, ph)
    return axes


def _magnitude_only(mag, ph) -> None:
    """MIMO: no phase panel; the frequency axis is labelled on the magnitude panel."""
    ph.set_visible(False)
    mag.set_xlabel("frequency ω (rad/s)")
    mag.tick_params(labelbottom=True)


def ncf_loop_band(sigma_gs, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Bounds on the achieved loop ``σ(G_s K_∞)`` from the shaped plant's ``σ(G_s)`` and γ.

    With :math:`β = \sqrt{γ^2 - 1}`, the central NCF controller satisfies
    (McFarlane & Glover 1990; Skogestad & Postlethwaite (2005) eq. (9.81)–(9.82))

    .. math::
        \underline{σ}(K_∞) \ge \frac{\underline{σ}(G_s) - β}{β\,\underline{σ}(G_s) + 1}
        \ \text{where}\ \underline{σ}(G_s) > β, \qquad
        \bar{σ}(K_∞) \le \frac{β + \bar{σ}(G_s)}{1 - β\,\bar{σ}(G_s)}
        \ \text{where}\ \bar{σ}(G_s) < 1/β,

    so the achieved loop obeys :math:`\underline{σ}(G_s K_∞) \ge \underline{σ}(G_s)\,\underline{σ}(K_∞)`
    at low frequency and :math:`\bar{σ}(G_s K_∞) \le \bar{σ}(G_s)\,\bar{σ}(K_∞)` at high
    frequency: the band in which the loop may deviate from the target, wider as ε = 1/γ shrinks.

    Parameters
    ----------
    sigma_gs : array, shape (n, k)
        Singular values of ``G_s`` at n frequencies, descending (SISO: ``|G_s|``, k = 1).
    gamma : float
        The design's γ (> 1).

    Returns
    -------
    lower, upper : ndarray
        ``lower`` bound on ``σ_min(G_s K_∞)`` (NaN where ``σ_min(G_s) <= β``) and ``upper``
        bound on ``σ_max(G_s K_∞)`` (NaN where ``σ_max(G_s) >= 1/β``).
    """
    sg = np.atleast_2d(np.asarray(sigma_gs, float))
    if sg.shape[0] == 1 and sg.shape[1] > 1:
        sg = sg.T
    if not gamma > 1:
        raise ValueError(f"gamma={gamma!r} must be > 1 (gamma >= gamma_min >= 1 for every NCF design)")
    beta = math.sqrt(gamma * gamma - 1.0)
    smin, smax = sg[:, -1], sg[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = np.where(smin > beta, smin * (smin - beta) / (beta * smin + 1.0), np.nan)
        upper = np.where(smax < 1.0 / beta, smax * (beta + smax) / (1.0 - beta * smax), np.nan)
    return lower, upper


def loop_shape(design, *, omega=None, axes=None, title: str = ""):
    """Target loop ``G_s = W2 G W1``, achieved loop ``G_s K_∞`` and ``K_∞`` (paper Fig. 5), magnitude
    (singular values) with the band of :func:`ncf_loop_band`, and (SISO) the phases of the
    target and achieved loops. With ``W2 = I`` the achieved loop is ``G K``. A 2-DOF design
    shows its feedback part ``K_y,∞`` (the loop ``G_s K_y,∞``) without the band, which holds
    for the central 1-DOF controller only.

    Returns the two axes ``(magnitude, phase)``.
    """
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6.5))
    mag, ph = axes
    from .report import is_two_dof
    two = is_two_dof(design)
    Gs = control.ss(design.Gs)
    Kinf = control.ss(design.K_y_inf if two else design.K_inf)
    L = control.ss(control.series(Kinf, Gs))
    w = _omega([Gs], omega)
    sg, sl, sk = _sv(Gs, w), _sv(L, w), _sv(Kinf, w)
    tgt = "target G W1" if design.W2 is None else "target W2 G W1"
    if two:
        ach = "achieved G K_y" if design.W2 is None else "achieved Gs K_y,inf"
    else:
        ach = "achieved G K" if design.W2 is None else "achieved Gs K_inf"
    mag.semilogx(w, _db(sg[:, 0]), "k--", label=tgt)
    mag.semilogx(w, _db(sl[:, 0]), "C0", label=ach)
    mag.semilogx(w, _db(sk[:, 0]), "C2", lw=0.9, label="K_y,inf" if two else "K_inf")
    if sg.shape[1] > 1:
        mag.semilogx(w, _db(sg[:, -1]), "k--", lw=0.6)
        mag.semilogx(w, _db(sl[:, -1]), "C0", lw=0.6)
    if not two:          # the band holds for the central 1-DOF NCF controller only
        lower, upper = ncf_loop_band(sg, design.gamma)
        beta = math.sqrt(design.gamma ** 2 - 1)
        mag.semilogx(w, _db(lower), "C3:", lw=1.5,
                     label=f"bounds (S&P eq. 9.81-9.82), β = √(γ²−1) = {beta:.3g}")
        mag.semilogx(w, _db(upper), "C3:", lw=1.5)
    mag.axhline(0, color="0.6", lw=0.5)
    mag.set_ylabel("magnitude / singular values (dB)")
    mag.legend(fontsize=8)
    if Gs.ninputs == 1 and Gs.noutputs == 1:
        ph.semilogx(w, _phase_deg(Gs, w), "k--", label=tgt)
        ph.semilogx(w, _phase_deg(L, w), "C0", label=ach)
        ph.legend(fontsize=8)
    ph.set_ylabel("phase (deg)")
    ph.set_xlabel("frequency ω (rad/s)")
    for a in axes:
        a.grid(True, which="both", alpha=0.3)
    mag.set_title(title or f"loop shape, eps = {design.eps:.3g} (gamma = {design.gamma:.4g})")
    if not ph.lines:
        _magnitude_only(mag, ph)
    return axes


def sensitivities(G, K, *, omega=None, ax=None, title: str = ""):
    """Largest singular values of ``S = (I + G K)⁻¹`` and ``T = G K (I + G K)⁻¹`` (negative
    feedback) in dB, with their peaks (``hinfopt.hinf_norm``) marked."""
    from .norms import hinf_norm
    from .report import loop_sensitivities
    ax = _axes(ax)
    S, T = loop_sensitivities(G, K)
    w = _omega([S], omega)
    for name, sys, c in (("S", S, "C0"), ("T", T, "C1")):
        sv = _sv(sys, w)[:, 0]
        peak = hinf_norm(sys)
        ax.semilogx(w, _db(sv), c, label=f"{name}: peak {peak:.3g} ({20 * math.log10(peak):.2f} dB)")
        i = int(np.argmax(sv))
        ax.plot(w[i], _db(sv[i]), "o", color=c)
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_xlabel("frequency ω (rad/s)")
    ax.set_ylabel("largest singular value (dB)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title(title or "sensitivity S and complementary sensitivity T")
    return ax


# ------------------------------------------------------------------ time domain
def phase_plane_panels(results: Mapping[str, object], *, fig=None, approach: float = 0.1):
    """Phase planes of several runs scaled so every trace is visible (paper Fig. 7).

    One panel per run from the first time ``|e| <= approach · |r_final|`` (the final
    approach, each scaled to its own trace), and a last panel with all runs over the
    second half of the run (the behaviour near the reference: a hunting PID circles, a run
    at rest is one point, drawn as a marker so it stays visible).
    """
    import matplotlib.pyplot as plt
    fig = fig or plt.figure(figsize=(4.2 * (len(results) + 1), 4))
    axes = fig.subplots(1, len(results) + 1, squeeze=False)[0]
    for ax, (label, res) in zip(axes, results.items()):
        near = np.nonzero(np.abs(res.e) <= approach * abs(res.r[-1]))[0]
        start = float(res.t[near[0]]) if near.size else 0.0
        phase_plane({label: res}, ax=ax, start=start)
        rate = np.gradient(res.r, res.t[1] - res.t[0]) - res.omega
        ax.plot(res.e[-1], rate[-1], "o", color="C3", label=f"at t = {res.t[-1]:g} s: e = {res.e[-1]:.3g} rad")
        ax.legend(fontsize=8)
        ax.set_title(f"{label}, from t = {start:.3g} s")
    last = axes[-1]
    t_half = 0.5 * min(float(res.t[-1]) for res in results.values())
    phase_plane(results, ax=last, start=t_half)
    for line in last.get_lines():
        if line.get_label() in results and np.ptp(line.get_xdata()) == 0 and np.ptp(line.get_ydata()) == 0:
            line.set_marker("o")
            line.set_label(f"{line.get_label()} (at rest)")
    last.legend(fontsize=8)
    last.set_title(f"near the reference, t >= {t_half:.3g} s")
    for ax in axes:
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
    return axes


def _finish_pair(axes, top_label: str, bottom_label: str, title: str):
    """Labels (time in s on the shared axis), legends, grids and title of a two-panel time plot."""
    top, bottom = axes
    top.set_ylabel(top_label)
    bottom.set_ylabel(bottom_label)
    bottom.set_xlabel("t (s)")
    for a in axes:
        a.legend(fontsize=8)
        a.grid(True, alpha=0.3)
    top.set_title(title)
    return axes


def error_differences(runs: Mapping[str, object], base, *, axes=None, title: str = ""):
    """Angles of several runs (top) and their error difference to a base run,
    ``e_run − e_base`` in rad (bottom): paper Fig. 6 (load) and Fig. 11 (springs).
    Multi-output runs draw one line per channel, labelled ``[j]``."""
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    top, bottom = axes
    for col, lab in _channels(base.r, "r"):
        top.plot(base.t, col, "k--", lw=0.8, label=lab)
    for col, lab in _channels(base.theta, base.scenario):
        top.plot(base.t, col, label=lab)
    for label, res in runs.items():
        for col, lab in _channels(res.theta, label):
            top.plot(res.t, col, label=lab)
        n = min(len(res.t), len(base.t))
        for col, lab in _channels(res.e[:n] - base.e[:n], f"{label} − {base.scenario}"):
            bottom.plot(res.t[:n], col, label=lab)
    return _finish_pair(axes, "angle θ (rad)", "error difference (rad)", title)


def tracking(results: Mapping[str, object], *, axes=None, title: str = ""):
    """Reference and angles (top) and tracking errors ``e = r − θ`` (bottom), paper Fig. 8."""
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    top, bottom = axes
    first = next(iter(results.values()))
    for col, lab in _channels(first.r, "reference r"):
        top.plot(first.t, col, "k--", lw=0.8, label=lab)
    for label, res in results.items():
        for col, lab in _channels(res.theta, f"θ {label}"):
            top.plot(res.t, col, label=lab)
        for col, lab in _channels(res.e, label):
            bottom.plot(res.t, col, label=f"{lab}: max |e| = {np.max(np.abs(col)):.3g} rad")
    return _finish_pair(axes, "angle (rad)", "tracking error e (rad)", title)


def saturation_plot(res, saturation, *, ax=None, title: str = ""):
    """Controller output before and after saturation with the ``±saturation`` limits dotted
    (paper Fig. 9); ``saturation`` is one level or one per channel (V)."""
    ax = _axes(ax)
    levels = np.atleast_1d(np.asarray(saturation, float))
    for j, ((u, lu), (ua, la)) in enumerate(zip(_channels(res.u, "controller output u"),
                                                 _channels(res.u_applied, "applied (saturated) u"))):
        ax.step(res.t, u, where="post", label=lu, lw=0.9)
        ax.step(res.t, ua, where="post", label=la, lw=0.9)
        lev = levels[min(j, levels.size - 1)]
        for s_ in (lev, -lev):
            ax.axhline(s_, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("voltage (V)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return ax


def sweep_plot(rows, names, *, fig=None):
    """Objective (rad) against the first swept parameter of :func:`hinfopt.sweep.sweep` rows,
    one line per combination of the other parameters; filled markers meet the specs, open
    ones do not; points without a design are left out."""
    import matplotlib.pyplot as plt
    fig = fig or plt.figure(figsize=(7, 4.5))
    ax = fig.subplots()
    x, rest = names[0], names[1:]
    groups: dict[tuple, list] = {}
    for r in rows:
        if r["error"] is None and r["objective"] is not None:
            groups.setdefault(tuple(r["inputs"][k] for k in rest), []).append(r)
    for i, (key, rs) in enumerate(groups.items()):
        rs = sorted(rs, key=lambda r: r["inputs"][x])
        color = f"C{i % 10}"
        ax.plot([r["inputs"][x] for r in rs], [r["objective"] for r in rs], "-", color=color,
                label=", ".join(f"{k} = {v:.4g}" for k, v in zip(rest, key)) or None)
        for met, face in ((True, color), (False, "none")):
            pts = [r for r in rs if r["specs_met"] == met]
            ax.plot([r["inputs"][x] for r in pts], [r["objective"] for r in pts], "o", color=color, mfc=face)
    ax.set_xlabel(f"{x} (problem units)")
    ax.set_ylabel("objective (rad)")
    ax.grid(True, alpha=0.3)
    if groups and rest:
        ax.legend(fontsize=8)
    ax.set_title("sweep: filled = specs met, open = not met")
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ the report's figures
def _spring(sc) -> bool:
    return bool(getattr(sc, "spring_torque_start", 0.0) or getattr(sc, "spring_torque_end", 0.0))


def report_figures(rd):
    """The figures of a report, as ``(file name, caption, matplotlib Figure)``.

    ``rd`` is a :class:`hinfopt.report.ReportData`. The paper's problem
    (``index_table``) gets the paper's figure numbers in the captions; other
    problems get the figures that apply (SISO-only figures need a SISO plant,
    PID figures a PID run, the load and spring figures scenarios of that kind).
    For a 2-DOF design the robustness figures (Nyquist, sensitivities, loop shape) are
    those of its feedback part ``K_y``; the time-domain figures compare the 2-DOF, the
    1-DOF and the PID runs side by side, plus ``two_dof_step.png`` (step responses).
    Uses the Agg backend (no display needed).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .describing import saturation_df
    from .report import PAPER_PROBLEM

    p, d = rd.problem, rd.design
    paper = p.name == PAPER_PROBLEM
    G = control.ss(p.plant)
    siso = G.ninputs == 1 and G.noutputs == 1

    def cap(text, fig_no):
        return text + (f" (Choi & Kim 1996, Fig. {fig_no})" if paper and fig_no else "")

    def new(**kw):
        return plt.figure(**kw)

    out = []
    fig = new(figsize=(7, 6))
    bode({"G": G}, axes=fig.subplots(2, 1, sharex=True), title=cap("open-loop plant G", 4))
    fig.tight_layout()
    out.append(("plant_bode.png", cap("Bode plot of the plant G", 4), fig))

    fig = new(figsize=(7, 6.5))
    loop_shape(d, axes=fig.subplots(2, 1, sharex=True))
    fig.tight_layout()
    from .report import is_two_dof
    out.append(("loop_shape.png", "target loop, achieved loop G_s K_y,inf and K_y,inf of the 2-DOF feedback part"
                if is_two_dof(d) else cap("target loop, achieved loop and K_inf with the deviation band", 5), fig))

    from .report import PID_LABEL, feedback_part, is_two_dof
    K = feedback_part(d)                  # robustness figures: of K_y for a 2-DOF design
    main = rd.main_label
    if siso and not d.dt:
        fig = new(figsize=(6, 6))
        sat = p.actuator.saturation
        nyquist_df(G * K, lambda A: saturation_df(A, a=sat), amplitudes=np.geomspace(sat * 1.0001, sat * 1e4, 400),
                   ax=fig.subplots())
        loop = "G K_y" if is_two_dof(d) else "G K"
        fig.axes[0].set_title(cap(f"Nyquist of {loop} and -1/N(A) of the ±{sat:g} V saturation", 2))
        fig.tight_layout()
        out.append(("nyquist_df.png", cap(f"Nyquist plot of {loop} with -1/N(A) of the saturation", 2), fig))

    fig = new(figsize=(7, 4.5))
    from .report import loop_plant
    sensitivities(loop_plant(p, d), K, ax=fig.subplots())
    fig.tight_layout()
    out.append(("sensitivity.png", "sensitivity and complementary sensitivity (largest singular values)"
                + (" of the feedback part K_y" if is_two_dof(d) else ""), fig))

    runs = {k: v for k, v in rd.runs.items() if hasattr(v, "metrics")}     # not the failed runs
    labels = list(dict.fromkeys(lab for lab, _, _ in rd.runs))
    refs = p.references
    steps = [n for n, r in refs.items() if r.type == "step"]
    quintics = [n for n, r in refs.items() if r.type == "quintic"]
    base_sc = "nominal" if "nominal" in p.scenarios else next(iter(p.scenarios))
    if steps and (main, steps[0], base_sc) in runs:
        st = steps[0]
        base = runs[(main, st, base_sc)]
        plain = {s: runs[(main, st, s)] for s, sc in p.scenarios.items()
                 if s != base_sc and not _spring(sc) and (main, st, s) in runs}
        if plain:
            fig = new(figsize=(7, 6))
            error_differences(plain, base, axes=fig.subplots(2, 1, sharex=True),
                              title=cap(f"{main} step responses ({st})", 6))
            fig.tight_layout()
            out.append(("step_scenarios.png", cap("step responses per scenario and their error difference", 6),
                        fig))
        springs = {s: runs[(main, st, s)] for s, sc in p.scenarios.items()
                   if _spring(sc) and (main, st, s) in runs}
        if springs:
            fig = new(figsize=(7, 6))
            error_differences(springs, base, axes=fig.subplots(2, 1, sharex=True),
                              title=cap(f"{main} with spring disturbances", 11))
            fig.tight_layout()
            out.append(("spring_errors.png", cap("error differences caused by the spring disturbances", 11), fig))
        if siso and (PID_LABEL, st, base_sc) in runs:
            panels = {lab: runs[(lab, st, base_sc)] for lab in labels if (lab, st, base_sc) in runs}
            fig = new(figsize=(4.2 * (len(panels) + 1), 4))
            phase_plane_panels(panels, fig=fig)
            fig.suptitle(cap("phase plane of the step response", 7))
            fig.tight_layout()
            out.append(("phase_plane.png", cap(f"phase plane, {' vs '.join(panels)}, each panel scaled to its "
                                               "trace", 7), fig))
        fig = new(figsize=(7, 4.5))
        saturation_plot(base, p.actuator.saturation, ax=fig.subplots(),
                        title=cap(f"controller output, step ({st}), {base_sc}", 9))
        fig.tight_layout()
        out.append(("saturation.png", cap("controller output before and after saturation", 9), fig))
        if rd.one_dof is not None:
            res = {lab: runs[(lab, st, base_sc)] for lab in labels if (lab, st, base_sc) in runs}
            fig = new(figsize=(7, 6))
            axes = tracking(res, axes=fig.subplots(2, 1, sharex=True),
                            title=f"step reference {st!r}, {base_sc}: " + " vs ".join(res))
            settle = [r.metrics["settling_time"] for r in res.values() if math.isfinite(r.metrics["settling_time"])]
            if settle and 0 < 2 * max(settle) < base.t[-1]:          # zoom on the transients
                axes[0].set_xlim(0.0, 2 * max(settle))
            fig.tight_layout()
            out.append(("two_dof_step.png", f"step response and error, {' vs '.join(res)}", fig))
    if quintics:
        q = quintics[0]
        res = {lab: runs[(lab, q, base_sc)] for lab in labels if (lab, q, base_sc) in runs}
        if res:
            fig = new(figsize=(7, 6))
            tracking(res, axes=fig.subplots(2, 1, sharex=True), title=cap(f"tracking of the {q} reference", 8))
            fig.tight_layout()
            out.append(("tracking.png", cap("quintic-trajectory tracking", 8), fig))
    if rd.tradeoff:
        from .verification import plot_eps_tradeoff
        fig = plot_eps_tradeoff(rd.tradeoff, fig=new(figsize=(9, 6.5)))
        fig.axes[1].set_ylabel("closed-loop norm / γ (1)")
        for a in fig.axes[2:4]:
            a.set_xlabel("ε (1)")
        out.append(("eps_tradeoff.png", "the ε trade-off: fast poles, certified norm, loop-shape deterioration, "
                    "phase margin" + (" (Choi & Kim 1996, sec. 4)" if paper else ""), fig))
    return out
