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
import json
import math
import socket

from ..errors import ParameterError, require
from ._common import Outputs, add_out_option, float_list, note, robot

__all__ = ["DEFAULT_OUT", "parse_listen", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "hil-out"
#: ``--listen`` when not given.
DEFAULT_LISTEN = "127.0.0.1:9000"
#: Longest real-time run, s.
MAX_DURATION = 3600.0
_NAMES = ("log.csv", "summary.json")
_CAMERA_GEOMETRY = (0.25, 0.75, 2.0, 1.0)


def parse_listen(text: str) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` or ``[IPV6]:PORT`` (port 0: any free port).

    Raises
    ------
    ParameterError
        Naming ``--listen``, the value and the form allowed.
    """
    host, sep, port = str(text).rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    ok = bool(sep and host and port.isdigit() and int(port) <= 65535)
    if ok:
        try:
            ipaddress.ip_address(host)
        except ValueError:
            ok = host == "localhost"
    if not ok:
        raise ParameterError(
            "`--listen` must be HOST:PORT with an IP address (or localhost) and a port in "
            f"0..65535, e.g. 127.0.0.1:9000: {text!r}",
            field="--listen",
            value=text,
        )
    return ("127.0.0.1" if host == "localhost" else host), int(port)


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``hil`` sub-command."""
    from ..hil.server import SENSORS
    from .simulate import add_run_options

    p = sub.add_parser(
        "hil",
        parents=[common],
        help="the simulated robot in real time for a controller over UDP",
        description=(
            "Run the robot in real time: sensor packets out at --rate, voltage packets "
            "in, the last voltage held when one is late or lost (protocol: docs/hil.md). "
            "Writes log.csv and summary.json."
        ),
    )
    p.add_argument(
        "--listen",
        default=DEFAULT_LISTEN,
        metavar="HOST:PORT",
        help=f"UDP address to bind (default {DEFAULT_LISTEN}; port 0: any free port)",
    )
    add_run_options(p, duration=10.0, rate=200.0)
    p.set_defaults(delay=1)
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
        help=f"{' or '.join(SENSORS)}: the camera's angle estimates alpha, beta or its "
        "image points x1, z1, x2, z2 (6.2), with phi' from the encoder (default angles)",
    )
    g.add_argument(
        "--noise", type=float, default=0.0, help="noise on each image coordinate (default 0)"
    )
    g.add_argument("--encoder-noise", type=float, default=0.0, help="noise on phi', rad/s")
    g.add_argument(
        "--camera-geometry",
        type=float_list(4, "z1,z2,h,k"),
        default=list(_CAMERA_GEOMETRY),
        metavar="Z1,Z2,H,K",
        help=f"marker heights, camera distance, image scale (default "
        f"{','.join(map(str, _CAMERA_GEOMETRY))})",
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
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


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
    from ..analysis.camera import CameraSetup
    from ..hil.server import SENSORS, serve
    from ..sim.measurement import CameraMeasurement
    from ..sim.options import Convergence
    from .simulate import _check_initial_state, limits_of, sampling_of

    params = robot(args)
    host, port = parse_listen(args.listen)
    d = args.duration
    require(
        "--duration", d, math.isfinite(d) and 0 < d <= MAX_DURATION, f"in (0, {MAX_DURATION:g}] s"
    )
    require("--rate", args.rate, args.rate is not None and args.rate > 0, "> 0 Hz")
    require("--delay", args.delay, args.delay >= 1, "an integer >= 1 (samples) in real time")
    sampling = sampling_of(args, params)
    limits = limits_of(args)
    _check_initial_state(args, params, limits)
    require("--sensors", args.sensors, args.sensors in SENSORS, f"one of {', '.join(SENSORS)}")
    for opt, v in (("--noise", args.noise), ("--encoder-noise", args.encoder_noise)):
        require(opt, v, math.isfinite(v) and v >= 0, "a finite number >= 0")
    require("--seed", args.seed, args.seed >= 0, "an integer >= 0")
    require("--wait", args.wait, math.isfinite(args.wait) and args.wait > 0, "> 0 (s)")
    z1, z2, h, k = args.camera_geometry
    try:
        camera = CameraSetup(z1=z1, z2=z2, h=h, k=k)
    except ParameterError as err:
        raise ParameterError(
            f"`--camera-geometry` must describe a valid camera: {args.camera_geometry!r} ({err})",
            field="--camera-geometry",
        ) from None
    from ..sim.options import plan_run
    from .simulate import SPELLING

    plan_run(d, sampling, require_rate=True, spelling=SPELLING)
    out = Outputs(args.out, _NAMES)
    measurement = CameraMeasurement(
        params, camera, noise_std=args.noise, encoder_noise_std=args.encoder_noise, seed=args.seed
    )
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
    files = {"summary.json": (json.dumps(s, indent=2) + "\n").encode()}
    try:
        files["log.csv"] = result.log().csv_bytes()
    except ParameterError as err:
        note(f"no log.csv written: {err}")
    out.write({name: files[name] for name in _NAMES if name in files})
    return 0
