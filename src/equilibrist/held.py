"""The held-robot run: the board held level in a soft clamp, a small voltage pulse.

Before a balancing robot's first closed-loop run, the signs and zeros of its voltage,
encoder, camera and angle estimates must agree with the model; a single wrong sign
throws it to the floor.  This module simulates (and defines) the short run that
:mod:`equilibrist.check` reads to decide that:

1. the board is held level (alpha = beta = 0, checked with a spirit level, the rod
   above the cylinder's contact) in a clamp with rubber pads: a torsional spring and
   damper on alpha and on the roll beta, stiff enough to hold against gravity, soft
   enough to let the motor's reaction tilt the board by a few milliradians;
2. for ``off`` seconds the drive is disabled (bridge off: no torque, the flywheel at
   rest) - the sensors' zeros;
3. the drive is enabled at 0 V for ``settle`` seconds - a voltage offset of the bridge
   shows as a flywheel speed c1 u_b / c2;
4. a doublet: +``amplitude`` u0 for ``pulse`` seconds, then -``amplitude`` u0 for as
   long, then 0 V to the end (``tail`` seconds) - the signs: the flywheel's speed
   follows c1 u, the board reacts through a_alphaphi (1.6), the camera sees it (6.2).

The mechanics is (1.6) with (4.1) and the clamp's generalized forces
Q_alpha = -K_alpha alpha - D_alpha alpha', Q_beta = -K_beta beta - D_beta beta' on the
first two rows, sampled exactly (zero-order hold) on its linearization about the level
pose (or integrated by RK4, :func:`held_states`), the voltage held over each sample
period.  The clamp's stiffness is a multiple of the gravity stiffness
(g/R) b (alpha) and (g/R) c (beta), and its damping a fraction of critical for the
upright inertias 4b + d and 4c + e of (2.2).

:class:`Faults` are the mistakes of a built robot, applied where they happen: a
reversed or offset voltage reaches the motor, a reversed or offset encoder, angle
estimates of the wrong sign or zero, a mirrored or misaligned camera (the deltas of
section 6).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numpy.typing import NDArray

from .analysis.camera import CameraSetup, estimate_angles, image_points
from .errors import ParameterError, check_seed
from .names import HELD_FAULTS
from .params import RobotParams
from .runlog import RunLog

__all__ = [
    "FAULTS",
    "Faults",
    "HeldRun",
    "held_camera",
    "held_states",
    "held_voltage",
    "simulate_held",
]

#: The single faults (``--fault NAME[=VALUE]``, :data:`equilibrist.names.HELD_FAULTS`)
#: and their default size.
FAULTS: dict[str, float] = {
    "voltage-sign": -1.0,
    "voltage-offset": 0.3,  # V
    "encoder-sign": -1.0,
    "encoder-offset": 0.2,  # rad/s
    "alpha-sign": -1.0,
    "alpha-offset": 0.01,  # rad
    "beta-sign": -1.0,
    "beta-offset": 0.05,  # rad
    "camera-mirror": -1.0,
    "camera-delta1": 0.01,  # rad
    "camera-delta2": 0.01,  # rad
    "camera-delta3": 0.01,  # rad
}
assert tuple(FAULTS) == HELD_FAULTS


@dataclass(frozen=True)
class HeldRun:
    """The schedule and clamp of the held-robot run (see the module docstring).

    Attributes
    ----------
    rate
        Sample rate, Hz.
    off, settle, pulse, tail
        Durations of the phases, s.
    amplitude
        Pulse voltage as a fraction of u0.
    stiffness
        Clamp stiffness as a multiple of the gravity stiffness (alpha: (g/R) b;
        beta: (g/R) c).
    damping
        Clamp damping as a fraction of critical.
    substeps
        RK4 steps per sample.
    """

    rate: float = 200.0
    off: float = 1.0
    settle: float = 1.0
    pulse: float = 0.25
    tail: float = 1.5
    amplitude: float = 0.2
    stiffness: float = 4.0
    damping: float = 0.5
    substeps: int = 5

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if (
                isinstance(v, bool)
                or not isinstance(v, int | float)
                or not math.isfinite(v)
                or v <= 0
            ):
                raise ParameterError(
                    f"`{f.name}` must be a finite number > 0: {v!r}", field=f.name, value=v
                )
        if self.amplitude > 1.0:
            raise ParameterError(
                f"`amplitude` must be at most 1 (a fraction of u0): {self.amplitude!r}",
                field="amplitude",
                value=self.amplitude,
            )
        if self.stiffness <= 1.0:
            raise ParameterError(
                f"`stiffness` must be > 1 (times the gravity stiffness, or the clamp cannot "
                f"hold the board): {self.stiffness!r}",
                field="stiffness",
                value=self.stiffness,
            )

    @property
    def bridge_on(self) -> float:
        """Time the drive is enabled, s."""
        return self.off

    @property
    def pulse_start(self) -> float:
        """Time the doublet starts, s."""
        return self.off + self.settle

    @property
    def duration(self) -> float:
        return self.off + self.settle + 2.0 * self.pulse + self.tail

    def clamp(self, params: RobotParams) -> tuple[float, float, float, float]:
        """K_alpha, D_alpha, K_beta, D_beta of the clamp for ``params``."""
        p = params
        k_a = self.stiffness * p.g * p.b / p.R
        k_b = self.stiffness * p.g * p.c / p.R
        i_a, i_b = p.a_alphaalpha, p.a_betabeta
        d_a = 2.0 * self.damping * math.sqrt((k_a - p.g * p.b / p.R) * i_a)
        d_b = 2.0 * self.damping * math.sqrt(k_b * i_b)
        return k_a, d_a, k_b, d_b

    def meta(self) -> dict[str, float]:
        """The schedule as log metadata (what :mod:`equilibrist.check` reads)."""
        return {
            "held_" + k: float(v) for k, v in asdict(self).items() if k not in ("rate", "substeps")
        } | {"bridge_on": self.bridge_on, "pulse_start": self.pulse_start}


@dataclass(frozen=True)
class Faults:
    """Mistakes of a built robot (all off by default; see :data:`FAULTS`).

    Attributes
    ----------
    voltage_sign, encoder_sign, alpha_sign, beta_sign
        +1 or -1: motor leads, encoder channels, angle estimates reversed.
    voltage_offset
        V the bridge adds to every commanded voltage once enabled.
    encoder_offset
        rad/s added to the encoder's phi'.
    alpha_offset, beta_offset
        rad added to the angle estimates.
    camera_mirror
        -1: the image's x'' runs the other way (a mirrored camera).
    camera_delta1, camera_delta2, camera_delta3
        The camera's misalignment (section 6).
    """

    voltage_sign: float = 1.0
    voltage_offset: float = 0.0
    encoder_sign: float = 1.0
    encoder_offset: float = 0.0
    alpha_sign: float = 1.0
    alpha_offset: float = 0.0
    beta_sign: float = 1.0
    beta_offset: float = 0.0
    camera_mirror: float = 1.0
    camera_delta1: float = 0.0
    camera_delta2: float = 0.0
    camera_delta3: float = 0.0

    @classmethod
    def one(cls, name: str, value: float | None = None) -> Faults:
        """The single fault ``name`` of :data:`FAULTS` (its default size unless ``value``)."""
        if name not in FAULTS:
            raise ParameterError(
                f"`fault` must be one of {', '.join(FAULTS)}: {name!r}", field="fault", value=name
            )
        v = FAULTS[name] if value is None else float(value)
        if name.endswith(("-sign", "-mirror")) and v not in (1.0, -1.0):
            raise ParameterError(f"`{name}` must be +1 or -1: {v!r}", field=name, value=v)
        return cls(**{name.replace("-", "_"): v})


def held_camera(params: RobotParams) -> CameraSetup:
    """The camera of the held run: markers at a and l, 3 m away, 400 units per metre."""
    return CameraSetup(z1=params.a, z2=params.l, h=3.0, k=400.0)


def held_voltage(run: HeldRun, u0: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sample times and commanded voltages of the run's schedule."""
    n = round(run.duration * run.rate)
    t = np.arange(n) / run.rate
    u = np.zeros(n)
    a = run.amplitude * u0
    u[(t >= run.pulse_start) & (t < run.pulse_start + run.pulse)] = a
    u[(t >= run.pulse_start + run.pulse) & (t < run.pulse_start + 2 * run.pulse)] = -a
    return t, u


