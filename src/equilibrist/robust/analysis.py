"""Robust analysis: how controllers designed for the robot in the file fare on the robots
a user builds.

:func:`robust_analysis` draws robots from the nominal robot and its tolerances
(:func:`~equilibrist.tolerance.sample_robots`), gives each run an initial state (fixed,
or drawn from a box) and, optionally, its own constant and proportional sensor errors of
section 6 (:class:`~equilibrist.analysis.camera.MeasurementErrors`, drawn within a
spread), and simulates every run of every controller on the batched engine through the
chunked, resumable, optionally distributed runner
(:func:`~equilibrist.runner.evaluate` with per-row robots and errors,
:class:`~equilibrist.runner.RowInputs`).  Every controller is designed once, on
the *nominal* robot: that is the point.

Per controller it reports

* the success probability (converged runs / runs) with the exact Clopper-Pearson
  interval (:func:`scipy.stats.binomtest`), and the outcome classes;
* the share of runs that start inside their own robot's null-controllable slab
  (recoverable in principle by *some* admissible voltage, :func:`recoverable`; with a
  delay, after the motor's dead time) and the success among those, with its interval;
* which parameters' errors hurt most (:mod:`~equilibrist.robust.sensitivity`, on the
  failures of recoverable runs);
* the linear margins at the plant input for the nominal robot and their spread over
  the sampled robots (:mod:`~equilibrist.robust.margins`);
* success against a uniform tolerance +-p on the same parameters (``sweep``; the same
  uniform draws scaled by p, so the curve has common random numbers) and the largest p
  on that grid up to which the success among recoverable runs stays at ``level``.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.camera import MeasurementErrors
from ..analysis.null_controllable import unstable_voltage_mode
from ..errors import ParameterError, check_seed
from ..fileio import json_ready
from ..fmt import fmt
from ..names import ROBUST_CONTROLLERS, ROBUST_SWEEP
from ..params import PARAM_FIELDS, RobotParams
from ..region.theory import reduced
from ..registry import controller_names, engine_law, get_controller
from ..runner import MAX_STATES, ProgressBar, RowInputs, RunConfig, evaluate
from ..sim.options import Convergence, Limits, Sampling, plan_run
from ..sim.results import Outcome
from ..tolerance import Tolerances, deviations, sample_robots, uniform_tolerances
from .margins import input_margins
from .sensitivity import first_order_indices

__all__ = [
    "DEFAULT_CONTROLLERS",
    "DEFAULT_SWEEP",
    "MonteCarlo",
    "RobustResult",
    "check_robots",
    "clopper_pearson",
    "recoverable",
    "robust_analysis",
    "slab_position",
]

#: Controllers analysed by default.
DEFAULT_CONTROLLERS: tuple[str, ...] = ROBUST_CONTROLLERS
#: Uniform tolerances p of the default sweep.
DEFAULT_SWEEP: tuple[float, ...] = ROBUST_SWEEP
#: Quantiles reported for the spread of the margins.
_QUANTILES = (0.05, 0.5, 0.95)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval of k successes in n (:func:`scipy.stats.binomtest`)."""
    from scipy.stats import binomtest

    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="exact")
    return float(ci.low), float(ci.high)


