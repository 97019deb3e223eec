"""Tolerances as data: the [tolerance] table, its validation and the seeded sampler."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w
from scipy import stats

from equilibrist import RobotParams
from equilibrist.cli import main
from equilibrist.errors import ParameterError
from equilibrist.tolerance import (
    ParamTolerance,
    Tolerances,
    load_robot,
    sample_robots,
    save_robot,
    uniform_tolerances,
)

P = RobotParams()


def _file(tmp_path, table):
    path = tmp_path / "robot.toml"
    path.write_text(tomli_w.dumps({**P.to_dict(), "tolerance": table}))
    return path


def test_table_forms_and_round_trip(tmp_path):
    table = {"M": 0.05, "J": {"absolute": 0.03}, "c2": {"relative": 0.2, "distribution": "normal"}}
    p, tol = load_robot(_file(tmp_path, table))
    assert p == P and tol.names == ("M", "J", "c2")  # in the order of the parameters
    assert tol["J"].half_width(p.J) == 0.03 and tol["M"].half_width(p.M) == pytest.approx(0.1)
    assert tol["c2"].distribution == "normal" and tol.to_toml() == {
        "J": {"absolute": 0.03},
        "M": 0.05,
        "c2": {"relative": 0.2, "distribution": "normal"},
    }
    save_robot(p, tol, tmp_path / "again.toml")
    assert load_robot(tmp_path / "again.toml") == (p, tol)


@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        ({"M": -0.1}, "`M` must be a finite bound >= 0: -0.1"),
        ({"M": 1.0}, "`M` must be a relative bound below 1 (100 %): 1.0"),
        ({"mass": 0.1}, "unknown parameter 'mass'"),
        ({"M": {"relative": 0.1, "distribution": "cauchy"}}, "`distribution` must be one of"),
        ({"M": {"relative": 0.1, "absolute": 0.1}}, "one of `relative`, `absolute`"),
        ({"M": {"absolute": 2.5}}, "leave the physical range (M > 0)"),
        ({"c1": {"absolute": 0.9}}, "c1 nonzero"),
        ({"gamma": {"absolute": 300.0}}, "gamma away from gamma* = -300"),
        ({"M": "five"}, "`M` must be a finite bound >= 0: 'five'"),
        ({"M": float("nan")}, "`M` must be a finite bound >= 0"),
    ],
)
def test_bad_tolerances_are_one_line_errors(tmp_path, capsys, table, fragment):
    path = _file(tmp_path, table)
    with pytest.raises(ParameterError) as info:
        load_robot(path)
    assert fragment in str(info.value) and str(path) in str(info.value)
    assert main(["params", "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and len(err.strip().splitlines()) == 1


def test_a_robot_file_without_tolerances_is_exact(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(tomli_w.dumps(P.to_dict()))
    p, tol = load_robot(path)
    assert p == P and not tol
    assert sample_robots(p, tol, 3, seed=0) == [P, P, P]


def test_uniform_sampler_is_seeded_independent_and_within_the_bounds():
    tol = uniform_tolerances(0.2, ["M", "c2", "J"])
    a = sample_robots(P, tol, 4000, seed=7)
    assert a[:50] == sample_robots(P, tol, 50, seed=7)
    assert a[:50] != sample_robots(P, tol, 50, seed=8)
    x = np.array([[r.M / P.M - 1, r.c2 / P.c2 - 1, r.J / P.J - 1] for r in a])
    assert np.all(np.abs(x) <= 0.2) and np.all(np.array([r.m for r in a]) == P.m)
    # uniform on [-0.2, 0.2] (Kolmogorov-Smirnov at the 0.1 % level) and independent
    for j in range(3):
        assert stats.kstest(x[:, j], stats.uniform(loc=-0.2, scale=0.4).cdf).pvalue > 1e-3
    assert np.max(np.abs(np.corrcoef(x.T) - np.eye(3))) < 0.06  # 4 sigma of 1/sqrt(4000)


def test_normal_sampler_has_the_standard_deviation_and_stays_physical():
    tol = Tolerances((ParamTolerance("J0", 0.6, distribution="normal"),))
    robots = sample_robots(P, tol, 4000, seed=1)
    j0 = np.array([r.J0 for r in robots])
    assert np.all(j0 > 0)  # truncated to physical values: draws below 0 are redrawn
    # truncation at 0 (1.67 sigma below) shifts the mean up by phi(1.67)/(1-Phi(-1.67)) sigma
    z = 1 / 0.6
    shift = stats.norm.pdf(z) / stats.norm.cdf(z) * 0.6 * P.J0
    assert np.mean(j0) == pytest.approx(P.J0 + shift, rel=0.03)


def test_params_command_shows_the_tolerances(tmp_path, capsys):
    path = _file(tmp_path, {"c2": {"relative": 0.1, "distribution": "normal"}, "M": 0.05})
    assert main(["params", "--params", str(path)]) == 0
    out = capsys.readouterr().out
    assert "[tolerance]" in out
    assert "M = 2 +-0.1 (0.05 relative), uniform" in out
    assert "c2 = 0.76 sigma 0.076 (0.1 relative), normal" in out
    assert main(["params", "--params", str(path), "--out", str(tmp_path / "o" / "r.toml")]) == 0
    assert load_robot(tmp_path / "o" / "r.toml")[1].names == ("M", "c2")
