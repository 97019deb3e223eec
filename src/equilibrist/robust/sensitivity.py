"""Which parameters' errors hurt: first-order sensitivity indices from the Monte Carlo
sample itself.

For a failure indicator Y (1: the run did not converge) and independently drawn
parameter deviations X_j, the first-order Sobol index is

    S_j = Var(E[Y | X_j]) / Var(Y),

the share of the failure variance explained by X_j alone.  It is estimated here from the
*given* sample (Plischke, Borgonovo, Smith 2013, "Global sensitivity measures from given
data"): X_j is cut into ``bins`` equal-count bins and E[Y | X_j] is the failure rate of
each bin, so S_j is the correlation ratio eta^2 of Y on the binned X_j.  Under no
effect eta^2 has expectation (B - 1)/(n - 1) (B bins, n runs), which is subtracted.

Why not Saltelli's estimator (SALib)?  It needs its own sample of n (d + 2) runs with
d = 12 parameters, and the quantity of interest is a *rare binary* event: at a 1 %
failure rate its estimates are dominated by the handful of failures and often come out
negative.  The given-data estimator reuses the runs the success probability is computed
from (no extra simulation), and the per-bin failure rates it is made of are themselves
the readable answer: "with c2 in its lowest tenth the failure rate is 12 %".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError

__all__ = ["Sensitivity", "first_order_indices"]


@dataclass(frozen=True)
class Sensitivity:
    """First-order indices of a failure indicator (module docstring).

    Attributes
    ----------
    names
        The parameters, in column order.
    indices
        Bias-corrected first-order indices S_j in [0, 1], shape (d,).
    bin_rates
        Failure rate in each equal-count bin of each parameter, shape (d, bins).
    bin_edges
        The bins' edges in relative deviation, shape (d, bins + 1).
    failure_rate
        Mean of Y.
    n
        Runs used.
    """

    names: tuple[str, ...]
    indices: NDArray[np.float64]
    bin_rates: NDArray[np.float64]
    bin_edges: NDArray[np.float64]
    failure_rate: float
    n: int

    def ranking(self) -> list[tuple[str, float]]:
        """(name, index) from the most to the least influential."""
        order = np.argsort(-self.indices, kind="stable")
        return [(self.names[i], float(self.indices[i])) for i in order]

    def to_json(self) -> dict[str, Any]:
        return {
            "method": "first-order Sobol indices from given data (binned correlation ratio)",
            "n": self.n,
            "failure_rate": self.failure_rate,
            "indices": dict(zip(self.names, self.indices.tolist(), strict=True)),
            "ranking": [name for name, _ in self.ranking()],
            "bin_failure_rates": dict(zip(self.names, self.bin_rates.tolist(), strict=True)),
            "bin_edges": dict(zip(self.names, self.bin_edges.tolist(), strict=True)),
        }


def first_order_indices(
    X: ArrayLike, y: ArrayLike, names: tuple[str, ...] | list[str], *, bins: int = 10
) -> Sensitivity:
    """Bias-corrected first-order indices of ``y`` on each column of ``X``.

    Parameters
    ----------
    X
        Inputs, shape (n, d) (e.g. relative parameter deviations).
    y
        Output, shape (n,) (e.g. 1 for a failed run, 0 otherwise).
    names
        Names of the d columns.
    bins
        Equal-count bins per input, >= 2 and at most n / 2.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (20000, 2))
    >>> s = first_order_indices(X, (X[:, 0] > 0.6).astype(float), ["a", "b"])
    >>> round(float(s.indices[0]), 2), round(float(s.indices[1]), 3)
    (0.99, 0.0)
    """
    X = np.asarray(X, dtype=float)
    y = np.asarray(y, dtype=float)
    names = tuple(names)
    if X.ndim != 2 or y.shape != (X.shape[0],) or len(names) != X.shape[1]:
        raise ParameterError(
            f"`X` (n, d), `y` (n,) and d `names` must agree: {X.shape}, {y.shape}, {len(names)}"
        )
    n, d = X.shape
    if not (isinstance(bins, int) and 2 <= bins <= n // 2):
        raise ParameterError(f"`bins` must be an integer in [2, n/2 = {n // 2}]: {bins!r}")
    var = float(np.var(y))
    rates = np.empty((d, bins))
    edges = np.empty((d, bins + 1))
    S = np.zeros(d)
    null = (bins - 1) / (n - 1)
    for j in range(d):
        order = np.argsort(X[:, j], kind="stable")
        parts = np.array_split(order, bins)
        rates[j] = [y[p].mean() for p in parts]
        edges[j] = [X[parts[0][0], j], *(X[p[-1], j] for p in parts)]
        if var > 0:
            sizes = np.array([p.size for p in parts])
            eta2 = float(np.sum(sizes * (rates[j] - y.mean()) ** 2) / (n * var))
            S[j] = max(0.0, (eta2 - null) / (1.0 - null))
    return Sensitivity(
        names=names,
        indices=S,
        bin_rates=rates,
        bin_edges=edges,
        failure_rate=float(y.mean()),
        n=n,
    )
