"""Build sheet: datasheet and bodies -> c1, c2, J_m, ... and the tolerance they imply."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w
from scipy.integrate import solve_ivp

from equilibrist import ParameterError, RobotParams
from equilibrist.buildsheet import (
    derive,
    drive_constants,
    motor_rhs,
    paper_sheet,
    parse_sheet,
    sample_sheet_values,
    with_tolerances,
)
from equilibrist.buildsheet import load_robot_file as load_robot
from equilibrist.cli import main
from equilibrist.model.dynamics import rhs
from equilibrist.params import PARAM_FIELDS

DRIVE = {"k_t": 0.095, "k_e": 0.095, "R_w": 1.1875, "gamma": -10.0, "J_rotor": 1e-4, "supply": 12.0}
BODIES = {
    "l": 1.0,
    "a": 0.55,
    "M": 2.0,
    "J": 0.297,
    "m": 3.0,
    "J_m": 0.03,
    "R": 0.05,
    "m0": 3.0,
    "J0": 3.75e-3,
}


def sheet_doc(**changes):
    doc = {"drive": dict(DRIVE), "bodies": dict(BODIES)}
    for k, v in changes.items():
        table, key = k.split("__")
        if v is None:
            doc[table].pop(key)
        else:
            doc[table][key] = v
    return doc


def test_paper_sheet_reproduces_section7_exactly():
    """Section 7's c1 = -0.8, c2 = 0.76 from k_e = 0.095 V s/rad, eta k_t / R_w = 0.08."""
    p = paper_sheet().derive()
    for name in PARAM_FIELDS:
        assert getattr(p, name) == pytest.approx(getattr(RobotParams(), name), rel=1e-14), name


def test_every_consistent_sheet_gives_the_same_c1_c2():
    """c2/|c1| = |gamma| k_e without friction; eta k_t / R_w alone fixes c1."""
    for eta, k_t in ((0.8, 0.095), (0.9, 0.12), (1.0, 0.05)):
        R_w = eta * k_t / 0.08
        c1, c2, _ = drive_constants(k_t=k_t, k_e=0.095, R_w=R_w, gamma=-10.0, efficiency=eta)
        assert c1 == pytest.approx(-0.8, rel=1e-14) and c2 == pytest.approx(0.76, rel=1e-14)


def test_friction_from_no_load_current_adds_to_c2():
    # 0.2 A at 120 rad/s: b_f = k_t I_0 / omega_0, c2 grows by gamma^2 b_f
    s = parse_sheet(sheet_doc(drive__I_0=0.2, drive__omega_0=120.0))
    p = s.derive()
    assert p.c2 == pytest.approx(0.76 + 100 * 0.095 * 0.2 / 120.0, rel=1e-14)
    assert p.c1 == pytest.approx(-0.8, rel=1e-14)
    assert derive(s).friction == pytest.approx(0.095 * 0.2 / 120, rel=1e-14)


def test_motor_with_inductance_converges_to_41_at_first_order():
    """The DC motor with its electrical pole reduces to (4.1) as L_w -> 0, error O(L_w)."""
    p = RobotParams()
    x0 = np.array([0.004, -0.002, 0.0, 0.0, 0.0, 0.0])
    u, T = 1.5, 0.3
    ref = solve_ivp(
        lambda t, x: rhs(p, x, u), (0, T), x0, method="DOP853", rtol=1e-12, atol=1e-14
    ).y[:, -1]
    errs, taus = [], [4e-3, 2e-3, 1e-3, 5e-4]
    for tau in taus:
        f = motor_rhs(p, k_t=0.095, k_e=0.095, R_w=1.1875, L_w=tau * 1.1875)
        sol = solve_ivp(
            lambda t, x, f=f: f(t, x, u),
            (0, T),
            np.r_[x0, 0.0],  # current starts at 0: the boundary layer costs O(L_w)
            method="Radau",
            rtol=1e-11,
            atol=1e-13,
        )
        errs.append(np.max(np.abs(sol.y[:6, -1] - ref)))
    order = np.polyfit(np.log(taus), np.log(errs), 1)[0]
    assert 0.9 < order < 1.1, (order, errs)
    assert errs[-1] < 2e-3 * np.max(np.abs(ref))


def test_frame_parts_by_steiner():
    """A rod of 1 kg, 1 m on the board's axis plus a 1 kg point at 0.8 m."""
    doc = sheet_doc(bodies__M=None, bodies__a=None, bodies__J=None)
    doc["frame"] = [
        {"name": "rod", "mass": 1.0, "z": 0.5, "shape": "rod", "length": 1.0},
        {"name": "box", "mass": 1.0, "z": 0.8, "shape": "point"},
        {"name": "board", "mass": 0.5, "z": 0.0, "J": 0.04},
    ]
    p = parse_sheet(doc).derive()
    M = 2.5
    a = (0.5 + 0.8) / M
    J = 1 / 12 + (0.5 - a) ** 2 + (0.8 - a) ** 2 + 0.04 + 0.5 * a**2
    assert (p.M, p.a) == (pytest.approx(M), pytest.approx(a, rel=1e-14))
    assert p.J == pytest.approx(J, rel=1e-14)


