"""Batched RK4 engine: physics transcription, accuracy, outcomes, determinism."""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pytest
from scipy.linalg import expm

from equilibrist.analysis.camera import MeasurementErrors
from equilibrist.design.paper import paper_slow_gains
from equilibrist.errors import ParameterError
from equilibrist.model.dynamics import kinetic_energy, total_energy
from equilibrist.model.linear import closed_loop_matrix, voltage_state_space
from equilibrist.params import RobotParams
from equilibrist.sim import Convergence, Limits, Outcome, Sampling, simulate, simulate_reference

from .conftest import scaled_robots

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
IDEAL = Limits(board_half_length=math.inf, mu_board=math.inf, mu_floor=math.inf)
REDUCED = [0, 1, 3, 4, 5]


_robots = scaled_robots


# ---------------------------------------------------------------- accuracy


X_SMOOTH = np.array([0.002, 0.0, 0.0, 0.0, 0.0, 0.0])  # u stays below u0: smooth


def test_smooth_run_is_unsaturated():
    b = simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=2.0, save_every=1, limits=IDEAL)
    assert np.abs(b.trajectory()["u"]).max() < 0.9 * PAPER.u0


def test_rk4_convergence_order():
    ref = simulate_reference(PAPER, X_SMOOTH, gains=K_SLOW, duration=2.0, rtol=1e-13, atol=1e-16)
    x_ref = ref.states[-1]
    dts = np.array([0.04, 0.02, 0.01, 0.005])
    errs = [
        np.abs(
            simulate(
                PAPER, X_SMOOTH, gains=K_SLOW, duration=2.0, sampling=Sampling(dt=dt), limits=IDEAL
            ).final_state[0]
            - x_ref
        ).max()
        for dt in dts
    ]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert slope == pytest.approx(4.0, abs=0.3)


def test_agrees_with_solve_ivp():
    ref = simulate_reference(PAPER, X_SMOOTH, gains=K_SLOW, duration=5.0, rtol=1e-11)
    b = simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=5.0, limits=IDEAL)
    assert ref.status == 0
    # RK4 at dt = 1e-3: error ~ (|lambda| dt)^4 |x| ~ 1e-10 |x|, with |phi'| ~ 10 rad/s
    np.testing.assert_allclose(b.final_state[0], ref.states[-1], rtol=0, atol=1e-8)