def _held_rhs(p: RobotParams, clamp, x: NDArray, u: NDArray, on: bool) -> NDArray:
    from .model.dynamics import force_vector, mass_matrix

    k_a, d_a, k_b, d_b = clamp
    Q = p.c1 * u - p.c2 * x[:, 5] if on else np.zeros(x.shape[0])
    F = force_vector(p, x, Q)
    F[:, 0] -= k_a * x[:, 0] + d_a * x[:, 3]
    F[:, 1] -= k_b * x[:, 1] + d_b * x[:, 4]
    acc = np.linalg.solve(mass_matrix(p, x), F[..., None])[..., 0]
    return np.concatenate([x[:, 3:], acc], axis=1)


def _sampled(params: RobotParams, run: HeldRun, on: bool) -> tuple[NDArray, NDArray]:
    """(A_d, B_d) of the zero-order-hold sampling of the linearization about rest."""
    from scipy.linalg import expm

    clamp = run.clamp(params)
    h = 1e-7
    X = np.vstack([h * np.eye(6), -h * np.eye(6), np.zeros((2, 6))])
    U = np.zeros(14)
    U[12], U[13] = h, -h
    F = _held_rhs(params, clamp, X, U, on)
    A = (F[:6] - F[6:12]).T / (2 * h)
    B = (F[12] - F[13]) / (2 * h)
    big = np.zeros((7, 7))
    big[:6, :6], big[:6, 6] = A, B
    E = expm(big / run.rate)
    return E[:6, :6], E[:6, 6]