@pytest.mark.parametrize(
    ("key", "shape", "expected"),
    [
        ("J_m", {"shape": "disc", "radius": 0.1}, 0.5 * 3.0 * 0.01),
        ("J_m", {"shape": "ring", "radius": 0.1, "inner_radius": 0.08}, 1.5 * (0.01 + 0.0064)),
        ("J0", {"shape": "solid"}, 0.5 * 3.0 * 0.05**2),
        ("J0", {"shape": "tube", "inner_radius": 0.04}, 1.5 * (0.05**2 + 0.04**2)),
    ],
)
def test_inertia_shapes(key, shape, expected):
    p = parse_sheet(sheet_doc(**{f"bodies__{key}": shape})).derive()
    assert getattr(p, key) == pytest.approx(expected, rel=1e-14)


def _toleranced(method):
    s = with_tolerances(
        parse_sheet({**sheet_doc(), "propagation": method}),
        {
            "drive.k_t": 0.05,
            "drive.k_e": 0.05,
            "drive.R_w": 0.08,
            "drive.J_rotor": 0.1,
            "bodies.J": 0.1,
            "bodies.m": 0.01,
        },
    )
    return s


def test_worst_case_bound_holds_and_is_reached_by_monte_carlo():
    s = _toleranced("worst-case")
    d = derive(s)
    draws = sample_sheet_values(s, 20000, seed=1)
    Y = np.array([[s.parameter_values(v)[e.name] for e in d.tolerances.entries] for v in draws])
    y0 = np.array([getattr(d.params, e.name) for e in d.tolerances.entries])
    h = np.array([e.bound for e in d.tolerances.entries])
    worst = np.max(np.abs(Y - y0), axis=0) / h
    # the corner bound contains every draw (each value is monotone in its inputs)
    assert np.all(worst <= 1.0 + 1e-9), dict(zip(d.tolerances.names, worst, strict=True))
    # and is not loose: the corners are reached (c1: 2 inputs, c2: 3 inputs)
    assert np.all(worst >= 0.85), dict(zip(d.tolerances.names, worst, strict=True))
    # c1 = eta gamma k_t / R_w at k_t +5 %, R_w -8 %; c2 also with k_e +5 %
    assert d.tolerances["c1"].bound == pytest.approx(0.8 * (1.05 / 0.92 - 1), rel=1e-9)
    assert d.tolerances["c2"].bound == pytest.approx(0.76 * (1.05**2 / 0.92 - 1), rel=1e-9)


def test_rss_standard_deviation_matches_monte_carlo():
    s = _toleranced("rss")
    d = derive(s)
    draws = sample_sheet_values(s, 20000, seed=2)
    for e in d.tolerances.entries:
        assert e.distribution == "normal"
        y = np.array([s.parameter_values(v)[e.name] for v in draws])
        # standard error of a standard deviation from 20000 draws ~ 0.5 %
        assert np.std(y) == pytest.approx(e.bound, rel=0.03), e.name


def test_sheet_file_is_a_robot_file_for_every_command(tmp_path):
    doc = sheet_doc(
        drive__k_t={"value": 0.095, "tolerance": 0.05}, bodies__J={"value": 0.297, "absolute": 0.02}
    )
    path = tmp_path / "sheet.toml"
    path.write_text(tomli_w.dumps(doc))
    p, tol = load_robot(path)
    for name in PARAM_FIELDS:
        assert getattr(p, name) == pytest.approx(getattr(RobotParams(), name), rel=1e-14)
    assert tol.names == ("c1", "J", "c2")
    assert tol["J"].bound == pytest.approx(0.02) and not tol["J"].relative
    out = tmp_path / "robot.toml"
    assert main(["params", "--params", str(path), "--out", str(out)]) == 0
    p2, tol2 = load_robot(out)
    assert p2 == p and tol2 == tol


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        (sheet_doc(drive__k_t=None), "[drive] is missing `k_t`"),
        (sheet_doc(drive__Kt=1.0), "[drive] has no key 'Kt'"),
        (sheet_doc(drive__efficiency=1.2), "`efficiency` must lie in (0, 1]"),
        (sheet_doc(drive__R_w={"value": 1.0, "tolerance": 1.5}), "tolerance must be a relative"),
        (sheet_doc(drive__gamma=0), "`gamma` must be nonzero"),
        (sheet_doc(drive__I_0=0.1), "`omega_0`"),
        (sheet_doc(bodies__J_m={"shape": "cube"}), "`J_m` shape must be one of"),
        (sheet_doc(bodies__l="one"), "must be a finite number"),
        ({**sheet_doc(), "tolerance": {"c1": 0.1}}, "follows from its own tolerances"),
        ({**sheet_doc(), "propagation": "max"}, "`propagation` must be one of"),
        (sheet_doc(bodies__m=-1.0), "the derived robot is invalid"),
    ],
)
def test_bad_sheets_are_refused_with_one_line(tmp_path, capsys, doc, message):
    path = tmp_path / "sheet.toml"
    path.write_text(tomli_w.dumps(doc))
    assert main(["params", "--params", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_tolerance_that_leaves_the_physical_range_is_refused():
    with pytest.raises(ParameterError, match="J_rotor"):
        parse_sheet(sheet_doc(drive__J_rotor={"value": 1e-4, "absolute": 2e-4}))
