r"""Compiled (numba) inner loops of the exact sampled-data simulator.

Not a public interface: :mod:`hinfopt.simulation` builds every array these
kernels read (one :class:`~hinfopt.mechanism.Mechanism`, its per-configuration
tables, the discrete controller) and documents the mathematics
(``docs/design.md``, "Friction and the servo model"). In short, with
``z = (x, v, 1, a_1..a_s)`` (state, held input, drift, Coulomb levels of the
sliding surfaces ``a_i = d_i F_{c,i}``), the mechanism outside the Stribeck
zones is ``ż = M_S z`` for the configuration ``S`` (the set of stuck surfaces),
so ``z(t) = e^{M_S t} z(0)``: tabulated at ``t = Ts`` and at a sub-step
``h_S`` with ``‖M_S‖ h_S ≤ 1/2``, and by its Taylor series inside a sub-step
(where the events are root-found on the polynomial). Inside a Stribeck zone
the nonlinear law is integrated by error-controlled Dormand-Prince 5(4) steps;
LuGre by ROS2.

Status codes returned by the kernels: 0 done; 1 too many friction events in
one sample interval (chattering: the model or its scaling is degenerate).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .friction import lugre_bristle_rate, stribeck_level

_level = nb.njit(cache=True, error_model="numpy", inline="always")(stribeck_level)
_bristle = nb.njit(cache=True, error_model="numpy", inline="always")(lugre_bristle_rate)

# Taylor terms inside a sub-step with ‖M‖ h <= 1/2: 0.5^17 / 17! < 1e-20.
_TAYLOR = 18
# Events and zone steps allowed in one sample interval before the run is refused (status 1).
MAX_EVENTS = 2000
# Control points per sub-step at which the event polynomials are sign-checked.
_PROBES = 8
# Tie rule of the stick/slip classification: an event function (or its rate) whose value is below
# TIE_RTOL times the sum of the magnitudes of its terms is zero to rounding (a dot product of n
# terms is exact to n·eps of that sum; 1e-12 leaves a margin of >1e3 for the state's own rounding).
TIE_RTOL = 1e-12

AW_NONE, AW_HANUS, AW_CLAMPING, AW_BACK = 0, 1, 2, 3


@nb.njit(cache=True, error_model="numpy", inline="always")
def _matvec_rows(Mat, z, out, nrows):
    ncol = z.shape[0]
    for i in range(nrows):
        acc = 0.0
        for j in range(ncol):
            acc += Mat[i, j] * z[j]
        out[i] = acc


@nb.njit(cache=True, error_model="numpy")
def _taylor(Mz, z, D, nrows):
    """``D[k] = M^k z / k!`` for k < _TAYLOR (only the first ``nrows`` rows of M are nonzero)."""
    nz = z.shape[0]
    for j in range(nz):
        D[0, j] = z[j]
    for k in range(1, _TAYLOR):
        for i in range(nz):
            if i < nrows:
                acc = 0.0
                for j in range(nz):
                    acc += Mz[i, j] * D[k - 1, j]
                D[k, i] = acc / k
            else:
                D[k, i] = 0.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _poly_coef(D, w, coef):
    for k in range(_TAYLOR):
        c = 0.0
        for j in range(w.shape[0]):
            c += w[j] * D[k, j]
        coef[k] = c


@nb.njit(cache=True, error_model="numpy", inline="always")
def _horner(coef, lev, tau):
    acc = 0.0
    for k in range(_TAYLOR - 1, -1, -1):
        acc = acc * tau + coef[k]
    return acc - lev


@nb.njit(cache=True, error_model="numpy", inline="always")
def _dhorner(coef, tau):
    acc = 0.0
    for k in range(_TAYLOR - 1, 0, -1):
        acc = acc * tau + k * coef[k]
    return acc


@nb.njit(cache=True, error_model="numpy")
def _root_poly(coef, lev, deriv, a, b, fa, fb):
    """Root in [a, b] of the polynomial (or its derivative when ``deriv``), sign(fa) != sign(fb).

    Illinois regula falsi with bisection safeguard; returns the end of the final bracket
    on the side of ``fb`` (so the event function has changed sign there).
    """
    side = 0
    for _ in range(200):
        if b - a <= 4e-16 * max(abs(a), abs(b)) + 1e-300:
            break
        c = (a * fb - b * fa) / (fb - fa)
        if not (a < c < b):
            c = 0.5 * (a + b)
        fc = _dhorner(coef, c) if deriv else _horner(coef, lev, c)
        if fc == 0.0:
            return c
        if (fc > 0.0) == (fa > 0.0):
            a, fa = c, fc
            if side == 1:
                fb *= 0.5
            side = 1
        else:
            b, fb = c, fc
            if side == -1:
                fa *= 0.5
            side = -1
    return b


@nb.njit(cache=True, error_model="numpy")
def _first_root(coef, lev, h):
    """First tau in (0, h] where ``g = poly - lev`` turns negative, or -1.0 (g(0) >= 0 assumed)."""
    dt = h / _PROBES
    ta = 0.0
    ga = _horner(coef, lev, 0.0)
    da = _dhorner(coef, 0.0)
    if ga < 0.0 or (ga == 0.0 and da < 0.0):
        return 0.0
    for j in range(1, _PROBES + 1):
        tb = h if j == _PROBES else j * dt
        gb = _horner(coef, lev, tb)
        db = _dhorner(coef, tb)
        if gb < 0.0:
            if ga <= 0.0:
                return ta
            return _root_poly(coef, lev, False, ta, tb, ga, gb)
        if da < 0.0 < db:  # a minimum inside: is it below zero?
            tm = _root_poly(coef, lev, True, ta, tb, da, db)
            gm = _horner(coef, lev, tm)
            if gm < 0.0:
                if ga <= 0.0:
                    return ta
                return _root_poly(coef, lev, False, ta, tm, ga, gm)
        ta, ga, da = tb, gb, db
    return -1.0


@nb.njit(cache=True, error_model="numpy")
def _tie(coef, lev, We, z, Mz, n):
    """The tie rule on one event polynomial ``g(τ) = coef(τ) − lev`` at the start of a sub-step.

    ``g(0) = W·z − L`` within rounding of zero (``|g(0)| <= TIE_RTOL (Σ|W_j z_j| + |L|)``) is
    exactly zero, and then so is a rate ``g'(0) = W·M z`` within rounding of zero (scale
    ``Σ_j |W_j| Σ_i |M_ji z_i|``): the sign of the first derivative that is not zero to
    rounding decides whether the event happens at τ = 0. This is the tie a breakaway makes
    when ``F_s = F_c``: the slip velocity starts at 0 with the rate ``c·b (|f| − F_c) = 0``
    and grows with the holding force's rate (``g'' > 0``); a rate of −1 ulp must not stop the
    surface at the instant it broke away (nor a holding force 1 ulp above ``F_s`` break a
    surface whose force is falling)."""
    g0 = coef[0] - lev
    s0 = abs(lev)
    for j in range(z.shape[0]):
        s0 += abs(We[j] * z[j])
    if abs(g0) > TIE_RTOL * s0:
        return
    coef[0] = lev
    s1 = 0.0
    for j in range(n):
        if We[j] != 0.0:
            acc = 0.0
            for i in range(z.shape[0]):
                acc += abs(Mz[j, i] * z[i])
            s1 += abs(We[j]) * acc
    if abs(coef[1]) <= TIE_RTOL * s1:
        coef[1] = 0.0


@nb.njit(cache=True, error_model="numpy")
def _events_of(cfg, mode, z, n, s, cv, Hz, Fs, zone, W, W2, L, G3, VR2, HR2):
    """Event functions ``g_e = W_e · z - L_e`` (g >= 0 while nothing happens), their second
    derivatives ``W2_e · z`` and third-derivative bounds ``G3_e ‖z‖``; returns their number.
    Sliding surface i: ``d_i v_i - zone_i`` (zone entry or stop); stuck surface j:
    ``F_s,j ∓ f_j`` (breakaway either way)."""
    ne = 0
    nz = z.shape[0]
    for i in range(s):
        if mode[i] != 0:
            for j in range(nz):
                W[ne, j] = 0.0
                W2[ne, j] = mode[i] * VR2[cfg, i, j]
            for j in range(n):
                W[ne, j] = mode[i] * cv[i, j]
            L[ne] = zone[i]
            G3[ne] = VR2[cfg, i, nz]
            ne += 1
        else:
            for sg in (-1.0, 1.0):
                for j in range(nz):
                    W[ne, j] = sg * Hz[cfg, i, j]
                    W2[ne, j] = sg * HR2[cfg, i, j]
                L[ne] = -Fs[i]
                G3[ne] = HR2[cfg, i, nz]
                ne += 1
    return ne


@nb.njit(cache=True, error_model="numpy", inline="always")
def _bound(W2e, G3e, za, zb, n, h, zn):
    """``h²/8 · max|g''|`` on a sub-step, from ``g''`` at both ends and the bound ``G3 ‖z‖`` of
    the third derivative (max|g''| <= max(|g''(0)|, |g''(h)|) + h/2 · max of the third)."""
    c0 = 0.0
    c1 = 0.0
    for j in range(za.shape[0]):
        c0 += W2e[j] * za[j]
        c1 += W2e[j] * (zb[j] if j < n else za[j])
    return 0.125 * h * h * (max(abs(c0), abs(c1)) + 0.5 * h * G3e * zn)


@nb.njit(cache=True, error_model="numpy")
def _certified(cfg, mode, za, zb, h, zn, n, s, cv, zone, Hz, Fs, VR2, HR2):
    """No event on a step of length ``h`` from ``za`` (state part ``zb`` at its end): every sliding
    surface stays outside its zone and every stuck one below its static level, by the curvature
    bound ``g >= min(g(0), g(h)) − h²/8 max|g''|`` (:func:`_bound`; ``zn >= ‖za‖∞``).

    A compiled call, not inlined into the sample loop of :func:`run_static`: inlined there, it
    made every moving sample of that loop about twice as slow (the 1000-run Monte Carlo of
    tests/benchmarks/bench_simulation.py 1.3x slower), the call costing less than what the
    inlined code does to the loop around it. The same operations: the same numbers."""
    nz = za.shape[0]
    for k in range(s):
        if mode[k] != 0:
            g0 = -zone[k]
            g1 = -zone[k]
            for j in range(n):
                g0 += mode[k] * cv[k, j] * za[j]
                g1 += mode[k] * cv[k, j] * zb[j]
            if min(g0, g1) <= _bound(VR2[cfg, k], VR2[cfg, k, nz], za, zb, n, h, zn):
                return False
        else:
            a0 = 0.0
            a1 = 0.0
            for j in range(nz):
                a0 += Hz[cfg, k, j] * za[j]
                a1 += Hz[cfg, k, j] * (zb[j] if j < n else za[j])
            if Fs[k] - max(abs(a0), abs(a1)) <= _bound(HR2[cfg, k], HR2[cfg, k, nz], za, zb, n, h, zn):
                return False
    return True


@nb.njit(cache=True, error_model="numpy")
def _linear_segment(cfg, mode, z, span, full, n, s, cv, Hz, Fs, zone, Mz, PhiT, Phih, hsub,
                    VR2, HR2, W, W2, L, G3, z1, zt, D, coef, out_z):
    """Advance ``z`` by ``span`` in configuration ``cfg`` (no Stribeck zone active) up to the
    first event. Returns (event index or -1, time advanced); the new state is in ``out_z``."""
    nz = z.shape[0]
    ne = _events_of(cfg, mode, z, n, s, cv, Hz, Fs, zone, W, W2, L, G3, VR2, HR2)
    znorm = 0.0
    for j in range(nz):
        znorm = max(znorm, abs(z[j]))
    if full:
        _matvec_rows(PhiT[cfg], z, z1, n)
        for j in range(n, nz):
            z1[j] = z[j]
        ok = True
        for e in range(ne):
            g0 = L[e] * 0.0
            g1 = 0.0
            for j in range(nz):
                g0 += W[e, j] * z[j]
                g1 += W[e, j] * z1[j]
            g0 -= L[e]
            g1 -= L[e]
            if min(g0, g1) <= _bound(W2[e], G3[e], z, z1, n, span, znorm):
                ok = False
                break
        if ok:
            for j in range(nz):
                out_z[j] = z1[j]
            return -1, span
    # march over sub-steps; certify each, Taylor-analyse the uncertified ones
    h0 = hsub[cfg]
    t = 0.0
    for j in range(nz):
        zt[j] = z[j]
    while t < span:
        h = min(h0, span - t)
        if h < h0:
            _taylor(Mz[cfg], zt, D, n)
            for j in range(nz):
                acc = 0.0
                for k in range(_TAYLOR - 1, -1, -1):
                    acc = acc * h + D[k, j]
                z1[j] = acc
        else:
            _matvec_rows(Phih[cfg], zt, z1, n)
            for j in range(n, nz):
                z1[j] = zt[j]
        zn = 0.0
        for j in range(nz):
            zn = max(zn, abs(zt[j]))
        certified = True
        for e in range(ne):
            g0 = 0.0
            g1 = 0.0
            for j in range(nz):
                g0 += W[e, j] * zt[j]
                g1 += W[e, j] * z1[j]
            g0 -= L[e]
            g1 -= L[e]
            if min(g0, g1) <= _bound(W2[e], G3[e], zt, z1, n, h, zn):
                certified = False
                break
        if not certified:
            if h == h0:
                _taylor(Mz[cfg], zt, D, n)
            best, which = -1.0, -1
            for e in range(ne):
                _poly_coef(D, W[e], coef)
                _tie(coef, L[e], W[e], zt, Mz[cfg], n)
                tau = _first_root(coef, L[e], h if best < 0 else best)
                if tau >= 0.0 and (best < 0 or tau < best):
                    best, which = tau, e
            if which >= 0:
                for j in range(nz):
                    acc = 0.0
                    for k in range(_TAYLOR - 1, -1, -1):
                        acc = acc * best + D[k, j]
                    out_z[j] = acc if j < n else zt[j]
                return which, t + best
        for j in range(nz):
            zt[j] = z1[j]
        t += h
    if full:
        _matvec_rows(PhiT[cfg], z, out_z, n)   # the one-step product: fewer roundings than the march
        for j in range(n, nz):
            out_z[j] = z[j]
    else:
        for j in range(nz):
            out_z[j] = zt[j]
    return -1, span


@nb.njit(cache=True, error_model="numpy", inline="always")
def _free_rate(mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, v, f):
    """``f = A x + B v + d − Σ_sliding b_k (mode_k g_k(c_k x) + b_v,k c_k x)``: the rate before the
    stuck surfaces' holding forces (full Stribeck law ``g_k`` on every sliding surface)."""
    for i in range(n):
        acc = dvec[i]
        for j in range(n):
            acc += A[i, j] * x[j]
        for j in range(m):
            acc += B[i, j] * v[j]
        f[i] = acc
    for k in range(s):
        if mode[k] != 0:
            vel = 0.0
            for j in range(n):
                vel += cv[k, j] * x[j]
            fr = mode[k] * _level(vel, Fc[k], Fc[k] + dF[k], vs[k]) + visc[k] * vel
            for i in range(n):
                f[i] -= bv[k, i] * fr


