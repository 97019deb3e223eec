"""Results of the stepping core: outcome classes, the batch of a run, one step of many.

Every trajectory ends with an :class:`Outcome` and the time it happened: a robot that
falls is a result, not an error.  :class:`Batch` is what :func:`~equilibrist.sim.simulate`
and :func:`~equilibrist.sim.simulate_loop` return; :class:`StepResult` is what
:meth:`~equilibrist.sim.stepper.Stepper.advance` returns.  Writers live in
:mod:`equilibrist.sim.io`, plots in :mod:`equilibrist.viz`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..params import PARAM_FIELDS, RobotParams
from .options import RECORD_WIDTH, Convergence, Limits, Sampling

__all__ = [
    "RECORD_COLUMNS",
    "RUNNING",
    "TERMINAL_OUTCOMES",
    "UNFINISHED",
    "Batch",
    "Outcome",
    "Samples",
    "StepResult",
]


class Outcome(IntEnum):
    """How a trajectory ended; checked in this order of severity at every step.

    The compiled core (:mod:`equilibrist.sim.kernel`) takes its codes from here.
    """

    TIMEOUT = 0
    """Still going at ``duration`` (no other event)."""
    CONVERGED = 1
    """Stayed inside the convergence ball for ``hold_time``; ``t_event`` is the entry."""
    FALLEN = 2
    """|alpha| >= ``fall_angle`` (pi/2: the board is vertical)."""
    FLOOR = 3
    """An end of the board touched the floor."""
    ROLLED_OFF = 4
    """The contact point left the board, R |beta| >= ``board_half_length``."""
    LIFT = 5
    """A normal contact force became <= 0: the model (1.6) no longer holds."""
    SLIP = 6
    """|friction| > mu * normal force at a contact: rolling without slip fails."""
    DIVERGED = 7
    """A non-finite value or a rate above ``diverge_limit``."""

    @property
    def label(self) -> str:
        """The outcome's one name in files, tables and messages, e.g. ``"rolled_off"``."""
        return self.name.lower()


#: Outcome code of a robot still valid at the end of a :class:`StepResult` period.
RUNNING: int = int(Outcome.TIMEOUT)

#: Outcome array value of a trajectory that has not ended yet (a run paused between
#: control samples, or never advanced); not an :class:`Outcome`: every run ends with one.
UNFINISHED: int = -1

#: Outcomes after which the model (1.6) no longer describes the robot.
TERMINAL_OUTCOMES: frozenset[Outcome] = frozenset(
    {
        Outcome.FALLEN,
        Outcome.FLOOR,
        Outcome.ROLLED_OFF,
        Outcome.LIFT,
        Outcome.SLIP,
        Outcome.DIVERGED,
    }
)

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
assert len(RECORD_COLUMNS) == RECORD_WIDTH


def run_options(
    duration: float,
    sampling: Sampling,
    limits: Limits,
    convergence: Convergence,
    save_every: int | None,
    **extra: Any,
) -> dict[str, Any]:
    """The JSON-ready options of a run (:attr:`Batch.options`)."""
    return {
        "duration": duration,
        "sampling": sampling.to_dict(),
        "limits": limits.to_dict(),
        "convergence": convergence.to_dict(),
        "save_every": save_every,
        **extra,
    }


#: Names of the full state's columns, for the ``true_*`` columns of a log.
_STATE_NAMES = ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")


@dataclass(frozen=True, eq=False)
class Samples:
    """What the controller saw and did at every control sample of a sampled-loop run.

    Recorded by :func:`~equilibrist.sim.loop.simulate_loop` with ``record_samples=True``;
    :meth:`log` turns one trajectory into the recorded-run format of
    :mod:`equilibrist.runlog` that identification reads.  Entries of a trajectory after
    it stopped (an outcome other than a timeout) are NaN.

    Attributes
    ----------
    t
        Sample times t_j = j / rate, s, shape ``(S,)``.
    outputs
        Names of the measurement's columns (e.g. ``("alpha", "beta", "phi_dot")``).
    y
        The measurement y_j the controller got, shape ``(N, S, len(outputs))``.
    command
        The controller's voltage V_j before the drive's limits, V, ``(N, S)``.
    u
        The voltage applied over [t_j, t_{j+1}), V, ``(N, S)``: the command of ``delay``
        samples earlier through the voltage rule (4.5), 0 before the first one.
    state
        The true state ``(alpha, beta, phi, alpha', beta', phi')`` at t_j, ``(N, S, 6)``.
    rate, dt, delay
        Control rate (Hz), RK4 step (s) and delay (samples) of the run.
    """

    t: NDArray[np.float64]
    outputs: tuple[str, ...]
    y: NDArray[np.float64]
    command: NDArray[np.float64]
    u: NDArray[np.float64]
    state: NDArray[np.float64]
    rate: float
    dt: float
    delay: int

    def log(self, index: int = 0, *, truth: bool = True, source: str = "equilibrist simulate"):
        """Trajectory ``index`` as a :class:`~equilibrist.runlog.RunLog`.

        Columns ``t``, ``u`` (applied), ``u_command``, the measured outputs and, with
        ``truth``, the true state as ``true_*`` columns; metadata ``rate``, ``dt``,
        ``delay`` and ``source``.  Samples after the trajectory stopped are left out.

        Raises
        ------
        ParameterError
            If the measurement lacks alpha, beta or phi_dot (a log needs them), or the
            trajectory stopped before the log's minimum length.
        """
        from ..runlog import RunLog

        missing = [c for c in ("alpha", "beta", "phi_dot") if c not in self.outputs]
        if missing:
            raise ParameterError(
                f"a log needs the measured alpha, beta and phi_dot; the measurement gives "
                f"{', '.join(self.outputs)} (missing {', '.join(missing)})",
                field="measurement",
            )
        if not 0 <= index < self.y.shape[0]:
            raise ParameterError(
                f"`index` must be in [0, {self.y.shape[0]}): {index!r}", field="index"
            )
        keep = np.isfinite(self.u[index])
        cols: dict[str, NDArray[np.float64]] = {
            "t": self.t[keep],
            "u": self.u[index, keep],
            "u_command": self.command[index, keep],
        }
        for j, name in enumerate(self.outputs):
            cols[name] = self.y[index, keep, j]
        if truth:
            for j, name in enumerate(_STATE_NAMES):
                cols["true_" + name] = self.state[index, keep, j]
        meta = {"rate": self.rate, "source": source, "dt": self.dt, "delay": self.delay}
        return RunLog(cols, meta, source=source)


