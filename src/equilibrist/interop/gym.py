"""The robot-equilibrist as a Gymnasium environment, single and vectorized.

Task ``equilibrist/Balance-v0``: keep the robot of section 7 (or yours) upright on its
rolling cylinder with the motor voltage alone.

=================  ======================================================================
action             motor voltage u, V: ``Box([-u0], [u0], float64)``; values outside are
                   clipped to it (the drive saturates as in (4.5)) and held for one
                   control period (zero-order hold)
observation        measured reduced state ``(alpha, beta, alpha', beta', phi')`` of
                   section 3 (rad, rad/s), ``Box(-inf, inf, (5,), float64)``; ideal by
                   default, optionally with Gaussian noise of standard deviation
                   ``observation_noise`` drawn from the environment's own generator
reward             ``1 - alpha_weight (alpha / alpha_ref)^2 - voltage_weight (u / u0)^2``
                   per step, with alpha_ref = :func:`~equilibrist.analysis.
                   stabilizability.alpha_range` (0.2153 rad for section 7: beyond it no
                   admissible voltage saves the robot, errata E1); it is at most 1, and
                   1 - voltage_weight is earned by an upright robot at full voltage
termination        an outcome of :data:`~equilibrist.sim.results.TERMINAL_OUTCOMES`:
                   fallen, board on the floor, rolled off, a contact lifts or slips,
                   diverged; ``info["outcome"]`` names it ("timeout" while running)
truncation         after ``duration`` seconds (``max_episode_steps`` = duration x rate)
start              ``(alpha, beta, alpha', beta', phi')`` uniform in
                   +-``initial_scale`` (phi = 0), or ``options={"state": x0}`` in reset
physics            :class:`equilibrist.sim.stepper.Stepper`: the engine's compiled
                   (1.6) + (4.1), ``substeps`` RK4 steps per control period
=================  ======================================================================

The defaults (250 Hz, 4 RK4 steps of 1 ms, starts within +-1e-3, 10 s episodes) are
chosen so that the paper's calm controller (poles -1 ... -1.04, sect. 7) used as a
policy, ``u = k . obs``, balances every episode (tested): the paper's gains are large,
so its region of attraction is small, and it needs a control rate of a few hundred Hz.

Importing this module registers ``equilibrist/Balance-v0`` (entry point
:class:`EquilibristEnv`, vector entry point :class:`EquilibristVectorEnv`)::

    import gymnasium as gym
    import equilibrist.interop.gym  # noqa: F401  (registers the id)
    env = gym.make("equilibrist/Balance-v0")
    # or, without the import: gym.make("equilibrist.interop.gym:equilibrist/Balance-v0")
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.stabilizability import alpha_range
from ..errors import ParameterError
from ..params import RobotParams
from ..sim.core import limit_voltage
from ..sim.options import Limits
from ..sim.results import RUNNING, Outcome
from ..sim.stepper import Stepper

try:
    import gymnasium as gym
    from gymnasium import spaces
    from gymnasium.utils import seeding
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as err:  # pragma: no cover - exercised only without gymnasium
    raise ImportError(
        "equilibrist.interop.gym needs Gymnasium >= 1.0: pip install gymnasium"
    ) from err

__all__ = [
    "ENV_ID",
    "EquilibristEnv",
    "EquilibristVectorEnv",
    "register_envs",
]

#: Registered id of the balancing task.
ENV_ID = "equilibrist/Balance-v0"

_REDUCED = [0, 1, 3, 4, 5]
_OUTCOME_NAMES = np.array([o.label for o in sorted(Outcome)])


class _Task:
    """Options, spaces, start distribution and reward shared by both environments."""

    def __init__(
        self,
        params: RobotParams | None,
        *,
        control_rate: float,
        substeps: int,
        duration: float,
        initial_scale: float | ArrayLike,
        observation_noise: float | ArrayLike,
        alpha_weight: float,
        voltage_weight: float,
        limits: Limits | None,
    ) -> None:
        self.params = RobotParams() if params is None else params
        if not isinstance(self.params, RobotParams):
            raise ParameterError(
                f"`params` must be a RobotParams or None, got {type(params).__name__}",
                field="params",
            )
        _check("control_rate", control_rate, math.isfinite(control_rate) and control_rate > 0)
        _check("duration", duration, math.isfinite(duration) and duration > 0)
        self.period = 1.0 / control_rate
        self.limits = Limits() if limits is None else limits
        self.stepper = Stepper(
            self.params, period=self.period, substeps=substeps, limits=self.limits
        )
        self.max_steps = max(1, round(duration * control_rate))
        self.initial_scale = _vector5("initial_scale", initial_scale)
        self.noise = _vector5("observation_noise", observation_noise)
        self.noisy = bool(np.any(self.noise > 0))
        _check("alpha_weight", alpha_weight, math.isfinite(alpha_weight) and alpha_weight >= 0)
        _check(
            "voltage_weight", voltage_weight, math.isfinite(voltage_weight) and voltage_weight >= 0
        )
        self.alpha_weight = float(alpha_weight)
        self.voltage_weight = float(voltage_weight)
        self.alpha_ref = alpha_range(self.params)
        self.board_half_length = self.limits.board_half_length
        u0 = self.params.u0
        self.action_space = spaces.Box(low=-u0, high=u0, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5,), dtype=np.float64)

    def start_state(self, rng: np.random.Generator, options: dict[str, Any] | None) -> NDArray:
        """A start state (6,): ``options["state"]`` or a uniform draw."""
        x = np.zeros(6)
        if options and options.get("state") is not None:
            given = np.asarray(options["state"], dtype=float)
            if given.shape != (6,) or not np.all(np.isfinite(given)):
                raise ParameterError(
                    "`options['state']` must be 6 finite numbers (alpha, beta, phi, "
                    f"alpha', beta', phi'), got {given.tolist()!r}",
                    field="state",
                )
            x[:] = given
        else:
            x[_REDUCED] = rng.uniform(-self.initial_scale, self.initial_scale)
        return x

    def observe(self, state: NDArray, rng: np.random.Generator) -> NDArray:
        """Measured reduced state (5,); NaN of a diverged run reads as 0."""
        obs = np.nan_to_num(state[_REDUCED], nan=0.0, posinf=np.inf, neginf=-np.inf)
        if self.noisy:
            obs = obs + self.noise * rng.standard_normal(5)
        return obs

    def voltage(self, action: ArrayLike) -> NDArray:
        """Actions (..., 1) to held voltages, clipped to +-u0."""
        a = np.asarray(action, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ParameterError(f"`action` must be finite voltages, got {a.tolist()!r}")
        return limit_voltage(a.reshape(-1), self.params.u0)

    def reward(self, states: NDArray, voltages: NDArray) -> NDArray:
        """Per-step reward of the module docstring, shape ``(N,)``."""
        alpha = np.nan_to_num(states[:, 0], nan=math.pi)
        ra = alpha / self.alpha_ref
        rv = voltages / self.params.u0
        return 1.0 - self.alpha_weight * ra * ra - self.voltage_weight * rv * rv


def _vector5(name: str, value: float | ArrayLike) -> NDArray[np.float64]:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (5,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ParameterError(
            f"`{name}` must be one number or 5 numbers (alpha, beta, alpha', beta', phi'), "
            f"finite and >= 0: {np.asarray(value).tolist()!r}",
            field=name,
        )
    return arr


def _check(name: str, value: object, ok: bool) -> None:
    if not ok:
        raise ParameterError(
            f"`{name}` must be a finite positive number: {value!r}", field=name, value=value
        )


class EquilibristEnv(gym.Env[NDArray[np.float64], NDArray[np.float64]]):
    """Balance the robot-equilibrist with the motor voltage (Gymnasium environment).

    Spaces, reward, termination and start distribution are those of the module
    docstring (:mod:`equilibrist.interop.gym`).

    Parameters
    ----------
    params
        Robot parameters (default: the section 7 robot).
    control_rate
        Control rate, Hz: one ``step`` is 1/control_rate seconds.
    substeps
        RK4 steps per control period.
    duration
        Episode length, s; the episode is truncated after ``duration * control_rate``
        steps.
    initial_scale
        Half-width of the uniform start distribution of (alpha, beta, alpha', beta',
        phi'), rad and rad/s; one number or 5.
    observation_noise
        Standard deviation of additive Gaussian measurement noise on the observation,
        one number or 5 (default 0: ideal measurement).
    alpha_weight, voltage_weight
        Weights of the tilt and voltage penalties in the reward.
    limits
        Outcome checks (:class:`equilibrist.sim.Limits`: board, friction, fall angle).
    render_mode
        None or ``"rgb_array"`` (a matplotlib drawing of the robot, 480 x 480 pixels).

    Examples
    --------
    >>> env = EquilibristEnv()
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, info["outcome"]
    ((5,), 'timeout')
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 250.0}

    def __init__(
        self,
        params: RobotParams | None = None,
        *,
        render_mode: str | None = None,
        control_rate: float = 250.0,
        substeps: int = 4,
        duration: float = 10.0,
        initial_scale: float | ArrayLike = 1e-3,
        observation_noise: float | ArrayLike = 0.0,
        alpha_weight: float = 1.0,
        voltage_weight: float = 0.1,
        limits: Limits | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ParameterError(
                f"`render_mode` must be None or 'rgb_array': {render_mode!r}",
                field="render_mode",
                value=render_mode,
            )
        self._task = _Task(
            params,
            control_rate=control_rate,
            substeps=substeps,
            duration=duration,
            initial_scale=initial_scale,
            observation_noise=observation_noise,
            alpha_weight=alpha_weight,
            voltage_weight=voltage_weight,
            limits=limits,
        )
        self.params = self._task.params
        self.action_space = self._task.action_space
        self.observation_space = self._task.observation_space
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": float(control_rate)}
        self.state = np.zeros(6)
        self.time = 0.0
        self._steps = 0
        self._u = 0.0
        self._renderer: _Renderer | None = None

    @property
    def max_episode_steps(self) -> int:
        """Steps after which an episode is truncated."""
        return self._task.max_steps

    def _info(self, outcome: int) -> dict[str, Any]:
        return {"outcome": str(_OUTCOME_NAMES[outcome]), "time": self.time, "voltage": self._u}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Start an episode; ``options={"state": x0}`` sets the full 6-state start."""
        super().reset(seed=seed)
        self.state = self._task.start_state(self.np_random, options)
        self.time = 0.0
        self._steps = 0
        self._u = 0.0
        return self._task.observe(self.state, self.np_random), self._info(RUNNING)

    def step(
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """Hold the voltage ``action`` (clipped to +-u0) for one control period."""
        u = self._task.voltage(action)
        if u.shape != (1,):
            raise ParameterError(
                f"`action` must be one voltage, got shape {np.shape(action)}", field="action"
            )
        r = self._task.stepper.advance(self.state[None, :], u)
        self.state = r.states[0]
        self._u = float(u[0])
        self._steps += 1
        self.time = self._steps * self._task.period
        outcome = int(r.outcome[0])
        terminated = outcome != RUNNING
        truncated = self._steps >= self._task.max_steps
        reward = float(self._task.reward(r.states, u)[0])
        obs = self._task.observe(self.state, self.np_random)
        return obs, reward, terminated, truncated, self._info(outcome)

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB image of the robot (``render_mode="rgb_array"``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = _Renderer(self.params, self._task.board_half_length)
        return self._renderer.draw(self.state, self.time)

    def close(self) -> None:
        """Release the drawing figure."""
        self._renderer = None


class EquilibristVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`EquilibristEnv` stepped together by one kernel call.

    Equal, step for step, to ``gymnasium.vector.SyncVectorEnv`` over ``num_envs``
    :class:`EquilibristEnv` with the same options (tested): sub-environment ``i`` is
    seeded with ``seed + i``, finished sub-environments are reset on the next step
    (``AutoresetMode.NEXT_STEP``, reward 0 on that step), and ``infos`` carry
    ``outcome``, ``time`` and ``voltage`` with their ``_key`` masks.

    Parameters
    ----------
    num_envs
        Number of sub-environments.
    params
        Robot parameters (default: the section 7 robot).
    control_rate
        Control rate, Hz: one ``step`` is 1/control_rate seconds.
    substeps
        RK4 steps per control period.
    duration
        Episode length, s; the episode is truncated after ``duration * control_rate``
        steps.
    initial_scale
        Half-width of the uniform start distribution of (alpha, beta, alpha', beta',
        phi'), rad and rad/s; one number or 5.
    observation_noise
        Standard deviation of additive Gaussian measurement noise on the observation,
        one number or 5 (default 0: ideal measurement).
    alpha_weight, voltage_weight
        Weights of the tilt and voltage penalties in the reward.
    limits
        Outcome checks (:class:`equilibrist.sim.Limits`: board, friction, fall angle).
    render_mode
        Must be None (render a single :class:`EquilibristEnv`).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": [],
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int,
        params: RobotParams | None = None,
        *,
        control_rate: float = 250.0,
        substeps: int = 4,
        duration: float = 10.0,
        initial_scale: float | ArrayLike = 1e-3,
        observation_noise: float | ArrayLike = 0.0,
        alpha_weight: float = 1.0,
        voltage_weight: float = 0.1,
        limits: Limits | None = None,
        render_mode: str | None = None,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer):
            raise ParameterError(f"`num_envs` must be an integer >= 1: {num_envs!r}")
        if num_envs < 1:
            raise ParameterError(f"`num_envs` must be an integer >= 1: {num_envs!r}")
        if render_mode is not None:
            raise ParameterError(
                "`render_mode` must be None for the vector environment (render a single "
                f"EquilibristEnv instead): {render_mode!r}",
                field="render_mode",
            )
        self._task = _Task(
            params,
            control_rate=control_rate,
            substeps=substeps,
            duration=duration,
            initial_scale=initial_scale,
            observation_noise=observation_noise,
            alpha_weight=alpha_weight,
            voltage_weight=voltage_weight,
            limits=limits,
        )
        n = int(num_envs)
        self.num_envs = n
        self.params = self._task.params
        self.render_mode = None
        self.single_action_space = self._task.action_space
        self.single_observation_space = self._task.observation_space
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.states = np.zeros((n, 6))
        self._u = np.zeros(n)
        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._rngs: list[np.random.Generator | None] = [None] * n

    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:
            rng, _ = seeding.np_random(None)
            self._rngs[i] = rng
        return rng

    def _reset_rows(self, rows: NDArray, options: dict[str, Any] | None) -> NDArray:
        obs = np.empty((rows.size, 5))
        for j, i in enumerate(rows):
            rng = self._rng(int(i))
            self.states[i] = self._task.start_state(rng, options)
            obs[j] = self._task.observe(self.states[i], rng)
        self._steps[rows] = 0
        self._u[rows] = 0.0
        return obs

    def _infos(self, outcome: NDArray) -> dict[str, Any]:
        n = self.num_envs
        ones = np.ones(n, dtype=bool)
        return {
            "outcome": _OUTCOME_NAMES[outcome].astype(object),
            "_outcome": ones,
            "time": self._steps * self._task.period,
            "_time": ones.copy(),
            "voltage": self._u.copy(),
            "_voltage": ones.copy(),
        }

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Reset every sub-environment (seeds ``seed + i``, or one seed each)."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ParameterError(
                    f"`seed` must be None, an int or {n} seeds, got {len(seeds)}", field="seed"
                )
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(s)
        rows = np.arange(n)
        obs = self._reset_rows(rows, options)
        self._autoreset[:] = False
        return obs, self._infos(np.full(n, RUNNING, dtype=np.int8))

    def step(
        self, actions: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray, dict]:
        """Advance every running sub-environment; reset those that finished last step."""
        n = self.num_envs
        u = self._task.voltage(actions)
        if u.shape != (n,):
            raise ParameterError(
                f"`actions` must hold {n} voltages, got shape {np.shape(actions)}",
                field="actions",
            )
        obs = np.empty((n, 5))
        rewards = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        outcome = np.full(n, RUNNING, dtype=np.int8)
        done = np.flatnonzero(self._autoreset)
        run = np.flatnonzero(~self._autoreset)
        if done.size:
            obs[done] = self._reset_rows(done, None)
        if run.size:
            r = self._task.stepper.advance(self.states[run], u[run])
            self.states[run] = r.states
            self._u[run] = u[run]
            self._steps[run] += 1
            outcome[run] = r.outcome
            terminated[run] = r.outcome != RUNNING
            truncated[run] = self._steps[run] >= self._task.max_steps
            rewards[run] = self._task.reward(r.states, u[run])
            if self._task.noisy:  # each sub-environment draws from its own generator
                for i in run:
                    obs[i] = self._task.observe(self.states[i], self._rng(int(i)))
            else:
                obs[run] = np.nan_to_num(
                    r.states[:, _REDUCED], nan=0.0, posinf=np.inf, neginf=-np.inf
                )
        self._autoreset = terminated | truncated
        return obs, rewards, terminated, truncated, self._infos(outcome)


class _Renderer:
    """Side view of the robot from a plain state array: the package's one drawing,
    :class:`equilibrist.viz.drawing.RobotArtist`, on an Agg canvas (no pyplot)."""

    size_px = 480

    def __init__(self, params: RobotParams, board_half_length: float) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from ..viz.drawing import RobotArtist

        self.params = params
        self.half = board_half_length if math.isfinite(board_half_length) else 1.0
        dpi = 96
        self.fig = Figure(figsize=(self.size_px / dpi, self.size_px / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        self.ax = self.fig.add_axes((0, 0, 1, 1))
        self.ax.axis("off")
        self.artist = RobotArtist(self.ax, params, board_half_length=self.half, labels=False)
        self.clock = self.ax.text(0.02, 0.96, "", transform=self.ax.transAxes, va="top")

    def draw(self, state: NDArray, t: float) -> NDArray[np.uint8]:
        from ..viz.geometry import robot_geometry, view_windows

        x = np.nan_to_num(np.asarray(state, dtype=float))
        self.artist.update(x)
        geom = robot_geometry(self.params, x[None, :], board_half_length=self.half)
        window = view_windows(
            self.params,
            geom,
            board_half_length=self.half,
            flywheel_radius=self.artist.flywheel_radius,
            follow=True,
            aspect=1.0,
        )
        self.artist.set_window(np.asarray(window).reshape(-1, 4)[0])
        self.clock.set_text(f"t = {t:.2f} s")
        self.canvas.draw()
        return np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()


def register_envs() -> None:
    """Register ``equilibrist/Balance-v0`` with Gymnasium (idempotent).

    Called on import of this module; it is also the ``gymnasium.envs`` entry point.
    """
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="equilibrist.interop.gym:EquilibristEnv",
        vector_entry_point="equilibrist.interop.gym:EquilibristVectorEnv",
        max_episode_steps=None,
    )


register_envs()
