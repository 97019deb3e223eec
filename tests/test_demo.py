"""``equilibrist demo``: the main job tells the story with numbers, and writes it.

One demo run (no animations) is shared by the module; its findings are checked
against the README's measured figures, against each other (slice against bisection)
and against the physics (no controller beats the null-controllable limit).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import tomli_w

from equilibrist import RobotParams
from equilibrist import manoeuvre as mv
from equilibrist.cli import main
from equilibrist.demo import DEMO_STAGES, run_demo
from equilibrist.progress import Stages
from equilibrist.sim.results import Outcome

from .conftest import one_line_error, run_cli

P = RobotParams()
#: the stages the fixture's demo went through (issue 22 item 17: progress through the run)
STAGES = Stages(False, "demo", DEMO_STAGES)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    return run_demo(out_dir=out, animations=False, progress=STAGES)


def test_the_demo_reports_every_stage_in_order(demo):
    assert STAGES.seen == list(DEMO_STAGES)
    assert set(STAGES.seconds) == set(DEMO_STAGES)


def test_the_demo_command_shows_its_progress(tmp_path, monkeypatch):
    import equilibrist.demo as mod

    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs)
        raise KeyboardInterrupt  # stop here: only the call is checked

    monkeypatch.setattr(mod, "run_demo", fake)
    assert main(["demo", "--out", str(tmp_path / "a")]) == 130
    assert seen["progress"] is True
    assert main(["demo", "--no-progress", "--out", str(tmp_path / "b")]) == 130
    assert seen["progress"] is False


def _data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="equilibrist-data">(.*?)</script>', html)
    assert m
    return json.loads(m.group(1))


def test_writes_everything_and_leads_with_the_findings(demo):
    assert demo.outcomes == {"paper-slow": "converged", "paper-fast": "converged"}
    names = ["report.html", "regions.png", "transfer.png", "slow.png", "fast.png"]
    assert list(demo.files) == names
    for path in demo.files.values():
        assert path.stat().st_size > 1000
    html = demo.files["report.html"].read_text()
    assert "k2_slow" in html and "erratum" in html
    assert "http://" not in html and "https://" not in html
    # the findings come first, before the player and the section 7 table
    assert (
        html.index('id="findings"') < html.index('id="animation"') < html.index('id="reproduction"')
    )
    titles = [t for t, _ in demo.findings]
    assert titles[0] == "The paper's region (5.18) is 6.3 times too large"
    assert titles[1] == "Our designs recover 11.6 times further than the paper's"
    assert len(titles) == 7 and html.count('<li id="finding-') == 7
    assert 'id="robustness"' in html and "success against the uniform tolerance p" in html
    # every "show in the player" names a scene that is there
    data = _data(html)
    for name in re.findall(r'class="show-scene" data-scene="([^"]*)"', html):
        assert name.replace("&gt;", ">") in data["scenes"]


def test_the_claim_against_the_limit_and_the_measured_basins(demo):
    r = demo.region
    # (5.18) as printed and the exact null-controllable limit (docs/regions.md)
    assert r.limits["paper"] == pytest.approx((0.2046, 2.697), rel=2e-4)
    assert r.limits["null_controllable"] == pytest.approx((0.03244, 0.4286), rel=2e-4)
    # the bisection of README's table: paper-slow [0.002788, 0.00279], paper-fast
    # [0.0012237, 0.0012247] (to the bisection's 1e-3)
    assert r.largest["paper-slow"][0] == pytest.approx(0.002788, rel=2e-3)
    assert r.largest["paper-fast"][0] == pytest.approx(0.001224, rel=2e-3)
    na, nb = r.limits["null_controllable"]
    for name in ("dlqr", "saturation-aware"):
        a, b = r.largest[name]
        # no controller beats the limit (physics), and ours reach 99.5 % of it
        assert 0.995 * na <= a <= na and 0.995 * nb <= b <= nb
    assert r.ours_best == "saturation-aware"  # tie with dlqr, settles faster
    # the slices agree with the bisection along the alpha axis (beta0 = 0 row)
    for name, s in r.slices.items():
        j = int(np.argmin(np.abs(s.y_values)))
        assert s.y_values[j] == 0.0
        row = np.asarray(s.outcome)[:, j] == int(Outcome.CONVERGED)
        a = np.abs(s.x_values)
        lim = r.largest[name][0]
        assert row[a < 0.97 * lim].all() and not row[a > 1.03 * lim].any(), name


def test_the_duel_the_transfer_and_the_move(demo):
    d = demo.duel
    assert d.start[0] == 0.02 and d.paper.name == "paper-slow"
    assert d.paper.outcome == "floor" and d.ours.outcome == "converged"
    assert d.paper.t_event == pytest.approx(1.35, abs=0.01)
    t = demo.transfer
    assert (t.alpha0, t.omega, t.rate, t.delay) == (0.02, 6.5, 200.0, 1)
    # the target is 5 %; measured 0.6 % (the feedback's correction of the
    # sampled, delayed loop), and (1.11) is right to O(alpha0^2)
    assert t.error < 0.01 and t.peak_u_motion < 0.85 * P.u0
    assert t.increment_1_11 == pytest.approx(t.increment_nonlinear, rel=3e-4)
    assert t.run.outcome == "converged"
    m = demo.move
    assert m.outcome == "converged" and m.held == pytest.approx(m.target, rel=0.01)
    # the farthest move: 5 % more does not fit 12 V, and the limits quoted are right
    more = mv.move_reference(P, to=1.05 * m.target, hold=m.hold, pulse=m.pulse)
    assert not mv.feasibility(P, more).ok
    assert m.recoverable == pytest.approx(2 * P.R * 0.4285982, rel=1e-6) and m.board == 1.0


def test_robots_within_tolerance(demo):
    rb = demo.robust
    assert rb.tolerance == 0.2 and rb.push_alpha0 == 0.0009 and rb.far_alpha0 == 0.02
    assert rb.push["monte_carlo"]["n"] == 300
    # from a push inside every nominal basin every drawn robot is recoverable in
    # principle; the paper's designs lose nearly all of them (paper-slow's flywheel
    # damping c2 - c1 k5 = -5.2e-4 N m s turns negative for +0.1 % on c2), the robust
    # gains none (seeded draw: 300/300, exact 95 % interval [0.988, 1])
    for name in ("paper-slow", "paper-fast", "saturation-aware", "robust"):
        assert rb.row("push", name)["recoverable_share"] == 1.0
    assert rb.row("push", "paper-slow")["success_recoverable"] <= 0.02
    assert rb.row("push", "paper-fast")["success_recoverable"] <= 0.06
    assert rb.row("push", "robust")["ci_recoverable"][0] >= 0.98
    # from the duel's start the robust gains do better than saturation-aware, and the
    # report says they fall short of 99 %
    far = rb.row("far", "robust")["success_recoverable"]
    assert rb.row("far", "saturation-aware")["success_recoverable"] < far < 0.99
    assert rb.row("far", "paper-slow") is None
    # the self-tuning law learns each robot while it recovers: every recoverable robot
    # from both starts (docs/robustness.md: 3909 of 3909 at 0.02 rad), and the title
    # names it
    for which in ("push", "far"):
        row = rb.row(which, "self-tuning")
        assert row["success_recoverable"] == 1.0 and row["ci_recoverable"][0] >= 0.98
    title = next(t for t, _ in demo.findings if t.startswith("Within"))
    assert title.startswith("Within +-20%: self-tuning recovers 100% from a small push, 100%")


def test_scenes_side_by_side_and_exaggerated(demo):
    data = _data(demo.files["report.html"].read_text())
    duel = data["scenes"][data["order"][0]]
    assert [p["title"] for p in duel["panels"]] == ["paper-slow", "saturation-aware"]
    paper, ours = duel["panels"]
    assert paper["t_end"] == pytest.approx(1.34, abs=0.01) and "board on the floor" in paper["note"]
    assert duel["t"][-1] == pytest.approx(ours["t_end"], abs=1e-9)
    # held at its last state after its end
    assert paper["alpha"][-1] == paper["alpha"][-20]
    assert duel["exaggeration"] == 1.0  # a fall is drawn as it is
    small = data["scenes"]["paper-slow from alpha0 = 0.002 rad"]
    assert small["exaggeration"] >= 10  # 2 mrad drawn visibly


def test_demo_cli_bad_exaggeration_writes_nothing(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path / "o"), "--exaggerate", "0.5"])
    _, err = capsys.readouterr()
    assert code == 2 and "--exaggerate" in err and "0.5" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_demo_cli_with_animations(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path / "o"), "--exaggerate", "5"])
    out, _ = capsys.readouterr()
    assert code == 0
    names = ["report.html", "regions.png", "transfer.png", "slow.png", "fast.png"]
    names += ["compare.mp4", "transfer.mp4", "slow.mp4", "fast.gif"]
    for name in names:
        assert str(tmp_path / "o" / name) in out
        assert (tmp_path / "o" / name).stat().st_size > 1000
    assert "1. The paper's region (5.18) is 6.3 times too large" in out
    import imageio.v3 as iio

    frame = iio.imread(tmp_path / "o" / "compare.mp4", index=0)
    assert frame.shape == (420, 1120, 3)  # two 560 x 420 panels side by side
    data = _data((tmp_path / "o" / "report.html").read_text())
    assert {s["exaggeration"] for s in data["scenes"].values()} == {5.0}


def test_demo_cli_bad_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["demo", "--out", str(blocker / "sub"), "--no-animation"])
    _, err = capsys.readouterr()
    assert code == 2 and "`--out`" in err and "is not a writable folder" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_demo_of_another_robot_is_not_labelled_section_7(tmp_path, capsys):
    import dataclasses

    from equilibrist.params import save_params

    short = dataclasses.replace(RobotParams(), l=0.2, a=0.1)  # fails criterion (4.6)
    save_params(short, tmp_path / "short.toml")
    out = tmp_path / "o"
    code = main(
        ["demo", "--params", str(tmp_path / "short.toml"), "--out", str(out), "--no-animation"]
    )
    printed = capsys.readouterr().out
    assert code == 0 and "section 7: printed values" not in printed
    html = (out / "report.html").read_text()
    assert "Section 7 robot." not in html and 'class="status-erratum"' not in html
    assert "criterion (4.6) fails for this robot" in html
    assert "The region (5.18) for this robot" in html and "The paper&#x27;s region" not in html
    # the missing design is named with the reason, in the region finding
    assert "paper-fast: criterion (4.6) fails: z&#x27;_c = 0.16 m must exceed" in html
    assert "fast.png" not in [p.name for p in out.iterdir()]


def test_the_headline_says_which_way_the_claim_is_wrong():
    from equilibrist.demo import _claim_title

    assert _claim_title(True, 0.2046, 0.03244) == "The paper's region (5.18) is 6.3 times too large"
    assert _claim_title(False, 0.01, 0.05) == (
        "The region (5.18) for this robot is 5.0 times smaller than what can be recovered"
    )
    assert "about the limit" in _claim_title(False, 0.051, 0.05)


def test_the_readme_quotes_the_demo_transfer_and_move(demo):
    # issue 22 item 22: one source for each quoted number - the manoeuvre table of the
    # README is the demo's run (dlqr at 200 Hz, one sample of delay: `--delay 1`)
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    tr, move = demo.transfer, demo.move
    assert (tr.alpha0, tr.omega, tr.delay) == (0.02, 6.5, 1)
    row = next(ln for ln in readme.splitlines() if ln.startswith("| transfer alpha0 = 0.02"))
    assert "`--delay 1`" in row
    assert f"beta increment {tr.increment_closed_loop:.4f} rad" in row
    assert f"peak \\|u\\| {tr.peak_u_motion:.3g} V" in row
    assert f"(1.11) {tr.increment_1_11:.5f}, nonlinear {tr.increment_nonlinear:.5f}" in row
    assert f"({tr.error:.1%})".replace("%", " %") in row
    row = next(ln for ln in readme.splitlines() if ln.startswith("| move O' to"))
    assert f"move O' to {move.target * 1e3:.3g} mm, hold {move.hold:g} s" in row
    assert f"held at {move.held * 1e3:.4g} mm" in row


def test_the_figures_label_every_axis_and_keep_legends_off_the_lines(demo):
    # issue 22 item 23: regions.png labelled only the left y axis, and its legend covered
    # the (5.18) lines; transfer.png showed neither the reference nor the phases
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from equilibrist.viz.plots import trajectory_figure
    from equilibrist.viz.region_plot import basins_figure

    fig = basins_figure(demo.region)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    for ax in fig.axes:
        assert ax.get_ylabel() == "beta0, rad" and ax.get_xlabel() == "alpha0, rad"
        legend = ax.get_legend()
        assert legend is not None
        box, frame = legend.get_window_extent(renderer), ax.get_window_extent(renderer)
        assert box.y1 <= frame.y0  # below the panel, not over its lines
    tr, ref = demo.transfer.run, demo.transfer.reference
    fig = trajectory_figure(
        P, tr.t, tr.states, tr.u, reference=(ref.t, ref.state, ref.u), phases=ref.phases
    )
    top = fig.axes[0]
    assert "reference" in [line.get_label() for line in top.get_lines()]
    assert "feed-forward" in [line.get_label() for line in fig.axes[3].get_lines()]
    texts = [t.get_text() for t in top.texts]
    assert "transfer" in texts and "then the feedback alone" in texts
    assert len(top.patches) == len(ref.phases)


# ---------------------------------------------------------------------- refusals
def test_a_refused_robot_leaves_no_demo_folder(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps({**P.to_dict(), "M": 1e100}))
    out = tmp_path / "demo"
    one_line_error(
        *run_cli(capsys, "demo", "--params", str(path), "--out", str(out)), "`M` must be in"
    )
    assert not out.exists()
