"""The motions of section 1 as references a feedback controller tracks under 12 V.

Section 1 of the paper moves the robot by choosing the flywheel acceleration: case 1
(alpha = const: beta'' = -g c sin(alpha) / (R a'_bb), the contact point accelerates
along the board), case 2 (alpha = 0: beta'' = 0, the board slides at constant speed
while phi'' = -g c beta / (R a_alphaphi)), and the harmonic transfer (1.9)-(1.11) that
flips the board from alpha0 to -alpha0.  Here each is a :class:`Manoeuvre`: a profile
alpha(t) (smooth ramps and pulses, or (1.9) itself), completed to a trajectory of the
full nonlinear model (1.6) + (4.1) by computed torque
(:func:`~equilibrist.analysis.stationary.computed_torque`: beta'' from the second
equation, phi'' from the consistency condition, Q from the third, u from (4.1)), which
gives the reference state and its feed-forward voltage u_ff(t).  A registered linear
controller tracks it, u = u_ff(t) + k . (x - x_ref(t)) (4.3), saturated (4.5), sampled,
delayed and measured like any run (:mod:`equilibrist.sim.controllers` take the
reference), after which the same controller holds the robot upright.

Before anything runs, :func:`feasibility` checks the reference against the drive - the
peak feed-forward voltage against u0 (leaving headroom for the feedback) and the
flywheel speed against the motor's no-load speed |c1| u0 / c2 - and against the floor
and the board's ends, and says which limit binds by how much.

What the model allows (checked in the tests): the only equilibrium of (1.6) under the
rolling constraints (1.1) is alpha = beta = 0, where the robot stands over the origin:
the floor position of O' is x_o = -R (alpha + sin alpha - beta (1 + cos alpha)) = 2 R beta
at alpha = 0, and holding alpha = 0 at beta* != 0 needs phi'' = -g c beta* / (R a_alphaphi)
for as long as it is held, so the flywheel speeds up until the drive runs out of
voltage.  A position on the floor other than 0 can therefore be reached and held for a
while (:func:`move_reference` says how long), but not kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .analysis.null_controllable import largest_along
from .analysis.stationary import beta_gain, computed_torque
from .errors import ParameterError
from .names import TILT_LIMIT
from .params import RobotParams

__all__ = [
    "KINDS",
    "Feasibility",
    "Manoeuvre",
    "feasibility",
    "hold_time",
    "largest_move",
    "linear_move_reference",
    "longest",
    "move_reference",
    "no_load_speed",
    "slide_reference",
    "tilt_reference",
    "transfer_omega_range",
    "transfer_reference",
]

#: The regimes of section 1 and the set-point move.
KINDS: tuple[str, ...] = ("transfer", "tilt", "slide", "move")
#: Time step of a reference, s (interpolated linearly in between).
REFERENCE_DT = 1e-3
#: Share of u0 the feed-forward may use; the rest is the feedback's headroom.
VOLTAGE_SHARE = 0.85
#: Share of the no-load speed the flywheel may reach (near it the motor has no torque).
SPEED_SHARE = 0.85
#: Largest null-controllable value (sect. 5) of the state a motion ends in, from which the
#: feedback brings the robot upright (1 is the limit of any controller).
RECOVERY_SHARE = 0.8
_REDUCED = [0, 1, 3, 4, 5]


def no_load_speed(params: RobotParams) -> float:
    """|c1| u0 / c2: the flywheel speed at which u0 only balances the back-EMF (4.1), rad/s."""
    return math.inf if params.c2 == 0 else abs(params.c1) * params.u0 / params.c2


# ----------------------------------------------------------------- alpha profiles
@dataclass(frozen=True)
class _Profile:
    """alpha(t), alpha'(t), alpha''(t) as a sum of pieces; t in s."""

    pieces: tuple[Callable[[float], tuple[float, float, float]], ...]
    end: float

    def __call__(self, t: float) -> tuple[float, float, float]:
        a = da = dda = 0.0
        for piece in self.pieces:
            x, dx, ddx = piece(t)
            a += x
            da += dx
            dda += ddx
        return a, da, dda


#: Integral of a unit :func:`_bump` over its duration T, in units of T.
BUMP_AREA = 3.0 / 8.0
#: Relative miss of the asked speed or position that a corrected reference may keep.
REACH_TOLERANCE = 0.01


def _bump(t0: float, T: float, A: float) -> Callable[[float], tuple[float, float, float]]:
    """A ((1 - cos(2 pi (t - t0) / T)) / 2)^2 on [t0, t0 + T]: zero with zero slope and
    zero curvature at the ends (so alpha'' is continuous), area :data:`BUMP_AREA` A T."""
    w = 2.0 * math.pi / T

    def f(t: float) -> tuple[float, float, float]:
        if t <= t0 or t >= t0 + T:
            return 0.0, 0.0, 0.0
        s = w * (t - t0)
        c, sn = math.cos(s), math.sin(s)
        return (
            A * (0.5 * (1 - c)) ** 2,
            A * w * 0.5 * (1 - c) * sn,
            A * w * w * 0.5 * (sn * sn + c - c * c),
        )

    return f


