"""What a run will cost, estimated before it starts: time, memory and disk.

A command that would need more than the machine has - a 10000 x 10000 region slice, a
Monte-Carlo run of 1e8 states, a comparison with 1e8 Python-loop samples - is refused
before any work with the estimate, instead of dying with ``MemoryError`` after hours.
The estimates are conservative orders of magnitude, not promises: the throughput
constants are measured on a 2-core machine (benchmarks/bench_engine.py,
benchmarks/bench_mpc.py) and the available memory and disk are read from the system.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from .errors import ParameterError

__all__ = [
    "DURATION_OPTIONS",
    "ENGINE_STEPS_PER_CORE",
    "LOOP_SECONDS_PER_SAMPLE",
    "MAX_DURATION_OPTION",
    "MAX_WORKERS_PER_CORE",
    "WORKER_MEMORY",
    "Estimate",
    "available_memory",
    "check",
    "check_duration",
    "check_memory",
    "check_options",
    "check_workers",
]

#: Trajectory-steps per second one core of the compiled engine runs (measured 3.5-4e7
#: with event checks and records off; taken low so that estimates err long).
ENGINE_STEPS_PER_CORE = 2.5e7
#: Seconds of Python per control sample per trajectory in simulate_loop, by controller
#: kind: an MPC solve (OSQP, 0.07 ms median) and a batched observer step.
LOOP_SECONDS_PER_SAMPLE = {"mpc": 1.5e-4, "linear": 2e-6}
#: The share of the available memory a run may plan to use.
MEMORY_SHARE = 0.5
#: Memory of one local Dask worker process (Python, numpy, numba, the compiled core,
#: distributed's nanny): 40 MB measured idle, taken high for a working one.
WORKER_MEMORY = 150 * 2**20
#: Local worker processes per core at most: more only share the cores (no run is
#: faster) and multiply the memory.
MAX_WORKERS_PER_CORE = 2
#: Bound of every duration-like option of a command other than ``--duration`` (which
#: the run's step count bounds, :func:`equilibrist.sim.options.plan_run`), s.
MAX_DURATION_OPTION = 3600.0
#: The duration-like options (attribute names of the parsed command line) bounded by
#: :func:`check_options`: a manoeuvre's hold, settle, pulses, ramps and slide, an
#: identification segment, a wait.
DURATION_OPTIONS = ("hold", "settle", "pulse", "ramp", "slide", "segment", "wait")


def available_memory() -> int:
    """Bytes of memory available now (MemAvailable on Linux; physical pages otherwise)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic systems
        return 1 << 40


@dataclass(frozen=True)
class Estimate:
    """The cost of a run: ``seconds`` of work on this machine, ``memory`` and ``disk``
    bytes (what the outputs take)."""

    seconds: float
    memory: int
    disk: int = 0

    def text(self) -> str:
        hours = self.seconds / 3600
        t = f"{hours:.1f} h" if hours >= 1 else f"{self.seconds / 60:.1f} min"
        return f"about {t} of work, {self.memory / 2**30:.2g} GiB of memory"


def _cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def engine_estimate(n_trajectories: int, steps: int, *, bytes_per_trajectory: int = 64) -> Estimate:
    """The engine advancing ``n_trajectories`` for ``steps`` steps on this machine's cores."""
    seconds = n_trajectories * steps / (ENGINE_STEPS_PER_CORE * _cores())
    return Estimate(seconds=seconds, memory=n_trajectories * bytes_per_trajectory)


def check(
    estimate: Estimate,
    *,
    option: str,
    value: object,
    max_hours: float | None,
    out: str | os.PathLike[str] | None = None,
    dask: bool = True,
) -> None:
    """Refuse a run the machine cannot do, naming ``option``, its value and the estimate.

    ``max_hours`` None skips the time check (a Dask cluster of unknown size).

    Raises
    ------
    ParameterError
        If the run would take more than ``max_hours``, more than half the available
        memory, or more disk than is free under ``out``.
    """
    mem = available_memory()
    if estimate.memory > MEMORY_SHARE * mem:
        raise ParameterError(
            f"`{option}` = {value!r} needs {estimate.memory / 2**30:.3g} GiB of memory; "
            f"{mem / 2**30:.3g} GiB are available and a run may plan half: make it smaller "
            "or split it",
            field=option,
            value=value,
        )
    if max_hours is not None and estimate.seconds > max_hours * 3600:
        raise ParameterError(
            f"`{option}` = {value!r} would take {estimate.text()} on {_cores()} cores, more "
            f"than --max-hours = {max_hours:g}: make it smaller"
            + (
                ", raise --max-hours, or run it on a Dask cluster (--scheduler)"
                if dask
                else " or raise --max-hours"
            ),
            field=option,
            value=value,
        )
    if out is not None and estimate.disk:
        existing = next(p for p in (Path(out), *Path(out).parents) if p.exists())
        free = shutil.disk_usage(existing).free
        if estimate.disk > free:
            raise ParameterError(
                f"`{option}` = {value!r} writes about {estimate.disk / 2**30:.3g} GiB of output; "
                f"{free / 2**30:.3g} GiB are free under {str(existing)!r}",
                field=option,
                value=value,
            )


def check_memory(nbytes: float, *, what: str, field: str, value: object) -> None:
    """Refuse work that plans more than :data:`MEMORY_SHARE` of the available memory,
    saying ``what`` needs how much (``what``: e.g. "`x0` holds 200,000,000 initial
    states")."""
    mem = available_memory()
    if nbytes > MEMORY_SHARE * mem:
        raise ParameterError(
            f"{what}: that needs about {nbytes / 2**30:.3g} GiB of memory; "
            f"{mem / 2**30:.3g} GiB are available and a run may plan half: make it smaller "
            "or split it",
            field=field,
            value=value,
        )


def check_workers(workers: object, *, option: str = "workers") -> None:
    """Refuse a local Dask cluster of more processes than :data:`MAX_WORKERS_PER_CORE`
    per core, or than the memory holds (:data:`WORKER_MEMORY` each)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        return  # not a count: each command names what it allows
    cores = _cores()
    limit = MAX_WORKERS_PER_CORE * cores
    need = workers * WORKER_MEMORY
    if workers > limit:
        raise ParameterError(
            f"`{option}` = {workers} would start {workers} worker processes on {cores} "
            f"core(s), about {need / 2**30:.2g} GiB of memory, and run no faster than "
            f"{cores}: give at most {limit} ({MAX_WORKERS_PER_CORE} per core), or a Dask "
            "cluster (--scheduler) for more",
            field=option,
            value=workers,
        )
    check_memory(need, what=f"`{option}` = {workers} worker processes", field=option, value=workers)


def check_duration(name: str, value: object, *, limit: float = MAX_DURATION_OPTION) -> None:
    """Refuse a duration-like option that is not a finite number in [0, ``limit``] s."""
    import math

    if value is None:
        return
    ok = (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and 0 <= value <= limit
    )
    if not ok:
        raise ParameterError(
            f"`{name}` must be a duration in [0, {limit:g}] s: {value!r}",
            field=name,
            value=value,
        )


def check_options(args: object) -> None:
    """The limits every command shares, checked on its parsed options before any work:
    each of :data:`DURATION_OPTIONS` within :data:`MAX_DURATION_OPTION`, ``--workers``
    within the machine (:func:`check_workers`)."""
    for name in DURATION_OPTIONS:
        check_duration(f"--{name}", getattr(args, name, None))
    check_workers(getattr(args, "workers", None), option="--workers")
