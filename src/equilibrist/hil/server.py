"""The simulated robot in real time, for a controller that runs outside Python.

:func:`serve` paces the closed loop by the wall clock.  At every tick t_j = j / rate it
sends the sensor packet j (:mod:`equilibrist.hil.protocol`: the section 6 camera's
angle estimates or image points and the encoder's phi' of the true state x(t_j)),
applies over [t_j, t_{j+1}) the voltage that answered sample j - delay, and integrates
that period with the compiled stepping core (:func:`equilibrist.sim.core.advance`,
voltage held, outcome checks at every RK4 step, exactly as
:func:`~equilibrist.sim.loop.simulate_loop` does).  Between ticks it receives voltage
packets as they arrive, timestamps them and keeps them for their tick.

The voltage of sample s is *on time* when it has arrived by tick s + delay; otherwise
the last voltage is held and the packet, if it comes, is *late* (dropped); one that
never comes is *lost*.  ``delay`` is at least 1: a voltage computed from the sample at
t_j reaches the drive after t_j, so the earliest tick that can apply it is the next one.
With every answer on time the run is therefore the offline loop with the same whole
sample delay - :func:`~equilibrist.sim.loop.simulate_loop` with ``Sampling(delay=...)``
and the same measurement seed - bit for bit (tested).

Datagrams that are not voltage packets (wrong length, magic or kind, non-finite
voltage), that answer a sample not yet sent, that repeat or precede an answer already
received, or that come from another address than the client's hello are counted and
dropped; nothing a sender does stops the server.

The result carries the outcome (as :func:`~equilibrist.sim.simulate` reports it), the
packet counts, the latency of every answer (send of sample s to receipt of its answer,
timestamped in Python) and the send jitter of every tick, and the run as a
:class:`~equilibrist.runlog.RunLog` (what identification reads).
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..fmt import describe
from ..names import HIL_SENSORS
from ..params import RobotParams
from ..runlog import RunLog
from ..sim.core import HELD, Carry, advance, limit_voltage, params_matrix
from ..sim.engine import validated_x0
from ..sim.measurement import CameraMeasurement
from ..sim.options import Convergence, Limits, Sampling, plan_run
from ..sim.results import UNFINISHED, Outcome
from . import protocol as wire

__all__ = ["SENSORS", "Counts", "HilResult", "serve"]

#: What the sensor packets carry.
SENSORS: tuple[str, ...] = HIL_SENSORS
#: The last part of a wait before a tick is spent polling instead of sleeping, s
#: (the operating system's sleep overshoots by tens of microseconds).
SPIN = 3e-4
_RECV_BYTES = 65536  # larger than any UDP datagram: the length is exact
#: Most datagrams one drain reads (then the tick goes on; the rest wait).
DRAIN_MAX = 1024
#: Share of a control period the drain after a send may take.
DRAIN_SHARE = 0.25


@dataclass
class Counts:
    """What happened to the packets of a run.

    Attributes
    ----------
    sent
        Sensor packets sent (the end-of-run packet included).
    expected
        Samples whose voltage had a tick within the run (s + delay <= last tick).
    on_time
        Voltages applied at their tick.
    late
        Voltages that arrived after their tick (dropped; the last voltage was held).
    lost
        Expected voltages that never arrived.
    malformed, oversized
        Datagrams that were not voltage packets (:func:`~.protocol.parse_voltage`).
    out_of_order
        Voltage packets for a sample at or before one already received (dropped).
    future
        Voltage packets for a sample not yet sent (dropped).
    foreign
        Datagrams from another address than the client's (dropped).
    hello
        Hello packets after the first (ignored).
    refused_hello
        Hello packets before the start without the session token (ignored).
    unread
        Ticks at which the drain's budget ran out with datagrams still waiting (read
        at the next chance: a flood cannot delay a send).
    """

    sent: int = 0
    expected: int = 0
    on_time: int = 0
    late: int = 0
    lost: int = 0
    malformed: int = 0
    oversized: int = 0
    out_of_order: int = 0
    future: int = 0
    foreign: int = 0
    hello: int = 0
    refused_hello: int = 0
    unread: int = 0

    @property
    def on_time_share(self) -> float:
        """on_time / expected (1 for a run that expected nothing)."""
        return self.on_time / self.expected if self.expected else 1.0


@dataclass(frozen=True, eq=False)
class HilResult:
    """What :func:`serve` returns.

    Attributes
    ----------
    outcome, t_event
        How the run ended (:class:`~equilibrist.sim.results.Outcome`) and when, s; a
        convergence keeps its entry time even when the run went on (``until_end``).
    counts
        Packet counts (:class:`Counts`).
    t, states, u, u_command, sensors
        Per tick: simulated time, true state (N, 6), voltage applied over the period,
        the command it came from (held commands repeated), the values sent.
    applied_seq
        Per tick the sample whose voltage was applied (-1: none yet).
    latency
        Per sample, seconds from sending it to receiving its answer (NaN: none).
    jitter
        Per tick, seconds the send came after its scheduled wall time.
    client
        The client's address.
    sensors_kind
        ``"angles"`` or ``"images"``.
    meta
        Options of the run (JSON-ready).
    interrupted
        The run was stopped by Ctrl-C (SIGINT): the arrays hold the ticks up to then.
    """

    outcome: Outcome
    t_event: float
    counts: Counts
    t: NDArray[np.float64]
    states: NDArray[np.float64]
    u: NDArray[np.float64]
    u_command: NDArray[np.float64]
    sensors: NDArray[np.float64]
    applied_seq: NDArray[np.int64]
    latency: NDArray[np.float64]
    jitter: NDArray[np.float64]
    client: tuple
    sensors_kind: str
    meta: dict = field(default_factory=dict)
    interrupted: bool = False

    def log(self) -> RunLog:
        """The run in the log format identification reads (:class:`~.runlog.RunLog`).

        Raises
        ------
        ParameterError
            If the run is shorter than :data:`~equilibrist.runlog.MIN_SAMPLES` samples.
        """
        names = wire.IMAGE_FIELDS if self.sensors_kind == "images" else wire.ANGLE_FIELDS
        cols = {"t": self.t, "u": self.u, "u_command": self.u_command}
        cols.update({name: self.sensors[:, i] for i, name in enumerate(names)})
        for i, name in enumerate(("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")):
            cols[f"true_{name}"] = self.states[:, i]
        meta = {k: v for k, v in self.meta.items() if k in ("rate", "delay", "z1", "z2", "h", "k")}
        if self.interrupted:  # the log says it is a part, where it stops
            meta["interrupted"] = f"Ctrl-C at t = {float(self.t[-1]):.6g} s"
        return RunLog.from_arrays(cols, source="equilibrist hil", **meta)

    def summary(self) -> dict:
        """JSON-ready outcome, counts and timing figures (ms)."""

        def stats(x: NDArray[np.float64]) -> dict[str, float | None]:
            x = x[np.isfinite(x)] * 1e3
            if x.size == 0:
                return {"median_ms": None, "p99_ms": None, "max_ms": None}
            return {
                "median_ms": float(np.median(x)),
                "p99_ms": float(np.percentile(x, 99)),
                "max_ms": float(x.max()),
            }

        c = self.counts
        return {
            "outcome": "interrupted" if self.interrupted else self.outcome.label,
            "interrupted": self.interrupted,
            "t_event": self.t_event,
            "samples": int(self.t.shape[0]),
            "counts": {k: getattr(c, k) for k in c.__dataclass_fields__},
            "on_time_share": c.on_time_share,
            "latency": stats(self.latency),
            "send_jitter": stats(self.jitter),
            "client": f"{self.client[0]}:{self.client[1]}",
            "options": self.meta,
        }


class _Receiver:
    """Takes every datagram off the socket, classifies it and keeps the answers."""

    def __init__(self, sock: socket.socket, client: tuple, counts: Counts, clock) -> None:
        self.sock = sock
        self.client = client
        self.counts = counts
        self.clock = clock
        self.buf = bytearray(_RECV_BYTES)
        self.last_seq = -1
        self.answers: dict[int, float] = {}
        self.arrival: dict[int, float] = {}

    def drain(self, sent: int, *, until: float | None = None) -> None:
        """Read the datagrams waiting; ``sent`` sensor packets have gone out.

        ``until`` (a time of ``clock``) bounds the work: at most :data:`DRAIN_MAX`
        datagrams and no later than ``until``, so that a flood from anyone cannot delay
        the next send; what is left waits for the next drain (``counts.unread``).
        """
        c = self.counts
        for i in range(DRAIN_MAX):
            if until is not None and i % 16 == 15 and self.clock() >= until:
                c.unread += 1
                return
            try:
                n, addr = self.sock.recvfrom_into(self.buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable reported on a later call
                continue
            now = self.clock()
            if addr[:2] != self.client[:2]:
                c.foreign += 1
                continue
            parsed = wire.parse_voltage(bytes(self.buf[:n]))
            if parsed == wire.OVERSIZED:
                c.oversized += 1
                continue
            if isinstance(parsed, str):
                c.malformed += 1
                continue
            kind, seq, u = parsed
            if kind == wire.KIND_HELLO:
                c.hello += 1
            elif seq >= sent:
                c.future += 1
            elif seq <= self.last_seq:
                c.out_of_order += 1
            else:
                self.last_seq = seq
                self.answers[seq] = u
                self.arrival[seq] = now
        c.unread += 1


def _wait_hello(
    sock: socket.socket, wait: float, counts: Counts, token: int | None = None
) -> tuple:
    deadline = time.monotonic() + wait
    buf = bytearray(_RECV_BYTES)
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            host, port = sock.getsockname()[:2]
            raise ParameterError(
                f"no controller sent a hello to {host}:{port} within `wait` = {wait:g} s",
                field="wait",
                value=wait,
            )
        ready, _, _ = select.select([sock], [], [], remaining)
        if not ready:
            continue
        try:
            n, addr = sock.recvfrom_into(buf)
        except (BlockingIOError, InterruptedError):
            continue
        except OSError:
            continue
        parsed = wire.parse_voltage(bytes(buf[:n]))
        if isinstance(parsed, tuple) and parsed[0] == wire.KIND_HELLO:
            if token is None or parsed[1] == token:
                return addr
            counts.refused_hello += 1  # another process: it does not know the token
            continue
        if parsed == wire.OVERSIZED:
            counts.oversized += 1
        else:
            counts.malformed += 1


def serve(
    sock: socket.socket,
    params: RobotParams,
    x0: ArrayLike,
    *,
    measurement: CameraMeasurement,
    sampling: Sampling,
    duration: float,
    sensors: str = "angles",
    limits: Limits | None = None,
    convergence: Convergence | None = None,
    until_end: bool = False,
    wait: float = 30.0,
    clock: Callable[[], float] = time.perf_counter,
    on_start: Callable[[tuple], None] | None = None,
    token: int | None = None,
) -> HilResult:
    """Run the simulated robot in real time against the controller at the far end of
    ``sock``.

    A Ctrl-C (``KeyboardInterrupt``) during the run ends it at the tick reached: the
    result holds the run up to there, marked ``interrupted`` (nothing recorded is
    dropped).

    Parameters
    ----------
    sock
        A bound UDP socket (it is made non-blocking).  The first hello packet that
        arrives names the client; the run starts then.
    params
        The robot.
    x0
        Initial state (alpha, beta, phi, alpha', beta', phi').
    measurement
        The section 6 camera and encoder (its seed makes the noise reproducible).
    sampling
        RK4 step ``dt``, the control ``rate`` (required), the ``delay`` (whole samples,
        >= 1) and the drive's ``quantization`` (applied with the saturation (4.5) to
        the received voltage).
    duration
        Simulated (and wall-clock) time, s.
    sensors
        ``"angles"`` (estimates alpha, beta) or ``"images"`` (marker images (6.2)).
    limits, convergence
        The outcome checks, as for :func:`~equilibrist.sim.simulate`.
    until_end
        Keep running after convergence until ``duration`` (for timing figures); the
        outcome stays ``converged`` unless the robot then fails.
    wait
        Seconds to wait for the client's hello.
    clock
        The wall clock (seconds, monotonic).
    on_start
        Called with the client's address when the run starts.
    token
        Session token (an integer in [1, 2^64)): only a hello whose ``seq`` field holds
        it starts the run, so that no other local process can take the session
        (None: the first hello does).

    Returns
    -------
    HilResult

    Raises
    ------
    ParameterError
        For invalid options, or when no hello arrives within ``wait``.
    """
    if not isinstance(params, RobotParams):
        raise ParameterError("`params` must be RobotParams", field="params")
    if sensors not in SENSORS:
        raise ParameterError(
            f"`sensors` must be one of {', '.join(SENSORS)}: {sensors!r}",
            field="sensors",
            value=sensors,
        )
    if sampling.rate is None:
        raise ParameterError("`rate` must be given (Hz): the loop is sampled", field="rate")
    if sampling.delay < 1:
        raise ParameterError(
            f"`delay` must be >= 1 sample in real time (a voltage from the sample at t_j "
            f"reaches the drive after t_j): {sampling.delay!r}",
            field="delay",
            value=sampling.delay,
        )
    if not (math.isfinite(wait) and wait > 0):
        raise ParameterError(f"`wait` must be > 0 (s): {wait!r}", field="wait", value=wait)
    if token is not None and (
        isinstance(token, bool) or not isinstance(token, int) or not 0 < token < 2**64
    ):
        raise ParameterError(
            f"`token` must be an integer in [1, 2^64): {token!r}", field="token", value=token
        )
    X0 = validated_x0(x0)[:1]
    limits = Limits() if limits is None else limits
    convergence = Convergence() if convergence is None else convergence
    plan = plan_run(duration, sampling, require_rate=True)
    every, dt, D = plan.ctrl_every, sampling.dt, sampling.delay
    n_ticks = plan.n_steps // every  # ticks 0 .. n_ticks - 1 integrate; tick n_ticks ends
    period = 1.0 / sampling.rate
    images = sensors == "images"
    P = params_matrix(params, 1)
    u0 = params.u0

    counts = Counts()
    _warm_up(P, X0, sampling, limits, convergence, every, measurement, images)
    sock.setblocking(False)
    client = _wait_hello(sock, wait, counts, token)
    if on_start is not None:
        on_start(client)
    rx = _Receiver(sock, client, counts, clock)
    measurement.reset(1)
    carry = Carry.start(X0)

    width = len(wire.IMAGE_FIELDS if images else wire.ANGLE_FIELDS)
    t_log = np.empty(n_ticks + 1)
    x_log = np.empty((n_ticks + 1, 6))
    y_log = np.empty((n_ticks + 1, width))
    u_log = np.zeros(n_ticks + 1)
    cmd_log = np.zeros(n_ticks + 1)
    applied = np.full(n_ticks + 1, -1, dtype=np.int64)
    send_at = np.full(n_ticks + 1, np.nan)
    jitter = np.full(n_ticks + 1, np.nan)
    u_held, cmd_held, seq_held = 0.0, 0.0, -1
    outcome, t_event, converged_at = None, duration, None
    start = clock() + period  # one period to settle; tick j is due at start + j T

    def prepare(j: int) -> tuple[float, NDArray[np.float64], bytes, bool]:
        # the packet of tick j is ready before its time, so that the send is on time
        t = j * every * dt
        y = _sensors(measurement, t, carry.X, images)
        end = j == n_ticks or carry.outcome[0] != UNFINISHED
        return t, y, wire.pack_sensor(j, t, y, images=images, end=end), end

    last = n_ticks
    done = -1  # the last tick whose log row is complete
    interrupted = False
    t, y, packet, end = prepare(0)
    try:
        for j in range(n_ticks + 1):
            due = start + j * period
            _wait_until(due, sock, rx, sent=j, clock=clock)
            now = clock()
            try:
                sock.sendto(packet, client)
            except OSError:
                pass  # a vanished client is the same as lost packets
            counts.sent += 1
            send_at[j], jitter[j] = now, now - due
            t_log[j], x_log[j], y_log[j] = t, carry.X[0], y
            if end:
                last = j
                u_log[j], cmd_log[j], applied[j] = u_held, cmd_held, seq_held
                done = j
                break
            rx.drain(j + 1, until=clock() + DRAIN_SHARE * period)
            s = j - D  # the sample whose voltage is due now
            if s >= 0:
                counts.expected += 1
                if s in rx.answers:
                    cmd_held = rx.answers.pop(s)
                    u_held = float(limit_voltage(cmd_held, u0, sampling.quantization))
                    seq_held = s
                    counts.on_time += 1
            for old in [k for k in rx.answers if k < s]:
                del rx.answers[old]  # arrived before its tick but overtaken: never applied
            u_log[j], cmd_log[j], applied[j] = u_held, cmd_held, seq_held
            done = j
            carry.u[0] = u_held
            pause = (j + 1) * every if j + 1 < n_ticks else None
            step = dict(
                mode=HELD, sampling=sampling, limits=limits, n_end=plan.n_steps, pause_at=pause
            )
            advance(carry, P, convergence=None if converged_at is not None else convergence, **step)
            code = int(carry.outcome[0])
            if code == Outcome.CONVERGED and until_end and converged_at is None:
                converged_at = float(carry.t_event[0])
                # go on from the step where it converged, to the tick
                carry.outcome[0] = UNFINISHED
                advance(carry, P, convergence=None, **step)
                code = int(carry.outcome[0])
            if code >= 0 and outcome is None:
                outcome, t_event = Outcome(code), float(carry.t_event[0])
            t, y, packet, end = prepare(j + 1)
    except KeyboardInterrupt:
        if done < 0:
            raise  # nothing was recorded yet
        # Ctrl-C: keep the run up to the last complete tick (the caller writes it)
        interrupted, last = True, done
    if not interrupted:
        # answers still in flight for the last samples: count late arrivals for a period
        _wait_until(clock() + period, sock, rx, sent=last + 1, clock=clock)
        rx.drain(last + 1)
    latency = np.full(last + 1, np.nan)
    for seq, at in rx.arrival.items():
        if seq <= last:
            latency[seq] = at - send_at[seq]
    on_time_seqs = set(int(s) for s in applied[: last + 1] if s >= 0)
    expected = range(0, max(last - D, 0))
    counts.late = sum(1 for s in expected if s in rx.arrival and s not in on_time_seqs)
    counts.lost = sum(1 for s in expected if s not in rx.arrival)
    if outcome is None or (converged_at is not None and outcome == Outcome.TIMEOUT):
        outcome = Outcome.CONVERGED if converged_at is not None else Outcome.TIMEOUT
        t_event = converged_at if converged_at is not None else float(t_log[last])
    n = last + 1
    meta = {
        "rate": sampling.rate,
        "delay": D,
        "dt": dt,
        "quantization": sampling.quantization,
        "duration": duration,
        "sensors": sensors,
        "until_end": until_end,
        "measurement": describe(measurement),
    }
    if images:
        cam = measurement.camera
        meta.update({"z1": cam.z1, "z2": cam.z2, "h": cam.h, "k": cam.k})
    return HilResult(
        outcome=outcome,
        t_event=t_event,
        counts=counts,
        t=t_log[:n],
        states=x_log[:n],
        u=u_log[:n],
        u_command=cmd_log[:n],
        sensors=y_log[:n],
        applied_seq=applied[:n],
        latency=latency,
        jitter=jitter[:n],
        client=client,
        sensors_kind=sensors,
        meta=meta,
        interrupted=interrupted,
    )


def _warm_up(P, X0, sampling, limits, convergence, every, measurement, images) -> None:
    """Load the compiled core and the measurement's code before the clock starts (the
    first call of a numba function reads its cache: a stall of ~0.2 s)."""
    carry = Carry.start(X0)
    advance(
        carry,
        P,
        mode=HELD,
        sampling=sampling,
        limits=limits,
        convergence=convergence,
        n_end=every,
        pause_at=None,
    )
    _sensors(measurement, 0.0, X0, images)
    measurement.reset(1)


def _sensors(measurement: CameraMeasurement, t: float, x: NDArray[np.float64], images: bool):
    """The values of a sensor packet for the true state ``x`` (1, 6) at ``t``."""
    if not images:
        return measurement(t, x)[0]
    e = measurement.errors
    im = measurement.images(x)[0]  # noise drawn as CameraMeasurement.__call__ draws it
    phi_dot = x[0, 5] * (1.0 + e.dpbar_phi) + e.dbar_phi
    if measurement.encoder_noise_std > 0.0:
        phi_dot += measurement.encoder_noise_std * measurement._rng.standard_normal(1)[0]
    return np.array([im[0, 0], im[0, 1], im[1, 0], im[1, 1], phi_dot])


def _wait_until(due: float, sock: socket.socket, rx: _Receiver, *, sent: int, clock) -> None:
    """Receive what arrives until the wall time ``due``: sleep in select, poll the
    last :data:`SPIN` seconds."""
    while True:
        remaining = due - clock()
        if remaining <= 0:
            return
        if remaining > SPIN:
            ready, _, _ = select.select([sock], [], [], remaining - SPIN)
            if ready:
                rx.drain(sent, until=due)
        else:
            rx.drain(sent, until=due)