def _ramp(t0: float, T: float, A: float) -> Callable[[float], tuple[float, float, float]]:
    """A smooth step 0 -> A over [t0, t0 + T] (quintic: zero slope and curvature at the ends)."""

    def f(t: float) -> tuple[float, float, float]:
        if t <= t0:
            return 0.0, 0.0, 0.0
        if t >= t0 + T:
            return A, 0.0, 0.0
        s = (t - t0) / T
        return (
            A * (10 * s**3 - 15 * s**4 + 6 * s**5),
            A * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
            A * (60 * s - 180 * s**2 + 120 * s**3) / T**2,
        )

    return f


# ----------------------------------------------------------------- references
@dataclass(frozen=True, eq=False)
class Manoeuvre:
    """A trajectory of the full model (1.6) + (4.1) and its feed-forward voltage.

    Attributes
    ----------
    kind
        One of :data:`KINDS`.
    params
        The robot the reference is a trajectory of.
    t
        Times, s, from 0 to the end of the motion (steps of :data:`REFERENCE_DT`).
    state
        The reference state ``(alpha, beta, phi, alpha', beta', phi')`` at ``t``, (n, 6).
    u
        The feed-forward voltage u_ff at ``t``, V (not saturated).
    phases
        ``{name: (start, end)}`` of the motion's parts, s.
    summary
        The motion's figures (e.g. the beta increment of a transfer), by name.
    """

    kind: str
    params: RobotParams
    t: NDArray[np.float64]
    state: NDArray[np.float64]
    u: NDArray[np.float64]
    phases: dict[str, tuple[float, float]] = field(default_factory=dict)
    summary: dict[str, float] = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def start(self) -> NDArray[np.float64]:
        """The state the run starts from."""
        return self.state[0].copy()

    def at(self, t: float) -> tuple[NDArray[np.float64], float]:
        """(reduced reference state (5,), u_ff) at time ``t``, linear between samples;
        after the end, the upright robot at rest (the controller's own equilibrium)."""
        if t >= self.t[-1] or t < 0:
            return np.zeros(5), 0.0
        j = min(int(t / REFERENCE_DT), self.t.size - 2)
        w = (t - self.t[j]) / (self.t[j + 1] - self.t[j])
        x = (1 - w) * self.state[j] + w * self.state[j + 1]
        return x[_REDUCED], float((1 - w) * self.u[j] + w * self.u[j + 1])

    def floor_position(self) -> NDArray[np.float64]:
        """x_o, the floor position of O' (1.1), along the reference, m."""
        from .model.kinematics import points

        return points(self.params, self.state[:, 0], self.state[:, 1])["O_prime"][:, 0]


def _track(
    params: RobotParams, profile: _Profile, x0: NDArray[np.float64]
) -> tuple[NDArray, NDArray, NDArray]:
    """Integrate (1.6) + (4.1) under computed torque making alpha follow ``profile``.

    The torque is closed on the integrated state (alpha'' = desired + a stiff PD on the
    alpha error, time constant 0.05 s), so the reference is a solution of the full model
    that rounding cannot carry away along the unstable beta, not an open-loop guess.
    Classic RK4 on the numpy model at :data:`REFERENCE_DT` (1 ms: the PD's fastest
    exponent, 20 1/s, times dt is 0.02, so RK4's local error is ~1e-11 of the state;
    tested against DOP853 at rtol 1e-10).
    """
    kp, kd = 400.0, 40.0

    def voltage(t: float, x: NDArray) -> float:
        a, da, dda = profile(t)
        return computed_torque(params, x, dda + kp * (a - x[0]) + kd * (da - x[3]))[3]

    def f(t: float, x: NDArray) -> NDArray:
        # (1.6) under the computed voltage: alpha'' is the commanded one and beta'',
        # phi'' those computed_torque solved (1.7) for - the same numbers
        # dynamics.rhs(x, voltage(t, x)) returns to rounding (tested), without the
        # second solve, which made the reference four times slower
        a, da, dda = profile(t)
        cmd = dda + kp * (a - x[0]) + kd * (da - x[3])
        ddb, ddp, _, _ = computed_torque(params, x, cmd)
        return np.array([x[3], x[4], x[5], cmd, ddb, ddp])

    n = max(2, round(profile.end / REFERENCE_DT) + 1)
    h = REFERENCE_DT
    t = np.arange(n) * h
    x = np.empty((n, 6))
    u = np.empty(n)
    x[0] = x0
    for j in range(n):
        u[j] = voltage(t[j], x[j])
        if j == n - 1:
            break
        k1 = f(t[j], x[j])
        k2 = f(t[j] + h / 2, x[j] + h / 2 * k1)
        k3 = f(t[j] + h / 2, x[j] + h / 2 * k2)
        k4 = f(t[j] + h, x[j] + h * k3)
        x[j + 1] = x[j] + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    if not np.all(np.isfinite(x)):  # pragma: no cover - smooth problems
        raise ParameterError("the reference cannot be integrated: it left the finite numbers")
    return t, x, u


