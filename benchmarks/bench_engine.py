"""Batched engine against scipy solve_ivp, side by side in one process.

The scipy side is what a user would write: a plain-Python right-hand side for one state
that builds the 3x3 mass matrix of (1.6) and calls ``numpy.linalg.solve``, the saturated
law (4.5), and ``solve_ivp(method="RK45", rtol=1e-6)``.  The engine runs fixed-step RK4
with all its event and contact checks on.  Both start from the same initial states (a
small tilt, inside the paper-slow controller's region) and run every trajectory to the
end (``converge_tol=0``).  Three comparisons:

(a) continuous control, engine at ``--dt`` (1e-3 s);
(b) continuous control, engine at the coarsest dt of a ladder whose final states agree
    with a tight reference (DOP853, rtol 1e-12, atol 1e-14) at least as well as
    solve_ivp's do (matched accuracy); both errors are printed;
(c) sampled-data control with zero-order hold at 1 kHz and 200 Hz: the engine holds u
    over each period; solve_ivp has to be restarted at every sample (what a user has
    to do, since the voltage jumps there);
(d) error-controlled steps (``Sampling(method="tsit5")``) on the paper-slow and LQR
    loops, 5 s, 8192 trajectories: the engine against diffrax's Tsit5 with a PID step
    controller (rtol 1e-6, atol 1e-9) and a JAX fixed-step RK4 port, both vmapped over
    the batch and sharded over the cores (``peers_jax.py``; optional: ``pip install
    -e '.[bench]'``), and solve_ivp, on the same states, each final-state error against
    DOP853 (rtol 1e-12) printed beside its time; "matched accuracy" is the engine's
    loosest rtol whose error is no worse than diffrax's.
(e) fixed costs: one trajectory of one step (what a call costs before stepping), 8192
    trajectories of one step less the stepping (what a trajectory costs: lane load,
    final check, store), 64 trajectories over 0.1 s; solve_ivp beside each.

Timings are best of 3 on both sides (other jobs may share the machine; its load
average is printed).  Final states are compared over the reduced state (alpha, beta,
alpha', beta', phi').

Run::

    PYTHONPATH=src python benchmarks/bench_engine.py            # ~3 min (with the peers)
    PYTHONPATH=src python benchmarks/bench_engine.py --quick    # < 1 min
"""

from __future__ import annotations

import argparse
import math
import os
import time
import warnings
from collections.abc import Callable

import numba
import numpy as np
from scipy.integrate import solve_ivp

from equilibrist.design.paper import paper_slow_gains
from equilibrist.errors import CoarseStepWarning
from equilibrist.params import RobotParams
from equilibrist.registry import design_gains
from equilibrist.sim import Convergence, Sampling, simulate

REDUCED = [0, 1, 3, 4, 5]
#: dt ladder for the matched-accuracy run, coarse to fine.
DT_LADDER = (
    0.25,
    0.2,
    0.125,
    0.1,
    0.0625,
    0.05,
    0.04,
    0.025,
    0.02,
    0.0125,
    0.01,
    0.008,
    0.005,
    0.004,
    0.0025,
    0.002,
    0.001,
)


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


def ivp_run(
    p: RobotParams,
    k: np.ndarray,
    x0: np.ndarray,
    t_stop: float,
    rate: float | None,
    **ivp_kw,
) -> tuple[np.ndarray, int]:
    """State at ``t_stop`` and rhs calls of one solve_ivp trajectory.

    Sampled-data control (``rate``) restarts the integrator at every sample, the voltage
    held over each period (zero-order hold).
    """
    if rate is None:
        sol = solve_ivp(user_rhs(p, k), (0.0, t_stop), x0, **ivp_kw)
        return sol.y[:, -1], sol.nfev
    held = [0.0]
    f = user_rhs(p, k, held)
    x = x0.copy()
    period = 1.0 / rate
    nfev = 0
    j = 0
    while j * period < t_stop - 1e-12:
        held[0] = min(max(k @ x[REDUCED], -p.u0), p.u0)
        sol = solve_ivp(f, (j * period, min((j + 1) * period, t_stop)), x, **ivp_kw)
        x = sol.y[:, -1]
        nfev += sol.nfev
        j += 1
    return x, nfev


def ivp_set(
    p: RobotParams, k: np.ndarray, X0: np.ndarray, t_stop: np.ndarray, rate: float | None, **kw
) -> tuple[np.ndarray, float]:
    """:func:`ivp_run` over a set: final states and mean rhs calls."""
    res = [ivp_run(p, k, X0[i], float(t_stop[i]), rate, **kw) for i in range(len(t_stop))]
    return np.array([r[0] for r in res]), float(np.mean([r[1] for r in res]))


