"""Robust analysis: the targets of issue 12 and the speed of a 10,000-robot run.

Targets (robots drawn from +-p uniform on M, m, J, J_m, J_u, J0, m0, c1, c2, l, a, R of
the section 7 robot, seed 1 - not the design's training seed 20260 - 1 kHz, 40 s):

* p = 20 %, alpha0 = 0.02 rad: success of ``self-tuning`` and ``robust`` among the
  robots recoverable in principle (the start inside the robot's own null-controllable
  slab), with its exact 95 % interval, beside ``lqr`` and ``saturation-aware``;
* p = 20 %, alpha0 = 0.01 rad; p = 10 %, alpha0 = 0.02 rad;
* the section 6 camera's static errors (misalignment: alpha bias -1 mrad, beta +15 mrad,
  2 %/1 % scale errors) at 100 Hz with one sample of delay, p = 10 %: ``robust`` on the
  engine, and ``robust-integral`` (integral action on the flywheel speed) in the Python
  loop with the flywheel's speed after 30 s;
* the nominal robot from alpha0 = 0.030 rad (92 % of its 0.03244 rad limit).

``self-tuning`` needs fast control (>= 500 Hz): the camera case runs ``robust`` and
``robust-integral``.  Its estimate differences measured velocities, so the benchmark
also runs it and ``robust`` with white sensor noise on the reduced state (the Python
loop, compare's loose ball, p = 20 %, alpha0 = 0.02 rad).

Speed: one ``robust_analysis`` of 10,000 robots at p = 20 % (lqr, robust, self-tuning)
in this process, the same on a local Dask cluster of two single-threaded workers
(outcomes compared run by run), and the peer a user would otherwise write - a Python
loop calling ``simulate`` once per robot - on a subset, as a ratio per trajectory.

Run::

    PYTHONPATH=src python benchmarks/bench_robust.py            # a few minutes
    PYTHONPATH=src python benchmarks/bench_robust.py --quick    # smaller samples
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from equilibrist import RobotParams
from equilibrist.analysis.null_controllable import largest_along
from equilibrist.design.robust import ROBUST_PARAMETERS, robust_gains
from equilibrist.registry import engine_law, make_controller
from equilibrist.robust.analysis import MonteCarlo, clopper_pearson, robust_analysis
from equilibrist.scenarios import default_camera
from equilibrist.sim import Sampling, simulate
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import IdealMeasurement
from equilibrist.tolerance import sample_robots, uniform_tolerances

P = RobotParams()


def _camera_errors():
    """The static errors of the camera of `compare` (its bias scenario)."""
    return default_camera(P).biased(P).engine_errors()


def _line(label, row):
    lo, hi = row["ci_recoverable"]
    return (
        f"  {label:<34} {row['controller']:<17} {row['success_recoverable']:.4f} "
        f"[{lo:.4f}, {hi:.4f}] of {row['n_recoverable']} recoverable "
        f"({row['recoverable_share']:.3f} of {row['n']}); failures "
        + (
            ", ".join(f"{k} {v}" for k, v in row["counts"].items() if v and k != "converged")
            or "none"
        )
    )


def targets(n: int) -> None:
    print(f"targets ({n} robots each, seed 1; success among recoverable [95% CI])")
    fast = ["lqr", "saturation-aware", "robust", "self-tuning"]
    cases = [
        ("p=0.2, alpha0=0.02", 0.2, 0.02, Sampling(rate=1000.0), None, fast),
        ("p=0.2, alpha0=0.01", 0.2, 0.01, Sampling(rate=1000.0), None, fast),
        ("p=0.1, alpha0=0.02", 0.1, 0.02, Sampling(rate=1000.0), None, fast),
        (
            "p=0.1, camera 100 Hz delay 1",
            0.1,
            0.02,
            Sampling(rate=100.0, delay=1),
            _camera_errors(),
            fast[:-1],
        ),
    ]
    from equilibrist.scenarios import LOOSE_BALL
    from equilibrist.sim import Convergence

    for label, p, a0, sampling, errors, names in cases:
        t0 = time.perf_counter()
        # with a bias the plain law cannot enter the strict ball (the flywheel keeps the
        # E4 speed): there "converged" is compare's loose ball
        ball = Convergence() if errors is None else LOOSE_BALL
        mc = MonteCarlo(
            n=n,
            seed=1,
            initial=(a0, 0, 0, 0, 0, 0),
            sampling=sampling,
            errors=errors,
            convergence=ball,
        )
        res = robust_analysis(
            P,
            uniform_tolerances(p, ROBUST_PARAMETERS),
            controllers=names,
            monte_carlo=mc,
            sweep=(),
            n_margins=0,
        )
        for row in res.rows:
            print(_line(label, row))
            bins = ", ".join(
                f"[{b['range'][0]:g}, {b['range'][1]:g}): {b['success']:.3f} (n={b['n']})"
                for b in row["by_slab_position"]
                if b["n"]
            )
            print(f"      by slab position: {bins}")
        print(f"    ({time.perf_counter() - t0:.1f} s)")
    # robust-integral in the loop: the camera's errors, one plant per trajectory
    n_loop = min(n, 2000)
    robots = sample_robots(P, uniform_tolerances(0.1, ROBUST_PARAMETERS), n_loop, seed=1)
    from equilibrist.robust.analysis import recoverable

    x0 = np.zeros((n_loop, 6))
    x0[:, 0] = 0.02
    rec = recoverable(robots, x0, dead_time=0.01)  # the motor is off for one frame
    t0 = time.perf_counter()
    ctl = make_controller("robust-integral", P, rate=100.0, delay=1)
    b = simulate_loop(
        robots,
        x0,
        ctl,
        measurement=IdealMeasurement(errors=_camera_errors()),
        duration=40.0,
        sampling=Sampling(rate=100.0, delay=1),
        save_every=100,
    )
    ok = b.outcome == 1
    k = int((ok & rec).sum())
    lo, hi = clopper_pearson(k, int(rec.sum()))
    phid = np.abs(b.records[:, :, 6])
    at30 = round(30.0 / (100 * 1e-3))
    # converged runs stopped before 30 s have NaN rows after the stop (at rest)
    slow30 = np.where(np.isnan(phid[:, at30:]), 0.0, phid[:, at30:]).max(axis=1) < 0.1
    print(
        f"  {'p=0.1, camera, integral (loop)':<34} {'robust-integral':<17} {k / rec.sum():.4f} "
        f"[{lo:.4f}, {hi:.4f}] of {int(rec.sum())} recoverable; |phi'| < 0.1 rad/s from 30 s "
        f"on: {np.mean(slow30[rec]):.4f} ({time.perf_counter() - t0:.1f} s)"
    )
    x = np.zeros((3, 6))
    x[:, 0] = (0.030, 0.032, 0.0324)
    limit = largest_along(P, (1, 0, 0, 0, 0))
    for name in ("robust", "self-tuning"):
        k, law = engine_law(name, P, rate=1000.0)
        b = simulate(P, x, gains=k, law=law, duration=40.0, sampling=Sampling(rate=1000.0))
        ends = ", ".join(
            f"{a:.4f} rad ({a / limit:.1%}): {o} at t = {t:.2f} s"
            for a, o, t in zip(x[:, 0], b.outcome_names, b.t_event, strict=True)
        )
        print(f"  nominal robot, {name}: {ends}")


class NoisyState:
    """The exact reduced state plus white noise of standard deviations ``std`` (5,)."""

    outputs = ("alpha", "beta", "alpha_dot", "beta_dot", "phi_dot")

    def __init__(self, std, seed: int = 5) -> None:
        self.std = np.asarray(std, dtype=float)
        self.seed = seed

    def reset(self, n: int) -> None:
        self.rng = np.random.default_rng(self.seed)

    def __call__(self, t, state):
        y = np.asarray(state)[:, [0, 1, 3, 4, 5]]
        return y + self.std * self.rng.standard_normal(y.shape)


def noise(n: int) -> None:
    from equilibrist.robust.analysis import recoverable
    from equilibrist.scenarios import LOOSE_BALL

    robots = sample_robots(P, uniform_tolerances(0.2, ROBUST_PARAMETERS), n, seed=1)
    x0 = np.zeros((n, 6))
    x0[:, 0] = 0.02
    rec = recoverable(robots, x0)
    print(f"\nsensor noise ({n} robots, p = 0.2, alpha0 = 0.02, 1 kHz, loose ball, Python loop)")
    for std in ((1e-5, 1e-5, 1e-4, 1e-4, 1e-4), (1e-4, 1e-4, 1e-3, 1e-3, 1e-3)):
        for name in ("robust", "self-tuning"):
            # the self-tuning law is told the noise (its data error grows by it)
            ctl = make_controller(name, P, rate=1000.0, measurement_std=std)
            b = simulate_loop(
                robots,
                x0,
                ctl,
                measurement=NoisyState(std),
                duration=40.0,
                sampling=Sampling(rate=1000.0),
                convergence=LOOSE_BALL,
            )
            ok = (b.outcome == 1) & rec
            lo, hi = clopper_pearson(int(ok.sum()), int(rec.sum()))
            fails = ", ".join(
                f"{name_} {int(np.sum(b.outcome[rec] == code))}"
                for code, name_ in ((0, "timeout"), (3, "floor"))
                if np.any(b.outcome[rec] == code)
            )
            print(
                f"  std {std[0]:g} rad, {std[2]:g} rad/s  {name:<12} {ok.sum() / rec.sum():.4f} "
                f"[{lo:.4f}, {hi:.4f}] of {int(rec.sum())}; {fails or 'no failures'}"
            )


def speed(n: int, n_peer: int) -> None:
    tol = uniform_tolerances(0.2, ROBUST_PARAMETERS)
    mc = MonteCarlo(n=n, seed=7)
    names = ["lqr", "robust", "self-tuning"]
    print(
        f"\nspeed: {n} robots at p = 0.2, alpha0 = 0.02, 40 s at 1 kHz, controllers "
        f"{', '.join(names)} (load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores)"
    )
    kw = dict(controllers=names, monte_carlo=mc, sweep=(), n_margins=0)
    robust_analysis(P, tol, **{**kw, "monte_carlo": MonteCarlo(n=64, seed=7)})  # compile
    t0 = time.perf_counter()
    single = robust_analysis(P, tol, **kw)
    t_single = time.perf_counter() - t0
    runs = len(names) * n
    print(f"  this process (numba threads): {t_single:.1f} s, {runs / t_single:,.0f} runs/s")
    for row in single.rows:
        print(_line(f"seed 7, {n} robots", row))
    try:
        import distributed  # noqa: F401

        t0 = time.perf_counter()
        dist = robust_analysis(P, tol, **kw, workers=2)
        t_dist = time.perf_counter() - t0
        same = all(
            np.array_equal(single.samples["outcome"][c], dist.samples["outcome"][c]) for c in names
        )
        print(
            f"  local Dask cluster, 2 workers: {t_dist:.1f} s (start-up included); "
            f"outcomes identical run by run: {same}"
        )
    except ImportError:
        print("  Dask not installed: pip install 'equilibrist[dask]'")
    robots = sample_robots(P, tol, n_peer, seed=7)
    x0 = np.array([0.02, 0, 0, 0, 0, 0])
    k = robust_gains(P)
    t0 = time.perf_counter()
    for r in robots:
        simulate(r, x0, gains=k, duration=40.0, sampling=Sampling(rate=1000.0))
    t_peer = (time.perf_counter() - t0) / n_peer
    t_ours = t_single / runs
    print(
        f"  peer (Python loop, one simulate() per robot, {n_peer} robots): "
        f"{1e3 * t_peer:.2f} ms per run against {1e3 * t_ours:.3f} ms: "
        f"{t_peer / t_ours:.1f}x"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    targets(500 if args.quick else 4000)
    noise(200 if args.quick else 500)
    speed(2000 if args.quick else 10000, 50 if args.quick else 200)


if __name__ == "__main__":
    main()
