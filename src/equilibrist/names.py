"""The names and small numbers that options take, in a module that imports nothing.

The state coordinates, the closed sets of names an option accepts (scenarios, sensors,
estimators, collision shapes, excitation designs) and the few numbers a command's help
quotes (defaults, largest sizes).  Each is defined here once; the module that uses it
imports it from here (and keeps offering it under its own name, e.g.
:data:`equilibrist.region.theory.COORDINATES`).  Importing this module costs nothing, so
the command line builds and checks its options before numpy, scipy or the compiled core
are loaded.
"""

from __future__ import annotations

__all__ = [
    "ALIGNED_CAMERA",
    "COLLISIONS",
    "COMPARE_CONTROLLERS",
    "COMPARE_SCENARIOS",
    "DEFAULT_BOARD_HALF_LENGTH",
    "DEFAULT_MU",
    "DESIGN_KINDS",
    "EXPORT_ESTIMATORS",
    "HELD_FAULTS",
    "HIL_SENSORS",
    "IDENTIFY_SEGMENT",
    "IDENTIFY_UNKNOWN",
    "LIMITS",
    "MAX_STATES",
    "REDUCED_STATE_NAMES",
    "ROBUST_CONTROLLERS",
    "ROBUST_SWEEP",
    "SENSOR_SUITES",
    "STATE_NAMES",
    "TILT_LIMIT",
]

#: Coordinates of the full state (1.6), in order.
STATE_NAMES: tuple[str, ...] = ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")
#: Coordinates of the reduced state of the linear model (3.1), in order.
REDUCED_STATE_NAMES: tuple[str, ...] = ("alpha", "beta", "alpha_dot", "beta_dot", "phi_dot")
#: The stability limits a region is drawn against (:mod:`equilibrist.region.theory`).
LIMITS: tuple[str, ...] = ("paper", "paper_exact", "null_controllable")
#: Most initial states one computation may ask for (the states alone take 48 bytes
#: each; 1e8 is 4.8 GB and, at 1e4 steps each, days of work on a workstation).
MAX_STATES = 10**8
#: Default half-length of the board DE, m.  The paper gives no board length; 0.5 m
#: (a 1 m board, as long as the 1 m rod of section 7) is a simulation option, not a
#: robot parameter.
DEFAULT_BOARD_HALF_LENGTH = 0.5
#: Default friction coefficients (dry wood on wood / rubber on floor, order of
#: magnitude); ``math.inf`` disables the slip check.
DEFAULT_MU = 0.8

#: Controllers compared by default, in table order (names of the registry).
COMPARE_CONTROLLERS: tuple[str, ...] = (
    "paper-slow",
    "paper-fast",
    "dlqr",
    "saturation-aware",
    "mpc",
)
#: Scenarios of the comparison (see :mod:`equilibrist.compare`).
COMPARE_SCENARIOS: tuple[str, ...] = ("ideal", "bias", "camera")
#: Controllers the robustness analysis analyses by default.
ROBUST_CONTROLLERS: tuple[str, ...] = ("paper-slow", "lqr", "saturation-aware", "robust")
#: Uniform tolerances p of the default sweep.
ROBUST_SWEEP: tuple[float, ...] = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)
#: Largest |alpha| of a manoeuvre's reference, rad: the tilts the manoeuvres of section 1
#: are made of (beyond it the board's small-tilt pulses of (1.8) no longer describe the
#: motion).
TILT_LIMIT = 0.5
#: What the HIL server's sensor packets carry.
HIL_SENSORS: tuple[str, ...] = ("angles", "images")
#: The preset sensor suites (:data:`equilibrist.sensors.SUITES`), and ``file`` for the
#: robot file's ``[sensors]`` table.
SENSOR_SUITES: tuple[str, ...] = ("ideal", "camera", "camera+gyro", "noisy-state")
#: The estimators the C generator writes (names as in ``equilibrist export-c --estimator``).
EXPORT_ESTIMATORS: tuple[str, ...] = ("state", "fd", "observer", "robust")
#: How the exported MuJoCo cylinder collides (see :mod:`equilibrist.export.mjcf`).
COLLISIONS: tuple[str, ...] = ("sphere", "cylinder")
#: Geometry (z'_1, z'_2, h, k) of the aligned camera that ``simulate --measurement
#: camera`` assumes unless told: markers at a quarter and three quarters of the 1 m rod
#: of section 7, the camera 2 m away, the image in metres (k = 1).
ALIGNED_CAMERA: tuple[float, ...] = (0.25, 0.75, 2.0, 1.0)
#: The excitations an identification run is designed with: the optimal multisine of
#: :mod:`equilibrist.ident.input_design` and the signals of :mod:`equilibrist.sim.excitation`.
DESIGN_KINDS: tuple[str, ...] = ("optimal", "multisine", "prbs")
#: What a prior without a ``[tolerance]`` table leaves to identification: the inertias
#: and drive constants (masses, lengths, the gear ratio, u0 and g are taken as known).
IDENTIFY_UNKNOWN: tuple[str, ...] = ("J", "J_m", "J_u", "J0", "c1", "c2")
#: Default segment length of the identification's multiple shooting, s.
IDENTIFY_SEGMENT = 2.0

#: The single faults of a built robot that ``equilibrist check --simulate --fault`` makes
#: (:data:`equilibrist.held.FAULTS` gives their default sizes).
HELD_FAULTS: tuple[str, ...] = (
    "voltage-sign",
    "voltage-offset",
    "encoder-sign",
    "encoder-offset",
    "alpha-sign",
    "alpha-offset",
    "beta-sign",
    "beta-offset",
    "camera-mirror",
    "camera-delta1",
    "camera-delta2",
    "camera-delta3",
)
