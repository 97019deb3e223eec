"""Camera measurements and measurement errors, section 6: (6.1)-(6.5).

The robot's angles are measured by a fixed camera outside the robot that watches two
markers N1, N2 on the rod O'B at the heights z'_1 < z'_2 above the board.  The picture
plane should be parallel to the plane of motion at the distance h; its small
misalignment is the rotation matrix Omega of section 6,

    Omega = [[1, -d3, d2], [d3, 1, -d1], [-d2, d1, 1]] = I + [delta]_x,

i.e. the first-order rotation by the vector delta = (d1, d2, d3) about the axes
(x, y, z): d2 turns the camera about the normal of the plane of motion, d3 about the
vertical.  The image is the scaled orthographic projection (x'', z'') = k (Omega p)_xz.

Contents

* :class:`CameraSetup`, :func:`marker_points` (6.1), :func:`misalignment_matrix`,
  :func:`image_points` (Omega, as printed), :func:`image_points_printed` (the component
  formulas (6.2) term by term) and :func:`image_points_exact` (a true rotation with the
  same angles, to see the small-angle error);
* the alpha estimate from the image slope (6.3): :func:`image_slope`,
  :func:`slope_exact`, :func:`slope_first_order` (correct), :func:`slope_first_order_paper`
  (as printed), :func:`alpha_from_slope`, :func:`alpha_from_image`;
* the beta estimate from (6.4): :func:`x_o_combination`, :func:`beta_from_x_o`,
  :func:`beta_small_alpha_paper`, and :func:`estimate_angles`;
* calibration ("юстировка") from images of known poses: :func:`calibrate`;
* the error model of section 6, :class:`MeasurementErrors`, and the flywheel speed left
  by constant biases (6.5): :func:`bias_flywheel_speed_paper` (as printed),
  :func:`bias_flywheel_speed` (correct), :func:`steady_state_linear` (numerical), with
  :func:`steady_state_voltage`, :func:`max_bias_voltage` and
  :func:`flywheel_scale_error_margin`.

Discrepancies with the printed paper (details in the function docstrings):

1. (6.3): the first-order expansion of (-sin a + d2 cos a)/(cos a + d2 sin a) is
   -tan a + d2 (1 + tan^2 a), not -tan a + d2 (1 - tan a).  The exact ratio is
   tan(arctan d2 - a), so the estimate alpha = -arctan(slope) has the pure constant error
   -arctan d2 (no proportional part).
2. The text before (6.4) says "the second and third formulas (6.2)"; (6.4) uses x''_1 and
   x''_2, the first and third.
3. (6.5): with V = k1 alpha + k2 beta + k3 alpha' + k4 beta' + k5 phi' (4.3) the bias of
   the voltage is du = k1 d_alpha + k2 d_beta + k3 dbar_alpha + k4 dbar_beta + k5 dbar_phi
   (the paper pairs k2 with dbar_alpha and k3 with d_beta), and the steady flywheel speed
   is phi' = c1 du / (c2 - c1 k5), not c1 du / c2: the controller's own reaction k5 phi'
   is part of u.  Since c2 - c1 k5 = -A kappa_5 the printed formula has the wrong sign
   whenever a_alphaphi > 0.

The paper's small-alpha formula after (6.4) is correct to the stated order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ..errors import ParameterError
from ..model.kinematics import points
from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = [
    "MAX_MISALIGNMENT",
    "CameraSetup",
    "MeasurementErrors",
    "alpha_from_image",
    "alpha_from_slope",
    "alpha_from_slope_first_order",
    "beta_from_x_o",
    "beta_small_alpha_paper",
    "bias_flywheel_speed",
    "bias_flywheel_speed_paper",
    "bias_voltage",
    "bias_voltage_paper",
    "calibrate",
    "estimate_angles",
    "flywheel_scale_error_margin",
    "image_points",
    "image_points_exact",
    "image_points_printed",
    "image_slope",
    "marker_points",
    "max_bias_voltage",
    "misalignment_matrix",
    "rotation_matrix_exact",
    "slope_exact",
    "slope_first_order",
    "slope_first_order_paper",
    "steady_state_linear",
    "steady_state_voltage",
    "x_o_combination",
]

#: Largest allowed |delta_i| (rad).  Omega is a first-order rotation: at 0.5 rad its
#: neglected second-order terms (delta^2 / 2) are already 12 % of the entries.
MAX_MISALIGNMENT = 0.5


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(
            f"`{name}` must be a real number, got {type(value).__name__}: {value!r}",
            field=name,
            value=value,
        )
    if not math.isfinite(value):
        raise ParameterError(f"`{name}` must be finite: {value!r}", field=name, value=value)
    return float(value)


# ====================================================================== camera setup
@dataclass(frozen=True)
class CameraSetup:
    """The camera of section 6 and the two markers it watches.

    Parameters
    ----------
    z1, z2
        Heights z'_1 < z'_2 of the markers N1, N2 on the rod O'B above the board, m
        (section 6: z'_2 > z'_1 > 0).
    h
        Distance from the camera (its picture plane) to the plane of motion, m.
    k
        Image scale ("коэффициент равномерного сжатия"), image units per metre.
    delta1, delta2, delta3
        Small misalignment rotations of the camera (rad) about the x axis, the normal
        y of the plane of motion, and the vertical z; they enter through Omega.

    Raises
    ------
    ParameterError
        If a value is not a finite real number, ``z1 <= 0``, ``z2 <= z1``, ``h <= 0``,
        ``k <= 0`` or ``|delta_i| > MAX_MISALIGNMENT``.
    """

    z1: float
    z2: float
    h: float
    k: float = 1.0
    delta1: float = 0.0
    delta2: float = 0.0
    delta3: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _real(f.name, getattr(self, f.name)))
        if self.z1 <= 0.0:
            raise ParameterError(
                f"`z1` must be > 0 (m, marker N1 above the board): {self.z1!r}",
                field="z1",
                value=self.z1,
            )
        if self.z2 <= self.z1:
            raise ParameterError(
                f"`z2` must be > `z1` = {self.z1!r} (m, marker N2 above N1): {self.z2!r}",
                field="z2",
                value=self.z2,
            )
        for name, unit in (("h", "m"), ("k", "image units per m")):
            value = getattr(self, name)
            if value <= 0.0:
                raise ParameterError(
                    f"`{name}` must be > 0 ({unit}): {value!r}", field=name, value=value
                )
        for name in ("delta1", "delta2", "delta3"):
            value = getattr(self, name)
            if abs(value) > MAX_MISALIGNMENT:
                raise ParameterError(
                    f"`{name}` must be a small rotation, |{name}| <= {MAX_MISALIGNMENT} "
                    f"rad: {value!r}",
                    field=name,
                    value=value,
                )

    @property
    def deltas(self) -> NDArray[np.float64]:
        """The rotation vector (delta1, delta2, delta3), rad."""
        return np.array([self.delta1, self.delta2, self.delta3])

    def aligned(self) -> CameraSetup:
        """The same camera with all deltas zero (a camera assumed perfectly aligned)."""
        return replace(self, delta1=0.0, delta2=0.0, delta3=0.0)


# ====================================================================== (6.1), (6.2)
def marker_points(
    params: RobotParams, camera: CameraSetup, alpha: ArrayLike, beta: ArrayLike
) -> NDArray[np.float64]:
    """Coordinates (x, y, z) of the markers N1, N2 in the camera frame, eq. (6.1).

    x_i = x_o - z'_i sin alpha, z_i = z_o + z'_i cos alpha, y_i = -h, with x_o, z_o of
    O' from (1.1).

    Parameters
    ----------
    params
        Robot parameters (uses R).
    camera
        Marker heights and the distance h.
    alpha, beta
        Board and rolling angles (rad), broadcastable arrays.

    Returns
    -------
    ndarray, shape (..., 2, 3)
        ``[..., i, :]`` is (x, y, z) of marker N_{i+1}.
    """
    o = points(params, alpha, beta)["O_prime"]
    x_o, z_o = o[..., 0], o[..., 1]
    al = np.broadcast_to(np.asarray(alpha, float), x_o.shape)
    zi = np.array([camera.z1, camera.z2])
    x = x_o[..., None] - zi * np.sin(al)[..., None]
    z = z_o[..., None] + zi * np.cos(al)[..., None]
    y = np.full_like(x, -camera.h)
    return np.stack([x, y, z], axis=-1)


def misalignment_matrix(camera: CameraSetup) -> NDArray[np.float64]:
    """The small-rotation matrix Omega of section 6, exactly as printed."""
    d1, d2, d3 = camera.delta1, camera.delta2, camera.delta3
    return np.array([[1.0, -d3, d2], [d3, 1.0, -d1], [-d2, d1, 1.0]])


def rotation_matrix_exact(camera: CameraSetup) -> NDArray[np.float64]:
    """The true rotation with the rotation vector (delta1, delta2, delta3).

    It is exp([delta]_x) (:meth:`scipy.spatial.transform.Rotation.from_rotvec`), whose
    first-order part is Omega: ``rotation_matrix_exact - misalignment_matrix = O(delta^2)``.
    """
    return Rotation.from_rotvec(camera.deltas).as_matrix()


def _project(camera: CameraSetup, pts: NDArray, rot: NDArray) -> NDArray[np.float64]:
    q = pts @ rot.T
    return camera.k * q[..., [0, 2]]


def image_points(
    params: RobotParams, camera: CameraSetup, alpha: ArrayLike, beta: ArrayLike
) -> NDArray[np.float64]:
    """Image coordinates (x''_i, z''_i) of the markers with Omega, eq. (6.2).

    (x'', z'') = k (Omega (x, y, z)^T)_{x, z} for the points of (6.1).  Equal to the
    component formulas of (6.2), :func:`image_points_printed` (tested).

    Returns
    -------
    ndarray, shape (..., 2, 2)
        ``[..., i, :]`` is (x''_{i+1}, z''_{i+1}).
    """
    return _project(camera, marker_points(params, camera, alpha, beta), misalignment_matrix(camera))


def image_points_printed(
    params: RobotParams, camera: CameraSetup, alpha: ArrayLike, beta: ArrayLike
) -> NDArray[np.float64]:
    """The four formulas (6.2) term by term, same layout as :func:`image_points`.

    x''_i = k [x_o - z'_i sin a + d3 h + d2 (z_o + z'_i cos a)],
    z''_i = k [-d2 (x_o - z'_i sin a) - d1 h + z_o + z'_i cos a].
    """
    o = points(params, alpha, beta)["O_prime"]
    x_o, z_o = o[..., 0:1], o[..., 1:2]
    al = np.broadcast_to(np.asarray(alpha, float), o.shape[:-1])[..., None]
    zi = np.array([camera.z1, camera.z2])
    c = camera
    xs = c.k * (x_o - zi * np.sin(al) + c.delta3 * c.h + c.delta2 * (z_o + zi * np.cos(al)))
    zs = c.k * (-c.delta2 * (x_o - zi * np.sin(al)) - c.delta1 * c.h + z_o + zi * np.cos(al))
    return np.stack([xs, zs], axis=-1)


def image_points_exact(
    params: RobotParams, camera: CameraSetup, alpha: ArrayLike, beta: ArrayLike
) -> NDArray[np.float64]:
    """Image coordinates with the true rotation :func:`rotation_matrix_exact`.

    Differs from :func:`image_points` by O(delta^2) (times h and the marker distance);
    use it to see what the small-angle model (6.2) leaves out.
    """
    return _project(
        camera, marker_points(params, camera, alpha, beta), rotation_matrix_exact(camera)
    )


# ====================================================================== (6.3): alpha
def _diff(images: ArrayLike) -> tuple[NDArray, NDArray]:
    im = np.asarray(images, dtype=float)
    if im.shape[-2:] != (2, 2):
        raise ParameterError(
            f"`images` must have shape (..., 2, 2) (marker, (x'', z'')), got {im.shape}",
            field="images",
        )
    d = im[..., 1, :] - im[..., 0, :]
    return d[..., 0], d[..., 1]


def image_slope(images: ArrayLike) -> NDArray[np.float64]:
    """Left side of (6.3): (x''_2 - x''_1) / (z''_2 - z''_1), for images (..., 2, 2)."""
    dx, dz = _diff(images)
    return dx / dz


def slope_exact(alpha: ArrayLike, delta2: ArrayLike) -> NDArray[np.float64]:
    """Middle of (6.3): (-sin a + d2 cos a) / (cos a + d2 sin a) = tan(arctan d2 - a).

    This is what :func:`image_slope` returns for Omega images (6.2), for any d1, d3, h,
    k and beta.
    """
    a, d2 = np.asarray(alpha, float), np.asarray(delta2, float)
    return (-np.sin(a) + d2 * np.cos(a)) / (np.cos(a) + d2 * np.sin(a))


def slope_first_order(alpha: ArrayLike, delta2: ArrayLike) -> NDArray[np.float64]:
    """Correct first-order expansion of (6.3) in d2: -tan a + d2 (1 + tan^2 a).

    d/d(d2) of (-sin a + d2 cos a)/(cos a + d2 sin a) at d2 = 0 is 1/cos^2 a.  The error
    against :func:`slope_exact` is O(d2^2).
    """
    t = np.tan(np.asarray(alpha, float))
    return -t + np.asarray(delta2, float) * (1.0 + t**2)


def slope_first_order_paper(alpha: ArrayLike, delta2: ArrayLike) -> NDArray[np.float64]:
    """The approximation printed in (6.3): -tan a + d2 (1 - tan a).

    Wrong for alpha != 0: its error against :func:`slope_exact` is
    d2 (tan a + tan^2 a) + O(d2^2), first order in d2 (it agrees only at alpha = 0).
    """
    t = np.tan(np.asarray(alpha, float))
    return -t + np.asarray(delta2, float) * (1.0 - t)


def alpha_from_slope(slope: ArrayLike, delta2: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Exact inversion of (6.3): alpha = arctan(d2) - arctan(slope), |alpha| < pi/2.

    With d2 = 0 (the camera assumed aligned) this is alpha = -arctan(slope); for a
    camera misaligned by d2 that estimate is off by exactly -arctan(d2) for every alpha
    (a constant error, no proportional part).
    """
    return np.arctan(np.asarray(delta2, float)) - np.arctan(np.asarray(slope, float))


def alpha_from_slope_first_order(
    slope: ArrayLike, delta2: ArrayLike, *, paper: bool = False
) -> NDArray[np.float64]:
    """alpha from the first-order relation (6.3) solved for tan alpha.

    ``paper=False``: tan a = -s + d2 (1 + s^2) (inverting :func:`slope_first_order` to
    first order; error O(d2^2)).  ``paper=True``: tan a = (d2 - s)/(1 + d2), the exact
    solution of the printed s = -tan a + d2 (1 - tan a) (error O(d2) for alpha != 0).
    """
    s, d2 = np.asarray(slope, float), np.asarray(delta2, float)
    t = (d2 - s) / (1.0 + d2) if paper else -s + d2 * (1.0 + s**2)
    return np.arctan(t)


def alpha_from_image(images: ArrayLike, delta2: ArrayLike = 0.0) -> NDArray[np.float64]:
    """alpha from the marker images, exact for Omega images and |alpha| < pi.

    The same inversion as :func:`alpha_from_slope` written with ``arctan2`` of the image
    differences: (x''_2 - x''_1, z''_2 - z''_1) is proportional to
    (sin(theta - alpha), cos(theta - alpha)) with theta = arctan d2, so
    alpha = theta - atan2(dx'', dz'') (wrapped into (-pi, pi]).
    """
    dx, dz = _diff(images)
    a = np.arctan(np.asarray(delta2, float)) - np.arctan2(dx, dz)
    return np.angle(np.exp(1j * a))


# ====================================================================== (6.4): beta
def x_o_combination(camera: CameraSetup, images: ArrayLike) -> NDArray[np.float64]:
    """Right side of (6.4): (x''_1 z'_2 - x''_2 z'_1) / (k (z'_2 - z'_1)).

    For Omega images it equals x_o + d3 h + d2 z_o exactly (the alpha terms cancel).
    Only the camera's z1, z2 and k are used.
    """
    im = np.asarray(images, dtype=float)
    _diff(im)
    c = camera
    return (im[..., 0, 0] * c.z2 - im[..., 1, 0] * c.z1) / (c.k * (c.z2 - c.z1))


def beta_from_x_o(params: RobotParams, x_o: ArrayLike, alpha: ArrayLike) -> NDArray[np.float64]:
    """Invert (1.1), x_o = -R [alpha + sin alpha - beta (1 + cos alpha)], for beta.

    beta = (x_o / R + alpha + sin alpha) / (1 + cos alpha), valid for |alpha| < pi.
    """
    x, a = np.asarray(x_o, float), np.asarray(alpha, float)
    return (x / params.R + a + np.sin(a)) / (1.0 + np.cos(a))


def beta_small_alpha_paper(
    params: RobotParams, camera: CameraSetup, x_comb: ArrayLike, alpha: ArrayLike
) -> NDArray[np.float64]:
    """The paper's small-alpha form of (6.4) solved for beta.

    beta + d3 h/(2R) + d2 (1 + beta alpha / 2) = alpha + X/(2R), X = :func:`x_o_combination`,
    gives beta = (alpha + X/(2R) - d3 h/(2R) - d2) / (1 + d2 alpha / 2).  It follows from
    (6.4) with sin a -> a, cos a -> 1 (verified: the error against the exact inversion is
    O(alpha^2)); ``alpha`` is the true (or calibrated) angle.
    """
    R, c = params.R, camera
    X, a = np.asarray(x_comb, float), np.asarray(alpha, float)
    return (a + X / (2.0 * R) - c.delta3 * c.h / (2.0 * R) - c.delta2) / (1.0 + c.delta2 * a / 2.0)


def estimate_angles(
    params: RobotParams, camera: CameraSetup, images: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Estimate (alpha, beta) from the marker images, assuming ``camera``'s deltas.

    alpha by :func:`alpha_from_image` (6.3); beta from (6.4), X - d3 h = x_o + d2 z_o,
    which is linear in beta by (1.1):

        beta = (X - d3 h + R (a + sin a) - d2 R (1 + cos a)) / (R (1 + cos a + d2 sin a)).

    With the true deltas the estimate is exact for Omega images (6.2); with
    ``camera.aligned()`` it is the naive estimate of a camera assumed aligned (and
    reduces to :func:`beta_from_x_o`).  Pass a camera from :func:`calibrate` to use
    calibrated deltas (d1 is not needed).

    Returns
    -------
    alpha, beta : ndarray, shape (...)
    """
    c, R = camera, params.R
    a = alpha_from_image(images, c.delta2)
    X = x_o_combination(c, images)
    sa, ca = np.sin(a), np.cos(a)
    beta = (X - c.delta3 * c.h + R * (a + sa) - c.delta2 * R * (1.0 + ca)) / (
        R * (1.0 + ca + c.delta2 * sa)
    )
    return a, beta


def calibrate(
    params: RobotParams,
    camera: CameraSetup,
    alpha: ArrayLike,
    beta: ArrayLike,
    images: ArrayLike,
) -> CameraSetup:
    """Estimate the misalignment from images of known poses ("юстировка", after (6.4)).

    * d2 from (6.3): for each pose theta = alpha + atan2(dx'', dz'') equals arctan d2;
      d2 = tan(mean theta).
    * d3 from (6.4): X - x_o - d2 z_o = d3 h for each pose (x_o, z_o from (1.1));
      d3 = mean / h.  One pose alpha = beta = 0 gives d3 h + 2 R d2, and d2 from the
      slope separates the two.
    * d1 from the z'' of (6.2): z_i - d2 x_i - z''_i / k = d1 h; d1 = mean / h.

    Exact (to rounding) for Omega images with one or more poses; for images from
    :func:`image_points_exact` the residual is O(delta^2).  With several poses the means
    are the least-squares estimates under additive image noise of equal size.

    Parameters
    ----------
    params
        Robot parameters (R).
    camera
        Known geometry z1, z2, h, k; its deltas are ignored (they are what is estimated).
    alpha, beta
        The known poses, broadcastable to the batch shape of ``images``.
    images
        Marker images of those poses, shape (..., 2, 2).

    Returns
    -------
    CameraSetup
        ``camera`` with the estimated delta1, delta2, delta3.
    """
    im = np.asarray(images, dtype=float)
    dx, dz = _diff(im)
    al = np.broadcast_to(np.asarray(alpha, float), dx.shape)
    be = np.broadcast_to(np.asarray(beta, float), dx.shape)
    if dx.size == 0:
        raise ParameterError("`images` must contain at least one pose", field="images")
    theta = al + np.arctan2(dx, dz)
    d2 = float(np.tan(np.mean(np.angle(np.exp(1j * theta)))))
    o = points(params, al, be)["O_prime"]
    x_o, z_o = o[..., 0], o[..., 1]
    d3h = float(np.mean(x_o_combination(camera, im) - x_o - d2 * z_o))
    pts = marker_points(params, camera, al, be)
    d1h = float(np.mean(pts[..., 2] - d2 * pts[..., 0] - im[..., 1] / camera.k))
    return replace(camera, delta1=d1h / camera.h, delta2=d2, delta3=d3h / camera.h)


# ====================================================================== errors, (6.5)
_ERROR_FIELDS = (
    "d_alpha",
    "d_beta",
    "dbar_alpha",
    "dbar_beta",
    "dbar_phi",
    "dp_alpha",
    "dp_beta",
    "dpbar_alpha",
    "dpbar_beta",
    "dpbar_phi",
)


@dataclass(frozen=True)
class MeasurementErrors:
    """Systematic measurement errors of section 6 (linear, constant coefficients).

    delta alpha = d_alpha + dp_alpha alpha,        delta alpha' = dbar_alpha + dpbar_alpha alpha',
    delta beta = d_beta + dp_beta beta,            delta beta' = dbar_beta + dpbar_beta beta',
    delta phi' = dbar_phi + dpbar_phi phi'.

    ``d*`` are the constant errors (delta_alpha, delta_beta, delta-bar_alpha,
    delta-bar_beta, delta-bar_phi of the paper; rad and rad/s), ``dp*`` the proportional
    ones (the primed deltas; dimensionless).  The measured reduced state is
    ``x + bias + proportional * x`` in the order (alpha, beta, alpha', beta', phi').

    Raises
    ------
    ParameterError
        If a value is not a finite real number, or a proportional error is <= -1 (the
        measurement would not even have the right sign).
    """

    d_alpha: float = 0.0
    d_beta: float = 0.0
    dbar_alpha: float = 0.0
    dbar_beta: float = 0.0
    dbar_phi: float = 0.0
    dp_alpha: float = 0.0
    dp_beta: float = 0.0
    dpbar_alpha: float = 0.0
    dpbar_beta: float = 0.0
    dpbar_phi: float = 0.0

    def __post_init__(self) -> None:
        for name in _ERROR_FIELDS:
            object.__setattr__(self, name, _real(name, getattr(self, name)))
        for name in _ERROR_FIELDS[5:]:
            value = getattr(self, name)
            if value <= -1.0:
                raise ParameterError(
                    f"`{name}` must be > -1 (a proportional error; -1 would cancel the "
                    f"measured value): {value!r}",
                    field=name,
                    value=value,
                )

    @property
    def bias(self) -> NDArray[np.float64]:
        """Constant errors in state order (alpha, beta, alpha', beta', phi')."""
        return np.array([getattr(self, n) for n in _ERROR_FIELDS[:5]])

    @property
    def proportional(self) -> NDArray[np.float64]:
        """Proportional errors in state order (alpha, beta, alpha', beta', phi')."""
        return np.array([getattr(self, n) for n in _ERROR_FIELDS[5:]])

    def measure(self, x: ArrayLike) -> NDArray[np.float64]:
        """Measured reduced state(s): x + bias + proportional * x, for x (..., 5)."""
        x = np.asarray(x, dtype=float)
        return x + self.bias + self.proportional * x

    def effective_gains(self, gains: ArrayLike) -> NDArray[np.float64]:
        """Gains seen by the true state, k_i (1 + proportional_i) (section 6)."""
        return np.asarray(gains, dtype=float) * (1.0 + self.proportional)


def _split(errors: MeasurementErrors | ArrayLike) -> tuple[NDArray, NDArray]:
    if isinstance(errors, MeasurementErrors):
        return errors.bias, errors.proportional
    b = np.asarray(errors, dtype=float)
    if b.shape[-1:] != (5,):
        raise ParameterError(
            "`errors` must be MeasurementErrors or constant biases of shape (..., 5) "
            f"in the order (alpha, beta, alpha', beta', phi'), got shape {b.shape}",
            field="errors",
        )
    return b, np.zeros(5)


def bias_voltage(gains: ArrayLike, errors: MeasurementErrors | ArrayLike) -> NDArray[np.float64]:
    """Voltage offset du = k . bias caused by constant measurement errors.

    With V = k1 alpha + k2 beta + k3 alpha' + k4 beta' + k5 phi' (4.3):
    du = k1 d_alpha + k2 d_beta + k3 dbar_alpha + k4 dbar_beta + k5 dbar_phi.

    Parameters
    ----------
    gains
        k_1..k_5, shape (..., 5).
    errors
        :class:`MeasurementErrors`, or constant biases (..., 5) in state order.
    """
    b, _ = _split(errors)
    return np.sum(np.asarray(gains, float) * b, axis=-1)


def bias_voltage_paper(
    gains: ArrayLike, errors: MeasurementErrors | ArrayLike
) -> NDArray[np.float64]:
    """du as printed before (6.5).

    du = k1 d_alpha + k2 dbar_alpha + k3 d_beta + k4 dbar_beta + k5 dbar_phi.

    The gains k2 and k3 are paired with the wrong biases (k2 multiplies beta and k3
    alpha' in (4.3)); compare :func:`bias_voltage`.
    """
    b, _ = _split(errors)
    k = np.asarray(gains, float)
    return (
        k[..., 0] * b[..., 0]
        + k[..., 1] * b[..., 2]
        + k[..., 2] * b[..., 1]
        + (k[..., 3] * b[..., 3] + k[..., 4] * b[..., 4])
    )


def bias_flywheel_speed_paper(
    params: RobotParams, gains: ArrayLike, errors: MeasurementErrors | ArrayLike
) -> NDArray[np.float64]:
    """The steady flywheel speed (6.5) as printed: phi' = c1 du / c2 with the paper's du.

    Proportional errors are ignored, as in the paper.  Not the steady state of the
    closed loop: see :func:`bias_flywheel_speed`.
    """
    return params.c1 * bias_voltage_paper(gains, errors) / params.c2


def bias_flywheel_speed(
    params: RobotParams, gains: ArrayLike, errors: MeasurementErrors | ArrayLike
) -> NDArray[np.float64]:
    """Steady flywheel speed left by constant measurement errors (corrected (6.5)).

    At alpha = beta = alpha' = beta' = 0 the first two equations (5.1) hold and the third
    reads 0 = c1 (k5' phi' + du) - c2 phi' with u = V of the measured state, so

        phi' = c1 du / (c2 - c1 k5'),    du = k . bias (:func:`bias_voltage`),

    where k5' = k5 (1 + dpbar_phi) includes the proportional error of phi'.  By (4.4)
    c2 - c1 k5 = -A kappa_5, so the sign is opposite to the printed c1 du / c2 whenever
    kappa_5 > 0 (a_alphaphi > 0), and for the section 7 slow gains |c2 - c1 k5| << c2.
    Equals :func:`steady_state_linear` (tested).

    Returns
    -------
    ndarray, shape (...)
        phi' in rad/s.
    """
    b, prop = _split(errors)
    k = np.asarray(gains, float)
    du = np.sum(k * b, axis=-1)
    k5 = k[..., 4] * (1.0 + prop[..., 4])
    return params.c1 * du / (params.c2 - params.c1 * k5)


def steady_state_linear(
    params: RobotParams, gains: ArrayLike, errors: MeasurementErrors | ArrayLike
) -> NDArray[np.float64]:
    """Equilibrium of the linear closed loop with measurement errors, numerically.

    x' = A_u x + B_u (k . x_measured), x_measured = x + bias + P x, i.e.
    x' = (A_u + B_u k'^T) x + B_u du with k' = k (1 + P), du = k . bias, so
    x_ss = -(A_u + B_u k'^T)^-1 B_u du (one linear solve, batched).

    Parameters
    ----------
    params
        Robot parameters.
    gains
        k_1..k_5, shape (..., 5).
    errors
        :class:`MeasurementErrors`, or constant biases (..., 5) in state order.

    Returns
    -------
    ndarray, shape (..., 5)
        (alpha, beta, alpha', beta', phi') at the equilibrium.
    """
    b, prop = _split(errors)
    k = np.asarray(gains, float)
    A_u, B_u = voltage_state_space(params)
    bu = B_u[:, 0]
    k_eff = k * (1.0 + prop)
    du = np.sum(k * b, axis=-1)
    A_cl = A_u + bu[:, None] * k_eff[..., None, :]
    rhs = -bu * np.asarray(du)[..., None]
    shape = np.broadcast_shapes(A_cl.shape[:-2], rhs.shape[:-1])
    A_cl = np.broadcast_to(A_cl, (*shape, 5, 5))
    rhs = np.broadcast_to(rhs, (*shape, 5))
    return np.linalg.solve(A_cl, rhs[..., None])[..., 0]


def steady_state_voltage(
    params: RobotParams, gains: ArrayLike, errors: MeasurementErrors | ArrayLike
) -> NDArray[np.float64]:
    """Voltage u = c2 phi' / c1 the motor needs at the biased steady state.

    The steady state is reachable under the limit (4.5) only if |u| <= u0.
    """
    return params.c2 * bias_flywheel_speed(params, gains, errors) / params.c1


def max_bias_voltage(params: RobotParams, gains: ArrayLike) -> NDArray[np.float64]:
    """Largest |du| whose steady state keeps |u| <= u0: u0 |c2 - c1 k5| / c2."""
    k5 = np.asarray(gains, float)[..., 4]
    return params.u0 * np.abs(params.c2 - params.c1 * k5) / params.c2


def flywheel_scale_error_margin(params: RobotParams, gains: ArrayLike) -> NDArray[np.float64]:
    """Proportional error dpbar_phi of the phi' measurement at which a_5 of (3.4) vanishes.

    With k5' = k5 (1 + dpbar_phi), kappa_5 = (c1 k5' - c2)/A and with it a_5 = c55 kappa_5
    vanish at dpbar_phi* = (c2 - c1 k5) / (c1 k5): a real root crosses zero there and the
    loop is unstable beyond.  This bounds the tolerable scale error of the flywheel-speed
    sensor; the loop may lose stability earlier through the other coefficients (it does
    for the section 7 fast gains, where dpbar_phi* is about -1; for the slow gains it is
    the binding limit, about -6.9e-4).
    """
    k5 = np.asarray(gains, float)[..., 4]
    return (params.c2 - params.c1 * k5) / (params.c1 * k5)
