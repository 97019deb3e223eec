"""``equilibrist hil``: the simulated robot in real time for a controller over UDP.

A thin command over :func:`equilibrist.hil.server.serve`.  It binds a UDP socket
(loopback unless ``--listen`` names another address), waits for a controller's hello,
runs the robot paced by the wall clock, prints the outcome, the packet counts and the
timing figures, and writes ``log.csv`` (the run in the log format identification
reads) and ``summary.json``.  Every option is checked, and the folder too, before the
socket is bound.
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import socket

from ..errors import MAX_STD, ParameterError, check_magnitude, require
from ..fileio import json_bytes
from ..names import ALIGNED_CAMERA
from ._common import (
    SPELLING,
    Outputs,
    add_out_option,
    add_run_options,
    add_suite_option,
    check_initial_state,
    check_step_once,
    float_list,
    limits_of,
    note,
    parse_address,
    robot,
    sampling_of,
    suite_of,
    suite_sampling,
)

__all__ = ["DEFAULT_OUT", "parse_listen", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "hil-out"
#: ``--listen`` when not given.
DEFAULT_LISTEN = "127.0.0.1:9000"
#: ``--rate`` when neither it nor a ``--suite`` is given, Hz.
DEFAULT_RATE = 200.0
#: Longest real-time run, s.
MAX_DURATION = 3600.0
_NAMES = ("log.csv", "summary.json")
#: Outcomes with the robot up at the end (exit code 0); any other outcome (fallen,
#: floor, rolled_off, lift, slip, diverged) exits with ``EXIT_FAILED``.
UPRIGHT = ("converged", "timeout")
#: Exit code of a run whose robot did not stay up (2: a usage error, 130: interrupted).
EXIT_FAILED = 1


def parse_listen(text: str) -> tuple[str, int]:
    """(host, port) of ``--listen`` (:func:`._common.parse_address`)."""
    return parse_address(text, option="--listen")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``hil`` sub-command."""
    from ..names import HIL_SENSORS as SENSORS

    p = sub.add_parser(
        "hil",
        parents=[common],
        help="the simulated robot in real time for a controller over UDP",
        description=(
            "Run the robot in real time: sensor packets out at --rate, voltage packets "
            "in, the last voltage held when one is late or lost (protocol: docs/hil.md). "
            "Writes log.csv and summary.json. Exit code 0: the robot stayed up "
            "(converged, timeout); 1: it fell or left the model (fallen, floor, rolled_off, "
            "lift, slip, diverged); 2: a usage error; 130: interrupted."
        ),
    )
    p.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="HOST:PORT",
        help=f"UDP address to bind (default {DEFAULT_LISTEN}; port 0: any free port)",
    )
    add_run_options(
        p,
        duration=10.0,
        rate=DEFAULT_RATE,
        delay=1,
        delay_rule=", >= 1 (a voltage computed from sample j reaches the drive at tick "
        "j + 1 at the earliest)",
    )
    # None: not given (a --suite camera sets them); DEFAULT_RATE and 1 sample otherwise
    p.set_defaults(rate=None, delay=None)
    for name, default in (
        ("--alpha0", 0.002),
        ("--beta0", 0.0),
        ("--alpha-dot0", 0.0),
        ("--beta-dot0", 0.0),
        ("--phi-dot0", 0.0),
    ):
        p.add_argument(
            name, type=float, default=default, help=f"initial state (default {default:g})"
        )
    g = p.add_argument_group("sensors")
    g.add_argument(
        "--sensors",
        default="angles",
        help=f"what the packets carry, {' or '.join(SENSORS)}: the camera's angle estimates "
        "alpha, beta or its image points x1, z1, x2, z2 (6.2), with phi' from the encoder "
        "(default angles; the sensor suite is --suite)",
    )
    add_suite_option(
        g,
        "--suite",
        what="the angles packets carry its camera's and encoder's measurements (frame "
        "rate, latency, noise, misalignment, counts); it sets --rate and --delay; camera "
        "suites without a gyro (the packets have no alpha')",
    )
    g.add_argument(
        "--noise", type=float, default=None, help="noise on each image coordinate (default 0)"
    )
    g.add_argument("--encoder-noise", type=float, default=None, help="noise on phi', rad/s")
    g.add_argument(
        "--camera-geometry",
        type=float_list(4, "z1,z2,h,k"),
        default=None,
        metavar="Z1,Z2,H,K",
        help=f"marker heights, camera distance, image scale (default "
        f"{','.join(map(str, ALIGNED_CAMERA))})",
    )
    g.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    p.add_argument(
        "--until-end",
        action="store_true",
        help="keep running after convergence until --duration (for timing figures)",
    )
    p.add_argument(
        "--wait", type=float, default=30.0, help="seconds to wait for the controller (default 30)"
    )
    p.add_argument(
        "--token",
        type=int,
        default=None,
        metavar="N",
        help="session token, an integer in [1, 2^64): only a hello carrying it in its seq "
        "field starts the run (default: the first hello does; docs/hil.md)",
    )
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def _check_suite(args: argparse.Namespace, suite) -> None:
    """Refuse what ``--suite`` does not go with (its camera sets the sensors and the
    loop's rate and delay)."""
    require(
        "--suite",
        suite.name,
        suite.camera is not None and suite.gyro is None,
        "a camera suite without a gyro (the angles packets carry alpha, beta, phi')",
    )
    require("--sensors", args.sensors, args.sensors == "angles", "angles with --suite")
    for opt, v in (
        ("--noise", args.noise),
        ("--encoder-noise", args.encoder_noise),
        ("--camera-geometry", args.camera_geometry),
    ):
        require(opt, v, v is None, "left out with --suite (the suite's camera is the sensors)")