def _make(params, kind, profile, x0, phases, summary) -> Manoeuvre:
    t, x, u = _track(params, profile, np.asarray(x0, dtype=float))
    return Manoeuvre(kind=kind, params=params, t=t, state=x, u=u, phases=phases, summary=summary)


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(
            f"`{name}` must be a finite number: {value!r}", field=name, value=value
        )
    if value <= 0:
        raise ParameterError(f"`{name}` must be > 0: {value!r}", field=name, value=value)
    _bounded(name, value)
    return float(value)


def _bounded(name: str, value: float) -> None:
    """Refuse a duration beyond :data:`equilibrist.budget.MAX_DURATION_OPTION` (the
    reference is tabulated every REFERENCE_DT: an hour is 3.6e5 rows already)."""
    from .budget import MAX_DURATION_OPTION, check_duration

    check_duration(name, value, limit=MAX_DURATION_OPTION)


def _tilt(name: str, value: float) -> float:
    """``value`` if it is a tilt of section 1: 0 < |value| < :data:`TILT_LIMIT` rad."""
    if isinstance(value, bool) or not (
        isinstance(value, int | float) and math.isfinite(value) and 0 < abs(value) < TILT_LIMIT
    ):
        raise ParameterError(
            f"`{name}` must be a tilt with 0 < |{name}| < {TILT_LIMIT:g} rad: {value!r}",
            field=name,
        )
    return float(value)


def transfer_reference(
    params: RobotParams,
    *,
    alpha0: float,
    omega: float,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    phi_dot0: float = 0.0,
) -> Manoeuvre:
    """The harmonic transfer (1.9) from alpha0 to -alpha0 in pi/omega seconds.

    The run starts tilted at alpha0 at rest in alpha (alpha' = 0), with beta0, beta'0
    and phi'0; alpha(t) = alpha0 cos(omega t) (1.9).  ``summary`` holds the beta
    increment of the full model and of (1.11).
    """
    alpha0 = _tilt("alpha0", alpha0)
    omega = _positive("omega", omega)
    T = math.pi / omega
    w2 = omega**2

    def profile(t: float) -> tuple[float, float, float]:
        s = min(t, T)
        a = alpha0 * math.cos(omega * s)
        return (
            (a, -alpha0 * omega * math.sin(omega * s), -w2 * a) if t <= T else (-alpha0, 0.0, 0.0)
        )

    ref = _make(
        params,
        "transfer",
        _Profile((profile,), T),
        [alpha0, beta0, 0.0, 0.0, beta_dot0, phi_dot0],
        {"transfer": (0.0, T)},
        {},
    )
    approx = -2.0 * alpha0 * beta_gain(params, omega) + math.pi * beta_dot0 / omega
    ref.summary.update(
        {
            "alpha0": alpha0,
            "omega": omega,
            "beta_increment": float(ref.state[-1, 1] - beta0),
            "beta_increment_1_11": approx,
        }
    )
    return ref


def tilt_reference(
    params: RobotParams, *, alpha: float, hold: float, ramp: float = 0.5
) -> Manoeuvre:
    """Case 1 of section 1: tilt to ``alpha``, hold it for ``hold`` s, tilt back.

    During the hold beta'' = -g c sin(alpha) / (R a'_bb(alpha)) exactly (the contact
    point accelerates along the board); the ramps are quintic steps of ``ramp`` s.
    """
    alpha = _tilt("alpha", alpha)
    hold, ramp = _positive("hold", hold), _positive("ramp", ramp)
    profile = _Profile((_ramp(0.0, ramp, alpha), _ramp(ramp + hold, ramp, -alpha)), 2 * ramp + hold)
    ref = _make(
        params,
        "tilt",
        profile,
        np.zeros(6),
        {
            "ramp up": (0.0, ramp),
            "hold": (ramp, ramp + hold),
            "ramp down": (ramp + hold, 2 * ramp + hold),
        },
        {"alpha": alpha, "hold": hold},
    )
    a_bb = 2.0 * params.c * (1.0 + math.cos(alpha)) + params.e
    ref.summary["beta_ddot_section_1"] = -params.g * params.c * math.sin(alpha) / (params.R * a_bb)
    return ref


def _pulse_area(params: RobotParams) -> float:
    """Linear beta' change per unit of integral of alpha over a pulse: -(g c / R) / (4c + e)."""
    return -(params.g * params.c / params.R) / params.a_betabeta


