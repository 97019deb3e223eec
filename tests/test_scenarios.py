"""The run set-up (equilibrist.scenarios): one camera, one bias recipe, one controller
assembly, each checked against the set-up written out by hand (what compare, robust and
simulate each wrote before they shared it), bit for bit."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup, MeasurementErrors
from equilibrist.errors import ParameterError
from equilibrist.registry import make_controller
from equilibrist.scenarios import (
    IDEAL,
    LOOSE_BALL,
    STD_FLOOR,
    Sensors,
    camera_sensors,
    default_camera,
    loop_controller,
)
from equilibrist.sim import Sampling, simulate
from equilibrist.sim.controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import CAMERA_OUTPUTS, CameraMeasurement, IdealMeasurement

P = RobotParams()
X0 = np.array([[0.01, 0.0, 0.0, 0.0, 0.0, 0.0], [-0.004, 0.05, 0.0, 0.01, 0.0, 0.3]])


def test_the_default_camera_has_the_section_6_biases_of_its_misalignment():
    cam = default_camera(P)
    e = cam.static_errors(P)
    # alpha is off by -arctan(delta2); beta by (delta3 h + 2 R delta2) / (2 R) plus the
    # alpha error (CameraMeasurement's docstring, section 6); the scale errors stay
    assert e.d_alpha == pytest.approx(-math.atan(1e-3), rel=1e-9)
    assert e.d_beta == pytest.approx((5e-4 * 3.0 + 2 * P.R * 1e-3) / (2 * P.R) - 1e-3, rel=1e-5)
    assert (e.dp_alpha, e.dp_beta, e.dpbar_phi) == (0.02, 0.02, 0.01)
    assert (cam.rate, cam.delay) == (100.0, 1)


def test_the_bias_recipe_is_the_cameras_static_errors_with_its_scale_errors():
    cam = CameraSetup(z1=P.a, z2=P.l, h=3.0, k=400.0, delta2=1e-3, delta3=5e-4)
    errors = MeasurementErrors(dp_alpha=0.02, dp_beta=0.02, dpbar_phi=0.01)
    static = CameraMeasurement(P, cam, errors=errors).static_errors()
    by_hand = replace(
        static, dp_alpha=errors.dp_alpha, dp_beta=errors.dp_beta, dpbar_phi=errors.dpbar_phi
    )
    biased = default_camera(P).biased(P)
    assert biased.engine_errors() == by_hand
    assert biased.kind == "ideal" and biased.noise_std == 0.0


def test_the_camera_loop_is_the_hand_built_one_bit_for_bit():
    sensors = default_camera(P)
    sampling = Sampling(dt=1e-3, rate=sensors.rate, delay=sensors.delay)
    runs = []
    for build in ("scenarios", "hand"):
        if build == "scenarios":
            controller = loop_controller("dlqr", P, sensors, sampling)
            measurement = sensors.measurement(P, seed=7)
        else:
            cam = CameraSetup(z1=P.a, z2=P.l, h=3.0, k=400.0, delta2=1e-3, delta3=5e-4)
            errors = MeasurementErrors(dp_alpha=0.02, dp_beta=0.02, dpbar_phi=0.01)
            kw = {"noise_std": 0.02, "encoder_noise_std": 0.01}
            measurement = CameraMeasurement(P, cam, errors=errors, seed=7, **kw)
            std = (*measurement.angle_noise_std(), 0.01)
            controller = make_controller(
                "dlqr",
                P,
                rate=100.0,
                delay=1,
                outputs=measurement.outputs,
                measurement_std=std,
            )
        assert isinstance(controller, ObserverFeedback)
        runs.append(
            simulate_loop(
                P,
                X0,
                controller,
                measurement=measurement,
                duration=2.0,
                sampling=sampling,
                convergence=LOOSE_BALL,
            )
        )
    np.testing.assert_array_equal(runs[0].final_state, runs[1].final_state)
    np.testing.assert_array_equal(runs[0].outcome, runs[1].outcome)


def test_the_biased_sensors_give_the_engine_and_the_loop_the_same_numbers():
    # the bias alone runs on the compiled engine (errors=) and in the Python loop
    # (IdealMeasurement with the same errors); a memoryless law gives one answer, to
    # rounding (the compiled code applies the errors in another order of operations)
    sensors = default_camera(P).biased(P)
    sampling = Sampling(dt=1e-3, rate=sensors.rate, delay=sensors.delay)
    k = loop_controller("paper-slow", P, sensors, sampling).gains
    engine = simulate(
        P, X0, gains=k, duration=2.0, sampling=sampling, errors=sensors.engine_errors()
    )
    loop = simulate_loop(
        P,
        X0,
        StateFeedback(k),
        measurement=IdealMeasurement(errors=sensors.engine_errors()),
        duration=2.0,
        sampling=sampling,
    )
    np.testing.assert_allclose(engine.final_state, loop.final_state, rtol=1e-12, atol=1e-15)


def test_the_controller_assembly_follows_what_the_sensors_deliver():
    sampling = Sampling(dt=1e-3, rate=200.0, delay=2)
    assert isinstance(loop_controller("lqr", P, IDEAL, sampling), StateFeedback)
    partial = Sensors(outputs=CAMERA_OUTPUTS)
    fd = loop_controller("lqr", P, partial, sampling, estimator="fd")
    assert isinstance(fd, FiniteDifferenceFeedback) and fd.outputs == CAMERA_OUTPUTS
    obs = loop_controller("lqr", P, partial, sampling)
    assert isinstance(obs, ObserverFeedback)
    # exact sensors of part of the state: the filter is told the floors, not zero noise;
    # by default it is the robust filter (tuned for the model error over the tolerance)
    from equilibrist.design.output_feedback import ROBUST_FILTER

    k = make_controller("lqr", P, rate=200.0).gains
    by_hand = ObserverFeedback(
        P,
        k,
        rate=200.0,
        delay=2,
        measurement_std=STD_FLOOR,
        process_std=ROBUST_FILTER[0],
        acceleration_std=np.array(ROBUST_FILTER[1]),
    )
    np.testing.assert_array_equal(obs.M, by_hand.M)
    nominal = loop_controller("lqr", P, partial, sampling, estimator="observer")
    by_hand = ObserverFeedback(P, k, rate=200.0, delay=2, measurement_std=STD_FLOOR)
    np.testing.assert_array_equal(nominal.M, by_hand.M)
    k = np.array([-64.0, 4.5, -14.4, 0.53, -0.95])
    fixed = loop_controller("paper-slow", P, IDEAL, sampling, gains=k)
    np.testing.assert_array_equal(fixed.gains, k)


def test_a_reference_is_tracked_with_the_feed_forward_ahead_by_the_delay():
    class Ramp:
        def at(self, t):
            return np.array([0.001 * t, 0, 0, 0, 0]), 0.5 * t

    sampling = Sampling(dt=1e-3, rate=100.0, delay=2)
    c = loop_controller("lqr", P, IDEAL, sampling, reference=Ramp())
    assert c.lead == pytest.approx(0.02)
    y = np.zeros((1, 5))
    k = c.gains
    # V = u_ff(t + lead) + k . (y - x_ref(t))
    assert c(1.0, y)[0] == pytest.approx(0.5 * 1.02 - k[0] * 0.001)
    with pytest.raises(ParameterError, match="`controller` 'mpc' cannot track a reference"):
        loop_controller("mpc", P, IDEAL, sampling, reference=Ramp())


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Sensors(noise_std=0.1), "`noise_std` must be 0 for ideal sensors"),
        (lambda: Sensors(camera="camera"), "`camera` must be a CameraSetup"),
        (
            lambda: Sensors(camera=CameraSetup(z1=0.2, z2=0.8, h=2, k=1), encoder_noise_std=-1),
            "`encoder_noise_std` must be a finite number >= 0",
        ),
        (lambda: default_camera(P).engine_errors(), "the compiled engine measures"),
        (lambda: camera_sensors(geometry=(0.8, 0.2, 2.0, 1.0)), "z1"),
    ],
)
def test_bad_sensors_are_refused_with_the_field(make, match):
    with pytest.raises(ParameterError, match=match):
        make()


def test_camera_sensors_name_the_part_that_is_wrong():
    with pytest.raises(ParameterError) as info:
        camera_sensors(geometry=(0.25, 0.75, 2.0, 1.0), deltas=(0.0, 2.0, 0.0))
    assert info.value.field == "deltas"
