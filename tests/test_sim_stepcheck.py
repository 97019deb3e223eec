"""Coarse RK4 steps are refused or warned about, with the number."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from equilibrist.errors import CoarseStepWarning, ParameterError
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains
from equilibrist.sim import Outcome, Sampling, Stepper, simulate
from equilibrist.sim.core import compiled_rhs
from equilibrist.sim.stepcheck import (
    POLE_ERROR_LIMIT,
    rk4_pole_error,
    rk4_stable,
    step_report,
)

from .conftest import run_cli

PAPER = RobotParams()
#: Issue 10's first example: at dt <= 1e-3 the board hits the floor at 2.594 s.
FAST_X0 = [-0.001897959184, -0.02510204082, 0.0, 0.0, 0.0, 0.0]


def test_pole_error_of_rk4():
    """|log R(z) / z - 1|: z^4/120 for small z, R(-1) = 0.375, R(-2) = 1/3."""
    assert rk4_pole_error(-0.01) == pytest.approx(0.01**4 / 120, rel=0.02)
    assert rk4_pole_error(-1.0) == pytest.approx(abs(math.log(0.375) / -1.0 - 1.0), rel=1e-12)
    assert rk4_pole_error(-2.0) == pytest.approx(abs(math.log(1 / 3) / -2.0 - 1.0), rel=1e-12)
    assert rk4_pole_error(0.0) == 0.0


def test_rk4_stability_limit_on_the_real_axis():
    """RK4's stability interval on the negative real axis ends at -2.7853."""
    assert rk4_stable(-2.78)
    assert not rk4_stable(-2.79)
    assert rk4_stable(2.0j)  # RK4 damps undamped poles a little below |z| = 2.83
    assert not rk4_stable(2.9j)
    assert rk4_stable(3.0)  # a growing pole is not made "unstable" by the step


def test_poles_are_those_of_the_compiled_core():
    """The checked poles (model.linear) equal the eigenvalues of a central-difference
    Jacobian of the compiled core's (1.6) + (4.1) at the upright state."""
    k = design_gains("lqr", PAPER)
    eps = 1e-6
    cols = []
    for j in (0, 1, 3, 4, 5):
        dx = np.zeros(6)
        dx[j] = eps
        up = compiled_rhs(PAPER, dx, k @ dx[[0, 1, 3, 4, 5]])[0]
        down = compiled_rhs(PAPER, -dx, -k @ dx[[0, 1, 3, 4, 5]])[0]
        cols.append((up - down)[[0, 1, 3, 4, 5]] / (2 * eps))
    numeric = np.sort_complex(np.linalg.eigvals(np.array(cols).T))
    report = step_report(PAPER, k, dt=1e-3, law=True)
    assert report.loop == "unsaturated"
    assert report.pole == pytest.approx(numeric[0], rel=1e-6)  # the fastest, -28.05 1/s


def test_issue_10_simulate_example_is_warned_with_the_number():
    """paper-fast at dt = 0.1: RK4 says converged; the step is warned about."""
    k = design_gains("paper-fast", PAPER)
    with pytest.warns(CoarseStepWarning) as caught:
        coarse = simulate(PAPER, FAST_X0, gains=k, duration=30.0, sampling=Sampling(dt=0.1))
    message = str(caught[0].message)
    assert "`dt` = 0.1 s" in message
    assert "-19.35 1/s" in message and "40%" in message and "dt` <= 0.045 s" in message
    fine = simulate(PAPER, FAST_X0, gains=k, duration=30.0)
    assert coarse.outcome[0] == Outcome.CONVERGED  # the false outcome the warning is about
    assert fine.outcome[0] == Outcome.FLOOR
    assert fine.t_event[0] == pytest.approx(2.594, abs=1e-9)


def test_issue_10_region_example_is_refused():
    """lqr at dt = 0.1: its -28.05 1/s pole gives |z| = 2.81, beyond RK4's stability."""
    with pytest.raises(ParameterError, match=r"`dt` = 0\.1 s .* unstable") as err:
        simulate(PAPER, np.zeros(6), gains=design_gains("lqr", PAPER), duration=1.0,
                 sampling=Sampling(dt=0.1))  # fmt: skip
    assert err.value.field == "dt"
    assert "2.81" in str(err.value) and "`dt` <= 0.031 s" in str(err.value)


