"""The sampled closed loop: controllers, measurements (ideal, camera), simulate_loop, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from equilibrist.analysis.camera import (
    CameraSetup,
    MeasurementErrors,
    bias_flywheel_speed,
    bias_flywheel_speed_paper,
)
from equilibrist.cli import main
from equilibrist.design.paper import paper_fast_gains, paper_gains, paper_slow_gains
from equilibrist.errors import ParameterError
from equilibrist.params import RobotParams
from equilibrist.sim import Batch, Convergence, Outcome, Sampling, simulate
from equilibrist.sim.controllers import (
    FiniteDifferenceFeedback,
    ObserverFeedback,
    StateFeedback,
)
from equilibrist.sim.io import write_csv, write_npz, write_summary
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import (
    CAMERA_OUTPUTS,
    CameraMeasurement,
    IdealMeasurement,
)

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
K_FAST = paper_fast_gains(PAPER)
#: A design between the two of section 7 (exponents -3 ... -3.4).  The section 7 slow
#: gains do not survive 200 Hz sampling even with exact states (the engine lets the
#: robot fall, see test_slow_gains_fall_at_200_hz); these do.
K_MID = paper_gains(PAPER, [-3.0, -3.1, -3.2, -3.3, -3.4])
CAMERA = CameraSetup(z1=0.25, z2=0.75, h=2.0, k=1.0)
ANGLES = IdealMeasurement(outputs=CAMERA_OUTPUTS)


def _x0(*alpha: float) -> np.ndarray:
    x = np.zeros((len(alpha), 6))
    x[:, 0] = alpha
    return x


# ---------------------------------------------------------------- protocol, basics


def test_provided_controllers_compute_the_law_on_their_estimate():
    x = np.array([[1e-3, -2e-2, 3e-3, -4e-2, 0.5], [0.0, 0.0, 0.0, 0.0, 0.0]])
    sf = StateFeedback(K_SLOW)
    sf.reset(2, rng=np.random.default_rng(0))
    np.testing.assert_allclose(sf(0.0, x), x @ K_SLOW, rtol=1e-14)
    # differences: the second frame's velocities are (angle change) / T
    fd = FiniteDifferenceFeedback(K_SLOW, rate=100.0)
    fd.reset(2, rng=np.random.default_rng(0))
    y0 = x[:, [0, 1, 4]]
    fd(0.0, y0)
    y1 = y0 + np.array([[1e-4, -2e-3, 0.0]])
    est = fd.estimate(y1)
    np.testing.assert_allclose(est[:, 2:4], [[1e-2, -0.2], [1e-2, -0.2]], rtol=1e-9)
    # the observer at the equilibrium, measured exactly, stays at 0 volts
    obs = ObserverFeedback(PAPER, K_SLOW, rate=100.0)
    obs.reset(2, rng=np.random.default_rng(0))
    for j in range(5):
        assert np.all(obs(0.01 * j, np.zeros((2, 3))) == 0.0)


# ---------------------------------------------------------------- engine equality


@pytest.mark.parametrize(
    "kw",
    [
        {"sampling": Sampling(rate=1000.0), "gains": K_SLOW},
        {"sampling": Sampling(rate=200.0, delay=2, quantization=0.05), "gains": K_MID},
        {
            "sampling": Sampling(rate=500.0, delay=1),
            "measurement_bias": [1e-4, -2e-4, 0, 1e-4, 0.01],
            "gains": K_MID,
        },
    ],
)
def test_state_feedback_equals_compiled_engine(kw):
    # Same core, same held voltage, same checks: the Python loop is the engine
    x0 = _x0(0.002, 0.05, 0.15)
    x0[2, 4] = 0.3
    kw = dict(kw)
    gains = kw.pop("gains")
    bias = kw.pop("measurement_bias", None)
    scale = [2e-3, -1e-3, 0.0, 1e-2, 0.0] if bias is not None else None
    errors = None
    if bias is not None:
        names = ("d_alpha", "d_beta", "dbar_alpha", "dbar_beta", "dbar_phi")
        pnames = ("dp_alpha", "dp_beta", "dpbar_alpha", "dpbar_beta", "dpbar_phi")
        errors = MeasurementErrors(
            **dict(zip(names, bias, strict=True)), **dict(zip(pnames, scale, strict=True))
        )
    ref = simulate(PAPER, x0, gains=gains, duration=4.0, save_every=25, errors=errors, **kw)
    got = simulate_loop(
        PAPER,
        x0,
        StateFeedback(gains),
        measurement=IdealMeasurement(errors=errors),
        duration=4.0,
        save_every=25,
        **kw,
    )
    assert isinstance(got, Batch)
    np.testing.assert_array_equal(got.outcome, ref.outcome)
    assert len(set(ref.outcome_names)) > 1  # the cases end differently
    # with errors the loop measures x + bias + p x, the engine folds them into the
    # gains: the same law summed in another order, equal to rounding
    tol = 0.0 if errors is None else 1e-9
    np.testing.assert_allclose(got.t_event, ref.t_event, rtol=0, atol=tol)
    np.testing.assert_allclose(got.final_state, ref.final_state, rtol=0, atol=tol)
    np.testing.assert_array_equal(np.isnan(got.records), np.isnan(ref.records))
    np.testing.assert_allclose(got.records, ref.records, rtol=0, atol=tol)
    np.testing.assert_array_equal(got.gains, ref.gains)


def test_convergence_matches_engine():
    # a converged outcome: t_event is the entry into the ball, as in the engine
    conv = Convergence(tol=0.05, tol_phi_dot=1.0, hold_time=0.2)
    kw = {"duration": 3.0, "sampling": Sampling(rate=1000.0), "convergence": conv}
    ref = simulate(PAPER, _x0(0.002), gains=K_SLOW, **kw)
    got = simulate_loop(PAPER, _x0(0.002), StateFeedback(K_SLOW), **kw)
    assert ref.outcome_names == got.outcome_names == ["converged"]
    assert got.t_event[0] == pytest.approx(ref.t_event[0], abs=1e-12)
    np.testing.assert_allclose(got.final_state, ref.final_state, atol=1e-10)


def test_slow_gains_fall_at_200_hz():
    # why K_MID: the section 7 slow gains need a faster loop even with exact states
    ref = simulate(PAPER, _x0(0.002), gains=K_SLOW, duration=8.0, sampling=Sampling(rate=200.0))
    assert ref.outcome_names == ["floor"]
    ok = simulate(PAPER, _x0(0.002), gains=K_MID, duration=8.0, sampling=Sampling(rate=200.0))
    assert ok.outcome_names == ["converged"]


# ---------------------------------------------------------------- camera


@pytest.mark.parametrize("estimator", ["fd", "observer"])
def test_perfect_camera_equals_ideal_angle_sensors(estimator):
    # A perfectly aligned, noise-free camera inverts (6.2) exactly: the controller sees
    # the same alpha, beta as from ideal angle sensors, to rounding
    def controller():
        if estimator == "fd":
            return FiniteDifferenceFeedback(K_MID, rate=200.0)
        return ObserverFeedback(PAPER, K_MID, rate=200.0)

    x0 = _x0(0.002, 0.03)
    kw = {"duration": 3.0, "sampling": Sampling(rate=200.0)}
    cam = simulate_loop(PAPER, x0, controller(), measurement=CameraMeasurement(PAPER, CAMERA), **kw)
    ideal = simulate_loop(PAPER, x0, controller(), measurement=ANGLES, **kw)
    np.testing.assert_array_equal(cam.outcome, ideal.outcome)
    np.testing.assert_allclose(cam.final_state, ideal.final_state, rtol=0, atol=1e-12)


def test_camera_errors_equal_ideal_with_the_same_errors():
    # constant and proportional errors act on the true angles, as in section 6
    errors = MeasurementErrors(
        d_alpha=1e-4, d_beta=-3e-4, dp_alpha=0.02, dp_beta=-0.01, dbar_phi=0.02, dpbar_phi=1e-3
    )
    kw = {"duration": 2.0, "sampling": Sampling(rate=200.0)}
    x0 = _x0(0.002)
    cam = simulate_loop(
        PAPER,
        x0,
        FiniteDifferenceFeedback(K_MID, rate=200.0),
        measurement=CameraMeasurement(PAPER, CAMERA, errors=errors),
        **kw,
    )
    ideal = simulate_loop(
        PAPER,
        x0,
        FiniteDifferenceFeedback(K_MID, rate=200.0),
        measurement=IdealMeasurement(errors=errors, outputs=CAMERA_OUTPUTS),
        **kw,
    )
    np.testing.assert_allclose(cam.final_state, ideal.final_state, rtol=0, atol=1e-12)


def test_camera_static_errors_are_the_section_6_biases():
    cam = CameraMeasurement(
        PAPER, CameraSetup(z1=0.25, z2=0.75, h=2.0, delta1=0.01, delta2=2e-3, delta3=-1e-3)
    )
    e = cam.static_errors()
    assert e.d_alpha == pytest.approx(-math.atan(2e-3), rel=1e-12)  # (6.3), corrected
    # small-alpha (6.4) with the aligned inversion: beta error d3 h/(2R) + d2 plus the
    # alpha error (second-order terms ~ d2^2 are left out)
    assert e.d_beta == pytest.approx(-1e-3 * 2.0 / (2 * 0.05) + 2e-3 + e.d_alpha, rel=1e-5)
    y = cam(0.0, np.zeros((1, 6)))
    np.testing.assert_allclose(y[0], [e.d_alpha, e.d_beta, 0.0], atol=1e-15)


def test_camera_misalignment_leaves_the_corrected_65_flywheel_speed():
    # The fast k4 = 0 gains on a misaligned camera with differenced velocities: the
    # angles return to 0 and the flywheel keeps the speed of the corrected (6.5),
    # phi' = c1 du / (c2 - c1 k5).  The equilibrium is exact for the sampled loop
    # too (differences of constant angles vanish), so the only error is the
    # transient left at the end: the slowest mode of this loop decays about as
    # exp(-5.6 t) (measured: 1.4e-5 at 2 s, 4e-8 at 3 s), hence 2.5 s and rtol 1e-4.
    # 4 kHz: with gains of 1e4 V/rad the lag T/2 of the differences must be tiny.
    camera = CameraSetup(z1=0.25, z2=0.75, h=2.0, delta1=0.01, delta2=2e-5, delta3=1e-5)
    meas = CameraMeasurement(PAPER, camera)
    errors = meas.static_errors()
    expected = float(bias_flywheel_speed(PAPER, K_FAST, errors))
    assert abs(PAPER.c2 * expected / PAPER.c1) < 0.1 * PAPER.u0  # reachable, unsaturated
    rate = 4000.0
    b = simulate_loop(
        PAPER,
        np.zeros(6),
        FiniteDifferenceFeedback(K_FAST, rate=rate),
        measurement=meas,
        duration=2.5,
        sampling=Sampling(dt=1 / rate, rate=rate),
        convergence=Convergence(tol_phi_dot=math.inf, hold_time=10.0),
    )
    assert b.outcome_names == ["timeout"]
    x = b.final_state[0]
    assert np.all(np.abs(x[[0, 1, 3, 4]]) < 1e-7)
    assert x[5] == pytest.approx(expected, rel=1e-4)
    # the formula as printed is off by two orders of magnitude here
    paper = float(bias_flywheel_speed_paper(PAPER, K_FAST, errors))
    assert abs(paper - x[5]) > 10 * abs(x[5])


def test_camera_velocity_errors_are_rejected():
    with pytest.raises(ParameterError, match=r"`errors\.dbar_alpha` must be 0"):
        CameraMeasurement(PAPER, CAMERA, errors=MeasurementErrors(dbar_alpha=0.1))
    with pytest.raises(ParameterError, match="`noise_std` must be"):
        CameraMeasurement(PAPER, CAMERA, noise_std=-1.0)
    with pytest.raises(ParameterError, match="`seed` must be"):
        CameraMeasurement(PAPER, CAMERA, seed=-3)


def test_angle_noise_std_matches_sampled_noise():
    cam = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, seed=5)
    sa, sb = cam.angle_noise_std()
    # alpha: sqrt(2) sigma / (k (z2 - z1)) at alpha = 0
    assert sa == pytest.approx(math.sqrt(2) * 1e-4 / 0.5, rel=1e-6)
    y = cam(0.0, np.zeros((20000, 6)))
    assert np.std(y[:, 0]) == pytest.approx(sa, rel=0.03)
    assert np.std(y[:, 1]) == pytest.approx(sb, rel=0.03)


# ---------------------------------------------------------------- seeds


def _noisy_run(seed: int, meas_seed: int) -> Batch:
    meas = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, encoder_noise_std=0.01, seed=meas_seed)
    sa, sb = meas.angle_noise_std()
    ctl = ObserverFeedback(PAPER, K_MID, rate=200.0, measurement_std=(sa, sb, 0.01))
    return simulate_loop(
        PAPER,
        _x0(0.002, 0.01),
        ctl,
        measurement=meas,
        duration=1.0,
        sampling=Sampling(rate=200.0),
        seed=seed,
        save_every=20,
    )


def test_same_seed_same_run_different_seed_different_run():
    a, b = _noisy_run(0, 7), _noisy_run(0, 7)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    np.testing.assert_array_equal(a.records, b.records)
    c = _noisy_run(0, 8)
    assert np.all(a.final_state[:, [0, 1, 3, 4, 5]] != c.final_state[:, [0, 1, 3, 4, 5]])


def test_measurement_object_reused_gives_the_same_run():
    meas = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, seed=3)
    runs = [
        simulate_loop(
            PAPER,
            _x0(0.002),
            FiniteDifferenceFeedback(K_MID, rate=200.0),
            measurement=meas,
            duration=0.5,
            sampling=Sampling(rate=200.0),
        )
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].final_state, runs[1].final_state)


# ---------------------------------------------------------------- observer


def test_observer_error_dynamics_are_stable_and_placeable():
    obs = ObserverFeedback(PAPER, K_MID, rate=200.0)
    assert np.max(np.abs(np.linalg.eigvals(obs.error_matrix()))) < 1.0
    poles = [-20.0, -22.0, -24.0, -26.0, -28.0]
    obs = ObserverFeedback(PAPER, K_MID, rate=200.0, poles=poles)
    got = np.sort(np.linalg.eigvals(obs.error_matrix()).real)
    np.testing.assert_allclose(got, np.sort(np.exp(np.array(poles) / 200.0)), rtol=1e-8)


def test_observer_recovers_with_noise_where_differences_chatter():
    # 200 Hz, image noise 0.1 mm (alpha noise 2.8e-4 rad, beta 1.8e-3 rad), encoder
    # noise 0.01 rad/s; both recover from alpha0 = 0.002, but differencing turns the
    # noise into volts of chatter (k3 sqrt(2) sigma_alpha / T ~ 5 V)
    meas = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, encoder_noise_std=0.01, seed=11)
    sa, sb = meas.angle_noise_std()
    kw = {"measurement": meas, "duration": 8.0, "sampling": Sampling(rate=200.0), "save_every": 5}
    obs = simulate_loop(
        PAPER,
        _x0(0.002),
        ObserverFeedback(PAPER, K_MID, rate=200.0, measurement_std=(sa, sb, 0.01)),
        **kw,
    )
    fd = simulate_loop(PAPER, _x0(0.002), FiniteDifferenceFeedback(K_MID, rate=200.0), **kw)
    assert obs.outcome_names == ["timeout"]  # upright; noise keeps it out of the 1e-3 ball
    tail = obs.trajectory()
    last = tail["t"] >= 6.0
    assert np.max(np.abs(tail["alpha"][last])) < 2e-3
    assert np.max(np.abs(tail["beta"][last])) < 2e-2
    u_obs = np.std(tail["u"][last])
    u_fd = np.std(fd.trajectory()["u"][fd.trajectory()["t"] >= 6.0])
    assert u_obs < 0.2 and u_fd > 10 * u_obs


def test_observer_with_delay_recovers():
    meas = CameraMeasurement(PAPER, CAMERA, noise_std=1e-5, seed=2)
    ctl = ObserverFeedback(PAPER, K_MID, rate=200.0, delay=1, quantization=0.01)
    b = simulate_loop(
        PAPER,
        _x0(0.002),
        ctl,
        measurement=meas,
        duration=8.0,
        sampling=Sampling(rate=200.0, delay=1, quantization=0.01),
    )
    assert b.outcome_names in (["timeout"], ["converged"])
    assert abs(b.final_state[0, 0]) < 1e-3


# ---------------------------------------------------------------- user controllers


class Bangbang:
    """A user's controller: a plain class, its own state, its own random dither."""

    def __init__(self, gains):
        self.gains = np.asarray(gains)
        self.calls = 0

    def reset(self, n, *, rng):
        self.calls = 0
        self.rng = rng

    def __call__(self, t, y):
        self.calls += 1
        return y @ self.gains + 1e-6 * self.rng.standard_normal(y.shape[0])


