"""Chunked, resumable, optionally distributed evaluation of closed-loop outcomes.

A region computation is a long list of initial states, each simulated to an outcome
class by the compiled engine (:func:`equilibrist.sim.simulate`).  The list is cut into
chunks of about a second of work.  Each finished chunk is written to the output folder at
once (atomically) into a sub-folder named after a fingerprint of the whole run (config,
states, chunk size), beside a manifest holding the full fingerprint.  An interrupted run
resumes where it stopped and gives bit-for-bit the same result as an uninterrupted one;
runs with other options use other sub-folders, so one output folder can hold many.  Chunks
run in this process (numba threads) or on a Dask cluster, which sends back only the
outcome labels (int8).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..analysis.camera import MeasurementErrors
from ..errors import OutputError, ParameterError
from ..fileio import atomic_write_bytes, make_folder, render
from ..params import RobotParams
from ..sim.options import Convergence, Limits, Sampling

__all__ = [
    "MAX_STATES",
    "ProgressBar",
    "RowInputs",
    "RunConfig",
    "evaluate",
    "run_folder",
    "steps_per_second_estimate",
]

#: Most initial states one computation may ask for (the states alone take 48 bytes
#: each; 1e8 is 4.8 GB and, at 1e4 steps each, days of work on a workstation).
MAX_STATES = 10**8
#: Seconds to wait for a Dask scheduler before giving up.
SCHEDULER_TIMEOUT = 10.0
#: Length of the fingerprint prefix naming a run's chunk sub-folder.
_RUN_ID_LENGTH = 12

#: Throughput assumed for sizing chunks before anything was measured: trajectory-steps
#: per second per core of the compiled engine (measured ~1e7 on this project's 2-core
#: reference machine; see benchmarks/bench_engine.py).  Only chunk sizes depend on it.
_STEPS_PER_SECOND_PER_CORE = 1.0e7

_MANIFEST = "manifest.json"


def steps_per_second_estimate(cores: int) -> float:
    """The engine throughput used to size chunks, trajectory-steps/s."""
    return _STEPS_PER_SECOND_PER_CORE * max(1, cores)


@dataclass(frozen=True)
class RunConfig:
    """Everything that decides the outcome of one initial state.

    Attributes
    ----------
    params
        The robot.
    gains
        Voltage gains k1..k5 of (4.3) (the saturated law (4.5)).
    duration
        Simulation horizon, s.
    sampling, limits, convergence, errors
        The option groups of :func:`equilibrist.sim.simulate`.
    """

    params: RobotParams
    gains: tuple[float, ...]
    duration: float = 10.0
    sampling: Sampling = field(default_factory=lambda: Sampling(rate=1000.0))
    limits: Limits = field(default_factory=Limits)
    convergence: Convergence = field(default_factory=Convergence)
    errors: MeasurementErrors | None = None

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`equilibrist.sim.simulate` (all but the states)."""
        return dict(
            gains=np.asarray(self.gains, dtype=float),
            duration=self.duration,
            sampling=self.sampling,
            limits=self.limits,
            convergence=self.convergence,
            errors=self.errors,
        )

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["gains"] = [float(g) for g in self.gains]
        return d

    @property
    def steps(self) -> int:
        return max(1, round(self.duration / self.sampling.dt))


@dataclass(frozen=True, eq=False)
class RowInputs:
    """Per-trajectory inputs that replace the robot and the errors of a :class:`RunConfig`.

    A Monte Carlo over robots and sensor errors (:mod:`equilibrist.robust`) gives every
    initial state its own robot and its own constant and proportional measurement
    errors of section 6; the controller (the gains) stays that of the config.

    Attributes
    ----------
    params
        Parameter matrix, shape (N, 15), columns :data:`~equilibrist.params.PARAM_FIELDS`
        (None: ``config.params`` for every row).
    bias, proportional
        Constant and proportional errors in state order (alpha, beta, alpha', beta',
        phi'), shape (N, 5) each (None: ``config.errors`` for every row).
    """

    params: NDArray[np.float64] | None = None
    bias: NDArray[np.float64] | None = None
    proportional: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if (self.bias is None) != (self.proportional is None):
            raise ParameterError("`bias` and `proportional` must be given together")
        for name, width in (("params", 15), ("bias", 5), ("proportional", 5)):
            a = getattr(self, name)
            if a is not None:
                a = np.ascontiguousarray(a, dtype=float)
                if a.ndim != 2 or a.shape[1] != width or not np.all(np.isfinite(a)):
                    raise ParameterError(
                        f"`{name}` must be a finite array of shape (N, {width}), got {a.shape}",
                        field=name,
                    )
                object.__setattr__(self, name, a)
        sizes = {a.shape[0] for a in (self.params, self.bias) if a is not None}
        if len(sizes) > 1:
            raise ParameterError(f"`params` and `bias` must have as many rows: {sorted(sizes)}")

    def __len__(self) -> int:
        a = self.params if self.params is not None else self.bias
        return 0 if a is None else int(a.shape[0])

    def take(self, a: int, b: int) -> RowInputs:
        """Rows a..b-1."""
        return RowInputs(
            *(None if x is None else x[a:b] for x in (self.params, self.bias, self.proportional))
        )

    def digest(self, h: Any) -> None:
        """Feed the arrays to a hashlib object (part of the run's fingerprint)."""
        for name in ("params", "bias", "proportional"):
            a = getattr(self, name)
            h.update(name.encode() + (b"-" if a is None else a.tobytes()))