def best_of(n: int, fn: Callable[[], object]) -> tuple[float, object]:
    """Best wall time of ``n`` calls and the last result."""
    best, out = math.inf, None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def best_cpu(n: int, fn: Callable[[], object]) -> float:
    """Least process CPU time (all threads) of ``n`` calls."""
    best = math.inf
    for _ in range(n):
        c0 = time.process_time()
        fn()
        best = min(best, time.process_time() - c0)
    return best


def steps_done(batch, steps: int, dt: float) -> float:
    """Steps actually taken: a trajectory stops at its first event."""
    return float(np.where(batch.outcome == 0, steps, np.round(batch.t_event / dt)).sum())


def max_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.asarray(a)[:, REDUCED] - np.asarray(b)[:, REDUCED]).max())


def engine_line(n: int, steps: int, dt: float, t: float, batch) -> float:
    done = steps_done(batch, steps, dt)
    counts = ", ".join(f"{name} {c}" for name, c in batch.counts().items() if c)
    print(
        f"  engine    : {n} x {steps} RK4 steps (dt {dt:g}) in {t:.3f} s: "
        f"{n / t:,.0f} trajectories/s, {done / t:.3e} trajectory-steps/s ({counts})"
    )
    return done / t


def stop_times(batch, duration: float, n: int) -> np.ndarray:
    """Where solve_ivp stops: the engine's event time, or the end.

    A trajectory that falls is stopped by the engine at the event; solve_ivp is run to
    the same time so both do the same work and their states are compared there.
    """
    return np.where(batch.outcome[:n] == 0, duration, batch.t_event[:n])


