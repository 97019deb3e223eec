"""The drawing is the kinematics (1.1): every artist sits where ``points`` says."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.model.kinematics import points
from equilibrist.viz import (
    RobotArtist,
    VizError,
    draw_robot,
    flywheel_display_radius,
    robot_geometry,
    view_windows,
)

from .test_viz_trajectories import artifact_dir

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

P = RobotParams()


def _states(rng, n=8):
    x = np.zeros((n, 6))
    x[:, 0] = rng.uniform(-1.2, 1.2, n)  # alpha
    x[:, 1] = rng.uniform(-3.0, 3.0, n)  # beta
    x[:, 2] = rng.uniform(-20.0, 20.0, n)  # phi
    x[:, 3:] = rng.normal(size=(n, 3))
    return x


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _ax():
    return Figure(figsize=(4, 4)).add_subplot()


def test_flywheel_radius_is_the_uniform_disc():
    r = flywheel_display_radius(P)
    assert 0.5 * P.m * r**2 == pytest.approx(P.J_m, rel=1e-14)
    assert r == pytest.approx(0.1414, abs=1e-4)


def test_geometry_contains_the_kinematics_points(rng):
    x = _states(rng)
    g = robot_geometry(P, x)
    kin = points(P, x[:, 0], x[:, 1])
    for name, value in kin.items():
        np.testing.assert_array_equal(g[name], value)


def test_geometry_board_cylinder_and_flywheel(rng):
    x = _states(rng, 32)
    h = 0.4
    g = robot_geometry(P, x, board_half_length=h)
    alpha, beta, phi = x[:, 0], x[:, 1], x[:, 2]
    along = np.stack([np.cos(alpha), np.sin(alpha)], -1)
    np.testing.assert_allclose(0.5 * (g["D"] + g["E"]), g["O_prime"], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g["E"] - g["D"], axis=-1), 2 * h, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", g["E"] - g["D"], g["B"] - g["O_prime"]), 0.0, atol=1e-12
    )  # rod perpendicular to the board
    # the board is tangent to the cylinder at P_board, R beta behind O' along DE
    normal = np.stack([-np.sin(alpha), np.cos(alpha)], -1)
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", g["P_board"] - g["G"], normal), P.R, atol=1e-12
    )
    np.testing.assert_allclose(
        np.einsum("ij,ij->i", g["P_board"] - g["O_prime"], along), -P.R * beta, atol=1e-12
    )
    mark = g["cylinder_mark"] - g["G"]
    np.testing.assert_allclose(np.linalg.norm(mark, axis=-1), P.R, atol=1e-12)
    np.testing.assert_allclose(
        _wrap(np.arctan2(mark[:, 1], mark[:, 0]) - np.pi / 2 - (alpha - beta)), 0.0, atol=1e-12
    )
    spoke = g["spoke"] - g["B"]
    r = flywheel_display_radius(P)
    np.testing.assert_allclose(np.linalg.norm(spoke, axis=-1), r, atol=1e-12)
    np.testing.assert_allclose(
        _wrap(np.arctan2(spoke[:, 1], spoke[:, 0]) - np.pi / 2 - (alpha + phi)), 0.0, atol=1e-12
    )
    np.testing.assert_allclose(g["psi"], alpha - beta, atol=0)
    np.testing.assert_allclose(g["flywheel_angle"], alpha + phi, atol=0)


def test_rolling_mark_follows_the_floor_contact():
    """No slip on the floor: the cylinder rolls psi, G moves -R psi (sect. 1)."""
    psi = np.linspace(0.0, 2 * np.pi, 9)
    x = np.zeros((psi.size, 6))
    x[:, 1] = -psi  # alpha = 0, beta = -psi
    g = robot_geometry(P, x)
    np.testing.assert_allclose(g["G"][:, 0], -P.R * psi, atol=1e-15)
    # after a full turn the mark points up again, a quarter turn CCW points it left
    np.testing.assert_allclose(g["cylinder_mark"][-1] - g["G"][-1], [0.0, P.R], atol=1e-15)
    np.testing.assert_allclose(g["cylinder_mark"][2] - g["G"][2], [-P.R, 0.0], atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_artists_sit_on_the_kinematics_points(seed):
    rng = np.random.default_rng(seed)
    state = _states(rng, 1)[0]
    ax = _ax()
    robot = draw_robot(ax, P, state, board_half_length=0.5)
    kin = {k: v for k, v in points(P, state[0], state[1]).items()}
    alpha, beta, phi = state[:3]

    np.testing.assert_allclose(robot.rod.get_xydata(), [kin["O_prime"], kin["B"]], atol=1e-12)
    board = robot.board.get_xydata()
    np.testing.assert_allclose(board.mean(axis=0), kin["O_prime"], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(board[1] - board[0]), 1.0, atol=1e-12)
    d = board[1] - board[0]
    assert math.atan2(d[1], d[0]) == pytest.approx(alpha, abs=1e-12)
    np.testing.assert_allclose(robot.cylinder.center, kin["G"], atol=1e-12)
    assert robot.cylinder.radius == P.R
    mark = robot.cylinder_mark.get_xydata()
    np.testing.assert_allclose(mark[0], kin["G"], atol=1e-12)
    m = mark[1] - mark[0]
    assert _wrap(math.atan2(m[1], m[0]) - np.pi / 2 - (alpha - beta)) == pytest.approx(
        0.0, abs=1e-12
    )
    np.testing.assert_allclose(robot.flywheel.center, kin["B"], atol=1e-12)
    spoke = robot.spoke.get_xydata()
    np.testing.assert_allclose(spoke[0], kin["B"], atol=1e-12)
    s = spoke[1] - spoke[0]
    assert _wrap(math.atan2(s[1], s[0]) - np.pi / 2 - (alpha + phi)) == pytest.approx(
        0.0, abs=1e-12
    )
    assert np.hypot(*s) == pytest.approx(robot.flywheel.radius, abs=1e-12)
    np.testing.assert_allclose(robot.c_marker.get_xydata()[0], kin["C"], atol=1e-12)
    np.testing.assert_allclose(robot.b_marker.get_xydata()[0], kin["B"], atol=1e-12)
    np.testing.assert_allclose(robot.labels["C"].xy, kin["C"], atol=1e-12)
    np.testing.assert_allclose(robot.labels["B"].xy, kin["B"], atol=1e-12)
    assert robot.labels["C"].get_text() == "C" and robot.labels["B"].get_text() == "B"
    np.testing.assert_array_equal(robot.floor.get_ydata(), [0.0, 0.0])
    assert ax.get_aspect() == 1.0  # equal aspect: lengths to scale


def test_update_moves_the_same_artists(rng):
    ax = _ax()
    robot = RobotArtist(ax, P, flywheel_radius=0.1)
    before = list(robot.artists)
    s1, s2 = _states(rng, 2)
    changed = robot.update(s1)
    assert set(map(id, changed)) <= set(map(id, before))
    robot.update(s2)
    assert [id(a) for a in robot.artists] == [id(a) for a in before]
    kin = points(P, s2[0], s2[1])
    np.testing.assert_allclose(robot.rod.get_xydata(), [kin["O_prime"], kin["B"]], atol=1e-12)
    assert robot.flywheel.radius == 0.1
    with pytest.raises(VizError, match="shape"):
        robot.update(np.zeros(5))


def test_window_holds_the_whole_robot(rng):
    x = _states(rng, 16) * [0.2, 0.5, 1, 1, 1, 1]
    g = robot_geometry(P, x)
    win = view_windows(P, g, follow=False, aspect=1.5)
    assert np.all(win == win[0])
    w = win[0]
    r = flywheel_display_radius(P)
    for name in ("D", "E", "C", "O_prime"):
        assert np.all((g[name][:, 0] >= w[0]) & (g[name][:, 0] <= w[1]))
        assert np.all((g[name][:, 1] >= w[2]) & (g[name][:, 1] <= w[3]))
    assert np.all(g["B"][:, 1] + r <= w[3]) and w[2] < 0.0
    assert (w[1] - w[0]) / (w[3] - w[2]) == pytest.approx(1.5)


def test_window_follows_a_diverged_run():
    """A fall carries the board far off the cylinder; the camera then follows C."""
    from .test_viz_trajectories import slow_run

    _, x, _ = slow_run(0.01, 6.0, 61)  # outside the slow design's basin: it falls
    g = robot_geometry(P, x)
    win = view_windows(P, g)  # auto
    np.testing.assert_allclose(0.5 * (win[:, 0] + win[:, 1]), g["C"][:, 0], atol=1e-12)
    assert np.all(win[:, 1] - win[:, 0] < 2.0)
    np.testing.assert_array_equal(
        view_windows(P, g, follow=False)[0], view_windows(P, g, follow=False)[-1]
    )
    upright = view_windows(P, robot_geometry(P, np.zeros((2, 6))))
    assert np.all(upright == upright[0])  # a robot that stays put gets a fixed camera


def test_invalid_options_name_the_argument():
    with pytest.raises(VizError, match="`board_half_length`"):
        robot_geometry(P, np.zeros(6), board_half_length=0.0)
    with pytest.raises(VizError, match="`flywheel_radius`"):
        robot_geometry(P, np.zeros(6), flywheel_radius=-1.0)
    with pytest.raises(VizError, match="`states`"):
        robot_geometry(P, np.zeros(5))
    assert issubclass(VizError, ValueError)


def test_importing_viz_does_not_import_matplotlib_or_imageio():
    code = (
        "import sys, equilibrist.viz, equilibrist.model; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'imageio')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def test_drawing_png_artifact(tmp_path):
    """Save a picture for a person to look at (upright and tilted robot)."""
    fig = Figure(figsize=(9, 4.5), dpi=100, layout="constrained")
    states = ([0, 0, 0, 0, 0, 0], [0.25, 0.6, 1.0, 0, 0, 0], [-0.3, -1.0, -2.0, 0, 0, 0])
    for i, s in enumerate(states):
        ax = fig.add_subplot(1, 3, i + 1)
        draw_robot(ax, P, s)
        ax.set_title(f"alpha={s[0]:g}, beta={s[1]:g}, phi={s[2]:g}", fontsize=9)
    out = artifact_dir(tmp_path) / "viz_drawing.png"
    fig.savefig(out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