def _check_pulse(name: str, value: float, unit: str, amplitude: float, pulse: float) -> None:
    """Refuse a speed or position that would need a tilt pulse beyond :data:`TILT_LIMIT`."""
    if not (math.isfinite(amplitude) and abs(amplitude) < TILT_LIMIT):
        need = f"alpha = {abs(amplitude):.3g} rad" if math.isfinite(amplitude) else "no finite tilt"
        raise ParameterError(
            f"`{name}` = {value!r} {unit} cannot be reached with {pulse:g} s tilt pulses: it "
            f"needs {need}, beyond the tilts of section 1 (|alpha| < {TILT_LIMIT:g} rad); "
            "ask for less or give longer pulses",
            field=name,
            value=value,
        )


#: Corrections of a pulse amplitude on the full model, at most (the first is always made).
MAX_CORRECTIONS = 4


def _corrected(
    build: Callable[[float], Manoeuvre],
    A: float,
    reached: Callable[[Manoeuvre], float],
    name: str,
    value: float,
    unit: str,
    pulse: float,
) -> Manoeuvre:
    """The reference of pulse amplitude ``A`` scaled on the full model until it reaches
    ``value`` (one scaling, more only while it misses by over :data:`REACH_TOLERANCE`);
    refused when a pulse leaves the tilts of section 1 or the target is never reached."""
    _check_pulse(name, value, unit, A, pulse)
    got = reached(build(A))
    for _ in range(MAX_CORRECTIONS):
        A = A * value / got if math.isfinite(got) and got != 0 else math.inf
        _check_pulse(name, value, unit, A, pulse)
        ref = build(A)
        got = reached(ref)
        if math.isfinite(got) and abs(got / value - 1.0) <= REACH_TOLERANCE:
            return ref
    raise ParameterError(
        f"`{name}` = {value!r} {unit} is not reached by the tilt pulses of section 1 on the "
        f"full model: they give {got:.4g} {unit} after {MAX_CORRECTIONS} corrections (more "
        f"than {REACH_TOLERANCE:.0%} off); ask for less or give longer pulses",
        field=name,
        value=value,
    )


def slide_reference(
    params: RobotParams, *, beta_dot: float, slide: float, pulse: float = 0.4
) -> Manoeuvre:
    """Case 2 of section 1: a tilt pulse sets the board sliding at ``beta_dot``, alpha = 0
    for ``slide`` s (beta'' = 0 exactly), a second pulse stops it.

    The pulse amplitude comes from the linear part of (1.8), Delta beta' =
    -(g c / R) / (4c + e) * integral of alpha, and is corrected on the full model.
    """
    if not (isinstance(beta_dot, int | float) and math.isfinite(beta_dot) and beta_dot != 0):
        raise ParameterError(
            f"`beta_dot` must be a nonzero speed, rad/s: {beta_dot!r}", field="beta_dot"
        )
    slide, pulse = _positive("slide", slide), _positive("pulse", pulse)

    def build(A: float) -> Manoeuvre:
        pieces = (_bump(0.0, pulse, A), _bump(pulse + slide, pulse, -A))
        return _make(
            params,
            "slide",
            _Profile(pieces, 2 * pulse + slide),
            np.zeros(6),
            {
                "start": (0.0, pulse),
                "slide": (pulse, pulse + slide),
                "stop": (pulse + slide, 2 * pulse + slide),
            },
            {"beta_dot": beta_dot, "slide": slide},
        )

    A = beta_dot / (_pulse_area(params) * pulse * BUMP_AREA)
    # one correction on the full model: the nonlinear gain is the linear one to ~1e-3
    i = round((pulse + 0.5 * slide) / REFERENCE_DT)
    return _corrected(
        build, A, lambda r: float(r.state[i, 4]), "beta_dot", beta_dot, "rad/s", pulse
    )


def hold_time(params: RobotParams, beta: float, *, share: float = VOLTAGE_SHARE) -> float:
    """How long alpha = 0 can be held at beta (sect. 1, case 2) before the drive runs out.

    Holding needs phi'' = -g c beta / (R a_alphaphi) (the consistency condition), so from
    rest phi' = phi'' t and u = (a_phiphi phi'' + c2 phi') / c1 (4.1) grows linearly; the
    hold ends when |u| reaches ``share`` u0.  Infinite only at beta = 0.
    """
    p = params
    if beta == 0:
        return math.inf
    pdd = -p.g * p.c * beta / (p.R * p.a_alphaphi)
    u_start = abs(p.a_phiphi * pdd / p.c1)
    slope = abs(p.c2 * pdd / p.c1)
    room = share * p.u0 - u_start
    if room <= 0:
        return 0.0
    return math.inf if slope == 0 else room / slope


#: The ball |beta| <= tol of the run's convergence check (:class:`Convergence` default).
MOVE_BALL_TOL = 1e-3


