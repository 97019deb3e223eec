"""Designing an identification run: a robust observer, a safe amplitude, a schedule file."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.errors import ParameterError
from equilibrist.ident.experiment import (
    ACCELERATION_LADDER,
    EXPERIMENT_STAGES,
    design_experiment,
    load_schedule,
    observer_loop_growth,
)
from equilibrist.progress import Stages
from equilibrist.registry import design_gains
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.tolerance import uniform_tolerances

P = RobotParams()
STD = (2.83e-4, 2.14e-3, 1e-3)
UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")


def test_a_kalman_filter_that_trusts_the_swing_fails_on_a_robot_it_was_not_built_for():
    # why the design adds unmodelled accelerations: the filter of ObserverFeedback with
    # only a voltage disturbance, built on section 7, lets a robot whose cylinder has
    # 20 % less inertia drift away (a slowly growing swing); the first level of the
    # ladder holds it
    k = design_gains("lqr", P, rate=200.0)
    robot = replace(P, J0=0.8 * P.J0)
    plain = ObserverFeedback(P, k, rate=200.0, measurement_std=STD)
    robust = ObserverFeedback(
        P, k, rate=200.0, measurement_std=STD, acceleration_std=ACCELERATION_LADDER[0]
    )
    assert observer_loop_growth(P, plain) < 0  # fine on its own robot
    assert observer_loop_growth(robot, plain) > 0.1
    assert observer_loop_growth(robot, robust) < -0.1


def test_the_linear_loop_growth_predicts_the_nonlinear_loop():
    from equilibrist.sim import CAMERA_OUTPUTS, IdealMeasurement, Sampling, simulate_loop

    k = design_gains("lqr", P, rate=200.0)
    robot = replace(P, J0=0.8 * P.J0)
    plain = ObserverFeedback(P, k, rate=200.0, measurement_std=STD)
    b = simulate_loop(
        robot,
        [0.002, 0, 0, 0, 0, 0],
        plain,
        measurement=IdealMeasurement(outputs=CAMERA_OUTPUTS),
        duration=40.0,
        sampling=Sampling(rate=200.0),
    )
    assert b.outcome_names[0] not in ("timeout", "converged")


#: the stages the fixture's design went through (issue 22 item 17)
STAGES = Stages(False, "experiment", EXPERIMENT_STAGES)


@pytest.fixture(scope="module")
def schedule():
    return design_experiment(
        P,
        uniform_tolerances(0.2, UNKNOWN),
        duration=10.0,
        robots=4,
        sensor_std=STD,
        seed=1,
        progress=STAGES,
    )


def test_the_design_reports_every_stage_in_order(schedule):
    assert STAGES.seen == list(EXPERIMENT_STAGES)


def test_the_design_is_safe_on_every_drawn_robot(schedule):
    c = schedule.check
    assert c["robots"] == 5 and c["lost"] == 0
    assert c["peak_null_controllable_value"] <= c["nc_limit"] == 0.5
    assert c["peak_voltage"] <= c["u_limit"] == 9.0
    assert c["peak_alpha"] <= c["alpha_limit"] == 0.05
    assert c["worst_linear_growth_rate"] < 0
    assert schedule.rms > 0.5  # the limits, not a timid default, set it
    # the amplitude is at the limit: 25 % more would break one of them (on a robot run
    # nonlinearly or on one of the linear loops)
    ratios = (
        max(c["peak_null_controllable_value"], c["linear_peak_null_controllable_value"]) / 0.5,
        max(c["peak_voltage"], c["linear_peak_voltage"]) / 9.0,
        max(c["peak_alpha"], c["linear_peak_alpha"]) / 0.05,
    )
    assert max(ratios) > 0.8
    assert set(c["expected_relative_std_error"]) == set(UNKNOWN)
    worst = c["worst_expected_relative_std_error"]
    assert all(worst[n] >= c["expected_relative_std_error"][n] for n in UNKNOWN)


@pytest.mark.slow
def test_the_limits_hold_beyond_the_drawn_robots(schedule):
    # 4 nonlinear runs and 300 linear ones set the amplitude; on 500 other robots from
    # the same tolerance the peaks stay within a few per cent of the limits (with the
    # nonlinear runs alone a quarter of such robots broke them, by up to 70 %)
    from equilibrist.ident.input_design import linear_peaks
    from equilibrist.tolerance import sample_robots

    c = schedule.check
    assert c["linear_robots"] == 305
    assert c["linear_peak_null_controllable_value"] <= 0.5 and c["linear_peak_voltage"] <= 9.0
    fresh = sample_robots(P, uniform_tolerances(0.2, UNKNOWN), 500, seed=99)
    u, nc, alpha = linear_peaks(fresh, schedule.base_controller(), schedule.excitation).max(0)
    assert nc < 0.55 and u < 9.9 and alpha < 0.055


def test_the_schedule_is_its_lines_faded_in(schedule):
    from equilibrist.ident.input_design import fade_in, synthesize

    lines = schedule.lines
    n = schedule.excitation.size
    e = synthesize(
        n, rate=200.0, freqs=lines["hz"], amplitudes=lines["amplitude_v"], phases=lines["phase_rad"]
    )
    e *= fade_in(n, rate=200.0, seconds=schedule.ramp)
    np.testing.assert_allclose(schedule.excitation, e, atol=1e-9 * np.abs(e).max())
    assert schedule.ramp == 2.5 and schedule.kind == "optimal"  # a quarter of 10 s
    # lines on the period's grid in 0.05-2 Hz, rms their power
    assert np.allclose(np.array(lines["hz"]) * 20.0, np.arange(1, 41))
    rms = np.sqrt(np.sum(np.array(lines["amplitude_v"]) ** 2) / 2.0)
    assert rms == pytest.approx(schedule.rms, rel=1e-9)
    assert schedule.excitation[0] == 0.0  # faded in from nothing


@pytest.mark.slow
def test_a_flat_multisine_still_has_its_rms():
    s = design_experiment(
        P,
        uniform_tolerances(0.2, UNKNOWN),
        kind="multisine",
        ramp=0.0,
        duration=20.0,
        robots=0,
        sensor_std=STD,
    )
    assert s.lines is None and s.band == (0.05, 1.0)
    rms = np.sqrt(np.mean(s.excitation**2))
    assert rms == pytest.approx(s.rms, rel=0.02)


def test_a_schedule_file_round_trips(schedule, tmp_path):
    path = tmp_path / "schedule.json"
    path.write_bytes(schedule.json_bytes())
    back = load_schedule(path)
    np.testing.assert_array_equal(back.excitation, schedule.excitation)
    np.testing.assert_array_equal(back.gains, schedule.gains)
    assert back.design == P and back.rate == 200.0 and back.duration == 10.0
    c = back.make_controller()
    c.reset(1, rng=np.random.default_rng(0))
    y = np.array([[1e-3, 0.0, 0.0]])
    assert c(0.0, y).shape == (1,)


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda d: d.update(format="x"), "format"),
        (lambda d: d.pop("gains"), "missing or malformed"),
        (lambda d: d["excitation"].update(samples=[0.0] * 7), "the excitation has 7 samples"),
        (lambda d: d["design"].update(J=-1.0), "`J` must be > 0"),
        (lambda d: d.update(gains=[1, 2, 3]), "`gains` must be 5 finite numbers"),
    ],
)
def test_bad_schedule_files_are_refused(schedule, tmp_path, edit, words):
    data = json.loads(schedule.json_bytes())
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ParameterError, match=words):
        load_schedule(path)


@pytest.mark.slow
def test_an_unsafe_amplitude_and_a_runtime_controller_are_refused():
    with pytest.raises(ParameterError, match=r"`rms` = 11\.0 V is not safe"):
        design_experiment(
            P, uniform_tolerances(0.2, UNKNOWN), kind="multisine", duration=5.0, robots=0, rms=11.0
        )
    with pytest.raises(ParameterError, match="`ramp` must be"):
        design_experiment(P, uniform_tolerances(0.2, UNKNOWN), duration=5.0, ramp=6.0)
    with pytest.raises(ParameterError, match=r"cannot determine .*gamma together: .* J_u .* gamma"):
        design_experiment(
            P, uniform_tolerances(0.2, ("J", "J_m", "J_u", "gamma")), duration=5.0, robots=0
        )
    with pytest.raises(ParameterError, match="no static gains"):
        design_experiment(P, uniform_tolerances(0.2, UNKNOWN), controller="mpc", duration=5.0)


@pytest.mark.slow
def test_the_optimal_multisine_tells_more_than_the_flat_one_at_the_same_limits():
    # the same safety limits on the same drawn robots; the worst expected errors (the
    # fit's Fisher information on each robot's noise-free run): the designed line powers
    # and phases (most power just below the swing frequency, where the law cancels the
    # voltage) give J_u - the weakest unknown - less than half the flat multisine's error
    kw = dict(duration=20.0, robots=4, sensor_std=STD, seed=1)
    opt = design_experiment(P, uniform_tolerances(0.2, UNKNOWN), **kw)
    flat = design_experiment(P, uniform_tolerances(0.2, UNKNOWN), kind="multisine", **kw)
    a = opt.check["worst_expected_relative_std_error"]
    b = flat.check["worst_expected_relative_std_error"]
    assert a["J_u"] < 0.5 * b["J_u"]
    assert all(a[n] < b[n] for n in UNKNOWN)
    for s in (opt, flat):
        c = s.check
        assert c["lost"] == 0 and c["peak_null_controllable_value"] <= 0.5
        assert c["peak_voltage"] <= 9.0 and c["peak_alpha"] <= 0.05
