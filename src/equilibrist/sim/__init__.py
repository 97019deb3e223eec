"""Closed-loop simulation: one compiled stepping core and its three callers.

* :func:`simulate` - the batched engine: N trajectories under the law (4.5), one call
  into compiled code;
* :class:`~.stepper.Stepper` - one control period of N robots under given voltages
  (Gymnasium, hardware in the loop);
* :func:`simulate_loop` - a Python controller and measurement at the control rate.

Options come in three groups (:class:`Sampling`, :class:`Limits`,
:class:`Convergence`); results are :class:`Batch` and :class:`StepResult` with
:class:`Outcome` codes.  :func:`simulate_reference` (scipy ``solve_ivp``) is the
independent single-run check.
"""

from .controllers import (
    Controller,
    FiniteDifferenceFeedback,
    ObserverFeedback,
    StateFeedback,
)
from .core import limit_voltage, params_matrix
from .engine import simulate
from .loop import simulate_loop
from .measurement import CAMERA_OUTPUTS, CameraMeasurement, IdealMeasurement, Measurement
from .options import Convergence, Limits, Sampling
from .reference import ReferenceRun, simulate_reference
from .results import RECORD_COLUMNS, Batch, Outcome, Samples, StepResult
from .stepper import Stepper

__all__ = [
    "CAMERA_OUTPUTS",
    "RECORD_COLUMNS",
    "Batch",
    "CameraMeasurement",
    "Controller",
    "Convergence",
    "FiniteDifferenceFeedback",
    "IdealMeasurement",
    "Limits",
    "Measurement",
    "ObserverFeedback",
    "Outcome",
    "ReferenceRun",
    "Samples",
    "Sampling",
    "StateFeedback",
    "StepResult",
    "Stepper",
    "limit_voltage",
    "params_matrix",
    "simulate",
    "simulate_loop",
    "simulate_reference",
]