def _fingerprint(
    config: RunConfig,
    states: NDArray[np.float64],
    chunk_size: int,
    rows: RowInputs | None = None,
) -> str:
    h = hashlib.sha256()
    h.update(json.dumps(config.to_json(), sort_keys=True, default=repr).encode())
    h.update(np.ascontiguousarray(states, dtype=np.float64).tobytes())
    h.update(str(chunk_size).encode())
    if rows is not None:
        rows.digest(h)
    return h.hexdigest()


def _run_chunk(
    config: RunConfig,
    states: NDArray[np.float64],
    threads: int | None,
    rows: RowInputs | None = None,
) -> NDArray:
    """Outcome labels of one chunk (module-level so Dask can pickle it)."""
    from ..sim import simulate

    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    kwargs = config.simulate_kwargs()
    params: Any = config.params
    if rows is not None:
        if rows.params is not None:
            params = rows.params
        if rows.bias is not None:
            kwargs["errors"] = [
                MeasurementErrors(*b, *p)
                for b, p in zip(rows.bias.tolist(), rows.proportional.tolist(), strict=True)
            ]
    batch = simulate(params, states, **kwargs)
    return batch.outcome.astype(np.int8)


def _atomic_save(path: Path, array: NDArray) -> None:
    atomic_write_bytes(path, render(lambda fh: np.save(fh, array)))


