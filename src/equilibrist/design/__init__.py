"""Controller design: the paper's closed-form gains (sects. 3-4), LQR, a
saturation-aware law on the unstable mode, and MPC with the voltage bound."""

from .lqr import LQRDesign, dlqr, lqr
from .mpc import MPCController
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
    saturated_voltage,
    z_c_bar,
)
from .saturation import SaturationAwareDesign, saturation_aware, saturation_aware_gains

__all__ = [
    "PAPER_FAST_BASE_POLES",
    "PAPER_SLOW_POLES",
    "K4ZeroDesign",
    "LQRDesign",
    "MPCController",
    "SaturationAwareDesign",
    "char_poly_coeffs",
    "criterion_46",
    "dlqr",
    "k4_zero_design",
    "lqr",
    "paper_fast_gains",
    "paper_gains",
    "paper_slow_gains",
    "saturated_voltage",
    "saturation_aware",
    "saturation_aware_gains",
    "z_c_bar",
]
