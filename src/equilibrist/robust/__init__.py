"""Robots that are not nominal: Monte Carlo over robots within tolerance, initial states
and sensor errors (:mod:`.analysis`), which parameters hurt (:mod:`.sensitivity`),
margins at the plant input (:mod:`.margins`), and the scenario design of the
``robust`` gains (:mod:`.design`)."""

from .analysis import DEFAULT_CONTROLLERS, MonteCarlo, RobustResult, robust_analysis
from .design import DesignOptions, RobustDesign, design_robust
from .margins import InputMargins, input_margins
from .sensitivity import Sensitivity, first_order_indices

__all__ = [
    "DEFAULT_CONTROLLERS",
    "DesignOptions",
    "InputMargins",
    "MonteCarlo",
    "RobustDesign",
    "RobustResult",
    "Sensitivity",
    "design_robust",
    "first_order_indices",
    "input_margins",
    "robust_analysis",
]