@nb.njit(cache=True, error_model="numpy", inline="always")
def _free_scale(mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, v, fa):
    """``fa_i``: the sum of the magnitudes of the terms of the free rate ``f_i`` of
    :func:`_free_rate` (the rounding scale of ``f`` for the tie rule, :data:`TIE_RTOL`)."""
    for i in range(n):
        acc = abs(dvec[i])
        for j in range(n):
            acc += abs(A[i, j] * x[j])
        for j in range(m):
            acc += abs(B[i, j] * v[j])
        fa[i] = acc
    for k in range(s):
        if mode[k] != 0:
            vel = 0.0
            for j in range(n):
                vel += cv[k, j] * x[j]
            fr = abs(_level(vel, Fc[k], Fc[k] + dF[k], vs[k])) + abs(visc[k] * vel)
            for i in range(n):
                fa[i] += abs(bv[k, i]) * fr


@nb.njit(cache=True, error_model="numpy", inline="always")
def _rhs(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, xd):
    """Nonlinear right-hand side with the full Stribeck law on every sliding surface,
    constrained to ``v_j = 0`` on the stuck ones (projector ``Pp``)."""
    _free_rate(mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, v, f)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += Pp[cfg, i, j] * f[j]
        xd[i] = acc


@nb.njit(cache=True, error_model="numpy", inline="always")
def _holding(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, v, f, hold):
    """Holding forces of the stuck surfaces (the multipliers keeping ``c_j · ẋ = 0``)."""
    _free_rate(mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, v, f)
    for k in range(s):
        acc = 0.0
        if mode[k] == 0:
            for j in range(n):
                acc += Hp[cfg, k, j] * f[j]
        hold[k] = acc


