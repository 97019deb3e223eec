"""Scenes: recordings side by side on one clock, and angles drawn larger, labelled.

The recordings come from :mod:`tests.test_viz_trajectories` (scipy on (1.6) + (4.1)):
slow_run(0.003) balances, slow_run(0.01, 3 s) falls.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.model.kinematics import points
from equilibrist.viz import VizError
from equilibrist.viz.animate import Panel, _FrameRenderer, render_comparison, render_frames
from equilibrist.viz.geometry import (
    EXAGGERATED_TILT,
    choose_exaggeration,
    exaggerate,
    robot_geometry,
    view_windows,
)
from equilibrist.viz.report import Finding, Scene, report_html, scene_data

from .test_viz_trajectories import slow_run

pytest.importorskip("matplotlib")

P = RobotParams()


def test_exaggerate_scales_the_angles_only():
    _, x, _ = slow_run()
    y = exaggerate(x, 10)
    np.testing.assert_array_equal(y[:, [0, 1, 3, 4]], 10 * x[:, [0, 1, 3, 4]])
    np.testing.assert_array_equal(y[:, [2, 5]], x[:, [2, 5]])
    assert exaggerate(x, 1) is not x and np.array_equal(exaggerate(x, 1), x)
    for bad in (0.5, 0.0, -2.0, float("nan"), float("inf")):
        with pytest.raises(VizError, match="`exaggerate` must be a finite number >= 1"):
            exaggerate(x, bad)


def test_choose_exaggeration_keeps_the_picture_physical():
    _, small, _ = slow_run(0.003)
    f = choose_exaggeration(P, small)
    peak = np.abs(small[:, 0]).max()
    # the largest step within the target tilt, and the next one would exceed it
    assert f * peak <= EXAGGERATED_TILT
    steps = (1, 2, 5, 10, 20, 50, 100, 200, 500)
    nxt = steps[steps.index(f) + 1]
    g = robot_geometry(P, exaggerate(small, nxt))
    too_far = nxt * peak > EXAGGERATED_TILT or min(g["D"][:, 1].min(), g["E"][:, 1].min()) <= 0
    assert too_far or np.linalg.norm(g["P_board"] - g["O_prime"], axis=-1).max() > 0.4
    _, fall, _ = slow_run(0.01, 3.0, 301)
    assert choose_exaggeration(P, fall) == 1.0  # a fall is drawn as it is


def test_scene_data_holds_an_ended_panel_and_draws_the_exaggerated_robot():
    t, x, u = slow_run()
    tf, xf, uf = slow_run(0.01, 3.0, 301)
    scene = Scene(
        (Panel("balances", t, x, u), Panel("falls", tf, xf, uf, note="fell at 3 s")),
        exaggeration=5.0,
        caption="two",
    )
    d = scene_data(P, scene, name="pair", fps=30)
    assert (d["n"], d["t"][-1], d["exaggeration"], d["caption"]) == (181, 6.0, 5.0, "two")
    a, b = d["panels"]
    assert (a["t_end"], b["t_end"], b["note"]) == (6.0, 3.0, "fell at 3 s")
    tq = np.asarray(d["t"])
    # the stored angles are the true ones; the drawn points are of the exaggerated states
    np.testing.assert_allclose(a["alpha"], np.interp(tq, t, x[:, 0]), atol=1e-9)
    xa = np.interp(tq, t, x[:, 0])
    xb = np.interp(tq, t, x[:, 1])
    drawn = points(P, 5 * xa, 5 * xb)["O_prime"]
    np.testing.assert_allclose(np.reshape(a["points"]["O_prime"], (-1, 2)), drawn, atol=1e-6)
    # the fallen panel keeps its last state after t = 3 s
    late = tq > 3.0
    assert np.all(np.asarray(b["alpha"])[late] == b["alpha"][-1])
    assert b["alpha"][-1] == pytest.approx(xf[-1, 0], abs=1e-9)
    # each panel's camera window has the aspect of half the canvas
    w = np.reshape(a["windows"], (-1, 4))[0]
    assert (w[1] - w[0]) / (w[3] - w[2]) == pytest.approx(480 / 480, rel=1e-6)


def test_panels_must_start_together_and_findings_must_name_scenes():
    t, x, u = slow_run()
    with pytest.raises(VizError, match="start at the same time"):
        scene_data(P, Scene((Panel("a", t, x, u), Panel("b", t + 1.0, x, u))))
    with pytest.raises(VizError, match="names scene 'nope'"):
        report_html(P, trajectories={"a": (t, x, u)}, findings=[Finding("x", "y", scene="nope")])
    with pytest.raises(VizError, match="both a trajectory and a scene"):
        report_html(P, trajectories={"a": (t, x, u)}, scenes={"a": Scene((Panel("a", t, x, u),))})


def test_findings_are_shown_first_with_their_scene_buttons():
    t, x, u = slow_run()
    html = report_html(
        P,
        trajectories={"run": (t, x, u)},
        findings=[Finding("It balances", "From 3 mrad: <back at rest>.", scene="run")],
    )
    assert html.index('id="findings"') < html.index('id="animation"')
    assert "From 3 mrad: &lt;back at rest&gt;." in html
    assert '<button type="button" class="show-scene" data-scene="run">' in html
    m = re.search(r'id="equilibrist-data">(.*?)</script>', html)
    assert json.loads(m.group(1))["order"] == ["run"]


def test_comparison_frames_are_the_panels_side_by_side():
    t, x, u = slow_run()
    tf, xf, uf = slow_run(0.01, 3.0, 301)
    panels = [Panel("balances", t, x, u), Panel("falls", tf, xf, uf, note="fell")]
    frames = list(render_comparison(P, panels, fps=2, size=(320, 240)))
    assert len(frames) == 13 and frames[0].shape == (240, 640, 3)  # 0, 0.5, ..., 6 s
    # the left half of a frame is the single-panel animation of the first recording
    alone = list(render_frames(P, t, x, u, fps=2, size=(320, 240), title="balances"))
    np.testing.assert_array_equal(frames[4][:, :320], alone[4])
    # after its end (3 s) the right panel shows its note and then keeps its picture:
    # below the clock line (the top 30 rows) nothing changes from 4 s to 6 s
    below = slice(30, None)
    assert not np.array_equal(frames[6][below, 320:], frames[7][below, 320:])  # 3.0 / 3.5 s
    np.testing.assert_array_equal(frames[8][below, 320:], frames[12][below, 320:])
    assert not np.array_equal(frames[8][below, :320], frames[12][below, :320])  # still moving


def test_blitting_draws_the_same_picture_as_a_full_draw():
    t, x, u = slow_run()
    r = _FrameRenderer(
        P,
        size=(320, 240),
        dpi=None,
        board_half_length=0.5,
        flywheel_radius=None,
        title="x",
        speed=1.0,
        exaggeration=10.0,
    )
    geom = robot_geometry(P, exaggerate(x, 10.0))
    win = view_windows(P, geom, aspect=r.aspect)
    for i in (0, 150, 400):
        fast = r.frame(float(t[i]), exaggerate(x, 10.0)[i], float(u[i]), win[i], "note")
        for a in r.fig.findobj():  # then the same frame drawn in full
            if hasattr(a, "set_animated"):
                a.set_animated(False)
        r.canvas.draw()
        full = np.asarray(r.canvas.buffer_rgba())[..., :3]
        np.testing.assert_array_equal(fast, full)
        r._window = None  # the next frame rebuilds its background
