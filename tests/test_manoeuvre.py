"""The motions of section 1 as closed-loop commands: references, limits, tracking."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist import manoeuvre as mv
from equilibrist.analysis.stationary import (
    alpha_const_beta_ddot,
    beta_increment_approx,
    beta_increment_nonlinear,
    computed_torque,
)
from equilibrist.cli import main
from equilibrist.errors import ParameterError
from equilibrist.registry import design_gains
from equilibrist.sim import Sampling, StateFeedback

P = RobotParams()
S200 = Sampling(rate=200.0, delay=1)


@pytest.fixture(scope="module")
def transfer():
    return mv.transfer_reference(P, alpha0=0.02, omega=6.5)


def _track(ref, sampling=S200, name="dlqr"):
    k = design_gains(name, P, rate=sampling.rate)
    ctl = StateFeedback(k, reference=ref, lead=sampling.delay / sampling.rate)
    return mv.run(ref, ctl, sampling=sampling)


def test_reference_is_a_solution_of_the_full_model(transfer):
    # RK4 with the closed computed torque against solve_ivp DOP853 (rtol 1e-10) of the
    # same manoeuvre, analysis.stationary: the increments agree to 1e-6
    # RK4 at 1 ms against DOP853: local error ~(omega h)^5, grown by the unstable beta
    # mode over the 0.48 s: 1.2e-6 relative, measured
    nonlinear = beta_increment_nonlinear(P, 0.02, 6.5)
    assert transfer.summary["beta_increment"] == pytest.approx(nonlinear, rel=3e-6)
    # (1.11) is right to O(alpha0^2) (0.3 alpha0^2 relative: 1.2e-4 here)
    assert transfer.summary["beta_increment_1_11"] == pytest.approx(nonlinear, rel=3e-4)
    assert transfer.state[-1, 0] == pytest.approx(-0.02, abs=1e-7)
    # the feed-forward is the voltage that makes the model do it: u = (Q + c2 phi') / c1
    j = 200
    *_, u = computed_torque(P, transfer.state[j], -(6.5**2) * transfer.state[j, 0])
    assert transfer.u[j] == pytest.approx(u, rel=1e-6, abs=1e-9)
    # and the integrated accelerations are those of (1.6) under that voltage: the
    # model's own right-hand side against central differences of the recorded rates
    # (error (omega h)^2 / 6 ~ 7e-6 of the acceleration scale)
    from equilibrist.model import dynamics

    h = mv.REFERENCE_DT
    x = transfer.state
    for j in (50, 200, 400):
        acc = dynamics.rhs(P, x[j], transfer.u[j])[3:]
        diff = (x[j + 1, 3:] - x[j - 1, 3:]) / (2 * h)
        np.testing.assert_allclose(acc, diff, rtol=1e-4, atol=1e-4 * np.abs(acc).max())


def test_closed_loop_transfer_within_12_v_at_200_hz_with_a_delay(transfer):
    res = _track(transfer)
    f = res.figures
    # the target of issue 15: within 12 V, beta increment within 5 % of the full model
    assert f["peak_u_motion"] <= P.u0
    nonlinear = beta_increment_nonlinear(P, 0.02, 6.5)
    assert f["beta_increment"] == pytest.approx(nonlinear, rel=0.05)
    assert f["beta_increment"] == pytest.approx(nonlinear, rel=0.01)  # measured 0.4 %
    assert f["tracking_error"] < 1e-3 and f["outcome"] == "converged"


def test_tilt_holds_alpha_and_beta_accelerates_as_section_1_says():
    ref = mv.tilt_reference(P, alpha=0.002, hold=0.6)
    assert ref.summary["beta_ddot_section_1"] == pytest.approx(alpha_const_beta_ddot(P, 0.002))
    # the reference itself: alpha is held, beta'' is the constant of section 1, item 1
    a, b = ref.phases["hold"]
    sel = (ref.t > a + 0.1) & (ref.t < b - 0.1)
    # alpha held to 0.1 % (the PD of the computed torque absorbs the RK4 error at the
    # ends of the ramps, where the third derivative of alpha jumps)
    assert np.max(np.abs(ref.state[sel, 0] - 0.002)) < 2e-6
    bdd = np.gradient(ref.state[sel, 4], ref.t[sel])
    np.testing.assert_allclose(bdd, ref.summary["beta_ddot_section_1"], rtol=1e-4)
    f = _track(ref).figures
    assert f["beta_ddot_hold"] == pytest.approx(ref.summary["beta_ddot_section_1"], rel=0.02)
    assert f["peak_u_motion"] <= P.u0 and f["outcome"] == "converged"


def test_slide_keeps_beta_dot_with_alpha_zero():
    ref = mv.slide_reference(P, beta_dot=0.05, slide=0.8)
    a, b = ref.phases["slide"]
    sel = (ref.t > a) & (ref.t < b)
    assert np.max(np.abs(ref.state[sel, 0])) < 1e-9  # alpha = 0 (case 2)
    assert np.ptp(ref.state[sel, 4]) < 1e-6 and ref.state[sel, 4].mean() == pytest.approx(
        0.05, rel=2e-3
    )
    # case 2: phi'' = -g c beta / (R a_alphaphi) along the slide
    pdd = np.gradient(ref.state[sel, 5], ref.t[sel])[5:-5]
    want = -P.g * P.c * ref.state[sel, 1][5:-5] / (P.R * P.a_alphaphi)
    np.testing.assert_allclose(pdd, want, rtol=1e-3, atol=1e-4)
    f = _track(ref).figures
    assert f["beta_dot_slide"] == pytest.approx(0.05, rel=0.02)


def test_a_position_can_be_reached_and_held_but_not_kept():
    ref = mv.move_reference(P, to=0.005, hold=0.1, pulse=0.45)
    assert mv.feasibility(P, ref).ok
    f = _track(ref).figures
    assert f["held_position"] == pytest.approx(0.005, rel=0.02)
    # the only equilibrium is beta = 0: holding alpha = 0 at beta* makes the flywheel
    # accelerate at -g c beta* / (R a_alphaphi), so the voltage grows linearly
    beta = 0.005 / (2 * P.R)
    x = np.array([0.0, beta, 0.0, 0.0, 0.0, 0.0])
    bdd, pdd, _, _ = computed_torque(P, x, 0.0)
    assert bdd == 0.0 and pdd == pytest.approx(-P.g * P.c * beta / (P.R * P.a_alphaphi))
    T = mv.hold_time(P, beta)
    u_end = (P.a_phiphi * pdd + P.c2 * pdd * T) / P.c1
    assert abs(u_end) == pytest.approx(mv.VOLTAGE_SHARE * P.u0, rel=1e-12)
    assert mv.hold_time(P, 0.0) == math.inf
    # and the farthest the robot can be brought back from is 2 R times the beta limit
    assert mv.largest_move(P) == pytest.approx(2 * P.R * 0.4285982, rel=1e-6)


def test_limits_name_the_binding_one_and_the_proposal_fits(capsys, tmp_path):
    assert main(["manoeuvre", "transfer", "--omega", "12", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "more than 85% of u0 = 12 V" in err
    lo, hi = (float(v) for v in err.split("omega in [")[1].split("]")[0].split(","))
    assert 5.5 < lo < 6.5 < hi < 9.0
    for w in (lo, hi):
        assert mv.feasibility(P, mv.transfer_reference(P, alpha0=0.02, omega=w)).ok
    for w in (0.95 * lo, 1.05 * hi):
        assert not mv.feasibility(P, mv.transfer_reference(P, alpha0=0.02, omega=w)).ok
    assert not tmp_path.exists() or list(tmp_path.iterdir()) == []
    assert main(["manoeuvre", "move", "--to", "0.5", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no position but 0 can be kept" in err and "the board would allow 1000 mm" in err


def test_the_command_writes_the_run_and_the_reference(tmp_path, capsys):
    out = tmp_path / "o"
    argv = ["manoeuvre", "transfer", "--measurement", "camera", "--noise", "1e-4", "--no-plot"]
    assert main([*argv, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "beta_increment:" in text and f"wrote {out / 'manoeuvre.json'}" in text
    data = json.loads((out / "manoeuvre.json").read_text())
    assert data["kind"] == "transfer" and data["closed_loop"]["peak_u_motion"] <= 12.0
    # with the camera the observer tracks it (measured 1 % off the full model's increment)
    nonlinear = beta_increment_nonlinear(P, 0.02, 6.5)
    assert data["closed_loop"]["beta_increment"] == pytest.approx(nonlinear, rel=0.05)
    assert data["closed_loop"]["tracking_error"] < 1e-3
    ref = np.loadtxt(out / "reference.csv", delimiter=",", skiprows=1)
    assert ref.shape[1] == 8 and ref[0, 1] == 0.02


def test_11_is_the_linear_increment():
    assert beta_increment_approx(P, 0.02, 6.5) == pytest.approx(
        mv.transfer_reference(P, alpha0=0.02, omega=6.5).summary["beta_increment_1_11"]
    )


def test_a_target_beyond_the_tilts_is_refused_not_run_as_nothing():
    # 5 m needs a 4.6 rad pulse: before, the one correction on the full model scaled it
    # to a 14 um motion that "converged" at t = 0; now refused with the tilt it needs
    with pytest.raises(ParameterError, match=r"`to` = 5.0 m .* needs alpha = 4.62 rad"):
        mv.move_reference(P, to=5.0)
    with pytest.raises(ParameterError, match=r"`beta_dot` = 100.0 rad/s .* alpha = 16.6 rad"):
        mv.slide_reference(P, beta_dot=100.0, slide=0.8)
    # 0.5 m: one correction leaves it 2 % short; more corrections reach it within 1 %,
    # and the feasibility check then says why it cannot be flown (the voltage)
    ref = mv.move_reference(P, to=0.5)
    i = round((2 * 0.6 + 0.6) / mv.REFERENCE_DT)
    assert 2 * P.R * ref.state[i, 1] == pytest.approx(0.5, rel=mv.REACH_TOLERANCE)
    assert any("feed-forward" in p for p in mv.feasibility(P, ref).problems)


def test_hold_zero_goes_straight_back_and_a_negative_hold_is_refused():
    assert mv.move_reference(P, to=0.005, hold=0).summary["hold"] == 0.0
    for bad in (-1.0, math.nan):
        with pytest.raises(ParameterError, match=r"`hold` must be >= 0 s"):
            mv.move_reference(P, to=0.005, hold=bad)


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["move", "--to", "5"], "`to` = 5.0 m cannot be reached"),
        (["move", "--hold", "-1"], "argument --hold: expected a finite number >= 0"),
        (["slide", "--beta-dot", "100"], "`beta_dot` = 100.0 rad/s cannot be reached"),
        (["transfer", "--omega", "-1"], "argument --omega: expected a finite number > 0"),
        (["tilt", "--alpha", "1"], "argument --alpha: expected a tilt"),
    ],
)
def test_the_command_refuses_what_cannot_be_flown(argv, fragment, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["manoeuvre", *argv, "--no-plot", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert not out.exists()


def test_the_linear_move_reference_agrees_with_the_full_model():
    # the quick refusal of `manoeuvre move` and its farthest-move proposal rest on it
    for to, hold in ((0.005, 0.3), (-0.02, 0.1)):
        lin = mv.linear_move_reference(P, to=to, hold=hold, pulse=0.55)
        full = mv.move_reference(P, to=to, hold=hold, pulse=0.55)
        assert lin.t.shape == full.t.shape
        a, b = mv.feasibility(P, lin), mv.feasibility(P, full)
        # measured: 6e-5 (5 mm) and 1e-3 (20 mm) on the voltage and speed, 2.4e-3 on the
        # null-controllable value; the tilts of a move are small
        assert a.u_peak == pytest.approx(b.u_peak, rel=2e-3)
        assert a.phi_dot_peak == pytest.approx(b.phi_dot_peak, rel=2e-3)
        assert a.recoverable == pytest.approx(b.recoverable, rel=4e-3)
        # it reaches the asked position at the end of the go phase (coast = pulse)
        i = round(3 * 0.55 / mv.REFERENCE_DT)
        assert 2 * P.R * lin.state[i, 1] == pytest.approx(to, rel=1e-12)
    # and every load is proportional to the move
    one, two = (
        mv.feasibility(P, mv.linear_move_reference(P, to=d, hold=0.3, pulse=0.55))
        for d in (0.001, 0.002)
    )
    assert two.u_peak == pytest.approx(2 * one.u_peak, rel=1e-12)
    assert two.recoverable == pytest.approx(2 * one.recoverable, rel=1e-12)


def test_a_far_move_is_refused_on_the_linear_model_with_a_move_that_fits(capsys, tmp_path):
    out = tmp_path / "o"
    assert main(["manoeuvre", "move", "--to", "0.02", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "`move` does not fit: on the linear model (3.1)" in err
    assert "needs 39.8 V of feed-forward" in err and "no position but 0 can be kept" in err
    # the proposal is for the move asked: its pulses and its hold (default 0.3 s)
    d = float(err.split("with 0.55 s pulses and a 0.3 s hold is ")[1].split(" mm")[0]) * 1e-3
    # the proposal fits on the full model, and a move 3 % farther does not
    assert mv.feasibility(P, mv.move_reference(P, to=d, hold=0.3, pulse=0.55)).ok
    assert not mv.feasibility(P, mv.move_reference(P, to=1.03 * d, hold=0.3, pulse=0.55)).ok
    assert not out.exists()
