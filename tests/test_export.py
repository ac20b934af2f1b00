"""Exported C code, compiled with gcc (-std=c99 -Wall -Wextra -pedantic -Werror, .c, .h and a driver),
against an independent Python recursion written here, python-control's lsim and hinfopt.simulate."""

import os
import re
import shutil
import stat
import subprocess

import control
import numpy as np
import pytest

import hinfopt
from hinfopt.export import CFiles, export_c, float_deviation, reference_trajectory, write_c
from tolerances import TOL

CC = shutil.which("gcc") or shutil.which("cc")
CFLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-Wmissing-prototypes"]
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler on this machine")


def _compile_and_run(Kd, e, tmp_path, *, name="k", **kw) -> np.ndarray:
    """Write name.c / name.h with write_c, compile them with a driver reading e from stdin, return u."""
    files = write_c(Kd, tmp_path / f"{name}.c", name=name, **kw)
    m, p = e.shape[1], Kd.noutputs
    real = "float" if kw.get("precision") == "float" else "double"
    if (p, m) == (1, 1):
        call = f"u[0] = {name}_step(&s, ({real})ein[0]);"
    else:
        call = f"for (i = 0; i < {m}; ++i) ev[i] = ({real})ein[i];\n        {name}_step(&s, ev, u);"
    driver = tmp_path / "driver.c"
    driver.write_text(f"""#include <stdio.h>
#include "{name}.h"
int main(void)
{{
    {name}_state s;
    double ein[{m}];
    {real} ev[{m}], u[{p}];
    int i;
    (void)ev;
    {name}_init(&s);
    for (;;) {{
        for (i = 0; i < {m}; ++i) if (scanf("%lf", &ein[i]) != 1) return 0;
        {call}
        for (i = 0; i < {p}; ++i) printf("%.17g ", (double)u[i]);
        printf("\\n");
    }}
}}
""")
    subprocess.run([CC, *CFLAGS, "-x", "c", "-fsyntax-only", str(files.header)], check=True, capture_output=True)
    exe = tmp_path / name
    build = subprocess.run([CC, *CFLAGS, "-o", str(exe), str(files.source), str(driver)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(exe)], input="\n".join(" ".join(f"{v:.17g}" for v in row) for row in e),
                         capture_output=True, text=True, check=True).stdout
    return np.array([[float(v) for v in line.split()] for line in out.strip().splitlines()])


