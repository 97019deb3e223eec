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

Scenarios (:data:`SCENARIOS`; their sensors from :mod:`equilibrist.scenarios`, the camera
:func:`~equilibrist.scenarios.default_camera`):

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
stays within :data:`~equilibrist.scenarios.LOOSE_BALL` for its hold time.

``sensors:NAME``
    a :class:`~equilibrist.sensors.SensorSuite` (``compare(..., suite=...)``,
    ``equilibrist compare --sensors NAME``): the suite's measurement in the sampled loop
    at its camera's frame rate and latency (a whole-state suite at the scenario rates;
    the noise-free ``ideal`` suite on the engine, as the ``ideal`` scenario), the
    estimator the observer tuned for the nominal robot as in ``camera``; recovered =
    inside :data:`~equilibrist.scenarios.LOOSE_BALL` when the suite has noise.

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
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .effort import DT, ENGINE_EFFORT, LOOP_EFFORT, Effort
from .errors import ParameterError, check_seed
from .fileio import json_ready
from .names import COMPARE_CONTROLLERS, COMPARE_SCENARIOS
from .params import RobotParams
from .registry import controller_names, design_gains, engine_law, get_controller
from .scenarios import IDEAL, LOOSE_BALL, default_camera, loop_controller
from .sim.options import Convergence, Sampling
from .sim.results import Outcome

__all__ = [
    "CONTROLLERS",
    "SCENARIOS",
    "Comparison",
    "Effort",
    "compare",
    "estimate",
    "estimate_parts",
]

#: Controllers compared by default, in table order (names of the registry).
CONTROLLERS: tuple[str, ...] = COMPARE_CONTROLLERS
#: Scenarios, see the module docstring.
SCENARIOS: tuple[str, ...] = COMPARE_SCENARIOS
#: Standard push: alpha0 = 1 mrad from rest (inside every controller's ideal region).
PUSH_ALPHA = 1e-3
#: Box of the Monte-Carlo fraction (full state: alpha, beta, phi, alpha', beta', phi').
BOX_LOW = (-0.02, -0.2, 0.0, -0.02, -0.2, -1.0)
BOX_HIGH = (0.02, 0.2, 0.0, 0.02, 0.2, 1.0)
#: Bumped when a row's content changes meaning, so old cached rows are not reused.
_CACHE_VERSION = 4
#: Prefix of the scenario of a sensor suite (``sensors:NAME``).
SUITE_SCENARIO = "sensors:"
#: Measurements per row (region, box fraction, push): the ticks of the progress bar.
_STEPS_PER_ROW = 3


# ---------------------------------------------------------------------------- runners
@dataclass
class _Runner:
    """Outcome labels and a recorded push for one controller in one scenario."""

    params: RobotParams
    label: str
    sampling: Sampling
    budget: Effort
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
        from .runner import RunConfig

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
            from .runner import evaluate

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
        "none up to s_max" if not np.isfinite(h) else Outcome(int(c)).label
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
    k = int(np.sum(lab == Outcome.CONVERGED))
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
    out = {
        "outcome": Outcome(code).label,
        "settling_time": float(b.t_event[0]) if code == Outcome.CONVERGED else math.nan,
        "peak_u": float(np.max(np.abs(tr["u"]))),
        "peak_phi_dot": float(np.max(np.abs(tr["phi_dot"]))),
        "held": None,
        "voltage_rms": None,
    }
    if not runner.engine:
        # a noisy loop that balances is held, not a failure (sim/held.py's band)
        from .sim.held import held

        h = held(b)
        out["held"] = bool(h["held"][0])
        out["voltage_rms"] = float(h["voltage_rms"][0])
    return out


def _runner(
    name: str,
    scenario: str,
    params: RobotParams,
    *,
    rate: float,
    mpc_rate: float,
    engine_budget: Effort,
    loop_budget: Effort,
    seed: int,
    suite: Any = None,
) -> _Runner:
    spec = get_controller(name)
    if scenario.startswith(SUITE_SCENARIO):
        return _suite_runner(
            name,
            suite,
            params,
            rate=rate,
            mpc_rate=mpc_rate,
            budgets=(engine_budget, loop_budget),
            seed=seed,
        )
    if scenario == "ideal":
        r = rate if spec.engine else mpc_rate
        sampling = Sampling(dt=DT, rate=r)
        if spec.engine:
            gains, law = engine_law(name, params, rate=r)
            return _Runner(params, name, sampling, engine_budget, gains=gains, law=law)
        sensors, ball = IDEAL, Convergence()
    else:
        sensors, ball = default_camera(params), LOOSE_BALL
        sampling = Sampling(dt=DT, rate=sensors.rate, delay=sensors.delay)
        if scenario == "bias":
            sensors = sensors.biased(params)
            if spec.linear:
                return _Runner(
                    params,
                    name,
                    sampling,
                    engine_budget,
                    ball,
                    errors=sensors.engine_errors(),
                    gains=design_gains(name, params, rate=sampling.rate),
                )

    def make():
        # the nominal robot: the filter tuned for it (the robust filter, the default
        # elsewhere, trades this robot's quiet for the robots around it; docs/sensors.md)
        return (
            loop_controller(name, params, sensors, sampling, estimator="observer"),
            sensors.measurement(params, seed=seed),
        )

    return _Runner(params, name, sampling, loop_budget, ball, make_loop=make)