def test_custom_controller_is_accepted():
    ctl = Bangbang(K_MID)
    b = simulate_loop(
        PAPER, _x0(0.002, 0.01), ctl, duration=2.0, sampling=Sampling(rate=100.0), seed=4
    )
    assert ctl.calls == 201  # samples at 0, 0.01, ..., 2.0
    ref = simulate_loop(
        PAPER, _x0(0.002, 0.01), StateFeedback(K_MID), duration=2.0, sampling=Sampling(rate=100.0)
    )
    np.testing.assert_allclose(b.final_state, ref.final_state, atol=1e-5)
    np.testing.assert_array_equal(b.gains, np.tile(K_MID, (2, 1)))
    again = simulate_loop(
        PAPER,
        _x0(0.002, 0.01),
        Bangbang(K_MID),
        duration=2.0,
        sampling=Sampling(rate=100.0),
        seed=4,
    )
    np.testing.assert_array_equal(b.final_state, again.final_state)

    class NoGains:
        def reset(self, n, *, rng):
            pass

        def __call__(self, t, y):
            return np.zeros(y.shape[0])

    b = simulate_loop(PAPER, _x0(0.002), NoGains(), duration=0.1, sampling=Sampling(rate=100.0))
    assert np.all(np.isnan(b.gains))


def test_loop_batch_writes_with_io(tmp_path):
    meas = CameraMeasurement(PAPER, CAMERA, noise_std=1e-5, seed=1)
    b = simulate_loop(
        PAPER,
        _x0(0.002),
        FiniteDifferenceFeedback(K_MID, rate=200.0),
        measurement=meas,
        duration=0.5,
        sampling=Sampling(rate=200.0),
        save_every=10,
    )
    write_csv(b, tmp_path / "t.csv")
    write_npz(b, tmp_path / "t.npz")
    s = json.loads(write_summary(b, tmp_path / "s.json").read_text())
    assert s["options"]["measurement"]["kind"] == "CameraMeasurement"
    assert Outcome(int(b.outcome[0])) is Outcome.TIMEOUT


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"sampling": Sampling()}, "`rate` must be given"),
        ({"sampling": "100 Hz"}, "`sampling` must be a Sampling"),
        ({"sampling": Sampling(rate=100.0), "duration": 0.0015}, "`duration` must be a whole"),
        ({"sampling": Sampling(rate=100.0), "seed": -1}, "`seed` must be"),
    ],
)
def test_loop_rejects_bad_options(kw, match):
    opts = {"duration": 0.1, **kw}
    with pytest.raises(ParameterError, match=match):
        simulate_loop(PAPER, _x0(0.002), StateFeedback(K_SLOW), **opts)


