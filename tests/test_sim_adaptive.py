"""Error-controlled steps (``Sampling(method="tsit5")``): accuracy against tight
references, outcomes and event times against a fine-step RK4 reference, and the
callers (engine, loop) against each other."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from equilibrist.design.paper import paper_fast_gains, paper_slow_gains
from equilibrist.errors import ParameterError
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains
from equilibrist.sim import (
    Convergence,
    Limits,
    Outcome,
    Sampling,
    StateFeedback,
    simulate,
    simulate_loop,
)
from equilibrist.sim.kernel import tsit5 as kn
from equilibrist.sim.options import ATOL_RANGE, RTOL_RANGE
from equilibrist.sim.reference import closed_loop_rhs

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
K_LQR = design_gains("lqr", PAPER)
REDUCED = [0, 1, 3, 4, 5]
INF = np.inf
TIGHT = Sampling(method="tsit5", rtol=1e-8, atol=1e-11)


def _small_tilts(n: int, seed: int = 2002) -> np.ndarray:
    rng = np.random.default_rng(seed)
    X0 = np.zeros((n, 6))
    X0[:, 0] = rng.uniform(-0.002, 0.002, n)
    X0[:, 3] = rng.uniform(-0.002, 0.002, n)
    return X0


# ---------------------------------------------------------------- the method itself


def test_tableau_is_consistent():
    """Row sums of a equal c; b and b_hat sum to 1; the dense output ends at b."""
    c = [0.161, 0.327, 0.9, 0.9800255409045097, 1.0]
    for j, ci in enumerate(c):
        assert sum(kn.TS_A[j][: j + 1]) == pytest.approx(ci, abs=1e-14)
        assert not any(kn.TS_A[j][j + 1 :])  # explicit: stage j + 2 uses stages 1..j + 1
    b, e = np.array(kn.TS_B), np.array(kn.TS_E)
    assert b.sum() == pytest.approx(1.0, abs=1e-14)
    assert (b - e).sum() == pytest.approx(1.0, abs=1e-14)
    assert kn.dense_weights(1.0) == pytest.approx(b, abs=1e-12)
    assert kn.dense_weights(0.0) == pytest.approx([0.0] * 7, abs=0)


@pytest.mark.slow
def test_final_states_converge_with_the_tolerance():
    """Against DOP853 at rtol 1e-12: error below rtol at rtol 1e-6, 50x smaller at 1e-8.

    Tsit5's local error is kept below atol + rtol |x|; over this 5 s run (stable loop)
    the global error stays of that size, so it must shrink with the tolerance.
    """
    X0 = _small_tilts(8)
    f = closed_loop_rhs(PAPER, K_SLOW)
    ref = np.array(
        [solve_ivp(f, (0, 5.0), x, method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1] for x in X0]
    )
    errs = []
    for rtol in (1e-6, 1e-8):
        s = Sampling(method="tsit5", rtol=rtol, atol=rtol * 1e-3)
        b = simulate(
            PAPER, X0, gains=K_SLOW, duration=5.0, sampling=s, convergence=Convergence(tol=0.0)
        )
        assert np.all(b.outcome == Outcome.TIMEOUT)
        errs.append(np.abs(b.final_state - ref)[:, REDUCED].max())
        assert b.steps is not None and np.all(b.steps[:, 0] > 5)
    assert errs[0] < 1e-6
    assert errs[1] < errs[0] / 50


def test_takes_far_fewer_steps_than_rk4():
    """The paper-slow loop over 5 s needs tens of steps, not the 5000 of RK4 at 1 ms."""
    b = simulate(PAPER, _small_tilts(32), gains=K_SLOW, duration=5.0,
                 sampling=Sampling(method="tsit5"), convergence=Convergence(tol=0.0))  # fmt: skip
    accepted, rejected = b.steps.mean(axis=0)
    assert 10 < accepted < 100
    assert rejected < 0.2 * accepted


# ---------------------------------------------------------------- outcomes and events


_CASES = {
    # name: (limits, which states and gains)
    "fall": (Limits(board_half_length=INF, mu_board=INF, mu_floor=INF, fall_angle=0.2), "lqr"),
    "floor": (Limits(board_half_length=0.6, mu_board=INF, mu_floor=INF), "lqr"),
    "slip": (Limits(mu_board=0.15, mu_floor=0.15, board_half_length=2.0), "lqr"),
    "corner slip": (Limits(mu_board=0.2, mu_floor=0.2), "paper-fast"),
    "lift": (Limits(board_half_length=INF, mu_board=INF, mu_floor=INF), "lqr"),
    "roll": (Limits(board_half_length=0.25, mu_board=INF, mu_floor=INF), "lqr-roll"),
    "diverge": (
        Limits(board_half_length=INF, mu_board=INF, mu_floor=INF, diverge_limit=9.0),
        "lqr-roll",
    ),
}


def _case_states(kind: str, n: int) -> np.ndarray:
    rng = np.random.default_rng(3)
    X0 = np.zeros((n, 6))
    if kind == "lqr-roll":
        X0[:, 0] = rng.uniform(-0.02, 0.02, n)
        X0[:, 1] = rng.uniform(-0.5, 0.5, n)
        X0[:, 3] = rng.uniform(-0.1, 0.1, n)
        X0[:, 4] = rng.uniform(-8, 8, n)
        X0[:, 5] = rng.uniform(-5, 5, n)
        return X0
    scale = (0.1, 0.5, 0.0, 1.0, 2.0, 30.0) if kind == "lqr" else (0.05, 0.5, 0, 0.3, 0.5, 20.0)
    for j, s in enumerate(scale):
        X0[:, j] = rng.uniform(-s, s, n)
    X0[: n // 4] *= 0.003  # some start close enough to converge
    return X0


def test_outcomes_and_event_times_match_a_fine_rk4_reference():
    """Every outcome equal, every event time within the reference's step.

    The reference is RK4 at dt = 1e-5 s, checked at every step: its event times are
    late by at most one step.  Tsit5 at rtol 1e-8 locates outcomes, the entry into the
    ball and convergence inside its steps by bisection on its interpolant (to rtol of
    the step), so the difference is within 1e-5 s (+ 1e-6 for the state error).  The
    cases reach every outcome: falls, the floor, slip (and a slip at the corner of the
    saturation under the bang-bang-like paper-fast gains), lift, rolling off the board,
    divergence, convergence and timeouts.
    """
    gains = {"lqr": K_LQR, "lqr-roll": K_LQR, "paper-fast": paper_fast_gains(PAPER)}
    conv = Convergence(tol=2e-3, tol_phi_dot=0.5, hold_time=0.3)
    seen = set()
    for name, (limits, kind) in _CASES.items():
        X0 = _case_states("lqr-roll" if kind == "lqr-roll" else kind, 48)
        kw = dict(gains=gains[kind], duration=3.0, limits=limits, convergence=conv)
        ref = simulate(PAPER, X0, sampling=Sampling(dt=1e-5), **kw)
        got = simulate(PAPER, X0, sampling=TIGHT, **kw)
        assert np.array_equal(got.outcome, ref.outcome), name
        dt_event = np.abs(got.t_event - ref.t_event)
        assert dt_event.max() <= 1.1e-5, (name, dt_event.max())
        seen |= set(got.outcome[got.t_event > 0].tolist())  # not those that end at once
    assert seen == {int(o) for o in Outcome}


def test_default_tolerance_outcomes_match_and_times_are_close():
    """At the default rtol 1e-6 the outcomes still all match; the event times of long
    falls drift with the state error that the falling loop amplifies (measured: at most
    3.3 ms after 6 s of fall on 2000 random states; here 48 of them)."""
    X0 = _case_states("lqr", 48)
    kw = dict(gains=K_SLOW, duration=8.0)
    ref = simulate(PAPER, X0, sampling=Sampling(dt=1e-5), **kw)
    got = simulate(PAPER, X0, sampling=Sampling(method="tsit5"), **kw)
    assert np.array_equal(got.outcome, ref.outcome)
    assert np.abs(got.t_event - ref.t_event).max() < 5e-3
    assert np.median(np.abs(got.t_event - ref.t_event)) < 2e-5


def test_records_are_the_interpolant_on_the_grid():
    """Records at the grid times, within the tolerance of the fine reference's."""
    X0 = _small_tilts(4)
    kw = dict(gains=K_LQR, duration=2.0, convergence=Convergence(tol=0.0))
    got = simulate(PAPER, X0, sampling=Sampling(dt=1e-3, method="tsit5"), save_every=10, **kw)
    ref = simulate(PAPER, X0, sampling=Sampling(dt=1e-4), save_every=100, **kw)
    assert got.records.shape == ref.records.shape
    np.testing.assert_allclose(got.records[:, :, 0], ref.records[:, :, 0], rtol=1e-12)
    state = slice(1, 7)
    assert np.abs(got.records[:, :, state] - ref.records[:, :, state]).max() < 1e-6
    forces = slice(8, 12)
    assert np.abs(got.records[:, :, forces] - ref.records[:, :, forces]).max() < 1e-4


