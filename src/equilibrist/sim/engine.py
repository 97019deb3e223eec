"""Batched fixed-step RK4 engine for the closed loop: nonlinear (1.6), saturated (4.5),
sampled with zero-order hold, delayed, quantized, measured with the error structure of
section 6, and checked for loss of contact.

One call advances N trajectories together, each with its own initial state and, if
wanted, its own robot parameters and gains; a compiled kernel
(:mod:`equilibrist.sim._kernel`, numba, parallel over trajectories) does the work.
Every trajectory ends with an :class:`Outcome` and the time it happened: a robot that
falls is a result, not an error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..errors import require as _check
from ..params import PARAM_FIELDS, RobotParams
from . import _kernel as kn

if TYPE_CHECKING:
    from pathlib import Path

__all__ = [
    "RECORD_COLUMNS",
    "Batch",
    "Outcome",
    "compiled_contact_forces",
    "compiled_rhs",
    "params_matrix",
    "simulate",
]

#: Columns of :attr:`Batch.records` (SI units; forces in N, u in V).
RECORD_COLUMNS: tuple[str, ...] = (
    "t",
    "alpha",
    "beta",
    "phi",
    "alpha_dot",
    "beta_dot",
    "phi_dot",
    "u",
    "normal_board",
    "friction_board",
    "normal_floor",
    "friction_floor",
)

#: Default half-length of the board DE, m.  The paper gives no board length; 0.5 m
#: (a 1 m board, as long as the 1 m rod of section 7) is a simulation option, not a
#: robot parameter.
DEFAULT_BOARD_HALF_LENGTH = 0.5
#: Default friction coefficients (dry wood on wood / rubber on floor, order of
#: magnitude); ``math.inf`` disables the slip check.
DEFAULT_MU = 0.8


class Outcome(IntEnum):
    """How a trajectory ended; checked in this order of severity at every step."""

    TIMEOUT = kn.TIMEOUT
    """Still going at ``duration`` (no other event)."""
    CONVERGED = kn.CONVERGED
    """Stayed inside the convergence ball for ``hold_time``; ``t_event`` is the entry."""
    FALLEN = kn.FALLEN
    """|alpha| >= ``fall_angle`` (pi/2: the board is vertical)."""
    FLOOR = kn.FLOOR
    """An end of the board touched the floor."""
    ROLLED_OFF = kn.ROLLED_OFF
    """The contact point left the board, R |beta| >= ``board_half_length``."""
    LIFT = kn.LIFT
    """A normal contact force became <= 0: the model (1.6) no longer holds."""
    SLIP = kn.SLIP
    """|friction| > mu * normal force at a contact: rolling without slip fails."""
    DIVERGED = kn.DIVERGED
    """A non-finite value or a rate above ``diverge_limit``."""


def params_matrix(
    params: RobotParams | Sequence[RobotParams] | ArrayLike, n: int
) -> NDArray[np.float64]:
    """Per-trajectory parameter matrix, shape ``(n, 15)``, columns :data:`PARAM_FIELDS`.

    A single :class:`RobotParams` is repeated; a sequence gives one row each.  A raw
    array is taken as is (rows are *not* validated: use ``RobotParams`` for that).
    """
    if isinstance(params, RobotParams):
        row = np.array([getattr(params, f) for f in PARAM_FIELDS])
        return np.tile(row, (n, 1))
    if isinstance(params, Sequence) and params and isinstance(params[0], RobotParams):
        P = np.array([[getattr(p, f) for f in PARAM_FIELDS] for p in params])
    else:
        P = np.array(params, dtype=float)
        if P.ndim == 1:
            P = np.tile(P, (n, 1))
    if P.shape != (n, len(PARAM_FIELDS)):
        raise ParameterError(
            f"`params` must be one RobotParams or an array of shape ({n}, "
            f"{len(PARAM_FIELDS)}) with columns {', '.join(PARAM_FIELDS)}; got {P.shape}",
            field="params",
        )
    return np.ascontiguousarray(P)


@dataclass(frozen=True, eq=False)
class Batch:
    """Result of :func:`simulate`: one row per trajectory.

    Attributes
    ----------
    outcome
        Outcome codes, shape ``(N,)`` (values of :class:`Outcome`).
    t_event
        Time of the outcome, s (``duration`` for a timeout, the entry into the ball for
        convergence), shape ``(N,)``.
    final_state
        State at ``t_event`` (at the end for a timeout), shape ``(N, 6)``.
    records
        Decimated trajectories, shape ``(N, n_save, 12)`` with columns
        :data:`RECORD_COLUMNS`, NaN after the trajectory stopped; None unless
        ``save_every`` was given.
    gains
        Gains used, shape ``(N, 5)``.
    params
        Parameter matrix, shape ``(N, 15)``.
    options
        The keyword options of the run.
    """

    outcome: NDArray[np.int8]
    t_event: NDArray[np.float64]
    final_state: NDArray[np.float64]
    records: NDArray[np.float64] | None
    gains: NDArray[np.float64]
    params: NDArray[np.float64]
    options: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.outcome.shape[0])

    @property
    def outcome_names(self) -> list[str]:
        """Outcome names, one per trajectory, e.g. ``"converged"``."""
        return [Outcome(int(c)).name.lower() for c in self.outcome]

    def counts(self) -> dict[str, int]:
        """How many trajectories ended with each outcome (all outcomes listed)."""
        return {o.name.lower(): int(np.count_nonzero(self.outcome == o)) for o in Outcome}

    def trajectory(self, index: int = 0) -> dict[str, NDArray[np.float64]]:
        """The recorded trajectory ``index`` as ``{column: array}``, stopped rows dropped."""
        if self.records is None:
            raise ParameterError(
                "no trajectories were recorded: pass `save_every` to simulate()",
                field="save_every",
            )
        rec = self.records[index]
        keep = np.isfinite(rec[:, 0])
        return {name: rec[keep, j] for j, name in enumerate(RECORD_COLUMNS)}

    def plot(self, path: str | Path, *, index: int = 0) -> Path:
        """Write a PNG of trajectory ``index`` (see :func:`equilibrist.sim.plot.plot_run`)."""
        from .plot import plot_run

        return plot_run(self, path, index=index)


def validated_x0(x0: ArrayLike) -> NDArray[np.float64]:
    """Initial states as a C-contiguous (N, 6) float array; ParameterError otherwise."""
    X0 = np.atleast_2d(np.asarray(x0, dtype=float))
    if X0.ndim != 2 or X0.shape[1] != 6:
        raise ParameterError(f"`x0` must have shape (6,) or (N, 6), got {np.shape(x0)}", field="x0")
    if not np.all(np.isfinite(X0)):
        raise ParameterError("`x0` must be finite", field="x0")
    return np.ascontiguousarray(X0)


@dataclass(frozen=True)
class RunTiming:
    """Step counts derived from validated run options."""

    n_steps: int
    ctrl_every: int
    """RK4 steps per control sample (0: continuous control)."""
    save_every: int
    """Steps between records (0: record nothing)."""
    n_save: int


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


#: Most RK4 steps one run may take (a guard against a mistyped ``dt``, not a limit of
#: the method: 1e9 steps of the compiled kernel take minutes per trajectory).
MAX_STEPS = 1_000_000_000
#: Most memory the records (and the delay buffer) of one run may take, bytes.
MAX_RECORD_BYTES = 4 * 2**30


def validated_run_options(
    *,
    dt: float,
    duration: float,
    rate: float | None,
    delay: int,
    quantization: float,
    board_half_length: float,
    mu_board: float,
    mu_floor: float,
    converge_tol: float,
    converge_tol_phi_dot: float,
    hold_time: float,
    fall_angle: float,
    diverge_limit: float,
    save_every: int | None,
    require_rate: bool = False,
    n_trajectories: int = 1,
) -> RunTiming:
    """Check the options shared by :func:`simulate` and ``simulate_loop``.

    Besides each option on its own, the run must fit together: at most
    :data:`MAX_STEPS` steps, one control period within the run, the first delayed
    sample within the run, ``save_every`` at most the number of steps, and the records
    of ``n_trajectories`` trajectories within :data:`MAX_RECORD_BYTES`.

    Raises
    ------
    ParameterError
        Naming the option, its value and what is allowed.
    """
    _check("dt", dt, math.isfinite(dt) and dt > 0, "> 0 (s)")
    _check("duration", duration, math.isfinite(duration) and duration >= 0, ">= 0 (s)")
    steps = duration / dt  # inf for a subnormal dt: checked before rounding
    _check(
        "dt",
        dt,
        steps <= MAX_STEPS,
        f">= `duration` / {MAX_STEPS:,} = {duration / MAX_STEPS:g} s (at most "
        f"{MAX_STEPS:,} steps; `duration` = {duration!r} s)",
    )
    n_steps = round(steps)
    _check(
        "duration",
        duration,
        abs(n_steps * dt - duration) <= 1e-9 * max(duration, dt),
        f"a whole number of steps `dt` = {dt!r}",
    )
    if rate is None and not require_rate:
        ctrl_every = 0
    else:
        ok = isinstance(rate, int | float) and math.isfinite(rate) and rate > 0
        _check("rate", rate, ok, "> 0 (Hz)" if require_rate else "> 0 (Hz) or None")
        period_steps = max(n_steps, 1)
        # 1/(rate dt) may overflow (or rate dt underflow to 0): compare before dividing
        _check(
            "rate",
            rate,
            rate * dt * period_steps >= 1.0 - 1e-9,
            f">= {1 / (period_steps * dt):g} Hz so that one control period fits in the "
            f"run (`duration` = {duration!r} s, `dt` = {dt!r} s)",
        )
        ratio = 1.0 / (rate * dt)
        ctrl_every = round(ratio)
        _check(
            "rate",
            rate,
            ctrl_every >= 1 and abs(ratio - ctrl_every) <= 1e-9 * ratio,
            f"such that 1/(rate dt) is a whole number >= 1 (dt = {dt!r} s, so rate in "
            f"{{{1 / dt:g}, {1 / (2 * dt):g}, {1 / (3 * dt):g}, ...}} Hz)",
        )
    _check("delay", delay, _is_int(delay) and delay >= 0, "an integer >= 0")
    _check("delay", delay, delay == 0 or ctrl_every > 0, "0 for continuous control (give `rate`)")
    if delay > 0:
        _check(
            "delay",
            delay,
            delay * ctrl_every < n_steps,
            f"<= {max((n_steps - 1) // ctrl_every, 0)} samples so that the first delayed "
            f"voltage arrives within the run (`duration` = {duration!r} s at `rate` = "
            f"{rate!r} Hz)",
        )
        _check(
            "delay",
            delay,
            n_trajectories * (delay + 1) * 8 <= MAX_RECORD_BYTES,
            f"<= {MAX_RECORD_BYTES // (8 * n_trajectories) - 1} samples so that the delay "
            f"buffer, {n_trajectories} x {delay + 1} doubles, fits in "
            f"{MAX_RECORD_BYTES / 2**30:g} GiB",
        )
    _check(
        "quantization",
        quantization,
        math.isfinite(quantization) and quantization >= 0,
        ">= 0 (V)",
    )
    _check("board_half_length", board_half_length, board_half_length > 0, "> 0 (m)")
    _check("mu_board", mu_board, mu_board >= 0, ">= 0 (inf allowed)")
    _check("mu_floor", mu_floor, mu_floor >= 0, ">= 0 (inf allowed)")
    _check("converge_tol", converge_tol, converge_tol >= 0, ">= 0")
    _check("converge_tol_phi_dot", converge_tol_phi_dot, converge_tol_phi_dot >= 0, ">= 0")
    _check("hold_time", hold_time, math.isfinite(hold_time) and hold_time >= 0, ">= 0 (s)")
    _check("fall_angle", fall_angle, fall_angle > 0, "> 0 (rad)")
    _check("diverge_limit", diverge_limit, diverge_limit > 0, "> 0 (rad/s)")
    if save_every is None:
        return RunTiming(n_steps=n_steps, ctrl_every=ctrl_every, save_every=0, n_save=0)
    _check(
        "save_every",
        save_every,
        _is_int(save_every) and save_every >= 1,
        "an integer >= 1 or None",
    )
    _check(
        "save_every",
        save_every,
        save_every <= max(n_steps, 1),
        f"<= the number of steps, {max(n_steps, 1)} (`duration` = {duration!r} s, `dt` = {dt!r} s)",
    )
    n_save = n_steps // int(save_every) + 1
    max_rows = MAX_RECORD_BYTES // (n_trajectories * len(RECORD_COLUMNS) * 8)
    if n_save > max_rows:
        # n_steps // s + 1 <= max_rows holds from s = n_steps // max_rows + 1 on
        least = n_steps // max_rows + 1 if max_rows >= 2 else None
        _check(
            "save_every",
            save_every,
            False,
            (f">= {least}" if least is not None else "None (record nothing)")
            + f" so that the records, {n_trajectories} x {n_save} x {len(RECORD_COLUMNS)} "
            f"doubles (trajectories x rows x columns), fit in {MAX_RECORD_BYTES / 2**30:g} GiB",
        )
    return RunTiming(
        n_steps=n_steps,
        ctrl_every=ctrl_every,
        save_every=int(save_every),
        n_save=n_save,
    )


def simulate(
    params: RobotParams | Sequence[RobotParams] | ArrayLike,
    x0: ArrayLike,
    *,
    gains: ArrayLike,
    duration: float,
    dt: float = 1e-3,
    rate: float | None = None,
    delay: int = 0,
    quantization: float = 0.0,
    measurement_bias: ArrayLike | None = None,
    measurement_scale: ArrayLike | None = None,
    board_half_length: float = DEFAULT_BOARD_HALF_LENGTH,
    mu_board: float = DEFAULT_MU,
    mu_floor: float = DEFAULT_MU,
    converge_tol: float = 1e-3,
    converge_tol_phi_dot: float = 1e-2,
    hold_time: float = 0.5,
    fall_angle: float = math.pi / 2,
    diverge_limit: float = 1e6,
    save_every: int | None = None,
) -> Batch:
    """Simulate N closed-loop trajectories of (1.6) + (4.1) under the law (4.5).

    The voltage is u = clip(k . x_m, -u0, u0) (4.5), optionally rounded to multiples
    of ``quantization`` (and kept within +-u0), where x_m is the *measured* reduced state
    (alpha, beta, alpha', beta', phi') with the linear error structure of section 6,
    x_m = bias + (1 + scale) x componentwise.

    Parameters
    ----------
    params
        One :class:`RobotParams`, a sequence of N, or an ``(N, 15)`` array with columns
        :data:`equilibrist.params.PARAM_FIELDS` (see :func:`params_matrix`).
    x0
        Initial states ``(alpha, beta, phi, alpha', beta', phi')``, shape (6,) or (N, 6).
    gains
        Voltage gains k1..k5 of (4.3), shape (5,) or (N, 5).
    duration
        Simulated time, s.
    dt
        RK4 step, s.
    rate
        Control rate, Hz: sampled-data control with zero-order hold; ``1/(rate dt)``
        must be an integer.  None (default): continuous control, u re-evaluated at
        every RK4 stage.
    delay
        Whole control samples between a measurement and its voltage (sampled control
        only); the motor is off (u = 0) until the first delayed sample arrives.
    quantization
        Voltage resolution, V (0: none).
    measurement_bias, measurement_scale
        Constant and proportional measurement errors of section 6 on the reduced state,
        shape (5,) each (default zeros).
    board_half_length
        Half-length L of the board centred at O', m; ``inf`` disables the floor and
        rolled-off checks.
    mu_board, mu_floor
        Friction coefficients at the board-cylinder and cylinder-floor contacts
        (``inf``: never slip).
    converge_tol, converge_tol_phi_dot
        Convergence ball: |alpha|, |beta|, |alpha'|, |beta'| <= converge_tol and
        |phi'| <= converge_tol_phi_dot (rad, rad/s).
    hold_time
        Time the state must stay in the ball to count as converged, s.
    fall_angle
        |alpha| at which the robot counts as fallen, rad (default pi/2).
    diverge_limit
        A rate above this (rad/s) counts as divergence.
    save_every
        Record every ``save_every``-th step (None: record nothing).  Memory is
        N x (steps/save_every + 1) x 12 doubles.

    Returns
    -------
    Batch
        Outcomes, event times, final states and (optionally) records.

    Raises
    ------
    ParameterError
        For invalid options or array shapes (never for a trajectory that fails).

    Examples
    --------
    >>> from equilibrist.design.paper import paper_slow_gains
    >>> b = simulate(RobotParams(), [0.002, 0, 0, 0, 0, 0], gains=paper_slow_gains(),
    ...              duration=30.0)
    >>> b.outcome_names
    ['converged']
    """
    X0 = validated_x0(x0)
    n = X0.shape[0]
    P = params_matrix(params, n)
    K = np.asarray(gains, dtype=float)
    if K.shape == (5,):
        K = np.tile(K, (n, 1))
    if K.shape != (n, 5) or not np.all(np.isfinite(K)):
        raise ParameterError(
            f"`gains` must be 5 finite numbers or an array of shape ({n}, 5), got "
            f"shape {np.shape(gains)}",
            field="gains",
        )
    K = np.ascontiguousarray(K)

    timing = validated_run_options(
        dt=dt,
        duration=duration,
        rate=rate,
        delay=delay,
        quantization=quantization,
        board_half_length=board_half_length,
        mu_board=mu_board,
        mu_floor=mu_floor,
        converge_tol=converge_tol,
        converge_tol_phi_dot=converge_tol_phi_dot,
        hold_time=hold_time,
        fall_angle=fall_angle,
        diverge_limit=diverge_limit,
        save_every=save_every,
        n_trajectories=n,
    )
    n_steps, ctrl_every = timing.n_steps, timing.ctrl_every
    save_every_i, n_save = timing.save_every, timing.n_save
    bias = np.zeros(5) if measurement_bias is None else np.asarray(measurement_bias, float)
    scale = np.zeros(5) if measurement_scale is None else np.asarray(measurement_scale, float)
    for name, arr in (("measurement_bias", bias), ("measurement_scale", scale)):
        if arr.shape != (5,) or not np.all(np.isfinite(arr)):
            raise ParameterError(
                f"`{name}` must be 5 finite numbers (alpha, beta, alpha', beta', phi'), "
                f"got {arr.tolist()!r}",
                field=name,
            )

    fopt = np.empty(kn.N_FOPT)
    fopt[kn.F_DT] = dt
    fopt[kn.F_CONV_TOL] = converge_tol
    fopt[kn.F_CONV_TOL_PHI_DOT] = converge_tol_phi_dot
    fopt[kn.F_FALL_ANGLE] = fall_angle
    fopt[kn.F_HALF_LENGTH] = board_half_length
    fopt[kn.F_MU_BOARD] = mu_board
    fopt[kn.F_MU_FLOOR] = mu_floor
    fopt[kn.F_DIVERGE] = diverge_limit
    fopt[kn.F_QUANT] = quantization
    iopt = np.empty(kn.N_IOPT, dtype=np.int64)
    iopt[kn.I_N_STEPS] = n_steps
    iopt[kn.I_CTRL_EVERY] = ctrl_every
    iopt[kn.I_DELAY] = delay
    iopt[kn.I_HOLD_STEPS] = round(hold_time / dt)
    iopt[kn.I_SAVE_EVERY] = save_every_i
    iopt[kn.I_N_SAVE] = n_save

    X_out = np.empty((n, 6))
    outcome = np.empty(n, dtype=np.int8)
    t_event = np.empty(n)
    rec = np.empty((n, n_save, kn.N_REC)) if n_save else np.empty((1, 1, kn.N_REC))
    ubuf = np.zeros((n, delay + 1))
    kn.run(X0, P, K, fopt, iopt, bias, 1.0 + scale, X_out, outcome, t_event, rec, ubuf)
    options = {
        "duration": duration,
        "dt": dt,
        "rate": rate,
        "delay": int(delay),
        "quantization": quantization,
        "measurement_bias": bias.tolist(),
        "measurement_scale": scale.tolist(),
        "board_half_length": board_half_length,
        "mu_board": mu_board,
        "mu_floor": mu_floor,
        "converge_tol": converge_tol,
        "converge_tol_phi_dot": converge_tol_phi_dot,
        "hold_time": hold_time,
        "fall_angle": fall_angle,
        "diverge_limit": diverge_limit,
        "save_every": save_every,
    }
    return Batch(
        outcome=outcome,
        t_event=t_event,
        final_state=X_out,
        records=rec if n_save else None,
        gains=K,
        params=P,
        options=options,
    )


def compiled_rhs(
    params: RobotParams | ArrayLike, state: ArrayLike, u: ArrayLike
) -> NDArray[np.float64]:
    """The compiled kernel's x' for a batch of states, shape ``(N, 6)``.

    Exposed to verify the kernel against :func:`equilibrist.model.dynamics.rhs`.
    """
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
    n = X.shape[0]
    U = np.ascontiguousarray(np.broadcast_to(np.asarray(u, dtype=float), (n,)))
    out = np.empty_like(X)
    kn.rhs_batch(params_matrix(params, n), X, U, out)
    return out


def compiled_contact_forces(
    params: RobotParams | ArrayLike, state: ArrayLike, u: ArrayLike
) -> NDArray[np.float64]:
    """The kernel's contact forces (N_b, T_b, N_f, T_f), shape ``(N, 4)``.

    Exposed to verify the kernel against :func:`equilibrist.sim.contact.contact_forces`.
    """
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
    n = X.shape[0]
    U = np.ascontiguousarray(np.broadcast_to(np.asarray(u, dtype=float), (n,)))
    out = np.empty((n, 4))
    kn.forces_batch(params_matrix(params, n), X, U, out)
    return out
