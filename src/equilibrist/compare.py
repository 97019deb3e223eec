"""``equilibrist compare``: the paper's controllers beside LQR, the saturation-aware
design and MPC, on the nonlinear saturated model, ideal and with a real camera.

For every controller and scenario :func:`compare` measures

* the largest recoverable |alpha0| and |beta0| from rest (scan and bisection along the
  two axes, :func:`~equilibrist.region.largest_recoverable` for linear laws on the
  compiled engine, the same algorithm on :func:`~equilibrist.sim.loop.simulate_loop`
  otherwise), beside the null-controllable limit of the linear plant;
* the recoverable fraction of a box of initial states (Monte-Carlo, exact binomial CI);
* from a standard push (alpha0 = 1 mrad from rest): settling time, peak |u| and peak
  flywheel speed |phi'|.

Scenarios (:data:`SCENARIOS`):

``ideal``
    exact state, control at ``rate`` (1 kHz) for the linear laws; MPC at ``mpc_rate``
    (200 Hz: a Python QP per sample is too slow for 1 kHz batches).
``bias``
    the camera's static errors only (a misaligned camera, section 6) as
    ``measurement_bias``/``measurement_scale`` of :func:`~equilibrist.sim.simulate`,
    100 Hz, one sample of delay: the linear laws on the engine, MPC in the loop with
    :class:`~equilibrist.sim.measurement.IdealMeasurement` and the same errors.
``camera``
    the full camera model (:class:`~equilibrist.sim.measurement.CameraMeasurement`:
    misalignment, image noise, encoder noise) at 100 Hz with one sample of delay; the
    linear laws act on the estimate of :class:`~equilibrist.sim.controllers.ObserverFeedback`
    (alpha', beta' are not measured), MPC on its own Kalman filter.

With measurement errors the robot cannot settle exactly (a bias leaves a constant
flywheel speed, erratum E4; noise never stops); there a run counts as recovered when it
stays within :data:`LOOSE_BALL` for ``hold_time``.

MPC and observer runs are Python loops: they run with a smaller budget (fewer scan
points, bisection steps and Monte-Carlo samples, a shorter horizon), stated in the
output.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import OutputError, ParameterError
from .params import RobotParams

__all__ = [
    "CONTROLLERS",
    "LOOSE_BALL",
    "SCENARIOS",
    "Budget",
    "compare",
    "default_camera",
    "markdown_table",
    "register",
    "run",
]

#: Controllers compared, in table order.
CONTROLLERS: tuple[str, ...] = ("paper-slow", "paper-fast", "lqr", "saturation-aware", "mpc")
#: Scenarios, see the module docstring.
SCENARIOS: tuple[str, ...] = ("ideal", "bias", "camera")
#: Convergence ball with measurement errors: |alpha|, |beta|, |alpha'|, |beta'| <= 0.02
#: (rad, rad/s; ten times the camera's alpha bias) and |phi'| <= 3 rad/s (a quarter of
#: the no-load speed 12.6 rad/s), held for 2 s.
LOOSE_BALL: dict[str, float] = {"converge_tol": 0.02, "converge_tol_phi_dot": 3.0, "hold_time": 2.0}

_CONVERGED = 1  # Outcome.CONVERGED (imported lazily with the engine)

#: Standard push: alpha0 = 1 mrad from rest (inside every controller's ideal region).
PUSH_ALPHA = 1e-3
#: Box of the Monte-Carlo fraction (full state: alpha, beta, phi, alpha', beta', phi').
BOX_LOW = (-0.02, -0.2, 0.0, -0.02, -0.2, -1.0)
BOX_HIGH = (0.02, 0.2, 0.0, 0.02, 0.2, 1.0)


@dataclass(frozen=True)
class Budget:
    """How much simulation one controller gets in one scenario.

    Attributes
    ----------
    duration
        Horizon of each run, s.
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
    """

    duration: float = 60.0
    n_scan: int = 32
    bisect_steps: int | None = None
    tolerance: float = 2e-3
    n_box: int = 1000
    n_scan_log: int | None = None


#: Default budgets: the compiled engine (linear laws) and Python loops (MPC, observers).
ENGINE_BUDGET = Budget()
LOOP_BUDGET = Budget(duration=30.0, n_scan=8, bisect_steps=5, n_box=40, n_scan_log=0)
#: Integration step of every run, s.
DT = 1e-3
#: Bumped when a row's content changes meaning, so old cached rows are not reused.
_CACHE_VERSION = 2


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


def _linear_gains(name: str, params: RobotParams, rate: float) -> NDArray[np.float64]:
    from .design.lqr import dlqr
    from .design.paper import paper_fast_gains, paper_slow_gains
    from .design.saturation import saturation_aware_gains

    if name == "paper-slow":
        return paper_slow_gains(params)
    if name == "paper-fast":
        return paper_fast_gains(params)
    if name == "lqr":
        return dlqr(params, rate=rate).gains
    if name == "saturation-aware":
        return saturation_aware_gains(params)
    raise ParameterError(
        f"`controllers` must be names from {', '.join(CONTROLLERS)}: {name!r}", field="controllers"
    )


# ---------------------------------------------------------------------------- runners
@dataclass
class _Runner:
    """Outcome labels and a recorded push for one controller in one scenario."""

    params: RobotParams
    label: str
    rate: float
    delay: int
    budget: Budget
    sim_options: dict[str, Any]
    gains: NDArray[np.float64] | None = None  # linear law on the engine
    make_loop: Callable[[], tuple[Any, Any]] | None = None  # (controller, measurement)
    notes: list[str] = field(default_factory=list)
    mpc_timing: dict[str, float] | None = None

    @property
    def engine(self) -> bool:
        return self.gains is not None

    def config(self):
        from .region import RunConfig

        opts = dict(self.sim_options)
        return RunConfig(
            params=self.params,
            gains=tuple(float(g) for g in self.gains),
            duration=self.budget.duration,
            dt=DT,
            rate=self.rate,
            delay=self.delay,
            sim_options=opts,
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
            dt=DT,
            rate=self.rate,
            delay=self.delay,
            save_every=save_every,
            **self.sim_options,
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

            cfg = self.config()
            return simulate(self.params, state, save_every=10, **cfg.simulate_kwargs())
        return self._loop(state[None, :], save_every=10)


def _largest(runner: _Runner, limits: Sequence[float]) -> tuple[NDArray, NDArray, list[str]]:
    """Largest recoverable scale along alpha and beta: (lo, hi, failure outcomes).

    Scan and bisection (:func:`~equilibrist.region.tasks.bracket_boundary`), on the
    compiled engine for linear laws, in the Python loop otherwise; [lo, hi] brackets
    the boundary (hi = inf: no failure up to the scan range).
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
    from .design.mpc import MPCController

    if scenario == "ideal":
        r = mpc_rate if name == "mpc" else rate
        if name == "mpc":
            return _Runner(
                params,
                name,
                r,
                0,
                loop_budget,
                {},
                make_loop=lambda: (MPCController(params, rate=r), None),
            )
        return _Runner(params, name, r, 0, engine_budget, {}, gains=_linear_gains(name, params, r))
    cam, errors, noise = default_camera(params)
    from .sim.measurement import CameraMeasurement

    static = CameraMeasurement(params, cam, errors=errors).static_errors()
    r, delay = 100.0, 1
    if scenario == "bias":
        if name == "mpc":
            from .sim.measurement import IdealMeasurement

            errs = replace(static, dp_alpha=errors.dp_alpha, dp_beta=errors.dp_beta)
            return _Runner(
                params,
                name,
                r,
                delay,
                loop_budget,
                dict(LOOSE_BALL),
                make_loop=lambda: (
                    MPCController(params, rate=r, delay=delay),
                    IdealMeasurement(errors=errs),
                ),
            )
        bias = static.bias
        scale = np.array([errors.dp_alpha, errors.dp_beta, 0.0, 0.0, errors.dpbar_phi])
        return _Runner(
            params,
            name,
            r,
            delay,
            engine_budget,
            {**LOOSE_BALL, "measurement_bias": bias, "measurement_scale": scale},
            gains=_linear_gains(name, params, r),
        )
    if scenario != "camera":
        raise ParameterError(
            f"`scenarios` must be names from {', '.join(SCENARIOS)}: {scenario!r}",
            field="scenarios",
        )
    meas = CameraMeasurement(params, cam, errors=errors, seed=seed, **noise)
    std = (*meas.angle_noise_std(), noise["encoder_noise_std"])

    def make():
        from .sim.controllers import ObserverFeedback

        m = CameraMeasurement(params, cam, errors=errors, seed=seed, **noise)
        if name == "mpc":
            c = MPCController(params, rate=r, delay=delay, outputs=m.outputs, measurement_std=std)
        else:
            c = ObserverFeedback(
                params,
                _linear_gains(name, params, r),
                rate=r,
                delay=delay,
                outputs=m.outputs,
                measurement_std=std,
            )
        return c, m

    return _Runner(params, name, r, delay, loop_budget, dict(LOOSE_BALL), make_loop=make)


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


