"""Exceptions raised by equilibrist.

Every error a caller can cause derives from :class:`EquilibristError` *and* from the
matching built-in, so ``except ValueError`` keeps working.  The messages name the
field, the offending value and what is allowed; the CLI prints them as one line.
"""

from __future__ import annotations

from .fmt import fmt

__all__ = [
    "MAX_GAIN",
    "MAX_STD",
    "CoarseStepWarning",
    "DesignError",
    "EquilibristError",
    "EquilibristWarning",
    "OutputError",
    "ParameterError",
    "check_magnitude",
    "check_seed",
    "require",
]


class EquilibristError(Exception):
    """Base class of all errors raised on purpose by equilibrist."""


class ParameterError(EquilibristError, ValueError):
    """A robot parameter (or parameter file) is invalid.

    Parameters
    ----------
    message
        Full human-readable message, e.g. "`R` must be > 0: -1.0".
    field
        Name of the offending field or key, when there is one.
    value
        The offending value, when there is one.
    """

    def __init__(self, message: str, *, field: str | None = None, value: object = None):
        super().__init__(message)
        self.field = field
        self.value = value

    def __reduce__(self):  # keyword-only attributes survive pickling (worker processes)
        return (_rebuild, (type(self), str(self), self.field, self.value))


class DesignError(EquilibristError, ValueError):
    """A controller design request cannot be satisfied (e.g. criterion (4.6) fails)."""


class OutputError(EquilibristError, OSError):
    """A result file cannot be written (missing folder, no permission, disk full)."""


class EquilibristWarning(UserWarning):
    """Something the user should know that does not stop the work (the CLI prints it as
    one line ``equilibrist: warning: ...``)."""


class CoarseStepWarning(EquilibristWarning):
    """A fixed integration step is too coarse for the dynamics it integrates.

    Raised as a warning, not an error: the run still happens, but its outcomes may be
    artifacts of the step (the message gives the number and the step that would do).
    """


def _rebuild(cls, message, field, value):
    return cls(message, field=field, value=value)


def require(name: str, value: object, ok: bool, allowed: str) -> None:
    """Raise ``ParameterError("`name` must be ALLOWED: VALUE")`` unless ``ok``."""
    if not ok:
        given = "not given" if value is None else fmt(value)
        raise ParameterError(f"`{name}` must be {allowed}: {given}", field=name, value=value)


#: Largest standard deviation a noise or disturbance may have (rad, rad/s, V,
#: rad/s^2 alike): far beyond any sensor or drive of the robot, and small enough that
#: its square and the filter's Riccati equation stay finite (1e300 overflows).
MAX_STD = 1e3
#: Largest magnitude a gain of (4.3) may have, V per SI unit: u0 / MAX_GAIN is a
#: microradian of tilt for the section 7 robot; 1e308 overflows k . x to inf.
MAX_GAIN = 1e6


def check_magnitude(name: str, values: object, limit: float, what: str) -> None:
    """Refuse numbers of magnitude above ``limit`` (or not finite), in one line naming
    ``name``, the value and the bound; ``what`` says what the numbers are."""
    import numpy as np  # here, not at the top: the command line checks options without it

    arr = np.atleast_1d(np.asarray(values, dtype=float)).ravel()
    bad = ~np.isfinite(arr) | (np.abs(arr) > limit)
    if np.any(bad):
        v = float(arr[np.flatnonzero(bad)[0]])
        raise ParameterError(
            f"`{name}` must be {what} of magnitude at most {limit:g}: {v!r}",
            field=name,
            value=v,
        )


def check_seed(seed: object, name: str = "seed", *, allow_none: bool = False) -> int | None:
    """``seed`` as an int >= 0 (what :func:`numpy.random.default_rng` accepts).

    With ``allow_none``, None passes through (meaning: no seed given).
    """
    if seed is None and allow_none:
        return None
    import numpy as np  # here, not at the top: the command line checks options without it

    # bool is an int subclass, but True is no seed anyone meant
    is_int = isinstance(seed, int) and not isinstance(seed, bool)
    if not (is_int or isinstance(seed, np.integer)) or seed < 0:
        allowed = "an integer >= 0 or None" if allow_none else "an integer >= 0"
        raise ParameterError(f"`{name}` must be {allowed}: {seed!r}", field=name, value=seed)
    return int(seed)