def _suite_runner(name, suite, params, *, rate, mpc_rate, budgets, seed) -> _Runner:
    """The runner of the ``sensors:NAME`` scenario (module docstring)."""
    from .sensors import measurement

    spec = get_controller(name)
    engine_budget, loop_budget = budgets
    if suite.camera is None:
        r = rate if spec.engine else mpc_rate
        sampling = Sampling(dt=DT, rate=r)
        if spec.engine and not suite.noisy:
            gains, law = engine_law(name, params, rate=r)
            return _Runner(params, name, sampling, engine_budget, gains=gains, law=law)
    else:
        sampling = Sampling(dt=DT, rate=suite.rate, delay=suite.delay)
    ball = LOOSE_BALL if suite.noisy else Convergence()

    def make():
        return (
            loop_controller(name, params, suite, sampling, estimator="observer"),
            measurement(params, suite, rate=sampling.rate, seed=seed),
        )

    return _Runner(params, name, sampling, loop_budget, ball, make_loop=make)


def _on_engine(name: str, scenario: str, suite: Any) -> bool:
    """Whether ``name`` runs on the engine in ``scenario``."""
    if not get_controller(name).engine:
        return False
    if scenario.startswith(SUITE_SCENARIO):
        return suite.camera is None and not suite.noisy
    return scenario != "camera"


def _with_suite(scenarios: Sequence[str], suite: Any) -> list[str]:
    """``scenarios`` and, for a suite, its scenario ``sensors:NAME`` last.

    Raises
    ------
    ParameterError
        For a ``suite`` that is not a :class:`~equilibrist.sensors.SensorSuite`.
    """
    if suite is None:
        return list(scenarios)
    from .sensors import SensorSuite

    if not isinstance(suite, SensorSuite):
        raise ParameterError(
            f"`suite` must be a SensorSuite or None, got {type(suite).__name__}", field="suite"
        )
    return [*scenarios, SUITE_SCENARIO + suite.name]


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


def _check_fast_laws(
    controllers: Sequence[str], scenarios: Sequence[str], suite: Any = None
) -> None:
    """Refuse an engine law with memory (it needs fast control) in the 100 Hz scenarios."""
    slow = [
        sc
        for sc in scenarios
        if sc != "ideal" and not (sc.startswith(SUITE_SCENARIO) and suite.camera is None)
    ]
    for name in controllers:
        if slow and get_controller(name, option="controllers").law is not None:
            raise ParameterError(
                f"`controllers` {name!r} needs fast control (it differences the measured "
                f"velocities every sample); the {' and '.join(slow)} scenario runs at 100 Hz: "
                "compare it in the ideal scenario alone (`--scenarios ideal`)",
                field="controllers",
                value=name,
            )


#: How :func:`compare` names the robust section's count in a refusal
#: (:func:`equilibrist.robust.analysis.check_robots`).
ROBUST_SPELLING = {"n": "robust_n", "sweep_n": "robust_n"}


def estimate_parts(
    controllers: Sequence[str],
    scenarios: Sequence[str],
    *,
    rate: float = 1000.0,
    mpc_rate: float = 200.0,
    engine_budget: Effort = ENGINE_EFFORT,
    loop_budget: Effort = LOOP_EFFORT,
    suite: Any = None,
):
    """What :func:`compare` will cost on this machine, per budget: ``{"engine": ...,
    "loop": ...}`` of :class:`equilibrist.budget.Estimate`, each the rows run under
    ``engine_budget`` or ``loop_budget`` (so that a refusal names the budget's option).

    Per row: the scan (uniform and geometric points along two directions), the bisection
    steps (60 at most), the box samples and the push; on the engine in trajectory-steps,
    in the loop in control samples times the Python cost of a sample.
    """
    from .budget import ENGINE_STEPS_PER_CORE, LOOP_SECONDS_PER_SAMPLE, Estimate, _cores

    scenarios = _with_suite(scenarios, suite)
    _check_fast_laws(controllers, scenarios, suite)
    seconds = {"engine": 0.0, "loop": 0.0}
    memory = {"engine": 0, "loop": 0}
    for scenario in scenarios:
        for name in controllers:
            linear = get_controller(name).linear
            engine = _on_engine(name, scenario, suite)
            side = "engine" if engine else "loop"
            b = engine_budget if engine else loop_budget
            scan = b.n_scan + (b.n_scan if b.n_scan_log is None else b.n_scan_log)
            runs = 2 * scan + 2 * (60 if b.bisect_steps is None else b.bisect_steps)
            runs += b.n_box + 1
            if engine:
                seconds[side] += runs * b.duration / DT / (ENGINE_STEPS_PER_CORE * _cores())
            else:
                r = (rate if engine else mpc_rate) if scenario == "ideal" else 100.0
                if scenario.startswith(SUITE_SCENARIO):
                    r = suite.rate or (rate if get_controller(name).engine else mpc_rate)
                kind = "linear" if linear else "mpc"
                seconds[side] += runs * b.duration * r * LOOP_SECONDS_PER_SAMPLE[kind]
            memory[side] = max(memory[side], 200 * b.n_box)
    return {k: Estimate(seconds=seconds[k], memory=memory[k]) for k in seconds}


