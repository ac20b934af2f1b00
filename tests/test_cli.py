"""The command line: every subcommand, the report it writes, exit codes, clean errors, closed pipes."""

import json
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest

import hinfopt
from hinfopt import cli, report
from hinfopt.problems import builtin_problems, tomllib
from tolerances import TOL

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PAPER = hinfopt.load_problem("index_table")


def _resp(sys, w):
    return np.array([complex(np.squeeze(sys(np.exp(1j * x * sys.dt) if sys.dt else 1j * x))) for x in w])


def _run(args, capsys):
    code = cli.main(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def paper_report(tmp_path_factory):
    """One full `hinfopt design --out DIR` run of the paper's problem, shared by the tests below."""
    out = tmp_path_factory.mktemp("paper")
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = cli.main(["design", "--out", str(out)])
    return code, buf.getvalue(), out


# ------------------------------------------------------------------- design on the paper's problem
def test_design_prints_the_paper_numbers(paper_report):
    code, out, _ = paper_report
    assert code == 0
    assert "eps_max = 0.712088" in out                   # docs/design.md, "The paper's example" (Hankel route)
    assert "eps     = 0.530000" in out
    assert "-360.91197" in out and "-105.17238" in out   # K poles: -360.9, -105.2 (independent table)
    assert "phase margin 78.96 deg" in out               # 79.0 deg (python-control margin)
    assert "a = [ 1.       -1.279275  0.380224]" in out  # eq. (22) recomputed: 1, -1.279, 0.380
    assert "as printed in the paper's eq. (21)" in out and "(paper eq. (22))" in out
    assert "verified: yes" in out and "status optimal" in out
    assert "reference   scenario     metric" in out and "H-inf" in out and "PID" in out
    assert "settling_time" in out and " inf " not in out     # settling times explained, never a bare inf
    assert f"report written to {paper_report[2] / 'report.json'}" in out


def test_report_json_holds_the_library_numbers(paper_report):
    _, _, out = paper_report
    data = json.loads((out / "report.json").read_text())
    assert data["schema"] == report.SCHEMA == "hinfopt.report/1"
    assert json.loads(json.dumps(data, allow_nan=False)) == data      # plain JSON, round trip
    d = PAPER.design()
    s = data["synthesis"]
    assert s["eps_max"] == pytest.approx(0.712088, abs=TOL["paper_eps_max_abs"])  # independent reference value
    assert s["eps_max"] == d.eps_max and s["gamma"] == d.gamma and s["achieved_margin"] == d.margin
    # the controller that runs: report's discrete matrices vs discretize(K) by python-control's c2d
    Kd = report.state_space_from_dict(data["controller"]["discrete"])
    Kc2d = control.c2d(control.ss(d.K), PAPER.Ts, "tustin")
    w = np.geomspace(1, 0.9 * np.pi / PAPER.Ts, 50)
    np.testing.assert_allclose(_resp(Kd, w), _resp(Kc2d, w), rtol=TOL["discrete_vs_bilinear_rel"])
    b, a = hinfopt.difference_equation(hinfopt.discretize(d.K, PAPER.Ts))
    np.testing.assert_allclose(data["controller"]["difference_equation"]["a"], a, rtol=1e-12)
    np.testing.assert_allclose(data["controller"]["difference_equation"]["b"], b, rtol=1e-12)
    gm, pm, _, _ = control.margin(control.tf(PAPER.plant) * control.tf(d.K))
    assert data["margins"]["continuous_loop"]["phase_margin_deg"] == pytest.approx(pm, abs=1e-6)
    assert data["margins"]["continuous_loop"]["gain_margin_infinite"] and not np.isfinite(gm)
    v = hinfopt.verify(d)
    assert data["verification"]["verified"] is True
    cont, sampled = data["verification"]["continuous"], data["verification"]["sampled"]
    assert cont["gamma_lmi"] == pytest.approx(v.gamma_lmi, rel=TOL["lmi_gamma_min_paper_rel"])
    assert cont["gamma_lmi"] == pytest.approx(d.gamma_min, rel=TOL["lmi_gamma_min_paper_rel"])   # Riccati route
    # the loop that runs: python-control's ZOH plant closed with the report's controller
    cl = control.feedback(control.c2d(control.ss(PAPER.plant), PAPER.Ts, "zoh") * Kd, 1)
    rho = np.max(np.abs(np.linalg.eigvals(np.asarray(cl.A, float))))
    assert sampled["verified"] is True and sampled["spectral_radius"] == pytest.approx(rho, rel=1e-9) and rho < 1
    runs = {(r["controller"], r["reference"], r["scenario"]): r for r in data["simulation"]}
    assert len(runs) == 2 * len(PAPER.references) * len(PAPER.scenarios)
    for (label, ref, sc), r in runs.items():
        res = hinfopt.simulate(PAPER, d if label == "H-inf" else PAPER.pid, reference=ref, scenario=sc)
        for name, m in r["metrics"].items():
            v_ = res.metrics[name]
            assert m["value"] == (v_ if np.isfinite(v_) else None), (label, ref, sc, name)
            assert m["unit"] == report.METRIC_UNITS[name]
    assert runs[("H-inf", "step", "load")]["metrics"]["steady_state_error"]["value"] == pytest.approx(3.0e-4, rel=0.02)
    assert data["tuning"] is None and data["versions"]["hinfopt"] is not None
    assert [r["eps"] for r in data["tradeoff"]] == pytest.approx(list(np.linspace(0.3, 0.99, 12) * d.eps_max))


def test_report_folder_has_the_figures_code_and_markdown(paper_report):
    _, _, out = paper_report
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 8
    for p in pngs:
        raw = p.read_bytes()
        assert raw[:8] == PNG_SIGNATURE and len(raw) > 10_000, p.name
        width, height = int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")  # IHDR
        assert width >= 400 and height >= 300, p.name
    data = json.loads((out / "report.json").read_text())
    listed = {f["file"] for f in data["files"]["figures"]}
    assert listed == {p.name for p in pngs}
    md = (out / "report.md").read_text()
    for name in listed:
        assert f"]({name})" in md
    for fig in (2, 4, 5, 6, 7, 8, 9, 11):
        assert f"Fig. {fig})" in md, fig
    src = (out / "controller.c").read_text()
    assert "hinfopt_controller_step" in src and (out / "controller.h").is_file()
    assert data["files"]["c_header"] == "controller.h"
    assert not list(out.glob("*.tmp"))


def test_json_output_is_only_json(tmp_path, capsys):
    code, out, _ = _run(["design", "--json", "--no-figures", "--out", str(tmp_path)], capsys)
    assert code == 0
    data = json.loads(out)                   # the whole stdout parses
    assert data["schema"] == "hinfopt.report/1"
    assert data == json.loads((tmp_path / "report.json").read_text())


def test_quiet_prints_one_line_and_default_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(["design", "--quiet", "--no-figures"], capsys)
    assert code == 0 and out.count("\n") == 1 and err == ""
    assert out.strip().startswith(f"report written to {Path('hinfopt-out') / 'index_table' / 'report.json'}")
    assert (tmp_path / "hinfopt-out" / "index_table" / "report.json").is_file()


def test_a_run_that_fails_midway_leaves_no_report(tmp_path, capsys, monkeypatch):
    assert cli.main(["design", "--no-simulate", "--no-figures", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "report.json").is_file()
    real = report.atomic_write

    def dying(path, content):
        if Path(path).name == "report.md":
            raise RuntimeError("killed while writing")
        return real(path, content)
    monkeypatch.setattr(report, "atomic_write", dying)
    code, _, err = _run(["design", "--no-simulate", "--no-figures", "--out", str(tmp_path)], capsys)
    assert code == 1 and "internal error: RuntimeError: killed while writing" in err
    assert not (tmp_path / "report.json").exists()           # the earlier run's report is gone, not stale
    assert not list(tmp_path.glob("*.tmp"))


def test_design_exit_status_gates_on_verification(monkeypatch, tmp_path, capsys):
    import dataclasses
    import hinfopt.verification as ver
    real = ver.verify_sampled
    monkeypatch.setattr(ver, "verify_sampled",
                        lambda p, d: dataclasses.replace(real(p, d), verified=False, reason="forced"))
    code, out, _ = _run(["design", "--no-simulate", "--no-figures", "--out", str(tmp_path)], capsys)
    assert code == 3 and "verified: NO — forced" in out      # the sampled-data loop that runs gates the exit
    assert json.loads((tmp_path / "report.json").read_text())["verification"]["verified"] is False


def test_design_exports_c(tmp_path, capsys):
    target = tmp_path / "servo.c"
    code, out, _ = _run(["design", "--no-simulate", "--no-report", "--export-c", str(target)], capsys)
    assert code == 0 and "hinfopt_controller_step" in target.read_text()
    assert f"written to {target}" in out and not (tmp_path / "report.json").exists()


def test_design_export_c_empty_path_is_bad_input(tmp_path, capsys):
    code, _, err = _run(["design", "--no-simulate", "--no-report", "--export-c", ""], capsys)
    assert code == 2 and "--export-c=''" in err and "Traceback" not in err


def test_design_that_fails_its_check_leaves_an_existing_c_file(monkeypatch, tmp_path, capsys):
    import dataclasses
    import hinfopt.verification as ver
    real = ver.verify_sampled
    monkeypatch.setattr(ver, "verify_sampled",
                        lambda p, d: dataclasses.replace(real(p, d), verified=False, reason="forced"))
    target = tmp_path / "servo.c"
    target.write_text("/* the controller that runs today */\n")
    code, out, _ = _run(["design", "--no-simulate", "--no-report", "--export-c", str(target)], capsys)
    assert code == 3 and "C code NOT written" in out
    assert target.read_text() == "/* the controller that runs today */\n" and not (tmp_path / "servo.h").exists()


def test_export_to_a_folder_is_a_clean_error(tmp_path, capsys):
    code, _, err = _run(["design", "--no-simulate", "--no-report", "--export-c", str(tmp_path)], capsys)
    assert code == 2 and "is a folder" in err and "Traceback" not in err


# ------------------------------------------------------------------- other commands
def test_export_from_report_json_equals_export_from_problem(paper_report, tmp_path, capsys):
    _, _, out = paper_report
    code, text, _ = _run(["export", str(out / "report.json"), "--out", str(tmp_path / "a")], capsys)
    assert code == 0 and "controller.c" in text
    code, _, _ = _run(["export", "index_table", "--out", str(tmp_path / "b")], capsys)
    assert code == 0
    for f in ("controller.c", "controller.h"):
        assert (tmp_path / "a" / f).read_text() == (tmp_path / "b" / f).read_text() == (out / f).read_text()


def test_export_refuses_a_json_that_is_not_a_report(tmp_path, capsys):
    bad = tmp_path / "x.json"
    bad.write_text('{"schema": "other"}')
    code, _, err = _run(["export", str(bad), "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "field 'schema'" in err and err.count("\n") == 1


@pytest.mark.parametrize("name", builtin_problems())
def test_every_builtin_problem_design_verify_simulate_export(name, tmp_path, capsys, request):
    problem = hinfopt.load_problem(name)
    if name == "index_table":          # the module's run of the paper's problem (same command)
        code, out, folder = request.getfixturevalue("paper_report")
        err = ""
    else:
        folder = tmp_path / "d"
        code, out, err = _run(["design", name, "--out", str(folder)], capsys)
    data = json.loads((folder / "report.json").read_text())
    failed = [r for r in data["simulation"] if "failed" in r]
    # 0: verified and every run simulated; 3: the report says which certificate or run failed, and why
    assert code == (0 if data["verification"]["verified"] and not failed else 3), err
    for r in failed:
        assert f"FAILED {r['controller']} {r['reference']} {r['scenario']}: {r['failed']}" in out
    assert data["problem"]["name"] == name and data["synthesis"]["eps"] == pytest.approx(problem.design().eps)
    for f in data["files"]["figures"]:
        assert (folder / f["file"]).read_bytes()[:8] == PNG_SIGNATURE
    assert ("paper's eq. (21)" in out) == (name == "index_table")      # paper wording only for the paper
    code, out, _ = _run(["verify", name, "--out", str(tmp_path / "v"), "--json"], capsys)
    assert code == 0 and json.loads(out)["verification"]["verified"] is True
    assert json.loads((tmp_path / "v" / "verification.json").read_text()) == json.loads(out)
    code, _, _ = _run(["export", name, "--out", str(tmp_path / "e")], capsys)
    assert code == 0 and (tmp_path / "e" / "controller.c").is_file() and (tmp_path / "e" / "controller.h").is_file()
    code, out, err = _run(["simulate", name, "--out", str(tmp_path / "s"), "--json"], capsys)
    if code == 3:                      # the exact simulator refused the run: the reason, no files
        assert "simulation FAILED:" in err and err.count("\n") == 1 and failed and not (tmp_path / "s").exists()
        return
    assert code == 0
    sim = json.loads(out)
    csv_file = tmp_path / "s" / sim["files"][0]
    table = np.loadtxt(csv_file, delimiter=",", skiprows=1)
    res = hinfopt.simulate(problem, problem.design(), reference=sim["reference"], scenario=sim["scenario"])
    theta = [i for i, c in enumerate(sim["csv_columns"]) if c.startswith("theta")]
    np.testing.assert_array_equal(table[:, theta], np.asarray(res.theta).reshape(len(res.t), -1))  # the angle
    assert (tmp_path / "s" / sim["files"][1]).read_bytes()[:8] == PNG_SIGNATURE


def test_paper_wording_only_for_the_paper(tmp_path, capsys):
    text = report._problem_source_text(PAPER).replace('name = "index_table"', 'name = "my_table"')
    f = tmp_path / "my_table.toml"
    f.write_text(text)
    code, out, _ = _run(["design", str(f), "--no-simulate", "--out", str(tmp_path / "o")], capsys)
    md = (tmp_path / "o" / "report.md").read_text()
    assert code == 0 and "](loop_shape.png)" in md and "companion form:" in out
    for text in (out, md):
        assert "paper's eq" not in text and "paper eq" not in text and "Choi & Kim 1996, Fig" not in text


def test_simulate_pid_and_units(tmp_path, capsys):
    code, out, _ = _run(["simulate", "--controller", "pid", "--reference", "trajectory", "--scenario", "load",
                         "--no-figures", "--out", str(tmp_path)], capsys)
    assert code == 0
    res = hinfopt.simulate(PAPER, PAPER.pid, reference="trajectory", scenario="load")
    assert f"max_abs_error          {res.metrics['max_abs_error']:>11.5g}  rad" in out
    assert (tmp_path / "simulate-pid-trajectory-load.csv").is_file()
    code, _, err = _run(["simulate", "--scenario", "nope", "--out", str(tmp_path)], capsys)
    assert code == 2 and "'nope'" in err and "known scenarios" in err


def test_check_prints_the_resolved_problem(capsys):
    code, out, _ = _run(["check"], capsys)
    assert code == 0 and "valid problem 'index_table'" in out and "[scenarios.load]" in out
    assert "time_constant_scale = 1.7" in out and "  static = 0.008" in out       # friction resolved
    code, out, _ = _run(["check", "--json"], capsys)
    data = json.loads(out)
    assert code == 0 and data["problem"]["name"] == "index_table"


def test_problems_lists_the_builtins(capsys):
    code, out, _ = _run(["problems"], capsys)
    assert code == 0
    for name in builtin_problems():
        assert any(line.startswith(name + " ") and hinfopt.load_problem(name).description in line
                   for line in out.splitlines())
    code, out, _ = _run(["problems", "--json"], capsys)
    assert [p["name"] for p in json.loads(out)["problems"]] == list(builtin_problems())


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"hinfopt {hinfopt.__version__}"
    for command in list(cli.COMMANDS):
        with pytest.raises(SystemExit) as exc:
            cli.main([command, "--help"])
        out = capsys.readouterr().out
        assert exc.value.code == 0 and out.startswith(f"usage: hinfopt {command}") and "\x1b" not in out
    assert cli.main([]) == 2


# ------------------------------------------------------------------- bad input
BAD_FILES = {
    "missing_section": ("[problem]\nname = 'x'\n", "[plant]"),
    "wrong_type": (None, "plant.gain"),
    "negative_time_constant": (None, "plant.time_constant"),
    "not_toml": ("[plant\ngain = 1\n", "TOML"),
    "unknown_key": (None, "colour"),
    "misspelt_key": (None, "gian"),
    "empty": ("", "[problem]"),
}


def _bad_text(case: str) -> str:
    text = report._problem_source_text(PAPER)
    if case == "wrong_type":
        return text.replace("gain = 1.52 ", 'gain = "fast" ')
    if case == "negative_time_constant":
        return text.replace("time_constant = 0.009", "time_constant = -0.009")
    if case == "unknown_key":
        return text.replace("[plant]\n", "[plant]\ncolour = 1\n")
    if case == "misspelt_key":
        return text.replace("gain = 1.52 ", "gian = 1.52 ")
    raise KeyError(case)


@pytest.mark.parametrize("case", sorted(BAD_FILES) + ["directory"])
def test_bad_problem_file_is_one_clean_line(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    if case == "directory":
        target, needle = tmp_path / "problem_dir", "problem_dir"
        target.mkdir()
    else:
        text, needle = BAD_FILES[case]
        target = tmp_path / f"{case}.toml"
        target.write_text(_bad_text(case) if text is None else text)
    code, out, err = _run(["design", str(target)], capsys)
    assert code == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err and out == ""
    assert str(target.name) in err and needle in err, err
    assert not (tmp_path / "hinfopt-out").exists()          # no report for bad input


def test_unknown_problem_is_a_clean_error(capsys):
    code, _, err = _run(["design", "no_such_problem"], capsys)
    assert code == 2 and "no built-in problem 'no_such_problem'" in err and "index_table" in err
    assert "Traceback" not in err


def test_a_numpy_failure_is_an_internal_error_not_bad_input(monkeypatch, tmp_path, capsys):
    def broken(problem, design):
        np.concatenate([np.zeros((1, 1)), np.zeros((1, 2))], axis=0)    # ValueError raised inside numpy
    monkeypatch.setattr(report, "verify_running", broken)
    code, _, err = _run(["design", "--out", str(tmp_path)], capsys)
    assert code == 1 and "internal error: ValueError" in err


# ------------------------------------------------------------------- processes and pipes
def test_python_dash_m_and_closed_pipe(tmp_path):
    """`python -m hinfopt design | head -1`: the reader is gone before the output is written."""
    proc = subprocess.Popen([sys.executable, "-m", "hinfopt", "design", "--no-simulate", "--no-figures",
                             "--out", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()                        # closed early, as `head` does after its line
    err = proc.stderr.read()
    assert proc.wait(timeout=300) in (0, 141) and err == b""
    assert (tmp_path / "report.json").is_file()
    run = subprocess.run(f"{sys.executable} -m hinfopt design --no-simulate --no-report | head -1", shell=True,
                         capture_output=True, text=True, timeout=300)
    assert run.stdout.startswith("hinfopt design — problem 'index_table'") and run.stderr == ""


# ------------------------------------------------------------------- tune (slow: kept to one run)
def test_tune_writes_the_tuned_problem_report_and_code(tmp_path, capsys):
    code, out, err = _run(["tune", "--out", str(tmp_path), "--no-figures"], capsys)
    assert code == 0, out + err
    assert "tune: SUCCESS" in out and "specs met: start" in out
    assert "fastest controller pole (<= pole_nyquist_fraction * pi/Ts)" in out   # rows named by their quantity
    assert "Ipopt" not in out and "it/s" not in err             # no IPOPT chatter on stdout; no bar (not a tty)
    data = json.loads((tmp_path / "report.json").read_text())
    t = data["tuning"]
    assert data["command"] == "tune" and t["success"] is True
    tuned = tmp_path / "index_table_tuned.toml"
    back = hinfopt.load_problem(tuned)
    tomllib.loads(tuned.read_text())
    assert back.parameters() == pytest.approx(t["params"]) and back.synthesis.eps == t["eps"]
    # the tuned file gives the tuned design: its discretized K equals the report's controller
    Kd = report.state_space_from_dict(data["controller"]["discrete"])
    Kb = hinfopt.discretize(back.design().K, back.Ts)
    w = np.geomspace(1, 0.9 * np.pi / back.Ts, 40)
    np.testing.assert_allclose(_resp(Kb, w), _resp(Kd, w), rtol=1e-12)
    assert data["synthesis"]["eps"] == t["eps"] and data["synthesis"]["eps"] != PAPER.synthesis.eps
    assert (tmp_path / "controller.c").is_file() and (tmp_path / "controller.h").is_file()


# ------------------------------------------------------------------- sweep
def test_sweep_writes_csv_plot_and_json_with_the_evaluated_numbers(tmp_path, capsys):
    code, out, _ = _run(["sweep", "--grid", "W1.kp=60,80", "--grid", "eps=0.5", "--out", str(tmp_path), "--json"],
                        capsys)
    assert code == 0
    data = json.loads(out)
    assert [r["inputs"] for r in data["rows"]] == [{"W1.kp": 60.0, "eps": 0.5}, {"W1.kp": 80.0, "eps": 0.5}]
    for r in data["rows"]:             # second route: the problem's own design and evaluation at that point
        ev = PAPER.evaluate(PAPER.design_with(r["inputs"]))
        assert r["objective"] == ev.objective and r["specs_met"] == ev.specs_met
    table = np.genfromtxt(tmp_path / "sweep.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(table["objective_rad"], [r["objective"] for r in data["rows"]])
    assert (tmp_path / "sweep.png").read_bytes()[:8] == PNG_SIGNATURE
    assert json.loads((tmp_path / "sweep.json").read_text()) == data


@pytest.mark.parametrize("grid, needle", [("W1.kp", "is not NAME=v1,v2"), ("W1.kp=a,b", "is not NAME=v1,v2"),
                                          ("W1.kpp=1,2", "W1.kp")])
def test_sweep_bad_grid_is_one_line(grid, needle, tmp_path, capsys):
    code, _, err = _run(["sweep", "--grid", grid, "--out", str(tmp_path)], capsys)
    assert code == 2 and needle in err and err.count("\n") == 1 and not (tmp_path / "sweep.json").exists()


# ------------------------------------------------------------------- two degrees of freedom
def test_two_dof_design_simulate_verify_export(tmp_path, capsys):
    src = "index_table_2dof"
    out = tmp_path / "out"
    code, text, err = _run(["design", src, "--no-figures", "--out", str(out)], capsys)
    data = json.loads((out / "report.json").read_text())
    assert code == (0 if data["verification"]["verified"] else 3), err
    assert "2-DOF vs 1-DOF" in text and "H-inf 2-DOF" in text and "H-inf 1-DOF" in text
    assert "u = K_r r - K_y y" in text
    head = (out / "controller.h").read_text()
    assert "hinfopt_controller_step(hinfopt_controller_state *s, double r, double y, double dr, double ddr)" in head
    # export from the report.json and from the problem: the same C code
    code, _, _ = _run(["export", str(out / "report.json"), "--out", str(tmp_path / "a")], capsys)
    assert code == 0
    code, text, _ = _run(["export", src, "--out", str(tmp_path / "b")], capsys)
    assert code == 0 and "2-DOF controller, step(r, y, dr, ddr)" in text
    assert (tmp_path / "a" / "controller.c").read_text() == (tmp_path / "b" / "controller.c").read_text()
    code, text, _ = _run(["simulate", src, "--no-figures", "--out", str(tmp_path / "s")], capsys)
    assert code == 0 and "H-inf 2-DOF" in text
    csv_file = next((tmp_path / "s").glob("*.csv"))
    assert "uff (V)" in csv_file.read_text().splitlines()[0]
    code, text, _ = _run(["verify", src, "--out", str(tmp_path / "v")], capsys)
    v = json.loads((tmp_path / "v" / "verification.json").read_text())
    assert code == (0 if v["verification"]["verified"] else 3) and v["verification"]["continuous"]["verified"]
