"""Is a fixed RK4 step fine enough for the closed loop it integrates?

A step ``dt`` maps each pole lambda of the linearized dynamics to RK4's amplification
R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 with z = lambda dt, where the exact flow has
e^z.  The pole RK4 actually integrates is lambda_rk = log R(z) / dt; its relative error
|lambda_rk / lambda - 1| grows like |z|^4 / 120 (1e-9 at |z| = 0.03, 1 % at about
|z| = 0.85, 45 % at z = -2), and beyond |z| = 2.785 on the negative real axis RK4 is
unstable where the robot is not.  The poles that matter depend on how the voltage is
made:

* continuous control: those of the unsaturated loop A_u + B_u k (4.3) and of the
  saturated one (u = +-u0 held: A_u alone), since a run may spend time in either;
* sampled control or a given voltage: A_u alone, u being constant within every step.

:func:`check_step` warns (:class:`~equilibrist.errors.CoarseStepWarning`) when some pole
is more than :data:`POLE_ERROR_LIMIT` off, and refuses (``ParameterError`` naming
``dt``) when RK4 turns a decaying pole into a growing one: then every outcome of the run
is an artifact of the step.  Both messages give the number and the largest step that
would do.  Error-controlled steps (``method="tsit5"``) are not checked: their error
estimate does this job at every step.  The linearization is the one at the upright
equilibrium (:func:`equilibrist.model.linear.voltage_state_space`); far from it the
poles differ, which the check cannot see.

Examples
--------
>>> from equilibrist import RobotParams
>>> from equilibrist.design.paper import paper_fast_gains
>>> r = step_report(RobotParams(), paper_fast_gains(), dt=0.1, law=True)
>>> r.loop, round(abs(r.z), 2), round(r.error, 2), r.stable
('saturated', 1.93, 0.4, True)
>>> step_report(RobotParams(), paper_fast_gains(), dt=1e-3, law=True).error < 1e-8
True
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import CoarseStepWarning, ParameterError
from ..model.linear import voltage_state_space
from ..params import PARAM_FIELDS, RobotParams

__all__ = [
    "MAX_ROWS_CHECKED",
    "POLE_ERROR_LIMIT",
    "REFUSE_ERROR_LIMIT",
    "StepReport",
    "check_step",
    "rk4_pole_error",
    "rk4_stable",
    "step_report",
]

#: Relative error of RK4's image of a pole above which a command refuses the run unless
#: the user insists (``--force-step``; ``check_step(refuse_above=...)``).
REFUSE_ERROR_LIMIT = 0.10
#: Relative error of RK4's image of a pole above which a run is warned about.
POLE_ERROR_LIMIT = 0.01
#: Distinct (robot, gains) rows linearized at most; larger batches are checked on this
#: many rows spread evenly over the batch.
MAX_ROWS_CHECKED = 256


def _rk4_amplification(z: complex) -> complex:
    return 1.0 + z * (1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)))


def rk4_pole_error(z: complex) -> float:
    """Relative error |log R(z) / z - 1| of RK4's image of the pole lambda = z / dt."""
    if z == 0:
        return 0.0
    R = _rk4_amplification(complex(z))
    if R == 0:
        return math.inf
    return abs(cmath.log(R) / z - 1.0)


def rk4_stable(z: complex) -> bool:
    """False where RK4 makes a pole that does not grow (Re z <= 0) grow: |R(z)| > 1.

    A margin of 1e-9 keeps undamped poles (Re z = 0 to rounding), which RK4 damps a
    little for |z| < 2.83, from being called unstable by rounding.
    """
    z = complex(z)
    return z.real > 0 or abs(_rk4_amplification(z)) <= 1.0 + 1e-9


@dataclass(frozen=True)
class StepReport:
    """The pole of the linearized loop that RK4 at step ``dt`` integrates worst.

    Attributes
    ----------
    dt
        The step, s.
    pole
        The pole, 1/s.
    loop
        ``"unsaturated"`` (A_u + B_u k), ``"saturated"`` or ``"held voltage"`` (A_u).
    z
        pole * dt.
    error
        Relative error of RK4's image of the pole (:func:`rk4_pole_error`).
    stable
        False if RK4 makes this decaying pole grow.
    dt_ok
        Largest step at which every pole is within :data:`POLE_ERROR_LIMIT`, s (NaN
        where :func:`check_step` found the step fine and did not need it).
    """

    dt: float
    pole: complex
    loop: str
    z: complex
    error: float
    stable: bool
    dt_ok: float


