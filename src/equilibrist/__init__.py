"""equilibrist: the robot-equilibrist of Yu. F. Golubev (Keldysh Institute preprint, 2002).

A robot on a board that rests on a rolling cylinder (a rola-bola), balanced by a
motor-driven reaction wheel.  The package implements the paper's model, analysis and
controller design and checks each result by an independent route.
"""

from .errors import DesignError, EquilibristError, OutputError, ParameterError
from .params import RobotParams, load_params, save_params

__version__ = "0.1.0"

__all__ = [
    "DesignError",
    "EquilibristError",
    "OutputError",
    "ParameterError",
    "RobotParams",
    "__version__",
    "load_params",
    "save_params",
]
