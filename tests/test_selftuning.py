"""The self-tuning law: its compiled Riccati and Lyapunov solvers, its estimate, the
engine and the loop running it alike, and what it does for robots the fixed gains lose."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

from equilibrist import RobotParams
from equilibrist.design.lqr import bryson_weights, lqr
from equilibrist.design.robust import ROBUST_PARAMETERS, default_tolerances, robust_gains
from equilibrist.design.selftuning import (
    MODEL_ERROR,
    UPDATE_TIMES,
    SelfTuningLaw,
    cached_law,
    plant_from_theta,
    self_tuning_law,
    theta_of,
)
from equilibrist.errors import DesignError, ParameterError
from equilibrist.model.linear import voltage_state_space
from equilibrist.registry import (
    controller_names,
    design_gains,
    engine_law,
    get_controller,
    make_controller,
)
from equilibrist.robust.analysis import slab_position
from equilibrist.sim import Sampling, simulate
from equilibrist.sim.kernel import selftuning as kn
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.selftuning import SelfTuningFeedback, law_vector
from equilibrist.tolerance import Tolerances, sample_robots, uniform_tolerances

P = RobotParams()
RATE = 1000.0
S1K = Sampling(rate=RATE)
Q, R = bryson_weights(P)


def _robots(n, seed=1):
    return sample_robots(P, uniform_tolerances(0.2, ROBUST_PARAMETERS), n, seed=seed)


def _scipy_lqr(params):
    A, B = voltage_state_space(params)
    X = solve_continuous_are(A, B, Q, np.array([[R]]))
    return -(B.T @ X)[0] / R


# ------------------------------------------------------------ the compiled solvers
def test_compiled_lyapunov_matches_scipy():
    A, B = voltage_state_space(P)
    Acl = A + B @ np.asarray(robust_gains(P))[None, :]
    M = np.diag([1.0, 2.0, 3.0, 4.0, 5.0]) + 0.1
    X, ok = kn.lyapunov(Acl, M)
    assert ok
    np.testing.assert_allclose(X, solve_continuous_lyapunov(Acl.T, -M), rtol=1e-9, atol=1e-12)
    assert kn.positive_definite(X) and not kn.positive_definite(-X)


def test_compiled_riccati_matches_scipy_without_a_stabilizing_start():
    """The matrix sign function needs no stabilizing gains; Kleinman's iteration does
    and says so when it has none."""
    q = np.diag(Q).copy()
    for r in [P, *_robots(20, seed=5)]:
        A, B = voltage_state_space(r)
        b = B[:, 0].copy()
        k_ref = _scipy_lqr(r)
        k_sign, ok = kn.care_sign(A, b, q, R)
        assert ok
        np.testing.assert_allclose(k_sign, k_ref, rtol=1e-6)
        k_kl, ok = kn.kleinman(A, b, q, R, k_sign)
        assert ok
        np.testing.assert_allclose(k_kl, k_ref, rtol=1e-8)
    # from k = 0 the loop keeps the unstable mode: no positive definite Lyapunov solution
    A, B = voltage_state_space(P)
    k0 = np.zeros(5)
    k, ok = kn.kleinman(A, B[:, 0].copy(), q, R, k0)
    assert not ok and np.array_equal(k, k0)


def test_small_solve_reports_a_singular_system():
    M = np.array([[1.0, 2.0], [2.0, 4.0]])
    _, ok = kn.small_solve(M.copy(), np.array([1.0, 1.0]))
    assert not ok
    x, ok = kn.small_solve(np.array([[0.0, 2.0], [3.0, 1.0]]), np.array([4.0, 5.0]))
    assert ok
    np.testing.assert_allclose(x, [1.0, 2.0])


# ------------------------------------------------------------ the law and its estimate
def test_theta_round_trip_and_the_prior_covers_the_robots():
    A, B = voltage_state_space(P)
    A2, B2 = plant_from_theta(theta_of(A, B))
    np.testing.assert_array_equal(A2[2:], A[2:] * (np.abs(A[2:]) > 0))
    np.testing.assert_array_equal(B2, B)
    law = cached_law(P, RATE)
    mu = np.asarray(law.prior_mean)
    sd = np.sqrt(np.array([np.diag(c) for c in law.prior_covariance]))
    th = np.array([theta_of(*voltage_state_space(r)) for r in _robots(500, seed=9)])
    z = np.abs(th - mu) / sd
    # uniform parameter errors: no entry beyond a few prior standard deviations
    assert z.max() < 5.0 and 0.5 < np.median(z) < 1.0


def test_first_update_is_the_posterior_mean_and_its_lqr():
    """The compiled estimator against (A3) written out in numpy, on the data the loop
    controller saw in its first 50 ms."""
    robots = _robots(4, seed=3)
    law = cached_law(P, RATE)
    ctl = SelfTuningFeedback(law)
    seen = []

    class Recorder:
        def reset(self, n, *, rng):
            ctl.reset(n, rng=rng)

        def __call__(self, t, y):
            v = ctl(t, y)
            seen.append((y.copy(), np.clip(v, -P.u0, P.u0)))
            return v

    x0 = np.zeros((4, 6))
    x0[:, 0] = 0.02
    simulate_loop(robots, x0, Recorder(), duration=0.051, sampling=S1K)
    n_first = int(law.update_samples()[0])
    Y = np.array([s[0] for s in seen[: n_first + 1]])  # samples 0 .. first update
    U = np.array([s[1] for s in seen[:n_first]])
    mid = 0.5 * (Y[1:] + Y[:-1])
    reg = np.stack([mid[..., 0], mid[..., 1], mid[..., 4], U], axis=-1)  # (T, n, 4)
    acc = (Y[1:, :, 2:5] - Y[:-1, :, 2:5]) * RATE
    w = 1.0 / MODEL_ERROR**2
    for i in range(4):
        theta = []
        for j in range(3):
            lam = np.linalg.inv(np.asarray(law.prior_covariance[j]))
            G = reg[:, i].T @ reg[:, i]
            rhs = lam @ np.asarray(law.prior_mean[j]) + w * reg[:, i].T @ acc[:, i, j]
            theta.append(np.linalg.solve(lam + w * G, rhs))
        A, B = plant_from_theta(theta)
        X = solve_continuous_are(A, B, Q, np.array([[R]]))
        np.testing.assert_allclose(ctl.current_gains[i], -(B.T @ X)[0] / R, rtol=1e-7)


def test_gains_converge_to_each_robots_own_lqr():
    robots = _robots(6, seed=4)
    x0 = np.zeros((6, 6))
    x0[:, 0] = 0.02
    ctl = make_controller("self-tuning", P, rate=RATE)
    simulate_loop(robots, x0, ctl, duration=1.2, sampling=S1K)
    for r, k in zip(robots, ctl.current_gains, strict=True):
        # the estimate is good to ~1e-3 of each entry after a second (docs/robustness.md)
        np.testing.assert_allclose(k, _scipy_lqr(r), rtol=0.01)
        assert np.max(np.abs(k / np.asarray(robust_gains(P)) - 1)) > 0.1  # not the start


def test_engine_and_loop_agree_bit_for_bit():
    robots = _robots(40, seed=2)
    x0 = np.zeros((40, 6))
    x0[:, 0] = np.linspace(0.005, 0.025, 40)
    k, law = engine_law("self-tuning", P, rate=RATE)
    b = simulate(robots, x0, gains=k, law=law, duration=6.0, sampling=S1K)
    c = SelfTuningFeedback(law)
    b2 = simulate_loop(robots, x0, c, duration=6.0, sampling=S1K)
    np.testing.assert_array_equal(b.outcome, b2.outcome)
    np.testing.assert_array_equal(b.final_state, b2.final_state)
    np.testing.assert_array_equal(b.t_event, b2.t_event)
    # with a delay and quantization too
    s = Sampling(rate=RATE, delay=2, quantization=0.05)
    b = simulate(robots[:8], x0[:8], gains=k, law=law, duration=3.0, sampling=s)
    c = SelfTuningFeedback(law, delay=2, quantization=0.05)
    b2 = simulate_loop(robots[:8], x0[:8], c, duration=3.0, sampling=s)
    np.testing.assert_array_equal(b.final_state, b2.final_state)


def test_it_recovers_edge_robots_the_fixed_gains_lose():
    """Starts at 0.9-0.99 of their own robot's slab (p = 20 %): where the shipped
    ``robust`` gains come off saturation too early (docs/robustness.md)."""
    robots = _robots(400, seed=1)
    x0 = np.zeros((400, 6))
    x0[:, 0] = 0.02
    pos = slab_position(robots, x0)
    edge = np.flatnonzero((pos > 0.9) & (pos < 0.99))
    assert edge.size >= 10
    rs = [robots[i] for i in edge]
    k, law = engine_law("self-tuning", P, rate=RATE)
    ours = simulate(rs, x0[edge], gains=k, law=law, duration=40.0, sampling=S1K)
    fixed = simulate(rs, x0[edge], gains=robust_gains(P), duration=40.0, sampling=S1K)
    assert np.all(ours.outcome == 1), ours.outcome_names
    assert np.mean(fixed.outcome == 1) < 0.5


def test_nominal_robot_from_near_its_limit():
    k, law = engine_law("self-tuning", P, rate=RATE)
    x0 = np.zeros((2, 6))
    x0[:, 0] = [0.030, 0.032]  # 92 % and 99 % of the 0.03244 rad limit
    b = simulate(P, x0, gains=k, law=law, duration=40.0, sampling=S1K)
    assert b.outcome_names == ["converged", "converged"]


# ------------------------------------------------------------ where it is offered
def test_registry_offers_it_on_the_engine_only_as_a_law():
    spec = get_controller("self-tuning")
    assert spec.engine and not spec.linear and spec.needs_rate
    assert "self-tuning" in controller_names(engine_only=True)
    assert "self-tuning" not in controller_names(linear_only=True)
    assert "mpc" not in controller_names(engine_only=True)
    with pytest.raises(ParameterError, match="adapts its gains while it runs"):
        design_gains("self-tuning", P, rate=RATE)
    with pytest.raises(ParameterError, match="runs in the Python loop"):
        engine_law("mpc", P, rate=RATE)
    k, law = engine_law("self-tuning", P, rate=RATE)
    assert isinstance(law, SelfTuningLaw) and law.updates == UPDATE_TIMES
    np.testing.assert_array_equal(k, robust_gains(P))


@pytest.mark.parametrize(
    ("rate", "fragment"),
    [(None, "at least 500 Hz"), (100.0, "use `robust` or `robust-integral`")],
)
def test_slow_or_continuous_control_is_refused(rate, fragment):
    with pytest.raises(DesignError, match=fragment):
        engine_law("self-tuning", P, rate=rate)


def test_engine_refuses_what_the_law_cannot_serve():
    k, law = engine_law("self-tuning", P, rate=RATE)
    x0 = [0.01, 0, 0, 0, 0, 0]
    for sampling, fragment in (
        (Sampling(), "give `rate`"),
        (Sampling(rate=500.0), "`rate` must be the self-tuning law's 1000 Hz"),
        (Sampling(rate=RATE, method="tsit5"), "`method` must be 'rk4'"),
    ):
        with pytest.raises(ParameterError, match=fragment):
            simulate(P, x0, gains=k, law=law, duration=1.0, sampling=sampling)
    with pytest.raises(ParameterError, match="whole reduced state"):
        SelfTuningFeedback(law, outputs=("alpha", "beta", "phi_dot"))
    with pytest.raises(ParameterError, match="`law` must be"):
        simulate(P, x0, gains=k, law="lqr", duration=1.0, sampling=S1K)


def test_law_options_are_checked():
    law = cached_law(P, RATE)
    from dataclasses import replace

    for field, value, fragment in (
        ("updates", (0.1, 0.05), "ascending"),
        ("model_error", (0.01, 0.0, 0.01), "`model_error` must be > 0"),
        ("r", -1.0, "`r` must be > 0"),
        ("prior_covariance", -np.asarray(law.prior_covariance), "positive definite"),
    ):
        with pytest.raises(ParameterError, match=fragment):
            replace(law, **{field: value})
    with pytest.raises(ParameterError, match="fall on the same sample"):
        replace(law, updates=(0.0501, 0.0502), rate=1000.0).update_samples()
    with pytest.raises(DesignError, match="needs tolerances"):
        self_tuning_law(P, Tolerances(()), rate=RATE, initial_gains=robust_gains(P))
    noisy = law.with_sensor_noise([1e-4, 1e-4, 1e-4])
    assert noisy.model_error[0] == pytest.approx(np.hypot(MODEL_ERROR, np.sqrt(2) * 0.1))
    assert law_vector(noisy)[kn.AL_W] < law_vector(law)[kn.AL_W]
    noisy = law.with_sensor_noise([1e-3, 2e-3, 3e-3], angle_std=[1e-4, 2e-4])
    assert noisy.sensor_std == (1e-4, 2e-4, 1e-3, 2e-3, 3e-3)
    v = law_vector(noisy, delay=0)
    assert v[kn.AL_SV : kn.AL_SV + 5] == pytest.approx(np.square(noisy.sensor_std))
    assert v[kn.AL_D0] == 1.0 and law_vector(noisy, delay=1)[kn.AL_D0] == 0.0
    assert not np.any(law_vector(law)[kn.AL_SV : kn.AL_SV + 5])  # exact sensors: no term
    with pytest.raises(ParameterError, match="`sensor_std` must be >= 0"):
        replace(law, sensor_std=(0.0, 0.0, -1e-3, 0.0, 0.0))


def _estimate(c, i):
    """The posterior mean (A3) of trajectory i of a SelfTuningFeedback, (3, 4)."""
    lp, s = c._lp, c._state[i]
    rows = []
    for j in range(3):
        w = lp[kn.AL_W + j]
        M = lp[kn.AL_LAM + 16 * j : kn.AL_LAM + 16 * (j + 1)].reshape(4, 4)
        M = M + w * s[kn.AS_G : kn.AS_G + 16].reshape(4, 4)
        rhs = lp[kn.AL_LMU + 4 * j : kn.AL_LMU + 4 * (j + 1)]
        rhs = rhs + w * s[kn.AS_BV + 4 * j : kn.AS_BV + 4 * (j + 1)]
        rows.append(np.linalg.solve(M, rhs))
    return np.array(rows)


def test_gyro_class_noise_is_taken_out_of_the_estimate():
    """Whole state with gyro-class noise (1e-4 rad, 1e-3 rad/s) at 1 kHz, no delay: the
    command k . m_j carries the noise of m_j, which the differenced velocity carries
    with the opposite sign (/T), so plain least squares biases the voltage column
    (issue 20: 63 % / 59 % of +-10 / +-20 % robots kept up).  With the compensation
    (bias-compensated least squares, kernel ``noise_compensation``) every recoverable
    robot of 16 within +-20 % (all recoverable) is held for 10 s, and after 1 s the estimate of the
    alpha'' row's voltage entry is close to the truth where the plain sums are not."""
    from dataclasses import replace

    from equilibrist.sensors import get_suite, measurement

    suite = get_suite("noisy-state")
    robots = sample_robots(P, uniform_tolerances(0.2, ROBUST_PARAMETERS), 16, seed=2026)
    x0 = np.tile([0.01, 0, 0, 0, 0, 0], (16, 1))
    std = suite.noise_std(P, 1000.0)

    def run(compensate: bool, duration: float):
        m = measurement(P, suite, rate=1000.0, seed=3)
        c = make_controller(
            "self-tuning", P, rate=1000.0, delay=0, outputs=m.outputs, measurement_std=std
        )
        if not compensate:  # the plain sums: the same law told no sensor noise to take out
            c = SelfTuningFeedback(replace(c.law, sensor_std=(0.0,) * 5))
        b = simulate_loop(
            robots, x0, c, measurement=m, duration=duration, sampling=Sampling(rate=1000.0)
        )
        return c, np.array(b.outcome_names)

    truth = np.array([theta_of(*voltage_state_space(r)) for r in robots])
    errors = {}
    for compensate in (False, True):
        c, _ = run(compensate, 1.0)
        est = np.array([_estimate(c, i) for i in range(16)])
        errors[compensate] = np.median(np.abs(est[:, 0, 3] / truth[:, 0, 3] - 1))
    # measured: 0.13 plain, 0.008 compensated (median over 16 robots)
    assert errors[True] < 0.05 < errors[False], errors
    _, names = run(True, 10.0)
    assert set(names) <= {"converged", "timeout"}, names


