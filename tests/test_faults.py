"""Issue 10: nothing lost, nothing wrong, never a traceback.

Each test reproduces one of the defects found under faults and bad input (the item
number is in the test's name) and asserts the mechanism that now prevents its class;
the table at the end runs malformed inputs across every command.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import tomli_w

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.errors import ParameterError
from equilibrist.region.tasks import SCALE_FLOOR, bracket_boundary

P = RobotParams()
FAST = ["--dt", "0.002", "--rate", "250", "--no-progress"]


def _run(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code, out, err, *fragments):
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("equilibrist: error: ") and "Traceback" not in err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


# ------------------------------------------------------------------ item 2: bisection
@pytest.mark.parametrize("s_max", [1.0, 1e3, 1e6])
def test_02_the_bracket_is_bisected_whatever_s_max(s_max):
    boundary = 1.9e-5

    def labels_of(states):
        return np.where(np.abs(states[:, 1]) < boundary, 1, 3).astype(np.int8)  # beta

    direction = np.zeros((1, 6))
    direction[0, 1] = 1.0
    lo, hi, code, steps = bracket_boundary(labels_of, direction, s_max=s_max, tolerance=1e-3)
    assert lo[0] < boundary <= hi[0] and hi[0] - lo[0] <= 1e-3 * hi[0]
    assert code[0] == 3 and steps <= 60
    # a controller that recovers nothing ends at the absolute floor, not at 1e-9 s_max
    lo, hi, _, _ = bracket_boundary(
        lambda s: np.full(len(s), 3, np.int8), direction, s_max=s_max, tolerance=1e-3
    )
    assert lo[0] == 0.0 and hi[0] <= 2 * SCALE_FLOOR


def test_02_s_max_beyond_the_physical_range_is_refused(tmp_path, capsys):
    line = _one_line(
        *_run(capsys, ["region", "bisect", "--s-max", "1e6", "--out", str(tmp_path / "o"), *FAST])
    )
    assert "`--s-max` = 1e+06 puts alpha at 1e+06 rad" in line and "1.5708" in line
    assert not (tmp_path / "o").exists()
    from equilibrist.region import RunConfig, largest_recoverable

    cfg = RunConfig(params=P, gains=(0.0,) * 5)
    with pytest.raises(ParameterError, match="`s_max` = 2 puts alpha at 2 rad"):
        largest_recoverable(cfg, np.eye(6)[:1], s_max=2.0, progress=False)


# --------------------------------------------------------------- item 5: horizons
def test_05_default_horizon_follows_the_controller(tmp_path, capsys):
    from equilibrist.region.theory import default_horizon
    from equilibrist.registry import design_gains

    conv = {"tol": 1e-3, "tol_phi_dot": 1e-2, "hold_time": 0.5}
    h, settle = default_horizon(P, design_gains("paper-slow", P), **conv)
    assert h == 59.0 and settle == pytest.approx(19.26, abs=0.02)
    assert default_horizon(P, design_gains("paper-fast", P), **conv)[0] == 10.0
    code, out, err = _run(
        capsys,
        ["region", "bisect", "--direction", "alpha=1", "--out", str(tmp_path), "--no-progress"],
    )
    assert code == 0 and "horizon 59 s" in err
    # the reviewer's 5.1e-5 "(fails with: timeout)" was the 10 s horizon; 0.0028 is the limit
    assert "largest recoverable 0.002788" in out and "fails with: floor" in out


def test_05_timeouts_setting_the_limit_are_named(tmp_path, capsys):
    argv = ["region", "bisect", "--direction", "alpha=1", "--duration", "10", "--no-progress"]
    code, out, err = _run(capsys, [*argv, "--out", str(tmp_path)])
    assert code == 0 and "fails with: timeout" in out
    assert "every failure is a timeout" in err and "try --duration 20" in err


# --------------------------------------------------------- item 7: output sets
def test_07_a_failed_render_leaves_the_older_set_untouched(tmp_path, capsys, monkeypatch):
    import equilibrist.viz.region_plot as rp

    argv = ["region", "slice", "--x", "alpha:-0.004:0.004:3", "--y", "beta:-0.1:0.1:3"]
    argv += ["--duration", "2", "--out", str(tmp_path), *FAST]
    assert main(argv) == 0
    before = {n: (tmp_path / n).read_bytes() for n in ("slice.csv", "slice.json", "slice.png")}
    capsys.readouterr()

    def broken(*a, **k):
        raise ParameterError("the picture cannot be drawn")

    monkeypatch.setattr(rp, "slice_png", broken)
    argv[3] = "alpha:-0.006:0.006:4"  # another run: new CSV and JSON would differ
    assert main(argv) == 2
    assert {n: (tmp_path / n).read_bytes() for n in before} == before


# ------------------------------------------------ item 8: refused runs leave nothing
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
def test_08_refused_runs_leave_no_folder(tmp_path, capsys, argv, fragment):
    out = tmp_path / "deep" / "out"
    _one_line(*_run(capsys, [*argv, "--out", str(out), "--no-progress"]), fragment)
    assert list(tmp_path.iterdir()) == []


def test_08_a_refused_robot_leaves_no_demo_folder(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps({**P.to_dict(), "M": 1e100}))
    out = tmp_path / "demo"
    _one_line(*_run(capsys, ["demo", "--params", str(path), "--out", str(out)]), "`M` must be in")
    assert not out.exists()


# ------------------------------------------------------------- item 11: Ctrl-C
def test_11_ctrl_c_says_what_was_kept_and_resumes(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    argv = [sys.executable, "-m", "equilibrist", "region", "slice"]
    argv += ["--x", "alpha:-0.01:0.01:120", "--y", "beta:-0.2:0.2:120", "--duration", "60"]
    argv += ["--out", str(tmp_path), "--no-progress"]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    deadline = time.monotonic() + 120
    while not list(tmp_path.glob("chunks/*/chunk-*.npy")) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("equilibrist: interrupted; the finished work in")
    assert "run the same command again to resume" in last
    assert list(tmp_path.glob("chunks/*/chunk-*.npy"))  # kept


# ------------------------------------------------------ item 13: special files
@pytest.mark.parametrize("kind", ["dev-zero", "fifo", "folder", "huge"])
def test_13_params_must_be_a_regular_file_of_sane_size(tmp_path, capsys, kind):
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
    t0 = time.perf_counter()
    line = _one_line(*_run(capsys, ["reproduce", "--params", path]), "`--params`")
    assert time.perf_counter() - t0 < 5
    assert "regular file" in line or "at most" in line


# --------------------------------------------------- item 14: numba's cache
def test_14_no_writable_cache_still_runs_with_one_warning(tmp_path):
    script = textwrap.dedent(
        """
        import sys
        import numba.core.caching as c

        def refuse(self):
            raise PermissionError(13, "Permission denied")

        c._CacheLocator.ensure_cache_path = refuse  # as with a read-only install and home
        from equilibrist.cli import main

        sys.exit(main(sys.argv[1:]))
        """
    )
    (tmp_path / "run.py").write_text(script)
    for argv in (
        ["--help"],
        ["simulate", "--duration", "0.05", "--no-plot", "--out", str(tmp_path / "o")],
    ):
        proc = subprocess.run(
            [sys.executable, str(tmp_path / "run.py"), *argv], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
        assert len(warnings) == 1 and warnings[0].startswith(
            "equilibrist: warning: numba cannot cache"
        )
        assert "Traceback" not in proc.stderr


# ------------------------------------------------ item 15: limits of the machine
@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (
            ["region", "slice", "--x", "alpha:-0.01:0.01:10000", "--y", "beta:-0.2:0.2:10000"],
            "`--x` x `--y` = 100000000 needs",
        ),
        (["region", "montecarlo", "--n", "1e8"], "`--n` = 100000000"),
        (["region", "montecarlo", "--n", "1e6", "--max-hours", "0.01"], "more than --max-hours"),
        (["compare", "--n-box-loop", "1e8"], "`--n-box-loop` = 100000000"),
        (["compare", "--n-box-loop", "100000", "--max-hours", "1"], "would take"),
    ],
)
def test_15_runs_beyond_the_machine_are_refused_with_the_estimate(tmp_path, capsys, argv, fragment):
    t0 = time.perf_counter()
    _one_line(*_run(capsys, [*argv, "--out", str(tmp_path / "o"), "--no-progress"]), fragment)
    assert time.perf_counter() - t0 < 20 and not (tmp_path / "o").exists()


def test_15_a_large_slice_csv_is_streamed(tmp_path):
    from equilibrist.cli.region import _slice_csv
    from equilibrist.region.tasks import SliceResult

    res = SliceResult(
        axes=("alpha", "beta"),
        x_values=np.linspace(0, 1, 700),
        y_values=np.linspace(0, 1, 700),
        base=np.zeros(6),
        outcome=np.ones((700, 700), np.int8),
        config=None,
    )
    blocks = list(_slice_csv(res, {1: "converged"}))
    assert len(blocks) > 2 and max(len(b) for b in blocks) < 10 << 20
    text = b"".join(blocks).decode()
    assert text.count("\n") == 700 * 700 + 1 and text.startswith("alpha,beta,outcome")


# ------------------------------------------- item 16: messages blame the right thing
@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["simulate", "--duration", "1e9"], "`--duration` must be in (0, 3600]"),
        (["simulate", "--duration", "3000", "--dt", "1e-9"], "`--duration` must be at most"),
        (["region", "slice", "--rate", "3000"], "`--rate` must be such that 1/(rate dt)"),
        (["region", "slice", "--rate", "100", "--delay", "-1"], "`--delay` must be an integer"),
    ],
)
def test_16_messages_name_the_option_given(tmp_path, capsys, argv, fragment):
    _one_line(*_run(capsys, [*argv, "--out", str(tmp_path / "o")]), fragment)


def test_16_a_huge_mass_is_blamed_not_the_poles(tmp_path, capsys):
    path = tmp_path / "m.toml"
    path.write_text(tomli_w.dumps({**P.to_dict(), "M": 1e100}))
    line = _one_line(*_run(capsys, ["design", "--params", str(path)]))
    assert "`M` must be in [1e-06, 1e+06]" in line and "poles" not in line


# ------------------------------------------------ item 17: the first compilation
def test_17_the_first_compilation_is_announced(capsys, monkeypatch):
    import equilibrist.sim.core as core
    from equilibrist.cli._common import announce_compile

    monkeypatch.setattr(core, "compiled_ready", lambda n=1: False)
    announce_compile()
    assert "compiling the simulation core" in capsys.readouterr().err
    monkeypatch.setattr(core, "compiled_ready", lambda n=1: True)
    announce_compile()
    assert capsys.readouterr().err == ""


# --------------------------------------------------- malformed input, every command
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
