"""The one-period stepper: same arithmetic as the engine, same outcome checks."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.design.paper import paper_slow_gains
from equilibrist.sim import Limits, Outcome, Sampling, StateFeedback, limit_voltage, simulate
from equilibrist.sim.kernel import SERIAL_BELOW
from equilibrist.sim.stepper import RUNNING, TERMINAL_OUTCOMES, Stepper

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
REDUCED = [0, 1, 3, 4, 5]
RATE = 250.0
SUBSTEPS = 4  # dt = 1 ms, the engine's default step


def _run_law(stepper: Stepper, x0: np.ndarray, n_periods: int):
    """Drive the stepper with the saturated law (4.5) sampled once per period."""
    X = np.array(x0, dtype=float, ndmin=2)
    out = [X.copy()]
    code = np.full(X.shape[0], RUNNING)
    t_event = np.full(X.shape[0], np.nan)
    for j in range(n_periods):
        # the law summed as the core sums it (StateFeedback), saturated by the core's rule
        u = limit_voltage(StateFeedback(K_SLOW)(0.0, X[:, REDUCED]), PAPER.u0)
        r = stepper.advance(X, u)
        new = r.terminal & (code == RUNNING)
        code[new] = r.outcome[new]
        t_event[new] = j * stepper.period + r.t_event[new]
        X = np.where((code == RUNNING)[:, None] | new[:, None], r.states, X)
        out.append(X.copy())
    return np.stack(out, axis=1), code, t_event


def test_matches_engine_sampled_control_step_for_step():
    """With the law's voltages the stepper is the engine at rate = 1/period (same RK4)."""
    x0 = np.array([[0.001, 0, 0, 0, 0, 0], [-0.0005, 0.002, 0, 0.001, 0, 0.01]])
    n = 500  # 2 s
    stepper = Stepper(PAPER, period=1 / RATE, substeps=SUBSTEPS)
    traj, code, _ = _run_law(stepper, x0, n)
    b = simulate(
        PAPER,
        x0,
        gains=K_SLOW,
        duration=n / RATE,
        sampling=Sampling(rate=RATE),
        save_every=SUBSTEPS,
    )
    assert b.outcome_names == ["timeout", "timeout"] and np.all(code == RUNNING)
    # one stepping core: bit for bit
    np.testing.assert_array_equal(traj, b.records[:, :, 1:7])


def test_fall_is_detected_at_the_engine_step_and_outcome():
    x0 = np.array([[0.01, 0, 0, 0, 0, 0], [-0.02, 0, 0, 0, 0, 0]])
    stepper = Stepper(PAPER, period=1 / RATE, substeps=SUBSTEPS)
    _, code, t_event = _run_law(stepper, x0, 1000)
    b = simulate(PAPER, x0, gains=K_SLOW, duration=4.0, sampling=Sampling(rate=RATE))
    assert set(b.outcome_names) == {"floor"}
    np.testing.assert_array_equal(code, b.outcome)
    # the engine counts time in whole steps, the caller here in periods plus a fraction
    np.testing.assert_allclose(t_event, b.t_event, rtol=0, atol=1e-12)
    assert {Outcome(int(c)) for c in code} <= TERMINAL_OUTCOMES


def test_serial_and_parallel_kernels_agree(rng):
    n = SERIAL_BELOW + 3
    X = np.zeros((n, 6))
    X[:, REDUCED] = rng.uniform(-0.05, 0.05, (n, 5))
    U = rng.uniform(-12, 12, n)
    stepper = Stepper(PAPER, period=0.01, substeps=5)
    big = stepper.advance(X, U)
    for i in (0, 7, n - 1):
        one = stepper.advance(X[i], U[i])
        np.testing.assert_array_equal(one.states[0], big.states[i])
        assert one.outcome[0] == big.outcome[i]


def test_per_row_parameters():
    other = RobotParams(l=0.8, m=2.0)
    stepper = Stepper([PAPER, other], period=0.01, substeps=10)
    r = stepper.advance(np.array([[0.01, 0, 0, 0, 0, 0]] * 2), np.zeros(2))
    a = Stepper(other, period=0.01, substeps=10).advance([0.01, 0, 0, 0, 0, 0], 0.0)
    np.testing.assert_array_equal(r.states[1], a.states[0])
    assert not np.array_equal(r.states[0], r.states[1])
    with pytest.raises(ParameterError, match="`states` must have 2 rows"):
        stepper.advance(np.zeros((3, 6)), np.zeros(3))


def test_contact_checks_and_forces():
    # at rest on the top the board carries the upper body's weight
    r = Stepper(PAPER, period=0.01).advance(np.zeros(6), 0.0)
    g = PAPER.g
    np.testing.assert_allclose(
        r.contact_forces[0], [(PAPER.M + PAPER.m) * g, 0, (PAPER.M + PAPER.m + PAPER.m0) * g, 0]
    )
    # a frictionless board slips as soon as the robot tilts
    slip = Stepper(PAPER, period=0.01, limits=Limits(mu_board=0.0)).advance(
        [0.01, 0, 0, 0, 0, 0], 0.0
    )
    assert Outcome(int(slip.outcome[0])) is Outcome.SLIP and slip.t_event[0] == 0.0
    nan = Stepper(PAPER, period=0.01).advance([np.nan, 0, 0, 0, 0, 0], 0.0)
    assert Outcome(int(nan.outcome[0])) is Outcome.DIVERGED


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"period": 0.0}, "`period` must be > 0"),
        ({"period": 0.01, "substeps": 0}, "`substeps` must be an integer >= 1"),
        ({"period": 0.01, "substeps": 2.5}, "`substeps` must be an integer >= 1"),
    ],
)
def test_invalid_options(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Stepper(PAPER, **kwargs)
    with pytest.raises(ParameterError, match="`mu_board` must be >= 0"):
        Stepper(PAPER, period=0.01, limits=Limits(mu_board=-1.0))


def test_invalid_shapes():
    stepper = Stepper(PAPER, period=0.01)
    with pytest.raises(ParameterError, match="`states` must have shape"):
        stepper.advance(np.zeros((2, 5)), np.zeros(2))
    with pytest.raises(ParameterError, match="`voltages` must be a scalar or have shape"):
        stepper.advance(np.zeros((2, 6)), np.zeros(3))