def _python_loop(Kd, e, saturation=None, anti_windup="none"):
    """The textbook recursion, written independently of hinfopt.export:
    u = C x + D e; us = clip(u); x+ = A x + B e  (+ B D^-1 (us - u) for Hanus)."""
    A, B, C, D = (np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    x = np.zeros(A.shape[0])
    out = []
    for ek in e:
        u = C @ x + D @ ek
        us = u if saturation is None else np.clip(u, -saturation, saturation)
        x = A @ x + B @ ek
        if anti_windup == "hanus":
            x = x + B @ np.linalg.solve(D, us - u)
        out.append(us)
    return np.array(out)


@pytest.fixture(scope="module")
def paper_Kd(paper_design):
    return hinfopt.discretize(paper_design.K, 0.002)


def _mimo():
    """2x2, 3 states, stable (spectral radius 0.92), with the self-conditioned A - B D^-1 C at
    spectral radius 0.8 (zeros inside the unit circle)."""
    rng = np.random.default_rng(1)
    Ah = rng.standard_normal((3, 3))
    Ah *= 0.8 / max(abs(np.linalg.eigvals(Ah)))
    B, C = 0.05 * rng.standard_normal((3, 2)), rng.standard_normal((2, 3))
    D = np.eye(2) + 0.3 * rng.standard_normal((2, 2))
    return control.ss(Ah + B @ np.linalg.solve(D, C), B, C, D, 0.01)


def _close(u_c, u_ref, key):
    scale = np.abs(u_ref).max()
    print(f"{key}: measured {np.abs(u_c - u_ref).max() / scale:.2e}")
    assert np.abs(u_c - u_ref).max() <= TOL[key] * scale


def _quoted_bound(src: str) -> float:
    """The float deviation bound quoted in the generated comment."""
    return float(re.search(r"step \+ release \+ chirp\): ([0-9.e+-]+) ", src).group(1))


@needs_cc
@pytest.mark.parametrize("saturation, anti_windup", [(None, "none"), (5.0, "none"), (5.0, "hanus")])
def test_paper_controller_in_c_matches_python_recursion(paper_Kd, tmp_path, saturation, anti_windup):
    rng = np.random.default_rng(0)
    # 600 samples: a 0.1 rad error step (u = 13 V unsaturated, so the clamp at 5 V is active), then noise
    e = np.concatenate((np.full(300, 0.1), 0.05 * rng.standard_normal(300)))[:, None]
    u_c = _compile_and_run(paper_Kd, e, tmp_path, saturation=saturation, anti_windup=anti_windup)
    u_py = _python_loop(paper_Kd, e, saturation, anti_windup)
    _close(u_c, u_py, "c_vs_python_rel")
    if saturation is None:
        _close(u_c[:, 0], control.forced_response(paper_Kd, U=e[:, 0]).outputs, "c_vs_python_rel")
    else:
        assert (np.abs(u_c) == saturation).mean() > 0.1          # the limit was exercised
        assert np.abs(u_c).max() == saturation


@needs_cc
@pytest.mark.parametrize("anti_windup", ["none", "hanus"])
def test_c_loop_agrees_with_simulate_under_saturation(tmp_path, anti_windup):
    """The simulator's own closed loop (0.4 rad step: u = 53 V demanded, clamped at 5 V): feeding its
    errors r - y to the C controller reproduces its saturated commands."""
    problem = hinfopt.load_problem("index_table")
    res = hinfopt.simulate(problem, reference="step", duration=0.6, anti_windup=anti_windup)
    Kd = hinfopt.discretize(problem.design().K, problem.Ts, method=problem.sampling.method)
    umax = problem.actuator.saturation
    u_c = _compile_and_run(Kd, (res.r - res.y)[:, None], tmp_path, saturation=umax, anti_windup=anti_windup)
    assert len(res.t) >= 300 and res.metrics["saturated_fraction"] > 0
    _close(u_c[:, 0], np.clip(res.u, -umax, umax), "c_vs_simulate_rel")


@needs_cc
def test_anti_windup_changes_the_loop(paper_Kd, tmp_path):
    e = np.concatenate((np.full(300, 0.1), np.full(300, -0.02)))[:, None]
    u_none = _compile_and_run(paper_Kd, e, tmp_path, saturation=5.0, anti_windup="none")
    u_hanus = _compile_and_run(paper_Kd, e, tmp_path, saturation=5.0, anti_windup="hanus")
    assert np.abs(u_none - u_hanus).max() > 0.1


@needs_cc
@pytest.mark.parametrize("saturation, anti_windup", [(None, "none"), (5.0, "hanus")])
def test_float_code_within_the_quoted_bound(paper_Kd, tmp_path, saturation, anti_windup):
    src = export_c(paper_Kd, saturation=saturation, anti_windup=anti_windup, precision="float")
    quoted = _quoted_bound(src)
    dev = float_deviation(paper_Kd, saturation=saturation, anti_windup=anti_windup)
    assert f"{dev.worst:.3e}" == f"{quoted:.3e}" and dev.samples == 2000
    e = reference_trajectory(paper_Kd, saturation=saturation, anti_windup=anti_windup)
    u_f = _compile_and_run(paper_Kd, e, tmp_path, saturation=saturation, anti_windup=anti_windup,
                           precision="float")
    u_d = _python_loop(paper_Kd, e, saturation, anti_windup)
    worst = np.abs(u_f - u_d).max()
    assert 0 < worst <= quoted * (1 + TOL["c_float_quote_rel"])
    assert dev.relative < 1e-5                                   # single precision is adequate here
    assert "float hinfopt_controller_step(hinfopt_controller_state *s, float e)" in src


@needs_cc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_mimo_controller_in_c(tmp_path, precision):
    Kd = _mimo()
    kw = dict(saturation=2.0, anti_windup="hanus")
    if precision == "double":
        e = np.random.default_rng(2).standard_normal((500, 2))
        _close(_compile_and_run(Kd, e, tmp_path, **kw), _python_loop(Kd, e, **kw), "c_vs_python_rel")
    else:
        e = reference_trajectory(Kd, **kw)
        u_f = _compile_and_run(Kd, e, tmp_path, precision="float", **kw)
        quoted = _quoted_bound(export_c(Kd, precision="float", **kw))
        assert 0 < np.abs(u_f - _python_loop(Kd, e, **kw)).max() <= quoted * (1 + TOL["c_float_quote_rel"])
    header = export_c(Kd, name="k", header=True)
    assert "void k_step(k_state *s, const double e[2], double u[2]);" in header


@needs_cc
@pytest.mark.parametrize("seed", range(4))
def test_random_controllers_in_c(tmp_path, seed):
    """Seeded random stable controllers (1-6 states, SISO and 2x3), plain and clamped: C vs the
    Python recursion and, unclamped, python-control's forced_response (an independent simulator)."""
    rng = np.random.default_rng(10 + seed)
    n, p, m = int(rng.integers(1, 7)), (1, 2)[seed % 2], (1, 3)[seed % 2]
    A = rng.standard_normal((n, n))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    Kd = control.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)), rng.standard_normal((p, m)), 1e-3)
    e = rng.standard_normal((500, m))
    u_c = _compile_and_run(Kd, e, tmp_path, name=f"k{seed}")
    _close(u_c, control.forced_response(Kd, U=e.T).outputs.reshape(p, -1).T, "c_vs_python_rel")
    sat = 0.5 * np.abs(u_c).max()
    u_sat = _compile_and_run(Kd, e, tmp_path, name=f"k{seed}", saturation=sat)
    _close(u_sat, _python_loop(Kd, e, sat), "c_vs_python_rel")
    assert np.abs(u_sat).max() == sat


