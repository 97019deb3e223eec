"""Parameter tolerances: how well the robot a user built is known, and robots drawn from it.

A robot file may carry a ``[tolerance]`` table beside the parameters::

    M = 2.0
    c2 = 0.76
    # ...
    [tolerance]
    M = 0.05                                          # +-5 %, uniform (shorthand)
    J = { absolute = 0.03 }                           # +-0.03 kg m^2, uniform
    c2 = { relative = 0.2, distribution = "normal" }  # standard deviation 20 %

Each entry is a *relative* bound (0.1 = +-10 % of the nominal value) or an *absolute*
one (in the parameter's unit), with a distribution: ``uniform`` on the interval
nominal +- bound (the default), or ``normal`` with the bound as its standard deviation,
truncated to physical values (a draw that is not a valid :class:`~equilibrist.params.
RobotParams` is drawn again).  Parameters not named are exact.

Validation is that of the parameters: a negative bound, a relative bound of 100 % or
more, an unknown name or distribution, and an interval that leaves the parameter's
physical range (a mass or inertia below zero, c1 through zero, gamma across gamma*) are
refused with one line naming the entry, its value and what is allowed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError, check_seed
from .params import PARAM_FIELDS, TABLES, RobotParams, params_toml, read_toml, save_params

__all__ = [
    "DISTRIBUTIONS",
    "ParamTolerance",
    "Tolerances",
    "load_robot",
    "robot_toml",
    "sample_robots",
    "save_robot",
    "uniform_tolerances",
]

#: Distributions a tolerance may have.
DISTRIBUTIONS: tuple[str, ...] = ("uniform", "normal")
#: Parameters that cannot be negative or zero (the others: c1 is nonzero of either sign,
#: c2 >= 0, gamma away from gamma*).
_POSITIVE = ("l", "a", "J_u", "J_m", "R", "M", "J", "m0", "u0", "J0", "m", "g")
#: Draws of a truncated normal tried per robot before giving up.
_MAX_REDRAWS = 1000


@dataclass(frozen=True)
class ParamTolerance:
    """The tolerance of one parameter.

    Attributes
    ----------
    name
        The parameter, one of :data:`~equilibrist.params.PARAM_FIELDS`.
    bound
        Half-width of the uniform interval, or the standard deviation of the normal.
    relative
        True: ``bound`` is a fraction of the nominal value; False: in the parameter's
        unit.
    distribution
        ``"uniform"`` or ``"normal"``.
    """

    name: str
    bound: float
    relative: bool = True
    distribution: str = "uniform"

    def __post_init__(self) -> None:
        where = f"[tolerance] `{self.name}`"
        if self.name not in PARAM_FIELDS:
            raise ParameterError(
                f"[tolerance]: unknown parameter {self.name!r}; allowed: {', '.join(PARAM_FIELDS)}",
                field=self.name,
                value=self.name,
            )
        b = self.bound
        if isinstance(b, bool) or not isinstance(b, int | float) or not math.isfinite(b) or b < 0:
            raise ParameterError(
                f"{where} must be a finite bound >= 0: {b!r}", field=self.name, value=b
            )
        if self.relative and b >= 1.0:
            raise ParameterError(
                f"{where} must be a relative bound below 1 (100 %): {b!r}",
                field=self.name,
                value=b,
            )
        if self.distribution not in DISTRIBUTIONS:
            raise ParameterError(
                f"{where}: `distribution` must be one of {', '.join(DISTRIBUTIONS)}: "
                f"{self.distribution!r}",
                field=self.name,
                value=self.distribution,
            )
        object.__setattr__(self, "bound", float(b))

    def half_width(self, nominal: float) -> float:
        """The bound in the parameter's unit for the nominal value ``nominal``."""
        return self.bound * abs(nominal) if self.relative else self.bound

    def to_toml(self) -> float | dict[str, Any]:
        """The entry as it is written in the ``[tolerance]`` table."""
        if self.relative and self.distribution == "uniform":
            return self.bound
        out: dict[str, Any] = {"relative" if self.relative else "absolute": self.bound}
        if self.distribution != "uniform":
            out["distribution"] = self.distribution
        return out


