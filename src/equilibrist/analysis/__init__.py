"""Analysis of the paper's sections 1, 5 and 6.

* :mod:`.flywheel` - the flywheel factor f(gamma) after (1.6);
* :mod:`.stationary` - stationary motions and the harmonic manoeuvre (1.7)-(1.11);
* :mod:`.stabilizability` - the region (5.6)-(5.18), with the exact coefficients;
* :mod:`.camera` - camera model and measurement errors (6.1)-(6.5).
"""

from . import camera, flywheel, stabilizability, stationary

__all__ = ["camera", "flywheel", "stabilizability", "stationary"]
