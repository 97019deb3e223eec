"""The robot of section 1 as a MuJoCo model (MJCF).

The model is planar, as the paper's robot is: every body moves in the vertical plane
y = 0 (x horizontal, z up; a positive angle turns about -y, so that alpha > 0 tilts
the rod towards -x as (1.1) has it).

=================  ==========================================================  ===========
body               joints                                                      inertia
=================  ==========================================================  ===========
``cylinder``       ``cylinder_x``, ``cylinder_z`` (slides), ``cylinder_psi``   m0, J0
                   (hinge; psi = alpha - beta is its rotation)
``board``          ``board_x``, ``board_z`` (slides of O'), ``alpha`` (hinge)   M, J at C
``flywheel``       ``phi`` (hinge on the rod at B, distance l)                  m, J_m
``rotor``          ``rotor`` (hinge at C), geared: rotor = gamma phi            J_u
=================  ==========================================================  ===========

The cylinder and the board are free in the plane: they are held together only by the
two contacts (cylinder-floor, board-cylinder) and roll because friction holds the
contact points, as in the real robot.  Rolling without slip is what the paper assumes;
in MuJoCo's soft-contact model it takes:

* elliptic friction cones with ``impratio`` 10 (friction ten times harder than the
  normal direction), ``noslip_iterations`` 10 (a post-pass that removes the creep the
  soft friction constraint leaves), friction ``mu_board``, ``mu_floor`` (default 0.8,
  the engine's :class:`~equilibrist.sim.options.Limits`; the section 7 robot needs
  |T|/N <= 0.05 from alpha0 = 0.01);
* stiff contacts: ``solref`` time constant 2 ``timestep`` (the stiffest MuJoCo
  allows), damping ratio 1, ``solimp`` 0.99 ... 0.999 over 1e-5 m, which leaves
  penetrations below 1e-7 m;
* the RK4 integrator (the semi-implicit Euler of MuJoCo's default is first order: its
  error at 1e-4 s is ten times RK4's at 5e-4 s here);
* exact contact geometry: with ``collision="sphere"`` (default) the cylinder collides
  as a sphere of radius R centred on its axis.  In the plane of motion y = 0, where all
  the contacts are, its section is the cylinder's circle, so the contact points and
  normals are the cylinder's, computed by MuJoCo's analytic sphere-plane and
  sphere-box tests.  ``collision="cylinder"`` uses a cylinder geom; MuJoCo finds its
  box contact with the iterative convex collider, whose tolerance shows up as slip and
  beta error (tests/test_export_mjcf.py, docs/export.md).

The gear is a joint equality constraint rotor = gamma phi (solved as stiffly as the
contacts).  The drive (4.1) acts on phi: a motor actuator ``drive`` with gear c1, its
control the voltage u limited to [-u0, u0] (4.5; MuJoCo does not quantize), and the
back-EMF as the joint damping c2 of ``phi``.  A fixed tendon ``beta`` (alpha - psi)
and sensors ``alpha``, ``beta``, ``alpha_dot``, ``beta_dot``, ``phi_dot`` give the
reduced state of section 3.

:func:`mujoco_state` and :func:`reduced_state` convert between the paper's state
(alpha, beta, phi, alpha', beta', phi') and MuJoCo's ``qpos``, ``qvel`` (joint order
as above); :func:`slip` measures how far each contact has slipped.  Nothing here
imports ``mujoco``: the model is text.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING
from xml.sax.saxutils import quoteattr

from ..errors import ParameterError
from ..names import COLLISIONS as _COLLISIONS
from ..names import DEFAULT_BOARD_HALF_LENGTH, DEFAULT_MU
from ..params import RobotParams

if TYPE_CHECKING:  # numpy is imported where arrays are made: the options need none
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

__all__ = [
    "COLLISIONS",
    "JOINTS",
    "MjcfOptions",
    "mjcf",
    "mujoco_state",
    "reduced_state",
    "slip",
]

#: The joints of the model, in ``qpos``/``qvel`` order.
JOINTS: tuple[str, ...] = (
    "cylinder_x",
    "cylinder_z",
    "cylinder_psi",
    "board_x",
    "board_z",
    "alpha",
    "phi",
    "rotor",
)
#: How the cylinder collides (see the module docstring).
COLLISIONS: tuple[str, ...] = _COLLISIONS
#: Share of M carried by the rotor body (placed at C, so the sum is M at C as in (1.4)).
ROTOR_MASS_SHARE = 0.01


def _positive(name: str, value: object, upper: float = math.inf) -> None:
    ok = (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and 0 < value <= upper
        and (math.isfinite(value) or upper == math.inf)
    )
    if not ok:
        allowed = "> 0" if upper == math.inf else f"in (0, {upper:g}]"
        raise ParameterError(f"`{name}` must be {allowed}: {value!r}", field=name, value=value)


@dataclass(frozen=True)
class MjcfOptions:
    """How the model is built (the physics is the robot's; these are MuJoCo's settings).

    Attributes
    ----------
    timestep
        MuJoCo's step, s (RK4); the contacts' time constant is twice it.
    collision
        ``"sphere"`` (exact planar contacts, default) or ``"cylinder"``.
    board_half_length
        Half-length of the board DE, m (the engine's default 0.5).
    mu_board, mu_floor
        Friction coefficients of the board-cylinder and cylinder-floor contacts.
    board_thickness, width
        Thickness of the board box and half-width of the bodies along y, m (the
        paper's board is a line; the box's lower face is that line).

    Raises
    ------
    ParameterError
        For a value that is not allowed, naming it.
    """

    timestep: float = 5e-4
    collision: str = "sphere"
    board_half_length: float = DEFAULT_BOARD_HALF_LENGTH
    mu_board: float = DEFAULT_MU
    mu_floor: float = DEFAULT_MU
    board_thickness: float = 0.01
    width: float = 0.1

    def __post_init__(self) -> None:
        _positive("timestep", self.timestep, 0.01)
        if self.collision not in COLLISIONS:
            raise ParameterError(
                f"`collision` must be one of {', '.join(COLLISIONS)}: {self.collision!r}",
                field="collision",
                value=self.collision,
            )
        for name in ("board_half_length", "board_thickness", "width"):
            _positive(name, getattr(self, name), 100.0)
        for name in ("mu_board", "mu_floor"):
            _positive(name, getattr(self, name), 100.0)


def _f(x: float) -> str:
    return repr(float(x))


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def mjcf(
    params: RobotParams,
    *,
    options: MjcfOptions | None = None,
    initial: ArrayLike | None = None,
) -> str:
    """The MJCF text of the robot ``params``.

    Parameters
    ----------
    params
        The robot (section 7 by default in the command).
    options
        MuJoCo's settings (:class:`MjcfOptions`).
    initial
        A state (alpha, beta, phi, alpha', beta', phi') for the keyframe ``initial``
        (default: upright at rest).

    Examples
    --------
    >>> from equilibrist import RobotParams
    >>> text = mjcf(RobotParams())
    >>> text.startswith('<mujoco model="equilibrist">'), 'name="drive"' in text
    (True, True)
    """
    import numpy as np

    o = MjcfOptions() if options is None else options
    p = params
    R, L, h, w = p.R, o.board_half_length, o.board_thickness, o.width
    m_rotor = ROTOR_MASS_SHARE * p.M
    solref = f"{_f(2.0 * o.timestep)} 1"
    solimp = "0.99 0.999 1e-05"
    cyl_i = p.m0 * (3.0 * R**2 + (2.0 * w) ** 2) / 12.0  # about x and z: unused in plane
    if o.collision == "sphere":
        cylinder_geoms = (
            f'      <geom name="cylinder" type="cylinder" size="{_v(R, w)}" zaxis="0 1 0" '
            'contype="0" conaffinity="0" group="1" rgba="0.55 0.4 0.25 1"/>\n'
            f'      <geom name="cylinder_contact" type="sphere" size="{_f(R)}" contype="0" '
            'conaffinity="0" group="3" rgba="0 0 0 0"/>\n'
        )
        contact_geom = "cylinder_contact"
    else:
        cylinder_geoms = (
            f'      <geom name="cylinder" type="cylinder" size="{_v(R, w)}" zaxis="0 1 0" '
            'contype="0" conaffinity="0" rgba="0.55 0.4 0.25 1"/>\n'
        )
        contact_geom = "cylinder"
    ccd = ' ccd_tolerance="1e-10" ccd_iterations="1000"' if o.collision == "cylinder" else ""
    qpos, qvel = mujoco_state(p, np.zeros(6) if initial is None else initial)
    rod_r = 0.01
    fly_r = math.sqrt(2.0 * p.J_m / p.m)  # a disc of the flywheel's m and J_m (drawing)
    fields = ", ".join(f"{k}={v!r}" for k, v in p.to_dict().items())
    header = f"generated by equilibrist export-mjcf from RobotParams({fields})"
    return f"""<mujoco model="equilibrist">
  <!-- {header.replace("--", "- -")} -->
  <!-- The robot-equilibrist of Golubev (2002), section 1: planar, rolling by friction;
       see equilibrist.export.mjcf for the model and its contact settings. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(o.timestep)}" integrator="RK4" gravity="0 0 {_f(-p.g)}" cone="elliptic"
          impratio="10" noslip_iterations="10"{ccd}/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <worldbody>
    <light pos="0 -3 3" dir="0 1 -1"/>
    <geom name="floor" type="plane" size="5 1 0.1" contype="0" conaffinity="0"
          rgba="0.8 0.8 0.8 1"/>
    <body name="cylinder" pos="0 0 {_f(R)}">
      <joint name="cylinder_x" type="slide" axis="1 0 0"/>
      <joint name="cylinder_z" type="slide" axis="0 0 1"/>
      <joint name="cylinder_psi" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 0" mass="{_f(p.m0)}" diaginertia="{_v(cyl_i, p.J0, cyl_i)}"/>
{cylinder_geoms}    </body>
    <body name="board" pos="0 0 {_f(2.0 * R)}">
      <joint name="board_x" type="slide" axis="1 0 0"/>
      <joint name="board_z" type="slide" axis="0 0 1"/>
      <joint name="alpha" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 {_f(p.a)}" mass="{_f(p.M - m_rotor)}" diaginertia="{_v(p.J, p.J, p.J)}"/>
      <geom name="board" type="box" pos="0 0 {_f(h / 2)}" size="{_v(L, w, h / 2)}"
            contype="0" conaffinity="0" rgba="0.3 0.5 0.7 1"/>
      <geom name="rod" type="capsule" fromto="0 0 {_f(h)} 0 0 {_f(p.l)}" size="{_f(rod_r)}"
            contype="0" conaffinity="0" mass="0" rgba="0.3 0.3 0.3 1"/>
      <body name="flywheel" pos="0 0 {_f(p.l)}">
        <joint name="phi" type="hinge" axis="0 -1 0" damping="{_f(p.c2)}"/>
        <inertial pos="0 0 0" mass="{_f(p.m)}" diaginertia="{_v(p.J_m / 2, p.J_m, p.J_m / 2)}"/>
        <geom name="flywheel" type="cylinder" size="{_v(fly_r, 0.01)}" zaxis="0 1 0"
              contype="0" conaffinity="0" mass="0" rgba="0.8 0.3 0.2 1"/>
      </body>
      <body name="rotor" pos="0 0 {_f(p.a)}">
        <joint name="rotor" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0" mass="{_f(m_rotor)}" diaginertia="{_v(p.J_u, p.J_u, p.J_u)}"/>
      </body>
    </body>
  </worldbody>
  <contact>
    <pair name="floor_contact" geom1="floor" geom2={quoteattr(contact_geom)} condim="3"
          friction="{_v(o.mu_floor, o.mu_floor)} 0 0 0" solref="{solref}" solimp="{solimp}"/>
    <pair name="board_contact" geom1="board" geom2={quoteattr(contact_geom)} condim="3"
          friction="{_v(o.mu_board, o.mu_board)} 0 0 0" solref="{solref}" solimp="{solimp}"/>
    <pair name="board_floor" geom1="board" geom2="floor" condim="3"
          friction="{_v(o.mu_floor, o.mu_floor)} 0 0 0" solref="{solref}" solimp="{solimp}"/>
  </contact>
  <equality>
    <joint name="gear" joint1="rotor" joint2="phi" polycoef="0 {_f(p.gamma)} 0 0 0"
           solref="{solref}" solimp="{solimp}"/>
  </equality>
  <tendon>
    <fixed name="beta">
      <joint joint="alpha" coef="1"/>
      <joint joint="cylinder_psi" coef="-1"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="drive" joint="phi" gear="{_f(p.c1)}" ctrlrange="{_v(-p.u0, p.u0)}"/>
  </actuator>
  <sensor>
    <jointpos name="alpha" joint="alpha"/>
    <tendonpos name="beta" tendon="beta"/>
    <jointvel name="alpha_dot" joint="alpha"/>
    <tendonvel name="beta_dot" tendon="beta"/>
    <jointvel name="phi_dot" joint="phi"/>
  </sensor>
  <keyframe>
    <key name="initial" qpos="{_v(*qpos)}" qvel="{_v(*qvel)}"/>
  </keyframe>
</mujoco>
"""


def _state(state: ArrayLike) -> NDArray[np.float64]:
    import numpy as np

    x = np.asarray(state, dtype=float)
    if x.shape[-1:] != (6,):
        raise ParameterError(
            f"`state` must have last axis of length 6, got {x.shape}", field="state"
        )
    return x


def mujoco_state(
    params: RobotParams, state: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``qpos``, ``qvel`` (joint order :data:`JOINTS`) of the paper's state.

    Positions from (1.1) with the cylinder rolled by psi = alpha - beta to G = (-R psi,
    R); velocities their time derivatives; the rotor at gamma phi.

    Examples
    --------
    >>> from equilibrist import RobotParams
    >>> qpos, qvel = mujoco_state(RobotParams(), [0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    >>> round(float(qpos[0]), 6), round(float(qpos[5]), 6)  # G moved by -R psi; alpha
    (-0.0005, 0.01)
    """
    import numpy as np

    x = _state(state)
    p = params
    al, be, ph, da, db, dp = (x[..., i] for i in range(6))
    sa, ca = np.sin(al), np.cos(al)
    psi, dpsi = al - be, da - db
    x_o = -p.R * (al + sa - be * (1.0 + ca))
    z_o = p.R * (1.0 + ca + be * sa)
    dx_o = -p.R * (da + ca * da - db * (1.0 + ca) + be * sa * da)
    dz_o = p.R * (-sa * da + db * sa + be * ca * da)
    zero = np.zeros_like(al)
    qpos = np.stack([-p.R * psi, zero, psi, x_o, z_o - 2.0 * p.R, al, ph, p.gamma * ph], -1)
    qvel = np.stack([-p.R * dpsi, zero, dpsi, dx_o, dz_o, da, dp, p.gamma * dp], -1)
    return qpos, qvel


def reduced_state(qpos: ArrayLike, qvel: ArrayLike) -> NDArray[np.float64]:
    """The paper's state (alpha, beta, phi, alpha', beta', phi') of ``qpos``, ``qvel``.

    beta = alpha - psi, as the cylinder's rotation psi = alpha - beta (sect. 1).
    """
    import numpy as np

    q = np.asarray(qpos, dtype=float)
    v = np.asarray(qvel, dtype=float)
    return np.stack(
        [q[..., 5], q[..., 5] - q[..., 2], q[..., 6], v[..., 5], v[..., 5] - v[..., 2], v[..., 6]],
        -1,
    )


def slip(params: RobotParams, qpos: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """How far each contact has slipped and how deep it penetrates, m, from ``qpos``.

    ``floor``: x_G + R psi, which rolling without slip keeps at its start value 0;
    ``board``: the contact's distance from O' along the board, (G - O') . x', plus
    R beta (without slip the board touches the cylinder at -R beta from O', sect. 1);
    ``floor_depth``: R - z_G; ``board_depth``: R minus the distance of G from the board
    line (positive: penetrating).
    """
    import numpy as np

    q = np.asarray(qpos, dtype=float)
    p = params
    x_g, z_g, psi = q[..., 0], p.R + q[..., 1], q[..., 2]
    x_o, z_o, al = q[..., 3], 2.0 * p.R + q[..., 4], q[..., 5]
    dx, dz = x_g - x_o, z_g - z_o
    along = dx * np.cos(al) + dz * np.sin(al)
    normal = -dx * np.sin(al) + dz * np.cos(al)  # G below the board: -R without penetration
    return {
        "floor": x_g + p.R * psi,
        "board": along + p.R * (al - psi),
        "floor_depth": p.R - z_g,
        "board_depth": p.R + normal,
    }
