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
from ..fileio import json_bytes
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


def _checksum(data: Mapping[str, Any]) -> str:
    """sha256 of a stored design's canonical JSON, its ``checksum`` entry left out."""
    import hashlib

    from ..fileio import json_ready

    body = {k: v for k, v in data.items() if k != "checksum"}
    text = json.dumps(json_ready(body), sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def _loop_growth(params: RobotParams, gains: NDArray[np.float64], data: Mapping[str, Any]):
    """How the design's nominal linear loop grows: (value, limit, what) with value below
    limit for a stable loop -- max Re eig(A_u + B_u k) < 0 for continuous control (4.3),
    the spectral radius < 1 of the zero-order-hold loop with its delay when sampled."""
    from ..model.linear import voltage_state_space
    from .lqr import discretize

    A, B = voltage_state_space(params)
    opts = data.get("options") if isinstance(data.get("options"), Mapping) else {}
    rate = opts.get("sampled_rate") if data.get("regime") == "sampled" else None
    if not isinstance(rate, int | float) or not rate > 0:
        Acl = np.asarray(A) + np.asarray(B).reshape(5, 1) * gains.reshape(1, 5)
        return float(np.linalg.eigvals(Acl).real.max()), 0.0, "max Re eig(A_u + B_u k), 1/s"
    delay = int(opts.get("sampled_delay", 0) or 0)
    Ad, Bd = discretize(A, B, 1.0 / float(rate))
    b = np.asarray(Bd).reshape(5)
    n = 5 + delay
    M = np.zeros((n, n))
    M[:5, :5] = Ad
    if delay == 0:
        M[:5, :5] += np.outer(b, gains)
    else:  # state (x_j, u_{j-1}, ..., u_{j-delay}); the oldest command acts now
        M[:5, n - 1] = b
        M[5, :5] = gains
        for d in range(1, delay):
            M[5 + d, 5 + d - 1] = 1.0
    what = f"spectral radius of the loop sampled at {float(rate):g} Hz, delay {delay}"
    return float(np.abs(np.linalg.eigvals(M)).max()), 1.0, what


def _check_design(params: RobotParams, data: Mapping[str, Any], where: str) -> None:
    """Refuse a design that does not hold the nominal robot or fails its own record:
    the nominal linear loop unstable, a training score of 0, ``nominal_ok`` false."""
    g = np.asarray(data["gains"], dtype=float)
    value, limit, what = _loop_growth(params, g, data)
    if not value < limit:
        raise DesignError(
            f"{where}: the gains {', '.join(f'{v:.6g}' for v in g)} do not stabilize the "
            f"nominal linear loop ({what} = {value:.4g}, must be < {limit:g}); run "
            "robust-design again"
        )
    score = data.get("score")
    if isinstance(score, int | float) and not score > 0:
        raise DesignError(f"{where}: its training score is {score!r}: run robust-design again")
    extra = data.get("extra")
    if isinstance(extra, Mapping) and extra.get("nominal_ok") is False:
        raise DesignError(
            f"{where}: it did not recover the nominal robot (nominal_ok false): run "
            "robust-design again"
        )


def cached_design(params: RobotParams, kind: str = "fast") -> dict[str, Any] | None:
    """The stored design of regime ``kind`` for ``params`` (a dict with ``gains``), or None.

    What is read back is checked before use: it must match the checksum written with
    it (sha256 of its canonical JSON), stabilize the nominal linear loop (continuous or
    sampled with its delay, as designed) and carry a training score above 0.

    Raises
    ------
    DesignError
        If the stored design was changed since it was written or fails those checks
        (naming the file and the number).
    """
    path = _path(params, kind)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise DesignError(
            f"the stored robust design {str(path)!r} cannot be read ({err}): delete it and "
            "run robust-design again"
        ) from None
    if not isinstance(data, dict) or data.get("key") != _key(params, kind):
        return None
    where = f"the stored robust design {str(path)!r}"
    if data.get("checksum") != _checksum(data):
        raise DesignError(
            f"{where} does not match its checksum (changed since robust-design wrote it, or "
            "written before checksums): run robust-design again"
        )
    g = np.asarray(data.get("gains", []), dtype=float)
    if g.shape != (5,) or not np.all(np.isfinite(g)):
        raise DesignError(f"{where} holds no 5 finite gains: run robust-design again")
    _check_design(params, data, where)
    return data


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
    _check_design(params, data, "the robust design to store")
    data["checksum"] = _checksum(data)
    atomic_write_bytes(path, json_bytes(data))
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