def move_resolution(params: RobotParams) -> float:
    """The smallest move :func:`move_reference` performs, m: 2 R ``MOVE_BALL_TOL``.

    At alpha = 0 the floor position is x_o = 2 R beta (1.1); a target inside the
    convergence ball cannot be told from standing still by the closed-loop run (it
    would be reported converged at t = 0, before the motion, with no hold recorded).
    """
    return 2 * params.R * MOVE_BALL_TOL


def _move_profile(A: float, pulse: float, hold: float) -> tuple[_Profile, dict]:
    """alpha of a move (:func:`move_reference`): a pulse, a coast as long as a pulse, the
    opposite pulse, the hold at alpha = 0, and the same back; and its phases."""
    coast = pulse
    t1 = 2 * pulse + coast
    t2 = t1 + hold
    pieces = (
        _bump(0.0, pulse, A),
        _bump(pulse + coast, pulse, -A),
        _bump(t2, pulse, -A),
        _bump(t2 + pulse + coast, pulse, A),
    )
    return _Profile(pieces, t2 + t1), {"go": (0.0, t1), "hold": (t1, t2), "return": (t2, t2 + t1)}


def move_reference(
    params: RobotParams, *, to: float, hold: float | None = None, pulse: float = 0.6
) -> Manoeuvre:
    """Bring O' to the floor position ``to`` (m), hold it, and bring it back to 0.

    At alpha = 0 the floor position is x_o = 2 R beta (1.1); a pulse of alpha accelerates
    beta, the board coasts (alpha = 0, beta'' = 0), an opposite pulse stops it at
    beta* = to / (2R), alpha = 0 is held there (the flywheel accelerating, see
    :func:`hold_time`; default: half of the longest hold), and the same sequence brings
    it back.  The robot cannot stay at ``to``: the only equilibrium is x_o = 0.
    """
    if not (isinstance(to, int | float) and math.isfinite(to) and to != 0):
        raise ParameterError(f"`to` must be a nonzero position, m: {to!r}", field="to")
    smallest = move_resolution(params)
    if abs(to) < smallest:
        raise ParameterError(
            f"`to` = {to!r} m is below the resolution of a move, {smallest * 1e3:.3g} mm "
            f"(2 R tol: the floor position of the convergence ball |beta| <= "
            f"{MOVE_BALL_TOL:g} rad, inside which the run cannot tell a move from standing "
            "still); ask for at least that",
            field="to",
            value=to,
        )
    pulse = _positive("pulse", pulse)
    beta_star = to / (2 * params.R)
    longest = hold_time(params, beta_star)
    if hold is None:
        hold = min(0.5 * longest, 3600.0) if math.isfinite(longest) else 1.0
    elif not (isinstance(hold, int | float) and math.isfinite(hold) and hold >= 0):
        raise ParameterError(
            f"`hold` must be >= 0 s (0: straight back): {hold!r}", field="hold", value=hold
        )
    _bounded("hold", hold)
    hold = float(hold)
    coast = pulse  # coasting as long as a pulse: beta covers a third of the way in each part
    # linear: each pulse of amplitude A changes beta' by v = k A pulse BUMP_AREA; the
    # travel is about v (pulse + coast)
    k = _pulse_area(params)

    def build(A: float) -> Manoeuvre:
        profile, phases = _move_profile(A, pulse, hold)
        return _make(
            params,
            "move",
            profile,
            np.zeros(6),
            phases,
            {"to": to, "hold": hold, "longest_hold": longest},
        )

    v = beta_star / (pulse + coast)
    A = v / (k * pulse * BUMP_AREA)
    i = round((2 * pulse + coast) / REFERENCE_DT)  # corrected as in slide_reference
    return _corrected(build, A, lambda r: 2 * params.R * float(r.state[i, 1]), "to", to, "m", pulse)


