"""Closed-loop simulation: batched compiled engine, reference solver, outputs.

:func:`simulate` (numba RK4, N trajectories) returns a :class:`Batch`;
:func:`simulate_reference` (scipy ``solve_ivp``) is the single-run check.
"""

from .contact import ContactForces, board_clearance, contact_forces
from .engine import RECORD_COLUMNS, Batch, Outcome, params_matrix, simulate
from .reference import ReferenceRun, simulate_reference

__all__ = [
    "RECORD_COLUMNS",
    "Batch",
    "ContactForces",
    "Outcome",
    "ReferenceRun",
    "board_clearance",
    "contact_forces",
    "params_matrix",
    "simulate",
    "simulate_reference",
]