def _whole_steps(duration: float) -> bool:
    """Whether ``duration`` > 0 is finite and a whole number of steps :data:`DT`."""
    if not (isinstance(duration, int | float) and math.isfinite(duration) and duration > 0):
        return False
    steps = duration / DT
    return round(steps) >= 1 and abs(steps - round(steps)) <= 1e-9 * steps


def _check_budget(name: str, b: Budget) -> None:
    from .region import MAX_STATES

    for field_, value, ok, allowed in (
        ("duration", b.duration, _whole_steps(b.duration), f"> 0 s, a whole number of {DT:g} s"),
        ("n_scan", b.n_scan, b.n_scan >= 1, ">= 1"),
        ("n_scan_log", b.n_scan_log, b.n_scan_log is None or b.n_scan_log >= 0, ">= 0 or None"),
        ("bisect_steps", b.bisect_steps, b.bisect_steps is None or b.bisect_steps >= 0, ">= 0"),
        ("tolerance", b.tolerance, 0 < b.tolerance < 1, "in (0, 1)"),
        ("n_box", b.n_box, 1 <= b.n_box <= MAX_STATES, f"in [1, {MAX_STATES:.0e}]"),
    ):
        if not ok:
            raise ParameterError(
                f"`{name}.{field_}` must be {allowed}: {value!r}", field=name, value=value
            )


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