def linear_move_reference(
    params: RobotParams, *, to: float, hold: float, pulse: float = 0.6
) -> Manoeuvre:
    """The reference of :func:`move_reference` on the linear model (3.1) + (4.2): a quick
    estimate of its loads, without the full model.

    alpha follows the same pulses exactly; the voltage that makes it do so and the
    motion of beta and phi' follow from the voltage form of the linear plant
    (:func:`~equilibrist.model.linear.voltage_state_space`), integrated by RK4 at
    :data:`REFERENCE_DT`; the amplitude is scaled so that beta* = to / (2R) is reached at
    the end of the go phase.  Every state and the voltage are then proportional to
    ``to``, and so are the loads of :func:`feasibility` (peak voltage, flywheel speed,
    null-controllable value).  For the section 7 robot they agree with the full model's
    to 0.1 % for moves up to 20 mm (tested): the tilts of a move are small.
    """
    from .model.linear import voltage_state_space

    if not (isinstance(to, int | float) and math.isfinite(to) and to != 0):
        raise ParameterError(f"`to` must be a nonzero position, m: {to!r}", field="to")
    pulse = _positive("pulse", pulse)
    profile, phases = _move_profile(1.0, pulse, float(hold))
    A_u, B_u = voltage_state_space(params)
    b = B_u[:, 0]
    # alpha'' = A_u[2] x + b[2] u imposed: u = (alpha'' - A_u[2] x) / b[2]
    M = A_u - np.outer(b, A_u[2]) / b[2]
    N = b / b[2]
    h = REFERENCE_DT
    n = max(2, round(profile.end / h) + 1)
    t = np.arange(n) * h

    def step(x: NDArray, w0: float, wh: float, w1: float) -> NDArray:
        """One RK4 step of x' = M x + N alpha''(t), alpha'' at the start, middle, end."""
        k1 = M @ x + N * w0
        k2 = M @ (x + h / 2 * k1) + N * wh
        k3 = M @ (x + h / 2 * k2) + N * wh
        k4 = M @ (x + h * k3) + N * w1
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    # the step is linear in (x, the three alpha''): its matrices, then one product a step
    eye = np.eye(5)
    P = np.column_stack([step(eye[k], 0.0, 0.0, 0.0) for k in range(5)])
    q0, qh, q1 = (step(np.zeros(5), *w) for w in np.eye(3))
    dda = np.array([profile(tk)[2] for tk in t])
    mid = np.array([profile(tk + h / 2)[2] for tk in t[:-1]])
    drive = np.outer(dda[:-1], q0) + np.outer(mid, qh) + np.outer(dda[1:], q1)
    x = np.zeros((n, 5))  # the reduced state alpha, beta, alpha', beta', phi'
    for j in range(n - 1):
        x[j + 1] = P @ x[j] + drive[j]
    u = (dda - x @ A_u[2]) / b[2]
    i = round((2 * pulse + pulse) / h)  # the end of the go phase (coast = pulse)
    scale = to / (2 * params.R) / x[i, 1]
    phi = np.concatenate([[0.0], np.cumsum(0.5 * h * (x[1:, 4] + x[:-1, 4]))])
    state = scale * np.column_stack([x[:, 0], x[:, 1], phi, x[:, 2], x[:, 3], x[:, 4]])
    summary = {"to": to, "hold": float(hold), "amplitude": scale}
    return Manoeuvre(
        kind="move", params=params, t=t, state=state, u=scale * u, phases=phases, summary=summary
    )


# ----------------------------------------------------------------- feasibility
@dataclass(frozen=True)
class Feasibility:
    """How a reference sits against the limits: the margin of each, and the verdict.

    Attributes
    ----------
    u_peak
        Peak |u_ff|, V, against ``VOLTAGE_SHARE`` u0.
    phi_dot_peak
        Peak |phi'|, rad/s, against ``SPEED_SHARE`` times the no-load speed.
    clearance
        Smallest height of a board end above the floor, m (> 0 needed).
    overhang
        Smallest length of board beyond the contact point, m (> 0 needed).
    recoverable
        |null-controllable value| of the reference's last state, from which the feedback
        takes over (< 1: the robot can be brought back from it, sect. 5).
    problems
        One line per violated limit, with the numbers; empty if feasible.
    u_limit, phi_dot_limit
        The voltage and flywheel speed allowed, V and rad/s.
    """

    u_peak: float
    phi_dot_peak: float
    clearance: float
    overhang: float
    recoverable: float
    problems: tuple[str, ...]
    u_limit: float = math.inf
    phi_dot_limit: float = math.inf

    @property
    def ok(self) -> bool:
        return not self.problems

    @property
    def load(self) -> float:
        """The largest share of a limit the reference uses (about 1 at the edge of the
        feasible): peak voltage, flywheel speed and null-controllable value against
        their limits; 2 for a board end through the floor or off the board."""
        shares = [
            self.u_peak / self.u_limit,
            self.phi_dot_peak / self.phi_dot_limit,
            self.recoverable / RECOVERY_SHARE,
        ]
        if self.clearance <= 0 or self.overhang <= 0:
            shares.append(2.0)
        return max(shares)


