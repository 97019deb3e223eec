"""Robots within tolerance seen through a sensor suite: held, converged, their intervals.

:func:`feedback_analysis` is the robust analysis of :mod:`equilibrist.robust.analysis`
for a loop with sensors (:class:`~equilibrist.sensors.SensorSuite`: the camera's frame
rate, latency, noise, misalignment, the encoder's counts, a gyro): robots drawn from
the nominal robot and its tolerances, each controller built once on the *nominal*
robot for what the suite measures (:func:`~equilibrist.registry.make_controller`, the
robust filter by default) and run on every robot in the sampled Python loop
(:func:`~equilibrist.sim.loop.simulate_loop`, chunks of ``chunk`` robots, a progress
bar).  Per controller it reports

* ``held`` (:func:`~equilibrist.sim.held.held`: no failure, the angles in a band and the
  voltage's fluctuation below a level over the last seconds) and ``converged`` (the
  loop's convergence ball), each as a count, a share and its Wilson interval;
* the same among the runs that start recoverable in principle
  (:func:`~equilibrist.robust.analysis.recoverable`, with the latency as dead time);
* the outcome classes.

The noise of every chunk is drawn from its own seed (seed, chunk index), so a run is
reproducible and does not depend on how many chunks run before it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError, check_seed
from ..fileio import json_ready
from ..params import RobotParams
from ..registry import make_controller
from ..runner import ProgressBar
from ..sensors import SensorSuite, measurement
from ..sim.held import HeldBand, held, wilson
from ..sim.loop import simulate_loop
from ..sim.options import Sampling
from ..sim.results import Outcome
from ..tolerance import Tolerances, sample_robots
from .analysis import check_robots, recoverable

__all__ = ["FeedbackResult", "feedback_analysis"]


def _share(k: int, n: int, confidence: float) -> dict[str, Any]:
    return {
        "count": int(k),
        "n": int(n),
        "share": k / n if n else math.nan,
        "ci": list(wilson(k, n, confidence)),
    }


@dataclass(frozen=True)
class FeedbackResult:
    """Result of :func:`feedback_analysis`: one row per controller and the inputs."""

    rows: list[dict[str, Any]]
    suite: dict[str, Any]
    band: dict[str, float]
    options: dict[str, Any]
    confidence: float

    def row(self, controller: str) -> dict[str, Any]:
        for r in self.rows:
            if r["controller"] == controller:
                return r
        raise KeyError(controller)

    def to_json(self) -> dict[str, Any]:
        return json_ready(asdict(self))

    def to_markdown(self) -> str:
        c = f"{self.confidence:.0%}"
        lines = [
            f"sensors {self.suite['name']}; held = no failure, |alpha| <= "
            f"{self.band['alpha_band']:g} rad, |beta| <= {self.band['beta_band']:g} rad, "
            f"voltage fluctuation RMS <= {self.band['voltage_rms']:g} V over the last "
            f"{self.band['window']:g} s",
            "",
            f"| controller | held among recoverable [{c} Wilson] | held [{c}] | converged "
            f"[{c}] | recoverable | failures |",
            "|---|---|---|---|---|---|",
        ]

        def cell(s: dict[str, Any]) -> str:
            return f"{100 * s['share']:.1f} % [{100 * s['ci'][0]:.1f}, {100 * s['ci'][1]:.1f}]"

        for r in self.rows:
            fails = ", ".join(
                f"{k} {v}"
                for k, v in r["counts"].items()
                if v and k not in ("timeout", "converged")
            )
            lines.append(
                f"| {r['controller']} | {cell(r['held_recoverable'])} | {cell(r['held'])} | "
                f"{cell(r['converged'])} | {r['n_recoverable']} of {r['n']} | "
                f"{fails or 'none'} |"
            )
        return "\n".join(lines)


def feedback_analysis(
    nominal: RobotParams,
    tolerances: Tolerances,
    suite: SensorSuite,
    *,
    controllers: Sequence[str] = ("robust", "robust-output"),
    n: int = 200,
    seed: int = 1,
    alpha0: float = 0.01,
    duration: float = 40.0,
    rate: float | None = None,
    delay: int = 0,
    estimator: str = "robust",
    band: HeldBand | None = None,
    confidence: float = 0.95,
    chunk: int = 1000,
    progress: bool = False,
) -> FeedbackResult:
    """Held and converged shares of ``controllers`` on ``n`` robots seen through ``suite``.

    Parameters
    ----------
    nominal, tolerances
        The robot in the file and its tolerances (robots drawn with ``seed``).
    suite
        The sensors; a camera suite fixes the rate and delay, a whole-state suite takes
        ``rate`` (Hz) and ``delay`` (samples).
    controllers
        Registered names, each built once on ``nominal`` for the suite.
    alpha0, duration
        Initial tilt from rest (rad) and horizon (s).
    estimator
        The estimator of a linear law on a partial measurement (``robust``, ``observer``,
        ``fd``).
    band, confidence
        What ``held`` means and the level of the intervals.
    chunk
        Robots per loop call.

    Notes
    -----
    ``held`` is judged on the states and voltages saved every ten control samples
    (:func:`~equilibrist.sim.held.held` on records), to keep a chunk's memory small.

    Raises
    ------
    ParameterError
        For options that are not allowed, naming them.
    """
    if not isinstance(suite, SensorSuite):
        raise ParameterError(
            f"`suite` must be a SensorSuite, got {type(suite).__name__}", field="suite"
        )
    check_seed(seed)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ParameterError(f"`n` must be an integer >= 1: {n!r}", field="n", value=n)
    if not (math.isfinite(alpha0) and abs(alpha0) < math.pi / 2):
        raise ParameterError(f"`alpha0` must be in (-pi/2, pi/2): {alpha0!r}", field="alpha0")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ParameterError(f"`chunk` must be an integer >= 1: {chunk!r}", field="chunk")
    r = suite.rate or rate
    if r is None:
        raise ParameterError(
            f"`rate` is needed for the whole-state suite {suite.name!r}", field="rate"
        )
    d = suite.delay if suite.delay is not None else delay
    sampling = Sampling(rate=float(r), delay=int(d))
    # held is judged on records every 10 control samples (10 Hz at the camera's
    # 100 Hz: 100 points over a 10 s window, memory n x 400 x 12 numbers a chunk)
    save_every = 10 * round(1.0 / (float(r) * sampling.dt))
    band = HeldBand() if band is None else band
    check_robots(n, 0, 0)  # all n robots are drawn at once
    robots = sample_robots(nominal, tolerances, n, seed=seed)
    x0 = np.zeros((n, 6))
    x0[:, 0] = alpha0
    rec = recoverable(robots, x0, dead_time=d / float(r))
    std = suite.noise_std(nominal, float(r)) if suite.noisy else None
    rows = []
    with ProgressBar(progress, "sensors", total=n * len(controllers)) as bar:
        for name in controllers:
            bar.describe(f"{name} ({suite.name})")
            controller = make_controller(
                name,
                nominal,
                rate=float(r),
                delay=int(d),
                outputs=suite.outputs,
                measurement_std=std,
                estimator=estimator,
            )
            outcome = np.empty(n, dtype=int)
            ok = np.empty(n, dtype=bool)
            for i, start in enumerate(range(0, n, chunk)):
                stop = min(n, start + chunk)
                noise_seed = int(np.random.SeedSequence([seed, i]).generate_state(1)[0])
                m = measurement(nominal, suite, rate=float(r), seed=noise_seed)
                b = simulate_loop(
                    robots[start:stop],
                    x0[start:stop],
                    controller,
                    measurement=m,
                    duration=duration,
                    sampling=sampling,
                    save_every=save_every,
                    seed=seed,
                )
                outcome[start:stop] = b.outcome
                ok[start:stop] = held(b, band)["held"]
                bar.advance(stop - start)
            conv = outcome == int(Outcome.CONVERGED)
            rows.append(
                {
                    "controller": name,
                    "n": n,
                    "n_recoverable": int(rec.sum()),
                    "held": _share(int(ok.sum()), n, confidence),
                    "held_recoverable": _share(int((ok & rec).sum()), int(rec.sum()), confidence),
                    "converged": _share(int(conv.sum()), n, confidence),
                    "converged_recoverable": _share(
                        int((conv & rec).sum()), int(rec.sum()), confidence
                    ),
                    "counts": {o.name.lower(): int(np.sum(outcome == o)) for o in Outcome},
                }
            )
    return FeedbackResult(
        rows=rows,
        suite={"name": suite.name, **suite.to_toml()},
        band=asdict(band),
        options={
            "n": n,
            "seed": seed,
            "alpha0": alpha0,
            "duration": duration,
            "rate": float(r),
            "delay": int(d),
            "estimator": estimator,
            "tolerances": tolerances.to_toml(),
        },
        confidence=confidence,
    )
