"""What the project found, computed afresh for one robot: the story the demo tells.

* :func:`region_finding` - the region the paper claims (5.18) against the exact
  null-controllable limit of the plant with its motor, and each controller's measured
  basin: a bisection along alpha and beta and a slice of the (alpha0, beta0) plane.
* :func:`duel` - the paper's design against ours from a start where only ours
  recovers, on the nonlinear saturated model.
* :func:`transfer_finding` - the harmonic transfer (1.9)-(1.11) in closed loop, its
  beta increment against the paper's (1.11) and the nonlinear one.
* :func:`move_finding` - the farthest floor position the robot reaches and holds within
  12 V, and why no position but 0 can be kept.
* :func:`robustness_finding` - the designs on robots within +-20 % of the nominal one
  (:mod:`equilibrist.robust`): from a small push and from the duel's start.

Nothing here draws; :mod:`equilibrist.demo` turns these into the report.  Every number
is computed for the robot given, so for a robot other than section 7's nothing is
compared with the paper's printed values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import DesignError, ParameterError
from .params import RobotParams

__all__ = [
    "BASIN_CONTROLLERS",
    "OUTCOME_PHRASES",
    "Duel",
    "MoveFinding",
    "RegionFinding",
    "RobustnessFinding",
    "Run",
    "TransferFinding",
    "duel",
    "move_finding",
    "region_finding",
    "robustness_finding",
    "transfer_finding",
]

#: Controllers whose basins are measured: the paper's two designs, then ours.
BASIN_CONTROLLERS: tuple[str, ...] = ("paper-slow", "paper-fast", "dlqr", "saturation-aware")
#: The paper's designs among them.
PAPER_CONTROLLERS: tuple[str, ...] = ("paper-slow", "paper-fast")
#: Control rate of the region and duel runs, Hz (as in the README's tables).
RATE = 1000.0
#: Grid points per axis of each basin slice.
SLICE_POINTS = 61
#: Start of the duel as a share of the null-controllable limit along alpha.
DUEL_SHARE = 0.6
#: What each outcome means, for sentences.
OUTCOME_PHRASES: dict[str, str] = {
    "converged": "back at rest",
    "timeout": "still settling at the end of the run",
    "fallen": "fallen over",
    "floor": "board on the floor",
    "rolled_off": "board rolled off the cylinder",
    "lift": "a contact lifted",
    "slip": "a contact slipped",
    "diverged": "diverged",
}


@dataclass(frozen=True, eq=False)
class Run:
    """One closed-loop recording: times, states (n, 6), voltages, and how it ended."""

    name: str
    t: NDArray[np.float64]
    states: NDArray[np.float64]
    u: NDArray[np.float64]
    outcome: str
    t_event: float

    @property
    def peak_u(self) -> float:
        """Largest |u|, V."""
        return float(np.max(np.abs(self.u)))

    @property
    def ending(self) -> str:
        """``"board on the floor at t = 1.35 s"`` and the like."""
        return f"{OUTCOME_PHRASES.get(self.outcome, self.outcome)} at t = {self.t_event:.2f} s"


def _recording(name: str, batch) -> Run:
    tr = batch.trajectory(0)
    cols = ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")
    return Run(
        name=name,
        t=np.asarray(tr["t"], dtype=float),
        states=np.column_stack([tr[c] for c in cols]),
        u=np.asarray(tr["u"], dtype=float),
        outcome=batch.outcome_names[0],
        t_event=float(batch.t_event[0]),
    )


# ----------------------------------------------------------------------- the region
@dataclass(frozen=True, eq=False)
class RegionFinding:
    """The claimed region against the measured ones (:func:`region_finding`).

    Attributes
    ----------
    params
        The robot.
    limits
        ``{kind: (|alpha0|, |beta0|)}`` along each axis (others zero) for ``"paper"``
        ((5.18) with the coefficients as printed), ``"paper_exact"`` ((5.18) with exact
        coefficients) and ``"null_controllable"`` (the exact limit of the linear plant
        with the motor: no controller can do better).
    largest
        ``{controller: (|alpha0|, |beta0|)}``: the largest recoverable start along each
        axis on the nonlinear model (bisection to 1e-3 relative).
    slices
        ``{controller: SliceResult}`` of the (alpha0, beta0) plane; the paper's designs
        on a grid around their small basins, ours on a grid around the limit.
    horizons
        Horizon of each controller's runs, s (three linear settling times).
    missing
        ``{controller: why}`` for designs that do not exist for this robot.
    """

    params: RobotParams
    limits: dict[str, tuple[float, float]]
    largest: dict[str, tuple[float, float]]
    slices: dict[str, object]
    horizons: dict[str, float]
    missing: dict[str, str] = field(default_factory=dict)

    @property
    def paper_best(self) -> str | None:
        """The paper design that recovers furthest along alpha."""
        names = [n for n in PAPER_CONTROLLERS if n in self.largest]
        return max(names, key=lambda n: self.largest[n][0]) if names else None

    @property
    def ours_best(self) -> str | None:
        """Our design that recovers furthest along alpha (on a tie within the
        bisection's 1e-3, the one with the shorter horizon: it settles faster)."""
        names = [n for n in self.largest if n not in PAPER_CONTROLLERS]
        if not names:
            return None
        top = max(self.largest[n][0] for n in names)
        near = [n for n in names if self.largest[n][0] >= top * (1.0 - 1e-3)]
        return min(near, key=lambda n: self.horizons[n])


def _gains(name: str, params: RobotParams) -> NDArray[np.float64]:
    from .registry import design_gains

    return design_gains(name, params, rate=RATE)


def region_finding(params: RobotParams, *, points: int = SLICE_POINTS) -> RegionFinding:
    """Measure each controller of :data:`BASIN_CONTROLLERS` against the limits.

    Each controller runs at :data:`RATE` on the nonlinear model with the saturated law
    (4.5) over three of its linear settling times
    (:func:`~equilibrist.region.theory.default_horizon`); a start counts as recovered
    when it converges.  Designs that do not exist for the robot (paper-fast when (4.6)
    fails) are listed in ``missing``.
    """
    from .region.tasks import largest_recoverable, region_slice
    from .region.theory import axis_limits, default_horizon
    from .runner import RunConfig
    from .sim.options import Convergence, Sampling

    if isinstance(points, bool) or not isinstance(points, int) or points < 5:
        raise ParameterError(f"`points` must be an integer >= 5: {points!r}", field="points")
    conv = Convergence()
    axes = np.eye(6)[:2]
    limits = axis_limits(params)
    a_nc, b_nc = limits["null_controllable"]
    configs, horizons, missing = {}, {}, {}
    for name in BASIN_CONTROLLERS:
        try:
            k = _gains(name, params)
        except DesignError as err:
            missing[name] = str(err)
            continue
        h, _ = default_horizon(
            params, k, tol=conv.tol, tol_phi_dot=conv.tol_phi_dot, hold_time=conv.hold_time
        )
        horizons[name] = h
        configs[name] = RunConfig(
            params=params,
            gains=tuple(float(v) for v in k),
            duration=h,
            sampling=Sampling(rate=RATE),
        )
    largest = {}
    for name, cfg in configs.items():
        res = largest_recoverable(
            cfg, axes, s_max=np.array([1.25 * a_nc, 1.25 * b_nc]), tolerance=1e-3, progress=False
        )
        largest[name] = (float(res.largest[0]), float(res.largest[1]))
    paper = [largest[n] for n in PAPER_CONTROLLERS if n in largest]
    pa = 1.6 * max((a for a, _ in paper), default=0.1 * a_nc)
    pb = 1.6 * max((b for _, b in paper), default=0.1 * b_nc)
    slices = {}
    for name, cfg in configs.items():
        xa, xb = (pa, pb) if name in PAPER_CONTROLLERS else (1.3 * a_nc, 1.3 * b_nc)
        slices[name] = region_slice(
            cfg,
            x=("alpha", -xa, xa, points),
            y=("beta", -xb, xb, points),
            progress=False,
        )
    return RegionFinding(
        params=params,
        limits=limits,
        largest=largest,
        slices=slices,
        horizons=horizons,
        missing=missing,
    )


# ----------------------------------------------------------------------- the duel
@dataclass(frozen=True, eq=False)
class Duel:
    """The paper's design and ours from the same start (:func:`duel`)."""

    start: NDArray[np.float64]
    paper: Run
    ours: Run


def _round_start(value: float) -> float:
    """One significant digit, or two where one would move it by more than 10 %."""
    one = float(f"{value:.1g}")
    return one if abs(one - value) <= 0.1 * value else float(f"{value:.2g}")


def duel(params: RobotParams, region: RegionFinding) -> Duel | None:
    """The paper's best design and ours from alpha0 = :data:`DUEL_SHARE` of the limit.

    The start (others zero, rounded) lies beyond the paper design's largest recoverable
    alpha0 and inside ours; None when there is no such start for this robot (ours does
    not recover further, or a design is missing).
    """
    from .sim import Sampling, simulate

    paper, ours = region.paper_best, region.ours_best
    if paper is None or ours is None:
        return None
    a_ours = region.largest[ours][0]
    a_paper = region.largest[paper][0]
    a0 = _round_start(DUEL_SHARE * region.limits["null_controllable"][0])
    if not (a_paper * 1.2 < a0 < 0.95 * a_ours):
        return None
    x0 = np.array([a0, 0.0, 0.0, 0.0, 0.0, 0.0])
    runs = []
    for name in (paper, ours):
        batch = simulate(
            params,
            x0,
            gains=_gains(name, params),
            duration=region.horizons[name],
            sampling=Sampling(rate=RATE),
            save_every=10,
        )
        runs.append(_recording(name, batch))
    return Duel(start=x0, paper=runs[0], ours=runs[1])


# ----------------------------------------------------------------------- manoeuvres
#: The transfer of the issue's target: controller, rate (Hz) and delay (samples).
TRANSFER_LOOP = ("dlqr", 200.0, 1)
#: Default transfer: alpha0 (rad, capped at DUEL_SHARE of the limit) and omega (rad/s).
TRANSFER_DEFAULT = (0.02, 6.5)


@dataclass(frozen=True, eq=False)
class TransferFinding:
    """The transfer (1.9) in closed loop (:func:`transfer_finding`).

    Attributes
    ----------
    alpha0, omega
        The transfer from alpha0 to -alpha0 at frequency omega.
    controller, rate, delay
        The loop that tracked it.
    increment_closed_loop, increment_nonlinear, increment_1_11
        beta(pi/omega) - beta0 of the closed loop, of the exact solution of the full
        model (:func:`~equilibrist.analysis.stationary.beta_increment_nonlinear`) and of
        the paper's (1.11).
    peak_u_motion
        Largest |u| during the motion, V.
    omega_range
        The omega that fit 12 V with the margins of
        :func:`~equilibrist.manoeuvre.feasibility`, rad/s.
    run
        The recording.
    reference
        The transfer's reference (:class:`~equilibrist.manoeuvre.Manoeuvre`: its
        trajectory, feed-forward voltage and phases), drawn in ``transfer.png``.
    """

    alpha0: float
    omega: float
    controller: str
    rate: float
    delay: int
    increment_closed_loop: float
    increment_nonlinear: float
    increment_1_11: float
    peak_u_motion: float
    omega_range: tuple[float, float]
    run: Run
    reference: Any = None

    @property
    def error(self) -> float:
        """Relative difference of the closed-loop increment from the nonlinear one."""
        return abs(self.increment_closed_loop / self.increment_nonlinear - 1.0)


def _loop(params: RobotParams, reference):
    from . import manoeuvre as mv
    from .registry import design_gains
    from .sim import Sampling, StateFeedback

    name, rate, delay = TRANSFER_LOOP
    sampling = Sampling(rate=rate, delay=delay)
    k = design_gains(name, params, rate=rate)
    ctl = StateFeedback(k, reference=reference, lead=delay / rate)
    return mv.run(reference, ctl, sampling=sampling)


def transfer_finding(params: RobotParams, region: RegionFinding) -> TransferFinding | None:
    """The harmonic transfer (1.9) tracked by :data:`TRANSFER_LOOP`.

    alpha0 is :data:`TRANSFER_DEFAULT`'s 0.02 rad, or :data:`DUEL_SHARE` of the
    null-controllable alpha limit if that is smaller; omega 6.5 rad/s if it fits 12 V,
    else the middle of the range that fits; None if no omega fits.
    """
    from . import manoeuvre as mv
    from .analysis.stationary import beta_increment_nonlinear

    a0 = min(TRANSFER_DEFAULT[0], _round_start(DUEL_SHARE * region.limits["null_controllable"][0]))
    span = mv.transfer_omega_range(params, a0)
    if span is None:
        return None
    omega = TRANSFER_DEFAULT[1]
    if not span[0] <= omega <= span[1]:
        omega = round(0.5 * (span[0] + span[1]), 2)
    ref = mv.transfer_reference(params, alpha0=a0, omega=omega)
    res = _loop(params, ref)
    name, rate, delay = TRANSFER_LOOP
    return TransferFinding(
        alpha0=a0,
        omega=omega,
        controller=name,
        rate=rate,
        delay=delay,
        increment_closed_loop=float(res.figures["beta_increment"]),
        increment_nonlinear=float(beta_increment_nonlinear(params, a0, omega)),
        increment_1_11=float(ref.summary["beta_increment_1_11"]),
        peak_u_motion=float(res.figures["peak_u_motion"]),
        omega_range=(float(span[0]), float(span[1])),
        run=_recording(f"transfer {a0:g} -> {-a0:g} rad", res.batch),
        reference=ref,
    )


#: The move's hold (s) and acceleration pulses (s), as ``equilibrist manoeuvre move``.
MOVE_TIMING = (0.3, 0.55)


@dataclass(frozen=True, eq=False)
class MoveFinding:
    """How far the robot's floor position can be moved and held (:func:`move_finding`).

    Attributes
    ----------
    target
        The farthest floor position of O' that fits 12 V and the motor's speed with a
        :data:`MOVE_TIMING` hold, m.
    held
        The mean floor position over the hold in closed loop, m.
    hold, pulse
        The timing, s.
    recoverable
        The farthest position from which the robot can be brought back at all,
        2 R beta_nc (beta_nc the null-controllable limit), m.
    board
        The board's length, m: what the board alone would allow.
    longest_hold
        The longest the target can be held before the flywheel reaches 85 % of its
        no-load speed, s.
    run
        The recording.
    """

    target: float
    held: float
    hold: float
    pulse: float
    recoverable: float
    board: float
    longest_hold: float
    outcome: str
    run: Run


def move_finding(params: RobotParams, *, board_half_length: float = 0.5) -> MoveFinding | None:
    """The farthest move that fits (:func:`~equilibrist.manoeuvre.longest`), tracked by
    :data:`TRANSFER_LOOP`; None when not even 0.1 mm fits."""
    from . import manoeuvre as mv

    hold, pulse = MOVE_TIMING
    far = mv.largest_move(params)
    d = mv.longest(
        lambda v: mv.move_reference(params, to=v, hold=hold, pulse=pulse),
        1e-4,
        far,
        board_half_length=board_half_length,
    )
    if d is None:
        return None
    to = float(f"{d:.2g}")
    if to > d:  # rounded up past the feasible edge
        to = float(f"{d - 0.05 * d:.2g}")
    ref = mv.move_reference(params, to=to, hold=hold, pulse=pulse)
    res = _loop(params, ref)
    return MoveFinding(
        target=to,
        held=float(res.figures["held_position"]),
        hold=hold,
        pulse=pulse,
        recoverable=far,
        board=2.0 * board_half_length,
        longest_hold=float(ref.summary["longest_hold"]),
        outcome=str(res.figures["outcome"]),
        run=_recording(f"move to {to * 1e3:.3g} mm", res.batch),
    )


# ----------------------------------------------------------------------- robustness
#: Controllers of the robustness finding, where they exist for the robot.
ROBUST_CONTROLLERS: tuple[str, ...] = (
    "paper-slow",
    "paper-fast",
    "saturation-aware",
    "robust",
    "self-tuning",
)
#: Robots per Monte Carlo of the robustness finding (a few seconds each).
ROBUST_N = 300


@dataclass(frozen=True, eq=False)
class RobustnessFinding:
    """The designs, each made for the nominal robot, on robots within tolerance.

    Attributes
    ----------
    push, far
        :meth:`RobustResult.to_json() <equilibrist.robust.analysis.RobustResult.to_json>`
        from a small push (``push_alpha0``, inside every design's nominal basin; with the
        sweep of success against the tolerance p) and from the duel's start
        (``far_alpha0``; None where there is no duel).
    push_alpha0, far_alpha0
        The starts, rad, others zero.
    tolerance
        The tolerance: +-this share, uniform, on the twelve uncertain parameters.
    """

    push: dict
    far: dict | None
    push_alpha0: float
    far_alpha0: float | None
    tolerance: float

    def row(self, which: str, controller: str) -> dict | None:
        """The row of ``controller`` in ``push`` or ``far``."""
        data = self.push if which == "push" else self.far
        for r in (data or {}).get("rows", []):
            if r["controller"] == controller:
                return r
        return None


def robustness_finding(
    params: RobotParams, region: RegionFinding, duel: Duel | None, *, n: int = ROBUST_N
) -> RobustnessFinding:
    """Monte Carlo over robots within +-20 % (:func:`~equilibrist.design.robust.
    default_tolerances`) of the designs of :data:`ROBUST_CONTROLLERS` that exist for the
    robot, at 1 kHz over 40 s: from 80 % of the smallest measured basin (every design
    recovers the nominal robot from there) with the sweep over p, and from the duel's
    start."""
    from .design.robust import DEFAULT_TOLERANCE, default_tolerances
    from .registry import engine_law
    from .robust.analysis import MonteCarlo, robust_analysis

    names = []
    for name in ROBUST_CONTROLLERS:
        try:
            engine_law(name, params, rate=RATE)
        except DesignError:
            continue
        names.append(name)
    tol = default_tolerances()
    smallest = 0.8 * min(a for a, _ in region.largest.values())
    scale = 10.0 ** math.floor(math.log10(smallest))
    push_alpha0 = float(f"{math.floor(smallest / scale) * scale:.1g}")  # one digit, down
    push = robust_analysis(
        params,
        tol,
        controllers=names,
        monte_carlo=MonteCarlo(n=n, initial=(push_alpha0, 0.0, 0.0, 0.0, 0.0, 0.0)),
        sweep_n=n,
        n_margins=0,
    ).to_json()
    far = None
    far_alpha0 = None
    if duel is not None:
        far_alpha0 = float(duel.start[0])
        ours = [m for m in names if m not in PAPER_CONTROLLERS]
        far = robust_analysis(
            params,
            tol,
            controllers=ours,
            monte_carlo=MonteCarlo(n=n, initial=tuple(float(v) for v in duel.start)),
            sweep=(),
            n_margins=0,
        ).to_json()
    return RobustnessFinding(
        push=push, far=far, push_alpha0=push_alpha0, far_alpha0=far_alpha0,
        tolerance=DEFAULT_TOLERANCE,
    )  # fmt: skip
