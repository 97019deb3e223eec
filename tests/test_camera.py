"""Section 6: camera model (6.1)-(6.4), calibration, error model and (6.5)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from equilibrist.analysis.camera import (
    MAX_MISALIGNMENT,
    CameraSetup,
    MeasurementErrors,
    alpha_from_image,
    alpha_from_slope,
    alpha_from_slope_first_order,
    beta_from_x_o,
    beta_small_alpha_paper,
    bias_flywheel_speed,
    bias_flywheel_speed_paper,
    bias_voltage,
    bias_voltage_paper,
    calibrate,
    estimate_angles,
    flywheel_scale_error_margin,
    image_points,
    image_points_exact,
    image_points_printed,
    image_slope,
    marker_points,
    max_bias_voltage,
    misalignment_matrix,
    rotation_matrix_exact,
    slope_exact,
    slope_first_order,
    slope_first_order_paper,
    steady_state_linear,
    steady_state_voltage,
    x_o_combination,
)
from equilibrist.design.paper import paper_fast_gains, paper_slow_gains
from equilibrist.errors import ParameterError
from equilibrist.model.kinematics import points
from equilibrist.model.linear import closed_loop_matrix, drive_relation, voltage_state_space
from equilibrist.params import RobotParams

P = RobotParams()
#: markers at the centre of mass C (z' = a) and at the flywheel B (z' = l) of section 7
CAM0 = CameraSetup(z1=P.a, z2=P.l, h=3.0, k=400.0)
CAM = dataclasses.replace(CAM0, delta1=0.012, delta2=0.02, delta3=-0.015)

GAINS = {"slow": paper_slow_gains(P), "fast": paper_fast_gains(P)}

# grid incl. |alpha| up to 1 rad
ALPHA = np.linspace(-1.0, 1.0, 21)[:, None]
BETA = np.linspace(-0.5, 0.5, 11)[None, :]


def _with_deltas(scale: float) -> CameraSetup:
    return dataclasses.replace(
        CAM0, delta1=0.012 * scale, delta2=0.02 * scale, delta3=-0.015 * scale
    )


# ---------------------------------------------------------------- CameraSetup
@pytest.mark.parametrize(
    ("kwargs", "field", "text"),
    [
        ({"z1": 0.0}, "z1", "`z1` must be > 0"),
        ({"z1": -0.1}, "z1", "`z1` must be > 0"),
        ({"z2": 0.55}, "z2", "`z2` must be > `z1`"),
        ({"z2": 0.3}, "z2", "`z2` must be > `z1`"),
        ({"h": 0.0}, "h", "`h` must be > 0"),
        ({"k": -1.0}, "k", "`k` must be > 0"),
        ({"delta2": 0.6}, "delta2", "`delta2` must be a small rotation"),
        ({"delta3": -0.6}, "delta3", "`delta3` must be a small rotation"),
        ({"h": float("nan")}, "h", "`h` must be finite"),
        ({"delta1": float("inf")}, "delta1", "`delta1` must be finite"),
        ({"k": "1"}, "k", "`k` must be a real number"),
        ({"z1": True}, "z1", "`z1` must be a real number"),
    ],
)
def test_camera_setup_validation(kwargs, field, text):
    base = {"z1": 0.55, "z2": 1.0, "h": 3.0}
    with pytest.raises(ParameterError, match=text) as info:
        CameraSetup(**{**base, **kwargs})
    assert info.value.field == field
    assert isinstance(info.value, ValueError)
    # the message names the value
    assert repr(kwargs[field]) in str(info.value) or str(kwargs[field]) in str(info.value)


def test_camera_setup_accepts_limits_and_stores_floats():
    c = CameraSetup(z1=1, z2=2, h=5, k=1, delta2=MAX_MISALIGNMENT)
    assert all(isinstance(getattr(c, f.name), float) for f in dataclasses.fields(c))
    assert c.aligned().delta2 == 0.0
    np.testing.assert_array_equal(CAM.deltas, [0.012, 0.02, -0.015])


# ---------------------------------------------------------------- (6.1), (6.2)
def test_marker_points_are_points_of_the_rod():
    # markers at z' = a and z' = l are the points C and B of (1.1)
    pts = marker_points(P, CAM0, ALPHA, BETA)
    assert pts.shape == (21, 11, 2, 3)
    ref = points(P, ALPHA, BETA)
    np.testing.assert_allclose(pts[..., 0, [0, 2]], ref["C"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(pts[..., 1, [0, 2]], ref["B"], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(pts[..., 1], -CAM0.h)


def test_omega_is_first_order_rotation():
    om = misalignment_matrix(CAM)
    skew = om - np.eye(3)
    np.testing.assert_array_equal(skew, -skew.T)
    # Omega v = v + delta x v: it is the first-order rotation by the vector delta
    v = np.array([0.3, -3.0, 1.1])
    np.testing.assert_allclose(om @ v, v + np.cross(CAM.deltas, v), rtol=0, atol=1e-15)
    # the true rotation differs by O(delta^2): halving delta quarters the difference
    e = [
        np.abs(rotation_matrix_exact(_with_deltas(s)) - misalignment_matrix(_with_deltas(s))).max()
        for s in (1.0, 0.5)
    ]
    assert e[0] / e[1] == pytest.approx(4.0, rel=1e-3), e


def test_image_points_equal_printed_formulas():
    im = image_points(P, CAM, ALPHA, BETA)
    assert im.shape == (21, 11, 2, 2)
    # same expression evaluated in two ways: rounding only (k ~ 400, coordinates ~ 1)
    np.testing.assert_allclose(im, image_points_printed(P, CAM, ALPHA, BETA), rtol=0, atol=1e-12)


def test_exact_images_differ_by_second_order():
    errs = []
    for s in (1.0, 0.5, 0.25):
        c = _with_deltas(s)
        errs.append(
            np.abs(image_points_exact(P, c, ALPHA, BETA) - image_points(P, c, ALPHA, BETA)).max()
        )
    r = errs[0] / errs[1], errs[1] / errs[2]
    assert r == pytest.approx((4.0, 4.0), rel=0.02), (errs, r)
    # with zero deltas the two models coincide
    np.testing.assert_array_equal(
        image_points_exact(P, CAM0, ALPHA, BETA), image_points(P, CAM0, ALPHA, BETA)
    )


# ---------------------------------------------------------------- zero misalignment
@pytest.mark.parametrize("model", [image_points, image_points_exact])
def test_aligned_camera_recovers_angles_exactly(model):
    a, b = np.broadcast_arrays(ALPHA, BETA)
    im = model(P, CAM0, a, b)
    a_hat, b_hat = estimate_angles(P, CAM0, im)
    # beta is recovered through x_o / R with R = 0.05 and k = 400: rounding ~ 1e-14
    np.testing.assert_allclose(a_hat, a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b_hat, b, rtol=0, atol=1e-12)
    # the two routes for alpha of (6.3) agree
    np.testing.assert_allclose(alpha_from_slope(image_slope(im)), a, rtol=0, atol=1e-12)
    # (6.4) with zero deltas is x_o; (1.1) inverted gives beta
    x_o = points(P, a, b)["O_prime"][..., 0]
    np.testing.assert_allclose(x_o_combination(CAM0, im), x_o, rtol=0, atol=1e-13)
    np.testing.assert_allclose(beta_from_x_o(P, x_o, a), b, rtol=0, atol=1e-12)


def test_alpha_from_image_beyond_quarter_turn():
    a = np.array([-2.5, -1.8, 1.7, 3.0])
    im = image_points(P, CAM, a, 0.1)
    np.testing.assert_allclose(alpha_from_image(im, CAM.delta2), a, rtol=0, atol=1e-12)


# ---------------------------------------------------------------- (6.3)
def test_slope_is_exact_middle_of_63_for_any_d1_d3():
    im = image_points(P, CAM, ALPHA, BETA)
    s = slope_exact(ALPHA, CAM.delta2)
    np.testing.assert_allclose(
        image_slope(im), np.broadcast_to(s, (21, 11)), rtol=1e-12, atol=1e-14
    )
    # closed form: tan(arctan d2 - alpha)
    np.testing.assert_allclose(s, np.tan(np.arctan(CAM.delta2) - ALPHA), rtol=1e-13, atol=1e-15)


ALPHA_NZ = np.array([-0.9, -0.5, -0.2, 0.3, 0.7, 1.0])


def test_first_order_slope_error_is_second_order():
    d = np.array([0.02, 0.01, 0.005])
    err = np.abs(slope_first_order(ALPHA_NZ, d[:, None]) - slope_exact(ALPHA_NZ, d[:, None]))
    ratio = err[:-1] / err[1:]
    np.testing.assert_allclose(ratio, 4.0, rtol=0.05, err_msg=f"errors {err}")


def test_printed_first_order_slope_is_wrong():
    """(6.3) prints -tan a + d2 (1 - tan a); the expansion gives d2 (1 + tan^2 a)."""
    # small d2 so that the first-order term dominates even where tan a + tan^2 a is
    # small (alpha = -0.9: 0.33); it vanishes at alpha = 0 and alpha = -pi/4 only
    d = np.array([4e-3, 2e-3, 1e-3])
    err = slope_first_order_paper(ALPHA_NZ, d[:, None]) - slope_exact(ALPHA_NZ, d[:, None])
    ratio = np.abs(err[:-1] / err[1:])
    # first order: halving delta only halves the error
    np.testing.assert_allclose(ratio, 2.0, rtol=0.05, err_msg=f"errors {err}")
    # its first-order coefficient is -(tan a + tan^2 a) (second-order rest: ~ d2 tan^3)
    t = np.tan(ALPHA_NZ)
    np.testing.assert_allclose(err[-1] / d[-1], -(t + t**2), rtol=0.03)
    # ... e.g. at alpha = 0.3: printed 1 - tan a = 0.6907, correct 1 + tan^2 a = 1.0957
    a = 0.3
    dd = 1e-6
    deriv = (slope_exact(a, dd) - slope_exact(a, -dd)) / (2 * dd)
    assert deriv == pytest.approx(1 + np.tan(a) ** 2, rel=1e-8)
    assert abs(deriv - (1 - np.tan(a))) > 0.4, (deriv, 1 - np.tan(a))
    # both agree at alpha = 0
    assert slope_first_order_paper(0.0, 0.01) == slope_first_order(0.0, 0.01)


def test_alpha_estimates_from_slope():
    d = np.array([2e-3, 1e-3])[:, None]
    s = slope_exact(ALPHA_NZ, d)
    # exact inversion
    np.testing.assert_allclose(
        alpha_from_slope(s, d), np.broadcast_to(ALPHA_NZ, s.shape), atol=1e-13
    )
    # a camera assumed aligned reads alpha - arctan(d2) exactly: a pure constant error
    np.testing.assert_allclose(alpha_from_slope(s) - ALPHA_NZ, -np.arctan(d) + 0 * s, atol=1e-13)
    # first-order inversion: error O(d^2) (correct) versus O(d) (printed relation)
    e_ok = np.abs(alpha_from_slope_first_order(s, d) - ALPHA_NZ)
    e_pa = np.abs(alpha_from_slope_first_order(s, d, paper=True) - ALPHA_NZ)
    np.testing.assert_allclose(e_ok[0] / e_ok[1], 4.0, rtol=0.1, err_msg=f"{e_ok}")
    np.testing.assert_allclose(e_pa[0] / e_pa[1], 2.0, rtol=0.1, err_msg=f"{e_pa}")
    assert np.all(e_pa[1] > 20 * e_ok[1]), (e_pa, e_ok)


# ---------------------------------------------------------------- (6.4)
def test_64_combination_is_exact_for_omega_images():
    im = image_points(P, CAM, ALPHA, BETA)
    o = points(P, ALPHA, BETA)["O_prime"]
    expected = o[..., 0] + CAM.delta3 * CAM.h + CAM.delta2 * o[..., 1]
    np.testing.assert_allclose(x_o_combination(CAM, im), expected, rtol=0, atol=1e-13)


def test_paper_small_alpha_formula_is_second_order():
    """beta + d3 h/2R + d2 (1 + beta alpha/2) = alpha + X/2R holds up to -(beta + d2) a^2/4."""
    beta = 0.2
    # next term of the expansion: + alpha^3 / 12, i.e. 1.5 % of the leading one at 0.01
    a = np.array([0.01, 0.005, 0.0025, 0.00125])
    X = x_o_combination(CAM, image_points(P, CAM, a, beta))
    err = beta_small_alpha_paper(P, CAM, X, a) - beta
    np.testing.assert_allclose(err[:-1] / err[1:], 4.0, rtol=0.03, err_msg=f"{err}")
    # leading coefficient from the expansion: -(beta + d2)/4
    np.testing.assert_allclose(err / a**2, -(beta + CAM.delta2) / 4, rtol=0.03)
    # and it is exact at alpha = 0
    X0 = x_o_combination(CAM, image_points(P, CAM, 0.0, beta))
    assert beta_small_alpha_paper(P, CAM, X0, 0.0) == pytest.approx(beta, abs=1e-12)


def test_misaligned_camera_biases_at_equilibrium():
    """Uncalibrated: alpha off by -arctan d2; beta off by d3 h/(2R) + O(delta^3).

    The d2 parts of (6.4) (d2 z_o / 2R = d2) and of the alpha error (-d2) cancel in beta
    at alpha = beta = 0, so only the h/R term of the paper's discussion remains; the rest
    is d3 h/(2R) d2^2/4 + O(d2^3), third order.
    """
    res = []
    for s in (1.0, 0.5):
        c = _with_deltas(s)
        a_hat, b_hat = estimate_angles(P, c.aligned(), image_points(P, c, 0.0, 0.0))
        assert a_hat == pytest.approx(-np.arctan(c.delta2), abs=1e-13)
        first = c.delta3 * c.h / (2 * P.R)
        res.append(b_hat - first)
        assert abs(b_hat - first) < 0.05 * abs(c.delta2), (b_hat, first, c.delta2)
    assert res[0] / res[1] == pytest.approx(8.0, rel=0.02), res


# ---------------------------------------------------------------- calibration
POSES = (np.array([0.0, 0.3, -0.4]), np.array([0.0, 0.1, -0.2]))


@pytest.mark.parametrize("poses", [(0.0, 0.0), POSES])
def test_calibration_with_omega_images_is_exact(poses):
    im = image_points(P, CAM, *poses)
    cal = calibrate(P, CAM0, *poses, im)
    np.testing.assert_allclose(cal.deltas, CAM.deltas, rtol=0, atol=1e-13)
    assert (cal.z1, cal.z2, cal.h, cal.k) == (CAM.z1, CAM.z2, CAM.h, CAM.k)
    # estimates over the grid: biased before, unbiased after
    a, b = np.broadcast_arrays(ALPHA, BETA)
    grid = image_points(P, CAM, a, b)
    a0, b0 = estimate_angles(P, CAM0, grid)
    a1, b1 = estimate_angles(P, cal, grid)
    assert np.abs(a0 - a).min() > 0.019 and np.abs(b0 - b).max() > 0.4, "bias before"
    np.testing.assert_allclose(a1, a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b1, b, rtol=0, atol=1e-11)


def test_calibration_with_true_rotation_leaves_second_order_residual():
    a, b = np.broadcast_arrays(ALPHA, BETA)
    before, after = [], []
    for s in (1.0, 0.5, 0.25):
        c = _with_deltas(s)
        cal = calibrate(P, CAM0, *POSES, image_points_exact(P, c, *POSES))
        grid = image_points_exact(P, c, a, b)
        a0, b0 = estimate_angles(P, CAM0, grid)
        a1, b1 = estimate_angles(P, cal, grid)
        before.append(max(np.abs(a0 - a).max(), np.abs(b0 - b).max()))
        after.append(max(np.abs(a1 - a).max(), np.abs(b1 - b).max()))
    before, after = np.array(before), np.array(after)
    np.testing.assert_allclose(before[:-1] / before[1:], 2.0, rtol=0.05, err_msg=f"{before}")
    np.testing.assert_allclose(after[:-1] / after[1:], 4.0, rtol=0.1, err_msg=f"{after}")
    assert np.all(after < 0.01 * before), (before, after)


def test_calibration_rejects_empty_and_bad_shapes():
    with pytest.raises(ParameterError, match="at least one pose"):
        calibrate(P, CAM0, np.zeros(0), np.zeros(0), np.zeros((0, 2, 2)))
    with pytest.raises(ParameterError, match=r"shape \(\.\.\., 2, 2\)"):
        image_slope(np.zeros((3, 2)))


# ---------------------------------------------------------------- error model
def test_measurement_errors():
    e = MeasurementErrors(
        d_alpha=1,
        d_beta=2,
        dbar_alpha=3,
        dbar_beta=4,
        dbar_phi=5,
        dp_alpha=0.1,
        dp_beta=0.2,
        dpbar_alpha=0.3,
        dpbar_beta=0.4,
        dpbar_phi=0.5,
    )
    np.testing.assert_array_equal(e.bias, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(e.proportional, [0.1, 0.2, 0.3, 0.4, 0.5])
    x = np.array([[1.0, 1, 1, 1, 1], [0, 0, 0, 0, 0]])
    np.testing.assert_allclose(e.measure(x), [[2.1, 3.2, 4.3, 5.4, 6.5], [1, 2, 3, 4, 5]])
    k = np.arange(1.0, 6.0)
    # V of the measured state = effective gains on x + k . bias
    np.testing.assert_allclose(e.measure(x) @ k, x @ e.effective_gains(k) + bias_voltage(k, e))
    with pytest.raises(ParameterError, match="`dp_beta` must be > -1") as info:
        MeasurementErrors(dp_beta=-1.0)
    assert info.value.field == "dp_beta"
    with pytest.raises(ParameterError, match="`d_alpha` must be finite"):
        MeasurementErrors(d_alpha=float("nan"))
    with pytest.raises(ParameterError, match=r"shape \(\.\.\., 5\)"):
        bias_voltage(k, np.zeros(4))


# ---------------------------------------------------------------- (6.5)
@pytest.mark.parametrize("name", ["slow", "fast"])
def test_corrected_flywheel_speed_is_the_linear_steady_state(name):
    k = GAINS[name]
    biases = 1e-3 * np.eye(5)  # one unit bias per row, batch-first
    x_ss = steady_state_linear(P, k, biases)
    w = bias_flywheel_speed(P, k, biases)
    assert x_ss.shape == (5, 5) and w.shape == (5,)
    nz = np.abs(w) > 1e-12  # k4 = 0 for the fast gains: no dbar_beta effect at all
    # the solve with cond(A_cl) ~ 1e7..1e8 leaves ~1e-13 relative (observed)
    np.testing.assert_allclose(x_ss[nz, 4], w[nz], rtol=1e-9)
    # alpha = beta = alpha' = beta' = 0 at the steady state (up to rounding)
    scale = np.abs(x_ss[:, 4:5]) + 1e-300
    assert np.all(np.abs(x_ss[:, :4]) <= 1e-11 * scale), x_ss
    # the motor voltage holding that speed: c2 phi' / c1 = k . x_ss + du
    np.testing.assert_allclose(
        steady_state_voltage(P, k, biases), x_ss @ k + bias_voltage(k, biases), rtol=1e-9
    )


@pytest.mark.parametrize("name", ["slow", "fast"])
def test_corrected_flywheel_speed_with_proportional_errors(name):
    k = GAINS[name]
    e = MeasurementErrors(
        d_alpha=1e-4,
        d_beta=-2e-4,
        dbar_alpha=3e-4,
        dbar_phi=0.01,
        dp_alpha=0.01,
        dp_beta=-0.02,
        dpbar_alpha=0.005,
        dpbar_phi=1e-4,
    )
    x_ss = steady_state_linear(P, k, e)
    w = bias_flywheel_speed(P, k, e)
    np.testing.assert_allclose(x_ss[4], w, rtol=1e-9)
    assert np.all(np.abs(x_ss[:4]) <= 1e-11 * abs(w))


@pytest.mark.parametrize(("name", "t_end"), [("slow", 60.0), ("fast", 6.0)])
def test_linear_closed_loop_converges_to_biased_steady_state(name, t_end):
    k = GAINS[name]
    e = MeasurementErrors(d_alpha=1e-4, d_beta=-1e-4, dbar_alpha=2e-4, dbar_phi=0.01)
    A_u, B_u = voltage_state_space(P)

    def rhs(_t, x):
        return A_u @ x + B_u[:, 0] * (k @ e.measure(x))

    x0 = np.array([1e-3, -1e-3, 0.0, 0.0, 0.1])
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.success
    x_ss = steady_state_linear(P, k, e)
    # slowest pole -1 (slow) / -12.5 (fast): the transient is below 1e-12 by t_end
    np.testing.assert_allclose(sol.y[:, -1], x_ss, rtol=1e-6, atol=1e-8)
    # ... and the printed (6.5) is not where it goes
    w_paper = bias_flywheel_speed_paper(P, k, e)
    assert abs(sol.y[4, -1] - w_paper) > 0.5 * abs(x_ss[4]), (sol.y[4, -1], w_paper)


@pytest.mark.parametrize(
    ("name", "ratio"),
    # paper / correct for the same du: (c2 - c1 k5)/c2 (from c2 - c1 k5 = -5.244e-4 and
    # -268.91 N m s for the computed section 7 gains)
    [("slow", -6.8999e-4), ("fast", -353.83)],
)
def test_printed_65_disagrees(name, ratio):
    k = GAINS[name]
    c1, c2 = P.c1, P.c2
    # a bias in phi' (paired with k5 in both versions): only the denominator differs
    b_phi = np.array([0, 0, 0, 0, 1e-2])
    paper = bias_flywheel_speed_paper(P, k, b_phi)
    true = bias_flywheel_speed(P, k, b_phi)
    r = paper / true
    assert r == pytest.approx((c2 - c1 * k[4]) / c2, rel=1e-12)
    assert r == pytest.approx(ratio, rel=1e-4), (
        f"{name}: paper phi' = {paper:.6g} rad/s, correct {true:.6g} rad/s, ratio {r:.6g}"
    )
    assert r < 0, "the printed formula has the wrong sign"
    # c2 - c1 k5 = -A kappa_5 < 0 (4.4): the wrong sign holds for every design with
    # a_alphaphi > 0
    A = drive_relation(P)[0]
    kappa5 = (c1 * k[4] - c2) / A
    assert c2 - c1 * k[4] == pytest.approx(-A * kappa5, rel=1e-9)
    assert kappa5 > 0
    # the printed du pairs k2 with dbar_alpha and k3 with d_beta
    b_beta = np.array([0, 1e-3, 0, 0, 0])
    du, du_paper = bias_voltage(k, b_beta), bias_voltage_paper(k, b_beta)
    assert du == pytest.approx(k[1] * 1e-3) and du_paper == pytest.approx(k[2] * 1e-3)
    assert du_paper / du == pytest.approx(k[2] / k[1]), (name, du, du_paper)
    # with everything together the printed formula is off by the product of both
    assert bias_flywheel_speed_paper(P, k, b_beta) / bias_flywheel_speed(P, k, b_beta) == (
        pytest.approx(ratio * k[2] / k[1], rel=1e-4)
    )


def test_slow_gains_tolerate_almost_no_bias():
    """For the slow gains the steady state needs more than u0 already at 1e-3 rad."""
    k = GAINS["slow"]
    e = MeasurementErrors(d_alpha=1e-3)
    w, u = bias_flywheel_speed(P, k, e), steady_state_voltage(P, k, e)
    assert w == pytest.approx(-97.725, rel=1e-4), w  # paper's (6.5): +0.0674 rad/s
    assert bias_flywheel_speed_paper(P, k, e) == pytest.approx(0.067431, rel=1e-4)
    assert abs(u) > P.u0, u
    assert max_bias_voltage(P, k) == pytest.approx(8.2799e-3, rel=1e-4)
    assert max_bias_voltage(P, GAINS["fast"]) == pytest.approx(4245.95, rel=1e-4)
    # exactly at the limit the steady voltage is u0
    du = max_bias_voltage(P, k)
    e_lim = MeasurementErrors(d_alpha=float(du / k[0]))
    assert abs(steady_state_voltage(P, k, e_lim)) == pytest.approx(P.u0, rel=1e-12)


def test_flywheel_scale_error_margin_slow():
    k = GAINS["slow"]
    m = float(flywheel_scale_error_margin(P, k))
    assert m == pytest.approx(-6.8951e-4, rel=1e-4), m

    def max_re(dp):
        gains = MeasurementErrors(dpbar_phi=dp).effective_gains(k)
        return np.linalg.eigvals(closed_loop_matrix(P, gains)).real.max()

    assert max_re(0.0) < 0 and max_re(0.9 * m) < 0
    assert max_re(1.1 * m) > 0
    # exactly at the margin the closed loop is singular (a_5 = 0)
    gains = MeasurementErrors(dpbar_phi=m).effective_gains(k)
    assert np.abs(np.linalg.eigvals(closed_loop_matrix(P, gains))).min() < 1e-9


def test_steady_state_broadcasts_over_gain_sets():
    k = np.stack([GAINS["slow"], GAINS["fast"]])  # (2, 5)
    b = np.array([1e-4, -2e-4, 3e-4, 0.0, 1e-2])  # (5,)
    x = steady_state_linear(P, k, b)
    w = bias_flywheel_speed(P, k, b)
    assert x.shape == (2, 5) and w.shape == (2,)
    for i, name in enumerate(("slow", "fast")):
        np.testing.assert_allclose(x[i], steady_state_linear(P, GAINS[name], b), rtol=1e-12)
    np.testing.assert_allclose(x[:, 4], w, rtol=1e-9)
