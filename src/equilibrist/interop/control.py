"""The robot as python-control systems: linear plant, nonlinear plant, saturated law.

* :func:`linear_plant` - ``x' = A_u x + B_u u`` of (3.1) + (4.2) on the reduced state
  ``(alpha, beta, alpha', beta', phi')`` with the motor voltage ``u`` as input, as a
  :class:`control.StateSpace` whose outputs are the states;
* :func:`nonlinear_plant` - the full equations (1.6) with the drive law (4.1) on
  ``(alpha, beta, phi, alpha', beta', phi')`` as a :class:`control.NonlinearIOSystem`;
  the input is the voltage applied to the motor, *without* saturation;
* :func:`saturated_feedback` - the static law (4.5), u = clip(k . x, -u0, u0);
* :func:`closed_loop` - plant and law joined by :func:`control.interconnect`.

Signals carry the names of :data:`equilibrist.model.dynamics.STATE_NAMES` and
:data:`equilibrist.model.linear.REDUCED_STATE_NAMES`, and ``u``, so the systems connect
by name with the rest of python-control.  The nonlinear plant calls
:func:`equilibrist.model.dynamics.rhs`, the package's one definition of (1.6).

Python-control's own ``params`` argument (a dict passed to the update function) is not
used: the robot's parameters are a :class:`~equilibrist.params.RobotParams`, bound when
the system is built.  Build a new system for another robot.

Examples
--------
>>> import control as ct
>>> from equilibrist import RobotParams
>>> from equilibrist.design.paper import paper_slow_gains
>>> from equilibrist.interop.control import closed_loop
>>> p = RobotParams()
>>> sys = closed_loop(p, paper_slow_gains(p))
>>> r = ct.input_output_response(sys, [0.0, 1.0], X0=[0.001, 0, 0, 0, 0, 0])
>>> r.outputs.shape
(7, 2)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..model.dynamics import STATE_NAMES, rhs
from ..model.linear import REDUCED_STATE_NAMES, voltage_state_space
from ..params import RobotParams
from ..sim.core import limit_voltage

try:
    import control as ct
except ImportError as err:  # pragma: no cover - exercised only without python-control
    raise ImportError(
        "equilibrist.interop.control needs python-control: pip install control"
    ) from err

if TYPE_CHECKING:
    from control import InterconnectedSystem, NonlinearIOSystem, StateSpace

__all__ = [
    "INPUT_NAME",
    "closed_loop",
    "linear_plant",
    "nonlinear_plant",
    "saturated_feedback",
]

#: Name of the voltage signal, V.
INPUT_NAME = "u"

#: Positions of the reduced state (alpha, beta, alpha', beta', phi') in the full one.
_REDUCED = [0, 1, 3, 4, 5]


def _gains(gains: ArrayLike) -> NDArray[np.float64]:
    k = np.asarray(gains, dtype=float)
    if k.shape != (5,) or not np.all(np.isfinite(k)):
        raise ParameterError(
            f"`gains` must be 5 finite numbers (k1..k5 of (4.3)), got {np.asarray(gains)!r}",
            field="gains",
        )
    return k


def linear_plant(params: RobotParams, *, name: str = "equilibrist_linear") -> StateSpace:
    """The linear voltage plant (3.1) + (4.2) as a :class:`control.StateSpace`.

    Parameters
    ----------
    params
        Robot parameters.
    name
        System name for python-control.

    Returns
    -------
    control.StateSpace
        States and outputs ``alpha, beta, alpha_dot, beta_dot, phi_dot`` (C = I, D = 0),
        input ``u`` (motor voltage, V).  The matrices are
        :func:`equilibrist.model.linear.voltage_state_space`.

    Examples
    --------
    >>> from equilibrist import RobotParams
    >>> sys = linear_plant(RobotParams())
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (5, 1, 5)
    """
    A, B = voltage_state_space(params)
    n = A.shape[0]
    return ct.ss(
        A,
        B,
        np.eye(n),
        np.zeros((n, 1)),
        states=list(REDUCED_STATE_NAMES),
        inputs=[INPUT_NAME],
        outputs=list(REDUCED_STATE_NAMES),
        name=name,
    )


def nonlinear_plant(params: RobotParams, *, name: str = "equilibrist_plant") -> NonlinearIOSystem:
    """The nonlinear plant (1.6) with the drive (4.1) as a :class:`control.NonlinearIOSystem`.

    Parameters
    ----------
    params
        Robot parameters.
    name
        System name for python-control.

    Returns
    -------
    control.NonlinearIOSystem
        States and outputs ``alpha, beta, phi, alpha_dot, beta_dot, phi_dot``, input
        ``u`` (the voltage at the motor, V, not saturated: put a saturation in front, e.g.
        :func:`saturated_feedback`).  The update function is
        :func:`equilibrist.model.dynamics.rhs`.

    Notes
    -----
    Linearized at the origin (:func:`control.linearize`), the plant equals
    :func:`linear_plant` with the phi row and column added: phi is cyclic (tested).
    """

    def update(t: float, x: NDArray, u: NDArray, _params: Any = None) -> NDArray:
        return rhs(params, x, u[0])

    def output(t: float, x: NDArray, u: NDArray, _params: Any = None) -> NDArray:
        return np.asarray(x, dtype=float)

    return ct.nlsys(
        update,
        output,
        states=list(STATE_NAMES),
        inputs=[INPUT_NAME],
        outputs=list(STATE_NAMES),
        name=name,
    )


def saturated_feedback(
    params: RobotParams, gains: ArrayLike, *, name: str = "saturated_feedback"
) -> NonlinearIOSystem:
    """The saturated voltage law (4.5), u = clip(k . x, -u0, u0), as a static system.

    Parameters
    ----------
    params
        Robot parameters (only ``u0`` is used).
    gains
        Voltage gains k1..k5 of (4.3) on ``(alpha, beta, alpha', beta', phi')``.
    name
        System name for python-control.

    Returns
    -------
    control.NonlinearIOSystem
        No states; inputs ``alpha, beta, alpha_dot, beta_dot, phi_dot``, output ``u``.

    Raises
    ------
    ParameterError
        If ``gains`` is not 5 finite numbers.
    """
    k = _gains(gains)
    u0 = params.u0

    def output(t: float, x: NDArray, y: NDArray, _params: Any = None) -> NDArray:
        return limit_voltage(np.atleast_1d(np.dot(k, y)), u0)

    return ct.nlsys(
        None,
        output,
        inputs=list(REDUCED_STATE_NAMES),
        outputs=[INPUT_NAME],
        name=name,
    )


def closed_loop(
    params: RobotParams, gains: ArrayLike, *, name: str = "equilibrist_closed_loop"
) -> InterconnectedSystem:
    """Nonlinear plant under the saturated law: :func:`control.interconnect` of both.

    Parameters
    ----------
    params
        Robot parameters.
    gains
        Voltage gains k1..k5 of (4.3).
    name
        System name for python-control.

    Returns
    -------
    control.InterconnectedSystem
        No inputs; the six states of :func:`nonlinear_plant`; outputs the six states
        and the voltage ``u``.  It is the continuous closed loop that
        :func:`equilibrist.sim.reference.simulate_reference` integrates.
    """
    plant = nonlinear_plant(params)
    law = saturated_feedback(params, gains)
    return ct.interconnect(
        [plant, law],
        inputs=[],
        outputs=[*STATE_NAMES, INPUT_NAME],
        name=name,
    )
