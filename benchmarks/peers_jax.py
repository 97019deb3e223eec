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

__all__ = ["closed_loop", "diffrax_tsit5", "jax_rk4", "sincos", "versions"]

# sin/cos as the engine computes them (Cody-Waite reduction by pi/2, fdlibm's kernels),
# written with jnp.where so that XLA vectorizes it: what an expert writes when XLA's own
# sin and cos turn out to be the cost
_PIO2 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def sincos(x):
    """(sin x, cos x), branch-free, for |x| <= 1e5 (the engine's ``sincos_fast``)."""
    n = jnp.floor(x * 6.36619772367581382433e-01 + 0.5)
    r = ((x - n * _PIO2[0]) - n * _PIO2[1]) - n * _PIO2[2]
    z = r * r
    s = r + z * r * (_S[0] + z * (_S[1] + z * (_S[2] + z * (_S[3] + z * (_S[4] + z * _S[5])))))
    w = z * z
    q = z * (_C[0] + z * (_C[1] + z * _C[2])) + w * w * (_C[3] + z * (_C[4] + z * _C[5]))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * q)
    quad = n - 4.0 * jnp.floor(n * 0.25)
    odd = (quad == 1.0) | (quad == 3.0)
    sn = jnp.where(odd, c, s)
    cs = jnp.where(odd, s, c)
    sn = jnp.where(quad >= 2.0, -sn, sn)
    cs = jnp.where((quad == 1.0) | (quad == 2.0), -cs, cs)
    return sn, cs


def versions() -> str:
    return (
        f"jax {jax.__version__}, diffrax {diffrax.__version__}, "
        f"{len(jax.devices())} CPU devices (batch sharded over them)"
    )


def closed_loop(params: RobotParams, gains: np.ndarray, *, fast_sincos: bool = False) -> Callable:
    """``f(x)`` of (1.6) + (4.1) with u = clip(k . x, -u0, u0) (4.5), one state (6,)
    (or a batch of them, shape (6, N)); ``fast_sincos``: :func:`sincos`, not jnp's."""
    p = params
    b, c, d, e, k = p.b, p.c, p.d, p.e, p.k
    a_pp, a_ap, gR, c1, c2, u0 = p.a_phiphi, p.a_alphaphi, p.g / p.R, p.c1, p.c2, p.u0
    K = jnp.asarray(gains, dtype=jnp.float64)

    def f(x):
        al, be, _, da, db, dp = x[0], x[1], x[2], x[3], x[4], x[5]
        u = jnp.clip(K[0] * al + K[1] * be + K[2] * da + K[3] * db + K[4] * dp, -u0, u0)
        sa, ca = sincos(al) if fast_sincos else (jnp.sin(al), jnp.cos(al))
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


def jax_rk4(
    params: RobotParams,
    gains: np.ndarray,
    X0: np.ndarray,
    duration: float,
    dt: float,
    *,
    expert: bool = False,
):
    """Fixed-step RK4 at ``dt`` over the batch: (final states, compile s, best run s,
    best run CPU s).

    ``expert``: the batch as six arrays (structure of arrays, each operation one
    vectorized loop over the batch), :func:`sincos`, four steps unrolled per loop trip.
    """
    f = closed_loop(params, gains, fast_sincos=expert)
    n_steps = round(duration / dt)
    if expert:

        def body(_, x):
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

        def soa(X):
            return jax.lax.fori_loop(0, n_steps, body, X.T, unroll=4).T

        return _timed(jax.jit(soa), X0)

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
    fast_sincos: bool = False,
):
    """diffrax Tsit5 with a PID step controller over the batch (``fast_sincos``: the
    expert's version, with :func:`sincos`).

    Returns (final states, mean accepted steps, compile s, best run s, best run CPU s).
    """
    f = closed_loop(params, gains, fast_sincos=fast_sincos)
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
    (final, steps), t_compile, t_run, cpu = _timed(run, X0)
    return final, float(np.mean(steps)), t_compile, t_run, cpu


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
    best = cpu = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        out = jax.block_until_ready(run(X0))
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    out = jax.tree_util.tree_map(lambda a: np.asarray(a)[:n], out)
    return out, t_compile, best, cpu
