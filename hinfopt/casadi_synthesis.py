r"""Differentiable McFarlane–Glover synthesis in CasADi.

The chain ``θ = (kp, ωz, ...) → Gs(θ) → (X, Z) → γ_min → K_∞(ε) → K = W1 K_∞
→ Tustin K_d`` is built as one CasADi graph so that IPOPT gets exact first
derivatives of every quantity that the tuner constrains (γ_min, the
controller's poles and difference-equation coefficients, its DC gain).

How each step is made differentiable (and accurate)
---------------------------------------------------
1. **Shaped plant** ``Gs = W2 G W1`` from the weight classes
   (:meth:`hinfopt.weights.LeadWeight.shape_ca`), a symbolic realization: ``W1``
   by its ``shape_ca``, a proper output weight ``W2`` by its ``shape_out_ca``
   (and ``K = W1 K_∞ W2`` by ``controller_out_ca`` then ``controller_ca``).
2. **Balancing**. At every evaluation point a numeric callback solves the two
   NCF Riccati equations with the core solver (:func:`hinfopt.coprime.ncf_riccati`
   on the :func:`hinfopt.systems.balance`-scaled realization) and returns the
   *balancing transform* ``T`` for which ``TᵀXT = T⁻¹ZT⁻ᵀ = Σ`` (diagonal,
   descending). ``T`` enters the graph through a callback whose Jacobian is
   declared zero: held constant under differentiation, which is exact, because for any fixed
   ``T`` the realization ``(T⁻¹AT, T⁻¹B, CT)`` is a realization of ``Gs(θ)``
   for every θ, and everything downstream is realization invariant.
   On the paper's plant the raw X spans 1e2–1e6 and Z 1e-7–1e-3 (CᵀC ~ 1e8);
   in balanced coordinates both are ``Σ ≈ diag(0.986, 0.0071)``.
3. **Riccati equations as implicit functions**: ``casadi.rootfinder``
   (Newton) on the balanced residuals divided by ``ω0 = ‖A_b‖_F`` (time
   scaling: the residuals then are O(Σ), so a tight absolute tolerance of
   ``1e-14`` is meaningful), started from ``Σ``. Derivatives follow from
   the implicit function theorem inside CasADi.
4. ``γ_min = sqrt(1 + λmax(X_b Z_b))`` (Choi & Kim (1996) eq. (10)); ``λmax`` is
   :func:`spectral_radius` of ``X_b Z_b`` (its eigenvalues are real and ≥ 0): the
   Rayleigh quotient ``lᵀ X_b Z_b v / lᵀv`` with the left/right eigenvectors of the
   current point held constant, which by the Hellmann–Feynman formula
   ``dλ = lᵀ dM v / lᵀv`` has the exact first derivative (second derivatives are
   not exact: use a quasi-Newton Hessian, as :func:`hinfopt.tuning.tune` does).
   This holds in any coordinates; at the balancing point ``X_b Z_b = Σ²`` is
   diagonal, but the Riccati solutions move away from it with θ, and for MIMO
   plants the largest entry need not be the first.
5. **Central controller** (``docs/design.md``, "Synthesis formulas"; positive feedback), ``γ = 1/ε``,
   ``L = (1 − γ²)I + XZ``:
   ``A_K = A + BF + γ² L⁻ᵀ Z Cᵀ (C + DF)``, ``B_K = γ² L⁻ᵀ Z Cᵀ``,
   ``C_K = BᵀX``, ``D_K = −Dᵀ`` (Choi & Kim (1996) eq. (11), corrected);
   the sign flip to negative feedback happens here, once: ``K_∞ = (A_K, B_K,
   −C_K, −D_K)``, and ``K = W1 K_∞`` (the weight class again).
6. **Tustin** at Ts (``s = (2/Ts)(z − 1)/(z + 1)``, no prewarp), the
   difference equation ``(b, a)`` by Faddeev–LeVerrier (``a[0] = 1``, same
   convention as :func:`hinfopt.difference_equation`).
7. **Poles and spectral radii** (fastest controller pole, stability of the
   sampled loop): ``ρ(M)`` from the 2×2 restriction ``R = (WᵀV)⁻¹WᵀMV`` of
   ``M`` to the invariant subspace of its largest-modulus eigenvalue(s); the
   subspaces ``V, W`` come from a numeric eigen-decomposition held constant
   the same way (first-order exact by the same argument as in 4).

Sign convention: every controller returned is for **negative feedback**,
``u = −K y = K e`` (see :mod:`hinfopt.synthesis`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import control
import numpy as np
import scipy.linalg as sla

from .coprime import ncf_riccati
from .systems import balance

__all__ = ["CasadiSynthesis", "casadi_synthesis", "spectral_radius", "tustin", "difference_coefficients"]

_NEWTON_OPTS = {"abstol": 1e-14, "abstolStep": 1e-16, "max_iter": 50, "error_on_fail": False}


class _NumericCallback(ca.Callback):
    """A numpy function of dense matrices wrapped as a CasADi function.

    Its Jacobian is declared structurally zero, so its output is held constant
    under differentiation: it only supplies quantities whose derivative does
    not matter (a balancing transform, eigenvectors, a root that a Newton step
    refines). (``casadi.stop_diff`` would do the same but wraps the whole
    upstream graph into a new function that is re-evaluated at every use.)
    """

    def __init__(self, name: str, fun: Callable[..., np.ndarray], shapes_in: list[tuple[int, int]],
                 n_out: int):
        ca.Callback.__init__(self)
        self._fun = fun
        self._shapes_in = shapes_in
        self._n_out = n_out
        self.construct(name, {})

    def get_n_in(self):
        return len(self._shapes_in)

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(*self._shapes_in[i])

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(self._n_out, 1)

    def eval(self, arg):
        out = np.asarray(self._fun(*[np.asarray(a, float) for a in arg]), float).reshape(-1)
        return [ca.DM(out)]

    def has_jacobian(self):
        return True

    def get_jacobian(self, name, inames, onames, opts):
        ins = [ca.MX.sym(inames[i], *self._shapes_in[i]) for i in range(len(self._shapes_in))]
        ins.append(ca.MX.sym(inames[-1], self._n_out, 1))
        outs = [ca.MX(ca.Sparsity(self._n_out, r * c)) for r, c in self._shapes_in]
        return ca.Function(name, ins, outs, inames, onames, opts)


# --------------------------------------------------------------------------- balancing guess

def _ncf_balancing(A, B, C, D) -> np.ndarray:
    """Numeric NCF solution → packed ``[vec T, vec T⁻¹, σ, ω0]`` (column-major vec)."""
    n = A.shape[0]
    Ab, Bb, Cb, t = balance(A, B, C)
    sol = ncf_riccati(Ab, Bb, Cb, D)
    X, Z = sol.X, sol.Z            # in the gebal coordinates; x = diag(t) x_gebal
    Rz = np.linalg.cholesky(Z)
    s2, U = np.linalg.eigh(Rz.T @ X @ Rz)
    order = np.argsort(s2)[::-1]
    s2, U = np.maximum(s2[order], 1e-300), U[:, order]
    sig = np.sqrt(s2)
    Tg = Rz @ U / np.sqrt(sig)[None, :]
    T = np.diag(t) @ Tg
    Ti = np.linalg.solve(T, np.eye(n))
    omega0 = np.linalg.norm(Ti @ A @ T)
    return np.concatenate([T.reshape(-1, order="F"), Ti.reshape(-1, order="F"), sig, [max(omega0, 1e-300)]])


def _vech(M: ca.MX) -> ca.MX:
    n = M.shape[0]
    return ca.vertcat(*[M[i, j] for j in range(n) for i in range(j, n)])


def _unvech(v: ca.MX, n: int) -> ca.MX:
    entries = {}
    k = 0
    for j in range(n):
        for i in range(j, n):
            entries[(i, j)] = entries[(j, i)] = v[k]
            k += 1
    return ca.vertcat(*[ca.horzcat(*[entries[(i, j)] for j in range(n)]) for i in range(n)])


def _riccati_rootfinder(n: int, m: int, p: int) -> ca.Function:
    """Newton rootfinder for the scaled NCF Riccati pair in balanced coordinates."""
    nv = n * (n + 1) // 2
    w = ca.SX.sym("w", 2 * nv)
    A = ca.SX.sym("A", n, n)
    B = ca.SX.sym("B", n, m)
    C = ca.SX.sym("C", p, n)
    D = ca.SX.sym("D", p, m)
    om = ca.SX.sym("omega0")
    X = _unvech(w[:nv], n)
    Z = _unvech(w[nv:], n)
    S = ca.SX.eye(m) + D.T @ D
    R = ca.SX.eye(p) + D @ D.T
    Abar = A - B @ ca.solve(S, D.T @ C)
    Gm = B @ ca.solve(S, B.T)
    Qm = C.T @ ca.solve(R, C)
    rx = Abar.T @ X + X @ Abar - X @ Gm @ X + Qm
    rz = Abar @ Z + Z @ Abar.T - Z @ Qm @ Z + Gm
    par = ca.vertcat(ca.vec(A), ca.vec(B), ca.vec(C), ca.vec(D), om)
    g = ca.Function("ncf_are", [w, par], [ca.vertcat(_vech(rx), _vech(rz)) / om])
    return ca.rootfinder("ncf_riccati", "newton", g, _NEWTON_OPTS)


# --------------------------------------------------------------------------- spectral radius

def _dominant_subspace(M: np.ndarray) -> np.ndarray:
    """Packed ``[c, v, l, vec V, vec W]`` for the largest-modulus eigenvalue of ``M``.

    ``c = 1`` if it is a complex pair: ``V``/``W`` then hold the real and
    imaginary parts of its right/left eigenvector, and ``v = l = e₁`` are
    unused fillers. ``c = 0`` if it is real: ``v``/``l`` are its right/left
    eigenvectors and ``V = W`` an unused orthonormal filler.
    """
    n = M.shape[0]
    if not np.isfinite(M).all():                 # no design at this point: NaN, which IPOPT steps back from
        return np.full(1 + 6 * n, np.nan)
    lam, Vl, Vr = sla.eig(M, left=True, right=True)
    k = int(np.argmax(np.abs(lam)))
    e1 = np.eye(n)[:, 0]
    if abs(lam[k].imag) > 1e-12 * max(abs(lam[k]), 1e-300):
        V = np.column_stack([Vr[:, k].real, Vr[:, k].imag])
        W = np.column_stack([Vl[:, k].real, Vl[:, k].imag])
        return np.concatenate([[1.0], e1, e1, V.reshape(-1, order="F"), W.reshape(-1, order="F")])
    Q = np.eye(n)[:, :2]
    return np.concatenate([[0.0], Vr[:, k].real, Vl[:, k].real, Q.reshape(-1, order="F"),
                           Q.reshape(-1, order="F")])


@functools.lru_cache(maxsize=None)
def _subspace_callback(n: int) -> _NumericCallback:
    """One stateless numeric callback per dimension, kept alive for every graph that uses it."""
    return _NumericCallback(f"dominant_subspace_{n}", _dominant_subspace, [(n, n)], 1 + 6 * n)


def spectral_radius(M: ca.MX) -> ca.MX:
    r"""Spectral radius ``ρ(M) = max |λ_i(M)|`` as a differentiable expression.

    A real dominant eigenvalue is the Rayleigh quotient ``lᵀMv / lᵀv`` with its
    right/left eigenvectors ``v, l``; a complex pair gives ``|λ|² = det R``
    with ``R = (WᵀV)⁻¹ WᵀMV`` the restriction to its real invariant subspace.
    The vectors come from a numeric eigen-decomposition at the evaluation point
    and are held constant (zero Jacobian), which is exact in value and first
    derivative (``dλ = lᵀ dM v / lᵀv``). Not differentiable where the dominant
    eigenvalue is not simple.
    """
    n = M.shape[0]
    if n == 1:
        return ca.fabs(M[0, 0])
    pk = _subspace_callback(n)(M)
    c, v, l = pk[0], pk[1:1 + n], pk[1 + n:1 + 2 * n]
    V = ca.reshape(pk[1 + 2 * n:1 + 4 * n], n, 2)
    W = ca.reshape(pk[1 + 4 * n:], n, 2)
    R = ca.solve(W.T @ V, W.T @ M @ V)
    det = R[0, 0] * R[1, 1] - R[0, 1] * R[1, 0]
    real = ca.fabs((l.T @ M @ v) / (l.T @ v))
    return ca.if_else(c > 0.5, ca.sqrt(ca.fabs(det)), real)


# --------------------------------------------------------------------------- discrete helpers

def tustin(A, B, C, D, Ts: float):
    """Bilinear (Tustin) map without prewarp, ``s = (2/Ts)(z−1)/(z+1)``
    (scipy's ``cont2discrete(method="bilinear")`` formulas)."""
    n = A.shape[0]
    M = ca.inv(ca.DM.eye(n) - A * (Ts / 2)) if n else A
    Ad = M @ (ca.DM.eye(n) + A * (Ts / 2))
    Bd = M @ B * Ts
    Cd = C @ M
    Dd = D + C @ Bd / 2
    return Ad, Bd, Cd, Dd


def difference_coefficients(Ad, Bd, Cd, Dd):
    """SISO ``K(z) = b(z⁻¹)/a(z⁻¹)`` of a discrete realization, ``a[0] = 1``
    (Faddeev–LeVerrier: ``adj(zI − A) = Σ z^{n−1−k} M_k``, ``M_0 = I``,
    ``c_k = −tr(A M_{k−1})/k``, ``M_k = A M_{k−1} + c_k I``)."""
    n = Ad.shape[0]
    Mk = ca.DM.eye(n)
    c = [ca.MX(1.0) if isinstance(Ad, ca.MX) else 1.0]
    num = [Dd[0, 0]]
    for k in range(1, n + 1):
        AM = Ad @ Mk
        ck = -ca.trace(AM) / k
        num.append(Dd[0, 0] * ck + (Cd @ Mk @ Bd)[0, 0])
        c.append(ck)
        Mk = AM + ck * ca.DM.eye(n)
    return ca.vertcat(*num), ca.vertcat(*c)


# --------------------------------------------------------------------------- the synthesis

@dataclass(frozen=True)
class CasadiSynthesis:
    """The differentiable synthesis of one plant, weight class and sample time.

    ``function`` maps ``(theta, eps)`` (``theta`` the values of W1's ``names``, then
    W2's; the 2-DOF synthesis of :mod:`hinfopt.casadi_twodof` takes ``(theta, eps, rho, wb)``)
    to the named outputs listed in
    ``outputs``; ``__call__`` evaluates it numerically into a dict.
    """

    plant: control.StateSpace
    weight_class: Any
    Ts: float
    function: ca.Function
    outputs: tuple[str, ...]
    _keep: tuple[Any, ...] = field(default=(), repr=False)   # callbacks must outlive the graph

    def __call__(self, theta, eps, *extra) -> dict[str, np.ndarray]:
        res = self.function(ca.DM(np.asarray(theta, float)), float(eps), *map(float, extra))
        return {name: np.array(res[k]) for k, name in enumerate(self.outputs)}

    def expressions(self, theta: ca.MX, eps: ca.MX, *extra) -> dict[str, ca.MX]:
        """The outputs as MX expressions of symbolic ``theta``, ``eps`` (and the further inputs of
        ``function``, e.g. ρ and ω_b of the 2-DOF synthesis)."""
        res = self.function(theta, eps, *extra)
        return dict(zip(self.outputs, res))


def casadi_synthesis(plant, weight_class, *, Ts: float, output_weight=None) -> CasadiSynthesis:
    r"""Build the differentiable NCF synthesis ``(θ, ε) → K`` for ``plant``.

    Parameters
    ----------
    plant : control.StateSpace
        Continuous plant ``G`` (``p × m``; e.g. ``problem.plant``).
    weight_class : weight class or weight object
        The input weight ``W1``: a parametrization of :mod:`hinfopt.weights` with
        ``names``, ``shape_ca`` and ``controller_ca`` (e.g.
        :class:`~hinfopt.weights.LeadWeight`; an object for weights whose size is
        not fixed by the class, such as a diagonal MIMO weight).
    Ts : float
        Sample time of the Tustin discretization (s), > 0.
    output_weight : weight class or weight object, optional
        A proper ``W2`` with ``shape_out_ca``/``controller_out_ca``
        (``Gs = W2 G W1``, ``K = W1 K_∞ W2``); its parameters follow W1's in ``theta``.

    Returns
    -------
    CasadiSynthesis
        Outputs: ``gamma_min``, ``eps_max``, ``AK, BK, CK, DK`` (``K = W1 K_∞ W2``,
        negative feedback on G, continuous), ``Ad, Bd, Cd, Dd`` (Tustin),
        ``fastest_pole`` (largest ``|λ(A_K)|`` of the final K, rad/s),
        ``X, Z`` and ``AKinf, BKinf, CKinf, DKinf`` (``K_∞``, negative
        feedback on Gs), all in the balanced coordinates of ``Gs``; for a SISO
        plant also ``num, den`` (difference equation, ``den[0] = 1``) and
        ``dc_gain`` (``K(0)``; NaN-free only when ``K`` has no pole at 0).

    Examples
    --------
    >>> import control
    >>> from hinfopt.weights import LeadWeight
    >>> G = control.ss(control.tf([1.52], [0.009, 1, 0]))
    >>> syn = casadi_synthesis(G, LeadWeight, Ts=0.002)
    >>> round(float(syn([70.0, 105.0], 0.53)["eps_max"][0, 0]), 6)   # docs/design.md, "The paper's example"
    0.712088
    """
    if not isinstance(plant, control.StateSpace) or plant.dt not in (0, None):
        raise TypeError(f"plant must be a continuous control.StateSpace, got {plant!r}")
    if not (isinstance(Ts, (int, float)) and np.isfinite(Ts) and Ts > 0):
        raise ValueError(f"Ts={Ts!r} must be a finite sample time > 0 (s)")
    siso = plant.ninputs == 1 and plant.noutputs == 1
    A0, B0, C0, D0 = (np.asarray(x, float) for x in (plant.A, plant.B, plant.C, plant.D))
    n1 = len(weight_class.names)
    n2 = 0 if output_weight is None else len(output_weight.names)
    for what, w in (("weight_class", weight_class), ("output_weight", output_weight)):
        need = ("shape_ca", "controller_ca") if what == "weight_class" else ("shape_out_ca", "controller_out_ca")
        if w is not None and not all(hasattr(w, a) for a in need + ("names",)):
            raise TypeError(f"{what}={w!r} has no CasADi form ({', '.join(need)}); "
                            "see hinfopt.weights for the weights that have one")
    theta = ca.MX.sym("theta", n1 + n2)
    th1, th2 = theta[:n1], theta[n1:]
    eps = ca.MX.sym("eps")
    As, Bs, Cs, Ds = weight_class.shape_ca(ca.DM(A0), ca.DM(B0), ca.DM(C0), ca.DM(D0), th1)
    if output_weight is not None:
        As, Bs, Cs, Ds = output_weight.shape_out_ca(As, Bs, Cs, Ds, th2)
    n, m, p = As.shape[0], Bs.shape[1], Cs.shape[0]

    guess_cb = _NumericCallback("ncf_balancing", _ncf_balancing, [(n, n), (n, m), (p, n), (p, m)],
                                2 * n * n + n + 1)
    pack = guess_cb(As, Bs, Cs, Ds)
    T = ca.reshape(pack[:n * n], n, n)
    Ti = ca.reshape(pack[n * n:2 * n * n], n, n)
    sig = pack[2 * n * n:2 * n * n + n]
    om = pack[-1]
    Ab, Bb, Cb, Db = Ti @ As @ T, Ti @ Bs, Cs @ T, Ds

    rf = _riccati_rootfinder(n, m, p)
    w0 = ca.vertcat(_vech(ca.diag(sig)), _vech(ca.diag(sig)))
    w = rf(w0, ca.vertcat(ca.vec(Ab), ca.vec(Bb), ca.vec(Cb), ca.vec(Db), om))
    nv = n * (n + 1) // 2
    X = _unvech(w[:nv], n)
    Z = _unvech(w[nv:], n)
    XZ = X @ Z
    gamma_min = ca.sqrt(1 + spectral_radius(XZ))

    # central controller, positive feedback, then the one sign flip
    S = ca.DM.eye(m) + Db.T @ Db
    F = -ca.solve(S, Db.T @ Cb + Bb.T @ X)
    gam2 = 1 / eps ** 2
    L = (1 - gam2) * ca.DM.eye(n) + XZ
    LiZC = ca.solve(L.T, Z @ Cb.T)
    AKi = Ab + Bb @ F + gam2 * LiZC @ (Cb + Db @ F)
    BKi = gam2 * LiZC
    CKi = -(Bb.T @ X)          # negative feedback: K_∞ = −(positive-feedback central controller)
    DKi = Db.T
    AK, BK, CK, DK = AKi, BKi, CKi, DKi
    if output_weight is not None:
        AK, BK, CK, DK = output_weight.controller_out_ca(AK, BK, CK, DK, th2)
    AK, BK, CK, DK = weight_class.controller_ca(AK, BK, CK, DK, th1)
    Ad, Bd, Cd, Dd = tustin(AK, BK, CK, DK, Ts)
    fastest = spectral_radius(AK)
    names = ["gamma_min", "eps_max", "AK", "BK", "CK", "DK", "Ad", "Bd", "Cd", "Dd",
             "fastest_pole", "X", "Z", "AKinf", "BKinf", "CKinf", "DKinf"]
    outs = [gamma_min, 1 / gamma_min, AK, BK, CK, DK, Ad, Bd, Cd, Dd, fastest, X, Z, AKi, BKi, CKi, DKi]
    if siso:
        num, den = difference_coefficients(Ad, Bd, Cd, Dd)
        names += ["num", "den", "dc_gain"]
        outs += [num, den, DK - CK @ ca.solve(AK, BK)]
    fun = ca.Function("ncf_synthesis", [theta, eps], outs, ["theta", "eps"], names)
    return CasadiSynthesis(plant, weight_class, float(Ts), fun, tuple(names), (guess_cb, rf))
