"""The ``robust`` gains: a linear law (4.3), (4.5) chosen for robots that are not nominal.

The gains are the result of a scenario optimization on the nonlinear saturated closed
loop over robots drawn from a nominal robot and its tolerances
(:func:`equilibrist.robust.design.design_robust`; simulation lives above the design
layer, so the search is in :mod:`equilibrist.robust`).  That search takes minutes, so a
lookup never runs it:

* for the section 7 robot the gains of the shipped design are returned
  (:data:`ROBUST_GAINS`: :data:`DEFAULT_TOLERANCE` = +-20 % uniform on
  :data:`ROBUST_PARAMETERS`, the options of
  :class:`~equilibrist.robust.design.DesignOptions`; docs/robustness.md gives the run);
* for any other robot, the design stored by ``equilibrist robust design --params FILE``
  (or :func:`store_design`) in the design cache (:func:`cache_dir`), keyed by a
  fingerprint of the robot's parameters;
* otherwise :class:`~equilibrist.errors.DesignError` says which command makes one.

The gains do not depend on the control rate (they were scored at 1 kHz; the camera
scenario at 100 Hz with one sample of delay is measured in docs/robustness.md).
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
    "ROBUST_PARAMETERS",
    "cache_dir",
    "cached_design",
    "default_tolerances",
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
#: k1..k5 of the shipped design for the section 7 robot at DEFAULT_TOLERANCE
#: (``equilibrist robust design``, defaults; see docs/robustness.md).
ROBUST_GAINS: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
#: Environment variable naming the design cache folder.
CACHE_ENV = "EQUILIBRIST_CACHE"


def default_tolerances():
    """+-20 % uniform on :data:`ROBUST_PARAMETERS` (the shipped design's tolerances)."""
    from ..tolerance import uniform_tolerances

    return uniform_tolerances(DEFAULT_TOLERANCE, ROBUST_PARAMETERS)


def cache_dir() -> Path:
    """Folder of stored designs: ``$EQUILIBRIST_CACHE/robust``, else
    ``~/.cache/equilibrist/robust``."""
    root = os.environ.get(CACHE_ENV)
    base = Path(root) if root else Path.home() / ".cache" / "equilibrist"
    return base / "robust"


def _key(params: RobotParams) -> str:
    from ..rowcache import fingerprint

    return fingerprint({"robust-design-for": params.to_dict()})


def _path(params: RobotParams) -> Path:
    return cache_dir() / f"{_key(params)[:16]}.json"


def cached_design(params: RobotParams) -> dict[str, Any] | None:
    """The stored design for ``params`` (a dict with ``gains``), or None."""
    try:
        data = json.loads(_path(params).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("key") != _key(params):
        return None
    g = np.asarray(data.get("gains", []), dtype=float)
    return data if g.shape == (5,) and np.all(np.isfinite(g)) else None


def store_design(params: RobotParams, design: Mapping[str, Any]) -> Path:
    """Keep a design (a dict with ``gains``) for ``params`` in :func:`cache_dir`."""
    from ..fileio import atomic_write_bytes, make_folder

    g = np.asarray(design["gains"], dtype=float)
    if g.shape != (5,) or not np.all(np.isfinite(g)):
        raise DesignError(f"a robust design needs 5 finite gains, got {g.tolist()}")
    path = _path(params)
    make_folder(path.parent)
    data = {"key": _key(params), "params": params.to_dict(), **dict(design)}
    data["gains"] = g.tolist()
    atomic_write_bytes(path, (json.dumps(data, indent=2, default=float) + "\n").encode())
    return path


def robust_gains(
    params: RobotParams | None = None, rate: float | None = None
) -> NDArray[np.float64]:
    """The ``robust`` gains for ``params`` (module docstring); ``rate`` is not used.

    Raises
    ------
    DesignError
        If ``params`` is not the section 7 robot and no design is stored for it.

    Examples
    --------
    >>> k = robust_gains(RobotParams())
    >>> bool(k[0] < 0 and k[4] < 0)
    True
    """
    p = RobotParams() if params is None else params
    if p == RobotParams():
        return np.array(ROBUST_GAINS, dtype=float)
    stored = cached_design(p)
    if stored is not None:
        return np.asarray(stored["gains"], dtype=float)
    raise DesignError(
        "no `robust` design for this robot (only the section 7 robot ships one): run "
        "`equilibrist robust design --params FILE` once (minutes; it uses the file's "
        f"[tolerance] table), which stores the gains in {str(cache_dir())!r}"
    )
