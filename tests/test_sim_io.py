"""Simulation outputs (NPZ, CSV, JSON, PNG) and the ``simulate`` command."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from equilibrist.cli import main
from equilibrist.design.paper import paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.sim import simulate
from equilibrist.sim.io import TABLE_COLUMNS, trajectory_table, write_csv, write_npz, write_summary

PAPER = RobotParams()


@pytest.fixture(scope="module")
def batch():
    x0 = np.zeros((2, 6))
    x0[:, 0] = [0.002, 0.15]
    return simulate(PAPER, x0, gains=paper_slow_gains(PAPER), duration=2.0, save_every=10)


def test_table_columns_and_margins(batch):
    tab = trajectory_table(batch, 0)
    assert tuple(tab) == TABLE_COLUMNS
    assert tab["t"][0] == 0.0 and tab["t"][-1] == pytest.approx(2.0)
    # at the start (at rest, tilted 0.002 rad) the board carries about (M + m) g
    assert tab["normal_board"][0] == pytest.approx((PAPER.M + PAPER.m) * PAPER.g, rel=1e-3)
    assert np.all(tab["friction_margin_board"] > 0)
    # floor clearance of a 1 m board on a 5 cm cylinder near upright: 2R - L|sin a|
    assert tab["floor_clearance"][0] == pytest.approx(2 * PAPER.R - 0.5 * np.sin(0.002), rel=1e-3)
    assert set(tab["outcome"]) == {"timeout"}
    fell = trajectory_table(batch, 1)
    assert fell["floor_clearance"][-1] <= 0.01  # stopped when the board reached the floor
    assert set(fell["outcome"]) == {"floor"}


def test_csv_npz_json_roundtrip(batch, tmp_path):
    p = write_csv(batch, tmp_path / "a" / "traj.csv", index=1)
    with p.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == TABLE_COLUMNS
    tab = trajectory_table(batch, 1)
    assert len(rows) - 1 == tab["t"].size
    assert float(rows[-1][1]) == tab["alpha"][-1]  # repr() keeps every digit
    z = np.load(write_npz(batch, tmp_path / "b.npz"))
    assert np.array_equal(z["final_state"], batch.final_state)
    assert np.array_equal(z["records"], batch.records, equal_nan=True)
    assert list(z["outcome_names"][z["outcome"]]) == ["timeout", "floor"]
    s = json.loads(write_summary(batch, tmp_path / "s.json").read_text())
    assert s["counts"]["floor"] == 1 and s["counts"]["timeout"] == 1
    assert s["options"]["limits"]["board_half_length"] == 0.5
    # atomic writes leave no temporary files behind
    assert sorted(x.name for x in tmp_path.rglob("*") if x.is_file()) == [
        "b.npz",
        "s.json",
        "traj.csv",
    ]


def test_plot_draws_the_trajectory(batch, tmp_path):
    imageio = pytest.importorskip("imageio.v3")
    from equilibrist.viz import batch_png, plot_run

    path = plot_run(batch, tmp_path / "run.png", index=1)
    img = imageio.imread(path)
    # 8 x 10 inches at 100 dpi, five panels of curves on white
    assert img.shape[:2] == (1000, 800)
    ink = np.mean(img[..., :3] < 200)
    assert 0.02 < ink < 0.5
    # the picture is of the trajectory: another trajectory draws another picture, and
    # the same one draws the same bytes
    other = imageio.imread(io.BytesIO(batch_png(batch, index=0)))
    assert np.mean(np.any(other != img, axis=-1)) > 0.01
    assert batch_png(batch, index=1) == path.read_bytes()


def test_cli_simulate(tmp_path, capsys):
    argv = ["simulate", "--duration", "1", "--rate", "100", "--delay", "1", "--no-plot"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "outcome: timeout at t = 1.000 s" in out
    assert f"wrote {tmp_path / 'trajectory.csv'}" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["options"]["sampling"] == {
        "dt": 0.001,
        "rate": 100.0,
        "delay": 1,
        "quantization": 0.0,
        "method": "rk4",
        "rtol": None,
        "atol": None,
    }


def test_cli_explicit_gains(tmp_path):
    k = ",".join(f"{v:.17g}" for v in paper_slow_gains(PAPER))
    argv = ["simulate", f"--gains={k}", "--duration", "0.5", "--no-plot", "--out", str(tmp_path)]
    assert main(argv) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    np.testing.assert_allclose(s["trajectories"][0]["gains"], paper_slow_gains(PAPER), rtol=1e-15)


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--controller", "fast"], "--controller"),
        (["--gains", "1,2,3"], "--gains"),
        (["--alpha0", "2"], "--alpha0"),
        (["--dt", "0"], "--dt"),
        (["--rate", "300"], "--rate"),
        (["--delay", "2"], "--delay"),
        (["--quantization", "20"], "--quantization"),
        (["--duration", "-1"], "--duration"),
        (["--mu-board", "-1"], "--mu-board"),
        (["--board-half-length", "0"], "--board-half-length"),
    ],
)
def test_cli_bad_options(argv, option, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["simulate", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"`{option}` must be" in err or f"argument {option}" in err
    assert argv[1] in err and err.count("\n") == 1
    assert not out.exists()
