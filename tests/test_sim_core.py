"""The stepping core: its compiled physics, outcome checks and voltage rule against the
numpy oracle, and its three callers (engine, Stepper, loop) against each other."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from equilibrist.design.lqr import lqr
from equilibrist.design.paper import paper_slow_gains
from equilibrist.model.contact import board_clearance, contact_forces
from equilibrist.model.dynamics import accelerations, rhs
from equilibrist.params import RobotParams
from equilibrist.sim import (
    Convergence,
    Limits,
    Outcome,
    Sampling,
    StateFeedback,
    Stepper,
    limit_voltage,
    simulate,
    simulate_loop,
)
from equilibrist.sim import kernel as kn
from equilibrist.sim.core import (
    HELD,
    Carry,
    advance,
    compiled_contact_forces,
    compiled_events,
    compiled_rhs,
    params_matrix,
)
from equilibrist.sim.kernel import physics

from .conftest import scaled_robots

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
REDUCED = [0, 1, 3, 4, 5]


_robots = scaled_robots


# ---------------------------------------------------------------- physics


def test_compiled_rhs_equals_model_rhs(rng):
    # one physics definition: the kernel is a transcription of model.dynamics.rhs
    robots = _robots(rng, 20)
    X = rng.normal(scale=[0.5, 0.5, 1.0, 2.0, 2.0, 20.0], size=(20, 6))
    U = rng.uniform(-12, 12, 20)
    ref = np.array([rhs(p, x, u) for p, x, u in zip(robots, X, U, strict=True)])
    got = compiled_rhs(params_matrix(robots, 20), X, U)
    # 1e-12 relative to the size of each row: a few ulps of the summed terms
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - ref) <= 1e-12 * scale)


def test_compiled_contact_forces_equal_numpy(rng):
    robots = _robots(rng, 20)
    X = rng.normal(scale=[0.3, 0.3, 1.0, 1.0, 1.0, 10.0], size=(20, 6))
    U = rng.uniform(-12, 12, 20)
    ref = np.array(
        [np.stack(contact_forces(p, x, u)) for p, x, u in zip(robots, X, U, strict=True)]
    )
    got = compiled_contact_forces(params_matrix(robots, 20), X, U)
    scale = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(np.abs(got - ref) <= 1e-12 * scale)


def test_contact_forces_static_equilibrium():
    p = PAPER
    f = contact_forces(p, np.zeros(6), 0.0)
    g = p.g
    assert f.normal_board == pytest.approx((p.M + p.m) * g, rel=1e-14)
    assert f.normal_floor == pytest.approx((p.M + p.m + p.m0) * g, rel=1e-14)
    assert abs(f.tangential_board) < 1e-13
    assert abs(f.tangential_floor) < 1e-13
    # the kernel agrees
    k = compiled_contact_forces(p, np.zeros(6), 0.0)[0]
    np.testing.assert_allclose(k, [(p.M + p.m) * g, 0, (p.M + p.m + p.m0) * g, 0], atol=1e-12)


def test_contact_forces_satisfy_cylinder_torque_balance(rng):
    # independent of how the forces were computed: J0 psi'' = R (T_board + T_floor)
    p = PAPER
    X = rng.normal(scale=[0.3, 0.3, 1.0, 1.0, 1.0, 10.0], size=(50, 6))
    U = rng.uniform(-12, 12, 50)
    f = contact_forces(p, X, U)
    acc = accelerations(p, X, U)
    lhs = p.J0 * (acc[:, 0] - acc[:, 1])
    rhs_ = p.R * (f.tangential_board + f.tangential_floor)
    np.testing.assert_allclose(lhs, rhs_, rtol=1e-9, atol=1e-11 * np.abs(f.normal_floor).max())


def test_sincos_matches_libm(rng):
    # the reduction is exact to ~1 ulp of pi/2 for |x| <= SINCOS_FAST_MAX; beyond, libm
    X = np.concatenate(
        [
            rng.uniform(-4.0, 4.0, 20000),
            rng.uniform(-physics.SINCOS_FAST_MAX, physics.SINCOS_FAST_MAX, 20000),
            10.0 ** rng.uniform(-300, 0, 200),
            [0.0, -0.0, math.pi / 4, math.pi / 2, math.pi, physics.SINCOS_FAST_MAX, 3e7, -1e300],
        ]
    )
    out = np.empty((X.size, 2))
    physics.sincos_batch(X, out)
    np.testing.assert_allclose(out[:, 0], np.sin(X), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(out[:, 1], np.cos(X), rtol=0, atol=2.3e-16)
    small = np.abs(X) < 1.0
    np.testing.assert_allclose(out[small, 0], np.sin(X[small]), rtol=4e-16, atol=0)
    bad = np.empty((2, 2))
    physics.sincos_batch(np.array([math.inf, math.nan]), bad)
    assert np.all(np.isnan(bad))


# ---------------------------------------------------------------- outcome checks


def _numpy_events(p: RobotParams, X, U, lim: Limits) -> np.ndarray:
    """The outcome checks written independently with the numpy model (the oracle)."""
    f = contact_forces(p, X, U)
    d = rhs(p, X, U)
    codes = np.full(X.shape[0], int(Outcome.TIMEOUT))
    order = [
        (
            Outcome.SLIP,
            (np.abs(f.tangential_board) > lim.mu_board * f.normal_board)
            | (np.abs(f.tangential_floor) > lim.mu_floor * f.normal_floor),
        ),
        (Outcome.LIFT, (f.normal_board <= 0) | (f.normal_floor <= 0)),
        (Outcome.ROLLED_OFF, p.R * np.abs(X[:, 1]) >= lim.board_half_length),
        (
            Outcome.FLOOR,
            board_clearance(p, X[:, 0], X[:, 1], board_half_length=lim.board_half_length) <= 0,
        ),
        (Outcome.FALLEN, np.abs(X[:, 0]) >= lim.fall_angle),
        (
            Outcome.DIVERGED,
            ~np.isfinite(d).all(axis=1) | (np.abs(X[:, 3:]).max(axis=1) > lim.diverge_limit),
        ),
    ]
    for code, hit in order:  # most severe last, so that it wins
        codes[hit] = int(code)
    return codes


def test_compiled_outcome_checks_equal_the_numpy_oracle(rng):
    lim = Limits(
        board_half_length=0.3, mu_board=0.5, mu_floor=0.6, fall_angle=1.2, diverge_limit=50.0
    )
    n = 4000
    X = rng.normal(scale=[0.4, 3.0, 1.0, 3.0, 3.0, 30.0], size=(n, 6))
    U = rng.uniform(-12, 12, n)
    got = compiled_events(PAPER, X, U, lim)
    want = _numpy_events(PAPER, X, U, lim)
    assert np.array_equal(got, want)
    # the sample exercises every outcome class the checks can give
    assert set(np.unique(got)) >= {0, 2, 3, 4, 5, 6, 7}


# ---------------------------------------------------------------- voltage rule


def test_limit_voltage_saturates_and_quantizes():
    u = limit_voltage([-20.0, -11.97, 0.024, 0.026, 11.99, 20.0], 12.0, 0.05)
    np.testing.assert_allclose(u, [-12.0, -11.95, 0.0, 0.05, 12.0, 12.0], atol=1e-12)
    # a step that does not divide u0 is kept inside [-u0, u0]
    assert np.all(np.abs(limit_voltage([100.0, -100.0], 12.0, 0.7)) <= 12.0)
    assert limit_voltage([[30.0]], [5.0]).shape == (1, 1)


# ---------------------------------------------------------------- one core, three callers


def _law(X):
    # V = k . x summed left to right, as the core does (a BLAS dot may round differently)
    return limit_voltage(StateFeedback(K_SLOW)(0.0, X[:, REDUCED]), PAPER.u0)


def test_stepper_with_the_law_is_the_sampled_engine_bit_for_bit(rng):
    X0 = np.zeros((40, 6))
    X0[:, REDUCED] = rng.uniform(-1, 1, (40, 5)) * [2e-3, 0.02, 0.01, 0.05, 0.5]
    period, sub, periods = 0.004, 4, 250
    eng = simulate(
        PAPER,
        X0,
        gains=K_SLOW,
        duration=period * periods,
        sampling=Sampling(dt=period / sub, rate=1 / period),
        convergence=Convergence(tol=0.0),
    )
    st = Stepper(PAPER, period=period, substeps=sub)
    X = X0.copy()
    alive = np.ones(40, bool)
    for _ in range(periods):
        r = st.advance(X, _law(X))
        X = np.where(alive[:, None], r.states, X)
        alive &= ~r.terminal
    assert np.array_equal(X[alive], eng.final_state[alive])
    assert np.all(eng.outcome[alive] == Outcome.TIMEOUT)


def test_loop_with_state_feedback_is_the_engine_bit_for_bit(rng):
    X0 = np.zeros((30, 6))
    X0[:, REDUCED] = rng.uniform(-1, 1, (30, 5)) * [0.05, 0.3, 0.05, 0.3, 2.0]
    k = lqr(PAPER).gains
    s = Sampling(rate=250.0, delay=1, quantization=0.02)
    a = simulate(PAPER, X0, gains=k, duration=12.0, sampling=s, save_every=3)
    b = simulate_loop(PAPER, X0, StateFeedback(k), duration=12.0, sampling=s, save_every=3)
    assert np.array_equal(a.final_state, b.final_state)
    assert np.array_equal(a.outcome, b.outcome) and np.array_equal(a.t_event, b.t_event)
    assert np.array_equal(a.records, b.records, equal_nan=True)
    assert len(set(a.outcome_names)) > 1  # the batch has both recoveries and failures


def test_pausing_does_not_change_a_trajectory(rng):
    # one held-voltage run in a single call equals the same run cut into pauses
    P = params_matrix(PAPER, 8)
    X0 = rng.normal(scale=[0.01, 0.1, 0, 0.01, 0.1, 1.0], size=(8, 6))
    sampling, lim = Sampling(dt=1e-3), Limits()
    one = Carry.start(X0, 0.7)
    advance(one, P, mode=HELD, sampling=sampling, limits=lim, convergence=None, n_end=500)
    cut = Carry.start(X0, 0.7)
    for stop in (1, 17, 250, 499, 500):
        advance(
            cut,
            P,
            mode=HELD,
            sampling=sampling,
            limits=lim,
            convergence=None,
            n_end=500,
            pause_at=stop,
            rows=np.flatnonzero(cut.outcome < 0),
        )
    advance(
        cut,
        P,
        mode=HELD,
        sampling=sampling,
        limits=lim,
        convergence=None,
        n_end=500,
        rows=np.flatnonzero(cut.outcome < 0),
    )
    assert np.array_equal(one.X, cut.X) and np.array_equal(one.outcome, cut.outcome)
    assert np.array_equal(one.t_event, cut.t_event) and np.array_equal(one.forces, cut.forces)


def test_core_rk4_equals_a_numpy_rk4_on_the_model(rng):
    # the numpy model is the oracle: classic RK4 with the voltage held, written here
    X0 = rng.normal(scale=[0.01, 0.1, 0, 0.01, 0.1, 1.0], size=(5, 6))
    U = rng.uniform(-12, 12, 5)
    dt, n = 1e-3, 200
    X = X0.copy()
    for _ in range(n):
        k1 = rhs(PAPER, X, U)
        k2 = rhs(PAPER, X + 0.5 * dt * k1, U)
        k3 = rhs(PAPER, X + 0.5 * dt * k2, U)
        k4 = rhs(PAPER, X + dt * k3, U)
        X = X + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    r = Stepper(
        PAPER,
        period=n * dt,
        substeps=n,
        limits=Limits(board_half_length=math.inf, mu_board=math.inf, mu_floor=math.inf),
    ).advance(X0, U)
    assert np.all(r.outcome == Outcome.TIMEOUT)
    np.testing.assert_allclose(r.states, X, rtol=1e-11, atol=1e-13)


def test_serial_and_parallel_paths_agree(rng):
    n = 3 * kn.SERIAL_BELOW
    X0 = rng.normal(scale=[0.01, 0.1, 0, 0.01, 0.1, 1.0], size=(n, 6))
    big = simulate(PAPER, X0, gains=K_SLOW, duration=1.0)
    for lo in range(0, n, kn.SERIAL_BELOW // 2):
        part = simulate(PAPER, X0[lo : lo + kn.SERIAL_BELOW // 2], gains=K_SLOW, duration=1.0)
        assert np.array_equal(part.final_state, big.final_state[lo : lo + kn.SERIAL_BELOW // 2])


@pytest.mark.slow
# ------------------------------------------------------------ numba's cache
def test_no_writable_cache_still_runs_with_one_warning(tmp_path):
    script = textwrap.dedent(
        """
        import sys
        import numba.core.caching as c

        def refuse(self):
            raise PermissionError(13, "Permission denied")

        c._CacheLocator.ensure_cache_path = refuse  # as with a read-only install and home
        from equilibrist.cli import main

        sys.exit(main(sys.argv[1:]))
        """
    )
    (tmp_path / "run.py").write_text(script)
    # --help does not load the compiled core (tests/test_cli_structure.py), so it has
    # nothing to warn about; a run does, once
    for argv, n_warnings in (
        (["--help"], 0),
        (["simulate", "--duration", "0.05", "--no-plot", "--out", str(tmp_path / "o")], 1),
    ):
        proc = subprocess.run(
            [sys.executable, str(tmp_path / "run.py"), *argv], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
        assert len(warnings) == n_warnings
        assert all(w.startswith("equilibrist: warning: numba cannot cache") for w in warnings)
        assert "Traceback" not in proc.stderr
