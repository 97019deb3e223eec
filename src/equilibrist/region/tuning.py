"""Tuning the saturation-aware design by simulation.

:mod:`equilibrist.design.saturation` derives the gains for given poles (p_u, sigma) in
closed form; which poles recover the largest region on the *nonlinear* saturated model
is a simulation question, answered here with the region tools, so the design layer
imports nothing from simulation (lower layers never import higher ones).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..analysis.null_controllable import largest_along
from ..design.saturation import SaturationAwareDesign, saturation_aware
from ..params import RobotParams
from ..runner import RunConfig
from ..sim import Limits, Outcome, Sampling, simulate
from .tasks import largest_recoverable

__all__ = ["OptimizationResult", "optimize_saturation_aware"]


@dataclass(frozen=True)
class OptimizationResult:
    """Grid search of :func:`optimize_saturation_aware`.

    Attributes
    ----------
    best
        The chosen design.
    largest
        Measured largest recoverable (|alpha0|, |beta0|) of the chosen design, rad.
    limits
        Null-controllable limits along alpha and beta, rad.
    rows
        One dict per grid point: unstable_pole, damping, alpha, beta, score, gain_norm
        and settling_time (s, from 0.9 times the alpha limit; inf if not converged).
    """

    best: SaturationAwareDesign
    largest: tuple[float, float]
    limits: tuple[float, float]
    rows: list[dict[str, float]] = field(default_factory=list)


def optimize_saturation_aware(
    params: RobotParams,
    *,
    unstable_poles: Sequence[float] = (-1.0, -3.0, -10.0, -30.0),
    dampings: Sequence[float] = (0.2, 0.3, 0.5, 1.0, 1.5),
    duration: float = 60.0,
    sampling: Sampling | None = None,
    limits: Limits | None = None,
    n_scan: int = 32,
    tolerance: float = 2e-3,
    tie_tolerance: float = 5e-3,
) -> OptimizationResult:
    """Choose (p_u, sigma) by the measured region on the nonlinear saturated model.

    For every grid point the design
    :func:`~equilibrist.design.saturation.saturation_aware` is built and its largest
    recoverable |alpha0| and |beta0| from rest are measured with
    :func:`~equilibrist.region.largest_recoverable` (scan and bisection; 1.6 + 4.1 +
    4.5, sampled).  The score is the mean of the two as fractions of their
    null-controllable limits.  Designs within ``tie_tolerance`` of the best score count
    as equal (the bisection resolves each limit only to ``tolerance`` of its bracket);
    among them the one that settles fastest from 0.9 times the alpha limit is chosen
    (ties again: the smallest gain norm |k|, which amplifies sensor noise and camera
    biases least - the flywheel speed of a bias is proportional to k, erratum E4).

    Parameters
    ----------
    params
        Robot parameters.
    unstable_poles, dampings
        The grid of p_u and sigma, 1/s.
    duration, sampling, limits
        Simulation options (:class:`~equilibrist.region.RunConfig`; default 1 kHz
        sampled control).
    n_scan, tolerance
        Bisection options (:func:`~equilibrist.region.largest_recoverable`; the final
        bracket is within ``tolerance`` of its upper end); the scan range is 1.25 times
        the null-controllable limit.
    tie_tolerance
        Score difference below which two designs are taken as equal.

    Returns
    -------
    OptimizationResult
    """
    sampling = Sampling(rate=1000.0) if sampling is None else sampling
    checks = Limits() if limits is None else limits
    limits_nc = (
        largest_along(params, (1, 0, 0, 0, 0)),
        largest_along(params, (0, 1, 0, 0, 0)),
    )
    dirs = np.zeros((2, 6))
    dirs[0, 0] = dirs[1, 1] = 1.0
    rows: list[dict[str, float]] = []
    designs = []
    for pu, sigma in itertools.product(unstable_poles, dampings):
        d = saturation_aware(params, unstable_pole=pu, damping=sigma)
        cfg = RunConfig(
            params=params,
            gains=tuple(float(g) for g in d.gains),
            duration=duration,
            sampling=sampling,
            limits=checks,
        )
        res = largest_recoverable(
            cfg,
            dirs,
            s_max=[1.25 * limits_nc[0], 1.25 * limits_nc[1]],
            n_scan=n_scan,
            tolerance=tolerance,
            progress=False,
        )
        a, b = (float(v) for v in res.largest)
        rows.append(
            {
                "unstable_pole": float(pu),
                "damping": float(sigma),
                "alpha": a,
                "beta": b,
                "score": 0.5 * (a / limits_nc[0] + b / limits_nc[1]),
                "gain_norm": float(np.linalg.norm(d.gains)),
            }
        )
        designs.append(d)
    # settling time from 0.9 of the alpha limit: all designs in one batch of the engine
    x0 = np.zeros((len(designs), 6))
    x0[:, 0] = 0.9 * limits_nc[0]
    push = simulate(
        params,
        x0,
        gains=np.array([d.gains for d in designs]),
        duration=duration,
        sampling=sampling,
        limits=checks,
    )
    for r, code, t in zip(rows, push.outcome, push.t_event, strict=True):
        r["settling_time"] = float(t) if code == Outcome.CONVERGED else math.inf
    top = max(r["score"] for r in rows)
    tied = [i for i, r in enumerate(rows) if r["score"] >= top - tie_tolerance]
    i = min(tied, key=lambda j: (rows[j]["settling_time"], rows[j]["gain_norm"]))
    return OptimizationResult(
        best=designs[i],
        largest=(rows[i]["alpha"], rows[i]["beta"]),
        limits=limits_nc,
        rows=rows,
    )