def _entry(name: str, value: object) -> ParamTolerance:
    if isinstance(value, Mapping):
        keys = set(value)
        allowed = {"relative", "absolute", "distribution"}
        if keys - allowed or len(keys & {"relative", "absolute"}) != 1:
            raise ParameterError(
                f"[tolerance] `{name}` must be a number (relative bound) or a table with one "
                f"of `relative`, `absolute` and an optional `distribution`: {dict(value)!r}",
                field=name,
                value=dict(value),
            )
        relative = "relative" in value
        dist = value.get("distribution", "uniform")
        return ParamTolerance(
            name,
            value["relative" if relative else "absolute"],
            relative=relative,
            distribution=dist,
        )
    return ParamTolerance(name, value)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Tolerances:
    """The tolerances of a robot's parameters (the ``[tolerance]`` table).

    Built with :meth:`from_mapping` (a TOML table) or from :class:`ParamTolerance`
    entries; :meth:`check` tests them against a nominal robot.
    """

    entries: tuple[ParamTolerance, ...] = ()

    def __post_init__(self) -> None:
        names = [e.name for e in self.entries]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ParameterError(f"[tolerance]: `{dup[0]}` is given twice", field=dup[0])
        object.__setattr__(
            self, "entries", tuple(sorted(self.entries, key=lambda e: PARAM_FIELDS.index(e.name)))
        )

    def __bool__(self) -> bool:
        return bool(self.entries)

    def __getitem__(self, name: str) -> ParamTolerance:
        for e in self.entries:
            if e.name == name:
                return e
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    @classmethod
    def from_mapping(cls, data: object, *, source: str = "parameters") -> Tolerances:
        """Parse a ``[tolerance]`` table; :class:`ParameterError` names the entry."""
        if not isinstance(data, Mapping):
            raise ParameterError(f"{source}: [tolerance] must be a table, got {data!r}")
        try:
            return cls(tuple(_entry(str(k), v) for k, v in data.items()))
        except ParameterError as err:
            raise ParameterError(f"{source}: {err}", field=err.field, value=err.value) from None

    def to_toml(self) -> dict[str, Any]:
        """The ``[tolerance]`` table."""
        return {e.name: e.to_toml() for e in self.entries}

    def check(self, nominal: RobotParams) -> Tolerances:
        """Refuse tolerances whose interval leaves a parameter's physical range.

        For a uniform tolerance the whole interval must be physical; for a normal one,
        the nominal value +- one standard deviation (draws beyond are redrawn).  Returns
        ``self``.

        Raises
        ------
        ParameterError
            Naming the entry, its interval and the physical range.
        """
        for e in self.entries:
            x = getattr(nominal, e.name)
            h = e.half_width(x)
            lo, hi = x - h, x + h
            bad = None
            if e.name in _POSITIVE and lo <= 0:
                bad = f"{e.name} > 0"
            elif e.name == "c2" and lo < 0:
                bad = "c2 >= 0"
            elif e.name == "c1" and lo <= 0 <= hi:
                bad = "c1 nonzero (of the nominal's sign)"
            elif e.name == "gamma" and lo <= nominal.gamma_star <= hi:
                bad = f"gamma away from gamma* = {nominal.gamma_star:.6g}"
            if bad is not None:
                kind = "standard deviation" if e.distribution == "normal" else "interval"
                raise ParameterError(
                    f"[tolerance] `{e.name}` = {e.to_toml()!r} makes the {kind} "
                    f"[{lo:.6g}, {hi:.6g}] around {x:.6g} leave the physical range ({bad})",
                    field=e.name,
                    value=e.bound,
                )
        return self

    def widened(self, factor: float) -> Tolerances:
        """Every bound multiplied by ``factor`` (for sweeps of the tolerance)."""
        return Tolerances(tuple(replace(e, bound=e.bound * factor) for e in self.entries))


