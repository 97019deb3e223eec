"""Robust output feedback (issue 20): the linear score, the shipped design, the
registry's default estimator and the ``held`` outcome."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import solve_discrete_lyapunov

from equilibrist import RobotParams
from equilibrist.design.output_feedback import (
    CAMERA_DESIGN,
    ROBUST_FILTER,
    _kalman,
    discrete_plant,
    loop_matrices,
    noise_rms,
    output_matrix,
    score,
)
from equilibrist.design.robust import ROBUST_GAINS_SAMPLED, ROBUST_PARAMETERS
from equilibrist.registry import make_controller
from equilibrist.sensors import get_suite, measurement
from equilibrist.sim.controllers import (
    FiniteDifferenceFeedback,
    ObserverFeedback,
    kalman_gain,
)
from equilibrist.sim.held import HeldBand, held, wilson
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.options import Sampling
from equilibrist.tolerance import sample_robots, uniform_tolerances

P = RobotParams()


def test_design_kalman_is_the_simulation_kalman():
    model = discrete_plant(P, 100.0)
    C = output_matrix(CAMERA_DESIGN.outputs)
    std, ps, acc = CAMERA_DESIGN.measurement_std, CAMERA_DESIGN.process_std, (0.1, 0.2, 0.3)
    M = _kalman(model, C, std, ps, acc, 100.0)
    ref = kalman_gain(
        model[0],
        model[1],
        C,
        std,
        ps,
        outputs=("a", "b", "p"),
        state_std=np.r_[0.0, 0.0, np.array(acc) / 100.0],
    )
    assert np.allclose(M, ref, rtol=1e-10, atol=1e-14)


def test_noise_rms_is_the_lyapunov_solution():
    model = discrete_plant(P, 100.0)
    C = output_matrix(CAMERA_DESIGN.outputs)
    o = CAMERA_DESIGN.observer_options()
    M = _kalman(model, C, o["measurement_std"], o["process_std"], o["acceleration_std"], 100.0)
    Z, G = loop_matrices([model], model, M, C, CAMERA_DESIGN.gains)
    Rn = np.diag(np.asarray(CAMERA_DESIGN.measurement_std) ** 2)
    ref = np.sqrt(np.diag(solve_discrete_lyapunov(Z[0], G[0] @ Rn @ G[0].T)))
    assert np.allclose(noise_rms(Z, G, CAMERA_DESIGN.measurement_std)[0], ref, rtol=1e-8)


def test_loop_matrix_is_the_simulated_observer_loop():
    """The linear loop of the score steps like ObserverFeedback on the sampled plant
    (a small tilt, so that the voltage stays inside the limits)."""
    model = discrete_plant(P, 100.0)
    c = ObserverFeedback(P, CAMERA_DESIGN.gains, **CAMERA_DESIGN.observer_options())
    C = output_matrix(c.outputs)
    Z, _ = loop_matrices([model], model, c.M, C, CAMERA_DESIGN.gains)
    c.reset(1, rng=np.random.default_rng(0))
    x = np.array([1e-4, 0.0, 0.0, 0.0, 0.0])
    c(0.0, (C @ x)[None, :])  # first sample: prior C^+ y; the motor still off (delay)
    z = np.r_[model[0] @ x, c._xbar[0], 0.0]  # x_1, x-bar_1, u_1 = V_0 ...
    z[10] = c._queue[0][0] if c._queue else 0.0
    for _ in range(5):
        v = c(0.0, (C @ z[:5])[None, :])[0]
        z = Z[0] @ z
        assert z[10] == pytest.approx(v, rel=1e-9, abs=1e-12)
        assert np.allclose(z[5:10], c._xbar[0], rtol=1e-9, atol=1e-15)


def test_robust_filter_stabilizes_where_the_nominal_filter_does_not():
    robots = sample_robots(P, uniform_tolerances(0.1, ROBUST_PARAMETERS), 40, seed=5)
    designed = score(CAMERA_DESIGN, robots, P)
    nominal = score(
        replace(
            CAMERA_DESIGN,
            gains=ROBUST_GAINS_SAMPLED,
            process_std=0.3,
            acceleration_std=(0.0, 0.0, 0.0),
        ),
        robots,
        P,
    )
    assert np.all(designed["rho"] < 1.0)
    assert np.mean(nominal["rho"] < 1.0) < 0.5
    assert score(CAMERA_DESIGN, [P], P)["v_rms"][0] < 0.5


def test_default_estimator_under_a_partial_measurement_is_the_robust_filter():
    std = get_suite("camera").noise_std(P, 100.0)
    c = make_controller(
        "robust", P, rate=100.0, delay=1, outputs=("alpha", "beta", "phi_dot"), measurement_std=std
    )
    assert isinstance(c, ObserverFeedback)
    assert np.allclose(
        c.M,
        ObserverFeedback(
            P,
            c.gains,
            rate=100.0,
            delay=1,
            measurement_std=std,
            process_std=ROBUST_FILTER[0],
            acceleration_std=np.array(ROBUST_FILTER[1]),
        ).M,
    )
    fd = make_controller(
        "robust", P, rate=100.0, outputs=("alpha", "beta", "phi_dot"), estimator="fd"
    )
    assert isinstance(fd, FiniteDifferenceFeedback)


def _run(controller, suite, duration=4.0):
    m = measurement(P, get_suite(suite), seed=1)
    return simulate_loop(
        P,
        np.tile([0.01, 0, 0, 0, 0, 0], (2, 1)),
        controller,
        measurement=m,
        duration=duration,
        sampling=Sampling(rate=100.0, delay=1),
        record_samples=True,
    )


def test_held_under_camera_noise_and_not_for_differences():
    band = HeldBand(window=1.0)
    std = get_suite("camera").noise_std(P, 100.0)
    ok = make_controller(
        "robust-output",
        P,
        rate=100.0,
        delay=1,
        outputs=("alpha", "beta", "phi_dot"),
        measurement_std=std,
    )
    h = held(_run(ok, "camera", duration=8.0), band)  # beta settles in about 5 s
    assert h["held"].all()
    assert np.all(h["alpha_max"] < band.alpha_band)
    fd = make_controller(
        "robust", P, rate=100.0, delay=1, outputs=("alpha", "beta", "phi_dot"), estimator="fd"
    )
    h = held(_run(fd, "camera", duration=8.0), band)
    assert not h["held"].any()


def test_wilson_interval_contains_the_share():
    lo, hi = wilson(97, 100)
    assert lo < 0.97 < hi < 1.0
    assert wilson(0, 0) == (0.0, 1.0)


def test_held_from_records_agrees_with_samples_on_a_noise_free_run():
    """The same run judged on every control sample and on the records every tenth one."""
    c = make_controller(
        "robust-output",
        P,
        rate=100.0,
        delay=1,
        outputs=("alpha", "beta", "phi_dot"),
        measurement_std=CAMERA_DESIGN.measurement_std,
    )
    suite = get_suite("camera")
    m = measurement(P, suite, seed=1)
    b = simulate_loop(
        P,
        np.tile([0.01, 0, 0, 0, 0, 0], (2, 1)),
        c,
        measurement=m,
        duration=4.0,
        sampling=Sampling(rate=100.0, delay=1),
        record_samples=True,
        save_every=100,
    )
    band = HeldBand(window=1.0)
    a, r = held(b, band), held(replace(b, samples=None), band)
    assert np.array_equal(a["held"], r["held"])
    assert np.all(r["alpha_max"] <= a["alpha_max"] + 1e-15)  # fewer points, lower maximum
    assert r["voltage_mean"] == pytest.approx(a["voltage_mean"], abs=0.3)


def test_robust_sensors_command_writes_held_and_refuses_mistakes(tmp_path, capsys):
    import json

    from equilibrist.cli import main

    out = tmp_path / "r"
    code = main(
        [
            "robust",
            "--sensors",
            "camera",
            "--n",
            "3",
            "--duration",
            "2",
            "--alpha0",
            "0.005",
            "--tolerance",
            "0.05",
            "--controllers",
            "robust-output",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    data = json.loads((out / "robust.json").read_text())
    row = data["rows"][0]
    assert row["controller"] == "robust-output" and row["n"] == 3
    assert 0 <= row["held"]["ci"][0] <= row["held"]["share"] <= row["held"]["ci"][1] <= 1
    capsys.readouterr()
    bad = tmp_path / "bad"
    for argv, fragment in (
        (["--sensors", "kinect"], "`--sensors` must be one of ideal, camera"),
        (["--sensors", "file"], "`--sensors` file needs a robot file"),
        (["--sensors", "camera", "--rate", "250"], "`--rate` must be 100 for --sensors camera"),
        (["--controllers", "mpc"], "`--controllers` 'mpc' runs in the Python loop"),
    ):
        code = main(["robust", *argv, "--out", str(bad), "--no-progress"])
        err = capsys.readouterr().err
        assert code == 2 and fragment in err and len(err.strip().splitlines()) == 1
        assert not bad.exists()


def test_simulate_sensors_option(tmp_path, capsys):
    from equilibrist.cli import main

    out = tmp_path / "s"
    argv = [
        "simulate",
        "--controller",
        "robust-output",
        "--sensors",
        "camera",
        "--duration",
        "1",
        "--no-plot",
        "--out",
        str(out),
    ]
    assert main([*argv, "--rate", "100", "--delay", "1"]) == 0
    assert (out / "summary.json").exists()
    capsys.readouterr()
    bad = tmp_path / "b"
    code = main([*argv[:-1], str(bad), "--rate", "250", "--delay", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "`--rate` must be 100 for --sensors camera" in err
    assert len(err.strip().splitlines()) == 1 and not bad.exists()


def test_held_from_records_when_the_first_run_falls():
    """The window's times come from every run's records, not the first one's (which
    stops early when it falls)."""
    robots = [replace(P, J=0.3 * P.J, c1=0.5 * P.c1), P]  # the first is far outside any tolerance
    c = make_controller(
        "robust-output",
        P,
        rate=100.0,
        delay=1,
        outputs=("alpha", "beta", "phi_dot"),
        measurement_std=CAMERA_DESIGN.measurement_std,
    )
    b = simulate_loop(
        robots,
        np.tile([0.01, 0, 0, 0, 0, 0], (2, 1)),
        c,
        measurement=measurement(P, get_suite("camera"), seed=1),
        duration=8.0,  # beta settles in about 5 s through the misaligned camera
        sampling=Sampling(rate=100.0, delay=1),
        save_every=100,
    )
    h = held(b, HeldBand(window=1.0))
    assert b.outcome_names[0] not in ("timeout", "converged")
    assert b.outcome_names[1] == "timeout"
    assert h["held"].tolist() == [False, True]
