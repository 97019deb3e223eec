"""Scenario design of the ``robust`` controller: five gains chosen on sampled robots.

The law is the paper's, u = clip(k . x, -u0, u0) (4.3), (4.5): the batched engine runs
it itself, so every registered use (simulate, region, compare, robust, the gym
environment, the python-control adapter) works unchanged.  What changes is how k is
chosen.  The nominal designs (LQR, the saturation-aware law) are optimal for the
robot in the file and fragile off it (docs/robustness.md): at +-20 % on the twelve
uncertain parameters a fifth of the robots' linearizations are unstable under the
nominal LQR gains.  Here k is chosen by *scenario optimization* on the nonlinear
saturated closed loop itself:

1. draw ``n_train`` robots from the nominal robot and its tolerances
   (:func:`~equilibrist.tolerance.sample_robots`); the same robots score every
   candidate (common random numbers, so differences between candidates are not
   sampling noise);
2. parametrize k = k_c * exp(theta) componentwise, theta in the box [-1.5, 1.5]^5
   (each gain within a factor 4.5 of the centre's; the signs are kept: they are the
   signs that stabilize (4.4)), with the centre k_c the nominal LQR gains
   (``center="lqr"``) or the linear robust gains (``center="linear"``: the gains
   minimizing the worst spectral abscissa of A_u + B_u k over the training robots,
   Nelder-Mead from LQR);
3. score a candidate by simulating every training robot from each design start
   (``starts``: tilts alpha0 from rest; ``edge_starts``: tilts near the robot's own
   limit; 1 kHz, ``duration`` s) on the engine and
   counting the runs that converge among those that start inside the robot's own
   null-controllable slab (:mod:`~equilibrist.analysis.null_controllable`);
4. constrain: every training robot's linear closed loop A_u + B_u k must be stable
   with decay rate at least ``decay`` (the scenario version of linear robust
   stability over the tolerance), and so must its loop sampled at ``sampled_rate``
   with ``sampled_delay`` samples of delay (the camera's 100 Hz and one frame); the
   nominal robot must recover from ``nominal_alpha0``; a candidate that breaks the
   linear constraint is rejected without being simulated;
5. maximize with :func:`scipy.optimize.differential_evolution` (derivative-free: the
   score is a count, piecewise constant in k), the whole population of a generation
   simulated in one engine call (``vectorized=True``).

Held-out robots (another seed) give the figures (:func:`equilibrist.robust.analysis.
robust_analysis`); the training score is optimistic by construction.

The defaults of :class:`DesignOptions` made the shipped gains
(:data:`equilibrist.design.robust.ROBUST_GAINS`).  Variants that measured worse on
held-out robots (docs/robustness.md): the linear robust centre (its loop is slow to
settle: 88 % at alpha0 = 0.02 rad), extra starts near each robot's own limit (the
optimizer then trades settling for reach: 84 %), and soft instead of hard linear
constraints (0.65 % of held-out robots linearly unstable).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.null_controllable import largest_along
from ..design.lqr import lqr_gains
from ..errors import DesignError, ParameterError, check_seed
from ..model.linear import voltage_state_space
from ..params import RobotParams
from ..sim import Sampling, simulate
from ..sim.core import params_matrix
from ..tolerance import Tolerances, sample_robots

__all__ = [
    "SAMPLED_OPTIONS",
    "DesignOptions",
    "RobustDesign",
    "design_robust",
    "sampled_radius",
    "spectral_abscissa",
]


@dataclass(frozen=True)
class DesignOptions:
    """Options of :func:`design_robust` (the defaults made the shipped gains).

    Attributes
    ----------
    n_train
        Training robots.
    seed
        Seed of the training robots (held-out robots must use another).
    starts
        Initial tilts alpha0 (rad, from rest) every training robot is scored from.
    edge_starts
        Further tilts as fractions of each robot's own null-controllable alpha limit
        (near the edge of the slab, where a law must put the full voltage on the
        robot's *own* unstable mode for long enough).
    duration
        Horizon of each run, s.
    rate, delay
        Control rate (Hz, RK4 step 1 ms) and delay (samples) of the scored runs.
    tolerance_scale
        The training robots are drawn from the tolerances times this factor (0.5: the
        +-10 % of the camera target for +-20 % tolerances).
    decay
        Required decay rate of every training robot's linear closed loop, 1/s:
        max Re eig(A_u + B_u k) <= -decay.
    nominal_alpha0
        The nominal robot must converge from this tilt (rad, from rest).
    bound
        theta in [-bound, bound]^5: each gain within a factor e^bound of LQR's.
    popsize, maxiter
        Of :func:`scipy.optimize.differential_evolution` (population popsize x 5).
    optimizer_seed
        Seed of the optimizer.
    center
        Centre of the search box: ``"linear"`` (the linear robust gains of stage 1) or
        ``"lqr"`` (the nominal LQR gains).
    sampled_rate, sampled_delay
        The linear constraint also holds for the loop sampled at this rate (Hz) with
        this many samples of delay (the section 6 camera: 100 Hz, one frame): spectral
        radius of the zero-order-hold, delayed closed loop at most exp(-decay / rate)
        for every training robot drawn from the tolerances times ``sampled_scale``
        (0.5: the +-10 % of the camera target for +-20 % tolerances; the same draws,
        scaled).  None: continuous only.
    """

    n_train: int = 400
    seed: int = 20260
    starts: tuple[float, ...] = (0.02, 0.01)
    edge_starts: tuple[float, ...] = ()
    duration: float = 40.0
    rate: float = 1000.0
    delay: int = 0
    tolerance_scale: float = 1.0
    decay: float = 0.02
    nominal_alpha0: float = 0.030
    bound: float = 1.5
    popsize: int = 6
    maxiter: int = 40
    optimizer_seed: int = 0
    center: str = "lqr"
    sampled_rate: float | None = None
    sampled_delay: int = 1
    sampled_scale: float = 0.5

    def __post_init__(self) -> None:
        for name, ok, allowed in (
            ("n_train", isinstance(self.n_train, int) and self.n_train >= 1, "an integer >= 1"),
            ("starts", all(0 < a < 0.5 for a in self.starts), "tilts in (0, 0.5) rad"),
            ("edge_starts", all(0 < f < 1 for f in self.edge_starts), "fractions in (0, 1)"),
            ("duration", math.isfinite(self.duration) and self.duration > 0, "> 0 (s)"),
            ("decay", math.isfinite(self.decay) and self.decay >= 0, ">= 0 (1/s)"),
            ("nominal_alpha0", 0 <= self.nominal_alpha0 < 0.5, "in [0, 0.5) rad"),
            ("bound", math.isfinite(self.bound) and self.bound > 0, "> 0"),
            ("sampled_scale", 0 < self.sampled_scale <= 1, "in (0, 1]"),
            ("tolerance_scale", 0 < self.tolerance_scale <= 1, "in (0, 1]"),
            ("delay", isinstance(self.delay, int) and self.delay >= 0, "an integer >= 0"),
            ("popsize", isinstance(self.popsize, int) and self.popsize >= 2, "an integer >= 2"),
            ("maxiter", isinstance(self.maxiter, int) and self.maxiter >= 1, "an integer >= 1"),
        ):
            if not ok:
                raise ParameterError(
                    f"`{name}` must be {allowed}: {getattr(self, name)!r}",
                    field=name,
                    value=getattr(self, name),
                )
        check_seed(self.seed)
        check_seed(self.optimizer_seed, "optimizer_seed")
        if self.center not in ("linear", "lqr"):
            raise ParameterError(
                f"`center` must be 'linear' or 'lqr': {self.center!r}", field="center"
            )
        if not (self.starts or self.edge_starts):
            raise ParameterError("`starts` and `edge_starts` must not both be empty")
        object.__setattr__(self, "starts", tuple(float(a) for a in self.starts))
        object.__setattr__(self, "edge_starts", tuple(float(f) for f in self.edge_starts))


#: Options of the shipped sampled design (the section 6 camera: 100 Hz, one frame of
#: delay): runs scored at 100 Hz with one sample of delay on robots within half the
#: tolerances (+-10 % for +-20 %), whose sampled loops must be stable as well.
SAMPLED_OPTIONS = DesignOptions(
    rate=100.0,
    delay=1,
    tolerance_scale=0.5,
    sampled_rate=100.0,
    sampled_delay=1,
    sampled_scale=0.5,
)


@dataclass(frozen=True)
class RobustDesign:
    """Result of :func:`design_robust`.

    Attributes
    ----------
    gains
        k1..k5 of (4.3).
    score
        Training score: the fraction of (robot, start) runs that converged among
        those starting inside the robot's slab, before penalties.
    linear_worst
        Largest max Re eig(A_u + B_u k) over the training robots, 1/s.
    history
        Best score after each generation.
    options
        The :class:`DesignOptions` used, as a dict.
    nominal, tolerances
        The design's robot (dict) and tolerances (``[tolerance]`` table).
    seconds
        Wall time of the optimization.
    """

    gains: NDArray[np.float64]
    score: float
    linear_worst: float
    history: list[float]
    options: dict[str, Any]
    nominal: dict[str, float]
    tolerances: dict[str, Any]
    seconds: float = 0.0
    evaluations: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["gains"] = [float(g) for g in self.gains]
        return d


def design_estimate(options: DesignOptions):
    """What :func:`design_robust` with ``options`` will cost at most
    (:class:`equilibrist.budget.Estimate`): every candidate of every generation (popsize
    x 5 of them, the first population included) simulated on every training robot from
    every start and on the nominal robot, for ``duration`` at the 1 ms step; the
    training robots and a generation's batch in memory."""
    from ..budget import Estimate, engine_estimate

    o = options
    starts = len(o.starts) + len(o.edge_starts)
    per_generation = o.popsize * 5 * (o.n_train * starts + 1)
    steps = round(o.duration / 1e-3)
    work = engine_estimate(per_generation * (o.maxiter + 1), steps)
    memory = o.n_train * 2048 * (2 if o.sampled_rate else 1) + per_generation * 640
    return Estimate(seconds=work.seconds, memory=memory)


def spectral_abscissa(
    gains: NDArray[np.float64], A: NDArray[np.float64], B: NDArray[np.float64]
) -> NDArray[np.float64]:
    """max Re eig(A_i + B_i k) for stacked plants A (N, 5, 5), B (N, 5) and gains (S, 5).

    Returns shape (S, N).
    """
    K = np.atleast_2d(gains)
    Acl = A[None, :, :, :] + B[None, :, :, None] * K[:, None, None, :]
    return np.linalg.eigvals(Acl).real.max(axis=-1)


def sampled_radius(
    gains: NDArray[np.float64],
    plants: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
    delay: int,
) -> NDArray[np.float64]:
    """Spectral radius of the sampled, delayed closed loops, shape (S, N).

    For x_{j+1} = A_d x_j + B_d u_j (zero-order hold) and u_j = k . x_{j - delay}, the
    state (x_j, u_{j-1}, ..., u_{j-delay}) obeys a (5 + delay)-square linear map; its
    spectral radius < 1 is stability of the sampled loop.
    """
    K = np.atleast_2d(gains)
    n = 5 + delay
    out = np.empty((K.shape[0], len(plants)))
    for i, (Ad, Bd) in enumerate(plants):
        M = np.zeros((K.shape[0], n, n))
        M[:, :5, :5] = Ad
        if delay == 0:
            M[:, :5, :5] += Bd[:, 0][None, :, None] * K[:, None, :]
        else:
            M[:, :5, 5 + delay - 1] = Bd[:, 0]  # the oldest command acts now
            M[:, 5, :5] = K  # the newest command enters the queue
            for d in range(1, delay):
                M[:, 5 + d, 5 + d - 1] = 1.0
        out[:, i] = np.abs(np.linalg.eigvals(M)).max(axis=1)
    return out


class _Scorer:
    """The objective of :func:`design_robust` (picklable state, vectorized call)."""

    def __init__(
        self,
        nominal: RobotParams,
        robots: Sequence[RobotParams],
        opts: DesignOptions,
        sampled_robots: Sequence[RobotParams] = (),
    ) -> None:
        self.opts = opts
        self.lqr = lqr_gains(nominal)
        self.base = self.lqr
        self.nominal = nominal
        n = len(robots)
        self.P = params_matrix(list(robots), n)
        plants = [voltage_state_space(r) for r in robots]
        self.A = np.array([a for a, _ in plants])
        self.B = np.array([b[:, 0] for _, b in plants])
        limits = np.array([largest_along(r, (1, 0, 0, 0, 0)) for r in robots])
        # one row per (start, robot); only runs starting inside the slab count
        tilts = [np.full(n, a) for a in opts.starts] + [f * limits for f in opts.edge_starts]
        alpha0 = np.concatenate(tilts)
        self.recoverable = alpha0 < np.tile(limits, len(tilts))
        self.x0 = np.zeros((alpha0.size, 6))
        self.x0[:, 0] = alpha0
        self.Prow = np.tile(self.P, (len(tilts), 1))
        self.sampling = Sampling(rate=opts.rate, delay=opts.delay)
        self.evaluations = 0
        self.sampled = None
        if opts.sampled_rate is not None:
            from ..design.lqr import discretize

            T = 1.0 / opts.sampled_rate
            self.sampled = [discretize(*voltage_state_space(r), T) for r in sampled_robots]

    def linear_base(self, restarts: int = 4) -> NDArray[np.float64]:
        """Stage 1: gains minimizing the worst training spectral abscissa.

        Nelder-Mead on log multipliers of the LQR gains (the worst case over the robots
        is not smooth in k; a simplex method needs no gradient), from the LQR gains and
        ``restarts - 1`` seeded perturbations of them; the best is the centre of the
        nonlinear search.
        """
        from scipy.optimize import minimize

        def worst(theta: NDArray[np.float64]) -> float:
            return float(spectral_abscissa(self.lqr * np.exp(theta), self.A, self.B).max())

        rng = np.random.default_rng(self.opts.optimizer_seed)
        best = (worst(np.zeros(5)), np.zeros(5))
        for r in range(restarts):
            th0 = np.zeros(5) if r == 0 else best[1] + rng.normal(0.0, 0.3, 5)
            res = minimize(
                worst,
                th0,
                method="Nelder-Mead",
                options={"maxiter": 2000, "xatol": 1e-4, "fatol": 1e-6},
            )
            if res.fun < best[0]:
                best = (float(res.fun), res.x)
        return self.lqr * np.exp(best[1])

    def gains(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.base * np.exp(theta)

    def parts(self, theta: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """Score, linear worst case and nominal recovery of candidates theta (S, 5).

        Only candidates that keep the linear constraint are simulated (the others score
        0 and fail the nominal check: they are rejected whatever they would do).
        """
        K = self.gains(np.atleast_2d(theta))
        S, m = K.shape[0], self.x0.shape[0]
        lin = spectral_abscissa(K, self.A, self.B)
        if self.sampled is not None:
            # a decay rate in continuous time, read off the sampled loop's radius
            rate = self.opts.sampled_rate
            radius = sampled_radius(K, self.sampled, self.opts.sampled_delay)
            lin = np.maximum(lin, rate * np.log(np.maximum(radius, 1e-300)))
        feasible = np.flatnonzero(lin.max(axis=1) <= -self.opts.decay)
        score = np.zeros(S)
        nominal_ok = np.zeros(S, dtype=bool)
        f = feasible.size
        if f:
            Kf = K[feasible]
            x0 = np.vstack([np.tile(self.x0, (f, 1)), np.zeros((f, 6))])
            x0[f * m :, 0] = self.opts.nominal_alpha0
            P = np.vstack([np.tile(self.Prow, (f, 1)), params_matrix(self.nominal, f)])
            G = np.vstack([np.repeat(Kf, m, axis=0), Kf])
            b = simulate(P, x0, gains=G, duration=self.opts.duration, sampling=self.sampling)
            ok = b.outcome[: f * m].reshape(f, m) == 1
            rec = self.recoverable
            score[feasible] = (ok & rec).sum(axis=1) / max(1, int(rec.sum()))
            nominal_ok[feasible] = b.outcome[f * m :] == 1
        self.evaluations += S
        return {
            "score": score,
            "linear_worst": lin.max(axis=1),
            "linear_violations": np.mean(lin > -self.opts.decay, axis=1),
            "nominal_ok": nominal_ok,
        }

    def __call__(self, theta_t: NDArray[np.float64]) -> NDArray[np.float64]:
        # differential_evolution(vectorized=True) passes (5, S)
        theta = np.asarray(theta_t).T
        p = self.parts(theta)
        # penalties dominate any score difference: constraints first, then the count,
        # then (tie-break among equal counts) a faster worst-case linear decay
        # the constraints are hard: a violating candidate scores worse than any that
        # keeps them (scores are in [0, 1]); among violators, fewer violations is better
        violated = (p["linear_violations"] > 0) | ~p["nominal_ok"]
        return (
            -p["score"]
            + violated * (2.0 + p["linear_violations"])
            + 1e-3 * np.clip(p["linear_worst"], -5.0, 5.0)
        )


def design_robust(
    nominal: RobotParams,
    tolerances: Tolerances,
    *,
    options: DesignOptions | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> RobustDesign:
    """Choose the gains k by scenario optimization over sampled robots (module docstring).

    Parameters
    ----------
    nominal
        The robot in the file.
    tolerances
        Its tolerances (:class:`~equilibrist.tolerance.Tolerances`), not empty.
    options
        :class:`DesignOptions` (default: those of the shipped gains).
    progress
        Called after each generation with (generation, best score).

    Returns
    -------
    RobustDesign

    Raises
    ------
    ParameterError
        For empty tolerances or bad options.
    """
    from scipy.optimize import differential_evolution

    opts = DesignOptions() if options is None else options
    if not isinstance(tolerances, Tolerances) or not tolerances:
        raise ParameterError(
            "`tolerances` must name at least one parameter: a robust design needs them",
            field="tolerances",
        )
    robots = sample_robots(
        nominal, tolerances.widened(opts.tolerance_scale), opts.n_train, seed=opts.seed
    )
    sampled = (
        sample_robots(nominal, tolerances.widened(opts.sampled_scale), opts.n_train, seed=opts.seed)
        if opts.sampled_rate is not None
        else []
    )
    scorer = _Scorer(nominal, robots, opts, sampled)
    if opts.center == "linear":
        scorer.base = scorer.linear_base()
    history: list[float] = []
    t0 = time.perf_counter()

    def callback(xk: NDArray[np.float64], convergence: float = 0.0) -> None:
        history.append(float(scorer.parts(xk)["score"][0]))
        if progress is not None:
            progress(len(history), history[-1])

    res = differential_evolution(
        scorer,
        [(-opts.bound, opts.bound)] * 5,
        popsize=opts.popsize,
        maxiter=opts.maxiter,
        vectorized=True,
        updating="deferred",
        seed=opts.optimizer_seed,
        x0=np.zeros(5),
        callback=callback,
        polish=False,
        tol=0.0,
    )
    best = scorer.parts(res.x)
    _refuse_failed(opts, best)
    return RobustDesign(
        gains=scorer.gains(res.x),
        score=float(best["score"][0]),
        linear_worst=float(best["linear_worst"][0]),
        history=history,
        options=asdict(opts),
        nominal=nominal.to_dict(),
        tolerances=tolerances.to_toml(),
        seconds=time.perf_counter() - t0,
        evaluations=scorer.evaluations,
        extra={"nominal_ok": bool(best["nominal_ok"][0])},
    )


def _refuse_failed(opts: DesignOptions, best: dict[str, NDArray[np.float64]]) -> None:
    """Refuse a design that fails its own constraints: the nominal robot not recovered,
    a training robot's linear loop decaying slower than ``decay``, or no training run
    converged (score 0)."""
    problems = []
    if not bool(best["nominal_ok"][0]):
        problems.append(
            f"the nominal robot from alpha0 = {opts.nominal_alpha0:g} rad does not converge"
        )
    share = float(best["linear_violations"][0])
    if share > 0:
        problems.append(
            f"{share:.1%} of the training robots' linear loops decay slower than "
            f"{opts.decay:g} 1/s (worst max Re eig {float(best['linear_worst'][0]):.3g} 1/s)"
        )
    score = float(best["score"][0])
    if score <= 0:
        problems.append("no training run converged (score 0)")
    if problems:
        raise DesignError(
            f"the robust design fails its own constraints after {opts.maxiter} generation(s) "
            f"on {opts.n_train} training robot(s): {'; '.join(problems)} (training score "
            f"{score:.4f}); nothing reported or stored: give more --maxiter or --n-train"
        )
