"""Sign and zero check: every single fault of a built robot is named, clean runs pass."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.check import check_log
from equilibrist.cli import main
from equilibrist.held import FAULTS, Faults, HeldRun, held_states, held_voltage, simulate_held
from equilibrist.runlog import RunLog, load_log
from equilibrist.tolerance import sample_robots, uniform_tolerances

PAPER = RobotParams()
#: What each single fault must be reported as (channel, kind).
EXPECTED = {
    "voltage-sign": ("voltage", "sign"),
    "voltage-offset": ("voltage", "offset"),
    "encoder-sign": ("encoder", "sign"),
    "encoder-offset": ("encoder", "offset"),
    "alpha-sign": ("alpha", "sign"),
    "alpha-offset": ("alpha", "offset"),
    "beta-sign": ("beta", "sign"),
    "beta-offset": ("beta", "offset"),
    "camera-mirror": ("camera", "sign"),
    "camera-delta1": ("camera", "misalignment"),
    "camera-delta2": ("camera", "misalignment"),
    "camera-delta3": ("camera", "misalignment"),
}


def _truths(n=3, seed=5):
    """Robots within +-20 % of section 7 in the inertias and drive constants."""
    tol = uniform_tolerances(0.2, ["J", "J_m", "J_u", "J0", "c1", "c2"])
    return sample_robots(PAPER, tol, n, seed=seed)


def test_fault_table_covers_every_fault():
    assert set(EXPECTED) == set(FAULTS) and len(EXPECTED) >= 12


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("truth", [0, 1])
def test_each_single_fault_is_named_exactly(name, truth):
    """On the model robot and on a robot 20 % off it, the one fault and nothing else."""
    robot = PAPER if truth == 0 else _truths()[truth - 1]
    report = check_log(simulate_held(robot, faults=Faults.one(name), seed=11 + truth), PAPER)
    assert report.named() == {EXPECTED[name]}, report.lines()


@pytest.mark.parametrize("seed", range(3))
def test_clean_runs_pass(seed):
    for robot in (PAPER, *_truths(seed=seed)):
        report = check_log(simulate_held(robot, seed=seed), PAPER)
        assert report.passed, report.lines()
        for g, _ in report.gains.values():
            assert 0.4 < g < 2.5


@pytest.mark.parametrize(
    ("name", "value", "key", "rel"),
    [
        ("voltage-offset", 0.3, "voltage", 0.02),
        ("encoder-offset", 0.2, "encoder", 0.02),
        ("alpha-offset", 0.01, "alpha", 0.02),
        ("camera-delta2", 0.01, "camera delta2", 0.02),
        ("camera-delta3", -0.004, "camera delta3", 0.02),
    ],
)
def test_offsets_are_measured(name, value, key, rel):
    report = check_log(simulate_held(PAPER, faults=Faults.one(name, value), seed=3), PAPER)
    assert report.offsets[key][0] == pytest.approx(value, rel=rel)
    fix = [f for f in report.findings if f.kind in ("offset", "misalignment")]
    assert len(fix) == 1 and fix[0].value == pytest.approx(value, rel=rel)


def test_camera_tilt_is_not_reported_as_an_alpha_offset():
    """delta2 biases the camera's alpha estimate by -arctan(delta2): the check blames the
    camera, not alpha (the angles come from these images)."""
    log = simulate_held(PAPER, faults=Faults.one("camera-delta2", 0.01), seed=4)
    assert abs(log["alpha"][:200].mean() + np.arctan(0.01)) < 1e-4
    assert check_log(log, PAPER).named() == {("camera", "misalignment")}


def test_small_offsets_below_the_floors_pass():
    f = Faults(encoder_offset=0.005, alpha_offset=2e-4, voltage_offset=0.01)
    assert check_log(simulate_held(PAPER, faults=f, seed=2), PAPER).passed


@pytest.mark.parametrize(("stiffness", "damping"), [(2.0, 0.2), (8.0, 1.0)])
@pytest.mark.parametrize(
    "name", [None, "voltage-sign", "encoder-sign", "alpha-sign", "camera-mirror"]
)
def test_signs_do_not_depend_on_knowing_the_clamp(stiffness, damping, name):
    """A clamp twice as soft or stiff as the model's (and not in the metadata)."""
    f = Faults() if name is None else Faults.one(name)
    log = simulate_held(PAPER, HeldRun(stiffness=stiffness, damping=damping), faults=f, seed=3)
    meta = {k: v for k, v in log.meta.items() if not k.startswith("held_")}
    report = check_log(RunLog(log.columns, meta), PAPER)
    assert report.named() == (set() if name is None else {EXPECTED[name]}), report.lines()


