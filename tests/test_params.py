"""Parameters: the section 7 preset, validation, TOML round trip, derived coefficients."""

from __future__ import annotations

import dataclasses
import math
import pickle

import pytest
import tomli_w
from hypothesis import given, settings
from hypothesis import strategies as st

from equilibrist import ParameterError, RobotParams, load_params, save_params
from equilibrist.params import PARAM_FIELDS, REQUIRED_KEYS

from .conftest import robots

SECTION7 = dict(
    l=1.0, a=0.55, J_u=1e-4, J_m=0.03, R=0.05, M=2.0, c1=-0.8, J=0.297, m0=3.0,
    u0=12.0, c2=0.76, J0=3.75e-3, gamma=-10.0, m=3.0,
)  # fmt: skip


def test_default_is_section7_robot():
    p = RobotParams()
    for k, v in SECTION7.items():
        assert getattr(p, k) == v, k
    assert p.g == 9.81


def test_derived_coefficients_section7():
    # Hand values from (1.4), (2.2) for the section 7 robot.
    p = RobotParams()
    z_c = (0.55 * 2 + 1 * 3) / 5
    assert p.z_c == pytest.approx(0.82, rel=1e-15)
    assert p.b == pytest.approx(0.05 * 5 * (0.05 + z_c), rel=1e-15)  # 0.2175
    assert p.c == pytest.approx(5 * 0.05**2, rel=1e-15)  # 0.0125
    assert p.e == pytest.approx(3.75e-3 + 3 * 0.05**2, rel=1e-15)  # 0.01125
    assert p.d == pytest.approx(2 * 0.55**2 + 3 + 0.297 + 0.03 + 1e-4 + p.e, rel=1e-15)
    assert p.k == pytest.approx(p.b + p.c, rel=1e-14)  # k = b + c by definition
    assert p.a_phiphi == pytest.approx(0.03 + 100 * 1e-4, rel=1e-15)
    assert p.a_alphaphi == pytest.approx(0.03 - 10 * 1e-4, rel=1e-15)
    assert p.a_alphabeta == pytest.approx(2 * p.k + p.e, rel=1e-14)
    co = p.coefficients()
    assert set(co) >= {"b", "c", "d", "e", "k", "Delta", "Delta0", "a_alphaalpha"}
    assert co["Delta"] == pytest.approx(0.072741125, rel=1e-12)
    assert co["Delta0"] == pytest.approx(0.00285813375, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(robots())
def test_delta_closed_form_and_delta0_positive(p):
    """Delta's closed form, Delta0's quadratic in gamma and Delta0 > 0 (sect. 2)."""
    Js = p.J + p.J_m + p.J_u
    Delta_formula = (
        4 * p.R**2 * (p.M * p.m * (p.l - p.a) ** 2 + (p.M + p.m) * Js)
        + (p.M * p.a**2 + p.m * p.l**2 + Js) * p.e
    )
    assert p.Delta == pytest.approx(Delta_formula, rel=1e-9)
    quad = (
        p.J_u * (p.Delta - p.J_u * p.a_betabeta) * p.gamma**2
        - 2 * p.J_m * p.J_u * p.a_betabeta * p.gamma
        + p.J_m * (p.Delta - p.J_m * p.a_betabeta)
    )
    assert p.Delta0 == pytest.approx(quad, rel=1e-8, abs=1e-12 * p.a_phiphi * p.Delta)
    # discriminant of that quadratic, closed form of sect. 2, is negative
    J0s = p.J
    D = p.J_m**2 * p.J_u**2 * p.a_betabeta**2 - p.J_m * p.J_u * (p.Delta - p.J_u * p.a_betabeta) * (
        p.Delta - p.J_m * p.a_betabeta
    )
    D_formula = (
        -p.J_m
        * p.J_u
        * p.Delta
        * (
            4 * p.R**2 * (p.M * p.m * (p.l - p.a) ** 2 + (p.M + p.m) * J0s)
            + (p.M * p.a**2 + p.m * p.l**2 + J0s) * p.e
        )
    )
    assert D == pytest.approx(D_formula, rel=1e-6)
    assert D_formula < 0
    assert p.Delta > 0
    assert p.Delta0 > 0


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("R", -0.05, "`R` must be > 0"),
        ("M", 0.0, "`M` must be > 0"),
        ("J0", -1e-3, "`J0` must be > 0"),
        ("u0", 0.0, "`u0` must be > 0"),
        ("g", -9.81, "`g` must be > 0"),
        ("c2", -0.1, "`c2` must be >= 0"),
        ("c1", 0.0, "`c1` must be nonzero"),
        ("l", math.nan, "`l` must be finite"),
        ("J", math.inf, "`J` must be finite"),
        ("m", "3", "`m` must be a real number"),
        ("a", True, "`a` must be a real number"),
        ("gamma", -300.0, "too near gamma*"),
        ("gamma", -300.2, "too near gamma*"),
        # huge values once failed later with OverflowError tracebacks
        ("M", 1e300, "`M` must be in [1e-06, 1e+06] (kg; the range in which the model"),
        ("M", 1e150, "`M` must be in [1e-06, 1e+06]"),
        ("J_u", 1e-20, "`J_u` must be in [1e-12, 1e+06]"),
        ("c1", -1e12, "`c1` must have |c1| in [1e-09, 1e+06]"),
        ("gamma", 1e9, "`gamma` must have |gamma| in [0, 1e+06]"),
        ("R", 1e4, "`R` must be in [0.0001, 1000]"),
    ],
)
def test_invalid_values_name_field_value_and_rule(field, value, fragment):
    with pytest.raises(ParameterError) as exc:
        RobotParams(**{field: value})
    msg = str(exc.value)
    assert fragment in msg
    assert exc.value.field == field
    assert repr(value) in msg or str(value) in msg


