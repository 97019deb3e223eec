"""The real-time server: the exported C controller over loopback UDP, and a client
that misbehaves on purpose.

No test asserts a timing share (the machine is shared and loaded): the on-time share,
latency and jitter are benchmark figures (benchmarks/bench_hil.py).  What is asserted
holds whatever the timing: the run converges, it stays within 1e-3 rad of the offline
loop with the same one-sample delay, replaying its logged voltages offline gives its
logged states bit for bit, and every bad datagram is counted and dropped.
"""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import threading
import time

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup, image_points
from equilibrist.cli import main
from equilibrist.export.c import controller_for_export
from equilibrist.hil import protocol as wire
from equilibrist.hil.server import serve
from equilibrist.runlog import load_log
from equilibrist.sim.core import HELD, Carry, advance, limit_voltage, params_matrix
from equilibrist.sim.loop import simulate_loop
from equilibrist.sim.measurement import CameraMeasurement
from equilibrist.sim.options import Convergence, Limits, Sampling

P = RobotParams()
CAMERA = CameraSetup(z1=0.25, z2=0.75, h=2.0)
CC = shutil.which("cc")


def bound_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def test_protocol_round_trip_and_refusals():
    data = wire.pack_sensor(7, 0.035, [0.01, -0.02, 3.0], images=False, end=True)
    assert len(data) == 48 == wire.sensor_size(False)
    assert wire.unpack_sensor(data) == (wire.FLAG_END, 7, 0.035, (0.01, -0.02, 3.0))
    assert len(wire.pack_sensor(1, 0.0, range(5), images=True)) == 64
    assert wire.parse_voltage(wire.pack_voltage(2**40, -11.5)) == (0, 2**40, -11.5)
    assert wire.parse_voltage(wire.pack_voltage(0, 0.0, hello=True)) == (1, 0, 0.0)
    good = wire.pack_voltage(3, 1.0)
    assert wire.parse_voltage(good + b"x") == wire.OVERSIZED
    assert wire.parse_voltage(good[:-1]) == wire.MALFORMED
    assert wire.parse_voltage(b"EQX1" + good[4:]) == wire.MALFORMED
    assert wire.parse_voltage(good[:4] + b"\x07" + good[5:]) == wire.MALFORMED  # kind 7
    assert wire.parse_voltage(wire.pack_voltage(3, math.nan)) == wire.MALFORMED
    assert wire.parse_voltage(wire.pack_voltage(3, math.inf)) == wire.MALFORMED


def replay(result, sampling: Sampling) -> np.ndarray:
    """The logged voltages through the stepping core offline: the states at each tick."""
    every = sampling.ctrl_every
    carry = Carry.start(result.states[:1])
    out = [carry.X[0].copy()]
    n = result.t.shape[0] - 1
    for j in range(n):
        carry.u[0] = result.u[j]
        advance(
            carry,
            params_matrix(P, 1),
            mode=HELD,
            sampling=sampling,
            limits=Limits(),
            convergence=None,
            n_end=10**9,
            pause_at=(j + 1) * every,
        )
        out.append(carry.X[0].copy())
    return np.array(out)


