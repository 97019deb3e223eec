"""The identification commands: experiment -> simulate --schedule --log -> identify."""

from __future__ import annotations

import json

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.runlog import load_log
from equilibrist.tolerance import load_robot, robot_toml, uniform_tolerances

UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")


@pytest.fixture(scope="module")
def robot_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("robots")
    prior = RobotParams()
    truth = RobotParams(J=0.27, J_m=0.032, J_u=1.1e-4, J0=3.5e-3, c1=-0.84, c2=0.7)
    (d / "prior.toml").write_bytes(robot_toml(prior, uniform_tolerances(0.2, UNKNOWN)))
    (d / "truth.toml").write_bytes(robot_toml(truth, uniform_tolerances(0.0, ())))
    return d, truth


@pytest.mark.slow
def test_experiment_simulate_identify(robot_files, tmp_path, capsys):
    d, truth = robot_files
    exp, run, fit = tmp_path / "exp", tmp_path / "run", tmp_path / "fit"
    assert (
        main(
            [
                "experiment",
                "--params",
                str(d / "prior.toml"),
                "--duration",
                "10",
                "--robots",
                "2",
                "--no-plot",
                "--out",
                str(exp),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "expected relative standard errors" in out and "0 lost" in out
    assert (
        main(
            [
                "simulate",
                "--params",
                str(d / "truth.toml"),
                "--schedule",
                str(exp / "schedule.json"),
                "--measurement",
                "camera",
                "--noise",
                "1e-4",
                "--encoder-noise",
                "1e-3",
                "--log",
                "run.csv",
                "--no-plot",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "outcome: timeout at t = 10.000 s" in out and f"wrote {run / 'run.csv'}" in out
    log = load_log(run / "run.csv")
    assert len(log) == 2001 and log.rate == 200.0 and "true_alpha" in log.columns
    assert (
        main(
            ["identify", str(run / "run.csv"), "--params", str(d / "prior.toml"), "--out", str(fit)]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "the prior's [tolerance] table" in out
    ident, tol = load_robot(fit / "identified.toml")
    assert set(tol.names) == set(UNKNOWN)
    for name in UNKNOWN:
        e = tol[name]
        assert e.distribution == "normal"
        # the truth within 4 standard errors (a 10 s run: errors of a few per cent)
        assert abs(getattr(ident, name) - getattr(truth, name)) < 4 * e.bound, name
    js = json.loads((fit / "identification.json").read_text())
    assert js["estimated"] == list(tol.names) or set(js["estimated"]) == set(UNKNOWN)
    assert (fit / "fit.png").read_bytes()[:4] == b"\x89PNG"
    assert (fit / "report.md").read_text().startswith("# Identification report")
    rows = np.loadtxt(fit / "residuals.csv", delimiter=",", skiprows=1)
    assert rows.shape[1] == 7


def _fails(argv, capsys, words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert words in err, err


def test_identify_refusals(tmp_path, capsys):
    out = tmp_path / "fit"
    _fails(["identify", str(tmp_path / "none.csv"), "--out", str(out)], capsys, "cannot read log")
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u,alpha,beta,phi_dot\n0,0,0,0,nan\n")
    _fails(["identify", str(bad), "--out", str(out)], capsys, "not finite")
    _fails(["identify", str(bad), "--estimate", "J,K", "--out", str(out)], capsys, "--estimate")
    assert not out.exists()


@pytest.mark.slow
def test_an_unexcited_simulated_run_is_refused(tmp_path, capsys):
    run = tmp_path / "run"
    # balancing under camera and encoder noise, nothing added: the noise moves the
    # voltage a little, far too little for six parameters in 5 s
    assert (
        main(
            [
                "simulate",
                "--controller",
                "lqr",
                "--rate",
                "200",
                "--duration",
                "5",
                "--measurement",
                "camera",
                "--noise",
                "1e-4",
                "--encoder-noise",
                "1e-3",
                "--estimator",
                "observer",
                "--log",
                "run.npz",
                "--no-plot",
                "--out",
                str(run),
            ]
        )
        == 0
    )
    capsys.readouterr()
    _fails(
        ["identify", str(run / "run.npz"), "--out", str(tmp_path / "fit")],
        capsys,
        "does not determine",
    )
    assert not (tmp_path / "fit").exists()


def test_simulate_log_is_the_engine_run(tmp_path, capsys):
    # --log switches to the sampled loop; with ideal sensors and a linear law that is
    # the engine's run bit for bit
    a, b = tmp_path / "a", tmp_path / "b"
    base = ["simulate", "--controller", "lqr", "--rate", "200", "--duration", "2", "--no-plot"]
    assert main([*base, "--out", str(a)]) == 0
    assert main([*base, "--log", "run.csv", "--out", str(b)]) == 0
    capsys.readouterr()
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    log = load_log(b / "run.csv")
    assert set(log.columns) >= {"t", "u", "u_command", "alpha", "beta", "alpha_dot", "phi_dot"}


@pytest.mark.slow
def test_simulate_schedule_and_log_refusals(robot_files, tmp_path, capsys):
    d, _ = robot_files
    exp = tmp_path / "exp"
    assert (
        main(
            [
                "experiment",
                "--params",
                str(d / "prior.toml"),
                "--duration",
                "2",
                "--robots",
                "0",
                "--no-plot",
                "--out",
                str(exp),
            ]
        )
        == 0
    )
    capsys.readouterr()
    sched = str(exp / "schedule.json")
    out = str(tmp_path / "run")
    _fails(
        ["simulate", "--schedule", sched, "--gains=1,2,3,4,5", "--out", out],
        capsys,
        "`--gains` cannot be used with --schedule",
    )
    _fails(
        ["simulate", "--schedule", sched, "--rate", "100", "--out", out],
        capsys,
        "disagrees with the schedule's 200.0",
    )
    _fails(["simulate", "--log", "../run.csv", "--rate", "200", "--out", out], capsys, "`--log`")
    _fails(["simulate", "--log", "run.txt", "--rate", "200", "--out", out], capsys, ".csv or .npz")
    _fails(
        ["simulate", "--schedule", str(tmp_path / "no.json"), "--out", out],
        capsys,
        "cannot read schedule",
    )
    assert not (tmp_path / "run").exists()


def test_experiment_refusals(tmp_path, capsys):
    out = str(tmp_path / "exp")
    _fails(["experiment", "--controller", "mpc", "--out", out], capsys, "no static gains")
    _fails(["experiment", "--band", "0.01,0.02", "--out", out], capsys, "band")
    _fails(["experiment", "--nc-limit", "2", "--out", out], capsys, "--nc-limit")
    _fails(["experiment", "--alpha-limit", "0", "--out", out], capsys, "--alpha-limit")
    _fails(["experiment", "--ramp", "-1", "--out", out], capsys, "--ramp")
    _fails(
        ["experiment", "--excitation", "chirp", "--out", out], capsys, "optimal, multisine, prbs"
    )
    assert not (tmp_path / "exp").exists()


def test_experiment_through_a_sensor_suite(tmp_path, capsys):
    """``experiment --sensors camera``: the camera's frame rate, and the observer told
    the suite's noise on alpha, beta and phi' (the encoder's with its counts at 100 Hz)."""
    from equilibrist.sensors import SUITES

    out = tmp_path / "exp"
    argv = ["experiment", "--duration", "10", "--robots", "1", "--linear-robots", "10"]
    assert main([*argv, "--no-plot", "--sensors", "camera", "--out", str(out)]) == 0
    assert "0 lost" in capsys.readouterr().out
    data = json.loads((out / "schedule.json").read_text())
    assert data["rate"] == 100.0
    want = SUITES["camera"].noise_std(RobotParams(), 100.0)
    np.testing.assert_allclose(data["observer"]["measurement_std"], want, rtol=1e-12)
    # the counts of a 4096-count encoder at 100 Hz dominate its 1e-3 rad/s of noise
    assert data["observer"]["measurement_std"][2] > 5e-3


def test_experiment_suite_refusals(tmp_path, capsys):
    out = str(tmp_path / "exp")
    _fails(["experiment", "--sensors", "bogus", "--out", out], capsys, "`--sensors` must be one")
    _fails(["experiment", "--sensors", "file", "--out", out], capsys, "needs a robot file")
    _fails(
        ["experiment", "--sensors", "camera", "--rate", "200", "--out", out],
        capsys,
        "`--rate` must be 100 for --sensors camera",
    )
    _fails(
        ["experiment", "--sensors", "camera", "--noise", "1e-3", "--out", out],
        capsys,
        "`--noise` must be left out with --sensors",
    )
    assert not (tmp_path / "exp").exists()
