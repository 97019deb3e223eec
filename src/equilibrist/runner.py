"""Chunked, resumable, optionally distributed evaluation of closed-loop outcomes.

A batch of runs (a region, a robustness study, a comparison) is a long list of initial
states, each simulated to an outcome class by the compiled engine
(:func:`equilibrist.sim.simulate`).  The list is cut into
chunks of about a second of work.  Each finished chunk is written to the output folder at
once (atomically) into a sub-folder named after a fingerprint of the whole run (config,
states, chunk size), beside a manifest holding the full fingerprint and each chunk's
sha256: a chunk read back is used only if it matches (else it is computed again, with a
notice).  An interrupted run
resumes where it stopped and gives bit-for-bit the same result as an uninterrupted one;
runs with other options use other sub-folders, so one output folder can hold many.  Chunks
run in this process (numba threads) or on a Dask cluster, which sends back only the
outcome labels (int8).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import re
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .analysis.camera import MeasurementErrors
from .errors import EquilibristWarning, OutputError, ParameterError
from .fileio import atomic_write_bytes, json_bytes, make_folder, remove_folders, render
from .names import MAX_STATES
from .params import RobotParams
from .sim.options import Convergence, Limits, Sampling
from .sim.results import Outcome

__all__ = [
    "MAX_STATES",
    "ProgressBar",
    "RowInputs",
    "RunConfig",
    "check_scheduler_address",
    "chunk_size_for",
    "evaluate",
    "run_folder",
]

#: Seconds to wait for a Dask scheduler before giving up.
SCHEDULER_TIMEOUT = 10.0
#: Length of the fingerprint prefix naming a run's chunk sub-folder.
_RUN_ID_LENGTH = 12

#: Trajectory-steps per chunk (about a second of one core of the compiled engine, which
#: runs 3-4e7 a core: benchmarks/bench_engine.py).  A constant, so that the chunking -
#: and a run's chunk folder - depends on the work only.
CHUNK_STEPS = 2 * 10**7
#: Seconds between checks that a Dask cluster still has workers.
WORKER_POLL = 2.0
#: Seconds a local worker waits for a scheduler that has gone (its parent killed) before
#: it exits.
WORKER_DEATH_TIMEOUT = 10.0
#: Seconds without any worker after which a Dask run gives up (its chunks are kept).
NO_WORKER_LIMIT = 30.0

_MANIFEST = "manifest.json"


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
    law
        An engine law with memory (:class:`~equilibrist.design.selftuning.SelfTuningLaw`,
        ``gains`` its starting gains; :func:`equilibrist.registry.engine_law`), or None.
    """

    params: RobotParams
    gains: tuple[float, ...]
    duration: float = 10.0
    sampling: Sampling = field(default_factory=lambda: Sampling(rate=1000.0))
    limits: Limits = field(default_factory=Limits)
    convergence: Convergence = field(default_factory=Convergence)
    errors: MeasurementErrors | None = None
    law: Any = None

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`equilibrist.sim.simulate` (all but the states)."""
        kw = dict(
            gains=np.asarray(self.gains, dtype=float),
            duration=self.duration,
            sampling=self.sampling,
            limits=self.limits,
            convergence=self.convergence,
            errors=self.errors,
        )
        if self.law is not None:
            kw["law"] = self.law
        return kw

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["gains"] = [float(g) for g in self.gains]
        if self.law is None:
            del d["law"]  # runs without a law keep the fingerprints they had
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
    from .sim import simulate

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


def _chunk_bytes(array: NDArray) -> bytes:
    return render(lambda fh: np.save(fh, array))


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_chunk(
    path: Path, length: int, checksum: str | None = None
) -> tuple[NDArray[np.int8] | None, str]:
    """A stored chunk if it is whole, valid and matches ``checksum`` (its sha256 in the
    manifest), else (None, why it is not)."""
    if not path.exists():
        return None, ""
    try:
        data = path.read_bytes()
    except OSError as err:
        return None, f"unreadable ({err.strerror or type(err).__name__})"
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        return None, f"unreadable ({str(err).splitlines()[0] if str(err) else type(err).__name__})"
    if arr.dtype != np.int8 or arr.shape != (length,):
        return None, f"holds {arr.dtype}{list(arr.shape)}, not {length} outcome codes"
    if arr.size and (arr.min() < 0 or arr.max() >= len(Outcome)):
        return None, "holds values that are no outcome codes"
    if checksum is None:
        return None, "has no checksum in the manifest"
    if _sha256(data) != checksum:
        return None, "does not match its sha256 in the manifest (damaged or changed)"
    return arr, ""


def _read_manifest(folder: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / _MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _manifest_fingerprint(folder: Path) -> str | None:
    data = _read_manifest(folder)
    return None if data is None else data.get("fingerprint")


def _manifest_sums(folder: Path) -> dict[str, str]:
    """The sha256 of each stored chunk, by file name, as the manifest records them."""
    data = _read_manifest(folder) or {}
    sums = data.get("chunks")
    if not isinstance(sums, dict):
        return {}
    return {k: v for k, v in sums.items() if isinstance(k, str) and isinstance(v, str)}


def _prepare_folder(
    out_dir: Path, fingerprint: str, meta: dict[str, Any]
) -> tuple[Path, list[Path]]:
    """The run's chunk folder (made if missing) and the folders this call created.

    A manifest that cannot be read is written again (the chunks are checked one by one);
    a folder whose manifest names another run (two fingerprints sharing their first 12
    hex digits) is left alone and the run uses the folder of its full fingerprint.
    """
    folder = run_folder(out_dir, fingerprint)
    old = _manifest_fingerprint(folder) if folder.exists() else None
    if old is not None and old != fingerprint:
        folder = Path(out_dir) / fingerprint
        old = _manifest_fingerprint(folder) if folder.exists() else None
    made = make_folder(folder)
    if old != fingerprint:
        atomic_write_bytes(folder / _MANIFEST, json_bytes({"fingerprint": fingerprint, **meta}))
    return folder, made


def run_folder(out_dir: str | os.PathLike[str], fingerprint: str) -> Path:
    """The sub-folder of ``out_dir`` that holds the chunks of the run ``fingerprint``."""
    return Path(out_dir) / fingerprint[:_RUN_ID_LENGTH]


def chunk_size_for(config: RunConfig) -> int:
    """Trajectories per chunk: :data:`CHUNK_STEPS` trajectory-steps, from the work only.

    It does not depend on the machine, the number of cores or Dask, so a run resumes
    where it stopped on any machine, with or without a cluster.
    """
    return max(1, math.ceil(CHUNK_STEPS / config.steps))


def evaluate(
    config: RunConfig,
    states: NDArray[np.float64],
    *,
    out_dir: str | os.PathLike[str] | None = None,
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
        and runs with other options coexist.  A stored chunk that cannot be read or has
        the wrong length (a full disk, a killed writer) is named in a warning and
        computed again.  None: keep nothing.
    chunk_size
        Trajectories per chunk (default :func:`chunk_size_for`, which depends on the
        work only).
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

    Raises
    ------
    ParameterError
        For bad states, a bad chunk size or a malformed scheduler address.
    OutputError
        If the chunk folder cannot be written, or the Dask scheduler cannot be reached,
        is lost, or has no workers: finished chunks are kept, and the same call resumes.
    """
    states = np.ascontiguousarray(np.asarray(states, dtype=float))
    if states.ndim != 2 or states.shape[1] != 6:
        raise ParameterError(f"`states` must have shape (N, 6), got {states.shape}")
    n = states.shape[0]
    if n > MAX_STATES:
        raise ParameterError(f"`states` holds {n} initial states; at most {MAX_STATES:.0e}")
    if rows is not None and len(rows) != n:
        raise ParameterError(f"`rows` must have one row per initial state ({n}): {len(rows)}")
    if chunk_size is None:
        chunk_size = chunk_size_for(config)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ParameterError(f"`chunk_size` must be an integer >= 1: {chunk_size!r}")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    bounds = [(i, min(i + chunk_size, n)) for i in range(0, n, chunk_size)]
    labels = np.full(n, -1, dtype=np.int8)

    # connect first: a scheduler that cannot be reached leaves nothing on disk
    cluster = _connect(scheduler, workers) if (scheduler or workers) else None
    folder: Path | None = None
    made: list[Path] = []
    stored = 0
    try:
        todo: list[int] = []
        if out_dir is not None:
            fp = _fingerprint(config, states, chunk_size, rows)
            meta = {"n": n, "chunk_size": chunk_size, "config": config.to_json()}
            folder, made = _prepare_folder(Path(out_dir), fp, meta)
            # the manifest records each chunk's sha256: what is read back is checked
            sums = _manifest_sums(folder)
            for ci, (a, b) in enumerate(bounds):
                path = folder / f"chunk-{ci:06d}.npy"
                arr, why = _read_chunk(path, b - a, sums.get(path.name))
                if arr is not None:
                    labels[a:b] = arr
                    continue
                if why:
                    warnings.warn(
                        f"{path} {why}: computing it again", EquilibristWarning, stacklevel=2
                    )
                todo.append(ci)
        else:
            todo = list(range(len(bounds)))

        def store(ci: int, out: NDArray) -> None:
            nonlocal stored
            a, b = bounds[ci]
            labels[a:b] = out
            if folder is not None:
                data = _chunk_bytes(out)
                name = f"chunk-{ci:06d}.npy"
                atomic_write_bytes(folder / name, data)
                # the chunk first, then its checksum: a chunk without one is recomputed
                sums[name] = _sha256(data)
                manifest = {"fingerprint": fp, **meta, "chunks": sums}
                atomic_write_bytes(folder / _MANIFEST, json_bytes(manifest))
            stored += 1
            if on_chunk is not None:
                on_chunk(ci)

        done = n - sum(_len(bounds, c) for c in todo)
        with ProgressBar(progress, description, total=n, done=done) as bar:
            if not todo:
                pass
            elif cluster is not None:
                _run_dask(cluster, config, states, bounds, todo, store, bar, folder, rows)
            else:
                for ci in todo:
                    a, b = bounds[ci]
                    part = None if rows is None else rows.take(a, b)
                    store(ci, _run_chunk(config, states[a:b], None, part))
                    bar.advance(b - a)
    except BaseException:
        if folder is not None and stored == 0 and made:
            # a run that stored nothing leaves no folder behind
            with contextlib.suppress(OSError):
                (folder / _MANIFEST).unlink()
            remove_folders(made)
        raise
    finally:
        if cluster is not None:
            cluster.close()
    return labels


