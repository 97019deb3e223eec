"""Robust output feedback through the camera (issue 20): held shares, seeded, printed.

Robots drawn uniformly within +-p on the twelve uncertain parameters
(:data:`~equilibrist.design.robust.ROBUST_PARAMETERS`, seed 2026, not a training seed),
alpha0 = 0.01 rad from rest, 40 s, 100 Hz, one frame of delay, in the Python loop
(:func:`~equilibrist.sim.loop.simulate_loop`).  "not failed" = no failure over 40 s
(``converged`` or ``timeout``), counted among the recoverable robots
(:func:`~equilibrist.robust.analysis.recoverable` with the 10 ms dead time); beside it
the share *held* in the sense of :func:`~equilibrist.sim.held.held` (also within
5 mrad / 30 mrad and at most 1 V of voltage fluctuation over the last 10 s).

Suites: ``noise`` = the issue's camera-level noise (2.8e-4 rad, 1.7e-3 rad, 1e-3 rad/s,
aligned camera, ideal encoder); ``camera`` = the preset (misaligned, 4096-count
encoder).  Run: ``python benchmarks/bench_feedback.py [N]`` (default 200 robots);
``python benchmarks/bench_feedback.py scale [N]``: one ``robust --sensors camera`` analysis
(:func:`~equilibrist.robust.feedback.feedback_analysis`) of ``robust-output`` on N robots
(default 10,000) x 40 s, timed (the issue's target: <= 60 s on 2 cores);
``python benchmarks/bench_feedback.py noisy-state [N]``: the whole state with gyro-class
noise at 1 kHz, ``robust`` and ``self-tuning`` (default 200 robots);
``python benchmarks/bench_feedback.py zeroed [N]``: the ``camera`` preset raw and
zero-calibrated (default 200 robots).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace

import numpy as np

from equilibrist import RobotParams
from equilibrist.design.robust import ROBUST_PARAMETERS
from equilibrist.registry import make_controller
from equilibrist.robust.analysis import recoverable
from equilibrist.sensors import Camera, Encoder, get_suite, measurement
from equilibrist.sim.held import held
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.options import Sampling
from equilibrist.tolerance import sample_robots, uniform_tolerances

NOMINAL = RobotParams()
NOISE = replace(
    get_suite("camera"),
    name="noise",
    camera=Camera(delta2=0.0, delta3=0.0),
    encoder=Encoder(counts_per_rev=0, noise=1e-3),
)
SAMPLING = Sampling(rate=100.0, delay=1)


def held_share(name, estimator, suite, p, n):
    robots = sample_robots(NOMINAL, uniform_tolerances(p, ROBUST_PARAMETERS), n, seed=2026)
    x0 = np.tile([0.01, 0, 0, 0, 0, 0], (n, 1))
    rec = recoverable(robots, x0, dead_time=0.01)
    m = measurement(NOMINAL, suite, seed=3)
    c = make_controller(
        name,
        NOMINAL,
        rate=100.0,
        delay=1,
        outputs=m.outputs,
        measurement_std=suite.noise_std(NOMINAL, 100.0),
        estimator=estimator,
    )
    b = simulate_loop(robots, x0, c, measurement=m, duration=40.0, sampling=SAMPLING, save_every=10)
    standing = np.isin(np.array(b.outcome_names), ["converged", "timeout"])
    banded = held(b)["held"]  # and in the band, quiet, over the last 10 s
    return standing[rec].mean(), int(rec.sum()), banded[rec].mean()


def nominal_run(name, suite):
    m = measurement(NOMINAL, suite, seed=3)
    c = make_controller(
        name,
        NOMINAL,
        rate=100.0,
        delay=1,
        outputs=m.outputs,
        measurement_std=suite.noise_std(NOMINAL, 100.0),
    )
    b = simulate_loop(
        NOMINAL,
        [0.01, 0, 0, 0, 0, 0],
        c,
        measurement=m,
        duration=40.0,
        sampling=SAMPLING,
        record_samples=True,
    )
    s = b.samples
    last = s.t >= 30.0
    x, u = s.state[0, last], s.u[0, last]
    return (
        b.outcome_names[0],
        float(np.abs(x[:, 0]).max()),
        float(np.abs(x[:, 1]).max()),
        float(np.sqrt(np.mean(u**2))),
        float(np.std(u)),
        float(np.mean(x[:, 5])),
        float(np.mean(np.abs(x[:, 5]))),
        float(np.mean(u)),
    )


def main(n: int) -> None:
    t0 = time.perf_counter()
    print(
        f"not failed / held (sim.held: and in the band, quiet, over the last 10 s) among "
        f"the recoverable robots, {n} robots, 40 s, 100 Hz, 1 frame"
    )
    print("| suite | law | estimator | +-10 % | +-20 % |")
    print("|---|---|---|---|---|")
    for suite in (NOISE, get_suite("camera"), get_suite("camera+gyro")):
        for name, est in (
            ("robust", "observer"),
            ("robust", "robust"),
            ("dlqr", "robust"),
            ("robust-output", "robust"),
        ):
            if suite is not NOISE and est == "observer":
                continue
            cells = []
            for p in (0.1, 0.2):
                share, nr, banded = held_share(name, est, suite, p, n)
                cells.append(f"{100 * share:.1f} % / {100 * banded:.1f} % of {nr}")
            print(f"| {suite.name} | {name} | {est} | {cells[0]} | {cells[1]} |")
    print("\nnominal robot, last 10 s of 40 s")
    print(
        "| suite | law | outcome | max|alpha| | max|beta| | V RMS | V std | mean phi' "
        "| mean|phi'| |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for suite in (NOISE, get_suite("camera")):
        for name in ("robust-output", "robust-integral"):
            r = nominal_run(name, suite)
            print(
                f"| {suite.name} | {name} | {r[0]} | {r[1]:.2e} | {r[2]:.2e} | {r[3]:.3f} | "
                f"{r[4]:.3f} | {r[5]:.3f} | {r[6]:.3f} |"
            )
    print(f"\n{time.perf_counter() - t0:.0f} s")


def scale(n: int) -> None:
    from equilibrist.robust.feedback import feedback_analysis

    tol = uniform_tolerances(0.1, ROBUST_PARAMETERS)
    feedback_analysis(
        NOMINAL, tol, get_suite("camera"), controllers=("robust-output",), n=2, duration=0.5
    )  # compile and warm up outside the timing
    t0 = time.perf_counter()
    r = feedback_analysis(
        NOMINAL, tol, get_suite("camera"), controllers=("robust-output",), n=n, seed=5
    )
    wall = time.perf_counter() - t0
    row = r.rows[0]
    print(
        f"robust --sensors camera, robust-output, {n} robots x 40 s at +-10 %: {wall:.1f} s "
        f"({wall / n * 1e3:.2f} ms a robot); held among recoverable "
        f"{100 * row['held_recoverable']['share']:.2f} % {row['held_recoverable']['ci']}"
    )


def noisy_state(n: int) -> None:
    """The whole reduced state with gyro-class noise (``noisy-state``) at 1 kHz: held
    among the recoverable robots (1 ms dead time), 40 s from alpha0 = 0.01 rad, with no
    delay and with one sample; ``self-tuning`` is told the noise (its bias-compensated
    estimate, docs/robustness.md), ``self-tuning (plain sums)`` is the same law without
    the compensation (what the issue measured)."""
    from equilibrist.sim.selftuning import SelfTuningFeedback

    suite = get_suite("noisy-state")
    std = suite.noise_std(NOMINAL, 1000.0)
    print(f"noisy-state, 1 kHz, {n} robots (seed 2026), 40 s, alpha0 = 0.01 rad")
    print("| law | delay | +-10 % | +-20 % |")
    print("|---|---|---|---|")
    for name, plain in (("robust", False), ("self-tuning", False), ("self-tuning", True)):
        for delay in (0, 1):
            cells = []
            for p in (0.1, 0.2):
                tol = uniform_tolerances(p, ROBUST_PARAMETERS)
                robots = sample_robots(NOMINAL, tol, n, seed=2026)
                x0 = np.tile([0.01, 0, 0, 0, 0, 0], (n, 1))
                rec = recoverable(robots, x0, dead_time=0.001)
                m = measurement(NOMINAL, suite, rate=1000.0, seed=3)
                c = make_controller(
                    name, NOMINAL, rate=1000.0, delay=delay, outputs=m.outputs,
                    measurement_std=std,
                )  # fmt: skip
                if plain:  # the same law told no sensor noise to take out
                    c = SelfTuningFeedback(replace(c.law, sensor_std=(0.0,) * 5), delay=delay)
                b = simulate_loop(
                    robots, x0, c, measurement=m, duration=40.0,
                    sampling=Sampling(rate=1000.0, delay=delay),
                )  # fmt: skip
                held = np.isin(np.array(b.outcome_names), ["converged", "timeout"])
                cells.append(f"{100 * held[rec].mean():.1f} % of {int(rec.sum())}")
            label = name + (" (plain sums)" if plain else "")
            print(f"| {label} | {delay} | {cells[0]} | {cells[1]} |")


def zeroed(n: int) -> None:
    """The ``camera`` preset raw and zero-calibrated (:meth:`SensorSuite.zeroed`, what
    ``equilibrist check`` measures on a clamped run): held among the recoverable robots,
    and the nominal robot's last 10 s."""
    raw = get_suite("camera")
    cal = raw.zeroed(NOMINAL)
    print(f"camera preset, raw and zero-calibrated: {n} robots (seed 2026), 40 s, 100 Hz")
    print("| suite | law | +-10 % | +-20 % | nominal: V mean | V RMS | mean|phi'| |")
    print("|---|---|---|---|---|---|---|")
    for suite in (raw, cal):
        for name in ("robust", "robust-output", "robust-integral"):
            cells = []
            for p in (0.1, 0.2):
                share, nr, banded = held_share(name, "robust", suite, p, n)
                cells.append(f"{100 * share:.1f} % / {100 * banded:.1f} % of {nr}")
            r = nominal_run(name, suite)
            print(
                f"| {suite.name} | {name} | {cells[0]} | {cells[1]} | {r[7]:.2f} V | "
                f"{r[3]:.3f} V | {r[6]:.3f} |"
            )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "scale":
        scale(int(sys.argv[2]) if len(sys.argv) > 2 else 10_000)
    elif len(sys.argv) > 1 and sys.argv[1] == "zeroed":
        zeroed(int(sys.argv[2]) if len(sys.argv) > 2 else 200)
    elif len(sys.argv) > 1 and sys.argv[1] == "noisy-state":
        noisy_state(int(sys.argv[2]) if len(sys.argv) > 2 else 200)
    else:
        main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