def test_loop_rejects_inconsistent_parts():
    with pytest.raises(ParameterError, match="`rate` must equal the controller's rate"):
        simulate_loop(
            PAPER,
            _x0(0.002),
            FiniteDifferenceFeedback(K_MID, rate=100.0),
            measurement=ANGLES,
            duration=0.1,
            sampling=Sampling(rate=200.0),
        )
    with pytest.raises(ParameterError, match="`delay` must equal the controller's delay"):
        simulate_loop(
            PAPER,
            _x0(0.002),
            ObserverFeedback(PAPER, K_MID, rate=200.0, delay=1),
            measurement=ANGLES,
            duration=0.1,
            sampling=Sampling(rate=200.0),
        )
    with pytest.raises(ParameterError, match=r"`y` must have shape \(n, 5\)"):
        simulate_loop(
            PAPER,
            _x0(0.002),
            StateFeedback(K_MID),
            measurement=ANGLES,
            duration=0.1,
            sampling=Sampling(rate=200.0),
        )

    class Wrong:
        def reset(self, n, *, rng):
            pass

        def __call__(self, t, y):
            return np.zeros(3)

    with pytest.raises(ParameterError, match="must return 1 voltages"):
        simulate_loop(PAPER, _x0(0.002), Wrong(), duration=0.1, sampling=Sampling(rate=100.0))
    with pytest.raises(ParameterError, match="`gains` has 2 rows"):
        simulate_loop(
            PAPER,
            _x0(0.002),
            StateFeedback(np.tile(K_MID, (2, 1))),
            duration=0.1,
            sampling=Sampling(rate=100.0),
        )


