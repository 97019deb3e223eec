"""The Python face of the workers: :func:`run` advances trajectories by either method,
on the calling thread or on all of them, and :func:`compiled_ready` says whether that
needs a compilation first."""

from __future__ import annotations

import numba
import numpy as np

from . import rk4, tsit5
from .jit import is_cached
from .layout import LANES
from .selftuning import N_AS

#: The workers of each method: (on the calling thread, one per thread).
WORKERS = {
    "rk4": (rk4.run_serial, rk4.run_workers),
    "tsit5": (tsit5.run_serial, tsit5.run_workers),
}

#: The law vector and state of a call without the self-tuning law (empty: the law (4.3)).
_NO_LAW = np.zeros(0)
_NO_LAW_STATE = np.zeros((1, N_AS + 1))
#: The Tsit5 worker's carried arrays in an RK4 call (not read).
_NO_H = np.zeros(0)
_NO_STEPS = np.zeros((0, 2), dtype=np.int64)

#: Batches smaller than this run on the calling thread: waking the thread pool costs
#: more than it saves below a few lanes' worth of trajectories.  Results do not depend
#: on the choice (lane arithmetic is independent of the lane and of the thread).
SERIAL_BELOW = 2 * LANES
#: Calls with less work than this (trajectory-steps, as estimated by the caller) run on
#: the calling thread too: a few milliseconds on one core, less than the thread pool's
#: wake-up costs whenever another process holds a core (the call then waits for the
#: late thread: 3-9 ms a call measured on a loaded 2-core machine, against 26 us).
SERIAL_WORK = 2**17


def _serial(n: int, work: int | None) -> bool:
    return n < SERIAL_BELOW or (work is not None and work < SERIAL_WORK)


def run(
    method,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    *,
    lp=None,
    ls=None,
    hcar=None,
    lcar=None,
    nsteps=None,
    work=None,
):
    """Advance the trajectories ``idx`` from their carried state by ``method`` steps
    (``"rk4"``, fixed step ``fopt[F_DT]``; ``"tsit5"``, error-controlled with tolerances
    ``fopt[F_RTOL]``, ``fopt[F_ATOL]``).

    Arrays are per trajectory (row i of each belongs to trajectory i), updated in place:
    ``X`` (N, 6) state, ``U`` (N,) held voltage, ``step`` (N,) steps taken (Tsit5: the
    grid index, multiples of ``fopt[F_DT]``), ``inside`` and ``t_enter`` (N,)
    convergence bookkeeping; ``outcome``, ``t_event`` (N,) and ``F_out`` (N, 4) are
    written for trajectories that end (an event, or the final check at step
    ``iopt[I_N_END]``); a trajectory reaching step ``iopt[I_PAUSE_AT]`` (if that is at
    or before the end) pauses there unchecked, to be checked by the next call.  ``K``,
    ``bias``, ``scale`` (N, 5) are the gains and the measurement errors of section 6
    (law modes), ``rec`` the records ``rec[i, j, :] = (t, x[6], u, N_b, T_b, N_f, T_f)``
    at steps that are multiples of ``iopt[I_SAVE_EVERY]`` (if > 0), ``ubuf``
    (N, delay + 1) the delayed voltages of the sampled law.  ``lp`` (``N_AL``,) and
    ``ls`` (N, ``N_AS``) are the self-tuning law's vector and per-trajectory state (RK4
    only; None: the law (4.3) with ``K``); with them the samples run
    :func:`~.selftuning.selftuning_step`, ``K`` giving its starting gains.  Tsit5 also
    carries ``hcar`` the next step's proposal (0: choose the first step), ``lcar`` the
    log of the last accepted step's scaled error and ``nsteps`` (N, 2) accepted and
    rejected steps.  Trajectory idx[j] is advanced by worker j mod (number of threads);
    results do not depend on that.  ``work``, the caller's estimate of the
    trajectory-steps of the call, keeps a small call on the calling thread
    (:data:`SERIAL_WORK`).
    """
    n = idx.shape[0]
    if lp is None:
        lp, ls = _NO_LAW, _NO_LAW_STATE
    if hcar is None:
        hcar, lcar, nsteps = _NO_H, _NO_H, _NO_STEPS
    carry = (X, U, step, inside, t_enter, ubuf, hcar, lcar, nsteps)
    inputs = (P, K, bias, scale, lp, ls)
    opts = (fopt, iopt)
    out = (outcome, t_event, F_out, rec)
    serial, parallel = WORKERS[method]
    # LANES is passed at run time on purpose: with a compile-time trip count LLVM fully
    # unrolls the lane loops, and numba leaves the SLP vectorizer off, so nothing would
    # vectorize; with an opaque count the loop vectorizer takes them
    if _serial(n, work):
        serial(LANES, idx, carry, inputs, opts, out)
        return
    parallel(min(numba.get_num_threads(), n), LANES, idx, carry, inputs, opts, out)


def compiled_ready(n_trajectories: int = 1, method: str = "rk4") -> bool:
    """Whether the worker that advances ``n_trajectories`` by ``method`` steps is compiled
    already (in this process, or fresh in the disk cache)."""
    serial, parallel = WORKERS[method]
    return is_cached(serial if n_trajectories < SERIAL_BELOW else parallel)
