"""Constrained MPC (M1)-(M2): bounds, optimality, equality with LQR, closed loop, timing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from equilibrist import RobotParams
from equilibrist.design.lqr import dlqr
from equilibrist.design.paper import paper_slow_gains
from equilibrist.errors import DesignError
from equilibrist.sim import Outcome, Sampling, simulate
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import IdealMeasurement
from equilibrist.sim.mpc import MPCController, condensed_qp

pytest.importorskip("osqp")

P = RobotParams()


def _mpc(**kw) -> MPCController:
    m = MPCController(P, rate=200.0, **kw)
    m.reset(1, rng=np.random.default_rng(0))
    return m


def test_condensed_prediction_equals_simulation():
    m = _mpc(horizon=10)
    rng = np.random.default_rng(1)
    x0, U = rng.normal(size=5) * 1e-2, rng.uniform(-12, 12, size=10)
    X = m.qp.Phi @ x0 + m.qp.Gamma @ U
    x = x0
    for i in range(10):
        x = m.A_d @ x + m.B_d * U[i]
        np.testing.assert_allclose(X[5 * i : 5 * i + 5], x, rtol=1e-12, atol=1e-15)


def test_unconstrained_optimum_is_the_lqr_law():
    # terminal cost = discrete Riccati solution: the finite-horizon optimum is u = k x
    m = _mpc(eps=1e-9)
    x = np.array([1e-4, 0.0, 0.0, 0.0, 0.0])  # k . x = -0.136 V, far from the bound
    k = dlqr(P, rate=200.0).gains
    assert m.qp.unconstrained(x)[0] == pytest.approx(k @ x, rel=1e-9)
    U = m.solve(x)
    # OSQP to eps = 1e-9 on V = U / u0 ~ 1e-2: agreement to ~1e-6 relative
    assert U[0] == pytest.approx(k @ x, rel=1e-6)
    assert np.all(np.abs(U) < P.u0)


def test_constrained_solution_respects_bounds_and_is_optimal():
    m = _mpc(eps=1e-9)
    x = np.array([0.02, 0.0, 0.0, 0.0, 0.0])  # LQR wants -27 V: the bound is active
    U = m.solve(x)
    assert np.all(np.abs(U) <= P.u0)
    assert U[0] == pytest.approx(-P.u0, rel=1e-9)
    # an independent bound-constrained solver on the same (M2)
    H, q = m.qp.H, m.qp.F @ x
    ref = minimize(
        lambda v: 0.5 * v @ H @ v + q @ v,
        np.zeros(m.horizon),
        jac=lambda v: H @ v + q,
        bounds=[(-1, 1)] * m.horizon,
        method="L-BFGS-B",
        options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 10000},
    )
    np.testing.assert_allclose(U / P.u0, ref.x, atol=1e-5)


def test_mpc_recovers_beyond_paper_slow_at_200hz():
    # paper-slow recovers |alpha0| <= 0.00279 at 1 kHz (~1e-4 at 250 Hz); MPC at 200 Hz
    # recovers 0.01 and 0.03 (0.92 of the null-controllable 0.03244) within 15 s
    x0 = np.zeros((2, 6))
    x0[:, 0] = [0.01, 0.03]
    mpc = MPCController(P, rate=200.0)
    b = simulate_loop(P, x0, mpc, duration=15.0, sampling=Sampling(dt=5e-3, rate=200.0))
    assert b.outcome_names == ["converged", "converged"]
    assert mpc.fallbacks == 0
    slow = simulate(
        P, x0, gains=paper_slow_gains(P), duration=15.0, sampling=Sampling(dt=5e-3, rate=200.0)
    )
    assert not np.any(slow.outcome == Outcome.CONVERGED)


def test_mpc_with_camera_outputs_and_delay():
    # alpha, beta, phi' only (Kalman filter), 100 Hz, one sample of delay
    outs = ("alpha", "beta", "phi_dot")
    mpc = MPCController(P, rate=100.0, delay=1, outputs=outs, measurement_std=[1e-4, 1e-3, 1e-2])
    b = simulate_loop(
        P,
        [0.01, 0, 0, 0, 0, 0],
        mpc,
        measurement=IdealMeasurement(outputs=outs),
        duration=15.0,
        sampling=Sampling(dt=5e-3, rate=100.0, delay=1),
    )
    assert b.outcome_names == ["converged"]


def test_bad_options():
    with pytest.raises(DesignError, match="`horizon` must be an integer >= 1"):
        MPCController(P, rate=200.0, horizon=0)
    with pytest.raises(DesignError, match="`delay` must be an integer >= 0"):
        MPCController(P, rate=200.0, delay=-1)
    with pytest.raises(DesignError, match="`outputs` must be distinct names"):
        MPCController(P, rate=200.0, outputs=("alpha", "gamma"))
    with pytest.raises(DesignError, match="`u0` must be > 0"):
        condensed_qp(np.eye(5), np.ones(5), np.eye(5), 1.0, np.eye(5), horizon=3, u0=0.0)
