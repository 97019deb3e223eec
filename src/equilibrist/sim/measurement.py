"""Measurements for the sampled closed loop: ideal sensors or the section 6 camera.

A measurement maps the true states of a batch, shape ``(n, 6)`` in the order
``(alpha, beta, phi, alpha', beta', phi')``, to what a controller sees, shape
``(n, m)``, at every control sample.  Two are provided:

* :class:`IdealMeasurement` - the reduced state ``(alpha, beta, alpha', beta', phi')``
  of section 3 (or a subset of its columns), optionally with the linear error
  structure of section 6 (:class:`~equilibrist.analysis.camera.MeasurementErrors`);
* :class:`CameraMeasurement` - the camera of section 6: the marker images (6.1)-(6.2)
  of the true pose, Gaussian noise on the image coordinates, the angle estimates
  (6.3)-(6.4) of a camera *assumed* aligned (so a misaligned camera leaves the biases
  of section 6), constant and proportional errors, and phi' from the motor encoder.
  The output is ``(alpha, beta, phi')``: the camera gives no velocities, the
  controller has to estimate them (:mod:`equilibrist.sim.controllers`).

Both satisfy the :class:`Measurement` protocol.  Each owns its random generator, made
afresh from ``seed`` by :meth:`reset`, so the same seed gives the same run and a
measurement object can be reused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import fields
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..analysis.camera import CameraSetup, MeasurementErrors, estimate_angles, image_points
from ..errors import MAX_STD, ParameterError, check_magnitude, check_seed
from ..model.linear import REDUCED_STATE_NAMES
from ..params import RobotParams

__all__ = [
    "CAMERA_OUTPUTS",
    "CameraMeasurement",
    "IdealMeasurement",
    "Measurement",
]

#: Columns of :class:`CameraMeasurement` output (and of the default observer outputs).
CAMERA_OUTPUTS: tuple[str, ...] = ("alpha", "beta", "phi_dot")

#: Index of each reduced-state name in the full state (alpha, beta, phi, alpha', ...).
_FULL_INDEX = {"alpha": 0, "beta": 1, "alpha_dot": 3, "beta_dot": 4, "phi_dot": 5}


@runtime_checkable
class Measurement(Protocol):
    """What the sampled loop needs from a sensor model.

    Attributes
    ----------
    outputs
        Names of the columns of the measurement, a subset of
        :data:`equilibrist.model.linear.REDUCED_STATE_NAMES`, in column order.
    """

    outputs: tuple[str, ...]

    def reset(self, n: int) -> None:
        """Prepare for a batch of ``n`` trajectories (re-seed the noise generator)."""
        ...

    def __call__(self, t: float, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Measurement at time ``t`` of the true states ``(n, 6)``: shape ``(n, m)``."""
        ...


def _check_std(name: str, value: object) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.floating)
        or not math.isfinite(value)
        or value < 0
    ):
        raise ParameterError(
            f"`{name}` must be a finite number >= 0: {value!r}", field=name, value=value
        )
    check_magnitude(name, value, MAX_STD, "a standard deviation")
    return float(value)


def _check_outputs(outputs: Sequence[str]) -> tuple[str, ...]:
    out = tuple(outputs)
    bad = [o for o in out if o not in REDUCED_STATE_NAMES]
    if not out or bad or len(set(out)) != len(out):
        raise ParameterError(
            f"`outputs` must be distinct names from {', '.join(REDUCED_STATE_NAMES)}: "
            f"{list(out)!r}",
            field="outputs",
            value=list(out),
        )
    return out


