"""``equilibrist simulate``: every user mistake is one error line, exit code 2, no files.

The command runs in-process through :func:`equilibrist.cli.main`, as a user types it.
"""

from __future__ import annotations

import math
import os
import stat

import numpy as np
import pytest

from equilibrist import RobotParams, fileio
from equilibrist.errors import OutputError, ParameterError
from equilibrist.model.contact import board_clearance
from equilibrist.sim import Sampling
from equilibrist.sim import io as sim_io
from equilibrist.sim.options import DEFAULT_BOARD_HALF_LENGTH, MAX_STEPS, plan_run

from .conftest import one_line_error, run_cli

PAPER = RobotParams()
#: Short and cheap runs unless a test says otherwise.
FAST = ("--duration", "0.05", "--no-plot")
NAMES = ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png")


def _files(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*"))


# -- 1, 5: the run must fit together ------------------------------------------------


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--duration", "1", "--dt", "1e-12"], "`--duration`"),  # 1e12 steps: was a MemoryError
        (["--duration", "1", "--dt", "1e-320"], "`--duration`"),  # duration/dt overflows
        (["--duration", "1", "--rate", "1e-300"], "`--rate`"),  # was an OverflowError
        (["--duration", "1", "--rate", "0.5"], "`--rate`"),  # a 2 s period in a 1 s run
        (["--duration", "1", "--rate", "10", "--delay", "10"], "`--delay`"),
        (["--duration", "1", "--rate", "10", "--delay", "1000000"], "`--delay`"),
        (["--duration", "1", "--save-every", "1001"], "`--save-every`"),
        (["--duration", "3600", "--dt", "4e-6", "--save-every", "1"], "`--save-every`"),
        (["--delay", "2"], "`--delay`"),  # delay needs sampled control
        (["--rate", "300"], "`--rate`"),  # 1/(rate dt) is not whole
    ],
)
def test_run_that_cannot_fit_is_one_line_error(tmp_path, capsys, argv, option):
    out = tmp_path / "run"
    one_line_error(
        *run_cli(capsys, "simulate", "--no-plot", *argv, "--out", str(out)), option, argv[-1]
    )
    assert not out.exists()


def test_limits_at_the_edge_are_accepted(tmp_path, capsys):
    # the last delay whose voltage arrives within the run, save_every = all steps
    argv = ["--duration", "1", "--rate", "10", "--delay", "9", "--save-every", "1000"]
    code, out, err = run_cli(capsys, "simulate", "--no-plot", *argv, "--out", str(tmp_path))
    assert code == 0, err
    assert "outcome:" in out


def test_default_save_every_follows_a_short_run(tmp_path, capsys):
    code, _, err = run_cli(
        capsys, "simulate", "--duration", "0.005", "--no-plot", "--out", str(tmp_path)
    )
    assert code == 0, err
    with np.load(tmp_path / "trajectory.npz") as z:
        assert z["records"].shape == (1, 2, 12)  # t = 0 and t = 5 ms


def test_library_bounds_name_the_option():
    ok = plan_run(1.0, Sampling(rate=10.0, delay=9), save_every=1000)
    assert (ok.n_steps, ok.ctrl_every, ok.n_save) == (1000, 100, 2)
    cases = [
        (lambda: plan_run(1.0, Sampling(dt=1.0 / MAX_STEPS / 2)), "duration"),
        (lambda: Sampling(dt=1e-30, rate=1e-300), "rate"),
        (lambda: plan_run(1.0, Sampling(rate=10.0, delay=10)), "delay"),
        (lambda: plan_run(1.0, Sampling(), save_every=1001), "save_every"),
    ]
    for make, name in cases:
        with pytest.raises(ParameterError, match=f"`{name}` must be") as info:
            make()
        assert info.value.field == name
    # the record memory grows with the number of trajectories
    plan_run(1.0, Sampling(), save_every=1, n_trajectories=1000)
    with pytest.raises(ParameterError, match="`save_every` must be >= 12 ") as info:
        plan_run(1.0, Sampling(), save_every=1, n_trajectories=500_000)
    assert "GiB" in str(info.value)


# -- 2: --out ------------------------------------------------------------------------


def test_out_is_an_existing_file(tmp_path, capsys):
    target = tmp_path / "taken"
    target.write_text("keep me")
    one_line_error(*run_cli(capsys, "simulate", *FAST, "--out", str(target)), "`--out`")
    assert target.read_text() == "keep me"
    assert _files(tmp_path) == ["taken"]


def test_out_below_a_file(tmp_path, capsys):
    (tmp_path / "taken").write_text("")
    out = tmp_path / "taken" / "run"
    one_line_error(*run_cli(capsys, "simulate", *FAST, "--out", str(out)), "`--out`")
    assert _files(tmp_path) == ["taken"]


