"""(1.6) + (4.1) in linear-in-parameters form, and the state-variable filter."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.ident.regressor import filtered, noise_covariance, regressor, theta
from equilibrist.ident.shooting import simulate_segments
from equilibrist.model.dynamics import accelerations, force_vector, mass_matrix
from equilibrist.params import PARAM_FIELDS


def test_regressor_times_theta_is_the_equation_of_motion(rng):
    p = RobotParams(l=0.8, a=0.4, M=1.7, m=2.2, R=0.06, J=0.2, g=9.7)
    x = rng.normal(size=(200, 6)) * [0.5, 0.5, 1, 1, 1, 5]
    qdd = rng.normal(size=(200, 3))
    u = 5 * rng.normal(size=200)
    lhs = np.einsum("nij,nj->ni", mass_matrix(p, x), qdd) - force_vector(
        p, x, p.c1 * u - p.c2 * x[:, 5]
    )
    Phi = regressor(x[:, 0], x[:, 1], x[:, 3], x[:, 4], x[:, 5], *qdd.T, u)
    np.testing.assert_allclose(Phi @ theta(p), lhs, rtol=0, atol=1e-12 * np.abs(lhs).max())
    # on the motion (the model's own accelerations) it vanishes
    qdd = accelerations(p, x, u)
    Phi = regressor(x[:, 0], x[:, 1], x[:, 3], x[:, 4], x[:, 5], *qdd.T, u)
    assert np.abs(Phi @ theta(p)).max() < 1e-11


def _motion(p, duration=3.0, rate=200.0):
    """A balanced run under lqr with a multisine added: true samples and voltage."""
    from equilibrist.registry import design_gains
    from equilibrist.sim import Sampling, StateFeedback, simulate_loop
    from equilibrist.sim.excitation import ExcitedController, multisine

    n = round(duration * rate) + 1
    e = multisine(n, rate=rate, rms=2.0, band=(0.2, 5.0), period=duration)
    c = ExcitedController(StateFeedback(design_gains("lqr", p)), e, rate=rate)
    b = simulate_loop(
        p, np.zeros(6), c, duration=duration, sampling=Sampling(rate=rate), record_samples=True
    )
    s = b.samples
    return s.state[0][:, [0, 1, 5]], s.u[0]


def test_the_filtered_flywheel_row_holds_for_a_sampled_motion():
    # phi'' jumps at every voltage step: the state-variable filter with a zero-order
    # hold on u and a first-order hold on the sensors keeps the (linear, constant-
    # coefficient) flywheel row to O(T^2)
    p = RobotParams()
    Y, u = _motion(p)
    assert np.all(np.isfinite(Y))
    f = filtered(Y[:, 0], Y[:, 1], Y[:, 2], u, rate=200.0, cutoff=2 * np.pi * 2.0)
    s = slice(f.settle, None)
    Phi = f.regressor()[s]
    r = Phi @ theta(p)
    phi_row = r[:, 2] / p.a_phiphi
    assert np.sqrt(np.mean(phi_row**2)) < 5e-3 * np.sqrt(np.mean(f.phi_ddot[s] ** 2))


def test_noise_covariance_of_white_noise_on_a_smooth_signal(rng):
    t = np.arange(20000) / 200.0
    clean = np.column_stack([1e-2 * np.sin(t), 0.1 * np.cos(0.5 * t), np.sin(2 * t)])
    L = np.array([[3e-4, 0, 0], [1.8e-3, 1e-3, 0], [0, 0, 1e-3]])
    noisy = clean + rng.standard_normal(clean.shape) @ L.T
    S = noise_covariance(noisy)
    np.testing.assert_allclose(np.sqrt(np.diag(S)), np.sqrt(np.diag(L @ L.T)), rtol=0.03)
    corr = S[0, 1] / np.sqrt(S[0, 0] * S[1, 1])
    assert corr == pytest.approx(
        (L @ L.T)[0, 1] / np.sqrt((L @ L.T)[0, 0] * (L @ L.T)[1, 1]), abs=0.03
    )


def test_filtered_refuses_a_corner_beyond_a_quarter_of_the_rate():
    from equilibrist.errors import ParameterError

    z = np.zeros(100)
    with pytest.raises(ParameterError, match="cutoff"):
        filtered(z, z, z, z, rate=200.0, cutoff=400.0)


def test_segments_under_held_voltage_are_the_stepper():
    # the shooting simulation is the stepping core, sample by sample
    from equilibrist.sim import Stepper

    p = RobotParams()
    rng = np.random.default_rng(3)
    U = 0.3 * rng.standard_normal((2, 50))
    X0 = np.array([[0.001, 0, 0, 0, 0, 0], [0, 0.01, 0, 0.002, 0, 0.3]])
    row = np.array([[getattr(p, f) for f in PARAM_FIELDS]] * 2)
    Y = simulate_segments(row, X0, U, dt=1e-3, every=5)
    st = Stepper(p, period=5e-3, substeps=5)
    x = X0.copy()
    for j in range(50):
        x = st.advance(x, U[:, j]).states
        np.testing.assert_array_equal(Y[:, j + 1], x[:, [0, 1, 5]])