@dataclass(frozen=True)
class MonteCarlo:
    """What is drawn and how each run is simulated.

    Attributes
    ----------
    n
        Robots (one run each per controller).
    seed
        Seed of the robots, the initial states and the sensor errors.
    initial
        The initial state of every run, (alpha, beta, phi, alpha', beta', phi')
        (default alpha0 = 0.02 rad from rest).
    box
        (low, high) full states: each run's initial state is drawn uniformly in the box
        instead (None: ``initial`` for all).
    errors
        Constant and proportional sensor errors of section 6 for every run (None:
        exact sensors).
    error_spread
        Half-widths: each run's errors are drawn uniformly in errors +- spread
        componentwise (None: ``errors`` for all).
    duration, sampling, convergence, limits
        The engine's options (:func:`~equilibrist.sim.simulate`).

    Raises
    ------
    ParameterError
        Naming the field, its value and what is allowed.
    """

    n: int = 2000
    seed: int = 1
    initial: tuple[float, ...] = (0.02, 0.0, 0.0, 0.0, 0.0, 0.0)
    box: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    errors: MeasurementErrors | None = None
    error_spread: MeasurementErrors | None = None
    duration: float = 40.0
    sampling: Sampling = field(default_factory=lambda: Sampling(rate=1000.0))
    convergence: Convergence = field(default_factory=Convergence)
    limits: Limits = field(default_factory=Limits)

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, int) or not 1 <= self.n <= MAX_STATES:
            raise ParameterError(
                f"`n` must be an integer in [1, {MAX_STATES:.0e}]: {self.n!r}", field="n"
            )
        check_seed(self.seed)
        x0 = np.asarray(self.initial, dtype=float)
        if x0.shape != (6,) or not np.all(np.isfinite(x0)) or abs(x0[0]) >= math.pi / 2:
            raise ParameterError(
                f"`initial` must be 6 finite numbers with |alpha| < pi/2: {self.initial!r}",
                field="initial",
            )
        object.__setattr__(self, "initial", tuple(x0.tolist()))
        if self.box is not None:
            lo, hi = (np.asarray(b, dtype=float) for b in self.box)
            if (
                lo.shape != (6,)
                or hi.shape != (6,)
                or np.any(hi < lo)
                or not np.all(np.isfinite(np.r_[lo, hi]))
            ):
                raise ParameterError(
                    f"`box` must be two full states low <= high: {self.box!r}", field="box"
                )
            if max(abs(lo[0]), abs(hi[0])) >= math.pi / 2:
                raise ParameterError(f"`box` must keep |alpha| < pi/2: {self.box!r}", field="box")
            object.__setattr__(self, "box", (tuple(lo.tolist()), tuple(hi.tolist())))
        for name in ("errors", "error_spread"):
            v = getattr(self, name)
            if v is not None and not isinstance(v, MeasurementErrors):
                raise ParameterError(
                    f"`{name}` must be MeasurementErrors or None, got {type(v).__name__}",
                    field=name,
                )
        if self.error_spread is not None:
            s = np.r_[self.error_spread.bias, self.error_spread.proportional]
            if np.any(s < 0):
                raise ParameterError(
                    f"`error_spread` must be half-widths >= 0: {self.error_spread!r}",
                    field="error_spread",
                )
        plan_run(self.duration, self.sampling, n_trajectories=self.n)

    def to_json(self) -> dict[str, Any]:
        return {
            "n": self.n,
            "seed": self.seed,
            "initial": list(self.initial),
            "box": None if self.box is None else [list(b) for b in self.box],
            "errors": None if self.errors is None else asdict(self.errors),
            "error_spread": None if self.error_spread is None else asdict(self.error_spread),
            "duration": self.duration,
            "sampling": self.sampling.to_dict(),
            "convergence": self.convergence.to_dict(),
            "limits": self.limits.to_dict(),
        }


def _draws(mc: MonteCarlo, n: int) -> tuple[NDArray, NDArray | None, NDArray | None]:
    """Initial states (n, 6) and per-run bias and proportional errors (n, 5) or None.

    Drawn from a generator of its own (seed + 1), so the robots (drawn from ``seed``)
    do not depend on whether a box or error spread is given.
    """
    rng = np.random.default_rng([mc.seed, 1])
    if mc.box is None:
        states = np.tile(np.asarray(mc.initial), (n, 1))
    else:
        lo, hi = (np.asarray(b) for b in mc.box)
        states = lo + (hi - lo) * rng.random((n, 6))
    if mc.errors is None and mc.error_spread is None:
        return states, None, None
    e = mc.errors or MeasurementErrors()
    bias = np.tile(e.bias, (n, 1))
    prop = np.tile(e.proportional, (n, 1))
    if mc.error_spread is not None:
        s = mc.error_spread
        bias = bias + s.bias * rng.uniform(-1, 1, (n, 5))
        prop = prop + s.proportional * rng.uniform(-1, 1, (n, 5))
    return states, bias, prop


def slab_position(
    robots: Sequence[RobotParams], states: NDArray, *, dead_time: float = 0.0
) -> NDArray[np.float64]:
    """Where each start lies in its robot's null-controllable slab: 0 at rest, 1 at the edge.

    |lam w . x| / u0 (:func:`~equilibrist.analysis.null_controllable.
    null_controllable_value`); with a delay the motor is off for the first ``dead_time``
    s (the engine's rule: u = 0 until the first delayed command), during which the
    unstable mode grows as e^{lam t}, so the value is multiplied by e^{lam dead_time} -
    exact for the linear plant.  Below 1: recoverable in principle.
    """
    out = np.empty(len(robots))
    for i, (r, x) in enumerate(zip(robots, reduced(states), strict=True)):
        lam, w = unstable_voltage_mode(r)
        out[i] = abs(lam * float(w @ x) / r.u0) * np.exp(lam * dead_time)
    return out