@needs_cc
def test_static_gain_compiles(tmp_path):
    Kd = control.ss([], [], [], [[2.5]], 0.001)
    u = _compile_and_run(Kd, np.array([[1.0], [-3.0]]), tmp_path, saturation=5.0)
    assert u[:, 0].tolist() == [2.5, -5.0]


def test_comment_states_ts_sign_and_difference_equation(paper_Kd):
    src = export_c(paper_Kd, name="servo")
    b, a = hinfopt.difference_equation(paper_Kd)
    assert "Ts = 0.002 s" in src and "u = K e with e = r - y" in src
    assert f"a = [{', '.join(f'{c:.10g}' for c in a)}]" in src
    assert f"b = [{', '.join(f'{c:.10g}' for c in b)}]" in src
    assert "a = [1, -1.279" in src and "b = [131.5" in src        # docs/design.md, "The paper's example"


def test_export_errors(paper_design, paper_Kd):
    with pytest.raises(ValueError, match="is continuous"):
        export_c(paper_design.K)
    with pytest.raises(ValueError, match=r"name='2k' is not a C identifier"):
        export_c(paper_Kd, name="2k")
    with pytest.raises(ValueError, match=r"name='int' is not a C identifier"):
        export_c(paper_Kd, name="int")
    with pytest.raises(TypeError, match="name=3"):
        export_c(paper_Kd, name=3)
    with pytest.raises(ValueError, match="saturation=-1"):
        export_c(paper_Kd, saturation=-1)
    with pytest.raises(ValueError, match="give saturation=umax"):
        export_c(paper_Kd, anti_windup="hanus")
    with pytest.raises(ValueError, match="anti_windup='clamp' is not one of"):
        export_c(paper_Kd, saturation=5.0, anti_windup="clamp")
    with pytest.raises(ValueError, match="precision='half'"):
        export_c(paper_Kd, precision="half")
    with pytest.raises(ValueError, match="needs a square invertible D"):
        export_c(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1), saturation=1.0, anti_windup="hanus")
    with pytest.raises(ValueError, match=r"zeros outside the unit circle \(-1\.5\)"):   # A - B C / D = -1.5
        export_c(control.ss([[0.5]], [[1.0]], [[2.0]], [[1.0]], 0.1), saturation=1.0, anti_windup="hanus")


def test_float_refused_for_a_diverging_controller():
    with pytest.raises(ValueError, match="overflows on the reference trajectory"):
        export_c(control.ss([[1.5]], [[1.0]], [[1.0]], [[1.0]], 0.1), precision="float")