def feasibility(
    params: RobotParams, ref: Manoeuvre, *, board_half_length: float = 0.5
) -> Feasibility:
    """Check a reference against u0, the no-load speed, the floor, the board's ends and
    the null-controllable region (so that the feedback can always bring it back)."""
    from .analysis.null_controllable import null_controllable_value
    from .model.contact import board_clearance

    p = params
    x = ref.state
    u_peak = float(np.max(np.abs(ref.u)))
    w_peak = float(np.max(np.abs(x[:, 5])))
    L = board_half_length
    clearance = float(np.min(board_clearance(p, x[:, 0], x[:, 1], board_half_length=L)))
    overhang = float(L - p.R * np.max(np.abs(x[:, 1])))
    nc = float(abs(null_controllable_value(p, x[-1, _REDUCED])))
    problems = []
    if u_peak > VOLTAGE_SHARE * p.u0:
        problems.append(
            f"needs {u_peak:.3g} V of feed-forward, more than {VOLTAGE_SHARE:.0%} of u0 = "
            f"{p.u0:g} V (the rest is the feedback's headroom)"
        )
    w_max = SPEED_SHARE * no_load_speed(p)
    if w_peak > w_max:
        problems.append(
            f"spins the flywheel to {w_peak:.3g} rad/s, more than {SPEED_SHARE:.0%} of the "
            f"no-load speed |c1| u0 / c2 = {no_load_speed(p):.3g} rad/s"
        )
    if clearance <= 0:
        problems.append(f"puts a board end {-clearance:.3g} m through the floor")
    if overhang <= 0:
        problems.append(f"rolls the contact point {-overhang:.3g} m off the board")
    if nc >= RECOVERY_SHARE:
        problems.append(
            f"ends where the robot can hardly be brought back upright (null-controllable "
            f"value {nc:.3g}; at most {RECOVERY_SHARE:g}, and 1 is the limit of any "
            "controller, sect. 5)"
        )
    return Feasibility(
        u_peak, w_peak, clearance, overhang, nc, tuple(problems), VOLTAGE_SHARE * p.u0, w_max
    )


def _edge(
    check_of: Callable[[float], Feasibility],
    inside: float,
    outside: float,
    load_in: float,
    load_out: float,
    *,
    rtol: float,
    max_steps: int = 30,
) -> float:
    """The feasible end of a bracket [inside, outside] (either order) narrowed until the
    two ends are within ``rtol`` of each other.

    Regula falsi with the Illinois modification on log(load) against log(v): the loads
    are nearly proportional to a power of the motion's size or frequency, so two or
    three references find the edge where bisection needs six to reach 1.5 %; where the
    loads do not straddle 1 (a geometric limit), the step is the geometric midpoint.
    """
    gi, go = math.log(max(load_in, 1e-300)), math.log(max(load_out, 1e-300))
    side = 0
    for _ in range(max_steps):
        li, lo_ = math.log(inside), math.log(outside)
        if abs(lo_ - li) <= math.log1p(rtol):
            break
        x = 0.5 * (li + lo_)
        if gi < 0.0 < go:
            x = li + (0.0 - gi) * (lo_ - li) / (go - gi)
            # stay off the ends (a step onto an end would not narrow the bracket)
            a, b = min(li, lo_), max(li, lo_)
            x = min(max(x, a + 1e-3 * (b - a)), b - 1e-3 * (b - a))
        v = math.exp(x)
        check = check_of(v)
        g = math.log(max(check.load, 1e-300))
        if check.ok:
            inside, gi = v, min(g, -1e-12)
            if side == 1:
                go *= 0.5
            side = 1
        else:
            outside, go = v, max(g, 1e-12)
            if side == -1:
                gi *= 0.5
            side = -1
    return inside


def transfer_omega_range(
    params: RobotParams,
    alpha0: float,
    *,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    omegas: NDArray[np.float64] | None = None,
    board_half_length: float = 0.5,
) -> tuple[float, float] | None:
    """The frequencies omega of (1.9) whose transfer is feasible (:func:`feasibility`):
    (lowest, highest) of a scan, each edge bisected to about 1.5 % (None if none fits)."""

    def check(w: float) -> Feasibility:
        ref = transfer_reference(params, alpha0=alpha0, omega=w, beta0=beta0, beta_dot0=beta_dot0)
        return feasibility(params, ref, board_half_length=board_half_length)

    grid = np.geomspace(1.0, 40.0, 24) if omegas is None else np.asarray(omegas, float)
    checks = [check(float(w)) for w in grid]
    ok = [j for j, c in enumerate(checks) if c.ok]
    if not ok:
        return None
    lo, hi = ok[0], ok[-1]

    def edge(i: int, o: int) -> float:  # to 1 % between a fitting and a failing grid point
        return _edge(
            check, float(grid[i]), float(grid[o]), checks[i].load, checks[o].load, rtol=0.01
        )

    low = edge(lo, lo - 1) if lo > 0 else float(grid[lo])
    high = edge(hi, hi + 1) if hi < grid.size - 1 else float(grid[hi])
    return low, high


def largest_move(params: RobotParams) -> float:
    """The largest floor position |x_o| = 2 R |beta| the robot can come back from at rest:
    2 R times the null-controllable limit along beta (sect. 5), m."""
    return 2 * params.R * largest_along(params, (0, 1, 0, 0, 0))


