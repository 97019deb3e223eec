"""``equilibrist demo``: the main job writes its report, plots and animations."""

from __future__ import annotations

import pytest

from equilibrist.cli import main
from equilibrist.demo import run_demo


def test_run_demo_writes_everything(tmp_path):
    res = run_demo(out_dir=tmp_path / "out", animations=False)
    assert res.outcomes == {"paper-slow": "converged", "paper-fast": "converged"}
    assert sorted(res.files) == ["fast.png", "report.html", "slow.png"]
    for path in res.files.values():
        assert path.stat().st_size > 1000
    html = res.files["report.html"].read_text()
    assert "k2_slow" in html and "erratum" in html
    assert "http://" not in html and "https://" not in html
    # the robustness section: a row per controller and the success-against-p plot
    assert 'id="robustness"' in html and 'data-name="robust"' in html
    assert "success against the uniform tolerance p" in html


@pytest.mark.slow
def test_demo_cli_with_animations(tmp_path, capsys):
    code = main(["demo", "--out", str(tmp_path / "o")])
    out, _ = capsys.readouterr()
    assert code == 0
    for name in ("report.html", "slow.png", "fast.png", "slow.mp4", "fast.gif"):
        assert str(tmp_path / "o" / name) in out
        assert (tmp_path / "o" / name).stat().st_size > 1000


def test_demo_cli_bad_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = main(["demo", "--out", str(blocker / "sub"), "--no-animation"])
    _, err = capsys.readouterr()
    assert code == 2 and "`--out`" in err and "is not a writable folder" in err
    assert len(err.strip().splitlines()) == 1
