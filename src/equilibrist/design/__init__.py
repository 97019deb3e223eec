"""Controller design: the paper's closed-form gains (sects. 3-4), LQR and a
saturation-aware law on the unstable mode.  Each design returns plain gains; the
registry (:mod:`equilibrist.registry`) maps names to them, and MPC, a controller with
its own state, lives with the other runtime controllers in :mod:`equilibrist.sim`."""

from .lqr import LQRDesign, dlqr, lqr
from .paper import (
    PAPER_FAST_BASE_POLES,
    PAPER_SLOW_POLES,
    K4ZeroDesign,
    char_poly_coeffs,
    criterion_46,
    k4_zero_design,
    paper_fast_gains,
    paper_gains,
    paper_slow_gains,
    z_c_bar,
)
from .saturation import SaturationAwareDesign, saturation_aware, saturation_aware_gains

__all__ = [
    "PAPER_FAST_BASE_POLES",
    "PAPER_SLOW_POLES",
    "K4ZeroDesign",
    "LQRDesign",
    "SaturationAwareDesign",
    "char_poly_coeffs",
    "criterion_46",
    "dlqr",
    "k4_zero_design",
    "lqr",
    "paper_fast_gains",
    "paper_gains",
    "paper_slow_gains",
    "saturation_aware",
    "saturation_aware_gains",
    "z_c_bar",
]
