"""Physics of the robot-equilibrist: kinematics (1.1), dynamics (1.6) with the drive
(4.1), and the linear model of sections 2-4."""

from .dynamics import (
    STATE_NAMES,
    accelerations,
    force_function,
    force_vector,
    generalized_force,
    kinetic_energy,
    mass_matrix,
    rhs,
    total_energy,
)
from .kinematics import points
from .linear import (
    closed_loop_matrix,
    controllability_det_formula,
    controllability_matrix,
    numerical_jacobian,
    open_loop_roots,
    paper_state_space,
    voltage_state_space,
)

__all__ = [
    "STATE_NAMES",
    "accelerations",
    "closed_loop_matrix",
    "controllability_det_formula",
    "controllability_matrix",
    "force_function",
    "force_vector",
    "generalized_force",
    "kinetic_energy",
    "mass_matrix",
    "numerical_jacobian",
    "open_loop_roots",
    "paper_state_space",
    "points",
    "rhs",
    "total_energy",
    "voltage_state_space",
]
