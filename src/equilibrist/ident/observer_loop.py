"""The sampled linear closed loop of a robot under an observer-based law designed on
another robot: its matrix, how an excitation enters it, and its growth rate.

An :class:`~equilibrist.sim.controllers.ObserverFeedback` samples the measured outputs
at its period, corrects its prior with the gain M and applies u = k . x-hat with a zero-
order hold; the robot is the linearization (1.6) of its own parameters, which may differ
from those the observer was designed on.  The identification experiment
(:mod:`.experiment`) checks with :func:`observer_loop_growth` that its law holds on every
robot it may meet, and the input design (:mod:`.input_design`) uses :func:`loop_matrix`
and :func:`loop_input` to predict the peaks of the excited loop.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..params import RobotParams

__all__ = ["loop_input", "loop_matrix", "observer_loop_growth"]


def loop_matrix(robot: RobotParams, observer) -> NDArray[np.float64]:
    """The sampled linear closed loop of ``robot`` under ``observer``'s law, (10, 10).

    State (x_j, x-bar_j): the robot's reduced state and the observer's prior;
    x-hat_j = x-bar_j + M (C x_j - C x-bar_j), u_j = k . x-hat_j, then
    x_{j+1} = A_d x_j + B_d u_j (the robot, ZOH) and x-bar_{j+1} = A_m x-hat_j +
    B_m u_j (the observer's model).
    """
    from scipy.signal import cont2discrete

    from ..model.linear import voltage_state_space

    A, B = voltage_state_space(robot)
    Ad, Bd, _, _, _ = cont2discrete((A, B, np.eye(5), np.zeros((5, 1))), observer.period)
    M, C, k = observer.M, observer.C, observer.gains
    H = np.eye(5) - M @ C
    F = observer.A_d + np.outer(observer.B_d, k)
    Z = np.zeros((10, 10))
    Z[:5, :5] = Ad + np.outer(Bd[:, 0], k @ M @ C)
    Z[:5, 5:] = np.outer(Bd[:, 0], k @ H)
    Z[5:, :5] = F @ M @ C
    Z[5:, 5:] = F @ H
    return Z


def loop_input(robot: RobotParams, observer) -> tuple[NDArray, NDArray]:
    """How an excitation e_j enters the loop of :func:`loop_matrix`: (b, c_u) with
    (x, x-bar)_{j+1} = Z (x, x-bar)_j + b e_j and u_j = c_u . (x, x-bar)_j + e_j
    (the law's voltage k . x-hat_j plus e_j; the observer is told e_j, so both the robot
    and the observer's model get it)."""
    from scipy.signal import cont2discrete

    from ..model.linear import voltage_state_space

    A, B = voltage_state_space(robot)
    _, Bd, _, _, _ = cont2discrete((A, B, np.eye(5), np.zeros((5, 1))), observer.period)
    M, C, k = observer.M, observer.C, observer.gains
    b = np.concatenate([Bd[:, 0], observer.B_d])
    c_u = np.concatenate([k @ M @ C, k @ (np.eye(5) - M @ C)])
    return b, c_u


def observer_loop_growth(robot: RobotParams, observer) -> float:
    """Growth rate (1/s) of the slowest-decaying mode of the sampled linear closed loop
    of ``robot`` under an :class:`~equilibrist.sim.controllers.ObserverFeedback`
    designed on another robot: ln(spectral radius) / T, < 0 when stable."""
    r = float(np.max(np.abs(np.linalg.eigvals(loop_matrix(robot, observer)))))
    return math.log(r) / observer.period if r > 0 else -math.inf
