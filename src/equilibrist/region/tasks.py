"""Regions of attraction of a controller on the nonlinear saturated model.

Three ways to look at the region, all returning plain result objects whose points keep
their outcome class (:class:`equilibrist.sim.Outcome`):

* :func:`region_slice` - a 2-D grid over any two state coordinates, others fixed;
* :func:`largest_recoverable` - scan then bisection along directions in state space
  (the algorithm itself, for any labelling function, is :func:`bracket_boundary`);
* :func:`recoverable_fraction` - Monte-Carlo over a box, with a confidence interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError, check_seed
from ..runner import MAX_STATES, RunConfig, evaluate
from ..sim import Outcome
from .theory import COORDINATES, LIMITS, coordinate_index, limit_along

__all__ = [
    "ALPHA_LIMIT",
    "MAX_BISECTION_STEPS",
    "SCALE_FLOOR",
    "BisectionResult",
    "FractionResult",
    "SliceResult",
    "bracket_boundary",
    "check_seed",
    "largest_recoverable",
    "recoverable_fraction",
    "region_slice",
    "scan_grid",
    "sensed_fraction",
]

#: Default cap on bisection steps: 60 halvings take any bracket below the spacing of
#: adjacent floats, so the cap only guards against a tolerance below float precision.
MAX_BISECTION_STEPS = 60
#: The geometric part of the scan starts at this fraction of s_max (finds limits a
#: thousand times smaller than the scan range with a bracket of a few per cent).
_SCAN_LOG_LOW = 1e-3
#: Below this scale (times the direction's largest component: rad, rad/s) a direction
#: counts as not recoverable at all and the bisection stops instead of halving towards
#: zero for ever.  It is absolute, not a fraction of s_max: a bracket [0, hi] found by a
#: scan of any range is bisected down to the boundary (a start of 1e-12 rad is deep
#: inside every convergence ball, so a controller that cannot recover it cannot
#: recover anything).
SCALE_FLOOR = 1e-12
#: |alpha| must stay below this: at pi/2 the robot lies on the floor beside the board.
ALPHA_LIMIT = math.pi / 2


@dataclass(frozen=True)
class SliceResult:
    """Outcomes on a grid: ``outcome[i, j]`` at ``x_values[i]``, ``y_values[j]``."""

    axes: tuple[str, str]
    x_values: NDArray[np.float64]
    y_values: NDArray[np.float64]
    base: NDArray[np.float64]
    outcome: NDArray[np.int8]
    config: RunConfig

    @property
    def converged_fraction(self) -> float:
        return float(np.mean(self.outcome == Outcome.CONVERGED))

    def counts(self) -> dict[str, int]:
        return {o.label: int(np.sum(self.outcome == o)) for o in Outcome}


def _grid_states(base, ix, iy, xs, ys) -> NDArray[np.float64]:
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    states = np.tile(np.asarray(base, dtype=float), (X.size, 1))
    states[:, ix] = X.ravel()
    states[:, iy] = Y.ravel()
    return states


def _base(base: ArrayLike | None) -> NDArray[np.float64]:
    b = np.zeros(6) if base is None else np.asarray(base, dtype=float)
    if b.shape != (6,) or not np.all(np.isfinite(b)):
        raise ParameterError(f"`base` must be 6 finite numbers, got {b.tolist()}")
    return b


def _check_count(name: str, n: int) -> None:
    if n > MAX_STATES:
        raise ParameterError(
            f"{name} asks for {n:.3g} initial states; at most {MAX_STATES:.0e} fit in one run",
            field=name,
            value=n,
        )


def region_slice(
    config: RunConfig,
    *,
    x: tuple[str, float, float, int],
    y: tuple[str, float, float, int],
    base: ArrayLike | None = None,
    **run_options: Any,
) -> SliceResult:
    """Outcome of every point of a 2-D grid (``x``/``y`` = (name, lo, hi, n)).

    The coordinates ``x[0]`` and ``y[0]`` of ``base`` are replaced by the grid values.
    ``run_options`` go to :func:`~equilibrist.runner.evaluate` (``out_dir`` for
    resumable chunks, ``workers``/``scheduler`` for Dask, ``progress``).

    Raises
    ------
    ParameterError
        For equal or unknown axes, fewer than 2 points per axis, or more than
        :data:`~equilibrist.runner.MAX_STATES` grid points.
    """
    (xn, x0, x1, nx), (yn, y0, y1, ny) = x, y
    ix, iy = coordinate_index(xn), coordinate_index(yn)
    if ix == iy:
        raise ParameterError(f"the two slice axes must differ, both are {xn!r}")
    for name, n in ((xn, nx), (yn, ny)):
        if int(n) < 2:
            raise ParameterError(f"grid size for {name!r} must be >= 2: {n}")
    _check_count("the grid `x` x `y`", int(nx) * int(ny))
    b = _base(base)
    xs, ys = np.linspace(x0, x1, int(nx)), np.linspace(y0, y1, int(ny))
    labels = evaluate(config, _grid_states(b, ix, iy, xs, ys), **run_options)
    return SliceResult(
        axes=(xn, yn),
        x_values=xs,
        y_values=ys,
        base=b,
        outcome=labels.reshape(len(xs), len(ys)),
        config=config,
    )


@dataclass(frozen=True)
class BisectionResult:
    """Largest recoverable multiple of each direction.

    ``largest[d]`` is the last converged scale before the first failure along
    direction d and ``first_failure[d]`` the smallest failing scale found (inf if none
    up to s_max): the boundary lies in the bracket ``[largest[d], first_failure[d]]``,
    whose width is at most ``tolerance * first_failure[d]`` (unless the bisection cap
    or float precision stopped it first: see :attr:`resolved`).  ``failure[d]`` is the
    outcome at the first failing scale; ``limits[kind][d]`` the theoretical limits.
    """

    directions: NDArray[np.float64]
    largest: NDArray[np.float64]
    first_failure: NDArray[np.float64]
    failure: list[str]
    limits: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    config: RunConfig | None = None
    tolerance: float = 1e-3
    iterations: int = 0

    @property
    def bracket(self) -> NDArray[np.float64]:
        """``[largest, first_failure]`` per direction, shape (D, 2)."""
        return np.column_stack([self.largest, self.first_failure])

    @property
    def resolved(self) -> NDArray[np.bool_]:
        """Whether each bracket is within ``tolerance`` (relative to its upper end)."""
        hi = self.first_failure
        return ~np.isfinite(hi) | (hi - self.largest <= self.tolerance * hi)

    def table(self, labels: Sequence[str] | None = None) -> list[dict[str, Any]]:
        """One JSON-ready dict per direction (``None`` for "no failure up to s_max")."""
        rows = []
        for d in range(len(self.largest)):
            hi = float(self.first_failure[d])
            hi_json = hi if math.isfinite(hi) else None
            row = {
                "direction": labels[d] if labels else self.directions[d].tolist(),
                "largest_recoverable": float(self.largest[d]),
                "first_failure": hi_json,
                "bracket": [float(self.largest[d]), hi_json],
                "failure_outcome": self.failure[d],
            }
            for k, v in self.limits.items():
                row[f"limit_{k}"] = float(v[d])
            rows.append(row)
        return rows


def scan_grid(n_scan: int, n_scan_log: int | None = None) -> NDArray[np.float64]:
    """Scan points as fractions of s_max, increasing, in (0, 1].

    ``n_scan`` uniform points k / n_scan plus ``n_scan_log`` (default ``n_scan``)
    geometric points from 1e-3 up to the first uniform point, so that a boundary far
    below s_max is bracketed by the scan to a few per cent, not to s_max / n_scan.
    """
    uniform = np.arange(1, int(n_scan) + 1) / int(n_scan)
    k = int(n_scan) if n_scan_log is None else int(n_scan_log)
    if k <= 0 or uniform[0] <= _SCAN_LOG_LOW:
        return uniform
    return np.concatenate([np.geomspace(_SCAN_LOG_LOW, uniform[0], k + 1)[:-1], uniform])


def _bisection_inputs(directions, s_max, n_scan, n_scan_log, tolerance, max_iterations):
    dirs = np.atleast_2d(np.asarray(directions, dtype=float))
    if dirs.ndim != 2 or dirs.shape[1] != 6:
        raise ParameterError(f"`directions` must have shape (D, 6), got {dirs.shape}")
    if not np.all(np.isfinite(dirs)):
        raise ParameterError(f"`directions` must be finite: {dirs.tolist()}")
    zero = np.flatnonzero(~np.any(dirs != 0, axis=1))
    if zero.size:
        raise ParameterError(
            f"`directions` must be non-zero; direction {int(zero[0])} is all zeros",
            field="directions",
        )
    D = dirs.shape[0]
    try:
        smax = np.broadcast_to(np.asarray(s_max, dtype=float), (D,)).copy()
    except ValueError:
        raise ParameterError(
            f"`s_max` must be a scalar or one value per direction: {s_max!r}"
        ) from None
    if not np.all(np.isfinite(smax) & (smax > 0)):
        raise ParameterError(f"`s_max` must be finite and > 0: {smax.tolist()}", field="s_max")
    reach = smax * np.abs(dirs[:, 0])
    if np.any(reach >= ALPHA_LIMIT):
        d = int(np.argmax(reach >= ALPHA_LIMIT))
        raise ParameterError(
            f"`s_max` = {smax[d]:g} puts alpha at {reach[d]:g} rad along direction {d}; the "
            f"robot lies on the floor at pi/2, so s_max must be < "
            f"{ALPHA_LIMIT / abs(dirs[d, 0]):.6g} there",
            field="s_max",
            value=float(smax[d]),
        )
    if not (isinstance(tolerance, (int, float)) and 0 < tolerance < 1):
        raise ParameterError(
            f"`tolerance` must be in (0, 1) (relative width of the bracket): {tolerance!r}",
            field="tolerance",
            value=tolerance,
        )
    if int(n_scan) < 1 or (n_scan_log is not None and int(n_scan_log) < 0):
        raise ParameterError(f"`n_scan` must be >= 1 and `n_scan_log` >= 0: {n_scan}, {n_scan_log}")
    if int(max_iterations) < 0:
        raise ParameterError(f"`max_iterations` must be >= 0: {max_iterations}")
    return dirs, smax


def bracket_boundary(
    labels_of: Callable[[NDArray[np.float64]], NDArray],
    directions: ArrayLike,
    *,
    s_max: ArrayLike,
    n_scan: int = 64,
    n_scan_log: int | None = None,
    tolerance: float = 1e-3,
    max_iterations: int = MAX_BISECTION_STEPS,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8], int]:
    """Scan then bisect the first failure along each direction.

    Parameters
    ----------
    labels_of
        Outcome codes of initial states (M, 6) -> (M,) (e.g. :func:`evaluate`).
    directions
        Full-state directions, shape (D, 6), none all zero.
    s_max
        Largest scale per direction, shape (D,) or scalar.
    n_scan, n_scan_log
        Uniform and geometric scan points (:func:`scan_grid`).
    tolerance
        Stop when ``hi - lo <= tolerance * hi``, 0 < tolerance < 1: relative to the
        bracket, so a boundary far below s_max is resolved as finely as one near it.
    max_iterations
        Cap on bisection steps (each step evaluates all open directions at once).

    Returns
    -------
    lo, hi, failure_code, iterations
        The bracket [lo, hi] (hi = inf: no failure up to s_max), the outcome code at
        ``hi`` and the number of bisection steps taken.  A direction also stops when
        the midpoint equals an end (adjacent floats) or hi times the direction's largest
        component is below :data:`SCALE_FLOOR`.
    """
    dirs, smax = _bisection_inputs(directions, s_max, n_scan, n_scan_log, tolerance, max_iterations)
    D = dirs.shape[0]
    size = np.abs(dirs).max(axis=1)
    grid = scan_grid(n_scan, n_scan_log)
    scales = smax[:, None] * grid[None, :]
    labels = np.asarray(labels_of((scales[..., None] * dirs[:, None, :]).reshape(-1, 6)))
    labels = labels.reshape(D, grid.size)
    lo = np.zeros(D)
    hi = np.full(D, np.inf)
    fail = np.full(D, Outcome.CONVERGED, dtype=np.int8)
    for d in range(D):
        bad = np.flatnonzero(labels[d] != Outcome.CONVERGED)
        if bad.size:
            j = bad[0]
            hi[d] = scales[d, j]
            lo[d] = scales[d, j - 1] if j > 0 else 0.0
            fail[d] = labels[d, j]
        else:
            lo[d] = smax[d]
    done = ~np.isfinite(hi)
    steps = 0
    while steps < max_iterations:
        open_ = ~done & (hi - lo > tolerance * hi) & (hi * size > SCALE_FLOOR)
        if not open_.any():
            break
        idx = np.flatnonzero(open_)
        mid = 0.5 * (lo[idx] + hi[idx])
        stuck = (mid <= lo[idx]) | (mid >= hi[idx])  # adjacent floats: nothing between
        done[idx[stuck]] = True
        idx, mid = idx[~stuck], mid[~stuck]
        if not idx.size:
            continue
        out = np.asarray(labels_of(mid[:, None] * dirs[idx]))
        ok = out == Outcome.CONVERGED
        lo[idx[ok]] = mid[ok]
        hi[idx[~ok]] = mid[~ok]
        fail[idx[~ok]] = out[~ok]
        steps += 1
    return lo, hi, fail, steps


def largest_recoverable(
    config: RunConfig,
    directions: ArrayLike,
    *,
    s_max: ArrayLike,
    n_scan: int = 64,
    n_scan_log: int | None = None,
    tolerance: float = 1e-3,
    max_iterations: int = MAX_BISECTION_STEPS,
    **run_options: Any,
) -> BisectionResult:
    """Largest s such that every scale in [0, s] along each direction converges.

    A scan (:func:`scan_grid`: ``n_scan`` uniform points in (0, s_max] and
    ``n_scan_log`` geometric ones from 1e-3 s_max) finds the first failing scale
    (regions need not be star-shaped: islands beyond the first failure are ignored),
    then bisection between the last converged and the first failing scale narrows the
    bracket until ``hi - lo <= tolerance * hi`` (:func:`bracket_boundary`).  All
    directions run together in each batch.

    Parameters
    ----------
    directions
        Full-state directions, shape (D, 6), none all zero (normalisation is up to
        the caller).
    s_max
        Largest scale to try per direction, shape (D,) or scalar.
    tolerance
        Relative width of the final bracket, 0 < tolerance < 1.
    max_iterations
        Cap on bisection steps.

    Raises
    ------
    ParameterError
        For a zero direction, ``s_max`` <= 0 or ``tolerance`` outside (0, 1).
    """
    run_options = {**run_options, "out_dir": None}  # bisection is adaptive: no chunks
    calls = 0

    def labels_of(states):
        # the scan is the long part and gets the progress bar; each bisection step is
        # one state per open direction, too short for a bar of its own
        nonlocal calls
        calls += 1
        if calls == 1:
            return evaluate(config, states, **{"description": "scanning", **run_options})
        return evaluate(config, states, **{**run_options, "progress": False})

    dirs = np.atleast_2d(np.asarray(directions, dtype=float))
    lo, hi, code, steps = bracket_boundary(
        labels_of,
        dirs,
        s_max=s_max,
        n_scan=n_scan,
        n_scan_log=n_scan_log,
        tolerance=tolerance,
        max_iterations=max_iterations,
    )
    limits = {
        kind: np.array([limit_along(config.params, kind, d) for d in dirs]) for kind in LIMITS
    }
    failure = [
        "none up to s_max" if not np.isfinite(hi[d]) else Outcome(int(code[d])).label
        for d in range(dirs.shape[0])
    ]
    return BisectionResult(
        directions=dirs,
        largest=lo,
        first_failure=hi,
        failure=failure,
        limits=limits,
        config=config,
        tolerance=float(tolerance),
        iterations=steps,
    )


@dataclass(frozen=True)
class FractionResult:
    """Monte-Carlo estimate of the recoverable fraction of a box."""

    lows: NDArray[np.float64]
    highs: NDArray[np.float64]
    n: int
    seed: int
    converged: int
    fraction: float
    ci_low: float
    ci_high: float
    confidence: float
    counts: dict[str, int]
    samples: NDArray[np.float64]
    outcome: NDArray[np.int8]


def recoverable_fraction(
    config: RunConfig,
    *,
    lows: ArrayLike,
    highs: ArrayLike,
    n: int,
    seed: int,
    confidence: float = 0.95,
    **run_options: Any,
) -> FractionResult:
    """Fraction of uniformly sampled initial states that converge, with a CI.

    The interval is the exact (Clopper-Pearson) binomial interval from
    :func:`scipy.stats.binomtest`.  ``lows``/``highs`` are full states (6,); give equal
    bounds to fix a coordinate (phi is irrelevant and usually fixed at 0).

    Raises
    ------
    ParameterError
        For bad bounds, ``n`` outside [1, MAX_STATES] or a negative ``seed``.
    """
    from scipy.stats import binomtest

    lo, hi = np.asarray(lows, dtype=float), np.asarray(highs, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,) or np.any(hi < lo):
        raise ParameterError(
            f"`lows`/`highs` must be 6 numbers with highs >= lows, got {lo.tolist()}, {hi.tolist()}"
        )
    if int(n) < 1:
        raise ParameterError(f"`n` must be >= 1: {n}")
    _check_count("`n`", int(n))
    seed = check_seed(seed)
    rng = np.random.default_rng(seed)
    samples = lo + (hi - lo) * rng.random((int(n), 6))
    labels = evaluate(config, samples, **run_options)
    k = int(np.sum(labels == Outcome.CONVERGED))
    ci = binomtest(k, int(n)).proportion_ci(confidence_level=confidence, method="exact")
    counts = {o.label: int(np.sum(labels == o)) for o in Outcome}
    return FractionResult(
        lows=lo,
        highs=hi,
        n=int(n),
        seed=seed,
        converged=k,
        fraction=k / int(n),
        ci_low=float(ci.low),
        ci_high=float(ci.high),
        confidence=confidence,
        counts=counts,
        samples=samples,
        outcome=labels,
    )


def sensed_fraction(
    config: RunConfig,
    suite: Any,
    controller: Any,
    *,
    lows: ArrayLike,
    highs: ArrayLike,
    n: int,
    seed: int,
    robots: Sequence[Any] | None = None,
    confidence: float = 0.95,
    chunk: int = 1000,
    progress: bool = False,
    band: Any = None,
) -> tuple[FractionResult, dict[str, Any]]:
    """:func:`recoverable_fraction` through a sensor suite, in the sampled loop.

    The same samples as :func:`recoverable_fraction` (``seed``), each run in
    :func:`~equilibrist.sim.loop.simulate_loop` with ``controller`` (built for the suite
    on the nominal robot, e.g. :func:`~equilibrist.scenarios.loop_controller`) and the
    suite's measurement (:func:`~equilibrist.sensors.measurement`; the noise of chunk i
    from the seed (seed, i)), in chunks of ``chunk`` runs.  With noise the convergence
    ball is :data:`~equilibrist.scenarios.LOOSE_BALL` (noise never lets a run into the
    exact one), and every run is also judged ``held`` (:func:`~equilibrist.sim.held.held`
    with ``band``, a :class:`~equilibrist.sim.held.HeldBand`, its defaults when None, on
    records every ten control samples).

    Returns
    -------
    (FractionResult, dict)
        The converged fraction as :func:`recoverable_fraction` reports it, and ``held``:
        count, share, Wilson interval, the band, the convergence ball.

    Raises
    ------
    ParameterError
        As :func:`recoverable_fraction`.
    """
    from dataclasses import asdict

    from scipy.stats import binomtest

    from ..runner import ProgressBar
    from ..scenarios import LOOSE_BALL
    from ..sensors import measurement
    from ..sim.held import HeldBand, held, wilson
    from ..sim.loop import simulate_loop

    band = HeldBand() if band is None else band
    lo, hi = np.asarray(lows, dtype=float), np.asarray(highs, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,) or np.any(hi < lo):
        raise ParameterError(
            f"`lows`/`highs` must be 6 numbers with highs >= lows, got {lo.tolist()}, {hi.tolist()}"
        )
    if int(n) < 1:
        raise ParameterError(f"`n` must be >= 1: {n}")
    _check_count("`n`", int(n))
    seed = check_seed(seed)
    n = int(n)
    samples = lo + (hi - lo) * np.random.default_rng(seed).random((n, 6))
    sampling = config.sampling
    rate = float(sampling.rate)
    ball = LOOSE_BALL if suite.noisy else config.convergence
    save_every = 10 * max(1, round(1.0 / (rate * sampling.dt)))
    labels = np.empty(n, dtype=np.int8)
    ok = np.empty(n, dtype=bool)
    with ProgressBar(progress, "montecarlo", total=n) as bar:
        for i, start in enumerate(range(0, n, chunk)):
            stop = min(n, start + chunk)
            noise_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
            b = simulate_loop(
                config.params if robots is None else list(robots[start:stop]),
                samples[start:stop],
                controller,
                measurement=measurement(config.params, suite, rate=rate, seed=noise_seed),
                duration=config.duration,
                sampling=sampling,
                limits=config.limits,
                convergence=ball,
                save_every=save_every,
            )
            labels[start:stop] = b.outcome
            ok[start:stop] = held(b, band)["held"]
            bar.advance(stop - start)
    k = int(np.sum(labels == Outcome.CONVERGED))
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    res = FractionResult(
        lows=lo,
        highs=hi,
        n=n,
        seed=seed,
        converged=k,
        fraction=k / n,
        ci_low=float(ci.low),
        ci_high=float(ci.high),
        confidence=confidence,
        counts={o.label: int(np.sum(labels == o)) for o in Outcome},
        samples=samples,
        outcome=labels,
    )
    h = int(ok.sum())
    return res, {
        "count": h,
        "n": n,
        "share": h / n,
        "ci": list(wilson(h, n, confidence)),
        "band": asdict(band),
        "convergence": asdict(ball),
    }


def _unused() -> tuple[str, ...]:  # keep COORDINATES importable from here
    return COORDINATES
