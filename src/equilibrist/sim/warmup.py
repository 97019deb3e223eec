"""Compile the stepping core ahead of the first run that needs it, and say so.

After an install (or an edit of the kernel) numba compiles each worker of the core on
its first call: the RK4 worker on the calling thread (small calls) and the one per
thread (large calls), and the same pair for Tsit5.  :func:`prepare` compiles the pairs a
command is about to use before it starts its work, with one progress line that says
what it compiles and one with the time it took; on a machine with more than one core
the two workers of a method compile at the same time, the one-per-thread worker in a
second process that leaves it in numba's disk cache for this one to load (each compile
is single-threaded).  Later runs find both in the cache and print nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from .kernel import SERIAL_BELOW, SERIAL_WORK, compiled_ready

__all__ = ["compile_worker", "prepare"]

_STEPS = {"rk4": "RK4", "tsit5": "error-controlled Tsit5"}


def compile_worker(method: str, parallel: bool) -> None:
    """Compile (or load) one worker by running a small batch through the engine, with
    the array types of every real call."""
    from ..design.paper import paper_slow_gains
    from ..params import RobotParams
    from .engine import simulate
    from .options import Sampling

    p = RobotParams()
    n = 2 * SERIAL_BELOW if parallel else 1
    dt = 1e-3
    # enough trajectory-steps for the thread pool (SERIAL_WORK; a Tsit5 step counts for
    # 16 grid steps), a few ms of stepping: the trajectories converge early
    steps = (16 if method == "tsit5" else 1) * (SERIAL_WORK // n + 1) if parallel else 1
    x0 = np.zeros((n, 6))
    x0[:, 0] = 1e-3
    simulate(
        p,
        x0,
        gains=paper_slow_gains(p),
        duration=steps * dt,
        sampling=Sampling(dt=dt, method=method),
    )


def _compile_elsewhere(method: str) -> subprocess.Popen | None:
    """The one-per-thread worker of ``method`` compiled by a second process (None when
    there is a single core)."""
    if (os.cpu_count() or 1) < 2:
        return None
    code = f"from equilibrist.sim.warmup import compile_worker; compile_worker({method!r}, True)"
    try:
        return subprocess.Popen(
            [sys.executable, "-c", code],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
        )
    except OSError:
        return None


def prepare(
    methods: Sequence[str] = ("rk4",),
    *,
    parallel: bool = True,
    say: Callable[[str], None] | None = None,
) -> float:
    """Compile the workers of ``methods`` that are not compiled yet (in this process or
    fresh in numba's disk cache), before a command's work; returns the seconds spent.

    ``parallel``: the one-per-thread worker too (a command that may run large batches).
    ``say`` gets the progress lines (nothing is said when all is compiled already).
    """
    todo = [
        (m, par)
        for m in methods
        for par in ((False, True) if parallel else (False,))
        if not compiled_ready(2 * SERIAL_BELOW if par else 1, m)
    ]
    if not todo:
        return 0.0
    what = " and ".join(_STEPS[m] for m in dict.fromkeys(m for m, _ in todo))
    if say is not None:
        say(
            f"compiling the simulation core for {what} steps, once after an install "
            "(about 20-60 s; later runs load it from numba's cache) ..."
        )
    t0 = time.perf_counter()
    for method in dict.fromkeys(m for m, _ in todo):
        pair = [par for m, par in todo if m == method]
        child = _compile_elsewhere(method) if pair == [False, True] else None
        for par in pair:
            if par and child is not None:
                child.wait()  # then this loads what the other process compiled
            compile_worker(method, par)
    spent = time.perf_counter() - t0
    if say is not None:
        say(f"compiled the simulation core in {spent:.0f} s")
    return spent