def longest(
    build: Callable[[float], Manoeuvre],
    lo: float,
    hi: float,
    *,
    board_half_length: float = 0.5,
    rtol: float = 0.01,
) -> float | None:
    """The largest value v in [lo, hi] with ``build(v)`` feasible, to ``rtol`` (the
    feasible end of the final bracket; feasibility is taken as monotone in v), or None
    if even ``lo`` is not.  The edge is found by :func:`_edge`."""

    def check(v: float) -> Feasibility:
        ref = build(v)
        return feasibility(ref.params, ref, board_half_length=board_half_length)

    c_lo = check(lo)
    if not c_lo.ok:
        return None
    c_hi = check(hi)
    if c_hi.ok:
        return hi
    return _edge(check, lo, hi, c_lo.load, c_hi.load, rtol=rtol)


# ----------------------------------------------------------------- the closed loop
#: Seconds the run continues after the motion, for the feedback to bring the robot upright.
SETTLE = 15.0


@dataclass(frozen=True, eq=False)
class ManoeuvreRun:
    """A closed-loop run of a reference (:func:`run`).

    Attributes
    ----------
    reference
        The motion tracked.
    batch
        The run (one trajectory, records every step of the control period).
    figures
        What the run did: ``outcome``, ``peak_u_motion`` and ``peak_u`` (V, during the
        motion and over the whole run), ``tracking_error`` (max |alpha -
        alpha_ref| during the motion, rad), ``peak_floor_position`` (m) and, by kind,
        ``beta_increment`` (transfer: beta(pi/omega) - beta0), ``beta_ddot_hold`` (tilt:
        the mean beta'' over the middle of the hold), ``beta_dot_slide`` (slide: the mean
        beta' over the middle of the slide), ``held_position`` (move: the mean x_o over
        the hold).
    """

    reference: Manoeuvre
    batch: object
    figures: dict[str, float | str]


def run(
    reference: Manoeuvre,
    controller: object,
    *,
    sampling,
    measurement: object | None = None,
    limits=None,
    settle: float = SETTLE,
) -> ManoeuvreRun:
    """Track ``reference`` with ``controller`` (built with ``reference=reference``) on the
    nonlinear model, saturated, sampled and measured as given, then let it settle.

    The run is :func:`equilibrist.sim.loop.simulate_loop` from the reference's start;
    the convergence ball is not checked until the motion is over (the robot passes
    through it on purpose).
    """
    from .model.kinematics import points
    from .sim.loop import simulate_loop
    from .sim.options import Convergence, plan_run
    from .sim.results import Outcome

    p = reference.params
    dt = sampling.dt
    _bounded("settle", settle)
    duration = round((reference.duration + settle) / dt) * dt
    every = max(1, round(0.005 / dt))
    plan_run(duration, sampling, save_every=every)
    batch = simulate_loop(
        p,
        reference.start,
        controller,
        measurement=measurement,
        duration=duration,
        sampling=sampling,
        limits=limits,
        convergence=Convergence(tol=MOVE_BALL_TOL, hold_time=1.0),
        save_every=every,
    )
    tr = batch.trajectory(0)
    t = tr["t"]
    motion = t < reference.duration  # at its end the feedback alone takes over
    alpha_ref = np.interp(t[motion], reference.t, reference.state[:, 0])
    x_o = points(p, tr["alpha"], tr["beta"])["O_prime"][:, 0]
    figures: dict[str, float | str] = {
        "outcome": Outcome(int(batch.outcome[0])).label,
        "t_event": float(batch.t_event[0]),
        "peak_u_motion": float(np.max(np.abs(tr["u"][motion]))),
        "peak_u": float(np.max(np.abs(tr["u"]))),
        "tracking_error": float(np.max(np.abs(tr["alpha"][motion] - alpha_ref))),
        "peak_floor_position": float(np.max(np.abs(x_o))),
    }

    def mid(phase: str) -> NDArray[np.bool_]:
        a, b = reference.phases[phase]
        return (t >= a + 0.25 * (b - a)) & (t <= b - 0.25 * (b - a))

    if reference.kind == "transfer":
        t1 = reference.phases["transfer"][1]
        figures["beta_increment"] = float(np.interp(t1, t, tr["beta"]) - reference.state[0, 1])
    elif reference.kind == "tilt":
        sel = mid("hold")
        figures["beta_ddot_hold"] = float(np.polyfit(t[sel], tr["beta"][sel], 2)[0] * 2)
    elif reference.kind == "slide":
        sel = mid("slide")
        figures["beta_dot_slide"] = float(np.mean(tr["beta_dot"][sel]))
    elif reference.kind == "move":
        sel = mid("hold")
        if not np.any(sel):  # the run ended before the hold: no figure, not NaN
            raise ParameterError(
                f"the move's run ended at t = {t[-1]:.3g} s ({figures['outcome']}), before "
                f"its hold ({reference.phases['hold'][0]:.3g} s): nothing was held",
                field="to",
            )
        figures["held_position"] = float(np.mean(x_o[sel]))
    return ManoeuvreRun(reference=reference, batch=batch, figures=figures)
