"""Robot parameters, the section 7 preset, TOML input/output and derived coefficients.

The field names are the paper's symbols in SI units (Golubev 2002, sect. 1 and 7):

=========  ==========================================================  ===========
field      meaning                                                     unit
=========  ==========================================================  ===========
``l``      distance O'B from the board to the flywheel centre B        m
``a``      distance O'C from the board to the centre of mass C         m
``J_u``    moment of inertia of the motor rotor                        kg m^2
``J_m``    central moment of inertia of the flywheel                   kg m^2
``R``      radius of the supporting cylinder                           m
``M``      mass of board DE with rod O'B and everything fixed on it    kg
``c1``     drive torque constant in Q = c1 u - c2 phi' (4.1)           N m / V
``J``      central moment of inertia of board with rod                 kg m^2
``m0``     mass of the supporting cylinder                             kg
``u0``     voltage limit, |u| <= u0                                    V
``c2``     drive back-EMF/damping constant in (4.1)                    N m s
``J0``     central moment of inertia of the cylinder                   kg m^2
``gamma``  gear ratio from the flywheel to the motor rotor             1
``m``      mass of the flywheel                                        kg
``g``      gravity (optional in TOML, default 9.81)                    m / s^2
=========  ==========================================================  ===========
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from .errors import OutputError, ParameterError
from .fileio import atomic_write_bytes

__all__ = [
    "GAMMA_STAR_RTOL",
    "PARAM_FIELDS",
    "PARAM_RANGES",
    "REQUIRED_KEYS",
    "TABLES",
    "RobotParams",
    "load_params",
    "params_toml",
    "read_toml",
    "save_params",
]

#: Relative cancellation |J_m + gamma J_u| / (J_m + |gamma| J_u) below which gamma is
#: rejected as "too near" gamma* = -J_m/J_u.  At 1e-3 the flywheel coupling a_alpha_phi
#: has lost 99.9 % of its magnitude; the closed-form gains (3.8) divide by it and the
#: voltage needed for any finite pole placement grows without bound (sect. 1, after f).
GAMMA_STAR_RTOL = 1e-3

_UNITS = {
    "l": "m",
    "a": "m",
    "J_u": "kg m^2",
    "J_m": "kg m^2",
    "R": "m",
    "M": "kg",
    "c1": "N m/V",
    "J": "kg m^2",
    "m0": "kg",
    "u0": "V",
    "c2": "N m s",
    "J0": "kg m^2",
    "gamma": "1",
    "m": "kg",
    "g": "m/s^2",
}

_POSITIVE = ("l", "a", "J_u", "J_m", "R", "M", "J", "m0", "u0", "J0", "m", "g")

#: Range of |value| in which the model means something and its arithmetic stays far from
#: overflow (products of four parameters, the determinants Delta, Delta0 and the gains of
#: the designs are formed from them): a robot of micrograms or of a thousand tonnes, of
#: nanometres or kilometres, is outside what (1.6) was written for.  c2 and gamma may
#: also be 0.
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "l": (1e-4, 1e3),
    "a": (1e-4, 1e3),
    "R": (1e-4, 1e3),
    "M": (1e-6, 1e6),
    "m": (1e-6, 1e6),
    "m0": (1e-6, 1e6),
    "J": (1e-12, 1e6),
    "J_m": (1e-12, 1e6),
    "J_u": (1e-12, 1e6),
    "J0": (1e-12, 1e6),
    "u0": (1e-3, 1e5),
    "c1": (1e-9, 1e6),
    "c2": (0.0, 1e6),
    "gamma": (0.0, 1e6),
    "g": (1e-3, 1e3),
}


@dataclass(frozen=True)
class RobotParams:
    """Parameters of the robot-equilibrist; defaults are the robot of section 7.

    All values are SI.  Instances are immutable and validated on construction; use
    :func:`dataclasses.replace` for sweeps.  Derived coefficients of (1.4), (2.2) and
    the determinants Delta, Delta0 of section 2 are available as properties.

    Raises
    ------
    ParameterError
        If a value is not a finite real number, a mass, inertia, length, radius, ``u0``
        or ``g`` is not positive, ``c2`` is negative, ``c1`` is zero, a value is outside
        its range of sense (:data:`PARAM_RANGES`), or ``gamma`` is at or too near
        gamma* = -J_m/J_u (see :data:`GAMMA_STAR_RTOL`).

    References
    ----------
    Yu. F. Golubev, "Robot-equilibrist", Keldysh Institute preprint, 2002, sect. 7.
    """

    l: float = 1.0
    a: float = 0.55
    J_u: float = 1e-4
    J_m: float = 0.03
    R: float = 0.05
    M: float = 2.0
    c1: float = -0.8
    J: float = 0.297
    m0: float = 3.0
    u0: float = 12.0
    c2: float = 0.76
    J0: float = 3.75e-3
    gamma: float = -10.0
    m: float = 3.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(
                    f"`{f.name}` must be a real number ({_UNITS[f.name]}), "
                    f"got {type(value).__name__}: {value!r}",
                    field=f.name,
                    value=value,
                )
            if not math.isfinite(value):
                raise ParameterError(
                    f"`{f.name}` must be finite: {value!r}", field=f.name, value=value
                )
            # store plain floats so equality, hashing and TOML output are uniform
            object.__setattr__(self, f.name, float(value))
        for name in _POSITIVE:
            value = getattr(self, name)
            if value <= 0.0:
                raise ParameterError(
                    f"`{name}` must be > 0 ({_UNITS[name]}): {value!r}", field=name, value=value
                )
        if self.c2 < 0.0:
            raise ParameterError(
                f"`c2` must be >= 0 (N m s): {self.c2!r}", field="c2", value=self.c2
            )
        for name, (lo, hi) in PARAM_RANGES.items():
            size = abs(getattr(self, name))
            if size > hi or (0.0 < size < lo) or (size == 0.0 and lo > 0.0 and name != "c1"):
                what = f"have |{name}| in" if name in ("c1", "gamma") else "be in"
                raise ParameterError(
                    f"`{name}` must {what} [{lo:g}, {hi:g}] ({_UNITS[name]}; the range in "
                    f"which the model means something): {getattr(self, name)!r}",
                    field=name,
                    value=getattr(self, name),
                )
        if self.c1 == 0.0:
            raise ParameterError(
                "`c1` must be nonzero (N m/V; either sign is allowed): 0.0",
                field="c1",
                value=self.c1,
            )
        cancellation = abs(self.J_m + self.gamma * self.J_u) / (
            self.J_m + abs(self.gamma) * self.J_u
        )
        if cancellation < GAMMA_STAR_RTOL:
            raise ParameterError(
                f"`gamma` = {self.gamma!r} is at or too near gamma* = -J_m/J_u = "
                f"{self.gamma_star!r}: the flywheel no longer acts on alpha and beta "
                f"(|J_m + gamma J_u| / (J_m + |gamma| J_u) = {cancellation:.3g}, "
                f"must be >= {GAMMA_STAR_RTOL:g})",
                field="gamma",
                value=self.gamma,
            )

    # ------------------------------------------------------------------ (1.4)
    @property
    def z_c(self) -> float:
        """Height of the common centre of mass above the board, z'_c (1.4), m."""
        return (self.a * self.M + self.l * self.m) / (self.M + self.m)

    @property
    def b(self) -> float:
        """b = R (M + m)(R + z'_c), eq. (1.4)."""
        return self.R * (self.M + self.m) * (self.R + self.z_c)

    @property
    def c(self) -> float:
        """c = (M + m) R^2, eq. (1.4)."""
        return (self.M + self.m) * self.R**2

    @property
    def e(self) -> float:
        """e = J0 + m0 R^2, eq. (1.4): the rolling cylinder's inertia about its contact."""
        return self.J0 + self.m0 * self.R**2

    @property
    def d(self) -> float:
        """d = M a^2 + m l^2 + J + J_m + J_u + e, eq. (1.4)."""
        return self.M * self.a**2 + self.m * self.l**2 + self.J + self.J_m + self.J_u + self.e

    @property
    def k(self) -> float:
        """k = R (M + m)(2R + z'_c), eq. (1.4)."""
        return self.R * (self.M + self.m) * (2.0 * self.R + self.z_c)

    @property
    def a_phiphi(self) -> float:
        """a_phiphi = J_m + gamma^2 J_u, eq. (1.4)."""
        return self.J_m + self.gamma**2 * self.J_u

    @property
    def a_alphaphi(self) -> float:
        """a_alphaphi = J_m + gamma J_u, eq. (1.4)."""
        return self.J_m + self.gamma * self.J_u

    # ------------------------------------------------------------------ (2.2)
    @property
    def a_alphaalpha(self) -> float:
        """a_alphaalpha = 4 b + d, eq. (2.2)."""
        return 4.0 * self.b + self.d

    @property
    def a_alphabeta(self) -> float:
        """a_alphabeta = 2 (b + c) + e, eq. (2.2)."""
        return 2.0 * (self.b + self.c) + self.e

    @property
    def a_betabeta(self) -> float:
        """a_betabeta = 4 c + e, eq. (2.2)."""
        return 4.0 * self.c + self.e

    @property
    def Delta(self) -> float:
        """Delta = a_alphaalpha a_betabeta - a_alphabeta^2 (sect. 2)."""
        return self.a_alphaalpha * self.a_betabeta - self.a_alphabeta**2

    @property
    def Delta0(self) -> float:
        """Delta0 = a_phiphi Delta - a_alphaphi^2 a_betabeta: det of the linear mass matrix."""
        return self.a_phiphi * self.Delta - self.a_alphaphi**2 * self.a_betabeta

    @property
    def gamma_star(self) -> float:
        """gamma* = -J_m / J_u, the only root of f(gamma) (sect. 1)."""
        return -self.J_m / self.J_u

    def coefficients(self) -> dict[str, float]:
        """All derived coefficients of (1.4) and (2.2), Delta and Delta0, by name."""
        names = (
            "z_c",
            "b",
            "c",
            "d",
            "e",
            "k",
            "a_phiphi",
            "a_alphaphi",
            "a_alphaalpha",
            "a_alphabeta",
            "a_betabeta",
            "Delta",
            "Delta0",
            "gamma_star",
        )
        return {n: getattr(self, n) for n in names}

    # ------------------------------------------------------------------ I/O
    def to_dict(self) -> dict[str, float]:
        """The parameters as a plain ``{symbol: value}`` dictionary (SI units)."""
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, source: str = "parameters") -> RobotParams:
        """Build from a mapping with exactly the paper's keys (``g`` optional).

        Raises
        ------
        ParameterError
            On unknown or missing keys, wrong types or invalid values.
        """
        if not isinstance(data, Mapping):
            raise ParameterError(f"{source}: expected a table of parameters, got {data!r}")
        unknown = sorted(set(data) - set(PARAM_FIELDS) - set(TABLES))
        if unknown:
            raise ParameterError(
                f"{source}: unknown key(s) {', '.join(map(repr, unknown))}; "
                f"allowed keys are {', '.join(PARAM_FIELDS)}",
                field=unknown[0],
            )
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise ParameterError(
                f"{source}: missing key(s) {', '.join(map(repr, missing))}; "
                f"required keys are {', '.join(REQUIRED_KEYS)} (g is optional)",
                field=missing[0],
            )
        try:
            return cls(**{k: v for k, v in data.items() if k not in TABLES})
        except ParameterError as err:
            raise ParameterError(f"{source}: {err}", field=err.field, value=err.value) from None