# ---------------------------------------------------------------- CLI


def _run_cli(tmp_path, *argv):
    k = ",".join(f"{v:.17g}" for v in K_MID)
    return main(
        ["simulate", f"--gains={k}", "--duration", "1", "--no-plot", "--out", str(tmp_path), *argv]
    )


def test_cli_camera_observer(tmp_path, capsys):
    assert (
        _run_cli(
            tmp_path,
            "--rate",
            "200",
            "--measurement",
            "camera",
            "--noise",
            "1e-4",
            "--camera-deltas=0.01,1e-5,-1e-5",
            "--camera-bias",
            "1e-5,0",
            "--camera-scale",
            "0.01,0.01",
            "--estimator",
            "observer",
            "--seed",
            "3",
        )
        == 0
    )
    assert "outcome: timeout at t = 1.000 s" in capsys.readouterr().out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["options"]["controller"]["kind"] == "ObserverFeedback"
    assert s["options"]["measurement"]["camera"]["delta2"] == 1e-05


def test_cli_ideal_loop_equals_engine(tmp_path):
    assert _run_cli(tmp_path / "a", "--rate", "200") == 0
    assert _run_cli(tmp_path / "b", "--rate", "200", "--measurement", "ideal") == 0
    a = json.loads((tmp_path / "a" / "summary.json").read_text())["trajectories"][0]
    b = json.loads((tmp_path / "b" / "summary.json").read_text())["trajectories"][0]
    np.testing.assert_allclose(a["final_state"], b["final_state"], atol=1e-10)