class IdealMeasurement:
    """Exact sensors of the reduced state, with optional section 6 errors.

    y = x + bias + proportional * x (componentwise, :meth:`MeasurementErrors.measure`)
    restricted to the columns ``outputs``; with ``errors=None`` the measurement is the
    true reduced state ``(alpha, beta, alpha', beta', phi')`` of section 3.  This is
    the measurement of :func:`equilibrist.sim.simulate` (its ``errors``).

    Parameters
    ----------
    errors
        Constant and proportional errors of section 6 (None: none).
    outputs
        Columns to return, names from :data:`~equilibrist.model.linear.REDUCED_STATE_NAMES`
        (default all five).  ``("alpha", "beta", "phi_dot")`` gives what the camera and
        encoder give, without the camera.
    """

    def __init__(
        self,
        *,
        errors: MeasurementErrors | None = None,
        outputs: Sequence[str] = REDUCED_STATE_NAMES,
    ) -> None:
        if errors is not None and not isinstance(errors, MeasurementErrors):
            raise ParameterError(
                f"`errors` must be MeasurementErrors or None, got {type(errors).__name__}",
                field="errors",
            )
        self.errors = errors
        self.outputs = _check_outputs(outputs)
        self._full = [_FULL_INDEX[o] for o in self.outputs]
        self._reduced = [REDUCED_STATE_NAMES.index(o) for o in self.outputs]

    def reset(self, n: int) -> None:
        """Nothing to prepare: the ideal sensors have no state and no noise."""

    def __call__(self, t: float, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """The (erroneous) reduced state at ``t``, shape ``(n, len(outputs))``."""
        y = np.asarray(state, dtype=float)[:, self._full]
        if self.errors is None:
            return y
        e = self.errors
        return y + e.bias[self._reduced] + e.proportional[self._reduced] * y

    def __repr__(self) -> str:
        return f"IdealMeasurement(errors={self.errors!r}, outputs={self.outputs!r})"


class CameraMeasurement:
    """The section 6 camera for alpha, beta and the motor encoder for phi'.

    At each sample:

    1. the marker images (x''_i, z''_i) of the true pose by (6.1)-(6.2) through the
       *true* (misaligned) ``camera``, :func:`~equilibrist.analysis.camera.image_points`;
    2. independent Gaussian noise of standard deviation ``noise_std`` on each of the
       four image coordinates;
    3. alpha, beta estimated by inverting (6.3), (6.4) with the camera the estimator
       *assumes*, :func:`~equilibrist.analysis.camera.estimate_angles` (default
       ``camera.aligned()``: the uncalibrated estimate, whose errors at
       alpha = beta = 0 are the constant biases of section 6 - alpha is off by
       -arctan(delta2), beta by about (delta3 h + 2 R delta2) / (2 R) plus the alpha
       error);
    4. the constant and proportional errors of ``errors`` on alpha, beta
       (d_alpha + dp_alpha alpha, d_beta + dp_beta beta, with the true angles, as in
       section 6);
    5. phi' from the encoder: phi' (1 + dpbar_phi) + dbar_phi plus Gaussian noise of
       standard deviation ``encoder_noise_std``.

    Noise is put on the image coordinates, not on the angles, because that is where a
    camera makes it: through (6.3)-(6.4) it becomes correlated alpha and beta errors,
    the beta error amplified by about z'_2 / (2 R (z'_2 - z'_1)).  Use
    :meth:`angle_noise_std` for the resulting standard deviations.

    Parameters
    ----------
    params
        Robot parameters (R enters (1.1) and the beta inversion).
    camera
        The true camera: marker heights z1 < z2, distance h, scale k and its
        misalignment delta1..delta3.
    errors
        Constant/proportional errors of section 6 on alpha, beta and phi' (None: none).
        The camera gives no alpha', beta', so their errors must be zero.
    noise_std
        Standard deviation of the noise on each image coordinate, in image units
        (``camera.k`` per metre; with k = 1 it is metres in the plane of motion).
    encoder_noise_std
        Standard deviation of the noise on phi', rad/s.
    seed
        Seed of the measurement's own :class:`numpy.random.Generator` (None: fresh
        entropy, not reproducible).
    assumed
        The camera the estimator believes in (default ``camera.aligned()``); pass the
        result of :func:`~equilibrist.analysis.camera.calibrate` for a calibrated one.

    Raises
    ------
    ParameterError
        For a non-finite or negative standard deviation, a negative or non-integer
        seed, or velocity errors the camera cannot have.
    """

    outputs: tuple[str, ...] = CAMERA_OUTPUTS

    def __init__(
        self,
        params: RobotParams,
        camera: CameraSetup,
        *,
        errors: MeasurementErrors | None = None,
        noise_std: float = 0.0,
        encoder_noise_std: float = 0.0,
        seed: int | None = 0,
        assumed: CameraSetup | None = None,
    ) -> None:
        if not isinstance(params, RobotParams):
            raise ParameterError(
                f"`params` must be RobotParams, got {type(params).__name__}", field="params"
            )
        for name, value in (("camera", camera), ("assumed", assumed)):
            if value is not None and not isinstance(value, CameraSetup):
                raise ParameterError(
                    f"`{name}` must be a CameraSetup, got {type(value).__name__}", field=name
                )
        errors = MeasurementErrors() if errors is None else errors
        if not isinstance(errors, MeasurementErrors):
            raise ParameterError(
                f"`errors` must be MeasurementErrors or None, got {type(errors).__name__}",
                field="errors",
            )
        for name in ("dbar_alpha", "dbar_beta", "dpbar_alpha", "dpbar_beta"):
            if getattr(errors, name) != 0.0:
                raise ParameterError(
                    f"`errors.{name}` must be 0 for the camera: it measures no velocities "
                    f"(the controller estimates them): {getattr(errors, name)!r}",
                    field=name,
                    value=getattr(errors, name),
                )
        self.params = params
        self.camera = camera
        self.assumed = camera.aligned() if assumed is None else assumed
        self.errors = errors
        self.noise_std = _check_std("noise_std", noise_std)
        self.encoder_noise_std = _check_std("encoder_noise_std", encoder_noise_std)
        self.seed = check_seed(seed, allow_none=True)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, n: int) -> None:
        """Re-seed the generator, so that every run with this object is the same."""
        self._rng = np.random.default_rng(self.seed)

    def images(self, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Noisy marker images (6.2) of the states ``(n, 6)``, shape ``(n, 2, 2)``.

        Draws from the generator when ``noise_std > 0``.
        """
        x = np.asarray(state, dtype=float)
        im = image_points(self.params, self.camera, x[:, 0], x[:, 1])
        if self.noise_std > 0.0:
            im = im + self.noise_std * self._rng.standard_normal(im.shape)
        return im

    def __call__(self, t: float, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """Measured ``(alpha, beta, phi')`` of the true states ``(n, 6)``, shape ``(n, 3)``."""
        x = np.asarray(state, dtype=float)
        e = self.errors
        with np.errstate(invalid="ignore", divide="ignore"):
            alpha, beta = estimate_angles(self.params, self.assumed, self.images(x))
        y = np.empty((x.shape[0], 3))
        y[:, 0] = alpha + e.d_alpha + e.dp_alpha * x[:, 0]
        y[:, 1] = beta + e.d_beta + e.dp_beta * x[:, 1]
        y[:, 2] = x[:, 5] * (1.0 + e.dpbar_phi) + e.dbar_phi
        if self.encoder_noise_std > 0.0:
            y[:, 2] += self.encoder_noise_std * self._rng.standard_normal(x.shape[0])
        return y

    def static_errors(self, alpha: float = 0.0, beta: float = 0.0) -> MeasurementErrors:
        """The constant errors the camera makes at the pose (alpha, beta), without noise.

        The difference between the noise-free estimate and the truth at that pose,
        added to ``errors``'s constants; at alpha = beta = 0 these are the biases that
        enter the corrected (6.5), :func:`~equilibrist.analysis.camera.bias_flywheel_speed`.
        """
        a, b = estimate_angles(
            self.params,
            self.assumed,
            image_points(self.params, self.camera, np.array([alpha]), np.array([beta])),
        )
        kw = {f.name: getattr(self.errors, f.name) for f in fields(self.errors)}
        kw["d_alpha"] += float(a[0]) - alpha + self.errors.dp_alpha * alpha
        kw["d_beta"] += float(b[0]) - beta + self.errors.dp_beta * beta
        kw["dp_alpha"] = kw["dp_beta"] = 0.0
        return MeasurementErrors(**kw)

    def angle_noise_std(self) -> tuple[float, float]:
        """Standard deviations of the alpha and beta estimates at alpha = beta = 0, rad.

        Linear propagation of the image noise through the inversion (6.3)-(6.4):
        sigma_i = noise_std |grad_images estimate_i| (central differences).
        """
        if self.noise_std == 0.0:
            return 0.0, 0.0
        im0 = image_points(self.params, self.camera, np.zeros(1), np.zeros(1))[0]
        h = 1e-7 * max(float(np.abs(im0).max()), 1e-3)
        jac = np.empty((2, 4))
        for j in range(4):
            d = np.zeros(4)
            d[j] = h
            plus = estimate_angles(self.params, self.assumed, im0 + d.reshape(2, 2))
            minus = estimate_angles(self.params, self.assumed, im0 - d.reshape(2, 2))
            jac[:, j] = (np.array(plus) - np.array(minus)) / (2 * h)
        s = self.noise_std * np.sqrt((jac**2).sum(axis=1))
        return float(s[0]), float(s[1])

    def __repr__(self) -> str:
        return (
            f"CameraMeasurement(camera={self.camera!r}, errors={self.errors!r}, "
            f"noise_std={self.noise_std!r}, encoder_noise_std={self.encoder_noise_std!r}, "
            f"seed={self.seed!r})"
        )
