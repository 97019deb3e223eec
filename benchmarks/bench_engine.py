"""Batched engine against scipy solve_ivp, side by side in one process.

The scipy side is what a user would write: a plain-Python right-hand side for one state
that builds the 3x3 mass matrix of (1.6) and calls ``numpy.linalg.solve``, the saturated
law (4.5), and ``solve_ivp(method="RK45", rtol=1e-6)``.  The engine runs fixed-step RK4
at dt = 1e-3 with all its event and contact checks on.  Both start from the same initial
states (a small tilt, inside the paper-slow controller's region) and their final states
are compared.

Run::

    PYTHONPATH=src python benchmarks/bench_engine.py [--n-engine 20000] [--n-ivp 200]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numba
import numpy as np
from scipy.integrate import solve_ivp

from equilibrist.design.paper import paper_slow_gains
from equilibrist.params import RobotParams
from equilibrist.sim import simulate


def user_rhs(params: RobotParams, gains: np.ndarray, held: list[float] | None = None):
    """The right-hand side a user would write for solve_ivp, one state at a time.

    With ``held`` (a one-element list) the voltage is ``held[0]`` (zero-order hold);
    otherwise the continuous saturated law (4.5).
    """
    p = params
    b, c, d, e, k = p.b, p.c, p.d, p.e, p.k
    a_pp, a_ap, g, R = p.a_phiphi, p.a_alphaphi, p.g, p.R

    def f(t, x):
        al, be, _, da, db, dp = x
        sa, ca = math.sin(al), math.cos(al)
        if held is None:
            u = min(max(gains @ x[[0, 1, 3, 4, 5]], -p.u0), p.u0)
        else:
            u = held[0]
        A = np.array(
            [
                [
                    2 * b * (1 + ca) + c * (be**2 + 2 * be * sa) + d,
                    -(k * (1 + ca) + c * be * sa + e),
                    a_ap,
                ],
                [-(k * (1 + ca) + c * be * sa + e), 2 * c * (1 + ca) + e, 0.0],
                [a_ap, 0.0, a_pp],
            ]
        )
        inertia = b * sa - c * be * ca
        rhs = np.array(
            [
                inertia * (da**2 + g / R) - 2 * c * (be + sa) * da * db,
                (c * be - inertia) * da**2 + 2 * c * da * db * sa - g * c / R * sa,
                p.c1 * u - p.c2 * dp,
            ]
        )
        return np.concatenate([x[3:], np.linalg.solve(A, rhs)])

    return f


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-engine", type=int, default=20000)
    ap.add_argument("--n-ivp", type=int, default=200)
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument(
        "--rate",
        type=float,
        default=None,
        help="control rate, Hz (sampled-data; solve_ivp restarted every sample)",
    )
    args = ap.parse_args()

    p = RobotParams()
    k = paper_slow_gains(p)
    rng = np.random.default_rng(2002)
    X0 = np.zeros((args.n_engine, 6))
    X0[:, 0] = rng.uniform(-0.002, 0.002, args.n_engine)
    X0[:, 3] = rng.uniform(-0.002, 0.002, args.n_engine)
    n_ivp = min(args.n_ivp, args.n_engine)
    steps = round(args.duration / args.dt)
    opts = dict(
        gains=k,
        duration=args.duration,
        dt=args.dt,
        converge_tol=0.0,  # run every trajectory to the end, like solve_ivp
        rate=args.rate,
    )
    print(
        f"scenario: paper-slow gains, {args.duration} s, dt {args.dt} s, "
        f"{'continuous control' if args.rate is None else f'{args.rate:g} Hz ZOH'}"
    )
    print(
        f"machine: {os.cpu_count()} CPUs, numba {numba.__version__}, "
        f"{numba.get_num_threads()} threads"
    )

    t0 = time.perf_counter()
    simulate(p, X0[:2], **opts)  # compile or load the cache
    t_compile = time.perf_counter() - t0
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        batch = simulate(p, X0, **opts)
        best = min(best, time.perf_counter() - t0)
    n = args.n_engine
    eng_per_traj = best / n
    # steps actually taken: a trajectory stops at its first event
    done = np.where(batch.outcome == 0, steps, np.round(batch.t_event / args.dt)).sum()
    print(
        f"engine  : {n} trajectories x {steps} RK4 steps in {best:.3f} s "
        f"(best of 3; first call incl. compile/cache load {t_compile:.2f} s)"
    )
    print(f"          {n / best:,.0f} trajectories/s, {done / best:.3e} trajectory-steps/s")
    print(f"          outcomes {dict((k_, v) for k_, v in batch.counts().items() if v)}")

    t0 = time.perf_counter()
    finals = []
    nfev = 0
    for i in range(n_ivp):
        if args.rate is None:
            sol = solve_ivp(user_rhs(p, k), (0.0, args.duration), X0[i], rtol=1e-6)
            finals.append(sol.y[:, -1])
            nfev += sol.nfev
            continue
        # sampled-data: hold u over each period, restart the integrator at each sample
        held = [0.0]
        f = user_rhs(p, k, held)
        x = X0[i].copy()
        period = 1.0 / args.rate
        for j in range(round(args.duration * args.rate)):
            held[0] = min(max(k @ x[[0, 1, 3, 4, 5]], -p.u0), p.u0)
            sol = solve_ivp(f, (j * period, (j + 1) * period), x, rtol=1e-6)
            x = sol.y[:, -1]
            nfev += sol.nfev
        finals.append(x)
    t_ivp = time.perf_counter() - t0
    ivp_per_traj = t_ivp / n_ivp
    print(
        f"solve_ivp: {n_ivp} trajectories (RK45, rtol 1e-6) in {t_ivp:.3f} s, "
        f"{n_ivp / t_ivp:,.1f} trajectories/s, {nfev / n_ivp:.0f} rhs calls each"
    )

    # compare where the engine ran to the end (it stops at an event; solve_ivp does not)
    ran = batch.outcome[:n_ivp] == 0
    diff = np.abs(np.array(finals) - batch.final_state[:n_ivp])[ran]
    red = [0, 1, 3, 4, 5]
    worst = diff[:, red].max() if ran.any() else 0.0
    print(
        f"agreement: {ran.sum()} of {n_ivp} ran to the end; max |final state difference| "
        f"over the reduced state {worst:.2e}; tolerance 1e-4"
    )
    ratio = ivp_per_traj / eng_per_traj
    print(
        f"speed ratio per trajectory: {ratio:,.0f}x "
        f"(target >= 1000x); trajectory-steps/s target >= 3e7: "
        f"{'met' if done / best >= 3e7 else 'NOT met'}"
    )
    if worst > 1e-4:
        raise SystemExit("final states disagree beyond 1e-4")


if __name__ == "__main__":
    main()
