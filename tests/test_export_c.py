"""The exported C controller: compiled with the system compiler, called through ctypes,
held against the Python controller it was generated from over 10,000 closed-loop steps.

The plant (the compiled stepping core through :class:`Stepper`) is driven by the C
controller's voltage; the Python controller sees the same noisy measurements.  Both are
stable discrete systems fed the same inputs, so their voltages differ only by rounding:
1e-12 V in double precision (measured: 0 to 7e-14 V), 1e-4 V in single precision.  In
float the measurements themselves are rounded (6e-8 relative); the backward difference
multiplies that by 1/T, so the error is about 2 eps |k3| |alpha| / T = 5e-5 V for dlqr
(k3 = -422 V s/rad) at 200 Hz from alpha = 0.005 rad (measured: 7.3e-5 V fd, 6.5e-5 V
observer, 3.9e-6 V full state).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.analysis.camera import CameraSetup
from equilibrist.cli import main
from equilibrist.export.c import c_sources, controller_for_export, tables_of
from equilibrist.sim.core import limit_voltage
from equilibrist.sim.measurement import CameraMeasurement
from equilibrist.sim.stepper import Stepper

CC = shutil.which("cc")
needs_cc = pytest.mark.skipif(CC is None, reason="no system C compiler (cc)")
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2"]
RATE = 200.0
STEPS = 10_000
CONTROLLER = "dlqr"


def compile_library(folder: Path, *, single: bool) -> Path:
    """eq_controller.c as a shared library; main.c and hil_client.c compiled too
    (they must build warning-free with the same flags)."""
    define = ["-DEQ_SINGLE"] if single else []
    lib = folder / ("libeq_single.so" if single else "libeq.so")
    cmd = [CC, *FLAGS, *define, "-shared", "-fPIC", "eq_controller.c", "-o", lib.name, "-lm"]
    subprocess.run(cmd, cwd=folder, check=True, capture_output=True, text=True)
    for prog in ("main.c", "hil_client.c"):
        if (folder / prog).exists():
            exe = f"{prog[:-2]}{'_single' if single else ''}"
            cmd = [CC, *FLAGS, *define, prog, "eq_controller.c", "-o", exe, "-lm"]
            subprocess.run(cmd, cwd=folder, check=True, capture_output=True, text=True)
    return lib


class CController:
    """The compiled controller through ctypes; its struct mirrors eq_controller.h."""

    def __init__(self, lib_path: Path, *, single: bool, delay: int, n_y: int) -> None:
        real = ctypes.c_float if single else ctypes.c_double

        class State(ctypes.Structure):
            _fields_ = [
                ("started", ctypes.c_int),
                ("prev", real * 2),
                ("xbar", real * 5),
                ("xhat", real * 5),
                ("queue", real * (delay + 1)),
                ("queued", ctypes.c_int),
                ("head", ctypes.c_int),
                ("command", real),
            ]

        self.lib = ctypes.CDLL(str(lib_path))
        self.lib.eq_step.restype = real
        self.lib.eq_limit.restype = real
        self.lib.eq_limit.argtypes = [real]
        self.lib.eq_controller_size.restype = ctypes.c_size_t
        assert self.lib.eq_controller_size() == ctypes.sizeof(State)
        self.state = State()
        self.y = (real * n_y)()
        self.lib.eq_reset(ctypes.byref(self.state))

    def step(self, y: np.ndarray) -> tuple[float, float]:
        self.y[:] = [float(v) for v in y]
        u = self.lib.eq_step(ctypes.byref(self.state), self.y)
        return float(u), float(self.state.command)


def _export(tmp_path: Path, estimator: str, *, quantization: float, delay: int = 0):
    params = RobotParams()
    controller = controller_for_export(
        CONTROLLER,
        params,
        rate=RATE,
        estimator=estimator,
        delay=delay,
        quantization=quantization if estimator in ("observer", "robust") else 0.0,
    )
    q = None if estimator in ("observer", "robust") else quantization
    files = c_sources(tables_of(controller, params=params, rate=RATE, quantization=q), label="t")
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    return params, controller


def closed_loop(tmp_path, estimator, *, single, quantization, delay=0, seed=1):
    """Voltages (C, Python) and commands (C, Python) of the C-driven closed loop."""
    params, py = _export(tmp_path, estimator, quantization=quantization, delay=delay)
    n_y = 5 if estimator == "state" else 3
    lib = CController(compile_library(tmp_path, single=single), single=single, delay=delay, n_y=n_y)
    camera = CameraMeasurement(
        params,
        CameraSetup(z1=0.25, z2=0.75, h=2.0),
        noise_std=1e-4,
        encoder_noise_std=0.01,
        seed=seed,
    )
    rng = np.random.default_rng(seed)
    stepper = Stepper(params, period=1.0 / RATE, substeps=5)
    py.reset(1, rng=rng)
    camera.reset(1)
    x = np.array([[0.005, 0.0, 0.0, 0.0, 0.0, 0.0]])
    pending = [0.0] * delay  # the drive's delay: voltages not yet applied
    out = np.empty((STEPS, 4))
    for j in range(STEPS):
        t = j / RATE
        if estimator == "state":  # noisy full reduced state
            y = x[:, [0, 1, 3, 4, 5]] + rng.normal(0.0, [1e-4, 1e-3, 1e-2, 1e-2, 2e-2])
        else:
            y = camera(t, x)
        v_py = float(py(t, y)[0])
        u_c, v_c = lib.step(y[0])
        out[j] = u_c, float(limit_voltage(v_py, params.u0, quantization)), v_c, v_py
        pending.append(u_c)
        r = stepper.advance(x, pending.pop(0))
        assert r.outcome[0] == 0, f"the closed loop failed at t = {t:.3f} s"
        x = r.states
    assert np.abs(x[0, :2]).max() < 0.05  # balanced, not drifting away
    return out


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize(
    ("estimator", "delay", "quantization"),
    [
        ("state", 0, 0.01),
        ("fd", 0, 0.01),
        ("observer", 1, 0.01),
        ("observer", 0, 0.0),
        ("robust", 1, 0.01),
    ],
)
def test_double_precision_equals_python(tmp_path, estimator, delay, quantization):
    out = closed_loop(tmp_path, estimator, single=False, quantization=quantization, delay=delay)
    assert np.abs(out[:, 0] - out[:, 1]).max() <= 1e-12  # the voltage sent, after (4.5)
    assert np.abs(out[:, 2] - out[:, 3]).max() <= 1e-12  # the command before it
    assert np.abs(out[:, 3]).max() > 0.05  # the law did work


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize(("estimator", "delay"), [("state", 0), ("fd", 0), ("observer", 1)])
def test_single_precision_within_1e_4(tmp_path, estimator, delay):
    # without quantization: a float command within 1e-6 V of a step boundary may round to
    # the neighbouring step (docs/export.md); the rule itself is checked below
    out = closed_loop(tmp_path, estimator, single=True, quantization=0.0, delay=delay)
    assert np.abs(out[:, 0] - out[:, 1]).max() <= 1e-4
    assert np.abs(out[:, 2] - out[:, 3]).max() <= 1e-4


@needs_cc
@pytest.mark.parametrize("single", [False, True])
def test_voltage_rule_is_the_cores(tmp_path, single):
    _export(tmp_path, "fd", quantization=0.05)
    lib = CController(compile_library(tmp_path, single=single), single=single, delay=0, n_y=3)
    rng = np.random.default_rng(0)
    # ties (k + 1/2) q, values beyond +-u0, the limits themselves, and random values
    v = np.concatenate(
        [
            (np.arange(-241, 241) + 0.5) * 0.05,
            [-20.0, -12.0, -11.975, 11.975, 12.0, 20.0, 0.0, -0.0],
            rng.uniform(-13, 13, 2000),
        ]
    )
    if single:
        v = v.astype(np.float32).astype(float)  # what a float caller can pass
    c = np.array([lib.lib.eq_limit(x) for x in v])
    if single:
        # float rounding of v / q may send a value within float precision of a tie to
        # either neighbour; the rule's defining properties hold regardless
        clipped = np.clip(v, -12.0, 12.0)
        steps = c / 0.05
        assert np.abs(steps - np.round(steps)).max() <= 1e-4  # a multiple of the float step
        assert np.abs(c - clipped).max() <= 0.025 + 1e-5  # the nearest one
        far = np.abs(clipped / 0.05 - np.floor(clipped / 0.05) - 0.5) > 1e-4  # off ties
        np.testing.assert_allclose(c[far], limit_voltage(v, 12.0, 0.05)[far], rtol=0, atol=1e-5)
    else:
        np.testing.assert_array_equal(c, limit_voltage(v, 12.0, 0.05))
    assert np.abs(c).max() <= 12.0


@needs_cc
def test_example_main_reads_stdin(tmp_path):
    _, py = _export(tmp_path, "observer", quantization=0.0)
    compile_library(tmp_path, single=False)
    y = np.array([[0.01, 0.0, 0.0], [0.0099, 1e-4, -0.2], [0.0097, 3e-4, -0.5]])
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in y) + "\n"
    res = subprocess.run(
        [str(tmp_path / "main")], input=text, capture_output=True, text=True, check=True
    )
    got = np.array([[float(s) for s in line.split()] for line in res.stdout.splitlines()])
    py.reset(1, rng=np.random.default_rng(0))
    want = np.array([float(py(0.0, row[None])[0]) for row in y])
    np.testing.assert_allclose(got[:, 1], want, rtol=0, atol=1e-12)


def test_mpc_is_refused_in_one_line(tmp_path, capsys):
    code = main(["export-c", "--controller", "mpc", "--rate", "200", "--out", str(tmp_path / "c")])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1
    assert "'mpc' cannot be exported to C" in err and "dlqr" in err
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--rate", "0"], "--rate"),
        (["--rate", "200", "--estimator", "kalman"], "--estimator"),
        (["--rate", "200", "--estimator", "fd", "--delay", "1"], "--delay"),
        (["--rate", "200", "--quantization", "20"], "--quantization"),
        (["--rate", "200", "--controller", "nope"], "--controller"),
        ([], "`--rate` must be given (or a camera suite's --sensors): not given"),
        (["--sensors", "bogus"], "`--sensors` must be one of ideal, camera"),
        (["--sensors", "file"], "`--sensors` file needs a robot file"),
        (["--sensors", "camera", "--rate", "200"], "`--rate` must be 100 for --sensors camera"),
        (["--sensors", "camera", "--delay", "2"], "`--delay` must be 1 for --sensors camera"),
        (["--sensors", "camera", "--measurement-std", "1,1,1"], "left out with --sensors"),
        (["--sensors", "noisy-state", "--rate", "200", "--estimator", "fd"], "state for"),
        (["--sensors", "camera", "--estimator", "state"], "fd or observer or robust for"),
    ],
)
def test_bad_options_are_one_line(tmp_path, capsys, argv, fragment):
    code = main(["export-c", *argv, "--out", str(tmp_path / "c")])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and fragment in err, err
    assert not (tmp_path / "c").exists()


@needs_cc
def test_command_writes_sources_that_compile(tmp_path, capsys):
    out = tmp_path / "c"
    code = main(["export-c", "--controller", "dlqr", "--rate", "250", "--out", str(out)])
    printed, _ = capsys.readouterr()
    assert code == 0
    names = ["eq_controller.h", "eq_controller.c", "main.c", "hil_client.c"]
    assert [line.split()[-1] for line in printed.splitlines() if line.startswith("wrote")] == [
        str(out / n) for n in names
    ]
    assert b"#define EQ_RATE_HZ 250.0" in (out / "eq_controller.h").read_bytes()
    for single in (False, True):
        compile_library(out, single=single)


def test_the_default_delay_says_what_hil_needs(tmp_path, capsys):
    # issue 22 item 20: export-c's default --delay 0 does not fit `hil` (>= 1) silently
    assert (
        main(["export-c", "--controller", "dlqr", "--rate", "200", "--out", str(tmp_path / "a")])
        == 0
    )
    _, err = capsys.readouterr()
    assert "`equilibrist hil` applies it one sample later" in err and "--delay 1" in err
    argv = ["export-c", "--controller", "dlqr", "--rate", "200", "--delay", "1"]
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert "hil" not in capsys.readouterr().err


def test_robust_estimator_exports_the_robust_filter():
    """``robust`` writes the observer with the filter of make_controller's default, and
    ``robust-output`` its own gains with it."""
    from equilibrist.design.output_feedback import CAMERA_DESIGN
    from equilibrist.registry import make_controller

    params = RobotParams()
    c = controller_for_export("robust", params, rate=100.0, estimator="robust", delay=1)
    ref = make_controller(
        "robust", params, rate=100.0, delay=1, outputs=("alpha", "beta", "phi_dot")
    )
    assert np.array_equal(tables_of(c, params=params).M, ref.M)
    ro = controller_for_export(
        "robust-output",
        params,
        rate=100.0,
        estimator="robust",
        delay=1,
        measurement_std=CAMERA_DESIGN.measurement_std,
    )
    assert np.array_equal(ro.gains, np.asarray(CAMERA_DESIGN.gains))


@needs_cc
@pytest.mark.parametrize(
    ("suite_name", "controller"), [("camera", "robust-output"), ("camera+gyro", "robust")]
)
def test_sensor_suite_export_equals_the_loop_controller(tmp_path, capsys, suite_name, controller):
    """``export-c --sensors NAME``: the suite's rate, latency, outputs (the gyro's alpha'
    too) and noise; the C voltage equals, to 1e-12 V over 2000 samples on the suite's
    noisy measurement, that of the controller ``simulate --sensors NAME`` runs
    (:func:`equilibrist.scenarios.loop_controller`, built by the registry, not the
    exporter)."""
    from equilibrist.scenarios import loop_controller
    from equilibrist.sensors import SUITES, measurement
    from equilibrist.sim.options import Sampling

    params, suite = RobotParams(), SUITES[suite_name]
    out = tmp_path / "c"
    argv = ["export-c", "--controller", controller, "--sensors", suite_name, "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    header = (out / "eq_controller.h").read_bytes()
    assert b"#define EQ_RATE_HZ 100.0" in header
    assert (out / "hil_client.c").exists() == (suite.outputs == ("alpha", "beta", "phi_dot"))
    py = loop_controller(controller, params, suite, Sampling(rate=100.0, delay=1))
    n_y = len(suite.outputs)
    lib = CController(compile_library(out, single=False), single=False, delay=1, n_y=n_y)
    m = measurement(params, suite, rate=100.0, seed=3)
    stepper = Stepper(params, period=0.01, substeps=10)
    py.reset(1, rng=np.random.default_rng(0))
    m.reset(1)
    x = np.array([[0.005, 0.0, 0.0, 0.0, 0.0, 0.0]])
    pending = [0.0]
    worst = 0.0
    for j in range(2000):
        y = m(j / 100.0, x)
        v_py = float(limit_voltage(float(py(j / 100.0, y)[0]), params.u0))
        u_c, _ = lib.step(y[0])
        worst = max(worst, abs(u_c - v_py))
        pending.append(u_c)
        r = stepper.advance(x, pending.pop(0))
        assert r.outcome[0] == 0, f"the loop failed at t = {j / 100:.2f} s"
        x = r.states
    assert worst <= 1e-12, worst
    assert np.abs(x[0, :2]).max() < 0.05  # balanced