def _dt_ok(pole: complex) -> float:
    """Largest dt with rk4_pole_error(pole dt) <= POLE_ERROR_LIMIT (bisection)."""
    if pole == 0:
        return math.inf
    lo, hi = 0.0, 3.0 / abs(pole)
    while rk4_pole_error(pole * hi) <= POLE_ERROR_LIMIT:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rk4_pole_error(pole * mid) <= POLE_ERROR_LIMIT:
            lo = mid
        else:
            hi = mid
    return lo


def _poles(params: RobotParams, gains: NDArray | None) -> list[tuple[str, NDArray]]:
    A_u, B_u = voltage_state_space(params)
    out = [("saturated" if gains is not None else "held voltage", np.linalg.eigvals(A_u))]
    if gains is not None:
        k = np.asarray(gains, dtype=float).reshape(1, 5)
        out.insert(0, ("unsaturated", np.linalg.eigvals(A_u + B_u @ k)))
    return out


def step_report(params: RobotParams, gains: NDArray | None, *, dt: float, law: bool) -> StepReport:
    """The worst-integrated pole of one robot and law at RK4 step ``dt``.

    ``law``: continuous control by the law with ``gains`` (both loops count); otherwise
    the voltage is constant within each step (the open loop A_u alone).
    """
    k = None if gains is None or not law else tuple(np.asarray(gains, dtype=float).tolist())
    row = tuple(getattr(params, f) for f in PARAM_FIELDS)
    report = _report(row, k, float(dt))
    assert report is not None
    return dataclasses.replace(report, dt_ok=_row_dt_ok(row, k))


@functools.lru_cache(maxsize=1024)
def _row_poles(
    row: tuple[float, ...], gains: tuple[float, ...] | None
) -> tuple[tuple[str, tuple[complex, ...]], ...] | None:
    # cached: an engine call checks its step once per distinct robot and gains, and a
    # sweep calls the engine many times with the same ones
    try:
        params = RobotParams(**dict(zip(PARAM_FIELDS, row, strict=True)))
    except (ParameterError, TypeError, ValueError):
        return None  # a raw parameter row that is no valid robot: nothing to linearize
    poles = _poles(params, None if gains is None else np.array(gains))
    return tuple((loop, tuple(complex(lam) for lam in lams)) for loop, lams in poles)


@functools.lru_cache(maxsize=4096)
def _report(
    row: tuple[float, ...], gains: tuple[float, ...] | None, dt: float
) -> StepReport | None:
    """The worst pole of one row (``dt_ok`` left NaN: :func:`_row_dt_ok` costs more)."""
    loops = _row_poles(row, gains)
    if loops is None:
        return None
    worst: StepReport | None = None
    for loop, poles in loops:
        for lam in poles:
            z = lam * dt
            err = rk4_pole_error(z)
            stable = rk4_stable(z)
            if worst is None or (not stable, err) > (not worst.stable, worst.error):
                worst = StepReport(dt, lam, loop, z, err, stable, math.nan)
    return worst


@functools.lru_cache(maxsize=1024)
def _row_dt_ok(row: tuple[float, ...], gains: tuple[float, ...] | None) -> float:
    """Largest step at which every pole of the row is within :data:`POLE_ERROR_LIMIT`."""
    loops = _row_poles(row, gains)
    return min((_dt_ok(lam) for _, poles in loops or () for lam in poles), default=math.inf)


def _rows(P: NDArray, K: NDArray | None) -> list[tuple[tuple, tuple | None]]:
    """Distinct (robot, gains) rows of a batch, at most :data:`MAX_ROWS_CHECKED`."""
    if len(P) <= 1 or ((P == P[0]).all() and (K is None or (K == K[0]).all())):
        M = P[:1] if K is None else np.hstack([P[:1], K[:1]])  # one row (no copy of all)
    else:
        M = P if K is None else np.hstack([P, K])
        if len(M) > MAX_ROWS_CHECKED * 16:
            M = M[np.linspace(0, len(M) - 1, MAX_ROWS_CHECKED * 16).astype(int)]
        M = np.unique(M, axis=0)
        if len(M) > MAX_ROWS_CHECKED:
            M = M[np.linspace(0, len(M) - 1, MAX_ROWS_CHECKED).astype(int)]
    n_p = len(PARAM_FIELDS)
    return [(tuple(m[:n_p].tolist()), None if K is None else tuple(m[n_p:].tolist())) for m in M]


