"""Regions of attraction of a controller on the nonlinear saturated model.

Three ways to look at the region, all returning plain result objects whose points keep
their outcome class (:class:`equilibrist.sim.Outcome`):

* :func:`region_slice` - a 2-D grid over any two state coordinates, others fixed;
* :func:`largest_recoverable` - scan then bisection along directions in state space;
* :func:`recoverable_fraction` - Monte-Carlo over a box, with a confidence interval.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..sim import Outcome
from .runner import RunConfig, evaluate
from .theory import COORDINATES, LIMITS, coordinate_index, limit_along

__all__ = [
    "BisectionResult",
    "FractionResult",
    "SliceResult",
    "largest_recoverable",
    "recoverable_fraction",
    "region_slice",
]

_CONVERGED = int(Outcome.CONVERGED)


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
        return float(np.mean(self.outcome == _CONVERGED))

    def counts(self) -> dict[str, int]:
        return {o.name.lower(): int(np.sum(self.outcome == o)) for o in Outcome}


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


def region_slice(
    config: RunConfig,
    *,
    x: tuple[str, float, float, int],
    y: tuple[str, float, float, int],
    base: ArrayLike | None = None,
    **run_options: Any,
) -> SliceResult:
    """Outcome of every point of a 2-D grid (``x``/``y`` = (name, lo, hi, n)).

    ``run_options`` go to :func:`~equilibrist.region.runner.evaluate` (``out_dir`` for
    resumable chunks, ``workers``/``scheduler`` for Dask, ``progress``).
    """
    (xn, x0, x1, nx), (yn, y0, y1, ny) = x, y
    ix, iy = coordinate_index(xn), coordinate_index(yn)
    if ix == iy:
        raise ParameterError(f"the two slice axes must differ, both are {xn!r}")
    for name, n in ((xn, nx), (yn, ny)):
        if int(n) < 2:
            raise ParameterError(f"grid size for {name!r} must be >= 2: {n}")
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
    direction d (bracketed within ``tolerance``); ``failure[d]`` the outcome at the
    first failing scale; ``limits[kind][d]`` the theoretical limits along d.
    """

    directions: NDArray[np.float64]
    largest: NDArray[np.float64]
    first_failure: NDArray[np.float64]
    failure: list[str]
    limits: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    config: RunConfig | None = None

    def table(self, labels: Sequence[str] | None = None) -> list[dict[str, Any]]:
        rows = []
        for d in range(len(self.largest)):
            row = {
                "direction": labels[d] if labels else self.directions[d].tolist(),
                "largest_recoverable": float(self.largest[d]),
                "first_failure": float(self.first_failure[d]),
                "failure_outcome": self.failure[d],
            }
            for k, v in self.limits.items():
                row[f"limit_{k}"] = float(v[d])
            rows.append(row)
        return rows


def largest_recoverable(
    config: RunConfig,
    directions: ArrayLike,
    *,
    s_max: ArrayLike,
    n_scan: int = 64,
    tolerance: float = 1e-3,
    **run_options: Any,
) -> BisectionResult:
    """Largest s such that every scale in [0, s] along each direction converges.

    A uniform scan of ``n_scan`` points in (0, s_max] finds the first failing scale
    (regions need not be star-shaped: islands beyond the first failure are ignored),
    then bisection between the last converged and the first failing scale narrows the
    bracket to ``tolerance`` (relative to s_max).  All directions run together in
    each batch.

    Parameters
    ----------
    directions
        Full-state directions, shape (D, 6) (normalisation is up to the caller).
    s_max
        Largest scale to try per direction, shape (D,) or scalar.
    """
    dirs = np.atleast_2d(np.asarray(directions, dtype=float))
    if dirs.shape[1] != 6:
        raise ParameterError(f"`directions` must have shape (D, 6), got {dirs.shape}")
    D = dirs.shape[0]
    smax = np.broadcast_to(np.asarray(s_max, dtype=float), (D,)).copy()
    if not np.all(smax > 0):
        raise ParameterError(f"`s_max` must be > 0: {smax.tolist()}")
    run_options = {**run_options, "out_dir": None}  # bisection is adaptive: no chunks
    grid = np.linspace(0.0, 1.0, n_scan + 1)[1:]
    scales = smax[:, None] * grid[None, :]
    labels = evaluate(config, (scales[..., None] * dirs[:, None, :]).reshape(-1, 6), **run_options)
    labels = labels.reshape(D, n_scan)
    lo = np.zeros(D)
    hi = np.full(D, np.inf)
    fail_label = np.full(D, _CONVERGED, dtype=np.int8)
    for d in range(D):
        bad = np.flatnonzero(labels[d] != _CONVERGED)
        if bad.size:
            j = bad[0]
            hi[d] = scales[d, j]
            lo[d] = scales[d, j - 1] if j > 0 else 0.0
            fail_label[d] = labels[d, j]
        else:
            lo[d] = smax[d]
    active = np.isfinite(hi)
    while np.any(active & (hi - lo > tolerance * smax)):
        idx = np.flatnonzero(active & (hi - lo > tolerance * smax))
        mid = 0.5 * (lo[idx] + hi[idx])
        out = evaluate(config, mid[:, None] * dirs[idx], **run_options)
        ok = out == _CONVERGED
        lo[idx[ok]] = mid[ok]
        hi[idx[~ok]] = mid[~ok]
        fail_label[idx[~ok]] = out[~ok]
    limits = {
        kind: np.array([limit_along(config.params, kind, d) for d in dirs]) for kind in LIMITS
    }
    failure = [
        "none up to s_max" if not np.isfinite(hi[d]) else Outcome(int(fail_label[d])).name.lower()
        for d in range(D)
    ]
    return BisectionResult(
        directions=dirs,
        largest=lo,
        first_failure=hi,
        failure=failure,
        limits=limits,
        config=config,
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
    """
    from scipy.stats import binomtest

    lo, hi = np.asarray(lows, dtype=float), np.asarray(highs, dtype=float)
    if lo.shape != (6,) or hi.shape != (6,) or np.any(hi < lo):
        raise ParameterError(
            f"`lows`/`highs` must be 6 numbers with highs >= lows, got {lo.tolist()}, {hi.tolist()}"
        )
    if int(n) < 1:
        raise ParameterError(f"`n` must be >= 1: {n}")
    rng = np.random.default_rng(seed)
    samples = lo + (hi - lo) * rng.random((int(n), 6))
    labels = evaluate(config, samples, **run_options)
    k = int(np.sum(labels == _CONVERGED))
    ci = binomtest(k, int(n)).proportion_ci(confidence_level=confidence, method="exact")
    counts = {o.name.lower(): int(np.sum(labels == o)) for o in Outcome}
    return FractionResult(
        lows=lo,
        highs=hi,
        n=int(n),
        seed=int(seed),
        converged=k,
        fraction=k / int(n),
        ci_low=float(ci.low),
        ci_high=float(ci.high),
        confidence=confidence,
        counts=counts,
        samples=samples,
        outcome=labels,
    )


def _unused() -> tuple[str, ...]:  # keep COORDINATES importable from here
    return COORDINATES
