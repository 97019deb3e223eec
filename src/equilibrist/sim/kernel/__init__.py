"""The stepping core, compiled (numba): (1.4)-(1.6) with the drive (4.1), the voltage
rule (4.5), the outcome checks and the contact forces, each written once, stepped by
RK4 or by error-controlled Tsit5; and the one law with memory the engine evaluates
itself, the self-tuning law of :mod:`equilibrist.design.selftuning`.

This package is private; :mod:`equilibrist.sim.core` is its Python face.  Its modules:

* :mod:`.layout` - option vectors, parameter columns, outcome codes, scratch rows;
* :mod:`.physics` - the physics, the law and the checks at one state;
* :mod:`.selftuning` - the self-tuning law's estimate and linear algebra;
* :mod:`.lanes` - a worker's lanes: load, store, record, stop (both methods);
* :mod:`.rk4` - :func:`~.rk4.rk4_step` and its worker;
* :mod:`.tsit5` - the tableau, :func:`~.tsit5.tsit5_step`, step control, event
  location on the interpolant, and its worker;
* :mod:`.dispatch` - :func:`~.dispatch.run`: either worker, on one thread or all;
* :mod:`.jit` - the numba options and the disk cache keyed on every file here.

One time loop, three callers.  :func:`run` advances a set of trajectories from a carried
state (state, held voltage, step count, convergence bookkeeping) and serves

* the batched engine (:func:`equilibrist.sim.simulate`): the law (4.5) evaluated by the
  kernel itself, at every stage (continuous control) or at the control samples
  (zero-order hold, delay, quantization), for the whole run in one call;
* the Gymnasium :class:`~equilibrist.sim.stepper.Stepper`: a voltage given from outside,
  held for one control period;
* :func:`equilibrist.sim.loop.simulate_loop`: a voltage given by a Python controller at
  each sample, held until the next sample, where the trajectory pauses and hands back
  its carried state.

Every step checks the outcome at the step's start, and the last step of the run also at
its end, so the three callers see the same sequence of checks.  A worker advances
``LANES`` trajectories together (:mod:`.rk4` says why); lane arithmetic does not depend
on the lane or on the other lanes, so results are the same for any thread count, batch
composition or lane placement.  A lane whose trajectory stops (any event) or pauses is
refilled with the worker's next trajectory at the next step, and trajectories are dealt
to workers round-robin, so clustered early stops (a region sweep) neither idle a lane
nor a thread.
"""

from __future__ import annotations

from .dispatch import SERIAL_BELOW, SERIAL_WORK, compiled_ready, run

__all__ = ["SERIAL_BELOW", "SERIAL_WORK", "compiled_ready", "run"]