def test_energy_conserved_without_drive():
    p = dataclasses.replace(PAPER, c2=0.0)
    # start on the oscillatory mode of the linearization so the robot stays near upright
    A_u, _ = voltage_state_space(p)
    w, V = np.linalg.eig(A_u)
    j = np.argmax(np.abs(w.imag))
    v = (V[:, j] / V[1, j]).real  # the phase where the robot is at rest, displaced
    v *= 0.05 / np.abs(v[:2]).max()
    x0 = np.zeros(6)
    x0[REDUCED] = v
    b = simulate(p, x0, gains=np.zeros(5), duration=2.0, save_every=1, limits=IDEAL)
    assert b.outcome[0] == Outcome.TIMEOUT
    tr = b.trajectory()
    X = np.stack([tr[c] for c in ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")], 1)
    E = total_energy(p, X)
    drift = np.abs(E - E[0]).max()
    assert drift < 1e-8 * abs(E[0])
    # |E| includes the constant potential of the upright robot; the energy actually
    # exchanged between T and U is the kinetic energy's range: drift is tiny against it
    T = kinetic_energy(p, X)
    assert T.max() > 1e-4  # the robot really moves
    assert drift < 1e-8 * T.max()


def test_small_amplitude_agrees_with_linear_model():
    A_cl = closed_loop_matrix(PAPER, K_SLOW)
    t = 3.0
    errs = []
    for eps in (1e-4, 2e-4):
        x0 = np.zeros(6)
        x0[0] = eps
        b = simulate(PAPER, x0, gains=K_SLOW, duration=t, limits=IDEAL)
        lin = expm(A_cl * t) @ x0[REDUCED]
        errs.append(np.abs(b.final_state[0, REDUCED] - lin).max())
    # (1.6) is odd under (alpha, beta, rates) -> -(...), so the nonlinear remainder is
    # O(eps^3) (better than the generic O(eps^2)): doubling eps multiplies it by 8
    assert errs[1] / errs[0] == pytest.approx(8.0, rel=0.05)
    assert errs[0] < 1e-4**2


def test_batch_equals_single_runs(rng):
    robots = _robots(rng, 6)
    X0 = np.zeros((6, 6))
    X0[:, 0] = rng.uniform(-0.003, 0.003, 6)
    X0[:, 3] = rng.uniform(-0.01, 0.01, 6)
    K = np.array([paper_slow_gains(p) for p in robots])
    kw = {"duration": 3.0, "sampling": Sampling(rate=200.0, delay=1, quantization=0.01)}
    batch = simulate(robots, X0, gains=K, **kw)
    for i in range(6):
        one = simulate(robots[i], X0[i], gains=K[i], **kw)
        assert one.outcome[0] == batch.outcome[i]
        assert one.t_event[0] == pytest.approx(batch.t_event[i], abs=1e-12)
        np.testing.assert_allclose(one.final_state[0], batch.final_state[i], rtol=0, atol=1e-12)


def test_deterministic_and_independent_of_thread_count(rng):
    X0 = np.zeros((64, 6))
    X0[:, 0] = rng.uniform(-0.01, 0.01, 64)
    a = simulate(PAPER, X0, gains=K_SLOW, duration=2.0)
    b = simulate(PAPER, X0, gains=K_SLOW, duration=2.0)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        c = simulate(PAPER, X0, gains=K_SLOW, duration=2.0)
    finally:
        numba.set_num_threads(old)
    for other in (b, c):
        assert np.array_equal(a.final_state, other.final_state)
        assert np.array_equal(a.outcome, other.outcome)
        assert np.array_equal(a.t_event, other.t_event)


# ---------------------------------------------------------------- outcomes


def test_paper_slow_converges_from_small_tilt():
    b = simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=30.0)
    assert b.outcome[0] == Outcome.CONVERGED
    # five exponents near -1: the transient is over in ~10-20 s
    assert 5.0 < b.t_event[0] < 25.0
    assert np.abs(b.final_state[0, REDUCED]).max() < 1e-2


def test_large_push_ends_on_the_floor():
    b = simulate(PAPER, [0.15, 0, 0, 0, 0, 0], gains=K_SLOW, duration=10.0)
    assert b.outcome[0] == Outcome.FLOOR
    assert 0.0 < b.t_event[0] < 2.0
    # at alpha0 = 0.5 the 1 m board already touches the floor
    b = simulate(PAPER, [0.5, 0, 0, 0, 0, 0], gains=K_SLOW, duration=10.0)
    assert b.outcome[0] == Outcome.FLOOR and b.t_event[0] == 0.0


def test_large_push_falls_with_infinite_board():
    b = simulate(
        PAPER,
        [0.5, 0, 0, 0, 0, 0],
        gains=K_SLOW,
        duration=10.0,
        limits=dataclasses.replace(IDEAL, fall_angle=1.0),
    )
    assert b.outcome[0] == Outcome.FALLEN
    assert abs(b.final_state[0, 0]) >= 1.0
    # without the fall threshold the model breaks down by losing contact first
    b = simulate(PAPER, [0.5, 0, 0, 0, 0, 0], gains=K_SLOW, duration=10.0, limits=IDEAL)
    assert b.outcome[0] == Outcome.LIFT


def test_slip_with_little_friction():
    b = simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=5.0, limits=Limits(mu_board=1e-4))
    assert b.outcome[0] == Outcome.SLIP
    # at rest nothing slips however small mu is: friction is 0 in equilibrium (test above)
    b = simulate(
        PAPER, np.zeros(6), gains=K_SLOW, duration=1.0, limits=Limits(mu_board=0.0, mu_floor=0.0)
    )
    assert b.outcome[0] == Outcome.CONVERGED


def test_rolled_off_and_diverged():
    b = simulate(
        PAPER,
        [0, 2.1, 0, 0, 0, 0],
        gains=K_SLOW,
        duration=1.0,
        limits=Limits(board_half_length=0.1),
    )
    assert b.outcome[0] == Outcome.ROLLED_OFF and b.t_event[0] == 0.0
    b = simulate(PAPER, [0, 0, 0, 0, 0, 1e7], gains=K_SLOW, duration=1.0)
    assert b.outcome[0] == Outcome.DIVERGED


def test_failed_trajectories_are_data():
    X0 = np.zeros((3, 6))
    X0[:, 0] = [0.002, 0.15, 0.0]
    X0[2, 5] = 1e7
    b = simulate(PAPER, X0, gains=K_SLOW, duration=30.0)
    assert b.outcome_names == ["converged", "floor", "diverged"]
    counts = b.counts()
    assert counts["converged"] == counts["floor"] == counts["diverged"] == 1
    assert counts["timeout"] == counts["fallen"] == 0
    # the diverged start stops at once, the floor within the fall, convergence later
    assert b.t_event[2] == 0.0 < b.t_event[1] < 2.0 < b.t_event[0]


# ---------------------------------------------------------------- sampled data


def test_fast_sampling_approaches_continuous():
    cont = simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=3.0, limits=IDEAL)
    diffs = []
    for rate in (250.0, 500.0, 1000.0):
        s = simulate(
            PAPER, X_SMOOTH, gains=K_SLOW, duration=3.0, sampling=Sampling(rate=rate), limits=IDEAL
        )
        diffs.append(np.abs(s.final_state[0] - cont.final_state[0]).max())
    # zero-order hold is first order in the control period
    assert diffs[0] / diffs[1] == pytest.approx(2.0, rel=0.15)
    assert diffs[1] / diffs[2] == pytest.approx(2.0, rel=0.15)