def recoverable(
    robots: Sequence[RobotParams], states: NDArray, *, dead_time: float = 0.0
) -> NDArray[np.bool_]:
    """Whether each start is recoverable in principle: :func:`slab_position` < 1."""
    return slab_position(robots, states, dead_time=dead_time) < 1.0


#: Bins of the slab position for the success near the edge.
EDGE_BINS: tuple[float, ...] = (0.0, 0.5, 0.8, 0.9, 0.95, 1.0)


def _by_edge(labels: NDArray, position: NDArray) -> list[dict[str, Any]]:
    out = []
    for lo, hi in itertools.pairwise(EDGE_BINS):
        sel = (position >= lo) & (position < hi)
        n = int(sel.sum())
        k = int(np.sum(labels[sel] == Outcome.CONVERGED))
        out.append({"range": [lo, hi], "n": n, "success": k / n if n else None})
    return out


def _quantiles(values: NDArray) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {f"q{int(100 * q):02d}": None for q in _QUANTILES}
    return {f"q{int(100 * q):02d}": float(np.quantile(v, q)) for q in _QUANTILES}


#: Bytes a robot of the sample holds while the analysis runs (its RobotParams, its
#: parameter row, initial state, sensor errors, deviations and labels), rounded up.
ROBOT_BYTES = 2048


def check_robots(
    n: int, n_sweep: int, sweep_n: int, *, spelling: Mapping[str, str] | None = None
) -> None:
    """Refuse an analysis whose robots would not fit in memory, before any is drawn:
    ``n`` of the Monte Carlo and ``n_sweep`` sweep points of ``sweep_n``, at
    :data:`ROBOT_BYTES` each.

    ``spelling`` maps the fields ``n`` and ``sweep_n`` to the names the caller's user
    gave them (a command line's ``--n``); the refusal names those.

    Raises
    ------
    ParameterError
        If they need more than half the available memory
        (:func:`equilibrist.budget.check_memory`).
    """
    from ..budget import check_memory

    say = dict(spelling or {})
    n_name, sweep_name = say.get("n", "n"), say.get("sweep_n", "sweep_n")
    n_robots = n + n_sweep * sweep_n
    if n_sweep:
        parts = f"{n:,} of `{n_name}` and {n_sweep} x {sweep_n:,} of `{sweep_name}`"
    else:
        parts = f"{n:,} of `{n_name}`"
    check_memory(
        n_robots * ROBOT_BYTES,
        what=f"{n_robots:,} robots ({parts}, {ROBOT_BYTES} bytes each)",
        field=n_name,
        value=n,
    )


#: Why the margins may be missing.
MARGINS_NEED_CONTROL = (
    "gain, phase and delay margins need python-control: pip install 'equilibrist[control]'"
)


#: What the margins of an engine law with memory are of.
MARGINS_OF_LAW = (
    "margins of the law once its estimate has converged: each robot's own LQR with the "
    "law's weights (the adaptation itself is not a linear loop)"
)


def _law_gains(law: Any, robot: RobotParams) -> NDArray[np.float64]:
    """The gains the self-tuning law converges to on ``robot``: its LQR with the law's weights."""
    from ..design.lqr import lqr

    return lqr(robot, Q=np.diag(law.q), R=law.r).gains