def agreement(batch, ivp_final: np.ndarray, n: int) -> float:
    diff = max_err(ivp_final, batch.final_state[:n])
    ran = int(np.count_nonzero(batch.outcome[:n] == 0))
    print(
        f"  |engine - solve_ivp| at the stop time, max over the reduced state: {diff:.2e} "
        f"({ran} of {n} ran to the end, the rest compared at the engine's event time)"
    )
    return diff


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller sets, < 30 s")
    ap.add_argument("--n-engine", type=int, default=None, help="engine batch (20000)")
    ap.add_argument("--n-ivp", type=int, default=None, help="solve_ivp set, continuous (100)")
    ap.add_argument("--n-zoh", type=int, default=None, help="solve_ivp set, sampled (4)")
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--n-adaptive", type=int, default=None, help="batch of (d) (8192)")
    ap.add_argument("--no-adaptive", action="store_true", help="skip (d)")
    args = ap.parse_args()
    n_eng = args.n_engine or (4000 if args.quick else 20000)
    n_ivp = min(args.n_ivp or (20 if args.quick else 100), n_eng)
    n_zoh = min(args.n_zoh or (1 if args.quick else 4), n_eng)
    T, dt = args.duration, args.dt
    steps = round(T / dt)

    p = RobotParams()
    k = paper_slow_gains(p)
    rng = np.random.default_rng(2002)
    X0 = np.zeros((n_eng, 6))
    X0[:, 0] = rng.uniform(-0.002, 0.002, n_eng)
    X0[:, 3] = rng.uniform(-0.002, 0.002, n_eng)
    opts = {"gains": k, "duration": T, "convergence": Convergence(tol=0.0)}

    print(
        f"scenario: paper-slow gains, {T:g} s, |alpha0|, |alpha0'| <= 0.002, contact and "
        f"event checks on; timings best of 3"
    )
    t0 = time.perf_counter()
    simulate(p, X0[:2], sampling=Sampling(dt=dt), **opts)  # compile or load the cache
    t_compile = time.perf_counter() - t0
    print(
        f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (1 min), "
        f"numba {numba.__version__}, {numba.get_num_threads()} threads, threading layer "
        f"{numba.threading_layer()}; first engine call (compile or cache load) "
        f"{t_compile:.2f} s"
    )
    rates: list[float] = []

    # (a) continuous control at dt
    print(f"\n(a) continuous control, engine dt {dt:g} s")
    t_eng, batch = best_of(3, lambda: simulate(p, X0, sampling=Sampling(dt=dt), **opts))
    rates.append(engine_line(n_eng, steps, dt, t_eng, batch))
    stop = stop_times(batch, T, n_ivp)
    t_ivp, (ivp_final, nfev) = best_of(3, lambda: ivp_set(p, k, X0, stop, None, rtol=1e-6))
    print(
        f"  solve_ivp : {n_ivp} trajectories (RK45, rtol 1e-6) in {t_ivp:.3f} s: "
        f"{n_ivp / t_ivp:,.1f} trajectories/s, {nfev:.0f} rhs calls each"
    )
    ratio_a = (t_ivp / n_ivp) / (t_eng / n_eng)
    diff_a = agreement(batch, ivp_final, n_ivp)
    print(f"  speed ratio per trajectory: {ratio_a:,.0f}x")

    # (b) matched accuracy
    print("\n(b) continuous control, matched accuracy against DOP853 rtol 1e-12 atol 1e-14")
    ref, _ = ivp_set(p, k, X0, stop, None, method="DOP853", rtol=1e-12, atol=1e-14)
    err_ivp = max_err(ivp_final, ref)
    err_dt = max_err(batch.final_state[:n_ivp], ref)
    chosen, err_eng = dt, err_dt
    for cand in DT_LADDER:
        if abs(round(T / cand) * cand - T) > 1e-9 * T or cand <= dt:
            continue
        with warnings.catch_warnings():  # coarse on purpose: the ladder looks for the limit
            warnings.simplefilter("ignore", CoarseStepWarning)
            try:
                trial = simulate(p, X0[:n_ivp], sampling=Sampling(dt=cand), **opts)
            except ValueError:  # refused: RK4 unstable at this step
                continue
        if not np.array_equal(trial.outcome, batch.outcome[:n_ivp]):
            continue
        e = max_err(trial.final_state, ref)
        if e <= err_ivp:
            chosen, err_eng = cand, e
            break
    print(
        f"  final-state error vs reference: solve_ivp RK45 rtol 1e-6 {err_ivp:.2e}; "
        f"engine dt {chosen:g} s {err_eng:.2e} (coarsest of {DT_LADDER[0]:g} ... {dt:g} s "
        f"within solve_ivp's error); engine dt {dt:g} s {err_dt:.2e}"
    )
    steps_b = round(T / chosen)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CoarseStepWarning)
        t_b, batch_b = best_of(3, lambda: simulate(p, X0, sampling=Sampling(dt=chosen), **opts))
    engine_line(n_eng, steps_b, chosen, t_b, batch_b)
    ratio_b = (t_ivp / n_ivp) / (t_b / n_eng)
    print(f"  speed ratio per trajectory at matched accuracy: {ratio_b:,.0f}x")

    # (c) sampled-data control, zero-order hold
    ratios_c = []
    for rate in (1000.0, 200.0):
        print(f"\n(c) sampled-data control at {rate:g} Hz (zero-order hold), engine dt {dt:g} s")
        zoh = Sampling(dt=dt, rate=rate)
        t_e, bz = best_of(3, lambda s=zoh: simulate(p, X0, sampling=s, **opts))
        rates.append(engine_line(n_eng, steps, dt, t_e, bz))
        nz = n_zoh if rate >= 1000.0 else 2 * n_zoh
        stop_z = stop_times(bz, T, nz)
        t_i, (fz, nfev_z) = best_of(
            3, lambda rate=rate, s_=stop_z: ivp_set(p, k, X0, s_, rate, rtol=1e-6)
        )
        print(
            f"  solve_ivp : {nz} trajectories, restarted at each of up to {round(T * rate)} "
            f"samples (RK45, rtol 1e-6), in {t_i:.3f} s: {nz / t_i:,.2f} trajectories/s, "
            f"{nfev_z:.0f} rhs calls each"
        )
        agreement(bz, fz, nz)
        ratio = (t_i / nz) / (t_e / n_eng)
        ratios_c.append(ratio)
        print(f"  speed ratio per trajectory: {ratio:,.0f}x")

    print(
        f"\nsummary: trajectory-steps/s at dt {dt:g}: "
        f"{', '.join(f'{r:.2e}' for r in rates)} (continuous, 1 kHz, 200 Hz; target >= 3e7)"
    )
    print(
        f"         per-trajectory speed vs solve_ivp: (a) {ratio_a:,.0f}x, "
        f"(b) {ratio_b:,.0f}x, (c) 1 kHz {ratios_c[0]:,.0f}x, 200 Hz {ratios_c[1]:,.0f}x "
        f"(target >= 1000x); load average now {os.getloadavg()[0]:.2f}"
    )
    fixed_cost_section(p, k)
    if not args.no_adaptive:
        adaptive_section(p, args)
    if diff_a > 1e-4:
        raise SystemExit("final states disagree beyond 1e-4")


def _per_call(fn: Callable[[], object], reps: int) -> float:
    """Best over 5 rounds of the mean wall time of ``reps`` calls, s."""
    fn()
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps)
    return best


