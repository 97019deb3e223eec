"""The ``robust`` gains: a linear law (4.3), (4.5) chosen for robots that are not nominal.

The gains are the result of a scenario optimization on the nonlinear saturated closed
loop over robots drawn from a nominal robot and its tolerances
(:func:`equilibrist.robust.design.design_robust`; simulation lives above the design
layer, so the search is in :mod:`equilibrist.robust`).  That search takes minutes, so a
lookup never runs it:

* for the section 7 robot the gains of the shipped designs are returned
  (:data:`ROBUST_GAINS`, :data:`ROBUST_GAINS_SAMPLED`: :data:`DEFAULT_TOLERANCE` =
  +-20 % uniform on :data:`ROBUST_PARAMETERS`; docs/robustness.md gives the runs);
* for any other robot, the design stored by ``equilibrist robust-design --params FILE``
  (or :func:`store_design`) in the design cache (:func:`cache_dir`), keyed by a
  fingerprint of the robot's parameters and the regime;
* otherwise :class:`~equilibrist.errors.DesignError` says which command makes one.

Two regimes (:func:`regime`): for continuous control or rates of at least
:data:`SAMPLED_BELOW` the gains scored at 1 kHz (:data:`ROBUST_GAINS`); below it the
gains also constrained to keep the 100 Hz loop with one sample of delay (the section 6
camera) stable (:data:`ROBUST_GAINS_SAMPLED`) - the fast gains' delay margin is too
small for it.  Like ``dlqr``, the gains thus depend on the rate the caller gives.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import DesignError
from ..params import RobotParams

__all__ = [
    "DEFAULT_TOLERANCE",
    "ROBUST_GAINS",
    "ROBUST_GAINS_SAMPLED",
    "ROBUST_PARAMETERS",
    "SAMPLED_BELOW",
    "cache_dir",
    "cached_design",
    "default_tolerances",
    "design_tolerances",
    "regime",
    "robust_gains",
    "store_design",
]

#: The parameters the shipped design is toleranced on (gamma, u0 and g are exact: the
#: gear ratio and the supply voltage are known, gravity is gravity).
ROBUST_PARAMETERS: tuple[str, ...] = (
    "M",
    "m",
    "J",
    "J_m",
    "J_u",
    "J0",
    "m0",
    "c1",
    "c2",
    "l",
    "a",
    "R",
)
#: Relative half-width of the uniform tolerance of the shipped design.
DEFAULT_TOLERANCE: float = 0.2
#: Control rates below this (Hz) get the sampled design (:data:`ROBUST_GAINS_SAMPLED`).
SAMPLED_BELOW: float = 500.0
#: k1..k5 of the shipped design for the section 7 robot at DEFAULT_TOLERANCE, for fast
#: control (1 kHz, or continuous): ``design_robust(RobotParams(), default_tolerances())``
#: with the default :class:`~equilibrist.robust.design.DesignOptions`
#: (``equilibrist robust-design``; 82 s on the 2-core machine, training score 0.9710,
#: worst training decay 0.169 1/s; docs/robustness.md).
ROBUST_GAINS: tuple[float, ...] = (
    -4848.210666982801,
    328.5276411675535,
    -1650.542973560935,
    145.99705509027123,
    -2.537705013222848,
)
#: k1..k5 of the shipped design for slow sampled control (the section 6 camera: 100 Hz,
#: one frame of delay): the same search with ``options=SAMPLED_OPTIONS`` - runs scored
#: at 100 Hz with one sample of delay on robots within +-10 %, whose sampled loops must
#: be stable too (``equilibrist robust-design --sampled``; 123 s, training score 1.0,
#: worst training decay 0.553 1/s).  Smaller gains: the fast design's k1 = -4848 V/rad
#: destabilizes that loop even for the nominal robot.
ROBUST_GAINS_SAMPLED: tuple[float, ...] = (
    -1331.532588748985,
    91.97696607788603,
    -573.9122331394981,
    53.36697727042003,
    -1.9245110446285227,
)
#: Environment variable naming the design cache folder.
CACHE_ENV = "EQUILIBRIST_CACHE"


def default_tolerances():
    """+-20 % uniform on :data:`ROBUST_PARAMETERS` (the shipped design's tolerances)."""
    from ..tolerance import uniform_tolerances

    return uniform_tolerances(DEFAULT_TOLERANCE, ROBUST_PARAMETERS)


def design_tolerances(params: RobotParams):
    """The tolerances the ``robust`` design of ``params`` was made for: those of
    :func:`default_tolerances` for the section 7 robot, else the stored design's table.

    Raises
    ------
    DesignError
        If ``params`` is not the section 7 robot and no design is stored for it.
    """
    from ..tolerance import Tolerances

    if params == RobotParams():
        return default_tolerances()
    stored = cached_design(params, "fast")
    if stored is None or not isinstance(stored.get("tolerances"), Mapping):
        robust_gains(params, None)  # raises with the command that makes a design
        raise DesignError("the stored `robust` design names no tolerances: run robust-design again")
    return Tolerances.from_mapping(stored["tolerances"], source="stored robust design")


def regime(rate: float | None) -> str:
    """``"fast"`` for continuous control or ``rate >= SAMPLED_BELOW``, else ``"sampled"``."""
    return "fast" if rate is None or rate >= SAMPLED_BELOW else "sampled"


def cache_dir() -> Path:
    """Folder of stored designs: ``$EQUILIBRIST_CACHE/robust``, else
    ``~/.cache/equilibrist/robust``."""
    root = os.environ.get(CACHE_ENV)
    base = Path(root) if root else Path.home() / ".cache" / "equilibrist"
    return base / "robust"


def _key(params: RobotParams, kind: str) -> str:
    from ..rowcache import fingerprint

    return fingerprint({"robust-design-for": params.to_dict(), "regime": kind})


def _path(params: RobotParams, kind: str) -> Path:
    return cache_dir() / f"{kind}-{_key(params, kind)[:16]}.json"


def cached_design(params: RobotParams, kind: str = "fast") -> dict[str, Any] | None:
    """The stored design of regime ``kind`` for ``params`` (a dict with ``gains``), or None."""
    try:
        data = json.loads(_path(params, kind).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("key") != _key(params, kind):
        return None
    g = np.asarray(data.get("gains", []), dtype=float)
    return data if g.shape == (5,) and np.all(np.isfinite(g)) else None


def store_design(params: RobotParams, design: Mapping[str, Any], kind: str = "fast") -> Path:
    """Keep a design (a dict with ``gains``) of regime ``kind`` for ``params``."""
    from ..fileio import atomic_write_bytes, make_folder

    if kind not in ("fast", "sampled"):
        raise DesignError(f"`kind` must be 'fast' or 'sampled': {kind!r}")
    g = np.asarray(design["gains"], dtype=float)
    if g.shape != (5,) or not np.all(np.isfinite(g)):
        raise DesignError(f"a robust design needs 5 finite gains, got {g.tolist()}")
    path = _path(params, kind)
    make_folder(path.parent)
    data = {"key": _key(params, kind), "params": params.to_dict(), "regime": kind, **dict(design)}
    data["gains"] = g.tolist()
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=float) + "\n").encode())
    return path


