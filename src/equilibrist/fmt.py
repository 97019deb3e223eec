"""Values as a user reads them in messages, tables and result files.

One helper for every message that quotes a value, so that no Python internals reach the
user: ``np.float64(0.5)`` is ``0.5``, ``None`` is ``none``, a dict is ``name = value``
pairs, an object without a readable form is its class name.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
from collections.abc import Mapping
from typing import Any

__all__ = ["describe", "fmt", "plain"]


def _numpy():
    """NumPy if it is loaded (a NumPy value cannot exist before), else None: messages
    are formatted before numpy loads (the command line's light start)."""
    return sys.modules.get("numpy")


def fmt(value: Any, *, digits: int | None = None) -> str:
    """``value`` as text for a message.

    Parameters
    ----------
    value
        A number (Python or NumPy, 0-d arrays included), a string, ``None``, a mapping, a
        sequence or array, or any other object.
    digits
        Significant digits of a float (``%g`` style); None: the shortest text that reads
        back as the same float (as given). Integers are written whole.

    Returns
    -------
    str
        Numbers plainly (``0.5``, ``1e-300``, ``nan``, ``inf``), strings in single quotes,
        ``None`` as ``none``, mappings as ``a = 1, b = 2``, sequences comma-separated,
        other objects by their class name.
    """
    if value is None:
        return "none"
    np = _numpy()
    if np is not None and isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, bool) or (np is not None and isinstance(value, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, numbers.Integral):
        return str(int(value))
    if isinstance(value, numbers.Real):
        x = float(value)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x) if digits is None else f"{x:.{digits}g}"
    if isinstance(value, str):
        return repr(value) if value else "''"
    if isinstance(value, Mapping):
        return ", ".join(f"{k} = {fmt(v, digits=digits)}" for k, v in value.items())
    if isinstance(value, (list, tuple)) or (np is not None and isinstance(value, np.ndarray)):
        return "[" + ", ".join(fmt(v, digits=digits) for v in value) + "]"
    return type(value).__name__


def plain(value: Any) -> Any:
    """``value`` with NumPy scalars and arrays made plain Python (for JSON and TOML),
    any other object replaced by its text from :func:`fmt`."""
    if value is None or isinstance(value, (bool, str)):
        return value
    np = _numpy()
    if np is not None and isinstance(value, np.generic):
        return value.item()
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if np is not None and isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return fmt(value)


def describe(obj: Any, *, depth: int = 3) -> dict[str, Any]:
    """A JSON-ready description of a controller, a measurement or another run object.

    ``{"kind": class name, attribute: plain value, ...}``: the fields of a dataclass, or
    the public attributes of another object (its robot ``params`` left out: the run
    records the robot itself); nested objects are described ``depth`` levels deep,
    arrays of more than 100 numbers by their shape. Never a repr.
    """
    out: dict[str, Any] = {"kind": type(obj).__name__}
    if depth <= 0:
        return out
    np = _numpy()
    arrays = () if np is None else (np.ndarray,)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        items = [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.repr]
    else:
        items = list(getattr(obj, "__dict__", {}).items())
    for name, v in items:
        if name.startswith("_") or name == "params" or callable(v):
            continue
        if arrays and isinstance(v, arrays) and v.size > 100:
            out[name] = {"kind": "array", "shape": list(v.shape)}
        elif v is None or isinstance(v, (numbers.Number, str, list, tuple, *arrays)):
            out[name] = plain(v)
        else:
            out[name] = describe(v, depth=depth - 1)
    return out
