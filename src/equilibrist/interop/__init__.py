"""Adapters to the tools users already have: python-control and Gymnasium.

The submodules import their third-party library on import, so import the one you need:

* :mod:`equilibrist.interop.control` - the linear plant (3.1) + (4.2) as a
  ``control.StateSpace``, the nonlinear plant (1.6) + (4.1) as a
  ``control.NonlinearIOSystem``, the saturated law (4.5) and their closed loop
  (``pip install control``);
* :mod:`equilibrist.interop.gym` - the robot as a Gymnasium environment
  ``equilibrist/Balance-v0`` and its vectorized version (``pip install gymnasium``).

Nothing here defines physics: both adapters call :mod:`equilibrist.model` or the
compiled kernel of :mod:`equilibrist.sim`.
"""

__all__: list[str] = []