# Dormand & Prince (1980) RK5(4)7M: nodes, stages, 5th-order weights and the error weights (b - b*).
_DP_A = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  [1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0],
                  [3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0],
                  [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0],
                  [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0],
                  [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0],
                  [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84]])
_DP_E = np.array([71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40])
# Error control of the zone steps: |err_i| <= ZONE_ATOL + ZONE_RTOL |x_i| (state units).
ZONE_RTOL = 1e-8
ZONE_ATOL = 1e-12


@nb.njit(cache=True, error_model="numpy")
def _dp5(cfg, mode, x, h, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K, xs, out):
    """One Dormand-Prince 5(4) step of the nonlinear sliding law; returns the scaled error norm."""
    _rhs(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K[0])
    for st in range(1, 7):
        for i in range(n):
            acc = x[i]
            for j in range(st):
                acc += h * _DP_A[st, j] * K[j, i]
            xs[i] = acc
        if st == 6:
            for i in range(n):
                out[i] = xs[i]
        _rhs(cfg, mode, xs, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K[st])
    err = 0.0
    for i in range(n):
        e = 0.0
        for j in range(7):
            e += _DP_E[j] * K[j, i]
        sc = ZONE_ATOL + ZONE_RTOL * max(abs(x[i]), abs(out[i]))
        err = max(err, abs(h * e) / sc)
    return err