def test_write_c_files(paper_Kd, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        write_c(paper_Kd, tmp_path / "missing" / "k.c")
    with pytest.raises(ValueError, match="path='' is empty"):
        write_c(paper_Kd, "")
    with pytest.raises(TypeError, match="path=3"):
        write_c(paper_Kd, 3)
    with pytest.raises(ValueError, match="must end in '.c'"):
        write_c(paper_Kd, tmp_path / "k.txt")
    with pytest.raises(ValueError, match="is a folder"):
        write_c(paper_Kd, tmp_path)
    files = write_c(paper_Kd, tmp_path / "k.c", name="servo")
    assert isinstance(files, CFiles) and files.header == tmp_path / "k.h"
    assert '#include "k.h"' in files.source.read_text()
    assert "double servo_step(servo_state *s, double e);" in files.header.read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.c", "k.h"]     # no temporary file left
    assert files.to_dict() == {"source": str(tmp_path / "k.c"), "header": str(tmp_path / "k.h")}
    # an existing file keeps its mode
    os.chmod(files.source, 0o640)
    write_c(paper_Kd, tmp_path / "k.c", name="servo", precision="float")
    assert stat.S_IMODE(files.source.stat().st_mode) == 0o640
    assert "float servo_step" in files.source.read_text()


def test_write_c_refuses_symlink_and_read_only(paper_Kd, tmp_path):
    real = tmp_path / "real.c"
    real.write_text("keep")
    (tmp_path / "link.c").symlink_to(real)
    with pytest.raises(ValueError, match="symbolic link"):
        write_c(paper_Kd, tmp_path / "link.c")
    assert real.read_text() == "keep"
    (tmp_path / "ro.h").write_text("keep")
    os.chmod(tmp_path / "ro.h", 0o444)
    with pytest.raises(PermissionError, match="read-only"):
        write_c(paper_Kd, tmp_path / "ro.c")
    assert not (tmp_path / "ro.c").exists() and (tmp_path / "ro.h").read_text() == "keep"


# ------------------------------------------------------------------ two degrees of freedom, feedforward
def _driver_call(name, real, p, m, k, two_dof, ff):
    """The driver's step call for the generated prototype (inputs read into ein[0..k-1])."""
    groups = (["r", "y"] if two_dof else ["e"]) + (["dr", "ddr"] if ff else [])
    if (p, m) == (1, 1):
        return f"u[0] = {name}_step(&s, " + ", ".join(f"({real})ein[{i}]" for i in range(len(groups))) + ");"
    fill = "".join(f"for (i = 0; i < {p}; ++i) g{g}[i] = ({real})ein[{gi * p} + i];\n        "
                   for gi, g in enumerate(range(len(groups))))
    return fill + f"{name}_step(&s, " + ", ".join(f"g{g}" for g in range(len(groups))) + ", u);"


def _compile_and_run_2(Kd, inputs, tmp_path, *, p, name="k2", two_dof=True, feedforward=None, **kw):
    """As _compile_and_run, for 2-DOF and/or feedforward step functions: inputs per row in the step
    function's order (e or r, y; then dr, ddr)."""
    files = write_c(Kd, tmp_path / f"{name}.c", name=name, two_dof=two_dof, feedforward=feedforward, **kw)
    m, k = Kd.noutputs, inputs.shape[1]
    real = "float" if kw.get("precision") == "float" else "double"
    ngroups = k // p
    decl = "".join(f"    {real} g{g}[{p}];\n    (void)g{g};\n" for g in range(ngroups))
    driver = tmp_path / "driver2.c"
    driver.write_text(f"""#include <stdio.h>
#include "{name}.h"
int main(void)
{{
    {name}_state s;
    double ein[{k}];
    {real} u[{m}];
{decl}    int i;
    {name}_init(&s);
    for (;;) {{
        for (i = 0; i < {k}; ++i) if (scanf("%lf", &ein[i]) != 1) return 0;
        {_driver_call(name, real, p, m, k, two_dof, feedforward is not None)}
        for (i = 0; i < {m}; ++i) printf("%.17g ", (double)u[i]);
        printf("\\n");
    }}
}}
""")
    subprocess.run([CC, *CFLAGS, "-x", "c", "-fsyntax-only", str(files.header)], check=True, capture_output=True)
    exe = tmp_path / name
    build = subprocess.run([CC, *CFLAGS, "-o", str(exe), str(files.source), str(driver)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = subprocess.run([str(exe)], input="\n".join(" ".join(f"{v:.17g}" for v in row) for row in inputs),
                         capture_output=True, text=True, check=True).stdout
    return np.array([[float(v) for v in line.split()] for line in out.strip().splitlines()])


class _FF:
    """A feedforward record as Problem.feedforward_gains() returns (velocity, acceleration, coulomb)."""

    def __init__(self, kv, ka, kc):
        self.velocity, self.acceleration, self.coulomb = (np.atleast_1d(np.asarray(x, float)) for x in (kv, ka, kc))
        m = self.coulomb.size
        self.velocity, self.acceleration = self.velocity.reshape(m, -1), self.acceleration.reshape(m, -1)


def _two_dof_parts(paper_design):
    """A 2-DOF controller built here from the paper's K: K_y = K, K_r = K (0.4 + 0.6 / (s/60 + 1)) (a
    prefilter with a direct term, so that Hanus can invert D_r); K = [K_r, -K_y] in one realization."""
    Ky = control.tf(paper_design.K)
    Kr = Ky * control.tf([0.4 / 60, 1.0], [1 / 60, 1.0])
    K = control.ss(control.tf([[Kr.num[0][0], (-Ky).num[0][0]]], [[Kr.den[0][0], Ky.den[0][0]]]))
    return Kr, Ky, K


def _textbook_2dof(Kd, w, uff, saturation=None, hanus=False):
    """u = C x + D w + u_ff, us = clip(u), x+ = A x + B w + B_r D_r^-1 (us - u) (Hanus on the reference):
    written independently of hinfopt.export, with matrix products."""
    A, B, C, D = (np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    p = D.shape[1] // 2
    x = np.zeros(A.shape[0])
    out = []
    for wk, fk in zip(w, uff):
        u = C @ x + D @ wk + fk
        us = u if saturation is None else np.clip(u, -saturation, saturation)
        x = A @ x + B @ wk
        if hanus:
            x = x + B[:, :p] @ np.linalg.solve(D[:, :p], us - u)
        out.append(us)
    return np.array(out)


def _ff_inputs(n, rng):
    """Reference velocity and acceleration columns (rad/s, rad/s^2) with sign changes."""
    t = np.arange(n) * 0.002
    return np.column_stack((2.0 * np.sin(7 * t) + 0.1 * rng.standard_normal(n), 30.0 * np.cos(7 * t)))


@needs_cc
def test_two_dof_controller_in_c_matches_the_two_parts(paper_design, tmp_path):
    """Unsaturated: the C step(r, y) equals K_r r - K_y y with K_r and K_y discretized separately by
    python-control's c2d (Tustin) and run by forced_response (an independent simulator), and the
    textbook recursion of the combined realization."""
    Kr, Ky, K = _two_dof_parts(paper_design)
    Kd = hinfopt.discretize(K, 0.002)
    rng = np.random.default_rng(3)
    r = np.concatenate((np.full(200, 0.1), 0.05 * rng.standard_normal(200)))
    y = np.concatenate(([0.0], r[:-1])) * 0.9 + 1e-3 * rng.standard_normal(400)
    u_c = _compile_and_run_2(Kd, np.column_stack((r, y)), tmp_path, p=1)
    ur = control.forced_response(control.c2d(Kr, 0.002, "tustin"), U=r).outputs
    uy = control.forced_response(control.c2d(Ky, 0.002, "tustin"), U=y).outputs
    _close(u_c[:, 0], ur - uy, "c_vs_python_rel")
    _close(u_c, _textbook_2dof(Kd, np.column_stack((r, y)), np.zeros((400, 1))), "c_vs_python_rel")
    head = export_c(Kd, name="k2", header=True, two_dof=True)
    assert "double k2_step(k2_state *s, double r, double y);" in head
    assert "u = K_r r - K_y y" in head and "#define K2_NR 1" in head and "#define K2_NY 1" in head


@needs_cc
@pytest.mark.parametrize("saturation, anti_windup", [(None, "none"), (5.0, "none"), (5.0, "hanus")])
def test_two_dof_with_feedforward_in_c(paper_design, tmp_path, saturation, anti_windup):
    """step(r, y, dr, ddr) with u_ff = kv dr + ka ddr + kc sign(dr) (the rigid servo's kv = 1/k,
    ka = T/k of eq. (19), and a Coulomb level): C vs the textbook recursion, clamp exercised."""
    _, _, K = _two_dof_parts(paper_design)
    Kd = hinfopt.discretize(K, 0.002)
    ff = _FF(1 / 1.52, 0.009 / 1.52, 0.008)
    rng = np.random.default_rng(4)
    n = 600
    r = np.concatenate((np.full(300, 0.1), 0.02 * rng.standard_normal(300)))
    y = np.concatenate(([0.0], r[:-1]))
    d = _ff_inputs(n, rng)
    uff = d[:, :1] * ff.velocity[0, 0] + d[:, 1:] * ff.acceleration[0, 0] + np.sign(d[:, :1]) * 0.008
    inputs = np.column_stack((r, y, d))
    u_c = _compile_and_run_2(Kd, inputs, tmp_path, p=1, feedforward=ff, saturation=saturation,
                             anti_windup=anti_windup)
    u_py = _textbook_2dof(Kd, np.column_stack((r, y)), uff, saturation, anti_windup == "hanus")
    _close(u_c, u_py, "c_vs_python_rel")
    if saturation is not None:
        assert (np.abs(u_c) == saturation).mean() > 0.05
    src = export_c(Kd, two_dof=True, feedforward=ff, saturation=saturation, anti_windup=anti_windup)
    assert "double hinfopt_controller_step(hinfopt_controller_state *s, double r, double y, double dr, " \
           "double ddr)" in src
    assert "t_k + Ts/2" in src and "kc = [0.008]" in src


@needs_cc
def test_feedforward_changes_the_output_by_exactly_u_ff(paper_Kd, tmp_path):
    """1-DOF with feedforward, unsaturated: the C output minus the plain C output is u_ff itself."""
    rng = np.random.default_rng(5)
    e = 0.01 * rng.standard_normal((300, 1))
    d = _ff_inputs(300, rng)
    ff = _FF(0.66, 0.006, 0.0)
    u_ff = _compile_and_run_2(paper_Kd, np.column_stack((e, d)), tmp_path, p=1, two_dof=False, feedforward=ff)
    u_plain = _compile_and_run(paper_Kd, e, tmp_path)
    np.testing.assert_allclose(u_ff - u_plain, d[:, :1] * 0.66 + d[:, 1:] * 0.006,
                               atol=TOL["c_vs_python_rel"] * np.abs(u_plain).max())
    assert "KC" not in export_c(paper_Kd, feedforward=ff)               # no Coulomb term when kc = 0


@needs_cc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_mimo_two_dof_feedforward_in_c(tmp_path, precision):
    """2 axes, K = [K_r, -K_y] random stable (3 states), Hanus on D_r, coupled feedforward gains."""
    rng = np.random.default_rng(6)
    Kd1 = _mimo()                                  # 2x2, D invertible, self-conditioned zeros inside
    A, B, C, D = (np.asarray(M, float) for M in (Kd1.A, Kd1.B, Kd1.C, Kd1.D))
    By, Dy = 0.05 * rng.standard_normal((3, 2)), 0.5 * D
    Kd = control.ss(A, np.hstack((B, -By)), C, np.hstack((D, -Dy)), 0.01)
    ff = _FF([[0.5, 0.1], [0.0, 0.7]], [[0.01, 0.0], [0.02, 0.03]], [0.1, 0.2])
    kw = dict(saturation=2.0, anti_windup="hanus", feedforward=ff)
    if precision == "double":
        n = 500
        w = rng.standard_normal((n, 4))
        d = rng.standard_normal((n, 4))
        uff = d[:, :2] @ ff.velocity.T + d[:, 2:] @ ff.acceleration.T + np.sign(d[:, :2]) * ff.coulomb
        u_c = _compile_and_run_2(Kd, np.hstack((w, d)), tmp_path, p=2, **kw)
        _close(u_c, _textbook_2dof(Kd, w, uff, 2.0, True), "c_vs_python_rel")
        assert (np.abs(u_c) == 2.0).mean() > 0.05
    else:
        traj = reference_trajectory(Kd, two_dof=True, **kw)
        assert traj.shape == (2000, 8)
        u_f = _compile_and_run_2(Kd, traj, tmp_path, p=2, precision="float", **kw)
        d = traj[:, 4:]
        uff = d[:, :2] @ ff.velocity.T + d[:, 2:] @ ff.acceleration.T + np.sign(d[:, :2]) * ff.coulomb
        quoted = _quoted_bound(export_c(Kd, precision="float", two_dof=True, **kw))
        worst = np.abs(u_f - _textbook_2dof(Kd, traj[:, :4], uff, 2.0, True)).max()
        assert 0 < worst <= quoted * (1 + TOL["c_float_quote_rel"])
    header = export_c(Kd, name="k", header=True, two_dof=True, **kw)
    assert ("void k_step(k_state *s, const double r[2], const double y[2], const double dr[2], "
            "const double ddr[2], double u[2]);") in header


def test_two_dof_and_feedforward_errors(paper_Kd, paper_design):
    with pytest.raises(TypeError, match=r"Kd is a NcfDesign.*discretize\(design.K, Ts\)\)"):
        export_c(paper_design)
    _, _, K = _two_dof_parts(paper_design)
    Kd = hinfopt.discretize(K, 0.002)
    with pytest.raises(ValueError, match="two_dof=True needs a controller with inputs"):
        export_c(paper_Kd, two_dof=True)
    with pytest.raises(TypeError, match="two_dof=1 must be True"):
        export_c(paper_Kd, two_dof=1)
    with pytest.raises(TypeError, match="lacks \\['velocity', 'acceleration'\\]"):
        export_c(paper_Kd, feedforward=3.0)
    with pytest.raises(ValueError, match=r"feedforward.velocity has shape \(2,\)"):
        export_c(paper_Kd, feedforward=type("G", (), {"velocity": np.ones(2), "acceleration": 1.0,
                                                      "coulomb": 0.0})())
    with pytest.raises(ValueError, match="non-finite"):
        export_c(paper_Kd, feedforward=_FF(np.inf, 0.1, 0.0))
    with pytest.raises(ValueError, match="Coulomb compensation kc_i sign"):
        Kd12 = control.ss([[0.5]], [[1.0, 1.0]], [[1.0]], [[1.0, 1.0]], 0.01)     # 1 command, 2 axes
        export_c(Kd12, feedforward=type("G", (), {"velocity": np.ones((1, 2)), "acceleration": np.ones((1, 2)),
                                                  "coulomb": np.ones(1)})())
    with pytest.raises(ValueError, match="needs a square invertible r-part D_r of D"):
        export_c(control.ss(np.asarray(Kd.A), np.asarray(Kd.B), np.asarray(Kd.C), [[0.0, -1.0]], 0.002),
                 two_dof=True, saturation=5.0, anti_windup="hanus")


@needs_cc
@pytest.mark.parametrize("anti_windup", ["none", "hanus"])
def test_two_dof_c_loop_agrees_with_simulate(tmp_path, anti_windup):
    """The simulator's own 2-DOF loop with its feedforward (trajectory and step, clamp active on the
    step): feeding its r, measured y and the reference's analytic velocity and acceleration at
    t_k + Ts/2 to the C step(r, y, dr, ddr) reproduces its saturated commands."""
    problem = hinfopt.load_problem("index_table_2dof")
    design = problem.design()
    Kd = hinfopt.discretize(design.K, problem.Ts, method=problem.sampling.method)
    ff = problem.feedforward_gains()
    umax = problem.actuator.saturation
    for ref in problem.references:
        res = hinfopt.simulate(problem, design, reference=ref, anti_windup=anti_windup)
        tau = res.t + problem.Ts * (0.5 + (1.0 if problem.sampling.computation_delay else 0.0))
        R = problem.references[ref]
        inputs = np.column_stack((res.r, res.y, R.derivative(tau, 1), R.derivative(tau, 2)))
        u_c = _compile_and_run_2(Kd, inputs, tmp_path, p=1, feedforward=ff, saturation=umax,
                                 anti_windup=anti_windup)
        _close(u_c[:, 0], np.clip(res.u, -umax, umax), "c_vs_simulate_rel")