@dataclass(frozen=True, eq=False)
class Batch:
    """Result of a closed-loop run: one row per trajectory.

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
        Gains used, shape ``(N, 5)`` (NaN for a controller without gains).
    params
        Parameter matrix, shape ``(N, 15)``, columns
        :data:`~equilibrist.params.PARAM_FIELDS`; by name with :meth:`param`.
    duration, sampling, limits, convergence, save_every
        The run's options.
    options
        The same options as a JSON-ready dict (written to ``summary.json``), with
        anything else the run recorded (controller, measurement, seed).
    samples
        Per control sample: measurement, command and applied voltage
        (:class:`Samples`); only from :func:`~equilibrist.sim.loop.simulate_loop` with
        ``record_samples=True``, else None.
    steps
        Error-controlled steps only (``sampling.method == "tsit5"``): accepted and
        rejected steps of each trajectory, shape ``(N, 2)``; None for RK4, whose steps
        are ``t_event / dt``.
    """

    outcome: NDArray[np.int8]
    t_event: NDArray[np.float64]
    final_state: NDArray[np.float64]
    records: NDArray[np.float64] | None
    gains: NDArray[np.float64]
    params: NDArray[np.float64]
    duration: float
    sampling: Sampling
    limits: Limits
    convergence: Convergence
    save_every: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    samples: Samples | None = None
    steps: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return int(self.outcome.shape[0])

    @property
    def outcome_names(self) -> list[str]:
        """Outcome names, one per trajectory, e.g. ``"converged"``."""
        return [Outcome(int(c)).label for c in self.outcome]

    def counts(self) -> dict[str, int]:
        """How many trajectories ended with each outcome (all outcomes listed)."""
        return {o.label: int(np.count_nonzero(self.outcome == o)) for o in Outcome}

    def param(self, name: str) -> NDArray[np.float64]:
        """Per-trajectory values of the robot parameter ``name`` (e.g. ``"c2"``), (N,)."""
        if name not in PARAM_FIELDS:
            raise ParameterError(
                f"`name` must be one of {', '.join(PARAM_FIELDS)}: {name!r}",
                field="name",
                value=name,
            )
        return self.params[:, PARAM_FIELDS.index(name)]

    def robot(self, index: int) -> RobotParams:
        """The robot of trajectory ``index`` as :class:`~equilibrist.params.RobotParams`."""
        return RobotParams(**dict(zip(PARAM_FIELDS, self.params[index].tolist(), strict=True)))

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


@dataclass(frozen=True, eq=False)
class StepResult:
    """Result of :meth:`Stepper.advance <equilibrist.sim.stepper.Stepper.advance>`.

    Attributes
    ----------
    states
        States ``(alpha, beta, phi, alpha', beta', phi')`` at the end of the period, or
        at the event for a row that had one, shape ``(N, 6)``.
    outcome
        Outcome codes (:class:`Outcome` values; :data:`RUNNING` = no event), ``(N,)``.
    t_event
        Time of the event into the period, s (``period`` for no event), ``(N,)``.
    contact_forces
        (N_board, T_board, N_floor, T_floor) at the returned state under the held
        voltage, N, shape ``(N, 4)``.
    """

    states: NDArray[np.float64]
    outcome: NDArray[np.int8]
    t_event: NDArray[np.float64]
    contact_forces: NDArray[np.float64]

    @property
    def terminal(self) -> NDArray[np.bool_]:
        """True where the outcome is in :data:`TERMINAL_OUTCOMES`."""
        return self.outcome != RUNNING
