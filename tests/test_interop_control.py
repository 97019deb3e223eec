"""python-control adapters: two code paths for the same plant and closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.design.paper import PAPER_SLOW_POLES, paper_slow_gains
from equilibrist.model.dynamics import STATE_NAMES
from equilibrist.model.linear import REDUCED_STATE_NAMES, voltage_state_space
from equilibrist.sim import Sampling, simulate, simulate_reference

ct = pytest.importorskip("control")
from equilibrist.interop.control import (  # noqa: E402
    closed_loop,
    linear_plant,
    nonlinear_plant,
    saturated_feedback,
)

PAPER = RobotParams()
K_SLOW = paper_slow_gains(PAPER)
REDUCED = [0, 1, 3, 4, 5]
#: Starts inside the slow design's region of attraction; the second saturates the
#: voltage (|u| = u0 on 64 of the 501 output samples), so the kinks of (4.5) are crossed.
STARTS = [[0.001, 0, 0, 0, 0, 0], [0.003, 0, 0, 0, 0, 0]]
T = np.linspace(0.0, 5.0, 501)


def test_linear_plant_matrices_and_names():
    sys = linear_plant(PAPER)
    A, B = voltage_state_space(PAPER)
    np.testing.assert_array_equal(sys.A, A)
    np.testing.assert_array_equal(sys.B, B)
    np.testing.assert_array_equal(sys.C, np.eye(5))
    np.testing.assert_array_equal(sys.D, np.zeros((5, 1)))
    assert sys.state_labels == list(REDUCED_STATE_NAMES)
    assert sys.output_labels == list(REDUCED_STATE_NAMES)
    assert sys.input_labels == ["u"]


def test_linear_plant_with_paper_gains_has_the_requested_poles():
    """u = k . x closes the python-control plant at the section 7 exponents.

    The five poles lie within 0.04 of each other, so eigenvalues are ill-conditioned
    (errors ~ eps^(1/5)); the characteristic polynomial is compared instead.
    """
    loop = ct.feedback(linear_plant(PAPER), ct.ss([], [], [], K_SLOW.reshape(1, 5)), sign=1)
    np.testing.assert_allclose(np.poly(loop.A), np.poly(PAPER_SLOW_POLES), rtol=1e-9)


def test_linearized_nonlinear_plant_is_the_linear_plant():
    """control.linearize of (1.6) + (4.1) at rest equals (3.1) + (4.2), phi cyclic.

    linearize uses central differences with python-control's default step; the error
    is O(step^2) times third derivatives, far below 1e-8 of the largest entry.
    """
    nl = nonlinear_plant(PAPER)
    assert nl.state_labels == list(STATE_NAMES) and nl.input_labels == ["u"]
    lin = ct.linearize(nl, np.zeros(6), [0.0])
    A, B = voltage_state_space(PAPER)
    scale_A, scale_B = np.abs(A).max(), np.abs(B).max()
    np.testing.assert_allclose(lin.A[np.ix_(REDUCED, REDUCED)], A, rtol=0, atol=1e-8 * scale_A)
    np.testing.assert_allclose(lin.B[REDUCED], B, rtol=0, atol=1e-8 * scale_B)
    np.testing.assert_array_equal(lin.A[:, 2], 0.0)  # phi never enters (1.6)
    np.testing.assert_array_equal(lin.A[2], [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(lin.C, np.eye(6))


def test_saturated_feedback_is_law_45():
    law = saturated_feedback(PAPER, K_SLOW)
    assert law.nstates == 0 and law.input_labels == list(REDUCED_STATE_NAMES)
    for x in ([0.001, 0, 0, 0, 0], [1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0]):
        u = law.output(0.0, [], np.array(x))
        np.testing.assert_allclose(u, [np.clip(np.dot(K_SLOW, x), -12, 12)])
    with pytest.raises(ParameterError, match="`gains` must be 5 finite numbers"):
        saturated_feedback(PAPER, [1.0, 2.0])


@pytest.mark.parametrize("x0", STARTS)
def test_closed_loop_response_agrees_with_reference_and_engine(x0):
    """input_output_response of the interconnection = our two simulators of (4.5).

    Tolerances, relative to each state's peak |x_j| over the run:

    * python-control integrates with its default RK45 at rtol 1e-9 against our
      DOP853 reference at rtol 1e-11; over 5 s of a contracting closed loop the
      global error stays within a few hundred times rtol (measured 5e-8 with
      saturation), so 1e-6 separates solver error from any wiring error (O(1));
    * the engine is fixed-step RK4 with dt = 1 ms; it is 4th order where (4.5) is
      smooth and loses order at the saturation kinks (measured 8.5e-7 at 1 ms,
      7e-8 at 0.5 ms), so 5e-6, and halving dt must shrink the error by > 8.
    """
    sys = closed_loop(PAPER, K_SLOW)
    assert sys.ninputs == 0 and sys.output_labels == [*STATE_NAMES, "u"]
    resp = ct.input_output_response(sys, T, X0=x0, solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-12})
    y = np.asarray(resp.outputs).T  # (501, 7)
    ref = simulate_reference(PAPER, x0, gains=K_SLOW, duration=5.0, t_eval=T)
    assert ref.status == 0
    scale = np.abs(ref.states).max(axis=0)
    err_ref = float((np.abs(y[:, :6] - ref.states).max(axis=0) / scale).max())
    assert err_ref < 1e-6, err_ref
    # u = clip(k . x): its error is at most sum_j |k_j| |err_j| (measured 4e-8 V)
    np.testing.assert_allclose(np.asarray(y[:, 6]), ref.u, rtol=0, atol=1e-6)

    errs = []
    for dt in (1e-3, 5e-4):
        b = simulate(
            PAPER,
            x0,
            gains=K_SLOW,
            duration=5.0,
            sampling=Sampling(dt=dt),
            save_every=round(0.01 / dt),
        )
        assert b.outcome_names == ["timeout"]
        rk4 = b.records[0, :, 1:7]
        errs.append(float((np.abs(rk4 - ref.states).max(axis=0) / scale).max()))
        assert float((np.abs(rk4 - y[:, :6]).max(axis=0) / scale).max()) < 5e-6
    # discretization error, not a different model: it shrinks with dt (unless it is
    # already at the level of the reference's own error)
    assert errs[0] < 1e-8 or errs[0] / errs[1] > 8.0, errs