def _len(bounds: Sequence[tuple[int, int]], ci: int) -> int:
    a, b = bounds[ci]
    return b - a


_ADDRESS = re.compile(
    r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9._-]+):(?P<port>[0-9]{1,5})$"
)


def check_scheduler_address(address: str) -> None:
    """Refuse what cannot be a Dask scheduler address we can use (before any work).

    Accepted: ``tcp://host:port`` or ``host:port``.  ``tls://`` needs certificates that
    equilibrist does not configure.

    Raises
    ------
    ParameterError
        Naming ``--scheduler``, the value and what is allowed.
    """
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    scheme = m.group("scheme") if m else None
    if m is None or int(m.group("port")) > 65535 or scheme not in (None, "tcp", "tls"):
        raise ParameterError(
            f"`--scheduler` must be a Dask scheduler address like tcp://host:8786: {address!r}",
            field="--scheduler",
            value=address,
        )
    if scheme == "tls":
        raise ParameterError(
            f"`--scheduler` {address!r}: tls:// needs TLS certificates, which equilibrist "
            "does not configure; connect over tcp:// (e.g. through an SSH tunnel)",
            field="--scheduler",
            value=address,
        )


class _Cluster:
    """A Dask client (and the local cluster it may own), closed together."""

    def __init__(self, client: Any, local: Any, address: str) -> None:
        self.client = client
        self.local = local
        self.address = address

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close(timeout=2)
        if self.local is not None:
            with contextlib.suppress(Exception):
                self.local.close(timeout=5)


