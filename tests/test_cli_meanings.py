"""One meaning per option and no help text that contradicts the command (issue 22 item 20).

``--tolerance`` is a parameter spread (robust, compare, region montecarlo, robust-design);
``region bisect`` calls its bracket width ``--bracket-width`` and takes the old spelling
with a warning. The hil and export-c pair is in test_hil.py and test_export_c.py.
"""

from __future__ import annotations

import json

import pytest

from equilibrist.cli import main
from equilibrist.design.robust import DEFAULT_TOLERANCE, ROBUST_PARAMETERS
from equilibrist.ident.identify import DEFAULT_UNKNOWN

BISECT = ["region", "bisect", "--direction", "alpha=1", "--rate", "250", "--dt", "0.004"]
BISECT += ["--duration", "5", "--no-progress"]


def _help(capsys, argv) -> str:
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_tolerance_is_a_parameter_spread_in_every_help(capsys):
    for argv in (["robust"], ["compare"], ["region", "montecarlo"]):
        text = _help(capsys, argv)
        assert "--tolerance" in text and "bracket" not in text.split("--tolerance", 1)[1][:200]
    text = _help(capsys, ["region", "bisect"])
    assert "--bracket-width REL final bracket width relative to its upper end" in text
    assert "deprecated spelling of --bracket-width" in text


def test_bisect_bracket_width_and_its_deprecated_spelling(tmp_path, capsys):
    assert main([*BISECT, "--bracket-width", "0.01", "--out", str(tmp_path / "a")]) == 0
    out_a, err_a = capsys.readouterr()
    assert "deprecated" not in err_a
    assert json.loads((tmp_path / "a" / "bisect.json").read_text())["bracket_width"] == 0.01
    assert main([*BISECT, "--tolerance", "0.01", "--out", str(tmp_path / "b")]) == 0
    out_b, err_b = capsys.readouterr()
    assert "warning: `region bisect --tolerance` is deprecated" in err_b
    assert "`--bracket-width`" in err_b
    assert out_b.replace(str(tmp_path / "b"), "") == out_a.replace(str(tmp_path / "a"), "")


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--bracket-width", "2"], "`--bracket-width` must be in (0, 1)"),
        (["--tolerance", "0"], "`--tolerance` must be in (0, 1)"),
        (["--tolerance", "0.1", "--bracket-width", "0.1"], "give `--bracket-width` only"),
    ],
)
def test_bisect_width_mistakes_name_the_option_given(tmp_path, capsys, argv, fragment):
    assert main([*BISECT, *argv, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]
    assert not (tmp_path / "o").exists()


def test_params_says_what_robust_and_identify_use_without_a_table(tmp_path, capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    assert "(none)" not in out and "every parameter exact" not in out
    uses = (
        f"`robust` uses +-{100 * DEFAULT_TOLERANCE:g} % uniform on {', '.join(ROBUST_PARAMETERS)}"
    )
    assert uses in out and f"`identify` estimates {', '.join(DEFAULT_UNKNOWN)}" in out
    # and that is what robust really draws: the default tolerances of the section 7 robot
    from equilibrist.design.robust import default_tolerances

    assert set(default_tolerances().names) == set(ROBUST_PARAMETERS)
    main(["params", "--out", str(tmp_path / "r.toml")])
    capsys.readouterr()
    assert main(["params", "--params", str(tmp_path / "r.toml")]) == 0
    assert "`robust` needs --tolerance P for this file" in capsys.readouterr().out
