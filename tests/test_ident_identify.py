"""identify(): both stages on synthetic runs, honest intervals, and the refusals."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup
from equilibrist.errors import ParameterError
from equilibrist.ident.identify import IDENTIFY_STAGES, identify
from equilibrist.progress import Stages
from equilibrist.registry import design_gains
from equilibrist.runlog import RunLog
from equilibrist.sim import CameraMeasurement, Sampling, simulate_loop
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.sim.excitation import ExcitedController, multisine
from equilibrist.tolerance import sample_robots, uniform_tolerances

PRIOR = RobotParams()
UNKNOWN = ("J", "J_m", "J_u", "J0", "c1", "c2")
CAMERA = CameraSetup(z1=0.25, z2=0.75, h=2.0, k=1.0)


def _run(truth, *, seed=0, duration=10.0, rms=2.5, camera_noise=1e-4, encoder=1e-3):
    """A closed-loop run of ``truth`` under lqr designed on the prior, excited."""
    rate = 200.0
    m = CameraMeasurement(
        truth, CAMERA, noise_std=camera_noise, encoder_noise_std=encoder, seed=seed
    )
    sa, sb = m.angle_noise_std()
    obs = ObserverFeedback(
        PRIOR,
        design_gains("lqr", PRIOR, rate=rate),
        rate=rate,
        measurement_std=[max(sa, 1e-6), max(sb, 1e-5), max(encoder, 1e-5)],
        acceleration_std=(0.01, 0.1, 0.1),
    )
    n = round(duration * rate) + 1
    e = multisine(n, rate=rate, rms=rms, band=(0.05, 1.0), period=duration) if rms else np.zeros(n)
    b = simulate_loop(
        truth,
        np.array([0.002, 0, 0, 0, 0, 0]),
        ExcitedController(obs, e, rate=rate),
        measurement=m,
        duration=duration,
        sampling=Sampling(rate=rate),
        record_samples=True,
    )
    assert b.outcome_names[0] == "timeout"
    return b.samples.log()


def _truths(n, seed):
    return sample_robots(PRIOR, uniform_tolerances(0.1, UNKNOWN), n, seed=seed)


def test_noise_free_run_is_identified_exactly_by_both_stages():
    truth = _truths(1, seed=5)[0]
    log = _run(truth, camera_noise=0.0, encoder=0.0)
    stages = Stages(False, "identify", IDENTIFY_STAGES)
    r = identify(log, PRIOR, free=UNKNOWN, progress=stages)
    assert stages.seen == list(IDENTIFY_STAGES)  # progress through the fit (issue 22 item 17)
    true = np.array([getattr(truth, n) for n in UNKNOWN])
    np.testing.assert_allclose(r.values, true, rtol=1e-6)  # output error: the model itself
    # equation error on state-variable-filtered signals: the filter's O(T^2) error only
    np.testing.assert_allclose(r.equation_error.values, true, rtol=1e-2)


@pytest.mark.slow
def test_intervals_cover_the_truth_in_seeded_trials():
    # small version of benchmarks/bench_identify.py: 8 robots within +-10 %, 6 s runs;
    # with honest 95 % intervals at most 2 of 8 miss a parameter with probability
    # 1 - 0.9942 (binomial); intervals half as wide would miss 3 of 8 with p ~ 0.6
    cover = np.zeros(len(UNKNOWN), int)
    z = []
    for i, truth in enumerate(_truths(8, seed=11)):
        r = identify(_run(truth, seed=100 + i, duration=6.0), PRIOR, free=UNKNOWN)
        true = np.array([getattr(truth, n) for n in UNKNOWN])
        lo, hi = r.interval(0.95).T
        cover += (lo <= true) & (true <= hi)
        z.append((r.values - true) / r.std_errors)
        assert r.s2 == pytest.approx(1.0, abs=0.05)
    assert np.all(cover >= 6), cover
    rms_z = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all(rms_z < 1.6) and np.all(rms_z > 0.4), rms_z


def test_result_carries_tolerances_json_and_a_report():
    truth = _truths(1, seed=2)[0]
    r = identify(_run(truth, seed=7), PRIOR, free=UNKNOWN)
    tol = r.tolerances()
    assert tol.names == tuple(sorted(UNKNOWN, key=["J_u", "J_m", "c1", "J", "c2", "J0"].index))
    for e in tol.entries:
        assert e.distribution == "normal" and not e.relative
        assert e.bound == pytest.approx(r.std_errors[r.free.index(e.name)])
    js = r.to_json()
    assert set(js["parameters"]) == set(UNKNOWN)
    assert js["correlation"]["matrix"][0][0] == pytest.approx(1.0)
    assert js["sensor_noise_std"]["alpha"] == pytest.approx(2.83e-4, rel=0.05)
    assert "| J_u |" in r.to_markdown()
    # the noise correlation the camera's inversion makes is found
    assert r.noise_correlation > 0.5


def test_a_run_without_excitation_is_refused_with_what_it_lacks():
    truth = _truths(1, seed=3)[0]
    log = _run(truth, rms=0.0)
    with pytest.raises(ParameterError, match=r"does not determine .* does not excite") as info:
        identify(log, PRIOR, free=UNKNOWN)
    assert "equilibrist experiment" in str(info.value)


def test_a_constant_voltage_is_refused():
    n = 400
    t = np.arange(n) / 200.0
    log = RunLog.from_arrays(
        {
            "t": t,
            "u": np.zeros(n),
            "alpha": np.zeros(n),
            "beta": np.zeros(n),
            "phi_dot": np.zeros(n),
        },
        rate=200.0,
    )
    with pytest.raises(ParameterError, match="voltage is constant"):
        identify(log, PRIOR, free=UNKNOWN)


def test_unknowns_the_structure_cannot_separate_are_refused():
    truth = _truths(1, seed=3)[0]
    log = _run(truth, duration=3.0)
    with pytest.raises(ParameterError, match="cannot determine J, J_m, J_u, gamma together"):
        identify(log, PRIOR, free=("J", "J_m", "J_u", "gamma"))
    with pytest.raises(ParameterError, match="voltage limit"):
        identify(log, PRIOR, free=("J", "u0"))
    with pytest.raises(ParameterError, match="segment"):
        identify(log, PRIOR, free=("J",), segment=0.01)


def test_image_points_in_a_log_are_turned_into_angles():
    from equilibrist.analysis.camera import image_points
    from equilibrist.ident.identify import _angles

    alpha = np.linspace(-0.02, 0.02, 60)
    beta = np.linspace(0.1, -0.1, 60)
    im = image_points(PRIOR, CAMERA, alpha, beta)
    cols = {
        "t": np.arange(60) / 200.0,
        "u": np.zeros(60),
        "phi_dot": np.zeros(60),
        "x1": im[:, 0, 0],
        "z1": im[:, 0, 1],
        "x2": im[:, 1, 0],
        "z2": im[:, 1, 1],
    }
    log = RunLog.from_arrays(cols, rate=200.0, z1=0.25, z2=0.75, h=2.0, k=1.0)
    a, b = _angles(log, PRIOR)
    np.testing.assert_allclose(a, alpha, atol=1e-12)
    np.testing.assert_allclose(b, beta, atol=1e-10)