def test_out_cannot_be_created(capsys):
    one_line_error(*run_cli(capsys, "simulate", *FAST, "--out", "/proc/nope/run"), "`--out`")
    assert not os.path.exists("/proc/nope")


@pytest.mark.parametrize("name", ["trajectory.npz", "trajectory.png", "summary.json"])
def test_out_holds_a_folder_where_a_file_goes(tmp_path, capsys, name):
    (tmp_path / name).mkdir()
    argv = ("simulate", "--duration", "0.05", "--out", str(tmp_path))
    one_line_error(*run_cli(capsys, *argv), "`--out`", name)
    assert _files(tmp_path) == [name]


def test_folder_in_the_way_of_the_plot_is_fine_without_plot(tmp_path, capsys):
    (tmp_path / "trajectory.png").mkdir()
    code, _, err = run_cli(capsys, "simulate", *FAST, "--out", str(tmp_path))
    assert code == 0, err
    assert (tmp_path / "trajectory.csv").is_file()


def test_empty_out_is_an_error(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # Path('') would be the current folder
    one_line_error(*run_cli(capsys, "simulate", *FAST, "--out", ""), "`--out`")
    assert _files(tmp_path) == []


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--measurement", "", "--rate", "100"], "`--measurement`"),
        (["--estimator", "", "--rate", "100"], "`--estimator`"),
        (["--controller", ""], "`--controller`"),
        (["--controller", "lqr,mpc"], "`--controller`"),
    ],
)
def test_empty_values_are_errors(tmp_path, capsys, argv, option):
    out = tmp_path / "run"
    one_line_error(*run_cli(capsys, "simulate", *FAST, *argv, "--out", str(out)), option)
    assert not out.exists()


def test_failed_write_leaves_nothing(tmp_path, capsys, monkeypatch):
    real = os.fsync
    calls = []

    def full_disk(fd):
        calls.append(fd)
        if len(calls) == 3:  # the third file of the set
            raise OSError(28, "No space left on device")
        return real(fd)

    monkeypatch.setattr(os, "fsync", full_disk)
    out = tmp_path / "a" / "run"
    one_line_error(
        *run_cli(capsys, "simulate", *FAST, "--out", str(out)), "`--out`", "No space left"
    )
    assert _files(tmp_path) == []  # no file, no temporary file, no folder made by the call


def test_failed_write_keeps_the_files_it_did_not_reach(tmp_path, capsys, monkeypatch):
    (tmp_path / "summary.json").write_text("old")
    real_replace = os.replace

    def replace(src, dst):
        if str(dst).endswith("trajectory.npz"):
            raise OSError(5, "I/O error")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    one_line_error(*run_cli(capsys, "simulate", *FAST, "--out", str(tmp_path)), "`--out`")
    assert _files(tmp_path) == ["summary.json"]
    assert (tmp_path / "summary.json").read_text() == "old"


def test_write_files_removes_what_it_renamed(tmp_path, monkeypatch):
    """A rename that fails after another succeeded: the renamed file goes again."""
    real_replace = os.replace
    calls = []

    def replace(src, dst):
        calls.append(dst)
        if len(calls) == 2 and str(dst).endswith("b.txt"):
            raise OSError(13, "Permission denied")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    files = {tmp_path / n: n.encode() for n in ("a.txt", "b.txt", "c.txt")}
    with pytest.raises(OutputError, match=r"b\.txt"):
        fileio.write_files(files)
    assert _files(tmp_path) == []


def test_a_short_write_is_detected_and_nothing_is_committed(tmp_path, monkeypatch):
    """A full disk that truncates silently: the size check refuses to rename it."""
    real_fstat = os.fstat

    class Short:
        def __init__(self, st):
            self._st = st

        def __getattr__(self, name):
            return self._st.st_size // 2 if name == "st_size" else getattr(self._st, name)

    monkeypatch.setattr(os, "fstat", lambda fd: Short(real_fstat(fd)))
    (tmp_path / "chunk.npy").write_bytes(b"old")
    with pytest.raises(OutputError, match=r"of 4096 bytes reached the disk"):
        fileio.write_files({tmp_path / "chunk.npy": bytes(4096)})
    assert (tmp_path / "chunk.npy").read_bytes() == b"old"
    assert _files(tmp_path) == ["chunk.npy"]


def test_io_writer_into_uncreatable_folder_is_output_error(tmp_path):
    from equilibrist.design.paper import paper_slow_gains
    from equilibrist.sim import simulate

    (tmp_path / "file").write_text("")
    b = simulate(
        PAPER, [0.002, 0, 0, 0, 0, 0], gains=paper_slow_gains(PAPER), duration=0.05, save_every=10
    )
    with pytest.raises(OutputError, match="cannot create output folder"):
        sim_io.write_csv(b, tmp_path / "file" / "sub" / "x.csv")
    assert _files(tmp_path) == ["file"]