@nb.njit(cache=True, error_model="numpy", inline="always")
def _zone_events(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, v, f, hold, gout):
    """Event functions of a zone step (>= 0 while nothing happens): sliding ``d_i v_i``,
    stuck ``F_s - |f_j|``."""
    _holding(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, v, f, hold)
    for k in range(s):
        if mode[k] != 0:
            vel = 0.0
            for j in range(n):
                vel += cv[k, j] * x[j]
            gout[k] = mode[k] * vel
        else:
            gout[k] = Fs[k] - abs(hold[k])


@nb.njit(cache=True, error_model="numpy", inline="always")
def _cfg_of(mode, s):
    c = 0
    for k in range(s):
        if mode[k] == 0:
            c |= 1 << k
    return c


@nb.njit(cache=True, error_model="numpy", inline="always")
def _project_stuck(x, k, n, cv, bv):
    """Set ``v_k = c_k · x`` to exactly 0 by moving ``x`` along ``b_k`` (a rounding-level step)."""
    vel = 0.0
    cb = 0.0
    for j in range(n):
        vel += cv[k, j] * x[j]
        cb += cv[k, j] * bv[k, j]
    for j in range(n):
        x[j] -= bv[k, j] * vel / cb


@nb.njit(cache=True, error_model="numpy")
def _resolve(mode, inzone, forced, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, zone, f, hold,
             fsc):
    """Karnopp's stick test on the stuck set: while some stuck surface needs more than its
    static level (or is ``forced``), the one with the largest excess breaks away in the
    direction of its holding force. Returns the number of breakaways.

    Tie rule: an excess ``|f_j| − F_s,j`` within rounding of zero (below :data:`TIE_RTOL`
    times ``F_s,j + Σ_i |H_ji| fsc_i``, the magnitudes of its terms) is no excess: the surface
    stays stuck, and the event test of the stuck configuration at τ = 0 (:func:`_tie`)
    decides by the rate of the holding force whether it breaks away at once (``forced``).
    A breakaway is so never decided on the sign of a rounding error, which the following
    segment's own rounding could undo (stop, stick, break away, ... at one instant)."""
    nbk = 0
    for _ in range(s + 1):
        cfg = _cfg_of(mode, s)
        if cfg == 0:
            break
        _holding(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, v, f, hold)
        _free_scale(mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, v, fsc)
        worst, which = 0.0, -1
        for k in range(s):
            if mode[k] == 0:
                ex = abs(hold[k]) - Fs[k]
                if k == forced:
                    ex = max(ex, 0.0) + 1e300
                else:
                    sc = Fs[k]
                    for j in range(n):
                        sc += abs(Hp[cfg, k, j]) * fsc[j]
                    if ex <= TIE_RTOL * sc:
                        ex = 0.0
                if ex > worst:
                    worst, which = ex, k
        if which < 0:
            break
        mode[which] = 1 if hold[which] > 0 else -1
        if hold[which] == 0.0:
            mode[which] = 0
            break
        inzone[which] = zone[which] > 0.0
        forced = -1
        nbk += 1
    return nbk


