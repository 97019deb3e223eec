"""Command line: output, JSON, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import tomli_w

from equilibrist import RobotParams
from equilibrist.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_reproduce_table(capsys):
    code, out, err = _run(capsys, "reproduce")
    assert code == 0 and not err
    assert "mu1" in out and "k5_slow" in out and "erratum" in out


def test_reproduce_json(capsys):
    code, out, _ = _run(capsys, "reproduce", "--json")
    assert code == 0
    rows = json.loads(out)
    assert {tuple(sorted(r)) for r in rows} == {("computed", "name", "note", "paper", "status")}
    names = {r["name"] for r in rows}
    assert {"mu1", "mu2", "a_alpha", "a_beta", "chi", "alpha_range"} <= names
    assert {f"k{i}_{s}" for i in range(1, 6) for s in ("fast", "slow")} <= names
    assert {r["status"] for r in rows} <= {"match", "erratum"}


def test_params_round_trip(tmp_path, capsys):
    path = tmp_path / "robot.toml"
    code, out, _ = _run(capsys, "params", "--out", str(path))
    assert code == 0 and path.exists()
    code, out, _ = _run(capsys, "params", "--params", str(path), "--json")
    assert json.loads(out)["parameters"] == RobotParams().to_dict()
    code, out, _ = _run(capsys, "reproduce", "--params", str(path), "--json")
    assert code == 0


def test_design(capsys):
    code, out, _ = _run(capsys, "design", "--k4-zero", "--json")
    res = json.loads(out)
    assert res["chi"] == pytest.approx(0.834855, abs=1e-6)
    # eigenvalues of the stiff fast loop are computed to ~1e-6 (see test_design)
    assert res["poles_achieved"] == pytest.approx(res["poles_requested"], rel=1e-5)
    code, out, _ = _run(capsys, "design", "--poles", "-2,-3,-4,-5,-6")
    assert code == 0 and "k1 =" in out


def _assert_one_line_error(code, out, err, *fragments):
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


@pytest.mark.parametrize(
    ("content", "fragments"),
    [
        ({"R": -1.0}, ["`R` must be > 0", "-1.0"]),
        ({"c1": 0.0}, ["`c1` must be nonzero"]),
        ({"gamma": -300.0}, ["gamma*"]),
        ({"bogus": 1.0}, ["unknown key", "'bogus'"]),
        ({"m": "three"}, ["`m` must be a real number", "'three'"]),
    ],
)
def test_bad_parameter_files(tmp_path, capsys, content, fragments):
    data = {**RobotParams().to_dict(), **content}
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    _assert_one_line_error(*_run(capsys, "reproduce", "--params", str(path)), *fragments)


def test_missing_key_and_missing_file(tmp_path, capsys):
    data = RobotParams().to_dict()
    del data["J"]
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    _assert_one_line_error(*_run(capsys, "design", "--params", str(path)), "missing key", "'J'")
    _assert_one_line_error(
        *_run(capsys, "reproduce", "--params", str(tmp_path / "nope.toml")), "cannot read"
    )
    path.write_text("R = [")
    _assert_one_line_error(*_run(capsys, "params", "--params", str(path)), "not a valid TOML")


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["reproduce", "--bogus"], ["unrecognized arguments", "--bogus"]),
        (["frobnicate"], ["invalid choice", "frobnicate"]),
        ([], ["required"]),
        (["design", "--poles", "-1,-2"], ["expected 5 finite comma-separated poles"]),
        (["design", "--poles", "-1,-1,-2,-3,-4"], ["distinct"]),
        (["design", "--poles", "1,2,3,4,5"], ["negative"]),
        (["design", "--poles", "a,b"], ["comma-separated poles"]),
    ],
)
def test_bad_options(capsys, argv, fragments):
    _assert_one_line_error(*_run(capsys, *argv), *fragments)


def test_k4_zero_refused_for_short_robot(tmp_path, capsys):
    path = tmp_path / "short.toml"
    path.write_text(tomli_w.dumps({**RobotParams().to_dict(), "l": 0.2, "a": 0.1}))
    _assert_one_line_error(
        *_run(capsys, "design", "--k4-zero", "--params", str(path)), "criterion (4.6) fails"
    )


def test_params_out_creates_missing_folders_and_leaves_nothing_on_failure(tmp_path, capsys):
    target = tmp_path / "new" / "dir" / "robot.toml"
    code, out, err = _run(capsys, "params", "--out", str(target))
    assert code == 0 and f"wrote {target}" in out
    assert (
        RobotParams.from_mapping(__import__("tomllib").loads(target.read_text())) == RobotParams()
    )
    (tmp_path / "file").write_text("")
    code, _out, err = _run(capsys, "params", "--out", str(tmp_path / "file" / "x" / "robot.toml"))
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "new"]


def test_console_script_subprocess(tmp_path):
    """The installed entry point: exit code 2, one line, no traceback."""
    path = tmp_path / "bad.toml"
    path.write_text("R = -1\n")
    proc = subprocess.run(
        [sys.executable, "-m", "equilibrist", "reproduce", "--params", str(path)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "Traceback" not in proc.stderr


def test_simulate_recovers_and_writes_files(tmp_path, capsys):
    out_dir = tmp_path / "run"
    code, out, err = _run(
        capsys, "simulate", "--controller", "paper-slow", "--alpha0", "0.002", "--out", str(out_dir)
    )
    assert code == 0, err
    assert "converged" in out
    for name in ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png"):
        assert (out_dir / name).stat().st_size > 0
    summary = json.loads((out_dir / "summary.json").read_text())
    assert "converged" in json.dumps(summary)


def test_simulate_unrecoverable_start_reports_outcome(tmp_path, capsys):
    code, out, _ = _run(
        capsys, "simulate", "--alpha0", "0.15", "--duration", "3", "--out", str(tmp_path / "r")
    )
    assert code == 0
    assert "floor" in out


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["simulate", "--dt", "-1"], ["`--dt`", "-1"]),
        (["simulate", "--controller", "bogus"], ["--controller", "bogus"]),
        (["simulate", "--controller", "-1,2"], ["--controller"]),
        (["simulate", "--duration", "nan"], ["--duration"]),
    ],
)
def test_simulate_bad_options(tmp_path, capsys, argv, fragments):
    _assert_one_line_error(*_run(capsys, *argv, "--out", str(tmp_path / "x")), *fragments)
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["design", "--poles", ",,,"], "comma-separated poles"),
        (["design", "--poles", "-1e300,-2,-3,-4,-5"], "cannot be realised"),
        (["design", "--k4-zero", "--poles", "-1e-300,-2e-300,-3e-300,-4e-300,-5e-300"], "chi"),
        (["params", "--params", ""], "`--params` must name a TOML robot file"),
        (["params", "--out", ""], "`--out` must be a file path"),
    ],
)
def test_degenerate_inputs_are_refused(capsys, argv, fragment):
    _assert_one_line_error(*_run(capsys, *argv), fragment)


def test_usage_errors_use_the_documented_prefix(capsys):
    code, _, err = _run(capsys, "design", "--poles", "x")
    assert code == 2 and err.startswith("equilibrist: error: design: argument --poles")


def test_help_lists_exactly_the_registered_controllers(capsys):
    from equilibrist.registry import controller_names

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name in controller_names():
        assert f"{name}:" in text
    with pytest.raises(SystemExit):
        main(["region", "slice", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "lqr:" in text and "mpc:" not in text  # the batched engine runs linear laws


def test_a_name_means_the_same_everywhere(tmp_path, capsys):
    # simulate --controller lqr and compare/region use one registry: the continuous LQR
    from equilibrist.design.lqr import lqr

    code, _, err = _run(
        capsys,
        "simulate",
        "--controller",
        "lqr",
        "--duration",
        "0.01",
        "--no-plot",
        "--out",
        str(tmp_path),
    )
    assert code == 0, err
    gains = json.loads((tmp_path / "summary.json").read_text())["trajectories"][0]["gains"]
    assert gains == pytest.approx(list(lqr(RobotParams()).gains), rel=1e-15)
