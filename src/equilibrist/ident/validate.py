"""Does the identified model design as well as the truth?  The alpha limit it recovers.

The test of an identification is the controller designed from it.  For a simulated
robot the truth is known, so :func:`alpha_limit` measures, on the *true* robot, the
largest tilt |alpha0| from rest that a controller recovers
(:func:`~equilibrist.region.tasks.largest_recoverable`: scan and bisection on the
nonlinear saturated model), for the controller designed on any robot - the
identified one, the prior, or the truth itself (the robot's own limit).
"""

from __future__ import annotations

import numpy as np

from ..params import RobotParams

__all__ = ["alpha_limit"]


def alpha_limit(
    truth: RobotParams,
    designed_on: RobotParams,
    *,
    controller: str = "saturation-aware",
    rate: float = 1000.0,
    duration: float = 30.0,
    tolerance: float = 2e-3,
) -> float:
    """Largest |alpha0| (rad, from rest) that ``controller`` designed on ``designed_on``
    recovers on ``truth``: the last converged scale of the bisection.

    Ideal sensors, sampled control at ``rate`` Hz, ``duration`` s per run; the scan
    reaches 1.25 times the true robot's null-controllable limit (no controller
    recovers more, :mod:`equilibrist.analysis.null_controllable`).
    """
    from ..analysis.null_controllable import largest_along
    from ..region.tasks import largest_recoverable
    from ..registry import design_gains
    from ..runner import RunConfig
    from ..sim.options import Sampling

    gains = design_gains(controller, designed_on, rate=rate)
    config = RunConfig(
        params=truth,
        gains=tuple(float(g) for g in gains),
        duration=duration,
        sampling=Sampling(dt=1e-3, rate=rate),
    )
    s_max = 1.25 * largest_along(truth, [1.0, 0.0, 0.0, 0.0, 0.0])
    result = largest_recoverable(
        config,
        np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]]),
        s_max=s_max,
        n_scan=24,
        n_scan_log=0,
        tolerance=tolerance,
        progress=False,
    )
    return float(result.largest[0])