@pytest.mark.parametrize(
    ("argv", "option", "value"),
    [
        (["--measurement", "camera"], "--rate", "not given"),
        (["--rate", "200", "--measurement", "eyes"], "--measurement", "eyes"),
        (["--rate", "200", "--estimator", "kalman"], "--estimator", "kalman"),
        (["--rate", "200", "--noise", "1e-3"], "--noise", "0.001"),
        (["--rate", "200", "--measurement", "camera", "--noise", "-1"], "--noise", "-1"),
        (
            ["--rate", "200", "--measurement", "camera", "--camera-deltas", "1,2"],
            "--camera-deltas",
            "1,2",
        ),
        (
            ["--rate", "200", "--measurement", "camera", "--camera-deltas", "0,0.9,0"],
            "--camera-deltas",
            "0,0.9,0",
        ),
        (
            ["--rate", "200", "--measurement", "camera", "--camera-bias", "x,1"],
            "--camera-bias",
            "x,1",
        ),
        (
            ["--rate", "200", "--measurement", "camera", "--camera-scale=-1,0"],
            "--camera-scale",
            "-1,0",
        ),
        (
            ["--rate", "200", "--measurement", "camera", "--camera-geometry", "0.5,0.2,2,1"],
            "--camera-geometry",
            "0.5,0.2,2,1",
        ),
        (["--rate", "200", "--seed", "-2"], "--seed", "-2"),
    ],
)
def test_cli_bad_measurement_options(tmp_path, capsys, argv, option, value):
    assert _run_cli(tmp_path, *argv) == 2
    err = capsys.readouterr().err
    assert f"`{option}`" in err and value in err and err.count("\n") == 1
    assert not tmp_path.exists() or not any(tmp_path.iterdir())