def test_other_robots_need_a_robust_design_first():
    with pytest.raises(DesignError, match="robust-design"):
        engine_law("self-tuning", RobotParams(M=2.1), rate=RATE)


def test_a_run_config_without_a_law_keeps_its_fingerprint_fields():
    from equilibrist.region import RunConfig

    cfg = RunConfig(params=P, gains=tuple(lqr(P).gains))
    assert "law" not in cfg.to_json() and "law" not in cfg.simulate_kwargs()
    k, law = engine_law("self-tuning", P, rate=RATE)
    cfg = RunConfig(params=P, gains=tuple(k), law=law)
    assert cfg.simulate_kwargs()["law"] is law and "prior_mean" in cfg.to_json()["law"]


def test_default_tolerances_are_the_prior():
    law = cached_law(P, RATE)
    again = self_tuning_law(P, default_tolerances(), rate=RATE, initial_gains=robust_gains(P))
    assert law == again


# ------------------------------------------------------------ the commands
def test_simulate_robust_region_and_compare_commands(tmp_path, capsys):
    import json

    from equilibrist.cli import main
    from equilibrist.compare import Effort, compare

    fast = ["--rate", "1000", "--duration", "20", "--no-progress"]
    out = tmp_path / "s"
    argv = ["simulate", "--controller", "self-tuning", "--alpha0", "0.031", "--no-plot"]
    assert main([*argv, "--rate", "1000", "--duration", "20", "--out", str(out)]) == 0
    assert "outcome: converged" in capsys.readouterr().out
    assert main(["simulate", "--controller", "self-tuning", "--out", str(tmp_path / "x")]) == 2
    assert "at least 500 Hz" in capsys.readouterr().err
    out = tmp_path / "r"
    argv = ["robust", "--n", "30", "--sweep", "0.2", "--sweep-n", "20", "--margins-n", "4"]
    code = main([*argv, "--controllers", "self-tuning", *fast, "--out", str(out)])
    assert code == 0
    row = json.loads((out / "robust.json").read_text())["rows"][0]
    assert row["controller"] == "self-tuning" and row["self_tuning"]
    assert row["success_recoverable"] == 1.0
    assert row["margins"]["spread"]["stable_fraction"] == 1.0 and "of" in row["margins"]
    out = tmp_path / "m"
    argv = ["region", "montecarlo", "--n", "20", "--controller", "self-tuning", *fast]
    assert main([*argv, "--out", str(out)]) == 0
    assert json.loads((out / "montecarlo.json").read_text())["config"]["law"]["rate"] == 1000.0
    res = compare(
        P,
        controllers=["self-tuning"],
        scenarios=["ideal"],
        engine_budget=Effort(duration=20.0, n_scan=3, bisect_steps=2, n_box=10),
    )
    assert res.rows[0]["path"] == "engine" and res.rows[0]["push"]["outcome"] == "converged"
    with pytest.raises(ParameterError, match="compare it in the ideal scenario alone"):
        compare(P, controllers=["self-tuning"], scenarios=["ideal", "bias"])
    capsys.readouterr()
    assert main(["compare", "--controllers", "self-tuning", "--out", str(tmp_path / "c")]) == 2
    assert "ideal scenario alone (`--scenarios ideal`)" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()
    assert main(["export-c", "--controller", "self-tuning", "--rate", "1000"]) == 2
    assert "not a static-gain law" in capsys.readouterr().err