def probe_scheduler(scheduler: str) -> None:
    """Connect to the Dask scheduler at ``scheduler`` and leave: a command that cannot
    reach it is refused before it shows any progress or writes anything."""
    check_scheduler_address(scheduler)
    _connect(scheduler, None).close()


def _connect(scheduler: str | None, workers: int | None) -> _Cluster:
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - depends on the environment
        raise ParameterError(
            "`--scheduler`/`--workers` need Dask: pip install 'dask[distributed]'"
        ) from None
    if scheduler is None:
        from .budget import check_workers

        check_workers(workers)  # processes and memory the machine has, before any start
        # death_timeout: a worker that has lost its scheduler (this process, killed)
        # exits instead of living on as an orphan
        local = None
        try:
            local = LocalCluster(
                n_workers=int(workers),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                death_timeout=WORKER_DEATH_TIMEOUT,
            )
            return _Cluster(Client(local), local, "a local cluster")
        except (RuntimeError, OSError, TimeoutError) as err:
            # dask's own failures to start (a nanny that does not come up under load, a
            # start that times out, a port in use): an answer, not a traceback
            if local is not None:
                with contextlib.suppress(Exception):
                    local.close(timeout=5)
            raise OutputError(_no_local_cluster(workers, err)) from None
    # The handshake with something that is not a scheduler (an HTTP server) can hang
    # past Client's own timeout: connect in a thread and give up after the limit.
    box: dict[str, Any] = {}

    def attempt() -> None:
        try:
            box["client"] = Client(scheduler, timeout=SCHEDULER_TIMEOUT)
        except BaseException as err:  # reported below, in the caller's thread
            box["error"] = err

    t = threading.Thread(target=attempt, name="equilibrist-dask-connect", daemon=True)
    t.start()
    t.join(SCHEDULER_TIMEOUT + 2.0)
    if "client" in box:
        return _Cluster(box["client"], None, scheduler)
    err = box.get("error")
    reason = (
        "no answer"
        if err is None
        else (str(err).splitlines()[0] if str(err) else type(err).__name__)
    )
    raise OutputError(
        f"`--scheduler` {scheduler!r}: no Dask scheduler answered within "
        f"{SCHEDULER_TIMEOUT:g} s ({reason}); is a scheduler running there?"
    )


