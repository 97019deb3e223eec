"""Controller design: the paper's closed-form gains (sects. 3-4)."""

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

__all__ = [
    "PAPER_FAST_BASE_POLES",
    "PAPER_SLOW_POLES",
    "K4ZeroDesign",
    "char_poly_coeffs",
    "criterion_46",
    "k4_zero_design",
    "paper_fast_gains",
    "paper_gains",
    "paper_slow_gains",
    "saturated_voltage",
    "z_c_bar",
]
