"""How much simulation one controller gets in one scenario of the comparison
(:mod:`equilibrist.compare`): the :class:`Effort` and its two defaults.

A module of its own that imports nothing heavy, so that ``equilibrist compare --help``
quotes the defaults without loading numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ParameterError
from .names import MAX_STATES

__all__ = ["DT", "ENGINE_EFFORT", "LOOP_EFFORT", "Effort"]

#: Integration step of every run, s.
DT = 1e-3


def _whole_steps(duration: float) -> bool:
    """Whether ``duration`` > 0 is finite and a whole number of steps :data:`DT`."""
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        return False
    steps = duration / DT
    return round(steps) >= 1 and abs(steps - round(steps)) <= 1e-9 * steps


@dataclass(frozen=True)
class Effort:
    """How much simulation one controller gets in one scenario.

    Attributes
    ----------
    duration
        Horizon of each run, s (a whole number of 1 ms steps).
    n_scan
        Uniform scan points per direction before bisection.
    bisect_steps
        Bisection steps after the scan (None: down to ``tolerance``, at most
        :data:`~equilibrist.region.tasks.MAX_BISECTION_STEPS`).
    tolerance
        Final bisection bracket relative to its upper end, in (0, 1).
    n_box
        Monte-Carlo samples.
    n_scan_log
        Geometric scan points below the first uniform one
        (:func:`~equilibrist.region.tasks.scan_grid`; None: as many as ``n_scan``).

    Raises
    ------
    ParameterError
        Naming the field, its value and what is allowed.
    """

    duration: float = 60.0
    n_scan: int = 32
    bisect_steps: int | None = None
    tolerance: float = 2e-3
    n_box: int = 1000
    n_scan_log: int | None = None

    def __post_init__(self) -> None:
        b = self
        for name, value, ok, allowed in (
            ("duration", b.duration, _whole_steps(b.duration), f"> 0 s, a multiple of {DT:g} s"),
            ("n_scan", b.n_scan, b.n_scan >= 1, ">= 1"),
            ("n_scan_log", b.n_scan_log, b.n_scan_log is None or b.n_scan_log >= 0, ">= 0"),
            ("bisect_steps", b.bisect_steps, b.bisect_steps is None or b.bisect_steps >= 0, ">= 0"),
            ("tolerance", b.tolerance, 0 < b.tolerance < 1, "in (0, 1)"),
            ("n_box", b.n_box, 1 <= b.n_box <= MAX_STATES, f"in [1, {MAX_STATES:.0e}]"),
        ):
            if not ok:
                raise ParameterError(
                    f"`{name}` must be {allowed}: {value!r}", field=name, value=value
                )


#: Default budgets: the compiled engine (linear laws) and Python loops (MPC, observers).
ENGINE_EFFORT = Effort()
LOOP_EFFORT = Effort(duration=30.0, n_scan=8, bisect_steps=5, n_box=40, n_scan_log=0)