def _margins(nominal, robots, gains, n_margins, law=None, *, rate=None, delay=0) -> dict[str, Any]:
    """Margins of the nominal loop and their spread; the stable share needs only numpy.

    The loop is the one the runs use: continuous, or sampled at ``rate`` with zero-order
    hold and ``delay`` samples (:func:`~.margins.input_margins`).  With an engine law
    the gains are those it converges to on each robot (:data:`MARGINS_OF_LAW`)."""
    from .margins import closed_loop_growth

    sub = robots[:n_margins]

    def gains_of(r: RobotParams) -> NDArray[np.float64]:
        return np.asarray(gains, dtype=float) if law is None else _law_gains(law, r)

    ks = [gains_of(r) for r in sub]
    stable = np.zeros(len(sub), dtype=bool)
    for i, r in enumerate(sub):
        stable[i] = closed_loop_growth(r, ks[i], rate=rate, delay=delay) < 0
    loop = (
        "continuous"
        if rate is None
        else f"sampled at {rate:g} Hz, zero-order hold, delay {delay} sample(s)"
    )
    spread: dict[str, Any] = {
        "n": len(sub),
        "stable_fraction": float(stable.mean()) if len(sub) else None,
    }
    note = {} if law is None else {"of": MARGINS_OF_LAW}
    try:
        import control  # noqa: F401
    except ImportError:
        return {
            "nominal": None,
            "loop": loop,
            "spread": spread,
            "note": MARGINS_NEED_CONTROL,
            **note,
        }
    run = {"rate": rate, "delay": delay}
    nom = input_margins(nominal, gains_of(nominal), **run).to_json()
    ms = [input_margins(r, k, **run) for r, k in zip(sub, ks, strict=True)]
    for name in ("gain_low", "gain_high", "phase_margin", "delay_margin"):
        spread[name] = _quantiles(np.array([getattr(m, name) for m in ms], dtype=float))
    return {"nominal": nom, "loop": loop, "spread": spread, **note}


def _summary(labels: NDArray, rec: NDArray, confidence: float) -> dict[str, Any]:
    n, ok = labels.size, labels == Outcome.CONVERGED
    k, kr, nr = int(ok.sum()), int((ok & rec).sum()), int(rec.sum())
    return {
        "n": n,
        "converged": k,
        "success": k / n,
        "ci": list(clopper_pearson(k, n, confidence)),
        "n_recoverable": nr,
        "recoverable_share": nr / n,
        "converged_recoverable": kr,
        "success_recoverable": kr / nr if nr else math.nan,
        "ci_recoverable": list(clopper_pearson(kr, nr, confidence)),
        "counts": {o.label: int(np.sum(labels == o)) for o in Outcome},
    }


def _largest_p(points: list[dict[str, Any]], level: float) -> dict[str, Any]:
    """Largest grid p up to which success among recoverable runs stays >= level."""
    passed, failed = 0.0, None
    for pt in sorted(points, key=lambda q: q["p"]):
        s = pt["success_recoverable"]
        if s is None or not (s >= level):
            failed = pt["p"]
            break
        passed = pt["p"]
    return {"level": level, "passes_up_to": passed, "fails_at": failed}


