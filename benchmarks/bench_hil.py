"""Real-time loop figures of ``equilibrist hil``: on-time share, latency, send jitter.

Serves the simulated robot at 200 Hz for 10 s on loopback (dlqr with the observer and
a one-sample delay) twice: once against the exported C controller compiled into
``hil_client.c``, once against the same controller in Python (``ObserverFeedback``
in a client process of its own, the peer a user would otherwise write).  Prints, for
each, the share of voltages that arrived by their tick (target >= 99.9 %), the
latency from sending a sample to receiving its answer (timestamped by the server in
Python: an upper bound of the wire's), the send jitter of the ticks, and the ratio of
the latencies.  Exits non-zero if the C client's on-time share is below 99.9 %.

Run::

    PYTHONPATH=src python benchmarks/bench_hil.py [--duration 10]

Needs a C compiler (``cc``).  On a loaded machine the figures include the load
(the load average is printed).
"""

from __future__ import annotations

import argparse
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup
from equilibrist.hil import protocol as wire
from equilibrist.hil.server import serve
from equilibrist.sim.measurement import CameraMeasurement
from equilibrist.sim.options import Sampling

RATE = 200.0
CAMERA = CameraSetup(z1=0.25, z2=0.75, h=2.0)


def python_client(port: int) -> int:
    """The peer: the Python observer the C was written from, over the same protocol."""
    from equilibrist.export.c import controller_for_export
    from equilibrist.sim.core import limit_voltage

    p = RobotParams()
    ctrl = controller_for_export("dlqr", p, rate=RATE, estimator="observer", delay=1)
    ctrl.reset(1, rng=np.random.default_rng(0))
    limit_voltage(ctrl(0.0, np.zeros((1, 3))), p.u0)  # load the compiled rule before the run
    ctrl.reset(1, rng=np.random.default_rng(0))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("127.0.0.1", port))
        s.settimeout(0.2)
        while True:
            try:
                s.send(wire.pack_voltage(0, 0.0, hello=True))
                data = s.recv(4096)
                break
            except OSError:
                continue
        s.settimeout(10.0)
        while True:
            flags, seq, t, y = wire.unpack_sensor(data)
            if flags & wire.FLAG_END:
                return 0
            v = ctrl(t, np.array([y]))
            s.send(wire.pack_voltage(seq, float(limit_voltage(v, p.u0)[0])))
            data = s.recv(4096)


def serve_once(client_cmd: list[str], duration: float):
    p = RobotParams()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        proc = subprocess.Popen([*client_cmd, str(port)], stdout=subprocess.DEVNULL)
        try:
            result = serve(
                sock,
                p,
                [0.002, 0.0, 0.0, 0.0, 0.0, 0.0],
                measurement=CameraMeasurement(p, CAMERA),
                sampling=Sampling(dt=1e-3, rate=RATE, delay=1),
                duration=duration,
                until_end=True,
                wait=60.0,
            )
            proc.wait(timeout=30)
        finally:
            proc.kill()
    return result


def report(name: str, result) -> float:
    s = result.summary()
    c = result.counts
    lat, jit = s["latency"], s["send_jitter"]
    print(
        f"{name:9s} outcome {s['outcome']:9s} on time {c.on_time}/{c.expected} "
        f"({100 * c.on_time_share:.2f} %), late {c.late}, lost {c.lost} | latency median "
        f"{lat['median_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms, max {lat['max_ms']:.3f} ms "
        f"| send jitter median {jit['median_ms']:.3f} ms, p99 {jit['p99_ms']:.3f} ms, "
        f"max {jit['max_ms']:.3f} ms"
    )
    return lat["median_ms"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--client", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client is not None:
        return python_client(args.client)
    cc = shutil.which("cc")
    if cc is None:
        print("no C compiler (cc): nothing measured")
        return 1
    from equilibrist.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        cli(["export-c", "--controller", "dlqr", "--rate", "200", "--delay", "1", "--out", tmp])
        flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
        subprocess.run(
            [cc, *flags, "hil_client.c", "eq_controller.c", "-o", "hil_client", "-lm"],
            cwd=folder,
            check=True,
        )
        print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
        print(f"{args.duration:g} s at {RATE:g} Hz on loopback, dlqr + observer, delay 1 sample")
        c_result = serve_once([str(folder / "hil_client"), "127.0.0.1"], args.duration)
        py_result = serve_once([sys.executable, __file__, "--client"], args.duration)
    c_lat = report("C client", c_result)
    py_lat = report("Python", py_result)
    print(f"median latency, Python client / C client: {py_lat / c_lat:.1f}x")
    ok = c_result.counts.on_time_share >= 0.999
    print("C client on time >= 99.9 %:", "yes" if ok else "NO")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