def estimate(
    controllers: Sequence[str],
    scenarios: Sequence[str],
    *,
    rate: float = 1000.0,
    mpc_rate: float = 200.0,
    engine_budget: Effort = ENGINE_EFFORT,
    loop_budget: Effort = LOOP_EFFORT,
    suite: Any = None,
):
    """What :func:`compare` will cost on this machine (:class:`equilibrist.budget.Estimate`):
    the time of both budgets of :func:`estimate_parts` added, the memory of the larger
    (the rows run one after the other)."""
    from .budget import Estimate

    parts = estimate_parts(
        controllers,
        scenarios,
        rate=rate,
        mpc_rate=mpc_rate,
        engine_budget=engine_budget,
        loop_budget=loop_budget,
        suite=suite,
    )
    return Estimate(
        seconds=sum(p.seconds for p in parts.values()),
        memory=max(p.memory for p in parts.values()),
    )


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
    robustness
        The robustness section (``tolerances``), or None.
    sensors
        The suite of the ``sensors:NAME`` scenario as a ``[sensors]`` table, or None.
    """

    rows: list[dict[str, Any]]
    limits: dict[str, float]
    box: dict[str, list[float]]
    push_alpha: float
    budgets: dict[str, dict[str, Any]]
    loose_ball: dict[str, float]
    camera: dict[str, Any]
    robustness: dict[str, Any] | None = None
    sensors: dict[str, Any] | None = None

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
            if p["outcome"] != "converged" and p.get("held"):
                settle += f" (held, {p['voltage_rms']:.2g} V RMS)"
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
            "bias/camera: recovered = inside the loose ball |angles|, |rates| <= "
            f"{self.loose_ball['tol']:g}, |phi'| <= {self.loose_ball['tol_phi_dot']:g} rad/s "
            f"for {self.loose_ball['hold_time']:g} s (a bias leaves a constant flywheel "
            "speed, E4).",
        ]
        if self.sensors is not None:
            lines.append(
                f"{SUITE_SCENARIO}{self.sensors['name']}: the suite's measurement in the "
                "sampled loop; with noise, recovered = inside the loose ball too."
            )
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
    engine_budget: Effort = ENGINE_EFFORT,
    loop_budget: Effort = LOOP_EFFORT,
    seed: int = 0,
    cache_dir: str | os.PathLike[str] | None = None,
    progress: bool = False,
    on_row: Callable[[dict[str, Any]], None] | None = None,
    tolerances: Any = None,
    robust_n: int = 500,
    suite: Any = None,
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
    suite
        A :class:`~equilibrist.sensors.SensorSuite`: add its scenario ``sensors:NAME``
        (module docstring); None: none.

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
    from .rowcache import RowCache, fingerprint
    from .runner import ProgressBar

    controllers = _names("controllers", controllers, controller_names())
    scenarios = _with_suite(_names("scenarios", scenarios, SCENARIOS), suite)
    _check_fast_laws(controllers, scenarios, suite)
    rate = check_rate("rate", rate)
    mpc_rate = check_rate("mpc_rate", mpc_rate)
    for name, b in (("engine_budget", engine_budget), ("loop_budget", loop_budget)):
        if not isinstance(b, Effort):
            raise ParameterError(f"`{name}` must be an Effort, got {type(b).__name__}", field=name)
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
        from .robust.analysis import DEFAULT_SWEEP, check_robots

        # the robots of the robust section must fit before the rows run (minutes)
        check_robots(robust_n, len(DEFAULT_SWEEP), robust_n, spelling=ROBUST_SPELLING)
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
        "suite": None if suite is None else suite.to_toml(),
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
                suite=suite,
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
    camera = default_camera(params)
    return Comparison(
        rows=rows,
        limits={"alpha": limits[0], "beta": limits[1]},
        box={"low": list(BOX_LOW), "high": list(BOX_HIGH)},
        push_alpha=PUSH_ALPHA,
        budgets={"engine": asdict(engine_budget), "loop": asdict(loop_budget)},
        loose_ball=asdict(LOOSE_BALL),
        camera={
            "setup": asdict(camera.camera),
            "errors": asdict(camera.errors),
            "noise_std": camera.noise_std,
            "encoder_noise_std": camera.encoder_noise_std,
        },
        robustness=robustness,
        sensors=None if suite is None else suite.to_toml(),
    )
