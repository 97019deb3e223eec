"""Regions of attraction of a controller on the nonlinear saturated model, beside the
theoretical limits: the paper's (5.18) and the exact null-controllable region."""

from ..runner import MAX_STATES, RunConfig, evaluate
from .tasks import (
    BisectionResult,
    FractionResult,
    SliceResult,
    bracket_boundary,
    largest_recoverable,
    recoverable_fraction,
    region_slice,
)
from .theory import LIMITS, limit_along, slab_coefficients

__all__ = [
    "LIMITS",
    "MAX_STATES",
    "BisectionResult",
    "FractionResult",
    "RunConfig",
    "SliceResult",
    "bracket_boundary",
    "evaluate",
    "largest_recoverable",
    "limit_along",
    "recoverable_fraction",
    "region_slice",
    "slab_coefficients",
]