def run(args: argparse.Namespace) -> int:
    """Serve one run; returns 0.

    Raises
    ------
    ParameterError
        For an option that is not allowed, an address that cannot be bound, or no
        controller within ``--wait``.
    OutputError
        If ``--out`` cannot hold the files.
    """
    from ..hil.server import SENSORS, serve
    from ..scenarios import camera_sensors
    from ..sim.options import Convergence

    params = robot(args)
    host, port = parse_listen(args.listen)
    d = args.duration
    require(
        "--duration", d, math.isfinite(d) and 0 < d <= MAX_DURATION, f"in (0, {MAX_DURATION:g}] s"
    )
    require("--sensors", args.sensors, args.sensors in SENSORS, f"one of {', '.join(SENSORS)}")
    suite = suite_of(args, "--suite")
    if suite is not None:
        _check_suite(args, suite)
    rate, delay = suite_sampling(suite, args.rate, args.delay, "--suite")
    args.rate = DEFAULT_RATE if rate is None else rate
    args.delay = 1 if delay is None else delay
    require("--rate", args.rate, args.rate > 0, "> 0 Hz")
    require("--delay", args.delay, args.delay >= 1, "an integer >= 1 (samples) in real time")
    sampling = sampling_of(args, params)
    step_warnings = check_step_once(params, None, sampling, force=args.force_step)
    limits = limits_of(args)
    check_initial_state(args, params, limits)
    noise = 0.0 if args.noise is None else args.noise
    encoder_noise = 0.0 if args.encoder_noise is None else args.encoder_noise
    for opt, v in (("--noise", noise), ("--encoder-noise", encoder_noise)):
        require(opt, v, math.isfinite(v) and v >= 0, "a finite number >= 0")
        check_magnitude(opt, v, MAX_STD, "a standard deviation")
    require("--seed", args.seed, args.seed >= 0, "an integer >= 0")
    require("--wait", args.wait, math.isfinite(args.wait) and args.wait > 0, "> 0 (s)")
    geometry = list(ALIGNED_CAMERA) if args.camera_geometry is None else args.camera_geometry
    try:
        sensors = camera_sensors(
            geometry=geometry,
            noise_std=noise,
            encoder_noise_std=encoder_noise,
        )
    except ParameterError as err:
        if err.field != "geometry":
            raise
        raise ParameterError(
            f"`--camera-geometry` must describe a valid camera: {args.camera_geometry!r} ({err})",
            field="--camera-geometry",
        ) from None
    from ..sim.options import plan_run

    plan = plan_run(d, sampling, require_rate=True, spelling=SPELLING)
    if args.token is not None:
        require("--token", args.token, 0 < args.token < 2**64, "an integer in [1, 2^64)")
    out = Outputs(args.out, _NAMES)
    # the run's files must fit before the robot starts: the log is one row per tick
    from ..budget import Estimate
    from ..budget import check as budget_check

    ticks = plan.n_steps // max(plan.ctrl_every, 1) + 1
    row = 26 * (3 + 6 + (5 if args.sensors == "images" else 3))  # repr() of each double
    budget_check(
        Estimate(seconds=0.0, memory=ticks * 8 * 40, disk=ticks * row + 4096),
        option="--duration",
        value=d,
        max_hours=None,
        out=args.out,
    )
    if suite is None:
        measurement = sensors.measurement(params, seed=args.seed)
    else:
        from ..sensors import measurement as suite_measurement

        measurement = suite_measurement(params, suite, rate=sampling.rate, seed=args.seed)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        try:
            sock.bind((host, port))
        except OSError as err:
            raise ParameterError(
                f"`--listen` {args.listen!r}: cannot bind ({err.strerror})",
                field="--listen",
                value=args.listen,
            ) from None
        bound = sock.getsockname()
        if not ipaddress.ip_address(bound[0]).is_loopback:
            note(f"listening on {bound[0]}, not loopback: anyone who reaches it drives the robot")
        print(f"listening on {bound[0]}:{bound[1]} (UDP); waiting for a controller", flush=True)
        x0 = [args.alpha0, args.beta0, 0.0, args.alpha_dot0, args.beta_dot0, args.phi_dot0]
        result = serve(
            sock,
            params,
            x0,
            measurement=measurement,
            sampling=sampling,
            duration=d,
            sensors=args.sensors,
            limits=limits,
            convergence=Convergence(),
            until_end=args.until_end,
            wait=args.wait,
            on_start=lambda addr: print(f"controller at {addr[0]}:{addr[1]}", flush=True),
            token=args.token,
        )
    finally:
        sock.close()
    s = result.summary()
    c = result.counts
    print(f"outcome: {s['outcome']} at t = {result.t_event:.3f} s")
    print(
        f"packets: {c.sent} sent, {c.on_time} of {c.expected} voltages on time "
        f"({100 * c.on_time_share:.2f} %), {c.late} late, {c.lost} lost; dropped "
        f"{c.malformed} malformed, {c.oversized} oversized, {c.out_of_order} out of order, "
        f"{c.future} ahead, {c.foreign} foreign"
    )
    lat, jit = s["latency"], s["send_jitter"]
    if lat["median_ms"] is not None:
        print(
            f"latency: median {lat['median_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms, "
            f"max {lat['max_ms']:.3f} ms; send jitter: median {jit['median_ms']:.3f} ms, "
            f"p99 {jit['p99_ms']:.3f} ms, max {jit['max_ms']:.3f} ms"
        )
    files = {"summary.json": json_bytes({**s, "warnings": step_warnings})}
    try:
        files["log.csv"] = result.log().csv_bytes()
    except ParameterError as err:
        note(f"no log.csv written: {err}")
    out.write({name: files[name] for name in _NAMES if name in files})
    if result.interrupted:
        import sys

        print(
            f"equilibrist: interrupted at t = {float(result.t[-1]):.3f} s; the run up to "
            f"there ({s['samples']} samples) is written to {args.out}, marked interrupted",
            file=sys.stderr,
        )
        return 130
    if s["outcome"] not in UPRIGHT:
        note(f"the robot did not stay up: {s['outcome']} (exit code {EXIT_FAILED})")
        return EXIT_FAILED
    return 0
