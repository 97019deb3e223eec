"""Which parameters a recorded run can determine: the lumped coefficients of (1.4).

The equations of motion (1.6) with the drive (4.1) involve the 15 parameters only
through nine lumped coefficients::

    b, c, d, e, a_alphaphi, a_phiphi, c1, c2   (1.4), (4.1)        and g / R

(k = R (M + m)(2 R + z'_c) of (1.4) is b + c identically, so it is not a tenth).  Two
facts follow, and they decide what identification can do:

* The three equations (1.6) are homogeneous of degree one in the first eight: multiply
  b, c, d, e, a_alphaphi, a_phiphi, c1 and c2 by one number and every motion under every
  voltage is the same.  A run determines their *ratios* only - seven numbers - and g/R,
  eight combinations in all (:data:`IDENTIFIABLE_COMBINATIONS`).  A common scale of all
  inertias, masses and drive constants is invisible; it must come from a prior (a
  weighed mass, a measured length, a datasheet's c1).
* ``u0`` does not enter (1.6) at all: a log records the voltage the motor got, so the
  limit is never seen (it is a design input, not a measured property).

Of the 14 parameters that enter, at most 8 can therefore be estimated and at least 6
must be known.  :func:`identifiability` checks a chosen set of unknowns against the
rest held fixed (the rank of the map from the unknowns to the lumped coefficients,
modulo the common scale) and names the null directions when the set is too large - for
example J, J_m, J_u and gamma together (a_alphaphi, a_phiphi and d fix only three
combinations of the four).  Whether a particular *run* excites what the structure allows
is a separate question, answered by the Fisher information of the fit
(:mod:`equilibrist.ident.output_error`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..params import PARAM_FIELDS, RobotParams

__all__ = [
    "IDENTIFIABLE_COMBINATIONS",
    "LUMPED_NAMES",
    "NOT_IN_MOTION",
    "Identifiability",
    "identifiability",
    "lumped",
    "lumped_jacobian",
    "unchecked",
    "with_values",
]

#: The lumped coefficients through which the 15 parameters enter (1.6) + (4.1).
LUMPED_NAMES: tuple[str, ...] = (
    "b",
    "c",
    "d",
    "e",
    "a_alphaphi",
    "a_phiphi",
    "c1",
    "c2",
    "g_over_R",
)
#: The first eight lumped coefficients are seen up to one common factor.
_SCALED = 8
#: How many independent combinations of the parameters a run can determine.
IDENTIFIABLE_COMBINATIONS = len(LUMPED_NAMES) - 1
#: Parameters that do not enter the motion (1.6) + (4.1) at all.
NOT_IN_MOTION: tuple[str, ...] = ("u0",)
#: Relative singular value below which a direction counts as structurally null.
_RANK_RTOL = 1e-8
#: Relative step of the central differences of :func:`lumped_jacobian` (the lumped
#: coefficients are polynomials of degree <= 3 in the parameters, and g/R: the
#: truncation error is ~ step^2 = 1e-10 relative).
_STEP = 1e-5


def lumped(params: RobotParams | Unchecked) -> NDArray[np.float64]:
    """The lumped coefficients :data:`LUMPED_NAMES` of a robot, shape (9,)."""
    p = params
    return np.array([p.b, p.c, p.d, p.e, p.a_alphaphi, p.a_phiphi, p.c1, p.c2, p.g / p.R])


def with_values(params: RobotParams, names: Sequence[str], values: Sequence[float]) -> RobotParams:
    """``params`` with the parameters ``names`` set to ``values`` (validated)."""
    d = params.to_dict()
    d.update({n: float(v) for n, v in zip(names, values, strict=True)})
    return RobotParams(**d)


class Unchecked:
    """A parameter record without validation, with the derived coefficients of (1.4).

    For finite differences and trial steps that may step a hair across a physical
    limit (c2 = 0, say); the coefficients are :class:`~equilibrist.params.RobotParams`'s
    own properties, not a copy.
    """

    def __init__(self, values: dict[str, float]) -> None:
        self.__dict__.update(values)

    z_c = RobotParams.z_c
    b = RobotParams.b
    c = RobotParams.c
    d = RobotParams.d
    e = RobotParams.e
    a_alphaphi = RobotParams.a_alphaphi
    a_phiphi = RobotParams.a_phiphi


def unchecked(params: RobotParams, names: Sequence[str] = (), values: Sequence[float] = ()):
    """``params`` with ``names`` set to ``values``, not validated (:class:`Unchecked`)."""
    d = params.to_dict()
    d.update({n: float(v) for n, v in zip(names, values, strict=True)})
    return Unchecked(d)


def lumped_jacobian(params: RobotParams, names: Sequence[str]) -> NDArray[np.float64]:
    """d(lumped)/d(log |p|) for the parameters ``names``: shape (9, len(names)).

    Column j is the change of the lumped coefficients per relative change of parameter
    j (p_j dl/dp_j; for a parameter at 0, c2 = 0, per unit change), by central
    differences (exact to ~1e-10 relative for these polynomials).
    """
    names = tuple(names)
    out = np.empty((len(LUMPED_NAMES), len(names)))
    for j, name in enumerate(names):
        x = getattr(params, name)
        scale = abs(x) if x != 0.0 else 1.0
        h = _STEP * scale
        plus = lumped(unchecked(params, [name], [x + h]))
        minus = lumped(unchecked(params, [name], [x - h]))
        out[:, j] = (plus - minus) / (2.0 * _STEP)
    return out


def _scale_direction(params: RobotParams) -> NDArray[np.float64]:
    """The change of the lumped coefficients under a common scale: invisible to (1.6)."""
    s = lumped(params)
    s[_SCALED:] = 0.0
    return s


@dataclass(frozen=True)
class Identifiability:
    """Whether a set of unknown parameters is determined by the motion (structurally).

    Attributes
    ----------
    free
        The unknown parameters (the others held at their prior values).
    rank
        Number of independent combinations of ``free`` that reach the motion.
    null_directions
        Relative changes of ``free`` (one row per direction, unit norm, largest entry
        positive) that leave the motion unchanged; empty when identifiable.
    """

    free: tuple[str, ...]
    rank: int
    null_directions: NDArray[np.float64]

    @property
    def identifiable(self) -> bool:
        """True when every unknown is determined (no null direction)."""
        return self.rank == len(self.free)

    def describe(self) -> list[str]:
        """Each null direction as text, e.g. ``"+0.71 J +0.71 J_m"`` (relative changes)."""
        lines = []
        for v in self.null_directions:
            order = np.argsort(-np.abs(v))
            lines.append(" ".join(f"{v[i]:+.2f} {self.free[i]}" for i in order if abs(v[i]) > 5e-3))
        return lines


def identifiability(params: RobotParams, free: Sequence[str]) -> Identifiability:
    """Structural identifiability of the unknowns ``free`` with the rest known.

    The unknowns are determined by the motion exactly when no relative change of them
    moves the lumped coefficients along the invisible common scale (or not at all):
    when ``[lumped_jacobian(free), scale direction]`` has full column rank.  The null
    directions are those of that matrix, restricted to the parameters.

    Raises
    ------
    ParameterError
        For an unknown name, a name given twice, or ``u0`` (it does not enter (1.6)).

    Examples
    --------
    >>> from equilibrist import RobotParams
    >>> identifiability(RobotParams(), ["J", "J_m", "J_u", "J0", "c1", "c2"]).identifiable
    True
    >>> r = identifiability(RobotParams(), ["J", "J_m", "J_u", "gamma"])
    >>> r.rank, len(r.null_directions)
    (3, 1)
    """
    free = tuple(free)
    check_free(free)
    D = lumped_jacobian(params, free)
    A = np.column_stack([D, _scale_direction(params)])
    # rows in relative units, so that a small coefficient (e) counts like a large one (d)
    row = np.abs(lumped(params))
    A = A / np.where(row > 0, row, 1.0)[:, None]
    _, sv, vt = np.linalg.svd(A)  # vt is square: rows beyond len(sv) are null too
    null = vt[int(np.sum(sv > _RANK_RTOL * sv[0])) :]
    # a null vector of A is (parameter change, scale); the parameter parts of a basis
    # are independent (the scale direction alone is never null), so orthonormalize them
    dirs = np.zeros((0, len(free)))
    if null.shape[0]:
        q, _ = np.linalg.qr(null[:, : len(free)].T)
        dirs = q.T * np.sign(q.T[np.arange(q.shape[1]), np.argmax(np.abs(q.T), axis=1)])[:, None]
    return Identifiability(free=free, rank=len(free) - len(dirs), null_directions=dirs)


def check_free(free: Sequence[str], *, option: str = "free") -> None:
    """Refuse unknown names, repeats, and parameters that do not enter the motion."""
    bad = [n for n in free if n not in PARAM_FIELDS]
    if bad:
        raise ParameterError(
            f"`{option}`: unknown parameter {bad[0]!r}; allowed: {', '.join(PARAM_FIELDS)}",
            field=option,
            value=bad[0],
        )
    if len(set(free)) != len(free):
        raise ParameterError(f"`{option}` names a parameter twice: {list(free)!r}", field=option)
    out = [n for n in free if n in NOT_IN_MOTION]
    if out:
        raise ParameterError(
            f"`{option}`: {out[0]} cannot be estimated: it is the voltage limit and does not "
            "enter the motion (1.6) (a log records the voltage the motor got)",
            field=option,
            value=out[0],
        )
    if not free:
        raise ParameterError(f"`{option}` must name at least one parameter", field=option)
