"""The MuJoCo model: its inertia is the paper's kinetic energy (1.3)-(1.4), and its
trajectories roll without measurable slip and follow the engine.

The numbers asserted are the measured ones (docs/export.md) with a margin of about 3;
the differences come from the soft contacts (they shrink with the time step:
tests below) and are far below what a controller test in MuJoCo can notice.
"""

from __future__ import annotations

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.export.mjcf import JOINTS, MjcfOptions, mjcf, mujoco_state, reduced_state, slip
from equilibrist.model.dynamics import kinetic_energy
from equilibrist.model.kinematics import points
from equilibrist.sim import simulate
from equilibrist.sim.options import Sampling
from equilibrist.sim.stepper import Stepper

mujoco = pytest.importorskip("mujoco")

P = RobotParams()
X0 = [0.01, 0.0, 0.0, 0.0, 0.0, 0.0]


def load(options=None, initial=X0):
    model = mujoco.MjModel.from_xml_string(mjcf(P, options=options, initial=initial))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    return model, data


def run(options=None, *, u=0.0, duration=0.8, every=0.01):
    """States and slips every ``every`` s of MuJoCo's run from X0 with voltage ``u``."""
    o = MjcfOptions() if options is None else options
    model, data = load(o)
    data.ctrl[0] = u
    k_every, n = round(every / o.timestep), round(duration / o.timestep)
    states, slips = [], []
    for k in range(n + 1):
        if k % k_every == 0:
            states.append(reduced_state(data.qpos, data.qvel))
            slips.append(list(slip(P, data.qpos).values()))
        if k < n:
            mujoco.mj_step(model, data)
    return np.array(states), np.array(slips)


@pytest.fixture(scope="module")
def engine():
    """The engine's free fall from alpha0 = 0.01 with the drive off, every 0.01 s."""
    b = simulate(P, X0, gains=np.zeros(5), duration=0.8, sampling=Sampling(dt=1e-4), save_every=100)
    assert b.outcome_names == ["timeout"]
    return b.records[0]


