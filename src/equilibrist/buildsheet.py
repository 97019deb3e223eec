"""Build sheet: the robot as its builder knows it - the drive's datasheet and the bodies
as weighed, measured or drawn in CAD - and the parameters of (1.4), (4.1) it implies.

Section 4 says that c1 and c2 of (4.1), Q = c1 u - c2 phi', "are found from the drive's
datasheet, with the gear ratio taken into account".  For a DC motor with torque
constant k_t (N m/A), back-EMF constant k_e (V s/rad), winding resistance R_w (Ohm),
viscous friction b_f at the rotor (N m s/rad), a gear with ratio gamma (rotor angle =
gamma phi, so the rotor turns at gamma phi') and efficiency eta, and the winding's
inductance neglected (its time constant L_w / R_w is far below the mechanics')::

    i = (u - k_e gamma phi') / R_w                    (armature current)
    Q = eta gamma (k_t i - b_f gamma phi')            (torque on phi through the gear)
      = c1 u - c2 phi',
    c1 = eta gamma k_t / R_w,      c2 = eta gamma^2 (k_t k_e / R_w + b_f).       (4.1)

c1 has the sign of gamma (section 7: gamma = -10, c1 = -0.8 N m/V) and c2 >= 0.  The
no-load friction of a datasheet (no-load current I_0 at no-load speed omega_0 of the
rotor) is taken as the viscous friction that dissipates the same power there,
b_f = k_t I_0 / omega_0 (the model (4.1) has no Coulomb term).  The other drive
parameters: J_u = the rotor's inertia (with the gear's input side, if the sheet adds
it), u0 = the supply voltage (the largest |u| the bridge can apply, (4.5)).

The bodies: l, a, R, M, m, m0 as measured; J_m and J0 given or from a shape (a disc
m r^2 / 2, a ring m (r^2 + r_i^2) / 2 about the axis); the frame (board DE with rod O'B
and everything fixed on it) either as M, a, J or as a list of parts, each with its mass,
the height z of its centre above the board along the rod and its central inertia (a
number or a shape: a rod or plate of length L, m L^2 / 12; a point, 0), from which
M = sum m_i, a = sum m_i z_i / M and J = sum (J_i + m_i (z_i - a)^2) (Steiner).

Every input may carry its datasheet tolerance, and the ``[tolerance]`` table of the
derived robot follows from them by first-order propagation, with one of two stated
methods (:data:`METHODS`):

``worst-case`` (default)
    each derived value y gets the uniform bound max(y(x+) - y0, y0 - y(x-)), where x+-
    is the corner of the inputs' box (half-widths h_i; a normal input counts with 3
    sigma) in the direction of +-sign(dy/dx_i): the exact worst case of a value that is
    monotone in each input over the box, as every formula here is (the linear bound
    sum_i |dy/dx_i| h_i falls 8 % short for c1 = eta gamma k_t / R_w at +-5 %, +-8 %);
``rss``
    each derived value gets the normal standard deviation
    sqrt(sum_i (dy/dx_i s_i)^2), with s_i = h_i / sqrt(3) for a uniform input and the
    standard deviation for a normal one.

The derivatives (the signs, and the sensitivities of ``rss``) are central differences of
the derivation itself (one code path).  The
``[tolerance]`` format holds one bound per parameter, so the correlation of c1, c2 and
J_u through the shared inputs (k_t, R_w, eta) is not carried: robots drawn from the
table vary them independently, which covers more than the sheet's robots do.

A sheet is a TOML file with a ``[drive]`` table; every command that reads a robot file
(``--params``) reads a sheet too (:func:`load_robot_file`)::

    propagation = "worst-case"        # or "rss"; optional

    [drive]
    k_t = { value = 0.095, tolerance = 0.05 }   # N m/A, +-5 % (relative)
    k_e = { value = 0.095, tolerance = 0.05 }   # V s/rad
    R_w = { value = 1.1875, tolerance = 0.08 }  # Ohm
    gamma = -10                                 # exact: the gear's tooth counts
    efficiency = { value = 1.0, absolute = 0.0 }
    J_rotor = { value = 1e-4, tolerance = 0.1 } # kg m^2
    supply = 12.0                               # V
    # optional: I_0 (A) with omega_0 (rad/s), L_w (H), J_gear (kg m^2)

    [bodies]
    l = 1.0
    a = 0.55
    M = 2.0
    J = { value = 0.297, tolerance = 0.1 }
    m = 3.0
    J_m = { shape = "disc", radius = 0.1414 }   # or a number, or { value = ..., tolerance = ... }
    R = 0.05
    m0 = 3.0
    J0 = { shape = "solid" }                    # m0 R^2 / 2; "tube" needs inner_radius

A quantity is a number (exact), or a table with ``value`` and either ``tolerance``
(relative, 0.05 = +-5 %) or ``absolute`` (in its unit), and an optional
``distribution`` (``uniform``, the default, or ``normal``: the bound is then a standard
deviation).  Shape dimensions are quantities too.

References
----------
Yu. F. Golubev, "Robot-equilibrist", Keldysh Institute preprint, 2002, sect. 4 (4.1)
and sect. 7 (the parameters).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError
from .params import PARAM_FIELDS, RobotParams, read_toml
from .tolerance import ParamTolerance, Tolerances

__all__ = [
    "DRIVE_KEYS",
    "METHODS",
    "BuildSheet",
    "Derivation",
    "Quantity",
    "derive",
    "drive_constants",
    "is_sheet",
    "load_robot_file",
    "load_sheet",
    "motor_rhs",
    "paper_sheet",
    "parse_sheet",
    "sample_sheet_values",
]

#: Propagation methods of the tolerance (see the module docstring).
METHODS: tuple[str, ...] = ("worst-case", "rss")
#: Keys of the ``[drive]`` table, their units and whether they are required.
DRIVE_KEYS: dict[str, tuple[str, bool]] = {
    "k_t": ("N m/A", True),
    "k_e": ("V s/rad", True),
    "R_w": ("Ohm", True),
    "gamma": ("1", True),
    "efficiency": ("1", False),
    "J_rotor": ("kg m^2", True),
    "J_gear": ("kg m^2", False),
    "supply": ("V", True),
    "I_0": ("A", False),
    "omega_0": ("rad/s", False),
    "L_w": ("H", False),
}
#: Keys of the ``[bodies]`` table that are plain quantities.
_BODY_KEYS: dict[str, str] = {
    "l": "m",
    "a": "m",
    "M": "kg",
    "J": "kg m^2",
    "m": "kg",
    "J_m": "kg m^2",
    "R": "m",
    "m0": "kg",
    "J0": "kg m^2",
}
#: Shapes of an inertia and the dimensions each needs.
_SHAPES: dict[str, dict[str, tuple[str, ...]]] = {
    "J_m": {"disc": ("radius",), "ring": ("radius", "inner_radius")},
    "J0": {"solid": (), "tube": ("inner_radius",)},
    "part": {"rod": ("length",), "plate": ("length",), "point": ()},
}
#: Relative step of the central differences of the propagation.
_STEP = 1e-6


@dataclass(frozen=True)
class Quantity:
    """A measured or datasheet value with its tolerance.

    Attributes
    ----------
    value
        Nominal value, SI.
    bound
        Half-width of the uniform interval, or the standard deviation of a normal, in
        the quantity's unit (0: exact).
    distribution
        ``"uniform"`` or ``"normal"``.
    """

    value: float
    bound: float = 0.0
    distribution: str = "uniform"

    @property
    def sigma(self) -> float:
        """Standard deviation: h / sqrt(3) for a uniform interval, the bound for a normal."""
        return self.bound / math.sqrt(3.0) if self.distribution == "uniform" else self.bound

    @property
    def worst(self) -> float:
        """Half-width counted by the worst case: h, or 3 sigma for a normal."""
        return self.bound if self.distribution == "uniform" else 3.0 * self.bound


def _number(where: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ParameterError(f"{where} must be a finite number: {v!r}", field=where, value=v)
    return float(v)


def _quantity(where: str, raw: object) -> Quantity:
    if not isinstance(raw, Mapping):
        return Quantity(_number(where, raw))
    keys = set(raw)
    allowed = {"value", "tolerance", "absolute", "distribution"}
    if keys - allowed or "value" not in keys or len(keys & {"tolerance", "absolute"}) > 1:
        raise ParameterError(
            f"{where} must be a number or a table with `value` and at most one of "
            f"`tolerance` (relative) or `absolute`, optional `distribution`: {dict(raw)!r}",
            field=where,
            value=dict(raw),
        )
    value = _number(f"{where}.value", raw["value"])
    dist = raw.get("distribution", "uniform")
    if dist not in ("uniform", "normal"):
        raise ParameterError(
            f"{where}.distribution must be uniform or normal: {dist!r}", field=where, value=dist
        )
    if "tolerance" in raw:
        rel = _number(f"{where}.tolerance", raw["tolerance"])
        if not 0.0 <= rel < 1.0:
            raise ParameterError(
                f"{where}.tolerance must be a relative bound in [0, 1): {rel!r}",
                field=where,
                value=rel,
            )
        bound = rel * abs(value)
    else:
        bound = _number(f"{where}.absolute", raw.get("absolute", 0.0))
        if bound < 0.0:
            raise ParameterError(
                f"{where}.absolute must be >= 0: {bound!r}", field=where, value=bound
            )
    return Quantity(value, bound, dist)


@dataclass(frozen=True)
class BuildSheet:
    """A build sheet, parsed: every input as a named :class:`Quantity` plus its structure.

    Attributes
    ----------
    inputs
        ``{name: Quantity}``; names are ``drive.k_t``, ``bodies.J_m.radius``,
        ``frame.2.mass`` and so on.
    shapes
        ``{"J_m": shape, "J0": shape}`` for inertias given as shapes, and
        ``{"frame.i": shape}`` for parts whose inertia is a shape.
    n_parts
        Parts of the frame (0: M, a, J given directly).
    g
        Gravity, m/s^2.
    method
        Propagation method of the tolerance, one of :data:`METHODS`.
    source
        Where the sheet came from (for messages).
    """

    inputs: dict[str, Quantity]
    shapes: dict[str, str] = field(default_factory=dict)
    n_parts: int = 0
    g: float = 9.81
    method: str = "worst-case"
    source: str = "build sheet"

    def values(self) -> dict[str, float]:
        """The nominal value of every input."""
        return {k: q.value for k, q in self.inputs.items()}

    def derive(self, values: Mapping[str, float] | None = None) -> RobotParams:
        """The robot of the sheet at its nominal values, or at ``values`` (same keys)."""
        return RobotParams(**self.parameter_values(values), g=self.g)

    def parameter_values(self, values: Mapping[str, float] | None = None) -> dict[str, float]:
        """The 14 parameters (not g) of (1.4), (4.1) at ``values`` (default: nominal),
        unchecked (the propagation differentiates this)."""
        v = self.values() if values is None else dict(values)
        out: dict[str, float] = {}
        c1, c2, _ = drive_constants(
            k_t=v["drive.k_t"],
            k_e=v["drive.k_e"],
            R_w=v["drive.R_w"],
            gamma=v["drive.gamma"],
            efficiency=v["drive.efficiency"],
            friction=_friction(v),
        )
        out["c1"], out["c2"] = c1, c2
        out["gamma"] = v["drive.gamma"]
        out["J_u"] = v["drive.J_rotor"] + v["drive.J_gear"]
        out["u0"] = v["drive.supply"]
        for k in ("l", "R", "m", "m0"):
            out[k] = v[f"bodies.{k}"]
        m, R, m0 = out["m"], out["R"], out["m0"]
        shape = self.shapes.get("J_m")
        if shape is None:
            out["J_m"] = v["bodies.J_m"]
        elif shape == "disc":
            out["J_m"] = 0.5 * m * v["bodies.J_m.radius"] ** 2
        else:
            out["J_m"] = 0.5 * m * (v["bodies.J_m.radius"] ** 2 + v["bodies.J_m.inner_radius"] ** 2)
        shape = self.shapes.get("J0")
        if shape is None:
            out["J0"] = v["bodies.J0"]
        elif shape == "solid":
            out["J0"] = 0.5 * m0 * R**2
        else:
            out["J0"] = 0.5 * m0 * (R**2 + v["bodies.J0.inner_radius"] ** 2)
        if self.n_parts == 0:
            out["M"], out["a"], out["J"] = v["bodies.M"], v["bodies.a"], v["bodies.J"]
        else:
            masses = np.array([v[f"frame.{i}.mass"] for i in range(self.n_parts)])
            z = np.array([v[f"frame.{i}.z"] for i in range(self.n_parts)])
            own = np.array([_part_inertia(self, v, i) for i in range(self.n_parts)])
            M = float(masses.sum())
            a = float(masses @ z) / M
            out["M"], out["a"] = M, a
            out["J"] = float(own.sum() + masses @ (z - a) ** 2)  # Steiner
        return {k: out[k] for k in PARAM_FIELDS if k != "g"}


def _friction(v: Mapping[str, float]) -> float:
    """Viscous friction at the rotor, N m s/rad: b_f = k_t I_0 / omega_0 (0 without I_0)."""
    if v["drive.I_0"] == 0.0:
        return 0.0
    return v["drive.k_t"] * v["drive.I_0"] / v["drive.omega_0"]


def _part_inertia(sheet: BuildSheet, v: Mapping[str, float], i: int) -> float:
    shape = sheet.shapes.get(f"frame.{i}")
    if shape is None:
        return v[f"frame.{i}.J"]
    if shape == "point":
        return 0.0
    return v[f"frame.{i}.mass"] * v[f"frame.{i}.length"] ** 2 / 12.0


def drive_constants(
    *,
    k_t: float,
    k_e: float,
    R_w: float,
    gamma: float,
    efficiency: float = 1.0,
    friction: float = 0.0,
) -> tuple[float, float, float]:
    """c1, c2 of (4.1) and the stall torque per volt at the rotor, from the datasheet.

    ``c1 = eta gamma k_t / R_w``, ``c2 = eta gamma^2 (k_t k_e / R_w + b_f)`` (see the
    module docstring; the winding's inductance neglected).

    Examples
    --------
    >>> c1, c2, _ = drive_constants(k_t=0.095, k_e=0.095, R_w=1.1875, gamma=-10.0)
    >>> round(c1, 12), round(c2, 12)   # section 7: c1 = -0.8 N m/V, c2 = 0.76 N m s
    (-0.8, 0.76)
    """
    c1 = efficiency * gamma * k_t / R_w
    c2 = efficiency * gamma**2 * (k_t * k_e / R_w + friction)
    return c1, c2, k_t / R_w


def _check_drive(sheet: BuildSheet) -> None:
    """Physical ranges of the datasheet values (before any derivation)."""
    q = sheet.inputs
    src = sheet.source
    for name in ("k_t", "k_e", "R_w", "J_rotor", "supply"):
        x = q[f"drive.{name}"]
        if x.value <= 0.0 or x.value - x.worst <= 0.0:
            raise ParameterError(
                f"{src}: [drive] `{name}` must be > 0 ({DRIVE_KEYS[name][0]}) over its "
                f"tolerance: {x.value!r} +- {x.worst!r}",
                field=f"drive.{name}",
                value=x.value,
            )
    eta = q["drive.efficiency"]
    if not (0.0 < eta.value - eta.worst and eta.value + eta.worst <= 1.0):
        raise ParameterError(
            f"{src}: [drive] `efficiency` must lie in (0, 1] over its tolerance: "
            f"{eta.value!r} +- {eta.worst!r}",
            field="drive.efficiency",
            value=eta.value,
        )
    if q["drive.gamma"].value == 0.0:
        raise ParameterError(
            f"{src}: [drive] `gamma` must be nonzero (rotor angle = gamma phi): 0.0",
            field="drive.gamma",
            value=0.0,
        )
    for name in ("J_gear", "I_0", "L_w"):
        x = q[f"drive.{name}"]
        if x.value < 0.0:
            raise ParameterError(
                f"{src}: [drive] `{name}` must be >= 0 ({DRIVE_KEYS[name][0]}): {x.value!r}",
                field=f"drive.{name}",
                value=x.value,
            )
    if q["drive.I_0"].value > 0.0 and q["drive.omega_0"].value <= 0.0:
        raise ParameterError(
            f"{src}: [drive] `omega_0` (no-load speed of the rotor, rad/s) must be > 0 "
            f"with `I_0` = {q['drive.I_0'].value!r}: {q['drive.omega_0'].value!r}",
            field="drive.omega_0",
            value=q["drive.omega_0"].value,
        )


def is_sheet(data: Mapping[str, Any]) -> bool:
    """Whether a TOML document is a build sheet (it has a ``[drive]`` table)."""
    return isinstance(data, Mapping) and "drive" in data


def parse_sheet(data: Mapping[str, Any], *, source: str = "build sheet") -> BuildSheet:
    """A :class:`BuildSheet` from a TOML document; refuses a bad one with one line.

    Raises
    ------
    ParameterError
        For unknown or missing keys, non-numbers, a tolerance outside [0, 1), a shape
        without its dimensions, a value outside its physical range.
    """
    if not is_sheet(data):
        raise ParameterError(
            f"{source}: not a build sheet: it has no [drive] table (a robot file with c1, "
            "c2 is read by --params of the other commands)",
            field="drive",
        )
    allowed_top = {"drive", "bodies", "frame", "propagation", "g"}
    unknown = sorted(set(data) - allowed_top)
    if unknown:
        hint = " (a sheet's [tolerance] follows from its own tolerances)" * (
            unknown[0] == "tolerance"
        )
        raise ParameterError(
            f"{source}: a build sheet has no key or table {unknown[0]!r}{hint}; allowed: "
            f"{', '.join(sorted(allowed_top))}",
            field=unknown[0],
        )
    method = data.get("propagation", "worst-case")
    if method not in METHODS:
        raise ParameterError(
            f"{source}: `propagation` must be one of {', '.join(METHODS)}: {method!r}",
            field="propagation",
            value=method,
        )
    g = _number(f"{source}: `g`", data.get("g", 9.81))
    drive = data["drive"]
    bodies = data.get("bodies", {})
    for name, table in (("drive", drive), ("bodies", bodies)):
        if not isinstance(table, Mapping):
            raise ParameterError(f"{source}: [{name}] must be a table", field=name)
    inputs: dict[str, Quantity] = {}
    extra = sorted(set(drive) - set(DRIVE_KEYS))
    if extra:
        raise ParameterError(
            f"{source}: [drive] has no key {extra[0]!r}; allowed: {', '.join(DRIVE_KEYS)}",
            field=f"drive.{extra[0]}",
        )
    defaults = {"efficiency": 1.0, "J_gear": 0.0, "I_0": 0.0, "omega_0": 0.0, "L_w": 0.0}
    for key, (unit, required) in DRIVE_KEYS.items():
        if key not in drive and required:
            raise ParameterError(
                f"{source}: [drive] is missing `{key}` ({unit}); required: "
                f"{', '.join(k for k, (_, r) in DRIVE_KEYS.items() if r)}",
                field=f"drive.{key}",
            )
        raw = drive.get(key, defaults.get(key, 0.0))
        inputs[f"drive.{key}"] = _quantity(f"{source}: [drive] `{key}`", raw)
    frame = data.get("frame")
    n_parts = 0
    shapes: dict[str, str] = {}
    frame_keys = ("M", "a", "J")
    extra = sorted(set(bodies) - set(_BODY_KEYS))
    if extra:
        raise ParameterError(
            f"{source}: [bodies] has no key {extra[0]!r}; allowed: {', '.join(_BODY_KEYS)}",
            field=f"bodies.{extra[0]}",
        )
    if frame is not None:
        if any(k in bodies for k in frame_keys):
            raise ParameterError(
                f"{source}: give the frame either as [bodies] M, a, J or as [[frame]] parts, "
                "not both",
                field="frame",
            )
        if (
            not isinstance(frame, list)
            or not frame
            or not all(isinstance(p, Mapping) for p in frame)
        ):
            raise ParameterError(
                f"{source}: [[frame]] must be a list of parts (tables with mass, z, J or shape)",
                field="frame",
            )
        n_parts = len(frame)
        for i, part in enumerate(frame):
            where = f"{source}: [[frame]] part {i}"
            allowed = {"name", "mass", "z", "J", "shape", "length"}
            bad = sorted(set(part) - allowed)
            if bad or "mass" not in part or "z" not in part:
                raise ParameterError(
                    f"{where} needs `mass` and `z` and either `J` or `shape` (rod, plate with "
                    f"`length`; point); it has {sorted(part)}",
                    field=f"frame.{i}",
                )
            inputs[f"frame.{i}.mass"] = _quantity(f"{where} `mass`", part["mass"])
            inputs[f"frame.{i}.z"] = _quantity(f"{where} `z`", part["z"])
            if "shape" in part:
                shape = part["shape"]
                if shape not in _SHAPES["part"] or "J" in part:
                    raise ParameterError(
                        f"{where}: `shape` must be one of {', '.join(_SHAPES['part'])} "
                        f"(and no `J` beside it): {shape!r}",
                        field=f"frame.{i}",
                        value=shape,
                    )
                shapes[f"frame.{i}"] = shape
                for dim in _SHAPES["part"][shape]:
                    if dim not in part:
                        raise ParameterError(
                            f"{where}: a {shape} needs `{dim}`", field=f"frame.{i}"
                        )
                    inputs[f"frame.{i}.{dim}"] = _quantity(f"{where} `{dim}`", part[dim])
            elif "J" in part:
                inputs[f"frame.{i}.J"] = _quantity(f"{where} `J`", part["J"])
            else:
                raise ParameterError(f"{where} needs `J` or `shape`", field=f"frame.{i}")
    for key, unit in _BODY_KEYS.items():
        if frame is not None and key in frame_keys:
            continue
        if key not in bodies:
            raise ParameterError(
                f"{source}: [bodies] is missing `{key}` ({unit})", field=f"bodies.{key}"
            )
        raw = bodies[key]
        if key in ("J_m", "J0") and isinstance(raw, Mapping) and "shape" in raw:
            shape = raw["shape"]
            dims = _SHAPES[key].get(shape)
            extra_keys = sorted(set(raw) - {"shape", *(dims or ())})
            if dims is None or extra_keys or any(d not in raw for d in dims):
                allowed = "; ".join(
                    f"{s} ({', '.join(d) or 'no dimensions'})" for s, d in _SHAPES[key].items()
                )
                raise ParameterError(
                    f"{source}: [bodies] `{key}` shape must be one of {allowed}: {dict(raw)!r}",
                    field=f"bodies.{key}",
                    value=dict(raw),
                )
            shapes[key] = shape
            for d in dims:
                inputs[f"bodies.{key}.{d}"] = _quantity(f"{source}: [bodies] `{key}`.{d}", raw[d])
        else:
            inputs[f"bodies.{key}"] = _quantity(f"{source}: [bodies] `{key}`", raw)
    sheet = BuildSheet(inputs, shapes, n_parts, g, method, source)
    _check_drive(sheet)
    return sheet


def load_sheet(path: str | os.PathLike[str]) -> BuildSheet:
    """Read a build sheet from a TOML file (:func:`parse_sheet`)."""
    from pathlib import Path

    return parse_sheet(read_toml(path), source=str(Path(path)))


def load_robot_file(path: str | os.PathLike[str]) -> tuple[RobotParams, Tolerances]:
    """The robot and its tolerances from a robot file or a build sheet.

    A file with a ``[drive]`` table is a build sheet: its robot and the ``[tolerance]``
    its own tolerances imply (:func:`derive`); any other file is a robot file
    (:func:`equilibrist.tolerance.load_robot`).
    """
    from pathlib import Path

    from .tolerance import load_robot

    data = read_toml(path)
    if not is_sheet(data):
        return load_robot(path)
    derivation = derive(parse_sheet(data, source=str(Path(path))))
    return derivation.params, derivation.tolerances


@dataclass(frozen=True, eq=False)
class Derivation:
    """The robot of a build sheet, its tolerances and how they came about.

    Attributes
    ----------
    params
        The nominal robot (:class:`~equilibrist.params.RobotParams`).
    tolerances
        The ``[tolerance]`` table (absolute bounds; uniform for ``worst-case``, normal
        for ``rss``).
    sensitivity
        ``{parameter: {input: dy/dx}}`` for the inputs that have a tolerance.
    method
        The propagation method.
    electrical_time_constant
        L_w / R_w, s (0 when the sheet gives no inductance).
    friction
        The viscous friction at the rotor, b_f = k_t I_0 / omega_0, N m s/rad.
    """

    params: RobotParams
    tolerances: Tolerances
    sensitivity: dict[str, dict[str, float]]
    method: str
    electrical_time_constant: float
    friction: float

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (for ``equilibrist params --json``)."""
        return {
            "c1_formula": "eta gamma k_t / R_w (4.1)",
            "c2_formula": "eta gamma^2 (k_t k_e / R_w + b_f), b_f = k_t I_0 / omega_0 (4.1)",
            "rotor_friction_b_f": self.friction,
            "electrical_time_constant_s": self.electrical_time_constant,
            "propagation": self.method,
        }


def derive(sheet: BuildSheet) -> Derivation:
    """The robot of ``sheet`` and the ``[tolerance]`` table its tolerances imply.

    First-order propagation by central differences of :meth:`BuildSheet.parameter_values`
    (see :data:`METHODS`).  A parameter whose bound comes out 0 is exact (not in the
    table).

    Raises
    ------
    ParameterError
        If the nominal robot is invalid (:class:`~equilibrist.params.RobotParams`) or
        its tolerances leave the physical range (:meth:`Tolerances.check`).
    """
    try:
        params = sheet.derive()
    except ParameterError as err:
        raise ParameterError(
            f"{sheet.source}: the derived robot is invalid: {err}", field=err.field, value=err.value
        ) from None
    base = sheet.values()
    y0 = sheet.parameter_values()
    sens: dict[str, dict[str, float]] = {k: {} for k in y0}
    toleranced = [k for k, q in sheet.inputs.items() if q.bound > 0.0]
    for name in toleranced:
        x = base[name]
        h = _STEP * max(abs(x), sheet.inputs[name].bound)
        up, down = dict(base), dict(base)
        up[name], down[name] = x + h, x - h
        yu, yd = sheet.parameter_values(up), sheet.parameter_values(down)
        for k in y0:
            d = (yu[k] - yd[k]) / (2.0 * h)
            if d != 0.0:
                sens[k][name] = d
    entries = []
    for k, row in sens.items():
        if not row:
            continue
        if sheet.method == "worst-case":
            # the vertex of the box each way the derivatives point: exact for a value
            # monotone in every input over the box (products, quotients, Steiner sums)
            hi, lo = dict(base), dict(base)
            for n, d in row.items():
                step = math.copysign(sheet.inputs[n].worst, d)
                hi[n], lo[n] = base[n] + step, base[n] - step
            bound = max(
                sheet.parameter_values(hi)[k] - y0[k], y0[k] - sheet.parameter_values(lo)[k]
            )
            dist = "uniform"
        else:
            bound = math.sqrt(sum((d * sheet.inputs[n].sigma) ** 2 for n, d in row.items()))
            dist = "normal"
        if bound > 0.0:
            entries.append(ParamTolerance(k, bound, relative=False, distribution=dist))
    tol = Tolerances(tuple(entries))
    try:
        tol.check(params)
    except ParameterError as err:
        raise ParameterError(f"{sheet.source}: {err}", field=err.field, value=err.value) from None
    L = base["drive.L_w"]
    return Derivation(
        params=params,
        tolerances=tol,
        sensitivity={k: v for k, v in sens.items() if v},
        method=sheet.method,
        electrical_time_constant=L / base["drive.R_w"],
        friction=_friction(base),
    )


def sample_sheet_values(sheet: BuildSheet, n: int, *, seed: int) -> list[dict[str, float]]:
    """``n`` draws of the sheet's inputs, each from its own distribution (for checking
    the propagation by Monte Carlo and for drawing "true" robots of a sheet)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        v = {}
        for k, q in sheet.inputs.items():
            if q.bound == 0.0:
                v[k] = q.value
            elif q.distribution == "uniform":
                v[k] = q.value + q.bound * rng.uniform(-1.0, 1.0)
            else:
                v[k] = q.value + q.bound * rng.standard_normal()
        out.append(v)
    return out


def with_tolerances(sheet: BuildSheet, relative: Mapping[str, float]) -> BuildSheet:
    """The sheet with the relative uniform tolerances ``{input: fraction}`` set."""
    inputs = dict(sheet.inputs)
    for k, r in relative.items():
        if k not in inputs:
            raise ParameterError(f"`{k}` is not an input of the sheet", field=k)
        inputs[k] = Quantity(inputs[k].value, r * abs(inputs[k].value))
    return replace(sheet, inputs=inputs)


def paper_sheet() -> BuildSheet:
    """The section 7 robot as a build sheet (drive constants chosen to give its c1, c2).

    Section 7 gives c1 = -0.8 N m/V, c2 = 0.76 N m s, gamma = -10, J_u = 1e-4 kg m^2,
    u0 = 12 V.  With (4.1) as derived here and no friction, c2 / |c1| = |gamma| k_e, so
    k_e = 0.76 / (0.8 x 10) = 0.095 V s/rad, and eta k_t / R_w = 0.8 / 10 = 0.08 N m/V;
    with k_t = k_e (SI units, an ideal motor) and eta = 1, R_w = 1.1875 Ohm: a
    100 W class motor (no-load speed 1200 rpm at 12 V, stall torque 0.96 N m).  Any
    sheet with k_e = 0.095 and eta k_t / R_w = 0.08 reproduces the same c1, c2.
    """
    return parse_sheet(
        {
            "drive": {
                "k_t": 0.095,
                "k_e": 0.095,
                "R_w": 1.1875,
                "gamma": -10.0,
                "J_rotor": 1e-4,
                "supply": 12.0,
            },
            "bodies": {
                "l": 1.0,
                "a": 0.55,
                "M": 2.0,
                "J": 0.297,
                "m": 3.0,
                "J_m": 0.03,
                "R": 0.05,
                "m0": 3.0,
                "J0": 3.75e-3,
            },
        },
        source="section 7 sheet",
    )


def motor_rhs(
    params: RobotParams,
    *,
    k_t: float,
    k_e: float,
    R_w: float,
    L_w: float,
    efficiency: float = 1.0,
    friction: float = 0.0,
) -> Callable[[float, ArrayLike, float], NDArray[np.float64]]:
    """The right-hand side of the robot with a DC motor that has an electrical pole.

    The state is (alpha, beta, phi, alpha', beta', phi', i): the mechanics (1.6) with
    the generalized force Q = eta gamma (k_t i - b_f gamma phi') of the armature current
    i, which obeys L_w di/dt = u - R_w i - k_e gamma phi'.  As L_w -> 0 the current
    follows the voltage, i -> (u - k_e gamma phi') / R_w, and Q -> c1 u - c2 phi' of
    (4.1) with :func:`drive_constants` (the independent route of the derivation; the
    difference of the motions is O(L_w / R_w), tested).

    Returns
    -------
    callable
        ``f(t, x, u)`` for a constant voltage ``u`` (V), ``x`` of shape (7,).
    """
    from .model.dynamics import force_vector, mass_matrix

    g = params.gamma

    def f(t: float, x: ArrayLike, u: float) -> NDArray[np.float64]:
        x = np.asarray(x, dtype=float)
        mech = x[:6]
        i = x[6]
        Q = efficiency * g * (k_t * i - friction * g * mech[5])
        acc = np.linalg.solve(mass_matrix(params, mech), force_vector(params, mech, Q))
        di = (u - R_w * i - k_e * g * mech[5]) / L_w
        return np.concatenate([mech[3:], acc, [di]])

    return f