def fixed_cost_section(p: RobotParams, k: np.ndarray) -> None:
    """(e) What a call costs before any stepping: one trajectory of one step (the
    per-call cost: validation, the coarse-step check, set-up, the result), a batch of one
    step less the stepping (the per-trajectory cost: lane load, final check, store), and
    a short run; solve_ivp beside each (its per-call cost is per trajectory)."""
    dt = 1e-3
    conv = Convergence(tol=0.0)
    samp = Sampling(dt=dt)
    x1 = np.array([1e-3, 0, 0, 0, 0, 0])
    print("\n(e) fixed costs (continuous control, dt 1 ms, paper-slow; best of 5 rounds)")

    def eng(n: int, steps: int) -> Callable[[], object]:
        X = np.tile(x1, (n, 1))
        return lambda: simulate(p, X, gains=k, duration=steps * dt, sampling=samp, convergence=conv)

    call = _per_call(eng(1, 1), 400)
    f = user_rhs(p, k)
    ivp_call = _per_call(lambda: solve_ivp(f, (0.0, dt), x1, rtol=1e-6), 400)
    print(
        f"  one trajectory, one step: engine {call * 1e6:.0f} us a call, "
        f"solve_ivp {ivp_call * 1e6:.0f} us ({ivp_call / call:.1f}x)"
    )
    n = 8192
    one = _per_call(eng(n, 1), 20)
    two = _per_call(eng(n, 2), 20)
    per_traj = (one - (two - one) - call) / n
    print(
        f"  {n} trajectories, one step: {one * 1e3:.2f} ms a call; per trajectory "
        f"{per_traj * 1e6:.2f} us before stepping, {(two - one) / n * 1e9:.0f} ns a step "
        f"(one step of solve_ivp: {ivp_call * 1e6:.0f} us a trajectory)"
    )
    short = _per_call(eng(64, 100), 50)
    ivp_short = _per_call(lambda: solve_ivp(f, (0.0, 100 * dt), x1, rtol=1e-6), 20)
    print(
        f"  64 trajectories, 0.1 s: engine {short * 1e3:.2f} ms a call, solve_ivp "
        f"{64 * ivp_short * 1e3:.1f} ms for the 64 ({64 * ivp_short / short:,.0f}x)"
    )


#: rtol ladder of the engine's matched-accuracy run, loose to tight (atol = rtol / 1000).
RTOL_LADDER = (1e-5, 5e-6, 2e-6, 1e-6, 5e-7, 2e-7, 1e-7, 5e-8, 2e-8, 1e-8)


