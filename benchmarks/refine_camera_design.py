"""Refine the ``robust-output`` camera design on the nonlinear loop (issue 20).

:data:`~equilibrist.design.output_feedback.CAMERA_DESIGN_LINEAR` is scored on the linear
sampled loop; the robots it loses at +-20 % fall in the nonlinear, saturated, delayed
loop.  This script starts from it and lets Nelder-Mead change nine log-scales (the five
gains, the voltage disturbance and the three unmodelled accelerations of the filter),
scored by what the nonlinear loop does with the noise, in two stages:

1. *not falling* (400 evaluations): 400 robots within +-20 % (seed 77, the recoverable
   ones) through the zero-calibrated ``camera`` preset over 15 s, and 200 within +-10 %
   plus the nominal robot through the raw (misaligned) preset over 30 s: each failure
   counts 2 - t_fail / T (an early fall more), the nominal robot's fall on the raw
   preset 50 more;
2. *held* (250 evaluations, from stage 1's result): the same robots over 30 s, and each
   run that did not fail but is not held (:func:`~equilibrist.sim.held.held`: within
   5 mrad / 30 mrad and at most 1 V of voltage fluctuation over the last 10 s) counts 1
   (stage 1 alone trades falls for robots that never settle or chatter: 98.7 % not
   failed but 89.6 % held at +-20 %).

In both the nominal linear loop's noise voltage (:func:`~equilibrist.design.
output_feedback.score`) is kept under 0.42 V (20 per 0.05 V above).

Run: ``python benchmarks/refine_camera_design.py`` (about 16 minutes on the 2-core
machine); it prints the best design as it improves and, at the end, the
``OutputFeedbackDesign`` fields shipped as ``CAMERA_DESIGN``.  Held-out robots judge it
(``python benchmarks/bench_feedback.py``; docs/sensors.md), not these.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.optimize import minimize

from equilibrist import RobotParams
from equilibrist.design.output_feedback import CAMERA_DESIGN_LINEAR, score
from equilibrist.design.robust import ROBUST_PARAMETERS
from equilibrist.robust.analysis import recoverable
from equilibrist.sensors import get_suite, measurement
from equilibrist.sim.controllers import ObserverFeedback
from equilibrist.sim.held import HeldBand, held
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.options import Sampling
from equilibrist.tolerance import sample_robots, uniform_tolerances

NOMINAL = RobotParams()
RAW = get_suite("camera")
ZEROED = RAW.zeroed(NOMINAL)
SAMPLING = Sampling(rate=100.0, delay=1)
START = np.array([0.01, 0, 0, 0, 0, 0])


def training(p: float, n: int) -> tuple[list[RobotParams], np.ndarray]:
    robots = sample_robots(NOMINAL, uniform_tolerances(p, ROBUST_PARAMETERS), n, seed=77)
    x0 = np.tile(START, (n, 1))
    rec = recoverable(robots, x0, dead_time=0.01)
    return [r for r, ok in zip(robots, rec, strict=True) if ok], x0[rec]


def design(th: np.ndarray):
    base = CAMERA_DESIGN_LINEAR
    return replace(
        base,
        gains=tuple(float(v) for v in np.asarray(base.gains) * np.exp(th[:5])),
        process_std=base.process_std * math.exp(th[5]),
        acceleration_std=tuple(
            float(v) for v in np.asarray(base.acceleration_std) * np.exp(th[6:9])
        ),
    )


def main() -> None:
    wide, x_wide = training(0.2, 400)
    narrow, x_narrow = training(0.1, 200)
    narrow, x_narrow = [*narrow, NOMINAL], np.vstack([x_narrow, START])
    std = ZEROED.noise_std(NOMINAL, 100.0)
    t0 = time.perf_counter()

    def objective(th: np.ndarray, sets, count_held: bool, best: list[float]) -> float:
        if np.any(np.abs(th) > 1.5):
            return 1e6
        d = design(th)
        v = float(score(d, [NOMINAL], NOMINAL)["v_rms"][0])
        if not math.isfinite(v):
            return 1e6
        law = ObserverFeedback(
            NOMINAL, np.asarray(d.gains), rate=100.0, delay=1, outputs=ZEROED.outputs,
            measurement_std=std, process_std=d.process_std,
            acceleration_std=np.asarray(d.acceleration_std),
        )  # fmt: skip
        total, counts = 20.0 * max(0.0, v - 0.42) / 0.05, []
        for robots, x0, suite, horizon in sets:
            b = simulate_loop(
                robots, x0, law, measurement=measurement(NOMINAL, suite, seed=5),
                duration=horizon, sampling=SAMPLING, save_every=10,
            )  # fmt: skip
            fail = ~np.isin(np.array(b.outcome_names), ["converged", "timeout"])
            total += float(np.sum(2.0 - np.asarray(b.t_event)[fail] / horizon))
            if suite is RAW and fail[-1]:
                total += 50.0  # the nominal robot must stand on the raw camera
            counts.append(int(fail.sum()))
            if count_held:
                loose = ~held(b, HeldBand(window=10.0))["held"] & ~fail
                total += float(loose.sum())
                counts.append(int(loose.sum()))
        if total < best[0]:
            best[0] = total
            print(
                f"{time.perf_counter() - t0:5.0f} s: score {total:.3f}, failures (and not "
                f"held) {counts} of {len(wide)}, {len(narrow)}; nominal noise voltage "
                f"{v:.3f} V",
                flush=True,
            )
        return total

    th = np.zeros(9)
    stages = (
        (((wide, x_wide, ZEROED, 15.0), (narrow, x_narrow, RAW, 30.0)), False, 400),
        (((wide, x_wide, ZEROED, 30.0), (narrow, x_narrow, RAW, 30.0)), True, 250),
    )
    for sets, count_held, evaluations in stages:
        res = minimize(
            objective,
            th,
            args=(sets, count_held, [math.inf]),
            method="Nelder-Mead",
            options={
                "maxfev": evaluations,
                "initial_simplex": np.vstack([th, th + 0.25 * np.eye(9)]),
                "xatol": 1e-3,
                "fatol": 0.01,
            },
        )
        th = res.x
        print(f"stage done: log-scales {th.tolist()}")
    d = design(th)
    print(f"gains={d.gains}, process_std={d.process_std!r}, acceleration_std={d.acceleration_std}")


if __name__ == "__main__":
    main()
