"""Analysis of the paper's sections 1, 5 and 6.

* :mod:`.flywheel` - the flywheel factor f(gamma) after (1.6);
* :mod:`.stationary` - stationary motions and the harmonic manoeuvre (1.7)-(1.11);
* :mod:`.stabilizability` - the region (5.6)-(5.18), with the exact coefficients;
* :mod:`.null_controllable` - the null-controllable region of the linear plant (sect. 5);
* :mod:`.camera` - camera model and measurement errors (6.1)-(6.5).

Importing the package loads none of them (``from equilibrist.analysis import camera``
loads that one): the camera model's rotations (scipy.spatial) alone cost more than the
rest of a command's refusal on the linear model.
"""

__all__: list[str] = []
