"""Regions of attraction of a controller on the nonlinear saturated model, beside the
theoretical limits: the paper's (5.18) and the exact null-controllable region."""

from .runner import RunConfig, evaluate
from .tasks import (
    BisectionResult,
    FractionResult,
    SliceResult,
    largest_recoverable,
    recoverable_fraction,
    region_slice,
)
from .theory import LIMITS, limit_along, slab_coefficients

__all__ = [
    "LIMITS",
    "BisectionResult",
    "FractionResult",
    "RunConfig",
    "SliceResult",
    "evaluate",
    "largest_recoverable",
    "limit_along",
    "recoverable_fraction",
    "region_slice",
    "slab_coefficients",
]
