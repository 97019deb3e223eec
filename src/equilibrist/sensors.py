"""Sensor suites as data: what the robot measures, how often, how late and how badly.

A :class:`SensorSuite` names the sensors of one robot and travels as one object from the
robot file (its ``[sensors]`` table, :func:`suite_from_mapping`) or a preset name
(``--sensors NAME``, :func:`get_suite`) to the simulation, where :func:`measurement`
turns it into the :class:`~equilibrist.sim.measurement.Measurement` the sampled loop
calls and :meth:`SensorSuite.noise_std` into the noise levels an estimator is told.

Components (each a frozen, validated dataclass):

* :class:`Camera` - the fixed camera of section 6: frame rate, latency in whole frames
  (the loop's delay), white noise on the alpha and beta it estimates, and its
  misalignment delta1..delta3 (the biases of section 6 through (6.2)-(6.4));
* :class:`Encoder` - the motor encoder: phi' from the difference of the counts of the
  flywheel angle over a frame (resolution 2 pi / (counts_per_rev |gamma| T)) plus white
  noise;
* :class:`Gyro` - a board rate gyro measuring alpha' at the control rate: white noise of
  a density, a constant bias and a random-walk bias drift;
* :class:`StateNoise` - white noise on each of the five reduced states, for suites that
  measure the whole state (the ``ideal`` suite has none).

Presets (:data:`SUITES`):

``ideal``
    the whole reduced state, exactly, at the command's rate (what every figure assumed
    before these suites existed);
``camera``
    the section 6 camera at 100 frames/s with one frame of latency and the motor encoder;
``camera+gyro``
    the same plus a board rate gyro;
``noisy-state``
    the whole reduced state with gyro-class noise (1e-4 rad on the angles, 1e-3 rad/s
    on the rates) at the command's rate.

Where the default numbers come from (datasheet-class figures, not one product):

* camera noise 2.8e-4 rad on alpha and 1.7e-3 rad on beta: what an ``identify`` log of
  the default camera of :func:`equilibrist.compare.default_camera` shows (issue 20);
  the beta estimate is the noisier one because (6.4) divides the marker offset by 2 R;
* misalignment delta2 = 1 mrad, delta3 = 0.5 mrad, 3 m away: the camera ``compare``
  uses (alpha bias -1 mrad, beta bias about 15 mrad);
* encoder 4096 counts per motor revolution: a 1024-line optical quadrature encoder
  (e.g. the 500-2048 line range of hobby/industrial incremental encoders) read in x4
  mode; through the gear |gamma| = 10 that is 40960 counts per flywheel revolution,
  0.0153 rad/s of phi' resolution at 100 Hz; 1e-3 rad/s of white noise (timing jitter);
* gyro 1.75e-4 rad/s/sqrt(Hz) (0.01 deg/s/sqrt(Hz)), residual bias 1e-3 rad/s
  (0.06 deg/s after an at-rest calibration), bias drift 1e-4 rad/s/sqrt(s): the class of
  a consumer MEMS IMU (InvenSense/TDK and Bosch datasheets give 0.004-0.014
  deg/s/sqrt(Hz) and in-run bias instabilities of a few deg/h).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis.camera import CameraSetup, estimate_angles, image_points
from .errors import ParameterError, check_seed
from .model.linear import REDUCED_STATE_NAMES
from .params import RobotParams

__all__ = [
    "SUITES",
    "Camera",
    "Encoder",
    "Gyro",
    "SensorSuite",
    "StateNoise",
    "SuiteMeasurement",
    "get_suite",
    "load_suite",
    "measurement",
    "resolve_suite",
    "suite_from_mapping",
    "suite_names",
]


def _number(where: str, name: str, value: object, *, low: float = 0.0, strict: bool = False):
    ok = isinstance(value, int | float | np.floating) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and (value > low if strict else value >= low)
    if not ok:
        rel = ">" if strict else ">="
        raise ParameterError(
            f"{where}: `{name}` must be a finite number {rel} {low:g}: {value!r}",
            field=name,
            value=value,
        )
    return float(value)


def _check_fields(obj: Any, where: str, *, strict: tuple[str, ...] = ()) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.name in ("latency_frames", "counts_per_rev"):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 0:
                raise ParameterError(
                    f"{where}: `{f.name}` must be an integer >= 0: {v!r}", field=f.name, value=v
                )
            object.__setattr__(obj, f.name, int(v))
        elif f.name.startswith("delta") or f.name.endswith("_zero"):
            if not (isinstance(v, int | float) and not isinstance(v, bool) and abs(v) < 0.1):
                raise ParameterError(
                    f"{where}: `{f.name}` must be a small angle |.| < 0.1 rad: {v!r}",
                    field=f.name,
                    value=v,
                )
            object.__setattr__(obj, f.name, float(v))
        else:
            object.__setattr__(obj, f.name, _number(where, f.name, v, strict=f.name in strict))


@dataclass(frozen=True)
class Camera:
    """The fixed camera of section 6 (one frame of data per control sample).

    Attributes
    ----------
    rate
        Frame rate, Hz: the control rate of a camera loop.
    latency_frames
        Whole frames between exposure and the voltage taking effect (the loop's delay).
    alpha_noise, beta_noise
        Standard deviations of the white noise on the estimated alpha and beta, rad.
    distance
        h of (6.1): distance from the camera to the plane of motion, m.
    scale
        k of (6.2): image units per metre.
    delta1, delta2, delta3
        Misalignment of the camera (small rotations of (6.2), rad); the estimate
        assumes an aligned camera, so they leave the biases of section 6.
    alpha_zero, beta_zero
        Zero calibration, rad: subtracted from the estimated alpha and beta - what the
        camera reads with the robot held at the level pose (``equilibrist check`` of a
        clamped run prints them; :meth:`SensorSuite.zeroed` sets them for a model
        robot).  0: no calibration, the biases of section 6 stay.
    """

    rate: float = 100.0
    latency_frames: int = 1
    alpha_noise: float = 2.8e-4
    beta_noise: float = 1.7e-3
    distance: float = 3.0
    scale: float = 400.0
    delta1: float = 0.0
    delta2: float = 1e-3
    delta3: float = 5e-4
    alpha_zero: float = 0.0
    beta_zero: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, "[sensors.camera]", strict=("rate", "distance", "scale"))

    def setup(self, params: RobotParams) -> CameraSetup:
        """The (misaligned) :class:`~equilibrist.analysis.camera.CameraSetup`, markers at
        the centre of mass (z1 = a) and the flywheel (z2 = l)."""
        return CameraSetup(
            z1=params.a,
            z2=params.l,
            h=self.distance,
            k=self.scale,
            delta1=self.delta1,
            delta2=self.delta2,
            delta3=self.delta3,
        )


@dataclass(frozen=True)
class Encoder:
    """The motor encoder: phi' from counts differenced over a sample.

    Attributes
    ----------
    counts_per_rev
        Counts per *motor* revolution (0: an ideal, continuous encoder).
    noise
        Standard deviation of white noise on the phi' estimate, rad/s.
    """

    counts_per_rev: int = 4096
    noise: float = 1e-3

    def __post_init__(self) -> None:
        _check_fields(self, "[sensors.encoder]")

    def step(self, params: RobotParams) -> float:
        """One count in flywheel angle, rad: 2 pi / (counts_per_rev |gamma|); 0 if ideal."""
        if self.counts_per_rev == 0:
            return 0.0
        return 2.0 * math.pi / (self.counts_per_rev * abs(params.gamma))


@dataclass(frozen=True)
class Gyro:
    """A board rate gyro measuring alpha' at the control rate.

    Attributes
    ----------
    noise_density
        White rate noise density, rad/s/sqrt(Hz); sampled at f with an anti-alias
        bandwidth f/2 it is a standard deviation noise_density sqrt(f/2) per sample.
    bias
        Constant bias (left after calibration), rad/s.
    bias_drift
        Random-walk bias drift, rad/s/sqrt(s) (b grows by bias_drift sqrt(T) N(0, 1)
        per sample).
    """

    noise_density: float = 1.75e-4
    bias: float = 1e-3
    bias_drift: float = 1e-4

    def __post_init__(self) -> None:
        _check_fields(self, "[sensors.gyro]")

    def std(self, rate: float) -> float:
        """Standard deviation of one sample's white noise at ``rate`` Hz, rad/s."""
        return self.noise_density * math.sqrt(rate / 2.0)


@dataclass(frozen=True)
class StateNoise:
    """White noise on a measured reduced state (rad, rad/s), one std per state."""

    alpha: float = 0.0
    beta: float = 0.0
    alpha_dot: float = 0.0
    beta_dot: float = 0.0
    phi_dot: float = 0.0

    def __post_init__(self) -> None:
        _check_fields(self, "[sensors.state_noise]")

    @property
    def std(self) -> NDArray[np.float64]:
        return np.array([getattr(self, n) for n in REDUCED_STATE_NAMES])


@dataclass(frozen=True)
class SensorSuite:
    """The sensors of one robot: either a camera (+ encoder, + gyro) or the whole state.

    Attributes
    ----------
    name
        The suite's name (a preset's, or the robot file's ``name``).
    camera
        The section 6 camera; None: the whole reduced state is measured
        (``state_noise``) at the command's rate.
    encoder
        The motor encoder of a camera suite (required with a camera).
    gyro
        A board rate gyro (camera suites only).
    state_noise
        Noise of a whole-state suite (no camera).

    Raises
    ------
    ParameterError
        For a combination that is not allowed, naming it.
    """

    name: str = "ideal"
    camera: Camera | None = None
    encoder: Encoder | None = None
    gyro: Gyro | None = None
    state_noise: StateNoise = field(default_factory=StateNoise)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ParameterError(f"[sensors] `name` must be a text: {self.name!r}", field="name")
        for attr, cls in (("camera", Camera), ("encoder", Encoder), ("gyro", Gyro)):
            v = getattr(self, attr)
            if v is not None and not isinstance(v, cls):
                raise ParameterError(
                    f"[sensors] `{attr}` must be a {cls.__name__} or None, got {type(v).__name__}",
                    field=attr,
                )
        if not isinstance(self.state_noise, StateNoise):
            raise ParameterError(
                "[sensors] `state_noise` must be a StateNoise", field="state_noise"
            )
        if self.camera is None and (self.encoder is not None or self.gyro is not None):
            raise ParameterError(
                "[sensors] an `encoder` or `gyro` needs a `camera` (without one the whole "
                "state is measured: use `state_noise`)",
                field="camera",
            )
        if self.camera is not None and self.encoder is None:
            raise ParameterError(
                "[sensors] a camera suite needs an `encoder` for phi' ([sensors.encoder])",
                field="encoder",
            )
        if self.camera is not None and np.any(self.state_noise.std > 0):
            raise ParameterError(
                "[sensors] `state_noise` is for whole-state suites; a camera suite's noise "
                "is its camera's, encoder's and gyro's",
                field="state_noise",
            )

    @property
    def full_state(self) -> bool:
        """Whether the suite measures the whole reduced state (no camera)."""
        return self.camera is None

    @property
    def outputs(self) -> tuple[str, ...]:
        """The measured columns, in :data:`~equilibrist.model.linear.REDUCED_STATE_NAMES`
        order."""
        if self.camera is None:
            return REDUCED_STATE_NAMES
        return (
            ("alpha", "beta", "alpha_dot", "phi_dot") if self.gyro else ("alpha", "beta", "phi_dot")
        )

    @property
    def noisy(self) -> bool:
        """Whether any measurement has noise (or quantization)."""
        if self.camera is None:
            return bool(np.any(self.state_noise.std > 0))
        return True

    @property
    def rate(self) -> float | None:
        """Frame rate the suite imposes on the loop, Hz (None: the loop's own)."""
        return None if self.camera is None else self.camera.rate

    @property
    def delay(self) -> int | None:
        """Latency the suite imposes on the loop, samples (None: the loop's own)."""
        return None if self.camera is None else self.camera.latency_frames

    @property
    def kind(self) -> str:
        """``"camera"`` or ``"ideal"`` (as :class:`equilibrist.scenarios.Sensors`)."""
        return "ideal" if self.camera is None else "camera"

    # -- the interface of equilibrist.scenarios.Sensors, so a suite goes where they go --
    def measurement(self, params: RobotParams, *, seed: int | None = 0) -> SuiteMeasurement:
        """The loop's measurement of this suite on ``params`` (:func:`measurement`);
        a whole-state suite needs the loop's rate, so it is measured at the camera's or,
        without one, at 1 kHz unless built with :func:`measurement` directly."""
        return measurement(params, self, rate=self.rate or 1000.0, seed=0 if seed is None else seed)

    def measured(self) -> tuple[str, ...]:
        """The columns the controller receives (:attr:`outputs`)."""
        return self.outputs

    def output_std(self, params: RobotParams, rate: float | None = None) -> NDArray[np.float64]:
        """Noise of each output (:meth:`noise_std`) at ``rate`` (default: the suite's)."""
        return self.noise_std(params, rate or self.rate or 1000.0)

    def static_errors(self, params: RobotParams) -> Any:
        """The constant errors at the upright pose as section 6's
        :class:`~equilibrist.analysis.camera.MeasurementErrors` (the misalignment biases;
        the gyro's bias on alpha')."""
        from .analysis.camera import MeasurementErrors

        if self.camera is None:
            return MeasurementErrors()
        b = SuiteMeasurement(params, self).static_bias()
        return MeasurementErrors(
            d_alpha=float(b[0]),
            d_beta=float(b[1]),
            dbar_alpha=float(b[2]) if self.gyro is not None else 0.0,
        )

    def zeroed(self, params: RobotParams) -> SensorSuite:
        """The suite with its camera zero-calibrated on ``params``: ``alpha_zero`` and
        ``beta_zero`` set to what the camera reads, without noise, with the robot at the
        level pose (what ``equilibrist check`` measures on a clamped run of the built
        robot, to its standard error).  A suite without a camera is returned as it is.

        The misalignment's biases of section 6 then vanish at the level pose (to first
        order near it), and with them the constant voltage and flywheel speed they
        cost (E4; docs/sensors.md).

        Examples
        --------
        >>> from equilibrist import RobotParams
        >>> s = get_suite("camera").zeroed(RobotParams())
        >>> round(s.camera.beta_zero, 4), s.name
        (0.015, 'camera-zeroed')
        >>> bool(abs(s.static_errors(RobotParams()).d_beta) < 1e-12)
        True
        """
        from dataclasses import replace

        if self.camera is None:
            return self
        raw = replace(self, camera=replace(self.camera, alpha_zero=0.0, beta_zero=0.0))
        b = SuiteMeasurement(params, raw).static_bias()
        cam = replace(self.camera, alpha_zero=float(b[0]), beta_zero=float(b[1]))
        name = self.name if self.name.endswith("-zeroed") else f"{self.name}-zeroed"
        return replace(self, name=name, camera=cam)

    def engine_errors(self) -> Any:
        """None for the noise-free ``ideal`` suite (the engine measures it exactly).

        Raises
        ------
        ParameterError
            For a suite with noise or a camera: it runs in the Python loop.
        """
        if self.camera is None and not self.noisy:
            return None
        raise ParameterError(
            f"the compiled engine measures the whole reduced state exactly; the suite "
            f"{self.name!r} ({', '.join(self.outputs)}, with noise) runs in the Python loop",
            field="sensors",
        )

    def noise_std(self, params: RobotParams, rate: float) -> NDArray[np.float64]:
        """Standard deviation of each output's error at ``rate`` Hz (what an estimator is
        told): white noise, plus quantization q^2/6 of a counts difference (two
        independent roundings) for the encoder; the gyro's bias is not noise."""
        if self.camera is None:
            return self.state_noise.std
        c, e = self.camera, self.encoder
        assert e is not None
        q = e.step(params) * rate
        enc = math.sqrt(e.noise**2 + q * q / 6.0)
        out = [c.alpha_noise, c.beta_noise]
        if self.gyro is not None:
            out.append(self.gyro.std(rate))
        out.append(enc)
        return np.array(out)

    def to_toml(self) -> dict[str, Any]:
        """The suite as a ``[sensors]`` table (what :func:`suite_from_mapping` reads)."""
        out: dict[str, Any] = {"name": self.name}
        for attr in ("camera", "encoder", "gyro"):
            v = getattr(self, attr)
            if v is not None:
                out[attr] = {f.name: getattr(v, f.name) for f in fields(v)}
        if self.camera is None:
            out["state_noise"] = {n: getattr(self.state_noise, n) for n in REDUCED_STATE_NAMES}
        return out


#: Whole-state noise of the ``noisy-state`` preset: gyro-class figures (1e-4 rad on the
#: angles, 1e-3 rad/s on the rates; issue 20).
_GYRO_CLASS = StateNoise(1e-4, 1e-4, 1e-3, 1e-3, 1e-3)

#: The preset suites by name.
SUITES: dict[str, SensorSuite] = {
    "ideal": SensorSuite("ideal"),
    "camera": SensorSuite("camera", camera=Camera(), encoder=Encoder()),
    "camera+gyro": SensorSuite("camera+gyro", camera=Camera(), encoder=Encoder(), gyro=Gyro()),
    "noisy-state": SensorSuite("noisy-state", state_noise=_GYRO_CLASS),
}


def _check_names() -> None:
    from .names import SENSOR_SUITES

    assert tuple(SUITES) == SENSOR_SUITES, "names.SENSOR_SUITES must list the presets"


_check_names()


def suite_names() -> tuple[str, ...]:
    """The preset names, in table order."""
    return tuple(SUITES)


def get_suite(name: str, *, option: str = "sensors") -> SensorSuite:
    """The preset suite ``name``.

    Raises
    ------
    ParameterError
        Naming ``option``, the value and the presets.
    """
    suite = SUITES.get(name) if isinstance(name, str) else None
    if suite is None:
        raise ParameterError(
            f"`{option}` must be one of {', '.join(SUITES)}: {name!r}", field=option, value=name
        )
    return suite


_COMPONENTS = {"camera": Camera, "encoder": Encoder, "gyro": Gyro, "state_noise": StateNoise}


def suite_from_mapping(data: object, *, source: str = "[sensors]") -> SensorSuite:
    """A suite from a ``[sensors]`` table.

    ``preset`` (optional, default ``ideal``) names the suite the table starts from;
    ``name`` names the result (default: the preset's); sub-tables ``camera``,
    ``encoder``, ``gyro``, ``state_noise`` override single fields of the preset's
    components (a component the preset lacks starts from its defaults), and
    ``gyro = false`` removes a preset's gyro.  Unknown keys are refused.

    Raises
    ------
    ParameterError
        One line naming the file, the key, the value and what is allowed.

    Examples
    --------
    >>> s = suite_from_mapping({"preset": "camera", "camera": {"rate": 50.0}})
    >>> s.camera.rate, s.camera.latency_frames, s.name
    (50.0, 1, 'camera')
    """
    if not isinstance(data, Mapping):
        raise ParameterError(f"{source}: [sensors] must be a table, got {data!r}", field="sensors")
    allowed = {"name", "preset", *_COMPONENTS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ParameterError(
            f"{source}: unknown key [sensors] {unknown[0]!r}; allowed: "
            f"{', '.join(sorted(allowed))}",
            field=unknown[0],
        )
    preset = data.get("preset", "ideal")
    try:
        base = get_suite(preset, option="preset")
    except ParameterError as err:
        raise ParameterError(f"{source}: [sensors] {err}", field="preset", value=preset) from None
    kw: dict[str, Any] = {"name": data.get("name", base.name)}
    for key, cls in _COMPONENTS.items():
        if key not in data:
            continue
        table = data[key]
        if key == "gyro" and table is False:
            kw["gyro"] = None
            continue
        if not isinstance(table, Mapping):
            raise ParameterError(
                f"{source}: [sensors.{key}] must be a table of "
                f"{', '.join(f.name for f in fields(cls))}: {table!r}",
                field=key,
            )
        names = {f.name for f in fields(cls)}
        bad = sorted(set(table) - names)
        if bad:
            raise ParameterError(
                f"{source}: unknown key [sensors.{key}] {bad[0]!r}; allowed: "
                f"{', '.join(f.name for f in fields(cls))}",
                field=bad[0],
            )
        start = getattr(base, key) or cls()
        try:
            kw[key] = replace(start, **dict(table))
        except ParameterError as err:
            raise ParameterError(f"{source}: {err}", field=err.field, value=err.value) from None
    try:
        return replace(base, **kw)
    except ParameterError as err:
        raise ParameterError(f"{source}: {err}", field=err.field, value=err.value) from None


class SuiteMeasurement:
    """The :class:`~equilibrist.sim.measurement.Measurement` of a :class:`SensorSuite`.

    Camera suites, at every frame t_j = j T:

    * alpha, beta: the estimate (6.3)-(6.4) of the marker images (6.2) of the true pose
      through the misaligned camera, by an estimator that assumes it aligned (so the
      biases of section 6 appear), plus white noise ``alpha_noise``, ``beta_noise``;
    * alpha' (with a gyro): alpha' + b_j + noise_density sqrt(rate/2) N(0, 1), with
      b_0 = ``bias`` and b_{j+1} = b_j + bias_drift sqrt(T) N(0, 1);
    * phi': (n_j - n_{j-1}) q / T + noise, with n_j = floor(phi_j / q) the encoder count
      of the flywheel angle (q = :meth:`Encoder.step`) and n_{-1} the count one frame
      before the start (phi_0 - T phi'_0), so the first sample is a difference too.

    Whole-state suites: the reduced state plus white ``state_noise``.

    Parameters
    ----------
    params
        The robot the camera looks at (its R, a, l enter (6.1)-(6.4), its gamma the
        encoder's resolution in flywheel angle).
    suite
        The sensors.
    rate
        Control rate, Hz (a camera suite's own frame rate if None).
    seed
        Seed of the measurement's own generator, re-made by :meth:`reset`.
    """

    def __init__(
        self, params: RobotParams, suite: SensorSuite, *, rate: float | None = None, seed: int = 0
    ) -> None:
        if not isinstance(suite, SensorSuite):
            raise ParameterError(
                f"`suite` must be a SensorSuite, got {type(suite).__name__}", field="suite"
            )
        r = rate if suite.camera is None else suite.camera.rate
        if r is None:
            raise ParameterError(
                f"`rate` is needed for the whole-state suite {suite.name!r}", field="rate"
            )
        self.params, self.suite, self.rate = params, suite, _number("rate", "rate", r, strict=True)
        self.seed = check_seed(seed)
        self.outputs = suite.outputs
        self.period = 1.0 / self.rate
        if suite.camera is not None:
            self._setup = suite.camera.setup(params)
            self._assumed = self._setup.aligned()
        self.reset(0)

    def reset(self, n: int) -> None:
        """Re-seed the generator and forget the encoder count and the gyro bias."""
        self._rng = np.random.default_rng(self.seed)
        self._count: NDArray[np.float64] | None = None
        self._bias: NDArray[np.float64] | None = None

    def _angles(self, x: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """The aligned estimate (6.3)-(6.4) of the images (6.2) of the true pose, written
        out for speed (one frame of 10,000 robots in well under a millisecond); equal to
        :func:`~equilibrist.analysis.camera.estimate_angles` of
        :func:`~equilibrist.analysis.camera.image_points` to rounding (tested)."""
        c, R = self._setup, self.params.R
        a, b = x[:, 0], x[:, 1]
        sa, ca = np.sin(a), np.cos(a)
        x_o = -R * (a + sa - b * (1.0 + ca))  # (1.1)
        z_o = R * (1.0 + ca + b * sa)
        x1, x2 = x_o - c.z1 * sa, x_o - c.z2 * sa  # (6.1)
        z1, z2 = z_o + c.z1 * ca, z_o + c.z2 * ca
        d1, d2, d3, h, k = c.delta1, c.delta2, c.delta3, c.h, c.k
        ix1, ix2 = k * (x1 + d3 * h + d2 * z1), k * (x2 + d3 * h + d2 * z2)  # (6.2)
        iz1, iz2 = k * (-d2 * x1 - d1 * h + z1), k * (-d2 * x2 - d1 * h + z2)
        alpha = -np.arctan2(ix2 - ix1, iz2 - iz1)  # (6.3), camera assumed aligned
        X = (ix1 * c.z2 - ix2 * c.z1) / (k * (c.z2 - c.z1))  # (6.4)
        sh, ch = np.sin(alpha), np.cos(alpha)
        with np.errstate(invalid="ignore", divide="ignore"):
            beta = (X + R * (alpha + sh)) / (R * (1.0 + ch))
        return alpha, beta

    def _angles_reference(self, x: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """:meth:`_angles` by the general functions of :mod:`equilibrist.analysis.camera`."""
        im = image_points(self.params, self._setup, x[:, 0], x[:, 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            return estimate_angles(self.params, self._assumed, im)

    def __call__(self, t: float, state: NDArray[np.float64]) -> NDArray[np.float64]:
        """What the suite gives at ``t`` for the true states ``(n, 6)``: ``(n, m)``."""
        x = np.asarray(state, dtype=float)
        n, s = x.shape[0], self.suite
        if s.camera is None:
            y = x[:, [0, 1, 3, 4, 5]].copy()
            std = s.state_noise.std
            if np.any(std > 0):
                y += std * self._rng.standard_normal(y.shape)
            return y
        c, e = s.camera, s.encoder
        assert e is not None
        cols = []
        alpha, beta = self._angles(x)
        cols.append(alpha - c.alpha_zero + c.alpha_noise * self._rng.standard_normal(n))
        cols.append(beta - c.beta_zero + c.beta_noise * self._rng.standard_normal(n))
        if s.gyro is not None:
            g = s.gyro
            if self._bias is None:
                self._bias = np.full(n, g.bias)
            cols.append(x[:, 3] + self._bias + g.std(self.rate) * self._rng.standard_normal(n))
            self._bias = self._bias + g.bias_drift * math.sqrt(self.period) * (
                self._rng.standard_normal(n)
            )
        q = e.step(self.params)
        if q > 0.0:
            count = np.floor(x[:, 2] / q)
            if self._count is None:
                self._count = np.floor((x[:, 2] - self.period * x[:, 5]) / q)
            phi_dot = (count - self._count) * (q / self.period)
            self._count = count
        else:
            phi_dot = x[:, 5].copy()
        cols.append(phi_dot + e.noise * self._rng.standard_normal(n))
        return np.column_stack(cols)

    def static_bias(self) -> NDArray[np.float64]:
        """The constant error of each output at the upright robot, without noise: the
        camera's misalignment biases of section 6 and the gyro's bias."""
        if self.suite.camera is None:
            return np.zeros(5)
        a, b = self._angles(np.zeros((1, 6)))
        c = self.suite.camera
        out = [float(a[0]) - c.alpha_zero, float(b[0]) - c.beta_zero]
        if self.suite.gyro is not None:
            out.append(self.suite.gyro.bias)
        out.append(0.0)
        return np.array(out)

    def __repr__(self) -> str:
        return (
            f"SuiteMeasurement(suite={self.suite.name!r}, rate={self.rate!r}, seed={self.seed!r})"
        )


def measurement(
    params: RobotParams, suite: SensorSuite, *, rate: float | None = None, seed: int = 0
) -> SuiteMeasurement:
    """The measurement of ``suite`` on ``params`` (:class:`SuiteMeasurement`): the one
    place a suite becomes what the sampled loop calls."""
    return SuiteMeasurement(params, suite, rate=rate, seed=seed)


def load_suite(path: Any) -> SensorSuite | None:
    """The suite of a robot file's ``[sensors]`` table, or None if it has none.

    Raises
    ------
    ParameterError
        For an unreadable file or an invalid table (one line naming the file and key).
    """
    from pathlib import Path

    from .params import read_toml

    data = read_toml(path)
    if "sensors" not in data:
        return None
    return suite_from_mapping(data["sensors"], source=str(Path(path)))


def resolve_suite(name: str, params_path: Any = None, *, option: str = "--sensors") -> SensorSuite:
    """The suite a command's ``--sensors NAME`` names: a preset, or ``file`` for the
    ``[sensors]`` table of the robot file ``params_path``.

    Raises
    ------
    ParameterError
        For an unknown name, ``file`` without a robot file or without the table.
    """
    if name == "file":
        suite = None if params_path is None else load_suite(params_path)
        if suite is None:
            where = "no --params file" if params_path is None else f"{str(params_path)!r}"
            raise ParameterError(
                f"`{option}` file needs a robot file with a [sensors] table: {where} has none",
                field=option,
                value=name,
            )
        return suite
    if name not in SUITES:
        raise ParameterError(
            f"`{option}` must be one of {', '.join(SUITES)} or file: {name!r}",
            field=option,
            value=name,
        )
    return SUITES[name]