@pytest.mark.skipif(CC is None, reason="no system C compiler (cc)")
@pytest.mark.slow
def test_exported_c_controller_balances_the_robot_in_real_time(tmp_path, capsys):
    """10 s at 200 Hz on loopback with the exported C controller (dlqr, observer with a
    one-sample delay) compiled into hil_client.c."""
    assert (
        main(
            [
                "export-c",
                "--controller",
                "dlqr",
                "--rate",
                "200",
                "--delay",
                "1",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    capsys.readouterr()
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    build = [CC, *flags, "hil_client.c", "eq_controller.c", "-o", "hil_client", "-lm"]
    subprocess.run(build, cwd=tmp_path, check=True, capture_output=True)
    sampling = Sampling(dt=1e-3, rate=200.0, delay=1)
    x0 = [0.002, 0.0, 0.0, 0.0, 0.0, 0.0]
    sock = bound_socket()
    port = sock.getsockname()[1]
    client = subprocess.Popen(
        [str(tmp_path / "hil_client"), "127.0.0.1", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        result = serve(
            sock,
            P,
            x0,
            measurement=CameraMeasurement(P, CAMERA),
            sampling=sampling,
            duration=10.0,
            until_end=True,
            wait=20.0,
        )
        out, err = client.communicate(timeout=20)
    finally:
        client.kill()
        sock.close()
    assert client.returncode == 0, err
    assert result.outcome.name == "CONVERGED"
    assert result.t.shape == (2001,) and result.counts.sent == 2001
    c = result.counts
    assert c.on_time + c.late + c.lost == c.expected == 1999
    assert c.malformed == c.oversized == c.out_of_order == c.future == c.foreign == 0
    # the delay the loop realized: ticks from a sample to the tick that applied it
    ticks = np.arange(result.t.shape[0])
    measured = int(np.median(ticks[1:-1] - result.applied_seq[1:-1]))
    assert measured == 1
    # the same loop offline: the Python observer the C was written from, that delay
    py = controller_for_export("dlqr", P, rate=200.0, estimator="observer", delay=measured)
    offline = simulate_loop(
        P,
        x0,
        py,
        measurement=CameraMeasurement(P, CAMERA),
        duration=10.0,
        sampling=Sampling(dt=1e-3, rate=200.0, delay=measured),
        convergence=Convergence(tol=0.0),  # run to the end, as the server did
        save_every=5,
    ).trajectory(0)
    diff = np.abs(result.states[:, 0] - offline["alpha"]).max()
    assert diff < 1e-3, f"{diff:.3g} rad from the offline loop ({c.late} late, {c.lost} lost)"
    # applied voltages are the answers of the sample before, through the rule (4.5)
    assert np.count_nonzero(result.applied_seq[1:-1] == ticks[1:-1] - 1) == c.on_time
    assert np.all(result.applied_seq[1:] <= ticks[1:] - 1)
    assert np.all(result.u == limit_voltage(result.u_command, P.u0))
    # the integration between ticks is the stepping core's, bit for bit
    np.testing.assert_array_equal(replay(result, sampling), result.states)
    assert "answered 2000 samples" in out


class BadClient(threading.Thread):
    """Answers sensor packets with u = 0.01 seq, and misbehaves at chosen samples."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect(("127.0.0.1", port))
        self.sock.settimeout(10.0)
        self.other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.other.connect(("127.0.0.1", port))
        self.packets: list[bytes] = []

    def run(self) -> None:
        send = self.sock.send
        send(wire.pack_voltage(0, 0.0, hello=True))
        while True:
            data = self.sock.recv(4096)
            self.packets.append(data)
            flags, seq, _, _ = wire.unpack_sensor(data)
            if flags & wire.FLAG_END:
                return
            good = wire.pack_voltage(seq, 0.01 * seq)
            if seq == 5:  # three malformed, one oversized, then the answer
                send(b"junk")
                send(b"EQX1" + good[4:])
                send(wire.pack_voltage(seq, math.nan))
                send(good + bytes(100))
            elif seq == 10:
                send(wire.pack_voltage(seq + 2, 1.0))  # answers a sample not yet sent
            elif seq == 15:
                send(good)
                send(good)  # repeated: out of order
                good = wire.pack_voltage(3, 3.0)  # older than the last: out of order
            elif seq == 20:
                continue  # lost
            elif seq == 25:
                continue  # answered late, below
            elif seq == 26:
                continue  # lost
            elif seq == 27:
                send(wire.pack_voltage(25, 0.25))  # after its tick 26: late
            elif seq == 30:
                self.other.send(wire.pack_voltage(seq, 5.0))  # another sender: foreign
            elif seq == 35:
                send(wire.pack_voltage(0, 0.0, hello=True))  # a second hello: ignored
            send(good)


def test_bad_packets_are_counted_dropped_and_the_voltage_held():
    sock = bound_socket()
    client = BadClient(sock.getsockname()[1])
    client.start()
    try:
        result = serve(
            sock,
            P,
            np.zeros(6),
            measurement=CameraMeasurement(P, CAMERA),
            sampling=Sampling(dt=1e-3, rate=50.0, delay=1),
            duration=1.0,
            wait=10.0,
        )
    finally:
        client.join(timeout=10)
        sock.close()
    c = result.counts
    assert (c.malformed, c.oversized, c.future, c.foreign, c.hello) == (3, 1, 1, 1, 1)
    assert c.out_of_order == 2
    assert c.late >= 1 and c.lost >= 2  # more only if this machine stalled
    assert c.on_time + c.late + c.lost == c.expected == 49
    seq = result.applied_seq
    # tick s + 1 applies the answer to sample s; 20, 25 and 26 came not in time: held
    assert seq[21] == 19 and seq[26] == 24 and seq[27] == 24
    assert result.u[21] == result.u[20] and result.u[27] == result.u[26] == result.u[25]
    assert result.u[26] == pytest.approx(0.24)
    assert result.outcome.name == "TIMEOUT" and result.t[-1] == 1.0
    assert len(client.packets) == 51 and wire.unpack_sensor(client.packets[-1])[0] == 2


def _free_port() -> int:
    with bound_socket() as s:
        return s.getsockname()[1]


def _hello(s: socket.socket, port: int) -> bytes:
    """Connect ``s`` to the server on ``port``, say hello until it is up, and return its
    first sensor packet (the socket then waits up to 10 s a packet)."""
    s.connect(("127.0.0.1", port))
    s.settimeout(0.2)
    for _ in range(100):  # until the server is up
        try:
            s.send(wire.pack_voltage(0, 0.0, hello=True))
            data = s.recv(4096)
            break
        except TimeoutError:
            continue
        except OSError:  # refused: nobody listens yet
            time.sleep(0.2)
    s.settimeout(10.0)
    return data


def test_command_with_image_points_writes_a_log_identification_reads(tmp_path, capsys):
    port = _free_port()
    got: list[bytes] = []

    def client() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            data = _hello(s, port)
            while True:
                got.append(data)
                flags, seq, _, _ = wire.unpack_sensor(data)
                if flags & wire.FLAG_END:
                    return
                s.send(wire.pack_voltage(seq, 0.0))
                data = s.recv(4096)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    out = tmp_path / "hil"
    code = main(
        [
            "hil",
            "--listen",
            f"127.0.0.1:{port}",
            "--rate",
            "100",
            "--duration",
            "0.6",
            "--sensors",
            "images",
            "--alpha0",
            "0.01",
            "--out",
            str(out),
        ]
    )
    th.join(timeout=10)
    printed, err = capsys.readouterr()
    assert code == 0, err
    assert "outcome: timeout at t = 0.600 s" in printed
    assert f"wrote {out / 'log.csv'}" in printed
    log = load_log(out / "log.csv")
    assert log.sensors == "images" and len(log) == 61 and log.rate == 100.0
    assert {"z1", "z2", "h", "k"} <= set(log.meta)
    # the packets carry the images (6.2) of the true pose, noise-free here
    im = image_points(P, CAMERA, log["true_alpha"], log["true_beta"])
    np.testing.assert_allclose(log["x1"], im[:, 0, 0], atol=1e-15)
    np.testing.assert_allclose(log["z2"], im[:, 1, 1], atol=1e-15)
    assert all(len(d) == 64 for d in got)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] == "timeout" and summary["counts"]["sent"] == 61


def _constant_voltage_client(port: int, volts: float) -> threading.Thread:
    """A controller that answers every sample with ``volts`` until the end flag."""

    def client() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            data = _hello(s, port)
            while True:
                flags, seq, _, _ = wire.unpack_sensor(data)
                if flags & wire.FLAG_END:
                    return
                s.send(wire.pack_voltage(seq, volts))
                data = s.recv(4096)

    th = threading.Thread(target=client, daemon=True)
    th.start()
    return th


def test_a_robot_that_falls_exits_1_and_still_writes_its_files(tmp_path, capsys):
    # issue 22 item 20: `hil` exited 0 when the robot fell
    port = _free_port()
    th = _constant_voltage_client(port, 12.0)  # full voltage one way: over it goes
    out = tmp_path / "hil"
    argv = ["hil", "--listen", f"127.0.0.1:{port}", "--rate", "100", "--duration", "5"]
    code = main([*argv, "--alpha0", "0.01", "--out", str(out)])
    th.join(timeout=10)
    _, err = capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] not in ("converged", "timeout"), summary["outcome"]
    assert code == 1, err
    assert f"the robot did not stay up: {summary['outcome']} (exit code 1)" in err
    assert (out / "log.csv").exists()


def test_help_says_the_delay_default_it_uses(capsys):
    with pytest.raises(SystemExit):
        main(["hil", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default 0)" not in text.split("--delay DELAY", 2)[-1].split("--quantization")[0]
    assert ">= 1 (a voltage computed from sample j reaches the drive at tick j + 1" in text
    assert "(default 1)" in text and "1: it fell" in text


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--listen", "nohost:9000"], "`--listen`"),
        (["--listen", "127.0.0.1:99999"], "`--listen`"),
        (["--delay", "0"], "`--delay`"),
        (["--rate", "0"], "`--rate`"),
        (["--sensors", "radar"], "`--sensors`"),
        (["--wait", "0"], "`--wait`"),
        (["--noise", "-1"], "`--noise`"),
        (["--alpha0", "2"], "`--alpha0`"),
        (["--wait", "0.3"], "no controller sent a hello"),
        (["--suite", "bogus"], "`--suite` must be one of ideal, camera"),
        (["--suite", "file"], "`--suite` file needs a robot file"),
        (["--suite", "camera+gyro"], "`--suite` must be a camera suite without a gyro"),
        (["--suite", "noisy-state"], "`--suite` must be a camera suite without a gyro"),
        (["--suite", "camera", "--rate", "200"], "`--rate` must be 100 for --suite camera"),
        (["--suite", "camera", "--noise", "1e-3"], "left out with --suite"),
        (["--suite", "camera", "--sensors", "images"], "angles with --suite"),
    ],
)
def test_mistakes_are_one_line(tmp_path, capsys, argv, fragment):
    listen = ["--listen", f"127.0.0.1:{_free_port()}"] if "--listen" not in argv else []
    code = main(["hil", *listen, *argv, "--out", str(tmp_path / "h")])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and fragment in err, err
    assert not (tmp_path / "h").exists()


def test_a_busy_port_is_one_line(tmp_path, capsys):
    with bound_socket() as s:
        code = main(
            ["hil", "--listen", f"127.0.0.1:{s.getsockname()[1]}", "--out", str(tmp_path / "h")]
        )
    _, err = capsys.readouterr()
    assert code == 2 and "cannot bind" in err and err.count("\n") == 1


@pytest.mark.skipif(CC is None, reason="no system C compiler (cc)")
def test_robust_estimator_in_c_balances_the_camera_suite_robot(tmp_path, capsys):
    """``hil --suite camera`` sends the suite's measurements (100 Hz, one frame, its
    noise and misalignment, the encoder's counts) and the C controller of ``export-c
    --controller robust-output --sensors camera`` (the robust filter) balances the robot
    over loopback: 5 s, the packets' alpha off the true one by the camera's noise, the
    run within 1e-3 rad of the same loop offline with the same noise."""
    from equilibrist.scenarios import loop_controller
    from equilibrist.sensors import SUITES, measurement

    c_dir = tmp_path / "c"
    argv = ["export-c", "--controller", "robust-output", "--sensors", "camera"]
    assert main([*argv, "--out", str(c_dir)]) == 0
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
    build = [CC, *flags, "hil_client.c", "eq_controller.c", "-o", "hil_client", "-lm"]
    subprocess.run(build, cwd=c_dir, check=True, capture_output=True)
    capsys.readouterr()
    port = _free_port()
    client = subprocess.Popen(
        [str(c_dir / "hil_client"), "127.0.0.1", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out = tmp_path / "hil"
    try:
        code = main(
            [
                "hil",
                "--listen",
                f"127.0.0.1:{port}",
                "--suite",
                "camera",
                "--duration",
                "5",
                "--alpha0",
                "0.005",
                "--until-end",
                "--seed",
                "4",
                "--out",
                str(out),
            ]
        )
        cout, cerr = client.communicate(timeout=20)
    finally:
        client.kill()
    printed, err = capsys.readouterr()
    assert code == 0 and client.returncode == 0, err + cerr
    assert "outcome: " in printed and "answered 500 samples" in cout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["outcome"] in ("timeout", "converged"), summary["outcome"]  # no failure
    assert summary["options"]["rate"] == 100.0 and summary["counts"]["sent"] == 501
    log = load_log(out / "log.csv")
    err_alpha = log["alpha"] - log["true_alpha"]
    # the camera's noise (2.8e-4 rad) plus its misalignment bias, not exact angles
    assert 1e-4 < np.std(err_alpha) < 1e-3
    suite = SUITES["camera"]
    sampling = Sampling(dt=1e-3, rate=100.0, delay=1)
    py = loop_controller("robust-output", P, suite, sampling)
    offline = simulate_loop(
        P,
        [0.005, 0.0, 0.0, 0.0, 0.0, 0.0],
        py,
        measurement=measurement(P, suite, rate=100.0, seed=4),
        duration=5.0,
        sampling=sampling,
        convergence=Convergence(tol=0.0),
        save_every=10,
    ).trajectory(0)
    c = summary["counts"]
    diff = np.abs(log["true_alpha"] - offline["alpha"]).max()
    assert diff < 1e-3, f"{diff:.3g} rad from the offline loop ({c['late']} late, {c['lost']} lost)"
    assert np.abs(log["true_alpha"][-100:]).max() < 5e-3  # balanced at the end
