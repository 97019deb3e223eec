"""Sensor suites as data (issue 20): presets, the [sensors] table, the measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.errors import ParameterError
from equilibrist.sensors import (
    SUITES,
    Encoder,
    get_suite,
    measurement,
    suite_from_mapping,
)

P = RobotParams()


def test_presets_outputs_and_loop_timing():
    assert get_suite("ideal").full_state and not get_suite("ideal").noisy
    cam = get_suite("camera")
    assert cam.outputs == ("alpha", "beta", "phi_dot")
    assert (cam.rate, cam.delay) == (100.0, 1)
    assert get_suite("camera+gyro").outputs == ("alpha", "beta", "alpha_dot", "phi_dot")
    assert set(SUITES) == {"ideal", "camera", "camera+gyro", "noisy-state"}


def test_unknown_preset_names_option():
    with pytest.raises(ParameterError, match="`--sensors` must be one of ideal, camera"):
        get_suite("kinect", option="--sensors")


def test_table_overrides_and_strict_keys():
    s = suite_from_mapping({"preset": "camera+gyro", "gyro": {"bias": 0.0}, "name": "bench"})
    assert s.name == "bench" and s.gyro.bias == 0.0 and s.gyro.noise_density == 1.75e-4
    assert suite_from_mapping({"preset": "camera+gyro", "gyro": False}).gyro is None
    with pytest.raises(ParameterError, match=r"unknown key \[sensors.camera\] 'fps'"):
        suite_from_mapping({"preset": "camera", "camera": {"fps": 30}}, source="r.toml")
    with pytest.raises(ParameterError, match=r"r.toml: .*`rate` must be a finite number > 0"):
        suite_from_mapping({"preset": "camera", "camera": {"rate": -1}}, source="r.toml")
    with pytest.raises(ParameterError, match="needs a `camera`"):
        suite_from_mapping({"encoder": {"noise": 0.1}})
    with pytest.raises(ParameterError, match=r"unknown key \[sensors\] 'lidar'"):
        suite_from_mapping({"lidar": {}})


def test_toml_round_trip():
    for s in SUITES.values():
        table = s.to_toml()
        assert suite_from_mapping({"preset": s.name, **table}) == s


def test_camera_biases_are_section_6():
    """At the upright pose the aligned estimate of a misaligned camera is off by
    -arctan(delta2) on alpha (6.3) and about (delta3 h + 2 R delta2) / (2 R) plus the
    alpha error on beta (6.4) (CameraMeasurement's docstring)."""
    m = measurement(P, get_suite("camera"))
    b = m.static_bias()
    d2, d3, h = 1e-3, 5e-4, 3.0
    assert b[0] == pytest.approx(-math.atan(d2), rel=1e-9)
    assert b[1] == pytest.approx((d3 * h + 2 * P.R * d2) / (2 * P.R) + b[0], rel=1e-3)


def test_encoder_counts_difference_and_noise_levels():
    """phi' is a difference of counts: on a flywheel at constant speed the mean over
    many frames is the speed (the roundings telescope), each sample within one count."""
    suite = suite_from_mapping(
        {"preset": "camera", "camera": {"alpha_noise": 0, "beta_noise": 0}, "encoder": {"noise": 0}}
    )
    m = measurement(P, suite)
    m.reset(1)
    q = Encoder().step(P)
    speed, T = 1.234, 0.01
    ys = [m(j * T, np.array([[0, 0, speed * j * T, 0, 0, speed]]))[0, 2] for j in range(400)]
    assert np.all(np.abs(np.array(ys) - speed) <= q / T + 1e-12)
    assert np.mean(ys) == pytest.approx(speed, abs=q / T / 400 * 2)
    std = get_suite("camera").noise_std(P, 100.0)
    assert std[2] == pytest.approx(math.sqrt(1e-6 + (q * 100) ** 2 / 6))


def test_same_seed_same_noise_and_gyro_bias():
    m = measurement(P, get_suite("camera+gyro"), seed=4)
    x = np.zeros((3, 6))
    m.reset(3)
    a = m(0.0, x)
    m.reset(3)
    assert np.array_equal(a, m(0.0, x))
    many = np.zeros((20000, 6))
    m.reset(20000)
    g = m(0.0, many)[:, 2]
    assert g.mean() == pytest.approx(1e-3, abs=5 * 1.24e-3 / math.sqrt(20000))
    assert g.std() == pytest.approx(1.75e-4 * math.sqrt(50.0), rel=0.03)


def test_fast_camera_estimate_is_the_analysis_functions():
    """The written-out (6.1)-(6.4) of the measurement equals image_points +
    estimate_angles of analysis.camera over tilts up to 1.2 rad and beta up to 0.5."""
    from dataclasses import replace as dc_replace

    from equilibrist.sensors import Camera, SensorSuite

    rng = np.random.default_rng(0)
    x = np.zeros((500, 6))
    x[:, 0] = rng.uniform(-1.2, 1.2, 500)
    x[:, 1] = rng.uniform(-0.5, 0.5, 500)
    for cam in (Camera(), Camera(delta1=2e-3, delta2=-3e-3, delta3=1e-3, distance=2.0)):
        suite = dc_replace(get_suite("camera"), camera=cam)
        assert isinstance(suite, SensorSuite)
        m = measurement(P, suite)
        fa, fb = m._angles(x)
        ra, rb = m._angles_reference(x)
        assert np.allclose(fa, ra, rtol=0, atol=1e-12)
        assert np.allclose(fb, rb, rtol=0, atol=1e-11)


def test_robot_file_sensors_table(tmp_path):
    import tomli_w

    from equilibrist.sensors import load_suite, resolve_suite
    from equilibrist.tolerance import load_robot

    path = tmp_path / "robot.toml"
    path.write_text(
        tomli_w.dumps(
            {**P.to_dict(), "sensors": {"preset": "camera", "encoder": {"counts_per_rev": 1024}}}
        )
    )
    params, _ = load_robot(path)  # the parameters loader accepts the table
    assert params == P
    suite = load_suite(path)
    assert suite.encoder.counts_per_rev == 1024 and suite.camera.rate == 100.0
    assert resolve_suite("file", path) == suite
    path.write_text(tomli_w.dumps({**P.to_dict(), "sensors": {"encoder": {"cpr": 1}}}))
    with pytest.raises(ParameterError, match=r"robot.toml: unknown key \[sensors.encoder\]"):
        load_suite(path)
    plain = tmp_path / "plain.toml"
    plain.write_text(tomli_w.dumps(P.to_dict()))
    assert load_suite(plain) is None
    with pytest.raises(ParameterError, match="has none"):
        resolve_suite("file", plain)


def test_a_suite_goes_where_scenarios_sensors_go():
    """scenarios.loop_controller builds the controller for a suite (gyro included), told
    the suite's noise, on the robust filter; the engine refuses a noisy suite."""
    from equilibrist.scenarios import loop_controller
    from equilibrist.sim.controllers import ObserverFeedback
    from equilibrist.sim.loop import simulate_loop
    from equilibrist.sim.options import Sampling

    suite = get_suite("camera+gyro")
    sampling = Sampling(rate=suite.rate, delay=suite.delay)
    c = loop_controller("robust", P, suite, sampling)
    assert isinstance(c, ObserverFeedback) and c.M.shape == (5, 4)
    assert c.outputs == suite.measured()
    b = simulate_loop(
        P,
        [0.005, 0, 0, 0, 0, 0],
        c,
        measurement=suite.measurement(P, seed=2),
        duration=1.0,
        sampling=sampling,
    )
    assert b.outcome_names == ["timeout"]
    assert get_suite("ideal").engine_errors() is None
    with pytest.raises(ParameterError, match="runs in the Python loop"):
        suite.engine_errors()
    e = suite.static_errors(P)
    assert e.d_alpha == pytest.approx(-1e-3, rel=1e-3) and e.dbar_alpha == 1e-3


@pytest.mark.parametrize("command", ["simulate", "manoeuvre"])
def test_a_camera_suite_sets_the_rate_and_delay(tmp_path, capsys, command):
    """``--sensors camera`` runs at the camera's frame rate and latency without --rate and
    --delay (docs/sensors.md); another rate or delay is refused in one line, naming the
    camera's, before anything is written."""
    import json

    from equilibrist.cli import main

    if command == "simulate":
        argv = ["simulate", "--controller", "robust", "--duration", "1", "--no-plot"]
    else:
        argv = ["manoeuvre", "tilt", "--settle", "1", "--no-plot", "--no-progress"]
    argv += ["--sensors", "camera"]
    out = tmp_path / "ok"
    assert main([*argv, "--out", str(out)]) == 0, capsys.readouterr().err
    name = "summary.json"
    text = (out / name).read_text()
    assert '"rate": 100.0' in text and '"delay": 1' in text, text[:400]
    json.loads(text)
    for extra, fragment in (
        (["--rate", "50"], "`--rate` must be 100 for --sensors camera"),
        (["--delay", "2"], "`--delay` must be 1 for --sensors camera"),
    ):
        capsys.readouterr()
        bad = tmp_path / "bad"
        assert main([*argv, *extra, "--out", str(bad)]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, err
        assert not bad.exists()


def test_simulate_reports_held_with_the_band_it_was_given(tmp_path, capsys):
    """``simulate`` says whether a noisy run was held and writes it, with its band and
    figures, to summary.json: the camera suite's robust-output run is held at the default
    band (0.48 V of fluctuation) and not held when the band asks for 0.1 V; a converged
    noise-free run is held, its window figures null (it stopped), never NaN."""
    import json

    from equilibrist.cli import main

    argv = ["simulate", "--controller", "robust-output", "--sensors", "camera", "--no-plot"]
    argv += ["--duration", "20"]
    for band, want in ((None, True), ("5e-3,0.03,0.1,5", False)):
        out = tmp_path / f"s{want}"
        extra = [] if band is None else ["--held-band", band]
        assert main([*argv, *extra, "--out", str(out)]) == 0
        printed = capsys.readouterr().out
        assert ("held: yes" if want else "held: no") in printed, printed
        h = json.loads((out / "summary.json").read_text())["held"]
        run = h["runs"][0]
        assert run["held"] is want and run["no_failure"] is True
        assert 0.2 < run["voltage_rms"] < 1.0  # the camera's noise through the filter
        assert run["alpha_max"] < 5e-3 and run["beta_max"] < 0.03
        assert h["band"]["voltage_rms"] == (1.0 if band is None else 0.1)
    out = tmp_path / "lqr"
    assert main(["simulate", "--controller", "lqr", "--no-plot", "--out", str(out)]) == 0
    assert "held: yes (converged)" in capsys.readouterr().out
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and json.loads(text)["held"]["runs"][0]["alpha_max"] is None


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["simulate", "--held-band", "1,2,3"], "`--held-band` must be 4 finite"),
        (["simulate", "--held-band", "1,2,3,-1"], "each > 0"),
        (["simulate", "--held-band", "1,2,nan,1"], "`--held-band` must be 4 finite"),
        (["robust", "--held-band", "1,1,1,1"], "`--held-band` is used with --sensors only"),
        (["region", "montecarlo", "--held-band", "1,1,1,1"], "used with --sensors only"),
    ],
)
def test_a_bad_held_band_is_one_line(tmp_path, capsys, argv, fragment):
    from equilibrist.cli import main

    out = tmp_path / "o"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1, err
    assert not out.exists()