# ---------------------------------------------------------------- the callers agree


@pytest.mark.parametrize(
    "sampling",
    [
        Sampling(rate=100.0, method="tsit5"),
        Sampling(rate=250.0, delay=2, quantization=0.05, method="tsit5", rtol=1e-7),
    ],
)
def test_loop_with_state_feedback_is_the_sampled_engine_bit_for_bit(sampling):
    """The loop pauses every trajectory at every sample and resumes it with the carried
    step proposal and controller memory: the same numbers as the engine."""
    rng = np.random.default_rng(5)
    X0 = np.zeros((80, 6))
    X0[:, 0] = rng.uniform(-0.02, 0.02, 80)
    X0[:, 1] = rng.uniform(-0.3, 0.3, 80)
    X0[:, 5] = rng.uniform(-5, 5, 80)
    kw = dict(duration=4.0, sampling=sampling, save_every=7)
    e = simulate(PAPER, X0, gains=K_SLOW, **kw)
    lp = simulate_loop(PAPER, X0, StateFeedback(K_SLOW), **kw)
    for a, b in ((e.outcome, lp.outcome), (e.t_event, lp.t_event), (e.final_state, lp.final_state)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(e.records, lp.records)
    np.testing.assert_array_equal(e.steps, lp.steps)


def test_serial_and_parallel_paths_agree():
    X0 = _case_states("lqr", 200)
    kw = dict(gains=K_LQR, duration=3.0, sampling=Sampling(method="tsit5"))
    par = simulate(PAPER, X0, **kw)
    ser = [simulate(PAPER, X0[i : i + 20], **kw) for i in range(0, 200, 20)]
    np.testing.assert_array_equal(par.final_state, np.vstack([b.final_state for b in ser]))
    np.testing.assert_array_equal(par.t_event, np.concatenate([b.t_event for b in ser]))


def test_sampled_hold_intervals_take_few_steps():
    """At 50 Hz each 20 ms hold interval takes one to three steps, where RK4 at 1 ms takes
    20 (the voltage jumps at every sample, so no step crosses one)."""
    sampling = Sampling(rate=50.0, method="tsit5")
    b = simulate(PAPER, _small_tilts(16), gains=K_SLOW, duration=4.0, sampling=sampling,
                 convergence=Convergence(tol=0.0))  # fmt: skip
    assert np.all(b.steps[:, 0] <= 3 * 200)
    assert np.all(b.steps[:, 0] >= 200)  # at least one step per interval


# ---------------------------------------------------------------- options


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"method": "euler"}, "method"),
        ({"rtol": 1e-6}, "rtol"),  # rk4 has no tolerances
        ({"atol": 1e-9}, "atol"),
        ({"method": "tsit5", "rtol": RTOL_RANGE[1] * 10}, "rtol"),
        ({"method": "tsit5", "rtol": RTOL_RANGE[0] / 10}, "rtol"),
        ({"method": "tsit5", "rtol": float("nan")}, "rtol"),
        ({"method": "tsit5", "atol": 0.0}, "atol"),
        ({"method": "tsit5", "atol": ATOL_RANGE[1] * 10}, "atol"),
        ({"method": "tsit5", "quantization": 0.05}, "quantization"),  # continuous + quantized
    ],
)
def test_invalid_method_options(kwargs, field):
    with pytest.raises(ParameterError, match=f"`{field}`") as err:
        Sampling(**kwargs)
    assert err.value.field == field


def test_tolerances_default_and_round_trip():
    s = Sampling(method="tsit5")
    assert (s.rtol, s.atol) == (1e-6, 1e-9)
    assert s.adaptive and not Sampling().adaptive
    assert Sampling(**s.to_dict()) == s
    assert Sampling(rate=100.0, method="tsit5", quantization=0.05).quantization == 0.05