def test_joint_order_and_sensors():
    model, data = load()
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
    assert tuple(names) == JOINTS
    x = np.array([0.03, -0.2, 0.4, 0.5, -1.5, 7.0])
    data.qpos[:], data.qvel[:] = mujoco_state(P, x)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(reduced_state(data.qpos, data.qvel), x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(data.sensordata, x[[0, 1, 3, 4, 5]], rtol=0, atol=1e-15)


def test_positions_are_the_kinematics_1_1():
    model, data = load()
    x = np.array([0.2, 0.3, 0.0, 0.0, 0.0, 0.0])
    data.qpos[:], _ = mujoco_state(P, x)
    mujoco.mj_forward(model, data)
    pts = points(P, x[0], x[1])
    xz = lambda body: data.xpos[model.body(body).id][[0, 2]]  # noqa: E731
    np.testing.assert_allclose(xz("board"), pts["O_prime"][:], atol=1e-15)
    np.testing.assert_allclose(xz("flywheel"), pts["B"], atol=1e-15)
    np.testing.assert_allclose(xz("cylinder"), pts["G"], atol=1e-15)
    np.testing.assert_allclose(data.xipos[model.body("board").id][[0, 2]], pts["C"], atol=1e-15)
    gaps = slip(P, data.qpos)  # the rolling configuration touches at both contacts
    assert max(abs(v) for v in gaps.values()) < 1e-15


def test_inertia_is_the_kinetic_energy_1_3():
    """1/2 qvel' M qvel of MuJoCo's mass matrix is T of (1.3), (1.4) on rolling motions:
    masses, centres, J, J0, J_m and the geared rotor J_u (gamma) all in place."""
    model, data = load()
    rng = np.random.default_rng(3)
    Mv = np.zeros(model.nv)
    for x in rng.uniform(-1, 1, (20, 6)) * [0.5, 2.0, 3.0, 2.0, 5.0, 50.0]:
        data.qpos[:], data.qvel[:] = mujoco_state(P, x)
        mujoco.mj_forward(model, data)
        mujoco.mj_mulM(model, data, Mv, data.qvel)
        T_mujoco = 0.5 * data.qvel @ Mv
        assert T_mujoco == pytest.approx(float(kinetic_energy(P, x)), rel=1e-12)


def test_free_fall_rolls_without_slip_and_follows_the_engine(engine):
    states, slips = run()
    assert states[-1, 0] == pytest.approx(0.1124, abs=1e-4)  # it fell 11 times alpha0
    # measured at the default 5e-4 s: 3.0e-7, 6.9e-7 rad, 6e-8 / 1e-7 m, depth 2.5e-7 m
    assert np.abs(states[:, 0] - engine[:, 1]).max() < 1e-6
    assert np.abs(states[:, 1] - engine[:, 2]).max() < 2e-6
    assert np.abs(states[:, 5] - engine[:, 6]).max() < 1e-6
    assert np.abs(slips[:, 0]).max() < 3e-7  # floor
    assert np.abs(slips[:, 1]).max() < 3e-7  # board
    assert slips[:, 2:].max() < 1e-6  # penetration
    # the contact forces the engine needs: friction well within mu = 0.8
    ratio = np.abs(engine[:, [9, 11]] / engine[:, [8, 10]]).max()
    assert 0.03 < ratio < 0.06


def test_the_difference_is_the_soft_contacts(engine):
    fine, _ = run(MjcfOptions(timestep=1e-4))
    coarse, _ = run(MjcfOptions(timestep=1e-3))
    err = [np.abs(s[:, :2] - engine[:, 1:3]).max() for s in (fine, coarse)]
    assert err[0] < 2e-7 and err[1] > 5 * err[0]  # measured 1.7e-7 (1e-4 s), 4.7e-6 (1e-3 s)


def test_cylinder_collision_is_worse_but_close(engine):
    states, slips = run(MjcfOptions(collision="cylinder"))
    # the convex collider's tolerance: measured 2.8e-6 rad, 6.9e-7 m
    assert np.abs(states[:, 1] - engine[:, 2]).max() < 1e-5
    assert np.abs(slips[:, 1]).max() < 2e-6


def test_too_little_friction_slips(engine):
    """With mu_board below the engine's largest |T_b| / N_b (0.048) the board slips by
    millimetres: the slip measure sees slip when there is some."""
    _, slips = run(MjcfOptions(mu_board=0.03))
    assert np.abs(slips[:, 1]).max() > 1e-3  # measured 4.9 mm
    assert np.abs(slips[:, 0]).max() < 3e-7  # the floor still holds


@pytest.mark.parametrize("u", [3.0, -3.0])
def test_drive_torque_and_back_emf(u):
    """Q = c1 u - c2 phi' (4.1): a held voltage drives MuJoCo's flywheel as the engine's."""
    stepper = Stepper(P, period=0.01, substeps=100)
    x = np.array([X0], dtype=float)
    engine = [x[0]]
    for _ in range(50):
        x = stepper.advance(x, u).states
        engine.append(x[0])
    engine = np.array(engine)
    states, slips = run(u=u, duration=0.5)
    assert abs(engine[-1, 5]) > 3.0  # the flywheel spun up
    # measured: 9.5e-7 rad, 1.2e-5 rad, 6e-6 rad/s, slip 4.7e-7 m
    assert np.abs(states[:, 0] - engine[:, 0]).max() < 3e-6
    assert np.abs(states[:, 1] - engine[:, 1]).max() < 4e-5
    assert np.abs(states[:, 5] - engine[:, 5]).max() < 2e-5
    assert np.abs(slips[:, :2]).max() < 1.5e-6


def test_a_controller_in_mujoco_behaves_as_in_the_engine():
    """dlqr at 200 Hz through 12 V saturation: MuJoCo's closed loop is the engine's."""
    from equilibrist.registry import design_gains

    k = design_gains("dlqr", P, rate=200.0)
    model, data = load()
    every = round(0.005 / model.opt.timestep)
    states, slips = [], []
    for step in range(4001):
        if step % every == 0:
            x = reduced_state(data.qpos, data.qvel)
            states.append(x)
            slips.append(list(slip(P, data.qpos).values()))
            data.ctrl[0] = k @ x[[0, 1, 3, 4, 5]]
        mujoco.mj_step(model, data)
    states, slips = np.array(states), np.array(slips)
    b = simulate(
        P, X0, gains=k, duration=2.0, sampling=Sampling(dt=5e-4, rate=200.0), save_every=10
    )
    r = b.records[0]
    assert np.abs(r[:, 7]).max() == P.u0  # it saturated
    assert abs(states[-1, 0]) < 1e-3  # and balanced
    # measured: 1.9e-6 rad, 4.9e-5 rad, 2.8e-3 rad/s, slip 1.7e-6 m
    assert np.abs(states[:, 0] - r[:, 1]).max() < 1e-5
    assert np.abs(states[:, 1] - r[:, 2]).max() < 2e-4
    assert np.abs(states[:, 5] - r[:, 6]).max() < 1e-2
    assert np.abs(slips[:, :2]).max() < 5e-6


def test_drive_is_saturated_at_u0():
    model, _ = load()
    np.testing.assert_array_equal(model.actuator_ctrlrange[0], [-P.u0, P.u0])
    assert model.actuator_gear[0, 0] == P.c1 and model.dof_damping[6] == P.c2


def test_command_writes_a_model_mujoco_loads(tmp_path, capsys):
    out = tmp_path / "m"
    code = main(["export-mjcf", "--alpha0", "0.05", "--timestep", "2e-4", "--out", str(out)])
    printed, _ = capsys.readouterr()
    assert code == 0 and printed.strip() == f"wrote {out / 'equilibrist.xml'}"
    model = mujoco.MjModel.from_xml_path(str(out / "equilibrist.xml"))
    assert model.opt.timestep == 2e-4 and model.key_qpos[0, 5] == 0.05


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--timestep", "0"], "`--timestep`"),
        (["--collision", "box"], "`--collision`"),
        (["--mu-board", "-1"], "`--mu-board`"),
        (["--alpha0", "2"], "`--alpha0`"),
    ],
)
def test_bad_options_are_one_line(tmp_path, capsys, argv, fragment):
    code = main(["export-mjcf", *argv, "--out", str(tmp_path / "m")])
    _, err = capsys.readouterr()
    assert code == 2 and err.count("\n") == 1 and fragment in err, err
    assert not (tmp_path / "m").exists()