def test_an_encoder_scale_error_is_a_gain_finding():
    log = simulate_held(PAPER, seed=2)
    cols = dict(log.columns)
    cols["phi_dot"] = 4.0 * cols["phi_dot"]  # counts per turn wrong by 4
    report = check_log(RunLog(cols, log.meta), PAPER)
    assert report.named() == {("encoder", "gain")}


def test_linear_held_run_matches_the_nonlinear_model():
    run = HeldRun()
    t, u = held_voltage(run, PAPER.u0)
    u = np.where(t >= run.bridge_on, u + 0.3, 0.0)
    lin = held_states(PAPER, run, u)
    rk4 = held_states(PAPER, run, u, method="rk4")
    scale = np.abs(rk4).max(axis=0)
    assert np.all(np.abs(lin - rk4).max(axis=0) <= 1e-3 * scale)
    assert scale[0] > 1e-3  # the board did move by milliradians


def test_a_log_without_the_schedule_is_refused():
    log = simulate_held(PAPER, seed=1)
    meta = {k: v for k, v in log.meta.items() if k != "bridge_on"}
    with pytest.raises(ParameterError, match="bridge_on"):
        check_log(RunLog(log.columns, meta), PAPER)


def test_cli_simulate_then_check(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["check", "--simulate", "--fault", "beta-sign", "--out", str(out)]) == 0
    assert load_log(out / "held.csv").meta["bridge_on"] == 1.0
    assert main(["check", str(out / "held.csv"), "--out", str(tmp_path / "rep")]) == 1
    text = capsys.readouterr().out
    assert "beta sign" in text and "FAIL" in text
    assert (tmp_path / "rep" / "check.json").exists()
    assert main(["check", "--simulate", "--out", str(tmp_path / "ok")]) == 0
    assert main(["check", str(tmp_path / "ok" / "held.csv")]) == 0
    assert "PASS" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["check"], "`LOG` is required"),
        (["check", "--simulate", "--fault", "motor-sign"], "`fault` must be one of"),
        (["check", "--simulate", "--fault", "encoder-sign=2"], "must be +1 or -1"),
        (["check", "x.csv", "--fault", "beta-sign"], "with --simulate only"),
    ],
)
def test_cli_mistakes_are_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "check-out").exists()


def test_faults_one_with_value():
    assert Faults.one("voltage-offset", -0.5) == dataclasses.replace(Faults(), voltage_offset=-0.5)


def test_the_zero_calibration_is_the_cameras_reading_at_the_level_pose():
    """With the ``camera`` preset's misalignment (delta2 = 1 mrad, delta3 = 0.5 mrad) the
    check prints the zeros a camera suite subtracts: they agree with the suite's own
    calibration (:meth:`SensorSuite.zeroed`) within three standard errors; with a
    reversed camera or angle there are none (the sign is fixed first)."""
    import math

    from equilibrist.sensors import get_suite

    f = dataclasses.replace(Faults(), camera_delta2=1e-3, camera_delta3=5e-4)
    report = check_log(simulate_held(PAPER, faults=f, seed=3), PAPER)
    want = get_suite("camera").zeroed(PAPER).camera
    (a, sa), (b, sb) = report.offsets["alpha"], report.offsets["beta"]
    assert report.zeros == (a, b)
    assert abs(a - want.alpha_zero) < 3 * sa and abs(b - want.beta_zero) < 3 * sb
    assert math.isclose(report.to_dict()["zero_calibration"]["beta_zero"], b)
    assert any("beta_zero = " in line for line in report.lines())
    for name in ("alpha-sign", "camera-mirror"):
        bad = check_log(simulate_held(PAPER, faults=Faults.one(name), seed=3), PAPER)
        assert bad.zeros is None and bad.to_dict()["zero_calibration"] is None
