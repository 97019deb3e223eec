"""The comparison experiment: the paper's controllers beside LQR, the saturation-aware
design and MPC, on the nonlinear saturated model, ideal and with a real camera.

For every controller and scenario :func:`compare` measures

* the largest recoverable |alpha0| and |beta0| from rest (scan and bisection along the
  two axes, :func:`~equilibrist.region.tasks.bracket_boundary`, on the compiled engine
  for linear laws and in :func:`~equilibrist.sim.loop.simulate_loop` otherwise),
  beside the null-controllable limit of the linear plant;
* the recoverable fraction of a box of initial states (Monte-Carlo, exact binomial CI);
* from a standard push (alpha0 = 1 mrad from rest): settling time, peak |u| and peak
  flywheel speed |phi'|.

It returns a :class:`Comparison` (``to_markdown()``, ``to_json()``); the command
``equilibrist compare`` (:mod:`equilibrist.cli.compare`) prints and writes it.

Scenarios (:data:`SCENARIOS`):

``ideal``
    exact state, control at ``rate`` (1 kHz) for the linear laws; MPC at ``mpc_rate``
    (200 Hz: a Python QP per sample is too slow for 1 kHz batches).
``bias``
    the camera's static errors only (a misaligned camera, section 6) as the engine's
    measurement ``errors``, 100 Hz, one sample of delay: the linear laws on the engine,
    MPC in the loop with :class:`~equilibrist.sim.measurement.IdealMeasurement` and the
    same errors.
``camera``
    the full camera model (:class:`~equilibrist.sim.measurement.CameraMeasurement`:
    misalignment, image noise, encoder noise) at 100 Hz with one sample of delay; the
    linear laws act on the estimate of a steady-state Kalman observer
    (alpha', beta' are not measured), MPC on its own Kalman filter
    (:func:`~equilibrist.registry.make_controller`).

With measurement errors the robot cannot settle exactly (a bias leaves a constant
flywheel speed, erratum E4; noise never stops); there a run counts as recovered when it
stays within :data:`LOOSE_BALL` for its hold time.

MPC and observer runs are Python loops: they run with a smaller budget (fewer scan
points, bisection steps and Monte-Carlo samples, a shorter horizon), stated in the
output.  Each finished row is kept in ``cache_dir`` (:class:`~equilibrist.rowcache.RowCache`),
so an interrupted comparison resumes.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError, check_seed
from .fileio import json_ready
from .params import RobotParams
from .registry import controller_names, design_gains, engine_law, get_controller, make_controller
from .sim.options import Convergence, Sampling

__all__ = [
    "CONTROLLERS",
    "LOOSE_BALL",
    "SCENARIOS",
    "Budget",
    "Comparison",
    "compare",
    "default_camera",
    "estimate",
]

#: Controllers compared by default, in table order (names of the registry).
CONTROLLERS: tuple[str, ...] = ("paper-slow", "paper-fast", "dlqr", "saturation-aware", "mpc")
#: Scenarios, see the module docstring.
SCENARIOS: tuple[str, ...] = ("ideal", "bias", "camera")
#: Convergence ball with measurement errors: |alpha|, |beta|, |alpha'|, |beta'| <= 0.02
#: (rad, rad/s; ten times the camera's alpha bias) and |phi'| <= 3 rad/s (a quarter of
#: the no-load speed 12.6 rad/s), held for 2 s.
LOOSE_BALL = Convergence(tol=0.02, tol_phi_dot=3.0, hold_time=2.0)

_CONVERGED = 1  # Outcome.CONVERGED

#: Standard push: alpha0 = 1 mrad from rest (inside every controller's ideal region).
PUSH_ALPHA = 1e-3
#: Box of the Monte-Carlo fraction (full state: alpha, beta, phi, alpha', beta', phi').
BOX_LOW = (-0.02, -0.2, 0.0, -0.02, -0.2, -1.0)
BOX_HIGH = (0.02, 0.2, 0.0, 0.02, 0.2, 1.0)
#: Integration step of every run, s.
DT = 1e-3
#: Bumped when a row's content changes meaning, so old cached rows are not reused.
_CACHE_VERSION = 3
#: Measurements per row (region, box fraction, push): the ticks of the progress bar.
_STEPS_PER_ROW = 3


def _whole_steps(duration: float) -> bool:
    """Whether ``duration`` > 0 is finite and a whole number of steps :data:`DT`."""
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        return False
    steps = duration / DT
    return round(steps) >= 1 and abs(steps - round(steps)) <= 1e-9 * steps


@dataclass(frozen=True)
class Budget:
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
        from .region import MAX_STATES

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
ENGINE_BUDGET = Budget()
LOOP_BUDGET = Budget(duration=30.0, n_scan=8, bisect_steps=5, n_box=40, n_scan_log=0)


def default_camera(params: RobotParams):
    """The camera of the ``bias``/``camera`` scenarios and its errors.

    Markers at the centre of mass and the flywheel (z1 = a, z2 = l), 3 m away, 400
    image units per metre, misaligned by delta2 = 1 mrad, delta3 = 0.5 mrad (alpha
    bias -1 mrad, beta bias 15 mrad); 2 % scale errors on alpha, beta, 1 % on phi';
    image noise 0.02 units (sigma_alpha = 0.16 mrad, sigma_beta = 1.4 mrad) and encoder
    noise 0.01 rad/s.

    Returns
    -------
    camera : CameraSetup
    errors : MeasurementErrors
    noise : dict
        ``noise_std`` and ``encoder_noise_std`` for :class:`CameraMeasurement`.
    """
    from .analysis.camera import CameraSetup, MeasurementErrors

    cam = CameraSetup(z1=params.a, z2=params.l, h=3.0, k=400.0, delta2=1e-3, delta3=5e-4)
    errors = MeasurementErrors(dp_alpha=0.02, dp_beta=0.02, dpbar_phi=0.01)
    return cam, errors, {"noise_std": 0.02, "encoder_noise_std": 0.01}


# ---------------------------------------------------------------------------- runners
@dataclass
class _Runner:
    """Outcome labels and a recorded push for one controller in one scenario."""

    params: RobotParams
    label: str
    sampling: Sampling
    budget: Budget
    convergence: Convergence = field(default_factory=Convergence)
    errors: Any = None  # MeasurementErrors of the engine path
    gains: NDArray[np.float64] | None = None  # linear law on the engine
    make_loop: Callable[[], tuple[Any, Any]] | None = None  # (controller, measurement)
    mpc_timing: dict[str, float] | None = None
    law: Any = None  # engine law with memory (gains: its starting gains)

    @property
    def engine(self) -> bool:
        return self.gains is not None

    def config(self):
        from .region import RunConfig

        return RunConfig(
            params=self.params,
            gains=tuple(float(g) for g in self.gains),
            duration=self.budget.duration,
            sampling=self.sampling,
            convergence=self.convergence,
            errors=self.errors,
            law=self.law,
        )

    def _loop(self, states: NDArray, *, save_every: int | None = None):
        from .sim.loop import simulate_loop

        controller, measurement = self.make_loop()
        b = simulate_loop(
            self.params,
            states,
            controller,
            measurement=measurement,
            duration=self.budget.duration,
            sampling=self.sampling,
            convergence=self.convergence,
            save_every=save_every,
        )
        if hasattr(controller, "timing"):
            t = controller.timing()
            if self.mpc_timing is None or t["n"] > self.mpc_timing["n"]:
                self.mpc_timing = t
        return b

    def labels(self, states: NDArray) -> NDArray[np.int8]:
        if self.engine:
            from .region import evaluate

            return evaluate(self.config(), states, progress=False)
        return self._loop(states).outcome.astype(np.int8)

    def push(self, state: NDArray):
        if self.engine:
            from .sim import simulate

            return simulate(self.params, state, save_every=10, **self.config().simulate_kwargs())
        return self._loop(state[None, :], save_every=10)


def _largest(runner: _Runner, limits: Sequence[float]) -> tuple[NDArray, NDArray, list[str]]:
    """Largest recoverable scale along alpha and beta: (lo, hi, failure outcomes).

    Scan and bisection (:func:`~equilibrist.region.tasks.bracket_boundary`); [lo, hi]
    brackets the boundary (hi = inf: no failure up to the scan range).
    """
    from .region.tasks import MAX_BISECTION_STEPS, bracket_boundary
    from .sim import Outcome

    dirs = np.zeros((2, 6))
    dirs[0, 0] = dirs[1, 1] = 1.0
    smax = 1.25 * np.asarray(limits, dtype=float)
    b = runner.budget
    lo, hi, code, _ = bracket_boundary(
        runner.labels,
        dirs,
        s_max=smax,
        n_scan=b.n_scan,
        n_scan_log=b.n_scan_log,
        tolerance=b.tolerance,
        max_iterations=MAX_BISECTION_STEPS if b.bisect_steps is None else b.bisect_steps,
    )
    fail = [
        "none up to s_max" if not np.isfinite(h) else Outcome(int(c)).name.lower()
        for h, c in zip(hi, code, strict=True)
    ]
    return lo, hi, fail


def _fraction(runner: _Runner, seed: int) -> dict[str, Any]:
    from scipy.stats import binomtest

    from .analysis.null_controllable import null_controllable_value
    from .region.theory import reduced

    rng = np.random.default_rng(seed)
    lo, hi = np.array(BOX_LOW), np.array(BOX_HIGH)
    samples = lo + (hi - lo) * rng.random((runner.budget.n_box, 6))
    lab = runner.labels(samples)
    k = int(np.sum(lab == _CONVERGED))
    n = int(samples.shape[0])
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    inside = np.abs(null_controllable_value(runner.params, reduced(samples))) < 1.0
    return {
        "n": n,
        "converged": k,
        "fraction": k / n,
        "ci95": [float(ci.low), float(ci.high)],
        "null_controllable_fraction": float(np.mean(inside)),
    }


def _push(runner: _Runner) -> dict[str, Any]:
    from .sim import Outcome

    x0 = np.zeros(6)
    x0[0] = PUSH_ALPHA
    b = runner.push(x0)
    tr = b.trajectory(0)
    code = int(b.outcome[0])
    return {
        "outcome": Outcome(code).name.lower(),
        "settling_time": float(b.t_event[0]) if code == _CONVERGED else math.nan,
        "peak_u": float(np.max(np.abs(tr["u"]))),
        "peak_phi_dot": float(np.max(np.abs(tr["phi_dot"]))),
    }


def _runner(
    name: str,
    scenario: str,
    params: RobotParams,
    *,
    rate: float,
    mpc_rate: float,
    engine_budget: Budget,
    loop_budget: Budget,
    seed: int,
) -> _Runner:
    linear = get_controller(name).linear
    if scenario == "ideal":
        r = rate if get_controller(name).engine else mpc_rate
        sampling = Sampling(dt=DT, rate=r)
        if get_controller(name).engine:
            gains, law = engine_law(name, params, rate=r)
            return _Runner(params, name, sampling, engine_budget, gains=gains, law=law)
        return _Runner(
            params,
            name,
            sampling,
            loop_budget,
            make_loop=lambda: (make_controller(name, params, rate=r), None),
        )
    from .sim.measurement import CameraMeasurement, IdealMeasurement

    cam, errors, noise = default_camera(params)
    r, delay = 100.0, 1
    sampling = Sampling(dt=DT, rate=r, delay=delay)
    if scenario == "bias":
        static = CameraMeasurement(params, cam, errors=errors).static_errors()
        errs = replace(
            static, dp_alpha=errors.dp_alpha, dp_beta=errors.dp_beta, dpbar_phi=errors.dpbar_phi
        )
        if linear:
            return _Runner(
                params,
                name,
                sampling,
                engine_budget,
                LOOSE_BALL,
                errors=errs,
                gains=design_gains(name, params, rate=r),
            )
        return _Runner(
            params,
            name,
            sampling,
            loop_budget,
            LOOSE_BALL,
            make_loop=lambda: (
                make_controller(name, params, rate=r, delay=delay),
                IdealMeasurement(errors=errs),
            ),
        )
    meas = CameraMeasurement(params, cam, errors=errors, seed=seed, **noise)
    std = (*meas.angle_noise_std(), noise["encoder_noise_std"])

    def make():
        m = CameraMeasurement(params, cam, errors=errors, seed=seed, **noise)
        c = make_controller(
            name, params, rate=r, delay=delay, outputs=m.outputs, measurement_std=std
        )
        return c, m

    return _Runner(params, name, sampling, loop_budget, LOOSE_BALL, make_loop=make)


def check_rate(name: str, rate: object, dt: float = DT) -> float:
    """``rate`` as a finite rate > 0 (Hz) with 1/(rate dt) a whole number."""
    ok = isinstance(rate, int | float) and not isinstance(rate, bool) and math.isfinite(rate)
    ok = ok and rate > 0
    if ok:
        ratio = 1.0 / (rate * dt)
        ok = round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio
    if not ok:
        raise ParameterError(
            f"`{name}` must be a finite rate > 0 with 1/(rate dt) a whole number (dt = "
            f"{dt:g} s, so rate in {{{1 / dt:g}, {1 / (2 * dt):g}, {1 / (4 * dt):g}, "
            f"{1 / (5 * dt):g}, ...}} Hz): {rate!r}",
            field=name,
            value=rate,
        )
    return float(rate)


def _names(kind: str, names: Sequence[str], allowed: Sequence[str]) -> list[str]:
    names = list(names)
    if not names:
        raise ParameterError(
            f"`{kind}` must name at least one of {', '.join(allowed)}", field=kind, value=names
        )
    for name in names:
        if name not in allowed:
            raise ParameterError(
                f"`{kind}` must be names from {', '.join(allowed)}: {name!r}", field=kind
            )
    return names


def _check_fast_laws(controllers: Sequence[str], scenarios: Sequence[str]) -> None:
    """Refuse an engine law with memory (it needs fast control) in the 100 Hz scenarios."""
    slow = [sc for sc in scenarios if sc != "ideal"]
    for name in controllers:
        if slow and get_controller(name, option="controllers").law is not None:
            raise ParameterError(
                f"`controllers` {name!r} needs fast control (it differences the measured "
                f"velocities every sample); the {' and '.join(slow)} scenario runs at 100 Hz: "
                "compare it in the ideal scenario alone (`--scenarios ideal`)",
                field="controllers",
                value=name,
            )


def estimate(
    controllers: Sequence[str],
    scenarios: Sequence[str],
    *,
    rate: float = 1000.0,
    mpc_rate: float = 200.0,
    engine_budget: Budget = ENGINE_BUDGET,
    loop_budget: Budget = LOOP_BUDGET,
):
    """What :func:`compare` will cost on this machine (:class:`equilibrist.budget.Estimate`).

    Per row: the scan (uniform and geometric points along two directions), the bisection
    steps (60 at most), the box samples and the push; on the engine in trajectory-steps,
    in the loop in control samples times the Python cost of a sample.
    """
    from .budget import ENGINE_STEPS_PER_CORE, LOOP_SECONDS_PER_SAMPLE, Estimate, _cores

    _check_fast_laws(controllers, scenarios)
    seconds, memory = 0.0, 0
    for scenario in scenarios:
        for name in controllers:
            linear = get_controller(name).linear
            engine = get_controller(name).engine and scenario != "camera"
            b = engine_budget if engine else loop_budget
            scan = b.n_scan + (b.n_scan if b.n_scan_log is None else b.n_scan_log)
            runs = 2 * scan + 2 * (60 if b.bisect_steps is None else b.bisect_steps)
            runs += b.n_box + 1
            if engine:
                seconds += runs * b.duration / DT / (ENGINE_STEPS_PER_CORE * _cores())
            else:
                r = (rate if engine else mpc_rate) if scenario == "ideal" else 100.0
                kind = "linear" if linear else "mpc"
                seconds += runs * b.duration * r * LOOP_SECONDS_PER_SAMPLE[kind]
            memory = max(memory, 200 * b.n_box)
    return Estimate(seconds=seconds, memory=memory)


# ---------------------------------------------------------------------------- result
def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _fmt(v: float | None, spec: str = ".4g") -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


@dataclass(frozen=True)
class Comparison:
    """Result of :func:`compare`.

    Attributes
    ----------
    rows
        One dict per (scenario, controller): controller, scenario, rate, delay, path
        ("engine"/"loop"), budget, alpha, beta with their brackets, failure outcomes,
        fraction (with CI), push, mpc_timing (MPC only) and seconds.
    limits
        Null-controllable limits ``{"alpha": ..., "beta": ...}`` of the linear plant.
    box, push_alpha, budgets, loose_ball, camera
        The inputs the rows depend on.
    """

    rows: list[dict[str, Any]]
    limits: dict[str, float]
    box: dict[str, list[float]]
    push_alpha: float
    budgets: dict[str, dict[str, Any]]
    loose_ball: dict[str, float]
    camera: dict[str, Any]
    robustness: dict[str, Any] | None = None

    def row(self, scenario: str, controller: str) -> dict[str, Any]:
        """The row of ``controller`` in ``scenario``."""
        for r in self.rows:
            if r["scenario"] == scenario and r["controller"] == controller:
                return r
        raise KeyError((scenario, controller))

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (non-finite numbers as None)."""
        return json_ready(asdict(self))

    def to_markdown(self) -> str:
        """The rows as a markdown table, with the budget notes."""
        lim = self.limits
        lines = [
            "| scenario | controller | rate (Hz), delay | path | \\|alpha0\\| (rad) | "
            "\\|beta0\\| (rad) | box fraction [95% CI] | settling (s) | peak \\|u\\| (V) | "
            "peak \\|phi'\\| (rad/s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in self.rows:
            f, p = r["fraction"], r["push"]
            settle = (
                _fmt(p["settling_time"], ".2f") if p["outcome"] == "converged" else p["outcome"]
            )
            lines.append(
                f"| {r['scenario']} | {r['controller']} | {r['rate']:g}, {r['delay']} | "
                f"{r['path']} | {r['alpha']:.4g} | {r['beta']:.4g} | {f['fraction']:.3f} "
                f"[{f['ci95'][0]:.3f}, {f['ci95'][1]:.3f}] (n={f['n']}) | {settle} | "
                f"{p['peak_u']:.3g} | {p['peak_phi_dot']:.3g} |"
            )
        nc = self.rows[0]["fraction"]["null_controllable_fraction"] if self.rows else math.nan
        eb, lb = self.budgets["engine"], self.budgets["loop"]
        lines += [
            "",
            f"Null-controllable limits (linear plant, |u| <= u0): |alpha0| < "
            f"{lim['alpha']:.5g} rad, |beta0| < {lim['beta']:.5g} rad; {nc:.3f} of the box "
            "(first seed) lies in the slab.",
            f"Box: {self.box['low']} .. {self.box['high']} (alpha, beta, phi, alpha', "
            f"beta', phi'); push: alpha0 = {self.push_alpha:g} rad from rest.",
            f"Budget, engine: {eb['duration']:g} s horizon, {eb['n_scan']} uniform + "
            f"{eb['n_scan'] if eb.get('n_scan_log') is None else eb['n_scan_log']} geometric "
            f"scan points + bisection to {eb['tolerance']:g} of the bracket, "
            f"{eb['n_box']} box samples.",
            f"Budget, loop (MPC, observers; Python, slow): {lb['duration']:g} s horizon, "
            f"{lb['n_scan']} scan points + {lb['bisect_steps']} bisection steps, "
            f"{lb['n_box']} box samples - coarser: alpha/beta resolved only to "
            f"1.25 limit / {lb['n_scan']} / 2^{lb['bisect_steps']}.",
            f"bias/camera: recovered = inside the loose ball {self.loose_ball} (a bias leaves "
            "a constant flywheel speed, E4).",
        ]
        if self.robustness is not None:
            lines += ["", *robustness_lines(self.robustness)]
        for r in self.rows:
            t = r.get("mpc_timing")
            if t and t.get("n"):
                lines.append(
                    f"MPC solve time ({r['scenario']}, {r['rate']:g} Hz): median "
                    f"{1e3 * t['median']:.3f} ms, p99 {1e3 * t['p99']:.3f} ms, max "
                    f"{1e3 * t['max']:.3f} ms over {t['n']} QPs."
                )
        return "\n".join(lines)


def robustness_lines(data: dict[str, Any]) -> list[str]:
    """The robustness section of the table: success among recoverable robots against p."""
    ps = [float(p) for p in data["sweep"]]
    mc = data["monte_carlo"]
    lines = [
        f"Robustness (robots drawn within +-p on {', '.join(data['parameters'])}; start "
        f"{mc['initial']}, {mc['duration']:g} s at {mc['sampling']['rate']} Hz; every "
        "controller designed on the nominal robot): converged share of the robots that are "
        "recoverable in principle [95% CI].",
        "",
        "| controller | " + " | ".join(f"p = {p:g}" for p in ps) + " | largest p at "
        f"{data['level']:g} |",
        "|---|" + "---|" * (len(ps) + 1),
    ]
    for r in data["rows"]:
        cells = [
            f"{pt['success_recoverable']:.3f} [{pt['ci_recoverable'][0]:.3f}, "
            f"{pt['ci_recoverable'][1]:.3f}]"
            if pt["success_recoverable"] is not None
            else "n/a"
            for pt in r["sweep"]
        ]
        lp = r["largest_p"]
        lines.append(f"| {r['controller']} | " + " | ".join(cells) + f" | {lp['passes_up_to']:g} |")
    n = data["rows"][0]["sweep"][0]["n"] if data["rows"] and data["rows"][0]["sweep"] else 0
    lines.append(f"({n} robots per p.)")
    return lines


# ---------------------------------------------------------------------------- experiment
def compare(
    params: RobotParams,
    *,
    controllers: Sequence[str] = CONTROLLERS,
    scenarios: Sequence[str] = ("ideal", "camera"),
    rate: float = 1000.0,
    mpc_rate: float = 200.0,
    engine_budget: Budget = ENGINE_BUDGET,
    loop_budget: Budget = LOOP_BUDGET,
    seed: int = 0,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    tolerances: Any = None,
    robust_n: int = 500,
) -> Comparison:
    """Measure every controller in every scenario (see the module docstring).

    Parameters
    ----------
    params
        The robot.
    controllers
        Names of the registry (:func:`~equilibrist.registry.controller_names`).
    scenarios
        Names from :data:`SCENARIOS`, at least one.
    rate
        Control rate of the linear laws in the ``ideal`` scenario, Hz (the others run
        at 100 Hz with one sample of delay); 1/(rate dt) must be a whole number.
    mpc_rate
        Control rate of runtime controllers (MPC) in the ``ideal`` scenario, Hz.
    engine_budget, loop_budget
        Simulation budgets on the compiled engine and in Python loops.
    seed
        Seed of the Monte-Carlo box samples and the camera noise, integer >= 0.
    cache_dir
        Folder keeping each finished row (:class:`~equilibrist.rowcache.RowCache`); a
        rerun skips the rows already there.  None: keep nothing.
    progress
        Show a progress bar (rich, stderr) with rate and ETA: one tick per
        measurement (region, box fraction, push) of each row.
    on_row
        Called with each row after it is measured and stored (not for kept rows).
    tolerances
        :class:`~equilibrist.tolerance.Tolerances`: also measure the success of the
        linear laws among ``controllers`` on robots drawn within +-p of ``params`` on the
        parameters they name (:func:`~equilibrist.robust.analysis.robust_analysis`, p on
        its default grid, alpha0 = 0.02 rad, 40 s at ``rate``); None: no robustness
        section.
    robust_n
        Robots per p of the robustness section.

    Returns
    -------
    Comparison

    Raises
    ------
    ParameterError
        For any bad input, before anything is simulated.
    OutputError
        If ``cache_dir`` cannot be written.
    """
    from .analysis.null_controllable import largest_along
    from .region.runner import ProgressBar
    from .rowcache import RowCache, fingerprint

    controllers = _names("controllers", controllers, controller_names())
    scenarios = _names("scenarios", scenarios, SCENARIOS)
    _check_fast_laws(controllers, scenarios)
    rate = check_rate("rate", rate)
    mpc_rate = check_rate("mpc_rate", mpc_rate)
    for name, b in (("engine_budget", engine_budget), ("loop_budget", loop_budget)):
        if not isinstance(b, Budget):
            raise ParameterError(f"`{name}` must be a Budget, got {type(b).__name__}", field=name)
    seed = check_seed(seed)
    if tolerances is not None:
        from .tolerance import Tolerances

        if not isinstance(tolerances, Tolerances) or not tolerances:
            raise ParameterError(
                "`tolerances` must be Tolerances naming at least one parameter",
                field="tolerances",
            )
        tolerances.check(params)
        if not isinstance(robust_n, int) or robust_n < 1:
            raise ParameterError(f"`robust_n` must be >= 1: {robust_n!r}", field="robust_n")
    cache = RowCache(cache_dir)
    limits = (largest_along(params, (1, 0, 0, 0, 0)), largest_along(params, (0, 1, 0, 0, 0)))
    inputs = {
        "cache_version": _CACHE_VERSION,
        "params": params.to_dict(),
        "rate": rate,
        "mpc_rate": mpc_rate,
        "engine_budget": asdict(engine_budget),
        "loop_budget": asdict(loop_budget),
        "seed": seed,
        "dt": DT,
        "loose_ball": asdict(LOOSE_BALL),
        "box": [list(BOX_LOW), list(BOX_HIGH)],
        "push_alpha": PUSH_ALPHA,
    }
    cells = [(sc, name) for sc in scenarios for name in controllers]
    rows: list[dict[str, Any]] = []
    with ProgressBar(progress, "compare", total=_STEPS_PER_ROW * len(cells), unit="meas") as bar:
        for scenario, name in cells:
            fp = fingerprint({**inputs, "scenario": scenario, "controller": name})
            key = f"{scenario}-{name}"
            kept = cache.load(key, fp)
            if kept is not None:
                rows.append(kept)
                bar.advance(_STEPS_PER_ROW)
                continue
            t0 = time.perf_counter()
            rn = _runner(
                name,
                scenario,
                params,
                rate=rate,
                mpc_rate=mpc_rate,
                engine_budget=engine_budget,
                loop_budget=loop_budget,
                seed=seed,
            )
            bar.describe(f"{scenario}: {name} (region)")
            lo, hi, failure = _largest(rn, limits)
            bar.advance(1)
            bar.describe(f"{scenario}: {name} (box)")
            frac = _fraction(rn, seed)
            bar.advance(1)
            bar.describe(f"{scenario}: {name} (push)")
            push = _push(rn)
            bar.advance(1)
            row = {
                "controller": name,
                "scenario": scenario,
                "rate": rn.sampling.rate,
                "delay": rn.sampling.delay,
                "path": "engine" if rn.engine else "loop",
                "budget": asdict(rn.budget),
                "alpha": float(lo[0]),
                "beta": float(lo[1]),
                "alpha_bracket": [float(lo[0]), _finite_or_none(hi[0])],
                "beta_bracket": [float(lo[1]), _finite_or_none(hi[1])],
                "failure": failure,
                "fraction": frac,
                "push": push,
                "mpc_timing": rn.mpc_timing,
                "seconds": time.perf_counter() - t0,
            }
            cache.store(key, fp, row)
            rows.append(row)
            if on_row is not None:
                on_row(row)
    robustness = None
    linear = [n for n in controllers if get_controller(n).engine]
    if tolerances is not None and linear:
        from pathlib import Path

        from .robust.analysis import MonteCarlo, robust_analysis

        res = robust_analysis(
            params,
            tolerances,
            controllers=linear,
            monte_carlo=MonteCarlo(n=robust_n, sampling=Sampling(dt=DT, rate=rate)),
            sweep_n=robust_n,
            n_margins=min(50, robust_n),
            out_dir=None if cache_dir is None else Path(cache_dir) / "robust",
            progress=progress,
        )
        robustness = res.to_json()
    cam, errors, noise = default_camera(params)
    return Comparison(
        rows=rows,
        limits={"alpha": limits[0], "beta": limits[1]},
        box={"low": list(BOX_LOW), "high": list(BOX_HIGH)},
        push_alpha=PUSH_ALPHA,
        budgets={"engine": asdict(engine_budget), "loop": asdict(loop_budget)},
        loose_ball=asdict(LOOSE_BALL),
        camera={"setup": asdict(cam), "errors": asdict(errors), **noise},
        robustness=robustness,
    )