def held_states(
    params: RobotParams,
    run: HeldRun,
    u_applied: NDArray[np.float64],
    *,
    method: str = "linear",
) -> NDArray[np.float64]:
    """True states (n, 6) at the samples of the run under the voltages ``u_applied``
    (what the motor got, per sample, held over the sample period); the drive is off
    before ``run.bridge_on``.

    ``method="linear"`` (default): the exact zero-order-hold sampling of (1.6) with the
    clamp linearized about the level pose - the held board moves by milliradians, where
    the neglected terms are O(alpha^2) (against ``"rk4"``, the nonlinear model by RK4 at
    ``run.substeps`` steps per sample, within 1e-3 of the response, tested).
    """
    u_applied = np.asarray(u_applied, dtype=float)
    n = u_applied.shape[0]
    out = np.zeros((n, 6))
    if method == "linear":
        mats = {on: _sampled(params, run, on) for on in (False, True)}
        x = np.zeros(6)
        for j in range(n):
            out[j] = x
            Ad, Bd = mats[j / run.rate >= run.bridge_on - 1e-12]
            x = Ad @ x + Bd * u_applied[j]
        return out
    if method != "rk4":
        raise ParameterError(f"`method` must be linear or rk4: {method!r}", field="method")
    dt = 1.0 / (run.rate * run.substeps)
    clamp = run.clamp(params)
    x = np.zeros((1, 6))
    for j in range(n):
        out[j] = x[0]
        on = j / run.rate >= run.bridge_on - 1e-12
        u = u_applied[j : j + 1]
        for _ in range(run.substeps):
            k1 = _held_rhs(params, clamp, x, u, on)
            k2 = _held_rhs(params, clamp, x + 0.5 * dt * k1, u, on)
            k3 = _held_rhs(params, clamp, x + 0.5 * dt * k2, u, on)
            k4 = _held_rhs(params, clamp, x + dt * k3, u, on)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out


def simulate_held(
    params: RobotParams,
    run: HeldRun | None = None,
    *,
    faults: Faults | None = None,
    camera: CameraSetup | None = None,
    noise_std: float = 0.02,
    encoder_noise_std: float = 0.01,
    seed: int = 0,
) -> RunLog:
    """The log of a held-robot run of the robot ``params`` with ``faults``.

    Columns: t, u (the commanded voltage, as the robot's software logs it), alpha, beta
    (the estimates (6.3)-(6.4) of the image points with the camera assumed aligned,
    then the angle faults), phi_dot (the encoder), x1, z1, x2, z2 (the image points);
    the metadata hold the camera geometry, the schedule (``bridge_on``,
    ``pulse_start``, ...) and ``angles = "camera"`` (the estimates come from these
    images).

    Parameters
    ----------
    params
        The (true) robot.
    run
        Schedule and clamp (default :class:`HeldRun`).
    faults
        The robot's mistakes (default none).
    camera
        Geometry of the camera (default :func:`held_camera`); its deltas are replaced
        by the faults'.
    noise_std, encoder_noise_std
        Noise of the image coordinates (image units) and of the encoder (rad/s).
    seed
        Seed of the noise.
    """
    run = HeldRun() if run is None else run
    f = Faults() if faults is None else faults
    geo = held_camera(params) if camera is None else camera
    true_cam = CameraSetup(
        z1=geo.z1,
        z2=geo.z2,
        h=geo.h,
        k=geo.k,
        delta1=f.camera_delta1,
        delta2=f.camera_delta2,
        delta3=f.camera_delta3,
    )
    rng = np.random.default_rng(check_seed(seed))
    t, u_cmd = held_voltage(run, params.u0)
    on = t >= run.bridge_on - 1e-12
    u_applied = np.where(on, f.voltage_sign * u_cmd + f.voltage_offset, 0.0)
    x = held_states(params, run, u_applied)
    im = image_points(params, true_cam, x[:, 0], x[:, 1])
    im = im + noise_std * rng.standard_normal(im.shape)
    im[..., 0] *= f.camera_mirror
    alpha, beta = estimate_angles(params, geo.aligned(), im)
    phi_dot = x[:, 5] + encoder_noise_std * rng.standard_normal(t.shape)
    cols = {
        "t": t,
        "u": u_cmd,
        "alpha": f.alpha_sign * alpha + f.alpha_offset,
        "beta": f.beta_sign * beta + f.beta_offset,
        "phi_dot": f.encoder_sign * phi_dot + f.encoder_offset,
        "x1": im[:, 0, 0],
        "z1": im[:, 0, 1],
        "x2": im[:, 1, 0],
        "z2": im[:, 1, 1],
    }
    for i, name in enumerate(("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")):
        cols["true_" + name] = x[:, i]
    meta = {
        "source": "equilibrist check --simulate (held robot)",
        "z1": geo.z1,
        "z2": geo.z2,
        "h": geo.h,
        "k": geo.k,
        "angles": "camera",
        **run.meta(),
    }
    return RunLog.from_arrays(cols, rate=run.rate, **meta)
