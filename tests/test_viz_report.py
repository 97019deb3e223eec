"""The HTML report: one offline file with the tables, plots and player data."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.model.kinematics import points
from equilibrist.reproduce import reproduce
from equilibrist.viz import VizError, player_data, report_html, trajectory_png, write_report
from equilibrist.viz.geometry import robot_geometry

from .test_viz_trajectories import artifact_dir, slow_run

pytest.importorskip("matplotlib")

P = RobotParams()


def _data(html: str) -> dict:
    m = re.search(
        r'<script type="application/json" id="equilibrist-data">(.*?)</script>', html, re.S
    )
    assert m
    return json.loads(m.group(1))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    t, x, u = slow_run()
    folder = tmp_path_factory.mktemp("report")
    png = folder / "run.png"
    png.write_bytes(trajectory_png(P, t, x, u))
    out = write_report(
        folder / "report.html",
        P,
        repro_rows=reproduce(P),
        trajectories={"slow": (t, x, u), "slow, first second": (t[:101], x[:101], u[:101])},
        plots={"from a file": png, "from bytes": trajectory_png(P, t[:50], x[:50], u[:50])},
        fps=30,
    )
    return out, out.read_text(encoding="utf-8")


def test_one_file_nothing_external(report):
    path, html = report
    assert [p.name for p in path.parent.iterdir()] == ["report.html", "run.png"]
    assert "http" not in html.lower()
    assert 'src="/' not in html and "src='/" not in html
    assert "<link" not in html.lower()
    assert "@import" not in html and "url(" not in html
    srcs = re.findall(r'src="([^"]*)"', html)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    for s in srcs:
        assert base64.b64decode(s.split(",", 1)[1]).startswith(b"\x89PNG")
    assert html.count("<script") == 2  # the data and the player, both inline


def test_tables(report):
    _, html = report
    for row in reproduce(P):
        m = re.search(rf'<tr class="status-(\w+)" data-name="{row.name}">(.*?)</tr>', html)
        assert m, row.name
        assert m.group(1) == row.status
        assert f"{row.computed:.6g}" in m.group(2)
    assert 'class="status-erratum"' in html and 'class="status-match"' in html
    for name, value in P.to_dict().items():
        assert re.search(
            rf'<tr data-name="{name}"><td><code>{name}</code></td>'
            rf'<td class="num">{value:.6g}</td>',
            html,
        )
    assert "distance O&#x27;B from the board to the flywheel centre B" in html
    for name, value in P.coefficients().items():
        assert (
            f'<tr data-name="{name}"><td><code>{name}</code></td><td class="num">'
            f"{value:.6g}</td>" in html
        )
    assert "eq. (1.4)" in html


def test_player_elements(report):
    _, html = report
    for el in (
        'id="play"',
        'id="scrub"',
        'id="speed"',
        'id="canvas"',
        'id="clock"',
        'id="trajectory"',
    ):
        assert el in html
    assert re.findall(r'<option value="([\d.]+)"[^>]*>[\d.]+x</option>', html) == [
        "0.25",
        "0.5",
        "1",
        "2",
    ]
    assert "window.equilibristPlayer" in html


def test_embedded_frames_are_the_kinematics(report):
    _, html = report
    data = _data(html)
    assert data["order"] == ["slow", "slow, first second"]
    tr = data["scenes"]["slow"]
    assert tr["exaggeration"] == 1.0 and len(tr["panels"]) == 1
    t, x, u = slow_run()
    assert tr["n"] == 181 and tr["fps"] == 30  # 6 s at 30 frames per second
    tq = np.asarray(tr["t"])
    np.testing.assert_allclose(tq, np.arange(181) / 30, atol=1e-9)
    alpha = np.interp(tq, t, x[:, 0])
    beta = np.interp(tq, t, x[:, 1])
    kin = points(P, alpha, beta)
    for name in ("O_prime", "B", "C", "G"):
        np.testing.assert_allclose(
            np.reshape(tr["panels"][0]["points"][name], (-1, 2)), kin[name], atol=1e-6
        )
    np.testing.assert_allclose(tr["panels"][0]["u"], np.interp(tq, t, u), atol=1e-6)
    assert data["scenes"]["slow, first second"]["n"] == 31


def test_player_data_caps_frames_and_rejects_nan():
    t, x, u = slow_run()
    d = player_data(P, t, x, u, fps=60, max_frames=100)
    assert d["n"] <= 100 and d["fps"] < 60
    g = robot_geometry(P, x[:1])
    np.testing.assert_allclose(d["points"]["spoke"][:2], g["spoke"][0], atol=1e-6)
    bad = x.copy()
    bad[-1, 0] = np.nan
    with pytest.raises(VizError, match="finite"):
        player_data(P, t, bad, u, name="broken")


def test_minimal_report_and_errors(tmp_path):
    html = report_html(P)
    assert "<script" not in html and 'id="parameters"' in html
    with pytest.raises(VizError, match="`path`"):
        write_report(tmp_path / "r.txt", P)
    with pytest.raises(VizError, match="PNG"):
        report_html(P, plots={"not a png": b"GIF89a"})
    script_end = report_html(P, trajectories={"</script><b>x": slow_run()}).count("</script>")
    assert script_end == 2  # a name cannot close the data element early


def test_report_artifact(tmp_path):
    t, x, u = slow_run(0.003, 10.0, 1001)
    tf, xf, uf = slow_run(0.01, 3.0, 301)
    out = write_report(
        artifact_dir(tmp_path) / "viz_report.html",
        P,
        repro_rows=reproduce(P),
        trajectories={
            "slow design, alpha0 = 0.003 (balances)": (t, x, u),
            "slow design, alpha0 = 0.01 (falls)": (tf, xf, uf),
        },
        plots={"slow design, alpha0 = 0.003": trajectory_png(P, t, x, u)},
        description="Section 7 robot under the saturated slow design (4.5).",
    )
    html = out.read_text(encoding="utf-8")
    assert out.stat().st_size < 2_000_000  # one file a browser opens at once
    data = _data(html)
    # the falling run is kept to its end (3 s at the default 60 frames per second), the
    # balancing one to 10 s, and the fall is visible in the stored tilt
    falls = data["scenes"]["slow design, alpha0 = 0.01 (falls)"]
    holds = data["scenes"]["slow design, alpha0 = 0.003 (balances)"]
    assert (holds["n"], falls["n"]) == (601, 181)
    assert falls["t"][-1] == pytest.approx(3.0) and holds["t"][-1] == pytest.approx(10.0)
    np.testing.assert_allclose(falls["panels"][0]["u"][-1], np.interp(3.0, tf, uf), atol=1e-6)
    # all 16 printed numbers of section 7 are tabled
    assert sum(html.count(f'data-name="{r.name}"') for r in reproduce(P)) == 16


def test_the_player_never_shows_minus_zero_volts():
    # issue 22 item 23: the player showed "-0.00 V" for a voltage that rounds to zero
    import re
    import shutil
    import subprocess

    from equilibrist.viz._player import JS

    node = shutil.which("node")
    if node is None:
        pytest.skip("needs node to run the player's JavaScript (the browser test runs it too)")
    src = re.search(r"function uText\(u, sat\) \{.*?\n  \}", JS, re.S).group(0)
    cases = [-0.001, -0.004, 0.0, -0.0, 0.004, -0.006, 1.234, -12.0]
    script = src + "\nconsole.log(JSON.stringify(" + str(cases) + ".map(u => uText(u, false))));"
    out = subprocess.run([node, "-e", script], capture_output=True, text=True, check=True).stdout
    assert out.strip() == (
        '["0.00 V","0.00 V","0.00 V","0.00 V","0.00 V","-0.01 V","+1.23 V","-12.00 V"]'
    )