def test_defaults_and_fine_steps_are_silent():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in ("paper-slow", "paper-fast", "lqr", "saturation-aware"):
            simulate(PAPER, FAST_X0, gains=design_gains(name, PAPER), duration=0.1)
        simulate(PAPER, FAST_X0, gains=design_gains("lqr", PAPER), duration=0.2,
                 sampling=Sampling(dt=0.01))  # fmt: skip
        simulate(PAPER, FAST_X0, gains=design_gains("lqr", PAPER), duration=1.0,
                 sampling=Sampling(dt=0.1, method="tsit5"))  # fmt: skip
        Stepper(PAPER, period=0.004, substeps=4)


def test_sampled_control_checks_the_open_loop_only():
    """With the voltage held within each step only A_u matters: lqr at 10 Hz, dt 0.1
    is warned (open-loop pole -19.35 1/s, 40 % off), not refused."""
    k = design_gains("lqr", PAPER)
    assert step_report(PAPER, k, dt=0.1, law=False).loop == "held voltage"
    with pytest.warns(CoarseStepWarning, match="held voltage pole -19.35"):
        simulate(PAPER, np.zeros(6), gains=k, duration=1.0, sampling=Sampling(dt=0.1, rate=10.0))


def test_stepper_with_a_coarse_substep_is_warned():
    with pytest.warns(CoarseStepWarning, match="`period / substeps` = 0.1 s"):
        Stepper(PAPER, period=0.1, substeps=1)


def test_threshold_is_one_percent():
    assert POLE_ERROR_LIMIT == 0.01
    r = step_report(PAPER, design_gains("paper-slow", PAPER), dt=0.045, law=True)
    assert r.error <= POLE_ERROR_LIMIT < step_report(PAPER, None, dt=0.046, law=False).error


# ---------------------------------------------------------------- the commands


def test_cli_simulate_example_warns_in_one_line(capsys, tmp_path):
    argv = (
        "simulate", "--controller", "paper-fast", "--alpha0=-0.001897959184",
        "--beta0=-0.02510204082", "--duration", "30", "--dt", "0.1", "--no-plot",
        "--out", str(tmp_path / "o"),
    )  # fmt: skip
    # 40 % off is refused (issue 22 item 6: the run claims `converged`, the true run
    # hits the floor at 2.59 s) ...
    code, _out, err = run_cli(capsys, *argv)
    assert code == 2 and "40% off (more than 10%)" in err and "--force-step" in err
    assert not (tmp_path / "o").exists()
    # ... unless the user insists; then the warning is in the results file too
    code, _out, err = run_cli(capsys, *argv, "--force-step")
    assert code == 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("equilibrist: warning: `--dt` = 0.1 s")
    assert "40%" in lines[0] and "`--method` = tsit5" in lines[0]
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["warnings"] == [lines[0].removeprefix("equilibrist: warning: ")]


def test_cli_region_example_is_refused(capsys, tmp_path):
    code, _out, err = run_cli(
        capsys, "region", "slice", "--controller", "lqr", "--x", "alpha:-0.04:0.04:60",
        "--y", "beta:-0.5:0.5:60", "--duration", "20", "--rate", "0", "--dt", "0.1",
        "--no-progress", "--out", str(tmp_path / "r"),
    )  # fmt: skip
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("equilibrist: error: `--dt` = 0.1 s")
    assert not (tmp_path / "r").exists()


def test_cli_tsit5_needs_no_fine_dt(capsys, tmp_path):
    """The same example with error-controlled steps: silent and right (floor)."""
    code, out, err = run_cli(
        capsys, "simulate", "--controller", "paper-fast", "--alpha0=-0.001897959184",
        "--beta0=-0.02510204082", "--duration", "30", "--dt", "0.1", "--method", "tsit5",
        "--no-plot", "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert code == 0 and err == ""
    assert out.startswith("outcome: floor at t = 2.59")


def test_cli_bad_tolerance_is_one_line(capsys, tmp_path):
    code, _out, err = run_cli(capsys, "simulate", "--method", "tsit5", "--rtol", "0.5",
                          "--no-plot", "--out", str(tmp_path / "o"))  # fmt: skip
    assert code == 2 and err.startswith("equilibrist: error: `--rtol` must be in")