def test_the_analyses_judge_held_with_the_band_given(tmp_path, capsys):
    """``robust --sensors`` and ``region montecarlo --sensors`` judge held with
    ``--held-band`` and write the band they used."""
    import json

    from equilibrist.cli import main

    band = ["--held-band", "5e-3,0.03,0.3,5"]
    out = tmp_path / "r"
    argv = ["robust", "--sensors", "camera", "--n", "2", "--duration", "6"]
    argv += ["--controllers", "robust", "--no-progress", *band, "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    got = json.loads((out / "robust.json").read_text())["band"]
    assert got == {"alpha_band": 5e-3, "beta_band": 0.03, "voltage_rms": 0.3, "window": 5.0}
    out = tmp_path / "m"
    argv = ["region", "montecarlo", "--sensors", "camera", "--n", "2", "--duration", "6"]
    assert main([*argv, "--no-progress", *band, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "into the ball (tol " in printed and "{" not in printed  # no raw dict
    got = json.loads((out / "montecarlo.json").read_text())["held"]["band"]
    assert got["voltage_rms"] == 0.3 and got["window"] == 5.0


def test_a_zero_calibrated_camera_reads_zero_at_the_level_pose():
    """``SensorSuite.zeroed``: alpha_zero, beta_zero are the camera's noise-free reading
    at the level pose (the preset's misalignment: -1 mrad, 15 mrad, section 6), which
    the measurement then subtracts; the table round-trips and refuses a large zero."""
    import dataclasses

    raw = get_suite("camera")
    cal = raw.zeroed(P)
    assert cal.name == "camera-zeroed" and cal.zeroed(P) == cal
    assert cal.camera.alpha_zero == pytest.approx(-math.atan(1e-3), rel=1e-3)
    assert cal.camera.beta_zero == pytest.approx(0.015, rel=0.01)
    quiet = dataclasses.replace(
        cal,
        camera=dataclasses.replace(cal.camera, alpha_noise=0.0, beta_noise=0.0),
        encoder=dataclasses.replace(cal.encoder, noise=0.0),
    )
    y = measurement(P, quiet)(0.0, np.zeros((1, 6)))
    assert np.abs(y[0, :2]).max() < 1e-12
    # near the level pose the residual bias is second order: 0.01 rad of tilt reads
    # within 1e-4 rad of the truth (the raw camera: 1e-3 and 15e-3 off)
    x = np.zeros((1, 6))
    x[0, :2] = 0.01, 0.005
    y = measurement(P, quiet)(0.0, x)
    assert np.abs(y[0, :2] - [0.01, 0.005]).max() < 1e-4
    assert get_suite("ideal").zeroed(P) is get_suite("ideal")
    again = suite_from_mapping({**cal.to_toml(), "preset": "camera"})
    assert again.camera == cal.camera
    with pytest.raises(ParameterError, match="`alpha_zero` must be a small angle"):
        suite_from_mapping({"preset": "camera", "camera": {"alpha_zero": 0.5}})


def test_the_zero_calibration_removes_the_misalignments_voltage():
    """The camera preset costs the nominal robot 6.6 V of constant voltage (the law holds
    the flywheel at a constant speed against the biases, E4); zero-calibrated, the mean
    voltage over the last 10 s of 30 s is below 0.5 V, and 20 robots within +-20 %
    (seed 2026) are held at least as often as with the raw camera."""
    from equilibrist.design.robust import ROBUST_PARAMETERS
    from equilibrist.registry import make_controller
    from equilibrist.robust.analysis import recoverable
    from equilibrist.sim.loop import simulate_loop
    from equilibrist.sim.options import Sampling
    from equilibrist.tolerance import sample_robots, uniform_tolerances

    def loop(suite, robots, x0):
        m = measurement(P, suite, seed=3)
        c = make_controller(
            "robust-output", P, rate=100.0, delay=1, outputs=m.outputs,
            measurement_std=suite.noise_std(P, 100.0),
        )  # fmt: skip
        return simulate_loop(
            robots, x0, c, measurement=m, duration=30.0,
            sampling=Sampling(rate=100.0, delay=1), record_samples=True,
        )  # fmt: skip

    raw, cal = get_suite("camera"), get_suite("camera").zeroed(P)
    means = {}
    for suite in (raw, cal):
        b = loop(suite, P, [0.01, 0, 0, 0, 0, 0])
        last = b.samples.t >= 20.0
        means[suite.name] = float(np.mean(b.samples.u[0, last]))
    assert means["camera"] < -5.0 and abs(means["camera-zeroed"]) < 0.5, means
    robots = sample_robots(P, uniform_tolerances(0.2, ROBUST_PARAMETERS), 20, seed=2026)
    x0 = np.tile([0.01, 0, 0, 0, 0, 0], (20, 1))
    rec = recoverable(robots, x0, dead_time=0.01)
    held = {}
    for suite in (raw, cal):
        names = np.array(loop(suite, robots, x0).outcome_names)
        held[suite.name] = int(np.isin(names[rec], ["converged", "timeout"]).sum())
    assert held["camera-zeroed"] >= max(held["camera"], int(0.95 * rec.sum())), held
