"""Shared helpers of the presentation layer: input checks and lazy imports."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import EquilibristError

__all__ = ["VizError", "check_trajectory", "require"]


class VizError(EquilibristError, ValueError):
    """Arrays or options handed to the drawing, animation, plot or report code are invalid."""


_INSTALL_HINT = {
    "matplotlib": "pip install matplotlib",
    "imageio": "pip install imageio imageio-ffmpeg",
    "imageio_ffmpeg": "pip install imageio-ffmpeg",
}


def require(module: str) -> Any:
    """Import an optional dependency, or fail with the pip command that installs it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:  # pragma: no cover - exercised only without the extras
        top = module.split(".")[0]
        hint = _INSTALL_HINT.get(top, f"pip install {top}")
        raise ImportError(f"equilibrist.viz needs `{top}` for this: {hint}") from err


def check_trajectory(
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    extra: Mapping[str, ArrayLike] | None = None,
    finite: bool = False,
    name: str = "trajectory",
) -> tuple[NDArray, NDArray, NDArray, dict[str, NDArray]]:
    """Validate a recorded trajectory and return it as float arrays.

    ``t`` must be 1-D, finite and strictly increasing with at least 2 samples, ``states``
    of shape ``(n, 6)`` (the state of (1.6) with (4.1)), ``u`` and every ``extra``
    column of shape ``(n,)``.  With ``finite`` the states and voltages must be finite
    too (they are to be drawn).
    """
    tt = np.asarray(t, dtype=float)
    if tt.ndim != 1 or tt.size < 2:
        raise VizError(f"`t` must be 1-D with at least 2 samples, got shape {tt.shape}")
    if not np.all(np.isfinite(tt)) or np.any(np.diff(tt) <= 0.0):
        raise VizError("`t` must be finite and strictly increasing")
    n = tt.size
    xs = np.asarray(states, dtype=float)
    if xs.shape != (n, 6):
        raise VizError(f"`states` must have shape ({n}, 6) to match `t`, got {xs.shape}")
    uu = np.asarray(u, dtype=float)
    if uu.shape != (n,):
        raise VizError(f"`u` must have shape ({n},) to match `t`, got {uu.shape}")
    if finite and not (np.all(np.isfinite(xs)) and np.all(np.isfinite(uu))):
        raise VizError(
            f"{name}: `states` and `u` must be finite to be drawn "
            "(cut a diverged run at its last finite sample)"
        )
    cols: dict[str, NDArray] = {}
    for name, col in (extra or {}).items():
        arr = np.asarray(col, dtype=float)
        if arr.shape != (n,):
            raise VizError(f"extra column `{name}` must have shape ({n},), got {arr.shape}")
        cols[str(name)] = arr
    return tt, xs, uu, cols
