"""Segments of a recorded run simulated under the recorded voltage, batched.

The robot is open-loop unstable (lam = 3.4 1/s for the section 7 robot), so the
recorded voltage cannot be played from the first sample to the last: a state error of
1e-9 rad would grow to a fall within ten seconds.  Multiple shooting cuts the run into
segments of about a second, gives each its own initial state, and simulates them all
at once on the compiled stepping core (:func:`equilibrist.sim.core.advance` with the
voltage held over each sample period, as the motor got it), together with the
perturbed copies that the finite-difference Jacobian needs.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from ..sim.core import HELD, Carry, advance
from ..sim.options import Limits, Sampling

__all__ = ["OUTPUT_INDEX", "STATE_INDEX", "simulate_segments"]

#: Columns of the full state (alpha, beta, phi, alpha', beta', phi') a log measures.
OUTPUT_INDEX = (0, 1, 5)
#: Columns of the full state that are a segment's free initial state (phi is cyclic:
#: it never enters (1.6), so it is not estimated).
STATE_INDEX = (0, 1, 3, 4, 5)
#: No outcome check stops a segment but a fall or a divergence: identification fits the
#: model (1.6) to data, it does not judge the run (contacts, board length).
_LIMITS = Limits(board_half_length=math.inf, mu_board=math.inf, mu_floor=math.inf)


def simulate_segments(
    P: NDArray[np.float64],
    X0: NDArray[np.float64],
    U: NDArray[np.float64],
    *,
    dt: float,
    every: int,
) -> NDArray[np.float64]:
    """Measured outputs (alpha, beta, phi') of B segments under held voltages.

    Parameters
    ----------
    P
        Parameter matrix (B, 15) (:func:`~equilibrist.sim.core.params_matrix` columns).
    X0
        Initial full states (B, 6).
    U
        Voltage held over each of the L - 1 sample periods, (B, L - 1).
    dt, every
        RK4 step (s) and steps per sample period.

    Returns
    -------
    ndarray, shape (B, L, 3)
        Outputs at the L samples (the first is the initial state's); NaN from the
        sample at which a segment stopped (fell or diverged) on.
    """
    threads = numba.get_num_threads()
    # One sample period is a few RK4 steps per segment: too little work to share out.
    # With the thread pool every call waits for the slowest thread, which on a busy
    # machine cost 25x (1.5 s against 0.04 s for 720 segments of 200 samples);
    # results do not depend on the thread count (the kernel's lanes are independent).
    # The setting is the calling thread's own and is restored.
    numba.set_num_threads(1)
    try:
        return _simulate(P, X0, U, dt=dt, every=every)
    finally:
        numba.set_num_threads(threads)


def _simulate(P, X0, U, *, dt: float, every: int) -> NDArray[np.float64]:
    B, n_periods = U.shape
    Y = np.full((B, n_periods + 1, 3), np.nan)
    carry = Carry.start(np.ascontiguousarray(X0, dtype=float))
    Y[:, 0] = carry.X[:, OUTPUT_INDEX]
    sampling = Sampling(dt=dt)
    n_end = n_periods * every
    alive = np.ones(B, dtype=bool)
    for j in range(n_periods):
        carry.u[:] = U[:, j]
        nxt = (j + 1) * every
        advance(
            carry,
            P,
            mode=HELD,
            sampling=sampling,
            limits=_LIMITS,
            convergence=None,
            n_end=n_end,
            pause_at=nxt if nxt < n_end else None,
            rows=None if alive.all() else np.flatnonzero(alive),
        )
        alive &= carry.outcome <= 0  # UNFINISHED (-1) or the final TIMEOUT (0)
        Y[alive, j + 1] = carry.X[alive][:, OUTPUT_INDEX]
        if not alive.any():
            break
    return Y
