"""The section 7 table: names, statuses and the comparison rule."""

from __future__ import annotations

import dataclasses

import pytest

from equilibrist import RobotParams
from equilibrist.reproduce import PAPER_VALUES, consistent_with_print, format_table, reproduce

REQUIRED = (
    ["mu1", "mu2", "a_alpha", "a_beta", "chi", "alpha_range"]
    + [f"k{i}_fast" for i in range(1, 6)]
    + [f"k{i}_slow" for i in range(1, 6)]
)

#: What we find for the section 7 robot (docs/errata.md explains each erratum).
EXPECTED_ERRATA = {"a_alpha", "a_beta", "alpha_range", "k2_slow"}


def test_required_names_present():
    names = [r.name for r in reproduce()]
    assert sorted(names) == sorted(REQUIRED)


def test_statuses_section7():
    rows = {r.name: r for r in reproduce()}
    for name, row in rows.items():
        want = "erratum" if name in EXPECTED_ERRATA else "match"
        assert row.status == want, (name, row)
        assert row.note
    assert rows["chi"].computed == pytest.approx(0.834855, abs=1e-6)
    assert rows["k1_fast"].computed == pytest.approx(-81677.0, abs=1.0)
    assert rows["k2_slow"].computed == pytest.approx(4.50024, abs=1e-5)
    assert rows["alpha_range"].computed == pytest.approx(0.21534, abs=1e-5)
    assert rows["a_alpha"].paper == -3.6


def test_paper_values_are_the_printed_ones():
    assert PAPER_VALUES["k1_fast"] == "-0.816e5"
    assert PAPER_VALUES["k5_slow"] == "-0.95"
    assert PAPER_VALUES["chi"] == "0.834"


@pytest.mark.parametrize(
    ("computed", "printed", "ok"),
    [
        (0.83486, "0.834", True),  # truncated
        (0.8344, "0.834", True),  # rounded
        (0.8335, "0.834", True),  # rounds up to it
        (0.8334, "0.834", False),
        (0.8351, "0.834", False),
        (-81677.0, "-0.816e5", True),
        (-81499.0, "-0.816e5", False),
        (4.50024, "0.449e1", False),
        (4.4962, "0.449e1", True),
        (-4.45, "4.45", False),  # sign matters
        (1e-14, "0", False),
    ],
)
def test_consistent_with_print(computed, printed, ok):
    assert consistent_with_print(computed, printed) is ok


def test_zero_tolerance():
    assert consistent_with_print(1e-13, "0", zero_atol=1e-9)


def test_other_robot_is_not_compared():
    rows = reproduce(dataclasses.replace(RobotParams(), M=4.0))
    assert all(r.status == "computed" and r.rel_diff is None for r in rows)


def test_format_table_has_all_rows():
    text = format_table(reproduce())
    lines = text.splitlines()
    assert len(lines) == 2 + len(REQUIRED)
    assert lines[0].split()[:5] == ["name", "paper", "computed", "rel.diff", "status"]


# ------------------------------------------------ another robot: computed, no errata
def test_another_robot_is_computed_not_called_an_erratum(tmp_path, capsys):
    import dataclasses

    from equilibrist.cli import main
    from equilibrist.params import save_params
    from equilibrist.reproduce import reproduce

    p = dataclasses.replace(RobotParams(), M=2.5)
    rows = reproduce(p)
    assert {r.status for r in rows} == {"computed"} and all(r.paper is None for r in rows)
    assert not any("erratum" in r.status for r in rows)
    # the formula of (5.18) is still evaluated for this robot, beside the exact region
    a_alpha = next(r for r in rows if r.name == "a_alpha")
    assert "(5.18) as printed gives" in a_alpha.note
    save_params(p, tmp_path / "m.toml")
    assert main(["reproduce", "--params", str(tmp_path / "m.toml")]) == 0
    out = capsys.readouterr().out
    assert "erratum" not in out.split("\n\n")[-1] and "0 match" not in out
    assert "not the section 7 robot" in out


def test_a_robot_failing_4_6_gets_the_rest_of_the_table(tmp_path, capsys):
    import dataclasses
    import json

    from equilibrist.cli import main
    from equilibrist.params import save_params

    short = dataclasses.replace(RobotParams(), l=0.2, a=0.1)
    save_params(short, tmp_path / "s.toml")
    assert main(["reproduce", "--params", str(tmp_path / "s.toml"), "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert len(rows) == 16
    assert rows["chi"]["computed"] is None  # null, strict JSON (issue 22): no k4 = 0 design
    assert "criterion (4.6) fails" in rows["k1_fast"]["note"]
    assert rows["k1_slow"]["computed"] == pytest.approx(-14.3187, rel=1e-4)
    assert rows["mu2"]["computed"] > 0
