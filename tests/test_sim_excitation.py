"""Excitation signals and the controller that adds one."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.errors import ParameterError
from equilibrist.registry import design_gains
from equilibrist.sim import Sampling, StateFeedback, simulate_loop
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.sim.excitation import ExcitedController, multisine, prbs
from equilibrist.sim.measurement import CAMERA_OUTPUTS, IdealMeasurement


def test_multisine_has_its_power_on_the_band_lines_and_a_low_crest_factor():
    rate, period = 200.0, 20.0
    u = multisine(4000, rate=rate, rms=2.0, band=(0.1, 1.5), period=period)
    assert np.sqrt(np.mean(u**2)) == pytest.approx(2.0, rel=1e-12)
    spec = np.abs(np.fft.rfft(u)) ** 2
    f = np.fft.rfftfreq(u.size, 1 / rate)
    lines = (
        (f >= 0.1 - 1e-9) & (f <= 1.5 + 1e-9) & (np.abs(f * period - np.round(f * period)) < 1e-6)
    )
    assert lines.sum() == 29
    assert spec[lines].sum() > (1 - 1e-12) * spec.sum()
    # Schroeder phases: crest factor well below the sqrt(2 N) of aligned cosines (7.6)
    assert np.abs(u).max() / 2.0 < 2.0


def test_multisine_refuses_an_empty_band():
    with pytest.raises(ParameterError, match="band"):
        multisine(100, rate=200.0, rms=1.0, band=(0.01, 0.02), period=10.0)
    with pytest.raises(ParameterError, match="band"):
        multisine(100, rate=200.0, rms=1.0, band=(1.0, 150.0), period=10.0)


def test_prbs_is_binary_held_and_balanced():
    u = prbs(4000, rms=1.5, hold=4, seed=3)
    assert set(np.unique(u)) == {-1.5, 1.5}
    assert np.all(u.reshape(-1, 4) == u.reshape(-1, 4)[:, :1])  # held 4 samples
    assert abs(u.mean()) < 0.05 * 1.5  # a maximum-length sequence is nearly balanced


def test_excited_state_feedback_adds_the_excitation():
    p = RobotParams()
    k = design_gains("lqr", p)
    e = multisine(201, rate=200.0, rms=1.0, band=(0.5, 5.0), period=1.0)
    c = ExcitedController(StateFeedback(k), e, rate=200.0)
    c.reset(2, rng=np.random.default_rng(0))
    y = np.array([[1e-3, 0, 0, 0, 0], [0, 1e-2, 0, 0, 0.1]])
    np.testing.assert_array_equal(c(0.035, y), StateFeedback(k)(0.035, y) + e[7])
    assert c(5.0, y).tolist() == StateFeedback(k)(5.0, y).tolist()  # after the end: 0


def test_the_observer_is_told_the_excitation():
    # the observer's prior must advance with the whole voltage: with the excitation as
    # feedforward its estimate of a noise-free run stays close to the truth; added
    # behind its back, the estimate is off by the unmodelled voltage
    p = RobotParams()
    k = design_gains("lqr", p, rate=200.0)
    e = multisine(1001, rate=200.0, rms=2.0, band=(0.05, 1.0), period=5.0)
    obs = ObserverFeedback(p, k, rate=200.0, acceleration_std=(0.01, 0.1, 0.1))

    class Behind:
        def __init__(self):
            self.base = ObserverFeedback(p, k, rate=200.0, acceleration_std=(0.01, 0.1, 0.1))

        def reset(self, n, *, rng):
            self.base.reset(n, rng=rng)

        def __call__(self, t, y):
            return self.base(t, y) + e[round(t * 200.0)]

    errs = []
    for c, base in ((ExcitedController(obs, e, rate=200.0), obs), (Behind(), None)):
        base = base if base is not None else c.base
        worst = []
        orig = base.estimate

        def spy(y, orig=orig, seen=worst):
            xhat = orig(y)
            seen.append(xhat)
            return xhat

        base.estimate = spy
        b = simulate_loop(
            p,
            np.zeros(6),
            c,
            measurement=IdealMeasurement(outputs=CAMERA_OUTPUTS),
            duration=5.0,
            sampling=Sampling(rate=200.0),
            record_samples=True,
        )
        xhat = np.array(worst)[:, 0, :]
        true = b.samples.state[0][:, [0, 1, 3, 4, 5]]
        errs.append(np.max(np.abs(xhat[:, 2] - true[: len(xhat), 2])))  # alpha' error
    assert errs[0] < 0.2 * errs[1]
