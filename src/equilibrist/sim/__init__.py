"""Closed-loop simulation: batched compiled engine, reference solver, outputs.

:func:`simulate` (numba RK4, N trajectories) returns a :class:`Batch`;
:func:`simulate_reference` (scipy ``solve_ivp``) is the single-run check.
"""

from .contact import ContactForces, board_clearance, contact_forces
from .controllers import (
    Controller,
    FiniteDifferenceFeedback,
    ObserverFeedback,
    StateFeedback,
    limit_voltage,
)
from .engine import RECORD_COLUMNS, Batch, Outcome, params_matrix, simulate
from .loop import simulate_loop
from .measurement import CAMERA_OUTPUTS, CameraMeasurement, IdealMeasurement, Measurement
from .reference import ReferenceRun, simulate_reference

__all__ = [
    "CAMERA_OUTPUTS",
    "RECORD_COLUMNS",
    "Batch",
    "CameraMeasurement",
    "ContactForces",
    "Controller",
    "FiniteDifferenceFeedback",
    "IdealMeasurement",
    "Measurement",
    "ObserverFeedback",
    "Outcome",
    "ReferenceRun",
    "StateFeedback",
    "board_clearance",
    "contact_forces",
    "limit_voltage",
    "params_matrix",
    "simulate",
    "simulate_loop",
    "simulate_reference",
]
