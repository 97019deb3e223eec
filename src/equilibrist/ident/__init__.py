"""Grey-box identification of the robot from recorded runs.

* :func:`identify` - the parameters of a prior robot from a log
  (:mod:`equilibrist.runlog`): an equation-error fit of (1.6) + (4.1) in
  linear-in-parameters form, then an output-error fit by multiple shooting on the
  compiled core, with standard errors, correlations and a ``[tolerance]`` table;
* :func:`identifiability` - which combinations of the 15 parameters a run can
  determine (eight) and which must come from a prior;
* :func:`design_experiment` - a safe identification run: a stabilizing law on a robust
  Kalman observer plus an excitation, its amplitude set by the null-controllable region;
* :func:`alpha_limit` - what a controller designed on the fit recovers on the truth.

See docs/identification.md.
"""

from .experiment import Schedule, design_experiment, load_schedule
from .identify import DEFAULT_UNKNOWN, Identification, identify
from .structure import IDENTIFIABLE_COMBINATIONS, LUMPED_NAMES, identifiability
from .validate import alpha_limit

__all__ = [
    "DEFAULT_UNKNOWN",
    "IDENTIFIABLE_COMBINATIONS",
    "LUMPED_NAMES",
    "Identification",
    "Schedule",
    "alpha_limit",
    "design_experiment",
    "identifiability",
    "identify",
    "load_schedule",
]
