"""JAX peers of the engine for ``bench_engine.py``: a fixed-step RK4 port and diffrax.

Optional (``pip install -e '.[bench]'``): jax and diffrax are imported when this module
is, and nowhere else in the package or its tests.  Both peers integrate the same
closed loop as the engine - (1.6) with the drive (4.1) under the continuous saturated
law (4.5), in double precision - vectorized over the batch with ``jax.vmap`` and
compiled with ``jax.jit``.  Neither checks contacts or outcomes (the engine does, at
every step); the benchmark's states stay inside the region, so no run ends early.

The right-hand side is written the way a JAX user would port
:func:`equilibrist.model.dynamics.rhs`: the 3x3 mass matrix of (1.6) solved in closed
form by the same elimination as the engine's kernel (a ``jnp.linalg.solve`` per state is
several times slower under ``vmap`` on a CPU).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

os.environ.setdefault("JAX_ENABLE_X64", "1")
# one CPU device per core, so that the batch can be sharded over both cores as the
# engine's threads are (XLA runs a vmapped while loop on one thread otherwise)
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count() or 1}")

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from equilibrist.params import RobotParams

jax.config.update("jax_enable_x64", True)

__all__ = ["closed_loop", "diffrax_tsit5", "jax_rk4", "versions"]


def versions() -> str:
    return (
        f"jax {jax.__version__}, diffrax {diffrax.__version__}, "
        f"{len(jax.devices())} CPU devices (batch sharded over them)"
    )


def closed_loop(params: RobotParams, gains: np.ndarray) -> Callable:
    """``f(x)`` of (1.6) + (4.1) with u = clip(k . x, -u0, u0) (4.5), one state (6,)."""
    p = params
    b, c, d, e, k = p.b, p.c, p.d, p.e, p.k
    a_pp, a_ap, gR, c1, c2, u0 = p.a_phiphi, p.a_alphaphi, p.g / p.R, p.c1, p.c2, p.u0
    K = jnp.asarray(gains, dtype=jnp.float64)

    def f(x):
        al, be, _, da, db, dp = x[0], x[1], x[2], x[3], x[4], x[5]
        u = jnp.clip(K[0] * al + K[1] * be + K[2] * da + K[3] * db + K[4] * dp, -u0, u0)
        sa, ca = jnp.sin(al), jnp.cos(al)
        one_ca = 1.0 + ca
        A = 2.0 * b * one_ca + c * be * (be + 2.0 * sa) + d
        Cbb = 2.0 * c * one_ca + e
        Bab = k * one_ca + c * be * sa + e
        inertia = b * sa - c * be * ca
        f1 = inertia * (da * da + gR) - 2.0 * c * da * db * (be + sa)
        f2 = (c * be - inertia) * da * da + 2.0 * c * da * db * sa - gR * c * sa
        Q = c1 * u - c2 * dp
        # eliminate phi'' and beta'' (rows 3 and 2 of the mass matrix), then alpha''
        dda = (Cbb * (f1 - a_ap / a_pp * Q) + Bab * f2) / (Cbb * (A - a_ap * a_ap / a_pp) - Bab**2)
        ddb = (f2 + Bab * dda) / Cbb
        ddp = (Q - a_ap * dda) / a_pp
        return jnp.stack([da, db, dp, dda, ddb, ddp])

    return f


def jax_rk4(params: RobotParams, gains: np.ndarray, X0: np.ndarray, duration: float, dt: float):
    """Fixed-step RK4 at ``dt`` over the batch: (final states, compile s, best run s)."""
    f = closed_loop(params, gains)
    n_steps = round(duration / dt)

    def one(x0):
        def body(_, x):
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

        return jax.lax.fori_loop(0, n_steps, body, x0)

    run = jax.jit(jax.vmap(one))
    return _timed(run, X0)


def diffrax_tsit5(
    params: RobotParams,
    gains: np.ndarray,
    X0: np.ndarray,
    duration: float,
    *,
    rtol: float,
    atol: float,
    pcoeff: float,
    icoeff: float,
):
    """diffrax Tsit5 with a PID step controller over the batch.

    Returns (final states, mean accepted steps, compile s, best run s).
    """
    f = closed_loop(params, gains)
    term = diffrax.ODETerm(lambda t, y, args: f(y))
    controller = diffrax.PIDController(rtol=rtol, atol=atol, pcoeff=pcoeff, icoeff=icoeff)

    def one(x0):
        sol = diffrax.diffeqsolve(
            term,
            diffrax.Tsit5(),
            t0=0.0,
            t1=duration,
            dt0=None,
            y0=x0,
            stepsize_controller=controller,
            saveat=diffrax.SaveAt(t1=True),
            max_steps=100_000,
        )
        return sol.ys[-1], sol.stats["num_accepted_steps"]

    run = jax.jit(jax.vmap(one))
    (final, steps), t_compile, t_run = _timed(run, X0)
    return final, float(np.mean(steps)), t_compile, t_run


def _sharded(X0: np.ndarray):
    """The batch split over the CPU devices (rows padded to a multiple of them)."""
    devices = jax.devices()
    n = len(X0)
    pad = (-n) % len(devices)
    X = np.concatenate([X0, np.repeat(X0[-1:], pad, axis=0)]) if pad else X0
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    return jax.device_put(jnp.asarray(X), sharding), n


def _timed(run, X0, repeats: int = 3):
    X0, n = _sharded(np.asarray(X0))
    t0 = time.perf_counter()
    out = jax.block_until_ready(run(X0))
    t_compile = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(run(X0))
        best = min(best, time.perf_counter() - t0)
    out = jax.tree_util.tree_map(lambda a: np.asarray(a)[:n], out)
    return out, t_compile, best