def _writable_folder(folder: Path, what: str) -> None:
    """Create ``folder`` if needed and make sure it takes files (before any work)."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise OutputError(
            f"{what} {str(folder)!r} is not a writable folder: {err.strerror}"
        ) from None


def _row_fingerprint(params: RobotParams, scenario: str, name: str, **inputs: Any) -> str:
    """sha256 of everything that decides one row (the cache key of a finished row)."""
    import hashlib

    from . import __version__

    data = {
        "cache_version": _CACHE_VERSION,
        "equilibrist": __version__,
        "params": params.to_dict(),
        "scenario": scenario,
        "controller": name,
        "dt": DT,
        "loose_ball": LOOSE_BALL,
        "box": [list(BOX_LOW), list(BOX_HIGH)],
        "push_alpha": PUSH_ALPHA,
        **inputs,
    }
    text = json.dumps(data, sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()


def _row_path(cache_dir: Path, scenario: str, name: str, fingerprint: str) -> Path:
    return cache_dir / f"{scenario}-{name}-{fingerprint[:12]}.json"


def _load_row(path: Path, fingerprint: str) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None  # absent or unreadable: measure again
    if not isinstance(data, dict) or data.get("fingerprint") != fingerprint:
        return None
    return data.get("row")


def _store_row(path: Path, fingerprint: str, row: dict[str, Any]) -> None:
    from .fileio import atomic_write_bytes

    text = json.dumps({"fingerprint": fingerprint, "row": row}, indent=2, default=_json_default)
    atomic_write_bytes(path, (text + "\n").encode())


#: Measurements per row (region, box fraction, push): the ticks of the progress bar.
_STEPS_PER_ROW = 3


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
) -> dict[str, Any]:
    """Measure every controller in every scenario (see the module docstring).

    Parameters
    ----------
    params
        The robot.
    controllers, scenarios
        Names from :data:`CONTROLLERS` and :data:`SCENARIOS`, at least one each.
    rate
        Control rate of the linear laws in the ``ideal`` scenario, Hz (the others run
        at 100 Hz with one sample of delay); 1/(rate dt) must be a whole number.
    mpc_rate
        Control rate of MPC in the ``ideal`` scenario, Hz (same rule).
    engine_budget, loop_budget
        Simulation budgets on the compiled engine and in Python loops.
    seed
        Seed of the Monte-Carlo box samples and the camera noise, integer >= 0.
    cache_dir
        Folder keeping each finished (scenario, controller) row as JSON, named and
        keyed by a fingerprint of everything that decides it (robot, budgets, rates,
        seed, package version); a rerun skips the rows already there, so an
        interrupted comparison resumes.  None: keep nothing.
    progress
        Show a progress bar (rich, stderr) with rate and ETA: one tick per
        measurement (region, box fraction, push) of each row.
    on_row
        Called with each row after it is measured and stored (not for rows taken from
        ``cache_dir``).

    Returns
    -------
    dict
        ``{"rows": [...], "limits": {...}, "budgets": {...}, "camera": {...}}``; each row
        has controller, scenario, rate, delay, path ("engine"/"loop"), alpha, beta with
        their brackets, failure outcomes, fraction (with CI), push, mpc_timing (MPC
        only) and seconds.

    Raises
    ------
    ParameterError
        For any bad input, before anything is simulated.
    OutputError
        If ``cache_dir`` cannot be created or written.
    """
    from .analysis.null_controllable import largest_along
    from .errors import check_seed
    from .region.runner import ProgressBar

    controllers = _names("controllers", controllers, CONTROLLERS)
    scenarios = _names("scenarios", scenarios, SCENARIOS)
    rate = check_rate("rate", rate)
    mpc_rate = check_rate("mpc_rate", mpc_rate)
    _check_budget("engine_budget", engine_budget)
    _check_budget("loop_budget", loop_budget)
    seed = check_seed(seed)
    folder = Path(cache_dir) if cache_dir is not None else None
    if folder is not None:
        _writable_folder(folder, "`cache_dir`")
    limits = (largest_along(params, (1, 0, 0, 0, 0)), largest_along(params, (0, 1, 0, 0, 0)))
    inputs = {
        "rate": rate,
        "mpc_rate": mpc_rate,
        "engine_budget": asdict(engine_budget),
        "loop_budget": asdict(loop_budget),
        "seed": seed,
    }
    cells = [(sc, name) for sc in scenarios for name in controllers]
    rows: list[dict[str, Any]] = []
    with ProgressBar(progress, "compare", total=_STEPS_PER_ROW * len(cells), unit="meas") as bar:
        for scenario, name in cells:
            fp = _row_fingerprint(params, scenario, name, **inputs)
            path = _row_path(folder, scenario, name, fp) if folder is not None else None
            cached = _load_row(path, fp) if path is not None else None
            if cached is not None:
                rows.append(cached)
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
                "rate": rn.rate,
                "delay": rn.delay,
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
            if path is not None:
                _store_row(path, fp, row)
            rows.append(row)
            if on_row is not None:
                on_row(row)
    cam, errors, noise = default_camera(params)
    return {
        "rows": rows,
        "limits": {"alpha": limits[0], "beta": limits[1]},
        "box": {"low": list(BOX_LOW), "high": list(BOX_HIGH)},
        "push_alpha": PUSH_ALPHA,
        "budgets": {"engine": asdict(engine_budget), "loop": asdict(loop_budget)},
        "loose_ball": LOOSE_BALL,
        "camera": {"setup": asdict(cam), "errors": asdict(errors), **noise},
    }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _fmt(v: float, spec: str = ".4g") -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def markdown_table(result: dict[str, Any]) -> str:
    """The rows of :func:`compare` as a markdown table, with the budget notes."""
    lim = result["limits"]
    lines = [
        "| scenario | controller | rate (Hz), delay | path | \\|alpha0\\| (rad) | "
        "\\|beta0\\| (rad) | box fraction [95% CI] | settling (s) | peak \\|u\\| (V) | "
        "peak \\|phi'\\| (rad/s) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        f, p = r["fraction"], r["push"]
        settle = _fmt(p["settling_time"], ".2f") if p["outcome"] == "converged" else p["outcome"]
        lines.append(
            f"| {r['scenario']} | {r['controller']} | {r['rate']:g}, {r['delay']} | {r['path']} | "
            f"{r['alpha']:.4g} | {r['beta']:.4g} | {f['fraction']:.3f} "
            f"[{f['ci95'][0]:.3f}, {f['ci95'][1]:.3f}] (n={f['n']}) | {settle} | "
            f"{p['peak_u']:.3g} | {p['peak_phi_dot']:.3g} |"
        )
    nc = result["rows"][0]["fraction"]["null_controllable_fraction"] if result["rows"] else math.nan
    eb, lb = result["budgets"]["engine"], result["budgets"]["loop"]
    lines += [
        "",
        f"Null-controllable limits (linear plant, |u| <= u0): |alpha0| < {lim['alpha']:.5g} rad, "
        f"|beta0| < {lim['beta']:.5g} rad; {nc:.3f} of the box (first seed) lies in the slab.",
        f"Box: {result['box']['low']} .. {result['box']['high']} (alpha, beta, phi, alpha', "
        f"beta', phi'); push: alpha0 = {result['push_alpha']:g} rad from rest.",
        f"Budget, engine: {eb['duration']:g} s horizon, {eb['n_scan']} uniform + "
        f"{eb['n_scan'] if eb.get('n_scan_log') is None else eb['n_scan_log']} geometric "
        f"scan points + bisection to {eb['tolerance']:g} of the bracket, "
        f"{eb['n_box']} box samples.",
        f"Budget, loop (MPC, observers; Python, slow): {lb['duration']:g} s horizon, "
        f"{lb['n_scan']} scan points + {lb['bisect_steps']} bisection steps, "
        f"{lb['n_box']} box samples - coarser: alpha/beta resolved only to "
        f"1.25 limit / {lb['n_scan']} / 2^{lb['bisect_steps']}.",
        "bias/camera: recovered = inside the loose ball "
        f"{result['loose_ball']} (a bias leaves a constant flywheel speed, E4).",
    ]
    for r in result["rows"]:
        t = r.get("mpc_timing")
        if t and t.get("n"):
            lines.append(
                f"MPC solve time ({r['scenario']}, {r['rate']:g} Hz): median "
                f"{1e3 * t['median']:.3f} ms, p99 {1e3 * t['p99']:.3f} ms, max "
                f"{1e3 * t['max']:.3f} ms over {t['n']} QPs."
            )
    return "\n".join(lines)


# ---------------------------------------------------------------------------- CLI
def register(
    subparsers: argparse._SubParsersAction, common: argparse.ArgumentParser
) -> argparse.ArgumentParser:
    """Add ``compare``; returns its parser (the caller sets ``func``, e.g. to :func:`run`)."""
    p = subparsers.add_parser(
        "compare",
        parents=[common],
        help="paper vs LQR vs saturation-aware vs MPC: regions, fractions, pushes",
        description="Largest recoverable alpha0/beta0, recoverable fraction of a box and a "
        "standard push for each controller, ideal and with a real camera (100 Hz, one "
        "sample delay). MPC and observer runs are budgeted (Python loops).",
    )
    p.add_argument(
        "--controllers",
        default=",".join(CONTROLLERS),
        help=f"comma-separated, from {', '.join(CONTROLLERS)} (default all)",
    )
    p.add_argument(
        "--scenarios",
        default="ideal,camera",
        help=f"comma-separated, from {', '.join(SCENARIOS)} (default ideal,camera)",
    )
    p.add_argument("--rate", type=float, default=1000.0, help="ideal-scenario rate, Hz")
    p.add_argument("--mpc-rate", type=float, default=200.0, help="ideal-scenario MPC rate, Hz")
    p.add_argument("--n-box", type=int, default=ENGINE_BUDGET.n_box, help="box samples (engine)")
    p.add_argument("--n-box-loop", type=int, default=LOOP_BUDGET.n_box, help="box samples (loop)")
    p.add_argument("--duration", type=float, default=ENGINE_BUDGET.duration, help="engine s")
    p.add_argument("--loop-duration", type=float, default=LOOP_BUDGET.duration, help="loop s")
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the box samples and the camera noise, integer >= 0 (default 0)",
    )
    p.add_argument("--json", metavar="FILE", default="compare.json", help="JSON output file")
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="folder keeping each finished row, so an interrupted run resumes "
        "(default: FILE-rows beside --json, e.g. compare-rows/)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _split(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


def default_cache_dir(json_path: Path) -> Path:
    """The row cache beside ``--json``: ``compare.json`` -> ``compare-rows/``."""
    return json_path.with_name(f"{json_path.stem}-rows")


def run(args: argparse.Namespace, params: RobotParams) -> int:
    """Run ``equilibrist compare``: print the markdown table, write the JSON.

    Every option and both output locations are checked before anything is simulated.
    """
    from .fileio import atomic_write_bytes
    from .region import MAX_STATES

    for opt, v, ok, allowed in (
        ("--n-box", args.n_box, 1 <= args.n_box <= MAX_STATES, f"in [1, {MAX_STATES:.0e}]"),
        (
            "--n-box-loop",
            args.n_box_loop,
            1 <= args.n_box_loop <= MAX_STATES,
            f"in [1, {MAX_STATES:.0e}]",
        ),
        (
            "--duration",
            args.duration,
            _whole_steps(args.duration),
            f"> 0 s, a multiple of {DT:g} s",
        ),
        (
            "--loop-duration",
            args.loop_duration,
            _whole_steps(args.loop_duration),
            f"> 0 s, a multiple of {DT:g} s",
        ),
        ("--seed", args.seed, args.seed >= 0, "an integer >= 0"),
    ):
        if not ok:
            raise ParameterError(f"`{opt}` must be {allowed}: {v!r}", field=opt, value=v)
    check_rate("--rate", args.rate)
    check_rate("--mpc-rate", args.mpc_rate)
    controllers = _names("--controllers", _split(args.controllers), CONTROLLERS)
    scenarios = _names("--scenarios", _split(args.scenarios), SCENARIOS)
    path = Path(args.json)
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise OutputError(f"cannot write `--json` {str(path)!r}: it is a folder")
    if not folder.is_dir():
        raise OutputError(
            f"cannot write `--json` {str(path)!r}: folder {str(folder)!r} does not exist"
        )
    _writable_folder(folder, "cannot write `--json`: folder")
    cache = Path(args.out) if args.out else default_cache_dir(path)
    _writable_folder(cache, "`--out`")
    res = compare(
        params,
        controllers=controllers,
        scenarios=scenarios,
        rate=args.rate,
        mpc_rate=args.mpc_rate,
        engine_budget=replace(ENGINE_BUDGET, n_box=args.n_box, duration=args.duration),
        loop_budget=replace(LOOP_BUDGET, n_box=args.n_box_loop, duration=args.loop_duration),
        seed=args.seed,
        cache_dir=cache,
        progress=not args.no_progress,
    )
    print(markdown_table(res))
    try:
        atomic_write_bytes(path, (json.dumps(res, indent=2, default=_json_default) + "\n").encode())
    except OutputError as err:
        raise OutputError(f"cannot write `--json` {str(path)!r}: {err}") from None
    print(f"wrote {path}")
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return repr(o)
