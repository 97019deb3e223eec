"""Bias compensation: integral action on the flywheel speed brings the flywheel to rest
under camera biases (the paper's Conclusion, item 3; erratum E4)."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup, MeasurementErrors, bias_flywheel_speed
from equilibrist.design.integral import flywheel_integral_gain, integral_closed_loop
from equilibrist.design.lqr import lqr_gains
from equilibrist.design.robust import robust_gains
from equilibrist.errors import DesignError, ParameterError
from equilibrist.registry import make_controller
from equilibrist.sim import Sampling
from equilibrist.sim.controllers import StateFeedback
from equilibrist.sim.integral import IntegralFeedback
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import CameraMeasurement, IdealMeasurement
from equilibrist.tolerance import sample_robots, uniform_tolerances

P = RobotParams()
SAMPLING = Sampling(rate=100.0, delay=1)
X0 = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
#: The camera of `compare`: misaligned by delta2 = 1 mrad, delta3 = 0.5 mrad.
CAMERA = CameraSetup(z1=P.a, z2=P.l, h=3.0, k=400.0, delta2=1e-3, delta3=5e-4)


def test_integral_gain_places_a_stable_slow_mode():
    for k in (lqr_gains(P), robust_gains(P), robust_gains(P, rate=100.0)):
        kI = flywheel_integral_gain(P, k, rate=0.3)
        # (I2): k_I = -sigma_I (c2 - c1 k5) / c1
        assert kI == pytest.approx(-0.3 * (P.c2 - P.c1 * k[4]) / P.c1)
        ev = np.linalg.eigvals(integral_closed_loop(P, k, kI))
        assert ev.real.max() < -0.1
        # the six-state loop has no eigenvalue at 0: integral action removed the
        # flywheel's freedom to spin at a constant speed
        assert np.abs(ev).min() > 0.1
    with pytest.raises(DesignError, match="`rate` must be > 0"):
        flywheel_integral_gain(P, lqr_gains(P), rate=0.0)
    with pytest.raises(DesignError, match="unstable"):
        flywheel_integral_gain(P, lqr_gains(P), rate=50.0)


def _phi_dot_settles(batch, threshold=0.1):
    """Time after which |phi'| stays below ``threshold`` (inf if it never does)."""
    tr = batch.trajectory(0)
    bad = np.abs(tr["phi_dot"]) >= threshold
    return tr["t"][bad].max() if bad.any() else 0.0


def test_bias_leaves_the_e4_speed_and_integral_action_removes_it():
    k = lqr_gains(P)
    e = MeasurementErrors(d_alpha=1e-3)
    plain = simulate_loop(
        P,
        X0,
        StateFeedback(k),
        measurement=IdealMeasurement(errors=e),
        duration=40.0,
        sampling=SAMPLING,
    )
    # without integral action the flywheel keeps the corrected (6.5) speed
    assert plain.final_state[0, 5] == pytest.approx(float(bias_flywheel_speed(P, k, e)), rel=1e-3)
    ctl = IntegralFeedback(k, flywheel_integral_gain(P, k), rate=100.0, u0=P.u0)
    fixed = simulate_loop(
        P,
        X0,
        ctl,
        measurement=IdealMeasurement(errors=e),
        duration=40.0,
        sampling=SAMPLING,
        save_every=10,
    )
    assert fixed.outcome_names == ["converged"]  # the *true* state in the 1e-3 ball
    assert _phi_dot_settles(fixed) < 30.0


def test_camera_in_the_loop_robust_integral_brings_the_flywheel_to_rest():
    """The section 6 camera (misaligned: alpha bias -1 mrad, beta +15 mrad), 100 Hz, one
    sample of delay, alpha' and beta' by differences: the flywheel is back below
    0.1 rad/s within 30 s, and the robot rests upright."""
    meas = CameraMeasurement(P, CAMERA)
    static = meas.static_errors()
    assert static.d_alpha == pytest.approx(-1e-3, rel=1e-3)
    ctl = make_controller("robust-integral", P, rate=100.0, delay=1, outputs=meas.outputs)
    b = simulate_loop(P, X0, ctl, measurement=meas, duration=40.0, sampling=SAMPLING, save_every=10)
    assert b.outcome_names == ["converged"]
    assert _phi_dot_settles(b) < 30.0
    # the integral holds the voltage the biased estimate would ask for, so that the robot
    # at rest gets none: k_I I = -k . x-hat (the robust filter's steady estimate; with
    # differences x-hat would be the biases themselves)
    k = robust_gains(P, rate=100.0)
    assert ctl.observer is not None
    assert ctl.integral_gain * ctl.integral[0] == pytest.approx(
        -float(np.dot(k, ctl.observer._xbar[0])), rel=0.05
    )
    # without the integral the same loop keeps the flywheel spinning
    plain = simulate_loop(
        P,
        X0,
        StateFeedback(k),
        measurement=IdealMeasurement(errors=static),
        duration=40.0,
        sampling=SAMPLING,
    )
    assert abs(plain.final_state[0, 5]) > 0.1


def test_integral_action_on_robots_within_tolerance():
    """One plant per trajectory in the loop: +-10 % robots, the camera's biases."""
    robots = sample_robots(P, uniform_tolerances(0.1, ("M", "J", "c1", "c2", "l", "R")), 16, seed=2)
    meas = IdealMeasurement(errors=CameraMeasurement(P, CAMERA).static_errors())
    ctl = make_controller("robust-integral", P, rate=100.0, delay=1)
    b = simulate_loop(
        robots, np.tile(X0, (16, 1)), ctl, measurement=meas, duration=40.0, sampling=SAMPLING
    )
    assert np.all(b.outcome == 1)
    np.testing.assert_allclose(b.params[:, 10], [r.c2 for r in robots])


def test_integral_feedback_checks_its_inputs():
    with pytest.raises(ParameterError, match="`integral_gain`"):
        IntegralFeedback(lqr_gains(P), float("nan"), rate=100.0, u0=12.0)
    with pytest.raises(ParameterError, match="`u0`"):
        IntegralFeedback(lqr_gains(P), -0.4, rate=100.0, u0=0.0)
    with pytest.raises(ParameterError, match="sequence of 2"):
        simulate_loop(
            [P], np.zeros((2, 6)), StateFeedback(lqr_gains(P)), duration=1.0, sampling=SAMPLING
        )
