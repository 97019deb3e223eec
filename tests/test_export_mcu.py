"""export-c --target mcu: the bare-metal skeleton compiles for a Cortex-M4F warning-free in
single precision; its cut-off logic, run on the host, trips and latches; its operation
count is the instrumented build's; the compiled C and the Python HIL client close loops.

The Cortex-M4 build needs Debian's ``gcc-arm-none-eabi`` (CI installs it and checks that
the test ran: it leaves ``mcu_size.txt`` in $EQUILIBRIST_ARTIFACTS); elsewhere the test
is skipped with that reason.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from equilibrist import ParameterError, RobotParams
from equilibrist.analysis.camera import CameraSetup
from equilibrist.cli import main
from equilibrist.export.c import c_sources, controller_for_export, tables_of
from equilibrist.export.compiled import CompiledController
from equilibrist.export.mcu import McuOptions, mcu_sources, step_operations
from equilibrist.sim.measurement import CAMERA_OUTPUTS, CameraMeasurement
from equilibrist.sim.options import Convergence, Sampling

P = RobotParams()
ARM = shutil.which("arm-none-eabi-gcc")
ARM_SIZE = shutil.which("arm-none-eabi-size")
CC = shutil.which("cc") or shutil.which("gcc")
CXX = shutil.which("c++") or shutil.which("g++")
ARM_FLAGS = [
    "-mcpu=cortex-m4",
    "-mthumb",
    "-mfloat-abi=hard",
    "-mfpu=fpv4-sp-d16",
    "-std=c99",
    "-Wall",
    "-Wextra",
    "-Werror",
    "-Wdouble-promotion",
    "-O2",
    "-DEQ_SINGLE",
]
needs_cc = pytest.mark.skipif(CC is None, reason="no system C compiler (cc)")
#: (estimator, delay, quantization) of the exported variants.
VARIANTS = [("observer", 1, 0.0), ("observer", 0, 0.05), ("fd", 0, 0.0), ("state", 0, 0.0)]


def export(folder: Path, estimator="observer", delay=1, quantization=0.0, **mcu):
    ctrl = controller_for_export(
        "lqr",
        P,
        rate=200.0,
        estimator=estimator,
        delay=delay,
        quantization=quantization if estimator == "observer" else 0.0,
    )
    q = None if estimator == "observer" else quantization
    tables = tables_of(ctrl, params=P, rate=200.0, quantization=q)
    files = c_sources(tables, label="test") | mcu_sources(tables, McuOptions(**mcu))
    for name, data in files.items():
        (folder / name).write_bytes(data)
    return tables, ctrl


@pytest.mark.skipif(
    ARM is None or ARM_SIZE is None,
    reason="no arm-none-eabi-gcc (apt-get install gcc-arm-none-eabi; CI installs it)",
)
def test_skeleton_compiles_for_cortex_m4_in_single_precision(tmp_path):
    rows = []
    for estimator, delay, q in VARIANTS:
        d = tmp_path / f"{estimator}{delay}{q}"
        d.mkdir()
        tables, _ = export(d, estimator, delay, q)
        cmd = [ARM, *ARM_FLAGS, "-c", "eq_controller.c", "eq_mcu.c"]
        done = subprocess.run(cmd, cwd=d, capture_output=True, text=True)
        assert done.returncode == 0 and not done.stderr, done.stderr
        size = subprocess.run(
            [ARM_SIZE, "eq_controller.o", "eq_mcu.o"], cwd=d, capture_output=True, text=True
        ).stdout
        text = [int(line.split()[0]) for line in size.splitlines()[1:]]
        assert sum(text) < 4096, size  # flash: code and tables
        dis = subprocess.run(
            [ARM.replace("gcc", "objdump"), "-d", "eq_controller.o", "eq_mcu.o"],
            cwd=d,
            capture_output=True,
            text=True,
        ).stdout
        assert "__aeabi_d" not in dis  # no software double arithmetic: single precision
        assert "vmul.f32" in dis  # on the FPU
        ops = step_operations(tables)
        assert ops["arithmetic"] < 2000
        rows.append(f"{estimator} delay={delay} q={q}: text {text} bytes; {ops}")
    out = os.environ.get("EQUILIBRIST_ARTIFACTS")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "mcu_size.txt").write_text("\n".join(rows) + "\n")


HARNESS = r"""
#include <stdio.h>
#include <string.h>
#include "eq_mcu.h"
static eq_real Y[EQ_N_Y];
static uint32_t FRAME, CYC, CYC_STEP;
static int HAVE, ENABLED, KICKS;
static eq_real SUPPLY = 12, DUTY;
int eq_board_measure(eq_real y[EQ_N_Y], uint32_t *frame)
{
    if (!HAVE) return 0;
    memcpy(y, Y, sizeof Y);
    *frame = FRAME;
    return 1;
}
eq_real eq_board_supply(void) { return SUPPLY; }
void eq_board_pwm(eq_real d) { DUTY = d; }
void eq_board_enable(int on) { ENABLED = on; }
void eq_board_kick(void) { KICKS += 1; }
uint32_t eq_board_cycles(void) { uint32_t c = CYC; CYC += CYC_STEP; return c; }
int main(void)
{
    char cmd[16];
    double a, b, p, s;
    unsigned f, step;
    eq_mcu_start();
    while (scanf("%15s", cmd) == 1) {
        int got = 0;
        if (!strcmp(cmd, "tick")) got = scanf("%lf %lf %lf %u %lf %u", &a, &b, &p, &f, &s, &step);
        if (got == 6) {
            Y[EQ_Y_ALPHA] = (eq_real)a; Y[EQ_Y_BETA] = (eq_real)b; Y[EQ_Y_PHI_DOT] = (eq_real)p;
            FRAME = f; HAVE = 1; SUPPLY = (eq_real)s; CYC_STEP = step;
            eq_mcu_tick(&eq_mcu_default);
        } else if (!strcmp(cmd, "none")) {
            HAVE = 0;
            eq_mcu_tick(&eq_mcu_default);
        } else if (!strcmp(cmd, "busy")) {
            eq_mcu_default.busy = 1u;
            eq_mcu_tick(&eq_mcu_default);
        } else if (!strcmp(cmd, "init")) {
            eq_mcu_init(&eq_mcu_default);
        }
        printf("%u %d %.17g %.17g %d\n", (unsigned)eq_mcu_default.trip, ENABLED, (double)DUTY,
               (double)eq_mcu_default.u, KICKS);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    if CC is None:
        pytest.skip("no system C compiler (cc)")
    d = tmp_path_factory.mktemp("mcu_host")
    _, ctrl = export(d, "observer", 1, 0.0, stale_ticks=2, budget=0.5)
    (d / "harness.c").write_text(HARNESS)
    flags = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-DEQ_HOST"]
    cmd = [CC, *flags, "harness.c", "eq_mcu.c", "eq_controller.c", "-o", "harness", "-lm"]
    subprocess.run(cmd, cwd=d, check=True, capture_output=True, text=True)

    def run(lines: list[str]) -> list[tuple[int, int, float, float, int]]:
        out = subprocess.run(
            [str(d / "harness")], input="\n".join(lines) + "\n", capture_output=True, text=True
        ).stdout
        rows = [r.split() for r in out.splitlines()]
        return [(int(r[0]), int(r[1]), float(r[2]), float(r[3]), int(r[4])) for r in rows]

    return run, ctrl


def _ticks(n, alpha=0.002, frame0=1, supply=12.0, cycles=1000):
    return [f"tick {alpha} 0.0 0.0 {frame0 + j} {supply} {cycles}" for j in range(n)]


@needs_cc
def test_host_build_runs_the_controller_and_the_duty(harness):
    run, ctrl = harness
    rows = run(_ticks(20))
    ctrl.reset(1, rng=np.random.default_rng(0))
    for trip, enabled, duty, u, _ in rows:
        u_py = float(ctrl(0.0, np.array([[0.002, 0.0, 0.0]]))[0])
        assert trip == 0 and enabled == 1
        assert u == pytest.approx(u_py, rel=1e-12, abs=1e-12)
        assert duty == pytest.approx(np.clip(u / 12.0, -1, 1), rel=1e-12)
    assert rows[-1][4] == 20  # the hardware watchdog kicked every good tick


@needs_cc
@pytest.mark.parametrize(
    ("fault", "trip"),
    [
        (["tick 0.2 0.0 0.0 9 12.0 1000"], 1),  # tilt beyond 0.15 rad
        (["tick nan 0.0 0.0 9 12.0 1000"], 2),  # non-finite measurement
        (["none"], 2),  # no measurement
        (["tick 0.002 0.0 0.0 8 12.0 1000"] * 3, 4),  # frame 8 again, three times: stale
        (["tick 0.002 0.0 0.0 9 12.0 500000"], 8),  # work over half the 840000-cycle tick
        (["busy"], 8),  # re-entered: the previous tick still runs
        (["tick 0.002 0.0 0.0 9 9.0 1000"], 16),  # supply below u0 = 12 V
    ],
)
def test_cut_off_trips_and_latches(harness, fault, trip):
    run, _ = harness
    rows = run(_ticks(8) + fault + _ticks(5, frame0=100) + ["init"] + _ticks(2, frame0=200))
    n = 8 + len(fault)
    assert all(r[0] == 0 for r in rows[:8])
    assert rows[n - 1][0] == trip and rows[n - 1][1] == 0 and rows[n - 1][2] == 0.0
    for r in rows[n : n + 5]:  # latched: good frames do not restart the motor
        assert r[0] == trip and r[1] == 0 and r[2] == 0.0
    assert rows[-1][0] == 0 and rows[-1][1] == 1  # eq_mcu_init clears it


@needs_cc
def test_stale_frames_hold_then_trip(harness):
    run, _ = harness
    rows = run(_ticks(5) + ["tick 0.002 0.0 0.0 5 12.0 1000"] * 3)
    assert [r[0] for r in rows[5:]] == [0, 0, 4]  # 2 repeats held, the third trips
    assert rows[5][2] == rows[4][2]  # the duty is held while the frame repeats


COUNTER = r"""
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stddef.h>
#include <stdint.h>
#include <math.h>
static long n_add, n_mul, n_div, n_floor, n_cmp, n_neg;
struct Counted {
    double v;
    Counted() : v(0) {}
    Counted(double x) : v(x) {}
};
static Counted operator+(Counted a, Counted b) { ++n_add; return Counted(a.v + b.v); }
static Counted operator-(Counted a, Counted b) { ++n_add; return Counted(a.v - b.v); }
static Counted operator*(Counted a, Counted b) { ++n_mul; return Counted(a.v * b.v); }
static Counted operator/(Counted a, Counted b) { ++n_div; return Counted(a.v / b.v); }
static Counted operator-(Counted a) { ++n_neg; return Counted(-a.v); }
static Counted &operator+=(Counted &a, Counted b) { ++n_add; a.v += b.v; return a; }
static bool operator<(Counted a, Counted b) { ++n_cmp; return a.v < b.v; }
static bool operator>(Counted a, Counted b) { ++n_cmp; return a.v > b.v; }
static bool operator>=(Counted a, Counted b) { ++n_cmp; return a.v >= b.v; }
static bool operator==(Counted a, Counted b) { ++n_cmp; return a.v == b.v; }
static Counted floor(Counted a) { ++n_floor; return Counted(std::floor(a.v)); }
#define double Counted
#include "eq_controller.c"
#include "eq_mcu.c"
#undef double
static Counted Y[EQ_N_Y];
static uint32_t FRAME;
int eq_board_measure(eq_real y[EQ_N_Y], uint32_t *frame)
{
    for (int i = 0; i < EQ_N_Y; ++i) y[i] = Y[i];
    *frame = FRAME;
    return 1;
}
eq_real eq_board_supply(void) { return Counted(12.0); }
void eq_board_pwm(eq_real) {}
void eq_board_enable(int) {}
void eq_board_kick(void) {}
uint32_t eq_board_cycles(void) { return 0u; }
int main()
{
    eq_mcu_start();
    for (int j = 0; j < 6; ++j) {
        for (int i = 0; i < EQ_N_Y; ++i) Y[i] = Counted(0.001 * (i + 1) * (j + 1));
        FRAME = (uint32_t)(j + 1);
        n_add = n_mul = n_div = n_floor = n_cmp = n_neg = 0;
        eq_mcu_tick(&eq_mcu_default);
        std::printf("%ld %ld %ld %ld %ld %ld\n", n_add, n_mul, n_div, n_floor, n_cmp, n_neg);
    }
    return eq_mcu_default.trip == 0u ? 0 : 1;
}
"""


@pytest.mark.skipif(CXX is None, reason="no C++ compiler (c++) for the counting build")
@pytest.mark.parametrize(("estimator", "delay", "q"), VARIANTS)
def test_operation_count_is_the_instrumented_builds(tmp_path, estimator, delay, q):
    """Every +, -, *, /, floor and comparison of a tick, counted by a C++ build in which
    eq_real is a counting number type; the longest tick equals step_operations."""
    tables, _ = export(tmp_path, estimator, delay, q)
    (tmp_path / "count.cpp").write_text(COUNTER)
    cmd = [CXX, "-std=c++17", "-O0", "-w", "-DEQ_HOST", "-I.", "count.cpp", "-o", "count"]
    subprocess.run(cmd, cwd=tmp_path, check=True, capture_output=True, text=True)
    done = subprocess.run([str(tmp_path / "count")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    counts = np.array([[int(v) for v in line.split()] for line in done.stdout.splitlines()])
    longest = counts.max(axis=0)
    ops = step_operations(tables)
    expected = [ops[k] for k in ("add", "mul", "div", "floor", "compare")]
    if q > 0:  # the rule's one step inwards (a rounding beyond u0) was not reached here
        expected[0] -= 1
    assert list(longest[:5]) == expected
    assert ops["arithmetic"] < 2000


@needs_cc
def test_compiled_controller_is_the_python_twin_in_the_loop(tmp_path):
    from equilibrist.sim.loop import simulate_loop

    _, ctrl = export(tmp_path, "observer", 1, 0.0)
    cc = CompiledController(tmp_path, outputs=CAMERA_OUTPUTS, rate=200.0, delay=1)
    cam = CameraSetup(z1=0.55, z2=1.0, h=3.0, k=400.0)
    runs = []
    for c in (cc, ctrl):
        m = CameraMeasurement(P, cam, noise_std=0.02, encoder_noise_std=0.01, seed=3)
        b = simulate_loop(
            P,
            np.array([[0.01, 0, 0, 0, 0, 0], [-0.005, 0, 0, 0, 0, 0]]),
            c,
            measurement=m,
            duration=5.0,
            sampling=Sampling(dt=1e-3, rate=200.0, delay=1),
            convergence=Convergence(tol=0.0),
            save_every=5,
        )
        runs.append(b)
    assert list(runs[0].outcome_names) == list(runs[1].outcome_names) == ["timeout"] * 2
    np.testing.assert_allclose(runs[0].records, runs[1].records, rtol=0, atol=1e-9)


def test_mcu_options_are_checked():
    with pytest.raises(ParameterError, match="tilt_limit"):
        McuOptions(tilt_limit=2.0)
    with pytest.raises(ParameterError, match="SysTick has 24 bits"):
        McuOptions(cpu_hz=168e6).tick_cycles(5.0)


def test_cli_target_mcu_writes_the_skeleton(tmp_path, capsys):
    argv = ["export-c", "--controller", "lqr", "--rate", "200", "--delay", "1"]
    assert main([*argv, "--target", "mcu", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "floating-point operations a tick" in out and "840000 cycles" in out
    assert (tmp_path / "eq_mcu.c").exists() and (tmp_path / "eq_mcu.h").exists()
    assert b"#define EQ_TICK_CYCLES 840000u" in (tmp_path / "eq_mcu.h").read_bytes()
    assert main([*argv, "--target", "mcu", "--cpu-hz", "1e9", "--rate", "10", "--out", "x"]) == 2


@needs_cc
def test_python_hil_client_balances_against_the_server(tmp_path):
    """The Python client with the Python twin of the exported controller, 4 s on loopback."""
    from equilibrist.hil.client import run_client
    from equilibrist.hil.server import serve

    ctrl = controller_for_export("lqr", P, rate=200.0, estimator="observer", delay=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    box = {}
    client = threading.Thread(
        target=lambda: box.setdefault("r", run_client(("127.0.0.1", port), ctrl, wait=20.0)),
        daemon=True,
    )
    client.start()
    try:
        result = serve(
            sock,
            P,
            [0.002, 0, 0, 0, 0, 0],
            measurement=CameraMeasurement(P, CameraSetup(z1=0.25, z2=0.75, h=2.0)),
            sampling=Sampling(dt=1e-3, rate=200.0, delay=1),
            duration=4.0,
            until_end=True,
            wait=20.0,
        )
    finally:
        sock.close()
    client.join(timeout=20)
    r = box["r"]
    assert r.ended and r.answered == 800 and r.last_seq == 799
    assert result.outcome.name in ("CONVERGED", "TIMEOUT")
    alpha = np.abs(result.states[:, 0])
    assert alpha.max() < 0.005 and alpha[-1] < 0.001  # up, and settling
    c = result.counts
    assert c.malformed == c.oversized == c.foreign == 0


@needs_cc
def test_hil_client_command_runs_the_compiled_c(tmp_path, capsys):
    from equilibrist.hil.server import serve

    argv = ["export-c", "--controller", "lqr", "--rate", "200", "--delay", "1"]
    assert main([*argv, "--out", str(tmp_path / "c")]) == 0
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    box = {}
    args = ["hil-client", f"127.0.0.1:{port}", "--rate", "200", "--compiled", str(tmp_path / "c")]
    client = threading.Thread(target=lambda: box.setdefault("rc", main(args)), daemon=True)
    client.start()
    try:
        result = serve(
            sock,
            P,
            [0.002, 0, 0, 0, 0, 0],
            measurement=CameraMeasurement(P, CameraSetup(z1=0.25, z2=0.75, h=2.0)),
            sampling=Sampling(dt=1e-3, rate=200.0, delay=1),
            duration=2.0,
            until_end=True,
            wait=20.0,
        )
    finally:
        sock.close()
    client.join(timeout=20)
    assert box["rc"] == 0
    assert "answered 400 samples (last 399); the run ended" in capsys.readouterr().out
    assert np.abs(result.states[:, 0]).max() < 0.005


def test_hil_client_mistakes_are_one_line(capsys):
    assert main(["hil-client", "nowhere", "--rate", "200"]) == 2
    assert "`HOST:PORT` must be HOST:PORT" in capsys.readouterr().err


class SlowFirstCall:
    """A controller whose first call takes a second (a JIT compile, an import)."""

    def __init__(self, inner) -> None:
        self.inner, self.calls = inner, 0
        self.outputs = inner.outputs

    def reset(self, n, *, rng=None):
        self.inner.reset(n, rng=rng)

    def __call__(self, t, y):
        import time

        self.calls += 1
        if self.calls == 1:
            time.sleep(1.0)
        return self.inner(t, y)


def test_python_client_warms_its_controller_up_before_the_hello():
    """Without the warm-up the first answers come a second late and the robot falls."""
    from equilibrist.hil.client import run_client
    from equilibrist.hil.server import serve

    ctrl = SlowFirstCall(controller_for_export("lqr", P, rate=200.0, estimator="observer", delay=1))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    box = {}
    client = threading.Thread(
        target=lambda: box.setdefault("r", run_client(("127.0.0.1", port), ctrl, wait=20.0)),
        daemon=True,
    )
    client.start()
    try:
        result = serve(
            sock,
            P,
            [0.002, 0, 0, 0, 0, 0],
            measurement=CameraMeasurement(P, CameraSetup(z1=0.25, z2=0.75, h=2.0)),
            sampling=Sampling(dt=1e-3, rate=200.0, delay=1),
            duration=2.0,
            until_end=True,
            wait=20.0,
        )
    finally:
        sock.close()
    client.join(timeout=20)
    assert box["r"].ended and ctrl.calls == 401  # the warm-up call and one per sample
    assert result.outcome.name != "FLOOR" and result.counts.lost < 10