# ---------------------------------------------------------------- recorded samples
def test_recording_samples_changes_nothing_and_records_what_the_loop_did():
    s = Sampling(dt=1e-3, rate=200.0, delay=1, quantization=0.05)
    m = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, encoder_noise_std=1e-3, seed=4)
    kw = dict(measurement=m, duration=2.0, sampling=s, save_every=5)
    c = FiniteDifferenceFeedback(K_MID, rate=200.0)
    a = simulate_loop(PAPER, _x0(0.002, -0.001), c, **kw)
    b = simulate_loop(PAPER, _x0(0.002, -0.001), c, record_samples=True, **kw)
    assert a.samples is None
    np.testing.assert_array_equal(a.records, b.records)
    np.testing.assert_array_equal(a.final_state, b.final_state)
    r = b.samples
    assert r.outputs == CAMERA_OUTPUTS and r.y.shape == (2, 401, 3) and r.t[1] == 0.005
    # the applied voltage: the command of one sample earlier through (4.5), 0 at first
    from equilibrist.sim.core import limit_voltage

    np.testing.assert_array_equal(r.u[:, 0], 0.0)
    np.testing.assert_array_equal(r.u[:, 1:], limit_voltage(r.command[:, :-1], 12.0, 0.05))
    # the true state at a sample is the record at that step, the held u its voltage
    np.testing.assert_array_equal(r.state[:, :, :6][:, ::1][:, :400], b.records[:, :400, 1:7])
    np.testing.assert_array_equal(r.u[:, :400], b.records[:, :400, 7])