def test_gamma_threshold_is_relative_cancellation():
    # gamma* = -300 for the section 7 robot; 0.1 % cancellation rejects |gamma+300| < ~0.6
    RobotParams(gamma=-301.0)
    RobotParams(gamma=-299.0)
    with pytest.raises(ParameterError):
        RobotParams(gamma=-300.5)


def test_errors_are_valueerrors_and_picklable():
    with pytest.raises(ValueError) as exc:
        RobotParams(R=-1.0)
    err = pickle.loads(pickle.dumps(exc.value))
    assert isinstance(err, ParameterError)
    assert err.field == "R"
    assert str(err) == str(exc.value)


def test_frozen_and_replace():
    p = RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.R = 1.0  # type: ignore[misc]
    q = dataclasses.replace(p, R=0.1)
    assert q.R == 0.1 and p.R == 0.05
    with pytest.raises(ParameterError):
        dataclasses.replace(p, R=-0.1)


def test_toml_round_trip(tmp_path):
    p = dataclasses.replace(RobotParams(), M=2.5, gamma=7)
    path = tmp_path / "robot.toml"
    save_params(p, path)
    assert load_params(path) == p
    assert not [f for f in tmp_path.iterdir() if f.name != "robot.toml"]  # no temp left


def test_toml_g_optional(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(tomli_w.dumps(SECTION7))
    assert load_params(path) == RobotParams()
    path.write_text(tomli_w.dumps({**SECTION7, "g": 9.8}))
    assert load_params(path).g == 9.8


def test_toml_unknown_and_missing_keys(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text(tomli_w.dumps({**SECTION7, "mass": 1.0}))
    with pytest.raises(ParameterError, match=r"unknown key.*'mass'"):
        load_params(path)
    bad = dict(SECTION7)
    del bad["J0"]
    path.write_text(tomli_w.dumps(bad))
    with pytest.raises(ParameterError, match=r"missing key.*'J0'"):
        load_params(path)


def test_toml_not_toml_and_missing_file(tmp_path):
    path = tmp_path / "r.toml"
    path.write_text("l = = 1\n")
    with pytest.raises(ParameterError, match="not a valid TOML"):
        load_params(path)
    path.write_bytes(b"\xff\xfe l = 1")
    with pytest.raises(ParameterError, match="not a valid TOML"):
        load_params(path)
    with pytest.raises(ParameterError, match="cannot read"):
        load_params(tmp_path / "absent.toml")


_toml_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**20), 10**20),
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.floats(allow_nan=False), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None)
@given(
    base=st.sampled_from(["section7", "empty"]),
    drop=st.sets(st.sampled_from(REQUIRED_KEYS), max_size=3),
    changes=st.dictionaries(
        st.one_of(st.sampled_from(PARAM_FIELDS), st.text(min_size=1, max_size=6)),
        _toml_values,
        max_size=4,
    ),
)
def test_loader_fuzz_valid_or_parameter_error(tmp_path_factory, base, drop, changes):
    """Random and malformed parameter files end as a robot or as ParameterError."""
    data = dict(SECTION7) if base == "section7" else {}
    for k in drop:
        data.pop(k, None)
    data.update(changes)
    path = tmp_path_factory.mktemp("fuzz") / "r.toml"
    try:
        path.write_text(tomli_w.dumps(data))
    except (TypeError, ValueError):
        return  # not representable as TOML at all
    try:
        p = load_params(path)
    except ParameterError as err:
        assert str(err)  # has a message
        assert "\n" not in str(err)
        return
    assert isinstance(p, RobotParams)
    assert all(math.isfinite(v) for v in p.to_dict().values())


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=200))
def test_loader_fuzz_raw_bytes(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("raw") / "r.toml"
    path.write_bytes(blob)
    with pytest.raises(ParameterError):
        load_params(path)  # random bytes never contain all 14 valid keys


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["l", "a", "R", "M", "m", "m0", "J", "J_m", "J_u", "J0", "u0", "g"]),
    st.floats(-300, 300),
)
def test_any_accepted_robot_has_finite_derived_coefficients(name, exponent):
    """Every value the constructor accepts gives finite (1.4), (2.2) and Delta0 > 0."""
    try:
        p = RobotParams(**{name: 10.0**exponent})
    except ParameterError as err:
        assert err.field == name
        return
    c = p.coefficients()
    assert all(math.isfinite(v) for v in c.values())
    assert c["Delta0"] > 0
