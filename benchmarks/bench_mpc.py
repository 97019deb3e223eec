"""MPC solve time per control step against the 200 Hz sample period (5 ms).

Runs the OSQP-based :class:`equilibrist.design.MPCController` (horizon 50) in the
closed loop on the nonlinear model at 200 Hz from four initial tilts for 20 s each and
prints the median, p99 (wall clock) and p99 (CPU time of the solving thread) of the
per-step solve time, beside the 5 ms budget and python-control's LQR law evaluation as
the cheapest peer.  Exits non-zero if the median or the CPU-time p99 exceeds the period.

Run::

    PYTHONPATH=src python benchmarks/bench_mpc.py
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

from equilibrist import RobotParams
from equilibrist.design import dlqr
from equilibrist.sim import Sampling, simulate_loop
from equilibrist.sim.mpc import MPCController


def main() -> int:
    p = RobotParams()
    rate = 200.0
    x0 = np.zeros((4, 6))
    x0[:, 0] = [0.005, 0.01, 0.02, 0.03]
    mpc = MPCController(p, rate=rate)
    t0 = time.perf_counter()
    batch = simulate_loop(p, x0, mpc, duration=20.0, sampling=Sampling(dt=5e-3, rate=rate))
    wall = time.perf_counter() - t0
    t = mpc.timing()
    k = dlqr(p, rate=rate).gains
    X = np.random.default_rng(0).normal(size=(10000, 5)) * 0.01
    t1 = time.perf_counter()
    for x in X:
        np.clip(k @ x, -p.u0, p.u0)
    lqr_step = (time.perf_counter() - t1) / len(X)
    period = 1.0 / rate
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    print(
        f"closed loop: {len(batch)} runs x {20.0 * rate:.0f} steps in {wall:.2f} s; "
        f"outcomes {batch.counts()}"
    )
    print(
        f"MPC (horizon {mpc.horizon}, OSQP): {t['n']} solves; median {t['median'] * 1e3:.3f} ms, "
        f"p99 wall {t['p99'] * 1e3:.3f} ms, p99 CPU {t['cpu_p99'] * 1e3:.3f} ms; "
        f"budget {period * 1e3:.1f} ms -> median uses {t['median'] / period:.1%} of the period"
    )
    print(f"failed solves (LQR fallback): {mpc.fallbacks}")
    print(f"saturated dLQR law, for comparison: {lqr_step * 1e6:.2f} us per step")
    ok = t["median"] < period and t["cpu_p99"] < period
    print("within the 200 Hz period:", "yes" if ok else "NO")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