def robust_gains(
    params: RobotParams | None = None, rate: float | None = None
) -> NDArray[np.float64]:
    """The ``robust`` gains for ``params`` at the control rate ``rate`` (module docstring).

    Raises
    ------
    DesignError
        If ``params`` is not the section 7 robot and no design is stored for it.

    Examples
    --------
    >>> k = robust_gains(RobotParams())
    >>> bool(k[0] < 0 and k[4] < 0)
    True
    >>> bool(abs(robust_gains(RobotParams(), rate=100.0)[0]) < abs(k[0]))
    True
    """
    p = RobotParams() if params is None else params
    kind = regime(rate)
    if p == RobotParams():
        return np.array(ROBUST_GAINS if kind == "fast" else ROBUST_GAINS_SAMPLED, dtype=float)
    stored = cached_design(p, kind)
    if stored is not None:
        return np.asarray(stored["gains"], dtype=float)
    flag = "" if kind == "fast" else " --sampled"
    raise DesignError(
        f"no `robust` design ({kind} control, rate {rate!r} Hz) for this robot (only the "
        f"section 7 robot ships one): run `equilibrist robust-design --params FILE{flag}` "
        "once (minutes; it uses the file's [tolerance] table), which stores the gains in "
        f"{str(cache_dir())!r}"
    )