PARAM_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(RobotParams))
#: Tables a robot file may hold beside the parameters (read by their own modules:
#: ``tolerance`` by :mod:`equilibrist.tolerance`, ``sensors`` by :mod:`equilibrist.sensors`).
TABLES: tuple[str, ...] = ("tolerance", "sensors")
REQUIRED_KEYS: tuple[str, ...] = tuple(k for k in PARAM_FIELDS if k != "g")


def load_params(path: str | os.PathLike[str]) -> RobotParams:
    """Read robot parameters from a TOML file with the paper's symbols as keys.

    The file's other tables (:data:`TABLES`) are not read here (see
    :func:`equilibrist.tolerance.load_robot`).

    Raises
    ------
    ParameterError
        If the file cannot be read, is not valid TOML, or its contents are invalid.
    """
    return RobotParams.from_mapping(read_toml(path), source=str(Path(path)))


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The TOML document of a robot file.

    Raises
    ------
    ParameterError
        If the file cannot be read or is not valid TOML.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise ParameterError(f"cannot read parameter file {str(p)!r}: {err.strerror}") from None
    try:
        text = raw.decode("utf-8")
        data = tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ParameterError(f"{p}: not a valid TOML file: {err}") from None
    return data


def params_toml(
    params: RobotParams, *, tables: Mapping[str, Mapping[str, Any]] | None = None
) -> bytes:
    """The TOML robot file of ``params`` (and further ``tables``) as bytes: what
    :func:`save_params` writes, for writers that collect a set of files."""
    import tomli_w

    lines = "# robot-equilibrist parameters, SI units (Golubev 2002, sect. 1 and 7)\n"
    extra = dict(tables or {})
    unknown = sorted(set(extra) - set(TABLES))
    if unknown:
        raise ParameterError(f"`tables` must be from {', '.join(TABLES)}: {unknown[0]!r}")
    body = tomli_w.dumps({**params.to_dict(), **{k: dict(v) for k, v in extra.items() if v}})
    return (lines + body).encode("utf-8")


def save_params(
    params: RobotParams,
    path: str | os.PathLike[str],
    *,
    tables: Mapping[str, Mapping[str, Any]] | None = None,
) -> None:
    """Write parameters as TOML, atomically (a temporary file renamed into place).

    ``tables`` are further tables of :data:`TABLES` to write (e.g. ``tolerance``).
    """
    p = Path(path)
    data = params_toml(params, tables=tables)
    try:
        atomic_write_bytes(p, data)
    except OutputError as err:
        raise OutputError(f"cannot write parameter file: {err}") from None