def _no_local_cluster(workers: int | None, err: BaseException) -> str:
    """The one line of a local Dask cluster that could not start: ``--workers``, its
    value, dask's reason, and what the user can do."""
    reason = str(err).splitlines()[0] if str(err).strip() else ""
    what = f"{type(err).__name__}: {reason}" if reason else type(err).__name__
    return (
        f"`--workers` = {workers}: the local Dask cluster of {workers} worker processes "
        f"could not start ({what}); the finished chunks are kept: rerun to resume, with "
        "fewer --workers, without --workers, or on a running cluster (--scheduler)"
    )


def _run_dask(cluster, config, states, bounds, todo, store, bar, folder, rows=None) -> None:
    from concurrent.futures import CancelledError

    from dask.distributed import wait

    client = cluster.client
    kept = f"; the finished chunks are kept in {folder}, rerun to resume" if folder else ""
    futures = {}
    try:
        for ci in todo:
            a, b = bounds[ci]
            part = None if rows is None else rows.take(a, b)
            fut = client.submit(_run_chunk, config, states[a:b], 1, part, pure=False)
            futures[fut] = ci
        pending = set(futures)
        idle_since: float | None = None
        while pending:
            try:
                res = wait(pending, timeout=WORKER_POLL, return_when="FIRST_COMPLETED")
                done, pending = set(res.done), set(res.not_done)
            except TimeoutError:  # dask's wait raises when nothing finished in time
                done = set()
            for fut in done:
                ci = futures[fut]
                store(ci, np.asarray(fut.result(), dtype=np.int8))
                bar.advance(_len(bounds, ci))
            if done or not pending:
                idle_since = None
                continue
            n_workers = len(client.scheduler_info().get("workers", {}))
            now = time.monotonic()
            if n_workers:
                idle_since = None
            elif idle_since is None:
                idle_since = now
            elif now - idle_since > NO_WORKER_LIMIT:
                raise OutputError(
                    f"the Dask cluster at {cluster.address} has had no workers for "
                    f"{NO_WORKER_LIMIT:g} s{kept}"
                )
    except (CancelledError, OSError, TimeoutError) as err:
        if isinstance(err, OutputError):
            raise
        raise OutputError(
            f"lost the Dask scheduler at {cluster.address} ({type(err).__name__}){kept}"
        ) from None
    except Exception as err:
        # distributed's comm errors (CommClosedError, FutureCancelledError) are not
        # OSErrors in every version; a worker's own failure is re-raised as it is
        name = type(err).__name__
        if "Cancelled" in name or "Comm" in name or "Closed" in name:
            raise OutputError(
                f"lost the Dask scheduler at {cluster.address} ({name}){kept}"
            ) from None
        raise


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