def _prepare_folder(folder: Path, fingerprint: str, meta: dict[str, Any]) -> None:
    make_folder(folder)
    manifest = folder / _MANIFEST
    if manifest.exists():
        try:
            old = json.loads(manifest.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("fingerprint") != fingerprint:
            raise ParameterError(
                f"`--out` chunk folder {str(folder)!r} holds chunks of a different run "
                "with the same fingerprint prefix; delete that folder"
            )
        return
    text = json.dumps({"fingerprint": fingerprint, **meta}, indent=2, default=repr) + "\n"
    atomic_write_bytes(manifest, text.encode())


def run_folder(out_dir: str | os.PathLike[str], fingerprint: str) -> Path:
    """The sub-folder of ``out_dir`` that holds the chunks of the run ``fingerprint``."""
    return Path(out_dir) / fingerprint[:_RUN_ID_LENGTH]


def evaluate(
    config: RunConfig,
    states: NDArray[np.float64],
    *,
    out_dir: str | os.PathLike[str] | None = None,
    chunk_seconds: float = 1.0,
    chunk_size: int | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    description: str = "simulating",
    on_chunk: Callable[[int], None] | None = None,
    rows: RowInputs | None = None,
) -> NDArray[np.int8]:
    """Outcome label of every initial state, chunk by chunk, resumable.

    Parameters
    ----------
    config
        Robot, controller and simulation options.
    states
        Initial states, shape (N, 6).
    out_dir
        Folder for the chunks; each run keeps its chunk files and manifest in the
        sub-folder :func:`run_folder` (``out_dir/<first 12 hex digits of the run's
        fingerprint>``), so a rerun of the same computation skips the finished chunks
        and runs with other options coexist.  None: keep nothing.
    chunk_seconds
        Target work per chunk, s (sizes chunks from the engine's throughput).
    chunk_size
        Explicit chunk size (trajectories), overriding ``chunk_seconds``.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``).
    workers
        Start a local Dask cluster with this many single-threaded worker processes.
    progress
        Show a progress bar (rich) with rate and ETA on stderr.
    on_chunk
        Called with the chunk index after each chunk is stored (tests use it to
        interrupt a run).
    rows
        Per-trajectory robots and measurement errors (:class:`RowInputs`, one row per
        initial state), part of the fingerprint; None: those of ``config``.

    Returns
    -------
    ndarray of int8, shape (N,)
        :class:`equilibrist.sim.Outcome` codes.
    """
    states = np.ascontiguousarray(np.asarray(states, dtype=float))
    if states.ndim != 2 or states.shape[1] != 6:
        raise ParameterError(f"`states` must have shape (N, 6), got {states.shape}")
    n = states.shape[0]
    if n > MAX_STATES:
        raise ParameterError(f"`states` holds {n} initial states; at most {MAX_STATES:.0e}")
    if rows is not None and len(rows) != n:
        raise ParameterError(f"`rows` must have one row per initial state ({n}): {len(rows)}")
    distributed = scheduler is not None or workers is not None
    if chunk_size is None:
        cores = 1 if distributed else (os.cpu_count() or 1)
        per_traj = config.steps / steps_per_second_estimate(cores)
        chunk_size = max(1, math.ceil(chunk_seconds / per_traj))
    if chunk_size < 1:
        raise ParameterError(f"`chunk_size` must be >= 1: {chunk_size}")
    bounds = [(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]
    labels = np.full(n, -1, dtype=np.int8)

    folder = None
    todo: list[int] = []
    if out_dir is not None:
        fp = _fingerprint(config, states, chunk_size, rows)
        folder = run_folder(out_dir, fp)
        _prepare_folder(folder, fp, {"n": n, "chunk_size": chunk_size, "config": config.to_json()})
        for ci, (a, b) in enumerate(bounds):
            f = folder / f"chunk-{ci:06d}.npy"
            if f.exists():
                labels[a:b] = np.load(f)
            else:
                todo.append(ci)
    else:
        todo = list(range(len(bounds)))

    def store(ci: int, out: NDArray) -> None:
        a, b = bounds[ci]
        labels[a:b] = out
        if folder is not None:
            _atomic_save(folder / f"chunk-{ci:06d}.npy", out)
        if on_chunk is not None:
            on_chunk(ci)

    with ProgressBar(
        progress, description, total=n, done=n - sum(_len(bounds, c) for c in todo)
    ) as bar:
        if not todo:
            pass
        elif distributed:
            _run_dask(config, states, bounds, todo, scheduler, workers, store, bar, rows)
        else:
            for ci in todo:
                a, b = bounds[ci]
                part = None if rows is None else rows.take(a, b)
                store(ci, _run_chunk(config, states[a:b], None, part))
                bar.advance(b - a)
    return labels


def _len(bounds: Sequence[tuple[int, int]], ci: int) -> int:
    a, b = bounds[ci]
    return b - a


def _run_dask(config, states, bounds, todo, scheduler, workers, store, bar, rows=None) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise ParameterError(
            "`--scheduler`/`--workers` need Dask: pip install 'dask[distributed]'"
        ) from None
    cluster = None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as err:
            reason = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise OutputError(
                f"`--scheduler` {scheduler!r}: cannot reach a Dask scheduler within "
                f"{SCHEDULER_TIMEOUT:g} s ({reason})"
            ) from None
    else:
        cluster = LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=None
        )
        client = Client(cluster)
    try:
        futures = {}
        for ci in todo:
            a, b = bounds[ci]
            part = None if rows is None else rows.take(a, b)
            fut = client.submit(_run_chunk, config, states[a:b], 1, part, pure=False)
            futures[fut] = ci
        for fut in as_completed(futures):
            ci = futures[fut]
            store(ci, np.asarray(fut.result(), dtype=np.int8))
            bar.advance(_len(bounds, ci))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class ProgressBar:
    """A rich progress bar on stderr with count, rate and ETA, or nothing.

    Parameters
    ----------
    enabled
        False: every method does nothing.
    description
        Text left of the bar (:meth:`describe` changes it).
    total, done
        Units of work in all and already done (a resumed run starts part-way).
    unit
        Name of a unit in the rate column, e.g. "traj" (trajectories per second).
    """

    def __init__(
        self, enabled: bool, description: str, *, total: int, done: int = 0, unit: str = "traj"
    ):
        self.enabled = enabled
        self.description = description
        self.total = total
        self.done = done
        self.unit = unit

    def __enter__(self) -> ProgressBar:
        if self.enabled:
            import time

            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._p = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[rate]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            self._p.__enter__()
            self._task = self._p.add_task(
                self.description, total=self.total, completed=self.done, rate=""
            )
            self._t0 = time.perf_counter()
            self._n0 = self.done
        return self

    def describe(self, text: str) -> None:
        """Change the text left of the bar."""
        if self.enabled:
            self._p.update(self._task, description=text)

    def advance(self, k: int) -> None:
        if self.enabled:
            import time

            self.done += k
            el = time.perf_counter() - self._t0
            rate = (self.done - self._n0) / el if el > 0 else 0.0
            self._p.update(self._task, advance=k, rate=_rate_text(rate, self.unit))

    def __exit__(self, *exc) -> None:
        if self.enabled:
            self._p.__exit__(*exc)


def _rate_text(rate: float, unit: str) -> str:
    """Per second when there are several a second, else per minute."""
    if rate >= 1.0:
        return f"{rate:,.0f} {unit}/s"
    return f"{60.0 * rate:.2g} {unit}/min"


_Progress = ProgressBar
