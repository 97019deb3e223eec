"""Command line: output, JSON, and one-line errors with exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import tomli_w

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.errors import ParameterError

from .conftest import hang_guard, one_line_error, run_cli

#: A coarse step and a slow control rate: the runs these tests start are short.
QUICK = ["--dt", "0.002", "--rate", "250", "--no-progress"]
P = RobotParams()


def test_reproduce_table(capsys):
    code, out, err = run_cli(capsys, "reproduce")
    assert code == 0 and not err
    assert "mu1" in out and "k5_slow" in out and "erratum" in out


def test_reproduce_json(capsys):
    code, out, _ = run_cli(capsys, "reproduce", "--json")
    assert code == 0
    rows = json.loads(out)
    assert {tuple(sorted(r)) for r in rows} == {("computed", "name", "note", "paper", "status")}
    names = {r["name"] for r in rows}
    assert {"mu1", "mu2", "a_alpha", "a_beta", "chi", "alpha_range"} <= names
    assert {f"k{i}_{s}" for i in range(1, 6) for s in ("fast", "slow")} <= names
    assert {r["status"] for r in rows} <= {"match", "erratum"}


def test_params_round_trip(tmp_path, capsys):
    path = tmp_path / "robot.toml"
    code, out, _ = run_cli(capsys, "params", "--out", str(path))
    assert code == 0 and path.exists()
    code, out, _ = run_cli(capsys, "params", "--params", str(path), "--json")
    assert json.loads(out)["parameters"] == RobotParams().to_dict()
    code, out, _ = run_cli(capsys, "reproduce", "--params", str(path), "--json")
    assert code == 0


def test_design(capsys):
    code, out, _ = run_cli(capsys, "design", "--k4-zero", "--json")
    res = json.loads(out)
    assert res["chi"] == pytest.approx(0.834855, abs=1e-6)
    # eigenvalues of the stiff fast loop are computed to ~1e-6 (see test_design)
    assert res["poles_achieved"] == pytest.approx(res["poles_requested"], rel=1e-5)
    code, out, _ = run_cli(capsys, "design", "--poles", "-2,-3,-4,-5,-6")
    assert code == 0 and "k1 =" in out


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
    one_line_error(*run_cli(capsys, "reproduce", "--params", str(path)), *fragments, quiet=True)


def test_missing_key_and_missing_file(tmp_path, capsys):
    data = RobotParams().to_dict()
    del data["J"]
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(data))
    one_line_error(
        *run_cli(capsys, "design", "--params", str(path)), "missing key", "'J'", quiet=True
    )
    one_line_error(
        *run_cli(capsys, "reproduce", "--params", str(tmp_path / "nope.toml")),
        "cannot read",
        quiet=True,
    )
    path.write_text("R = [")
    one_line_error(
        *run_cli(capsys, "params", "--params", str(path)), "not a valid TOML", quiet=True
    )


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
    one_line_error(*run_cli(capsys, *argv), *fragments, quiet=True)


def test_k4_zero_refused_for_short_robot(tmp_path, capsys):
    path = tmp_path / "short.toml"
    path.write_text(tomli_w.dumps({**RobotParams().to_dict(), "l": 0.2, "a": 0.1}))
    one_line_error(
        *run_cli(capsys, "design", "--k4-zero", "--params", str(path)),
        "criterion (4.6) fails",
        quiet=True,
    )


def test_params_out_creates_missing_folders_and_leaves_nothing_on_failure(tmp_path, capsys):
    target = tmp_path / "new" / "dir" / "robot.toml"
    code, out, err = run_cli(capsys, "params", "--out", str(target))
    assert code == 0 and f"wrote {target}" in out
    assert (
        RobotParams.from_mapping(__import__("tomllib").loads(target.read_text())) == RobotParams()
    )
    (tmp_path / "file").write_text("")
    code, _out, err = run_cli(
        capsys, "params", "--out", str(tmp_path / "file" / "x" / "robot.toml")
    )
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
    code, out, err = run_cli(
        capsys, "simulate", "--controller", "paper-slow", "--alpha0", "0.002", "--out", str(out_dir)
    )
    assert code == 0, err
    assert "converged" in out
    for name in ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png"):
        assert (out_dir / name).stat().st_size > 0
    summary = json.loads((out_dir / "summary.json").read_text())
    assert "converged" in json.dumps(summary)


def test_simulate_unrecoverable_start_reports_outcome(tmp_path, capsys):
    code, out, _ = run_cli(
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
    one_line_error(*run_cli(capsys, *argv, "--out", str(tmp_path / "x")), *fragments, quiet=True)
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
    one_line_error(*run_cli(capsys, *argv), fragment, quiet=True)


def test_usage_errors_use_the_documented_prefix(capsys):
    code, _, err = run_cli(capsys, "design", "--poles", "x")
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

    code, _, err = run_cli(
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


# ----------------------------- refusals leave nothing, messages name what was given
def test_a_failed_render_leaves_the_older_set_untouched(tmp_path, capsys, monkeypatch):
    import equilibrist.viz.region_plot as rp

    argv = ["region", "slice", "--x", "alpha:-0.004:0.004:3", "--y", "beta:-0.1:0.1:3"]
    argv += ["--duration", "2", "--out", str(tmp_path), *QUICK]
    assert main(argv) == 0
    before = {n: (tmp_path / n).read_bytes() for n in ("slice.csv", "slice.json", "slice.png")}
    capsys.readouterr()

    def broken(*a, **k):
        raise ParameterError("the picture cannot be drawn")

    monkeypatch.setattr(rp, "slice_png", broken)
    argv[3] = "alpha:-0.006:0.006:4"  # another run: new CSV and JSON would differ
    assert main(argv) == 2
    assert {n: (tmp_path / n).read_bytes() for n in before} == before


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["region", "slice", "--rate", "3000"], "`--rate` must be such that"),
        (["region", "montecarlo", "--rate", "100", "--delay", "1000000000"], "`--delay`"),
        (["region", "slice", "--duration", "1e9"], "`--duration` must be at most"),
        (["region", "montecarlo", "--scheduler", "not an address"], "`--scheduler` must be"),
        (["region", "slice", "--scheduler", "tls://127.0.0.1:1"], "tls:// needs TLS"),
        (["compare", "--rate", "3000"], "`--rate` must be a finite rate"),
        (["compare", "--n-box", "0"], "`--n-box` must be"),
    ],
)
def test_refused_runs_leave_no_folder(tmp_path, capsys, argv, fragment):
    out = tmp_path / "deep" / "out"
    one_line_error(*run_cli(capsys, *argv, "--out", str(out), "--no-progress"), fragment)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "folder", "huge"])
def test_params_must_be_a_regular_file_of_sane_size(tmp_path, capsys, kind):
    if kind == "dev-zero":
        path = "/dev/zero"
    elif kind == "fifo":
        path = str(tmp_path / "pipe")
        os.mkfifo(path)
    elif kind == "folder":
        path = str(tmp_path)
    else:
        path = str(tmp_path / "big.toml")
        with open(path, "wb") as fh:
            fh.truncate(5 << 20)
    # /dev/zero never ends and a FIFO without a writer blocks on open: the hang guard (not
    # a speed assertion) turns a reader that waits forever into a failure
    with hang_guard(300):
        line = one_line_error(*run_cli(capsys, "reproduce", "--params", path), "`--params`")
    assert "regular file" in line or "at most" in line


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["simulate", "--duration", "1e9"], "`--duration` must be in (0, 3600]"),
        (["simulate", "--duration", "3000", "--dt", "1e-9"], "`--duration` must be at most"),
        (["region", "slice", "--rate", "3000"], "`--rate` must be such that 1/(rate dt)"),
        (["region", "slice", "--rate", "100", "--delay", "-1"], "`--delay` must be an integer"),
    ],
)
def test_messages_name_the_option_given(tmp_path, capsys, argv, fragment):
    one_line_error(*run_cli(capsys, *argv, "--out", str(tmp_path / "o")), fragment)


def test_a_huge_mass_is_blamed_not_the_poles(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text(tomli_w.dumps({**P.to_dict(), "M": 1e100}))
    line = one_line_error(*run_cli(capsys, "design", "--params", str(path)))
    assert "`M` must be in [1e-06, 1e+06]" in line and "poles" not in line


def test_the_first_compilation_is_announced(capsys, monkeypatch):
    import equilibrist.sim.warmup as warmup
    from equilibrist.cli._common import announce_compile

    done = []
    monkeypatch.setattr(warmup, "compiled_ready", lambda n=1, method="rk4": False)
    monkeypatch.setattr(warmup, "compile_worker", lambda m, par: done.append((m, par)))
    monkeypatch.setattr(warmup, "_compile_elsewhere", lambda method: None)
    announce_compile(n_trajectories=1000, method="tsit5")
    err = capsys.readouterr().err
    assert "compiling the simulation core for error-controlled Tsit5 steps" in err
    assert "compiled the simulation core in" in err
    assert done == [("tsit5", False), ("tsit5", True)]  # ahead of the work, both workers
    monkeypatch.setattr(warmup, "compiled_ready", lambda n=1, method="rk4": True)
    announce_compile()
    assert capsys.readouterr().err == ""


def _toml(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _cases(tmp_path):
    good = tomli_w.dumps(P.to_dict())
    files = {
        "neg": _toml(tmp_path, "neg.toml", good.replace("R = 0.05", "R = -0.05")),
        "notoml": _toml(tmp_path, "x.toml", "R = [\n"),
        "unknown": _toml(tmp_path, "u.toml", good + "\nfoo = 1\n"),
        "tol": _toml(tmp_path, "t.toml", good + "\n[tolerance]\nM = 1.5\n"),
        "binary": _toml(tmp_path, "b.toml", "\x00\xff\xfe"),
        "empty": _toml(tmp_path, "e.toml", ""),
    }
    (tmp_path / "afile").write_text("")
    blocked = str(tmp_path / "afile" / "sub")
    commands = {
        "demo": ["demo", "--no-animation"],
        "reproduce": ["reproduce"],
        "params": ["params"],
        "design": ["design"],
        "simulate": ["simulate", "--duration", "0.05", "--no-plot"],
        "slice": ["region", "slice", "--x", "alpha:-0.001:0.001:2", "--y", "beta:0:0.01:2"],
        "bisect": ["region", "bisect", "--direction", "alpha=1"],
        "montecarlo": ["region", "montecarlo", "--n", "4"],
        "table": ["region", "table"],
        "compare": ["compare", "--no-progress", "--controllers", "paper-slow"],
        "manoeuvre": ["manoeuvre", "transfer", "--no-plot"],
        "robust": ["robust", "--n", "4", "--controllers", "lqr"],
        "robust-design": ["robust-design", "--no-store"],
        "experiment": ["experiment", "--no-plot"],
        "export-c": ["export-c", "--rate", "200"],
        "export-mjcf": ["export-mjcf"],
        "hil": ["hil", "--duration", "0.1"],
    }
    writes = {"demo", "simulate", "slice", "bisect", "montecarlo", "table", "compare"}
    writes |= {"manoeuvre", "robust", "robust-design", "experiment", "export-c", "export-mjcf"}
    writes |= {"hil"}
    for name, base in commands.items():
        for f in files.values():
            yield name, [*base, "--params", f]
        if name in writes:
            yield name, [*base, "--out", blocked]
    yield "simulate", ["simulate", "--alpha0", "nan"]
    yield "simulate", ["simulate", "--controller", "lqr,paper-slow"]
    yield "simulate", ["simulate", "--gains", "1,2"]
    yield (
        "simulate",
        ["simulate", "--measurement", "camera", "--rate", "100", "--camera-deltas", "1,2,3"],
    )
    yield "slice", ["region", "slice", "--x", "alpha:1:0:3"]
    yield "slice", ["region", "slice", "--base", "gamma=1"]
    yield "montecarlo", ["region", "montecarlo", "--box", "alpha=0:1:2"]
    yield "montecarlo", ["region", "montecarlo", "--n", "-5"]
    yield "bisect", ["region", "bisect", "--tolerance", "nan"]
    yield "table", ["region", "table", "--controllers", "mpc"]
    yield "compare", ["compare", "--scenarios", "moon"]
    yield "compare", ["compare", "--max-hours", "-1"]
    yield "design", ["design", "--poles", "-1,-1,-1,-1,-1"]
    yield "design", ["design", "--poles=1e400,-2,-3,-4,-5"]
    yield "params", ["params", "--out", str(tmp_path)]  # a folder where a file goes
    yield "manoeuvre", ["manoeuvre", "move", "--to", "5"]
    yield "manoeuvre", ["manoeuvre", "move", "--hold", "-1"]
    yield "manoeuvre", ["manoeuvre", "slide", "--beta-dot", "100"]
    yield "manoeuvre", ["manoeuvre", "tilt", "--alpha", "1"]
    yield "manoeuvre", ["manoeuvre", "transfer", "--controller", "mpc"]
    yield "robust", ["robust", "--controllers", "moon"]
    yield "robust", ["robust", "--tolerance", "1.5"]
    yield "robust", ["robust", "--sweep", "0.1,abc"]
    yield "robust-design", ["robust-design", "--tolerance", "-0.1"]
    yield "experiment", ["experiment", "--rate", "-1"]
    yield "experiment", ["experiment", "--band", "1,0.1"]
    yield "identify", ["identify", str(tmp_path / "missing.csv")]
    yield "identify", ["identify", files["neg"]]  # not a log
    nan_log = tmp_path / "nan.csv"
    nan_log.write_text("t,u,alpha,beta,phi_dot\n0,0,nan,0,0\n0.005,0,0,0,0\n")
    yield "identify", ["identify", str(nan_log)]
    yield "export-c", ["export-c", "--rate", "0"]
    yield "export-c", ["export-c", "--rate", "200", "--controller", "mpc"]
    yield "export-mjcf", ["export-mjcf", "--timestep", "0"]
    yield "hil", ["hil", "--listen", "999.1.1.1:0"]
    yield "hil", ["hil", "--listen", "127.0.0.1:99999"]


@pytest.mark.slow
def test_malformed_inputs_across_every_command(tmp_path, capsys):
    work = tmp_path / "work"
    work.mkdir()
    cases = list(_cases(tmp_path))
    assert len(cases) >= 80
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for name, argv in cases:
        cwd = os.getcwd()
        os.chdir(work)  # default output folders would appear here
        try:
            code = main(argv)
        finally:
            os.chdir(cwd)
        out, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert code == 2, (name, argv, out, err)
        assert len(lines) == 1 and lines[0].startswith("equilibrist: error: "), (argv, err)
        assert "Traceback" not in err and "wrote" not in out, argv
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