def test_zero_order_hold_delay_and_quantization():
    b = simulate(
        PAPER,
        X_SMOOTH,
        gains=K_SLOW,
        duration=1.0,
        sampling=Sampling(rate=100.0, delay=2, quantization=0.05),
        save_every=1,
    )
    tr = b.trajectory()
    u = tr["u"]
    # motor off until the first delayed sample (2 samples = 20 ms)
    assert np.all(u[tr["t"] < 0.02 - 1e-12] == 0.0)
    # held over each 10 ms period
    assert np.all(np.diff(u[:1000].reshape(100, 10), axis=1) == 0.0)
    # on the quantization grid
    np.testing.assert_allclose(u / 0.05, np.round(u / 0.05), atol=1e-9)
    # the delayed sample is the voltage computed two samples earlier
    X = np.stack([tr[c] for c in ("alpha", "beta", "alpha_dot", "beta_dot", "phi_dot")], 1)
    v = np.clip(X[::10] @ K_SLOW, -PAPER.u0, PAPER.u0)
    np.testing.assert_allclose(u[20:1000:10], 0.05 * np.round(v[:98] / 0.05), atol=1e-12)


def test_long_delay_destabilizes():
    b = simulate(
        PAPER, X_SMOOTH, gains=K_SLOW, duration=30.0, sampling=Sampling(rate=100.0, delay=30)
    )
    assert b.outcome[0] not in (Outcome.CONVERGED, Outcome.TIMEOUT)


def test_measurement_bias_leaves_flywheel_spinning():
    # constant errors (sect. 6) shift the equilibrium to alpha = beta = 0 with phi' != 0;
    # the nonlinear terms vanish there, so the linear equilibrium is exact
    bias = np.array([1e-5, -2e-5, 0.0, 0.0, 1e-3])  # small enough that u stays < u0
    b = simulate(
        PAPER,
        np.zeros(6),
        gains=K_SLOW,
        duration=40.0,
        errors=MeasurementErrors(d_alpha=bias[0], d_beta=bias[1], dbar_phi=bias[4]),
        convergence=Convergence(tol=0.0),
        limits=IDEAL,
    )
    A_u, B_u = voltage_state_space(PAPER)
    x_star = -np.linalg.solve(A_u + B_u @ K_SLOW[None, :], B_u[:, 0] * (K_SLOW @ bias))
    assert np.abs(x_star[:4]).max() < 1e-12 * abs(x_star[4])
    np.testing.assert_allclose(b.final_state[0, REDUCED], x_star, atol=1e-7)
    assert abs(x_star[4]) > 1e-3


# ---------------------------------------------------------------- caller errors


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: Sampling(dt=-1e-3), "dt"),
        (lambda: Sampling(rate=300.0), "rate"),
        (lambda: Sampling(delay=2), "delay"),
        (lambda: Sampling(quantization=-1.0), "quantization"),
        (lambda: Limits(board_half_length=0.0), "board_half_length"),
        (lambda: Limits(mu_board=-0.1), "mu_board"),
        (lambda: Limits(fall_angle=2.0), "fall_angle"),
        (lambda: Convergence(hold_time=math.inf), "hold_time"),
        (lambda: simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=1.0005), "duration"),
        (lambda: simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=1.0, save_every=0), "save_every"),
        (lambda: simulate(PAPER, X_SMOOTH, gains=[1.0, 2.0], duration=1.0), "gains"),
        (lambda: simulate(PAPER, X_SMOOTH, gains=K_SLOW, duration=1.0, errors=[1.0]), "errors"),
    ],
)
def test_bad_options_raise_parameter_error(make, name):
    with pytest.raises(ParameterError, match=f"`{name}`") as info:
        make()
    assert info.value.field == name


def test_option_groups_spell_fields_as_the_caller_does():
    # a command line passes its spelling; the message then names what the user typed
    with pytest.raises(ParameterError, match="`--rate` must be such that") as info:
        Sampling(dt=1e-3, rate=300.0, spelling={"rate": "--rate", "dt": "--dt"})
    assert info.value.field == "--rate" and "`--dt` = 0.001" in str(info.value)


def test_too_many_steps_blame_the_duration():
    from equilibrist.sim.options import plan_run

    with pytest.raises(ParameterError, match="`duration` must be at most 1,000,000,000 steps"):
        plan_run(1e9, Sampling(dt=1e-3))


def test_bad_shapes_raise_parameter_error():
    with pytest.raises(ParameterError, match="`x0`"):
        simulate(PAPER, np.zeros(5), gains=K_SLOW, duration=1.0)
    with pytest.raises(ParameterError, match="`params`"):
        simulate(np.zeros((2, 3)), np.zeros((2, 6)), gains=K_SLOW, duration=1.0)


def test_per_trajectory_parameters_are_readable_by_name(rng):
    robots = _robots(rng, 3)
    b = simulate(robots, np.zeros((3, 6)), gains=K_SLOW, duration=0.01)
    np.testing.assert_array_equal(b.param("c2"), [p.c2 for p in robots])
    assert b.robot(1) == robots[1]
    with pytest.raises(ParameterError, match="`name` must be one of"):
        b.param("mass")