@nb.njit(cache=True, error_model="numpy")
def advance(x, mode, inzone, v, span, Ts, n, m, s, A, B, dvec, bv, cv, Fc, Fs, dF, vs, visc, zone, zsteps,
            Mz, PhiT, Phih, hsub, Pp, Hp, Hz, VR2, HR2, frozen, work):
    """Advance the mechanism by ``span`` (<= ``Ts``, the tables' step) with the held input ``v``,
    resolving every friction event.

    Returns (breakaways, status)."""
    nz = n + m + 1 + s
    z, z1, zt, zo = work[0, :nz], work[1, :nz], work[2, :nz], work[3, :nz]
    W = work[4:4 + 2 * s + 1, :nz]
    W2 = work[4 + 2 * s + 1:4 + 4 * s + 2, :nz]
    L, G3 = work[4 + 4 * s + 2], work[4 + 4 * s + 3]
    base = 4 + 4 * s + 4
    D = work[base:base + _TAYLOR, :nz]
    coef = work[base + _TAYLOR, :_TAYLOR]
    o = base + _TAYLOR + 1
    f, hold, k1, fsc = work[o, :n], work[o + 1, :s], work[o + 2, :n], work[o + 3, :n]
    xs, x1, gA, gB, xm, gM = work[o + 6, :n], work[o + 7, :n], work[o + 8, :s], work[o + 9, :s], work[o + 10, :n], \
        work[o + 11, :s]
    K = work[o + 12:o + 19, :n]
    hz = work[o + 19]
    if hz[0] <= 0.0:
        hz[0] = Ts
    nbk = _resolve(mode, inzone, -1, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, zone, f, hold, fsc)
    t = 0.0
    count = 0
    while t < span:
        count += 1
        if count > MAX_EVENTS:
            return nbk, 1
        cfg = _cfg_of(mode, s)
        anyzone = False
        for k in range(s):
            if mode[k] != 0 and inzone[k]:
                anyzone = True
        if not anyzone:
            if frozen[cfg]:
                break   # nothing moves: the stick test at the start decided the interval
            for j in range(n):
                z[j] = x[j]
            for j in range(m):
                z[n + j] = v[j]
            z[n + m] = 1.0
            for k in range(s):
                z[n + m + 1 + k] = mode[k] * Fc[k]
            ev, dt = _linear_segment(cfg, mode, z, span - t, t == 0.0 and span == Ts, n, s, cv, Hz, Fs, zone, Mz, PhiT, Phih,
                                     hsub, VR2, HR2, W, W2, L, G3, z1, zt, D, coef, zo)
            for j in range(n):
                x[j] = zo[j]
            t = span if ev < 0 else t + dt
            if ev < 0:
                break
            # which surface did the event belong to (the order of _events_of)
            e = 0
            for k in range(s):
                width = 1 if mode[k] != 0 else 2
                if ev < e + width:
                    break
                e += width
            if mode[k] != 0:
                if zone[k] > 0.0:
                    inzone[k] = True
                else:
                    _project_stuck(x, k, n, cv, bv)
                    mode[k] = 0
                    nbk += _resolve(mode, inzone, -1, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp,
                                    Fs, zone, f, hold, fsc)
            else:
                nbk += _resolve(mode, inzone, k, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp,
                                Fs, zone, f, hold, fsc)
            continue
        # Stribeck zone active: one error-controlled Dormand-Prince step, also limited to a fraction
        # 1/zsteps of the zone per step (so that a fast pass through the zone is resolved)
        _rhs(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, k1)
        h = min(span - t, hz[0])
        for k in range(s):
            if mode[k] != 0 and inzone[k]:
                acc = 0.0
                for j in range(n):
                    acc += cv[k, j] * k1[j]
                if acc != 0.0:
                    h = min(h, zone[k] / (zsteps * abs(acc)))
        _zone_events(cfg, mode, x, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, v, f, hold, gA)
        for _ in range(200):
            err = _dp5(cfg, mode, x, h, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K, xs, x1)
            if err <= 1.0:
                break
            h *= max(0.2, 0.9 * err ** -0.2)
            count += 1
        hz[0] = min(Ts, h * (5.0 if err == 0.0 else min(5.0, 0.9 * err ** -0.2)))
        _zone_events(cfg, mode, x1, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, v, f, hold, gB)
        which, best = -1, h
        for k in range(s):
            if gB[k] < 0.0:
                # root of g_k(one step of length tau) on (0, h]: Illinois on the step length
                a, b, fa, fb = 0.0, h, gA[k], gB[k]
                if fa < 0.0:
                    fa = 0.0
                side = 0
                for _ in range(100):
                    if b - a <= 4e-16 * b:
                        break
                    c = (a * fb - b * fa) / (fb - fa) if fa != fb else 0.5 * (a + b)
                    if not (a < c < b):
                        c = 0.5 * (a + b)
                    _dp5(cfg, mode, x, c, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K, xs, xm)
                    _zone_events(cfg, mode, xm, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp, Fs, v, f,
                                 hold, gM)
                    fc = gM[k]
                    if fc >= 0.0:
                        a, fa = c, fc
                        if side == 1:
                            fb *= 0.5
                        side = 1
                    else:
                        b, fb = c, fc
                        if side == -1:
                            fa *= 0.5
                        side = -1
                if which < 0 or b < best:
                    which, best = k, b
        if which < 0:
            for j in range(n):
                x[j] = x1[j]
            t += h
        else:
            _dp5(cfg, mode, x, best, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Pp, v, f, K, xs, xm)
            for j in range(n):
                x[j] = xm[j]
            t += best
            if mode[which] != 0:
                _project_stuck(x, which, n, cv, bv)
                mode[which] = 0
                inzone[which] = False
                nbk += _resolve(mode, inzone, -1, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp,
                                Fs, zone, f, hold, fsc)
            else:
                nbk += _resolve(mode, inzone, which, x, v, n, m, s, A, B, dvec, bv, cv, Fc, dF, vs, visc, Hp,
                                Fs, zone, f, hold, fsc)
        # zone bookkeeping: a sliding surface is in its zone while |v| < zone
        for k in range(s):
            if mode[k] != 0 and zone[k] > 0.0:
                vel = 0.0
                for j in range(n):
                    vel += cv[k, j] * x[j]
                inzone[k] = mode[k] * vel < zone[k]
    return nbk, 0


