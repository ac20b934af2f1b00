"""The command line: `hinfopt design` on the built-in problem, and clean errors."""

import subprocess
import sys

from hinfopt.cli import main


def test_design_prints_the_paper_numbers(capsys):
    assert main(["design"]) == 0
    out = capsys.readouterr().out
    assert "eps_max = 0.712088" in out                   # DESIGN.md independent value
    assert "eps     = 0.530000" in out
    assert "-360.91197" in out and "-105.17238" in out   # K poles (DESIGN.md: -360.9, -105.2)
    assert "phase margin 78.96 deg" in out               # DESIGN.md: 79.0 deg
    assert "a = [ 1.       -1.279275  0.380224]" in out  # DESIGN.md: 1, -1.279, 0.380
    assert "verified: yes" in out and "status optimal" in out     # the LMI certificates
    assert "step        nominal      steady_state_error" in out   # the simulation table
    assert "H-inf" in out and "PID" in out


def test_unknown_problem_is_a_clean_error(capsys):
    assert main(["design", "no_such_problem"]) == 2
    err = capsys.readouterr().err
    assert "no built-in problem 'no_such_problem'" in err and "index_table" in err
    assert "Traceback" not in err


def test_bad_problem_file_is_a_clean_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\ngain = -1.0\n")
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err


def test_python_dash_m_entry_point():
    run = subprocess.run([sys.executable, "-m", "hinfopt", "design", "--no-simulate"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "eps_max = 0.712088" in run.stdout


def test_design_exports_c(tmp_path, capsys):
    target = tmp_path / "servo.c"
    assert main(["design", "--no-simulate", "--export-c", str(target)]) == 0
    assert "hinfopt_controller_step" in target.read_text()
    assert f"written to {target}" in capsys.readouterr().out


def test_tune_command(capsys):
    assert main(["tune", "--quiet", "--max-iter", "100"]) == 0
    out = capsys.readouterr().out
    assert "tune: SUCCESS" in out and "specs met" in out


def test_export_to_a_folder_is_a_clean_error(tmp_path, capsys):
    assert main(["design", "--no-simulate", "--export-c", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and "Traceback" not in err


def test_design_exit_status_gates_on_verification(monkeypatch, capsys):
    import dataclasses
    import hinfopt.verification as ver
    real = ver.verify
    monkeypatch.setattr(ver, "verify", lambda d: dataclasses.replace(real(d), verified=False, reason="forced"))
    assert main(["design", "--no-simulate"]) == 3
    assert "verified: NO — forced" in capsys.readouterr().out