def uniform_tolerances(p: float, names: tuple[str, ...] | list[str]) -> Tolerances:
    """+-``p`` (relative, uniform) on each parameter of ``names``."""
    return Tolerances(tuple(ParamTolerance(n, p) for n in names))


def sample_robots(
    nominal: RobotParams, tolerances: Tolerances, n: int, *, seed: int
) -> list[RobotParams]:
    """``n`` robots drawn independently from ``tolerances`` around ``nominal``.

    Each named parameter is drawn on its own (uniform or truncated normal); the others
    are exact.  A draw that is not a valid robot (a truncated normal beyond a physical
    limit, or a combination the parameter checks refuse) is drawn again.  The same seed
    gives the same robots.

    Raises
    ------
    ParameterError
        If the tolerances leave the physical range (:meth:`Tolerances.check`), ``n`` < 1,
        or no valid robot is found in 1000 draws.
    """
    tolerances.check(nominal)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
        raise ParameterError(f"`n` must be an integer >= 1: {n!r}", field="n", value=n)
    rng = np.random.default_rng(check_seed(seed))
    base = nominal.to_dict()
    robots = []
    for _ in range(int(n)):
        for _attempt in range(_MAX_REDRAWS):
            values = dict(base)
            for e in tolerances.entries:
                x = base[e.name]
                h = e.half_width(x)
                z = rng.uniform(-1.0, 1.0) if e.distribution == "uniform" else rng.standard_normal()
                values[e.name] = x + h * z
            try:
                robots.append(RobotParams(**values))
                break
            except ParameterError:
                continue
        else:
            raise ParameterError(
                f"no valid robot in {_MAX_REDRAWS} draws from the tolerances around the "
                "nominal robot: narrow them",
                field="tolerance",
            )
    return robots


def deviations(robots: list[RobotParams], nominal: RobotParams) -> NDArray[np.float64]:
    """Relative deviation of every parameter of every robot from ``nominal``, (n, 15)."""
    P = np.array([[getattr(r, f) for f in PARAM_FIELDS] for r in robots])
    x0 = np.array([getattr(nominal, f) for f in PARAM_FIELDS])
    return (P - x0) / np.where(x0 != 0, np.abs(x0), 1.0)


def load_robot(path: str | os.PathLike[str]) -> tuple[RobotParams, Tolerances]:
    """The robot of a TOML file and its ``[tolerance]`` table (empty if there is none),
    both validated.  For a file that may also be a build sheet, see
    :func:`equilibrist.buildsheet.load_robot_file`.

    Raises
    ------
    ParameterError
        For an unreadable file, invalid parameters or invalid tolerances.
    """
    from pathlib import Path

    data = read_toml(path)
    source = str(Path(path))
    params = RobotParams.from_mapping(data, source=source)
    table = data.get("tolerance", {})
    tolerances = Tolerances.from_mapping(table, source=source)
    try:
        tolerances.check(params)
    except ParameterError as err:
        raise ParameterError(f"{source}: {err}", field=err.field, value=err.value) from None
    return params, tolerances


def robot_toml(params: RobotParams, tolerances: Tolerances) -> bytes:
    """The robot and its tolerances as the bytes of one TOML file (what
    :func:`save_robot` writes)."""
    return params_toml(params, tables={"tolerance": tolerances.check(params).to_toml()})


def save_robot(params: RobotParams, tolerances: Tolerances, path: str | os.PathLike[str]) -> None:
    """Write the robot and its tolerances as one TOML file (atomically)."""
    assert "tolerance" in TABLES
    save_params(params, path, tables={"tolerance": tolerances.check(params).to_toml()})