@nb.njit(cache=True, error_model="numpy", inline="always")
def _sample(kk, x, n, r, Cy, Dy, q, Er, Ey, uff, Ck, Dk, xk, umax, delay, yk, w, u, us, v, uprev,
            X_out, y_out, u_out, ua_out):
    """Sample ``kk``: record the state, measure ``y = q·round((C x + D v)/q)``, form the controller
    input ``w = E_r r + E_y y`` (1-DOF ``E_r = I, E_y = −I``: ``w = r − y``; 2-DOF ``w = [r; y]``),
    the output ``u = C_k x_k + D_k w + u_ff``, its saturation and the held input ``v`` (the saturated
    ``u``, or the previous one with a computation delay); the one definition for every kernel."""
    p = yk.shape[0]
    nw = w.shape[0]
    m = u.shape[0]
    nk = xk.shape[0]
    for j in range(n):
        X_out[kk, j] = x[j]
    for i in range(p):
        acc = 0.0
        for j in range(n):
            acc += Cy[i, j] * x[j]
        for j in range(m):
            acc += Dy[i, j] * v[j]
        if q[i] > 0.0:
            acc = q[i] * math.floor(acc / q[i] + 0.5)
        y_out[kk, i] = acc
        yk[i] = acc
    for i in range(nw):
        acc = 0.0
        for j in range(p):
            acc += Er[i, j] * r[kk, j]
        for j in range(p):
            acc += Ey[i, j] * yk[j]
        w[i] = acc
    for i in range(m):
        acc = 0.0
        for j in range(nk):
            acc += Ck[i, j] * xk[j]
        for j in range(nw):
            acc += Dk[i, j] * w[j]
        acc += uff[kk, i]
        u[i] = acc
        us[i] = min(max(acc, -umax[i]), umax[i])
        if delay:
            v[i] = uprev[i]
            uprev[i] = us[i]
        else:
            v[i] = us[i]
        u_out[kk, i] = acc
        ua_out[kk, i] = v[i]


@nb.njit(cache=True, error_model="numpy")
def run_static(r, uff, Ts, delay, Cy, Dy, q, umax, A, B, dvec, bv, cv, Fc, Fs, dF, vs, visc, zone, zsteps,
               Mz, PhiT, Phih, hsub, Pp, Hp, Hz, VR2, HR2, frozen,
               Er, Ey, Ak, Bk, Ck, Dk, Bs, Hy, aw, integ, awg, X_out, y_out, u_out, ua_out, ev_out):
    """One run of the sampled-data loop (static friction laws). Fills the output arrays;
    returns (status, sample index where it stopped)."""
    N, p = r.shape
    n, m = B.shape
    s = cv.shape[0]
    nk = Ak.shape[0]
    nz = n + m + 1 + s
    work = np.zeros((4 + 4 * s + 4 + _TAYLOR + 1 + 20, max(nz, _TAYLOR) + 1))
    x = np.zeros(n)
    mode = np.zeros(s, dtype=np.int64)
    inzone = np.zeros(s, dtype=np.bool_)
    xk = np.zeros(nk)
    xk1 = np.zeros(nk)
    yk = np.zeros(p)
    w = np.zeros(Er.shape[0])
    u = np.zeros(m)
    us = np.zeros(m)
    v = np.zeros(m)
    uprev = np.zeros(m)
    z = np.zeros(nz)
    z1 = np.zeros(n)
    zT = np.zeros(n)
    zs = np.zeros(nz)
    hz0 = np.zeros(s)
    for kk in range(N):
        _sample(kk, x, n, r, Cy, Dy, q, Er, Ey, uff, Ck, Dk, xk, umax, delay, yk, w, u, us, v, uprev,
                X_out, y_out, u_out, ua_out)
        _controller_update(Ak, Bk, Bs, Hy, aw, integ, awg, xk, xk1, w, yk, u, us, uff, kk)
        if kk == N - 1:
            break
        # fast path (most samples): no zone active, no breakaway at the start, and either nothing
        # moves or the whole interval is certified event-free; else the full event code
        cfg = 0
        fast = True
        for k in range(s):
            if mode[k] == 0:
                cfg |= 1 << k
            elif inzone[k]:
                fast = False
        if fast:
            for j in range(n):
                z[j] = x[j]
            for j in range(m):
                z[n + j] = v[j]
            z[n + m] = 1.0
            znorm = 1.0
            for j in range(n + m):
                znorm = max(znorm, abs(z[j]))
            for k in range(s):
                z[n + m + 1 + k] = mode[k] * Fc[k]
                znorm = max(znorm, Fc[k])
            for k in range(s):
                if mode[k] == 0:
                    acc = 0.0
                    for j in range(nz):
                        acc += Hz[cfg, k, j] * z[j]
                    hz0[k] = acc
                    if abs(acc) > Fs[k]:
                        fast = False
        if fast and not frozen[cfg]:
            # the one-step product; certified event-free on the whole interval at once (bound
            # Ts²/8 max|g''|), else on each exact sub-step h (bound h²/8 max|g''|)
            zn = 1.0
            for j in range(nz):
                zn = max(zn, abs(z[j]))
            for i in range(n):
                acc = 0.0
                for j in range(nz):
                    acc += PhiT[cfg, i, j] * z[j]
                zT[i] = acc
            if not _certified(cfg, mode, z, zT, Ts, zn, n, s, cv, zone, Hz, Fs, VR2, HR2):
                h = hsub[cfg]
                nsub = int(round(Ts / h))
                for j in range(nz):
                    zs[j] = z[j]
                for sub in range(nsub):
                    zn = 1.0
                    for j in range(nz):
                        zn = max(zn, abs(zs[j]))
                    for i in range(n):
                        acc = 0.0
                        for j in range(nz):
                            acc += Phih[cfg, i, j] * zs[j]
                        z1[i] = acc
                    if not _certified(cfg, mode, zs, z1, h, zn, n, s, cv, zone, Hz, Fs, VR2, HR2):
                        fast = False
                        break
                    for i in range(n):
                        zs[i] = z1[i]
            if fast:
                for i in range(n):
                    x[i] = zT[i]
        if fast:
            ev_out[kk] = 0
            continue
        nbk, status = advance(x, mode, inzone, v, Ts, Ts, n, m, s, A, B, dvec, bv, cv, Fc, Fs, dF, vs, visc, zone,
                              zsteps, Mz, PhiT, Phih, hsub, Pp, Hp, Hz, VR2, HR2, frozen, work)
        ev_out[kk] = nbk
        if status != 0:
            return status, kk
    return 0, N


