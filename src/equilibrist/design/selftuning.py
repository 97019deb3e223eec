"""The ``self-tuning`` law: certainty-equivalent LQR on a plant estimated from the motion.

Why
---
A fixed gain vector k of (4.3) cannot serve every robot within +-20 % of section 7
(docs/robustness.md): near the edge of a robot's null-controllable slab the law must
keep the full voltage on *that robot's* unstable mode, and the gains that do so for the
weak-motor robots settle the rocking of others too slowly.  Each robot's own LQR
(designed on its true parameters) recovers all of them - so the controller learns the
robot while it recovers it.

The estimate
------------
The linear voltage plant x' = A_u x + B_u u (3.1) + (4.2), x = (alpha, beta, alpha',
beta', phi'), has three unknown rows (the accelerations); in each only alpha, beta,
phi' and u enter,

    x'_r = theta_r . (alpha, beta, phi', u),        r = alpha', beta', phi',     (A1)

twelve numbers in all.  Every control period T the controller knows the measured state
m_j, m_{j+1} and the voltage u_j it applied in between (its own command after the
drive's rule (4.5)), so

    (m_{j+1, r} - m_{j, r}) / T = theta_r . ((m_j + m_{j+1}) / 2 on alpha, beta, phi'; u_j)  (A2)

holds up to O(T^2) and the nonlinearity of (1.6): one row of a linear regression for
each theta_r.  The prior of theta_r is Gaussian with the mean and covariance of (A1)'s
entries over robots drawn from the nominal robot and its tolerances (with a floor of
:data:`PRIOR_FLOOR` of each entry, so that the prior stays proper when few parameters
are uncertain), the data error independent with standard deviation sigma_r
(:data:`MODEL_ERROR`, plus the finite-difference noise of the velocity sensors when
their noise is given: sqrt(2) std / T); so the posterior mean is

    theta_r = (Lam_r + G / sigma_r^2)^-1 (Lam_r mu_r + b_r / sigma_r^2),        (A3)

G the sum of the regressors' outer products, b_r of the regressors times the
differenced velocities, Lam_r the prior precision.  Everything a real controller would
need is what it measures and what it commanded; nothing of the true robot.

Noise
-----
With sensor noise n_j (variances v, ``sensor_std``) the sums G and b pick up what the
noise adds on average, and the estimate takes it out (bias-compensated least squares,
Soderstrom 2007).  The voltage is known exactly (the law's own command), but with no
delay and an unsaturated command u_j = k . m_j it carries k . n_j, the noise of the
sample whose velocity is differenced with the opposite sign:

    E[u_j acc_r] gains -k_{2+r} v_{2+r} / T,     E[u_j mid_c] gains k_c v_c / 2,

and the midpoint regressors of alpha, beta, phi' carry v_c / 2 on G's diagonal (errors
in variables, whatever the delay).  The 1/T term dominates: without it the voltage
column is biased by 13 % (median, +-20 % robots, 1 s, gyro-class noise at 1 kHz) and
the law kept 62 % / 57 % of +-10 / +-20 % robots up; with it 0.8 % and 100 % / 98.5 %
(docs/sensors.md).  The kernel applies it per sample
(:func:`equilibrist.sim.kernel.selftuning.noise_compensation`).

The law
-------
V = k . m (4.3), saturated (4.5).  k starts as the ``robust`` gains (they stabilize the
linearizations of all the robots within the tolerances, :mod:`~equilibrist.design.robust`)
and at the scheduled times (:data:`UPDATE_TIMES`: 50 ms, then ever more rarely) becomes
the LQR gain of the estimated plant with the nominal robot's Bryson weights
(:func:`~equilibrist.design.lqr.bryson_weights`): the stabilizing Riccati solution from
the matrix sign function of the Hamiltonian (it needs no stabilizing start: an early
estimate may lie where the ``robust`` gains do not stabilize it), polished by Kleinman's
Newton iteration, whose positive definite Lyapunov solutions certify that the new gains
stabilize the estimated plant.  If that fails (or the estimate is singular) Kleinman's
iteration is tried from the ``robust`` gains, then from the gains in use; else the
gains stay as they are.  The estimator
and the gain update live in the compiled core (:mod:`equilibrist.sim.kernel.selftuning`); the
engine runs the law itself and the Python loop runs the same compiled step
(:class:`equilibrist.sim.selftuning.SelfTuningFeedback`).

References
----------
D. L. Kleinman, "On an iterative technique for Riccati equation computations", IEEE
Trans. Automatic Control 13 (1968) 114-115.  K. J. Astrom, B. Wittenmark, *Adaptive
Control*, 2nd ed., Addison-Wesley 1995, ch. 3 and 5 (certainty-equivalence
self-tuning regulators; recursive least squares with a prior).  T. Soderstrom,
"Errors-in-variables methods in system identification", Automatica 43 (2007) 939-958
(bias-compensated least squares).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DesignError, ParameterError
from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = [
    "MODEL_ERROR",
    "PRIOR_FLOOR",
    "PRIOR_ROBOTS",
    "PRIOR_SEED",
    "UPDATE_TIMES",
    "SelfTuningLaw",
    "cached_law",
    "plant_from_theta",
    "self_tuning_law",
    "theta_of",
]

#: Times (s from the start of the law) of the gain updates.
UPDATE_TIMES: tuple[float, ...] = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
#: Standard deviation of the data error of (A2), rad/s^2: the finite-difference and
#: linearization error of ideal sensors (docs/robustness.md gives the residuals).
MODEL_ERROR: float = 0.01
#: Robots drawn for the prior's mean and covariance, and their seed (not the seeds of
#: the ``robust`` design's training robots, 20260, or of the figures, 1).
PRIOR_ROBOTS: int = 4000
PRIOR_SEED: int = 20261
#: Floor of the prior standard deviation of every entry, relative to its nominal value.
PRIOR_FLOOR: float = 1e-3
#: Rows of the voltage plant that are estimated and the state columns that enter them.
_ROWS = (2, 3, 4)
_COLS = (0, 1, 4)


def theta_of(A: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
    """The twelve unknowns of (A1): for the rows alpha'', beta'', phi'' of A_u, B_u the
    entries (alpha, beta, phi', u), shape (3, 4)."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(5)
    return np.array([[A[r, 0], A[r, 1], A[r, 4], B[r]] for r in _ROWS])


def plant_from_theta(theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(A, B) of the voltage plant with the rows (A1) given by ``theta`` (3, 4)."""
    th = np.asarray(theta, dtype=float).reshape(3, 4)
    A = np.zeros((5, 5))
    A[0, 2] = A[1, 3] = 1.0
    B = np.zeros((5, 1))
    for j, r in enumerate(_ROWS):
        A[r, 0], A[r, 1], A[r, 4], B[r, 0] = th[j]
    return A, B


def _finite(x: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise ParameterError(
            f"`{name}` must be finite numbers of shape {shape}, got shape {a.shape}", field=name
        )
    return a


@dataclass(frozen=True)
class SelfTuningLaw:
    """Everything the ``self-tuning`` law needs (module docstring): made from the nominal
    robot and its tolerances by :func:`self_tuning_law`.

    Attributes
    ----------
    initial_gains
        k1..k5 until the first update (and whenever an update finds none).
    prior_mean
        mu_r of (A3), 3 rows of (alpha, beta, phi', u) coefficients.
    prior_covariance
        Its covariance, one 4x4 block per row.
    model_error
        sigma_r of (A3), one per row, rad/s^2.
    updates
        Times of the gain updates, s, ascending (at most 16).
    q, r
        The LQR weights: diagonal of Q and R.
    rate
        Control rate the law is made for, Hz (its period differences the velocities).
    u0
        The supply voltage it knows, V (the nominal robot's): the voltage it regresses on
        is its own command through the drive's rule with this limit.
    sensor_std
        Noise standard deviations of the five measured states (alpha, beta, alpha',
        beta', phi'), taken out of the estimate's sums (module docstring, "Noise"); 0
        for exact sensors.
    """

    initial_gains: tuple[float, ...]
    prior_mean: tuple[tuple[float, ...], ...]
    prior_covariance: tuple[tuple[tuple[float, ...], ...], ...]
    model_error: tuple[float, ...]
    updates: tuple[float, ...]
    q: tuple[float, ...]
    r: float
    rate: float
    u0: float
    sensor_std: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        k = _finite(self.initial_gains, (5,), "initial_gains")
        sd = _finite(self.sensor_std, (5,), "sensor_std")
        mu = _finite(self.prior_mean, (3, 4), "prior_mean")
        cov = _finite(self.prior_covariance, (3, 4, 4), "prior_covariance")
        sig = _finite(self.model_error, (3,), "model_error")
        q = _finite(self.q, (5,), "q")
        upd = np.asarray(self.updates, dtype=float)
        for name, ok, allowed in (
            ("prior_covariance", all(_positive_definite(c) for c in cov), "positive definite"),
            ("model_error", bool(np.all(sig > 0)), "> 0 (rad/s^2)"),
            ("q", bool(np.all(q > 0)), "> 0 (the diagonal of Q)"),
            ("r", math.isfinite(self.r) and self.r > 0, "> 0"),
            ("rate", math.isfinite(self.rate) and self.rate > 0, "> 0 (Hz)"),
            ("u0", math.isfinite(self.u0) and self.u0 > 0, "> 0 (V)"),
            ("sensor_std", bool(np.all(sd >= 0)), ">= 0 (five standard deviations)"),
            (
                "updates",
                upd.ndim == 1
                and 1 <= upd.size <= 16
                and bool(np.all(np.isfinite(upd)) and np.all(upd > 0))
                and bool(np.all(np.diff(upd) > 0)),
                "1 to 16 ascending times > 0 (s)",
            ),
        ):
            if not ok:
                raise ParameterError(
                    f"`{name}` must be {allowed}: {getattr(self, name)!r}", field=name
                )
        object.__setattr__(self, "initial_gains", tuple(float(v) for v in k))
        object.__setattr__(self, "prior_mean", tuple(tuple(float(v) for v in row) for row in mu))
        object.__setattr__(
            self,
            "prior_covariance",
            tuple(tuple(tuple(float(v) for v in row) for row in c) for c in cov),
        )
        object.__setattr__(self, "model_error", tuple(float(v) for v in sig))
        object.__setattr__(self, "updates", tuple(float(v) for v in upd))
        object.__setattr__(self, "q", tuple(float(v) for v in q))
        object.__setattr__(self, "r", float(self.r))
        object.__setattr__(self, "rate", float(self.rate))
        object.__setattr__(self, "u0", float(self.u0))
        object.__setattr__(self, "sensor_std", tuple(float(v) for v in sd))

    def update_samples(self) -> NDArray[np.int64]:
        """The sample indices of the updates at :attr:`rate` (distinct, ascending)."""
        s = np.maximum(1, np.round(np.asarray(self.updates) * self.rate)).astype(np.int64)
        if np.any(np.diff(s) <= 0):
            raise ParameterError(
                f"`updates` {self.updates!r} fall on the same sample at {self.rate:g} Hz",
                field="updates",
            )
        return s

    def with_sensor_noise(
        self, velocity_std: ArrayLike, angle_std: ArrayLike = (0.0, 0.0)
    ) -> SelfTuningLaw:
        """The law for sensors of these standard deviations (alpha', beta', phi'; alpha,
        beta): each row's data error grows by the finite-difference noise
        sqrt(2) std / T, and the estimate takes out what the noise adds to its sums on
        average (``sensor_std``; module docstring, "Noise")."""
        std = _finite(velocity_std, (3,), "velocity_std")
        ang = _finite(angle_std, (2,), "angle_std")
        if np.any(std < 0) or np.any(ang < 0):
            raise ParameterError(
                f"`velocity_std`, `angle_std` must be >= 0: {std.tolist()!r}, {ang.tolist()!r}"
            )
        sig = np.hypot(np.asarray(self.model_error), math.sqrt(2.0) * std * self.rate)
        return _replace(
            self,
            model_error=tuple(float(v) for v in sig),
            sensor_std=(*(float(v) for v in ang), *(float(v) for v in std)),
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def _replace(law: SelfTuningLaw, **changes: Any) -> SelfTuningLaw:
    from dataclasses import replace

    return replace(law, **changes)


def _positive_definite(c: NDArray[np.float64]) -> bool:
    if not np.allclose(c, c.T, rtol=1e-12, atol=0.0):
        return False
    try:
        np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return False
    return True


def prior_moments(
    nominal: RobotParams, tolerances: Any, *, n: int = PRIOR_ROBOTS, seed: int = PRIOR_SEED
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean (3, 4) and covariance blocks (3, 4, 4) of (A1)'s entries over ``n`` robots
    drawn from the tolerances, each block's diagonal raised by (:data:`PRIOR_FLOOR` x
    the nominal entry)^2."""
    from ..tolerance import sample_robots

    robots = sample_robots(nominal, tolerances, n, seed=seed)
    T = np.array([theta_of(*voltage_state_space(r)) for r in robots])
    mean = T.mean(axis=0)
    floor = (PRIOR_FLOOR * np.abs(theta_of(*voltage_state_space(nominal)))) ** 2
    cov = np.array([np.cov(T[:, j, :].T) + np.diag(floor[j]) for j in range(3)])
    return mean, cov


def self_tuning_law(
    nominal: RobotParams,
    tolerances: Any,
    *,
    rate: float,
    initial_gains: ArrayLike,
    updates: tuple[float, ...] = UPDATE_TIMES,
    model_error: float = MODEL_ERROR,
) -> SelfTuningLaw:
    """The self-tuning law for ``nominal`` and its ``tolerances`` at ``rate`` Hz.

    Parameters
    ----------
    nominal
        The robot in the file (its Bryson weights are the LQR weights).
    tolerances
        Its tolerances (:class:`~equilibrist.tolerance.Tolerances`, not empty): the
        prior of the estimate.
    rate
        Control rate, Hz.
    initial_gains
        The gains until the first update (the ``robust`` gains).
    updates, model_error
        :data:`UPDATE_TIMES`, :data:`MODEL_ERROR`.

    Raises
    ------
    DesignError
        For empty tolerances.

    Examples
    --------
    >>> from equilibrist.design.robust import default_tolerances, robust_gains
    >>> law = self_tuning_law(RobotParams(), default_tolerances(), rate=1000.0,
    ...                    initial_gains=robust_gains())
    >>> law.update_samples().tolist()
    [50, 100, 200, 500, 1000, 2000, 5000]
    """
    from ..design.lqr import bryson_weights

    if not tolerances:
        raise DesignError("the self-tuning law needs tolerances: its prior is drawn from them")
    mean, cov = prior_moments(nominal, tolerances)
    Q, R = bryson_weights(nominal)
    return SelfTuningLaw(
        initial_gains=tuple(np.asarray(initial_gains, dtype=float)),
        prior_mean=tuple(map(tuple, mean)),
        prior_covariance=tuple(tuple(map(tuple, c)) for c in cov),
        model_error=(float(model_error),) * 3,
        updates=tuple(updates),
        q=tuple(np.diag(Q)),
        r=float(R),
        rate=float(rate),
        u0=float(nominal.u0),
    )


@functools.lru_cache(maxsize=16)
def _law_for(
    params: RobotParams, rate: float, gains: tuple[float, ...], table: str
) -> SelfTuningLaw:
    from ..tolerance import Tolerances

    tol = Tolerances.from_mapping(json.loads(table))
    return self_tuning_law(params, tol, rate=rate, initial_gains=gains)


def cached_law(params: RobotParams, rate: float | None) -> SelfTuningLaw:
    """The registry's ``self-tuning`` law for ``params`` at ``rate`` Hz.

    Its starting gains are the ``robust`` gains and its prior the tolerances they were
    designed for (:func:`~equilibrist.design.robust.design_tolerances`: +-20 % on the
    twelve parameters for the section 7 robot, else those of the stored ``robust``
    design); made once per process.

    Raises
    ------
    DesignError
        For continuous control or a rate below ``SAMPLED_BELOW`` (500 Hz): the law
        differences the measured velocities every sample, and its continuous LQR is
        not the design for a slow, delayed loop (there ``robust`` and
        ``robust-integral`` serve); or if no ``robust`` design exists for the robot.
    """
    from .robust import SAMPLED_BELOW, design_tolerances, robust_gains

    if rate is None or not rate >= SAMPLED_BELOW:
        raise DesignError(
            f"`self-tuning` needs a control rate of at least {SAMPLED_BELOW:g} Hz (it "
            f"differences the measured velocities every sample), got {rate!r}; for slower "
            "control use `robust` or `robust-integral`"
        )
    k = tuple(float(v) for v in robust_gains(params, rate))
    table = json.dumps(design_tolerances(params).to_toml(), sort_keys=True)
    return _law_for(params, float(rate), k, table)
