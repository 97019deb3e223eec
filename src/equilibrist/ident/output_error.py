"""Output-error fit by multiple shooting: simulate the recorded voltage, match the sensors.

The recorded run is cut into K segments of L samples.  The unknowns are the relative
changes delta of the estimated parameters (p = p_prior (1 + delta)), the initial state
(alpha, beta, alpha', beta', phi') of every segment and, optionally, constant offsets of
the three sensors.  For given unknowns every segment is simulated on the compiled core
under the voltage the motor got (:func:`~.shooting.simulate_segments`), and the
residuals are the measured minus the simulated (alpha, beta, phi') at every sample,
whitened by the noise covariance (the camera's alpha and beta errors are correlated
through the inversion (6.3)-(6.4)):

    r = W (y_j - y_sim(t_j) - offset),      W^T W = Sigma^-1.

:func:`scipy.optimize.least_squares` (trust region, sparse LSMR steps) minimizes
sum r^2; the Jacobian is by forward differences, all of its columns from one batched
simulation (a segment's initial state moves that segment only, so one perturbed copy
of every segment per state component gives 5 K columns at once).  With white sensor
noise the residuals at the optimum are that noise, and the covariance of the
estimate is s^2 (J^T J)^-1 (s^2 = sum r^2 / (m - n), Gauss-Newton; the sensors' noise,
not process noise, is assumed - see docs/identification.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from ..params import PARAM_FIELDS
from .shooting import STATE_INDEX, simulate_segments

__all__ = ["ShootingFit", "ShootingProblem", "fit_shooting", "information", "whitening"]

#: Relative step of the finite differences in the parameters (RK4 with a fixed step is
#: smooth in them: the truncation error of the difference is ~ step, its rounding error
#: ~ 1e-16 / step, both far below the noise).
PARAM_STEP = 1e-6
#: Step of the finite differences in a segment's initial state, per unit of that
#: coordinate's spread over the run.
STATE_STEP = 1e-6
#: Whitened residual that stands in for a segment that fell or diverged under trial
#: parameters (the trust region then rejects the step).
_FAILED = 1e3


def whitening(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """W with W^T W = cov^-1 (the inverse Cholesky factor) for a (3, 3) noise covariance
    of the measured outputs; a tiny floor keeps a noise-free channel finite.

    Examples
    --------
    >>> W = whitening(np.diag([4.0, 1.0, 0.25]))
    >>> np.round(np.diag(W), 6).tolist()
    [0.5, 1.0, 2.0]
    """
    c = np.array(cov, dtype=float)
    d = np.sqrt(np.clip(np.diag(c), 0, np.inf))
    floor = 1e-12 * max(float(d.max()), 1e-12)
    c = c + np.diag(np.full(3, floor**2))
    return np.linalg.inv(np.linalg.cholesky(c))


@dataclass
class ShootingProblem:
    """The least-squares problem of the module docstring.

    Attributes
    ----------
    y
        Measured (alpha, beta, phi') per segment and sample, (K, L, 3).
    U
        Voltage over each sample period of each segment, (K, L - 1).
    prior
        The prior robot as a parameter row (15,).
    free
        Names of the estimated parameters.
    dt, every
        RK4 step (s) and steps per sample period.
    W
        Whitening matrix (3, 3): W^T W = Sigma^-1.
    x0
        Initial states (alpha, beta, alpha', beta', phi') of the segments, (K, 5): the
        start of the inner solve (kept up to date with the last solution).
    state_scale
        Typical size of each initial-state coordinate (5,), for the differences.
    offsets
        Whether constant sensor offsets are estimated.
    """

    y: NDArray[np.float64]
    U: NDArray[np.float64]
    prior: NDArray[np.float64]
    free: tuple[str, ...]
    dt: float
    every: int
    W: NDArray[np.float64]
    x0: NDArray[np.float64]
    state_scale: NDArray[np.float64]
    offsets: bool = True
    simulations: int = field(default=0, init=False)
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    @property
    def K(self) -> int:
        return self.y.shape[0]

    @property
    def L(self) -> int:
        return self.y.shape[1]

    @property
    def n_free(self) -> int:
        return len(self.free)

    @property
    def n_outer(self) -> int:
        """Unknowns of the outer problem: parameter deltas and offsets."""
        return self.n_free + (3 if self.offsets else 0)

    @property
    def n_unknowns(self) -> int:
        """All unknowns, the segments' initial states included (degrees of freedom)."""
        return self.n_outer + 5 * self.K

    @property
    def free_index(self) -> list[int]:
        return [PARAM_FIELDS.index(n) for n in self.free]

    @property
    def param_scale(self) -> NDArray[np.float64]:
        v = np.abs(self.prior[self.free_index])
        return np.where(v > 0, v, 1.0)

    def set_noise(self, cov: NDArray[np.float64]) -> None:
        """Whiten by the noise covariance ``cov`` (3, 3) from now on."""

        self.W = whitening(cov)
        self._cache = {}

    def params_row(self, delta: NDArray[np.float64]) -> NDArray[np.float64]:
        """The parameter row for the relative changes ``delta``."""
        row = self.prior.copy()
        row[self.free_index] += self.param_scale * delta
        return row

    def delta_of(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """``delta`` of parameter values (in the order of :attr:`free`)."""
        return (np.asarray(values, float) - self.prior[self.free_index]) / self.param_scale

    def split(self, z: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """(delta, offsets) of the outer unknowns ``z``."""
        nf = self.n_free
        return z[:nf], (z[nf:] if self.offsets else np.zeros(3))

    # ------------------------------------------------------------ simulation
    def _simulate(
        self, delta: NDArray, x0: NDArray, *, params: bool, states: bool
    ) -> tuple[NDArray, NDArray | None, NDArray | None]:
        """Outputs at (delta, x0) and their forward-difference derivatives.

        Returns (Y (K, L, 3), dY/d delta (nf, K, L, 3) or None, dY/d x0 (5, K, L, 3)
        or None), all from one batched simulation.
        """
        K, nf = self.K, self.n_free
        row0 = self.params_row(delta)
        rows = [row0]
        if params:
            for j in range(nf):
                d = delta.copy()
                d[j] += PARAM_STEP
                rows.append(self.params_row(d))
        n_state = 5 if states else 0
        rows += [row0] * n_state
        copies = len(rows)
        X = np.zeros((copies * K, 6))
        X[:, STATE_INDEX] = np.tile(x0, (copies, 1))
        h_state = STATE_STEP * self.state_scale
        first_state = copies - n_state
        for k in range(n_state):
            X[(first_state + k) * K : (first_state + k + 1) * K, STATE_INDEX[k]] += h_state[k]
        self.simulations += 1
        Y = simulate_segments(
            np.repeat(np.array(rows), K, axis=0),
            X,
            np.tile(self.U, (copies, 1)),
            dt=self.dt,
            every=self.every,
        ).reshape(copies, K, self.L, 3)
        base = Y[0]
        dP = (Y[1 : 1 + nf] - base) / PARAM_STEP if params else None
        dS = (Y[first_state:] - base) / h_state[:, None, None, None] if states else None
        return base, dP, dS

    def _whiten(self, e: NDArray[np.float64]) -> NDArray[np.float64]:
        out = e @ self.W.T
        return np.where(np.isfinite(out), out, _FAILED)

    def _state_jacobian(self, dS: NDArray) -> NDArray[np.float64]:
        """d r / d x0 per segment, (K, 3 L, 5), from dY/dx0 (5, K, L, 3)."""
        S = -(dS @ self.W.T)
        S = np.where(np.isfinite(S), S, 0.0)
        return S.reshape(5, self.K, 3 * self.L).transpose(1, 2, 0)

    # ------------------------------------------------------------ inner problem
    def solve_states(self, delta: NDArray, off: NDArray, *, iterations: int = 3):
        """Each segment's best initial state for fixed parameters and offsets.

        Gauss-Newton per segment (5 unknowns each, all segments in one batch) from the
        last solution; the outputs are nearly linear in the initial state over a
        segment, so two or three steps converge.  Returns (x0, whitened residuals).
        """
        x0 = self.x0.copy()
        scale = self.state_scale
        for _ in range(iterations):
            base, _, dS = self._simulate(delta, x0, params=False, states=True)
            r = self._whiten(self.y - base - off).reshape(self.K, 3 * self.L)
            S = self._state_jacobian(dS) * scale  # columns in units of the scale
            G = np.einsum("kmi,kmj->kij", S, S) + 1e-12 * np.eye(5)
            step = -np.linalg.solve(G, np.einsum("kmi,km->ki", S, r)[..., None])[..., 0]
            x0 = x0 + step * scale
            if np.max(np.abs(step)) < 1e-7:
                break
        base, _, _ = self._simulate(delta, x0, params=False, states=False)
        r = self._whiten(self.y - base - off)
        self.x0 = x0
        return x0, r

    def _solved(self, z: NDArray) -> tuple[NDArray, NDArray]:
        key = z.tobytes()
        if self._cache.get("key") != key:
            delta, off = self.split(z)
            x0, r = self.solve_states(delta, off)
            self._cache = {"key": key, "x0": x0, "r": r}
        return self._cache["x0"], self._cache["r"]

    # ------------------------------------------------------------ outer problem
    def residuals(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Whitened residuals (K L 3,) at the segments' best initial states."""
        return self._solved(z)[1].ravel()

    def jacobian(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """d residuals / d z with the initial states projected out (Kaufman's
        variable projection): (I - S S^+) dr/dz, shape (K L 3, n_outer).

        Its normal matrix is the Schur complement of the full problem's J^T J, so the
        covariance it gives is the parameters' marginal one.
        """
        x0, _ = self._solved(z)
        delta, _ = self.split(z)
        K, L, nf = self.K, self.L, self.n_free
        _, dP, dS = self._simulate(delta, x0, params=True, states=True)
        Jp = -(dP @ self.W.T)  # (nf, K, L, 3)
        Jp = np.where(np.isfinite(Jp), Jp, 0.0).reshape(nf, K, 3 * L).transpose(1, 2, 0)
        if self.offsets:
            Jo = np.broadcast_to(-np.tile(self.W, (L, 1)), (K, 3 * L, 3))
            Jz = np.concatenate([Jp, Jo], axis=2)
        else:
            Jz = Jp
        Q, _ = np.linalg.qr(self._state_jacobian(dS))  # (K, 3L, 5)
        Jz = Jz - Q @ (Q.transpose(0, 2, 1) @ Jz)
        return Jz.reshape(K * 3 * L, self.n_outer)


@dataclass(frozen=True)
class ShootingFit:
    """Result of :func:`fit_shooting`.

    Attributes
    ----------
    z
        The outer unknowns at the optimum (parameter deltas, offsets).
    values
        Estimated parameter values (order of ``problem.free``).
    covariance
        Covariance of ``values`` (n_free, n_free), s^2 (J^T J)^-1 with the initial
        states and offsets marginalised.
    s2
        Residual variance in whitened units (1 when the noise model is right).
    residuals
        Whitened residuals (K, L, 3).
    offsets
        Estimated sensor offsets of (alpha, beta, phi') (zeros when not estimated).
    x0
        The segments' initial states (K, 5).
    nfev, njev, simulations, status, message
        Counts and the verdict of :func:`scipy.optimize.least_squares`.
    """

    z: NDArray[np.float64]
    values: NDArray[np.float64]
    covariance: NDArray[np.float64]
    s2: float
    residuals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    x0: NDArray[np.float64]
    nfev: int
    njev: int
    simulations: int
    status: int
    message: str


def information(problem: ShootingProblem, z: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fisher information of the relative parameter changes delta at ``z`` (whitened
    units, initial states and offsets eliminated), shape (n_free, n_free)."""
    J = problem.jacobian(z)
    H = J.T @ J
    nf = problem.n_free
    A, B, C = H[:nf, :nf], H[:nf, nf:], H[nf:, nf:]
    return A - B @ np.linalg.solve(C, B.T) if C.size else A


def fit_shooting(
    problem: ShootingProblem, z0: NDArray[np.float64], *, max_nfev: int = 30
) -> ShootingFit:
    """Minimize the whitened output error from ``z0`` (see the module docstring)."""
    res = least_squares(
        problem.residuals,
        z0,
        jac=problem.jacobian,
        method="trf",
        tr_solver="exact",
        x_scale="jac",
        max_nfev=max_nfev,
        xtol=1e-10,
        ftol=1e-12,
        gtol=1e-10,
    )
    x0, r = problem._solved(res.x)
    J = problem.jacobian(res.x)
    m = r.size
    s2 = float(np.sum(r * r) / max(m - problem.n_unknowns, 1))
    cov_z = np.linalg.inv(J.T @ J) * s2
    nf = problem.n_free
    scale = problem.param_scale
    delta, off = problem.split(res.x)
    return ShootingFit(
        z=res.x,
        values=problem.prior[problem.free_index] + scale * delta,
        covariance=cov_z[:nf, :nf] * np.outer(scale, scale),
        s2=s2,
        residuals=r,
        offsets=np.array(off),
        x0=x0,
        nfev=int(res.nfev),
        njev=int(res.njev),
        simulations=problem.simulations,
        status=int(res.status),
        message=str(res.message),
    )