@nb.njit(cache=True, error_model="numpy")
def run_static_many(r, uff, Ts, delay, Cy, Dy, q, umax, A, B, dvec, bv, cv, FcR, FsR, dFR, vs, visc, zoneR, zsteps,
                    Mz, PhiT, Phih, hsub, Pp, Hp, Hz, VR2, HR2, frozen,
                    Er, Ey, Ak, Bk, Ck, Dk, Bs, Hy, aw, integ, awg, theta_out, u_out, ev_out, status_out):
    """Many runs of :func:`run_static` in one compiled call (Monte Carlo: no Python per run).

    Run ``i`` has the friction levels ``FcR[i], FsR[i], dFR[i]`` and zones ``zoneR[i]`` (one row
    per surface); everything else is shared. Fills ``theta_out[i]`` (N, p) with the true outputs
    ``C x_k + D v_{k-1}``, ``u_out[i]`` (N, m), ``ev_out[i]`` (N,) and ``status_out[i]`` =
    (status, sample index) as :func:`run_static` returns them, or (2, first sample index) when the
    state became non-finite. Stops after the first run that does not end with status 0."""
    N, p = r.shape
    n, m = B.shape
    X = np.empty((N, n))
    Y = np.empty((N, p))
    UA = np.empty((N, m))
    for i in range(FcR.shape[0]):
        st, at = run_static(r, uff, Ts, delay, Cy, Dy, q, umax, A, B, dvec, bv, cv, FcR[i], FsR[i], dFR[i], vs,
                            visc, zoneR[i], zsteps, Mz, PhiT, Phih, hsub, Pp, Hp, Hz, VR2, HR2, frozen,
                            Er, Ey, Ak, Bk, Ck, Dk, Bs, Hy, aw, integ, awg, X, Y, u_out[i], UA, ev_out[i])
        status_out[i, 0] = st
        status_out[i, 1] = at
        for k in range(N):   # one pass: the first non-finite sample, and the true outputs
            if st == 0:
                for j in range(n):
                    if not math.isfinite(X[k, j]):
                        st = 2
                        status_out[i, 0] = 2
                        status_out[i, 1] = k
                        break
            for a in range(p):
                acc = 0.0
                for j in range(n):
                    acc += Cy[a, j] * X[k, j]
                if k > 0:
                    for j in range(m):
                        acc += Dy[a, j] * UA[k - 1, j]
                theta_out[i, k, a] = acc
        if st != 0:
            break


@nb.njit(cache=True, error_model="numpy", inline="always")
def _controller_update(Ak, Bk, Bs, Hy, aw, integ, awg, xk, xk1, w, yk, u, us, uff, kk):
    """The one definition of the controller update with its anti-windup (see hinfopt.simulation).

    ``x⁺ = A x + B w + B_s (sat(u) − u_ff) + H_y y`` covers both linear forms: no anti-windup
    (``B_s = 0, H_y = 0``) and Hanus' realizable reference (``A = A_h``, ``B = 0``, ``B_s = B_h``,
    ``H_y``; the caller builds them). PID integrators (``aw``): 2 clamping (integrator
    ``integ[i]`` of output i held while ``u_i`` saturates and ``w_i`` drives it further);
    3 back-calculation (``I += awg_i (sat(u_i) − u_i)``). One branch-free loop: a runtime
    branch around the products here costs the compiled loop several times its arithmetic."""
    nk = xk.shape[0]
    m = u.shape[0]
    nw = w.shape[0]
    p = yk.shape[0]
    for i in range(nk):
        acc = 0.0
        for j in range(nk):
            acc += Ak[i, j] * xk[j]
        for j in range(nw):
            acc += Bk[i, j] * w[j]
        for j in range(m):
            acc += Bs[i, j] * (us[j] - uff[kk, j])
        for j in range(p):
            acc += Hy[i, j] * yk[j]
        xk1[i] = acc
    if aw >= AW_CLAMPING:
        for i in range(m):
            if aw == AW_CLAMPING:
                if us[i] != u[i] and (w[i] > 0) == (u[i] > 0):
                    xk1[integ[i]] = xk[integ[i]]
            else:
                xk1[integ[i]] += awg[i] * (us[i] - u[i])
    for i in range(nk):
        xk[i] = xk1[i]


