"""Robust output feedback: gains and observer designed together over the tolerance.

A camera gives alpha, beta and the encoder phi' at the frame rate, a frame late, with
noise; the law (4.3) needs alpha' and beta' too, so an observer estimates them
(:class:`~equilibrist.sim.controllers.ObserverFeedback`, the "current" Kalman filter of
the linear voltage plant (3.1) + (4.2) sampled with zero-order hold).  Designed for the
nominal robot only, the observer is what breaks first off it: its model predicts the
swing of the robot in the file, and at +-20 % on the twelve uncertain parameters only
5-39 % of the robots' sampled, delayed output-feedback loops are linearly stable with the
``robust`` gains (issue 20; it also explains the nonlinear runs, 26-35 % held at +-10 %).

This module designs the estimator as part of the law.  The closed loop of one robot r
with the observer of the nominal model (A, B), the gains k and one sample of delay is
linear in z_j = (x_j, x-bar_j, u_j) (u_j the voltage applied over [t_j, t_{j+1}), the
command of the previous sample):

    x_{j+1} = A_r x_j + B_r u_j,
    x-hat_j = x-bar_j + M (C x_j + v_j - C x-bar_j),
    x-bar_{j+1} = A x-hat_j + B u_j,        u_{j+1} = k . x-hat_j,

(:func:`loop_matrices`).  Over ``n_train`` robots drawn from the tolerance
(:func:`~equilibrist.tolerance.sample_robots`, common to every candidate) a candidate is
scored by the spectral radius of each robot's matrix and the voltage RMS the sensor
noise v causes (the discrete Lyapunov equation, :func:`noise_rms`), and the parameters -
the five gains (k = k_c exp(theta), the sampled ``robust`` gains as centre) and the
filter's tuning (the voltage disturbance ``process_std`` and the unmodelled accelerations
``acceleration_std`` of :class:`~equilibrist.sim.controllers.ObserverFeedback`, which is
how model error over the tolerance enters the filter) - minimize

    mean_r softplus((rho_r - 0.995) / 0.002) + 0.3 mean_r softplus(log(V_r / 0.4) / 0.3)

with Nelder-Mead: stability of every training robot first, then a voltage RMS under
noise near 0.4 V.  The nonlinear, sampled, delayed, saturated loop with the noise then
judges the result on held-out robots (``benchmarks/bench_feedback.py``,
docs/sensors.md).  Only the linear algebra lives here (the design layer imports no
simulation).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import cont2discrete

from ..errors import DesignError, ParameterError
from ..model.linear import REDUCED_STATE_NAMES, voltage_state_space
from ..params import RobotParams

__all__ = [
    "CAMERA_DESIGN",
    "CAMERA_DESIGN_LINEAR",
    "ROBUST_FILTER",
    "OutputFeedbackDesign",
    "design_output_feedback",
    "discrete_plant",
    "loop_matrices",
    "noise_rms",
    "output_matrix",
    "score",
    "shipped_design",
    "store_design",
    "stored_design",
]


@dataclass(frozen=True)
class OutputFeedbackDesign:
    """Gains and observer tuning of a robust output-feedback law.

    Attributes
    ----------
    gains
        k1..k5 of (4.3), V per SI unit.
    process_std
        Voltage disturbance of the Kalman filter, V.
    acceleration_std
        Unmodelled accelerations of alpha, beta, phi of the filter, rad/s^2.
    rate, delay, outputs, measurement_std
        The loop it is designed for: control rate (Hz), delay (samples), measured
        columns and their noise levels.
    tolerance
        What it was designed over (a description, e.g. ``"+-20 % uniform on 12
        parameters"``).
    score
        Training figures: share of training robots whose linear loop is stable, worst
        spectral radius, nominal noise voltage RMS (V).
    """

    gains: tuple[float, ...]
    process_std: float
    acceleration_std: tuple[float, float, float]
    rate: float
    delay: int
    outputs: tuple[str, ...]
    measurement_std: tuple[float, ...]
    tolerance: str = ""
    score: tuple[float, float, float] = (math.nan, math.nan, math.nan)

    def observer_options(self) -> dict[str, Any]:
        """Keyword options of :class:`~equilibrist.sim.controllers.ObserverFeedback`."""
        return {
            "rate": self.rate,
            "delay": self.delay,
            "outputs": self.outputs,
            "measurement_std": np.array(self.measurement_std),
            "process_std": self.process_std,
            "acceleration_std": np.array(self.acceleration_std),
        }

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


#: The linear-scored design for the section 7 robot and the ``camera`` suite (100 Hz, one
#: frame, noise 2.8e-4 rad, 1.7e-3 rad, 1e-3 rad/s on alpha, beta, phi'), over +-20 %
#: uniform on :data:`~equilibrist.design.robust.ROBUST_PARAMETERS`:
#: ``design_output_feedback(RobotParams(), default_tolerances(), ...)`` with 150
#: training robots (seed 11), Nelder-Mead from the sampled robust gains (850 s on the
#: 2-core machine before the batched score; training: 98.7 % of robots linearly stable,
#: worst spectral radius 1.0066, nominal noise voltage 0.39 V RMS).  The start of
#: :data:`CAMERA_DESIGN`; its filter tuning is the registry's default robust filter
#: (:data:`ROBUST_FILTER`).
CAMERA_DESIGN_LINEAR = OutputFeedbackDesign(
    gains=(
        -1346.62677093419,
        68.38153543555627,
        -574.866264222051,
        48.563181340522526,
        -1.4295333342270318,
    ),
    process_std=0.3 * math.exp(0.3495498134743536),
    acceleration_std=(
        math.exp(-3.492275851174096),
        math.exp(-3.53428119158455),
        math.exp(-1.1344987781321738),
    ),
    rate=100.0,
    delay=1,
    outputs=("alpha", "beta", "phi_dot"),
    measurement_std=(2.8e-4, 1.7e-3, 1e-3),
    tolerance="+-20 % uniform on M, m, J, J_m, J_u, J0, m0, c1, c2, l, a, R",
    score=(0.9868, 1.0066, 0.39),
)

#: The filter tuning (voltage disturbance, V; unmodelled accelerations, rad/s^2) of the
#: registry's default robust filter for any linear law on a partial measurement: the
#: tuning of :data:`CAMERA_DESIGN_LINEAR`.
ROBUST_FILTER: tuple[float, tuple[float, float, float]] = (
    CAMERA_DESIGN_LINEAR.process_std,
    CAMERA_DESIGN_LINEAR.acceleration_std,
)

#: The shipped ``robust-output`` design: :data:`CAMERA_DESIGN_LINEAR` (the same loop and
#: noise) refined by Nelder-Mead on the nonlinear, sampled, delayed, saturated loop with
#: the noise (``python benchmarks/refine_camera_design.py``: nine log-scales of the gains
#: and the filter tuning; 400 robots within +-20 % (seed 77) through the zero-calibrated
#: ``camera`` preset, 200 within +-10 % plus the nominal robot through the raw preset;
#: first scored by their falls, then by the runs not held over 30 s), the nominal linear
#: noise voltage kept under 0.42 V.  On held-out robots (docs/sensors.md, 40 s) it holds
#: 100 % [99.8, 100] / 94.5 % [93.4, 95.4] at +-10 / +-20 % on the issue's noise (2000
#: robots, seed 12345; the linear-scored design 91.6 % at +-20 %), and through the raw
#: misaligned camera 98.8 % / 78.1 % (2000 robots, seed 2026).  Linear training figures
#: (150 robots, seed 11): 97.3 % stable, worst spectral radius 1.0029, nominal noise
#: voltage 0.37 V RMS.
CAMERA_DESIGN = replace(
    CAMERA_DESIGN_LINEAR,
    gains=(
        -2293.0056670964395,
        119.27769258687086,
        -509.66391451768385,
        49.03795167908174,
        -1.6016758372015798,
    ),
    process_std=0.6701190742337905,
    acceleration_std=(
        0.02501712805661163,
        0.014727774860429381,
        0.5080867019313383,
    ),
    score=(0.9733, 1.0029, 0.37),
)


def shipped_design(params: RobotParams, rate: float, delay: int) -> OutputFeedbackDesign:
    """The design for ``params`` at ``rate`` Hz and ``delay`` samples: the shipped
    :data:`CAMERA_DESIGN` for the section 7 robot at 100 Hz, one frame; otherwise the one
    ``robust-design --sensors`` stored for this robot and loop (:func:`stored_design`,
    checked before use).

    Raises
    ------
    DesignError
        If none is shipped or stored (naming ``robust-design --sensors``), or the stored
        one fails its checks.
    """
    if params == RobotParams() and rate == CAMERA_DESIGN.rate and delay == CAMERA_DESIGN.delay:
        return CAMERA_DESIGN
    stored = stored_design(params, rate, delay)
    if stored is not None:
        return stored
    raise DesignError(
        "a robust output-feedback design ships only for the section 7 robot at 100 Hz with "
        f"one frame of delay, and none is stored for this robot at rate {rate!r} Hz, delay "
        f"{delay!r}: make one with `equilibrist robust-design --sensors camera --params "
        "FILE` (minutes; it is stored where this law finds it)"
    )


def _store_key(params: RobotParams, rate: float, delay: int) -> str:
    from ..rowcache import fingerprint

    loop = {"rate": float(rate), "delay": int(delay)}
    return fingerprint({"robust-output-design-for": params.to_dict(), "loop": loop})


def _store_path(params: RobotParams, rate: float, delay: int):
    from .robust import cache_dir

    return cache_dir() / f"output-{_store_key(params, rate, delay)[:16]}.json"


def _check_stored(params: RobotParams, design: OutputFeedbackDesign, where: str) -> None:
    """Refuse a design whose nominal loop (the observer, the gains, one sample of delay:
    :func:`loop_matrices`) is not stable, or whose training made no robot stable."""
    g = np.asarray(design.gains, dtype=float)
    if g.shape != (5,) or not np.all(np.isfinite(g)):
        raise DesignError(f"{where} holds no 5 finite gains: run robust-design --sensors again")
    rho = float(score(design, [params], params)["rho"][0])
    if not rho < 1.0:
        raise DesignError(
            f"{where}: its nominal output-feedback loop is not stable (spectral radius "
            f"{rho:.4g}, must be < 1): run robust-design --sensors again"
        )
    if not design.score[0] > 0:
        raise DesignError(
            f"{where}: none of its training robots is stable (share {design.score[0]!r}): "
            "run robust-design --sensors again"
        )


def store_design(params: RobotParams, design: OutputFeedbackDesign):
    """Keep ``design`` for ``params`` and its loop (rate, delay) where
    :func:`shipped_design` (and so ``--controller robust-output``) finds it: a checked,
    checksummed file in the design cache (:func:`equilibrist.design.robust.cache_dir`),
    written atomically.  Returns its path.

    Raises
    ------
    DesignError
        If the design does not keep the nominal loop stable (nothing is written).
    """
    from ..fileio import atomic_write_bytes, json_bytes, make_folder
    from .robust import _checksum

    _check_stored(params, design, "the robust output-feedback design to store")
    path = _store_path(params, design.rate, design.delay)
    data = {
        "key": _store_key(params, design.rate, design.delay),
        "params": params.to_dict(),
        "design": design.to_json(),
    }
    data["checksum"] = _checksum(data)
    make_folder(path.parent)
    atomic_write_bytes(path, json_bytes(data))
    return path


def stored_design(params: RobotParams, rate: float, delay: int) -> OutputFeedbackDesign | None:
    """The design :func:`store_design` kept for ``params`` at ``rate``, ``delay``, or None.

    What is read back is checked before use: its checksum (sha256 of its canonical JSON),
    its fields, and that its nominal loop is stable.

    Raises
    ------
    DesignError
        If the stored file was changed since it was written or fails those checks.
    """
    import json

    from .robust import _checksum

    path = _store_path(params, rate, delay)
    where = f"the stored robust output-feedback design {str(path)!r}"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise DesignError(f"{where} cannot be read ({err}): delete it") from None
    if not isinstance(data, dict) or data.get("key") != _store_key(params, rate, delay):
        return None
    if data.get("checksum") != _checksum(data):
        raise DesignError(
            f"{where} does not match its checksum (changed since robust-design wrote it): "
            "run robust-design --sensors again"
        )
    d = data.get("design")
    try:
        design = OutputFeedbackDesign(
            gains=tuple(float(v) for v in d["gains"]),
            process_std=float(d["process_std"]),
            acceleration_std=tuple(float(v) for v in d["acceleration_std"]),  # type: ignore[arg-type]
            rate=float(d["rate"]),
            delay=int(d["delay"]),
            outputs=tuple(str(v) for v in d["outputs"]),
            measurement_std=tuple(float(v) for v in d["measurement_std"]),
            tolerance=str(d.get("tolerance", "")),
            score=tuple(float(v) for v in d["score"]),  # type: ignore[arg-type]
        )
    except (KeyError, TypeError, ValueError) as err:
        raise DesignError(f"{where} is not a design ({err!r} missing or wrong)") from None
    if (design.rate, design.delay) != (float(rate), int(delay)):
        raise DesignError(f"{where} is for another loop: run robust-design --sensors again")
    _check_stored(params, design, where)
    return design


def output_matrix(outputs: Sequence[str]) -> NDArray[np.float64]:
    """C selecting ``outputs`` from the reduced state."""
    idx = [REDUCED_STATE_NAMES.index(o) for o in outputs]
    C = np.zeros((len(idx), 5))
    C[np.arange(len(idx)), idx] = 1.0
    return C


def discrete_plant(params: RobotParams, rate: float) -> tuple[NDArray, NDArray]:
    """(A_d, b_d) of the voltage plant (3.1) + (4.2) with zero-order hold at 1/rate."""
    A, B = voltage_state_space(params)
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(5), np.zeros((5, 1))), 1.0 / rate)
    return Ad, Bd[:, 0]


def loop_matrices(
    plants: Sequence[tuple[NDArray, NDArray]],
    model: tuple[NDArray, NDArray],
    M: NDArray,
    C: NDArray,
    gains: ArrayLike,
) -> tuple[NDArray, NDArray]:
    """Closed-loop matrices Z (N, 11, 11) and noise inputs G (N, 11, m) of the observer
    loop with one sample of delay (module docstring), one per plant (A_r, b_r)."""
    A, b = model
    k = np.asarray(gains, dtype=float)
    H = np.hstack([M @ C, np.eye(5) - M @ C, np.zeros((5, 1))])  # x-hat in terms of z
    top = np.zeros((11, 11))
    top[5:10] = A @ H
    top[5:10, 10] += b
    top[10] = k @ H
    g = np.zeros((11, C.shape[0]))
    g[5:10] = A @ M
    g[10] = k @ M
    Z = np.tile(top, (len(plants), 1, 1))
    for i, (Ar, br) in enumerate(plants):
        Z[i, :5, :5] = Ar
        Z[i, :5, 10] = br
    return Z, np.broadcast_to(g, (len(plants), *g.shape))


def noise_rms(Z: NDArray, G: NDArray, std: ArrayLike, *, squarings: int = 24) -> NDArray:
    """Steady-state RMS of every state of z_{j+1} = Z z_j + G v_j for white v of
    standard deviations ``std``: sqrt(diag P), P = sum_k Z^k G R G^T Z^kT, by doubling
    (P <- P + Z P Z^T, Z <- Z^2, ``squarings`` times: 2^24 terms), batched.  Rows with
    spectral radius >= 1 are inf."""
    R = np.diag(np.asarray(std, dtype=float) ** 2)
    P = G @ R @ np.swapaxes(G, 1, 2)
    Zk = Z.copy()
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(squarings):
            P = P + Zk @ P @ np.swapaxes(Zk, 1, 2)
            Zk = Zk @ Zk
    rms = np.sqrt(np.abs(np.diagonal(P, axis1=1, axis2=2)))
    rho = np.abs(np.linalg.eigvals(Z)).max(axis=1)
    rms[~(rho < 1.0) | ~np.all(np.isfinite(rms), axis=1)] = np.inf
    return rms


def _kalman(model, C, std, process_std, acceleration_std, rate):
    """Steady-state gain of the "current" Kalman filter (the one of
    :func:`equilibrist.sim.controllers.kalman_gain`, written here because the design
    layer sits below the simulation; a test checks the two agree)."""
    from scipy.linalg import solve_discrete_are

    A, b = model
    Rn = np.diag(np.maximum(np.asarray(std, dtype=float), 1e-9) ** 2)
    q = np.concatenate([[0.0, 0.0], np.asarray(acceleration_std, dtype=float) / rate])
    Qn = process_std**2 * np.outer(b, b) + np.diag(q**2)
    P = solve_discrete_are(A.T, C.T, Qn, Rn)
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)


def score(
    design: OutputFeedbackDesign,
    robots: Sequence[RobotParams],
    nominal: RobotParams,
) -> dict[str, NDArray]:
    """Per robot: spectral radius ``rho`` and noise voltage RMS ``v_rms`` (V) of the
    linear loop of ``design`` (delay 1), and the noise RMS of alpha and beta."""
    if design.delay != 1:
        raise ParameterError(
            f"`delay` must be 1 for the linear score: {design.delay!r}", field="delay"
        )
    C = output_matrix(design.outputs)
    model = discrete_plant(nominal, design.rate)
    M = _kalman(
        model, C, design.measurement_std, design.process_std, design.acceleration_std, design.rate
    )
    Z, G = loop_matrices(
        [discrete_plant(r, design.rate) for r in robots], model, M, C, design.gains
    )
    rms = noise_rms(Z, G, design.measurement_std)
    return {
        "rho": np.abs(np.linalg.eigvals(Z)).max(axis=1),
        "v_rms": rms[:, 10],
        "alpha_rms": rms[:, 0],
        "beta_rms": rms[:, 1],
    }


def design_output_feedback(
    nominal: RobotParams,
    tolerances: Any,
    *,
    center: ArrayLike,
    rate: float = 100.0,
    outputs: Sequence[str] = ("alpha", "beta", "phi_dot"),
    measurement_std: ArrayLike = (2.8e-4, 1.7e-3, 1e-3),
    n_train: int = 150,
    seed: int = 11,
    max_evaluations: int = 1500,
    restarts: int = 3,
    voltage_rms: float = 0.4,
    tolerance_text: str = "",
    start: OutputFeedbackDesign | None = None,
) -> OutputFeedbackDesign:
    """Gains and observer tuning chosen together over ``tolerances`` (module docstring).

    Parameters
    ----------
    nominal, tolerances
        The robot in the file and its tolerances (training robots:
        :func:`~equilibrist.tolerance.sample_robots` with ``seed``).
    center
        Starting gains k_c (e.g. the sampled ``robust`` gains); k = k_c exp(theta).
    rate, outputs, measurement_std
        The loop (one sample of delay) and the noise the filter is told.
    n_train, seed, max_evaluations, restarts
        Training robots, their seed, Nelder-Mead evaluations per restart and restarts.
    voltage_rms
        The noise voltage RMS the score aims under, V.
    start
        A design to start from (its filter tuning; its gains replace ``center``).

    Raises
    ------
    DesignError
        If no candidate makes the nominal loop stable.
    """
    from scipy.optimize import minimize

    from ..tolerance import sample_robots

    kc = np.asarray(center if start is None else start.gains, dtype=float)
    std = np.asarray(measurement_std, dtype=float)
    outputs = tuple(outputs)
    C = output_matrix(outputs)
    model = discrete_plant(nominal, rate)
    robots = sample_robots(nominal, tolerances, n_train, seed=seed)
    plants = [discrete_plant(r, rate) for r in robots] + [model]

    def unpack(th: NDArray) -> tuple[NDArray, float, NDArray]:
        return kc * np.exp(th[:5]), 0.3 * math.exp(th[5]), np.exp(th[6:9])

    def objective(th: NDArray) -> float:
        if np.any(np.abs(th[:5]) > 3) or np.any(np.abs(th[5:]) > 12):
            return 1e6
        k, ps, acc = unpack(th)
        try:
            M = _kalman(model, C, std, ps, acc, rate)
        except (ValueError, np.linalg.LinAlgError):
            return 1e6
        Z, G = loop_matrices(plants, model, M, C, k)
        rho = np.abs(np.linalg.eigvals(Z)).max(axis=1)
        v = noise_rms(Z, G, std)[:, 10]
        v = np.where(np.isfinite(v), v, 100.0)
        return float(
            np.mean(np.logaddexp(0, (rho - 0.995) / 0.002))
            + 0.3 * np.mean(np.logaddexp(0, np.log(np.maximum(v, 1e-12) / voltage_rms) / 0.3))
        )

    th = np.zeros(9)
    th[6:9] = np.log(1e-3)
    if start is not None:
        th[5] = math.log(start.process_std / 0.3)
        th[6:9] = np.log(np.maximum(start.acceleration_std, 1e-12))
    t0 = time.perf_counter()
    for _ in range(restarts):
        res = minimize(
            objective,
            th,
            method="Nelder-Mead",
            options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-6, "adaptive": True},
        )
        th = res.x
    k, ps, acc = unpack(th)
    M = _kalman(model, C, std, ps, acc, rate)
    Z, G = loop_matrices(plants, model, M, C, k)
    rho = np.abs(np.linalg.eigvals(Z)).max(axis=1)
    v = noise_rms(Z, G, std)[:, 10]
    if not rho[-1] < 1.0:
        raise DesignError(
            f"no output-feedback design keeps the nominal loop stable (rho = {rho[-1]:.4f}) "
            f"after {time.perf_counter() - t0:.0f} s"
        )
    return OutputFeedbackDesign(
        gains=tuple(k.tolist()),
        process_std=ps,
        acceleration_std=tuple(acc.tolist()),  # type: ignore[arg-type]
        rate=float(rate),
        delay=1,
        outputs=outputs,
        measurement_std=tuple(std.tolist()),
        tolerance=tolerance_text,
        score=(float(np.mean(rho[:-1] < 1.0)), float(rho.max()), float(v[-1])),
    )