@dataclass(frozen=True)
class RobustResult:
    """Result of :func:`robust_analysis`.

    Attributes
    ----------
    rows
        One dict per controller: controller, gains, success, ci, counts,
        recoverable share, success among recoverable and its ci, by_slab_position
        (success in bins of :func:`slab_position`, :data:`EDGE_BINS`), sensitivity,
        margins, sweep (one point per p) and largest_p.
    nominal, tolerances, monte_carlo, sweep, level, confidence
        The inputs.
    parameters
        Names of the toleranced parameters (the sensitivity inputs).
    samples
        Per run: the relative deviations of the toleranced parameters (n, d), the
        initial states (n, 6), recoverable (n,) and each controller's outcome codes.
    """

    rows: list[dict[str, Any]]
    nominal: dict[str, float]
    tolerances: dict[str, Any]
    monte_carlo: dict[str, Any]
    sweep: tuple[float, ...]
    level: float
    confidence: float
    parameters: tuple[str, ...]
    samples: dict[str, NDArray] = field(repr=False, default_factory=dict)

    def row(self, controller: str) -> dict[str, Any]:
        for r in self.rows:
            if r["controller"] == controller:
                return r
        raise KeyError(controller)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (non-finite numbers as None)."""
        d = {
            k: getattr(self, k)
            for k in (
                "rows",
                "nominal",
                "tolerances",
                "monte_carlo",
                "sweep",
                "level",
                "confidence",
                "parameters",
            )
        }
        return json_ready(d)

    def to_markdown(self) -> str:
        """The per-controller summary as a markdown table, with notes."""
        c = self.confidence
        lines = [
            f"| controller | success [{c:.0%} CI] | recoverable | success among recoverable "
            f"[{c:.0%} CI] | failures | worst parameters | gain margin (nominal) | "
            "phase margin (deg) | delay margin (ms) | stable linearizations | "
            f"largest p at {self.level:.3g} |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in self.rows:
            fails = (
                ", ".join(f"{k} {v}" for k, v in r["counts"].items() if v and k != "converged")
                or "none"
            )
            sens = r.get("sensitivity")
            worst = (
                ", ".join(f"{n} {s:.2f}" for n, s in sens["top"]) if sens and sens["top"] else "-"
            )
            m = r["margins"]["nominal"] or {"stable": None, "phase_margin": None}
            m.setdefault("delay_margin", None)
            high = "inf" if m.get("gain_high") is None else _f(m["gain_high"], ".3g")
            if m["stable"] is None:
                gm = "n/a (python-control)"
            else:
                gm = f"({_f(m['gain_low'], '.3g')}, {high})" if m["stable"] else "unstable"
            lp = r["largest_p"]
            lp_text = (
                f"{lp['passes_up_to']:.3g}"
                + ("" if lp["fails_at"] is None else f" (fails at {lp['fails_at']:.3g})")
                if lp
                else "-"
            )
            lines.append(
                f"| {r['controller']} | {r['success']:.4f} [{r['ci'][0]:.4f}, {r['ci'][1]:.4f}] | "
                f"{r['recoverable_share']:.4f} | {_f(r['success_recoverable'], '.4f')} "
                f"[{r['ci_recoverable'][0]:.4f}, {r['ci_recoverable'][1]:.4f}] | {fails} | "
                f"{worst} | {gm} | {_f(m['phase_margin'], '.3g')} | "
                f"{_f(None if m['delay_margin'] is None else 1e3 * m['delay_margin'], '.3g')} | "
                f"{_f(r['margins']['spread']['stable_fraction'], '.3f')} | {lp_text} |"
            )
        mc = self.monte_carlo
        lines += [
            "",
            f"{mc['n']} robots (seed {mc['seed']}) drawn with "
            f"{tolerance_text(self.tolerances)}; start "
            + (
                f"(alpha, beta, phi, alpha', beta', phi') = {fmt(mc['initial'])}"
                if mc["box"] is None
                else f"in the box {fmt(mc['box'][0])} .. {fmt(mc['box'][1])}"
            )
            + f"; {mc['duration']:g} s at "
            + (
                "continuous control"
                if not mc["sampling"]["rate"]
                else f"{mc['sampling']['rate']:g} Hz, delay {mc['sampling']['delay']} samples"
            )
            + f"; sensor errors: {_nonzero_text(mc['errors'])}, "
            f"spread of each robot's errors: {_nonzero_text(mc['error_spread'])}.",
            "recoverable: the start lies inside the robot's own null-controllable slab "
            "(linear plant, |u| <= u0). Worst parameters: first-order sensitivity indices of "
            "the failures of recoverable runs. Gain margin: the input gain interval that "
            "keeps the nominal loop stable. Largest p: uniform +-p on "
            f"{', '.join(self.parameters)}, grid {list(self.sweep)}.",
        ]
        return "\n".join(lines)

    def csv_rows(self) -> tuple[list[str], list[list[Any]]]:
        """One row per run: deviations, initial state, recoverable, outcome per controller."""
        s = self.samples
        names = [r["controller"] for r in self.rows]
        header = [
            "run",
            *(f"d_{p}" for p in self.parameters),
            "alpha0",
            "beta0",
            "phi0",
            "alpha_dot0",
            "beta_dot0",
            "phi_dot0",
            "slab_position",
            "recoverable",
            *names,
        ]
        label = {int(o): o.label for o in Outcome}
        rows = []
        for i in range(s["states"].shape[0]):
            rows.append(
                [
                    i,
                    *(f"{v:.6g}" for v in s["deviations"][i]),
                    *(f"{v:.6g}" for v in s["states"][i]),
                    f"{s['slab_position'][i]:.6g}",
                    int(s["recoverable"][i]),
                    *(label[int(s["outcome"][c][i])] for c in names),
                ]
            )
        return header, rows


def tolerance_text(tolerances: dict[str, Any]) -> str:
    """A tolerance table as words: ``+-20 % uniform on M, m; sigma 10 % normal on J``."""
    groups: dict[str, list[str]] = {}
    for name, v in tolerances.items():
        if not isinstance(v, dict):
            v = {"relative": v}
        dist = v.get("distribution", "uniform")
        kind = "+-" if dist == "uniform" else "sigma "
        size = f"{100 * v['relative']:g} %" if "relative" in v else f"{v['absolute']:g}"
        groups.setdefault(f"{kind}{size} {dist}", []).append(name)
    return "; ".join(f"{k} on {', '.join(names)}" for k, names in groups.items()) or "none"


def _nonzero_text(errors: dict[str, float] | None) -> str:
    """The non-zero entries of a sensor-error record, or ``none``."""
    if not errors or not any(errors.values()):
        return "none"
    return ", ".join(f"{k} = {fmt(v)}" for k, v in errors.items() if v)


def _f(v: float | None, spec: str) -> str:
    return (
        "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, spec)
    )


def robust_analysis(
    nominal: RobotParams,
    tolerances: Tolerances,
    *,
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    monte_carlo: MonteCarlo | None = None,
    sweep: Sequence[float] = DEFAULT_SWEEP,
    sweep_n: int = 1000,
    level: float = 0.99,
    confidence: float = 0.95,
    n_margins: int = 200,
    out_dir: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
) -> RobustResult:
    """Monte Carlo over robots x initial states x sensor errors (module docstring).

    Parameters
    ----------
    nominal, tolerances
        The robot in the file and its tolerances (not empty).
    controllers
        Registered linear laws (:func:`~equilibrist.registry.controller_names`), each
        designed on ``nominal``.
    monte_carlo
        The draws and the run options (:class:`MonteCarlo`).
    sweep
        Uniform tolerances p (each in (0, 1)) on the parameters of ``tolerances``; empty:
        no sweep.
    sweep_n
        Robots per sweep point.
    level
        Success level (among recoverable runs) of the largest surviving p.
    confidence
        Of the exact intervals.
    n_margins
        Robots whose linear margins give the spread (the first of the sample).
    out_dir
        Folder for the resumable chunks (:func:`~equilibrist.runner.evaluate`),
        one sub-folder per (controller, sample); None: keep nothing.
    workers, scheduler
        Dask: a local cluster of ``workers`` processes or a running scheduler.
    progress
        A progress bar (rich, stderr) over all runs.

    Returns
    -------
    RobustResult

    Raises
    ------
    ParameterError
        For any bad input, before anything is simulated.
    """
    mc = MonteCarlo() if monte_carlo is None else monte_carlo
    if not isinstance(mc, MonteCarlo):
        raise ParameterError(
            f"`monte_carlo` must be a MonteCarlo, got {type(mc).__name__}", field="monte_carlo"
        )
    if not isinstance(tolerances, Tolerances) or not tolerances:
        raise ParameterError(
            "`tolerances` must name at least one parameter (a [tolerance] table)",
            field="tolerances",
        )
    tolerances.check(nominal)
    names = list(controllers)
    if not names or len(set(names)) != len(names):
        raise ParameterError(
            f"`controllers` must be distinct registered names: {names!r}", field="controllers"
        )
    for name in names:
        if not get_controller(name, option="controllers").engine:
            raise ParameterError(
                f"`controllers` {name!r} runs in the Python loop; the robust analysis runs "
                f"the laws of the engine: {', '.join(controller_names(engine_only=True))}",
                field="controllers",
                value=name,
            )
    sweep = tuple(float(p) for p in sweep)
    for p in sweep:
        if not (math.isfinite(p) and 0 < p < 1):
            raise ParameterError(f"`sweep` values must be in (0, 1): {p!r}", field="sweep")
    for name, v, ok, allowed in (
        ("sweep_n", sweep_n, isinstance(sweep_n, int) and 1 <= sweep_n <= MAX_STATES, ">= 1"),
        ("level", level, 0 < level <= 1, "in (0, 1]"),
        ("confidence", confidence, 0 < confidence < 1, "in (0, 1)"),
        ("n_margins", n_margins, isinstance(n_margins, int) and n_margins >= 0, ">= 0"),
    ):
        if not ok:
            raise ParameterError(f"`{name}` must be {allowed}: {v!r}", field=name, value=v)
    for p in sweep:
        uniform_tolerances(p, tolerances.names).check(nominal)
    designs = {
        n: engine_law(n, nominal, rate=mc.sampling.rate, option="controllers") for n in names
    }
    gains = {n: d[0] for n, d in designs.items()}
    laws = {n: d[1] for n, d in designs.items()}

    check_robots(mc.n, len(sweep), sweep_n)
    if scheduler is not None:  # unreachable: refused before any progress is shown
        from ..runner import probe_scheduler

        probe_scheduler(scheduler)
    robots = sample_robots(nominal, tolerances, mc.n, seed=mc.seed)
    states, bias, prop = _draws(mc, mc.n)
    period = mc.sampling.period or 0.0
    dead = mc.sampling.delay * period
    position = slab_position(robots, states, dead_time=dead)
    rec = position < 1.0
    P = np.array([[getattr(r, f) for f in PARAM_FIELDS] for r in robots])
    rows_in = RowInputs(params=P, bias=bias, proportional=prop)
    sweep_sets = []
    for p in sweep:
        rs = sample_robots(nominal, uniform_tolerances(p, tolerances.names), sweep_n, seed=mc.seed)
        st, b, pr = _draws(mc, sweep_n)
        Ps = np.array([[getattr(r, f) for f in PARAM_FIELDS] for r in rs])
        sweep_sets.append(
            (
                p,
                RowInputs(params=Ps, bias=b, proportional=pr),
                st,
                recoverable(rs, st, dead_time=dead),
            )
        )

    total = len(names) * (mc.n + len(sweep) * sweep_n)
    opts = {
        "out_dir": None if out_dir is None else Path(out_dir),
        "workers": workers,
        "scheduler": scheduler,
        "progress": False,
    }
    dev = deviations(robots, nominal)[:, [PARAM_FIELDS.index(t) for t in tolerances.names]]
    result_rows: list[dict[str, Any]] = []
    outcomes: dict[str, NDArray] = {}
    with ProgressBar(progress, "robust", total=total) as bar:
        for name in names:
            cfg = RunConfig(
                params=nominal,
                gains=tuple(float(g) for g in gains[name]),
                duration=mc.duration,
                sampling=mc.sampling,
                limits=mc.limits,
                convergence=mc.convergence,
                errors=mc.errors,
                law=laws[name],
            )
            bar.describe(f"{name}: {mc.n} robots")
            labels = evaluate(cfg, states, rows=rows_in, **opts)
            bar.advance(mc.n)
            outcomes[name] = labels
            row: dict[str, Any] = {
                "controller": name,
                "gains": [float(g) for g in gains[name]],
                "self_tuning": laws[name] is not None,
                **_summary(labels, rec, confidence),
                "by_slab_position": _by_edge(labels, position),
            }
            fail = (labels != Outcome.CONVERGED)[rec].astype(float)
            if rec.sum() >= 20:
                sens = first_order_indices(dev[rec], fail, tolerances.names)
                js = sens.to_json()
                js["top"] = [(n_, s_) for n_, s_ in sens.ranking()[:3] if s_ > 0]
                row["sensitivity"] = js
            else:
                row["sensitivity"] = None
            row["margins"] = _margins(
                nominal,
                robots,
                gains[name],
                n_margins,
                laws[name],
                rate=mc.sampling.rate,
                delay=mc.sampling.delay,
            )
            points = []
            for p, rows_p, st, rec_p in sweep_sets:
                bar.describe(f"{name}: +-{p:.0%}")
                lab = evaluate(cfg, st, rows=rows_p, **opts)
                bar.advance(sweep_n)
                s = _summary(lab, rec_p, confidence)
                points.append(
                    {
                        "p": p,
                        **{
                            k: s[k]
                            for k in (
                                "n",
                                "success",
                                "ci",
                                "n_recoverable",
                                "success_recoverable",
                                "ci_recoverable",
                            )
                        },
                    }
                )
            row["sweep"] = points
            row["largest_p"] = _largest_p(points, level) if points else None
            result_rows.append(row)
    return RobustResult(
        rows=result_rows,
        nominal=nominal.to_dict(),
        tolerances=tolerances.to_toml(),
        monte_carlo=mc.to_json(),
        sweep=sweep,
        level=level,
        confidence=confidence,
        parameters=tolerances.names,
        samples={
            "deviations": dev,
            "states": states,
            "recoverable": rec,
            "slab_position": position,
            "outcome": outcomes,
        },
    )