@nb.njit(cache=True, error_model="numpy")
def _lugre_rhs(X, v, n, m, s, A, B, dvec, bv, cv, Fc, Fs, vs, visc, sig0, sig1, F, J):
    """Right-hand side and Jacobian of ``(x, z_1..z_s)`` with LuGre friction on every surface
    (Canudas de Wit et al. 1995, eq. (2)-(5))."""
    nX = n + s
    for i in range(nX):
        for j in range(nX):
            J[i, j] = 0.0
    for i in range(n):
        acc = dvec[i]
        for j in range(n):
            acc += A[i, j] * X[j]
            J[i, j] = A[i, j]
        for j in range(m):
            acc += B[i, j] * v[j]
        F[i] = acc
    for k in range(s):
        vel = 0.0
        for j in range(n):
            vel += cv[k, j] * X[j]
        zb = X[n + k]
        ex = math.exp(-(vel / vs[k]) * (vel / vs[k]))
        g = _level(vel, Fc[k], Fs[k], vs[k])
        zd = _bristle(vel, zb, g, sig0[k])
        fr = sig0[k] * zb + sig1[k] * zd + visc[k] * vel
        dg = -2.0 * vel / (vs[k] * vs[k]) * (Fs[k] - Fc[k]) * ex
        sg = 1.0 if vel > 0 else (-1.0 if vel < 0 else 0.0)
        dzd_dv = 1.0 - sig0[k] * zb * (sg * g - abs(vel) * dg) / (g * g)
        dzd_dz = -sig0[k] * abs(vel) / g
        df_dv = sig1[k] * dzd_dv + visc[k]
        df_dz = sig0[k] + sig1[k] * dzd_dz
        F[n + k] = zd
        for i in range(n):
            F[i] -= bv[k, i] * fr
            for j in range(n):
                J[i, j] -= bv[k, i] * df_dv * cv[k, j]
            J[i, n + k] -= bv[k, i] * df_dz
        for j in range(n):
            J[n + k, j] = dzd_dv * cv[k, j]
        J[n + k, n + k] = dzd_dz


@nb.njit(cache=True, error_model="numpy")
def run_lugre(r, uff, Ts, delay, substeps, Cy, Dy, q, umax, A, B, dvec, bv, cv, Fc, Fs, vs, visc, sig0, sig1,
              Er, Ey, Ak, Bk, Ck, Dk, Bs, Hy, aw, integ, awg, X_out, y_out, u_out, ua_out, ev_out):
    """One run with LuGre friction: ROS2 (Verwer et al., SIAM J. Sci. Comput. 20, 1999; two stages,
    order 2, L-stable) with ``substeps`` steps per sample on ``(x, z)``."""
    N, p = r.shape
    n, m = B.shape
    s = cv.shape[0]
    nk = Ak.shape[0]
    nX = n + s
    gam = 1.0 + 1.0 / math.sqrt(2.0)
    X = np.zeros(nX)
    X2 = np.zeros(nX)
    F = np.zeros(nX)
    F2 = np.zeros(nX)
    J = np.zeros((nX, nX))
    J2 = np.zeros((nX, nX))
    Wm = np.zeros((nX, nX))
    xk = np.zeros(nk)
    xk1 = np.zeros(nk)
    yk = np.zeros(p)
    w = np.zeros(Er.shape[0])
    u = np.zeros(m)
    us = np.zeros(m)
    v = np.zeros(m)
    uprev = np.zeros(m)
    hs = Ts / substeps
    for kk in range(N):
        _sample(kk, X, n, r, Cy, Dy, q, Er, Ey, uff, Ck, Dk, xk, umax, delay, yk, w, u, us, v, uprev,
                X_out, y_out, u_out, ua_out)
        _controller_update(Ak, Bk, Bs, Hy, aw, integ, awg, xk, xk1, w, yk, u, us, uff, kk)
        if kk == N - 1:
            break
        for _ in range(substeps):
            _lugre_rhs(X, v, n, m, s, A, B, dvec, bv, cv, Fc, Fs, vs, visc, sig0, sig1, F, J)
            for i in range(nX):
                for j in range(nX):
                    Wm[i, j] = (1.0 if i == j else 0.0) - gam * hs * J[i, j]
            k1 = np.linalg.solve(Wm, F)
            for i in range(nX):
                X2[i] = X[i] + hs * k1[i]
            _lugre_rhs(X2, v, n, m, s, A, B, dvec, bv, cv, Fc, Fs, vs, visc, sig0, sig1, F2, J2)
            for i in range(nX):
                F2[i] -= 2.0 * k1[i]
            k2 = np.linalg.solve(Wm, F2)
            for i in range(nX):
                X[i] += hs * (1.5 * k1[i] + 0.5 * k2[i])
        ev_out[kk] = 0
    return 0, N