def check_step(
    P: NDArray,
    K: NDArray | None,
    *,
    dt: float,
    law: bool,
    spelling: Mapping[str, str] | None = None,
    stacklevel: int = 3,
    refuse_above: float | None = None,
) -> StepReport | None:
    """Refuse or warn when RK4's step ``dt`` is too coarse for the batch's closed loop.

    Parameters
    ----------
    P, K
        Parameter matrix (N, 15) and effective gains (N, 5) of the batch (K None: the
        voltage is given, not made by a law).
    dt
        The RK4 step, s.
    law
        True for continuous control by the law (both loops are checked), False for
        sampled control or a given voltage (the open loop).
    spelling
        How the caller spells ``dt`` and ``method`` (a command line: ``--dt``; a
        ``method`` of None: the caller has no other method to suggest; a
        ``force_step``: how the caller insists on a refused step).
    refuse_above
        Refuse (``ParameterError``) a step that puts a pole more than this relative
        error off (None: only warn; the commands use :data:`REFUSE_ERROR_LIMIT`).

    Returns
    -------
    StepReport or None
        The worst pole over the batch's rows (None if no row is a valid robot).

    Raises
    ------
    ParameterError
        If RK4 at ``dt`` is unstable for a decaying pole of the loop.

    Warns
    -----
    CoarseStepWarning
        If a pole's RK4 image is more than :data:`POLE_ERROR_LIMIT` off.
    """
    spell = dict(spelling or {})
    name_dt = spell.get("dt", "dt")
    name_method = spell.get("method", "method")
    rows = [(row, gains) for row, gains in _rows(P, K if law else None)]
    reports = [(r, row, gains) for row, gains in rows if (r := _report(row, gains, dt))]
    if not reports:
        return None
    worst = max((r for r, _, _ in reports), key=lambda r: (not r.stable, r.error))
    if worst.stable and worst.error <= POLE_ERROR_LIMIT:
        return worst
    worst = dataclasses.replace(
        worst, dt_ok=min(_row_dt_ok(row, gains) for _, row, gains in reports)
    )
    pole = worst.pole
    shown = f"{pole.real:.4g}" if abs(pole.imag) < 1e-9 * abs(pole) else f"{pole:.4g}"
    head = (
        f"`{name_dt}` = {dt!r} s is too coarse for this closed loop: its "
        f"{worst.loop} pole {shown} 1/s gives |lambda dt| = {abs(worst.z):.3g}"
    )
    advice = (
        f"give `{name_dt}` <= {_round_down(worst.dt_ok):g} s (every pole within "
        f"{POLE_ERROR_LIMIT:.0%})"
    )
    if name_method:
        advice += f" or `{name_method}` = tsit5 (error-controlled steps)"
    if worst.stable and refuse_above is not None and worst.error > refuse_above:
        insist = spell.get("force_step")
        raise ParameterError(
            f"{head}, where RK4 integrates that pole {worst.error:.0%} off (more than "
            f"{refuse_above:.0%}): outcomes would be artifacts of the step; {advice}"
            + (f", or {insist} to run it anyway" if insist else ""),
            field=name_dt,
            value=dt,
        )
    if not worst.stable:
        raise ParameterError(
            f"{head}, where RK4 is unstable (|R(lambda dt)| = "
            f"{abs(_rk4_amplification(worst.z)):.3g} > 1 for a pole that does not grow): every "
            f"outcome would be an artifact of the step; {advice}",
            field=name_dt,
            value=dt,
        )
    warnings.warn(
        f"{head}, where RK4 integrates that pole {worst.error:.0%} off: outcomes may be "
        f"artifacts of the step; {advice}",
        CoarseStepWarning,
        stacklevel=stacklevel,
    )
    return worst


def _round_down(x: float) -> float:
    """``x`` rounded down to two significant digits."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x)) - 1
    return math.floor(x / 10**e) * 10**e