def test_same_numbers_on_one_thread_and_on_all():
    import numba

    robots = _robots(80, seed=6)
    x0 = np.zeros((80, 6))
    x0[:, 0] = 0.02
    k, law = engine_law("self-tuning", P, rate=RATE)
    b = simulate(robots, x0, gains=k, law=law, duration=3.0, sampling=S1K)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        b1 = simulate(robots, x0, gains=k, law=law, duration=3.0, sampling=S1K)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(b.final_state, b1.final_state)
    np.testing.assert_array_equal(b.outcome, b1.outcome)


def test_it_regresses_on_the_voltage_it_knows_not_on_the_drives():
    """A robot whose supply is 10 V where the law knows 12 V: the engine's estimator
    uses what the law believes it applied, as the loop controller (which cannot know
    better) does - the two still agree bit for bit."""
    from dataclasses import replace

    robots = [replace(r, u0=10.0) for r in _robots(6, seed=8)]
    x0 = np.zeros((6, 6))
    x0[:, 0] = 0.015
    k, law = engine_law("self-tuning", P, rate=RATE)
    b = simulate(robots, x0, gains=k, law=law, duration=2.0, sampling=S1K)
    b2 = simulate_loop(robots, x0, SelfTuningFeedback(law), duration=2.0, sampling=S1K)
    np.testing.assert_array_equal(b.final_state, b2.final_state)
    # and differs from a law that knows the 10 V
    law10 = replace(law, u0=10.0)
    b3 = simulate(robots, x0, gains=k, law=law10, duration=2.0, sampling=S1K)
    assert not np.array_equal(b.final_state, b3.final_state)
