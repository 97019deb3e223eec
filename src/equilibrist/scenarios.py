"""How a run is set up: what the controller measures, the ball it must settle in, and
the controller built for those sensors.

Every command and analysis that runs a closed loop with sensors (``simulate``,
``manoeuvre``, ``hil``, ``experiment``, ``compare``, ``robust``) takes its set-up from
here, so that one camera, one bias recipe and one controller assembly serve them all.

* :class:`Sensors` - one object describing the measurement: ideal sensors (with
  optional constant and proportional errors of section 6) or the camera of section 6
  (geometry, misalignment, scale and bias errors, image and encoder noise), and the
  rate and latency of its frames.  It makes the measurement of the Python loop
  (:meth:`Sensors.measurement`), the errors the compiled engine applies
  (:meth:`Sensors.engine_errors`), the camera's steady errors without its noise
  (:meth:`Sensors.biased`) and the noise an estimator is told (:meth:`Sensors.output_std`).
  A richer sensor description plugs in where a :class:`Sensors` goes if it has the same
  attributes and methods.
* :func:`default_camera` - the camera of the analyses (``compare``, ``robust --camera``).
* :data:`LOOSE_BALL` - the convergence ball of a run with measurement errors.
* :func:`loop_controller` - the controller for a run with these sensors, on
  :func:`~equilibrist.registry.make_controller`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .analysis.camera import CameraSetup, MeasurementErrors
from .errors import ParameterError
from .model.linear import REDUCED_STATE_NAMES
from .names import ALIGNED_CAMERA
from .params import RobotParams
from .registry import make_controller
from .sim.measurement import CAMERA_OUTPUTS
from .sim.options import Convergence, Sampling

__all__ = [
    "ALIGNED_CAMERA",
    "CAMERA_DELAY",
    "CAMERA_RATE",
    "EXACT_CAMERA_OUTPUTS",
    "IDEAL",
    "LOOSE_BALL",
    "STD_FLOOR",
    "Sensors",
    "camera_sensors",
    "default_camera",
    "loop_controller",
    "told_std",
]

#: Convergence ball with measurement errors: |alpha|, |beta|, |alpha'|, |beta'| <= 0.02
#: (rad, rad/s; ten times the default camera's alpha bias) and |phi'| <= 3 rad/s (a
#: quarter of the no-load speed 12.6 rad/s), held for 2 s.  With a bias the robot cannot
#: settle exactly (a constant flywheel speed remains, erratum E4) and noise never stops.
LOOSE_BALL = Convergence(tol=0.02, tol_phi_dot=3.0, hold_time=2.0)

#: Frame rate of the default camera, Hz, and its latency, frames.
CAMERA_RATE = 100.0
CAMERA_DELAY = 1


#: Least noise an estimator is told on alpha, beta (rad) and phi' (rad/s): a Kalman
#: filter needs some measurement noise to trust the model; these are well below any real
#: sensor, so a real one's figures pass unchanged.
STD_FLOOR = (1e-5, 1e-4, 1e-3)
_FLOOR = {"alpha": STD_FLOOR[0], "beta": STD_FLOOR[1]}
#: The estimator of a linear law on part of the state unless one is named: the robust
#: filter (:func:`~equilibrist.registry.make_controller`); never ``fd`` under noise.
ESTIMATOR = "robust"


@dataclass(frozen=True)
class Sensors:
    """What the controller measures, and how wrongly: one description of a run's sensors.

    Attributes
    ----------
    camera
        The true camera of section 6 (geometry, misalignment delta1..delta3), which
        measures alpha and beta through the marker images (6.1)-(6.4), phi' by the
        encoder; None: ideal sensors of the reduced state.
    errors
        Constant and proportional errors of section 6 (None: none).
    noise_std
        Noise on each image coordinate, image units (camera only).
    encoder_noise_std
        Noise on phi', rad/s (camera only).
    outputs
        The measured columns of ideal sensors (names of
        :data:`~equilibrist.model.linear.REDUCED_STATE_NAMES`); the camera measures
        :data:`~equilibrist.sim.measurement.CAMERA_OUTPUTS`.
    rate, delay
        Frame rate, Hz, and latency, frames, the sensors impose on the loop (None: the
        loop's own).

    Raises
    ------
    ParameterError
        For noise on ideal sensors, a negative or non-finite noise, or a wrong type.
    """

    camera: CameraSetup | None = None
    errors: MeasurementErrors | None = None
    noise_std: float = 0.0
    encoder_noise_std: float = 0.0
    outputs: tuple[str, ...] = field(default=REDUCED_STATE_NAMES)
    rate: float | None = None
    delay: int | None = None

    def __post_init__(self) -> None:
        if self.camera is not None and not isinstance(self.camera, CameraSetup):
            raise ParameterError(
                f"`camera` must be a CameraSetup or None, got {type(self.camera).__name__}",
                field="camera",
            )
        if self.errors is not None and not isinstance(self.errors, MeasurementErrors):
            raise ParameterError(
                f"`errors` must be MeasurementErrors or None, got {type(self.errors).__name__}",
                field="errors",
            )
        for name in ("noise_std", "encoder_noise_std"):
            value = getattr(self, name)
            ok = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value >= 0):
                raise ParameterError(
                    f"`{name}` must be a finite number >= 0: {value!r}", field=name, value=value
                )
            if self.camera is None and value != 0.0:
                raise ParameterError(
                    f"`{name}` must be 0 for ideal sensors (noise is the camera's): {value!r}",
                    field=name,
                    value=value,
                )
        object.__setattr__(self, "outputs", tuple(self.outputs))

    @property
    def kind(self) -> str:
        """``"camera"`` or ``"ideal"``."""
        return "ideal" if self.camera is None else "camera"

    def measurement(self, params: RobotParams, *, seed: int | None = 0) -> Any:
        """A fresh measurement of :func:`~equilibrist.sim.loop.simulate_loop` (its noise
        drawn from ``seed``)."""
        from .sim.measurement import CameraMeasurement, IdealMeasurement

        if self.camera is None:
            return IdealMeasurement(errors=self.errors, outputs=self.outputs)
        return CameraMeasurement(
            params,
            self.camera,
            errors=self.errors,
            noise_std=self.noise_std,
            encoder_noise_std=self.encoder_noise_std,
            seed=seed,
        )

    def measured(self) -> tuple[str, ...]:
        """The columns the controller receives."""
        return self.outputs if self.camera is None else CAMERA_OUTPUTS

    def static_errors(self, params: RobotParams) -> MeasurementErrors:
        """The constant errors these sensors make at the upright pose, with their scale
        errors: the camera's biases of section 6 (misalignment) added to ``errors``'s
        constants (:meth:`~equilibrist.sim.measurement.CameraMeasurement.static_errors`),
        and ``errors``'s proportional errors kept."""
        errors = MeasurementErrors() if self.errors is None else self.errors
        if self.camera is None:
            return errors
        static = self.measurement(params).static_errors()
        return replace(
            static, dp_alpha=errors.dp_alpha, dp_beta=errors.dp_beta, dpbar_phi=errors.dpbar_phi
        )

    def biased(self, params: RobotParams) -> Sensors:
        """Ideal sensors of the reduced state with these sensors' steady errors
        (:meth:`static_errors`) and no noise: the bias alone, which the compiled engine
        can apply (:meth:`engine_errors`)."""
        return Sensors(errors=self.static_errors(params), rate=self.rate, delay=self.delay)

    def engine_errors(self) -> MeasurementErrors | None:
        """The errors :func:`~equilibrist.sim.simulate` applies (``errors=``), or None.

        Raises
        ------
        ParameterError
            For the camera (its noise and its estimate run in the Python loop; use
            :meth:`biased` for the bias alone) or ideal sensors of part of the state.
        """
        if self.camera is not None or self.outputs != REDUCED_STATE_NAMES:
            raise ParameterError(
                f"the compiled engine measures the whole reduced state exactly but for "
                f"constant and proportional errors; these sensors ({self.kind}, "
                f"{', '.join(self.measured())}) run in the Python loop",
                field="sensors",
            )
        return self.errors

    def output_std(self, params: RobotParams) -> tuple[float, float, float]:
        """Noise of the alpha, beta (rad) and phi' (rad/s) these sensors deliver at
        alpha = beta = 0
        (:meth:`~equilibrist.sim.measurement.CameraMeasurement.angle_noise_std`)."""
        if self.camera is None:
            return 0.0, 0.0, 0.0
        return (*self.measurement(params).angle_noise_std(), float(self.encoder_noise_std))


#: Ideal sensors of the whole reduced state.
IDEAL = Sensors()
#: Ideal sensors of what the camera and the encoder deliver (alpha, beta, phi'), without
#: their errors and noise: the velocities alpha', beta' are the controller's to estimate.
EXACT_CAMERA_OUTPUTS = Sensors(outputs=CAMERA_OUTPUTS)


def default_camera(params: RobotParams) -> Sensors:
    """The camera of the analyses (``compare``'s bias and camera scenarios, ``robust
    --camera``).

    Markers at the centre of mass and the flywheel (z1 = a, z2 = l), 3 m away, 400
    image units per metre, misaligned by delta2 = 1 mrad, delta3 = 0.5 mrad (alpha
    bias -1 mrad, beta bias 15 mrad); 2 % scale errors on alpha, beta, 1 % on phi';
    image noise 0.02 units (sigma_alpha = 0.16 mrad, sigma_beta = 1.4 mrad) and encoder
    noise 0.01 rad/s; :data:`CAMERA_RATE` frames a second, :data:`CAMERA_DELAY` frame
    of latency.
    """
    return Sensors(
        camera=CameraSetup(z1=params.a, z2=params.l, h=3.0, k=400.0, delta2=1e-3, delta3=5e-4),
        errors=MeasurementErrors(dp_alpha=0.02, dp_beta=0.02, dpbar_phi=0.01),
        noise_std=0.02,
        encoder_noise_std=0.01,
        rate=CAMERA_RATE,
        delay=CAMERA_DELAY,
    )


def camera_sensors(
    *,
    geometry: Sequence[float] = ALIGNED_CAMERA,
    deltas: Sequence[float] = (0.0, 0.0, 0.0),
    bias: Sequence[float] = (0.0, 0.0),
    scale: Sequence[float] = (0.0, 0.0),
    noise_std: float = 0.0,
    encoder_noise_std: float = 0.0,
) -> Sensors:
    """A camera of section 6 from its numbers.

    Parameters
    ----------
    geometry
        z'_1, z'_2 (marker heights, m), h (distance, m), k (image units per metre).
    deltas
        Misalignment delta1, delta2, delta3, rad.
    bias
        Constant errors d_alpha, d_beta, rad.
    scale
        Proportional errors dp_alpha, dp_beta.
    noise_std, encoder_noise_std
        Image noise (image units) and encoder noise (rad/s).

    Raises
    ------
    ParameterError
        Its ``field`` names the part that is wrong: ``geometry``, ``deltas``, ``bias``,
        ``scale``, ``noise_std`` or ``encoder_noise_std``.
    """
    z1, z2, h, k = geometry
    d1, d2, d3 = deltas
    part = "geometry"
    try:
        CameraSetup(z1=z1, z2=z2, h=h, k=k)
        part = "deltas"
        camera = CameraSetup(z1=z1, z2=z2, h=h, k=k, delta1=d1, delta2=d2, delta3=d3)
        part = "scale"
        errors = MeasurementErrors(
            d_alpha=bias[0], d_beta=bias[1], dp_alpha=scale[0], dp_beta=scale[1]
        )
    except ParameterError as err:
        raise ParameterError(str(err), field=part) from None
    return Sensors(
        camera=camera, errors=errors, noise_std=noise_std, encoder_noise_std=encoder_noise_std
    )


def told_std(sensors: Sensors, params: RobotParams) -> list[float] | None:
    """The noise of each output an estimator of ``sensors`` is told: their
    :meth:`Sensors.output_std`, at least :data:`STD_FLOOR`; None for exact sensors of
    the whole reduced state (nothing to estimate)."""
    outputs = sensors.measured()
    if outputs == REDUCED_STATE_NAMES and not getattr(sensors, "noisy", False):
        return None
    std = sensors.output_std(params)
    return np.maximum(std, [_FLOOR.get(o, STD_FLOOR[2]) for o in outputs]).tolist()


def loop_controller(
    name: str,
    params: RobotParams,
    sensors: Sensors,
    sampling: Sampling,
    *,
    gains: ArrayLike | None = None,
    estimator: str | None = None,
    reference: Any = None,
    option: str = "controller",
) -> Any:
    """The controller of :func:`~equilibrist.sim.loop.simulate_loop` for these sensors.

    :func:`~equilibrist.registry.make_controller` on what the sensors deliver
    (:meth:`Sensors.measured`), told their noise (:meth:`Sensors.output_std`, at least
    :data:`STD_FLOOR`) when they measure part of the state.

    Parameters
    ----------
    name
        A registered controller.
    params
        The robot the controller is designed on.
    sensors
        What the controller measures.
    sampling
        The loop's rate, delay and quantization.
    gains
        Fixed gains k1..k5 of (4.3) instead of ``name``'s design.
    estimator
        For a linear law on part of the state: ``"robust"`` (default, :data:`ESTIMATOR`),
        ``"observer"`` or ``"fd"``.
    reference
        A trajectory to track (a :class:`~equilibrist.manoeuvre.Manoeuvre`); linear laws.
    option
        How the caller spells ``name`` in messages.
    """
    return make_controller(
        name,
        params,
        rate=sampling.rate,
        delay=sampling.delay,
        quantization=sampling.quantization,
        outputs=sensors.measured(),
        measurement_std=told_std(sensors, params),
        estimator=ESTIMATOR if estimator is None else estimator,
        gains=gains,
        reference=reference,
        option=option,
    )