def test_a_recorded_run_is_a_log_that_round_trips(tmp_path):
    from equilibrist.runlog import load_log, write_log

    s = Sampling(dt=1e-3, rate=200.0)
    m = CameraMeasurement(PAPER, CAMERA, noise_std=1e-4, encoder_noise_std=1e-3, seed=1)
    c = ObserverFeedback(PAPER, K_MID, rate=200.0, measurement_std=[2.8e-4, 1.8e-3, 1e-3])
    b = simulate_loop(
        PAPER, _x0(0.002), c, measurement=m, duration=1.0, sampling=s, record_samples=True
    )
    log = b.samples.log()
    assert log.meta == {"rate": 200.0, "source": "equilibrist simulate", "dt": 0.001, "delay": 0}
    assert log.sensors == "angles" and len(log) == 201
    np.testing.assert_array_equal(log["true_alpha"], b.samples.state[0, :, 0])
    for suffix in (".csv", ".npz"):
        back = load_log(write_log(log, tmp_path / f"run{suffix}"))
        for name, col in log.columns.items():
            assert np.array_equal(back[name], col), name


def test_a_log_needs_the_angles_and_the_flywheel_speed():
    class Zero:
        def reset(self, n, *, rng):
            pass

        def __call__(self, t, y):
            return np.zeros(y.shape[0])

    b = simulate_loop(
        PAPER,
        _x0(0.0),
        Zero(),
        measurement=IdealMeasurement(outputs=("alpha", "alpha_dot")),
        duration=0.5,
        sampling=Sampling(rate=200.0),
        record_samples=True,
    )
    with pytest.raises(ParameterError, match="missing beta, phi_dot"):
        b.samples.log()


def test_a_log_stops_where_the_robot_fell():
    b = simulate_loop(
        PAPER,
        _x0(0.05),
        StateFeedback(K_MID),
        duration=5.0,
        sampling=Sampling(rate=200.0),
        record_samples=True,
    )
    assert b.outcome_names[0] != "timeout" and b.t_event[0] > 0.5
    log = b.samples.log()
    assert log["t"][-1] <= b.t_event[0] + 1e-12
    assert np.all(np.isnan(b.samples.u[0, len(log) :]))


def test_one_controller_on_robots_that_differ():
    robots = [PAPER, RobotParams(J=0.25), RobotParams(c2=0.7)]
    b = simulate_loop(
        robots,
        _x0(0.002, 0.002, 0.002),
        StateFeedback(K_MID),
        duration=1.0,
        sampling=Sampling(rate=200.0),
    )
    for i, r in enumerate(robots):
        one = simulate_loop(
            r, _x0(0.002), StateFeedback(K_MID), duration=1.0, sampling=Sampling(rate=200.0)
        )
        np.testing.assert_array_equal(b.final_state[i], one.final_state[0])
    with pytest.raises(ParameterError, match="one per trajectory"):
        simulate_loop(
            robots[:2],
            np.zeros((3, 6)),
            StateFeedback(K_MID),
            duration=1.0,
            sampling=Sampling(rate=200.0),
        )