def adaptive_section(p: RobotParams, args: argparse.Namespace) -> None:
    """(d): error-controlled steps against diffrax, a JAX RK4 port and solve_ivp."""
    n = args.n_adaptive or (2048 if args.quick else 8192)
    n_ref = 16 if args.quick else 48
    n_ivp = 8 if args.quick else 24
    T = args.duration
    rng = np.random.default_rng(2002)
    X0 = np.zeros((n, 6))
    X0[:, 0] = rng.uniform(-0.002, 0.002, n)
    X0[:, 3] = rng.uniform(-0.002, 0.002, n)
    opts = {"duration": T, "convergence": Convergence(tol=0.0)}
    try:
        import peers_jax
    except ImportError as err:
        peers_jax = None
        print(f"\n(d) JAX peers skipped ({err}; pip install -e '.[bench]')")
    else:
        print(f"\n(d) peers: {peers_jax.versions()}")
    print(
        f"    {n} trajectories, {T:g} s, continuous control, same states (|alpha0|, "
        f"|alpha0'| <= 0.002); error = max |x - x_ref| over the reduced state of the first "
        f"{n_ref}, x_ref from DOP853 rtol 1e-12 atol 1e-14; times best of 3"
    )
    summary = []
    rk4_summary = []
    for name in ("paper-slow", "lqr"):
        k = design_gains(name, p)
        ref, _ = ivp_set(
            p, k, X0[:n_ref], np.full(n_ref, T), None, method="DOP853", rtol=1e-12, atol=1e-14
        )
        rows: list[tuple[str, float, float, str]] = []

        def engine(s: Sampling, k=k, ref=ref):
            t, b = best_of(3, lambda: simulate(p, X0, gains=k, sampling=s, **opts))
            return t, b, max_err(b.final_state[:n_ref], ref)

        t_rk4, _b, e = engine(Sampling(dt=1e-3))
        rows.append(("engine RK4, dt 1 ms", t_rk4 / n, e, f"{round(T / 1e-3)}"))
        t_ts, b_ts, e_ts = engine(Sampling(method="tsit5"))
        acc, rej = b_ts.steps.mean(axis=0)
        rows.append(
            (
                "engine Tsit5, rtol 1e-6 atol 1e-9",
                t_ts / n,
                e_ts,
                f"{acc:.1f} (+{rej:.1f} rejected)",
            )
        )
        # solve_ivp on the first n_ivp of the reference's states (it is slow)
        t_ivp, (fin_ivp, nfev) = best_of(
            1, lambda k=k: ivp_set(p, k, X0, np.full(n_ivp, T), None, rtol=1e-6, atol=1e-9)
        )
        e_ivp = max_err(fin_ivp, ref[:n_ivp])
        rows.append(
            ("scipy solve_ivp RK45, rtol 1e-6 atol 1e-9", t_ivp / n_ivp, e_ivp, f"{nfev / 6:.0f}")
        )
        t_dfx = e_dfx = math.nan
        if peers_jax is not None:
            fin, steps, _, t_dfx, _ = peers_jax.diffrax_tsit5(
                p, k, X0, T, rtol=1e-6, atol=1e-9, pcoeff=0.0, icoeff=1.0
            )
            e_dfx = max_err(fin[:n_ref], ref)
            rows.append(("diffrax Tsit5 + PIDController, rtol 1e-6 atol 1e-9", t_dfx / n, e_dfx,
                         f"{steps:.1f}"))  # fmt: skip
            fin, steps_x, _, t_dfx_x, _ = peers_jax.diffrax_tsit5(
                p, k, X0, T, rtol=1e-6, atol=1e-9, pcoeff=0.0, icoeff=1.0, fast_sincos=True
            )
            e_dfx_x = max_err(fin[:n_ref], ref)
            rows.append(("diffrax Tsit5, sharded, hand-vectorized sin/cos (expert)", t_dfx_x / n,
                         e_dfx_x, f"{steps_x:.1f}"))  # fmt: skip
            fin, _, t_jr, _ = peers_jax.jax_rk4(p, k, X0, T, 1e-3)
            rows.append(("JAX RK4 port, dt 1 ms", t_jr / n, max_err(fin[:n_ref], ref),
                         f"{round(T / 1e-3)}"))  # fmt: skip
            fin, _, t_jx, cpu_jx = peers_jax.jax_rk4(p, k, X0, T, 1e-3, expert=True)
            rows.append(("JAX RK4 port, expert (arrays of the batch, vectorized sin/cos)",
                         t_jx / n, max_err(fin[:n_ref], ref), f"{round(T / 1e-3)}"))  # fmt: skip
            cpu_rk4 = best_cpu(3, lambda k=k: simulate(p, X0, gains=k, sampling=Sampling(), **opts))
            rk4_summary.append((name, cpu_jx / cpu_rk4, t_jx / t_rk4))
            # matched accuracy: the loosest engine tolerance as accurate as each diffrax
            for label, e_peer, t_peer in (
                ("diffrax", e_dfx, t_dfx),
                ("expert diffrax", e_dfx_x, t_dfx_x),
            ):
                for rtol in RTOL_LADDER:
                    s = Sampling(method="tsit5", rtol=rtol, atol=rtol * 1e-3)
                    trial = simulate(p, X0[:n_ref], gains=k, sampling=s, **opts)
                    if max_err(trial.final_state, ref) <= e_peer:
                        break
                t_m, b_m, e_m = engine(s)
                rows.append((f"engine Tsit5 at the accuracy of {label}, rtol {rtol:g}", t_m / n,
                             e_m, f"{b_m.steps[:, 0].mean():.1f}"))  # fmt: skip
                summary.append((name, label, t_peer / t_m, e_m, e_peer))
        print(f"\n  {name}:")
        print("  | run | us per trajectory | final-state error | steps |")
        print("  |---|---:|---:|---:|")
        for label, t_per, err, steps in rows:
            print(f"  | {label} | {t_per * 1e6:,.2f} | {err:.2e} | {steps} |")
    for name, label, ratio, e_m, e_dfx in summary:
        print(
            f"  {name}: engine at matched accuracy ({e_m:.2e} <= {label} {e_dfx:.2e}) is "
            f"{ratio:.2f}x faster per trajectory than {label} (target >= 2x)"
        )
    for name, cpu_ratio, wall_ratio in rk4_summary:
        print(
            f"  {name}: engine RK4 against the expert JAX RK4 port: {cpu_ratio:.2f}x in CPU "
            f"time, {wall_ratio:.2f}x in wall time (target >= 1.5x)"
        )
    print(f"  load average now {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
