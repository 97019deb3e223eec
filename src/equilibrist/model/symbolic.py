"""Independent symbolic derivation of the equations of motion (1.6) with sympy.

Nothing here is copied from the paper's (1.2)-(1.6): the kinetic energy is assembled
body by body from the point positions (1.1), the potential energy from the heights of
the centres of mass, the generalized force from the virtual work of the drive torque,
and the Lagrange equations of the second kind are formed mechanically.  The tests in
``tests/test_symbolic.py`` then show that the result coincides *identically* with the
printed (1.3)-(1.6), and numerically with :mod:`equilibrist.model.dynamics`.

Conventions (Golubev 2002, sect. 1): plane Oxz with x horizontal and z vertical,
angles positive counter-clockwise (from +x towards +z).  The board DE has the
direction (cos alpha, sin alpha) and the rod O'B the direction (-sin alpha, cos alpha),
which is what (1.1) encodes.  The cylinder turns by psi = alpha - beta, so its centre
is G = (-R psi, R) and it rolls on the floor without slip.

sympy is an optional dependency (``pip install equilibrist[test]``); it is imported
lazily inside the functions so that importing this module never requires it.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams

if TYPE_CHECKING:  # pragma: no cover - typing only
    import sympy

__all__ = [
    "PARAM_SYMBOLS",
    "LagrangeModel",
    "NumericModel",
    "derive_lagrange",
    "no_slip_residuals",
    "numeric_model",
    "rod_point",
    "time_derivative",
    "verify_no_slip",
]

#: RobotParams fields that enter the mechanics (c1, c2, u0 only enter through Q).
PARAM_SYMBOLS: tuple[str, ...] = (
    "l",
    "a",
    "J_u",
    "J_m",
    "R",
    "M",
    "J",
    "m0",
    "J0",
    "gamma",
    "m",
    "g",
)


def _sympy() -> Any:
    """Import sympy or fail with an installation hint (it is an optional dependency)."""
    try:
        import sympy
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "equilibrist.model.symbolic needs sympy; install it with "
            "`pip install equilibrist[test]`"
        ) from err
    return sympy


@dataclass(frozen=True)
class LagrangeModel:
    """Result of :func:`derive_lagrange`: symbols and sympy expressions.

    Attributes
    ----------
    q, qd, qdd
        Generalized coordinates (alpha, beta, phi), their velocities and accelerations,
        as plain real sympy symbols (time derivatives are taken by the chain rule, see
        :func:`time_derivative`).
    params
        ``{field name: symbol}`` for :data:`PARAM_SYMBOLS`; masses, inertias, lengths
        and g are positive, ``gamma`` is only real.
    Q
        Symbol of the generalized force that works on phi (the drive torque).
    points
        ``{name: 2x1 ImmutableMatrix}``: positions (x, z) of O', B, C (1.1), of the
        cylinder centre G and of the board-cylinder contact P.
    angles
        ``{body: absolute rotation angle}`` (counter-clockwise) of each rigid body.
    T_parts
        Kinetic energy of each body: ``board`` (board + rod, mass M at C, inertia J),
        ``flywheel`` (m at B, J_m), ``rotor`` (J_u, its mass is counted in M) and
        ``cylinder`` (m0 at G, J0).
    T, V, L
        Total kinetic energy, potential energy (including the cylinder's constant
        m0 g R) and Lagrangian T - V.
    generalized_forces
        (Q_alpha, Q_beta, Q_phi) from the virtual work of the drive torque.
    equations
        The three Lagrange residuals ``d/dt dL/dq'_i - dL/dq_i - Q_i`` (each = 0 on
        motions); linear in ``qdd``.
    mass_matrix, force_vector
        ``equations == mass_matrix * qdd - force_vector``, i.e. (1.6) written as
        ``mass_matrix @ qdd = force_vector`` in the arrangement of
        :func:`equilibrist.model.dynamics.mass_matrix` / ``force_vector`` (the
        flywheel coupling a_alphaphi phi'' sits in the matrix, Q in the last row).
    """

    q: tuple[sympy.Symbol, sympy.Symbol, sympy.Symbol]
    qd: tuple[sympy.Symbol, sympy.Symbol, sympy.Symbol]
    qdd: tuple[sympy.Symbol, sympy.Symbol, sympy.Symbol]
    params: Mapping[str, sympy.Symbol]
    Q: sympy.Symbol
    points: Mapping[str, sympy.ImmutableMatrix]
    angles: Mapping[str, sympy.Expr]
    T_parts: Mapping[str, sympy.Expr]
    T: sympy.Expr
    V: sympy.Expr
    L: sympy.Expr
    generalized_forces: tuple[sympy.Expr, sympy.Expr, sympy.Expr]
    equations: tuple[sympy.Expr, sympy.Expr, sympy.Expr]
    mass_matrix: sympy.ImmutableMatrix
    force_vector: sympy.ImmutableMatrix

    @property
    def state(self) -> tuple[sympy.Symbol, ...]:
        """(alpha, beta, phi, alpha', beta', phi'), the order of the numeric state."""
        return (*self.q, *self.qd)


def time_derivative(
    expr: Any,
    q: tuple[Any, ...],
    qd: tuple[Any, ...],
    qdd: tuple[Any, ...] | None = None,
) -> Any:
    """Total time derivative by the chain rule, d/dt f(q, q') = f_q q' + f_q' q''.

    The system is scleronomic (no explicit time), so this is exact.  Works for
    expressions and matrices.

    Parameters
    ----------
    expr
        sympy expression or matrix in the symbols ``q`` (and ``qd`` if ``qdd`` given).
    q, qd, qdd
        Coordinate, velocity and acceleration symbols.  With ``qdd`` omitted, ``expr``
        must not depend on ``qd``.
    """
    out = sum((expr.diff(qi) * vi for qi, vi in zip(q, qd, strict=True)), 0 * expr)
    if qdd is not None:
        out = out + sum((expr.diff(vi) * ai for vi, ai in zip(qd, qdd, strict=True)), 0 * expr)
    return out


def _perp(r: Any) -> Any:
    """k x r in the plane: the velocity field of a unit counter-clockwise rotation."""
    sp = _sympy()
    return sp.Matrix([-r[1], r[0]])


def rod_point(model: LagrangeModel, zp: Any) -> Any:
    """Position (x, z) of the rod point at height ``zp`` above the board, from (1.1).

    (1.1) gives O', B (height l) and C (height a); every point of the rod O'B is
    ``O' + z' (-sin alpha, cos alpha)``.
    """
    sp = _sympy()
    alpha = model.q[0]
    return sp.ImmutableMatrix(
        model.points["O_prime"] + zp * sp.Matrix([-sp.sin(alpha), sp.cos(alpha)])
    )


@functools.lru_cache(maxsize=1)
def derive_lagrange() -> LagrangeModel:
    """Derive T, V, Q and the Lagrange equations of the robot from first principles.

    The kinetic energy is the sum over the four rigid bodies (Koenig's theorem: mass
    times centre velocity squared plus central inertia times absolute angular velocity
    squared, halved); point velocities come from differentiating the positions (1.1),
    not from the printed (1.2)/(1.3).  The result is cached (sympy expressions are
    immutable, the mappings are read-only views).

    Returns
    -------
    LagrangeModel
        Symbols and expressions; see its docstring.

    Raises
    ------
    ImportError
        If sympy is not installed.

    References
    ----------
    Yu. F. Golubev, "Robot-equilibrist", Keldysh Institute preprint, 2002, eqs.
    (1.1)-(1.6).
    """
    sp = _sympy()
    alpha, beta, phi = q = sp.symbols("alpha beta phi", real=True)
    qd = sp.symbols("alpha_dot beta_dot phi_dot", real=True)
    qdd = sp.symbols("alpha_ddot beta_ddot phi_ddot", real=True)
    par = {
        n: sp.Symbol(n, real=True) if n == "gamma" else sp.Symbol(n, positive=True)
        for n in PARAM_SYMBOLS
    }
    l, a, J_u, J_m, R, M, J, m0, J0, gamma, m, g = (par[n] for n in PARAM_SYMBOLS)
    Q = sp.Symbol("Q", real=True)

    # ---- positions, eq. (1.1); G from rolling without slip on the floor
    psi = alpha - beta  # rotation of the cylinder (sect. 1)
    sa, ca = sp.sin(alpha), sp.cos(alpha)
    rod = sp.Matrix([-sa, ca])  # unit vector O'->B
    O = sp.Matrix([-R * (alpha + sa - beta * (1 + ca)), R * (1 + ca + beta * sa)])
    B = O + l * rod
    C = O + a * rod
    G = sp.Matrix([-R * psi, R])
    P = G + R * sp.Matrix([-sa, ca])  # board-cylinder contact: G + R * (board normal)
    points = {"O_prime": O, "B": B, "C": C, "G": G, "P": P}

    # absolute counter-clockwise rotation angles of the bodies; the rotor turns gamma
    # times faster than the flywheel *relative to the robot body* it is mounted on
    angles = {
        "board": alpha,
        "flywheel": alpha + phi,
        "rotor": alpha + gamma * phi,
        "cylinder": psi,
    }

    def vel2(r: Any) -> Any:
        v = time_derivative(r, q, qd)
        return (v.T * v)[0, 0]

    def omega(body: str) -> Any:
        return time_derivative(angles[body], q, qd)

    half = sp.Rational(1, 2)
    T_parts = {
        "board": half * M * vel2(C) + half * J * omega("board") ** 2,
        "flywheel": half * m * vel2(B) + half * J_m * omega("flywheel") ** 2,
        # the rotor's axis is fixed in the robot body; its mass is already in M
        "rotor": half * J_u * omega("rotor") ** 2,
        "cylinder": half * m0 * vel2(G) + half * J0 * omega("cylinder") ** 2,
    }
    T = sum(T_parts.values(), sp.Integer(0))

    # ---- potential energy from the heights of the centres of mass; the cylinder's
    # centre stays at height R, kept for completeness (it drops out of the equations)
    V = g * (M * C[1] + m * B[1] + m0 * G[1])

    # ---- generalized forces from virtual work: the drive applies Q to the flywheel and
    # the reaction -Q to the robot body (gearbox and stator are part of it), so
    # dW = Q d(alpha + phi) - Q d(alpha) = Q dphi; gravity is already in V.
    rel = angles["flywheel"] - angles["board"]
    Qgen = tuple(Q * sp.diff(rel, qi) for qi in q)

    Lag = T - V
    eqs = []
    for qi, vi, Qi in zip(q, qd, Qgen, strict=True):
        p_i = sp.diff(Lag, vi)
        eqs.append(sp.expand(time_derivative(p_i, q, qd, qdd) - sp.diff(Lag, qi) - Qi))
    # the residuals are linear in qdd: split into  mass_matrix * qdd - force_vector
    Mm = sp.Matrix(3, 3, lambda i, j: sp.diff(eqs[i], qdd[j]))
    Fv = sp.Matrix([-e.subs(dict.fromkeys(qdd, 0)) for e in eqs])
    Mm = Mm.applyfunc(lambda x: sp.trigsimp(sp.factor_terms(sp.expand(x))))
    Fv = Fv.applyfunc(lambda x: sp.trigsimp(sp.expand(x)))

    return LagrangeModel(
        q=q,
        qd=qd,
        qdd=qdd,
        params=MappingProxyType(par),
        Q=Q,
        points=MappingProxyType({k: sp.ImmutableMatrix(v) for k, v in points.items()}),
        angles=MappingProxyType(angles),
        T_parts=MappingProxyType(T_parts),
        T=T,
        V=V,
        L=Lag,
        generalized_forces=Qgen,
        equations=tuple(eqs),
        mass_matrix=sp.ImmutableMatrix(Mm),
        force_vector=sp.ImmutableMatrix(Fv),
    )


def no_slip_residuals(model: LagrangeModel | None = None) -> dict[str, Any]:
    """Expressions that vanish identically iff (1.1) respects the contact constraints.

    * ``board_contact_x/z``: velocity of the *board's* material point at the contact
      P minus the *cylinder's* material velocity there (rolling without slip of the
      board on the cylinder).  Both are rigid-body velocity fields: from O' with the
      board's angular velocity alpha', and from G with the cylinder's psi' =
      alpha' - beta'.
    * ``floor_contact_x/z``: cylinder's material velocity at its floor contact G -
      (0, R) (rolling without slip on the floor).
    * ``contact_on_board_x/z``: O' - P - R beta (cos alpha, sin alpha), i.e. P lies on
      the board at the distance R beta from O' (the rolled-off arc).
    * ``contact_on_circle``, ``board_tangent``: |P - G|^2 - R^2 and (P - G) . board
      direction: P is on the cylinder and the board is tangent to it there.
    """
    sp = _sympy()
    mdl = derive_lagrange() if model is None else model
    alpha = mdl.q[0]
    R = mdl.params["R"]
    O, G, P = (sp.Matrix(mdl.points[k]) for k in ("O_prime", "G", "P"))
    w_board = time_derivative(mdl.angles["board"], mdl.q, mdl.qd)
    w_cyl = time_derivative(mdl.angles["cylinder"], mdl.q, mdl.qd)
    vO = time_derivative(O, mdl.q, mdl.qd)
    vG = time_derivative(G, mdl.q, mdl.qd)
    v_board_P = vO + w_board * _perp(P - O)
    v_cyl_P = vG + w_cyl * _perp(P - G)
    floor = sp.Matrix([G[0], 0])
    v_cyl_floor = vG + w_cyl * _perp(floor - G)
    along = sp.Matrix([sp.cos(alpha), sp.sin(alpha)])
    on_board = O - P - R * mdl.q[1] * along
    d = P - G
    return {
        "board_contact_x": v_board_P[0] - v_cyl_P[0],
        "board_contact_z": v_board_P[1] - v_cyl_P[1],
        "floor_contact_x": v_cyl_floor[0],
        "floor_contact_z": v_cyl_floor[1],
        "contact_on_board_x": on_board[0],
        "contact_on_board_z": on_board[1],
        "contact_on_circle": (d.T * d)[0, 0] - R**2,
        "board_tangent": (d.T * along)[0, 0],
    }


def verify_no_slip(model: LagrangeModel | None = None) -> dict[str, bool]:
    """Simplify every :func:`no_slip_residuals` entry; ``{name: True}`` where it is 0."""
    sp = _sympy()
    return {k: sp.simplify(v) == 0 for k, v in no_slip_residuals(model).items()}


class NumericModel(NamedTuple):
    """Lambdified :func:`derive_lagrange` result bound to one :class:`RobotParams`.

    ``mass_matrix(state)`` has shape ``(..., 3, 3)`` and ``force_vector(state, Q)``
    shape ``(..., 3)``, with the signatures (minus ``params``) and arrangement of
    :func:`equilibrist.model.dynamics.mass_matrix` / ``force_vector``.
    """

    mass_matrix: Callable[[ArrayLike], NDArray[np.float64]]
    force_vector: Callable[[ArrayLike, ArrayLike], NDArray[np.float64]]


@functools.lru_cache(maxsize=1)
def _compiled() -> tuple[list[Callable[..., Any]], list[Callable[..., Any]], tuple[str, ...]]:
    """Lambdify each entry once, with the parameters as arguments (reused per params)."""
    sp = _sympy()
    mdl = derive_lagrange()
    names = PARAM_SYMBOLS
    args = [*mdl.state, *(mdl.params[n] for n in names), mdl.Q]
    # dummify: parameter names such as gamma/beta must not clash with numpy functions
    mm = [sp.lambdify(args, e, modules="numpy", dummify=True) for e in mdl.mass_matrix]
    fv = [sp.lambdify(args, e, modules="numpy", dummify=True) for e in mdl.force_vector]
    return mm, fv, names


def numeric_model(params: RobotParams) -> NumericModel:
    """Numpy functions of the symbolically derived (1.6) for the given parameters.

    Parameters
    ----------
    params
        Robot parameters; only the mechanical ones (and g) are used.

    Returns
    -------
    NumericModel
        Batch-first ``mass_matrix(state)`` and ``force_vector(state, Q)``.
    """
    mm, fv, names = _compiled()
    values = [getattr(params, n) for n in names]

    def _as_state(state: ArrayLike) -> NDArray[np.float64]:
        x = np.asarray(state, dtype=float)
        if x.shape[-1:] != (6,):
            raise ValueError(f"`state` must have last axis of length 6, got shape {x.shape}")
        return x

    def mass_matrix(state: ArrayLike) -> NDArray[np.float64]:
        x = _as_state(state)
        cols = [x[..., i] for i in range(6)]
        # constant entries lambdify to scalars; broadcast them to the batch shape
        ent = [np.broadcast_to(f(*cols, *values, 0.0), x.shape[:-1]) for f in mm]
        return np.stack(ent, axis=-1).reshape((*x.shape[:-1], 3, 3))

    def force_vector(state: ArrayLike, Q: ArrayLike) -> NDArray[np.float64]:
        x = _as_state(state)
        cols = [x[..., i] for i in range(6)]
        Qa = np.asarray(Q, dtype=float)
        ent = [np.broadcast_to(f(*cols, *values, Qa), x.shape[:-1]) for f in fv]
        return np.stack(ent, axis=-1)

    return NumericModel(mass_matrix=mass_matrix, force_vector=force_vector)