def test_plot_file_mode_follows_the_umask(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    old = os.umask(0o022)
    try:
        code, _, err = run_cli(capsys, "simulate", "--duration", "0.05", "--out", str(tmp_path))
    finally:
        os.umask(old)
    assert code == 0, err
    for name in NAMES:
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == 0o644, name
    assert all(not p.name.startswith(".") for p in tmp_path.iterdir())


# -- 3: impossible initial states ---------------------------------------------------


def test_alpha0_through_the_floor(tmp_path, capsys):
    out = tmp_path / "run"
    code, stdout, err = run_cli(capsys, "simulate", *FAST, "--alpha0", "1.5", "--out", str(out))
    limit = 2 * math.atan(PAPER.R / DEFAULT_BOARD_HALF_LENGTH)
    one_line_error(code, stdout, err, "`--alpha0`", "1.5", "floor", f"{limit:.4g}")
    assert not out.exists()


@pytest.mark.parametrize("beta0", [0.0, 2.0, -3.0])
def test_alpha0_limit_is_the_engines_floor_criterion(tmp_path, capsys, beta0):
    """Just inside the stated limit the run starts; just outside the CLI refuses."""
    L = DEFAULT_BOARD_HALF_LENGTH
    upper = 2 * math.atan(PAPER.R / (L - PAPER.R * beta0))
    lower = -2 * math.atan(PAPER.R / (L + PAPER.R * beta0))
    for edge in (upper, lower):
        inside, outside = edge * (1 - 1e-6), edge * (1 + 1e-6)
        assert board_clearance(PAPER, inside, beta0, board_half_length=L) > 0
        assert board_clearance(PAPER, outside, beta0, board_half_length=L) <= 0
        argv = ("simulate", *FAST, "--beta0", str(beta0), "--out", str(tmp_path / "r"))
        code, out, err = run_cli(capsys, *argv, f"--alpha0={outside!r}")
        one_line_error(code, out, err, "`--alpha0`")
        code, out, err = run_cli(capsys, *argv, f"--alpha0={inside!r}")
        assert code == 0, err
        assert "at t = 0.000 s" not in out  # the run did not end at its start


@pytest.mark.parametrize("alpha0", ["1.6", "-2", "inf"])
def test_alpha0_fallen(tmp_path, capsys, alpha0):
    out = tmp_path / "run"
    argv = ("simulate", *FAST, f"--alpha0={alpha0}", "--out", str(out))
    one_line_error(*run_cli(capsys, *argv), "`--alpha0`")
    assert not out.exists()


@pytest.mark.parametrize("beta0", ["1e6", "-10", "10.0"])
def test_beta0_off_the_board(tmp_path, capsys, beta0):
    out = tmp_path / "run"
    code, stdout, err = run_cli(capsys, "simulate", *FAST, f"--beta0={beta0}", "--out", str(out))
    limit = DEFAULT_BOARD_HALF_LENGTH / PAPER.R
    one_line_error(code, stdout, err, "`--beta0`", "off the board", f"{limit:.4g}")
    assert not out.exists()


def test_library_still_reports_an_impossible_start_as_data():
    from equilibrist.design.paper import paper_slow_gains
    from equilibrist.sim import simulate

    b = simulate(PAPER, [1.5, 0, 0, 0, 0, 0], gains=paper_slow_gains(PAPER), duration=0.1)
    assert b.outcome_names == ["floor"] and b.t_event[0] == 0.0


# -- 4: the camera's list options ---------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--camera-geometry", "0.25,0.75,2"),
        ("--camera-deltas", "0,0"),
        ("--camera-bias", "nan,0"),
        ("--camera-scale", "a,b"),
        ("--camera-deltas", ""),
    ],
)
def test_camera_lists_are_checked(tmp_path, capsys, option, value):
    out = tmp_path / "run"
    argv = ("simulate", *FAST, "--rate", "100", "--measurement", "camera")
    one_line_error(*run_cli(capsys, *argv, f"{option}={value}", "--out", str(out)), option)
    assert not out.exists()


def test_camera_lists_reach_the_camera(tmp_path, capsys):
    argv = [
        "simulate",
        *FAST,
        "--rate",
        "100",
        "--measurement",
        "camera",
        "--camera-geometry=0.2,0.8,2.5,1",
        "--camera-deltas=-1e-3,0,0",
        "--camera-bias=1e-4,0",
        "--camera-scale=0.01,0",
        "--out",
        str(tmp_path),
    ]
    code, _, err = run_cli(capsys, *argv)
    assert code == 0, err
    assert (tmp_path / "summary.json").is_file()
