"""The robot and its controllers outside Python: portable C and a MuJoCo model.

* :mod:`equilibrist.export.c` - a sampled linear controller of the registry (the gains
  of (4.3), the voltage rule (4.5) with quantization, and its estimator: full state,
  finite differences or the steady-state Kalman observer) as dependency-free C99;
* :mod:`equilibrist.export.mjcf` - the robot of section 1 as a MuJoCo (MJCF) model.

Nothing here defines physics or a control law: both write out the numbers of
:mod:`equilibrist.sim.controllers` and :class:`~equilibrist.params.RobotParams`, and
the tests hold the results against them.
"""

__all__: list[str] = []
