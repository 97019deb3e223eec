"""The numbers README.md and docs/ quote are the code's (issue 22 item 22).

Each quoted figure is recomputed here from the function that makes it and looked up in
the text, so that a change of either fails here instead of leaving a page that
disagrees with the command. The demo's own figures (transfer, move) are checked against
the demo's run in test_demo.py; the refusals a page shows, word for word, in
test_docs_examples.py.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from equilibrist import RobotParams
from equilibrist.region.theory import axis_limits

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = {p.relative_to(ROOT).as_posix(): p.read_text() for p in (ROOT / "docs").rglob("*.md")}
ALL = {"README.md": README, **DOCS}
P = RobotParams()
LIM = axis_limits(P)
(PA, PB), (EA, EB), (NA, NB) = LIM["paper"], LIM["paper_exact"], LIM["null_controllable"]
#: section 7's claim: alpha "may well lie within -3..3 rad"
CLAIM = 3.0


def _one(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize(
    ("page", "phrase"),
    [
        ("README.md", f"is {PA / NA:.1f} times too large"),
        ("docs/regions.md", f"## Why the paper's region is {PA / NA:.1f} times too large"),
        ("docs/manoeuvres.md", f"The paper's region (5.18) is {PA / NA:.1f} times too large"),
        ("README.md", f"is {EA / NA:.1f} times smaller still ({NA:.4g} rad)"),
        ("docs/errata.md", f"The region is {CLAIM / PA:.1f} times smaller than section 7 says"),
        ("docs/errata.md", f"{CLAIM / PA:.1f} times the printed formula's range and "
                           f"{CLAIM / EA:.1f} times the exact one"),
    ],
)  # fmt: skip
def test_the_region_ratios_are_computed_ones(page, phrase):
    # (5.18) as printed against the null-controllable limit is 6.3 along alpha and along
    # beta (6.6 with exact coefficients): one ratio per comparison, never "seven"
    assert PB / NB == pytest.approx(PA / NA, abs=0.02)
    assert phrase in _one(ALL[page])


def test_no_page_rounds_a_region_ratio_to_a_word():
    for name, text in ALL.items():
        flat = _one(text)
        for word in ("seven times too large", "seven times smaller", "15 times smaller"):
            assert word not in flat, (name, word)


def test_the_region_table_quotes_the_limits():
    row_alpha = next(ln for ln in README.splitlines() if ln.startswith("| \\|alpha0\\| (rad)"))
    row_beta = next(ln for ln in README.splitlines() if ln.startswith("| \\|beta0\\| (rad)"))
    assert row_alpha.rstrip(" |").split(" | ")[-3:] == [f"{PA:.4g}", f"{EA:.4g}", f"{NA:.4g}"]
    assert row_beta.rstrip(" |").split(" | ")[-3:] == [f"{PB:.4g}", f"{EB:.4g}", f"{NB:.4g}"]
    speed = abs(P.c1) * P.u0 / P.c2
    assert f"|c1| u0 / c2 = {speed:.3g} rad/s" in README


def test_robust_says_which_controllers_it_runs():
    from equilibrist.robust.analysis import DEFAULT_CONTROLLERS

    listed = f"(default {', '.join(DEFAULT_CONTROLLERS)}"
    assert listed in _one(README) and listed in _one(DOCS["docs/robustness.md"])
    assert "runs every controller" not in _one(README)


@pytest.mark.slow
def test_the_farthest_move_is_the_one_the_refusal_gives(capsys, tmp_path):
    from equilibrist import manoeuvre as mv
    from equilibrist.cli import main
    from equilibrist.findings import MOVE_TIMING

    hold, pulse = MOVE_TIMING
    d = mv.longest(
        lambda v: mv.move_reference(P, to=v, hold=hold, pulse=pulse), 1e-4, mv.largest_move(P)
    )
    quoted = f"{1e3 * d:.3g} mm"
    assert f"({pulse:g} s pulses, {hold:g} s hold) is {quoted} on the full model" in _one(README)
    assert (
        f"{pulse:g} s pulses, {hold:g} s hold | {quoted} on the full model"
        in (DOCS["docs/manoeuvres.md"])
    )
    # the command's refusal proposes its linear estimate for the same timing, and the
    # pages quote that one too
    argv = ["manoeuvre", "move", "--to", "0.02", "--hold", f"{hold:g}", "--pulse", f"{pulse:g}"]
    assert main([*argv, "--no-plot", "--no-progress", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    found = re.search(rf"{pulse:g} s pulses and a {hold:g} s hold is ([0-9.]+) mm", err)
    assert found, err
    proposed = float(found.group(1))
    assert 0.98 * 1e3 * d <= proposed <= 1e3 * d  # inside the true edge, close to it
    assert f"a refused move proposes {found.group(1)} mm" in _one(README)
    assert f"a refusal proposes {found.group(1)} mm" in DOCS["docs/manoeuvres.md"]
